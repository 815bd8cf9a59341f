"""The LMI problem (31) written with cvxpy (DPP): an independent statement of the same problem.

The controller solves (31) through :mod:`fmu_controller.lmi`, which hands Clarabel the
conic data directly, in a smaller equivalent form. This module states the problem again,
in full, with cvxpy's modelling layer and solves it with Clarabel (its own chordal
decomposition, the tolerances of :data:`~fmu_controller.lmi.CLARABEL_SETTINGS` unless
``tolerance`` is given); tests compare the two, and ``benchmarks/bench_paper.py
--formulations`` measures what the modelling layer costs.
Not on the controller's path: importing cvxpy alone takes most of a second.
"""

from __future__ import annotations

import time
import warnings

import cvxpy as cp
import numpy as np

from fmu_controller.linearisation import ErrorModel
from fmu_controller.lmi import CLARABEL_SETTINGS, HinfLMI, LMIData, LMISolution


def _sym(M: cp.Expression) -> cp.Expression:
    """Symmetric part, so that cvxpy sees a symmetric matrix in a PSD constraint."""
    return (M + M.T) / 2


class CvxpyHinfLMI(HinfLMI):
    """:class:`~fmu_controller.lmi.HinfLMI` with (31) compiled as four cvxpy problems.

    Same arguments, same :meth:`solve` contract and the same eigenvalue check; ``tolerance``
    replaces Clarabel's gap and feasibility tolerances (a reference tighter than the
    controller, for the tests).
    """

    def __init__(
        self, model: ErrorModel, r_c: float, q1: float, q2: float, margin: float, check_tol: float,
        tolerance: float | None = None,
    ):
        super().__init__(model, r_c, q1, q2, margin, check_tol, native=False)
        self.settings = dict(CLARABEL_SETTINGS)
        if tolerance is not None:
            self.settings.update(tol_gap_abs=tolerance, tol_gap_rel=tolerance, tol_feas=tolerance)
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

    def _build_forms(self) -> dict:
        return {}  # this class solves its own cvxpy problems, not the direct form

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

    def solve(self, data: LMIData, native: bool = True) -> LMISolution:
        """Solve (31) (``data.r_max`` given) or the least-r problem (``r_max`` None), by
        Clarabel through cvxpy whatever ``native`` says (HinfLMI.solve's signature)."""
        with_12e = data.dissipation is not None
        bounded = data.r_max is not None
        problem = self._problems[(with_12e, bounded)]
        self.A.value = np.asarray(data.A, dtype=float)
        self.x_e.value = np.asarray(data.x_e, dtype=float)
        self.u2_rc.value = np.asarray(data.u_max, dtype=float) ** 2 / self.r_c
        if data.dissipation is not None:
            self.dissipation.value = float(data.dissipation)
        if data.r_max is not None:
            self.r_max.value = float(data.r_max)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "inaccurate" is reported in status
                problem.solve(solver=cp.CLARABEL, **self.settings)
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
            status, (Q + Q.T) / 2, np.array(self.Y.value), float(self.g.value), float(self.r.value),  # type: ignore[arg-type]
            iterations, elapsed, text,
        )
