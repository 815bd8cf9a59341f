"""The exports in libcosim (libcosimpy 0.0.6, libcosim 0.11.2): the SSP archive runs without a
step size of the caller's, the OSP system structure runs as the SSP does, libcosim's order of
calls is the Jacobi one we say it is (an fmpy replay of that order gives its trajectory), a
failed load is an error of the caller and never its crash, and the paper's run follows the fmpy
master within the bounds that docs/import_guide.md quotes.

libcosim always runs in a child process (cosim.export.libcosim.run_libcosim). Skipped, with the
reason, where libcosimpy is not installed.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import replace
from pathlib import Path
from unittest.mock import patch

import numpy as np
import pytest

from cosim.engine import initial_state, make_reference
from cosim.export.libcosim import LibcosimError, run_libcosim, why_unavailable
from cosim.export.osp import export_osp, simulator_steps
from cosim.export.ssp import export_fmus, export_ssp
from cosim.fmu_build import build
from cosim.run import ColumnRecorder
from cosim.scenario.format import Scenario, load_scenario
from cosim.system import controller_parameters, plant_parameters, recorded_columns, run_fmu
from tests.fmu_support import OK, STATE, Slave, built_fmus  # noqa: F401 - the session fixture

pytestmark = pytest.mark.skipif(why_unavailable() is not None, reason=why_unavailable() or "")

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SHORT = 1.0  # s, the fast tests' runs
#: docs/import_guide.md's bounds on max |libcosim − fmpy master| of x and y over the paper's 50 s
#: [m]: the exports as they are (every FMU at the base step 0.01 s, the controller with
#: sample_hold = 1) against ``wmr-cosim run scenarios/paper_fig4.toml`` (controller step 0.2 s).
#: Measured: without the disturbance 0.32e-3 (x) and 0.40e-3 (y), the issue's target being 5e-3;
#: with it 0.38e-3 and 0.41e-3. What remains is the first base step after each sampling instant,
#: whose torque libcosim's Jacobi order takes from the measurement one base step old.
DEFAULT_RUN_BOUND = {"nodist": 0.5e-3, "dist": 0.5e-3}
#: The same bound for scenarios/reference_circle.toml's first 10 s, either kind of FMU
#: (measured 0.21e-3 in x, 0.24e-3 in y).
CIRCLE_BOUND = 0.5e-3
#: The OSP structure with the scenario's controller step (0.2 s) in libcosim's Jacobi master,
#: against the fmpy master: at least this far apart in x [m] (measured 0.283).
STALE_CONTROLLER_FLOOR = 0.25


@pytest.fixture(scope="session")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:  # noqa: F811
    return next(iter(built_fmus.values())).parent


def paper(stop: float | None = None, disturbed: bool = True) -> Scenario:
    scenario = load_scenario(SCENARIOS / "paper_fig4.toml")
    if not disturbed:
        scenario = replace(scenario, disturbances=())
    return scenario if stop is None else replace(scenario, stop_time=stop)


def fmpy_run(
    scenario: Scenario, fmu_dir: Path, controller_step: float, hold: bool = False
) -> dict[str, np.ndarray]:
    """The fmpy master's run of ``scenario`` with the controller at ``controller_step`` [s] (and
    with ``sample_hold`` = 1 where ``hold``)."""
    scenario = replace(scenario, controller=replace(scenario.controller, step=controller_step))
    recorder = ColumnRecorder(recorded_columns(scenario))
    if hold:
        held = {**controller_parameters(scenario), "sample_hold": 1}
        with patch("cosim.system.controller_parameters", lambda _s: held):
            run_fmu(scenario, fmu_dir, observers=(recorder,))
    else:
        run_fmu(scenario, fmu_dir, observers=(recorder,))
    return recorder.columns()


def largest_gap(lc: dict[str, np.ndarray], fm: dict[str, np.ndarray]) -> dict[str, float]:
    """max |libcosim − fmpy| of x and y; libcosim's rows are t = h, 2h, …, fmpy's t = 0, h, …"""
    np.testing.assert_allclose(lc["time"], fm["time"][1:], atol=1e-9)
    return {v: float(np.max(np.abs(lc[f"plant.{v}"] - fm[f"plant.{v}"][1:]))) for v in ("x", "y")}


def jacobi_replay(scenario: Scenario, fmu_dir: Path) -> np.ndarray:
    """x, y at t = h, 2h, … of the robot and controller FMUs stepped as libcosim's fixed-step
    algorithm steps them, every FMU at h (no disturbance): outputs read after all steps, then
    copied to the inputs, which act from the next step on; at the start, the outputs of
    initialisation are copied once."""
    h = scenario.step
    xi0 = initial_state(scenario, make_reference(scenario.reference, scenario.controller.model))
    rows = []
    with Slave(fmu_dir / "WMRPlant.fmu", "plant") as p, Slave(fmu_dir / "MHHinfController.fmu", "ctl") as c:
        p.initialize(values=plant_parameters(scenario, xi0))
        tuning = controller_parameters(scenario)
        c.initialize(values={**{k: v for k, v in tuning.items() if isinstance(v, float)}, "sample_hold": 1})
        c.set({s: p.get(s) for s in STATE})
        p.set({"tau1": c.get("tau1"), "tau2": c.get("tau2")})
        for n in range(round(scenario.stop_time / h)):
            assert p.do_step(n * h, h) == OK and c.do_step(n * h, h) == OK
            state, torque = {s: p.get(s) for s in STATE}, {j: c.get(j) for j in ("tau1", "tau2")}
            c.set(state)
            p.set(torque)
            rows.append((state["x"], state["y"]))
    return np.array(rows)


@pytest.mark.slow
def test_the_ssp_runs_without_a_step_of_its_own_in_libcosims_order(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = paper(SHORT, disturbed=False)
    archive = export_ssp(scenario, fmu_dir, tmp_path / "p.ssp")
    lc = run_libcosim(archive, SHORT, {"plant": ["x", "y"]})  # its step: the SSP's annotation
    assert len(lc["time"]) == round(SHORT / scenario.step)
    np.testing.assert_allclose(lc["time"], scenario.step * np.arange(1, len(lc["time"]) + 1), atol=1e-9)
    replay = jacobi_replay(scenario, fmu_dir)
    np.testing.assert_allclose(lc["plant.x"], replay[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(lc["plant.y"], replay[:, 1], rtol=0, atol=1e-9)
    # ... which is not the fmpy master's order: after a sampling instant, the torque is a step late.
    fm = fmpy_run(scenario, fmu_dir, scenario.step, hold=True)
    assert abs(lc["plant.x"][0] - fm["plant.x"][1]) < 1e-9
    assert largest_gap(lc, fm)["x"] > 1e-6


def test_with_sample_hold_the_fmpy_master_at_any_controller_step_gives_the_paper_loop(fmu_dir: Path) -> None:
    """sample_hold = 1 holds each sampling instant's torque: the controller stepped at 0.01 s
    gives, bitwise, the run of the controller stepped at Ts = 0.2 s; without the hold it does not."""
    scenario = paper(SHORT)
    paper_loop = fmpy_run(scenario, fmu_dir, 0.2)
    held = fmpy_run(scenario, fmu_dir, scenario.step, hold=True)
    for name in ("plant.x", "plant.y", "controller.tau1", "controller.tau2", "controller.status"):
        np.testing.assert_array_equal(held[name], paper_loop[name], err_msg=name)
    fed_through = fmpy_run(scenario, fmu_dir, scenario.step)
    assert np.max(np.abs(fed_through["plant.x"] - paper_loop["plant.x"])) > 1e-6


@pytest.mark.slow
def test_the_osp_structure_runs_as_the_ssp(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = paper(SHORT)
    structure = export_osp(scenario, fmu_dir, tmp_path / "osp")
    assert sorted(p.name for p in structure.parent.iterdir()) == [
        "MHHinfController.fmu", "OspSystemStructure.xml", "SignalSource.fmu", "WMRPlant.fmu"]
    observed = {"plant": ["x", "y", "w1"], "controller": ["tau1", "gamma"]}
    osp = run_libcosim(structure, SHORT, observed)
    ssp = run_libcosim(export_ssp(scenario, fmu_dir, tmp_path / "p.ssp"), SHORT, observed)
    assert osp.keys() == ssp.keys()
    for name in osp:
        np.testing.assert_array_equal(osp[name], ssp[name], err_msg=name)
    assert np.all(np.isfinite(osp["controller.gamma"]))


def test_osp_steps_are_whole_multiples_of_the_base_step(fmu_dir: Path, tmp_path: Path) -> None:
    scenario = paper()
    assert simulator_steps(scenario) == {"plant": 0.01, "controller": 0.01}
    assert simulator_steps(scenario, 0.2) == {"plant": 0.01, "controller": 0.2}
    with pytest.raises(ValueError, match=r"controller_step = 0\.015 s is not a whole multiple of the base"):
        export_osp(scenario, fmu_dir, tmp_path / "osp", controller_step=0.015)
    assert not (tmp_path / "osp").exists()


def test_a_failed_load_is_an_error_not_a_crash(fmu_dir: Path, tmp_path: Path) -> None:
    archive = export_ssp(paper(SHORT), fmu_dir, tmp_path / "p.ssp")
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(archive) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "resources/WMRPlant.fmu":  # its modelDescription.xml, no binary
                buffer = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as fmu, zipfile.ZipFile(buffer, "w") as stripped:
                    stripped.writestr("modelDescription.xml", fmu.read("modelDescription.xml"))
                data = buffer.getvalue()
            dst.writestr(item, data)
    with pytest.raises(LibcosimError, match=r"could not run broken\.ssp .*dynamic library"):
        run_libcosim(broken, SHORT, {"plant": ["x"]})
    with pytest.raises(LibcosimError, match=r"has no instance 'robot'"):
        run_libcosim(archive, SHORT, {"robot": ["x"]})


@pytest.mark.slow
@pytest.mark.parametrize("case", ["nodist", "dist"])
def test_the_paper_run_in_libcosim_follows_the_fmpy_master(case: str, fmu_dir: Path, tmp_path: Path) -> None:
    scenario = paper(disturbed=case == "dist")
    observed = {"plant": ["x", "y"]}
    runs = {
        "ssp": run_libcosim(export_ssp(scenario, fmu_dir, tmp_path / "p.ssp"), scenario.stop_time, observed),
        "osp": run_libcosim(export_osp(scenario, fmu_dir, tmp_path / "osp"), scenario.stop_time, observed),
    }
    as_is = fmpy_run(scenario, fmu_dir, 0.2)
    for name, lc in runs.items():
        for var, gap in largest_gap(lc, as_is).items():
            assert gap < DEFAULT_RUN_BOUND[case], f"{name} {var}: {gap:.3g} m from the paper's fmpy run"
    if case == "nodist":  # the scenario's controller step in a Jacobi master: the stale torque
        stale = export_osp(scenario, fmu_dir, tmp_path / "osp_0.2", controller_step=0.2)
        gap = largest_gap(run_libcosim(stale, scenario.stop_time, observed), as_is)["x"]
        assert gap > STALE_CONTROLLER_FLOOR, f"controller at 0.2 s in libcosim: x only {gap:.3g} m away"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_a_reference_given_as_a_string_reaches_libcosim_from_the_ssp_and_the_osp(
    kind: str, fmu_dir: Path, tmp_path: Path
) -> None:
    """The circle's controller needs its reference String: the SSP carries it as the start of a
    copy of the controller FMU (cosim/export/fmu_copy.py), the OSP structure as an InitialValue.
    libcosim runs both to the same numbers, within the paper run's bound of the fmpy master."""
    scenario = replace(load_scenario(SCENARIOS / "reference_circle.toml"), stop_time=10.0, fmu_kind=kind)
    build(export_fmus(scenario), fmu_dir, log=lambda _m: None)
    observed = {"plant": ["x", "y"], "controller": ["tau1", "tau2"]}
    ssp = run_libcosim(export_ssp(scenario, fmu_dir, tmp_path / "c.ssp"), scenario.stop_time, observed)
    osp = run_libcosim(export_osp(scenario, fmu_dir, tmp_path / "osp"), scenario.stop_time, observed)
    for name in ssp:
        np.testing.assert_array_equal(ssp[name], osp[name], err_msg=name)
    for var, gap in largest_gap(ssp, fmpy_run(scenario, fmu_dir, 0.2)).items():
        assert gap < CIRCLE_BOUND, f"{var}: {gap:.3g} m from the fmpy master"


@pytest.mark.slow
def test_the_native_osp_structure_carries_the_disturbance_as_the_native_ssp(
    fmu_dir: Path, tmp_path: Path
) -> None:
    """With the native FMUs both exports run one SampledSignalNative FMU whose table is the
    master's values of w1, w2: past the disturbance's start (15 s) libcosim gets them bitwise
    from either, and both run to the same numbers."""
    scenario = replace(paper(16.0), fmu_kind="native")
    build(export_fmus(scenario), fmu_dir, log=lambda _m: None)
    structure = export_osp(scenario, fmu_dir, tmp_path / "osp")
    assert sorted(p.name for p in structure.parent.iterdir()) == [
        "MHHinfControllerNative.fmu", "OspSystemStructure.xml", "SampledSignalNative.fmu",
        "WMRPlantNative.fmu"]
    observed = {"plant": ["x", "y", "w1", "w2"], "controller": ["tau1"]}
    osp = run_libcosim(structure, scenario.stop_time, observed)
    ssp = run_libcosim(export_ssp(scenario, fmu_dir, tmp_path / "n.ssp"), scenario.stop_time, observed)
    for name in osp:
        np.testing.assert_array_equal(osp[name], ssp[name], err_msg=name)
    master = fmpy_run(scenario, fmu_dir, 0.2)
    for w in ("w1", "w2"):  # libcosim's row n, t = (n + 1) h, shows the input its step used: w(n h)
        np.testing.assert_array_equal(osp[f"plant.{w}"], master[f"plant.{w}"][:-1], err_msg=w)
    assert np.max(np.abs(osp["plant.w1"])) > 5.0  # the disturbance is on
