"""The scenario's ``[reference]`` table: which flat reference, its feasibility limits, and
whether to slow it down until it is feasible (see scenarios/README.md, "[reference]").

:func:`read_reference` validates the table; :func:`resolve_reference` then checks the reference
against the controller's model and torque limit over the run and, on request, time-scales it,
turning an impossible request into a one-line :class:`ScenarioError`.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from cosim.scenario.toml_table import ScenarioError, Table, describe
from plant_models.parameters import RobotParameters
from references.feasibility import FeasibilityLimits, FeasibilityReport, ReferenceRequestError
from references.library import KINDS, TIME_SCALINGS, resolve

EIGHT_DEFAULTS: dict[str, float] = {"a1": 2.0, "a2": 0.5, "a3": 7.0}
DEFAULT_SPEED = 0.3  # m/s, the nominal speed of the circle, polyline and waypoints
DEFAULT_RADIUS = 1.0  # m
DEFAULT_TURN_DISTANCE = 0.5  # m
DEFAULT_MARGIN = 0.5  # share of tau_max kept for feedback
DEFAULT_MIN_SPEED = 0.01  # m/s


@dataclass(frozen=True)
class ReferenceSpec:
    """The reference trajectory.

    Attributes:
        kind: "eight", "circle", "polyline" or "waypoints".
        params: the kind's parameters (references.library.KINDS); for "eight" a1 [m],
            a2 [m], a3 [s], always all three; points as lists of [x m, y m].
        margin: share of tau_max kept for feedback by the check, in [0, 1) [-].
        min_speed: lowest admissible reference speed [m/s].
        time_scaling: "none", "uniform" or "along_path".
        definition: the resolved definition (with the time scale found), JSON-ready; None
            before :func:`resolve_reference`.
        report: the feasibility check of the resolved reference over the run.
    """

    kind: str
    params: dict[str, Any]
    margin: float = DEFAULT_MARGIN
    min_speed: float = DEFAULT_MIN_SPEED
    time_scaling: str = "none"
    definition: dict[str, Any] | None = None
    report: FeasibilityReport | None = None

    def plain(self) -> dict[str, Any]:
        """The unscaled definition {"kind": …, **params}."""
        return {"kind": self.kind, **self.params}


def _read_points(tab: Table, name: str) -> list[list[float]]:
    value = tab.data[name]
    expected = "an array of [x, y] pairs of numbers [m]"
    if not isinstance(value, list):
        raise tab.error(name, expected, describe(value))
    points = []
    for i, item in enumerate(value):
        ok = isinstance(item, list) and len(item) == 2
        ok = ok and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in item)
        if not ok or not all(math.isfinite(c) for c in item):
            raise tab.error(f"{name}[{i}]", "an [x, y] pair of finite numbers [m]", describe(item))
        points.append([float(item[0]), float(item[1])])
    return points


def read_waypoints_csv(path: Path) -> list[list[float]]:
    """The points of a CSV file with a header naming columns ``x`` and ``y`` [m] (ValueError if not)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the CSV file ({type(err).__name__})") from None
    rows = csv.reader(text.splitlines())
    header = [name.strip() for name in next(rows, [])]
    if "x" not in header or "y" not in header:
        columns = ", ".join(header) or "none"
        raise ValueError(f"{path}: expected a header with columns 'x' and 'y', got {columns}")
    ix, iy = header.index("x"), header.index("y")
    points = []
    for line_no, row in enumerate(rows, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line_no}: expected {len(header)} cells, got {len(row)}")
        try:
            pair = [float(row[ix]), float(row[iy])]
        except ValueError:
            pair = [math.nan]
        if len(pair) != 2 or not all(math.isfinite(c) for c in pair):
            cells = f"{row[ix]!r}, {row[iy]!r}"
            raise ValueError(f"{path}: line {line_no}: x and y must be finite numbers, got {cells}")
        points.append(pair)
    return points


def _read_kind_params(tab: Table, kind: str) -> dict[str, Any]:
    if kind == "eight":
        return {name: tab.number(name, default, positive=True) for name, default in EIGHT_DEFAULTS.items()}
    speed = tab.number("speed", DEFAULT_SPEED, positive=True)
    if kind == "circle":
        radius = tab.number("radius", DEFAULT_RADIUS, positive=True)
        return {"radius": radius, "speed": speed, "clockwise": tab.boolean("clockwise", False)}
    closed = tab.boolean("closed", False)
    if kind == "polyline":
        if not tab.has("points"):
            raise tab.error("points", "an array of [x, y] corner points [m]", "nothing (the key is required)")
        d = tab.number("turn_distance", DEFAULT_TURN_DISTANCE, positive=True)
        return {"points": _read_points(tab, "points"), "speed": speed, "turn_distance": d, "closed": closed}
    has_points, has_file = tab.has("points"), tab.has("file")
    if has_points == has_file:
        got = "both" if has_points else "neither"
        raise tab.error("points", "either points or file (a CSV with columns x, y)", got)
    if has_points:
        points = _read_points(tab, "points")
    else:
        file = tab.string("file")
        try:
            points = read_waypoints_csv(tab.path.parent / file)
        except ValueError as err:
            raise tab.error("file", "a CSV file of waypoints with columns x and y [m]", str(err)) from None
    return {"points": points, "speed": speed, "closed": closed}


def read_reference(tab: Table) -> ReferenceSpec:
    """The ``[reference]`` table, validated (not yet resolved)."""
    kind = tab.string("kind", "eight", choices=tuple(KINDS))
    params = _read_kind_params(tab, kind)
    feas = tab.subtable("feasibility")
    margin = feas.number("margin", DEFAULT_MARGIN, nonnegative=True)
    if margin >= 1.0:
        raise feas.error("margin", "a share of tau_max in [0, 1) (1 leaves no torque for the reference)",
                         describe(margin))
    min_speed = feas.number("min_speed", DEFAULT_MIN_SPEED, positive=True)
    scaling = feas.string("time_scaling", "none", choices=TIME_SCALINGS)
    feas.finish()
    tab.finish()
    return ReferenceSpec(kind, params, margin, min_speed, scaling)


def resolve_reference(
    spec: ReferenceSpec, tab: Table, model: RobotParameters, horizon: float
) -> ReferenceSpec:
    """``spec`` checked (and time-scaled on request) for ``model`` over [0, ``horizon``] s.

    Raises:
        ScenarioError: parameters the reference refuses, a path that stops or falls below
            min_speed, or limits no time-scaling can meet; naming the key of ``tab``.
    """
    limits = FeasibilityLimits(model.tau_max, spec.margin, spec.min_speed)
    try:
        definition, report = resolve(spec.plain(), model, limits, horizon, spec.time_scaling)
    except ReferenceRequestError as err:
        raise tab.error(err.key, err.expected, err.got) from None
    except ValueError as err:
        problem = tab.rejected(err)
        if spec.kind == "waypoints" and "points" not in spec.params and ".points " in str(err):
            raise tab.error("file", "waypoints that differ from the one before", str(err)) from None
        raise problem from None
    return replace(spec, definition=definition, report=report)


__all__ = ["ReferenceSpec", "ScenarioError", "read_reference", "resolve_reference"]
