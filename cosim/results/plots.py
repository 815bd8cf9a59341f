"""Figures of a run in the style of the paper's Figs. 3–5, and an overlay of several runs.

Drawn on :class:`matplotlib.figure.Figure` with the Agg canvas, never through pyplot, so no
global figure state is touched and no display is needed. matplotlib is imported inside the
functions: importing this module stays cheap.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cosim.results.metrics import state_errors, tracking_errors

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DPI = 120
TRAJECTORY_PNG = "fig3_trajectory.png"
ERRORS_TORQUES_PNG = "fig4_errors_torques.png"
GAMMA_LYAPUNOV_PNG = "fig5_gamma_lyapunov.png"
OVERLAY_PNG = "compare_errors_torques.png"


def _new_figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path


def _c(columns: Mapping[str, np.ndarray], name: str) -> np.ndarray:
    return np.asarray(columns[name], dtype=float)


def _limit_lines(ax: Axes, tau_max: float) -> None:
    for sign in (1.0, -1.0):
        ax.axhline(sign * tau_max, color="k", linestyle="--", linewidth=0.8)


def _trajectory(columns: Mapping[str, np.ndarray], path: Path, title: str) -> Path:
    fig = _new_figure(7.0, 5.0)
    ax = fig.add_subplot()
    x_d, y_d = _c(columns, "reference.x_d"), _c(columns, "reference.y_d")
    x, y = _c(columns, "plant.x"), _c(columns, "plant.y")
    ax.plot(x_d, y_d, "-.", color="tab:gray", label="reference")
    ax.plot(x, y, "-", color="tab:blue", label="robot")
    if x.size:
        ax.plot(x[0], y[0], "o", color="tab:blue", label="robot start")
        ax.plot(x_d[0], y_d[0], "x", color="tab:gray", label="reference start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{title}: trajectory")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def _errors_torques(columns: Mapping[str, np.ndarray], path: Path, tau_max: float, title: str) -> Path:
    t = _c(columns, "time")
    e = state_errors(columns)
    errors = zip(("x_e [m]", "y_e [m]", "φ_e [rad]", "v_e [m/s]", "ω_e [rad/s]"), e.T, strict=True)
    fig = _new_figure(8.0, 12.0)
    axes = fig.subplots(7, 1, sharex=True)
    for ax, (label, e) in zip(axes[:5], errors, strict=True):
        ax.plot(t, e, color="tab:blue")
        ax.axhline(0.0, color="k", linewidth=0.5)
        ax.set_ylabel(label)
    for ax, j in zip(axes[5:], (1, 2), strict=True):
        ax.plot(t, _c(columns, f"controller.tau{j}"), color="tab:blue", label="commanded")
        ax.plot(t, _c(columns, f"plant.tau{j}_applied"), color="tab:orange", linestyle="--", label="applied")
        _limit_lines(ax, tau_max)
        ax.set_ylabel(f"τ{j} [N·m]")
        ax.legend(loc="upper right", fontsize="small")
    for ax in axes:
        ax.grid(True, linewidth=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{title}: tracking errors and torques")
    return _save(fig, path)


def _gamma_lyapunov(columns: Mapping[str, np.ndarray], path: Path, title: str) -> Path:
    t = _c(columns, "time")
    fig = _new_figure(8.0, 6.0)
    ax_v, ax_g = fig.subplots(2, 1, sharex=True)
    ax_v.plot(t, _c(columns, "controller.lyapunov_ratio"), color="tab:blue")
    ax_v.axhline(1.0, color="k", linestyle="--", linewidth=0.8)
    ax_v.set_ylabel("ξ_eᵀ P_k ξ_e / r_c [-]")
    ax_g.plot(t, _c(columns, "controller.gamma"), color="tab:green")
    ax_g.set_ylabel("γ [-]")
    ax_g.set_xlabel("t [s]")
    for ax in (ax_v, ax_g):
        ax.grid(True, linewidth=0.3)
    fig.suptitle(f"{title}: γ and Lyapunov level")
    return _save(fig, path)


def write_figures(columns: Mapping[str, np.ndarray], out_dir: Path, tau_max: float, title: str) -> list[Path]:
    """Write the figures of one run into ``out_dir``.

    ``fig3_trajectory.png`` (reference dash-dotted, robot solid, starts marked),
    ``fig4_errors_torques.png`` (x_e, y_e, wrapped φ_e, v_e, ω_e, then τ1, τ2 commanded and
    applied against ±tau_max), and ``fig5_gamma_lyapunov.png`` (ξ_eᵀP_kξ_e/r_c with the level 1,
    and γ(t)) — the last only if ``controller.gamma`` has finite values.

    Args:
        columns: recorded columns {name: (n,) array} (cosim.results.writer.COLUMNS).
        out_dir: an existing folder.
        tau_max: the actuator limit [N·m].
        title: the scenario name, shown in every title.

    Returns:
        The paths written, in the order above.
    """
    out_dir = Path(out_dir)
    paths = [
        _trajectory(columns, out_dir / TRAJECTORY_PNG, title),
        _errors_torques(columns, out_dir / ERRORS_TORQUES_PNG, tau_max, title),
    ]
    if np.any(np.isfinite(_c(columns, "controller.gamma"))):
        paths.append(_gamma_lyapunov(columns, out_dir / GAMMA_LYAPUNOV_PNG, title))
    return paths


def write_overlay(
    runs: Mapping[str, Mapping[str, np.ndarray]], out_dir: Path, tau_max: float, title: str = "comparison"
) -> list[Path]:
    """Overlay several runs, one line per run: position error e_p, τ1 and τ2 (commanded).

    Args:
        runs: {run label: recorded columns}.
        out_dir: an existing folder.
        tau_max: the actuator limit [N·m], drawn on the torque panels.
        title: figure title.

    Returns:
        [out_dir / "compare_errors_torques.png"].
    """
    if not runs:
        raise ValueError("write_overlay needs at least one run")
    fig = _new_figure(8.0, 8.0)
    ax_e, ax_1, ax_2 = fig.subplots(3, 1, sharex=True)
    for label, columns in runs.items():
        t = _c(columns, "time")
        e_p, _ = tracking_errors(columns)
        ax_e.plot(t, e_p, label=label)
        ax_1.plot(t, _c(columns, "controller.tau1"), label=label)
        ax_2.plot(t, _c(columns, "controller.tau2"), label=label)
    ax_e.set_ylabel("e_p [m]")
    ax_1.set_ylabel("τ1 [N·m]")
    ax_2.set_ylabel("τ2 [N·m]")
    ax_2.set_xlabel("t [s]")
    for ax in (ax_1, ax_2):
        _limit_lines(ax, tau_max)
    for ax in (ax_e, ax_1, ax_2):
        ax.grid(True, linewidth=0.3)
    ax_e.legend(loc="upper right", fontsize="small")
    fig.suptitle(f"{title}: position error and commanded torques")
    return [_save(fig, Path(out_dir) / OVERLAY_PNG)]
