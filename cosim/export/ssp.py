"""A scenario as an SSP 1.0 archive (``.ssp``): the plant and controller FMUs, their connections,
the scenario's disturbances as signal-source FMUs, the parameter values as one parameter set,
and the default experiment.

The archive holds ``SystemStructure.ssd`` and the FMUs under ``resources/``::

    plant                 resources/WMRPlant.fmu
    controller            resources/MHHinfController.fmu (or DFLController.fmu); with a
                          String of its own (a reference other than the eight):
                          resources/MHHinfController_controller.fmu
    <instance>_<input>    resources/SignalSource_<instance>_<input>.fmu, one component and
                          one copy per disturbed input (native FMUs:
                          resources/SampledSignalNative.fmu, shared)

SSP 1.0 has no signal sources of its own (and Ecos reads no signal dictionaries), so the
signals and events of a scenario that act on an input nothing else feeds (the plant's w1 and
w2) travel as a SignalSource component (:mod:`cosim.export.signal_source`) whose String
parameters ``signals`` and ``events`` carry their definitions as JSON (the starts of its own
copy of the FMU, see below), with its output ``y`` connected to that input:
``plant_w1.y → plant.w1``. With the native FMUs the sources are one SampledSignalNative FMU
instead (:mod:`cosim.export.sampled_signal`): the master's values of the inputs at every base
step as a table in its resources, a column per component chosen by its Integer parameter
``column`` (:func:`pack_sources`), so that no FMU needs Python and no String
is needed (OMSimulator sets none). No String parameter is written into the parameter set: a
component whose Strings the scenario sets to other values than its FMU's starts (a reference
other than the eight, a SignalSource's JSON) runs a copy of that FMU that starts with them
(:func:`bake_strings`, :mod:`cosim.export.fmu_copy`), and one at its FMU's start value is left
out (:func:`string_starts`). What SSP cannot hold is refused with a ValueError:
signals or events on an input a connection feeds (the master adds them to the connected value;
an SSP connection only copies), on a parameter, and FMUs the scenario adds. The parameter
values (the robot and its initial state ξ(0), the controller's model, reference and tuning,
but for the Strings) form the parameter set :data:`PARAMETER_SET`, which a tool applies on
request (Ecos: ``--parameterSet scenario``).

The XML is written as Ecos, libcosim and OMSimulator read it: literal ``ssd:``/``ssc:``/``ssv:``
prefixes, ``version="1.0"``, every connected variable declared as a connector of its component,
and every component's ``type`` (``application/x-fmu-sharedlibrary``: OMSimulator's Python API
imports no component without it, though SSP 1.0 makes it the default). SSP 1.0 has one
communication step for the whole system in most tools; the archive names it, the scenario's
base step h (:func:`system_step`), in two vendor annotations that the tools' importers read:

* the System's ``org.openmodelica`` annotation, ``oms:SimulationInformation/oms:FixedStepMaster``
  with ``description="oms-ma"`` and ``stepSize`` h: OMSimulator's importer (OMSimulatorLib,
  ``Model::getSystemType``, ``SystemWC::importFromSSD_SimulationInformation``) makes a
  weakly coupled (co-simulation) system of it; without it the system has no type and the import
  fails ("[NewSystem] internal error");
* the DefaultExperiment's ``com.opensimulationplatform`` annotation,
  ``osp:Algorithm/osp:FixedStepAlgorithm`` with ``baseStepSize`` h: libcosim's SSP parser makes
  its algorithm of it; without it libcosim needs a step size of its caller (and libcosimpy
  0.0.6 crashes without one).

Every FMU then steps at h, the controller too (its feedback acts every h; its LMI is still solved
at each sampling instant k·Ts); the scenario's controller step is not part of the archive. The
export stays valid against the SSP 1.0 schemas (``tests/test_ssp.py``); no component carries an
annotation (OMSimulator refuses any child of a component other than its connectors, geometry
and parameter bindings).
"""

from __future__ import annotations

import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

from cosim.engine import initial_state, make_reference
from cosim.export.ecos import SSC_NS, SSD_NS, add_parameter_set, fmu_variable_types
from cosim.export.fmu_copy import configured_copy, string_starts, with_samples
from cosim.export.sampled_signal import SampleTable, samples
from cosim.export.signal_source import SignalSource
from cosim.scenario.format import Scenario
from cosim.scenario.wiring import Link, builtin_variables, fmu_variables_of
from cosim.system import (
    controller_parameters,
    fmu_name,
    fmus_needed,
    plant_fmu,
    plant_parameters,
)

#: The name of the parameter set holding the scenario's values.
PARAMETER_SET = "scenario"
#: The scenario's own components, written first.
COMPONENTS = ("plant", "controller")
#: The model name (and file stem) of the signal-source FMU: the String-defined SignalSource
#: (pythonfmu), or with native FMUs the sampled signal of resources/samples.csv.
SOURCE_FMU = "SignalSource"
SAMPLED_SOURCE_FMU = "SampledSignalNative"
#: The output of a signal-source component.
SOURCE_OUTPUT = "y"
#: The ``type`` of every component: an FMU (SSP 1.0's default, which OMSimulator's Python API wants written).
COMPONENT_TYPE = "application/x-fmu-sharedlibrary"
#: OMSimulator's annotation namespace and type, and the name of its fixed-step co-simulation master.
OMS_NS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION = "org.openmodelica"
OMS_MASTER = "oms-ma"
#: libcosim's (Open Simulation Platform) SSP annotation namespace and type.
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_ANNOTATION = "com.opensimulationplatform"
# OMSimulator's (pugixml) and libcosim's (boost property tree) readers match literal prefixes.
for _prefix, _uri in (("oms", OMS_NS), ("osp", OSP_NS)):
    ET.register_namespace(_prefix, _uri)


def _ssd(tag: str) -> str:
    """The qualified name of an element of the SystemStructureDescription namespace."""
    return f"{{{SSD_NS}}}{tag}"


def manipulated_inputs(scenario: Scenario) -> list[tuple[str, str]]:
    """The (instance, input) pairs the scenario's disturbances and events act on, sorted."""
    return sorted(scenario.manipulators())


def source_component(instance: str, variable: str) -> str:
    """The name of the signal-source component that drives ``instance.variable``."""
    return f"{instance}_{variable}"


def check_exportable(scenario: Scenario) -> None:
    """Raise ValueError if ``scenario`` needs more than SSP can hold (see the module docstring)."""
    problems = []
    if scenario.fmus:
        names = ", ".join(f.name for f in scenario.fmus)
        problems.append(f"it adds FMUs of its own ({names}); only 'plant' and 'controller' are exported")
    fed = {(lk.target, lk.input) for lk in scenario.links}
    causality = builtin_variables(scenario.controller.kind)
    for instance, variable in manipulated_inputs(scenario):
        where = f"{instance}.{variable}"
        if causality.get(instance, {}).get(variable) != "input":
            problems.append(f"it has disturbances or events on {where}, which is not an input")
        elif (instance, variable) in fed:
            problems.append(
                f"it has disturbances or events on {where}, which a connection feeds (an SSP "
                "connection copies a value; it cannot add a signal to it)"
            )
    outside = [lk for lk in scenario.links if {lk.source, lk.target} - set(COMPONENTS)]
    if outside:
        problems.append(f"it connects instances other than plant and controller: {outside}")
    if problems:
        raise ValueError(
            f"scenario {scenario.name!r} cannot be exported as SSP: " + "; ".join(problems) + ". "
            "The SSP holds the plant and controller FMUs, their connections, and signal-source "
            "FMUs for the signals and events on inputs nothing else feeds."
        )


def source_fmu(scenario: Scenario) -> str:
    """The model name of the signal sources of ``scenario``'s archive: SignalSource, or
    SampledSignalNative where the scenario runs on the native FMUs (no Python in any FMU, and no
    String parameter, which OMSimulator does not set)."""
    return SAMPLED_SOURCE_FMU if scenario.fmu_kind == "native" else SOURCE_FMU


def export_fmus(scenario: Scenario) -> list[str]:
    """The model names of the FMUs the archive of ``scenario`` holds (to build before exporting)."""
    return [*fmus_needed([scenario]), *([source_fmu(scenario)] if manipulated_inputs(scenario) else [])]


def fmu_sources(scenario: Scenario, fmu_dir: Path) -> dict[str, Path]:
    """{component: built FMU file} of the scenario's plant, controller and signal sources (for a
    sampled source, the FMU as built, with no rows: :func:`pack_sources` makes each its own)."""
    kinds = {"plant": fmu_name(scenario, "plant"), "controller": fmu_name(scenario, scenario.controller.kind)}
    kinds.update({source_component(*key): source_fmu(scenario) for key in manipulated_inputs(scenario)})
    sources = {name: fmu_dir / f"{model}.fmu" for name, model in kinds.items()}
    sources["plant"] = plant_fmu(scenario, fmu_dir)  # the user's robot, if the scenario has one
    for name, path in sources.items():
        if not path.is_file():
            raise FileNotFoundError(f"{name}: no FMU at {path} (build it with cosim.fmu_build.build)")
    return sources


def source_links(scenario: Scenario) -> list[Link]:
    """``<instance>_<input>.y → instance.input`` for every input the scenario manipulates."""
    return [Link(source_component(i, v), SOURCE_OUTPUT, i, v) for i, v in manipulated_inputs(scenario)]


def scenario_parameters(
    scenario: Scenario, plant_names: Collection[str] | None = None
) -> dict[str, dict[str, float | str]]:
    """{component: {parameter: value}}: the plant's with ξ(0) (of ``plant_names``, the robot
    FMU's parameters, for a user's robot), the controller's, and each signal source's JSON
    ``signals`` and ``events`` (SignalSource) or its ``column`` of the samples (SampledSignal)."""
    reference = make_reference(scenario.reference, scenario.controller.model)
    xi0 = initial_state(scenario, reference)
    params: dict[str, dict[str, float | str]] = {
        "plant": dict(plant_parameters(scenario, xi0, plant_names)),
        "controller": dict(controller_parameters(scenario)),
    }
    if scenario.controller.kind == "mh_hinf":
        # every FMU steps at the base step here: the controller holds each sampling instant's
        # torque until the next instant, so that its loop is the scenario's whatever the master's
        # order of calls (in a Jacobi master, one base step late)
        params["controller"]["sample_hold"] = 1
    for column, ((instance, variable), manipulator) in enumerate(sorted(scenario.manipulators().items()), 1):
        if source_fmu(scenario) == SOURCE_FMU:
            encoded = SignalSource.encode(list(manipulator.signals), list(manipulator.events))
            params[source_component(instance, variable)] = dict(encoded)
        else:  # the samples travel in the FMU's resources (pack_sources), a column per source
            params[source_component(instance, variable)] = {"column": column}
    return params


def component_parameters(
    scenario: Scenario, sources: Mapping[str, Path]
) -> dict[str, dict[str, float | str]]:
    """:func:`scenario_parameters` of the components that run the FMU files ``sources`` (the
    plant's of the parameters its FMU has)."""
    plant = fmu_variables_of(sources["plant"])
    return scenario_parameters(scenario, [n for n, kind in plant.items() if kind in ("parameter", "tunable")])


def source_table(scenario: Scenario) -> SampleTable:
    """The samples of every manipulated input, a column per source component in the order of
    :func:`manipulated_inputs` (cosim.export.sampled_signal.samples: the master's input
    manipulators at every base step of the run)."""
    columns = {source_component(*key): (lambda t, m=manipulator: m(t, None))
               for key, manipulator in sorted(scenario.manipulators().items())}
    return samples(columns, scenario.step, scenario.stop_time)


def pack_sources(scenario: Scenario, sources: Mapping[str, Path], folder: Path) -> dict[str, Path]:
    """``sources`` with the sampled signal sources made one FMU in ``folder`` (the built FMU with
    ``resources/samples.csv`` holding :func:`source_table`), which every source component runs
    with its own ``column``. Other FMUs are left where they are."""
    names = [source_component(*key) for key in manipulated_inputs(scenario)]
    if source_fmu(scenario) != SAMPLED_SOURCE_FMU or not names:
        return dict(sources)
    template = sources[names[0]]
    target = with_samples(template, source_table(scenario).text(), Path(folder) / template.name)
    return {**sources, **dict.fromkeys(names, target)}


def bake_strings(scenario: Scenario, sources: Mapping[str, Path], folder: Path) -> dict[str, Path]:
    """``sources`` with every component whose String parameters the scenario sets to other
    values than its FMU's starts run by a copy of that FMU in ``folder`` that starts with them
    (:func:`cosim.export.fmu_copy.configured_copy`), ``<FMU stem>_<component>.fmu``. A tool that
    sets no String (OMSimulator) then runs the scenario as it is, and the parameter set holds no
    String (:func:`string_starts`). Other components keep their FMU files, and so does a user's
    robot FMU (``[plant] fmu``): it need not read ``resources/start_values`` (a String it is
    given stays in the parameter set)."""
    parameters = component_parameters(scenario, sources)
    baked = dict(sources)
    for name, path in sources.items():
        if name == "plant" and scenario.plant.fmu is not None:
            continue
        starts = string_starts(path)
        changed = {k: v for k, v in parameters[name].items()
                   if isinstance(v, str) and k in starts and v != starts[k]}
        if changed:
            baked[name] = configured_copy(path, Path(folder) / f"{path.stem}_{name}.fmu", starts=changed)
    return baked


def connectors_of(
    links: Sequence[Link], causalities: Mapping[str, Mapping[str, str]]
) -> dict[str, dict[str, str]]:
    """{component: {variable: "input"|"output"}} of every variable a link uses, in link order.

    ``causalities`` is {component: {variable: causality}} from the FMUs; a link whose output is
    not an output, or whose input is not an input, of its FMU raises ValueError.
    """
    connectors: dict[str, dict[str, str]] = {name: {} for name in causalities}
    for lk in links:
        for component, variable, kind in ((lk.source, lk.output, "output"), (lk.target, lk.input, "input")):
            found = causalities[component].get(variable)
            if found != kind:
                raise ValueError(f"{component}.{variable} is not an {kind} of its FMU (causality {found!r})")
            connectors[component][variable] = kind
    return connectors


def system_name(scenario: Scenario) -> str:
    """The name of the SSD and of its system: the scenario's, made an identifier as OMSimulator
    wants model and system names (``[a-zA-Z][a-zA-Z0-9_]*``): other characters become ``_``."""
    name = re.sub(r"[^a-zA-Z0-9_]", "_", scenario.name)
    return name if re.match(r"[a-zA-Z]", name) else f"s_{name}"


def system_step(scenario: Scenario) -> float:
    """The one communication step [s] of the exported system: the scenario's base step."""
    return float(scenario.step)


def _annotation(parent: ET.Element, kind: str) -> ET.Element:
    """A new ssd:Annotations/ssc:Annotation of ``kind`` under ``parent``; returns the annotation."""
    block = ET.SubElement(parent, _ssd("Annotations"))
    return ET.SubElement(block, f"{{{SSC_NS}}}Annotation", {"type": kind})


def _add_omsimulator_master(system: ET.Element, step: float) -> None:
    """OMSimulator's fixed-step co-simulation master of step ``step`` for ``system``."""
    info = ET.SubElement(
        ET.SubElement(_annotation(system, OMS_ANNOTATION), f"{{{OMS_NS}}}Annotations"),
        f"{{{OMS_NS}}}SimulationInformation",
    )
    ET.SubElement(info, f"{{{OMS_NS}}}FixedStepMaster", {"description": OMS_MASTER, "stepSize": repr(step)})


def _add_libcosim_algorithm(experiment: ET.Element, step: float) -> None:
    """libcosim's fixed-step algorithm of base step ``step`` for the default experiment."""
    algorithm = ET.SubElement(_annotation(experiment, OSP_ANNOTATION), f"{{{OSP_NS}}}Algorithm")
    ET.SubElement(algorithm, f"{{{OSP_NS}}}FixedStepAlgorithm", {"baseStepSize": repr(step)})


def _add_component(
    elements: ET.Element, name: str, source: str, connectors: Mapping[str, str]
) -> ET.Element:
    """An ssd:Component (an FMU) with its ssd:Connectors (each a Real); returns the component."""
    component = ET.SubElement(
        elements, _ssd("Component"), {"name": name, "type": COMPONENT_TYPE, "source": source}
    )
    block = ET.SubElement(component, _ssd("Connectors"))
    for variable, kind in connectors.items():
        connector = ET.SubElement(block, _ssd("Connector"), {"name": variable, "kind": kind})
        ET.SubElement(connector, f"{{{SSC_NS}}}Real")
    return component


def _add_connections(system: ET.Element, links: Sequence[Link]) -> None:
    """One ssd:Connection per link."""
    block = ET.SubElement(system, _ssd("Connections"))
    for lk in links:
        ET.SubElement(
            block,
            _ssd("Connection"),
            {"startElement": lk.source, "startConnector": lk.output, "endElement": lk.target,
             "endConnector": lk.input},
        )


def system_structure(scenario: Scenario, sources: Mapping[str, Path]) -> ET.ElementTree:
    """The SystemStructure.ssd of ``scenario`` whose components run the FMU files ``sources``."""
    links = [*scenario.links, *source_links(scenario)]
    causalities = {name: fmu_variables_of(path) for name, path in sources.items()}
    connectors = connectors_of(links, causalities)
    parameters = component_parameters(scenario, sources)
    name = system_name(scenario)
    root = ET.Element(_ssd("SystemStructureDescription"), {"name": name, "version": "1.0"})
    system = ET.SubElement(root, _ssd("System"), {"name": name})
    elements = ET.SubElement(system, _ssd("Elements"))
    for name, path in sources.items():
        component = _add_component(elements, name, f"resources/{path.name}", connectors[name])
        # a String at its FMU's start is left out: OMSimulator sets no String (its importer logs
        # an error for each), and every other tool starts from that value anyway
        starts = string_starts(path)
        values = {k: v for k, v in parameters[name].items() if not (k in starts and v == starts[k])}
        add_parameter_set(component, PARAMETER_SET, values, fmu_variable_types(path), name)
    _add_connections(system, links)
    step = system_step(scenario)
    _add_omsimulator_master(system, step)
    experiment = ET.SubElement(
        root, _ssd("DefaultExperiment"), {"startTime": "0.0", "stopTime": repr(float(scenario.stop_time))}
    )
    _add_libcosim_algorithm(experiment, step)
    ET.indent(root)
    return ET.ElementTree(root)


def export_ssp(scenario: Scenario, fmu_dir: Path, out: Path) -> Path:
    """Write ``scenario`` as the SSP 1.0 archive ``out`` (a ``.ssp`` zip) of the FMUs in ``fmu_dir``.

    Raises ValueError for a scenario the archive cannot hold (see :func:`check_exportable`).
    Returns ``out``.
    """
    check_exportable(scenario)
    built = fmu_sources(scenario, Path(fmu_dir))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="ssp_", dir=out.parent) as tmp:
        sources = bake_strings(scenario, pack_sources(scenario, built, Path(tmp)), Path(tmp))
        tree = system_structure(scenario, sources)
        ssd = Path(tmp) / "SystemStructure.ssd"
        tree.write(ssd, encoding="UTF-8", xml_declaration=True)
        partial = Path(tmp) / out.name
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.write(ssd, "SystemStructure.ssd")
            for path in sorted(set(sources.values())):  # one SampledSignalNative.fmu for all sources
                archive.write(path, f"resources/{path.name}", compress_type=zipfile.ZIP_STORED)
        shutil.move(partial, out)  # a failed export leaves no half-written archive
    return out
