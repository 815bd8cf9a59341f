"""Algorithm 1's decisions recomputed from recorded runs, independently of the controller's own
data: u_jk,max of (13) from the reference on a finer grid, the corner of (12e) from the
recursion (14) replayed over the accepted solutions, r_max = r_c(1 + ε) and ε from each
relaxation policy's rule (MHHinfConfig.relaxation), and the number of solves per instant."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cosim.engine import build_objects, run_python
from cosim.run import ColumnRecorder
from cosim.scenario.format import load_scenario
from fmu_controller.base import Status
from fmu_controller.config import RELAXATION_POLICIES, MHHinfConfig
from fmu_controller.lmi import LMIData, LMISolution
from fmu_controller.mh_hinf import JOINT_R_BOUND, MovingHorizonHinf, SampleRecord
from tests.conftest import SCENARIOS, Run

STOP = 22.0  # s: the relaxed start, the disturbance from 15 s and the first of the recovery


def run_with(name: str, stop: float = STOP, **config: object) -> MovingHorizonHinf:
    """The controller after ``name``.toml up to ``stop`` with its config changed by ``config``."""
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    spec = scenario.controller
    spec = replace(spec, config=replace(spec.config, **config))
    scenario = replace(scenario, stop_time=stop, controller=spec)
    objects = build_objects(scenario)
    run_python(scenario, observers=(ColumnRecorder(),), objects=objects)
    assert isinstance(objects.controller, MovingHorizonHinf)
    return objects.controller


@pytest.fixture(scope="module")
def legacy() -> MovingHorizonHinf:
    """The behaviour before the policies: least r, eps_margin 1e-4 (the C port's)."""
    return run_with("paper_fig4", relaxation="least_r", eps_margin=1e-4)


@pytest.fixture(scope="module")
def least_r_05() -> MovingHorizonHinf:
    """The least r with a margin of 5 %: the same γ̄ as the joint optimum, one solve more
    at each relaxed instant."""
    return run_with("paper_fig4", relaxation="least_r", eps_margin=0.05)


@pytest.fixture(scope="module")
def joint() -> MovingHorizonHinf:
    return run_with("paper_fig4", relaxation="joint")


@pytest.fixture(scope="module")
def ladder() -> MovingHorizonHinf:
    return run_with("paper_fig4", stop=4.0, relaxation="ladder", eps_step=0.5)


def controllers(request: pytest.FixtureRequest, names: tuple[str, ...]) -> list[MovingHorizonHinf]:
    return [request.getfixturevalue(n) for n in names]


def test_u_max_of_13_is_the_minimum_over_the_whole_interval(paper_run: Run) -> None:
    """u_jk,max = τ_max − max over [t_k, t_k + Ts] of |u_d,j|, against the reference sampled
    20× finer than the controller's grid. The controller's 11-point minimum may exceed the
    fine one only by the grid's error, (Δ²/8)·max|ü_d| (Δ = Ts/10); taken at t_k alone it
    would exceed it by far more at most instants (that is asserted too, so that the test
    tells the two apart)."""
    ctrl = paper_run.objects.controller
    assert isinstance(ctrl, MovingHorizonHinf)
    Ts, tau_max, n_grid = ctrl.config.Ts, ctrl.config.tau_max, ctrl.config.umax_grid
    fine = np.linspace(0.0, Ts, 20 * (n_grid - 1) + 1)
    step = fine[1] - fine[0]
    at_tk_only_differs = 0
    for rec in ctrl.records:
        u_d = ctrl.reference.sample(rec.t + fine).u_d  # (n, 2)
        expected = tau_max - np.abs(u_d).max(axis=0)
        curvature = np.abs(np.diff(np.abs(u_d), 2, axis=0)).max(axis=0) / step**2
        grid_error = (Ts / (n_grid - 1)) ** 2 / 8 * curvature + 1e-12
        assert np.all(rec.u_max >= expected - 1e-12), rec.k
        assert np.all(rec.u_max - expected <= grid_error), rec.k
        at_tk_only_differs += bool(np.any(tau_max - np.abs(u_d[0]) - expected > grid_error))
    assert at_tk_only_differs > len(ctrl.records) // 2


def replay_dissipation(records: list[SampleRecord]) -> None:
    """Check every record's (12e) corner p0 − p_{k−1} + x_eᵀ P_{k−1} x_e against the recursion
    S2/(14) replayed over the accepted solutions: P_k = Q_k⁻¹, p_0 = x_eᵀ P_0 x_e, and
    p_k = p_{k−1} − (x_eᵀ P_{k−1} x_e − x_eᵀ P_k x_e); a restart is S2 again."""
    P_prev, p0, p = None, 0.0, 0.0
    for rec in records:
        assert rec.accepted is not None and rec.data is not None
        x = rec.x_e
        restarted = P_prev is None or bool(rec.status & Status.RESTARTED)
        if restarted:
            assert rec.data.dissipation is None, rec.k
        else:
            corner = p0 - p + float(x @ P_prev @ x)
            assert rec.data.dissipation == pytest.approx(corner, rel=1e-12, abs=1e-12), rec.k
        P_k = np.linalg.inv(rec.accepted.Q)
        v_k = float(x @ P_k @ x)
        if restarted:
            p0 = p = v_k
        else:
            p = p - (float(x @ P_prev @ x) - v_k)
        # (12e) holds at the accepted point: x_eᵀ Q⁻¹ x_e ≤ corner (with the check's tolerance)
        if not restarted:
            assert v_k <= rec.data.dissipation * (1 + 1e-6) + 1e-9, rec.k
        P_prev = P_k


@pytest.mark.parametrize("name", ["paper_run", "legacy", "joint"])
def test_12e_corner_is_the_recursion_14_replayed(request: pytest.FixtureRequest, name: str) -> None:
    run = request.getfixturevalue(name)
    ctrl = run.objects.controller if hasattr(run, "objects") else run
    replay_dissipation(ctrl.records)


def test_12e_corner_through_restarts() -> None:
    """step_disturbance: (12e) becomes infeasible for every ε and the recursion restarts."""
    ctrl = run_with("step_disturbance", stop=12.0)
    assert any(rec.status & Status.RESTARTED for rec in ctrl.records)
    replay_dissipation(ctrl.records)


def least_r_of(rec: SampleRecord) -> float:
    """The least r among the points of an instant: the least-r problem's optimum."""
    return min(s.r for s in rec.solutions if s.ok)


def check_r_max(ctrl: MovingHorizonHinf) -> int:
    """r_max = r_c(1 + ε) for every accepted point, with r ≤ r_max; ε = 0 unless relaxed.
    Returns the number of relaxed instants."""
    r_c = ctrl.config.r_c
    relaxed = 0
    for rec in ctrl.records:
        assert rec.data.r_max == pytest.approx(r_c * (1.0 + rec.eps), rel=1e-15), rec.k
        assert rec.accepted.r <= rec.data.r_max * (1 + 1e-9) + ctrl.config.check_tol, rec.k
        assert (rec.eps > 0) == bool(rec.status & Status.RELAXED), rec.k
        relaxed += rec.eps > 0
    return relaxed


@pytest.mark.parametrize("name", ["legacy", "least_r_05"])
def test_least_r_policy_eps_from_the_least_feasible_r(request: pytest.FixtureRequest, name: str) -> None:
    """ε = max(m, r*(1 + m)/r_c − 1) with r* the least feasible r, m = eps_margin; and the
    least-r problem is solved first where the last instant was relaxed or x_e left the last
    ellipsoid, so that no instant takes more than two solves."""
    ctrl = request.getfixturevalue(name)
    assert ctrl.config.relaxation == "least_r"
    m, r_c = ctrl.config.eps_margin, ctrl.config.r_c
    assert check_r_max(ctrl) > 0
    prev = None
    for rec in ctrl.records:
        n = len(rec.solutions)
        # least_first, recomputed: the first instant, the last one relaxed, or x_e outside the
        # last ellipsoid x_eᵀ P_{k−1} x_e ≤ r_c
        least_first = prev is None or prev.eps > 0 or float(
            rec.x_e @ np.linalg.solve(prev.accepted.Q, rec.x_e)) > r_c
        if rec.eps > 0:
            r_star = least_r_of(rec)
            assert rec.eps == pytest.approx(max(m, r_star * (1 + m) / r_c - 1), rel=1e-12), rec.k
            assert n == 2 and least_first, rec.k  # the least r, then (31) at r_c(1 + ε)
        else:  # (31) at ε = 0, after the least r where it came first (measured: the method
            # solves each of these itself, so no Clarabel re-solve adds to the count)
            assert n == (2 if least_first else 1), rec.k
        if least_first:
            assert rec.solutions[0].r == pytest.approx(least_r_of(rec), rel=1e-12), rec.k  # least r first
        prev = rec


def test_joint_policy_takes_the_joint_optimum_in_one_solve(joint: MovingHorizonHinf) -> None:
    """ε = max(0, r/r_c − 1) of the joint optimum of q1 r + q2 γ² (r free): one solve at every
    instant of the paper's run (where ε = 0 is likely infeasible the joint problem decides it
    alone, and elsewhere (31) at ε = 0 is valid), r never near the inactive bound, and the
    optimum no worse than (31) with r bounded by the same r_c(1 + ε) solved afresh."""
    ctrl = joint
    r_c, q1, q2 = ctrl.config.r_c, ctrl.config.q1, ctrl.config.q2
    assert check_r_max(ctrl) > 0
    for rec in ctrl.records:
        assert len(rec.solutions) == 1, rec.k
        assert rec.eps == pytest.approx(max(0.0, rec.accepted.r / r_c - 1.0), rel=1e-15, abs=0.0), rec.k
        assert rec.accepted.r < 0.01 * JOINT_R_BOUND * r_c
    for rec in [r for r in ctrl.records if r.eps > 0][:5]:
        bounded = ctrl.lmi.solve(rec.data)  # r ≤ r_c(1 + ε) = the joint r itself
        cost = q1 * rec.accepted.r + q2 * rec.accepted.g
        assert cost <= (q1 * bounded.r + q2 * bounded.g) * (1 + 1e-6), rec.k


def test_ladder_policy_takes_the_first_feasible_rung(ladder: MovingHorizonHinf) -> None:
    """ε is a multiple i·Δ of eps_step, every lower rung was tried and gave no valid point:
    the least feasible r lies between the two rungs, r_c(1 + (i−1)Δ) < r* ≤ r_c(1 + iΔ)."""
    ctrl = ladder
    r_c, step = ctrl.config.r_c, ctrl.config.eps_step
    assert check_r_max(ctrl) > 0
    least = ctrl.lmi  # the least-r problem solved afresh for each relaxed instant
    for rec in ctrl.records:
        i = round(rec.eps / step)
        assert rec.eps == pytest.approx(i * step, rel=1e-15), rec.k
        if i == 0:
            continue
        assert not any(s.ok and s.r <= r_c * (1 + (i - 1) * step) for s in rec.solutions[:-1]), rec.k
        r_star = least.solve(replace(rec.data, r_max=None)).r
        assert r_c * (1 + (i - 1) * step) < r_star * (1 + 1e-7), rec.k
        assert r_star <= r_c * (1 + i * step) * (1 + 1e-7), rec.k


def test_gamma_bar_of_the_policies_on_the_paper_run(
    paper_run: Run, legacy: MovingHorizonHinf, joint: MovingHorizonHinf
) -> None:
    """The measured ordering of docs/control_quality.md: with the least r plus 1e-4, γ jumps
    to > 1 under the disturbance; the default and the joint optimum stay below 0.2 (Fig. 5
    without the jump), and the default is no worse than the joint optimum."""
    def gamma_bar(ctrl: MovingHorizonHinf) -> float:
        return max(math.sqrt(r.accepted.g) for r in ctrl.records)

    default = paper_run.objects.controller
    assert isinstance(default, MovingHorizonHinf)
    assert gamma_bar(legacy) > 1.0
    assert gamma_bar(joint) < 0.2
    assert gamma_bar(default) <= gamma_bar(joint) * (1 + 1e-4)


def test_policies_are_refused_by_name_and_their_parameters_checked() -> None:
    assert RELAXATION_POLICIES == ("least_r", "joint", "ladder")
    with pytest.raises(ValueError, match="relaxation must be one of least_r, joint, ladder, got 'fast'"):
        MHHinfConfig(relaxation="fast")
    with pytest.raises(ValueError, match="ladder_steps must be an integer ≥ 1"):
        MHHinfConfig(ladder_steps=0)
    with pytest.raises(ValueError, match="eps_step must be a positive finite number"):
        MHHinfConfig(eps_step=0.0)


def test_the_policy_is_a_scenario_key_and_an_fmu_parameter(tmp_path) -> None:
    """controller.relaxation in a scenario reaches the config and the FMU's parameters; a
    wrong name is refused at load with one line naming the key, and by the FMU's check."""
    from cosim.scenario.format import ScenarioError
    from cosim.system import controller_parameters
    from fmus.mhhinf import _check_relaxation

    text = (SCENARIOS / "paper_fig4.toml").read_text()
    good = tmp_path / "ladder.toml"
    keys = 'kind = "mh_hinf"\nrelaxation = "ladder"\neps_step = 0.5'
    good.write_text(text.replace('kind = "mh_hinf"', keys))
    scenario = load_scenario(good)
    assert scenario.controller.config.relaxation == "ladder" and scenario.controller.config.eps_step == 0.5
    params = controller_parameters(scenario)
    assert params["relaxation"] == "ladder" and params["eps_step"] == 0.5 and params["ladder_steps"] == 100
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('kind = "mh_hinf"', 'kind = "mh_hinf"\nrelaxation = "fast"'))
    with pytest.raises(ScenarioError, match=r"controller\.relaxation: expected one of 'least_r', 'joint', "
                                            r"'ladder', got the string 'fast'"):
        load_scenario(bad)
    assert _check_relaxation("joint") is None
    assert _check_relaxation("Joint") == "expected one of least_r, joint, ladder, got 'Joint'"


@pytest.mark.parametrize("r_c", [1.0, 2.0])
@pytest.mark.parametrize("policy", ["least_r", "joint"])
def test_least_first_is_only_a_shortcut(policy: str, r_c: float) -> None:
    """At the paper's start (ε = 0 infeasible), with and without (12e): solving (31) at ε = 0
    first (least_first False) reaches the same decision as the shortcut, the same ε and point,
    with the failed ε = 0 solves in front; at r_c = 2 as well, where ε = r*(1 + m)/r_c − 1
    (least_r) or r/r_c − 1 (joint) differs from the formula with r_c in the wrong place."""
    from fmu_controller.linearisation import state_matrix
    from plant_models import RobotParameters
    from references.flat import EightReference

    ctrl = MovingHorizonHinf(MHHinfConfig(relaxation=policy, eps_margin=0.05, r_c=r_c), EightReference(
        RobotParameters()), RobotParameters())
    xi_d, _, u_max = ctrl._interval(0.0)
    x_e = np.array([0.0, -1.0, np.pi / 10, 0.6, 0.4])
    A = state_matrix(xi_d)
    for dissipation in (None, 50.0):
        short = ctrl._solve(A, x_e, u_max, dissipation, True)
        full = ctrl._solve(A, x_e, u_max, dissipation, False)
        assert short[0] is not None and full[0] is not None
        assert full[2] == pytest.approx(short[2], rel=1e-9) and short[2] > 0
        assert full[1].r_max == pytest.approx(r_c * (1 + full[2]), rel=1e-15)
        assert full[1].dissipation == dissipation and short[1].dissipation == dissipation
        assert full[0].r == pytest.approx(short[0].r, rel=1e-7)
        assert len(full[3]) > len(short[3]) and all(isinstance(x, LMISolution) for x in full[3])
        at_zero = LMIData(A, x_e, u_max, dissipation, r_c)  # the first try, ε = 0: no valid point
        assert not full[3][0].ok or ctrl.lmi.check_solution(at_zero, full[3][0]) != []
        r_star = ctrl.lmi.solve(LMIData(A, x_e, u_max, dissipation, None)).r
        if policy == "least_r":
            assert short[2] == pytest.approx(max(0.05, r_star * 1.05 / r_c - 1), rel=1e-9)
        else:
            assert short[2] == pytest.approx(short[0].r / r_c - 1, rel=1e-12)
            assert short[0].r >= r_star * (1 - 1e-7)
