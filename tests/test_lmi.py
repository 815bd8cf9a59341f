"""The LMI problem (31): solutions pass the eigenvalue check, bad ones are caught."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import HinfLMI, LMIData, LMISolution, lmi_matrices, unpack
from fmu_controller.lmi_cvxpy import CvxpyHinfLMI
from plant_models import RobotParameters
from references.flat import EightReference

P = RobotParameters()
XE0 = np.array([0.0, -1.0, np.pi / 10, 0.6, 0.4])


@pytest.fixture(scope="module")
def lmi() -> HinfLMI:
    return HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)


def data_at(t: float, x_e: np.ndarray, r_max: float | None, dissipation: float | None = None) -> LMIData:
    xi_d, u_d = EightReference(P).at(t)
    return LMIData(state_matrix(xi_d), x_e, 4.0 - np.abs(u_d), dissipation, r_max)


def test_error_model_matches_eq_8() -> None:
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    assert np.allclose(em.B2[3], [P.beta1, P.beta1]) and np.allclose(em.B2[4], [P.beta2, -P.beta2])
    assert np.allclose(em.B1[3:], [[P.beta3, 0], [0, P.beta4]]) and not em.B1[:3].any()
    A = state_matrix(np.array([0.0, 0.0, 0.5, 0.3, 0.1]))
    assert A[0, 2] == pytest.approx(-0.3 * np.sin(0.5)) and A[1, 3] == pytest.approx(np.sin(0.5))
    assert A[2, 4] == 1.0 and np.count_nonzero(A) == 5


def test_small_error_is_feasible_without_relaxation(lmi: HinfLMI) -> None:
    data = data_at(3.0, np.array([0.01, -0.02, 0.01, 0.0, 0.01]), r_max=1.0)
    sol = lmi.solve(data)
    assert sol.ok and lmi.check_solution(data, sol) == []
    assert sol.r <= 1.0 + 1e-7 and sol.g > 0
    # (31a): x_eᵀ Q⁻¹ x_e ≤ r, and (12d): |K x| ≤ u_max on the ellipsoid x_eᵀ Q⁻¹ x ≤ r_c
    Q_inv = np.linalg.inv(sol.Q)
    assert data.x_e @ Q_inv @ data.x_e <= sol.r * (1 + 1e-6)
    K = sol.Y @ Q_inv
    bound = np.sqrt(np.einsum("ij,jk,ik->i", K, sol.Q, K) * 1.0)  # max |K_j x| over xᵀQ⁻¹x ≤ r_c
    assert np.all(bound <= data.u_max * (1 + 1e-6))


def test_paper_initial_error_needs_relaxation_and_least_r_gives_it(lmi: HinfLMI) -> None:
    strict = data_at(0.0, XE0, r_max=1.0)
    assert lmi.solve(strict).status == "infeasible"
    least = lmi.solve(replace(strict, r_max=None))
    assert least.ok and least.r > 1.0
    relaxed = replace(strict, r_max=least.r * (1 + 1e-4))
    sol = lmi.solve(relaxed)
    assert sol.ok and lmi.check_solution(relaxed, sol) == []
    # nothing below the least r is accepted; well below it, infeasibility is certified
    # (near the boundary Clarabel may stop with a numerical error instead)
    for factor in (0.9, 0.97, 0.999):
        below = replace(strict, r_max=least.r * factor)
        sol = lmi.solve(below)
        assert not sol.ok or lmi.check_solution(below, sol) != []
    for factor in (0.5, 0.8):
        assert lmi.solve(replace(strict, r_max=least.r * factor)).status == "infeasible"


def test_check_rejects_a_perturbed_solution(lmi: HinfLMI) -> None:
    data = data_at(3.0, np.array([0.01, -0.02, 0.01, 0.0, 0.01]), r_max=1.0)
    sol = lmi.solve(data)
    assert lmi.check_solution(data, replace(sol, Y=sol.Y * 50)) != []  # breaks (12d)
    assert lmi.check_solution(data, replace(sol, g=sol.g * 1e-3)) != []  # breaks (12b)
    assert lmi.check_solution(data, replace(sol, r=2.0)) != []  # breaks r ≤ r_c
    assert any("12e" in v for v in lmi.check_solution(replace(data, dissipation=1e-9), sol))


def test_conic_data_are_the_matrices_of_31_for_any_state_matrix(lmi: HinfLMI) -> None:
    """b − A z, from the stored (nnz, 25) map, is the cone form of lmi_matrices at z, for an
    A_k that was never probed (the map's claim: affine in A_k)."""
    rng = np.random.default_rng(3)
    for (with_12e, bounded), form in lmi._forms.items():
        for _ in range(3):
            data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), 1.0 + rng.random(2),
                           1.3 if with_12e else None, 0.7 if bounded else None)
            z = rng.normal(size=form.n_vars)  # z of (31), then the split variables of (12b)
            A = form.matrix(data.A)
            dense = np.zeros(A.shape)
            for col in range(form.n_vars):
                span = slice(A.indptr[col], A.indptr[col + 1])
                dense[A.indices[span], col] = A.data[span]
            assert np.allclose(form.constant(data) - dense @ z, form._stack(data, z), atol=1e-12)


def test_split_of_12b_is_exact_at_the_solution(lmi: HinfLMI) -> None:
    """The solver's blocks replace (12b) ⪯ −δ I by two 2×2 blocks and a 10×10 one; at every
    point they accept, (12b) itself holds, and they accept the Schur-complement split of any
    point where (12b) holds with margin."""
    data = data_at(3.0, np.array([0.01, -0.02, 0.01, 0.0, 0.01]), r_max=1.0)
    sol = lmi.solve(data)
    assert sol.ok and lmi.check_solution(data, sol) == []
    assert [rows for rows, _ in lmi.form.parts] == [[3], [4]] and lmi.form.sizes == [2, 2, 10, 6, 6, 6]
    N = -lmi.lmi_matrices(data, sol)["12b"] - lmi.margin * np.eye(12)
    assert np.linalg.eigvalsh(N).min() > -1e-9
    # T_c = B1_c B1_cᵀ / (g − δ): every block of the split is ⪰ 0 (the converse direction)
    B1 = lmi.model.B1
    a = [B1[3, 0] ** 2 / (sol.g - lmi.margin), B1[4, 1] ** 2 / (sol.g - lmi.margin)]
    z = np.concatenate([sol.Q[np.triu_indices(5)], sol.Y.ravel(), [sol.g, sol.r], a])
    s = lmi._forms[(False, True)]._stack(data, z)
    start = 1  # after the row r_max − r
    for n in lmi.form.sizes:
        k = n * (n + 1) // 2
        i, j, scale = _svec_layout(n)
        block = np.zeros((n, n))
        block[i, j] = s[start:start + k] / scale
        block = block + np.triu(block, 1).T
        assert np.linalg.eigvalsh(block).min() > -1e-9 * (1 + np.abs(block).max())
        start += k
    assert start == s.size


@pytest.mark.parametrize(
    "B1",
    [
        ErrorModel.from_parameters(P, (1, 1, 1, 1, 1)).B1,  # (8): each channel on its own state
        np.array([[0, 0], [0, 0], [0, 0], [1.0, 0.5], [0, 2.0]]),  # channels sharing a state
        np.array([[0, 0], [0, 0], [0, 0], [1.0, 0], [0, 0]]),  # a channel acting on nothing
        np.array([[0.3, 0], [0, 0], [0, 0], [1.0, 0], [0, 2.0]]),  # a channel on two states
    ],
)
def test_the_blocks_of_the_split_add_up_to_12b(B1: np.ndarray) -> None:
    """For any B1 and any point, the solver's blocks for (12b), embedded where they belong in
    the 12×12 matrix, sum to −(12b) − δ I: the split is exact, whatever the split variables."""
    base = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    lmi = HinfLMI(ErrorModel(B1=B1, B2=base.B2, C=base.C), 1.0, 2.0, 1.0, 1e-6, 1e-7)
    rng = np.random.default_rng(11)
    data = LMIData(rng.normal(size=(5, 5)), rng.normal(size=5), 1.0 + rng.random(2), None, 0.7)
    z = rng.normal(size=lmi.form.n_vars)
    s = lmi._forms[(False, True)]._stack(data, z)
    total, start = np.zeros((12, 12)), 1  # after the row r_max − r
    indices = [idx for _, idx in lmi.form.parts] + [list(range(5)) + list(range(7, 12))]
    for n, idx in zip(lmi.form.sizes, indices, strict=False):  # the (12b) blocks come first
        k = n * (n + 1) // 2
        i, j, scale = _svec_layout(n)
        block = np.zeros((n, n))
        block[i, j] = s[start:start + k] / scale
        total[np.ix_(idx, idx)] += block + np.triu(block, 1).T
        start += k
    Q, Y, g, r = unpack(z)
    N = -lmi_matrices(lmi.model, lmi.r_c, data, Q, Y, g, r)["12b"] - lmi.margin * np.eye(12)
    assert np.allclose(total, N, atol=1e-12)


def _svec_layout(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column and scale of each entry of Clarabel's PSD triangle (upper, by columns)."""
    i, j = np.array([(i, j) for j in range(n) for i in range(j + 1)]).T
    return i, j, np.where(i == j, 1.0, np.sqrt(2.0))


def test_a_reused_solver_gives_what_a_new_one_gives() -> None:
    """One Clarabel solver per problem kind is updated from instant to instant; its results are
    bitwise those of a new solver, whatever came before (infeasible instances included)."""
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    reused = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7, native=False)  # Clarabel alone
    rng = np.random.default_rng(7)
    cases = [data_at(0.0, XE0, r_max=1.0), data_at(0.0, XE0, r_max=None)]
    cases += [data_at(t, rng.normal(scale=0.05, size=5), r_max=1.0) for t in (1.0, 2.5, 7.0)]
    cases += [data_at(4.0, rng.normal(scale=0.05, size=5), r_max=1.0, dissipation=d) for d in (1e-6, 0.5)]
    first = [reused.solve(d) for d in cases]
    for data, a in zip(reversed(cases), reversed(first), strict=True):
        again = reused.solve(data)
        fresh = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7, native=False).solve(data)
        direct = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7, native=False)
        for form in direct._forms.values():
            form._solver = None  # made with this instance's data (as after a failure)
        for b in (again, fresh, direct.solve(data)):
            assert (a.status, a.iterations) == (b.status, b.iterations)
            if a.ok:
                assert np.array_equal(a.Q, b.Q) and np.array_equal(a.Y, b.Y) and (a.g, a.r) == (b.g, b.r)
    assert {s.status for s in first} >= {"optimal", "infeasible"}


def test_unpack_gives_a_symmetric_q_from_its_upper_triangle() -> None:
    z = np.arange(27, dtype=float)
    Q, Y, g, r = unpack(z)
    assert np.array_equal(Q, Q.T) and Q[0, 4] == 4.0 and Q[1, 1] == 5.0 and Q[4, 4] == 14.0
    assert Y[1, 0] == 20.0 and (g, r) == (25.0, 26.0)


@pytest.fixture(scope="module")
def cvx_lmi(lmi: HinfLMI) -> CvxpyHinfLMI:
    return CvxpyHinfLMI(lmi.model, lmi.r_c, lmi.q1, lmi.q2, lmi.margin, lmi.check_tol, 1e-10)  # the reference


def _objective(lmi: HinfLMI, data: LMIData, sol: LMISolution) -> float:
    return lmi.q1 * sol.r + lmi.q2 * sol.g if data.r_max is not None else sol.r + 1e-6 * sol.g


@pytest.mark.parametrize("t", [0.0, 3.0, 9.0])
def test_direct_form_and_cvxpy_form_have_the_same_optimum(lmi: HinfLMI, cvx_lmi: CvxpyHinfLMI, t: float) -> None:  # noqa: E501
    """The solver's reduced form (no Q ≻ 0 cone, (12e) as r ≤ dissipation, (12b) split) against
    the full statement of (31) in cvxpy, solved to 1e-10: same status, same optimal cost to
    1e-6, both pass the check of (31)."""
    x_e = np.array([0.05, -0.1, 0.1, 0.05, -0.05])
    free = lmi.solve(data_at(t, x_e, r_max=None))
    cases = [
        data_at(t, x_e, r_max=1.0),  # S2
        data_at(t, x_e, r_max=None),  # least r
        data_at(t, x_e, r_max=1.0, dissipation=2.0 * free.r),  # (12e) inactive
        data_at(t, x_e, r_max=1.0, dissipation=1.05 * free.r),  # (12e) active: binds r
        data_at(t, x_e, r_max=None, dissipation=0.5 * free.r),  # infeasible: below the least r
        data_at(0.0, XE0, r_max=1.0),  # the paper's start: infeasible without ε
    ]
    for data in cases:
        a, b = lmi.solve(data), cvx_lmi.solve(data)
        assert a.status == b.status, (data, a.message, b.message)
        if a.ok:
            assert lmi.check_solution(data, a) == [] and lmi.check_solution(data, b) == []
            assert _objective(lmi, data, a) == pytest.approx(_objective(lmi, data, b), rel=1e-6, abs=1e-9)
    active = lmi.solve(cases[3])
    assert active.r <= cases[3].dissipation + 1e-9 and active.r > free.r  # the row binds r


@pytest.mark.slow
def test_direct_and_cvxpy_forms_give_the_same_closed_loop() -> None:
    """Results within a stated tolerance when the formulation changes: the optimal Q is not
    unique (the cost sees Q only through x_eᵀQ⁻¹x_e). The reference is the full statement
    of (31) in cvxpy, solved 10× tighter (1e-10) than the controller. Measured on the
    paper's run against it with the least r plus 1e-4 (the policy before the joint optimum
    became the default; there the gain is very sensitive to the least r, and cvxpy at 1e-9
    stops up to 2.5e-6 above it): |Δx| ≤ 2.1e-6 m, |Δy| ≤ 3.4e-6 m, |Δφ| ≤ 4.4e-6 rad,
    |Δτ| ≤ 2.8e-4 N·m over 50 s (all in the first 25 s; Clarabel alone: 3.2e-6 m, 4.7e-6 m,
    6.8e-6 rad, 2.6e-4 N·m). With the default joint optimum, over 25 s: |Δx| ≤ 2.2e-6 m,
    |Δy| ≤ 1.1e-6 m, |Δφ| ≤ 4.5e-6 rad, |Δτ| ≤ 4.1e-5 N·m. Asserted with 2× headroom or
    more over both, over the first 25 s (transient, disturbance and recovery), with the
    same status bits at every sampling instant."""
    from cosim.engine import build_objects, run_python
    from cosim.results.writer import COLUMNS
    from cosim.scenario.format import load_scenario

    scenario = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_fig4.toml")
    scenario = replace(scenario, stop_time=25.0)
    runs = []
    for backend in ("direct", "cvxpy"):
        objects = build_objects(scenario)
        if backend == "cvxpy":
            d = objects.controller.lmi
            objects.controller.lmi = CvxpyHinfLMI(d.model, d.r_c, d.q1, d.q2, d.margin, d.check_tol, 1e-10)
        rows: list[list[float]] = []
        run_python(scenario, objects=objects, observers=[lambda r, rows=rows: rows.append(list(r))])
        runs.append((np.array(rows), objects.controller.records))
    (a, rec_a), (b, rec_b) = runs
    col = {name: i for i, name in enumerate(COLUMNS)}
    for name, tol in (("plant.x", 1e-5), ("plant.y", 1e-5), ("plant.phi", 2e-5),
                      ("controller.tau1", 1e-3), ("controller.tau2", 1e-3)):
        assert np.max(np.abs(a[:, col[name]] - b[:, col[name]])) <= tol, name
    assert [r.status for r in rec_a] == [r.status for r in rec_b]


def test_the_solver_reaches_lapack_without_loading_scipy_linalg() -> None:
    """Clarabel's LAPACK and BLAS modules are loaded alone (scipy.linalg whole costs ~0.13 s at
    start-up); the solver works with them, and a later ``import scipy.linalg`` gives what a usual
    import gives: the same module objects, bound as its attributes, and a working package."""
    script = textwrap.dedent(
        """
        import sys
        from fmu_controller.linearisation import ErrorModel, state_matrix
        from fmu_controller.lmi import HinfLMI, LMIData
        from references.flat import EightReference
        from plant_models import RobotParameters
        P = RobotParameters()
        lmi = HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)
        xi_d, u_d = EightReference(P).at(3.0)
        data = LMIData(state_matrix(xi_d), [0.01, -0.02, 0.01, 0.0, 0.01], 4.0 - abs(u_d), None, 1.0)
        sol = lmi.solve(data)
        print(sol.status, lmi.check_solution(data, sol) == [], "scipy.linalg" in sys.modules)
        import scipy.linalg
        import scipy.linalg.cython_blas
        from scipy.linalg import cython_lapack
        print(scipy.linalg.cython_lapack is sys.modules["scipy.linalg.cython_lapack"] is cython_lapack,
              scipy.linalg.cython_blas is sys.modules["scipy.linalg.cython_blas"],
              float(scipy.linalg.solve([[2.0]], [4.0])[0]))
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).resolve().parent.parent,
                          capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["optimal", "True", "False", "True", "True", "2.0"], proc.stderr[-2000:]


def test_lapack_loading_leaves_an_imported_scipy_linalg_alone() -> None:
    """Where scipy.linalg is already imported, the usual modules are used as they are."""
    script = textwrap.dedent(
        """
        import sys
        import scipy.linalg
        from fmu_controller import solver_lapack
        solver_lapack.load()
        import scipy.linalg.cython_lapack
        print(scipy.linalg.cython_lapack is sys.modules["scipy.linalg.cython_lapack"],
              any(type(f).__name__ == "_BindOnImport" for f in sys.meta_path))
        """
    )
    proc = subprocess.run([sys.executable, "-c", script], cwd=Path(__file__).resolve().parent.parent,
                          capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["True", "False"], proc.stderr[-2000:]


@pytest.fixture(scope="module")
def lmi_rc() -> HinfLMI:
    """r_c = 2.5 and q = (0.5, 3): away from the paper's tuning, where every r_c and q shows."""
    return HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 2.5, 0.5, 3.0, 1e-6, 1e-7)


def test_12d_bounds_the_torque_over_the_ellipsoid_at_r_c_not_1(lmi_rc: HinfLMI) -> None:
    """(12d) is u²/r_c: by (27), max over {x : xᵀQ⁻¹x ≤ r_c} of |e_jᵀ Y Q⁻¹ x| is
    sqrt(r_c · e_jᵀ Y Q⁻¹ Yᵀ e_j), and it must not exceed u_jk,max; with u_max small (12d)
    binds, so the bound is met with equality (u²·r_c instead would allow r_c times more)."""
    r_c = lmi_rc.r_c
    for t in (3.0, 9.0):
        data = data_at(t, np.array([0.05, -0.1, 0.1, 0.05, -0.05]), r_max=r_c)
        data = replace(data, u_max=np.array([0.05, 0.08]))
        sol = lmi_rc.solve(data)
        assert sol.ok and lmi_rc.check_solution(data, sol) == []
        K = sol.Y @ np.linalg.inv(sol.Q)
        peak = np.sqrt(r_c * np.einsum("ji,ik,jk->j", K, sol.Q, K))  # sqrt(r_c e_jᵀ K Q Kᵀ e_j)
        assert np.all(peak <= data.u_max * (1 + 1e-6))
        assert np.max(peak / data.u_max) > 1 - 1e-4  # binding: the test sees the factor r_c
        # and the worst x on the ellipsoid attains it
        for j in range(2):
            x = r_c**0.5 * sol.Q @ K[j] / np.sqrt(K[j] @ sol.Q @ K[j])
            assert x @ np.linalg.solve(sol.Q, x) == pytest.approx(r_c, rel=1e-9)
            assert abs(K[j] @ x) == pytest.approx(peak[j], rel=1e-9)


@pytest.mark.parametrize("t", [0.0, 9.0])
def test_direct_and_cvxpy_forms_agree_at_r_c_and_q_not_the_papers(lmi_rc: HinfLMI, t: float) -> None:
    """The comparison of the two forms at r_c = 2.5, q = (0.5, 3), with (12d) binding."""
    cvx = CvxpyHinfLMI(lmi_rc.model, lmi_rc.r_c, lmi_rc.q1, lmi_rc.q2, lmi_rc.margin, lmi_rc.check_tol, 1e-10)
    x_e = np.array([0.05, -0.1, 0.1, 0.05, -0.05])
    cases = [replace(data_at(t, x_e, r_max=2.5), u_max=np.array([0.05, 0.08])),
             data_at(t, x_e, r_max=2.5), data_at(t, x_e, r_max=None),
             data_at(0.0, XE0, r_max=2.5 * 1.5)]
    for data in cases:
        a, b = lmi_rc.solve(data), cvx.solve(data)  # cvxpy may call its point "inaccurate"
        same = a.ok == b.ok and (a.status == "infeasible") == (b.status == "infeasible")
        assert same, (a.message, b.message)
        if a.ok:
            assert lmi_rc.check_solution(data, a) == [] and lmi_rc.check_solution(data, b) == []
            optimum = _objective(lmi_rc, data, b)
            assert _objective(lmi_rc, data, a) == pytest.approx(optimum, rel=1e-6, abs=1e-9)
