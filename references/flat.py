"""Reference trajectories by differential flatness, eq. (33).

A flat reference is given by its flat outputs (x_d(t), y_d(t)) and their time
derivatives up to third order. From them the reference state
ξ_d = [x_d, y_d, φ_d, v_d, ω_d] and the reference input u_d = [τ1_d, τ2_d]
follow in closed form (NOTES.md, eq. (33)).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from plant_models.parameters import RobotParameters


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle [rad] to the interval (−π, π]."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


@dataclass(frozen=True)
class FlatOutputs:
    """Flat outputs and their derivatives at n instants.

    Attributes:
        x: (4, n) array, rows x_d, ẋ_d, ẍ_d, x⃛_d [m, m/s, m/s², m/s³].
        y: (4, n) array, rows y_d, ẏ_d, ÿ_d, y⃛_d [m, m/s, m/s², m/s³].
    """

    x: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at n instants.

    Attributes:
        t: (n,) times [s].
        xi_d: (n, 5) reference state [x_d m, y_d m, φ_d rad, v_d m/s, ω_d rad/s];
            φ_d is continuous in t (not wrapped).
        u_d: (n, 2) reference torques [τ1_d, τ2_d] in N·m, eq. (33).
        dv_d: (n,) reference linear acceleration v̇_d [m/s²].
        domega_d: (n,) reference angular acceleration ω̇_d [rad/s²].
        flat: the flat outputs with derivatives the sample was computed from.
    """

    t: np.ndarray
    xi_d: np.ndarray
    u_d: np.ndarray
    dv_d: np.ndarray
    domega_d: np.ndarray
    flat: FlatOutputs


class FlatReference(ABC):
    """A reference trajectory defined by its flat outputs (x_d(t), y_d(t)).

    Subclasses implement :meth:`flat_outputs`. The heading φ_d = atan2(ẏ_d, ẋ_d)
    is made continuous by unwrapping it on a grid of ``heading_grid_step``
    seconds, built lazily from t = 0 and shared by every later call; the branch
    of any φ_d(t) is the one nearest to the interpolated unwrapped grid, so the
    result does not depend on the order of calls.
    """

    heading_grid_step: float = 0.01

    def __init__(self, robot: RobotParameters) -> None:
        self.robot = robot
        self._grid_t: np.ndarray = np.zeros(0)  # (n,) [s]
        self._grid_phi: np.ndarray = np.zeros(0)  # (n,) unwrapped φ_d on the grid [rad]

    @abstractmethod
    def flat_outputs(self, t: np.ndarray) -> FlatOutputs:
        """Flat outputs and derivatives up to order 3 at times ``t`` ((n,) array, s)."""

    def _extend_heading_grid(self, t_max: float) -> None:
        if self._grid_t.size and self._grid_t[-1] >= t_max:
            return
        n = math.ceil(max(t_max, 1.0) * 1.5 / self.heading_grid_step) + 1
        grid = np.arange(n) * self.heading_grid_step
        flat = self.flat_outputs(grid)
        self._grid_t = grid
        self._grid_phi = np.unwrap(np.arctan2(flat.y[1], flat.x[1]))

    def sample(self, t: np.ndarray | float) -> ReferenceSample:
        """Evaluate ξ_d and u_d of eq. (33) at the times ``t`` (scalar or (n,) array, s ≥ 0)."""
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        if np.any(t_arr < 0) or not np.all(np.isfinite(t_arr)):
            raise ValueError("reference times must be finite and non-negative")
        return self.sample_from(t_arr, self.flat_outputs(t_arr))

    def sample_from(self, t: np.ndarray, flat: FlatOutputs) -> ReferenceSample:
        """:meth:`sample` at the times ``t`` ((n,) array, s ≥ 0) from their flat outputs ``flat``
        (:meth:`flat_outputs` of ``t``, computed already), without evaluating them again."""
        x0, dx, ddx, dddx = flat.x
        y0, dy, ddy, dddy = flat.y
        speed2 = dx * dx + dy * dy
        if np.any(speed2 <= 0.0):
            raise ValueError("the reference stops (v_d = 0): flatness (33) is singular there")
        v_d = np.sqrt(speed2)
        cross = dx * ddy - ddx * dy  # ẋÿ − ẍẏ
        dot = dx * ddx + dy * ddy  # ẋẍ + ẏÿ
        omega_d = cross / speed2
        dv_d = dot / v_d
        domega_d = (dx * dddy - dddx * dy) / speed2 - 2.0 * cross * dot / speed2**2
        s1 = dv_d / self.robot.beta1  # τ1 + τ2
        s2 = domega_d / self.robot.beta2  # τ1 − τ2
        u_d = np.column_stack(((s1 + s2) / 2.0, (s1 - s2) / 2.0))

        raw_phi = np.arctan2(dy, dx)
        self._extend_heading_grid(float(t.max()))
        guide = np.interp(t, self._grid_t, self._grid_phi)
        phi_d = raw_phi + 2.0 * np.pi * np.round((guide - raw_phi) / (2.0 * np.pi))

        xi_d = np.column_stack((x0, y0, phi_d, v_d, omega_d))
        return ReferenceSample(t, xi_d, u_d, dv_d, domega_d, flat)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """ξ_d(t) as a (5,) array and u_d(t) as a (2,) array at one time ``t`` [s]."""
        s = self.sample(t)
        return s.xi_d[0], s.u_d[0]


class EightReference(FlatReference):
    """The eight-shaped path of Section IV: x_d = a1 sin(t/a3), y_d = a2 sin(t/(2 a3)).

    Args:
        robot: parameters that map accelerations to torques in (33).
        a1: amplitude along x [m].
        a2: amplitude along y [m].
        a3: time scale [s]; the path repeats every 4π a3 seconds.
    """

    def __init__(self, robot: RobotParameters, a1: float = 2.0, a2: float = 0.5, a3: float = 7.0) -> None:
        for name, value in (("a1", a1), ("a2", a2), ("a3", a3)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EightReference.{name} must be a positive finite number, got {value!r}")
        super().__init__(robot)
        self.a1, self.a2, self.a3 = float(a1), float(a2), float(a3)

    def flat_outputs(self, t: np.ndarray) -> FlatOutputs:
        t = np.asarray(t, dtype=float)
        wx = 1.0 / self.a3
        wy = 1.0 / (2.0 * self.a3)
        sx, cx = np.sin(wx * t), np.cos(wx * t)
        sy, cy = np.sin(wy * t), np.cos(wy * t)
        a1, a2 = self.a1, self.a2
        x = np.stack((a1 * sx, a1 * wx * cx, -a1 * wx**2 * sx, -a1 * wx**3 * cx))
        y = np.stack((a2 * sy, a2 * wy * cy, -a2 * wy**2 * sy, -a2 * wy**3 * cy))
        return FlatOutputs(x, y)
