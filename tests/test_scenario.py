"""Scenario files: the paper's case loads to the right values; malformed files give one-line errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.master.signals import GaussianNoise, TableSignal, WindowedSine
from cosim.scenario.format import ScenarioError, load_scenario
from fmu_controller.config import DFL_GAIN_SETS, DFLConfig, MHHinfConfig
from plant_models.parameters import RobotParameters

PAPER = """\
[scenario]
name = "paper_fig4"
description = "Section IV, Figs. 3-5"
stop_time = 50.0
step = 0.01

[plant]
m = 80.0
I = 2.0
b = 0.075
l = 0.325
tau_max = 4.0
integration_step = 0.001

[plant.initial_state]
mode = "error"
value = [0.0, -1.0, 0.3141592653589793, 0.6, 0.4]

[reference]
kind = "eight"
a1 = 2.0
a2 = 0.5
a3 = 7.0

[controller]
kind = "mh_hinf"
step = 0.2
Ts = 0.2
r_c = 1.0
q1 = 2.0
q2 = 1.0
c_weights = [2.0, 2.0, 0.7, 0.5, 0.5]
umax_grid = 11

[controller.model]
m = 80.0

[[disturbance]]
input = "w1"
kind = "sine"
amplitude = 32.04
period = 10.0
start = 15.0
stop = 20.0

[[disturbance]]
input = "w2"
kind = "sine"
amplitude = 18.50
period = 10.0
start = 15.0
stop = 20.0

[[metrics.window]]
name = "settled"
start = 25.0
stop = 50.0
"""

MINIMAL = """\
[scenario]
stop_time = 10

[controller]
kind = "mh_hinf"
"""


def _error_of(path: Path) -> str:
    """The message of the ScenarioError that loading ``path`` raises."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    return str(info.value)


def _write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_paper_case_loads(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, PAPER))
    assert s.name == "paper_fig4" and s.description.startswith("Section IV")
    assert s.stop_time == 50.0 and s.step == 0.01
    assert s.plant.robot == RobotParameters()
    assert s.plant.integration_step == 0.001
    assert s.plant.initial.mode == "error"
    assert s.plant.initial.value == (0.0, -1.0, math.pi / 10, 0.6, 0.4)
    assert s.reference.kind == "eight" and s.reference.params == {"a1": 2.0, "a2": 0.5, "a3": 7.0}
    assert s.controller.kind == "mh_hinf" and s.controller.step == 0.2
    assert s.controller.config == MHHinfConfig()
    assert s.controller.model == RobotParameters()
    assert [(d.instance, d.input) for d in s.disturbances] == [("plant", "w1"), ("plant", "w2")]
    assert all(isinstance(d.signal, WindowedSine) for d in s.disturbances)
    assert [(w.name, w.start, w.stop) for w in s.windows] == [("settled", 25.0, 50.0)]


def test_paper_disturbance_over_time(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, PAPER))
    np.testing.assert_array_equal(s.disturbance(10.0), [0.0, 0.0])
    np.testing.assert_array_equal(s.disturbance(20.5), [0.0, 0.0])
    for t in (15.3, 16.0, 17.5, 19.9):
        expected = np.array([32.04, 18.50]) * math.sin(2 * math.pi * t / 10)
        np.testing.assert_allclose(s.disturbance(t), expected, rtol=1e-12)


def test_defaults_of_a_minimal_file(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, MINIMAL, "my_run.toml"))
    assert s.name == "my_run" and s.description == ""
    assert s.stop_time == 10.0 and isinstance(s.stop_time, float) and s.step == 0.01
    assert s.plant.robot == RobotParameters() and s.plant.integration_step == 0.001
    assert s.plant.initial.mode == "error" and s.plant.initial.value == (0.0,) * 5
    assert s.reference.params == {"a1": 2.0, "a2": 0.5, "a3": 7.0}
    assert s.controller.step == MHHinfConfig().Ts  # default: Ts
    assert s.disturbances == ()
    assert [(w.name, w.start, w.stop) for w in s.windows] == [("all", 0.0, 10.0)]


def test_controller_model_defaults_to_the_plant_and_takes_the_config_tau_max(tmp_path: Path) -> None:
    text = MINIMAL.replace("[controller]", "[plant]\nm = 90.0\ntau_max = 5.0\n\n[controller]") + (
        "tau_max = 3.5\nTs = 0.4\n\n[controller.model]\nI = 2.5\n"
    )
    s = load_scenario(_write(tmp_path, text))
    assert s.plant.robot == RobotParameters(m=90.0, tau_max=5.0)
    assert s.controller.model == RobotParameters(m=90.0, I=2.5, tau_max=3.5)
    assert s.controller.step == 0.4


def test_dfl_controller_gain_set_with_override(tmp_path: Path) -> None:
    text = MINIMAL.replace('kind = "mh_hinf"', 'kind = "dfl"\ngains = "B"\nk_d = 5.0')
    text = text.replace("[controller]", "[plant]\ntau_max = 6.0\n\n[controller]")
    s = load_scenario(_write(tmp_path, text))
    base = DFL_GAIN_SETS["B"]
    assert s.controller.config == DFLConfig(k_a=base.k_a, k_p=base.k_p, k_d=5.0, v_min=base.v_min)
    assert s.controller.step == 0.01  # default: the base step
    assert s.controller.model.tau_max == 6.0


def test_other_signal_kinds_and_absolute_initial_state(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "w2.csv").write_text("time,torque\n0,0\n4,2\n")
    text = MINIMAL.replace("stop_time = 10", "stop_time = 10\nstep = 0.05") + """
[plant.initial_state]
mode = "absolute"
value = [1, 2, 0, 0, 0]

[[disturbance]]
input = "w1"
kind = "noise"
std = 0.5
seed = 11

[[disturbance]]
input = "w2"
kind = "table"
file = "data/w2.csv"
column = "torque"
interpolation = "previous"
stop = 8.0

[[disturbance]]
input = "w2"
kind = "step"
amplitude = 1.0
start = 5.0
"""
    s = load_scenario(_write(tmp_path, text))
    assert s.plant.initial.mode == "absolute" and s.plant.initial.value == (1.0, 2.0, 0.0, 0.0, 0.0)
    noise, table, _ = (d.signal for d in s.disturbances)
    assert isinstance(noise, GaussianNoise) and noise.sample_time == 0.05 and noise.seed == 11
    assert isinstance(table, TableSignal) and table.interpolation == "previous"
    z0 = np.random.default_rng(11).standard_normal(1)[0]
    np.testing.assert_allclose(s.disturbance(0.01), [0.5 * z0, 0.0])
    assert s.disturbance(6.0)[1] == 2.0 + 1.0  # table held at its last value, plus the step
    assert s.disturbance(9.0)[1] == 1.0  # table window over


# (mutation of PAPER: old text → new text, first occurrence only; the dotted key the error names)
MUTATIONS: list[tuple[str, str, str, str]] = [
    ("missing stop_time", "stop_time = 50.0\n", "", "scenario.stop_time"),
    ("zero stop_time", "stop_time = 50.0", "stop_time = 0.0", "scenario.stop_time"),
    ("negative stop_time", "stop_time = 50.0", "stop_time = -5", "scenario.stop_time"),
    ("nan stop_time", "stop_time = 50.0", "stop_time = nan", "scenario.stop_time"),
    ("inf stop_time", "stop_time = 50.0", "stop_time = inf", "scenario.stop_time"),
    ("bool stop_time", "stop_time = 50.0", "stop_time = true", "scenario.stop_time"),
    ("string stop_time", "stop_time = 50.0", 'stop_time = "50"', "scenario.stop_time"),
    ("zero step", "step = 0.01", "step = 0.0", "scenario.step"),
    ("empty name", 'name = "paper_fig4"', 'name = ""', "scenario.name"),
    ("name with a path", 'name = "paper_fig4"', 'name = "../x"', "scenario.name"),
    ("unknown scenario key", 'name = "paper_fig4"', 'nme = "x"', "scenario.nme"),
    ("missing scenario table", "[scenario]", "[scenery]", "scenario"),
    ("unknown top-level key", "[scenario]", "foo = 1\n[scenario]", "foo"),
    ("unknown plant key", "m = 80.0\nI", "mass = 80.0\nI", "plant.mass"),
    ("negative wheel radius", "b = 0.075", "b = -0.075", "plant.b"),
    ("zero plant tau_max", "tau_max = 4.0\nintegration", "tau_max = 0\nintegration", "plant.tau_max"),
    ("integration step > step", "integration_step = 0.001", "integration_step = 0.02",
     "plant.integration_step"),
    ("bad initial mode", 'mode = "error"', 'mode = "relative"', "plant.initial_state.mode"),
    ("unknown initial key", 'mode = "error"', 'mode = "error"\nspeed = 1.0', "plant.initial_state.speed"),
    ("short initial value", "value = [0.0, -1.0,", "value = [", "plant.initial_state.value"),
    ("string in initial value", "0.3141592653589793", '"pi/10"', "plant.initial_state.value[2]"),
    ("unknown reference", 'kind = "eight"', 'kind = "spiral"', "reference.kind"),
    ("zero a3", "a3 = 7.0", "a3 = 0", "reference.a3"),
    ("unknown controller", 'kind = "mh_hinf"', 'kind = "pid"', "controller.kind"),
    ("missing controller kind", 'kind = "mh_hinf"\n', "", "controller.kind"),
    ("step not a multiple of base", "step = 0.2", "step = 0.015", "controller.step"),
    ("Ts not a multiple of step", "Ts = 0.2", "Ts = 0.3", "controller.Ts"),
    ("zero r_c", "r_c = 1.0", "r_c = 0", "controller.r_c"),
    ("four c_weights", "c_weights = [2.0, ", "c_weights = [", "controller.c_weights"),
    ("negative c_weight", "c_weights = [2.0, 2.0", "c_weights = [2.0, -2.0", "controller.c_weights[1]"),
    ("umax_grid too small", "umax_grid = 11", "umax_grid = 1", "controller.umax_grid"),
    ("umax_grid not an integer", "umax_grid = 11", "umax_grid = 11.5", "controller.umax_grid"),
    ("bool lmi_margin", "umax_grid = 11", "umax_grid = 11\nlmi_margin = false", "controller.lmi_margin"),
    ("dfl key on mh_hinf", "umax_grid = 11", 'umax_grid = 11\ngains = "A"', "controller.gains"),
    ("mh_hinf key on dfl", 'kind = "mh_hinf"', 'kind = "dfl"', "controller.Ts"),
    ("tau_max in the model", "[controller.model]\nm = 80.0", "[controller.model]\ntau_max = 3.0",
     "controller.model.tau_max"),
    ("zero model mass", "[controller.model]\nm = 80.0", "[controller.model]\nm = 0.0", "controller.model.m"),
    ("third input", 'input = "w1"', 'input = "w3"', "disturbance[0].input"),
    ("unknown signal kind", 'kind = "sine"', 'kind = "chirp"', "disturbance[0].kind"),
    ("missing amplitude", "amplitude = 18.50\n", "", "disturbance[1].amplitude"),
    ("string amplitude", "amplitude = 18.50", 'amplitude = "big"', "disturbance[1].amplitude"),
    ("zero period", "period = 10.0", "period = 0.0", "disturbance[0].period"),
    ("stop before start", "stop = 20.0", "stop = 10.0", "disturbance[0].stop"),
    ("stop after stop_time", "stop = 20.0", "stop = 60.0", "disturbance[0].stop"),
    ("negative start", "start = 15.0", "start = -1.0", "disturbance[0].start"),
    ("start after stop_time", "start = 15.0", "start = 55.0", "disturbance[0].start"),
    ("unknown disturbance key", "period = 10.0", "period = 10.0\nfrequency = 0.1",
     "disturbance[0].frequency"),
    ("missing table csv", 'kind = "sine"\namplitude = 32.04\nperiod = 10.0',
     'kind = "table"\nfile = "nope.csv"', "disturbance[0].file"),
    ("pulse wider than its period", 'kind = "sine"\namplitude = 32.04\nperiod = 10.0',
     'kind = "pulse"\namplitude = 1.0\nwidth = 2.0\nperiod = 1.0', "disturbance[0].width"),
    ("noise without seed", 'kind = "sine"\namplitude = 32.04\nperiod = 10.0',
     'kind = "noise"\nstd = 1.0', "disturbance[0].seed"),
    ("negative noise std", 'kind = "sine"\namplitude = 32.04\nperiod = 10.0',
     'kind = "noise"\nstd = -1.0\nseed = 1', "disturbance[0].std"),
    ("window stop after stop_time", "stop = 50.0", "stop = 50.5", "metrics.window[0].stop"),
    ("window without a name", 'name = "settled"\n', "", "metrics.window[0].name"),
    ("duplicate window name", 'name = "settled"\nstart = 25.0\nstop = 50.0',
     'name = "settled"\n[[metrics.window]]\nname = "settled"', "metrics.window[1].name"),
    ("unknown metrics key", "[[metrics.window]]", "[metrics]\nwindows = 1\n[[metrics.window]]",
     "metrics.windows"),
]


@pytest.mark.parametrize(("old", "new", "key"), [m[1:] for m in MUTATIONS], ids=[m[0] for m in MUTATIONS])
def test_malformed_file_names_the_file_and_key(tmp_path: Path, old: str, new: str, key: str) -> None:
    assert old in PAPER
    path = _write(tmp_path, PAPER.replace(old, new, 1), "broken_case.toml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: expected "), message
    assert ", got " in message and "\n" not in message


def test_unknown_key_message_lists_the_allowed_keys(tmp_path: Path) -> None:
    path = _write(tmp_path, PAPER.replace("m = 80.0\nI", "mass = 80.0\nI", 1))
    message = _error_of(path)
    for allowed in ("m", "I", "b", "l", "tau_max", "integration_step", "initial_state"):
        assert allowed in message.split("known keys")[1]
    assert "'mass'" in message


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('[scenario]\nstop_time = 10\n[plant]\ntau_max = 4.0\n', "controller"),
        ('plant = 3\n' + MINIMAL, "plant"),
        (MINIMAL + "disturbance = 3\n", "controller.disturbance"),
        ('disturbance = [1]\n' + MINIMAL, "disturbance[0]"),
        (MINIMAL.replace('kind = "mh_hinf"', 'kind = "dfl"\ngains = "D"'), "controller.gains"),
        (MINIMAL.replace('kind = "mh_hinf"', 'kind = "dfl"\nstep = 0.025'), "controller.step"),
        (MINIMAL.replace("[controller]", "[plant]\nintegration_step = 0.011\n[controller]"),
         "plant.integration_step"),
    ],
)
def test_structural_errors(tmp_path: Path, text: str, key: str) -> None:
    path = _write(tmp_path, text)
    message = _error_of(path)
    assert message.startswith(f"{path}: {key}: expected ") and ", got " in message, message
    assert "\n" not in message


def test_default_integration_step_never_exceeds_the_base_step(tmp_path: Path) -> None:
    # A base step finer than the 0.001 s default integration step is not an error in the file:
    # the default follows it down. Only an explicit integration_step > step is refused.
    text = MINIMAL.replace("stop_time = 10", "stop_time = 10\nstep = 0.0005")
    s = load_scenario(_write(tmp_path, text.replace('kind = "mh_hinf"', 'kind = "dfl"')))
    assert s.plant.integration_step == 0.0005


def test_bad_table_csv_is_reported_on_the_file_key(tmp_path: Path) -> None:
    (tmp_path / "w1.csv").write_text("time,value\n0,1\n1,oops\n")
    sine = 'kind = "sine"\namplitude = 32.04\nperiod = 10.0'
    text = PAPER.replace(sine, 'kind = "table"\nfile = "w1.csv"', 1)
    path = _write(tmp_path, text)
    message = _error_of(path)
    assert message.startswith(f"{path}: disturbance[0].file: expected ")
    assert "line 3" in message and "\n" not in message


def test_toml_syntax_error(tmp_path: Path) -> None:
    path = _write(tmp_path, PAPER.replace("stop_time = 50.0", "stop_time = = 50", 1))
    message = _error_of(path)
    assert message.startswith(f"{path}: TOML syntax error: ") and "line 4" in message
    assert "\n" not in message


def test_duplicate_key_is_a_syntax_error(tmp_path: Path) -> None:
    path = _write(tmp_path, PAPER.replace("step = 0.01", "step = 0.01\nstep = 0.02", 1))
    assert _error_of(path).startswith(f"{path}: TOML syntax error")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    assert _error_of(path) == f"{path}: file not found"


def _minimal(tmp_path: Path, scenario: str = "", controller: str = "", plant: str = "") -> Path:
    path = tmp_path / "m.toml"
    path.write_text(
        f"[scenario]\nstop_time = 1.0\n{scenario}\n[plant]\n{plant}\n"
        f'[controller]\nkind = "mh_hinf"\n{controller}\n'
    )
    return path


def test_stop_time_must_be_a_multiple_of_the_step(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"scenario\.stop_time: expected an integer multiple"):
        load_scenario(_minimal(tmp_path, scenario="step = 0.3"))


def test_controller_limit_defaults_to_the_robots(tmp_path: Path) -> None:
    loaded = load_scenario(_minimal(tmp_path, plant="tau_max = 3.0"))
    assert loaded.controller.config.tau_max == 3.0 and loaded.controller.model.tau_max == 3.0


def test_a_bad_ts_without_a_step_is_reported_on_ts(tmp_path: Path) -> None:
    expected = r"controller\.Ts: expected an integer multiple of scenario\.step"
    with pytest.raises(ScenarioError, match=expected):
        load_scenario(_minimal(tmp_path, controller="Ts = 0.015"))


def test_all_zero_performance_weights_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"controller\.c_weights"):
        load_scenario(_minimal(tmp_path, controller="c_weights = [0, 0, 0, 0, 0]"))
