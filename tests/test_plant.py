"""The robot model (1), saturation (2) and the RK4 integrator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_models import Robot, RobotParameters, dynamics, rk4_advance, saturate

P = RobotParameters()


def test_beta_of_labmate() -> None:
    assert P.beta1 == pytest.approx(1 / (0.075 * 80))
    assert P.beta2 == pytest.approx(0.325 / (0.075 * 2))
    assert (P.beta3, P.beta4) == (pytest.approx(1 / 80), pytest.approx(0.5))


def test_dynamics_is_eq_1() -> None:
    xi = np.array([1.0, 2.0, 0.3, 0.5, -0.2])
    d = dynamics(xi, np.array([1.0, 0.5]), np.array([2.0, -1.0]), P)
    expected = [0.5 * math.cos(0.3), 0.5 * math.sin(0.3), -0.2,
                P.beta1 * 1.5 + P.beta3 * 2.0, P.beta2 * 0.5 + P.beta4 * -1.0]
    assert np.allclose(d, expected)


def test_saturation_clips_each_torque() -> None:
    assert np.array_equal(saturate(np.array([5.0, -7.0]), 4.0), [4.0, -4.0])
    assert np.array_equal(saturate(np.array([3.0, -1.0]), 4.0), [3.0, -1.0])


def test_rk4_is_fourth_order() -> None:
    """Halving the step cuts the error by about 2⁴ on a turning, accelerating robot."""
    xi0 = np.array([0.0, 0.0, 0.0, 0.5, 0.8])
    tau, w = np.array([0.3, -0.2]), np.zeros(2)
    exact = rk4_advance(xi0, tau, w, P, 2.0, 1e-4)
    e1 = np.abs(rk4_advance(xi0, tau, w, P, 2.0, 0.1) - exact).max()
    e2 = np.abs(rk4_advance(xi0, tau, w, P, 2.0, 0.05) - exact).max()
    assert 12 < e1 / e2 < 20


def rk4_on_arrays(xi, tau, w, p, duration, step) -> np.ndarray:
    """Classical RK4 written on (5,) arrays with :func:`dynamics`, the textbook form."""
    n = max(1, math.ceil(duration / step - 1e-9))
    h = duration / n
    x = np.array(xi, dtype=float)
    for _ in range(n):
        k1 = dynamics(x, tau, w, p)
        k2 = dynamics(x + 0.5 * h * k1, tau, w, p)
        k3 = dynamics(x + 0.5 * h * k2, tau, w, p)
        k4 = dynamics(x + h * k3, tau, w, p)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def test_rk4_on_floats_gives_the_doubles_of_rk4_on_arrays() -> None:
    """rk4_advance and Robot.do_step (plain floats, for speed) against the array form, to the bit."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        p = RobotParameters(m=rng.uniform(10, 100), I=rng.uniform(0.5, 5), tau_max=rng.uniform(1, 5))
        xi, tau, w = rng.normal(size=5) * 3, rng.normal(size=2) * 4, rng.normal(size=2) * 20
        duration, step = rng.choice([0.01, 0.013, 0.2]), rng.choice([1e-3, 3e-3])
        assert np.array_equal(rk4_advance(xi, tau, w, p, duration, step),
                              rk4_on_arrays(xi, tau, w, p, duration, step))
        robot = Robot(p, xi, integration_step=step)
        robot.set_inputs(tau, w)
        robot.do_step(duration)
        want = rk4_on_arrays(xi, saturate(tau, p.tau_max), w, p, duration, step)
        assert np.array_equal(robot.xi, want)
        assert np.array_equal(robot.tau_applied, saturate(tau, p.tau_max))


def test_robot_applies_saturated_torque_and_holds_inputs() -> None:
    robot = Robot(P, [0, 0, 0, 0, 0], integration_step=1e-3)
    robot.set_inputs(np.array([10.0, 10.0]), np.zeros(2))
    assert np.array_equal(robot.tau_applied, [4.0, 4.0])
    robot.do_step(0.5)
    assert robot.xi[3] == pytest.approx(P.beta1 * 8.0 * 0.5)  # v = β1 (4 + 4) t, not with 20 N·m
    assert robot.time == pytest.approx(0.5)
    robot.reset()
    assert np.array_equal(robot.xi, np.zeros(5)) and np.array_equal(robot.tau_cmd, np.zeros(2))


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="m must be"):
        RobotParameters(m=0.0)
    with pytest.raises(ValueError, match="integration_step"):
        Robot(P, [0] * 5, integration_step=-1.0)
    with pytest.raises(ValueError, match="initial state"):
        Robot(P, [0, 0, float("nan"), 0, 0])


def test_the_robot_fmus_outputs_follow_every_change_of_state_inputs_and_tunable_limit() -> None:
    """WMRPlant computes its outputs once per change: a step, new inputs, a retuned tau_max
    (the applied torque changes with no new input) and a restored FMU state each show at the
    next read; reads in between give the same values."""
    from fmus.plant import WMRPlant

    plant = WMRPlant(instance_name="plant")
    vr = {v.name: v.value_reference for v in plant.vars.values()}
    outputs = [vr[n] for n in ("x", "v", "tau1_applied", "tau2_applied")]
    plant.setup_experiment(0.0)
    plant.enter_initialization_mode()
    plant.exit_initialization_mode()
    plant.set_real([vr["tau1"], vr["tau2"]], [3.0, 5.0])
    assert plant.get_real(outputs) == [0.0, 0.0, 3.0, 4.0]  # saturated at tau_max = 4
    assert plant.do_step(0.0, 0.01)
    moved = plant.get_real(outputs)
    assert moved[0] > 0.0 and moved[1] > 0.0 and moved == plant.get_real(outputs)
    state = plant._get_fmu_state()
    plant.set_real([vr["tau_max"]], [2.0])  # tunable: the applied torques at once
    assert plant.get_real(outputs)[2:] == [2.0, 2.0]
    plant.set_real([vr["tau1"]], [1.0])
    assert plant.get_real(outputs)[2:] == [1.0, 2.0]
    assert plant.do_step(0.01, 0.01)
    assert plant.get_real(outputs)[:2] != moved[:2]
    plant._set_fmu_state(state)
    assert plant.get_real(outputs) == moved
