"""The small products of S4 and (16): P_k = Q_k⁻¹, K_k = Y_k Q_k⁻¹, x_eᵀ P x_e of (12e) and
(14), and u = K x_e + u_d of (16), computed operation for operation as the native core computes
them (``fmus/native/controller/mhhinf.c``: ``mh_inverse``, ``mh_quad``, ``mh_sample``,
``mh_evaluate``): plain left-to-right sums, no BLAS.

The LMI's solution is sensitive to its data: a difference of a few ulps in x_eᵀ P_{k−1} x_e (the
corner of (12e)) moves the interior-point method's optimum by about 1e-9 relative at the next
instant (the optimal Q is not unique), and the closed loop carries it on. With LAPACK's inverse
and BLAS's sums here against these loops in C, the two controllers drifted apart by up to
7.8e-6 N·m on the paper's run; with the same operations on both sides they take the same bits
(tests/test_native_core.py, tests/test_native_scenarios.py).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def gauss_jordan_inverse(Q: np.ndarray) -> np.ndarray:
    """The inverse of the (n, n) matrix Q by Gauss–Jordan elimination with partial pivoting
    (the first row of largest |pivot|), on the augmented matrix [Q | I], in the order of
    ``mh_inverse``: per column, pivot search and swap, the pivot row scaled by the reciprocal of
    the pivot, then every other row with a non-zero entry in the column reduced.

    Raises:
        numpy.linalg.LinAlgError: a zero pivot (Q singular).
    """
    n = Q.shape[0]
    a = [[float(Q[i, j]) for j in range(n)] + [1.0 if j == i else 0.0 for j in range(n)] for i in range(n)]
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(a[i][col]) > abs(a[piv][col]):
                piv = i
        if not abs(a[piv][col]) > 0.0:
            raise np.linalg.LinAlgError("singular matrix")
        a[col], a[piv] = a[piv], a[col]
        dinv = 1.0 / a[col][col]
        row = a[col] = [x * dinv for x in a[col]]
        for i in range(n):
            f = a[i][col]
            if i == col or f == 0.0:
                continue
            a[i] = [x - f * y for x, y in zip(a[i], row, strict=True)]
    return np.array([r[n:] for r in a])


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A (m, n) times B (n, p), each entry the sum over k = 0 … n−1 in that order (K = Y Q⁻¹)."""
    n = A.shape[1]
    return np.array([
        [sum_in_order(float(A[i, k]) * float(B[k, j]) for k in range(n)) for j in range(B.shape[1])]
        for i in range(A.shape[0])
    ])


def quad(x: np.ndarray, M: np.ndarray) -> float:
    """xᵀ M x for x (n,), M (n, n), as (x M) x: first v_j = Σ_i x_i M_ij, then Σ_j v_j x_j."""
    n = len(x)
    xs = [float(e) for e in x]
    v = [sum_in_order(xs[i] * float(M[i, j]) for i in range(n)) for j in range(n)]
    return sum_in_order(v[j] * xs[j] for j in range(n))


def feedback(K: np.ndarray, x_e: np.ndarray, u_d: np.ndarray) -> np.ndarray:
    """u = K x_e + u_d of (16), (2,) [N·m], before the clipping: (K x_e)_i summed in order, then + u_d,i."""
    return np.array([
        sum_in_order(float(K[i, j]) * float(x_e[j]) for j in range(K.shape[1])) + float(u_d[i])
        for i in range(K.shape[0])
    ])


def sum_in_order(terms: Iterable[float]) -> float:
    """0.0 + t_0 + t_1 + … from the left (Python's ``sum`` of floats is not guaranteed to be:
    since 3.12 it compensates)."""
    s = 0.0
    for term in terms:
        s += term
    return s
