"""The SSP export of a scenario (cosim/export/ssp.py): its SystemStructure.ssd against the FMUs, the
disturbances as SignalSource components, and the exported paper scenario run in a third-party
SSP tool, the Ecos command-line simulator.

The Ecos test is skipped, with the reason, only where Ecos cannot run here (as in
tests/test_ecos.py). Ecos has one step for the whole system, so the controller is stepped
every 0.01 s there (its feedback acts every 0.01 s; the LMI is still solved at each 0.2 s
instant), and it is compared with the fmpy master running the same scenario with the
controller's step 0.01 s. Ecos' master is Jacobi-style: it reads every output after all
doSteps and before setting the inputs, so the plant applies the torque computed from the
measurement one step (0.01 s) old, where the fmpy master (Gauss-Seidel, the controller's
direct feedthrough used) applies the torque of the current measurement. That one-step delay
makes the trajectories part by a few millimetres over the 50 s (measured: x 3.47 mm, y 3.15
mm). The disturbances w1, w2 that the SignalSource FMUs feed the plant in Ecos are those the
fmpy master's manipulators give, to Ecos' 6 printed decimals (measured 5.0e-7 N, N·m): the
signal source has no output delay to add, its output depends on time only.

The SSD is also checked against the SSP 1.0 schemas (../shared/schemas/ssp/, with lxml), against
the rules by which OMSimulator imports an SSP (read from its importer, not run: see
``omsimulator_import``), and for algebraic loops at initialisation as a master sees them from the
FMUs' InitialUnknowns.
"""

from __future__ import annotations

import json
import os
import re
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.export.ecos import SSC_NS, SSD_NS, SSV_NS, read_ecos_csv, run_ecos, why_unavailable
from cosim.export.ssp import (
    COMPONENT_TYPE,
    OMS_ANNOTATION,
    OMS_NS,
    OSP_ANNOTATION,
    OSP_NS,
    PARAMETER_SET,
    export_fmus,
    export_ssp,
    string_starts,
)
from cosim.fmu_build import build
from cosim.master.manipulators import Event, event_from_definition
from cosim.master.signals import signal_definition, signal_from_definition
from cosim.run import ColumnRecorder
from cosim.scenario.format import Scenario, load_scenario
from cosim.scenario.wiring import EventSpec, FMUSpec
from cosim.system import controller_parameters, recorded_columns, run_fmu
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
STOP = 10.0  # s, the SSD tests' runs
STEP = 0.01  # s, Ecos' one step for plant and controller
#: Max |Ecos − fmpy master| of the plant's x and y [m] over the paper's 50 s, the SSP as exported
#: (every FMU at 0.01 s, the controller's sample_hold set) against the paper's run as it is
#: (controller step 0.2 s). Measured 0.38e-3 and 0.41e-3 (0.32e-3 and 0.40e-3 without the
#: disturbance), as libcosim: both are Jacobi masters, one base step late after each instant.
AS_IS_BOUND = {"x": 0.5e-3, "y": 0.5e-3}
#: Ecos prints 6 decimals: |Ecos − fmpy| of a value both compute alike is at most 5e-7.
PRINTED = 5.0e-7



@pytest.fixture(scope="session")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:  # noqa: F811
    """The folder of the project's FMUs, built once per session (tests/fmu_support.py)."""
    return next(iter(built_fmus.values())).parent


def short_scenario(name: str) -> Scenario:
    """scenarios/<name>.toml for 10 s (its disturbances kept)."""
    return replace(load_scenario(SCENARIOS / f"{name}.toml"), stop_time=STOP)


def _ssd_tag(tag: str) -> str:
    return f"{{{SSD_NS}}}{tag}"


def read_ssd(archive: Path) -> ET.Element:
    """The root of the archive's SystemStructure.ssd (parsing fails on malformed XML)."""
    with zipfile.ZipFile(archive) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


def string_starts_of(archive: Path, component: str, tmp_path: Path) -> dict[str, str]:
    """{name: start} of the String variables of the FMU that ``component`` of the archive runs."""
    source = next(c.get("source", "") for c in read_ssd(archive).iter(_ssd_tag("Component"))
                  if c.get("name") == component)
    with zipfile.ZipFile(archive) as zf:
        path = Path(zf.extract(source, tmp_path / "starts"))
    return string_starts(path)


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig4_dfl_a", "step_disturbance"])
def test_ssd_matches_the_fmus(name: str, fmu_dir: Path, tmp_path: Path) -> None:
    scenario = short_scenario(name)
    archive = export_ssp(scenario, fmu_dir, tmp_path / f"{name}.ssp")
    root = read_ssd(archive)
    assert root.get("version") == "1.0"
    experiment = root.find(_ssd_tag("DefaultExperiment"))
    assert experiment is not None
    assert float(experiment.get("startTime", "nan")) == 0.0
    assert float(experiment.get("stopTime", "nan")) == STOP

    components = {c.get("name"): c for c in root.iter(_ssd_tag("Component"))}
    assert set(components) == {"plant", "controller", "plant_w1", "plant_w2"}
    connectors: dict[str, dict[str, str]] = {}
    values: dict[str, dict[str, str]] = {}
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(tmp_path / "unpacked")
    for comp_name, comp in components.items():
        md = read_model_description(str(tmp_path / "unpacked" / comp.get("source", "")))
        causality = {v.name: v.causality for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        declared = comp.iter(_ssd_tag("Connector"))
        connectors[comp_name] = {c.get("name", ""): c.get("kind", "") for c in declared}
        for var, kind in connectors[comp_name].items():
            assert causality.get(var) == kind, f"{comp_name}.{var}"
            assert types[var] == "Real"
        sets = list(comp.iter(f"{{{SSV_NS}}}ParameterSet"))
        assert [s.get("name") for s in sets] == [PARAMETER_SET]
        values[comp_name] = {}
        for parameter in sets[0].iter(f"{{{SSV_NS}}}Parameter"):
            var = parameter.get("name", "")
            assert causality.get(var) == "parameter", f"{comp_name}.{var}"
            (value,) = list(parameter)
            assert value.tag == f"{{{SSV_NS}}}{types[var]}", f"{comp_name}.{var}"
            values[comp_name][var] = value.get("value", "")
    assert values["plant"] and values["controller"]
    assert values["plant_w1"] == values["plant_w2"] == {}  # their Strings are in their FMUs
    assert {"x0", "y0", "phi0", "v0", "omega0"} <= set(values["plant"])

    # Each source carries the scenario's signals on its input, read back as equal signals: as
    # the start of its own copy of SignalSource.fmu (no String in the parameter set)
    for source in ("plant_w1", "plant_w2"):
        assert components[source].get("source") == f"resources/SignalSource_{source}.fmu"
        expected = [d.signal for d in scenario.disturbances if d.input == source.split("_")[1]]
        starts = string_starts_of(archive, source, tmp_path)
        carried = [signal_from_definition(d) for d in json.loads(starts["signals"])]
        assert carried == expected or _same_tables(carried, expected), source
        assert starts["events"] == "[]"  # no events: the FMU's start value
        assert "signals" not in values[source] and "events" not in values[source]

    connections = list(root.iter(_ssd_tag("Connection")))
    assert len(connections) == len(scenario.links) + 2 == 9
    ends = set()
    for c in connections:
        start, end = c.get("startElement", ""), c.get("endElement", "")
        assert connectors[start][c.get("startConnector", "")] == "output"
        assert connectors[end][c.get("endConnector", "")] == "input"
        ends.add((start, c.get("startConnector"), end, c.get("endConnector")))
    assert {("plant_w1", "y", "plant", "w1"), ("plant_w2", "y", "plant", "w2")} <= ends


def _same_tables(a: list, b: list) -> bool:
    """Signals compared field by field (a noise signal's draws cache is not a field)."""
    return [signal_definition(s) for s in a] == [signal_definition(s) for s in b]


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_a_reference_string_travels_as_the_start_of_a_copy_of_the_controller(
    kind: str, fmu_dir: Path, tmp_path: Path
) -> None:
    scenario = replace(load_scenario(SCENARIOS / "reference_circle.toml"), fmu_kind=kind)
    build(export_fmus(scenario), fmu_dir, log=lambda _m: None)
    archive = export_ssp(scenario, fmu_dir, tmp_path / "circle.ssp")
    root = read_ssd(archive)
    assert not list(root.iter(f"{{{SSV_NS}}}String"))  # no String for a tool to skip
    controller = next(c for c in root.iter(_ssd_tag("Component")) if c.get("name") == "controller")
    model = "MHHinfController" + ("Native" if kind == "native" else "")
    assert controller.get("source") == f"resources/{model}_controller.fmu"
    starts = string_starts_of(archive, "controller", tmp_path)
    assert starts["reference"] == controller_parameters(scenario)["reference"]
    assert starts["relaxation"] == "joint"  # the FMU's own start, as the scenario wants
    with zipfile.ZipFile(archive) as zf:
        assert omsimulator_import(zf.read("SystemStructure.ssd"))["unread"] == []


def test_a_users_robot_fmu_is_never_copied(fmu_dir: Path, tmp_path: Path) -> None:
    """Only this project's FMUs read resources/start_values: a user's robot keeps its file (and
    its GUID), while the controller of the circle runs its configured copy."""
    import shutil

    robot = Path(shutil.copy(fmu_dir / "WMRPlant.fmu", tmp_path / "UsersRobot.fmu"))
    circle = load_scenario(SCENARIOS / "reference_circle.toml")
    scenario = replace(circle, plant=replace(circle.plant, fmu=robot))
    archive = export_ssp(scenario, fmu_dir, tmp_path / "user.ssp")
    sources = {c.get("name"): c.get("source") for c in read_ssd(archive).iter(_ssd_tag("Component"))}
    assert sources == {"plant": "resources/UsersRobot.fmu",
                       "controller": "resources/MHHinfController_controller.fmu"}
    with zipfile.ZipFile(archive) as zf:
        assert zf.read("resources/UsersRobot.fmu") == robot.read_bytes()


def test_what_ssp_cannot_hold_is_refused(fmu_dir: Path, tmp_path: Path) -> None:
    paper = load_scenario(SCENARIOS / "paper_fig4.toml")
    events = load_scenario(SCENARIOS / "fault_half_torque.toml")
    with pytest.raises(ValueError, match=r"events on plant\.tau1, which a connection feeds"):
        export_ssp(events, fmu_dir, tmp_path / "b.ssp")
    noise = load_scenario(SCENARIOS / "fault_heading_sensor.toml")
    with pytest.raises(ValueError, match=r"on controller\.phi, which a connection feeds"):
        export_ssp(noise, fmu_dir, tmp_path / "n.ssp")
    added = replace(paper, fmus=(FMUSpec("lag", tmp_path / "MotorLag.fmu", STEP),))
    with pytest.raises(ValueError, match=r"adds FMUs of its own \(lag\)"):
        export_ssp(added, fmu_dir, tmp_path / "c.ssp")
    assert not list(tmp_path.glob("*.ssp"))


def test_an_event_on_a_free_input_travels_with_the_signals(fmu_dir: Path, tmp_path: Path) -> None:
    paper = load_scenario(SCENARIOS / "paper_fig4.toml")
    event = EventSpec("plant", "w1", Event(16.0, "scale", 2.0, 17.0))
    archive = export_ssp(replace(paper, events=(event,)), fmu_dir, tmp_path / "e.ssp")
    text = string_starts_of(archive, "plant_w1", tmp_path)
    assert [event_from_definition(d) for d in json.loads(text["events"] or "")] == [event.event]


#: The SSP 1.0 schemas (their README says how to validate with them): $SSP_SCHEMAS, else
#: ../shared/schemas/ssp beside the checkout.
SCHEMAS = Path(os.environ.get("SSP_SCHEMAS") or Path(__file__).resolve().parents[2] / "shared/schemas/ssp")


@pytest.mark.skipif(not (SCHEMAS / "SystemStructureDescription.xsd").is_file(),
                    reason=f"no SSP schemas at {SCHEMAS} (set SSP_SCHEMAS)")
@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig4_dfl_a", "step_disturbance"])
def test_ssd_is_valid_against_the_ssp_schemas(name: str, fmu_dir: Path, tmp_path: Path) -> None:
    from lxml import etree

    schema = etree.XMLSchema(etree.parse(str(SCHEMAS / "SystemStructureDescription.xsd")))
    archive = export_ssp(short_scenario(name), fmu_dir, tmp_path / f"{name}.ssp")
    with zipfile.ZipFile(archive) as zf:
        document = etree.fromstring(zf.read("SystemStructure.ssd"))
    assert schema.validate(document), schema.error_log
    document.find(_ssd_tag("System")).set("version", "1.0")  # an attribute the schema does not allow
    assert not schema.validate(document)


class OMSImportError(Exception):
    """Where OMSimulator's importer stops, with the words it logs."""


_OMS_IDENT = re.compile(r"[a-zA-Z][a-zA-Z0-9_]*")


def omsimulator_import(ssd: bytes) -> dict[str, list[str]]:
    """The components OMSimulator imports from an SSD, by the rules of its importer as read in
    OpenModelica/OMSimulator at v3.0.0-111 (b3cd4589, the version of issue 17; not run here):

    - command line and C API (src/OMSimulatorLib, pugixml, literal ``ssd:``/``ssc:``/``oms:``
      names): Model::importFromSnapshot takes ssd:System, Units, Enumerations, DefaultExperiment
      only; Model::getSystemType gives the root system a type only from its
      ``ssd:Annotations/ssc:Annotation[type=org.openmodelica]/oms:Annotations/
      oms:SimulationInformation`` (a FixedStepMaster or VariableStepMaster makes a co-simulation
      system), otherwise System::NewSystem logs an internal error; ComRef::isValidIdent wants
      names ``[a-zA-Z][a-zA-Z0-9_]*``; SystemWC::setSolverMethod knows oms-ma, oms-mav, oms-mav2;
      a component's type must be application/x-fmu-sharedlibrary or empty; ComponentFMUCS takes
      only ssd:Connectors, ssd:ElementGeometry and ssd:ParameterBindings inside a component;
      Values::importStartValuesHelper reads ssv:Real, Integer and Boolean (a String is logged as
      an error and skipped);
    - Python API (src/OMSimulatorPython/utils.py parseElements): only components whose type is
      written application/x-fmu-sharedlibrary are FMUs; others are skipped without a word.

    Returns {"cli": components, "python": components, "unread": component.parameter of the
    String values the command line skips}. Raises OMSImportError where the command line fails.
    """
    text = ssd.decode()
    root = ET.fromstring(ssd)
    for prefix in ("ssd", "ssc", "ssv", "oms"):  # pugixml matches the literal prefixes
        uri = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "oms": OMS_NS}[prefix]
        if f"xmlns:{prefix}=" in text:
            assert f'xmlns:{prefix}="{uri}"' in text, prefix
    allowed = {_ssd_tag(t) for t in ("System", "Units", "Enumerations", "DefaultExperiment")}
    if any(child.tag not in allowed for child in root):
        raise OMSImportError("wrong xml schema detected")
    system = root.find(_ssd_tag("System"))
    assert system is not None
    for name in (root.get("name", ""), system.get("name", "")):
        if not _OMS_IDENT.fullmatch(name):
            raise OMSImportError(f'"{name}" is not a valid identifier')
    annotation = system.find(f"{_ssd_tag('Annotations')}/{{{SSC_NS}}}Annotation")
    info = None
    if annotation is not None and annotation.get("type") == OMS_ANNOTATION:
        info = annotation.find(f"{{{OMS_NS}}}Annotations/{{{OMS_NS}}}SimulationInformation")
    masters = (f"{{{OMS_NS}}}FixedStepMaster", f"{{{OMS_NS}}}VariableStepMaster")
    master = None if info is None else next((m for m in info if m.tag in masters), None)
    if master is None or not master.get("description"):
        raise OMSImportError(f'[NewSystem] internal error; Unable to add System "{system.get("name")}"')
    if master.get("description") not in ("oms-ma", "oms-mav", "oms-mav2"):
        raise OMSImportError(f"unknown master {master.get('description')!r}")
    cli, python, unread = [], [], []
    component_children = {_ssd_tag(t) for t in ("Connectors", "ElementGeometry", "ParameterBindings")}
    for component in system.iter(_ssd_tag("Component")):
        name, kind = component.get("name", ""), component.get("type")
        if kind not in (None, "", COMPONENT_TYPE) or not _OMS_IDENT.fullmatch(name):
            raise OMSImportError(f"component {name}: type {kind!r}")
        wrong = [child.tag for child in component if child.tag not in component_children]
        if wrong:
            raise OMSImportError(f"component {name}: wrong xml schema detected: {wrong}")
        unread += [f"{name}.{p.get('name')}" for p in component.iter(f"{{{SSV_NS}}}Parameter")
                   if p.find(f"{{{SSV_NS}}}String") is not None]
        cli.append(name)
        if kind == COMPONENT_TYPE:
            python.append(name)
    return {"cli": cli, "python": python, "unread": unread}


def test_omsimulator_importer_logic_loads_every_component(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = short_scenario("paper_fig4")
    with zipfile.ZipFile(export_ssp(scenario, fmu_dir, tmp_path / "p.ssp")) as zf:
        ssd = zf.read("SystemStructure.ssd")
    loaded = omsimulator_import(ssd)
    everything = ["plant", "controller", "plant_w1", "plant_w2"]
    assert loaded["cli"] == loaded["python"] == everything
    # the disturbances' definitions are Strings, which its command line skips (said in the
    # guide): the export bakes them into copies of the sources' FMU, so nothing is skipped
    assert loaded["unread"] == []
    # with the native FMUs the sources are sampled tables: it skips nothing either (the String
    # parameters left are at their FMUs' start values and are not written)
    native = replace(scenario, fmu_kind="native")
    build(export_fmus(native), fmu_dir, log=lambda _m: None)
    with zipfile.ZipFile(export_ssp(native, fmu_dir, tmp_path / "n.ssp")) as zf:
        assert omsimulator_import(zf.read("SystemStructure.ssd"))["unread"] == []
    master = ET.fromstring(ssd).find(f".//{{{OMS_NS}}}FixedStepMaster")
    assert master is not None and float(master.get("stepSize", "nan")) == scenario.step

    # What issue 17 saw with the export before: no component type, no master annotation.
    old = ET.fromstring(ssd)
    for component in old.iter(_ssd_tag("Component")):
        del component.attrib["type"]
    assert omsimulator_import(ET.tostring(old))["python"] == []  # silently empty
    system = old.find(_ssd_tag("System"))
    system.remove(system.find(_ssd_tag("Annotations")))
    with pytest.raises(OMSImportError, match=r"internal error; Unable to add System \"paper_fig4\""):
        omsimulator_import(ET.tostring(old))


def test_ssd_names_its_step_for_libcosim(fmu_dir: Path, tmp_path: Path) -> None:
    """libcosim's SSP parser (ssp_parser.cpp) takes its algorithm from the DefaultExperiment's
    com.opensimulationplatform annotation; the scenario's base step is there."""
    scenario = short_scenario("paper_fig4")
    root = read_ssd(export_ssp(scenario, fmu_dir, tmp_path / "p.ssp"))
    experiment = root.find(_ssd_tag("DefaultExperiment"))
    assert experiment is not None
    annotation = experiment.find(f"{_ssd_tag('Annotations')}/{{{SSC_NS}}}Annotation")
    assert annotation is not None and annotation.get("type") == OSP_ANNOTATION
    algorithm = annotation.find(f"{{{OSP_NS}}}Algorithm/{{{OSP_NS}}}FixedStepAlgorithm")
    assert algorithm is not None and float(algorithm.get("baseStepSize", "nan")) == scenario.step == STEP


def initialisation_loops(archive: Path, tmp_path: Path, declared: bool = True) -> list[list[str]]:
    """The algebraic loops a master finds at initialisation in the exported system: cycles of the
    graph "input → output of the same FMU" (from each FMU's InitialUnknowns; every input where
    none are declared, or everywhere if not ``declared``) plus the SSD's connections."""
    root = read_ssd(archive)
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(tmp_path / "loops")
    edges: dict[str, set[str]] = {}
    for component in root.iter(_ssd_tag("Component")):
        name = component.get("name", "")
        md = read_model_description(str(tmp_path / "loops" / component.get("source", "")))
        inputs = [v.name for v in md.modelVariables if v.causality == "input"]
        for unknown in md.initialUnknowns:
            deps = unknown.dependencies
            listed = inputs if deps is None else [d.name for d in deps if d.causality == "input"]
            sources = listed if declared else inputs
            for i in sources:
                edges.setdefault(f"{name}.{i}", set()).add(f"{name}.{unknown.variable.name}")
    for c in root.iter(_ssd_tag("Connection")):
        start = f"{c.get('startElement')}.{c.get('startConnector')}"
        edges.setdefault(start, set()).add(f"{c.get('endElement')}.{c.get('endConnector')}")
    loops, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                loops.append(path[path.index(nxt):] if nxt in path else [nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    return loops


def test_no_algebraic_loop_at_initialisation(fmu_dir: Path, tmp_path: Path) -> None:
    archive = export_ssp(short_scenario("paper_fig4"), fmu_dir, tmp_path / "p.ssp")
    assert initialisation_loops(archive, tmp_path) == []
    # Without the InitialUnknowns' dependencies (FMI's default: every known) the loop
    # plant.tau → plant.x → controller.x → controller.tau → plant.tau appears, as OMSimulator reported.
    loops = initialisation_loops(archive, tmp_path, declared=False)
    assert any({"plant.x", "controller.x", "controller.tau1", "plant.tau1"} <= set(loop) for loop in loops)


def fmpy_run(scenario: Scenario, fmu_dir: Path) -> dict[str, np.ndarray]:
    """The columns of the fmpy master's run of ``scenario`` (which frees every instance)."""
    recorder = ColumnRecorder(recorded_columns(scenario))
    run_fmu(scenario, fmu_dir, observers=(recorder,))
    return recorder.columns()


@pytest.mark.slow
@pytest.mark.skipif(why_unavailable() is not None, reason=why_unavailable() or "")
def test_paper_scenario_in_ecos_follows_the_fmpy_master(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIOS / "paper_fig4.toml")
    stop = scenario.stop_time
    archive = export_ssp(scenario, fmu_dir, tmp_path / "paper_fig4.ssp")
    logged = {"plant": ["x", "y", "w1", "w2"]}  # Ecos cannot write the sources' JSON into its CSV
    csv = run_ecos(archive, stop, STEP, tmp_path / "ecos", parameter_set=PARAMETER_SET, logged=logged)
    ecos = read_ecos_csv(csv)
    fmpy = fmpy_run(scenario, fmu_dir)  # the paper's run: the controller at its 0.2 s

    n = round(stop / STEP) + 1
    assert len(ecos["time"]) == len(fmpy["time"]) == n
    np.testing.assert_allclose(ecos["time"], fmpy["time"], atol=1e-9)
    for var in ("w1", "w2"):  # the signal sources feed what the master's manipulators give
        a, b = np.asarray(ecos[f"plant::{var}"], dtype=float), fmpy[f"plant.{var}"]
        amplitude = {"w1": 32.04, "w2": 18.50}[var]
        assert np.max(np.abs(b)) > 0.99 * amplitude  # the disturbance acts, 15 s ≤ t ≤ 20 s
        np.testing.assert_allclose(a, b, rtol=0, atol=PRINTED * (1 + 1e-9), err_msg=var)
    for var, bound in AS_IS_BOUND.items():
        a, b = np.asarray(ecos[f"plant::{var}"], dtype=float), fmpy[f"plant.{var}"]
        # Same ξ(0) (the parameter set applied) and the same first step, before the delay tells.
        np.testing.assert_allclose(a[:2], b[:2], atol=1.5e-6, err_msg=var)
        difference = np.max(np.abs(a - b))  # docs/import_guide.md's table
        assert difference < bound, f"{var}: max |Ecos - paper run| = {difference:.3g} m"


def test_export_osp_command_writes_a_structure_or_refuses_in_one_line(
    fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cosim.cli import main

    scenario = SCENARIOS / "paper_fig4.toml"
    out = tmp_path / "osp"
    assert main(["export-osp", str(scenario), "-o", str(out), "--fmu-dir", str(fmu_dir)]) == 0
    root = ET.parse(out / "OspSystemStructure.xml").getroot()
    osp = "{http://opensimulationplatform.com/MSMI/OSPSystemStructure}"
    steps = {s.get("name"): float(s.get("stepSize", "nan")) for s in root.iter(f"{osp}Simulator")}
    assert steps == {"plant": STEP, "controller": STEP, "plant_w1": STEP, "plant_w2": STEP}
    assert float(root.findtext(f"{osp}BaseStepSize", "nan")) == STEP
    held = tmp_path / "held"
    assert main(["export-osp", str(scenario), "-o", str(held), "--fmu-dir", str(fmu_dir),
                 "--controller-step", "0.2"]) == 0
    steps = {s.get("name"): float(s.get("stepSize", "nan")) for s in ET.parse(held / "OspSystemStructure.xml")
             .getroot().iter(f"{osp}Simulator")}
    assert steps["controller"] == 0.2 and steps["plant"] == STEP
    capsys.readouterr()
    assert main(["export-osp", str(scenario), "-o", str(out), "--fmu-dir", str(fmu_dir)]) == 2  # not empty
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "paper_fig4.toml" in err[0] and "is not empty" in err[0]
