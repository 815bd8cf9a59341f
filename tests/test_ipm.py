"""The controller's interior-point method (fmu_controller/sdp_ipm.c through fmu_controller.ipm):
built with the package, right on problems with known optima, the same optimum as Clarabel on
(31), and every instance it does not solve handed to Clarabel."""

from __future__ import annotations

import zipfile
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
    G = np.array([[1.0], [1.0]])
    solver = ipm.ConicIPM(lib, [1, 1], np.array([0, 2]), np.array([1, 0]), np.array([1.0]))
    assert solver.solve(np.ones(2), np.ones(2))[0] == ipm.BAD_INPUT  # rows of a column not increasing
    colptr, rows, values = csc(G)
    bad = ipm.ConicIPM(lib, [1, 1], colptr, rows, np.array([1.0]), ipm.IPMSettings(step_fraction=1.5))
    assert bad.solve(values, np.ones(2))[0] == ipm.BAD_INPUT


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
