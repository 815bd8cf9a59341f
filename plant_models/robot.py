"""The robot model (1), actuator saturation (2), and a fixed-step RK4 integrator."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plant_models.parameters import RobotParameters

#: Names and units of the state ξ = [x, y, φ, v, ω] of eq. (1).
STATE_NAMES: tuple[str, ...] = ("x", "y", "phi", "v", "omega")
STATE_UNITS: tuple[str, ...] = ("m", "m", "rad", "m/s", "rad/s")
#: What each state component is, for descriptions.
STATE_TEXT: tuple[str, ...] = (
    "position x", "position y", "heading φ", "linear velocity v", "angular velocity ω",
)


def dynamics(xi: np.ndarray, tau: np.ndarray, w: np.ndarray, p: RobotParameters) -> np.ndarray:
    """Right-hand side of eq. (1).

    Args:
        xi: (5,) state [x m, y m, φ rad, v m/s, ω rad/s].
        tau: (2,) wheel torques [τ1, τ2] actually applied [N·m].
        w: (2,) disturbances [w1 N, w2 N·m].
        p: robot parameters.

    Returns:
        (5,) time derivative ξ̇.
    """
    _, _, phi, v, omega = xi
    return np.array(
        (
            v * math.cos(phi),
            v * math.sin(phi),
            omega,
            p.beta1 * (tau[0] + tau[1]) + p.beta3 * w[0],
            p.beta2 * (tau[0] - tau[1]) + p.beta4 * w[1],
        )
    )


def saturate(tau: np.ndarray, tau_max: float) -> np.ndarray:
    """Actuator saturation (2): clip each torque to [−tau_max, tau_max] [N·m]; shape kept."""
    return np.clip(tau, -tau_max, tau_max)


def rk4_advance(
    xi: np.ndarray, tau: np.ndarray, w: np.ndarray, p: RobotParameters, duration: float, step: float
) -> np.ndarray:
    """Advance (1) by ``duration`` seconds with ``tau`` and ``w`` held, by classical RK4.

    The interval is cut into ceil(duration/step) equal sub-steps (so no sub-step is
    longer than ``step`` [s]). Returns the new (5,) state.
    """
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


class Robot:
    """The simulated robot: state, saturation and integration, without any FMI.

    Args:
        params: the robot's true parameters (may differ from a controller's model).
        xi0: (5,) initial state [x m, y m, φ rad, v m/s, ω rad/s].
        integration_step: longest internal RK4 step [s]; 1 ms by default.

    Inputs are set with :meth:`set_inputs`; :meth:`do_step` advances with them held.
    ``tau_applied`` is the saturated torque, a direct function of the commanded one.
    """

    def __init__(self, params: RobotParameters, xi0: Sequence[float], integration_step: float = 1e-3) -> None:
        if not (math.isfinite(integration_step) and integration_step > 0):
            raise ValueError(f"integration_step must be positive and finite [s], got {integration_step!r}")
        xi0_arr = np.asarray(xi0, dtype=float)
        if xi0_arr.shape != (5,) or not np.all(np.isfinite(xi0_arr)):
            raise ValueError(f"the initial state must be 5 finite numbers, got {xi0!r}")
        self.params = params
        self.integration_step = float(integration_step)
        self._xi0 = xi0_arr
        self.reset()

    def reset(self) -> None:
        """Return to the initial state with zero inputs."""
        self.time = 0.0
        self.xi = self._xi0.copy()
        self.tau_cmd = np.zeros(2)
        self.w = np.zeros(2)

    def set_inputs(self, tau_cmd: np.ndarray, w: np.ndarray) -> None:
        """Set the commanded torques (2,) [N·m] and disturbances (2,) [w1 N, w2 N·m]."""
        self.tau_cmd = np.asarray(tau_cmd, dtype=float).copy()
        self.w = np.asarray(w, dtype=float).copy()

    @property
    def tau_applied(self) -> np.ndarray:
        """(2,) torques after actuator saturation (2) [N·m]."""
        return saturate(self.tau_cmd, self.params.tau_max)

    def do_step(self, duration: float) -> None:
        """Advance by ``duration`` seconds with the current inputs held."""
        self.xi = rk4_advance(self.xi, self.tau_applied, self.w, self.params, duration, self.integration_step)
        self.time += duration
