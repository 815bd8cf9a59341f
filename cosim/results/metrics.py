"""Figures of merit of one run, computed from its recorded columns (see cosim.results.writer.COLUMNS).

Tracking errors use the true plant state against the controller's reference output:
e_p(t) = sqrt((x − x_d)² + (y − y_d)²) [m] and φ_e(t) = wrap(φ − φ_d) ∈ (−π, π] [rad].
Every value is JSON-ready: NaN, or a statistic over no data, is written as None.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from fmu_controller.base import Status
from references.flat import wrap_angle

TIME_TOL = 1e-9
"""Tolerance [s] for window edges and for matching sampling instants t = k·Ts."""

LIMIT_TOL = 1e-9
"""Tolerance [N·m] of the torque-limit check."""

PAPER_C = (2.0, 2.0, 0.7, 0.5, 0.5)
"""diag(C) of the performance output z_e = C x_e of Section IV, for runs whose controller has
none of its own (DFL), so that its gain is measured with the MH-H∞ controller's output."""


def _col(columns: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    if name not in columns:
        raise KeyError(f"metrics need the column {name!r}")
    return np.asarray(columns[name], dtype=float)


def _num(value: float) -> float | None:
    """A finite float, or None."""
    f = float(value)
    return f if math.isfinite(f) else None


def _finite_stats(values: np.ndarray) -> dict[str, float | None]:
    """min/max/mean over the finite entries of ``values`` ((n,) array); None where there are none."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"min": None, "max": None, "mean": None}
    return {"min": float(finite.min()), "max": float(finite.max()), "mean": float(finite.mean())}


def _peak(a: np.ndarray, b: np.ndarray) -> float:
    """max(|a|, |b|) over all rows; NaN if any entry is NaN, 0 for no rows."""
    if a.size == 0:
        return 0.0
    return float(np.maximum(np.max(np.abs(a)), np.max(np.abs(b))))


def state_errors(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """ξ − ξ_d of the robot against the reference at every row, (n, 5), φ_e wrapped to (−π, π]."""
    names = ("x", "y", "phi", "v", "omega")
    e = np.column_stack([_col(columns, f"plant.{a}") - _col(columns, f"reference.{a}_d") for a in names])
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def tracking_errors(columns: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Position error e_p [m] and wrapped heading error φ_e [rad], each an (n,) array."""
    e = state_errors(columns)
    return np.hypot(e[:, 0], e[:, 1]), e[:, 2]


def _status_bits(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    if "controller.status" not in columns:
        raise KeyError("metrics need the column 'controller.status'")
    raw = np.asarray(columns["controller.status"])
    if raw.dtype.kind == "f" and not np.all(np.isfinite(raw) & (raw == np.round(raw))):
        raise ValueError("controller.status must hold integers")
    return raw.astype(np.int64)


def _window_metrics(
    t: np.ndarray, e_p: np.ndarray, e_phi: np.ndarray, gamma: np.ndarray, start: float, stop: float
) -> dict[str, object]:
    mask = (t >= start - TIME_TOL) & (t <= stop + TIME_TOL)
    n = int(mask.sum())
    out: dict[str, object] = {"start": _num(start), "stop": _num(stop), "rows": n}
    if n == 0:
        out.update(rms_position_error=None, max_position_error=None, rms_heading_error=None)
    else:
        out["rms_position_error"] = _num(np.sqrt(np.mean(e_p[mask] ** 2)))
        out["max_position_error"] = _num(np.max(e_p[mask]))
        out["rms_heading_error"] = _num(np.sqrt(np.mean(e_phi[mask] ** 2)))
    out["gamma"] = _finite_stats(gamma[mask])
    return out


def _running_integral(t: np.ndarray, f: np.ndarray, held: bool) -> np.ndarray:
    """∫_{t_0}^{t_n} f ds at every row, (n,): by the trapezoidal rule, or, for a ``held`` input
    (constant over [t_n, t_n+1) as the master holds it), exactly as Σ f(t_i)(t_i+1 − t_i)."""
    dt = np.diff(t)
    parts = f[:-1] * dt if held else 0.5 * (f[:-1] + f[1:]) * dt
    return np.concatenate([[0.0], np.cumsum(parts)])


def theorem1_metrics(
    columns: Mapping[str, np.ndarray], c_weights: Sequence[float], r_c: float | None, Ts: float | None = None
) -> dict[str, object]:
    """Theorem 1's dissipation inequality measured on a run.

    With z_e = C x_e (C = diag(c_weights), x_e the true error of :func:`state_errors`), w the
    robot's disturbance inputs (plant.w1 [N], plant.w2 [N·m]) and, for the MH-H∞ controller
    (``r_c`` given), V(t_0) = x_e(t_0)ᵀ P_0 x_e(t_0) = r_c · lyapunov_ratio(t_0), γ(t) the
    recorded level and γ̄ = max γ(t):

        (30)  Z(t) = ∫_{t_0}^t ‖z_e‖² ds  ≤  V(t_0) + γ̄² W(t),   W(t) = ∫_{t_0}^t ‖w‖² ds
        (25)  V(t, x_e(t)) − V(t_0) ≤ ∫_{t_0}^t γ(s)² ‖w‖² − ‖z_e‖² ds,  V(t) = r_c · lyapunov_ratio(t)

    (30) at every row t, (25) at the sampling instants t_k = k·Ts, k ≥ 1 (``Ts`` given), the
    only rows where the controller's output lyapunov_ratio is V(t_k) = x_e(t_k)ᵀ P_k x_e(t_k)
    (from its measurement; it is held in between, where it is not V(t)). ``margin_30`` /
    ``margin_25`` are the least (right − left) [same unit as Z]; ``holds_30`` / ``holds_25``
    say whether it is ≥ 0.
    ``gain`` is the measured gain from w to z_e, sqrt(∫_{t_w}^T ‖z_e‖² / ∫ ‖w‖²) from the first
    row t_w where w ≠ 0 (any controller; None without disturbance); ``gain_needed_30`` the
    least γ̄ with which (30) would hold at every row, max_t sqrt((Z(t) − V(t_0))⁺ / W(t)).
    Integrals: z_e by the trapezoidal rule, w (held over each base step) exactly.
    """
    t = _col(columns, "time")
    C = np.asarray(c_weights, dtype=float)
    z2 = np.sum((state_errors(columns) * C) ** 2, axis=1)
    w2 = _col(columns, "plant.w1") ** 2 + _col(columns, "plant.w2") ** 2
    Z = _running_integral(t, z2, held=False)
    W = _running_integral(t, w2, held=True)
    out: dict[str, object] = {"z_energy": _num(Z[-1]), "w_energy": _num(W[-1])}
    acting = np.flatnonzero(w2 > 0)
    out["gain"] = _num(math.sqrt((Z[-1] - Z[acting[0]]) / W[-1])) if acting.size and W[-1] > 0 else None
    gamma = _col(columns, "controller.gamma")
    ratio = _col(columns, "controller.lyapunov_ratio")
    finite_gamma = gamma[np.isfinite(gamma)]
    if r_c is None or not np.isfinite(ratio[0]) or finite_gamma.size == 0:
        out.update(V0=None, gamma_bar=None, margin_30=None, holds_30=None, gain_needed_30=None,
                   margin_25=None, holds_25=None)
        return out
    V0 = float(r_c * ratio[0])
    gamma_bar = float(finite_gamma.max())
    slack30 = V0 + gamma_bar**2 * W - Z
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = np.where(W > 0, np.sqrt(np.maximum(Z - V0, 0.0) / W), 0.0)
    # (25): γ(s) held as recorded (a NaN level before the first solution counts as γ̄)
    g_held = np.where(np.isfinite(gamma), gamma, gamma_bar)
    GW = _running_integral(t, g_held**2 * w2, held=True)
    V = r_c * ratio
    at_instant = np.zeros(t.size, dtype=bool)
    if Ts is not None:
        at_instant = (np.abs(t - Ts * np.round(t / Ts)) <= TIME_TOL) & (t > t[0] + TIME_TOL)
    slack25 = (V0 - V + GW - Z)[at_instant & np.isfinite(V)]
    # the rows where (30) cannot hold for any γ̄: Z(t) > V0 while W(t) = 0
    unreachable = bool(np.any((W <= 0) & (Z > V0)))
    out.update(
        V0=V0,
        gamma_bar=gamma_bar,
        margin_30=_num(slack30.min()),
        holds_30=bool(slack30.min() >= 0.0),
        gain_needed_30=None if unreachable else _num(needed.max()),
        margin_25=_num(slack25.min()) if slack25.size else None,
        holds_25=bool(slack25.min() >= 0.0) if slack25.size else None,
    )
    return out


def _solve_time_metrics(solve_time: np.ndarray) -> dict[str, float] | None:
    s = solve_time[np.isfinite(solve_time) & (solve_time > 0)]
    if s.size == 0:
        return None
    return {
        "median": float(np.median(s)),
        "p95": float(np.percentile(s, 95)),
        "max": float(s.max()),
        "total": float(s.sum()),
    }


def compute_metrics(
    columns: Mapping[str, np.ndarray],
    windows: Sequence[tuple[str, float, float]],
    tau_max: float,
    Ts: float | None,
    c_weights: Sequence[float] = PAPER_C,
    r_c: float | None = None,
) -> dict[str, object]:
    """Figures of merit of one run.

    Args:
        columns: recorded columns, {name: (n,) array}, as from cosim.results.writer.read_results.
        windows: (name, start, stop) time windows [s], both ends included (±1e-9 s).
        tau_max: the actuator limit [N·m].
        Ts: the controller's sampling period [s]; None for a controller without one (the
            per-sample status counts are then None).
        c_weights: diag(C) of z_e = C x_e for ``theorem1`` (the MH-H∞ controller's own).
        r_c: the MH-H∞ controller's r_c (V(t_0) = r_c · lyapunov_ratio(t_0)); None for a
            controller without a storage function (``theorem1`` then has the energies and the
            gain only).

    Returns:
        A JSON-ready dict: ``rows``, ``windows`` {name: {start, stop, rows, rms_position_error,
        max_position_error, rms_heading_error, gamma {min, max, mean}}}, ``peak_tau_commanded``,
        ``peak_tau_applied``, ``torque_limit``, ``limit_held``, ``gamma`` {min, max},
        ``lyapunov_ratio_max``, ``sampling_instants``, ``steps_relaxed``,
        ``steps_check_failed``, ``steps_solver_failed``, ``steps_restarted``, ``rows_limited``,
        ``rows_low_speed_guard``, ``solve_time`` {median, p95, max, total} or None,
        ``theorem1`` (:func:`theorem1_metrics`).
    """
    names = [w[0] for w in windows]
    if len(set(names)) != len(names):
        raise ValueError(f"window names must be distinct, got {names}")
    if Ts is not None and not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive finite number or None, got {Ts!r}")
    t = _col(columns, "time")
    e_p, e_phi = tracking_errors(columns)
    gamma = _col(columns, "controller.gamma")
    status = _status_bits(columns)

    peak_cmd = _peak(_col(columns, "controller.tau1"), _col(columns, "controller.tau2"))
    peak_applied = _peak(_col(columns, "plant.tau1_applied"), _col(columns, "plant.tau2_applied"))
    overall_gamma = _finite_stats(gamma)
    lyap = _col(columns, "controller.lyapunov_ratio")
    lyap_finite = lyap[np.isfinite(lyap)]

    metrics: dict[str, object] = {
        "rows": int(t.size),
        "windows": {
            name: _window_metrics(t, e_p, e_phi, gamma, float(start), float(stop))
            for name, start, stop in windows
        },
        "peak_tau_commanded": _num(peak_cmd),
        "peak_tau_applied": _num(peak_applied),
        "torque_limit": float(tau_max),
        "limit_held": bool(peak_cmd <= tau_max + LIMIT_TOL),  # False if any torque is NaN
        "gamma": {"min": overall_gamma["min"], "max": overall_gamma["max"]},
        "lyapunov_ratio_max": float(lyap_finite.max()) if lyap_finite.size else None,
    }

    solve_time = _col(columns, "controller.solve_time")
    if Ts is None:
        metrics.update(
            sampling_instants=None,
            steps_relaxed=None,
            steps_check_failed=None,
            steps_solver_failed=None,
            steps_restarted=None,
        )
    else:
        at_sample = np.abs(t - Ts * np.round(t / Ts)) <= TIME_TOL
        solve_time = solve_time[at_sample]  # the output is held between instants: count each once
        sampled = status[at_sample]
        metrics["sampling_instants"] = int(at_sample.sum())
        metrics["steps_relaxed"] = int(np.count_nonzero(sampled & int(Status.RELAXED)))
        metrics["steps_check_failed"] = int(np.count_nonzero(sampled & int(Status.CHECK_FAILED)))
        metrics["steps_solver_failed"] = int(np.count_nonzero(sampled & int(Status.SOLVER_FAILED)))
        metrics["steps_restarted"] = int(np.count_nonzero(sampled & int(Status.RESTARTED)))
    metrics["rows_limited"] = int(np.count_nonzero(status & int(Status.LIMITED)))
    metrics["rows_low_speed_guard"] = int(np.count_nonzero(status & int(Status.LOW_SPEED_GUARD)))
    metrics["solve_time"] = _solve_time_metrics(solve_time)
    metrics["theorem1"] = theorem1_metrics(columns, c_weights, r_c, Ts) if t.size else None
    return metrics


#: The keys compute_metrics writes (the engine adds its own: wall time, solves, …).
METRIC_KEYS = frozenset(
    {
        "rows",
        "windows",
        "peak_tau_commanded",
        "peak_tau_applied",
        "torque_limit",
        "limit_held",
        "gamma",
        "lyapunov_ratio_max",
        "sampling_instants",
        "steps_relaxed",
        "steps_check_failed",
        "steps_solver_failed",
        "steps_restarted",
        "rows_limited",
        "rows_low_speed_guard",
        "solve_time",
        "theorem1",
    }
)


def _fmt(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else "-"
    return str(value)


def format_summary(metrics: Mapping[str, Any]) -> str:
    """A short fixed-width text table of ``metrics`` (from :func:`compute_metrics`, plus any
    scalar entries the engine added) for the terminal."""
    lines: list[str] = []
    windows = metrics.get("windows") or {}
    if windows:
        head = (
            "window",
            "rms e_p [m]",
            "max e_p [m]",
            "rms e_phi [rad]",
            "gamma min",
            "gamma max",
            "gamma mean",
        )
        lines.append(f"{head[0]:<14}" + "".join(f"{h:>16}" for h in head[1:]))
        for name, w in windows.items():
            g = w.get("gamma") or {}
            cells = (
                w.get("rms_position_error"),
                w.get("max_position_error"),
                w.get("rms_heading_error"),
                g.get("min"),
                g.get("max"),
                g.get("mean"),
            )
            lines.append(f"{name:<14}" + "".join(f"{_fmt(c):>16}" for c in cells))
        lines.append("")

    def row(label: str, value: object) -> None:
        lines.append(f"{label:<34}{_fmt(value)}")

    row("peak torque commanded [N·m]", metrics.get("peak_tau_commanded"))
    row("peak torque applied [N·m]", metrics.get("peak_tau_applied"))
    row("torque limit [N·m]", metrics.get("torque_limit"))
    row("limit held", metrics.get("limit_held"))
    gamma = metrics.get("gamma") or {}
    row("gamma min / max", f"{_fmt(gamma.get('min'))} / {_fmt(gamma.get('max'))}")
    row("max xi_e' P xi_e / r_c", metrics.get("lyapunov_ratio_max"))
    row("sampling instants", metrics.get("sampling_instants"))
    row(
        "steps relaxed / check failed",
        f"{_fmt(metrics.get('steps_relaxed'))} / {_fmt(metrics.get('steps_check_failed'))}",
    )
    row(
        "steps solver failed / restarted",
        f"{_fmt(metrics.get('steps_solver_failed'))} / {_fmt(metrics.get('steps_restarted'))}",
    )
    row(
        "rows limited / low-speed guard",
        f"{_fmt(metrics.get('rows_limited'))} / {_fmt(metrics.get('rows_low_speed_guard'))}",
    )
    st = metrics.get("solve_time")
    if isinstance(st, Mapping):
        row("solve time median / p95 [s]", f"{_fmt(st.get('median'))} / {_fmt(st.get('p95'))}")
        row("solve time max / total [s]", f"{_fmt(st.get('max'))} / {_fmt(st.get('total'))}")
    else:
        row("solve time [s]", None)
    th = metrics.get("theorem1")
    if isinstance(th, Mapping):
        row("int |z_e|^2 / int |w|^2", f"{_fmt(th.get('z_energy'))} / {_fmt(th.get('w_energy'))}")
        row("gain w -> z_e (measured)", th.get("gain"))
        if th.get("V0") is not None:
            row("V(t0) / gamma_bar", f"{_fmt(th.get('V0'))} / {_fmt(th.get('gamma_bar'))}")
            row("(30) holds / margin", f"{_fmt(th.get('holds_30'))} / {_fmt(th.get('margin_30'))}")
            row("(25) holds / margin", f"{_fmt(th.get('holds_25'))} / {_fmt(th.get('margin_25'))}")
            row("least gamma_bar for (30)", th.get("gain_needed_30"))
    for key, value in metrics.items():
        if key not in METRIC_KEYS and not isinstance(value, (Mapping, list, tuple)):
            row(key, value)
    return "\n".join(lines)


def lookup(metrics: Mapping[str, object], path: str) -> object:
    """The value at a dotted path of metrics.json; KeyError if it is not there."""
    value: object = metrics
    for part in path.split("."):
        if not isinstance(value, Mapping) or part not in value:
            raise KeyError(path)
        value = value[part]
    return value
