"""The comparison controller of Section IV: dynamic feedback linearisation, eqs. (34)–(35).

The compensator state is η = τ1 + τ2. With it the robot (1) seen from its flat outputs
(x, y) is a chain of three integrators, x⃛ = v1 and y⃛ = v2, and (35) places the poles of
the tracking error of that chain. The law divides by the speed v; where |v| < v_min a
low-speed guard divides by ±v_min instead and raises :attr:`Status.LOW_SPEED_GUARD`.

The host evaluates the controller at communication points t_0 = 0 < t_1 < …; between two
points η is advanced by explicit Euler with the η̇ computed at the earlier point (η̇ is held
over the communication step). The commanded torque is not limited, as in the paper's
comparison: the robot's actuators saturate it.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_controller.base import ControllerOutput, Status, same_instant
from fmu_controller.config import DFLConfig
from plant_models.parameters import RobotParameters
from plant_models.robot import STATE_NAMES
from references.flat import FlatReference

#: Keys of the dictionary of :meth:`DFLController.get_state`.
STATE_KEYS: tuple[str, ...] = ("eta", "eta_dot", "time", "started")


class DFLController:
    """Dynamic feedback linearisation tracking controller, eqs. (34)–(35).

    Args:
        config: gains k_a, k_p, k_d and the low-speed guard v_min.
        reference: the flat reference (x_d(t), y_d(t)) to track.
        model: the controller's own robot model; gives β1, β2 in (34).

    Satisfies :class:`fmu_controller.base.Controller`.
    """

    def __init__(
        self, config: DFLConfig, reference: FlatReference, model: RobotParameters, start_time: float = 0.0
    ) -> None:
        self.config = config
        self.reference = reference
        self.model = model
        self.start_time = float(start_time)
        self._eta0 = self._initial_eta()
        self.reset()

    def _initial_eta(self) -> float:
        """η(t0) = s1(t0) = τ1_d(t0) + τ2_d(t0) of the reference, eq. (33) [N·m]."""
        _, u_d = self.reference.at(self.start_time)
        return float(u_d[0] + u_d[1])

    def reset(self) -> None:
        """η = s1(t0), time = t0, and no held η̇ (the next call advances nothing)."""
        self._eta = self._eta0
        self._eta_dot = 0.0
        self._time = self.start_time
        self._started = False

    def get_state(self) -> dict[str, float]:
        """Everything the next :meth:`evaluate` depends on, as plain numbers.

        Keys: ``eta`` η [N·m], ``eta_dot`` held η̇ [N·m/s], ``time`` the last
        communication point [s], ``started`` 1 once evaluate has been called, else 0.
        """
        return {
            "eta": float(self._eta),
            "eta_dot": float(self._eta_dot),
            "time": float(self._time),
            "started": int(self._started),
        }

    def set_state(self, state: dict[str, float]) -> None:
        """Restore a state returned by :meth:`get_state`."""
        missing = [k for k in STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"DFLController state lacks {missing}")
        values = {k: float(state[k]) for k in STATE_KEYS}
        for key, value in values.items():
            if not math.isfinite(value):
                raise ValueError(f"DFLController state {key!r} must be finite, got {value!r}")
        if values["started"] not in (0.0, 1.0):
            raise ValueError(f"DFLController state 'started' must be 0 or 1, got {state['started']!r}")
        self._eta = values["eta"]
        self._eta_dot = values["eta_dot"]
        self._time = values["time"]
        self._started = values["started"] == 1.0

    def evaluate(self, t: float, xi: np.ndarray) -> ControllerOutput:
        """Torque for the communication point ``t`` [s] from the measured state ``xi``.

        Args:
            t: time [s], not earlier than the previous call.
            xi: (5,) measured state [x m, y m, φ rad, v m/s, ω rad/s].

        Returns:
            The torque (2,) [N·m] of (34) (unbounded) and the reference ξ_d(t) (5,).

        A second call at the same ``t`` does not advance η again; with the same ``xi``
        it returns the same output.
        """
        t = float(t)
        xi = self._checked_state(xi)
        if not math.isfinite(t):
            raise ValueError(f"the time must be finite, got {t!r}")
        if self._started and same_instant(t, self._time):
            t = self._time  # the same instant: η is not advanced again
        elif self._started and t < self._time:
            raise ValueError(f"time went backwards: evaluate at t = {t} s after t = {self._time} s")
        if self._started:
            # Zero-order hold of η̇ over the communication step, explicit Euler.
            self._eta += self._eta_dot * (t - self._time)
        self._time = t
        self._started = True

        sample = self.reference.sample(t)
        tau, self._eta_dot, guarded = self._law(xi, sample.flat.x[:, 0], sample.flat.y[:, 0])
        status = Status.LOW_SPEED_GUARD if guarded else Status.OK
        return ControllerOutput(
            tau=tau,
            xi_d=sample.xi_d[0].copy(),
            status=int(status),
            gamma=float("nan"),
            eps=0.0,
            lyapunov_ratio=float("nan"),
            solve_time=0.0,
            solves=0,
            iterations=0,
        )

    def _law(self, xi: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Eqs. (34)–(35) at one instant.

        Args:
            xi: (5,) state [x, y, φ, v, ω].
            fx: (4,) x_d, ẋ_d, ẍ_d, x⃛_d.
            fy: (4,) y_d, ẏ_d, ÿ_d, y⃛_d.

        Returns:
            Torques (2,) [N·m], η̇ [N·m/s], and whether the low-speed guard acted.
        """
        x, y, phi, v, omega = (float(c) for c in xi)
        b1, b2 = self.model.beta1, self.model.beta2
        k_a, k_p, k_d = self.config.k_a, self.config.k_p, self.config.k_d
        eta = self._eta
        c, s = math.cos(phi), math.sin(phi)

        # Flat outputs of the robot and their derivatives, from (1) with v̇ = β1 η.
        dx, dy = v * c, v * s
        ddx = b1 * eta * c - v * omega * s
        ddy = b1 * eta * s + v * omega * c

        # (35): the new inputs of the chains x⃛ = v1, y⃛ = v2.
        v1 = fx[3] + k_a * (fx[2] - ddx) + k_p * (fx[1] - dx) + k_d * (fx[0] - x)
        v2 = fy[3] + k_a * (fy[2] - ddy) + k_p * (fy[1] - dy) + k_d * (fy[0] - y)

        # (34): compensator dynamics and the torques.
        eta_dot = (v1 * c + v2 * s + v * omega**2) / b1
        guarded = abs(v) < self.config.v_min
        v_div = v
        if guarded:  # low-speed guard: ±v_min in place of v (v = 0 → +v_min)
            v_div = self.config.v_min if v == 0.0 else math.copysign(self.config.v_min, v)
        diff = (v2 * c - v1 * s - 2.0 * b1 * eta * omega) / (v_div * b2)  # τ1 − τ2
        tau = np.array(((eta + diff) / 2.0, (eta - diff) / 2.0))
        return tau, float(eta_dot), guarded

    @staticmethod
    def _checked_state(xi: np.ndarray) -> np.ndarray:
        arr = np.asarray(xi, dtype=float)
        if arr.shape != (5,):
            raise ValueError(f"the state must have shape (5,), got {arr.shape}")
        for name, value in zip(STATE_NAMES, arr, strict=True):
            if not math.isfinite(value):
                raise ValueError(f"the state component {name!r} is not finite: {value!r}")
        return arr
