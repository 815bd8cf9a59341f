"""A scenario as an Open Simulation Platform system structure (``OspSystemStructure.xml``).

libcosim (and the OSP tools built on it) read this file with the FMUs beside it: the same system
as the SSP export (:mod:`cosim.export.ssp`: the plant, the controller, a signal source per
disturbed input, their connections and the scenario's parameter values), with what SSP 1.0
cannot hold, a communication step per FMU::

    <folder>/OspSystemStructure.xml
    <folder>/WMRPlant.fmu, MHHinfController.fmu (or DFLController.fmu), SignalSource.fmu
    (with --fmus native: the *Native.fmu and SampledSignalNative.fmu with its table)

The base step is the scenario's step h; the plant and the signal sources step at h. The
controller steps at h too unless told otherwise (``controller_step``): libcosim's master is of
the Jacobi kind (see :mod:`cosim.export.libcosim`), so a controller of step k·h hands the robot,
over each of its steps, the torque of the measurement k·h old; at h the delay is one base step.
The scenario's own controller step (the paper's 0.2 s) is there for a master that reads the
torque after it sets the measurement (``controller_step=scenario.controller.step``); in libcosim
it costs far more (``docs/import_guide.md`` has the figures).

The parameter values go into each simulator's ``InitialValues`` (Real, Integer and String, as
libcosim's schema allows), ``StartTime`` and ``EndTime`` are the scenario's, and the algorithm is
libcosim's ``fixedStep``. What the SSP export refuses, this refuses the same way (ValueError).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from cosim.export.ecos import fmu_variable_types
from cosim.export.ssp import (
    check_exportable,
    component_parameters,
    connectors_of,
    fmu_sources,
    pack_sources,
    source_links,
)
from cosim.scenario.format import Scenario
from cosim.scenario.wiring import fmu_variables_of

#: The namespace and version of libcosim's OspSystemStructure schema.
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
OSP_VERSION = "0.1"
#: The file name libcosim looks for in a folder.
STRUCTURE = "OspSystemStructure.xml"


def _tag(name: str) -> str:
    """An element name of the structure: unqualified, in the default namespace the root declares."""
    return name


def simulator_steps(scenario: Scenario, controller_step: float | None = None) -> dict[str, float]:
    """{simulator: communication step [s]}: the base step h for all but the controller, which
    steps at ``controller_step`` (None: h). A step that is not a whole multiple of h raises
    ValueError (libcosim steps each simulator a whole number of base steps)."""
    h = float(scenario.step)
    steps = {"plant": h, "controller": h if controller_step is None else float(controller_step)}
    k = steps["controller"] / h
    if not (math.isfinite(k) and k >= 1 and abs(k - round(k)) < 1e-9):
        raise ValueError(
            f"controller_step = {controller_step!r} s is not a whole multiple of the base step {h:g} s"
        )
    return steps


def _value(type_name: str, value: float | str) -> tuple[str, str]:
    """(the element, the value text) of one initial value of an FMU variable of ``type_name``."""
    if type_name == "Real":
        return "Real", repr(float(value))
    if type_name == "Integer":
        return "Integer", str(int(value))
    if type_name == "String":
        return "String", str(value)
    raise ValueError(f"no OSP initial value for a variable of type {type_name}")


def system_structure(
    scenario: Scenario, sources: Mapping[str, Path], controller_step: float | None = None
) -> ET.ElementTree:
    """The OspSystemStructure of ``scenario`` whose simulators run the FMU files ``sources``
    (named by file name: they sit beside the structure)."""
    links = [*scenario.links, *source_links(scenario)]
    causalities = {name: fmu_variables_of(path) for name, path in sources.items()}
    connectors_of(links, causalities)  # every link from an output to an input, or ValueError
    parameters = component_parameters(scenario, sources)
    steps = simulator_steps(scenario, controller_step)
    h = float(scenario.step)
    root = ET.Element(_tag("OspSystemStructure"), {"xmlns": OSP_NS, "version": OSP_VERSION})
    ET.SubElement(root, _tag("StartTime")).text = "0.0"
    ET.SubElement(root, _tag("EndTime")).text = repr(float(scenario.stop_time))
    ET.SubElement(root, _tag("BaseStepSize")).text = repr(h)
    ET.SubElement(root, _tag("Algorithm")).text = "fixedStep"
    simulators = ET.SubElement(root, _tag("Simulators"))
    for name, path in sources.items():
        simulator = ET.SubElement(
            simulators, _tag("Simulator"),
            {"name": name, "source": path.name, "stepSize": repr(steps.get(name, h))},
        )
        types = fmu_variable_types(path)
        values = ET.SubElement(simulator, _tag("InitialValues"))
        for variable, value in parameters[name].items():
            if variable not in types:
                raise KeyError(f"{name}: no variable named {variable!r} in {path.name}")
            element, text = _value(types[variable], value)
            initial = ET.SubElement(values, _tag("InitialValue"), {"variable": variable})
            ET.SubElement(initial, _tag(element), {"value": text})
    connections = ET.SubElement(root, _tag("Connections"))
    for lk in links:
        connection = ET.SubElement(connections, _tag("VariableConnection"))
        ET.SubElement(connection, _tag("Variable"), {"simulator": lk.source, "name": lk.output,
                                                     "causality": "output"})
        ET.SubElement(connection, _tag("Variable"), {"simulator": lk.target, "name": lk.input,
                                                     "causality": "input"})
    ET.indent(root)
    return ET.ElementTree(root)


def export_osp(
    scenario: Scenario, fmu_dir: Path, out: Path, controller_step: float | None = None
) -> Path:
    """Write ``scenario`` as the folder ``out``: ``OspSystemStructure.xml`` and the FMUs of
    ``fmu_dir`` it runs. ``controller_step``: the controller's communication step [s] (None: the
    base step, for a Jacobi master such as libcosim; see the module docstring).

    Raises ValueError for a scenario the structure cannot hold (as
    :func:`cosim.export.ssp.export_ssp`) or a controller step that is no multiple of the base
    step, FileExistsError if ``out`` is a folder with files. Returns the structure's path.
    """
    check_exportable(scenario)
    built = fmu_sources(scenario, Path(fmu_dir))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; the OSP export writes a folder of its own")
    with tempfile.TemporaryDirectory(prefix="osp_", dir=out.parent) as tmp:
        stage = Path(tmp) / "structure"
        stage.mkdir()
        sources = pack_sources(scenario, built, Path(tmp))
        tree = system_structure(scenario, sources, controller_step)
        tree.write(stage / STRUCTURE, encoding="UTF-8", xml_declaration=True)
        for path in sorted(set(sources.values())):
            shutil.copyfile(path, stage / path.name)
        if out.exists():
            out.rmdir()
        shutil.move(stage, out)  # a failed export leaves no half-written folder
    return out / STRUCTURE
