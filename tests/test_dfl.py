"""Tests of the dynamic feedback linearisation controller, eqs. (34)–(35)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.base import Status
from fmu_controller.config import DFL_GAIN_SETS, DFLConfig
from fmu_controller.dfl import DFLController
from plant_models.parameters import RobotParameters
from plant_models.robot import Robot
from references.flat import EightReference

STEP = 0.01  # communication step of plant and controller [s]
PAPER_ERROR0 = np.array([0.0, -1.0, math.pi / 10, 0.6, 0.4])  # ξ_e(0) of Section IV


def _controller(config: DFLConfig = DFL_GAIN_SETS["A"]) -> tuple[DFLController, EightReference]:
    params = RobotParameters()
    reference = EightReference(params)
    return DFLController(config, reference, params), reference


def _paper_disturbance(t: float) -> np.ndarray:
    """w of Section IV: windowed sines on 15 s ≤ t ≤ 20 s, (2,) [N, N·m]."""
    if 15.0 <= t <= 20.0:
        return np.array((32.04, 18.50)) * math.sin(2.0 * math.pi * t / 10.0)
    return np.zeros(2)


def _closed_loop(
    config: DFLConfig, error0: np.ndarray, duration: float, disturbed: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot and controller at every STEP point.

    Returns times (n,), position errors |(x, y) − (x_d, y_d)| (n,) [m], status (n,).
    """
    controller, reference = _controller(config)
    xi_d0, _ = reference.at(0.0)
    robot = Robot(RobotParameters(), xi_d0 + error0)
    n = round(duration / STEP) + 1
    times, errors, status = np.empty(n), np.empty(n), np.empty(n, dtype=int)
    for k in range(n):
        t = k * STEP
        out = controller.evaluate(t, robot.xi)
        times[k], errors[k], status[k] = t, math.hypot(*(robot.xi[:2] - out.xi_d[:2])), out.status
        w = _paper_disturbance(t) if disturbed else np.zeros(2)
        robot.set_inputs(out.tau, w)
        robot.do_step(STEP)
    return times, errors, status


def test_reset_starts_from_reference_torque_sum() -> None:
    controller, reference = _controller()
    _, u_d = reference.at(0.0)
    state = controller.get_state()
    assert state["eta"] == pytest.approx(u_d[0] + u_d[1], rel=1e-12)
    assert state["started"] == 0 and state["time"] == 0.0


@pytest.mark.parametrize("t", [0.0, 3.3, 20.0, 27.1])
def test_on_reference_the_law_gives_the_reference_torque(t: float) -> None:
    """On ξ_d(t) with η = s1(t) every error term of (35) vanishes and (34) returns u_d(t) (33)."""
    controller, reference = _controller()
    xi_d, u_d = reference.at(t)
    assert xi_d[3] > controller.config.v_min  # away from the guard
    controller.set_state({"eta": float(u_d[0] + u_d[1]), "eta_dot": 0.0, "time": t, "started": 1})
    out = controller.evaluate(t, xi_d)
    np.testing.assert_allclose(out.tau, u_d, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(out.xi_d, xi_d)
    assert out.status == Status.OK
    assert math.isnan(out.gamma) and math.isnan(out.lyapunov_ratio)
    assert out.eps == 0.0 and out.solve_time == 0.0 and out.solves == 0 and out.iterations == 0


def test_tracks_from_the_reference_within_a_few_millimetres() -> None:
    times, errors, status = _closed_loop(DFL_GAIN_SETS["A"], np.zeros(5), 20.0)
    # The lobe tip near t = 11 s is slower than v_min = 0.05 m/s: the guard acts there and
    # costs a little accuracy, but the error stays within a few millimetres.
    guarded = (status & Status.LOW_SPEED_GUARD) != 0
    assert guarded.any() and np.all((times[guarded] > 9.0) & (times[guarded] < 13.0))
    assert errors.max() < 4e-3


def test_without_the_guard_on_the_reference_the_error_is_sub_millimetre() -> None:
    _, errors, status = _closed_loop(DFLConfig(v_min=0.01), np.zeros(5), 20.0)
    assert not np.any(status & Status.LOW_SPEED_GUARD)
    assert errors.max() < 5e-4


@pytest.mark.slow
@pytest.mark.parametrize("name", ["A", "B", "C"])
@pytest.mark.parametrize("disturbed", [False, True])
def test_converges_from_the_paper_initial_error(name: str, disturbed: bool) -> None:
    times, errors, _ = _closed_loop(DFL_GAIN_SETS[name], PAPER_ERROR0, 50.0, disturbed)
    assert errors[0] == pytest.approx(1.0)
    late = errors[times >= 40.0]
    assert late.max() < 1e-3 * errors[0]
    if disturbed:
        # The disturbance of 15–20 s pushes the robot off by decimetres before it recovers.
        assert errors[(times >= 15.0) & (times <= 21.0)].max() > 0.1


def _guard_state(v: float) -> tuple[np.ndarray, float]:
    xi = np.array((0.02, -0.01, 0.3, v, 0.05))
    return xi, 1.7


@pytest.mark.parametrize("v", [0.01, 0.0, -0.01])
def test_low_speed_guard_scales_the_torque_difference(v: float) -> None:
    t = 2.0
    xi, eta = _guard_state(v)
    state = {"eta": eta, "eta_dot": 0.0, "time": t, "started": 1}
    guarded, _ = _controller(DFLConfig(v_min=0.05))
    guarded.set_state(state)
    out = guarded.evaluate(t, xi)
    assert out.status & Status.LOW_SPEED_GUARD
    assert np.all(np.isfinite(out.tau))
    # Same torque sum η; the difference is divided by ±v_min instead of v (34).
    assert out.tau[0] + out.tau[1] == pytest.approx(eta, rel=1e-12)
    if v != 0.0:
        free, _ = _controller(DFLConfig(v_min=1e-4))
        free.set_state(state)
        ref_out = free.evaluate(t, xi)
        assert not ref_out.status & Status.LOW_SPEED_GUARD
        diff_free = ref_out.tau[0] - ref_out.tau[1]
        assert out.tau[0] - out.tau[1] == pytest.approx(diff_free * abs(v) / 0.05, rel=1e-9)
    else:
        # v = 0 divides by +v_min: the same as a tiny positive speed, opposite to a tiny negative one.
        diffs = {}
        for sign in (1.0, -1.0):
            other, _ = _controller(DFLConfig(v_min=0.05))
            other.set_state(state)
            xi_other = xi.copy()
            xi_other[3] = sign * 1e-300
            tau = other.evaluate(t, xi_other).tau
            diffs[sign] = tau[0] - tau[1]
        diff = out.tau[0] - out.tau[1]
        assert abs(diff) > 1.0
        assert diff == pytest.approx(diffs[1.0], rel=1e-12)
        assert diff == pytest.approx(-diffs[-1.0], rel=1e-12)


def test_guard_is_off_above_v_min() -> None:
    controller, _ = _controller(DFLConfig(v_min=0.05))
    xi, _ = _guard_state(0.06)
    assert controller.evaluate(0.0, xi).status == Status.OK


def test_eta_is_advanced_by_held_derivative() -> None:
    controller, reference = _controller()
    xi0 = reference.at(0.0)[0] + PAPER_ERROR0
    controller.evaluate(0.0, xi0)
    before = controller.get_state()
    assert before["eta_dot"] != 0.0
    controller.evaluate(0.25, xi0)
    after = controller.get_state()
    assert after["eta"] == pytest.approx(before["eta"] + 0.25 * before["eta_dot"], rel=1e-12)
    assert after["time"] == 0.25


def test_state_round_trip_reproduces_outputs_exactly() -> None:
    original, reference = _controller(DFL_GAIN_SETS["B"])
    robot = Robot(RobotParameters(), reference.at(0.0)[0] + PAPER_ERROR0)
    for k in range(150):
        out = original.evaluate(k * STEP, robot.xi)
        robot.set_inputs(out.tau, np.zeros(2))
        robot.do_step(STEP)
    state = original.get_state()
    assert all(type(value) in (float, int) for value in state.values())

    copy, _ = _controller(DFL_GAIN_SETS["B"])
    copy.set_state(dict(state))
    for k in range(150, 200):
        a = original.evaluate(k * STEP, robot.xi)
        b = copy.evaluate(k * STEP, robot.xi)
        np.testing.assert_array_equal(a.tau, b.tau)
        assert a.status == b.status
        robot.set_inputs(a.tau, np.zeros(2))
        robot.do_step(STEP)
    assert original.get_state() == copy.get_state()


def test_set_state_rejects_incomplete_or_non_finite() -> None:
    controller, _ = _controller()
    state = controller.get_state()
    with pytest.raises(ValueError, match="eta_dot"):
        controller.set_state({k: v for k, v in state.items() if k != "eta_dot"})
    with pytest.raises(ValueError, match="eta"):
        controller.set_state({**state, "eta": float("nan")})


def test_second_call_at_the_same_time_is_idempotent() -> None:
    twice, reference = _controller()
    once, _ = _controller()
    xi = reference.at(0.0)[0] + PAPER_ERROR0
    for controller, calls in ((twice, 2), (once, 1)):
        controller.evaluate(0.0, xi)
        outs = [controller.evaluate(0.1, xi) for _ in range(calls)]
        if calls == 2:
            np.testing.assert_array_equal(outs[0].tau, outs[1].tau)
    assert twice.get_state() == once.get_state()
    np.testing.assert_array_equal(twice.evaluate(0.2, xi).tau, once.evaluate(0.2, xi).tau)


def test_time_going_backwards_raises() -> None:
    controller, reference = _controller()
    xi = reference.at(0.0)[0]
    controller.evaluate(1.0, xi)
    with pytest.raises(ValueError, match="backwards"):
        controller.evaluate(0.5, xi)


def test_reset_restores_the_initial_behaviour() -> None:
    controller, reference = _controller()
    xi = reference.at(0.0)[0] + PAPER_ERROR0
    first = controller.evaluate(0.0, xi).tau
    controller.evaluate(1.0, xi)
    controller.reset()
    np.testing.assert_array_equal(controller.evaluate(0.0, xi).tau, first)


@pytest.mark.parametrize("index, name", [(0, "x"), (2, "phi"), (4, "omega")])
def test_non_finite_state_is_rejected_by_name(index: int, name: str) -> None:
    controller, reference = _controller()
    xi = reference.at(0.0)[0].copy()
    xi[index] = math.inf if index else math.nan
    with pytest.raises(ValueError, match=f"'{name}'"):
        controller.evaluate(0.0, xi)
    assert controller.get_state()["started"] == 0
