"""Theorem 1's dissipation inequality on a run (cosim.results.metrics.theorem1_metrics): the
integrals on data whose values are known in closed form, and the inequality recomputed from
the paper's run independently of the metric's code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.results.metrics import PAPER_C, compute_metrics, theorem1_metrics
from cosim.run import scenario_metrics
from fmu_controller.mh_hinf import MovingHorizonHinf
from tests.conftest import Run


def columns(t: np.ndarray, ex: np.ndarray, w1: np.ndarray, gamma: np.ndarray, ratio: np.ndarray) -> dict:
    """A run with the robot off the reference by ex [m] in x only, disturbance w1 [N]."""
    n = t.size
    zero = np.zeros(n)
    cols = {"time": t, "plant.w1": w1, "plant.w2": zero, "controller.gamma": gamma,
            "controller.lyapunov_ratio": ratio}
    for a in ("x", "y", "phi", "v", "omega"):
        cols[f"plant.{a}"] = ex if a == "x" else zero.copy()
        cols[f"reference.{a}_d"] = zero.copy()
    return cols


def test_energies_margins_and_gain_in_closed_form() -> None:
    """x_e = (0.1, 0, …): ‖z_e‖² = (2·0.1)² = 0.04 for 10 s, Z = 0.4; w1 = 3 N held over
    [2, 4) s: W = 18 N²s; V(t_0) = r_c · ratio(t_0) = 2 · 0.25 = 0.5; γ = 0.1 throughout."""
    t = np.linspace(0.0, 10.0, 1001)
    w1 = np.where((t >= 2.0 - 1e-9) & (t < 4.0 - 1e-9), 3.0, 0.0)
    cols = columns(t, np.full(t.size, 0.1), w1, np.full(t.size, 0.1), np.full(t.size, 0.25))
    th = theorem1_metrics(cols, PAPER_C, r_c=2.0, Ts=0.5)
    assert th["z_energy"] == pytest.approx(0.4, rel=1e-12)
    assert th["w_energy"] == pytest.approx(18.0, rel=1e-12)
    assert th["V0"] == pytest.approx(0.5)
    assert th["gamma_bar"] == pytest.approx(0.1)
    # (30): Z(t) = 0.04 t ≤ 0.5 + 0.01 W(t); the least slack is at t = 10: 0.5 + 0.18 − 0.4
    assert th["margin_30"] == pytest.approx(0.28, rel=1e-9) and th["holds_30"] is True
    # the gain from the onset at t = 2 s: sqrt(0.04 · 8 / 18)
    assert th["gain"] == pytest.approx(math.sqrt(0.32 / 18.0), rel=1e-9)
    # least γ̄ for (30): max over t of sqrt((Z − V0)⁺ / W), at t = 10: sqrt(−0.1⁻ …) → 0: Z ≤ V0
    # until t = 12.5 s, beyond the run
    assert th["gain_needed_30"] == pytest.approx(0.0, abs=1e-12)
    # (25) at t_k = 0.5 k with V(t) = 0.5 constant: 0 ≤ ∫ γ² ‖w‖² − ‖z‖², worst at t = 10:
    # 0.18 − 0.4; at t = 0.5 it is −0.02 (before any w), so it fails from the first instant
    assert th["margin_25"] == pytest.approx(0.18 - 0.4, rel=1e-9) and th["holds_25"] is False
    # without a sampling period there is no row where the held output is V(t): no verdict
    assert theorem1_metrics(cols, PAPER_C, r_c=2.0)["holds_25"] is None


def test_inequality_that_fails_and_the_gamma_it_would_need() -> None:
    """V(t_0) = 0.1, Z(10) = 0.4 with W = 18: (30) needs γ̄² ≥ (0.4 − 0.1)/18 at t = 10, and
    fails before the disturbance, where Z(t) > V(t_0) with W = 0 (no γ̄ helps there)."""
    t = np.linspace(0.0, 10.0, 1001)
    w1 = np.where(t < 2.0 - 1e-9, 3.0, 0.0)  # acting first: W = 18 from t = 2 s on
    cols = columns(t, np.full(t.size, 0.1), w1, np.full(t.size, 0.1), np.full(t.size, 0.05))
    th = theorem1_metrics(cols, PAPER_C, r_c=2.0)
    assert th["holds_30"] is False
    assert th["margin_30"] == pytest.approx(0.1 + 0.01 * 18.0 - 0.4, rel=1e-9)
    assert th["gain_needed_30"] == pytest.approx(math.sqrt(0.3 / 18.0), rel=1e-9)
    cols["plant.w1"] = np.zeros(t.size)  # no disturbance: Z > V0 cannot be helped by any γ̄
    th = theorem1_metrics(cols, PAPER_C, r_c=2.0)
    assert th["gain_needed_30"] is None and th["gain"] is None and th["holds_30"] is False


def test_without_a_storage_function_only_energies_and_gain() -> None:
    """A DFL run (r_c None): the energies and the measured gain, no V and no verdict; the
    weights are the C of the run (here 2× the paper's: 4× the energy)."""
    t = np.linspace(0.0, 10.0, 1001)
    w1 = np.where(t >= 5.0 - 1e-9, 1.0, 0.0)
    nan = np.full(t.size, np.nan)
    cols = columns(t, np.full(t.size, 0.1), w1, nan, nan)
    th = theorem1_metrics(cols, [2 * c for c in PAPER_C], None)
    assert th["z_energy"] == pytest.approx(4 * 0.4, rel=1e-12)
    assert th["holds_30"] is None and th["V0"] is None
    zeros = {k: np.zeros(t.size) for k in ("controller.status", "controller.tau1", "controller.tau2",
                                           "plant.tau1_applied", "plant.tau2_applied")}
    m = compute_metrics(cols | zeros | {"controller.solve_time": nan}, [], 4.0, None)
    assert m["theorem1"]["z_energy"] == pytest.approx(0.4, rel=1e-12)  # the paper's C by default


def test_paper_run_inequality_30_recomputed_from_the_records(paper_run: Run) -> None:
    """(30) on the paper's run from the controller's records and the robot's rows, without the
    metric's code: V(t_0) = x_e(t_0)ᵀ P_0 x_e(t_0) from the first accepted Q, γ̄ the largest
    level accepted, the energies by the rectangle rule (w is held; z_e sampled every 10 ms).
    The metric must agree, and the inequality hold with the margin it reports."""
    ctrl = paper_run.objects.controller
    assert isinstance(ctrl, MovingHorizonHinf)
    first = ctrl.records[0]
    V0 = float(first.x_e @ np.linalg.inv(first.accepted.Q) @ first.x_e)
    gamma_bar = max(math.sqrt(r.accepted.g) for r in ctrl.records if r.accepted is not None)
    c = paper_run.columns
    t = c["time"]
    dt = np.diff(t)
    e = np.column_stack([c[f"plant.{a}"] - c[f"reference.{a}_d"] for a in ("x", "y", "phi", "v", "omega")])
    e[:, 2] = (e[:, 2] + np.pi) % (2 * np.pi) - np.pi
    z2 = np.sum((e * np.array(ctrl.config.c_weights)) ** 2, axis=1)
    w2 = c["plant.w1"] ** 2 + c["plant.w2"] ** 2
    Z = np.concatenate([[0.0], np.cumsum(z2[:-1] * dt)])
    W = np.concatenate([[0.0], np.cumsum(w2[:-1] * dt)])
    slack = V0 + gamma_bar**2 * W - Z
    th = scenario_metrics(paper_run.scenario, c, paper_run.stats, "python")["theorem1"]
    assert th["V0"] == pytest.approx(V0, rel=1e-9)
    assert th["gamma_bar"] == pytest.approx(gamma_bar, rel=1e-12)
    assert th["w_energy"] == pytest.approx(W[-1], rel=1e-12)
    assert th["z_energy"] == pytest.approx(Z[-1], rel=2e-3)  # trapezoid against rectangles
    assert th["margin_30"] == pytest.approx(slack.min(), abs=2e-3 * Z[-1])
    assert slack.min() > 0 and th["holds_30"] is True
    # the measured gain is below the guaranteed level γ̄ (Theorem 2 (iii)), and far below it
    assert th["gain"] < gamma_bar / 2
