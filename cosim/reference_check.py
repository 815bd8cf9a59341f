"""``wmr-cosim reference SCENARIO``: the feasibility check of a scenario's reference, as text
and as a figure of u_d against the torque limits (references.feasibility).

The check is made at load (:func:`cosim.scenario.reference_table.resolve_reference`) for the
controller's model over the run, after any time-scaling the scenario asks for; this module
adds the check of the reference as given, for comparison, and draws both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.engine import make_reference
from cosim.results.plots import DPI, _new_figure
from cosim.scenario.format import Scenario
from references.feasibility import FeasibilityLimits, FeasibilityReport, check, check_grid
from references.library import build_reference


def _limits(scenario: Scenario) -> FeasibilityLimits:
    ref = scenario.reference
    return FeasibilityLimits(scenario.controller.model.tau_max, ref.margin, ref.min_speed)


def as_given(scenario: Scenario) -> FeasibilityReport:
    """The check of the unscaled reference over the same horizon."""
    report = scenario.reference.report
    assert report is not None, "the scenario's reference is resolved at load"
    plain = build_reference(scenario.reference.plain(), scenario.controller.model)
    return check(plain, _limits(scenario), report.horizon)


def check_lines(scenario: Scenario) -> list[str]:
    """The text ``wmr-cosim reference`` prints."""
    ref = scenario.reference
    report = ref.report
    assert report is not None
    head = (
        f"== {scenario.name}: {ref.kind} reference, time_scaling = {ref.time_scaling!r}, checked with the "
        f"controller's model (tau_max = {report.limits.tau_max:g} N·m)"
    )
    lines = [head, *report.lines()]
    if ref.definition != ref.plain():
        lines += ["-- as given, before time-scaling:", *as_given(scenario).lines()]
    return lines


def write_reference_figure(scenario: Scenario, path: Path) -> Path:
    """Path, u_d against ±tau_max and ±(1 − margin) tau_max, and v_d against min_speed."""
    ref = scenario.reference
    report = ref.report
    assert report is not None
    t = check_grid(report.horizon)
    sample = make_reference(ref, scenario.controller.model).sample(t)
    scaled = ref.definition != ref.plain()
    plain = build_reference(ref.plain(), scenario.controller.model).sample(t) if scaled else None
    lim = report.limits
    fig = _new_figure(8.0, 9.0)
    ax_path, ax_u, ax_v = fig.subplots(3, 1, height_ratios=(1.3, 1.0, 0.7))
    ax_path.plot(sample.xi_d[:, 0], sample.xi_d[:, 1], color="tab:blue", label="reference path")
    if "points" in ref.params:
        pts = np.asarray(ref.params["points"])
        ax_path.plot(pts[:, 0], pts[:, 1], "o", color="tab:red", markersize=4, label="points")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.legend(loc="best", fontsize=8)
    ax_path.set_title(f"{scenario.name}: {ref.kind} reference over 0 … {report.horizon:g} s")
    for j, color in enumerate(("tab:blue", "tab:orange")):
        ax_u.plot(t, sample.u_d[:, j], color=color, label=f"τ{j + 1}_d")
        if plain is not None:
            given = f"τ{j + 1}_d as given"
            ax_u.plot(t, plain.u_d[:, j], color=color, alpha=0.35, linestyle=":", label=given)
    for sign in (1.0, -1.0):
        ax_u.axhline(sign * lim.tau_max, color="k", linestyle="--", linewidth=0.8)
        ax_u.axhline(sign * lim.torque_bound, color="tab:red", linestyle="-.", linewidth=0.8)
    ax_u.plot([], [], "k--", linewidth=0.8, label="±tau_max")
    ax_u.plot([], [], "-.", color="tab:red", linewidth=0.8, label=f"±(1 − {lim.margin:g}) tau_max")
    peaks = [float(np.abs(s.u_d).max()) for s in (sample, plain) if s is not None]
    top = max(lim.tau_max, *peaks) * 1.15
    ax_u.set_ylim(-top, top)
    ax_u.set_ylabel("u_d [N·m]")
    ax_u.legend(loc="upper right", fontsize=7, ncol=3)
    ax_v.plot(t, sample.xi_d[:, 3], color="tab:green", label="v_d")
    if plain is not None:
        ax_v.plot(t, plain.xi_d[:, 3], color="tab:green", alpha=0.35, linestyle=":", label="v_d as given")
    ax_v.axhline(lim.min_speed, color="tab:red", linestyle="-.", linewidth=0.8, label="min_speed")
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("v_d [m/s]")
    ax_v.set_ylim(bottom=0.0)
    ax_v.legend(loc="upper right", fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path
