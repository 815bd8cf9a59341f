"""Several runs side by side: overlay figures and a Markdown table of their metrics."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from cosim.results.metrics import lookup


def _cell(metrics: Mapping[str, object], path: str, unit: str) -> str:
    try:
        value = lookup(metrics, path)
    except KeyError:
        return "–"
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}{unit}"
    return f"{value}{unit}"


def metrics_table(runs: Mapping[str, Mapping[str, object]], windows: Sequence[str]) -> str:
    """A Markdown table, one row per run: RMS and max position error per window, peak
    torques, the γ range, the measured gain from w to z_e and whether Theorem 1's (30) held
    (cosim.results.metrics.theorem1_metrics; "–" for a controller without V), relaxed/limited
    counts and the wall time."""
    columns: list[tuple[str, str, str]] = []
    for w in windows:
        columns += [
            (f"RMS e_p {w}", f"windows.{w}.rms_position_error", " m"),
            (f"max e_p {w}", f"windows.{w}.max_position_error", " m"),
        ]
    columns += [
        ("peak τ commanded", "peak_tau_commanded", " N·m"),
        ("peak τ applied", "peak_tau_applied", " N·m"),
        ("limit held", "limit_held", ""),
        ("γ min", "gamma.min", ""),
        ("γ max", "gamma.max", ""),
        ("gain w→z_e", "theorem1.gain", ""),
        ("(30) holds", "theorem1.holds_30", ""),
        ("steps relaxed", "steps_relaxed", ""),
        ("rows limited", "rows_limited", ""),
        ("wall time", "wall_time", " s"),
    ]
    lines = ["| run | " + " | ".join(c[0] for c in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for name, metrics in runs.items():
        lines.append(
            f"| {name} | " + " | ".join(_cell(metrics, path, unit) for _, path, unit in columns) + " |"
        )
    return "\n".join(lines) + "\n"
