"""Every shipped MH-H∞ scenario on the native FMUs equals its run on the pythonfmu FMUs, through
the fmpy master (issue 16, item 4), and the scenario key and CLI option that choose them.

The two runs differ only in the FMUs: WMRPlantNative and MHHinfControllerNative (C, no Python
inside) against WMRPlant and MHHinfController (pythonfmu, the Python controller). They must give
the same status at every row (so at every sampling instant), and the same torques and positions
bitwise where C evaluates the reference in closed form (the eight, the circle), and to within
:data:`TORQUE_TOL` and :data:`POSITION_TOL` where C builds the reference's spline itself
(polyline, waypoints, time-scaled: the spline's coefficients differ from Python's by up to
1.2e-12, fmus/native/controller/README.md). Measured on every shipped scenario: 0 and 0 for the
eight and the circle; at most 4.8e-10 N·m and 1.9e-11 m for the splines. The issue's bound is
1e-6 for both.
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.fmu_build import build
from cosim.results.writer import read_results
from cosim.run import run_scenario
from cosim.scenario.format import ScenarioError, load_scenario, parse_scenario
from cosim.scenario.toml_table import read_toml
from cosim.system import controller_fmu, fmus_needed, plant_fmu
from tests.conftest import SCENARIOS
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

#: |τ_native − τ_pythonfmu| [N·m] and |(x, y)_native − (x, y)_pythonfmu| [m] allowed over a run
#: whose reference C builds as a spline (measured at most 4.8e-10 and 1.9e-11).
TORQUE_TOL = 1e-9
POSITION_TOL = 1e-10
#: The reference kinds C evaluates in closed form: there the runs are the same to the bit.
CLOSED_FORM = ("eight", "circle")

MH_HINF = sorted(p for p in SCENARIOS.glob("*.toml") if load_scenario(p).controller.kind == "mh_hinf")


def test_the_scenario_key_and_the_names_of_the_fmus(tmp_path: Path) -> None:
    path = SCENARIOS / "paper_fig4.toml"
    data = read_toml(path)
    data["scenario"]["fmus"] = "native"
    native = parse_scenario(data, path)
    assert native.fmu_kind == "native" and load_scenario(path).fmu_kind == "pythonfmu"
    assert fmus_needed([native]) == ["WMRPlant", "MHHinfControllerNative", "WMRPlantNative"]
    assert plant_fmu(native, tmp_path).name == "WMRPlantNative.fmu"
    assert controller_fmu(native, tmp_path).name == "MHHinfControllerNative.fmu"
    dfl = dataclasses.replace(load_scenario(SCENARIOS / "paper_fig4_dfl_a.toml"), fmu_kind="native")
    assert controller_fmu(dfl, tmp_path).name == "DFLController.fmu"  # no native twin: as it was
    data["scenario"]["fmus"] = "c"
    with pytest.raises(ScenarioError, match=r"paper_fig4\.toml: scenario\.fmus: expected one of 'pythonfm"):
        parse_scenario(data, path)


def test_fmus_option_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as usage:  # argparse's usage error
        main(["run", str(SCENARIOS / "paper_fig4.toml"), "--fmus", "cpp"])
    assert usage.value.code == 2
    assert "--fmus: expected pythonfmu or native" in capsys.readouterr().err
    assert main(["run", str(SCENARIOS / "paper_fig4.toml"), "--engine", "python", "--fmus", "native"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "python engine runs none" in err[0]


@pytest.mark.slow
@pytest.mark.parametrize("path", MH_HINF, ids=lambda p: p.stem)
def test_native_fmus_equal_the_pythonfmu_fmus(
    path: Path, built_fmus: dict[str, Path], tmp_path: Path
) -> None:
    scenario = load_scenario(path)
    native = dataclasses.replace(scenario, fmu_kind="native")
    fmu_dir = built_fmus["WMRPlant"].parent
    build(fmus_needed([native]), fmu_dir, log=lambda _m: None)  # the twins are up to date: native only
    run_scenario(scenario, tmp_path / "py", "fmu", fmu_dir, False)
    run_scenario(native, tmp_path / "c", "fmu", fmu_dir, False)
    py, c = read_results(tmp_path / "py"), read_results(tmp_path / "c")
    assert np.array_equal(py["controller.status"], c["controller.status"])
    definition = scenario.reference.definition or scenario.reference.plain()
    exact = definition["kind"] in CLOSED_FORM and "time_scale" not in definition
    for name, tol in (("controller.tau1", TORQUE_TOL), ("controller.tau2", TORQUE_TOL),
                      ("plant.x", POSITION_TOL), ("plant.y", POSITION_TOL)):
        gap = float(np.max(np.abs(py[name] - c[name])))
        assert gap == 0.0 if exact else gap <= tol, f"{name}: {gap:.3g}"
