"""Section IV on the direct engine: what the paper's experiment must show."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.results.metrics import tracking_errors
from fmu_controller.base import Status
from fmu_controller.mh_hinf import MovingHorizonHinf
from tests.conftest import SCENARIOS, Run, run_file

TAU_MAX = 4.0


def torques(run: Run, which: str = "controller.tau") -> np.ndarray:
    """(n, 2) torques: ``controller.tau`` commanded, ``plant.tau`` + ``_applied`` applied."""
    suffix = "_applied" if which == "plant.tau" else ""
    return np.column_stack([run.columns[f"{which}{j}{suffix}"] for j in (1, 2)])


def sampled(run: Run, name: str) -> np.ndarray:
    """A column at the sampling instants k·Ts only."""
    t = run.columns["time"]
    Ts = run.scenario.controller.config.Ts
    return run.columns[name][np.abs(t - Ts * np.round(t / Ts)) < 1e-9]


def test_commanded_torque_never_exceeds_the_limit(paper_run: Run) -> None:
    tau = torques(paper_run)
    assert np.all(np.isfinite(tau))
    assert np.abs(tau).max() <= TAU_MAX
    assert np.array_equal(torques(paper_run, "plant.tau"), tau)  # the robot's saturation never has to act


def test_converges_is_pushed_off_by_the_disturbance_and_converges_again(paper_run: Run) -> None:
    e_p, _ = tracking_errors(paper_run.columns)
    assert e_p[0] > 0.99  # ξ_e(0) has y_e = −1 m
    assert e_p[paper_run.window(12.0, 15.0)].max() < 0.01  # converged before the disturbance
    assert e_p[paper_run.window(15.0, 25.0)].max() > 0.2  # the disturbance pushes it off
    settled = e_p[paper_run.window(25.0, 50.0)]
    assert np.sqrt(np.mean(settled**2)) < 0.01  # RMS under 1 cm over 25–50 s
    assert e_p[paper_run.window(45.0, 50.0)].max() < 0.005


def test_gamma_rises_with_the_disturbance_and_falls_back(paper_run: Run) -> None:
    """Remark 3.2: the controller relaxes the performance level when it must, and restores it.

    With the joint optimum (the default policy) γ rises smoothly to 0.174 at t = 17.8 s from a
    mean of 0.064 before the disturbance (2.7×), without the jump to 1.63 that the least r
    plus 1e-4 gave (tests/test_policy.py has that one), and falls back to 0.063."""
    gamma = paper_run.columns["controller.gamma"]
    before = gamma[paper_run.window(10.0, 15.0)].mean()
    during = gamma[paper_run.window(16.0, 20.0)].max()
    after = gamma[paper_run.window(30.0, 50.0)].mean()
    assert np.all(np.isfinite(gamma)) and np.all(gamma > 0)
    assert during > 2 * before
    assert during < 0.2  # Fig. 5 without the jump: γ̄ of the joint optimum, 0.1773 (at t = 0)
    assert after < 1.5 * before


def test_relaxation_happens_at_the_start_and_under_the_disturbance(paper_run: Run) -> None:
    status = sampled(paper_run, "controller.status").astype(int)
    t = sampled(paper_run, "time")
    eps = sampled(paper_run, "controller.eps")
    relaxed = (status & Status.RELAXED) > 0
    assert relaxed[0] and eps[0] > 0  # the paper's initial error is outside the ellipsoid r ≤ r_c
    assert np.all(eps[relaxed] > 0) and np.all(eps[~relaxed] == 0)
    assert set(np.round(t[relaxed])) <= set(range(0, 3)) | set(range(15, 22))
    assert not np.any(status & Status.SOLVER_FAILED)


def test_every_solution_used_satisfies_the_lmis_by_eigenvalues(paper_run: Run) -> None:
    """Rebuild every inequality of (31) from the recorded solution and check its eigenvalues."""
    ctrl = paper_run.objects.controller
    assert isinstance(ctrl, MovingHorizonHinf)
    model, r_c = ctrl.lmi.model, ctrl.config.r_c
    B1, B2, C = model.B1, model.B2, model.C
    accepted = [rec for rec in ctrl.records if rec.accepted is not None]
    assert len(accepted) == len(ctrl.records) == 251
    for rec in accepted:
        sol, data = rec.accepted, rec.data
        Q, Y, g, r = sol.Q, sol.Y, sol.g, sol.r
        x = data.x_e.reshape(5, 1)
        m11 = data.A @ Q + Q @ data.A.T + B2 @ Y + Y.T @ B2.T
        hinf = np.block([[m11, B1, Q @ C.T], [B1.T, -g * np.eye(2), np.zeros((2, 5))],
                         [C @ Q, np.zeros((5, 2)), -np.eye(5)]])
        assert np.linalg.eigvalsh(hinf).max() < 0  # (12b)
        assert np.linalg.eigvalsh(Q).min() > 0
        assert np.linalg.eigvalsh(np.block([[np.array([[r]]), x.T], [x, Q]])).min() > -1e-7  # (31a)
        assert r <= r_c * (1 + rec.eps) + 1e-7
        for j in range(2):
            row = Y[j : j + 1]
            m = np.block([[np.array([[data.u_max[j] ** 2 / r_c]]), row], [row.T, Q]])
            assert np.linalg.eigvalsh(m).min() > -1e-7 * (1 + np.abs(m).max())  # (12d)
        if rec.k > 0:
            m = np.block([[np.array([[data.dissipation]]), x.T], [x, Q]])
            assert np.linalg.eigvalsh(m).min() > -1e-7 * (1 + np.abs(m).max())  # (12e)


def test_check_32_failures_are_clipped_and_reported(paper_run: Run) -> None:
    status = paper_run.columns["controller.status"].astype(int)
    failed = (status & Status.CHECK_FAILED) > 0
    limited = (status & Status.LIMITED) > 0
    assert failed[0]  # the notes: with the paper's own initial error, (32) fails at t = 0
    tau = np.abs(torques(paper_run))
    assert np.all(tau[limited].max(axis=1) == TAU_MAX)  # clipped rows sit exactly on the limit
    assert np.all(tau[~limited].max(axis=1) <= TAU_MAX)


def test_lyapunov_ratio_exceeds_one_only_where_the_problem_was_relaxed(paper_run: Run) -> None:
    """Fig. 5: ξ_eᵀ P_k ξ_e / r_c > 1 shows where (12) alone was infeasible."""
    ratio = sampled(paper_run, "controller.lyapunov_ratio")
    relaxed = (sampled(paper_run, "controller.status").astype(int) & Status.RELAXED) > 0
    assert ratio[0] > 1
    assert np.all(ratio[~relaxed] <= 1 + 1e-6)


@pytest.mark.slow
def test_comparison_controller_runs_to_the_end_and_converges(dfl_run: Run) -> None:
    cols = dfl_run.columns
    assert cols["time"][-1] == 50.0 and len(cols["time"]) == 5001
    assert np.all(np.isfinite(torques(dfl_run)))
    e_p, _ = tracking_errors(cols)
    assert e_p[dfl_run.window(15.0, 25.0)].max() > 0.2  # disturbed like the MH-H∞ run
    assert np.sqrt(np.mean(e_p[dfl_run.window(40.0, 50.0)] ** 2)) < 0.01
    guard = (cols["controller.status"].astype(int) & Status.LOW_SPEED_GUARD) > 0
    assert guard[dfl_run.window(9.0, 13.0)].any()  # the slow tip of the first lobe


@pytest.mark.slow  # with the comparison above: the three DFL runs (dfl_run) are only for these
def test_gain_set_c_exceeds_the_limit_where_mh_hinf_does_not(paper_run: Run, dfl_run: Run) -> None:
    """The measured comparison (not the paper's claim, which names A and B): see the README."""
    peak = np.abs(torques(dfl_run)).max()
    if dfl_run.scenario.controller.config.k_p == 4.0:  # set C
        assert peak > TAU_MAX
    else:
        assert peak < TAU_MAX


def test_infeasible_dissipation_constraint_restarts_instead_of_freezing_the_gain() -> None:
    """step_disturbance.toml: (12e) has no solution for any ε under the step; the controller
    restarts the recursion (14) without it rather than keeping a stale gain."""
    run = run_file(SCENARIOS / "step_disturbance.toml")
    status = sampled(run, "controller.status").astype(int)
    t = sampled(run, "time")
    restarted = (status & Status.RESTARTED) > 0
    assert restarted.any() and not np.any(status & Status.SOLVER_FAILED)
    assert t[restarted].min() >= 5.0  # only once the step disturbance has acted
    assert np.abs(torques(run)).max() <= TAU_MAX
    e_p, _ = tracking_errors(run.columns)
    assert e_p[run.window(15.0, 20.0)].max() < 0.05  # and it still tracks afterwards
