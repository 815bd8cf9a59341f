"""A campaign's results assembled from its case files: cases.csv, figures and summary.md.

``cases.csv`` has one row per case of the campaign, in case order: ``case``, ``status``,
``error``, ``expect_failures``, the varied inputs (their override paths), then every
metric (dotted metrics.json paths) and the timings ``case_time`` / ``run_time`` [s] last.
A case without a file (not run yet) is not in the table. Figures (matplotlib, Agg):

* ``vs_inputs.png``: peak commanded torque and the error metric against each varied input;
* ``tradeoff.png``: the γ metric against peak torque, time at the limit and the error metric;
* ``worst_cases.png``: the cases of largest error, and of largest peak torque (then longest
  at the limit: the commanded torque is clipped to the limit, so its peak often ties).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.campaign.spec import Campaign, Case
from cosim.campaign.sweep import SweepReport, case_path, identity, read_case
from cosim.results.writer import write_text_atomic

if TYPE_CHECKING:
    from matplotlib.figure import Figure

CASES_CSV = "cases.csv"
SUMMARY_MD = "summary.md"
VS_INPUTS_PNG = "vs_inputs.png"
TRADEOFF_PNG = "tradeoff.png"
WORST_PNG = "worst_cases.png"
PEAK = "peak_tau_commanded"
LIMITED = "rows_limited"
WORST_SHOWN = 10
INPUTS_PER_ROW = 4
DPI = 110


def collect(campaign: Campaign, cases: Sequence[Case], out_dir: Path, engine: str) -> list[dict[str, Any]]:
    """The stored records of ``cases`` that match the campaign (inputs, base, engine), in case order."""
    records = []
    for case in cases:
        record = read_case(case_path(out_dir, case))
        if record is not None and record.get("identity") == identity(campaign, case, engine):
            records.append(record)
    return records


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return repr(value)
    return value


def write_table(campaign: Campaign, records: Sequence[Mapping[str, Any]], out_dir: Path) -> Path:
    """cases.csv (atomically)."""
    metric_names: list[str] = []
    for r in records:
        metric_names.extend(k for k in r["metrics"] if k not in metric_names)
    head = ["case", "status", "error", "expect_failures", *campaign.varied, *metric_names,
            "case_time", "run_time"]
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(head)
    for r in records:
        timing = r.get("timing") or {}
        writer.writerow(_cell(v) for v in (
            r["case"], r["status"], r["error"], "; ".join(r.get("expect_failures") or []),
            *(r["inputs"].get(p) for p in campaign.varied),
            *(r["metrics"].get(m) for m in metric_names),
            timing.get("case_time"), timing.get("run_time"),
        ))
    path = out_dir / CASES_CSV
    write_text_atomic(path, text.getvalue(), newline="")
    return path


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if math.isfinite(value) else None


def _ok(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in records if r["status"] == "ok"]


def _worst(records: Sequence[Mapping[str, Any]], metric: str) -> list[Mapping[str, Any]]:
    """The succeeded cases of largest ``metric`` (for the peak torque, which saturates at the
    limit in most cases, ties go to the case longest at the limit: most rows_limited)."""
    ranked = [r for r in _ok(records) if _number(r["metrics"].get(metric)) is not None]
    ranked.sort(key=lambda r: (-r["metrics"][metric], -(_number(r["metrics"].get(LIMITED)) or 0.0)
                               if metric == PEAK else 0.0, r["index"]))
    return ranked[:WORST_SHOWN]


# -- figures ------------------------------------------------------------------------------------------
def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _points(records: Sequence[Mapping[str, Any]], x: str, y: str, x_input: bool) -> tuple[list, list]:
    xs, ys = [], []
    for r in _ok(records):
        xv = _number((r["inputs"] if x_input else r["metrics"]).get(x))
        yv = _number(r["metrics"].get(y))
        if xv is not None and yv is not None:
            xs.append(xv)
            ys.append(yv)
    return xs, ys


def write_figures(campaign: Campaign, records: Sequence[Mapping[str, Any]], out_dir: Path) -> list[Path]:
    """The three figures (those with something to draw)."""
    written = []
    limit = next((_number(r["metrics"].get("torque_limit")) for r in _ok(records)), None)
    numeric_inputs = [p for p in campaign.varied if _points(records, p, PEAK, True)[0]]
    if numeric_inputs:
        n = len(numeric_inputs)
        cols = min(n, INPUTS_PER_ROW)
        rows = math.ceil(n / cols)
        fig = _figure(3.2 * cols, 4.6 * rows)
        axes = fig.subplots(2 * rows, cols, squeeze=False)
        for k in range(n, rows * cols):  # the empty places of the last row
            axes[2 * (k // cols)][k % cols].set_visible(False)
            axes[2 * (k // cols) + 1][k % cols].set_visible(False)
        for k, p in enumerate(numeric_inputs):
            for i, metric in enumerate((PEAK, campaign.error_metric)):
                ax = axes[2 * (k // cols) + i][k % cols]
                xs, ys = _points(records, p, metric, True)
                ax.plot(xs, ys, "o", markersize=3, alpha=0.7)
                if metric == PEAK and limit is not None:
                    ax.axhline(limit, color="k", linestyle="--", linewidth=0.8, label="τ_max")
                ax.set_xlabel(p, fontsize=8)
                ax.set_ylabel("peak |τ| commanded [N·m]" if metric == PEAK else metric, fontsize=8)
                ax.tick_params(labelsize=7)
        fig.suptitle(f"{campaign.name}: against the varied inputs", fontsize=10)
        fig.savefig(out_dir / VS_INPUTS_PNG)
        written.append(out_dir / VS_INPUTS_PNG)
    if _points(records, campaign.gamma_metric, PEAK, False)[0]:
        fig = _figure(12.0, 3.8)
        axes = fig.subplots(1, 3)
        for ax, metric, label in ((axes[0], PEAK, "peak |τ| commanded [N·m]"),
                                  (axes[1], LIMITED, "rows at the torque limit"),
                                  (axes[2], campaign.error_metric, campaign.error_metric)):
            xs, ys = _points(records, campaign.gamma_metric, metric, False)
            ax.plot(xs, ys, "o", markersize=3, alpha=0.7)
            if metric == PEAK and limit is not None:
                ax.axhline(limit, color="k", linestyle="--", linewidth=0.8)
            ax.set_xlabel(f"γ ({campaign.gamma_metric})", fontsize=8)
            ax.set_ylabel(label, fontsize=8)
        fig.suptitle(f"{campaign.name}: γ against peak torque, time at the limit and error", fontsize=10)
        fig.savefig(out_dir / TRADEOFF_PNG)
        written.append(out_dir / TRADEOFF_PNG)
    worst_error, worst_peak = _worst(records, campaign.error_metric), _worst(records, PEAK)
    if worst_error:
        fig = _figure(9.0, 3.8)
        axes = fig.subplots(1, 2)
        panels = ((axes[0], worst_error, campaign.error_metric, campaign.error_metric),
                  (axes[1], worst_peak, LIMITED, "rows at the torque limit (cases of largest peak |τ|)"))
        for ax, worst, metric, label in panels:
            labels = [r["case"].removeprefix("case-") for r in worst]
            ax.barh(labels[::-1], [_number(r["metrics"].get(metric)) or 0.0 for r in worst][::-1])
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel("case", fontsize=8)
            ax.tick_params(labelsize=7)
        fig.suptitle(f"{campaign.name}: the worst cases", fontsize=10)
        fig.savefig(out_dir / WORST_PNG)
        written.append(out_dir / WORST_PNG)
    return written


# -- summary -----------------------------------------------------------------------------------------
def _fmt(value: Any) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "**NO**"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _stats_row(records: Sequence[Mapping[str, Any]], metric: str) -> str:
    values = [v for r in _ok(records) if (v := _number(r["metrics"].get(metric))) is not None]
    if not values:
        return f"| {metric} | – | – | – | – |"
    return (f"| {metric} | {_fmt(min(values))} | {_fmt(statistics.median(values))} | "
            f"{_fmt(max(values))} | {len(values)} |")


def _cases_table(campaign: Campaign, rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> list[str]:
    head = ["case", *campaign.varied, *metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["case"], *(_fmt(r["inputs"].get(p)) for p in campaign.varied),
                 *(_fmt(r["metrics"].get(m)) for m in metrics)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def run_entry(report: SweepReport) -> dict[str, Any]:
    """One invocation's throughput for runs.json: times in s."""
    run_times, case_times = report.run_times or [], report.case_times or []
    per_case = report.elapsed * report.slots / report.ran if report.ran and report.elapsed > 0 else None
    mean_run = statistics.mean(run_times) if run_times else None
    return {
        "workers": report.workers, "slots": report.slots, "ran": report.ran, "skipped": report.skipped,
        "failed": report.failed, "elapsed": report.elapsed,
        "cases_per_minute": 60.0 * report.ran / report.elapsed if report.ran and report.elapsed > 0 else None,
        "mean_run_time": mean_run, "mean_case_time": statistics.mean(case_times) if case_times else None,
        "worker_time_per_case": per_case,
        "overhead_per_case": per_case - mean_run if per_case is not None and mean_run is not None else None,
    }


def write_summary(
    campaign: Campaign, records: Sequence[Mapping[str, Any]], out_dir: Path,
    runs: Sequence[Mapping[str, Any]], engine: str, figures: Sequence[Path],
) -> Path:
    """summary.md (atomically); ``runs``: the invocations that ran cases, from :func:`run_entry`."""
    ok = _ok(records)
    failed = [r for r in records if r["status"] != "ok"]
    held = [r for r in ok if r["metrics"].get("limit_held") is True]
    expect_ok = [r for r in ok if not r.get("expect_failures")]
    lines = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    lines += [
        f"Base scenario `{campaign.base.name}`, engine `{engine}`, {campaign.size} case(s)"
        + (f" (seed {campaign.seed}, {campaign.samples} sample(s) per grid point)" if campaign.draws else "")
        + ".",
        "",
        "| | cases |",
        "|---|---|",
        f"| done | {len(records)} of {campaign.size} |",
        f"| succeeded | {len(ok)} |",
        f"| failed | {len(failed)} |",
        f"| torque limit held | {len(held)} of {len(ok)} |",
    ]
    if campaign.expectations:
        lines.append(f"| [expect] met | {len(expect_ok)} of {len(ok)} |")
    lines += ["", "## Metrics over the succeeded cases", "", "| metric | min | median | max | cases |",
              "|---|---|---|---|---|"]
    for metric in (PEAK, "peak_tau_applied", campaign.error_metric, campaign.gamma_metric,
                   "steps_relaxed", "steps_solver_failed"):
        lines.append(_stats_row(records, metric))
    shown = [PEAK, LIMITED, campaign.error_metric, campaign.gamma_metric, "limit_held"]
    for title, metric in (("largest error", campaign.error_metric),
                          ("largest peak torque, then longest at the limit", PEAK)):
        worst = _worst(records, metric)
        if worst:
            lines += ["", f"## Worst cases: {title} ({metric})", "", *_cases_table(campaign, worst, shown)]
    if failed:
        lines += ["", "## Failed cases", "", "| case | error |", "|---|---|"]
        lines += [f"| {r['case']} | {r['error']} |" for r in failed]
    missed = [r for r in ok if r.get("expect_failures")]
    if missed:
        lines += ["", "## Cases that miss [expect]", "", "| case | what |", "|---|---|"]
        lines += [f"| {r['case']} | {'; '.join(r['expect_failures'])} |" for r in missed]
    lines += ["", "## Runs", ""]
    if runs:
        lines += [
            "Each invocation of `wmr-cosim sweep` that ran cases (runs.json). Run: the engine's wall "
            "time of a case (FMU instantiation or reset and initialisation included); in worker: the "
            "case in its worker (plus the scenario check and the metrics); worker time per case: "
            "slots × elapsed / cases; beyond the run: that minus the mean run (worker start-up, "
            "scheduling, moving and writing results).",
            "",
            "| workers | cases run | skipped | failed | elapsed [s] | cases per minute | run [s] "
            "| in worker [s] | worker time per case [s] | beyond the run [s] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for run in runs:
            lines.append(
                f"| {run['workers']} | {run['ran']} | {run['skipped']} | {run['failed']} | "
                f"{_fmt(run['elapsed'])} | {_fmt(run['cases_per_minute'])} | {_fmt(run['mean_run_time'])} | "
                f"{_fmt(run['mean_case_time'])} | {_fmt(run['worker_time_per_case'])} | "
                f"{_fmt(run['overhead_per_case'])} |"
            )
    else:
        lines.append("No cases were run.")
    if figures:
        lines += ["", "## Figures", "", *(f"![{p.stem}]({p.name})" for p in figures)]
    path = out_dir / SUMMARY_MD
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path
