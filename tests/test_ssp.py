"""The SSP export of a scenario (cosim/ssp.py): its SystemStructure.ssd against the FMUs, and
the exported paper loop run in a third-party SSP tool, the Ecos command-line simulator.

The Ecos test is skipped, with the reason, only where Ecos cannot run here (as in
tests/test_ecos.py). Ecos has one step for the whole system, so the controller is stepped
every 0.01 s there (its feedback acts every 0.01 s; the LMI is still solved at each 0.2 s
instant), and it is compared with the fmpy master running the same scenario with the
controller's step 0.01 s. Ecos' master is Jacobi-style: it reads every output after all
doSteps and before setting the inputs, so the plant applies the torque computed from the
measurement one step (0.01 s) old, where the fmpy master (Gauss-Seidel, the controller's
direct feedthrough used) applies the torque of the current measurement. That one-step delay
makes the trajectories part by a few millimetres over 10 s (measured: x 2.36 mm, y 3.15 mm);
Ecos' 6 printed decimals add at most 5e-7 m.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.ecos import SSD_NS, SSV_NS, read_ecos_csv, run_ecos, why_unavailable
from cosim.run import ColumnRecorder
from cosim.scenario import Scenario, load_scenario
from cosim.ssp import PARAMETER_SET, export_ssp
from cosim.system import recorded_columns, run_fmu
from cosim.wiring import FMUSpec
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
STOP = 10.0  # s
STEP = 0.01  # s, Ecos' one step for plant and controller
#: Max |Ecos − fmpy| of the plant's x and y [m] over 10 s (measured 2.36e-3 and 3.15e-3).
BOUND = {"x": 3.0e-3, "y": 4.0e-3}




@pytest.fixture(scope="session")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:  # noqa: F811
    """The folder of the project's FMUs, built once per session (tests/fmu_support.py)."""
    return next(iter(built_fmus.values())).parent


def loop_scenario(name: str) -> Scenario:
    """scenarios/<name>.toml without its disturbances, for 10 s."""
    return replace(load_scenario(SCENARIOS / f"{name}.toml"), disturbances=(), stop_time=STOP)


def _ssd_tag(tag: str) -> str:
    return f"{{{SSD_NS}}}{tag}"


def read_ssd(archive: Path) -> ET.Element:
    """The root of the archive's SystemStructure.ssd (parsing fails on malformed XML)."""
    with zipfile.ZipFile(archive) as zf:
        return ET.fromstring(zf.read("SystemStructure.ssd"))


@pytest.mark.parametrize("name", ["paper_fig4", "paper_fig4_dfl_a"])
def test_ssd_matches_the_fmus(name: str, fmu_dir: Path, tmp_path: Path) -> None:
    scenario = loop_scenario(name)
    archive = export_ssp(scenario, fmu_dir, tmp_path / f"{name}.ssp")
    root = read_ssd(archive)
    assert root.get("version") == "1.0"
    experiment = root.find(_ssd_tag("DefaultExperiment"))
    assert experiment is not None
    assert float(experiment.get("startTime", "nan")) == 0.0
    assert float(experiment.get("stopTime", "nan")) == STOP

    components = {c.get("name"): c for c in root.iter(_ssd_tag("Component"))}
    assert set(components) == {"plant", "controller"}
    connectors: dict[str, dict[str, str]] = {}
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
        names = [p.get("name", "") for p in sets[0].iter(f"{{{SSV_NS}}}Parameter")]
        assert names, comp_name
        for var in names:
            assert causality.get(var) == "parameter", f"{comp_name}.{var}"
    assert {"x0", "y0", "phi0", "v0", "omega0"} <= set(
        p.get("name") for p in components["plant"].iter(f"{{{SSV_NS}}}Parameter")
    )

    connections = list(root.iter(_ssd_tag("Connection")))
    assert len(connections) == len(scenario.links) == 7
    for c in connections:
        start, end = c.get("startElement", ""), c.get("endElement", "")
        assert connectors[start][c.get("startConnector", "")] == "output"
        assert connectors[end][c.get("endConnector", "")] == "input"


def test_scenarios_beyond_the_loop_are_refused(fmu_dir: Path, tmp_path: Path) -> None:
    paper = load_scenario(SCENARIOS / "paper_fig4.toml")
    with pytest.raises(ValueError, match=r"disturbances .*no signal sources"):
        export_ssp(paper, fmu_dir, tmp_path / "a.ssp")
    events = replace(load_scenario(SCENARIOS / "fault_half_torque.toml"), disturbances=())
    with pytest.raises(ValueError, match=r"events .*plant\.tau1"):
        export_ssp(events, fmu_dir, tmp_path / "b.ssp")
    added = replace(paper, disturbances=(), fmus=(FMUSpec("lag", tmp_path / "MotorLag.fmu", STEP),))
    with pytest.raises(ValueError, match=r"adds FMUs of its own \(lag\)"):
        export_ssp(added, fmu_dir, tmp_path / "c.ssp")
    assert not list(tmp_path.glob("*.ssp"))


def fmpy_run(scenario: Scenario, fmu_dir: Path) -> dict[str, np.ndarray]:
    """The columns of the fmpy master's run of ``scenario`` (which frees every instance)."""
    recorder = ColumnRecorder(recorded_columns(scenario))
    run_fmu(scenario, fmu_dir, observers=(recorder,))
    return recorder.columns()


@pytest.mark.skipif(why_unavailable() is not None, reason=why_unavailable() or "")
def test_paper_loop_in_ecos_follows_the_fmpy_master(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = loop_scenario("paper_fig4")
    archive = export_ssp(scenario, fmu_dir, tmp_path / "paper_loop.ssp")
    ecos = read_ecos_csv(run_ecos(archive, STOP, STEP, tmp_path / "ecos", parameter_set=PARAMETER_SET))
    fmpy = fmpy_run(replace(scenario, controller=replace(scenario.controller, step=STEP)), fmu_dir)

    n = round(STOP / STEP) + 1
    assert len(ecos["time"]) == len(fmpy["time"]) == n
    np.testing.assert_allclose(ecos["time"], fmpy["time"], atol=1e-9)
    for var, bound in BOUND.items():
        a, b = np.asarray(ecos[f"plant::{var}"], dtype=float), fmpy[f"plant.{var}"]
        # Same ξ(0) (the parameter set applied) and the same first step, before the delay tells.
        np.testing.assert_allclose(a[:2], b[:2], atol=1.5e-6, err_msg=var)
        difference = np.max(np.abs(a - b))
        assert difference < bound, f"{var}: max |Ecos - fmpy| = {difference:.3g} m"
