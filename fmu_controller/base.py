"""What every controller gives its host at a communication point."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from plant_models.timing import TIME_TOL, same_instant

__all__ = ["TIME_TOL", "Controller", "ControllerOutput", "Status", "same_instant"]

class Status(enum.IntFlag):
    """Bits of the controller's ``status`` output; 0 means nominal.

    RELAXED: the LMI problem (31) needed ε > 0 at the last sampling instant.
    LIMITED: the commanded torque was clipped to ±tau_max at this point.
    CHECK_FAILED: the check (32) failed at the last sampling instant, or the reference itself
        leaves less than 1e-3 N·m of room below tau_max on [t_k, t_k + Ts] (u_jk,max of (13)).
    SOLVER_FAILED: no valid LMI solution at the last sampling instant; the last valid
        gain is kept (or K = 0, feed-forward only, if there has been none).
    LOW_SPEED_GUARD: the comparison controller's low-speed guard is active.
    RESTARTED: (31) with the dissipation constraint (12e) had no solution for any ε, so
        the problem was solved without (12e) and the recursion (14) restarted as at S2
        (p_0 := x_eᵀ P_k x_e). Not in the paper, which assumes (12e) stays feasible.
    """

    OK = 0
    RELAXED = 1
    LIMITED = 2
    CHECK_FAILED = 4
    SOLVER_FAILED = 8
    LOW_SPEED_GUARD = 16
    RESTARTED = 32


@dataclass(frozen=True)
class ControllerOutput:
    """Outputs of a controller at one communication point.

    Attributes:
        tau: (2,) commanded torques [τ1, τ2] [N·m].
        xi_d: (5,) reference state [x_d m, y_d m, φ_d rad, v_d m/s, ω_d rad/s].
        status: bit set of :class:`Status`.
        gamma: γ of the last LMI solution [-]; NaN for controllers without one.
        eps: ε of the last LMI solution [-]; 0 where none was needed.
        lyapunov_ratio: ξ_eᵀ P_k ξ_e / r_c at this point [-]; NaN where undefined.
        solve_time: wall time of the LMI solves at this point [s]; 0 between samples.
        solves: number of LMI solves at this point [-].
        iterations: solver iterations summed over those solves [-].
    """

    tau: np.ndarray
    xi_d: np.ndarray
    status: int
    gamma: float = float("nan")
    eps: float = 0.0
    lyapunov_ratio: float = float("nan")
    solve_time: float = 0.0
    solves: int = 0
    iterations: int = 0


class Controller(Protocol):
    """A controller evaluated by its host at communication points t_0 < t_1 < …

    ``evaluate(t, xi)`` is called once per communication point with the newest
    measurement ξ(t) and returns the torque to apply from t on (direct feedthrough:
    the torque for t depends on ξ(t)). ``reset()`` returns to the initial state.
    """

    def reset(self) -> None: ...

    def evaluate(self, t: float, xi: np.ndarray) -> ControllerOutput: ...
