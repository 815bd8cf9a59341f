"""The LMI problem (31) solved at each sampling instant, written once with cvxpy (DPP).

Decision variables: Q = Qᵀ (5×5), Y (2×5), g = γ², r; 27 scalars. With the data of
one sampling instant t_k (A_k, x_e(t_k), u_jk,max of (13), and P_{k−1}, p_{k−1}):

    minimise  q1 r + q2 g   subject to
    (12b)  [[A Q + Q Aᵀ + B2 Y + Yᵀ B2ᵀ, B1, Q Cᵀ], [B1ᵀ, −g I, 0], [C Q, 0, −I]] ≺ 0
           Q ≻ 0
    (31a)  [[r, x_eᵀ], [x_e, Q]] ⪰ 0,   r ≤ r_c (1 + ε)
    (12d)  [[u_jk,max² / r_c, e_jᵀ Y], [Yᵀ e_j, Q]] ⪰ 0,   j = 1, 2
    (12e)  [[p0 − p_{k−1} + x_eᵀ P_{k−1} x_e, x_eᵀ], [x_e, Q]] ⪰ 0      (not at k = 0)

Strict inequalities hold with a margin δ: (12b) ⪯ −δ I and Q ⪰ δ I. Four problems are
compiled once: with and without (12e), each as (31) with r bounded and as the
"least r" problem (r free, minimise r), which gives the least feasible ε directly.
Every solution is checked by eigenvalues (:func:`check_solution`) before it is used.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from fmu_controller.linearisation import ErrorModel

#: Clarabel settings: tighter than its defaults so that the eigenvalue check with
#: margin δ passes on the returned point.
CLARABEL_SETTINGS: dict[str, float | int] = {
    "tol_gap_abs": 1e-9,
    "tol_gap_rel": 1e-9,
    "tol_feas": 1e-9,
    "max_iter": 100,
}


@dataclass(frozen=True)
class LMIData:
    """Data of one instance of (31).

    Attributes:
        A: (5, 5) state matrix A_k of (11).
        x_e: (5,) tracking error x_e(t_k), heading wrapped.
        u_max: (2,) u_jk,max of (13) [N·m], positive.
        dissipation: p0 − p_{k−1} + x_eᵀ P_{k−1} x_e, the corner of (12e); None at k = 0.
        r_max: upper bound r_c (1 + ε) on r; None for the least-r problem.
    """

    A: np.ndarray
    x_e: np.ndarray
    u_max: np.ndarray
    dissipation: float | None
    r_max: float | None


@dataclass(frozen=True)
class LMISolution:
    """Result of one solve.

    Attributes:
        status: "optimal", "inaccurate" (the solver's point is only near-optimal; it is
            used if it passes the eigenvalue check), "infeasible" or "failed".
        Q: (5, 5) or None.  Y: (2, 5) or None.  g: γ² or NaN.  r: r or NaN.
        iterations: solver iterations.  solve_time: wall time of the solve call [s].
        message: the solver's status text.
    """

    status: str
    Q: np.ndarray | None
    Y: np.ndarray | None
    g: float
    r: float
    iterations: int
    solve_time: float
    message: str

    @property
    def ok(self) -> bool:
        """A point was returned (to be accepted only after :meth:`HinfLMI.check_solution`)."""
        return self.status in ("optimal", "inaccurate")


def _sym(M: cp.Expression) -> cp.Expression:
    """Symmetric part, so that cvxpy sees a symmetric matrix in a PSD constraint."""
    return (M + M.T) / 2


class HinfLMI:
    """The problem (31) for a fixed error model, compiled once, solved per instant.

    Args:
        model: B1, B2, C of the error model (7).
        r_c: ellipsoid level r_c.  q1, q2: cost weights of (31).
        margin: δ of the strict inequalities.
        check_tol: tolerance of the eigenvalue check of the non-strict inequalities.
    """

    def __init__(self, model: ErrorModel, r_c: float, q1: float, q2: float, margin: float, check_tol: float):
        self.model = model
        self.r_c, self.q1, self.q2 = r_c, q1, q2
        self.margin, self.check_tol = margin, check_tol
        self.A = cp.Parameter((5, 5), name="A")
        self.x_e = cp.Parameter(5, name="x_e")
        self.u2_rc = cp.Parameter(2, nonneg=True, name="u_max_sq_over_r_c")
        self.dissipation = cp.Parameter(name="dissipation")
        self.r_max = cp.Parameter(nonneg=True, name="r_max")
        self.Q = cp.Variable((5, 5), symmetric=True, name="Q")
        self.Y = cp.Variable((2, 5), name="Y")
        self.g = cp.Variable(name="g")
        self.r = cp.Variable(name="r")
        self._problems = {
            (with_12e, bounded): self._build(with_12e, bounded)
            for with_12e in (False, True)
            for bounded in (False, True)
        }

    def _build(self, with_12e: bool, bounded: bool) -> cp.Problem:
        Q, Y, g, r = self.Q, self.Y, self.g, self.r
        B1, B2, C = self.model.B1, self.model.B2, self.model.C
        x = cp.reshape(self.x_e, (5, 1), order="F")
        d = self.margin
        m11 = self.A @ Q + Q @ self.A.T + B2 @ Y + Y.T @ B2.T
        lmi_12b = cp.bmat(
            [
                [m11, B1, Q @ C.T],
                [B1.T, -g * np.eye(2), np.zeros((2, 5))],
                [C @ Q, np.zeros((5, 2)), -np.eye(5)],
            ]
        )
        cons = [
            _sym(lmi_12b) << -d * np.eye(12),  # (12b), strict with margin δ
            Q >> d * np.eye(5),  # Q ≻ 0
            _sym(cp.bmat([[cp.reshape(r, (1, 1), order="F"), x.T], [x, Q]])) >> 0,  # (31a)
        ]
        for j in range(2):  # (12d)
            corner = cp.reshape(self.u2_rc[j], (1, 1), order="F")
            row = Y[j : j + 1, :]
            cons.append(_sym(cp.bmat([[corner, row], [row.T, Q]])) >> 0)
        if with_12e:  # (12e)
            corner = cp.reshape(self.dissipation, (1, 1), order="F")
            cons.append(_sym(cp.bmat([[corner, x.T], [x, Q]])) >> 0)
        if bounded:
            cons.append(r <= self.r_max)  # r ≤ r_c (1 + ε)
            objective = cp.Minimize(self.q1 * r + self.q2 * g)
        else:
            objective = cp.Minimize(r + 1e-6 * g)  # least r: the least feasible ε
        problem = cp.Problem(objective, cons)
        assert problem.is_dpp()
        return problem

    def solve(self, data: LMIData) -> LMISolution:
        """Solve (31) (``data.r_max`` given) or the least-r problem (``r_max`` None)."""
        with_12e = data.dissipation is not None
        bounded = data.r_max is not None
        problem = self._problems[(with_12e, bounded)]
        self.A.value = np.asarray(data.A, dtype=float)
        self.x_e.value = np.asarray(data.x_e, dtype=float)
        self.u2_rc.value = np.asarray(data.u_max, dtype=float) ** 2 / self.r_c
        if with_12e:
            self.dissipation.value = float(data.dissipation)
        if bounded:
            self.r_max.value = float(data.r_max)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "inaccurate" is reported in status
                problem.solve(solver=cp.CLARABEL, **CLARABEL_SETTINGS)
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # a SolverError, or anything else, a Rust panic included (a
            # BaseException): a controller that drives motors reports it and keeps its last gain
            why = f"{type(exc).__name__}: {exc}"
            return LMISolution("failed", None, None, np.nan, np.nan, 0, time.perf_counter() - start, why)
        elapsed = time.perf_counter() - start
        stats = problem.solver_stats
        iterations = int(stats.num_iters or 0) if stats is not None else 0
        text = str(problem.status)
        if text == cp.OPTIMAL:
            status = "optimal"
        elif text == cp.OPTIMAL_INACCURATE:
            status = "inaccurate"
        elif text in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            status = "infeasible"
        else:
            status = "failed"
        if status not in ("optimal", "inaccurate") or self.Q.value is None:
            return LMISolution(status, None, None, np.nan, np.nan, iterations, elapsed, text)
        Q = np.array(self.Q.value)
        return LMISolution(
            status, (Q + Q.T) / 2, np.array(self.Y.value), float(self.g.value), float(self.r.value),
            iterations, elapsed, text,
        )

    def lmi_matrices(self, data: LMIData, sol: LMISolution) -> dict[str, np.ndarray]:
        """The numerical matrices of every inequality of (31) at a solution (for the check)."""
        Q, Y, g, r = sol.Q, sol.Y, sol.g, sol.r
        B1, B2, C = self.model.B1, self.model.B2, self.model.C
        A = data.A
        x = np.asarray(data.x_e, dtype=float).reshape(5, 1)
        m11 = A @ Q + Q @ A.T + B2 @ Y + Y.T @ B2.T
        mats = {
            "12b": np.block([[m11, B1, Q @ C.T], [B1.T, -g * np.eye(2), np.zeros((2, 5))],
                             [C @ Q, np.zeros((5, 2)), -np.eye(5)]]),
            "Q": Q,
            "31a": np.block([[np.array([[r]]), x.T], [x, Q]]),
        }
        for j in range(2):
            u2 = float(data.u_max[j]) ** 2 / self.r_c
            mats[f"12d_{j + 1}"] = np.block([[np.array([[u2]]), Y[j : j + 1]], [Y[j : j + 1].T, Q]])
        if data.dissipation is not None:
            mats["12e"] = np.block([[np.array([[data.dissipation]]), x.T], [x, Q]])
        return mats

    def check_solution(self, data: LMIData, sol: LMISolution) -> list[str]:
        """Eigenvalue check of every inequality of (31); returns the violated ones (empty: valid).

        (12b) must have all eigenvalues < 0 and Q all > 0 (strict); the others
        ≥ −check_tol·(1 + ‖M‖); r ≤ r_max + check_tol.
        """
        if not sol.ok:
            return ["no solution"]
        bad = []
        for name, M in self.lmi_matrices(data, sol).items():
            eig = np.linalg.eigvalsh((M + M.T) / 2)
            if name == "12b":
                if eig.max() >= 0.0:
                    bad.append(f"(12b) max eigenvalue {eig.max():.3g} ≥ 0")
            elif name == "Q":
                if eig.min() <= 0.0:
                    bad.append(f"Q min eigenvalue {eig.min():.3g} ≤ 0")
            elif eig.min() < -self.check_tol * (1.0 + np.abs(eig).max()):
                bad.append(f"({name}) min eigenvalue {eig.min():.3g} < 0")
        if data.r_max is not None and sol.r > data.r_max + self.check_tol:
            bad.append(f"r = {sol.r:.6g} > r_c(1+ε) = {data.r_max:.6g}")
        if not np.isfinite(sol.g) or sol.g <= 0:
            bad.append(f"γ² = {sol.g!r} not positive")
        return bad
