"""Flatness (33): ξ_d and u_d against finite differences, and u_d open-loop against ξ_d."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_models import RobotParameters, dynamics
from references.flat import EightReference, FlatReference, wrap_angle

ROBOT = RobotParameters()


@pytest.fixture(scope="module")
def eight() -> EightReference:
    return EightReference(ROBOT, a1=2.0, a2=0.5, a3=7.0)


def test_wrap_angle_interval() -> None:
    angles = np.array([-3 * np.pi, -np.pi, -1.0, 0.0, np.pi, 3 * np.pi + 0.1, 7.0])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped > -np.pi) and np.all(wrapped <= np.pi)
    assert np.allclose(np.cos(wrapped), np.cos(angles)) and np.allclose(np.sin(wrapped), np.sin(angles))
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)


def test_flat_derivatives_match_finite_differences(eight: EightReference) -> None:
    t = np.linspace(0.3, 80.0, 400)
    h = 1e-4
    f0, fp, fm = eight.flat_outputs(t), eight.flat_outputs(t + h), eight.flat_outputs(t - h)
    for rows_0, rows_p, rows_m in ((f0.x, fp.x, fm.x), (f0.y, fp.y, fm.y)):
        for order in range(3):
            fd = (rows_p[order] - rows_m[order]) / (2 * h)
            assert np.allclose(fd, rows_0[order + 1], atol=1e-7, rtol=1e-6)


def test_state_and_input_match_finite_differences(eight: EightReference) -> None:
    """φ̇_d = ω_d, and v̇_d, ω̇_d give u_d through (1): β1 s1 = v̇_d, β2 s2 = ω̇_d."""
    t = np.linspace(0.3, 80.0, 400)
    h = 1e-5
    s0, sp, sm = eight.sample(t), eight.sample(t + h), eight.sample(t - h)
    d_xi = (sp.xi_d - sm.xi_d) / (2 * h)
    x0 = s0.xi_d
    assert np.allclose(d_xi[:, 0], x0[:, 3] * np.cos(x0[:, 2]), atol=1e-6)  # ẋ = v cos φ
    assert np.allclose(d_xi[:, 1], x0[:, 3] * np.sin(x0[:, 2]), atol=1e-6)  # ẏ = v sin φ
    assert np.allclose(d_xi[:, 2], x0[:, 4], atol=1e-5)  # φ̇ = ω
    tau_sum, tau_diff = s0.u_d.sum(axis=1), s0.u_d[:, 0] - s0.u_d[:, 1]
    assert np.allclose(d_xi[:, 3], ROBOT.beta1 * tau_sum, atol=1e-6)  # v̇ = β1(τ1+τ2)
    assert np.allclose(d_xi[:, 4], ROBOT.beta2 * tau_diff, atol=1e-5)  # ω̇ = β2(τ1−τ2)


def test_heading_is_continuous_and_independent_of_call_order(eight: EightReference) -> None:
    t = np.arange(0.0, 100.0, 0.01)
    phi = eight.sample(t).xi_d[:, 2]
    assert np.max(np.abs(np.diff(phi))) < 0.1  # no 2π jumps
    assert np.ptp(phi) > np.pi  # the eight's heading really does cross ±π
    late_first = EightReference(ROBOT)
    assert late_first.at(90.0)[0][2] == pytest.approx(eight.at(90.0)[0][2])


def test_paper_reference_is_within_the_torque_limit(eight: EightReference) -> None:
    u_d = eight.sample(np.arange(0.0, 88.0, 0.01)).u_d
    assert np.abs(u_d).max() < ROBOT.tau_max  # Section IV: a1, a2, a3 chosen so that u_d respects (2)


def assert_open_loop_follows(reference: FlatReference, horizon: float) -> None:
    """u_d(t) fed to the model (1) from ξ_d(0) stays on ξ_d within 1e-5 over [0, horizon] s."""

    def rhs(t: float, xi: np.ndarray) -> np.ndarray:
        return dynamics(xi, reference.at(t)[1], np.zeros(2), ROBOT)

    t_eval = np.linspace(0.0, horizon, round(10 * horizon) + 1)
    sol = solve_ivp(rhs, (0.0, horizon), reference.at(0.0)[0], t_eval=t_eval, rtol=1e-10, atol=1e-12)
    xi_d = reference.sample(t_eval).xi_d
    assert np.max(np.hypot(sol.y[0] - xi_d[:, 0], sol.y[1] - xi_d[:, 1])) < 1e-5
    assert np.max(np.abs(wrap_angle(sol.y[2] - xi_d[:, 2]))) < 1e-5
    assert np.max(np.abs(sol.y[3:] - xi_d[:, 3:].T)) < 1e-5


def test_open_loop_u_d_reproduces_xi_d(eight: EightReference) -> None:
    """u_d(t) fed to the model (1) from ξ_d(0) stays on ξ_d over the 50 s path."""
    assert_open_loop_follows(eight, 50.0)


def test_invalid_parameters_and_times_are_refused() -> None:
    with pytest.raises(ValueError, match="a3"):
        EightReference(ROBOT, a3=0.0)
    with pytest.raises(ValueError, match="non-negative"):
        EightReference(ROBOT).sample(-1.0)
