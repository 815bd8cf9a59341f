"""Disturbance signals: values at known times, windows, seeded noise, tables and their CSV files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.master.manipulators import InputManipulator
from cosim.master.signals import (
    SIGNAL_KINDS,
    GaussianNoise,
    Pulse,
    Ramp,
    Signal,
    Step,
    TableSignal,
    WindowedSine,
    make_signal,
)


def test_paper_sine_is_on_only_inside_its_window() -> None:
    w1 = WindowedSine(amplitude=32.04, period=10.0, start=15.0, stop=20.0)
    assert w1.value(14.999) == 0.0
    assert w1.value(20.001) == 0.0
    assert w1.value(17.5) == pytest.approx(32.04 * math.sin(2 * math.pi * 1.75))  # absolute time: −32.04
    assert w1.value(17.5) == pytest.approx(-32.04)
    assert w1.value(16.25) == pytest.approx(32.04 * math.sin(2 * math.pi * 1.625))
    assert w1.value(15.0) == pytest.approx(0.0, abs=1e-9)  # window edges are inclusive; sin is 0 there


def test_sine_phase_and_array_shape() -> None:
    s = WindowedSine(amplitude=2.0, period=4.0, phase=math.pi / 2)
    t = np.array([[0.0, 1.0], [2.0, 3.0]])
    np.testing.assert_allclose(s.values(t), [[2.0, 0.0], [-2.0, 0.0]], atol=1e-12)
    assert s.values(t).shape == (2, 2)
    assert s.values(np.array(0.0)).shape == ()


def test_step_ramp_and_windows() -> None:
    step = Step(amplitude=3.0, start=2.0)
    np.testing.assert_array_equal(step.values(np.array([0.0, 1.999, 2.0, 1e6])), [0.0, 0.0, 3.0, 3.0])
    ramp = Ramp(slope=0.5, start=2.0, stop=6.0)
    np.testing.assert_allclose(ramp.values(np.array([1.0, 2.0, 4.0, 6.0, 6.5])), [0.0, 0.0, 1.0, 2.0, 0.0])


def test_single_pulse() -> None:
    p = Pulse(amplitude=-1.5, width=0.5, start=1.0)
    np.testing.assert_array_equal(p.values(np.array([0.9, 1.0, 1.49, 1.5, 3.0])), [0, -1.5, -1.5, 0, 0])


def test_periodic_pulse_edges_on_a_decimal_grid() -> None:
    # On the 0.1 s grid: on at 0.2, 0.5, 0.8, …, for exactly one step each. 0.6 % 0.3 and 0.7 − 0.6
    # are not exact in binary; the edges must still land where they are meant to.
    p = Pulse(amplitude=1.0, width=0.1, period=0.3, start=0.2, stop=1.5)
    t = np.round(np.arange(17) * 0.1, 10)
    expected = [0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0]
    np.testing.assert_array_equal(p.values(t), expected)


def test_pulse_wider_than_its_period_is_refused() -> None:
    with pytest.raises(ValueError, match="width"):
        Pulse(amplitude=1.0, width=2.0, period=1.0)


def test_noise_is_piecewise_constant_and_follows_the_generator_sequence() -> None:
    n = GaussianNoise(std=2.0, mean=1.0, seed=7, sample_time=0.1)
    z = np.random.default_rng(7).standard_normal(50)
    t = np.round(np.arange(50) * 0.1, 10)
    np.testing.assert_allclose(n.values(t), 1.0 + 2.0 * z)
    assert n.value(0.35) == n.value(0.3) == pytest.approx(1.0 + 2.0 * z[3])
    assert n.value(0.3999) == n.value(0.3)


def test_noise_does_not_depend_on_call_order() -> None:
    t = np.linspace(0.0, 30.0, 400)
    forward = GaussianNoise(std=1.0, seed=3, sample_time=0.01)
    a = np.array([forward.value(x) for x in t])
    backward = GaussianNoise(std=1.0, seed=3, sample_time=0.01)
    b = np.array([backward.value(x) for x in t[::-1]])[::-1]
    shuffled = GaussianNoise(std=1.0, seed=3, sample_time=0.01)
    order = np.random.default_rng(0).permutation(t.size)
    c = np.empty(t.size)
    c[order] = shuffled.values(t[order])
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    assert forward == GaussianNoise(std=1.0, seed=3, sample_time=0.01)


def test_noise_seed_matters_and_statistics_match() -> None:
    t = np.arange(20000) * 0.01
    a = GaussianNoise(std=0.5, mean=2.0, seed=1, sample_time=0.01).values(t)
    b = GaussianNoise(std=0.5, mean=2.0, seed=2, sample_time=0.01).values(t)
    assert not np.allclose(a, b)
    assert np.std(a) == pytest.approx(0.5, rel=0.03)
    assert np.mean(a) == pytest.approx(2.0, abs=0.02)


def test_noise_window_and_seed_validation() -> None:
    n = GaussianNoise(std=1.0, seed=0, sample_time=0.1, start=1.0, stop=2.0)
    assert n.value(0.5) == 0.0 and n.value(2.5) == 0.0 and n.value(1.5) != 0.0
    with pytest.raises(ValueError, match="seed"):
        GaussianNoise(std=1.0, seed=-1, sample_time=0.1)
    with pytest.raises(ValueError, match="sample_time"):
        GaussianNoise(std=1.0, seed=1, sample_time=0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"start": 3.0, "stop": 3.0}, "stop"),
        ({"start": -1.0}, "start"),
        ({"amplitude": math.nan}, "amplitude"),
        ({"period": 0.0}, "period"),
        ({"amplitude": True}, "amplitude"),
    ],
)
def test_sine_refuses_bad_fields(kwargs: dict[str, object], field: str) -> None:
    params: dict[str, object] = {"amplitude": 1.0, "period": 1.0, **kwargs}
    with pytest.raises(ValueError, match=rf"WindowedSine\.{field} must be"):
        WindowedSine(**params)  # type: ignore[arg-type]


def test_table_linear_and_previous() -> None:
    times, samples = [1.0, 2.0, 4.0], [10.0, 20.0, 0.0]
    lin = TableSignal(times=times, samples=samples)
    zoh = TableSignal(times=times, samples=samples, interpolation="previous")
    t = np.array([0.0, 1.0, 1.5, 2.0, 3.0, 4.0, 9.0])
    np.testing.assert_allclose(lin.values(t), [10, 10, 15, 20, 10, 0, 0])
    np.testing.assert_allclose(zoh.values(t), [10, 10, 10, 20, 20, 0, 0])


def test_table_single_point_and_window() -> None:
    one = TableSignal(times=[5.0], samples=[2.5], stop=6.0)
    np.testing.assert_array_equal(one.values(np.array([0.0, 5.0, 6.0, 6.1])), [2.5, 2.5, 2.5, 0.0])


def test_table_refuses_non_increasing_times_and_bad_interpolation() -> None:
    with pytest.raises(ValueError, match="strictly increasing"):
        TableSignal(times=[0.0, 1.0, 1.0], samples=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="interpolation"):
        TableSignal(times=[0.0], samples=[0.0], interpolation="cubic")
    with pytest.raises(ValueError, match="one value per time"):
        TableSignal(times=[0.0, 1.0], samples=[0.0])


def _csv(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "w.csv"
    path.write_text(text)
    return path


def test_table_from_csv(tmp_path: Path) -> None:
    path = _csv(tmp_path, "time,value,other\n0,1,9\n1,3,9\n\n2,-1,9\n")
    s = TableSignal.from_csv(path)
    np.testing.assert_allclose(s.values(np.array([0.5, 1.5, 3.0])), [2.0, 1.0, -1.0])
    other = TableSignal.from_csv(path, column="other", interpolation="previous")
    assert other.value(1.5) == 9.0


@pytest.mark.parametrize(
    ("text", "column", "pattern"),
    [
        ("t,value\n0,1\n", "value", "no column 'time'"),
        ("time,v\n0,1\n", "value", "no column 'value'"),
        ("time,value\n0,1\n1,abc\n", "value", "line 3: column 'value': not a finite number: 'abc'"),
        ("time,value\n0,1\nx,2\n", "value", "line 3: column 'time'"),
        ("time,value\n0,1\n2,2\n1,3\n", "value", "line 4: times must be strictly increasing"),
        ("time,value\n0,1\n1\n", "value", "line 3: expected 2 cells"),
        ("time,value\n0,nan\n", "value", "not a finite number"),
        ("time,value\n", "value", "no data rows"),
        ("", "value", "empty"),
    ],
)
def test_table_csv_errors(tmp_path: Path, text: str, column: str, pattern: str) -> None:
    path = _csv(tmp_path, text)
    with pytest.raises(ValueError, match=pattern) as info:
        TableSignal.from_csv(path, column=column)
    assert "\n" not in str(info.value)
    assert str(path) in str(info.value)


def test_table_missing_csv_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read"):
        TableSignal.from_csv(tmp_path / "absent.csv")


def test_make_signal_builds_each_kind(tmp_path: Path) -> None:
    _csv(tmp_path, "time,value\n0,0\n10,10\n")
    cases: dict[str, tuple[dict[str, object], float, float]] = {
        "sine": ({"amplitude": 2.0, "period": 4.0}, 1.0, 2.0),
        "step": ({"amplitude": 2.0, "start": 1.0}, 1.5, 2.0),
        "ramp": ({"slope": 2.0, "start": 1.0}, 2.0, 2.0),
        "pulse": ({"amplitude": 2.0, "width": 1.0, "period": 2.0}, 2.5, 2.0),
        "table": ({"file": "w.csv", "interpolation": "linear"}, 2.0, 2.0),
    }
    for kind, (params, t, expected) in cases.items():
        signal = make_signal(kind, params, tmp_path, 0.01)
        assert isinstance(signal, SIGNAL_KINDS[kind]) and isinstance(signal, Signal)
        assert signal.value(t) == pytest.approx(expected), kind


def test_make_signal_noise_sample_time_defaults_to_base_step(tmp_path: Path) -> None:
    noise = make_signal("noise", {"std": 1.0, "seed": 4}, tmp_path, 0.05)
    assert isinstance(noise, GaussianNoise) and noise.sample_time == 0.05
    given = make_signal("noise", {"std": 1.0, "seed": 4, "sample_time": 0.2}, tmp_path, 0.05)
    assert isinstance(given, GaussianNoise) and given.sample_time == 0.2


def test_make_signal_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="valid kinds: sine, step, ramp, pulse, noise, table"):
        make_signal("chirp", {}, tmp_path, 0.01)
    with pytest.raises(ValueError, match="unknown parameters frequency"):
        make_signal("sine", {"amplitude": 1.0, "frequency": 1.0}, tmp_path, 0.01)
    with pytest.raises(ValueError, match="period"):
        make_signal("sine", {"amplitude": 1.0}, tmp_path, 0.01)


@pytest.mark.parametrize("connected", [None, 0.0, -0.0, 1.5, -2.25, math.nan])
def test_an_input_manipulator_gives_the_connected_value_plus_the_signals_bitwise(connected) -> None:
    """With no events, the manipulator skips its signals outside the span of their windows: the
    value is still (connected or 0) + fsum of the signals, to the bit, at the window edges and
    between two windows too."""
    signals = (WindowedSine(amplitude=2.0, period=3.0, start=1.0, stop=2.0),
               Step(amplitude=-0.5, start=3.0, stop=4.0))
    manipulator = InputManipulator(signals)
    times = [0.0, 0.99, 1.0, 1.5, 2.0, 2.01, 2.5, 3.0, 4.0, 4.0 + 1e-12, 7.0]
    for t in times:
        want = (0.0 if connected is None else connected) + math.fsum([s.value(t) for s in signals])
        got = manipulator(t, connected)
        assert np.array_equal(np.float64(got), np.float64(want), equal_nan=True), t
        assert math.copysign(1.0, got) == math.copysign(1.0, want), t  # −0.0 stays −0.0


def test_the_scalar_value_of_a_signal_is_that_of_the_vector_evaluation() -> None:
    """value(t) takes the inside of the window directly; it is the element of values(t) to the bit."""
    signals = [WindowedSine(amplitude=32.04, period=10.0, start=15.0, stop=20.0),
               Ramp(slope=0.3, start=1.0, stop=9.0), Pulse(amplitude=1.0, period=0.5, width=0.2, start=0.0),
               GaussianNoise(std=0.4, sample_time=0.01, seed=3, start=0.0, stop=10.0),
               TableSignal(times=np.array([0.0, 2.0, 5.0]), samples=np.array([0.0, 1.0, -3.0]),
                           start=0.5, stop=6.0)]
    times = np.arange(0.0, 25.0, 0.01)
    for signal in signals:
        vector = signal.values(times)
        assert [signal.value(float(t)) for t in times] == vector.tolist(), type(signal).__name__
