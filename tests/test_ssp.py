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
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.export.ecos import SSD_NS, SSV_NS, read_ecos_csv, run_ecos, why_unavailable
from cosim.export.ssp import PARAMETER_SET, export_ssp
from cosim.master.manipulators import Event, event_from_definition
from cosim.master.signals import signal_definition, signal_from_definition
from cosim.run import ColumnRecorder
from cosim.scenario.format import Scenario, load_scenario
from cosim.scenario.wiring import EventSpec, FMUSpec
from cosim.system import recorded_columns, run_fmu
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
STOP = 10.0  # s, the SSD tests' runs
STEP = 0.01  # s, Ecos' one step for plant and controller
#: Max |Ecos − fmpy| of the plant's x and y [m] over the paper's 50 s (measured 3.47e-3, 3.15e-3).
BOUND = {"x": 4.0e-3, "y": 4.0e-3}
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
        assert values[comp_name], comp_name
    assert {"x0", "y0", "phi0", "v0", "omega0"} <= set(values["plant"])

    # Each source carries the scenario's signals on its input, read back as equal signals.
    for source in ("plant_w1", "plant_w2"):
        assert components[source].get("source") == "resources/SignalSource.fmu"
        expected = [d.signal for d in scenario.disturbances if d.input == source.split("_")[1]]
        carried = [signal_from_definition(d) for d in json.loads(values[source]["signals"])]
        assert carried == expected or _same_tables(carried, expected), source
        assert json.loads(values[source]["events"]) == []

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
    text = {
        p.get("name"): next(iter(p)).get("value")
        for c in read_ssd(archive).iter(_ssd_tag("Component"))
        if c.get("name") == "plant_w1"
        for p in c.iter(f"{{{SSV_NS}}}Parameter")
    }
    assert [event_from_definition(d) for d in json.loads(text["events"] or "")] == [event.event]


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
    fmpy = fmpy_run(replace(scenario, controller=replace(scenario.controller, step=STEP)), fmu_dir)

    n = round(stop / STEP) + 1
    assert len(ecos["time"]) == len(fmpy["time"]) == n
    np.testing.assert_allclose(ecos["time"], fmpy["time"], atol=1e-9)
    for var in ("w1", "w2"):  # the signal sources feed what the master's manipulators give
        a, b = np.asarray(ecos[f"plant::{var}"], dtype=float), fmpy[f"plant.{var}"]
        amplitude = {"w1": 32.04, "w2": 18.50}[var]
        assert np.max(np.abs(b)) > 0.99 * amplitude  # the disturbance acts, 15 s ≤ t ≤ 20 s
        np.testing.assert_allclose(a, b, rtol=0, atol=PRINTED * (1 + 1e-9), err_msg=var)
    for var, bound in BOUND.items():
        a, b = np.asarray(ecos[f"plant::{var}"], dtype=float), fmpy[f"plant.{var}"]
        # Same ξ(0) (the parameter set applied) and the same first step, before the delay tells.
        np.testing.assert_allclose(a[:2], b[:2], atol=1.5e-6, err_msg=var)
        difference = np.max(np.abs(a - b))
        assert difference < bound, f"{var}: max |Ecos - fmpy| = {difference:.3g} m"
