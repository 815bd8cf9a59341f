"""Scenarios exported as SSP and run in OMSimulator's command line: the paper's run, disturbance
included, on the native FMUs with an environment of PATH and HOME alone and on the pythonfmu FMUs
with their host set-up (cosim.export.omsimulator.pythonfmu_environment), and the circle and the
time-scaled waypoints, whose controller needs its reference String (OMSimulator sets none: the
export bakes it into a copy of the FMU, cosim/export/fmu_copy.py). Each follows the fmpy
master's run of the scenario to round-off, and OMSimulator reports no error on the archive.

Skipped, with the reason, where there is no OMSimulator (``$OMSIMULATOR``, or ``OMSimulator`` on
the PATH: CI has none; docs/import_guide.md says how to build it). Measured here with
OMSimulator v3.0.0.post114 (acb56d9), max over the run: the paper's run on either kind
|Δx| 6.3e-8 m, |Δy| 1.44e-7 m, |Δτ| 7.8e-6 N·m (the master adds its steps up, t + h, where ours
counts them, n·h, and the LMI of (31) turns the last-bit differences of the times into these);
the circle 6.1e-12 m, 2.5e-10 N·m; the waypoints 1.5e-12 m, 3.6e-11 N·m.
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.export import omsimulator
from cosim.export.ssp import export_fmus, export_ssp
from cosim.fmu_build import build
from cosim.run import ColumnRecorder
from cosim.scenario.format import load_scenario
from cosim.system import recorded_columns, run_fmu
from tests.fmu_support import built_fmus  # noqa: F401

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
#: max |OMSimulator − fmpy master| of x, y [m] and of the torques [N·m] (measured 1.44e-7, 7.8e-6).
POSITION_BOUND, TORQUE_BOUND = 1e-6, 1e-4

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(omsimulator.why_unavailable() is not None,
                                 reason=omsimulator.why_unavailable() or "")]


#: (scenario, FMU kind): the paper's run on both kinds, and two references given as a String.
RUNS = [("paper_fig4", "native"), ("paper_fig4", "pythonfmu"), ("reference_circle", "native"),
        ("reference_waypoints_scaled", "native")]


@pytest.mark.parametrize(("name", "kind"), RUNS)
def test_omsimulator_runs_the_scenario_as_the_fmpy_master(
    built_fmus: dict[str, Path], tmp_path: Path, name: str, kind: str
) -> None:
    scenario = replace(load_scenario(SCENARIOS / f"{name}.toml"), fmu_kind=kind)
    fmu_dir = built_fmus["WMRPlant"].parent
    build(export_fmus(scenario), fmu_dir, log=lambda _m: None)
    archive = export_ssp(scenario, fmu_dir, tmp_path / f"{name}_{kind}.ssp")
    host = omsimulator.pythonfmu_environment() if kind == "pythonfmu" else None
    result = omsimulator.run_omsimulator(archive, scenario.stop_time, tmp_path / "oms", host)
    got = omsimulator.read_mat(result)
    recorder = ColumnRecorder(recorded_columns(scenario))
    run_fmu(scenario, fmu_dir, observers=(recorder,))
    want = recorder.columns()
    np.testing.assert_allclose(got["time"], want["time"], atol=1e-9)
    name_of = {v: next(k for k in got if k.endswith(f".{v}")) for v in
               ("plant.x", "plant.y", "plant.w1", "plant.w2", "controller.tau1", "controller.tau2")}
    if scenario.disturbances:
        assert np.max(np.abs(got[name_of["plant.w1"]])) > 30.0  # the disturbance reached the robot
        assert np.max(np.abs(got[name_of["plant.w2"]])) > 18.0
    for v, bound in (("plant.x", POSITION_BOUND), ("plant.y", POSITION_BOUND),
                     ("controller.tau1", TORQUE_BOUND), ("controller.tau2", TORQUE_BOUND)):
        gap = float(np.max(np.abs(got[name_of[v]] - want[v])))
        assert gap < bound, f"{v}: {gap:.3g} from the fmpy master"
    for v in ("plant.w1", "plant.w2"):
        np.testing.assert_array_equal(got[name_of[v]], want[v])
