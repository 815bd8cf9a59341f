"""The controller's interior-point method (fmu_controller/sdp_ipm.c through fmu_controller.ipm):
built with the package, right on problems with known optima, the same optimum as Clarabel on
(31), and every instance it does not solve handed to Clarabel."""

from __future__ import annotations

import ctypes
import platform
import shutil
import subprocess
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fmu_controller import ipm
from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import HinfLMI, LMIData
from plant_models import RobotParameters
from references.flat import EightReference
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

P = RobotParameters()
XE0 = np.array([0.0, -1.0, np.pi / 10, 0.6, 0.4])


@pytest.fixture(scope="module")
def lib():
    lib = ipm.load()
    assert lib is not None, "fmu_controller/_sdp_ipm*.so is missing: install the project with pip"
    return lib


def svec(M: np.ndarray) -> np.ndarray:
    """Clarabel's svec: the upper triangle by columns, off-diagonal entries times √2."""
    n = M.shape[0]
    return np.array([M[i, j] * (1.0 if i == j else np.sqrt(2.0)) for j in range(n) for i in range(j + 1)])


def csc(G: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cols = [np.flatnonzero(G[:, j]) for j in range(G.shape[1])]
    colptr = np.concatenate([[0], np.cumsum([c.size for c in cols])])
    rows = np.concatenate(cols)
    return colptr, rows, np.concatenate([G[c, j] for j, c in enumerate(cols)])


def solve(lib, sizes: list[int], G: np.ndarray, h: np.ndarray, c: np.ndarray) -> tuple[int, np.ndarray]:
    colptr, rows, values = csc(G)
    code, x, _ = ipm.ConicIPM(lib, sizes, colptr, rows, c).solve(values, h)
    return code, x


def test_the_package_builds_the_method_and_the_controller_uses_it(lib) -> None:
    lmi = HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)
    assert lmi.native is not None
    xi_d, u_d = EightReference(P).at(3.0)
    sol = lmi.solve(LMIData(state_matrix(xi_d), XE0 * 0.1, 4.0 - np.abs(u_d), None, 1.0))
    assert sol.status == "optimal" and sol.solver == "sdp_ipm" and "sdp_ipm.c" in sol.message


@pytest.mark.parametrize("seed", range(5))
def test_largest_eigenvalue_as_an_sdp(lib, seed: int) -> None:
    """minimise t subject to t I − M ⪰ 0 is λ_max(M), with a second, inactive block t ≥ −100."""
    rng = np.random.default_rng(seed)
    n = 6
    M = rng.normal(size=(n, n))
    M = M + M.T
    # s = h − G t: the PSD block t I − M, then the row t + 100 ≥ 0
    G = np.concatenate([-svec(np.eye(n)), [-1.0]])[:, None]
    h = np.concatenate([-svec(M), [100.0]])
    code, x = solve(lib, [n, 1], G, h, np.array([1.0]))
    assert code == ipm.SOLVED
    assert x[0] == pytest.approx(np.linalg.eigvalsh(M).max(), abs=1e-8)


def test_a_coupled_2x2_block_and_a_bound() -> None:
    """minimise x1 subject to [[x1, 1], [1, x2]] ⪰ 0 and x2 ≤ 2: x1 = 1/2 at x2 = 2."""
    lib = ipm.load()
    assert lib is not None
    # svec of the block = (x1, √2·1, x2) = h − G x
    G = np.array([[-1.0, 0.0], [0.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    h = np.array([0.0, np.sqrt(2.0), 0.0, 2.0])
    code, x = solve(lib, [2, 1], G, h, np.array([1.0, 0.0]))
    assert code == ipm.SOLVED
    assert x == pytest.approx([0.5, 2.0], abs=1e-8)


@pytest.mark.parametrize(
    ("G", "h", "c", "why"),
    [
        (np.array([[-1.0], [1.0]]), np.array([-1.0, 0.0]), np.array([1.0]), "infeasible: x ≥ 1 and x ≤ 0"),
        (np.array([[1.0]]), np.array([1.0]), np.array([1.0]), "unbounded: minimise x, x ≤ 1"),
    ],
)
def test_it_never_claims_a_problem_without_an_optimum(lib, G, h, c, why: str) -> None:
    code, _ = solve(lib, [1] * G.shape[0], G, h, c)
    assert code in (ipm.INFEASIBLE, ipm.MAX_ITER, ipm.NUMERICAL), why


def test_bad_input_is_refused_not_read(lib) -> None:
    G = np.array([[1.0], [1.0]])
    colptr, rows, values = csc(G)
    code, _, _ = ipm.ConicIPM(lib, [1], colptr, rows, np.array([1.0])).solve(values, np.ones(1))
    assert code == ipm.BAD_INPUT  # a row index beyond the one row that K has
    code, _, _ = ipm.ConicIPM(lib, [17], colptr, rows, np.array([1.0])).solve(values, np.ones(17 * 18 // 2))
    assert code == ipm.BAD_INPUT  # a block larger than the method's 16 rows
    nan = np.array([1.0, np.nan])
    code, _, _ = ipm.ConicIPM(lib, [1, 1], colptr, rows, np.array([1.0])).solve(values, nan)
    assert code == ipm.BAD_INPUT  # data that are not finite
    one = csc(np.array([[1.0]]))
    code, _, _ = ipm.ConicIPM(lib, [1, 0], one[0], one[1], np.array([1.0])).solve(one[2], np.ones(1))
    assert code == ipm.BAD_INPUT  # a block of no rows (its svec length 0 would still add up to m)


def _instances() -> list[LMIData]:
    rng = np.random.default_rng(3)
    ref = EightReference(P)
    xi_d, u_d = ref.at(0.0)  # the paper's start: infeasible without ε, and its least r
    cases = [LMIData(state_matrix(xi_d), XE0, 4.0 - np.abs(u_d), None, r_max) for r_max in (1.0, None)]
    for t in rng.uniform(0.0, 50.0, 12):
        xi_d, u_d = ref.at(t)
        x_e = rng.normal(scale=[0.1, 0.1, 0.1, 0.1, 0.1])
        u_max = 4.0 - np.abs(u_d)
        cases.append(LMIData(state_matrix(xi_d), x_e, u_max, None, 1.0))
        cases.append(LMIData(state_matrix(xi_d), x_e, u_max, None, None))
        cases.append(LMIData(state_matrix(xi_d), x_e, u_max, 3.0, 1.0))
    return cases


def test_same_optimum_as_clarabel_on_31() -> None:
    """On instances of (31) and of the least-r problem: the same status as Clarabel, both
    points pass the check of (31), the same optimal cost to 1e-7 (relative), and the method
    itself solved every feasible one."""
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    native = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7)
    clarabel = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7, native=False)
    assert native.native is not None and clarabel.native is None
    statuses = set()
    for data in _instances():
        a, b = native.solve(data), clarabel.solve(data)
        statuses.add(a.status)
        assert a.status == b.status, (data, a.message, b.message)
        if not a.ok:
            continue
        assert (a.solver, b.solver) == ("sdp_ipm", "clarabel")
        assert native.check_solution(data, a) == [] and clarabel.check_solution(data, b) == []
        cost = (lambda s: 2.0 * s.r + s.g) if data.r_max is not None else (lambda s: s.r + 1e-6 * s.g)
        assert cost(a) == pytest.approx(cost(b), rel=1e-7, abs=1e-9)
    assert statuses == {"optimal", "infeasible"}  # both kinds were met


def test_an_instance_it_does_not_solve_goes_to_clarabel() -> None:
    """(12e) below the least r: infeasible. The method stops without claiming anything and
    Clarabel certifies infeasibility, and says that the method gave up first."""
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    lmi = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7)
    xi_d, u_d = EightReference(P).at(3.0)
    x_e = np.array([0.05, -0.1, 0.1, 0.05, -0.05])
    least = lmi.solve(LMIData(state_matrix(xi_d), x_e, 4.0 - np.abs(u_d), None, None))
    sol = lmi.solve(LMIData(state_matrix(xi_d), x_e, 4.0 - np.abs(u_d), 0.5 * least.r, 1.0))
    assert sol.status == "infeasible" and sol.solver == "clarabel"
    assert "Clarabel" in sol.message and "interior point method" in sol.message


def test_a_point_failing_the_check_is_solved_for_again_by_clarabel(monkeypatch: pytest.MonkeyPatch) -> None:
    """Should the method return a point that does not pass the check of (31), Clarabel solves
    the instance again and its point is the one used."""
    real = ipm.ConicIPM.solve

    def off_by_a_little(self, values, h):
        code, z, iterations = real(self, values, h)
        z = z.copy()
        z[15:25] *= 1.5  # Y: (12d) fails
        return code, z, iterations

    monkeypatch.setattr(ipm.ConicIPM, "solve", off_by_a_little)
    lmi = HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)
    xi_d, u_d = EightReference(P).at(3.0)
    data = LMIData(state_matrix(xi_d), XE0 * 0.1, 4.0 - np.abs(u_d), None, 1.0)
    valid, tried = lmi.solve_valid(data)
    assert [s.solver for s in tried] == ["sdp_ipm", "clarabel"]
    assert lmi.check_solution(data, tried[0]) != []
    assert valid is tried[1] and lmi.check_solution(data, valid) == []


def test_shapes_are_checked_before_the_call(lib) -> None:
    colptr, rows, values = csc(np.array([[1.0], [1.0]]))
    solver = ipm.ConicIPM(lib, [1, 1], colptr, rows, np.array([1.0]))
    with pytest.raises(ValueError, match="h 2"):
        solver.solve(values, np.ones(3)[:1])
    with pytest.raises(ValueError, match="colptr"):
        ipm.ConicIPM(lib, [1, 1], colptr[:1], rows, np.array([1.0]))


def test_unsorted_rows_and_bad_settings_are_refused(lib) -> None:
    for rows in ([1, 0], [0, 0]):  # rows of a column decreasing, and a row twice
        solver = ipm.ConicIPM(lib, [1, 1], np.array([0, 2]), np.array(rows), np.array([1.0]))
        assert solver.solve(np.ones(2), np.ones(2))[0] == ipm.BAD_INPUT, rows


#: Settings out of their ranges (sdp_ipm_solve's comment), and the values just inside them.
BAD_SETTINGS = [("tol_gap_abs", -1e-9), ("tol_gap_rel", -1e-9), ("tol_feas", -1e-9), ("max_iter", -1),
                ("max_iter", 1001), ("step_fraction", 0.0), ("step_fraction", 1.0), ("step_fraction", 1.5),
                ("regularization", -1e-9), ("tol_feas", float("nan")), ("regularization", float("inf"))]
GOOD_SETTINGS = [("tol_gap_abs", 0.0), ("tol_feas", 0.0), ("max_iter", 1000), ("step_fraction", 0.999),
                 ("regularization", 0.0)]


@pytest.mark.parametrize(("field", "value", "taken"),
                         [(*b, False) for b in BAD_SETTINGS] + [(*g, True) for g in GOOD_SETTINGS])
def test_each_setting_is_checked_against_its_own_range(lib, field: str, value: float, taken: bool) -> None:
    """Each setting alone out of its range is refused, and each alone at the edge of its range
    is taken: minimise x subject to x ≥ 1 is then solved (x = 1)."""
    colptr, rows, values = csc(np.array([[-1.0]]))
    settings = replace(ipm.IPMSettings(), **{field: value})
    solver = ipm.ConicIPM(lib, [1], colptr, rows, np.array([1.0]), settings)
    code, x, _ = solver.solve(values, np.array([-1.0]))
    if taken:
        assert code == ipm.SOLVED and x[0] == pytest.approx(1.0, abs=1e-8)
    else:
        assert code == ipm.BAD_INPUT


@pytest.mark.parametrize(("tol_gap_abs", "tol_gap_rel"), [(1e-6, 0.0), (0.0, 1e-6)])
def test_either_gap_tolerance_alone_ends_the_solve(lib, tol_gap_abs: float, tol_gap_rel: float) -> None:
    """The gap test takes the absolute or the relative tolerance: with the other at 0, the
    largest eigenvalue of a 6×6 matrix (about 4.4) is still solved, to that tolerance."""
    rng = np.random.default_rng(0)
    M = rng.normal(size=(6, 6))
    M = M + M.T
    G = np.concatenate([-svec(np.eye(6)), [-1.0]])[:, None]
    h = np.concatenate([-svec(M), [100.0]])
    colptr, rows, values = csc(G)
    settings = ipm.IPMSettings(tol_gap_abs=tol_gap_abs, tol_gap_rel=tol_gap_rel)
    code, x, _ = ipm.ConicIPM(lib, [6, 1], colptr, rows, np.array([1.0]), settings).solve(values, h)
    assert code == ipm.SOLVED
    assert x[0] == pytest.approx(np.linalg.eigvalsh(M).max(), abs=tol_gap_abs, rel=tol_gap_rel)


def test_a_large_optimal_cost_is_no_sign_of_unboundedness(lib) -> None:
    """minimise −10⁵ x subject to 0 ≤ x ≤ 10, the lower bound written as 10⁹ x ≥ 0: the cost
    at the optimum, −10⁶, is large against h (10), but the problem is bounded (x = 10)."""
    code, x = solve(lib, [1, 1], np.array([[1.0], [-1e9]]), np.array([10.0, 0.0]), np.array([-1e5]))
    assert code == ipm.SOLVED
    assert x[0] == pytest.approx(10.0, rel=1e-9)


def test_a_rank_one_optimum_and_its_infeasible_twin(lib) -> None:
    """minimise x1 + x2 subject to [[x1, 1], [1, x2]] ⪰ 0 (x1 x2 ≥ 1) and x1 + x2 ≤ b: for b = 3
    the optimum x = (1, 1), where the block is the rank-one [[1, 1], [1, 1]]; for b = 1 there is
    no point (x1 + x2 ≥ 2), and the method says likely infeasible, the verdict whose
    certificate the native core checks."""
    G = np.vstack([-np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]), [[1.0, 1.0]]])
    h = np.concatenate([svec(np.array([[0.0, 1.0], [1.0, 0.0]])), [3.0]])
    code, x = solve(lib, [2, 1], G, h, np.array([1.0, 1.0]))
    assert code == ipm.SOLVED
    assert x == pytest.approx([1.0, 1.0], abs=1e-7)
    h[-1] = 1.0
    assert solve(lib, [2, 1], G, h, np.array([1.0, 1.0]))[0] == ipm.INFEASIBLE


def test_the_papers_run_is_solved_by_the_method_itself_in_few_iterations(paper_run) -> None:
    """Every LMI of the paper's run is solved by sdp_ipm.c itself, optimal, in 16 iterations at
    the median and 22 at the most (measured on x86-64, where long double has 64 bits; the bounds
    leave room for another long double or libm). The number of iterations is the method's
    speed: a step to the boundary or a corrector that is wrong but still converges shows here
    (measured with such mutants: medians of 23 to 27)."""
    solutions = [sol for rec in paper_run.objects.controller.records for sol in rec.solutions]
    assert len(solutions) > 250
    assert {(sol.solver, sol.status) for sol in solutions} == {("sdp_ipm", "optimal")}
    iterations = np.array([sol.iterations for sol in solutions])
    assert np.median(iterations) <= 19 and iterations.max() <= 30, np.bincount(iterations)


def test_a_point_that_is_not_finite_goes_to_clarabel(monkeypatch: pytest.MonkeyPatch) -> None:
    """A "solved" point with a NaN in it is never used: the same call goes on to Clarabel."""
    real = ipm.ConicIPM.solve

    def nan_point(self, values, h):
        code, z, iterations = real(self, values, h)
        z = z.copy()
        z[3] = np.nan
        return code, z, iterations

    monkeypatch.setattr(ipm.ConicIPM, "solve", nan_point)
    lmi = HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)
    xi_d, u_d = EightReference(P).at(3.0)
    data = LMIData(state_matrix(xi_d), XE0 * 0.1, 4.0 - np.abs(u_d), None, 1.0)
    sol = lmi.solve(data)
    assert sol.status == "optimal" and sol.solver == "clarabel" and np.all(np.isfinite(sol.Q))
    assert "not finite" in sol.message


def test_without_the_method_each_instance_is_one_clarabel_solve() -> None:
    """native=False: solve_valid makes exactly one solve, by Clarabel, as the controller did before."""
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    lmi = HinfLMI(em, 1.0, 2.0, 1.0, 1e-6, 1e-7, native=False)
    for data in _instances()[:7]:
        valid, tried = lmi.solve_valid(data)
        assert len(tried) == 1 and tried[0].solver == "clarabel"
        assert (valid is not None) == (tried[0].ok and lmi.check_solution(data, tried[0]) == [])


def test_every_fmu_of_a_build_carries_the_library(built_fmus: dict[str, Path]) -> None:  # noqa: F811
    """FMUs of one build share their vendored package in a process, from the folder of whichever
    was loaded first: a robot FMU loaded before the controller's must carry the library too."""
    for name, path in built_fmus.items():
        with zipfile.ZipFile(path) as fmu:
            assert any(n.endswith("fmu_controller/_sdp_ipm.abi3.so") for n in fmu.namelist()), name


def _recorded_instances(name: str, stop: float, **config: object) -> tuple[HinfLMI, list[LMIData], list[str]]:
    """Instances of a recorded run: those solved with ε > 0 (r bounded at r_c(1 + ε)), and,
    from every 5th instant with (12e), the same data with its corner moved a tenth of the way
    from the accepted r to the least r, so that (12e) binds (on the shipped runs it never does
    at the accepted point: its slack is ≥ 2 %). Nearer the least r the optimum is ill-posed:
    halfway, the method, Clarabel and cvxpy at 1e-10 differ by up to 1.2e-3 (relative)."""
    from dataclasses import replace

    from cosim.engine import build_objects, run_python
    from cosim.scenario.format import load_scenario
    from tests.conftest import SCENARIOS

    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    spec = replace(scenario.controller, config=replace(scenario.controller.config, **config))
    scenario = replace(scenario, stop_time=stop, controller=spec)
    objects = build_objects(scenario)
    run_python(scenario, objects=objects)
    ctrl = objects.controller
    cases, kinds = [], []
    for rec in ctrl.records:
        d = rec.data
        if rec.eps > 0:
            cases.append(d)
            kinds.append("relaxed")
        elif d.dissipation is not None and rec.k % 5 == 0:
            least = ctrl.lmi.solve(replace(d, r_max=None)).r
            if rec.accepted.r - least > 1e-3 * rec.accepted.r:
                cases.append(replace(d, dissipation=rec.accepted.r - 0.1 * (rec.accepted.r - least)))
                kinds.append("12e active")
    return ctrl.lmi, cases, kinds


@pytest.mark.slow  # four recorded runs of 25 s, then each instance solved twice
@pytest.mark.parametrize(
    ("name", "stop", "config"),
    [
        ("paper_fig4", 25.0, {"relaxation": "least_r", "eps_margin": 1e-4}),  # r at the least r: hard
        ("paper_fig4", 25.0, {}),  # the default policy
        ("fault_disturbance_2x", 25.0, {}),
        ("fault_heavy_robot", 25.0, {}),
    ],
)
def test_same_optimum_as_clarabel_on_relaxed_and_12e_active_instances(name: str, stop: float, config: dict) -> None:  # noqa: E501
    """The instances that decide the closed loop, from recorded runs: (31) with r bounded at
    r_c(1 + ε) > r_c, and with (12e) binding. The method (or Clarabel where it gives an
    instance up) and Clarabel alone: the same status, both points valid, the same optimal
    cost to 1e-6 where relaxed and 5e-6 where (12e) binds (measured: 1.9e-6 on the paper's
    run, where Clarabel itself is 2.1e-6 from cvxpy's statement of (31) at 1e-10). Measured
    to 25 s, the method solves every relaxed instance itself except on fault_disturbance_2x
    with the least r plus 1e-4 (the old default), where it gives up 28 of 53 (25 numerical
    failures, 3 iteration limits; Clarabel solves them); with the joint optimum it solves
    all 52 there."""
    lmi, cases, kinds = _recorded_instances(name, stop, **config)
    assert "relaxed" in kinds and "12e active" in kinds
    clarabel = HinfLMI(lmi.model, lmi.r_c, lmi.q1, lmi.q2, lmi.margin, lmi.check_tol, native=False)
    for data, kind in zip(cases, kinds, strict=True):
        a, b = lmi.solve(data), clarabel.solve(data)
        assert a.status == b.status == "optimal", (kind, a.message, b.message)
        assert lmi.check_solution(data, a) == [] and clarabel.check_solution(data, b) == []
        cost_a, cost_b = lmi.q1 * a.r + lmi.q2 * a.g, lmi.q1 * b.r + lmi.q2 * b.g
        assert cost_a == pytest.approx(cost_b, rel=1e-6 if kind == "relaxed" else 5e-6), kind
        if kind == "12e active":
            # it binds: r at the corner, to the solvers' absolute gap tolerance (1e-9 on r ~ 4e-4)
            assert min(a.r, b.r) >= data.dissipation * (1 - 1e-6) - 1e-8, kind


def test_same_optimum_as_clarabel_away_from_the_paper_weights() -> None:
    """r_c = 2.5, q = (0.5, 3), u_max at 30 %: every term that carries r_c or q differs from
    the paper's tuning, so an r_c or a weight in the wrong place gives a different optimum."""
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    native = HinfLMI(em, 2.5, 0.5, 3.0, 1e-6, 1e-7)
    clarabel = HinfLMI(em, 2.5, 0.5, 3.0, 1e-6, 1e-7, native=False)
    solved = 0
    for data in _instances():
        data = LMIData(data.A, data.x_e, 0.3 * data.u_max, data.dissipation,
                       None if data.r_max is None else 2.5 * data.r_max)
        a, b = native.solve(data), clarabel.solve(data)
        assert a.status == b.status, (a.message, b.message)
        if not a.ok:
            continue
        solved += 1
        assert native.check_solution(data, a) == [] and clarabel.check_solution(data, b) == []
        if data.r_max is not None:
            assert 0.5 * a.r + 3.0 * a.g == pytest.approx(0.5 * b.r + 3.0 * b.g, rel=1e-6, abs=1e-9)
        else:  # the least r: its optimal face is flat in g (cost r + 1e-6 g); measured, the two
            # differ by up to 3.1e-6 (relative), cvxpy at 1e-10 between them
            assert a.r == pytest.approx(b.r, rel=1e-5)
    assert solved > 10


X87 = """
unsigned short x87_get(void) { unsigned short w; __asm__ __volatile__("fnstcw %0" : "=m"(w)); return w; }
void x87_set(unsigned short w) { __asm__ __volatile__("fldcw %0" : : "m"(w)); }
"""


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64") or shutil.which("cc") is None,
                    reason="the x87 unit of x86-64, and cc")
def test_the_solve_does_not_depend_on_the_hosts_x87_precision(tmp_path: Path) -> None:
    """A host may leave the x87 precision control at 53 bits (Windows' default): the method sets
    the 64-bit mantissa its long double arithmetic needs for the solve and puts the host's
    control word back. The same points, bitwise, either way."""
    (tmp_path / "x87.c").write_text(X87)
    subprocess.run(["cc", "-O2", "-fPIC", "-shared", "-o", str(tmp_path / "x87.so"), str(tmp_path / "x87.c")],
                   check=True)
    x87 = ctypes.CDLL(str(tmp_path / "x87.so"))
    x87.x87_get.restype = ctypes.c_ushort
    x87.x87_set.argtypes = [ctypes.c_ushort]
    lmi = HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)
    cases = _instances()

    def points() -> list[tuple]:
        out = []
        for data in cases:
            sol = lmi.solve(data, native=True)
            out.append((sol.status, sol.solver, sol.iterations, None if sol.Q is None else sol.Q.tobytes(),
                        None if sol.Y is None else sol.Y.tobytes(), sol.g, sol.r))
        return out

    own = x87.x87_get()
    assert own & 0x300 == 0x300  # this process: 64-bit precision, as Linux starts it
    extended = points()
    double = (own & ~0x300) | 0x200  # precision control 10: a 53-bit mantissa
    x87.x87_set(double)
    try:
        at_53 = points()
        assert x87.x87_get() == double  # the host's control word is put back
    finally:
        x87.x87_set(own)
    assert [p[1] for p in extended].count("sdp_ipm") >= 3  # the method solved some itself
    assert at_53 == extended
