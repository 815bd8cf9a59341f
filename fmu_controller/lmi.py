"""The LMI problem (31) solved at each sampling instant, handed to Clarabel as conic data.

Decision variables: Q = Qᵀ (5×5), Y (2×5), g = γ², r; 27 scalars. With the data of
one sampling instant t_k (A_k, x_e(t_k), u_jk,max of (13), and P_{k−1}, p_{k−1}):

    minimise  q1 r + q2 g   subject to
    (12b)  [[A Q + Q Aᵀ + B2 Y + Yᵀ B2ᵀ, B1, Q Cᵀ], [B1ᵀ, −g I, 0], [C Q, 0, −I]] ≺ 0
           Q ≻ 0
    (31a)  [[r, x_eᵀ], [x_e, Q]] ⪰ 0,   r ≤ r_c (1 + ε)
    (12d)  [[u_jk,max² / r_c, e_jᵀ Y], [Yᵀ e_j, Q]] ⪰ 0,   j = 1, 2
    (12e)  [[p0 − p_{k−1} + x_eᵀ P_{k−1} x_e, x_eᵀ], [x_e, Q]] ⪰ 0      (not at k = 0)

Strict inequalities hold with a margin δ: (12b) ⪯ −δ I (Q ≻ 0 follows, see
:class:`_ConicForm`). Besides (31) with r
bounded there is the "least r" problem (r free, minimise r), which gives the least
feasible ε directly.

The inequalities are written once, in :func:`lmi_matrices`. The conic data Clarabel
solves are derived from that function when the problem is built: every matrix is affine
in the decision variables, and its linear part is affine in A_k alone, so evaluating it at
unit points gives a fixed sparsity pattern and a (nnz, 25) map from A_k to the values of
the constraint matrix. A solve then costs one matrix-vector product, one evaluation of
:func:`lmi_matrices` for the constant terms, and the solver. Every solution is checked
against the same function by eigenvalues (:meth:`HinfLMI.check_solution`) before it is
used. ``fmu_controller.lmi_cvxpy`` states the same problem with cvxpy, as an independent
cross-check and for the benchmark.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.linalg.cython_lapack  # noqa: F401  (Clarabel's LAPACK, see below)

from fmu_controller.linearisation import ErrorModel

# Clarabel takes LAPACK from scipy.linalg.cython_lapack at its first PSD solve; importing
# it with this module keeps that (~0.2 s) out of the first sampling instant.

#: Clarabel settings, chosen by measurement on the paper's run (every instance solved again
#: with each candidate, interleaved; `benchmarks/bench_paper.py`):
#:  - a static regularisation of 1e-7 (default 1e-8) makes Clarabel certify infeasibility
#:    where it otherwise stopped with a numerical error (52 of 52 infeasible instances
#:    certified, against 20 certified, 24 "almost" and 8 numerical errors), and then
#:    iterative refinement of the KKT solves is not needed;
#:  - the chordal decomposition of (12b) without merging its cliques and without the compact
#:    form takes 16 interior-point iterations instead of 17 (4.2 ms per solve instead of 4.5);
#:  - tolerances of 1e-9, tighter than Clarabel's 1e-8 defaults, so that the eigenvalue check
#:    with margin δ passes on the returned point. (The defaults would save one more iteration,
#:    3 %, and move the closed loop by up to 1e-5 m against the cvxpy form instead of 2e-6 m.)
CLARABEL_SETTINGS: dict[str, float | int | bool | str] = {
    "tol_gap_abs": 1e-9,
    "tol_gap_rel": 1e-9,
    "tol_feas": 1e-9,
    "max_iter": 100,
    "static_regularization_constant": 1e-7,
    "iterative_refinement_enable": False,
    "chordal_decomposition_compact": False,
    "chordal_decomposition_merge_method": "none",
}

#: Layout of the decision vector z (27,): the upper triangle of Q row by row, Y row by
#: row, then g and r.
N_VARS = 27
_IQ = np.triu_indices(5)
IDX_G, IDX_R = 25, 26

#: Clarabel's statuses, mapped to ours. A point from "AlmostSolved", an iteration or
#: time limit, or insufficient progress is "inaccurate": used only if it passes the check.
_STATUS = {
    "Solved": "optimal",
    "AlmostSolved": "inaccurate",
    "MaxIterations": "inaccurate",
    "MaxTime": "inaccurate",
    "InsufficientProgress": "inaccurate",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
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


def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Q (5, 5) symmetric, Y (2, 5), g, r from the decision vector z (27,)."""
    Q = np.zeros((5, 5))
    Q[_IQ] = z[:15]
    Q = Q + np.triu(Q, 1).T
    return Q, np.reshape(z[15:25], (2, 5)), float(z[IDX_G]), float(z[IDX_R])


def lmi_matrices(
    model: ErrorModel, r_c: float, data: LMIData, Q: np.ndarray, Y: np.ndarray, g: float, r: float
) -> dict[str, np.ndarray]:
    """The matrix of every inequality of (31) at a point (Q, Y, g, r), without margins.

    Returns "12b" (to be ≺ 0), "Q" (≻ 0), "31a", "12d_1", "12d_2" and, when
    ``data.dissipation`` is given, "12e" (each ⪰ 0); shapes (12, 12), (5, 5), (6, 6).
    """
    B1, B2, C = model.B1, model.B2, model.C
    A = data.A
    x = np.asarray(data.x_e, dtype=float)
    m12b = np.zeros((12, 12))  # (12b), assembled block by block (np.block is slow here)
    m12b[:5, :5] = A @ Q + Q @ A.T + B2 @ Y + Y.T @ B2.T
    m12b[:5, 5:7] = B1
    m12b[5:7, :5] = B1.T
    m12b[5, 5] = m12b[6, 6] = -g
    QC = Q @ C.T
    m12b[:5, 7:] = QC
    m12b[7:, :5] = QC.T
    m12b[range(7, 12), range(7, 12)] = -1.0
    mats = {"12b": m12b, "Q": Q, "31a": _bordered(r, x, Q)}  # (31a)
    for j in range(2):  # (12d)
        mats[f"12d_{j + 1}"] = _bordered(float(data.u_max[j]) ** 2 / r_c, Y[j], Q)
    if data.dissipation is not None:  # (12e)
        mats["12e"] = _bordered(data.dissipation, x, Q)
    return mats


def _bordered(corner: float, row: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """[[corner, rowᵀ], [row, Q]], (6, 6)."""
    M = np.empty((6, 6))
    M[0, 0] = corner
    M[0, 1:] = row
    M[1:, 0] = row
    M[1:, 1:] = Q
    return M


def _svec_indices(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns and scale of Clarabel's PSD triangle: the upper triangle column by
    column, off-diagonal entries scaled by √2."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r, c = np.array(rows), np.array(cols)
    return r, c, np.where(r == c, 1.0, math.sqrt(2.0))


class _CscMatrix:
    """The attributes Clarabel reads from a compressed-sparse-column matrix (so that the
    run does not need scipy.sparse)."""

    def __init__(self, shape: tuple[int, int], data: np.ndarray, indices: np.ndarray, indptr: np.ndarray):
        self.shape, self.data, self.indices, self.indptr = shape, data, indices, indptr
        self.nnz = int(data.size)
        self.has_canonical_format = True  # sorted row indices, no duplicates


#: The PSD blocks of the solver's form, in Clarabel's order, and their sizes.
_PSD_BLOCKS = (("12b", 12), ("31a", 6), ("12d_1", 6), ("12d_2", 6))
_SVEC = {name: _svec_indices(n) for name, n in _PSD_BLOCKS}


def _psd_stack(lmi: HinfLMI, data: LMIData, z: np.ndarray) -> np.ndarray:
    """The svec of each PSD block of the solver's form at z, margins applied, (141,)."""
    Q, Y, g, r = unpack(z)
    mats = lmi_matrices(lmi.model, lmi.r_c, data, Q, Y, g, r)
    mats["12b"] = -mats["12b"] - lmi.margin * np.eye(12)  # (12b) ⪯ −δ I
    return np.concatenate([mats[name][_SVEC[name][0], _SVEC[name][1]] * _SVEC[name][2]
                           for name, _ in _PSD_BLOCKS])


def _psd_linear_map(lmi: HinfLMI) -> tuple[np.ndarray, list[np.ndarray]]:
    """∂s/∂z of the PSD blocks as L0 + Σ_p A_k[p] L_p: (L0, [L_p]), each (141, 27).

    Found by evaluating :func:`lmi_matrices` at unit points: s is affine in z, and its
    linear part is affine in A_k (the term A Q + Q Aᵀ of (12b)).
    """

    def linear_part(A: np.ndarray) -> np.ndarray:
        data = LMIData(A, np.zeros(5), np.zeros(2), None, None)
        s0 = _psd_stack(lmi, data, np.zeros(N_VARS))
        return np.stack([_psd_stack(lmi, data, np.eye(N_VARS)[k]) - s0 for k in range(N_VARS)], axis=1)

    L0 = linear_part(np.zeros((5, 5)))
    return L0, [linear_part(np.eye(25)[p].reshape(5, 5)) - L0 for p in range(25)]


class _ConicForm:
    """One of the four problems as Clarabel data: s = b − A z ∈ K, minimise cᵀz.

    The solver's form of (31) is smaller than :func:`lmi_matrices` and equivalent to it:
      - Q ≻ 0 is implied by (12b) and (12d): if Q v = 0 then Y v = 0 by (12d), and
        vᵀ(12b)v < 0 would need |B1ᵀ v|²/g < 0. It is not passed to the solver.
      - (12e) is, given (31a), x_eᵀ Q⁻¹ x_e ≤ dissipation; (31a) is x_eᵀ Q⁻¹ x_e ≤ r, and
        r is minimised, so (12e) becomes the scalar row r ≤ dissipation.
    The check still tests every inequality of :func:`lmi_matrices`.

    K = [r_max − r ≥ 0 (bounded)] × [dissipation − r ≥ 0 (12e)] × PSD(12) × PSD(6)³.
    The constraint matrix has a fixed sparsity pattern; its values are
    −(L0 + T vec(A_k)) with T (nnz, 25).
    """

    def __init__(
        self, lmi: HinfLMI, with_12e: bool, bounded: bool, psd_map: tuple[np.ndarray, list[np.ndarray]]
    ) -> None:
        self.lmi = lmi
        self.bounded, self.with_12e = bounded, with_12e
        n_rows = int(bounded) + int(with_12e)
        self.cones = ([clarabel.NonnegativeConeT(n_rows)] if n_rows else []) + [
            clarabel.PSDTriangleConeT(n) for _, n in _PSD_BLOCKS
        ]
        self.c = np.zeros(N_VARS)
        if bounded:
            self.c[IDX_R], self.c[IDX_G] = lmi.q1, lmi.q2
        else:
            self.c[IDX_R], self.c[IDX_G] = 1.0, 1e-6  # least r: the least feasible ε
        scalar = np.zeros((n_rows, N_VARS))
        scalar[:, IDX_R] = -1.0  # r_max − r and dissipation − r
        psd_L0, psd_Lp = psd_map
        L0 = np.vstack([scalar, psd_L0])
        Lp = [np.vstack([np.zeros_like(scalar), L]) for L in psd_Lp]
        mask = (L0 != 0) | np.any(np.stack(Lp) != 0, axis=0)
        z_col, s_row = np.nonzero(mask.T)  # stored entries in column-major (CSC) order
        self.indptr = np.searchsorted(z_col, np.arange(N_VARS + 1)).astype(np.int64)
        self.indices = s_row.astype(np.int64)
        self.L0 = L0[s_row, z_col]
        self.T = np.stack([L[s_row, z_col] for L in Lp], axis=1)  # (nnz, 25)
        self.m = L0.shape[0]

    def constant(self, data: LMIData) -> np.ndarray:
        """s at z = 0: the vector b, (m,)."""
        return self._stack(data, np.zeros(N_VARS))

    def _stack(self, data: LMIData, z: np.ndarray) -> np.ndarray:
        """s(z), (m,): the scalar rows, then the PSD blocks."""
        r = float(z[IDX_R])
        rows = [data.r_max - r] if self.bounded else []  # r ≤ r_c (1 + ε)
        if self.with_12e:
            rows.append(data.dissipation - r)  # (12e), given (31a)
        return np.concatenate([np.array(rows, dtype=float), _psd_stack(self.lmi, data, z)])

    def matrix(self, A: np.ndarray) -> _CscMatrix:
        """The constraint matrix of Clarabel's form, A = −∂s/∂z, for the state matrix A_k."""
        values = -(self.L0 + self.T @ np.asarray(A, dtype=float).ravel())
        return _CscMatrix((self.m, N_VARS), values, self.indices, self.indptr)


class HinfLMI:
    """The problem (31) for a fixed error model, built once, solved per instant.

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
        psd_map = _psd_linear_map(self)
        self._forms = {
            (with_12e, bounded): _ConicForm(self, with_12e, bounded, psd_map)
            for with_12e in (False, True)
            for bounded in (False, True)
        }
        no_index = np.zeros(0, np.int64)
        self._P = _CscMatrix((N_VARS, N_VARS), np.zeros(0), no_index, np.zeros(N_VARS + 1, np.int64))  # P = 0
        self._settings = clarabel.DefaultSettings()
        self._settings.verbose = False
        for key, value in CLARABEL_SETTINGS.items():
            setattr(self._settings, key, value)

    def solve(self, data: LMIData) -> LMISolution:
        """Solve (31) (``data.r_max`` given) or the least-r problem (``r_max`` None)."""
        form = self._forms[(data.dissipation is not None, data.r_max is not None)]
        start = time.perf_counter()
        try:
            solver = clarabel.DefaultSolver(
                self._P, form.c, form.matrix(data.A), form.constant(data), form.cones, self._settings
            )
            result = solver.solve()
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # anything, a Rust panic included (a BaseException): a
            # controller that drives motors reports it and keeps its last gain
            why = f"{type(exc).__name__}: {exc}"
            return LMISolution("failed", None, None, np.nan, np.nan, 0, time.perf_counter() - start, why)
        elapsed = time.perf_counter() - start
        text = str(result.status).rsplit(".", 1)[-1]
        status = _STATUS.get(text, "failed")
        z = np.asarray(result.x, dtype=float)
        if status in ("optimal", "inaccurate") and (z.shape != (N_VARS,) or not np.all(np.isfinite(z))):
            status = "failed"
        if status not in ("optimal", "inaccurate"):
            return LMISolution(status, None, None, np.nan, np.nan, int(result.iterations), elapsed, text)
        Q, Y, g, r = unpack(z)
        return LMISolution(status, Q, Y, g, r, int(result.iterations), elapsed, text)

    def lmi_matrices(self, data: LMIData, sol: LMISolution) -> dict[str, np.ndarray]:
        """The numerical matrices of every inequality of (31) at a solution (for the check)."""
        return lmi_matrices(self.model, self.r_c, data, sol.Q, sol.Y, sol.g, sol.r)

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
