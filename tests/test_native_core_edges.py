"""Edges of the native controller core (fmus/native/controller/mhhinf.c) that the runs against
the Python controller do not reach, each found by a mutant of the core that survived the other
tests (benchmarks/mutation_c.py; docs/control_quality.md):

- the check of (31) counts the same violations as HinfLMI.check_solution, one by one (γ² = 0
  exactly, Q with one eigenvalue just below 0, r beyond its bound, and none);
- relaxation NULL is MHHinfConfig's default policy and "" is refused, as MHHinfConfig refuses it;
- the state of a core that never evaluated (k = 0, status 0) is a state set_state takes;
- conic_data takes the four forms only;
- a sampling instant is t_k to the tolerance of plant_models.timing, no wider;
- infeasibility decided without Clarabel: sdp_ipm's dual iterate is taken as a certificate at
  any scale, and refused when hᵀy ≥ 0, not finite, or beyond either tolerance by half of it
  (Gᵀy in the first, r's and the last column; the cone in every block), the tolerance's own
  half taken;
- the point taken when sdp_ipm gives no checked optimum: every branch of mh_solve's rule
  (an "optimal" point the check refuses, in either run; the checked last iterate of lower
  cost; none), the very point and verdict;
- the last two under AddressSanitizer and UBSan (slow);
- the check agrees with Python's on either side of each threshold it meets (its eigenvalues);
- performance weights all zero refused, each one alone taken; each measurement that is not
  finite refused by its name;
- every entry of a state that set_state checks, refused out of its range by name and given back
  as taken; a fresh and a reset core's state entry by entry Python's; u_max exactly at its floor
  not flagged (one ulp below it, flagged).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

from fmu_controller.base import Status
from fmu_controller.config import MHHinfConfig
from fmu_controller.lmi import LMIData, LMISolution, _svec_indices, unpack
from fmu_controller.mh_hinf import MovingHorizonHinf
from fmus.native.controller import binding
from plant_models import RobotParameters
from plant_models.timing import same_instant
from references.flat import EightReference
from tests.test_native_core import _core, _instance, _python_lmi, _random_setup

#: The paper's first measurement (ξ_d(0) + [0, −1, π/10, 0.6, 0.4], rounded), held.
XI0 = np.array([0.0, -1.0, 0.44, 0.89, 0.4])


#: With MHHINF_SANITIZE=1 the core is built with AddressSanitizer and UBSan (whose runtimes the
#: process must then preload: test_the_new_entry_points_run_clean_under_the_sanitisers does both).
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    sanitised = os.environ.get("MHHINF_SANITIZE") == "1" and "asan" in os.environ.get("LD_PRELOAD", "")
    extra = SANITIZE if sanitised else ()  # a sanitised core loads only with the runtimes preloaded
    return binding.load(binding.build(tmp_path_factory.mktemp("native_core_edges"), extra))


def test_the_check_counts_each_violation_as_python_does(lib) -> None:
    rng = np.random.default_rng(11)
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    seen: set[int] = set()
    for _ in range(8):
        data = _instance(rng, (True, True), dense=False)
        data = type(data)(data.A, 0.3 * data.x_e, data.u_max + 1.0, 50.0, 40.0)
        sol = lmi.solve(data)
        assert sol.ok
        z = np.concatenate([sol.Q[np.triu_indices(5)], sol.Y.ravel(), [sol.g, sol.r]])
        for spoil in (None, "g zero", "g negative", "r", "Q", "Q and r", "Q one negative"):
            zz = z.copy()
            if spoil == "g zero":
                zz[25] = 0.0
            elif spoil == "g negative":
                zz[25] = -1.0
            if spoil in ("r", "Q and r"):
                zz[26] = data.r_max + 1.0
            if spoil in ("Q", "Q and r"):
                zz[:15] = -zz[:15]  # Q negative definite: Q ≻ 0 and every bordered block fail
            if spoil == "Q one negative":  # its least eigenvalue moved just below 0
                w, v = np.linalg.eigh(sol.Q)
                shifted = sol.Q - (w[0] + 1e-3 * w[-1]) * np.outer(v[:, 0], v[:, 0])
                zz[:15] = shifted[np.triu_indices(5)]
            Q, Y, g, r = unpack(zz)
            py_bad = lmi.check_solution(data, LMISolution("optimal", Q, Y, g, r, 0, 0.0, ""))
            c_bad = core.check_point(data.A, data.x_e, data.u_max, data.r_max, data.dissipation, zz)
            assert c_bad == len(py_bad), (spoil, py_bad, c_bad)
            seen.add(c_bad)
    assert {0, 1} <= seen and max(seen) >= 3  # none, one alone, several


def test_relaxation_null_is_the_default_policy_and_empty_is_refused(lib) -> None:
    default = MHHinfConfig().relaxation
    outputs = {}
    for name, relaxation in (("default", default.encode()), ("NULL", None), ("least_r", b"least_r")):
        core = _core(lib, relaxation=relaxation)
        outputs[name] = [core.evaluate(0.2 * k, XI0) for k in range(6)]
    assert any(o.status & 1 for o in outputs["default"])  # ε relaxed: the policy acts here
    for a, b in zip(outputs["NULL"], outputs["default"], strict=True):
        assert np.array_equal(a.tau, b.tau) and a.eps == b.eps and a.status == b.status
    assert any(a.eps != b.eps for a, b in zip(outputs["least_r"], outputs["default"], strict=True))
    with pytest.raises(binding.NativeError, match="relaxation must be one of"):
        _core(lib, relaxation=b"")


def test_the_state_of_a_core_that_never_evaluated_is_taken(lib) -> None:
    core = _core(lib)
    fresh = core.get_state()
    core.set_state(fresh)  # k = 0 and status 0 are states, not errors
    first = core.evaluate(0.0, XI0)
    core.reset()
    core.set_state(fresh)
    again = core.evaluate(0.0, XI0)
    assert np.array_equal(first.tau, again.tau) and first.status == again.status


def test_conic_data_takes_the_four_forms_only(lib) -> None:
    core = _core(lib)
    A, x_e, u_max = np.eye(5), np.full(5, 0.1), np.array([2.0, 2.0])
    for form in range(4):
        r_max, dissipation = 1.0 if form % 2 else None, 0.5 if form > 1 else None
        values, h, c = core.conic_data(form, A, x_e, u_max, r_max, dissipation)
        assert values.size > 0 and h.size > 0 and c.size > 0
    for form in (-1, 4, 5):
        with pytest.raises(binding.NativeError, match="bad form"):
            core.conic_data(form, A, x_e, u_max, None, None)


def test_a_sampling_instant_is_the_same_instant_to_plant_models_timing(lib) -> None:
    """Times within TIME_TOL·max(1, |t|) of t_k are t_k (plant_models.timing.same_instant); a time
    just beyond is past t_k, which skipped the instant: refused."""
    for late, same in ((0.5e-9, True), (1.5e-9, False)):
        assert same_instant(0.2 + late, 0.2) is same
        core = _core(lib)
        core.evaluate(0.0, XI0)
        if same:
            out = core.evaluate(0.2 + late, XI0)
            assert out.solves >= 1  # the LMI of the instant t_1 was solved
        else:
            with pytest.raises(binding.NativeError, match=r"sampling instant t_1 = 0.2 s was skipped"):
                core.evaluate(0.2 + late, XI0)


# -- infeasibility decided without Clarabel: the check of sdp_ipm's certificate ----------------
#: The tolerances of mh_infeasible (mhhinf.c): ‖Gᵀy‖∞ ≤ CERT_RESIDUAL·max(1, |G|max) and every
#: block's least eigenvalue ≥ −CERT_CONE·max(1, ‖y‖∞), for y = z/(−hᵀz).
CERT_RESIDUAL, CERT_CONE = 1e-7, 1e-9


#: The instances: (seed, (with (12e), bounded), r_max), r_max None for half the least r. With
#: r ≤ 1e-4 the bound r_max·y_0 is a small part of hᵀy; at half the least r it is about 1.8
#: times −hᵀy, so that a test that left the first row out of hᵀy would be seen.
INFEASIBLE = [(0, (False, True), 1e-4), (1, (True, True), 1e-4), (0, (False, True), None)]


def _infeasible_instance(lib, seed: int, key: tuple[bool, bool], r_max: float | None):
    """A bounded instance made infeasible by r ≤ r_max (x_eᵀQ⁻¹x_e ≤ r with Q bounded by (12b)),
    the core's conic data of it as a dense G (m, n), h (m,), the block sizes, and sdp_ipm's dual
    iterate z there (it calls the instance likely infeasible)."""
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    data = _instance(np.random.default_rng(seed), key, dense=False)
    # the core has just solved the largest form ((12e), bounded): its buffers hold that form's
    # rows beyond this one's, which the check must not read
    assert core.solve_instance(3, data.A, 0.3 * data.x_e, data.u_max + 1.0, 40.0, 50.0) is not None
    if r_max is None:
        least = lmi.solve(LMIData(data.A, data.x_e, data.u_max, data.dissipation, None))
        assert least.ok
        r_max = 0.5 * least.r
    data = LMIData(data.A, data.x_e, data.u_max, data.dissipation, r_max)
    form, number = lmi._forms[key], 2 * key[0] + key[1]
    values, h, _ = core.conic_data(number, data.A, data.x_e, data.u_max, data.r_max, data.dissipation)
    code, _, _ = form._ipm.solve(values, h)
    assert code == 3  # IPM_INFEASIBLE: sdp_ipm's verdict, which the core then checks
    G = np.zeros((h.size, form.n_vars))
    for j in range(form.n_vars):
        G[form.indices[form.indptr[j] : form.indptr[j + 1]], j] = values[form.indptr[j] : form.indptr[j + 1]]
    sizes = [int(n) for n in form._ipm.sizes]  # the scalar rows, then the PSD blocks

    def certified(y: np.ndarray) -> bool:
        return core.certifies_infeasible(
            number, data.A, data.x_e, data.u_max, data.r_max, data.dissipation, y
        )

    before = core.verdicts()  # the core's own solve of the instance: certified infeasible, no point
    assert core.solve_instance(number, data.A, data.x_e, data.u_max, data.r_max, data.dissipation) is None
    assert {k: v - before[k] for k, v in core.verdicts().items()} == {
        "optimal": 0, "checked_iterate": 0, "infeasible": 1, "none": 0
    }
    return certified, G, h, sizes, form._ipm._z.copy()


def _blocks(y: np.ndarray, sizes: list[int]) -> list[np.ndarray]:
    """The symmetric matrices of y's blocks (svec: upper triangle by columns, off-diagonal ×√2)."""
    out, off = [], 0
    for n in sizes:
        M = np.zeros((n, n))
        rows, cols, scale = _svec_indices(n)
        M[rows, cols] = y[off : off + n * (n + 1) // 2] / scale
        out.append(M + M.T - np.diag(np.diag(M)))
        off += n * (n + 1) // 2
    return out


def _least_eig(y: np.ndarray, sizes: list[int]) -> float:
    return min(float(np.linalg.eigvalsh(M)[0]) for M in _blocks(y, sizes))


def _certificate(h: np.ndarray, z: np.ndarray) -> np.ndarray:
    """sdp_ipm's dual iterate scaled to hᵀy = −1: y ∈ K, Gᵀy ≈ 0 (on K's boundary: every
    certificate of these instances has a singular block)."""
    return z / -(h @ z)


def _svec_of(M, n: int):
    """The svec of a cvxpy matrix (n, n), in the solver's order (lmi._svec_indices)."""
    return cp.hstack([M[i, j] * sc for i, j, sc in zip(*_svec_indices(n), strict=True)])


def _cone_direction_moving_one_column(G: np.ndarray, h: np.ndarray, sizes: list[int], j: int) -> np.ndarray:
    """w ∈ K with hᵀw = 0 and Gᵀw largest in column j, every other column at most 0.2 of it
    (cvxpy): y + t·w stays in K and spoils only (Gᵀy)_j."""
    Ms = [cp.Variable((n, n), symmetric=True) for n in sizes]
    w = cp.hstack([_svec_of(M, n) for M, n in zip(Ms, sizes, strict=True)])
    g = G.T @ w
    others = [k for k in range(G.shape[1]) if k != j]
    problem = cp.Problem(
        cp.Maximize(g[j]),
        [h @ w == 0, cp.abs(g[others]) <= 0.2 * g[j], cp.norm(w, "inf") <= 1] + [M >> 0 for M in Ms],
    )
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == "optimal" and problem.value > 1e-3, (j, problem.status, problem.value)
    return _into_cone(np.asarray(w.value), sizes)  # cvxpy's w is in K to about 1e-5 only


def _into_cone(w: np.ndarray, sizes: list[int]) -> np.ndarray:
    """w with each block's negative eigenvalues set to 0 (the nearest point of K)."""
    out, off = w.copy(), 0
    for n, M in zip(sizes, _blocks(w, sizes), strict=True):
        lam, V = np.linalg.eigh(M)
        P = (V * np.maximum(lam, 0.0)) @ V.T
        rows, cols, scale = _svec_indices(n)
        out[off : off + n * (n + 1) // 2] = scale * P[rows, cols]
        off += n * (n + 1) // 2
    return out


@pytest.mark.parametrize("seed, key, r_max", INFEASIBLE)
def test_a_certificate_of_infeasibility_is_taken_and_any_scale_of_it(lib, seed, key, r_max) -> None:
    certified, _, h, _, z = _infeasible_instance(lib, seed, key, r_max)
    assert certified(z)
    y = _certificate(h, z)
    for scale in (1e-6, 0.5, 1.0, 1e8):  # hᵀy = −scale: the test divides by −hᵀy, whatever it is
        assert certified(scale * y), scale
    overflowing = y.copy()  # finite entries, but hᵀy overflows to −∞: nothing can be verified
    large = np.abs(h) > 0.1 * np.abs(h).max()
    overflowing[large] = -np.sign(h[large]) * 1.7e308
    with np.errstate(over="ignore"):
        assert large.sum() >= 3 and np.all(np.isfinite(overflowing)) and h @ overflowing == -np.inf
    for bad in (-y, np.zeros_like(y), np.where(np.arange(y.size) == 7, np.nan, y), overflowing):
        assert not certified(bad)  # hᵀy ≥ 0, or not a number


def test_a_feasible_instances_dual_optimum_is_no_certificate(lib) -> None:
    """At an optimum the dual z has hᵀz = −cᵀx < 0 too, but Gᵀz = −c ≠ 0: not a certificate."""
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    data = _instance(np.random.default_rng(5), (False, True), dense=False)
    data = type(data)(data.A, 0.3 * data.x_e, data.u_max + 1.0, None, 40.0)
    values, h, _ = core.conic_data(1, data.A, data.x_e, data.u_max, data.r_max, None)
    code, _, _ = lmi._forms[(False, True)]._ipm.solve(values, h)
    z = lmi._forms[(False, True)]._ipm._z.copy()
    assert code == 0 and h @ z < 0
    assert not core.certifies_infeasible(1, data.A, data.x_e, data.u_max, data.r_max, None, z)


@pytest.mark.parametrize("seed, key, r_max", INFEASIBLE)
def test_a_certificate_with_gt_y_beyond_its_tolerance_is_refused(lib, seed, key, r_max) -> None:
    """y + t·w, w ∈ K moving column j of Gᵀy (the first, r's and the last): with ‖Gᵀŷ‖∞ (ŷ =
    y/(−hᵀy)) at 0.9 times the tolerance, in column j, y is taken; at 1.1 times, refused. The
    tolerance's |G|max is G's largest entry, not that of the columns before j (0.65 of it at
    column 0 here: a check that took the running maximum refuses 0.9)."""
    certified, G, h, sizes, z = _infeasible_instance(lib, seed, key, r_max)
    y = _certificate(h, z)
    tol = CERT_RESIDUAL * max(1.0, float(np.abs(G).max()))
    assert np.abs(G.T @ y).max() < 0.2 * tol

    def residual(t: float, w: np.ndarray) -> np.ndarray:  # |Gᵀŷ| at y + t·w
        yt = y + t * w
        return np.abs(G.T @ yt) / -(h @ yt)

    for j in (0, 26, G.shape[1] - 1):
        w = _cone_direction_moving_one_column(G, h, sizes, j)
        for factor, taken in ((0.9, True), (1.1, False)):
            lo, up = 0.0, 1.0
            while residual(up, w).max() < factor * tol:
                up *= 2.0
            for _ in range(100):  # the residual grows with t and is below the target at 0
                mid = 0.5 * (lo + up)
                lo, up = (mid, up) if residual(mid, w).max() < factor * tol else (lo, mid)
            spoiled = y + up * w
            at = residual(up, w)
            assert np.isclose(at.max(), factor * tol, rtol=1e-6) and int(np.argmax(at)) == j
            assert _least_eig(spoiled, sizes) >= _least_eig(y, sizes) - 1e-15  # still in K: w ∈ K
            for scale in (1.0, 1e-3, 1e3):  # the tolerance is on ŷ: the same at any scale
                assert certified(scale * spoiled) is taken, (j, factor, scale)


def _direction_out_of_one_block(
    G: np.ndarray, h: np.ndarray, sizes: list[int], b: int, q: np.ndarray
) -> np.ndarray | None:
    """v with Gᵀv = 0, hᵀv = 0, qᵀV_b q = −1 and every other block of v ⪰ 0 (cvxpy with
    Clarabel at 1e-12, so that round-off of V_k ⪰ 0 stays far below the cone's tolerance):
    y + t·v keeps Gᵀy, hᵀy and the other blocks in K and leaves K through block b. None if
    there is none."""
    Ms = [cp.Variable((n, n), symmetric=True) for n in sizes]
    v = cp.hstack([_svec_of(M, n) for M, n in zip(Ms, sizes, strict=True)])
    constraints = [G.T @ v == 0, h @ v == 0, q @ Ms[b] @ q == -1, cp.norm(v, "inf") <= 1e3]
    problem = cp.Problem(cp.Minimize(0), constraints + [M >> 0 for k, M in enumerate(Ms) if k != b])
    problem.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return np.asarray(v.value) if problem.status == "optimal" else None


@pytest.mark.parametrize("seed, key, r_max", INFEASIBLE)
def test_a_certificate_outside_the_cone_beyond_its_tolerance_is_refused_in_every_block(
    lib, seed, key, r_max
) -> None:
    """y moved along a direction that leaves K through block b alone (Gᵀy and hᵀy kept), until
    that block's least eigenvalue is −0.5 and −1.5 times the tolerance: the first is taken, the
    second refused. In the first instance r's row (block 0) is the certificate's main part and
    cannot be lowered with the rest in K; the second instance covers it."""
    certified, G, h, sizes, z = _infeasible_instance(lib, seed, key, r_max)
    y = _certificate(h, z)
    covered = []
    for b in range(len(sizes)):
        _, V = np.linalg.eigh(_blocks(y, sizes)[b])
        v = _direction_out_of_one_block(G, h, sizes, b, V[:, 0])
        if v is None:
            continue

        def margins(t: float, v=v) -> np.ndarray:  # each block's least eigenvalue over the tolerance
            yt = y + t * v
            scale = CERT_CONE * max(1.0, float(np.abs(yt).max()))
            return np.array([np.linalg.eigvalsh(M)[0] for M in _blocks(yt, sizes)]) / scale

        up = 1e-15
        while margins(up)[b] > -2.0:
            up *= 2.0
            assert up < 1e3, f"block {b}: v does not leave the cone"
        for target, taken in ((-0.5, True), (-1.5, False)):
            lo, hi = 0.0, up
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if margins(mid)[b] > target else (lo, mid)
            at = margins(lo)
            assert np.isclose(at[b], target, rtol=1e-3), (b, at)
            assert np.delete(at, b).min() > -0.2, (b, at)  # block b alone is beyond the tolerance
            assert np.abs(G.T @ (y + lo * v)).max() < 0.2 * CERT_RESIDUAL * max(1.0, float(np.abs(G).max()))
            for scale in (1.0, 1e-3, 1e3):  # the tolerance is on y/(−hᵀy): the same at any scale
                assert certified(scale * (y + lo * v)) is taken, (b, target, scale)
        covered.append(b)
    assert covered == list(range(1 if key == (False, True) else 0, len(sizes))), covered


def test_a_certificate_of_another_length_or_form_is_bad_input(lib) -> None:
    core = _core(lib)
    A, x_e, u_max = np.eye(5), np.full(5, 0.1), np.array([2.0, 2.0])
    _, h, _ = core.conic_data(1, A, x_e, u_max, 1.0, None)
    for form, y in ((1, np.zeros(h.size + 1)), (1, np.zeros(h.size - 1)), (4, np.zeros(h.size))):
        with pytest.raises(binding.NativeError, match="bad form or length"):
            core.certifies_infeasible(form, A, x_e, u_max, 1.0, None, y)


# -- the choice among sdp_ipm's points when it gives no checked optimum --------------------------
#: sdp_ipm's settings of the core's two runs (lmi_data.h's lmi_ipm_settings, mhhinf.c's
#: mh_ipm_retry): gap and feasibility tolerances, iteration limit, step fraction, regularisation.
FIRST = (1e-9, 1e-9, 1e-9, 50.0, 0.99, 1e-9)
RETRY = (1e-9, 1e-9, 1e-9, 200.0, 0.99, 1e-7)


def _ipm_run(form, values: np.ndarray, h: np.ndarray, settings) -> tuple[int, np.ndarray]:
    """sdp_ipm on the instance with these settings: its code and point z (27,)."""
    kept = form._ipm.settings.copy()
    form._ipm.settings[:] = settings
    try:
        code, x, _ = form._ipm.solve(values, h)
    finally:
        form._ipm.settings[:] = kept
    return code, x[:27].copy()


def _expected_choice(
    core, data: LMIData, bounded: bool, runs: list[tuple[int, np.ndarray]], cost: np.ndarray
):
    """The rule of mh_solve (mhhinf.c), stated again: (verdict, point) from the two runs.

    An optimum of the first run is taken (for the bounded problem only if it passes the check);
    else an optimum of the second run that passes it; else the checked last iterate of lower
    cost; else none. (No run here ends in "likely infeasible": the instances are feasible.)"""

    def passes(z: np.ndarray) -> bool:
        return core.check_point(data.A, data.x_e, data.u_max, data.r_max, data.dissipation, z) == 0

    (code1, z1), (code2, z2) = runs
    assert 3 not in (code1, code2)
    if code1 == 0 and (not bounded or passes(z1)):
        return "optimal", z1
    if code2 == 0 and passes(z2):
        return "optimal", z2
    checked = [z for code, z in ((code1, z1), (code2, z2)) if code != 0 and passes(z)]
    if not checked:
        return "none", None
    return "checked_iterate", min(checked, key=lambda z: float(cost[:27] @ z))  # the first on a tie


def test_the_point_taken_without_a_checked_optimum_is_the_rules(lib) -> None:
    """Iteration limits of 8 to 15 for each run (the optimum takes about 17), and loose tolerances
    that give an "optimal" point the check refuses, in the first run or the second: every branch
    of the rule is reached, and the core takes the very point (bitwise) and verdict the rule
    gives."""
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    rng = np.random.default_rng(7)
    reached: set[str] = set()
    loose = (3.0, 3.0, 3.0, 50.0, 0.99, 1e-9)  # "optimal" after an iteration or so, not feasible
    for trial in range(3):
        for key in ((True, True), (False, True), (False, False)):  # (31) with and without (12e), least r
            data = _instance(rng, (True, True), dense=False)
            dissipation, r_max = 50.0 if key[0] else None, 40.0 if key[1] else None
            data = LMIData(data.A, 0.3 * data.x_e, data.u_max + 1.0, dissipation, r_max)
            number, form = 2 * key[0] + key[1], lmi._forms[key]
            values, h, cost = core.conic_data(
                number, data.A, data.x_e, data.u_max, data.r_max, data.dissipation
            )
            limits = [(k1, k2) for k1 in (8, 9, 10, 14) for k2 in (8, 9, 12, 15)]
            first_at = [(*FIRST[:3], float(k1), *FIRST[4:]) for k1 in (8, 10)]
            for first, retry in (
                [(loose, RETRY)]
                + [(f, loose) for f in first_at]
                + [
                    ((*FIRST[:3], float(k1), *FIRST[4:]), (*RETRY[:3], float(k2), *RETRY[4:]))
                    for k1, k2 in limits
                ]
            ):
                runs = [_ipm_run(form, values, h, s) for s in (first, retry)]
                verdict, want = _expected_choice(core, data, key[1], runs, cost)
                before = core.verdicts()
                got = core.solve_instance(
                    number, data.A, data.x_e, data.u_max, data.r_max, data.dissipation, first, retry
                )
                after = core.verdicts()
                assert {k: after[k] - before[k] for k in after} == {k: int(k == verdict) for k in after}
                if want is None:
                    assert got is None
                else:
                    assert got is not None and np.array_equal(got, want), (trial, key, first, retry)
                which = "first" if want is not None and np.array_equal(want, runs[0][1]) else "second"
                reached.add(
                    f"{verdict}:{which if want is not None else '-'}:{'bounded' if key[1] else 'least r'}"
                )
                if first is loose and key[1]:
                    assert runs[0][0] == 0 and not np.array_equal(got, runs[0][1])  # "optimal", refused
                if first is loose and not key[1]:
                    assert np.array_equal(got, runs[0][1])  # the least-r optimum is taken unchecked
                if retry is loose and key[1] and runs[0][0] != 0:
                    assert runs[1][0] == 0 and not np.array_equal(got, runs[1][1])  # refused as well
    assert {
        "optimal:first:least r",
        "optimal:second:bounded",
        "checked_iterate:first:bounded",
        "checked_iterate:second:bounded",
        "none:-:bounded",
    } <= reached, reached


@pytest.mark.slow
def test_the_new_entry_points_run_clean_under_the_sanitisers() -> None:
    """The certificate's check and the choice among points (which the paper's run in the
    sanitiser build of test_native_core.py seldom reaches) with the core built under ASan and
    UBSan: this module's tests of them again, in a process that preloads the runtimes."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    runtimes = [
        subprocess.run([cc, f"-print-file-name={name}"], capture_output=True, text=True, check=False)
        .stdout.strip()
        for name in ("libasan.so", "libubsan.so")
    ]
    if not all(Path(r).is_absolute() and Path(r).exists() for r in runtimes):
        pytest.skip("the compiler has no AddressSanitizer/UBSan runtime")
    env = dict(os.environ, MHHINF_SANITIZE="1", LD_PRELOAD=" ".join(runtimes), ASAN_OPTIONS="detect_leaks=0")
    selection = ["-k", "certificate or rules"]  # not this test
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", __file__, *selection],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert proc.returncode == 0 and " passed" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "ERROR: AddressSanitizer" not in proc.stderr and "runtime error" not in proc.stderr


def test_the_check_agrees_with_python_on_either_side_of_every_boundary_it_meets(lib) -> None:
    """From a valid point along random directions of z (Q, Y, g, r), to where Python's check
    first refuses a point (bisection to a relative 1e-13 in the step), then a relative 1e-7 before and
    after it: the C check counts the same violations as HinfLMI.check_solution on both sides, so its
    eigenvalues are as good as LAPACK's where it matters, at a threshold. Under the default tuning
    and a random one (r_c ≠ 1 among its parameters), and with an A whose first entry is not 0:
    the check takes any A (as check_solution does), while A(t) of (8) has A[0, 0] = 0."""
    rng = np.random.default_rng(23)
    crossings: set[str] = set()
    default = (MHHinfConfig(), RobotParameters())
    for (cfg, robot), a00 in ((default, None), (_random_setup(rng), None), (default, -0.5)):
        core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
        here: set[str] = set()
        data = _instance(rng, (True, True), dense=False)
        A = data.A.copy()
        if a00 is not None:
            A[0, 0] = a00
        data = LMIData(A, 0.3 * data.x_e, data.u_max + 1.0, 50.0, 40.0)
        sol = lmi.solve(data)
        z0 = np.concatenate([sol.Q[np.triu_indices(5)], sol.Y.ravel(), [sol.g, sol.r]])

        def python_bad(z: np.ndarray, data=data, lmi=lmi) -> list[str]:
            Q, Y, g, r = unpack(z)
            return lmi.check_solution(data, LMISolution("optimal", Q, Y, g, r, 0, 0.0, ""))

        def c_count(z: np.ndarray, data=data, core=core) -> int:
            return core.check_point(data.A, data.x_e, data.u_max, data.r_max, data.dissipation, z)

        assert python_bad(z0) == [] and c_count(z0) == 0
        unit = np.eye(27)
        index = np.arange(27)
        toward = [unit[26], -unit[26], -z0 * (index < 15), -unit[25]]  # r up, r down, Q to 0, γ² down
        toward += [z0 * ((index >= 15 + 5 * j) & (index < 20 + 5 * j)) for j in range(2)]  # Y's rows grow
        for d in toward + [rng.normal(size=27) * np.maximum(np.abs(z0), 1e-3) for _ in range(8)]:
            hi = 1.0
            while not python_bad(z0 + hi * d):
                hi *= 2.0
                assert hi < 1e9
            lo = 0.0
            while hi - lo > 1e-13 * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if not python_bad(z0 + mid * d) else (lo, mid)
            before, after = z0 + hi * (1 - 1e-7) * d, z0 + hi * (1 + 1e-7) * d
            assert python_bad(before) == [] and python_bad(after) != []
            assert c_count(before) == 0, python_bad(after)
            assert c_count(after) == len(python_bad(after)), python_bad(after)
            crossed = {b.split(" ")[0] for b in python_bad(after)}
            crossings.update(crossed)
            here.update(crossed)
        if a00 is not None:  # the set-up's reason: (12b), whose check the first entry of A enters
            assert "(12b)" in here, here
    assert {"(12b)", "(31a)", "(12d_1)", "(12d_2)", "r"} <= crossings, crossings


def test_performance_weights_all_zero_are_refused_and_one_positive_is_taken(lib) -> None:
    """C of (7b) needs a positive weight (MHHinfConfig refuses all zeros too)."""
    cfg = MHHinfConfig(c_weights=(1.0, 1.0, 1.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        MHHinfConfig(c_weights=(0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(binding.NativeError, match=r"parameter c1\.\.c5 must be not all zero") as err:
        _core(lib, config=cfg, c=(0.0, 0.0, 0.0, 0.0, 0.0))
    assert err.value.code == binding.MH_BAD_PARAMETER
    for j in range(5):
        one = tuple(float(k == j) for k in range(5))
        _core(lib, config=cfg, c=one).evaluate(0.0, XI0)  # made, and it evaluates


@pytest.mark.parametrize("j, name", list(enumerate(("x", "y", "phi", "v", "omega"))))
def test_each_measurement_that_is_not_finite_is_refused_by_name(lib, j: int, name: str) -> None:
    core = _core(lib)
    for bad in (math.nan, math.inf, -math.inf):
        xi = XI0.copy()
        xi[j] = bad
        with pytest.raises(binding.NativeError, match=rf"measurement {name} is not finite") as err:
            core.evaluate(0.0, xi)
        assert err.value.code == binding.MH_BAD_INPUT
    assert core.evaluate(0.0, XI0).solves >= 1  # the refusals left the core as it was


#: Entries of the core's state (mh_get_state) that set_state checks: index, the refusal's
#: message, values refused, values taken.
STATE_ENTRIES = [
    (0, r"k must be a non-negative integer", (-1.0, 1.5, math.nan, math.inf, 2147483647.0), (0.0, 7.0)),
    (1, r"last_t must be a time or -inf", (math.nan, math.inf), (-math.inf, -5.0, 0.1)),
    (2, r"K, P, p and p0 must be finite", (math.nan, math.inf), (0.0, -3.5)),  # K's first entry
    (12, r"has_P must be 0 or 1", (0.5, 2.0, math.nan), (0.0, 1.0)),
    (37, r"K, P, p and p0 must be finite", (math.nan, -math.inf), (0.0, 2.0)),  # P's last entry
    (39, r"K, P, p and p0 must be finite", (math.nan, math.inf), (0.0, 1.25)),  # p0
    (41, r"eps must be finite and >= 0", (-1e-3, -math.inf, math.inf, math.nan), (0.0, 0.25)),
    (42, r"sample_status must be an integer in 0\.\.63", (64.0, -1.0, 1.5, math.nan), (0.0, 1.0, 33.0, 63.0)),
]


@pytest.mark.parametrize(("j", "message", "refused", "taken"), STATE_ENTRIES,
                         ids=["k", "last_t", "K", "has_P", "P", "p0", "eps", "status"])
def test_an_entry_of_a_state_is_checked_and_restored(lib, j: int, message: str, refused: tuple,
                                                     taken: tuple) -> None:
    """Each checked entry of the state (mh_set_state: k, last_t, K, has_P, P, p, p0, ε, the status
    bits): a value out of its range is refused by name, and one that is taken is the one
    get_state gives back."""
    core = _core(lib)
    core.evaluate(0.0, XI0)
    state = core.get_state()
    for bad in refused:
        spoiled = state.copy()
        spoiled[j] = bad
        with pytest.raises(binding.NativeError, match=message) as err:
            core.set_state(spoiled)
        assert err.value.code == binding.MH_BAD_INPUT
    for good in taken:
        kept = state.copy()
        kept[j] = good
        core.set_state(kept)
        assert np.array_equal(core.get_state(), kept)


def _python_state(ctrl: MovingHorizonHinf) -> np.ndarray:
    """MovingHorizonHinf.get_state in the core's layout (mh_get_state): k, last_t, K (10), P
    set, P (25), p, p0, γ, ε, status."""
    s = ctrl.get_state()
    P = np.zeros((5, 5)) if s["P"] is None else np.asarray(s["P"])
    return np.array([s["k"], s["last_t"], *np.ravel(s["K"]), float(s["P"] is not None), *P.ravel(),
                     s["p"], s["p0"], s["gamma"], s["eps"], s["sample_status"]], dtype=float)


def test_the_state_of_a_fresh_and_a_reset_core_is_pythons(lib) -> None:
    """Before the first instant the state is MovingHorizonHinf's, entry by entry (p = p0 = 0,
    γ NaN), and reset after an instant gives it back."""
    cfg, robot = MHHinfConfig(), RobotParameters()
    want = _python_state(MovingHorizonHinf(cfg, EightReference(robot), robot))
    core = _core(lib, cfg, robot)
    np.testing.assert_array_equal(core.get_state(), want)  # NaN where NaN
    core.evaluate(0.0, XI0)
    assert not np.array_equal(core.get_state(), want, equal_nan=True)
    core.reset()
    np.testing.assert_array_equal(core.get_state(), want)


def test_u_max_exactly_at_its_floor_is_not_flagged(lib) -> None:
    """(13) gives u_max = tau_max − max|u_d| over the instant's grid; below U_MAX_FLOOR (1e-3 N·m)
    it is raised to the floor and flagged CHECK_FAILED, exactly at it not, in C as in
    MovingHorizonHinf. tau_max is set so that one wheel's u_max is 1e-3 exactly, then one ulp
    less (the default eight: max|u_d| = (0.003049, 0.003920) N·m on [0, Ts]); x_e = 0."""
    robot, cfg0 = RobotParameters(), MHHinfConfig()
    grid = EightReference(robot).sample(np.linspace(0.0, cfg0.Ts, cfg0.umax_grid))  # as _interval(0)
    top = np.abs(grid.u_d).max(axis=0)
    j = int(np.argmax(top))
    tau = top[j] + 1e-3
    while tau - top[j] < 1e-3:
        tau = math.nextafter(tau, math.inf)
    while tau - top[j] > 1e-3:
        tau = math.nextafter(tau, -math.inf)
    assert tau - top[j] == 1e-3 and tau - top[1 - j] > 1e-3
    xi0 = grid.xi_d[0]
    for tau_max, flagged in ((tau, False), (math.nextafter(tau, -math.inf), True)):
        cfg = MHHinfConfig(tau_max=tau_max)
        python = MovingHorizonHinf(cfg, EightReference(robot), robot).evaluate(0.0, xi0)
        native = _core(lib, cfg, robot).evaluate(0.0, xi0)
        assert bool(python.status & Status.CHECK_FAILED) == flagged, (tau_max, python.status)
        assert bool(native.status & Status.CHECK_FAILED) == flagged, (tau_max, native.status)


def test_solve_instance_takes_the_four_forms_only(lib) -> None:
    core = _core(lib)
    A, x_e, u_max = np.eye(5), np.full(5, 0.1), np.array([2.0, 2.0])
    for form in (-1, 4):
        with pytest.raises(binding.NativeError, match="bad form"):
            core.solve_instance(form, A, x_e, u_max, 1.0, 0.5)
