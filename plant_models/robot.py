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


def _clip(value: float, limit: float) -> float:
    """One torque through (2), as :func:`saturate` does it, on a float [N·m]."""
    return min(max(value, -limit), limit)


def _rk4_floats(
    state: tuple[float, float, float, float, float], dv: float, domega: float, n: int, h: float
) -> tuple[float, float, float, float, float]:
    """``n`` classical RK4 steps of length ``h`` [s] of eq. (1) on plain floats.

    ``dv``, ``domega`` are the accelerations of (1) [m/s², rad/s²], constant while the
    inputs are held. Every operation is the one the array form (``dynamics`` on (5,) arrays,
    ``x + 0.5 h k1`` …, ``x + h/6 (k1 + 2 k2 + 2 k3 + k4)``) does per component, in the same
    order, so both give the same doubles; the stages' x and y are left out, as (1) does not
    depend on them.
    """
    x, y, phi, v, omega = state
    half = 0.5 * h
    sixth = h / 6.0
    # v and ω advance the same way at every sub-step: their stage values are fixed offsets.
    v_half, v_full = half * dv, h * dv
    omega_half, omega_full = half * domega, h * domega
    dv_sum = sixth * (((dv + 2.0 * dv) + 2.0 * dv) + dv)
    domega_sum = sixth * (((domega + 2.0 * domega) + 2.0 * domega) + domega)
    cos, sin = math.cos, math.sin
    for _ in range(n):
        # k1 at ξ; k2 at ξ + h/2 k1; k3 at ξ + h/2 k2; k4 at ξ + h k3 (only x', y', φ' vary)
        k1p = omega
        v2, phi2, k2p = v + v_half, phi + half * k1p, omega + omega_half
        phi3, k3p = phi + half * k2p, omega + omega_half
        v4, phi4, k4p = v + v_full, phi + h * k3p, omega + omega_full
        k1x, k1y = v * cos(phi), v * sin(phi)
        k2x, k2y = v2 * cos(phi2), v2 * sin(phi2)
        k3x, k3y = v2 * cos(phi3), v2 * sin(phi3)
        k4x, k4y = v4 * cos(phi4), v4 * sin(phi4)
        x = x + sixth * (((k1x + 2.0 * k2x) + 2.0 * k3x) + k4x)
        y = y + sixth * (((k1y + 2.0 * k2y) + 2.0 * k3y) + k4y)
        phi = phi + sixth * (((k1p + 2.0 * k2p) + 2.0 * k3p) + k4p)
        v = v + dv_sum
        omega = omega + domega_sum
    return x, y, phi, v, omega


def _accelerations(tau0: float, tau1: float, w0: float, w1: float, p: RobotParameters) -> tuple[float, float]:
    """(v̇, ω̇) of eq. (1) for torques τ1, τ2 [N·m] and disturbances w1 [N], w2 [N·m]."""
    return p.beta1 * (tau0 + tau1) + p.beta3 * w0, p.beta2 * (tau0 - tau1) + p.beta4 * w1


def _substeps(duration: float, step: float) -> tuple[int, float]:
    """ceil(duration/step) equal sub-steps and their length [s]."""
    n = max(1, math.ceil(duration / step - 1e-9))
    return n, duration / n


def rk4_advance(
    xi: np.ndarray, tau: np.ndarray, w: np.ndarray, p: RobotParameters, duration: float, step: float
) -> np.ndarray:
    """Advance (1) by ``duration`` seconds with ``tau`` and ``w`` held, by classical RK4.

    The interval is cut into ceil(duration/step) equal sub-steps (so no sub-step is
    longer than ``step`` [s]). ``xi`` (5,), ``tau`` (2,) [N·m], ``w`` (2,); returns the
    new (5,) state, the same doubles as RK4 on (5,) arrays with :func:`dynamics`.
    """
    n, h = _substeps(duration, step)
    dv, domega = _accelerations(float(tau[0]), float(tau[1]), float(w[0]), float(w[1]), p)
    state = tuple(float(c) for c in xi)
    return np.array(_rk4_floats(state, dv, domega, n, h))  # type: ignore[arg-type]


class Robot:
    """The simulated robot: state, saturation and integration, without any FMI.

    Args:
        params: the robot's true parameters (may differ from a controller's model).
        xi0: (5,) initial state [x m, y m, φ rad, v m/s, ω rad/s].
        integration_step: longest internal RK4 step [s]; 1 ms by default.

    Inputs are set with :meth:`set_inputs`; :meth:`do_step` advances with them held.
    ``tau_applied`` is the saturated torque, a direct function of the commanded one.
    """

    def __init__(
        self, params: RobotParameters, xi0: Sequence[float] | np.ndarray, integration_step: float = 1e-3
    ) -> None:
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

    def set_inputs(self, tau_cmd: Sequence[float] | np.ndarray, w: Sequence[float] | np.ndarray) -> None:
        """Set the commanded torques (2,) [N·m] and disturbances (2,) [w1 N, w2 N·m]."""
        self.tau_cmd = np.array(tau_cmd, dtype=float)  # copies
        self.w = np.array(w, dtype=float)

    @property
    def tau_applied(self) -> np.ndarray:
        """(2,) torques after actuator saturation (2) [N·m]."""
        return np.array((self.applied_torque(0), self.applied_torque(1)))

    def applied_torque(self, j: int) -> float:
        """The torque of wheel j (0 or 1) after actuator saturation (2) [N·m]."""
        return _clip(float(self.tau_cmd[j]), self.params.tau_max)

    def do_step(self, duration: float) -> None:
        """Advance by ``duration`` seconds with the current inputs held."""
        p = self.params
        tau, w = self.tau_cmd, self.w
        accel = _accelerations(
            _clip(float(tau[0]), p.tau_max), _clip(float(tau[1]), p.tau_max), float(w[0]), float(w[1]), p
        )
        n, h = _substeps(duration, self.integration_step)
        state = _rk4_floats(tuple(self.xi.tolist()), *accel, n, h)
        self.xi = np.array(state)
        self.time += duration
