"""Two engines, one answer: the FMU co-simulation equals the in-process Python engine."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.engine import run_python
from cosim.run import ColumnRecorder
from cosim.scenario.format import load_scenario
from cosim.system import run_fmu
from tests.conftest import SCENARIOS
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

#: Columns that are not results: wall-clock time.
TIMING = {"controller.solve_time"}


def columns(scenario_file: Path, fmu_dir: Path | None) -> dict[str, np.ndarray]:
    scenario = load_scenario(scenario_file)
    recorder = ColumnRecorder()
    if fmu_dir is None:
        run_python(scenario, observers=(recorder,))
    else:
        run_fmu(scenario, fmu_dir, observers=(recorder,))
    return recorder.columns()


@pytest.mark.slow
@pytest.mark.parametrize("scenario_file", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_fmu_engine_equals_python_engine(scenario_file: Path, built_fmus: dict[str, Path]) -> None:  # noqa: F811
    fmu_dir = next(iter(built_fmus.values())).parent
    fmu, py = columns(scenario_file, fmu_dir), columns(scenario_file, None)
    assert list(fmu) == list(py)
    kind = load_scenario(scenario_file).controller.kind
    for name in fmu:
        if name in TIMING:
            continue
        if kind == "mh_hinf":
            # sampling instants are evaluated at k·Ts in both engines: identical to the bit
            assert np.array_equal(fmu[name], py[name], equal_nan=True), name
        else:
            # the DFL integrates η over time differences that differ by round-off between the
            # FMU's accumulated clock and the engine's n·h
            assert np.allclose(fmu[name], py[name], rtol=0, atol=1e-9, equal_nan=True), name
    solved = fmu["controller.solve_time"] > 0
    assert np.array_equal(solved, py["controller.solve_time"] > 0)


TUNED = """
[scenario]
name = "tuned"
stop_time = 3.0
[plant.initial_state]
value = [0.0, -1.0, 0.3141592653589793, 0.6, 0.4]
[controller]
kind = "mh_hinf"
[[event]]
time = 0.0
target = "plant.tau_max"
action = "scale"
value = 0.5
[[event]]
time = 1.5
target = "plant.m"
action = "override"
value = 104.0
"""


def test_events_on_tunable_robot_parameters(tmp_path: Path, built_fmus: dict[str, Path]) -> None:  # noqa: F811
    """A weak motor (tau_max halved) and a payload (30 % more mass at 1.5 s), not told to the
    controller: the robot saturates at 2 N·m, and both engines agree to the bit."""
    path = tmp_path / "tuned.toml"
    path.write_text(TUNED)
    fmu = columns(path, next(iter(built_fmus.values())).parent)
    py = columns(path, None)
    for name in fmu:
        if name not in TIMING:
            assert np.array_equal(fmu[name], py[name], equal_nan=True), name
    applied = np.abs(np.column_stack((fmu["plant.tau1_applied"], fmu["plant.tau2_applied"])))
    commanded = np.abs(np.column_stack((fmu["controller.tau1"], fmu["controller.tau2"])))
    assert applied.max() == 2.0 and commanded.max() > 2.0
    path.write_text(TUNED.replace("value = 104.0", "value = 80.0"))
    same_mass = columns(path, None)
    late = fmu["time"] > 1.6
    assert not np.allclose(fmu["plant.v"][late], same_mass["plant.v"][late])
    assert np.array_equal(
        fmu["plant.v"][~late & (fmu["time"] <= 1.5)], same_mass["plant.v"][~late & (same_mass["time"] <= 1.5)]
    )
