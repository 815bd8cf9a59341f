"""`pytest scenarios/`: run every shipped scenario and check its ``[expect]`` table.

A failure names the scenario, the metric, its value and its bound. Scenarios of the built-in
loop run on the Python engine (the FMU engine gives the same results.csv; tests/test_engines.py
checks that); a scenario that adds FMUs runs on the FMU engine.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cosim.fmu_build import build
from cosim.run import run_scenario
from cosim.scenario.expect import check
from cosim.scenario.format import load_scenario
from cosim.system import fmus_needed

HERE = Path(__file__).resolve().parent
SCENARIOS = sorted(HERE.glob("*.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_scenario_meets_its_expectations(path: Path, tmp_path: Path) -> None:
    scenario = load_scenario(path)
    if not scenario.expectations:
        pytest.skip(f"{path.name} has no [expect] table")
    fmu_dir = None
    engine = "fmu" if scenario.fmus else "python"
    if engine == "fmu":
        fmu_dir = tmp_path / "fmus"
        build(fmus_needed([scenario]), fmu_dir, log=lambda _m: None)
    metrics = run_scenario(scenario, tmp_path / "out", engine, fmu_dir, figures=False)
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["complete"] is True
    failures = check(metrics, scenario.expectations)
    assert not failures, f"{path.name}: " + "; ".join(failures)
