"""The LMI problem (31) solved at each sampling instant, as conic data for the controller's own
interior-point method and for Clarabel.

Decision variables: Q = Qᵀ (5×5), Y (2×5), g = γ², r; 27 scalars. With the data of
one sampling instant t_k (A_k, x_e(t_k), u_jk,max of (13), and P_{k−1}, p_{k−1}):

    minimise  q1 r + q2 g   subject to
    (12b)  [[A Q + Q Aᵀ + B2 Y + Yᵀ B2ᵀ, B1, Q Cᵀ], [B1ᵀ, −g I, 0], [C Q, 0, −I]] ≺ 0
           Q ≻ 0
    (31a)  [[r, x_eᵀ], [x_e, Q]] ⪰ 0,   r ≤ r_c (1 + ε)
    (12d)  [[u_jk,max² / r_c, e_jᵀ Y], [Yᵀ e_j, Q]] ⪰ 0,   j = 1, 2
    (12e)  [[p0 − p_{k−1} + x_eᵀ P_{k−1} x_e, x_eᵀ], [x_e, Q]] ⪰ 0      (not at k = 0)

Strict inequalities hold with a margin δ: (12b) ⪯ −δ I (Q ≻ 0 follows, see
:class:`_SolverForm`). Besides (31) with r bounded there is the "least r" problem (r free,
minimise r), which gives the least feasible ε directly.

The inequalities are written once, in :func:`lmi_matrices`. The solver's form
(:class:`_SolverForm`: equivalent, smaller, with (12b) split along its sparsity) is built
from that function, and the conic data are derived from it when the problem is built:
every matrix is affine in the decision variables, and its linear part is affine in A_k
alone, so evaluating it at unit points gives a fixed sparsity pattern and a (nnz, 25) map
from A_k to the values of the constraint matrix; the constant terms are affine in
(x_e, u_max², r_max, dissipation). A solve then costs two matrix-vector products and the
iterations of the controller's own interior-point method (:mod:`fmu_controller.ipm`,
compiled with the package). An instance it does not solve (it claims only optimality) goes
to a Clarabel solver kept from the last instant, which decides: infeasibility is always
Clarabel's verdict.
Every solution is checked against :func:`lmi_matrices` by eigenvalues
(:meth:`HinfLMI.check_solution`) before it is used. ``fmu_controller.lmi_cvxpy`` states
the full problem with cvxpy, as an independent cross-check and for the benchmark.
"""

from __future__ import annotations

import ctypes
import math
import time
from dataclasses import dataclass
from typing import cast

import clarabel
import numpy as np

from fmu_controller import ipm, solver_lapack
from fmu_controller.linearisation import ErrorModel

solver_lapack.load()  # at import: Clarabel's LAPACK, without scipy.linalg (see that module)

#: Clarabel settings shared by the controller and the cvxpy cross-check, chosen by
#: measurement on the paper's run (every instance solved again with each candidate,
#: interleaved; `benchmarks/bench_paper.py`):
#:  - a static regularisation of 1e-7 (default 1e-8) makes Clarabel certify infeasibility
#:    where it otherwise stopped with a numerical error, and then iterative refinement of
#:    the KKT solves is not needed;
#:  - for the cvxpy form, the chordal decomposition of (12b) without merging its cliques and
#:    without the compact form takes 16 interior-point iterations instead of 17 (the
#:    controller's own form turns decomposition off, see :data:`_REUSE_SETTINGS`);
#:  - tolerances of 1e-9, tighter than Clarabel's 1e-8 defaults, so that the eigenvalue check
#:    with margin δ passes on the returned point. Gap tolerances of 1e-8 would save 5 % per
#:    solve, but make the closed loop sensitive to round-off: where ε > 0 the gain follows
#:    the least r closely. (tests/test_user_plant.py: a user's robot FMU equal to WMRPlant
#:    up to round-off ends 3e-11 m from it at 1e-9, 1.25e-6 m at 1e-8.)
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
_IQ = np.zeros((5, 5), dtype=np.intp)  # entry (i, j) of Q is z[_IQ[i, j]]
_IQ[np.triu_indices(5)] = np.arange(15)
_IQ = np.maximum(_IQ, _IQ.T)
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
        solver: "sdp_ipm" (the controller's interior-point method) or "clarabel": which
            returned the point or the verdict.
    """

    status: str
    Q: np.ndarray | None
    Y: np.ndarray | None
    g: float
    r: float
    iterations: int
    solve_time: float
    message: str
    solver: str = "clarabel"

    @property
    def ok(self) -> bool:
        """A point was returned (to be accepted only after :meth:`HinfLMI.check_solution`)."""
        return self.status in ("optimal", "inaccurate")


def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Q (5, 5) symmetric, Y (2, 5), g, r from the decision vector z (27,) (or longer: the
    solver's split variables follow)."""
    return z[_IQ], z[15:25].reshape(2, 5).copy(), float(z[IDX_G]), float(z[IDX_R])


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


def _w_components(B1: np.ndarray) -> list[tuple[list[int], list[int]]]:
    """The disturbance channels of B1 (5, n_w) grouped into independent parts: (state rows,
    channels) of each connected component of the graph "channel i acts on state j". With
    B1 of (8) these are ([3], [0]) and ([4], [1])."""
    parts: list[tuple[list[int], list[int]]] = []
    for i in range(B1.shape[1]):
        rows, cols = {int(j) for j in np.flatnonzero(B1[:, i])}, {i}
        for part in [p for p in parts if rows & set(p[0])]:
            parts.remove(part)
            rows |= set(part[0])
            cols |= set(part[1])
        parts.append((sorted(rows), sorted(cols)))
    return parts


#: Indices in (12b) of the states and the outputs (the x-z block).
_XZ = np.r_[0:5, 7:12]


class _SolverForm:
    """How the inequalities of :func:`lmi_matrices` become the cones of the solver's form.

    The form is smaller than (31) and equivalent to it:
      - Q ≻ 0 is implied by (12b) and (12d): if Q v = 0 then Y v = 0 by (12d), and
        vᵀ(12b)v < 0 would need |B1ᵀ v|²/g < 0. It is not passed to the solver.
      - (12e) is, given (31a), x_eᵀ Q⁻¹ x_e ≤ dissipation; (31a) is x_eᵀ Q⁻¹ x_e ≤ r, and
        r is minimised, so (12e) becomes the scalar row r ≤ dissipation.
      - (12b) ⪯ −δ I is split along its sparsity. With N = −(12b) − δ I, ordered as the
        states x (5), the disturbance channels w (2) and the outputs z (5), N_wz = 0 and
        N_ww = (g − δ) I: the channels meet only the states they act on (B1). So N ⪰ 0 if and only if,
        for some T_c, each part c of B1 (:func:`_w_components`) has
        [[T_c, −B1_c], [−B1_cᵀ, (g − δ) I]] ⪰ 0 and the x-z block of N with T_c taken from
        its x-x corner is ⪰ 0 (the sum of the embedded blocks is N; conversely
        T_c = B1_c B1_cᵀ/(g − δ), the Schur complement). For (8) that is two 2×2 blocks
        and one 10×10 instead of a 12×12, with two more variables a3, a4 (the T_c), and
        no chordal decomposition left for the solver to do.
    The check still tests every inequality of :func:`lmi_matrices`.

    The solver's decision vector is z (27,) of :func:`unpack` followed by the entries of
    the T_c (upper triangles).
    """

    def __init__(self, B1: np.ndarray) -> None:
        self.parts = []  # (state rows, indices in N of the block), per part of B1
        for rows, channels in _w_components(B1):
            self.parts.append((rows, rows + [5 + i for i in channels]))
        n_t = [len(rows) * (len(rows) + 1) // 2 for rows, _ in self.parts]
        self.n_vars = N_VARS + sum(n_t)
        self.sizes = [len(idx) for _, idx in self.parts] + [len(_XZ), 6, 6, 6]
        # Each block's svec as a gather from [N, (31a), (12d_1), (12d_2), 0] (flattened),
        # plus a fixed map of the T_c: s = src[gather] · scale + T_map z[27:].
        zero = 144 + 3 * 36
        gather: list[int] = []
        scale: list[float] = []
        t_entries: list[tuple[int, int, float]] = []  # (row of s, T variable, coefficient)
        t_var = 0
        xz_t: dict[tuple[int, int], int] = {}  # (state row, state row) in the x-z block → T variable
        for rows, idx in self.parts:
            n = len(rows)
            t_of = {}
            for b in range(n):
                for a in range(b + 1):
                    t_of[(a, b)] = t_var
                    xz_t[(rows[a], rows[b])] = t_var
                    t_var += 1
            for i, j, sc in zip(*_svec_indices(len(idx)), strict=True):
                if j < n:  # T_c in the top-left corner
                    t_entries.append((len(gather), t_of[(i, j)], sc))
                    gather.append(zero)
                else:
                    gather.append(12 * idx[i] + idx[j])
                scale.append(sc)
        for i, j, sc in zip(*_svec_indices(len(_XZ)), strict=True):  # x-z block, T_c from its corner
            if (_XZ[i], _XZ[j]) in xz_t:
                t_entries.append((len(gather), xz_t[(_XZ[i], _XZ[j])], -sc))
            gather.append(12 * _XZ[i] + _XZ[j])
            scale.append(sc)
        for offset in (144, 180, 216):  # (31a), (12d_1), (12d_2)
            for i, j, sc in zip(*_svec_indices(6), strict=True):
                gather.append(offset + 6 * i + j)
                scale.append(sc)
        self._gather, self._scale = np.array(gather), np.array(scale)
        self._t_map = np.zeros((len(gather), sum(n_t)))
        for row, var, coefficient in t_entries:
            self._t_map[row, var] += coefficient

    def psd_stack(self, lmi: HinfLMI, data: LMIData, z: np.ndarray) -> np.ndarray:
        """The svec of each PSD block of the solver's form at z (n_vars,), margins applied."""
        Q, Y, g, r = unpack(z)
        mats = lmi_matrices(lmi.model, lmi.r_c, data, Q, Y, g, r)
        N = -mats["12b"] - lmi.margin * np.eye(12)  # (12b) ⪯ −δ I  ⟺  N ⪰ 0
        src = np.concatenate([N.ravel(), *(mats[k].ravel() for k in ("31a", "12d_1", "12d_2")), [0.0]])
        return src[self._gather] * self._scale + self._t_map @ z[N_VARS:]

    def linear_map(self, lmi: HinfLMI) -> tuple[np.ndarray, list[np.ndarray]]:
        """∂s/∂z of the PSD blocks as L0 + Σ_p A_k[p] L_p: (L0, [L_p]), each (m_psd, n_vars).

        Found by evaluating :meth:`psd_stack` at unit points: s is affine in z, and its
        linear part is affine in A_k (the term A Q + Q Aᵀ of (12b)). The columns of the
        variables that meet A_k are found first, with one random A, and only those are
        probed again for each entry of A.
        """
        unit = np.eye(self.n_vars)

        def linear_part(A: np.ndarray, columns: range | np.ndarray) -> np.ndarray:
            data = LMIData(A, np.zeros(5), np.zeros(2), None, None)
            s0 = self.psd_stack(lmi, data, np.zeros(self.n_vars))
            return np.stack([self.psd_stack(lmi, data, unit[k]) - s0 for k in columns], axis=1)

        every = range(self.n_vars)
        L0 = linear_part(np.zeros((5, 5)), every)
        probe = np.random.default_rng(0).uniform(1.0, 2.0, (5, 5))
        meets_A = np.flatnonzero(np.any(linear_part(probe, every) != L0, axis=0))
        Lp = []
        for p in range(25):
            L = np.zeros_like(L0)
            L[:, meets_A] = linear_part(np.eye(25)[p].reshape(5, 5), meets_A) - L0[:, meets_A]
            Lp.append(L)
        return L0, Lp


class _ConicForm:
    """One of the four problems as Clarabel data: s = b − A z ∈ K, minimise cᵀz.

    K = [r_max − r ≥ 0 (bounded)] × [dissipation − r ≥ 0 (12e)] × the PSD blocks of
    :class:`_SolverForm`. The constraint matrix has a fixed sparsity pattern; its values are
    −(L0 + T vec(A_k)) with T (nnz, 25). The vector b is affine in (x_e, u_max², r_max,
    dissipation) and does not depend on A_k: b = b0 + J p.

    The Clarabel solver is made with the form (its set-up, ~0.4 ms, is not paid at the first
    instant) and updated with the new A and b at each solve. With the settings of
    :data:`_REUSE_SETTINGS` an updated solver returns bitwise what a new one would.
    """

    def __init__(
        self, lmi: HinfLMI, with_12e: bool, bounded: bool, psd_map: tuple[np.ndarray, list[np.ndarray]],
        settings: clarabel.DefaultSettings, native: ctypes.CDLL | None,
    ) -> None:
        self.lmi = lmi
        self.settings = settings
        self.bounded, self.with_12e = bounded, with_12e
        self.n_vars = n = lmi.form.n_vars
        n_rows = int(bounded) + int(with_12e)
        self.cones = ([clarabel.NonnegativeConeT(n_rows)] if n_rows else []) + [
            clarabel.PSDTriangleConeT(size) for size in lmi.form.sizes
        ]
        self.c = np.zeros(n)
        if bounded:
            self.c[IDX_R], self.c[IDX_G] = lmi.q1, lmi.q2
        else:
            self.c[IDX_R], self.c[IDX_G] = 1.0, 1e-6  # least r: the least feasible ε
        scalar = np.zeros((n_rows, n))
        scalar[:, IDX_R] = -1.0  # r_max − r and dissipation − r
        psd_L0, psd_Lp = psd_map
        L0 = np.vstack([scalar, psd_L0])
        Lp = [np.vstack([np.zeros_like(scalar), L]) for L in psd_Lp]
        mask = (L0 != 0) | np.any(np.stack(Lp) != 0, axis=0)
        z_col, s_row = np.nonzero(mask.T)  # stored entries in column-major (CSC) order
        self.indptr = np.searchsorted(z_col, np.arange(n + 1)).astype(np.int64)
        self.indices = s_row.astype(np.int64)
        self.L0 = L0[s_row, z_col]
        self.T = np.stack([L[s_row, z_col] for L in Lp], axis=1)  # (nnz, 25)
        self.m = L0.shape[0]
        # b = b0 + J p, p = (x_e, u_max², r_max, dissipation), from _stack at unit data
        zero = np.zeros(n)
        base = LMIData(np.zeros((5, 5)), np.zeros(5), np.zeros(2), 0.0 if with_12e else None,
                       0.0 if bounded else None)
        self.b0 = self._stack(base, zero)
        unit = np.eye(9)
        self.J = np.stack([self._stack(self._data(base, unit[k]), zero) - self.b0 for k in range(9)], axis=1)
        self._P = _CscMatrix((n, n), np.zeros(0), np.zeros(0, np.int64), np.zeros(n + 1, np.int64))  # P = 0
        self._ipm = None if native is None else ipm.ConicIPM(
            native, [1] * n_rows + list(lmi.form.sizes), self.indptr, self.indices, self.c)
        self._solver: clarabel.DefaultSolver | None = None
        try:  # its set-up now, not at the first instant; should it fail, solve() makes one
            self._new_solver(self.matrix(np.zeros((5, 5))), self.b0)
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException:  # a Rust panic included
            self._solver = None

    def _data(self, base: LMIData, p: np.ndarray) -> LMIData:
        """LMIData with (x_e, u_max², r_max, dissipation) = p (9,)."""
        return LMIData(base.A, p[:5], np.sqrt(p[5:7]), p[8] if self.with_12e else None,
                       p[7] if self.bounded else None)

    def constant(self, data: LMIData) -> np.ndarray:
        """s at z = 0: the vector b, (m,)."""
        u = np.asarray(data.u_max, dtype=float)
        p = np.concatenate([np.asarray(data.x_e, dtype=float), u * u,
                            [data.r_max or 0.0, data.dissipation or 0.0]])
        return self.b0 + self.J @ p

    def _stack(self, data: LMIData, z: np.ndarray) -> np.ndarray:
        """s(z), (m,): the scalar rows, then the PSD blocks."""
        r = float(z[IDX_R])
        rows = []
        if self.bounded:  # this form is made for data with r_max (and, with 12e, a dissipation)
            rows.append(cast(float, data.r_max) - r)  # r ≤ r_c (1 + ε)
        if self.with_12e:
            rows.append(cast(float, data.dissipation) - r)  # (12e), given (31a)
        return np.concatenate([np.array(rows, dtype=float), self.lmi.form.psd_stack(self.lmi, data, z)])

    def values(self, A: np.ndarray) -> np.ndarray:
        """The stored entries of the constraint matrix, A = −∂s/∂z, for the state matrix A_k."""
        return -(self.L0 + self.T @ np.asarray(A, dtype=float).ravel())

    def matrix(self, A: np.ndarray) -> _CscMatrix:
        """The constraint matrix of Clarabel's form for the state matrix A_k."""
        return self._csc(self.values(A))

    def _csc(self, values: np.ndarray) -> _CscMatrix:
        return _CscMatrix((self.m, self.n_vars), values, self.indices, self.indptr)

    def _new_solver(self, A: _CscMatrix, b: np.ndarray) -> clarabel.DefaultSolver:
        self._solver = clarabel.DefaultSolver(self._P, self.c, A, b, self.cones, self.settings)
        return self._solver

    def solve(self, data: LMIData, native: bool = True) -> _Outcome:
        """This problem solved for the data of one instant: by the controller's interior-point
        method (unless ``native`` is False), or, where that does not reach the optimum, by
        Clarabel."""
        b = self.constant(data)
        values = self.values(data.A)
        reason, spent = None, 0
        if self._ipm is not None and native:
            try:
                code, z, spent = self._ipm.solve(values, b)
            except Exception as exc:  # whatever went wrong, Clarabel decides
                code, reason = ipm.NUMERICAL, f"{type(exc).__name__}: {exc}"
            if code == ipm.SOLVED and np.all(np.isfinite(z)):
                return _Outcome("Solved", z, spent, "Solved (interior point of fmu_controller/sdp_ipm.c)",
                                "sdp_ipm")
            reason = reason or ("a point that is not finite" if code == ipm.SOLVED else ipm.REASONS.get(code))
        try:
            if self._solver is None:
                solver = self._new_solver(self._csc(values), b)
            else:
                solver = self._solver
                solver.update(A=values, b=b)
            result = solver.solve()
        except BaseException:
            self._solver = None  # never reuse a solver that failed
            raise
        text = str(result.status).rsplit(".", 1)[-1]
        message = text if reason is None else f"{text} (Clarabel; the interior point method: {reason})"
        return _Outcome(text, np.asarray(result.x, dtype=float), spent + int(result.iterations), message,
                        "clarabel")


@dataclass(frozen=True)
class _Outcome:
    """A solve of one problem: Clarabel's status text, the point z (n_vars,), the iterations
    of every method tried, what to report, and which solver gave the result."""

    status: str
    z: np.ndarray
    iterations: int
    message: str
    solver: str


#: Settings that let one Clarabel solver serve every instant (DefaultSolver.update): Clarabel
#: refuses updates with chordal decomposition or presolve on (the split of (12b) in
#: :class:`_SolverForm` leaves nothing to decompose); without equilibration an updated
#: solver returns bitwise the result of a new one (with it, the scaling would be that of
#: the first instant); one thread. Measured on the paper's run: 3.6 ms per solve instead of
#: 4.4 ms, same median iteration count.
_REUSE_SETTINGS: dict[str, float | int | bool | str] = {
    "chordal_decomposition_enable": False,
    "presolve_enable": False,
    "equilibrate_enable": False,
    "max_threads": 1,
}


class HinfLMI:
    """The problem (31) for a fixed error model, built once, solved per instant.

    Not thread-safe: each problem kind keeps one Clarabel solver, updated and solved in
    turn (and the interior-point method's buffers), so one instance serves one controller.

    Args:
        model: B1, B2, C of the error model (7).
        r_c: ellipsoid level r_c.  q1, q2: cost weights of (31).
        margin: δ of the strict inequalities.
        check_tol: tolerance of the eigenvalue check of the non-strict inequalities.
        native: try the compiled interior-point method (:mod:`fmu_controller.ipm`) first,
            where it was built; False: Clarabel alone.
    """

    def __init__(
        self, model: ErrorModel, r_c: float, q1: float, q2: float, margin: float, check_tol: float,
        native: bool = True,
    ) -> None:
        self.model = model
        self.r_c, self.q1, self.q2 = r_c, q1, q2
        self.margin, self.check_tol = margin, check_tol
        #: the compiled interior-point method, tried first (None: Clarabel alone)
        self.native = ipm.load() if native else None
        self._forms = self._build_forms()

    def _build_forms(self) -> dict[tuple[bool, bool], _ConicForm]:
        """The four problems (with (12e) or not, r bounded or not) in the solver's form."""
        self.form = _SolverForm(self.model.B1)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        for key, value in {**CLARABEL_SETTINGS, **_REUSE_SETTINGS}.items():
            setattr(settings, key, value)
        psd_map = self.form.linear_map(self)
        return {
            (with_12e, bounded): _ConicForm(self, with_12e, bounded, psd_map, settings, self.native)
            for with_12e in (False, True)
            for bounded in (False, True)
        }

    def solve(self, data: LMIData, native: bool = True) -> LMISolution:
        """Solve (31) (``data.r_max`` given) or the least-r problem (``r_max`` None); with
        ``native`` False by Clarabel alone."""
        form = self._forms[(data.dissipation is not None, data.r_max is not None)]
        start = time.perf_counter()
        try:
            result = form.solve(data, native)
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # anything, a Rust panic included (a BaseException): a
            # controller that drives motors reports it and keeps its last gain
            why = f"{type(exc).__name__}: {exc}"
            return LMISolution("failed", None, None, np.nan, np.nan, 0, time.perf_counter() - start, why)
        elapsed = time.perf_counter() - start
        status = _STATUS.get(result.status, "failed")
        z = result.z
        if status in ("optimal", "inaccurate") and (z.shape != (form.n_vars,) or not np.all(np.isfinite(z))):
            status = "failed"
        if status not in ("optimal", "inaccurate"):
            return LMISolution(status, None, None, np.nan, np.nan, result.iterations, elapsed, result.message,
                               result.solver)
        Q, Y, g, r = unpack(z)
        return LMISolution(status, Q, Y, g, r, result.iterations, elapsed, result.message, result.solver)

    def solve_valid(self, data: LMIData) -> tuple[LMISolution | None, list[LMISolution]]:
        """Solve (31) and check the point: (the point that passes :meth:`check_solution`, or
        None; every solution computed). A point of the interior-point method that fails the
        check is solved for again by Clarabel alone, which then decides."""
        sol = self.solve(data)
        tried = [sol]
        if sol.ok and not self.check_solution(data, sol):
            return sol, tried
        if sol.solver == "sdp_ipm":
            sol = self.solve(data, native=False)
            tried.append(sol)
            if sol.ok and not self.check_solution(data, sol):
                return sol, tried
        return None, tried

    def lmi_matrices(self, data: LMIData, sol: LMISolution) -> dict[str, np.ndarray]:
        """The numerical matrices of every inequality of (31) at a solution (for the check)."""
        if sol.Q is None or sol.Y is None:
            raise ValueError(f"no matrices of (31) without a solution (status {sol.status!r})")
        return lmi_matrices(self.model, self.r_c, data, sol.Q, sol.Y, sol.g, sol.r)

    def check_solution(self, data: LMIData, sol: LMISolution) -> list[str]:
        """Eigenvalue check of every inequality of (31); returns the violated ones (empty: valid).

        (12b) must have all eigenvalues < 0 and Q all > 0 (strict); the others
        ≥ −check_tol·(1 + ‖M‖); r ≤ r_max + check_tol. A point with a NaN or infinite entry
        is refused as such.
        """
        if not sol.ok or sol.Q is None or sol.Y is None:
            return ["no solution"]
        point = np.concatenate([sol.Q.ravel(), sol.Y.ravel(), [sol.g, sol.r]])
        if not np.all(np.isfinite(point)):  # eigvalsh would raise on it
            return [f"not a finite point (γ² = {sol.g!r}, r = {sol.r!r})"]
        bad = []
        mats = self.lmi_matrices(data, sol)
        top = np.linalg.eigvalsh((mats["12b"] + mats["12b"].T) / 2).max()
        if top >= 0.0:
            bad.append(f"(12b) max eigenvalue {top:.3g} ≥ 0")
        low = np.linalg.eigvalsh((sol.Q + sol.Q.T) / 2).min()
        if low <= 0.0:
            bad.append(f"Q min eigenvalue {low:.3g} ≤ 0")
        names = [name for name in mats if name not in ("12b", "Q")]  # the (6, 6) ones, in one call
        stack = np.stack([mats[name] for name in names])
        eig = np.linalg.eigvalsh((stack + stack.transpose(0, 2, 1)) / 2)
        for name, e in zip(names, eig, strict=True):
            if e.min() < -self.check_tol * (1.0 + np.abs(e).max()):
                bad.append(f"({name}) min eigenvalue {e.min():.3g} < 0")
        if data.r_max is not None and sol.r > data.r_max + self.check_tol:
            bad.append(f"r = {sol.r:.6g} > r_c(1+ε) = {data.r_max:.6g}")
        if sol.g <= 0:
            bad.append(f"γ² = {sol.g!r} not positive")
        return bad
