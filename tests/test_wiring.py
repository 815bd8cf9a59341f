"""Scenario wiring: added FMUs, connections, events and signals on any input, load checks, a failing FMU.

The test FMUs (``tests/fmus/MotorLag.py``, ``tests/fmus/FailAt.py``) are built once per session with
pythonfmu; the project's FMUs come from the ``built_fmus`` session fixture. Every scenario is the
paper's Section IV case (``scenarios/paper_fig4.toml`` without its disturbances and metric windows,
which lie beyond the short stop times used here) plus the wiring under test.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pythonfmu import FmuBuilder

from cosim.cli import main
from cosim.engine import run_python
from cosim.master.signals import GaussianNoise, Pulse, Ramp, Step, TableSignal, WindowedSine
from cosim.results.writer import COLUMNS, read_results
from cosim.run import run_scenario
from cosim.scenario.format import ScenarioError, load_scenario
from tests.conftest import ROOT, SCENARIOS
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

FMU_SOURCES = ROOT / "tests" / "fmus"
H = 0.01  # the paper's base step [s]
CONTROLLER_EVERY = 20  # its controller steps every 0.2 s = 20 base steps
TIMING = {"controller.solve_time"}  # wall-clock time, not a result
ENGINES = ("python", "fmu")


# -- scenarios ------------------------------------------------------------------------------------


def paper_base(name: str, stop_time: float) -> str:
    """paper_fig4.toml up to its first [[disturbance]], renamed and shortened to ``stop_time``."""
    text = (SCENARIOS / "paper_fig4.toml").read_text(encoding="utf-8").split("[[disturbance]]")[0]
    text, renamed = re.subn(r'(?m)^name = "paper_fig4"', f'name = "{name}"', text, count=1)
    text, stopped = re.subn(r"(?m)^stop_time = [0-9.]+", f"stop_time = {stop_time!r}", text, count=1)
    assert renamed == stopped == 1, "paper_fig4.toml changed its layout"
    return text


def write_scenario(folder: Path, name: str, stop_time: float, wiring: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(paper_base(name, stop_time) + wiring, encoding="utf-8")
    return path


def toml_str(value: object) -> str:
    """A TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(str(value))


def added_fmu(name: str, path: Path, step: float | None = None, **parameters: float) -> str:
    lines = ["", "[[fmu]]", f"name = {toml_str(name)}", f"path = {toml_str(path)}"]
    if step is not None:
        lines.append(f"step = {step!r}")
    if parameters:
        lines.append("[fmu.parameters]")
        lines += [f"{key} = {value!r}" for key, value in parameters.items()]
    return "\n".join(lines) + "\n"


def connection(source: str, target: str) -> str:
    return f'\n[[connection]]\nfrom = "{source}"\nto = "{target}"\n'


def event(
    target: str, time: float, action: str, value: float | None = None, until: float | None = None
) -> str:
    lines = ["", "[[event]]", f'target = "{target}"', f"time = {time!r}", f'action = "{action}"']
    if value is not None:
        lines.append(f"value = {value!r}")
    if until is not None:
        lines.append(f"until = {until!r}")
    return "\n".join(lines) + "\n"


def signal(target: str, kind: str, **keys: object) -> str:
    lines = ["", "[[disturbance]]", f'target = "{target}"', f'kind = "{kind}"']
    lines += [f"{k} = {toml_str(v) if isinstance(v, str) else repr(v)}" for k, v in keys.items()]
    return "\n".join(lines) + "\n"


def run(path: Path, engine: str, fmu_dir: Path, out: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Run the scenario file with ``engine``; results.csv read back, and metrics.json."""
    run_scenario(load_scenario(path), out, engine, fmu_dir, figures=False)
    return read_results(out), json.loads((out / "metrics.json").read_text(encoding="utf-8"))


def at_controller_points(columns: dict[str, np.ndarray]) -> np.ndarray:
    """Mask of the rows at the controller's communication points (every 0.2 s)."""
    n = np.rint(columns["time"] / H).astype(int)
    return n % CONTROLLER_EVERY == 0


def assert_same_results(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Equal results.csv: the same columns, every value to the bit (MH-H∞), except the timing."""
    assert list(a) == list(b)
    for name in a:
        if name not in TIMING:
            assert np.array_equal(a[name], b[name], equal_nan=True), name


# -- fixtures -------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def test_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """tests/fmus/MotorLag.py and FailAt.py built into a temporary folder: {name: path}."""
    out = tmp_path_factory.mktemp("test_fmus")
    names = ("MotorLag", "FailAt")
    return {name: Path(FmuBuilder.build_FMU(FMU_SOURCES / f"{name}.py", dest=out)) for name in names}


@pytest.fixture(scope="session")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:  # noqa: F811
    return next(iter(built_fmus.values())).parent


LAG_T = 0.2  # s, the motor's time constant in the scenario (its default is 0.05)

LAG_WIRING = "".join(
    [
        connection("controller.tau1", "motor.u1"),
        connection("controller.tau2", "motor.u2"),
        connection("motor.y1", "plant.tau1"),
        connection("motor.y2", "plant.tau2"),
    ]
)


@pytest.fixture(scope="module")
def lag(tmp_path_factory: pytest.TempPathFactory, test_fmus: dict[str, Path], fmu_dir: Path) -> dict:
    """The 10 s paper case with a MotorLag between controller and plant (fmu engine), and without."""
    folder = tmp_path_factory.mktemp("lag")
    wiring = added_fmu("motor", test_fmus["MotorLag"], step=0.01, T=LAG_T) + LAG_WIRING
    path = write_scenario(folder, "lag", 10.0, wiring)
    columns, metrics = run(path, "fmu", fmu_dir, folder / "out")
    baseline_path = write_scenario(folder, "no_lag", 10.0)
    baseline, _ = run(baseline_path, "python", fmu_dir, folder / "out_no_lag")
    return {"path": path, "columns": columns, "metrics": metrics, "baseline": baseline, "folder": folder}


# -- 1. an added FMU between controller and plant --------------------------------------------------


def test_added_fmu_run_completes_with_its_columns(lag: dict) -> None:
    cols, metrics = lag["columns"], lag["metrics"]
    assert metrics["complete"] is True and metrics["engine"] == "fmu"
    added = ["motor.u1", "motor.u2", "motor.y1", "motor.y2"]  # the FMU's inputs and outputs
    assert set(cols) == {*COLUMNS, *added} and len(cols) == len(COLUMNS) + len(added)
    assert metrics["rows"] == len(cols["time"]) == 1001
    np.testing.assert_allclose(cols["time"], np.arange(1001) * H, rtol=0, atol=1e-12)


def test_added_fmu_columns_hold_the_connected_values(lag: dict) -> None:
    cols = lag["columns"]
    assert np.array_equal(cols["motor.u1"], cols["controller.tau1"])  # controller.tau1 → motor.u1
    assert np.array_equal(cols["motor.u2"], cols["controller.tau2"])
    assert np.array_equal(cols["plant.tau1"], cols["motor.y1"])  # motor.y1 → plant.tau1
    assert np.array_equal(cols["plant.tau2"], cols["motor.y2"])


def test_added_fmu_leaves_reference_columns_and_metrics_right(lag: dict) -> None:
    cols, baseline, metrics = lag["columns"], lag["baseline"], lag["metrics"]
    for name in ("x_d", "y_d", "phi_d", "v_d", "omega_d"):  # ξ_d(t): the same in any run of this reference
        assert np.array_equal(cols[f"reference.{name}"], baseline[f"reference.{name}"]), name
    e_p = np.hypot(cols["plant.x"] - baseline["reference.x_d"], cols["plant.y"] - baseline["reference.y_d"])
    rms = float(np.sqrt(np.mean(e_p**2)))
    assert metrics["windows"]["all"]["rms_position_error"] == pytest.approx(rms, rel=1e-12)


def lag_response(u: np.ndarray, T: float, y0: float = 0.0) -> np.ndarray:
    """y_{n+1} = u_n + (y_n − u_n)·exp(−h/T), y_0 = y0: the exact discretisation over each base step."""
    decay = math.exp(-H / T)
    y = np.empty_like(u)
    y[0] = y0
    for n in range(len(u) - 1):
        y[n + 1] = u[n] + (y[n] - u[n]) * decay
    return y


def test_plant_torque_is_the_lagged_controller_torque(lag: dict) -> None:
    cols = lag["columns"]
    for j in (1, 2):
        commanded, applied = cols[f"controller.tau{j}"], cols[f"plant.tau{j}"]
        expected = lag_response(commanded, LAG_T)
        np.testing.assert_allclose(applied, expected, rtol=0, atol=1e-9, err_msg=f"tau{j}")
        assert np.max(np.abs(applied - commanded)) > 0.1  # the lag is there: not a plain connection
        # the scenario's T = 0.2 s was set, not the FMU's default 0.05 s
        assert np.max(np.abs(applied - lag_response(commanded, 0.05))) > 1e-3


def test_lag_changes_the_trajectory(lag: dict) -> None:
    cols, baseline = lag["columns"], lag["baseline"]
    assert np.array_equal(cols["time"], baseline["time"])
    assert cols["plant.x"][0] == baseline["plant.x"][0]  # same start …
    gap = np.hypot(cols["plant.x"] - baseline["plant.x"], cols["plant.y"] - baseline["plant.y"])
    assert gap.max() > 0.01  # … and a different path (m)


def test_a_slower_fmu_feeds_its_last_output_through_the_manipulators(
    tmp_path: Path, test_fmus: dict[str, Path], fmu_dir: Path
) -> None:
    """MotorLag at 0.03 s between the controller (0.2 s) and the robot (0.01 s), a sine on plant.tau1:
    at every robot step plant.tau1 is the lag's last output plus the sine at that step, and the lag
    takes the controller's torque held since its last point, at its own points only."""
    sine = WindowedSine(amplitude=0.5, period=0.3)
    wiring = added_fmu("motor", test_fmus["MotorLag"], step=0.03, T=LAG_T) + LAG_WIRING
    wiring += signal("plant.tau1", "sine", amplitude=0.5, period=0.3)
    cols, metrics = run(write_scenario(tmp_path, "slow_lag", 1.0, wiring), "fmu", fmu_dir, tmp_path / "out")
    assert metrics["complete"] is True
    n = np.rint(cols["time"] / H).astype(int)
    want = np.array([y + math.fsum([sine.value(float(t))]) for y, t in zip(cols["motor.y1"], cols["time"],
                                                                            strict=True)])
    assert np.array_equal(cols["plant.tau1"], want)
    assert np.array_equal(cols["plant.tau2"], cols["motor.y2"])
    motor_points = n - n % 3
    assert np.array_equal(cols["motor.y1"], cols["motor.y1"][motor_points])  # held between its points
    assert np.array_equal(cols["motor.u1"], cols["controller.tau1"][motor_points])
    assert np.count_nonzero(np.diff(cols["motor.y1"])) >= 20  # the lag moves


def test_python_engine_refuses_added_fmus(lag: dict, fmu_dir: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = load_scenario(lag["path"])
    with pytest.raises(ValueError, match="--engine fmu"):
        run_python(scenario)
    out = lag["folder"] / "refused"
    args = ["run", str(lag["path"]), "--engine", "python", "--out", str(out), "--quiet", "--no-figures"]
    status = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert len(err) == 1 and "--engine fmu" in err[0] and "Traceback" not in err[0]


# -- 2. events and signals, both engines -------------------------------------------------------------

BIAS, BIAS_AT, RESET_AT = 0.05, 1.0, 2.6  # rad on controller.phi, s, s
SCALE, SCALE_AT = 0.5, 3.0  # on plant.tau1
OVERRIDE, OVERRIDE_AT, OVERRIDE_UNTIL = 7.0, 0.5, 1.5  # N on plant.w1
HOLD_AT, HOLD_UNTIL = 2.0, 3.0  # on controller.x
W2_SINE = {"amplitude": 0.5, "period": 1.0}  # N.m, s: a signal beside the events

EVENTS_WIRING = "".join(
    [
        event("controller.phi", BIAS_AT, "bias", BIAS),
        event("controller.phi", RESET_AT, "reset"),
        event("plant.tau1", SCALE_AT, "scale", SCALE),
        event("plant.w1", OVERRIDE_AT, "override", OVERRIDE, until=OVERRIDE_UNTIL),
        event("controller.x", HOLD_AT, "hold", until=HOLD_UNTIL),
        signal("plant.w2", "sine", **W2_SINE),
    ]
)


@pytest.fixture(scope="module")
def events(tmp_path_factory: pytest.TempPathFactory, fmu_dir: Path) -> dict[str, dict[str, np.ndarray]]:
    """One 4 s scenario with every event kind, run by both engines: {engine: results.csv columns}.

    The metrics.json of each run are kept under the key "metrics".
    """
    folder = tmp_path_factory.mktemp("events")
    path = write_scenario(folder, "events", 4.0, EVENTS_WIRING)
    runs = {engine: run(path, engine, fmu_dir, folder / engine) for engine in ENGINES}
    return {**{engine: cols for engine, (cols, _) in runs.items()},
            "metrics": {engine: metrics for engine, (_, metrics) in runs.items()}}


def before(cols: dict[str, np.ndarray], t: float) -> np.ndarray:
    return cols["time"] < t - 1e-9


@pytest.mark.parametrize("engine", ENGINES)
def test_bias_on_the_measured_heading(events: dict, engine: str) -> None:
    cols = events[engine]
    points = at_controller_points(cols)
    offset = cols["controller.phi"] - cols["plant.phi"]
    on = points & ~before(cols, BIAS_AT) & before(cols, RESET_AT)
    assert on.sum() == 8  # 1.0, 1.2, …, 2.4 s
    np.testing.assert_allclose(offset[on], BIAS, rtol=0, atol=1e-12)
    assert np.array_equal(offset[points & before(cols, BIAS_AT)], np.zeros(5))


@pytest.mark.parametrize("engine", ENGINES)
def test_reset_ends_the_earlier_bias(events: dict, engine: str) -> None:
    cols = events[engine]
    after = at_controller_points(cols) & ~before(cols, RESET_AT)
    assert after.sum() == 8  # 2.6, 2.8, …, 4.0 s
    assert np.array_equal(cols["controller.phi"][after], cols["plant.phi"][after])


@pytest.mark.parametrize("engine", ENGINES)
def test_scale_on_the_applied_torque(events: dict, engine: str) -> None:
    cols = events[engine]
    late = ~before(cols, SCALE_AT)
    assert np.array_equal(cols["plant.tau1"][late], SCALE * cols["controller.tau1"][late])
    assert np.array_equal(cols["plant.tau1"][~late], cols["controller.tau1"][~late])
    assert np.array_equal(cols["plant.tau2"], cols["controller.tau2"])  # only tau1 is scaled
    assert np.max(np.abs(cols["controller.tau1"][late])) > 0.1  # there is something to scale


@pytest.mark.parametrize("engine", ENGINES)
def test_override_on_the_force_until_its_end(events: dict, engine: str) -> None:
    cols = events[engine]
    on = ~before(cols, OVERRIDE_AT) & before(cols, OVERRIDE_UNTIL)
    assert on.sum() == 100
    assert np.all(cols["plant.w1"][on] == OVERRIDE)
    assert np.all(cols["plant.w1"][~on] == 0.0)  # nothing before, and 0 again from `until` on


@pytest.mark.parametrize("engine", ENGINES)
def test_hold_keeps_the_measured_x_then_tracks_again(events: dict, engine: str) -> None:
    cols = events[engine]
    t, measured, true = cols["time"], cols["controller.x"], cols["plant.x"]
    i_hold = int(np.flatnonzero(np.isclose(t, HOLD_AT))[0])
    held = ~before(cols, HOLD_AT) & before(cols, HOLD_UNTIL)
    assert held.sum() == 100
    assert np.all(measured[held] == true[i_hold])  # the value it had at 2 s, over [2, 3)
    assert np.ptp(true[held]) > 0.01  # while the robot moved
    points = at_controller_points(cols)
    tracking = points & (before(cols, HOLD_AT) | ~before(cols, HOLD_UNTIL))
    assert tracking.sum() == 16  # 0 … 1.8 s and 3.0 … 4.0 s
    assert np.array_equal(measured[tracking], true[tracking])


def test_events_give_equal_results_in_both_engines(events: dict) -> None:
    assert_same_results(events["python"], events["fmu"])


def test_both_engines_count_the_same_lmi_solves(events: dict) -> None:
    python, fmu = events["metrics"]["python"], events["metrics"]["fmu"]
    assert python["lmi_solves"] >= python["sampling_instants"] > 0
    for key in ("lmi_solves", "solver_iterations", "solves_per_instant"):
        assert fmu[key] == python[key], key


def w2_signals(folder: Path) -> list:
    """The six kinds of signal on plant.w2, in disjoint windows, as objects of cosim.master.signals."""
    return [
        WindowedSine(amplitude=0.8, period=0.5, phase=0.3, start=0.0, stop=0.6),
        Step(amplitude=-0.6, start=0.7, stop=1.2),
        Ramp(slope=1.5, start=1.3, stop=1.8),
        Pulse(amplitude=0.9, width=0.1, period=0.25, start=1.9, stop=2.6),
        GaussianNoise(std=0.3, mean=0.1, seed=7, sample_time=0.05, start=2.7, stop=3.2),
        TableSignal.from_csv(folder / "w2.csv", "torque", interpolation="linear", start=3.3),
    ]


def phi_signals(folder: Path) -> list:
    """Three signals on controller.phi (noise at the default sample time, the base step)."""
    return [
        WindowedSine(amplitude=0.03, period=1.0, start=0.0, stop=1.5),
        GaussianNoise(std=0.01, seed=11, sample_time=H, start=1.6, stop=2.5),
        TableSignal.from_csv(folder / "phi.csv", "value", interpolation="previous", start=2.6),
    ]


SIGNALS_WIRING = "".join(
    [
        signal("plant.w2", "sine", amplitude=0.8, period=0.5, phase=0.3, start=0.0, stop=0.6),
        signal("plant.w2", "step", amplitude=-0.6, start=0.7, stop=1.2),
        signal("plant.w2", "ramp", slope=1.5, start=1.3, stop=1.8),
        signal("plant.w2", "pulse", amplitude=0.9, width=0.1, period=0.25, start=1.9, stop=2.6),
        signal("plant.w2", "noise", std=0.3, mean=0.1, seed=7, sample_time=0.05, start=2.7, stop=3.2),
        signal("plant.w2", "table", file="w2.csv", column="torque", start=3.3),
        signal("controller.phi", "sine", amplitude=0.03, period=1.0, start=0.0, stop=1.5),
        signal("controller.phi", "noise", std=0.01, seed=11, start=1.6, stop=2.5),
        signal("controller.phi", "table", file="phi.csv", interpolation="previous", start=2.6),
        signal("plant.w1", "sine", amplitude=2.0, period=2.0),
    ]
)


@pytest.fixture(scope="module")
def signals(tmp_path_factory: pytest.TempPathFactory, fmu_dir: Path) -> dict:
    """One 4 s scenario with signals on plant.w2 and controller.phi, run by both engines."""
    folder = tmp_path_factory.mktemp("signals")
    (folder / "w2.csv").write_text("time,torque,note\n3.3,0.0,a\n3.6,1.2,b\n3.9,-0.4,c\n", encoding="utf-8")
    (folder / "phi.csv").write_text("time,value\n2.0,0.01\n3.05,-0.02\n3.5,0.015\n", encoding="utf-8")
    path = write_scenario(folder, "signals", 4.0, SIGNALS_WIRING)
    runs = {engine: run(path, engine, fmu_dir, folder / engine)[0] for engine in ENGINES}
    return {"runs": runs, "w2": w2_signals(folder), "phi": phi_signals(folder)}


def expected(items: list, times: np.ndarray) -> np.ndarray:
    return np.array([math.fsum(s.value(float(t)) for s in items) for t in times])


@pytest.mark.parametrize("engine", ENGINES)
def test_signals_on_the_disturbance_torque(signals: dict, engine: str) -> None:
    cols = signals["runs"][engine]
    np.testing.assert_allclose(cols["plant.w2"], expected(signals["w2"], cols["time"]), rtol=0, atol=1e-12)
    for item in signals["w2"]:  # each kind shows in its window
        inside = (cols["time"] >= item.start - 1e-9) & (cols["time"] <= item.stop + 1e-9)
        assert np.any(cols["plant.w2"][inside] != 0.0), type(item).__name__


@pytest.mark.parametrize("engine", ENGINES)
def test_signals_on_the_measured_heading(signals: dict, engine: str) -> None:
    cols = signals["runs"][engine]
    points = at_controller_points(cols)
    offset = cols["controller.phi"] - cols["plant.phi"]
    want = expected(signals["phi"], cols["time"][points])
    np.testing.assert_allclose(offset[points], want, rtol=0, atol=1e-12)
    assert np.count_nonzero(want) >= 15
    # between its communication points the controller keeps the value it got
    last_point = (np.rint(cols["time"] / H).astype(int) // CONTROLLER_EVERY) * CONTROLLER_EVERY
    assert np.array_equal(cols["controller.phi"], cols["controller.phi"][last_point])


def test_signals_give_equal_results_in_both_engines(signals: dict) -> None:
    assert_same_results(signals["runs"]["python"], signals["runs"]["fmu"])


def test_hold_between_communication_points_is_the_same_in_both_engines(tmp_path: Path, fmu_dir: Path) -> None:
    path = write_scenario(tmp_path, "hold_off_grid", 3.0, event("controller.x", 1.05, "hold", until=2.0)
                          + signal("plant.w2", "sine", **W2_SINE))
    python, _ = run(path, "python", fmu_dir, tmp_path / "python")
    fmu, _ = run(path, "fmu", fmu_dir, tmp_path / "fmu")
    assert_same_results(python, fmu)


def test_an_input_nothing_writes_is_recorded_as_its_value(tmp_path: Path, fmu_dir: Path) -> None:
    """plant.w2 without any disturbance or event: recorded at its start value 0, in both engines."""
    path = write_scenario(tmp_path, "no_w2", 1.0, event("plant.w1", 0.5, "override", 2.0))
    python, _ = run(path, "python", fmu_dir, tmp_path / "python")
    fmu, _ = run(path, "fmu", fmu_dir, tmp_path / "fmu")
    assert np.all(fmu["plant.w2"] == 0.0)
    assert_same_results(python, fmu)


# -- 3. load-time checks ------------------------------------------------------------------------------

def load_cases() -> list:
    """(id, wiring, key): the wiring, with {motor} for the built MotorLag.fmu, and the key refused."""
    motor = "{motor}"
    fmu = added_fmu("motor", Path(motor), step=0.01, T=0.2)
    return [
        ("connection-unknown-instance", fmu + connection("gearbox.y1", "plant.tau1"), "connection[0].from"),
        ("connection-unknown-variable", fmu + connection("motor.y1", "plant.tau3"), "connection[0].to"),
        ("connection-unknown-fmu-variable", fmu + connection("motor.y3", "plant.tau1"), "connection[0].from"),
        ("connection-output-as-target", fmu + connection("motor.y1", "controller.tau1"), "connection[0].to"),
        ("connection-input-as-source", fmu + connection("plant.tau1", "motor.u1"), "connection[0].from"),
        ("connection-second-bad",
         fmu + connection("controller.tau1", "motor.u1") + connection("motor.u1", "plant.tau1"),
         "connection[1].from"),
        ("connection-same-input-twice",
         fmu + connection("motor.y1", "plant.tau1") + connection("motor.y2", "plant.tau1"),
         "connection[1].to"),
        ("event-reset-with-until", event("plant.tau1", 1.0, "reset", until=2.0), "event[0].until"),
        ("event-unknown-instance", event("robot.tau1", 1.0, "bias", 0.1), "event[0].target"),
        ("event-unknown-variable", fmu + event("motor.u3", 1.0, "bias", 0.1), "event[0].target"),
        ("event-output-as-target", event("plant.x", 1.0, "override", 0.0), "event[0].target"),
        ("event-fmu-output-as-target", fmu + event("motor.y1", 1.0, "hold"), "event[0].target"),
        ("disturbance-output-as-target", signal("controller.tau1", "step", amplitude=1.0),
         "disturbance[0].target"),
        ("disturbance-unknown-instance", signal("motor.u1", "step", amplitude=1.0), "disturbance[0].target"),
        ("fmu-path-missing", fmu.replace(motor, "{missing}"), "fmu[0].path"),
        ("fmu-path-not-an-fmu", fmu.replace(motor, "{not_fmu}"), "fmu[0].path"),
        ("fmu-parameter-lacking", added_fmu("motor", Path(motor), K=2.0), "fmu[0].parameters.K"),
        ("fmu-parameter-is-an-input", added_fmu("motor", Path(motor), u1=2.0), "fmu[0].parameters.u1"),
        ("fmu-step-not-a-multiple", added_fmu("motor", Path(motor), step=0.015), "fmu[0].step"),
        ("fmu-step-below-base", added_fmu("motor", Path(motor), step=0.005), "fmu[0].step"),
    ]


@pytest.mark.parametrize(("wiring", "key"), [c[1:] for c in load_cases()], ids=[c[0] for c in load_cases()])
def test_bad_wiring_is_refused_on_load_and_by_the_cli(
    wiring: str, key: str, tmp_path: Path, test_fmus: dict[str, Path], capsys: pytest.CaptureFixture
) -> None:
    (tmp_path / "notes.fmu").write_text("not a zip file", encoding="utf-8")
    missing = tmp_path / "nowhere" / "MotorLag.fmu"
    wiring = wiring.format(motor=test_fmus["MotorLag"], missing=missing, not_fmu=tmp_path / "notes.fmu")
    path = write_scenario(tmp_path, "bad", 3.0, wiring)
    before_run = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: expected "), message
    out, fmus = tmp_path / "out", tmp_path / "fmus"
    status = main(["run", str(path), "--engine", "fmu", "--fmu-dir", str(fmus), "--out", str(out)])
    captured = capsys.readouterr()
    assert status == 2
    assert captured.err == f"wmr-cosim: {message}\n"
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before_run  # no results, no FMU folder


# -- 4. an FMU that fails ---------------------------------------------------------------------------------


def test_a_failing_fmu_stops_the_run_and_leaves_the_rows_so_far(
    tmp_path: Path, test_fmus: dict[str, Path], fmu_dir: Path
) -> None:
    wiring = (
        added_fmu("breaker", test_fmus["FailAt"], t_fail=1.0)
        + connection("controller.tau1", "breaker.u")
        + connection("breaker.y", "plant.tau1")
    )
    path = write_scenario(tmp_path, "breaks", 3.0, wiring)
    out = tmp_path / "out"
    paths = [str(ROOT), os.environ.get("PYTHONPATH")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}
    proc = subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", str(path), "--engine", "fmu", "--fmu-dir", str(fmu_dir),
         "--out", str(out), "--quiet", "--no-figures"],
        capture_output=True, text=True, check=False, cwd=ROOT, env=env, timeout=300,
    )
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("wmr-cosim: ") and "breaker" in lines[0] and "t = 1 s" in lines[0]
    assert "FailAt: step at t = 1 s refused" in lines[0]  # what the FMU logged

    cols = read_results(out)  # parseable: every row has every column
    n = len(cols["time"])
    assert n == 101  # 0, 0.01, …, 1.0 s: the row of the failing step is kept
    np.testing.assert_allclose(cols["time"], np.arange(n) * H, rtol=0, atol=1e-12)
    for name in ("plant.x", "plant.y", "plant.phi", "controller.tau1", "plant.tau1"):
        assert np.all(np.isfinite(cols[name])), name
    assert np.array_equal(cols["plant.tau1"], cols["controller.tau1"])  # through the breaker, y = u

    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["complete"] is False
    assert metrics["failed_fmu"] == "breaker"
    assert metrics["failed_at"] == pytest.approx(1.0, abs=1e-9)
    assert metrics["rows"] == n
    assert "FailAt: step at t = 1 s refused (t_fail = 1 s)" in metrics["error"]
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "results.csv"]


def test_the_wiring_check_imports_no_solver() -> None:
    """Reading the built-in FMU classes' variables, which every scenario's check does (a native
    run's too), imports neither scipy nor Clarabel nor the controller: fmus/mhhinf.py imports its
    solver only when it makes its controller."""
    code = ("import sys; from cosim.scenario.wiring import builtin_variables; "
            "v = builtin_variables('mh_hinf')['controller']; assert 'tau1' in v and 'relaxation' in v; "
            "print(sorted(m for m in ('scipy', 'clarabel', 'fmu_controller.lmi', 'fmu_controller.mh_hinf') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
