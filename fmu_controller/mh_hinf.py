"""Algorithm 1 of Section III-C: the moving-horizon H∞ tracking controller.

At each sampling instant t_k = k·Ts the controller solves the LMI problem (31)
(S2 at k = 0 without (12e), S3 afterwards), relaxing ε > 0 where ε = 0 gives no valid
point by the policy of ``MHHinfConfig.relaxation`` (:meth:`MovingHorizonHinf._solve`),
checks (32), and updates K_k = Y Q⁻¹, P_k = Q⁻¹ and p_k by (14) (S4). At every
communication point it applies (16),
u = K_k (ξ − ξ_d) + u_d, to the newest measurement (S5), and never commands more
than ``tau_max``: a torque beyond it is clipped and the ``status`` says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_controller.base import ControllerOutput, Status, same_instant
from fmu_controller.config import MHHinfConfig
from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import HinfLMI, LMIData, LMISolution
from fmu_controller.lyapunov import feedback, gauss_jordan_inverse, matmul, quad
from plant_models.parameters import RobotParameters
from references.flat import FlatReference, wrap_angle

#: Lower bound on u_jk,max of (13) [N·m], so that (12d) stays meaningful where u_d
#: comes within this of the limit (the reference is then flagged as infeasible).
U_MAX_FLOOR = 1e-3

#: The bound on r of the "joint" policy's solve, as a multiple of r_c: far above any least r
#: met (≤ 7 on the paper's run), so that it is inactive and the point is the joint optimum.
JOINT_R_BOUND = 1e4


def tracking_error(xi: np.ndarray, xi_d: np.ndarray) -> np.ndarray:
    """x_e = ξ − ξ_d of (6), (5,), with the heading error wrapped to (−π, π]."""
    x_e = np.asarray(xi, dtype=float) - xi_d
    x_e[2] = wrap_angle(x_e[2])
    return x_e


@dataclass(frozen=True)
class SampleRecord:
    """What Algorithm 1 decided at one sampling instant (for logs and tests).

    Attributes:
        k: sampling index.  t: t_k [s].  x_e: (5,) error at t_k.
        u_max: (2,) u_jk,max of (13) [N·m].  eps: ε used [-].
        solutions: every LMI solution computed at t_k, in order.
        accepted: the solution used, or None if the gain was kept.
        data: the LMI data of the accepted solution, or None.
        status: bits of :class:`Status` decided at t_k.
    """

    k: int
    t: float
    x_e: np.ndarray
    u_max: np.ndarray
    eps: float
    solutions: tuple[LMISolution, ...]
    accepted: LMISolution | None
    data: LMIData | None
    status: int


class MovingHorizonHinf:
    """The controller of Algorithm 1 (S1–S5), without any FMI.

    Args:
        config: tuning of (31) and Algorithm 1.
        reference: the flat reference ξ_d(t), u_d(t) of (33).
        model: the robot parameters of the prediction model (8).
        start_time: t_0, the first sampling instant [s].

    Call :meth:`evaluate` at communication points that include every sampling
    instant k·Ts; it solves (31) once per instant (a repeated call at the same
    instant reuses the result) and applies (16) in between.
    """

    def __init__(
        self, config: MHHinfConfig, reference: FlatReference, model: RobotParameters, start_time: float = 0.0
    ) -> None:
        self.config = config
        self.start_time = float(start_time)
        self.reference = reference
        self.model = model
        self.lmi = HinfLMI(
            ErrorModel.from_parameters(model, config.c_weights),
            config.r_c, config.q1, config.q2, config.lmi_margin, config.check_tol,
        )
        self.reset()

    # -- state ---------------------------------------------------------------
    def reset(self) -> None:
        """S1: back to the start, before the first sampling instant."""
        self.k = 0  # index of the next sampling instant
        self.last_t = -math.inf
        self.K = np.zeros((2, 5))
        self.P: np.ndarray | None = None  # P_{k-1} after the update, P_k
        self.p = 0.0  # p_k of (14)
        self.p0 = 0.0
        self.gamma = math.nan
        self.eps = 0.0
        self.sample_status = int(Status.OK)
        self.records: list[SampleRecord] = []

    def get_state(self) -> dict[str, object]:
        """Everything the next call depends on, as plain Python values."""
        return {
            "k": self.k, "last_t": self.last_t, "K": self.K.tolist(),
            "P": None if self.P is None else self.P.tolist(), "p": self.p, "p0": self.p0,
            "gamma": self.gamma, "eps": self.eps, "sample_status": self.sample_status,
        }

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore a state from :meth:`get_state`."""
        self.k = int(state["k"])
        self.last_t = float(state["last_t"])
        self.K = np.array(state["K"], dtype=float)
        self.P = None if state["P"] is None else np.array(state["P"], dtype=float)
        self.p = float(state["p"])
        self.p0 = float(state["p0"])
        self.gamma = float(state["gamma"])
        self.eps = float(state["eps"])
        self.sample_status = int(state["sample_status"])
        self.records = []

    # -- timing --------------------------------------------------------------
    def next_sample_time(self) -> float:
        """t_k = t_0 + k·Ts of the next sampling instant [s]."""
        return self.start_time + self.k * self.config.Ts

    def _is_sampling_instant(self, t: float) -> bool:
        t_k = self.next_sample_time()
        if same_instant(t, t_k):
            return True
        if t > t_k:
            raise ValueError(f"sampling instant t_{self.k} = {t_k:g} s was skipped (now t = {t:g} s)")
        return False

    # -- Algorithm 1 -----------------------------------------------------------
    def _interval(self, t_k: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ξ_d(t_k) (5,), u_d(t_k) (2,) [N·m] and u_jk,max of (13), min over [t_k, t_k + Ts] of
        tau_max − |u_d,j(t)| (2,) [N·m], from one evaluation of the reference on the grid of
        (13), whose first point is t_k."""
        grid = self.reference.sample(t_k + np.linspace(0.0, self.config.Ts, self.config.umax_grid))
        return grid.xi_d[0], grid.u_d[0], self.config.tau_max - np.abs(grid.u_d).max(axis=0)

    def _solve(
        self, A: np.ndarray, x_e: np.ndarray, u_max: np.ndarray, dissipation: float | None, least_first: bool
    ) -> tuple[LMISolution | None, LMIData, float, list[LMISolution]]:
        """S2/S3 of Algorithm 1 for one instant: the relaxation policy's decision, in one place.

        Every policy first tries (31) with ε = 0 (the paper's S3), except where it skips a try
        that ``least_first`` says is likely infeasible and a policy-specific solve decides it
        exactly; where ε = 0 gives no valid point (solved, and passing the eigenvalue check of
        :meth:`HinfLMI.check_solution`), the policy of ``config.relaxation`` picks ε > 0:

        - "least_r" (:meth:`_solve_least_r`): ε from the least feasible r (the least-r problem,
          r free, minimise r): ε = max(eps_margin, r*(1 + eps_margin)/r_c − 1); then (31) with
          r ≤ r_c(1 + ε).
        - "joint" (:meth:`_solve_joint`): the joint optimum of q1 r + q2 γ² with r free (the
          bound on r set to JOINT_R_BOUND·r_c, inactive); ε = max(0, r/r_c − 1) of that point.
        - "ladder" (:meth:`_solve_ladder`): ε = eps_step, 2 eps_step, … (ladder_steps rungs),
          the first with a valid point.

        Returns (accepted solution or None, its data, ε, every solution computed, in order).
        """
        if self.config.relaxation == "joint":
            return self._solve_joint(A, x_e, u_max, dissipation, least_first)
        if self.config.relaxation == "ladder":
            return self._solve_ladder(A, x_e, u_max, dissipation)
        return self._solve_least_r(A, x_e, u_max, dissipation, least_first)

    def _solve_least_r(
        self, A: np.ndarray, x_e: np.ndarray, u_max: np.ndarray, dissipation: float | None, least_first: bool
    ) -> tuple[LMISolution | None, LMIData, float, list[LMISolution]]:
        """Policy "least_r" (the behaviour before the policies existed, kept bitwise): (31) with
        ε = 0; if that gives no valid point, with the least feasible ε.

        The least feasible ε comes from the least-r problem (r free): ε = r*(1 + margin)/r_c − 1.
        With ``least_first`` (ε = 0 is likely infeasible) the least-r problem is solved
        first, and (31) with ε = 0 only if r* ≤ r_c: the same decisions with one solve
        fewer where ε > 0 is needed.
        Returns (accepted solution or None, its data, ε, every solution computed).
        """
        r_c = self.config.r_c
        data = LMIData(A, x_e, u_max, dissipation, r_c)
        solutions: list[LMISolution] = []
        least = None
        if least_first:
            least = self.lmi.solve(LMIData(A, x_e, u_max, dissipation, None))
            solutions.append(least)
            if not least.ok:
                return None, data, 0.0, solutions
        if least is None or least.r <= r_c:
            valid, tried = self.lmi.solve_valid(data)
            solutions += tried
            if valid is not None:
                return valid, data, 0.0, solutions
        if least is None:
            least = self.lmi.solve(LMIData(A, x_e, u_max, dissipation, None))
            solutions.append(least)
            if not least.ok:
                return None, data, 0.0, solutions
        # the least feasible ε; at least the margin, since ε = 0 itself gave no valid point
        eps = max(self.config.eps_margin, least.r * (1.0 + self.config.eps_margin) / r_c - 1.0)
        data = LMIData(A, x_e, u_max, dissipation, r_c * (1.0 + eps))
        accepted, tried = self.lmi.solve_valid(data)
        return accepted, data, eps, solutions + tried

    def _solve_joint(
        self, A: np.ndarray, x_e: np.ndarray, u_max: np.ndarray, dissipation: float | None, least_first: bool
    ) -> tuple[LMISolution | None, LMIData, float, list[LMISolution]]:
        """Policy "joint": the joint optimum of q1 r + q2 γ² over (Q, Y, g, r), r free.

        1. Unless ``least_first``: (31) with ε = 0; a valid point is accepted with ε = 0.
        2. (31) with r ≤ JOINT_R_BOUND·r_c (inactive: the joint optimum); a valid point is
           accepted with ε = max(0, r/r_c − 1), its data recorded with r_max = r_c(1 + ε).
           Where r ≤ r_c this is the optimum of (31) with ε = 0 as well (the bound r ≤ r_c
           does not bind), so step 1 is skipped where it is likely infeasible.
        """
        r_c = self.config.r_c
        data = LMIData(A, x_e, u_max, dissipation, r_c)
        solutions: list[LMISolution] = []
        if not least_first:
            valid, tried = self.lmi.solve_valid(data)
            solutions += tried
            if valid is not None:
                return valid, data, 0.0, solutions
        accepted, tried = self.lmi.solve_valid(LMIData(A, x_e, u_max, dissipation, JOINT_R_BOUND * r_c))
        solutions += tried
        if accepted is None:
            return None, data, 0.0, solutions
        eps = max(0.0, accepted.r / r_c - 1.0)
        return accepted, LMIData(A, x_e, u_max, dissipation, r_c * (1.0 + eps)), eps, solutions

    def _solve_ladder(
        self, A: np.ndarray, x_e: np.ndarray, u_max: np.ndarray, dissipation: float | None
    ) -> tuple[LMISolution | None, LMIData, float, list[LMISolution]]:
        """Policy "ladder" (the paper's "increasing ε"): (31) with ε = i·eps_step for
        i = 0, 1, …, ladder_steps, the first valid point accepted; none: no point."""
        solutions: list[LMISolution] = []
        data = LMIData(A, x_e, u_max, dissipation, self.config.r_c)
        for i in range(self.config.ladder_steps + 1):
            eps = i * self.config.eps_step
            data = LMIData(A, x_e, u_max, dissipation, self.config.r_c * (1.0 + eps))
            valid, tried = self.lmi.solve_valid(data)
            solutions += tried
            if valid is not None:
                return valid, data, eps, solutions
        return None, data, 0.0, solutions

    def _sample(
        self, t: float, xi: np.ndarray, xi_d: np.ndarray, u_d: np.ndarray, u_max: np.ndarray
    ) -> tuple[float, int, int]:
        x_e = tracking_error(xi, xi_d)
        status = Status.OK
        if np.any(u_max < U_MAX_FLOOR):
            status |= Status.CHECK_FAILED  # the reference itself leaves no room
        u_max = np.maximum(u_max, U_MAX_FLOOR)
        A = state_matrix(xi_d)
        first = self.P is None
        v_prev = None if self.P is None else quad(x_e, self.P)  # x_eᵀ P_{k−1} x_e
        dissipation = None if v_prev is None else self.p0 - self.p + v_prev  # (12e)
        # the least r first where ε = 0 is likely infeasible: the last instant needed ε > 0, or
        # x_e left the last ellipsoid x_eᵀ P_{k−1} x_e ≤ r_c (Fig. 5: the ratio exceeds 1 where
        # ε > 0); and at the first instant, with nothing to go by (the paper's t = 0 then
        # takes two solves, not three)
        least_first = first or bool(self.sample_status & Status.RELAXED) or (
            v_prev is not None and v_prev > self.config.r_c
        )
        accepted, data, eps, solutions = self._solve(A, x_e, u_max, dissipation, least_first)
        if accepted is None and not first:
            # (12e) admits no solution for any ε: restart the recursion without it, as S2 does.
            accepted, data, eps, more = self._solve(A, x_e, u_max, None, least_first)
            solutions += more
            if accepted is not None:
                first = True
                status |= Status.RESTARTED
        if accepted is not None:
            assert accepted.Q is not None and accepted.Y is not None  # an accepted point has both
            Q_inv = gauss_jordan_inverse(accepted.Q)  # as the native core: the same bits of P_k
            self.K = matmul(accepted.Y, Q_inv)  # K_k = Y_k Q_k⁻¹
            if first:  # S2: P_0 = Q_0⁻¹, p_0 = x_eᵀ P_0 x_e
                self.p0 = self.p = quad(x_e, Q_inv)
            else:  # S4, eq. (14)
                self.p = self.p - (v_prev - quad(x_e, Q_inv))  # type: ignore[operator]
            self.P = Q_inv
            self.gamma = math.sqrt(accepted.g)
            self.eps = eps
            if eps > 0.0:
                status |= Status.RELAXED
            u = feedback(self.K, x_e, u_d)
            if np.any(np.abs(u) > self.config.tau_max):  # (32)
                status |= Status.CHECK_FAILED
        else:
            status |= Status.SOLVER_FAILED  # keep K_{k-1} (or K = 0 before any solution)
        self.sample_status = int(status)
        self.records.append(
            SampleRecord(self.k, t, x_e, u_max, eps, tuple(solutions), accepted,
                         data if accepted is not None else None, int(status))
        )
        self.k += 1
        return sum(s.solve_time for s in solutions), len(solutions), sum(s.iterations for s in solutions)

    def evaluate(self, t: float, xi: np.ndarray) -> ControllerOutput:
        """Torque at the communication point t [s] for the measurement ξ(t), (5,).

        At a sampling instant this runs S2 or S3–S4 first; it then applies (16),
        clipped to ±tau_max (S5).
        """
        xi = np.asarray(xi, dtype=float)
        for name, value in zip(("x", "y", "phi", "v", "omega"), xi, strict=True):
            if not math.isfinite(value):
                raise ValueError(f"measurement {name} is not finite: {value!r}")
        if t < self.last_t and not same_instant(t, self.last_t):
            raise ValueError(f"time went backwards: {t:g} s after {self.last_t:g} s")
        solve_time, solves, iterations = 0.0, 0, 0
        sampling = self._is_sampling_instant(t)
        if sampling:  # the instant as k·Ts, so that hosts whose clocks differ by round-off agree
            t = self.next_sample_time()
        if sampling:
            xi_d, u_d, u_max = self._interval(t)
            solve_time, solves, iterations = self._sample(t, xi, xi_d, u_d, u_max)
        else:
            xi_d, u_d = self.reference.at(t)
        self.last_t = t
        x_e = tracking_error(xi, xi_d)
        u = feedback(self.K, x_e, u_d)  # (16)
        status = self.sample_status
        tau_max = self.config.tau_max
        if np.any(np.abs(u) > tau_max):
            u = np.clip(u, -tau_max, tau_max)
            status |= Status.LIMITED
        ratio = math.nan if self.P is None else quad(x_e, self.P) / self.config.r_c
        return ControllerOutput(
            tau=u, xi_d=xi_d, status=int(status), gamma=self.gamma, eps=self.eps,
            lyapunov_ratio=ratio, solve_time=solve_time, solves=solves, iterations=iterations,
        )
