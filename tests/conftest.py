"""Shared fixtures: the paper's scenarios, run once per test session."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cosim.engine import LoopObjects, RunStatistics, build_objects, run_python
from cosim.run import ColumnRecorder
from cosim.scenario.format import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


@dataclass
class Run:
    """A finished in-process run: its scenario, objects, rows and statistics."""

    scenario: Scenario
    objects: LoopObjects
    columns: dict[str, np.ndarray]
    stats: RunStatistics

    def window(self, start: float, stop: float) -> np.ndarray:
        t = self.columns["time"]
        return (t >= start - 1e-9) & (t <= stop + 1e-9)


def run_file(path: Path) -> Run:
    scenario = load_scenario(path)
    objects = build_objects(scenario)
    recorder = ColumnRecorder()
    stats = run_python(scenario, observers=(recorder,), objects=objects)
    return Run(scenario, objects, recorder.columns(), stats)


@pytest.fixture(scope="session")
def paper_run() -> Run:
    """scenarios/paper_fig4.toml, the MH-H∞ controller of Section IV."""
    return run_file(SCENARIOS / "paper_fig4.toml")


@pytest.fixture(scope="session", params=["a", "b", "c"])
def dfl_run(request: pytest.FixtureRequest) -> Run:
    """scenarios/paper_fig4_dfl_{a,b,c}.toml, the comparison of Fig. 4(b)."""
    return run_file(SCENARIOS / f"paper_fig4_dfl_{request.param}.toml")


_EXIT_STATUS: list[int] = []


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT_STATUS.append(int(exitstatus))


def pytest_unconfigure(config: pytest.Config) -> None:
    """After the report: end without interpreter finalisation if FMUs were loaded in-process.

    pythonfmu 0.7's library destructors run after Python has finalised and abort about 1 % of
    processes that loaded MHHinfController many times (README, "Known problems"); the test
    session's own exit status is kept.
    """
    if _EXIT_STATUS and "fmpy.fmi2" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS[-1])
