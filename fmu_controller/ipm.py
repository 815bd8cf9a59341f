"""The controller's own interior-point method for (31): ``sdp_ipm.c``, called through ctypes.

The C file is compiled with the package (``pip install`` builds it as
``fmu_controller/_sdp_ipm.abi3.so``; the FMU builds copy it). It solves the conic form of
:class:`fmu_controller.lmi._ConicForm`,

    minimise cᵀz  subject to  G z + s = h,  s ∈ K,

K a product of nonnegative rows and PSD blocks in Clarabel's svec, with an infeasible-start,
Nesterov–Todd scaled predictor-corrector method written for blocks of at most 16 rows. It only
ever claims optimality: an iteration limit, a likely infeasible problem or a numerical failure
is reported, and the caller hands that instance to Clarabel, which decides.

Without the compiled library (sources run without installing, no C compiler at install),
:func:`load` returns None and the controller uses Clarabel alone. Built and run on Linux x86-64
(and, in the native controller FMU, as a win64 DLL under Wine).
"""

from __future__ import annotations

import ctypes
import functools
from dataclasses import astuple, dataclass
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path

import numpy as np

#: Return codes of sdp_ipm_solve, and their text.
SOLVED, MAX_ITER, NUMERICAL, INFEASIBLE, BAD_INPUT = range(5)
REASONS = {
    SOLVED: "solved", MAX_ITER: "iteration limit", NUMERICAL: "numerical failure",
    INFEASIBLE: "likely infeasible", BAD_INPUT: "bad input",
}

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_INT_P = ctypes.POINTER(ctypes.c_int)


@dataclass(frozen=True)
class IPMSettings:
    """Settings of the method (the order is that of sdp_ipm_solve's ``settings``).

    Attributes:
        tol_gap_abs, tol_gap_rel: duality gap, absolute and relative [-].
        tol_feas: primal and dual residuals, relative to the data [-].
        max_iter: iterations before giving the instance to Clarabel.
        step_fraction: fraction of the step to the boundary of K [-].
        regularization: δ added to the diagonal of ĜᵀĜ [-]; as Clarabel's static
            regularisation, it keeps the Newton system solvable where the optimum is not
            unique (the optimal Q of (31) is not).
    """

    tol_gap_abs: float = 1e-9
    tol_gap_rel: float = 1e-9
    tol_feas: float = 1e-9
    max_iter: int = 50
    step_fraction: float = 0.99
    regularization: float = 1e-9


def library_path() -> Path | None:
    """The compiled sdp_ipm.c next to this module (by the interpreter's order of extension
    suffixes, as an import would choose), or None."""
    here = Path(__file__).resolve().parent
    for suffix in EXTENSION_SUFFIXES:
        path = here / f"_sdp_ipm{suffix}"
        if path.is_file():
            return path
    return None


def load(path: Path | None = None) -> ctypes.CDLL | None:
    """The compiled library (ctypes), or None where it was not built or does not load.

    Loaded once per process and path: FMUs of one build share this module, and an FMU
    instance made after the folder of the first one was removed still finds it.
    """
    return _load(str(path) if path is not None else None)


@functools.cache
def _load(path: str | None) -> ctypes.CDLL | None:
    found = Path(path) if path is not None else library_path()
    if found is None:
        return None
    try:
        lib = ctypes.CDLL(str(found))
    except OSError:
        return None
    fn = lib.sdp_ipm_solve
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, _INT_P, _INT_P, _INT_P,
                   _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P, _DOUBLE_P]
    return lib


def _ptr(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(_DOUBLE_P if a.dtype == np.float64 else _INT_P)


class ConicIPM:
    """One problem shape solved for new values: fixed cones, sparsity of G and cost c.

    Args:
        lib: from :func:`load`.
        block_sizes: the blocks of K in order, 1 for each nonnegative row.
        colptr (n + 1,), rowidx (nnz,): G in compressed sparse columns, rows sorted.
        c: (n,) cost.
        settings: of the method.
    """

    def __init__(
        self, lib: ctypes.CDLL, block_sizes: list[int], colptr: np.ndarray, rowidx: np.ndarray,
        c: np.ndarray, settings: IPMSettings | None = None,
    ) -> None:
        self._fn = lib.sdp_ipm_solve
        self.sizes = np.ascontiguousarray(block_sizes, dtype=np.intc)
        self.colptr = np.ascontiguousarray(colptr, dtype=np.intc)
        self.rowidx = np.ascontiguousarray(rowidx, dtype=np.intc)
        self.c = np.ascontiguousarray(c, dtype=float)
        self.n = self.c.size
        self.m = int(sum(k * (k + 1) // 2 for k in block_sizes))
        self.nnz = int(self.colptr[-1]) if self.colptr.size else 0
        if self.colptr.shape != (self.n + 1,) or self.rowidx.shape != (self.nnz,):
            raise ValueError(f"G: colptr must have n + 1 = {self.n + 1} entries and rowidx colptr[-1] "
                             f"(got {self.colptr.size} and {self.rowidx.size})")
        self.settings = np.array(astuple(settings or IPMSettings()), dtype=float)
        self._s, self._z, self.info = np.zeros(self.m), np.zeros(self.m), np.zeros(6)
        # the pointers of the arrays that do not change from call to call, made once
        self._fixed = (_ptr(self.sizes), _ptr(self.colptr), _ptr(self.rowidx))
        self._tail = (_ptr(self.c), _ptr(self.settings))
        self._out = (_ptr(self._s), _ptr(self._z), _ptr(self.info))

    def solve(self, values: np.ndarray, h: np.ndarray) -> tuple[int, np.ndarray, int]:
        """(code, z (n,), iterations) for G's stored entries ``values`` (nnz,) and h (m,)."""
        values = np.ascontiguousarray(values, dtype=float)
        h = np.ascontiguousarray(h, dtype=float)
        if values.shape != (self.nnz,) or h.shape != (self.m,):
            raise ValueError(f"values must have {self.nnz} entries and h {self.m} "
                             f"(got {values.size} and {h.size})")
        x = np.zeros(self.n)
        code = self._fn(self.n, self.m, self.sizes.size, *self._fixed, _ptr(values), _ptr(h), *self._tail,
                        _ptr(x), *self._out)
        return int(code), x, int(self.info[0])
