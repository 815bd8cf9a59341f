"""MovingHorizonHinf without a plant: the sampling instants, (16) at an instant, a state saved
and restored, and reset. Measurements are the reference plus a fixed offset, so that every
instant solves (31) and the gain matters (the paper's start relaxes ε)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fmu_controller.config import MHHinfConfig
from fmu_controller.mh_hinf import MovingHorizonHinf, tracking_error
from plant_models import RobotParameters
from references.flat import EightReference

P = RobotParameters()
OFFSET = np.array([0.0, -0.3, 0.2, 0.1, 0.05])  # [m, m, rad, m/s, rad/s]


def controller(**config: object) -> MovingHorizonHinf:
    return MovingHorizonHinf(MHHinfConfig(**config), EightReference(P), P)


def measurement(ctrl: MovingHorizonHinf, t: float) -> np.ndarray:
    xi_d, _ = ctrl.reference.at(t)
    return xi_d + OFFSET * math.exp(-0.1 * t)


def outputs(ctrl: MovingHorizonHinf, times: np.ndarray) -> list[tuple]:
    out = []
    for t in times:
        o = ctrl.evaluate(float(t), measurement(ctrl, float(t)))
        out.append((*o.tau, *o.xi_d, o.status, o.gamma, o.eps, o.lyapunov_ratio, o.solves))
    return out


def same(a: list[tuple], b: list[tuple]) -> bool:
    return all(np.array_equal(np.array(x), np.array(y), equal_nan=True) for x, y in zip(a, b, strict=True))


def test_only_the_sampling_instants_solve_and_a_skipped_one_is_refused() -> None:
    ctrl = controller()
    first = ctrl.evaluate(0.0, measurement(ctrl, 0.0))
    assert first.solves >= 1 and ctrl.k == 1
    between = ctrl.evaluate(0.1, measurement(ctrl, 0.1))  # a communication point inside [t_0, t_1)
    assert between.solves == 0 and ctrl.k == 1
    assert np.array_equal(between.xi_d, ctrl.reference.at(0.1)[0])
    with pytest.raises(ValueError, match=r"sampling instant t_1 = 0.2 s was skipped \(now t = 0.3 s\)"):
        ctrl.evaluate(0.3, measurement(ctrl, 0.3))


def test_16_at_an_instant_uses_the_reference_at_that_instant() -> None:
    """u(t_k) = K_k (ξ − ξ_d(t_k)) + u_d(t_k), (16), clipped to ±τ_max; ξ_d(t_k) is output."""
    ctrl = controller()
    for t in np.arange(0.0, 2.01, 0.2):
        xi = measurement(ctrl, float(t))
        out = ctrl.evaluate(float(t), xi)
        xi_d, u_d = ctrl.reference.at(float(t))
        assert np.array_equal(out.xi_d, xi_d)
        u = np.clip(ctrl.K @ tracking_error(xi, xi_d) + u_d, -4.0, 4.0)
        assert np.allclose(out.tau, u, rtol=0, atol=1e-14)


def test_a_restored_state_continues_as_the_run_it_came_from() -> None:
    """get_state at t = 3 s (plain Python values: JSON), set_state into a fresh controller:
    the next 3 s are bitwise those of the run that went on."""
    times = np.round(np.arange(0.0, 6.01, 0.1), 10)
    a = controller()
    outputs(a, times[times <= 3.0])
    state = json.loads(json.dumps(a.get_state()))
    b = controller()
    b.set_state(state)
    assert b.get_state() == state and b.records == []
    later = times[times > 3.0]
    assert same(outputs(a, later), outputs(b, later))
    assert len(b.records) == len(a.records[-len(b.records):]) == 15


def test_reset_gives_the_run_of_a_fresh_controller() -> None:
    times = np.round(np.arange(0.0, 2.01, 0.1), 10)
    a = controller()
    first = outputs(a, times)
    a.reset()
    assert same(outputs(a, times), first)
    assert same(outputs(controller(), times), first)


def test_the_state_before_the_first_instant_restores_a_fresh_controller() -> None:
    """No solution yet (P is None): saved and restored, the controller starts as a fresh one."""
    times = np.round(np.arange(0.0, 1.01, 0.1), 10)
    a = controller()
    state = json.loads(json.dumps(a.get_state()))
    assert state["P"] is None and state["k"] == 0
    b = controller()
    outputs(b, times)
    b.set_state(state)
    assert b.P is None and b.get_state() == state
    assert same(outputs(b, times), outputs(a, times))


def test_config_bounds_are_exactly_the_documented_ones() -> None:
    """MHHinfConfig accepts the edge of every documented range and refuses one step past it,
    with the message that names the field (the scenario loader turns it into a key error)."""
    MHHinfConfig(ladder_steps=1, umax_grid=2, c_weights=(0.0, 0.0, 0.0, 0.0, 0.5), eps_step=1e-9)
    refused = [
        ({"ladder_steps": 0}, "MHHinfConfig.ladder_steps must be an integer ≥ 1, got 0"),
        ({"ladder_steps": True}, "MHHinfConfig.ladder_steps must be an integer ≥ 1, got True"),
        ({"umax_grid": 1}, "MHHinfConfig.umax_grid must be an integer ≥ 2, got 1"),
        ({"umax_grid": 2.0}, "MHHinfConfig.umax_grid must be an integer ≥ 2, got 2.0"),
        ({"c_weights": (0.0,) * 5}, "MHHinfConfig.c_weights must be 5 non-negative numbers, not all zero"),
        ({"c_weights": (1.0, -0.1, 1.0, 1.0, 1.0)}, "MHHinfConfig.c_weights must be 5 non-negative"),
        ({"c_weights": (1.0, math.nan, 1.0, 1.0, 1.0)}, "MHHinfConfig.c_weights must be 5 non-negative"),
        ({"c_weights": (1.0,) * 4}, "MHHinfConfig.c_weights must be 5 non-negative"),
        ({"c_weights": (1.0, math.inf, 1.0, 1.0, 1.0)}, "MHHinfConfig.c_weights must be 5 non-negative"),
        ({"Ts": 0.0}, "MHHinfConfig.Ts must be a positive finite number, got 0.0"),
        ({"r_c": math.inf}, "MHHinfConfig.r_c must be a positive finite number, got inf"),
    ]
    for change, message in refused:
        with pytest.raises(ValueError) as err:
            MHHinfConfig(**change)
        assert str(err.value).startswith(message), (change, str(err.value))


def test_a_reference_that_leaves_no_room_is_flagged() -> None:
    """u_jk,max of (13) below U_MAX_FLOOR: status bit 4 (check failed) with no tracking error,
    where (32) itself holds; with twice the floor of room the bit is not set."""
    from fmu_controller.base import Status
    from fmu_controller.mh_hinf import U_MAX_FLOOR

    probe = controller()
    peak = np.abs(probe.reference.sample(np.linspace(0.0, 0.2, 11)).u_d).max()
    for room, flagged in ((0.5 * U_MAX_FLOOR, True), (2.0 * U_MAX_FLOOR, False)):
        ctrl = controller(tau_max=peak + room)
        xi_d, _ = ctrl.reference.at(0.0)
        out = ctrl.evaluate(0.0, xi_d)  # on the reference: K x_e = 0, (32) holds
        assert bool(out.status & Status.CHECK_FAILED) == flagged, room  # (so little room that
        # (31) may have no solution at all: bit 8 then, as measured at 0.5 mN·m)


def test_no_solution_at_the_first_instant_keeps_k_zero(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every solve fails at t = 0: status bit 8, the gain K = 0 (2×5, so u = u_d), γ NaN and
    ε 0 as after reset; the next instant solves as S2 (P_0 from it)."""
    from fmu_controller.base import Status
    from fmu_controller.lmi import HinfLMI, LMISolution

    real = HinfLMI.solve
    failing = [True]

    def solve(self, data, native=True):
        if failing[0]:
            return LMISolution("infeasible", None, None, math.nan, math.nan, 0, 0.0, "forced")
        return real(self, data, native)

    monkeypatch.setattr(HinfLMI, "solve", solve)
    ctrl = controller()
    xi_d, u_d = ctrl.reference.at(0.0)
    out = ctrl.evaluate(0.0, xi_d + OFFSET)
    assert out.status & Status.SOLVER_FAILED and ctrl.P is None
    assert np.array_equal(out.tau, np.clip(u_d, -4.0, 4.0)) and math.isnan(out.gamma) and out.eps == 0.0
    failing[0] = False
    out = ctrl.evaluate(0.2, measurement(ctrl, 0.2))
    assert ctrl.P is not None and not out.status & Status.SOLVER_FAILED
    assert ctrl.p0 == ctrl.p == pytest.approx(float(ctrl.records[-1].x_e @ ctrl.P @ ctrl.records[-1].x_e))
