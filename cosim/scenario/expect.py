"""Expectations a scenario states about its own metrics (``[expect]``), and their check.

    [expect]
    peak_tau_commanded = { max = 4.0 }
    "windows.settled.rms_position_error" = { max = 0.01 }
    "gamma.max" = { min = 0.5, max = 3.0 }
    limit_held = true

A key is a path into metrics.json (dots between levels); a value is a table with ``min``
and/or ``max`` (inclusive bounds), or a boolean the metric must equal.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from cosim.results.metrics import METRIC_KEYS, lookup
from cosim.scenario.toml_table import Table, describe

#: The first level of a metric path: what compute_metrics writes, and the engine's counts.
METRIC_ROOTS = tuple(sorted(METRIC_KEYS | {"lmi_solves", "solves_per_instant", "solver_iterations"}))


@dataclass(frozen=True)
class Expectation:
    """A bound on one metric: ``minimum ≤ value ≤ maximum``, or ``value == equals`` (a boolean)."""

    metric: str
    minimum: float | None = None
    maximum: float | None = None
    equals: bool | None = None

    def describe(self) -> str:
        if self.equals is not None:
            return f"= {str(self.equals).lower()}"
        parts = ([f"min = {self.minimum:g}"] if self.minimum is not None else []) + (
            [f"max = {self.maximum:g}"] if self.maximum is not None else []
        )
        return ", ".join(parts)


def check_window_path(tab: Table, key: str, path: str, windows: Sequence[str]) -> None:
    """Refuse the metric ``path`` (the value at ``tab``'s ``key``) if it is ``windows.…`` but not
    ``windows.<one of windows>.<metric>``."""
    parts = path.split(".")
    if parts[0] == "windows" and (len(parts) < 3 or parts[1] not in windows):
        raise tab.error(key, f"windows.<one of {', '.join(windows)}>.<metric>", repr(path))


def read_expectations(tab: Table, windows: Sequence[str]) -> tuple[Expectation, ...]:
    """The ``[expect]`` table; window names in paths must be among ``windows``."""
    out = []
    for key, value in tab.data.items():
        if key.split(".")[0] not in METRIC_ROOTS:
            raise tab.error(key, f"a metric path starting with one of {', '.join(METRIC_ROOTS)}", repr(key))
        check_window_path(tab, key, key, windows)
        if isinstance(value, bool):
            tab.has(key)
            out.append(Expectation(key, equals=value))
            continue
        bounds = tab.subtable(key)
        if not (bounds.has("min") or bounds.has("max")):
            raise tab.error(key, "a table with min and/or max, or a boolean", describe(value))
        minimum = bounds.number("min") if bounds.has("min") else None
        maximum = bounds.number("max") if bounds.has("max") else None
        if minimum is not None and maximum is not None and minimum > maximum:
            raise bounds.error("max", f"a bound ≥ min ({minimum!r})", describe(maximum))
        bounds.finish()
        out.append(Expectation(key, minimum, maximum))
    return tuple(out)


def check(metrics: Mapping[str, object], expectations: Sequence[Expectation]) -> list[str]:
    """One readable line per expectation that does not hold (empty: all hold)."""
    failures = []
    for e in expectations:
        try:
            value = lookup(metrics, e.metric)
        except KeyError:
            failures.append(f"{e.metric}: not in the metrics (expected {e.describe()})")
            continue
        if e.equals is not None:
            if value is not e.equals:
                failures.append(f"{e.metric} = {value!r}, expected {e.describe()}")
        elif not isinstance(value, (int, float)) or isinstance(value, bool):
            failures.append(f"{e.metric} = {value!r} is not a number (expected {e.describe()})")
        elif e.minimum is not None and value < e.minimum:
            failures.append(f"{e.metric} = {value:.6g} is below its bound min = {e.minimum:g}")
        elif e.maximum is not None and value > e.maximum:
            failures.append(f"{e.metric} = {value:.6g} is above its bound max = {e.maximum:g}")
    return failures
