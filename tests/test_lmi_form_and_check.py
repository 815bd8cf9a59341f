"""The statement of (31) in fmu_controller/lmi.py against the paper, entry by entry, the
eigenvalue check at the edges of its tolerances, the solver's form (svec, cone order, split
variables) and what a solve returns when the solver fails: tests written for the mutants of
lmi.py that the other tests let survive (benchmarks/mutation.sh).

Every matrix here is built from the formulas of (31) as the paper states them
(../shared/paper/NOTES.md; D1 = D2 = 0), not from lmi.py, and the points that probe the check
are made with known eigenvalues, so that each verdict is known without calling eigvalsh.
"""

from __future__ import annotations

import math
import time

import clarabel
import numpy as np
import pytest

from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import (
    HinfLMI,
    LMIData,
    LMISolution,
    _Outcome,
    _svec_indices,
    _w_components,
    lmi_matrices,
    unpack,
)
from plant_models import RobotParameters
from references.flat import EightReference

MODEL = ErrorModel.from_parameters(RobotParameters(), (2, 2, 0.7, 0.5, 0.5))
R_C = 2.5  # not 1, so that a lost or misplaced r_c shows
#: a power of two: every threshold below, −TOL·(1 + ‖M‖) with ‖M‖ an integer or 1/8, is then
#: exact in binary, and the margins of the probes (20 % of it) are ~1e11 times the round-off
#: of the eigenvalues of 6×6 matrices with entries ≤ 10 (~1e-15)
TOL = 2.0**-10
XZ = list(range(5)) + list(range(7, 12))  # states and outputs in (12b)


@pytest.fixture(scope="module")
def lmi() -> HinfLMI:
    return HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, TOL)


def _random_model(rng: np.random.Generator) -> ErrorModel:
    """Dense B1, B2, C: every entry of every block of (12b) depends on them."""
    return ErrorModel(B1=rng.normal(size=(5, 2)), B2=rng.normal(size=(5, 2)), C=rng.normal(size=(5, 5)))


def _spd(rng: np.random.Generator, n: int = 5) -> np.ndarray:
    G = rng.normal(size=(n, n))
    return G @ G.T + n * np.eye(n)


def _paper_31(model: ErrorModel, r_c: float, data: LMIData, Q: np.ndarray, Y: np.ndarray, g: float,
              r: float) -> dict[str, np.ndarray]:
    """(12b), Q, (31a), (12d), (12e) written out with np.block from the paper's (31)."""
    B1, B2, C, A = model.B1, model.B2, model.C, data.A
    x = np.asarray(data.x_e, dtype=float)[:, None]
    D1, D2 = np.zeros((5, 2)), np.zeros((5, 2))  # Section IV
    out = {
        "12b": np.block([[A @ Q + Q @ A.T + B2 @ Y + Y.T @ B2.T, B1, Q @ C.T + Y.T @ D2.T],
                         [B1.T, -g * np.eye(2), D1.T],
                         [C @ Q + D2 @ Y, D1, -np.eye(5)]]),
        "Q": Q,
        "31a": np.block([[np.array([[r]]), x.T], [x, Q]]),
    }
    for j in range(2):
        e_j = np.eye(2)[:, [j]]
        out[f"12d_{j + 1}"] = np.block([[np.array([[data.u_max[j] ** 2 / r_c]]), e_j.T @ Y], [Y.T @ e_j, Q]])
    if data.dissipation is not None:
        out["12e"] = np.block([[np.array([[data.dissipation]]), x.T], [x, Q]])
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_12e", [False, True])
def test_lmi_matrices_are_the_blocks_of_31_entry_by_entry(seed: int, with_12e: bool) -> None:
    """Random Q ≻ 0, Y, g ≠ r, A_k, x_e, u_max and a dense random model (every block of (12b)
    filled, B1 and B2 in every row): each matrix equals the paper's, entry by entry, and there
    is no other. Tolerance 1e-12: the same products of numbers of order 1–10, summed in
    another order at most (round-off ~1e-14)."""
    rng = np.random.default_rng(seed)
    for model in (MODEL, _random_model(rng)):
        Q, Y, g, r = _spd(rng), rng.normal(size=(2, 5)), 0.3 + rng.random(), 1.7 + rng.random()
        data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), 0.5 + rng.random(2),
                       0.9 + rng.random() if with_12e else None, 1.0)
        got = lmi_matrices(model, R_C, data, Q, Y, g, r)
        want = _paper_31(model, R_C, data, Q, Y, g, r)
        assert list(got) == list(want)  # the names, in the order the check reports them
        for name, M in want.items():
            assert got[name].shape == M.shape, name
            assert np.allclose(got[name], M, rtol=0.0, atol=1e-12), name


def test_the_solution_s_matrices_are_those_of_its_own_q_y_g_r(lmi: HinfLMI) -> None:
    """HinfLMI.lmi_matrices passes Q, Y, g, r of the solution in their places (g ≠ r here) and
    refuses a solution without Q or without Y, naming its status."""
    rng = np.random.default_rng(5)
    Q, Y = _spd(rng), rng.normal(size=(2, 5))
    data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), np.array([0.7, 1.1]), 0.8, 1.0)
    sol = LMISolution("optimal", Q, Y, 0.25, 3.5, 1, 0.0, "")
    want = _paper_31(MODEL, R_C, data, Q, Y, 0.25, 3.5)
    got = lmi.lmi_matrices(data, sol)
    assert list(got) == list(want)
    assert all(np.allclose(got[k], want[k], rtol=0.0, atol=1e-12) for k in want)
    for Qs, Ys in ((None, Y), (Q, None)):
        with pytest.raises(ValueError, match="status 'inaccurate'"):
            lmi.lmi_matrices(data, LMISolution("inaccurate", Qs, Ys, 0.25, 3.5, 1, 0.0, ""))


# The check. A probe point: A_k = −a I, Q diagonal and Y, x_e zero but where one 6×6 block of
# (31) is given a 2×2 part [[m, d], [d, m]] (eigenvalues m ± d) in the row and column of state k
# (0: B2, B1 and C's coupling leave (12b) ≺ 0 there). Each 6×6 matrix then has known
# eigenvalues: its corner or m ± d, and the diagonal of Q.

def _point(block: str | None, lam_min: float, lam_max: float, g: float = 0.5, k: int = 0,
           q: float | None = None) -> tuple[LMIData, LMISolution]:
    """A point at which (12b) ≺ 0 and Q ≻ 0 hold, and every 6×6 matrix of (31) has its
    eigenvalues in [q_min, lam_max], except ``block``, whose least eigenvalue is lam_min.
    With ``block`` None, lam_max only sets the scale."""
    q = lam_max if q is None else q
    m, d = (lam_max + lam_min) / 2, (lam_max - lam_min) / 2
    Qd = np.full(5, q)
    x_e, Y = np.zeros(5), np.zeros((2, 5))
    u_max = np.full(2, math.sqrt(q * R_C))  # corners of (12d) = q
    r, dissipation = q, q
    if block is not None:
        Qd[k] = m
        if block == "31a":
            r, x_e[k] = m, d
            dissipation = None  # (12e) would share x_e
        elif block == "12e":
            dissipation, x_e[k] = m, d
            r = lam_max + d * d / m  # (31a) [[r, d], [d, m]] ⪰ 0: r ≥ d²/m; its eigenvalues grow
        else:
            j = int(block[-1]) - 1
            u_max[j], Y[j, k] = math.sqrt(m * R_C), d
    data = LMIData(-50.0 * np.eye(5), x_e, u_max, dissipation, None)
    return data, LMISolution("optimal", np.diag(Qd), Y, g, r, 1, 0.0, "")


BLOCKS = ["31a", "12d_1", "12d_2", "12e"]


def _named(bad: list[str], block: str) -> bool:
    return any(f"({block})" in v for v in bad)


def test_the_probe_points_have_the_eigenvalues_they_claim(lmi: HinfLMI) -> None:
    """The construction above, checked once by eigenvalues (round-off 1e-12 on entries ≤ 20)."""
    for block in BLOCKS:
        data, sol = _point(block, -0.3, 10.0)
        mats = lmi.lmi_matrices(data, sol)
        e = np.linalg.eigvalsh(mats[block])
        assert e.min() == pytest.approx(-0.3, abs=1e-12) and e.max() == pytest.approx(10.0, abs=1e-12)
        for other in set(mats) - {block, "12b", "Q"}:
            assert np.linalg.eigvalsh(mats[other]).min() > 0.0, (block, other)
        assert np.linalg.eigvalsh(mats["12b"]).max() < -1e-3 and np.linalg.eigvalsh(sol.Q).min() > 0


@pytest.mark.parametrize("block", BLOCKS)
@pytest.mark.parametrize("scale", [10.0, 0.125])  # ‖M‖ large, and small beside 1
def test_each_6x6_inequality_is_checked_with_tolerance_relative_to_1_plus_its_norm(
    lmi: HinfLMI, block: str, scale: float
) -> None:
    """min eig ≥ −check_tol·(1 + ‖M‖) is accepted, below it refused, naming the inequality and
    only it: at 0.8 and 1.25 times the threshold (its factors 1 + ‖M‖ and the sign of the
    bound show at ‖M‖ = 10, an offset 2 instead of 1 or an eigenvalue scaled by 2 or 1/3 at
    ‖M‖ = 1/8)."""
    threshold = TOL * (1.0 + scale)
    data, sol = _point(block, -0.8 * threshold, scale)
    assert lmi.check_solution(data, sol) == []
    data, sol = _point(block, -1.25 * threshold, scale)
    bad = lmi.check_solution(data, sol)
    assert len(bad) == 1 and _named(bad, block), bad


def test_a_valid_point_is_accepted_whatever_its_scale(lmi: HinfLMI) -> None:
    """Interior points (every 6×6 matrix ≻ 0, g < 1) pass, from ‖M‖ = 1/8 to 10, with r_max."""
    for scale in (0.125, 1.0, 10.0):
        for block in BLOCKS:
            data, sol = _point(block, 0.05 * scale, scale, g=0.5)
            assert lmi.check_solution(data, sol) == []
            bounded = LMIData(data.A, data.x_e, data.u_max, data.dissipation, sol.r)
            assert lmi.check_solution(bounded, sol) == []


def test_the_tolerance_bound_itself_is_accepted(lmi: HinfLMI) -> None:
    """Exactly at the documented bounds, ≥ −check_tol·(1 + ‖M‖) and r ≤ r_max + check_tol, the
    point passes. Diagonal matrices: eigvalsh returns their diagonal exactly, and the bounds
    are exact in binary (TOL = 2⁻¹⁰, ‖M‖ = 3)."""
    data, sol = _point(None, 0.0, 3.0)
    at_bound = LMISolution("optimal", sol.Q, sol.Y, sol.g, -TOL * 4.0, 1, 0.0, "")  # (31a) = diag(r, Q)
    assert lmi.check_solution(data, at_bound) == []
    below = LMISolution("optimal", sol.Q, sol.Y, sol.g, -TOL * 4.0 * (1 + 2**-20), 1, 0.0, "")
    assert _named(lmi.check_solution(data, below), "31a")
    r_max = 1.0
    bounded = LMIData(data.A, data.x_e, data.u_max, data.dissipation, r_max)
    for r, ok in ((r_max, True), (r_max + TOL, True), (r_max + TOL * (1 + 2**-20), False)):
        bad = lmi.check_solution(bounded, LMISolution("optimal", sol.Q, sol.Y, sol.g, r, 1, 0.0, ""))
        assert (bad == []) == ok and (ok or any(v.startswith("r = ") for v in bad)), (r, bad)


def test_the_strict_inequalities_refuse_their_boundary(lmi: HinfLMI) -> None:
    """Q with a zero eigenvalue (Q[0, 0] = 0, so row and column 0 of (12b) are zero too: the
    strict (12b) ≺ 0 and Q ≻ 0 both fail, with eigenvalue exactly 0 — eigvalsh deflates an
    exactly zero first row and column); the 6×6 ones, ⪰ 0, accept it."""
    data, sol = _point(None, 0.0, 1.0)
    Q = sol.Q.copy()
    Q[0, 0] = 0.0
    bad = lmi.check_solution(data, LMISolution("optimal", Q, sol.Y, sol.g, sol.r, 1, 0.0, ""))
    assert np.linalg.eigvalsh(lmi.lmi_matrices(data, sol)["12b"]).max() < 0  # the probe itself
    assert any(v.startswith("(12b)") for v in bad) and any(v.startswith("Q min") for v in bad), bad
    assert not any(_named(bad, b) for b in BLOCKS), bad


@pytest.mark.parametrize("g", [0.0, -1.0])
def test_gamma_squared_must_be_positive(lmi: HinfLMI, g: float) -> None:
    """γ² ≤ 0 is refused by its own name (not only through (12b)); a small positive γ², where
    (12b) holds, is accepted."""
    data, sol = _point(None, 0.0, 1.0)
    bad = lmi.check_solution(data, LMISolution("optimal", sol.Q, sol.Y, g, sol.r, 1, 0.0, ""))
    assert any(v.startswith("γ²") for v in bad), bad
    assert lmi.check_solution(data, LMISolution("optimal", sol.Q, sol.Y, 0.05, sol.r, 1, 0.0, "")) == []


@pytest.mark.parametrize("where", ["g", "r", "Q", "Y"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_point_that_is_not_finite_is_refused_not_raised(lmi: HinfLMI, where: str, value: float) -> None:
    """solve() calls such a point "failed" before the check; the check refuses it too, by one
    message, where eigvalsh would raise LinAlgError."""
    data, sol = _point(None, 0.0, 1.0)
    Q, Y, g, r = sol.Q.copy(), sol.Y.copy(), sol.g, sol.r
    if where == "Q":
        Q[1, 2] = Q[2, 1] = value
    elif where == "Y":
        Y[0, 3] = value
    elif where == "g":
        g = value
    else:
        r = value
    bad = lmi.check_solution(data, LMISolution("optimal", Q, Y, g, r, 1, 0.0, ""))
    assert len(bad) == 1 and bad[0].startswith("not a finite point"), bad


def test_only_a_solution_with_a_point_is_checked(lmi: HinfLMI) -> None:
    """A status that is not a solution is refused even with a point that satisfies (31) (a
    solver's last iterate, not a solution), and a "solution" without Q is refused, not a crash."""
    data, valid = _point(None, 0.0, 1.0)
    assert lmi.check_solution(data, valid) == []
    for status in ("infeasible", "failed"):
        for Q, Y in ((valid.Q, valid.Y), (None, None)):
            sol = LMISolution(status, Q, Y, valid.g, valid.r, 3, 0.0, "")
            assert lmi.check_solution(data, sol) == ["no solution"], (status, Q is None)
    for status in ("optimal", "inaccurate"):
        sol = LMISolution(status, None, None, math.nan, math.nan, 3, 0.0, "")
        assert lmi.check_solution(data, sol) == ["no solution"]


# The solver's form of (12b): the parts of B1 and the split variables T_c.

@pytest.mark.parametrize(
    ("B1", "parts"),
    [
        (MODEL.B1, [([3], [0]), ([4], [1])]),  # (8), as documented
        (np.array([[0, 0], [0, 0], [0, 0], [1.0, 0.5], [0, 2.0]]), [([3, 4], [0, 1])]),  # a shared state
        (np.array([[0.3, 0], [0, 0], [0, 0], [1.0, 0], [0, 2.0]]), [([0, 3], [0]), ([4], [1])]),  # two states
        # channel 2 joins the parts of channels 0 and 1: one component of three channels
        (np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [1.0, 0, 0.1], [0, 2.0, 0.2]]), [([3, 4], [0, 1, 2])]),
        (np.array([[0, 0, 0.5], [0, 0, 0], [0, 0, 0], [1.0, 0, 0], [0, 2.0, 0]]),
         [([3], [0]), ([4], [1]), ([0], [2])]),  # three separate parts
    ],
)
def test_the_parts_of_b1_are_its_connected_components(B1: np.ndarray, parts: list) -> None:
    """(state rows, channels) of each connected component of "channel i acts on state j"."""
    assert sorted(_w_components(B1)) == sorted(parts)


@pytest.mark.parametrize(
    "B1",
    [
        np.array([[0, 0], [0, 0], [0, 0], [1.0, 0.5], [0, 2.0]]),  # one part on states 3, 4: T_c 2×2
        np.array([[0.3, 0], [0, 0], [0.2, 0], [1.0, 0], [0, 2.0]]),  # a part on states 0, 2, 3: T_c 3×3
    ],
)
def test_each_split_variable_is_one_entry_of_one_t_c(B1: np.ndarray) -> None:
    """z = (the 27 of (31), then the upper triangle of each T_c by columns): the top-left
    corner of each part's block is T_c, the x-z block has −T_c at (rows, rows), one variable per
    entry and no variable left over. Tolerance 1e-12: a scaling by √2 and back."""
    base = ErrorModel.from_parameters(RobotParameters(), (2, 2, 0.7, 0.5, 0.5))
    lmi = HinfLMI(ErrorModel(B1=B1, B2=base.B2, C=base.C), R_C, 0.5, 3.0, 1e-6, TOL, native=False)
    n_t = [len(rows) * (len(rows) + 1) // 2 for rows, _ in lmi.form.parts]
    assert lmi.form.n_vars == 27 + sum(n_t) and max(n_t) > 1
    rng = np.random.default_rng(4)
    data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), np.array([0.6, 1.3]), None, 0.7)
    z = rng.normal(size=lmi.form.n_vars)
    s = lmi._forms[(False, True)]._stack(data, z)
    Q, Y, g, r = unpack(z)
    N = -_paper_31(lmi.model, R_C, data, Q, Y, g, r)["12b"] - lmi.margin * np.eye(12)
    start, t_start = 1, 27  # after the row r_max − r; the T_c after the 27
    xz = N[np.ix_(XZ, XZ)].copy()
    for rows, idx in lmi.form.parts:
        n, k = len(rows), len(idx) * (len(idx) + 1) // 2
        T = _smat(z[t_start:t_start + n * (n + 1) // 2] * _layout(n)[2], n)  # z holds T_c unscaled
        block = _smat(s[start:start + k], len(idx))
        assert np.allclose(block[:n, :n], T, rtol=0.0, atol=1e-12)
        assert np.allclose(block[n:, :n], N[np.ix_(idx[n:], rows)], rtol=0.0, atol=1e-12)
        xz[np.ix_(rows, rows)] -= T
        start, t_start = start + k, t_start + n * (n + 1) // 2
    assert t_start == lmi.form.n_vars
    assert np.allclose(_smat(s[start:start + 55], 10), xz, rtol=0.0, atol=1e-12)


# The conic form: Clarabel's PSD triangle (upper triangle by columns, off-diagonal × √2) and
# the order of the cones.

def _layout(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column and scale of each entry of Clarabel's PSD triangle, written out here."""
    i, j = np.array([(a, b) for b in range(n) for a in range(b + 1)]).reshape(-1, 2).T
    return i, j, np.where(i == j, 1.0, math.sqrt(2.0))


def _svec(M: np.ndarray) -> np.ndarray:
    """svec by lmi.py's layout."""
    i, j, scale = _svec_indices(M.shape[0])
    return M[i, j] * scale


def _smat(s: np.ndarray, n: int) -> np.ndarray:
    """The inverse of svec, by the layout written out here."""
    i, j, scale = _layout(n)
    M = np.zeros((n, n))
    M[i, j] = s / scale
    return M + np.triu(M, 1).T


@pytest.mark.parametrize("n", [1, 2, 6, 10])
def test_svec_is_clarabels_triangle_with_the_trace_inner_product(n: int) -> None:
    """The layout Clarabel documents for PSDTriangleConeT: (0,0), (0,1), (1,1), (0,2), … — and
    the scaling that makes ⟨svec X, svec Z⟩ = tr(X Z) (what the solver's duality relies on),
    with smat(svec X) = X. Tolerance 1e-12: sums of n² products of order 1."""
    got, want = _svec_indices(n), _layout(n)
    assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    rng = np.random.default_rng(n)
    X, Z = (rng.normal(size=(n, n)) for _ in range(2))
    X, Z = X + X.T, Z + Z.T
    assert _svec(X) @ _svec(Z) == pytest.approx(np.trace(X @ Z), abs=1e-12)
    assert np.allclose(_smat(_svec(X), n), X, rtol=0.0, atol=1e-12)


def test_the_cones_are_the_bound_rows_then_12b_then_31a_and_12d_in_order(lmi: HinfLMI) -> None:
    """s(z) of each of the four problems, decoded with the paper's blocks: the rows r_max − r
    and dissipation − r (those that apply, in that order), the blocks of (12b) (their sum is
    tested in test_lmi.py), then (31a), (12d_1), (12d_2), each equal to the matrix of (31)
    entry by entry (1e-12: a scaling by √2 and back), and nothing after them."""
    rng = np.random.default_rng(9)
    for (with_12e, bounded), form in lmi._forms.items():
        data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), np.array([0.6, 1.3]),
                       1.9 if with_12e else None, 0.7 if bounded else None)
        z = rng.normal(size=form.n_vars)
        Q, Y, g, r = unpack(z)
        want = _paper_31(MODEL, R_C, data, Q, Y, g, r)
        s = form._stack(data, z)
        rows = [0.7 - r] * bounded + [1.9 - r] * with_12e
        assert np.allclose(s[:len(rows)], rows, rtol=0.0, atol=1e-12)
        start = len(rows) + sum(n * (n + 1) // 2 for n in lmi.form.sizes[:-3])
        for name in ("31a", "12d_1", "12d_2"):
            assert np.allclose(_smat(s[start:start + 21], 6), want[name], rtol=0.0, atol=1e-12), name
            start += 21
        assert start == s.size == form.m


def test_every_problem_has_its_clarabel_solver_set_up_before_the_first_instant(lmi: HinfLMI) -> None:
    """The four problems each hold a Clarabel solver made at construction (its set-up is not
    paid at the first sampling instant), for the conic data of A_k = 0 and b0."""
    for form in lmi._forms.values():
        assert isinstance(form._solver, clarabel.DefaultSolver)


def test_a_solver_whose_set_up_failed_is_made_at_the_first_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    """Should Clarabel's set-up fail at construction, the first solve makes a solver and
    solves: the same point as an instance whose set-up went well."""
    def refuse(*args: object) -> None:
        raise RuntimeError("set-up refused")

    with monkeypatch.context() as m:
        m.setattr(clarabel, "DefaultSolver", refuse)
        broken = HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False)
    assert all(form._solver is None for form in broken._forms.values())
    data = _instant()
    sol = broken.solve(data)
    good = HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False).solve(data)
    assert sol.status == good.status == "optimal" and broken.check_solution(data, sol) == []
    assert np.array_equal(sol.Q, good.Q) and (sol.g, sol.r) == (good.g, good.r)  # bitwise: see test_lmi.py


def _instant() -> LMIData:
    """An instant of the paper's eight with a small error: (31) is feasible there."""
    xi_d, u_d = EightReference(RobotParameters()).at(3.0)
    return LMIData(state_matrix(xi_d), np.array([0.01, -0.02, 0.01, 0.0, 0.01]), 4.0 - np.abs(u_d), None, R_C)


def test_a_solver_that_raises_gives_failed_and_is_not_kept(monkeypatch: pytest.MonkeyPatch) -> None:
    """A Clarabel solver that raises (a Rust panic, say) at one instant: that solve is "failed"
    with no point, γ² and r NaN, no iterations, the exception as message and its own wall
    time; the next instant makes a new solver and solves as before."""
    lmi = HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False)
    data = _instant()
    good = lmi.solve(data)

    class Panicking:
        def update(self, **kwargs: object) -> None:
            raise RuntimeError("panicked")

    monkeypatch.setattr(lmi._forms[(False, True)], "_solver", Panicking())
    start = time.perf_counter()
    sol = lmi.solve(data)
    assert (sol.status, sol.ok, sol.Q, sol.Y, sol.iterations) == ("failed", False, None, None, 0)
    assert math.isnan(sol.g) and math.isnan(sol.r) and sol.message == "RuntimeError: panicked"
    assert 0.0 <= sol.solve_time <= time.perf_counter() - start
    again = lmi.solve(data)
    assert again.status == "optimal" and np.array_equal(again.Q, good.Q) and again.r == good.r


@pytest.mark.parametrize(
    ("status", "z_kind", "want"),
    [
        ("Solved", "finite", "optimal"),
        ("AlmostSolved", "finite", "inaccurate"),
        ("MaxIterations", "finite", "inaccurate"),
        ("PrimalInfeasible", "finite", "infeasible"),
        ("NumericalError", "finite", "failed"),  # a status without a meaning of ours
        ("Solved", "nan", "failed"),
        ("AlmostSolved", "nan", "failed"),
        ("Solved", "short", "failed"),  # finite, but not the form's n_vars
        ("AlmostSolved", "short", "failed"),
    ],
)
def test_the_solver_s_outcome_becomes_a_solution_only_with_a_finite_point_of_the_right_size(
    monkeypatch: pytest.MonkeyPatch, status: str, z_kind: str, want: str
) -> None:
    """What a solver returns, mapped to LMISolution: a point (Q, Y, γ², r of z) only for
    "optimal" and "inaccurate" and a finite z of the form's size; otherwise none, NaN γ², r;
    iterations, message and which solver, as returned."""
    lmi = HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False)
    form = lmi._forms[(False, True)]
    z = np.random.default_rng(2).normal(size=form.n_vars)
    z = {"finite": z, "nan": np.where(np.arange(z.size) == 3, np.nan, z), "short": z[:27]}[z_kind]
    monkeypatch.setattr(form, "solve", lambda data, native: _Outcome(status, z, 7, "text", "sdp_ipm"))
    start = time.perf_counter()
    sol = lmi.solve(_instant())
    assert (sol.status, sol.iterations, sol.message, sol.solver) == (want, 7, "text", "sdp_ipm")
    assert 0.0 <= sol.solve_time <= time.perf_counter() - start
    if want in ("optimal", "inaccurate"):
        Q, Y, g, r = unpack(z)
        assert sol.ok and np.array_equal(sol.Q, Q) and np.array_equal(sol.Y, Y) and (sol.g, sol.r) == (g, r)
    else:
        assert not sol.ok and sol.Q is None and sol.Y is None and math.isnan(sol.g) and math.isnan(sol.r)


def test_the_solvers_print_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    """Clarabel is quiet: a controller solving every 0.2 s writes nothing to stdout."""
    HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False).solve(_instant())
    assert capfd.readouterr().out == ""


def test_the_constant_term_for_a_zero_dissipation_and_x_e(lmi: HinfLMI) -> None:
    """b = s(z = 0) also where the corner of (12e) is exactly 0 (x_e = 0 at k = 1: p_0 = p0):
    0 is a value, not "absent" (b = b0 + J p is linear; 1e-12: sums of order-1 terms)."""
    for (with_12e, bounded), form in lmi._forms.items():
        data = LMIData(np.eye(5), np.zeros(5), np.array([0.6, 1.3]), 0.0 if with_12e else None,
                       0.7 if bounded else None)
        zero = np.zeros(form.n_vars)
        assert np.allclose(form.constant(data), form._stack(data, zero), rtol=0.0, atol=1e-12)


def test_the_iterations_reported_are_clarabel_s_own() -> None:
    """Without the compiled method, a solve reports Clarabel's iteration count, nothing added:
    that of a new solver on the same conic data (bitwise the same, see test_lmi.py)."""
    lmi = HinfLMI(MODEL, R_C, 0.5, 3.0, 1e-6, 1e-7, native=False)
    data = _instant()
    form = lmi._forms[(False, True)]
    direct = clarabel.DefaultSolver(form._P, form.c, form.matrix(data.A), form.constant(data), form.cones,
                                    form.settings).solve()
    sol = lmi.solve(data)
    assert sol.iterations == int(direct.iterations) > 0 and sol.r == direct.x[26]
