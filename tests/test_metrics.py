"""Tests of cosim.results.metrics on synthetic columns with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cosim.results.metrics import compute_metrics, format_summary
from cosim.results.writer import COLUMNS
from fmu_controller.base import Status

WINDOWS = [("whole", 0.0, 10.0), ("early", 0.0, 2.0), ("late", 5.0, 10.0)]
N = 1001  # t = 0, 0.01, …, 10 s


def _columns() -> dict[str, np.ndarray]:
    """A run that tracks a circle exactly, with NaN gamma and zero everything else."""
    t = np.arange(N) * 0.01
    cols = {name: np.zeros(N) for name in COLUMNS}
    cols["time"] = t
    cols["reference.x_d"] = np.cos(t)
    cols["reference.y_d"] = np.sin(t)
    cols["reference.phi_d"] = t + np.pi / 2  # grows past π: errors must be wrapped
    for a in ("x", "y", "phi"):
        cols[f"plant.{a}"] = cols[f"reference.{a}_d"].copy()
    cols["controller.gamma"] = np.full(N, np.nan)
    cols["controller.lyapunov_ratio"] = np.full(N, np.nan)
    cols["controller.status"] = np.zeros(N, dtype=np.int64)
    return cols


def test_constant_x_offset_gives_that_error_in_every_window() -> None:
    cols = _columns()
    cols["plant.x"] = cols["plant.x"] + 0.1
    m = compute_metrics(cols, WINDOWS, tau_max=4.0, Ts=0.2)
    for name, start, stop in WINDOWS:
        w = m["windows"][name]
        assert w["rms_position_error"] == pytest.approx(0.1, rel=1e-12)
        assert w["max_position_error"] == pytest.approx(0.1, rel=1e-12)
        assert w["rms_heading_error"] == pytest.approx(0.0, abs=1e-12)
        assert w["rows"] == round((stop - start) / 0.01) + 1  # both ends included


def test_errors_combine_x_and_y_and_are_windowed() -> None:
    cols = _columns()
    late = cols["time"] >= 5.0 - 1e-9
    cols["plant.x"] = cols["plant.x"] + np.where(late, 0.3, 0.0)
    cols["plant.y"] = cols["plant.y"] + np.where(late, 0.4, 0.0)
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["windows"]["late"]["rms_position_error"] == pytest.approx(0.5)
    assert m["windows"]["early"]["max_position_error"] == pytest.approx(0.0, abs=1e-12)
    n_late = int(late.sum())
    assert m["windows"]["whole"]["rms_position_error"] == pytest.approx(0.5 * math.sqrt(n_late / N))


def test_heading_error_is_wrapped() -> None:
    cols = _columns()
    cols["plant.phi"] = cols["reference.phi_d"] + 2 * np.pi + 0.05  # the same heading, plus 0.05 rad
    cols["plant.phi"][:100] -= 4 * np.pi
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    for name, _, _ in WINDOWS:
        assert m["windows"][name]["rms_heading_error"] == pytest.approx(0.05, rel=1e-9)


def test_status_counts_at_sampling_instants_and_per_row() -> None:
    cols = _columns()
    s = cols["controller.status"]
    s[0:40] |= Status.RELAXED  # samples at rows 0 and 20: 2 sampling instants
    s[100:105] |= Status.CHECK_FAILED  # sample at row 100: 1
    s[201:219] |= Status.SOLVER_FAILED  # strictly between samples 200 and 220: 0
    s[300:310] |= Status.LIMITED  # 10 rows
    s[305:312] |= Status.LOW_SPEED_GUARD  # 7 rows
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["sampling_instants"] == 51
    assert (m["steps_relaxed"], m["steps_check_failed"], m["steps_solver_failed"]) == (2, 1, 0)
    assert (m["rows_limited"], m["rows_low_speed_guard"]) == (10, 7)

    # read back from CSV the status is int64, but a float column of integers works too
    cols["controller.status"] = s.astype(float)
    assert compute_metrics(cols, WINDOWS, 4.0, 0.2)["steps_relaxed"] == 2
    cols["controller.status"][3] = 0.5
    with pytest.raises(ValueError, match="integers"):
        compute_metrics(cols, WINDOWS, 4.0, 0.2)


def test_without_sampling_period_the_per_sample_counts_are_null() -> None:
    cols = _columns()
    cols["controller.status"][:50] = Status.LOW_SPEED_GUARD
    m = compute_metrics(cols, WINDOWS, 4.0, None)
    assert m["sampling_instants"] is None and m["steps_relaxed"] is None
    assert m["rows_low_speed_guard"] == 50


def test_torque_peaks_and_limit() -> None:
    cols = _columns()
    cols["controller.tau1"][10] = -3.9
    cols["controller.tau2"][20] = 2.0
    cols["plant.tau2_applied"][30] = -3.5
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["peak_tau_commanded"] == 3.9 and m["peak_tau_applied"] == 3.5
    assert m["torque_limit"] == 4.0 and m["limit_held"] is True

    cols["controller.tau2"][20] = -4.5
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["peak_tau_commanded"] == 4.5 and m["limit_held"] is False

    cols["controller.tau2"][20] = 4.0 + 1e-12  # round-off at the limit still holds
    assert compute_metrics(cols, WINDOWS, 4.0, 0.2)["limit_held"] is True
    cols["controller.tau2"][20] = math.nan  # an undefined torque is not a held limit
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["limit_held"] is False and m["peak_tau_commanded"] is None


def test_gamma_all_nan_is_null() -> None:
    m = compute_metrics(_columns(), WINDOWS, 4.0, 0.2)
    assert m["gamma"] == {"min": None, "max": None}
    assert m["lyapunov_ratio_max"] is None
    for name, _, _ in WINDOWS:
        assert m["windows"][name]["gamma"] == {"min": None, "max": None, "mean": None}
    json.dumps(m, allow_nan=False)  # strict JSON


def test_gamma_partly_nan_uses_finite_values_per_window() -> None:
    cols = _columns()
    t = cols["time"]
    late = t >= 5.0 - 1e-9
    cols["controller.gamma"][late] = np.linspace(2.0, 4.0, int(late.sum()))
    cols["controller.lyapunov_ratio"][late] = 0.7
    cols["controller.lyapunov_ratio"][-1] = 0.9
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    assert m["windows"]["early"]["gamma"]["max"] is None
    assert m["windows"]["late"]["gamma"] == pytest.approx({"min": 2.0, "max": 4.0, "mean": 3.0})
    assert m["gamma"] == pytest.approx({"min": 2.0, "max": 4.0})
    assert m["lyapunov_ratio_max"] == 0.9


def test_solve_time_statistics() -> None:
    cols = _columns()
    assert compute_metrics(cols, WINDOWS, 4.0, 0.2)["solve_time"] is None
    cols["controller.solve_time"][::20] = np.arange(1, 52) * 0.001  # 51 solves, 1…51 ms
    st = compute_metrics(cols, WINDOWS, 4.0, 0.2)["solve_time"]
    assert st["median"] == pytest.approx(0.026)
    assert st["max"] == pytest.approx(0.051)
    assert st["total"] == pytest.approx(0.001 * 51 * 52 / 2)
    assert st["p95"] == pytest.approx(0.0485)


def test_empty_window_and_bad_arguments() -> None:
    cols = _columns()
    m = compute_metrics(cols, [("after", 20.0, 30.0)], 4.0, 0.2)
    assert m["windows"]["after"]["rows"] == 0 and m["windows"]["after"]["rms_position_error"] is None
    with pytest.raises(ValueError, match="distinct"):
        compute_metrics(cols, [("a", 0, 1), ("a", 1, 2)], 4.0, 0.2)
    with pytest.raises(ValueError, match="Ts"):
        compute_metrics(cols, WINDOWS, 4.0, 0.0)
    del cols["reference.x_d"]
    with pytest.raises(KeyError, match=r"reference\.x_d"):
        compute_metrics(cols, WINDOWS, 4.0, 0.2)


def test_summary_shows_the_figures() -> None:
    cols = _columns()
    cols["plant.x"] = cols["plant.x"] + 0.1
    cols["controller.tau1"][5] = 4.5
    m = compute_metrics(cols, WINDOWS, 4.0, 0.2)
    m["engine"] = "python"
    m["wall_time"] = 12.5
    text = format_summary(m)
    lines = text.splitlines()
    early = next(line for line in lines if line.startswith("early"))
    assert early.split()[1:3] == ["0.1", "0.1"] and early.split()[-1] == "-"
    assert any("limit held" in line and line.rstrip().endswith("NO") for line in lines)
    assert any(line.startswith("engine") and "python" in line for line in lines)
    assert any(line.startswith("wall_time") and "12.5" in line for line in lines)


def test_held_solve_time_is_counted_once_per_sampling_instant() -> None:
    """A controller's solve_time output is held between instants; metrics must not count it 20 times."""
    cols = _columns()
    cols["controller.solve_time"] = np.repeat(np.arange(1, 52) * 0.001, 20)[:N]
    st = compute_metrics(cols, WINDOWS, 4.0, 0.2)["solve_time"]
    assert st["total"] == pytest.approx(0.001 * 51 * 52 / 2)
    assert st["median"] == pytest.approx(0.026)
