"""The native controller core (fmus/native/controller/mhhinf.c) against the Python controller.

The core is compiled here (cc -std=c99 -O3 -fPIC -shared, -lm) and loaded with ctypes
(fmus/native/controller/binding.py). What is held:
  - the generated LMI data (lmi_data.h) is what fmus/native/generate.py writes now, and the
    C-evaluated conic data equal _ConicForm's (bitwise for the A(t) of (8), to 1e-15 relative
    for a dense A, where the order of a sum differs) for random parameters;
  - the C check of (31) decides as HinfLMI.check_solution on solved and on spoilt points;
  - the reference of (33) for the eight equals FlatReference's bitwise;
  - Algorithm 1: fed the measured trajectory of a Python-engine run, the core gives the same
    status and number of solves at every communication point and torques within the bounds
    stated per scenario (measured, see TAU_BOUND);
  - the sanitiser build runs the paper's run without report; save/restore of the state
    continues bitwise; bad parameters are refused with a message naming them.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from cosim.engine import LoopObjects, build_objects, make_reference, run_python
from cosim.scenario.format import load_scenario
from fmu_controller.base import ControllerOutput
from fmu_controller.config import MHHinfConfig
from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import HinfLMI, LMIData, LMISolution, unpack
from fmus.native import generate
from fmus.native.controller import binding
from plant_models.parameters import RobotParameters
from references.flat import EightReference
from references.library import build_reference

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"

#: Measured bounds of |τ_C − τ_Python| [N·m] over the whole run (the closed loop is Python's, the
#: core fed the same measurements) before any instant that Python hands to Clarabel, under each
#: policy: 0. The conic data are bitwise Python's, so are sdp_ipm's runs, and P_k = Q_k⁻¹,
#: K = Y Q⁻¹, x_eᵀ P x_e and (16) are the same operations on both sides
#: (fmu_controller/lyapunov.py). (Before that module, Python's LAPACK inverse and BLAS sums gave
#: up to 1.5e-8 N·m under least_r, and under joint one iteration more or fewer at 2 instants of
#: the paper's run: 7.8e-6 N·m, 1.2e-4 on fault_disturbance_5x.)
TAU_BOUND = {
    "paper_fig4": 0.0,
    "fault_half_torque": 0.0,
    "fault_heavy_robot": 0.0,
    "step_disturbance": 0.0,
}
JOINT_TAU_BOUND: dict[str, float] = {}
JOINT_DEFAULT_BOUND = 0.0
#: the policy of the scenarios' controllers ("least_r" where MHHinfConfig has no policies)
DEFAULT_POLICY = getattr(MHHinfConfig(), "relaxation", "least_r")
#: pin the policy under which a test's counts were measured, where policies exist
LEAST_R = {"relaxation": "least_r"} if hasattr(MHHinfConfig(), "relaxation") else {}


#: With "ladder" (ε = eps_step, 2 eps_step, …; 0.5 here) the rungs below the first feasible one
#: are certified infeasible by both (Clarabel in Python): the same bits too (7.2e-8 N·m before
#: fmu_controller/lyapunov.py).
LADDER_BOUND = 0.0


def _bound(scenario: str, policy: str, least_r_bound: float) -> float:
    if policy == "joint":
        return JOINT_TAU_BOUND.get(scenario, JOINT_DEFAULT_BOUND)
    if policy == "ladder":
        return max(least_r_bound, LADDER_BOUND)
    return least_r_bound


def python_run(scenario: str | Path, native: binding.NativeCore | None = None, **changes) -> list[tuple]:
    """The scenario run by the Python engine with MovingHorizonHinf, the native core (if given)
    fed the same measurement at every communication point: [(t, ξ (5,), Python's output,
    the core's output or None, whether Python's solves at t went to Clarabel)], one per
    point. The closed loop is Python's."""
    sc = load_scenario(Path(scenario))
    if changes:  # the controller's configuration changed (e.g. its relaxation policy)
        sc = dataclasses.replace(
            sc,
            controller=dataclasses.replace(
                sc.controller, config=dataclasses.replace(sc.controller.config, **changes)
            ),
        )
    objects = build_objects(sc)
    py = objects.controller
    rows: list[tuple] = []

    class Tee:
        def reset(self) -> None:
            py.reset()
            if native is not None:
                native.reset()

        def evaluate(self, t: float, xi: np.ndarray) -> ControllerOutput:
            n = len(py.records)
            a = py.evaluate(t, xi)
            b = None if native is None else native.evaluate(t, xi)
            clarabel = any(s.solver == "clarabel" for r in py.records[n:] for s in r.solutions)
            rows.append((t, np.array(xi, dtype=float), a, b, clarabel))
            return a

    run_python(sc, objects=LoopObjects(objects.reference, Tee(), objects.robot))
    return rows


def write_trajectory(scenario: str | Path, path: str | Path) -> None:
    """The measured trajectory of a Python run as lines "t x y phi v omega" (%.17g)."""
    rows = python_run(scenario)
    with open(path, "w", encoding="ascii") as f:
        for t, xi, *_ in rows:
            f.write(" ".join(f"{v:.17g}" for v in (t, *xi)) + "\n")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    return binding.load(binding.build(tmp_path_factory.mktemp("native_core")))


def _core(
    lib, config: MHHinfConfig | None = None, robot: RobotParameters | None = None, **kw
) -> binding.NativeCore:
    return binding.NativeCore(lib, config or MHHinfConfig(), robot or RobotParameters(), **kw)


# -- (a) the generated data ---------------------------------------------------------------------
def test_generated_header_is_up_to_date() -> None:
    assert generate.HEADER.read_text(encoding="utf-8") == generate.generate(), (
        "fmus/native/controller/lmi_data.h differs from a fresh generation: "
        "run python fmus/native/generate.py"
    )


def _random_setup(rng: np.random.Generator) -> tuple[MHHinfConfig, RobotParameters]:
    cfg = MHHinfConfig(
        r_c=float(rng.uniform(0.3, 3.0)),
        q1=float(rng.uniform(0.1, 5.0)),
        q2=float(rng.uniform(0.1, 5.0)),
        c_weights=tuple(float(x) for x in rng.uniform(0.0, 3.0, 5)),
        lmi_margin=float(10 ** rng.uniform(-9, -3)),
    )
    robot = RobotParameters(
        m=float(rng.uniform(10, 200)),
        I=float(rng.uniform(0.5, 10)),
        b=float(rng.uniform(0.03, 0.3)),
        l=float(rng.uniform(0.1, 1.0)),
    )
    return cfg, robot


def _python_lmi(cfg: MHHinfConfig, robot: RobotParameters) -> HinfLMI:
    return HinfLMI(
        ErrorModel.from_parameters(robot, cfg.c_weights),
        cfg.r_c,
        cfg.q1,
        cfg.q2,
        cfg.lmi_margin,
        cfg.check_tol,
    )


def _instance(rng: np.random.Generator, key: tuple[bool, bool], dense: bool) -> LMIData:
    xi_d = np.array([0.0, 0.0, rng.uniform(-4, 4), rng.uniform(0.01, 1.0), 0.0])
    A = rng.normal(size=(5, 5)) if dense else state_matrix(xi_d)
    return LMIData(
        A,
        rng.normal(size=5),
        rng.uniform(0.01, 4.0, 2),
        float(rng.uniform(0, 3)) if key[0] else None,
        float(rng.uniform(0.5, 3)) if key[1] else None,
    )


@pytest.mark.parametrize("seed", range(6))
def test_conic_data_equal_python(lib, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cfg, robot = (MHHinfConfig(), RobotParameters()) if seed == 0 else _random_setup(rng)
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    for key, form in lmi._forms.items():
        for dense in (False, True):
            data = _instance(rng, key, dense)
            values, h, c = core.conic_data(
                2 * key[0] + key[1], data.A, data.x_e, data.u_max, data.r_max, data.dissipation
            )
            want_values, want_h = form.values(data.A), form.constant(data)
            assert np.array_equal(h, want_h) and np.array_equal(c, form.c)
            if dense:  # the sums over A's entries in another order: round-off only
                np.testing.assert_allclose(
                    values, want_values, rtol=1e-15, atol=1e-15 * np.abs(want_values).max()
                )
            else:  # A(t) of (8): one product per entry, the same operations
                assert np.array_equal(values, want_values), f"{key}: {np.abs(values - want_values).max()}"


def test_check_decides_as_python(lib) -> None:
    """Solved points pass both checks; points spoilt in Q, Y, g or r fail both (or pass both)."""
    rng = np.random.default_rng(7)
    cfg, robot = MHHinfConfig(), RobotParameters()
    core, lmi = _core(lib, cfg, robot), _python_lmi(cfg, robot)
    agree = 0
    for _ in range(12):
        key = (bool(rng.integers(2)), True)
        data = _instance(rng, key, dense=False)
        data = LMIData(data.A, 0.3 * data.x_e, data.u_max + 1.0, None if not key[0] else 50.0, 40.0)
        sol = lmi.solve(data)
        assert sol.ok
        z = np.concatenate([sol.Q[np.triu_indices(5)], sol.Y.ravel(), [sol.g, sol.r]])
        for spoil in (None, "Q", "Y", "g", "r"):
            zz = z.copy()
            if spoil == "Q":
                zz[0] = -abs(zz[0])
            elif spoil == "Y":
                zz[15:25] *= 1e3
            elif spoil == "g":
                zz[25] = -1.0
            elif spoil == "r":
                zz[26] = data.r_max + 1.0
            Q, Y, g, r = unpack(zz)
            py_bad = lmi.check_solution(data, LMISolution("optimal", Q, Y, g, r, 0, 0.0, ""))
            c_bad = core.check_point(data.A, data.x_e, data.u_max, data.r_max, data.dissipation, zz)
            assert bool(py_bad) == bool(c_bad), (spoil, py_bad, c_bad)
            if spoil is None:
                assert not py_bad
            agree += 1
    assert agree == 60


# -- (b) the reference, linearisation and u_max ----------------------------------------------------
@pytest.mark.parametrize("a", [(2.0, 0.5, 7.0), (1.3, 0.8, 3.1), (0.7, 2.2, 11.0)])
def test_eight_reference_equal_python(lib, a: tuple[float, float, float]) -> None:
    robot = RobotParameters()
    core = _core(lib, eight=a)
    ref = EightReference(robot, *a)
    times = np.concatenate(
        [np.linspace(0, 200, 4001), np.arange(0, 100, 0.2), [a[2] * math.pi * k for k in range(1, 8)]]
    )
    for t in times:
        xi_d, u_d = core.reference_at(float(t))
        want_xi, want_u = ref.at(float(t))
        assert np.array_equal(xi_d, want_xi) and np.array_equal(u_d, want_u), (
            t,
            xi_d - want_xi,
            u_d - want_u,
        )


REFERENCE_SCENARIOS = [
    "reference_circle",
    "reference_polyline",
    "reference_waypoints",
    "reference_waypoints_scaled",
]


@pytest.mark.parametrize("scenario", REFERENCE_SCENARIOS)
def test_other_references_equal_python(lib, scenario: str) -> None:
    """Circle in closed form; polyline and waypoints in the prepared piecewise form; the last
    time-scaled along the path (prepared pieces of the time map): ξ_d, u_d bitwise."""
    sc = load_scenario(SCENARIOS / f"{scenario}.toml")
    ref = make_reference(sc.reference, sc.controller.model)
    core = _scenario_core(lib, scenario)
    times = np.concatenate(
        [np.arange(0.0, 1.3 * sc.stop_time, 0.05), np.random.default_rng(0).uniform(0, 2 * sc.stop_time, 200)]
    )
    for t in times:
        xi_d, u_d = core.reference_at(float(t))
        want_xi, want_u = ref.at(float(t))
        assert np.array_equal(xi_d, want_xi) and np.array_equal(u_d, want_u), (
            t,
            xi_d - want_xi,
            u_d - want_u,
        )


#: |Δξ_d|, |Δu_d| of the references the core builds from the library's JSON itself (polyline's
#: turns and the waypoint and rate splines solved in C by elimination, in Python by LAPACK and
#: scipy's B-splines): measured ≤ 3.4e-13 (ξ_d), 1.2e-12 N·m (u_d) on these.
NATIVE_BUILT_BOUND = 1e-11


@pytest.mark.slow
@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize(
    "scenario", ["reference_polyline", "reference_waypoints", "reference_waypoints_scaled"]
)
def test_references_built_in_c_close_to_python(lib, scenario: str, closed: bool) -> None:
    sc = load_scenario(SCENARIOS / f"{scenario}.toml")
    definition = {**(sc.reference.definition or sc.reference.plain()), "closed": closed}
    ref = build_reference(definition, sc.controller.model)
    core = binding.NativeCore(
        lib, sc.controller.config, sc.controller.model, reference=json.dumps(definition)
    )
    worst = 0.0
    for t in np.arange(0.0, 1.5 * sc.stop_time, 0.037):
        xi_d, u_d = core.reference_at(float(t))
        want_xi, want_u = ref.at(float(t))
        worst = max(worst, float(np.abs(xi_d - want_xi).max()), float(np.abs(u_d - want_u).max()))
    assert worst <= NATIVE_BUILT_BOUND, worst


def test_reference_string_refused_with_reason(lib) -> None:
    for text, why in [
        ("{", "not a JSON object"),
        ('{"kind": "spiral"}', "kind must be"),
        (
            '{"kind": "circle", "radius": 1, "speed": 1, "colour": 3}',
            "a circle reference has no parameter colour",
        ),
        ('{"kind": "circle", "radius": -1, "speed": 1}', "radius must be a positive"),
        ('{"kind": "waypoints", "points": [[0, 0]], "speed": 1}', "points must be at least 2"),
        ('{"kind": "eight", "a1": 2, "a2": 0.5, "a3": 7, "time_scale": {"factor": 0.5}}', "factor"),
    ]:
        with pytest.raises(binding.NativeError, match=f"parameter reference: .*{why}"):
            _core(lib, reference=text)


# -- (c) Algorithm 1 ------------------------------------------------------------------------------------
def _scenario_core(lib, scenario: str, prepared: bool = True, **changes) -> binding.NativeCore:
    """The core with the scenario's controller configuration, model and reference (in the form
    binding.native_reference prepares, or as the library's JSON, which the core builds itself)."""
    sc = load_scenario(SCENARIOS / f"{scenario}.toml")
    spec = sc.reference
    definition = spec.definition if spec.definition is not None else spec.plain()
    reference = (
        binding.native_reference(definition, sc.controller.model) if prepared else json.dumps(definition)
    )
    config = dataclasses.replace(sc.controller.config, **changes)
    return binding.NativeCore(lib, config, sc.controller.model, reference=reference)


def _compare(lib, scenario: str, prepared: bool = True, **changes) -> tuple[float, float, list[tuple]]:
    """Same status, solves, ξ_d at every point; γ, ε, the Lyapunov ratio close. Returns the largest
    torque difference before and from the first instant where Python's solves went to Clarabel."""
    core = _scenario_core(lib, scenario, prepared, **changes)
    rows = python_run(SCENARIOS / f"{scenario}.toml", core, **changes)
    policy = changes.get("relaxation", DEFAULT_POLICY)
    rel = 1e-4 if policy == "joint" else 1e-6  # see JOINT_TAU_BOUND
    before = after = 0.0
    handed_over = False
    flips = 0
    for t, _, a, b, clarabel in rows:
        assert a.status == b.status, f"{scenario} t = {t:g}: status {a.status} (Python) vs {b.status} (C)"
        assert a.solves == b.solves, f"{scenario} t = {t:g}: {a.solves} solves (Python) vs {b.solves} (C)"
        if prepared:
            assert np.array_equal(a.xi_d, b.xi_d)
        else:
            np.testing.assert_allclose(b.xi_d, a.xi_d, rtol=0, atol=NATIVE_BUILT_BOUND)
        handed_over |= clarabel
        d = float(np.abs(a.tau - b.tau).max())
        if handed_over:
            after = max(after, d)
        else:
            before = max(before, d)
            # the same interior-point runs (the conic data are bitwise Python's); with "joint", at
            # a few instants one iteration more or fewer (JOINT_TAU_BOUND)
            flips += a.iterations != b.iterations
            assert a.iterations == b.iterations, (
                f"{scenario} t = {t:g}: iterations {a.iterations} vs {b.iterations}"
            )
            if np.isfinite(a.gamma):
                assert b.gamma == pytest.approx(a.gamma, rel=rel)
            assert b.eps == pytest.approx(a.eps, rel=rel, abs=1e-12)
            assert (math.isnan(a.lyapunov_ratio) and math.isnan(b.lyapunov_ratio)) or (
                b.lyapunov_ratio == pytest.approx(a.lyapunov_ratio, rel=rel, abs=1e-9)
            )
    assert flips <= max(3, len(rows) // 50), f"{scenario}: {flips} instants with other iteration counts"
    rows_verdicts = core.verdicts()
    return before, after, [*rows, rows_verdicts]


@pytest.fixture(scope="module")
def paper_rows(lib) -> list[tuple]:
    return python_run(SCENARIOS / "paper_fig4.toml", _core(lib))


@pytest.mark.slow
def test_paper_run_equal_python(lib) -> None:
    before, after, rows = _compare(lib, "paper_fig4")
    verdicts = rows.pop()
    assert len(rows) == 251
    assert any(r[2].status & 1 for r in rows), "the paper's run relaxes ε somewhere"
    assert not any(r[4] for r in rows) and after == 0.0  # sdp_ipm solves every instance in Python too
    assert verdicts["optimal"] == sum(r[2].solves for r in rows)
    assert before <= _bound("paper_fig4", DEFAULT_POLICY, TAU_BOUND["paper_fig4"]), before


POLICIES = getattr(importlib.import_module("fmu_controller.config"), "RELAXATION_POLICIES", ())


def _policy(policy: str) -> dict[str, object]:
    """The configuration changes that select a relaxation policy (ladder with rungs of 0.5)."""
    return {"relaxation": policy, **({"eps_step": 0.5} if policy == "ladder" else {})}


@pytest.mark.slow
@pytest.mark.skipif(not POLICIES, reason="MHHinfConfig has no relaxation policies")
@pytest.mark.parametrize("policy", POLICIES)
def test_relaxation_policies_equal_python(lib, policy: str) -> None:
    """Each of S3's relaxation policies (MHHinfConfig.relaxation) on the paper's run."""
    before, after, rows = _compare(lib, "paper_fig4", **_policy(policy))
    rows.pop()
    assert any(r[2].status & 1 for r in rows)
    assert max(before, after) <= _bound("paper_fig4", policy, TAU_BOUND["paper_fig4"]), (before, after)


@pytest.mark.parametrize(
    "policy", [p if p == "least_r" else pytest.param(p, marks=pytest.mark.slow) for p in POLICIES]
)
def test_policies_equal_python_with_another_r_c(lib, policy: str) -> None:
    """Each policy on the paper's run with r_c = 0.6 (29 relaxed instants): ε = r(1 + margin)/r_c
    − 1, the bounds r_c(1 + ε) and the Lyapunov ratio are held where r_c ≠ 1, which the default
    r_c = 1 cannot tell from a product (mutants of mh_solve_least_r that survived). Torques
    bitwise Python's: every instance is solved by sdp_ipm on both sides (measured: no instant
    where the two sides' iterations differ). least_r is fast (2 s), the others slow."""
    before, after, rows = _compare(lib, "paper_fig4", r_c=0.6, **_policy(policy))
    rows.pop()
    assert sum(bool(r[2].status & 1) for r in rows) >= 10  # ε > 0 at many instants
    assert before == after == 0.0


@pytest.mark.skipif(not POLICIES, reason="MHHinfConfig has no relaxation policies")
@pytest.mark.parametrize("policy", ["joint", "least_r"])
def test_policies_restart_as_python_where_12e_admits_nothing(lib, policy: str) -> None:
    """step_disturbance: at 11 instants (12e) admits no point, under joint at r_c and at the
    relaxed bound, under least_r at r_c and in the least-r problem (each certified infeasible in
    C, Python's Clarabel saying PrimalInfeasible), and the instant restarts without it, as in
    Python; torques bitwise Python's (about 1 s each). The failed second solve of each policy is
    reached only here."""
    before, after, rows = _compare(lib, "step_disturbance", **_policy(policy))
    verdicts = rows.pop()
    assert sum(bool(r[2].status & 32) for r in rows) == 11
    assert verdicts["infeasible"] == 22 and verdicts["none"] == 0 and verdicts["checked_iterate"] == 0
    assert before == after == 0.0


@pytest.mark.slow  # step_disturbance: test_policies_restart_as_python_where_12e_admits_nothing
@pytest.mark.parametrize("scenario", ["fault_half_torque", "fault_heavy_robot"])
def test_fault_runs_equal_python(lib, scenario: str) -> None:
    before, after, rows = _compare(lib, scenario, **LEAST_R)
    rows.pop()
    bits = {r[2].status for r in rows}
    assert any(s & 1 for s in bits) or any(s & 32 for s in bits), "relaxation or restart occurs"
    assert max(before, after) <= TAU_BOUND[scenario], (before, after)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", REFERENCE_SCENARIOS)
def test_reference_runs_equal_python(lib, scenario: str) -> None:
    before, after, rows = _compare(lib, scenario)
    rows.pop()
    assert max(before, after) <= _bound(scenario, DEFAULT_POLICY, TAU_BOUND.get(scenario, 1e-8)), (
        before,
        after,
    )


@pytest.mark.slow
def test_reference_built_in_c_run_same_decisions(lib) -> None:
    """The along-path time-scaled waypoints built by the core from the library's JSON: the
    reference differs by round-off (NATIVE_BUILT_BOUND), the decisions not at all."""
    before, after, rows = _compare(lib, "reference_waypoints_scaled", prepared=False)
    rows.pop()
    # the spline's coefficients differ from Python's by round-off (<= 1.2e-12): measured 6.0e-10 N.m
    assert max(before, after) <= 1e-9, (before, after)


@pytest.mark.slow
@pytest.mark.skipif(DEFAULT_POLICY == "least_r", reason="the default policy is least_r: the tests above")
@pytest.mark.parametrize("scenario", ["fault_half_torque", "fault_disturbance_2x", "fault_disturbance_5x"])
def test_fault_runs_default_policy_same_decisions(lib, scenario: str) -> None:
    """The scenarios' own policy (MHHinfConfig's default) on the fault runs."""
    before, after, rows = _compare(lib, scenario)
    rows.pop()
    assert max(before, after) <= _bound(scenario, DEFAULT_POLICY, TAU_BOUND.get(scenario, 1e-8)), (
        before,
        after,
    )


#: Where Python hands an instance that sdp_ipm does not solve to Clarabel (policy least_r; 28 instants
#: of fault_disturbance_2x, 55 of fault_disturbance_5x, all of them (31) with (12e) and r at its
#: relaxed bound, sdp_ipm stopping with a numerical failure or at its iteration limit), the core
#: takes sdp_ipm's second run or its last iterate that passes the check (mh_solve): a point as
#: valid as Clarabel's, but another one of the near-optimal set, whose gain differs. Measured
#: |Δτ| from the first such instant on: 6.9e-6 N·m (2x), 3.8e-4 N·m (5x); before it ≤ 4.6e-10.
HANDOVER_BOUND = {"fault_disturbance_2x": (1e-8, 1e-5), "fault_disturbance_5x": (1e-8, 5e-4)}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", sorted(HANDOVER_BOUND))
def test_runs_with_clarabel_handover_same_decisions(lib, scenario: str) -> None:
    before, after, rows = _compare(lib, scenario, **LEAST_R)
    verdicts = rows.pop()
    assert any(r[4] for r in rows) and verdicts["checked_iterate"] > 0
    bound_before, bound_after = HANDOVER_BOUND[scenario]
    assert before <= bound_before and after <= bound_after, (before, after)


@pytest.mark.slow
# -- state, sanitiser, bad parameters ----------------------------------------------------------------------
def test_state_round_trip_continues_bitwise(lib, paper_rows) -> None:
    rows = paper_rows
    core = _core(lib)
    for t, xi, *_ in rows[:100]:
        core.evaluate(t, xi)
    state = core.get_state()
    first = [core.evaluate(t, xi) for t, xi, *_ in rows[100:160]]
    other = _core(lib)
    other.evaluate(rows[0][0], rows[0][1])  # another history, then the saved state
    other.set_state(state)
    again = [other.evaluate(t, xi) for t, xi, *_ in rows[100:160]]
    for a, b in zip(first, again, strict=True):
        assert np.array_equal(a.tau, b.tau) and a.status == b.status and a.gamma == b.gamma
    assert np.array_equal(other.get_state(), core.get_state())
    bad = state.copy()
    bad[42] = 1000.0
    with pytest.raises(binding.NativeError, match="sample_status"):
        other.set_state(bad)


def _sanitised(
    tmp_path: Path, rows: list[tuple], reference: str | None = None
) -> subprocess.CompletedProcess:
    traj = tmp_path / "trajectory.txt"
    traj.write_text("".join(" ".join(f"{v:.17g}" for v in (t, *xi)) + "\n" for t, xi, *_ in rows))
    cmd = ["sh", str(REPO / "fmus/native/sanitize_core.sh"), str(traj), *([reference] if reference else [])]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


@pytest.fixture(scope="module")
def sanitiser(tmp_path_factory: pytest.TempPathFactory) -> None:
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    tmp = tmp_path_factory.mktemp("asan_probe")
    probe = subprocess.run(
        ["cc", "-fsanitize=address,undefined", "-x", "c", "-", "-o", str(tmp / "probe")],
        input="int main(void){return 0;}",
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        pytest.skip("the compiler has no AddressSanitizer/UBSan")


@pytest.mark.slow
def test_sanitiser_build_paper_run(tmp_path: Path, paper_rows, sanitiser) -> None:
    """ASan + UBSan (leaks included): the paper's 250 instants, then the state round trip."""
    proc = _sanitised(tmp_path, paper_rows)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "251 points, no report" in proc.stdout


@pytest.mark.slow
def test_sanitiser_build_time_scaled_waypoints(tmp_path: Path, sanitiser) -> None:
    """The JSON reader, the piecewise form, the splines built in C (the library's JSON), the time
    map and the heading cache under ASan + UBSan."""
    sc = load_scenario(SCENARIOS / "reference_waypoints_scaled.toml")
    definition = sc.reference.definition or sc.reference.plain()
    rows = python_run(SCENARIOS / "reference_waypoints_scaled.toml")
    for reference in (binding.native_reference(definition, sc.controller.model), json.dumps(definition)):
        proc = _sanitised(tmp_path, rows, reference)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert f"{len(rows)} points, no report" in proc.stdout


@pytest.mark.slow
def test_sanitiser_reference_reader_never_crashes(tmp_path: Path, sanitiser) -> None:
    """Every prefix of valid definitions, and malformed ones, read and built under ASan + UBSan:
    each is built or refused, none crashes."""
    sc = load_scenario(SCENARIOS / "reference_waypoints_scaled.toml")
    definition = sc.reference.definition or sc.reference.plain()
    valid = [
        json.dumps(definition),
        binding.native_reference(definition, sc.controller.model)[:3000],
        '{"kind":"polyline","points":[[0,0],[4,0],[4,2],[0,2]],"speed":0.3,"turn_distance":0.5,"closed":true}',
        '{"kind":"circle","radius":1.5,"speed":0.2,"clockwise":true,"time_scale":{"factor":2}}',
    ]
    strings = (
        [v[:n] for v in valid for n in range(0, len(v), max(1, len(v) // 150))]
        + valid
        + [
            "[" * 10000,
            '{"kind":' * 5000,
            '{"kind":"eight","a1":1e999,"a2":1,"a3":1}',
            '{"kind":"eight","a1":"2"}',
            '{"kind":"waypoints","points":[[0,0],[0,0]],"speed":1}',
            '{"kind":"waypoints","points":[[0,0],[1]],"speed":1}',
            '{"kind":"piecewise","starts":[0],"end":1,"coefficients":[[[0,0]]]}',
            '{"kind":"eight"}',
            '{"a1":1}',
            '{"kind":"waypoints","points":[[0,0],[1,1]],"speed":1,"time_scale":{"knots":[0,1,2],"rates":[1,1,1]}}',
            '{"kind":"eight","a1":2,"a2":0.5,"a3":7,"time_scale":{"factor":1,"knots":[0,1,2,3,4,5],"rates":[1,0.5,0.5,0.5,0.5,2]}}',
        ]
    )
    path = tmp_path / "strings.txt"
    path.write_text("".join(x.replace("\n", " ") + "\n" for x in strings))
    proc = subprocess.run(
        ["sh", str(REPO / "fmus/native/sanitize_core.sh"), "--references", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert f"{len(strings)} strings" in proc.stdout and "no report" in proc.stdout


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("m", 0.0),
        ("I", -1.0),
        ("b", math.nan),
        ("l", math.inf),
        ("Ts", 0.0),
        ("r_c", -1.0),
        ("q1", math.nan),
        ("q2", 0.0),
        ("tau_max", -4.0),
        ("lmi_margin", 0.0),
        ("eps_margin", math.inf),
        ("check_tol", -1e-7),
        ("a3", 0.0),
        ("umax_grid", 1),
        ("eps_step", -0.1),
        ("ladder_steps", 0),
        ("start_time", -1.0),
    ],
)
def test_bad_parameter_refused_by_name(lib, name: str, value: float) -> None:
    with pytest.raises(binding.NativeError, match=rf"parameter {name} must be") as err:
        _core(lib, **{name: value})
    assert err.value.code == binding.MH_BAD_PARAMETER


def test_bad_relaxation_refused(lib) -> None:
    with pytest.raises(
        binding.NativeError, match="parameter relaxation must be one of least_r, joint, ladder"
    ):
        _core(lib, relaxation=b"steepest")


def test_bad_weights_and_inputs_refused(lib) -> None:
    with pytest.raises(binding.NativeError, match="parameter c3 must be"):
        _core(lib, config=MHHinfConfig(c_weights=(1.0, 1.0, 1.0, 1.0, 1.0)), c=(1.0, 1.0, -1.0, 1.0, 1.0))
    core = _core(lib)
    with pytest.raises(binding.NativeError, match="measurement phi is not finite") as err:
        core.evaluate(0.0, np.array([0.0, 0.0, math.nan, 0.0, 0.0]))
    assert err.value.code == binding.MH_BAD_INPUT
    core.evaluate(0.0, np.array([0.0, -1.0, 0.3, 0.6, 0.4]))
    with pytest.raises(binding.NativeError, match="was skipped") as err:
        core.evaluate(0.5, np.zeros(5))
    assert err.value.code == binding.MH_SKIPPED_INSTANT
    with pytest.raises(binding.NativeError, match="backwards"):
        core.evaluate(-0.1, np.zeros(5))
