"""The library of flat references, built from a JSON-ready definition that both controllers,
both engines and the controller FMUs share.

A definition is a dict with ``kind`` and that kind's parameters, and optionally the time scale
that makes it feasible (:func:`resolve` adds it):

    {"kind": "eight", "a1": 2.0, "a2": 0.5, "a3": 7.0}                          # [m, m, s]
    {"kind": "circle", "radius": 1.0, "speed": 0.3, "clockwise": false}          # [m, m/s]
    {"kind": "polyline", "points": [[0, 0], [3, 0], …], "speed": 0.3,
     "turn_distance": 0.5, "closed": false}                                      # [m, m/s, m]
    {"kind": "waypoints", "points": [[0, 0], [2, 1], …], "speed": 0.3, "closed": false}
    … "time_scale": {"factor": 1.4}  or  {"factor": 1.0, "knots": […], "rates": […]}

The controller FMUs take it as the String parameter ``reference`` (compact JSON; floats
round-trip exactly), so they build the very reference the Python engine builds.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from plant_models.parameters import RobotParameters
from references.feasibility import (
    FeasibilityLimits,
    FeasibilityReport,
    ReferenceRequestError,
    along_path_profile,
    check_grid,
    report_of,
    scale_uniformly,
    stop_in,
)
from references.flat import EightReference, FlatReference
from references.paths import CircleReference, PolylineReference, WaypointReference
from references.time_scaling import profile_from, scaled

#: The kinds and the parameters each takes (beyond ``kind`` and ``time_scale``).
KINDS: dict[str, tuple[str, ...]] = {
    "eight": ("a1", "a2", "a3"),
    "circle": ("radius", "speed", "clockwise"),
    "polyline": ("points", "speed", "turn_distance", "closed"),
    "waypoints": ("points", "speed", "closed"),
}
#: How a reference may be slowed to make it feasible.
TIME_SCALINGS: tuple[str, ...] = ("none", "uniform", "along_path")


def base_reference(definition: Mapping[str, Any], robot: RobotParameters) -> FlatReference:
    """The unscaled reference of ``definition`` (its time_scale ignored)."""
    kind = definition.get("kind")
    if kind not in KINDS:
        raise ValueError(f"reference kind must be one of {', '.join(KINDS)}, got {kind!r}")
    unknown = set(definition) - {"kind", "time_scale", *KINDS[kind]}
    if unknown:
        raise ValueError(f"a {kind} reference has no parameter {', '.join(sorted(unknown))}")
    p = {k: v for k, v in definition.items() if k in KINDS[kind]}
    if kind == "eight":
        return EightReference(robot, **p)
    if kind == "circle":
        return CircleReference(robot, **p)
    if kind == "polyline":
        return PolylineReference(robot, **p)
    return WaypointReference(robot, **p)


def build_reference(definition: Mapping[str, Any], robot: RobotParameters) -> FlatReference:
    """The reference of ``definition``, time-scaled as it says; u_d computed with ``robot``."""
    reference = base_reference(definition, robot)
    scale = definition.get("time_scale")
    if scale is None:
        return reference
    if not isinstance(scale, Mapping):
        raise ValueError(f"time_scale must be an object with factor (and knots, rates), not {scale!r}")
    factor = float(scale.get("factor", 1.0))
    profile = profile_from(scale["knots"], scale["rates"]) if "knots" in scale else None
    return scaled(reference, factor, profile)


def from_json(text: str, robot: RobotParameters) -> FlatReference:
    """:func:`build_reference` of a JSON definition (ValueError if it is not one)."""
    try:
        definition = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"the reference is not JSON: {err}") from None
    if not isinstance(definition, dict):
        raise ValueError(f"the reference must be a JSON object, got {type(definition).__name__}")
    return build_reference(definition, robot)


def to_json(definition: Mapping[str, Any]) -> str:
    """The compact JSON of a definition."""
    return json.dumps(definition, separators=(",", ":"), sort_keys=True)


def resolve(
    definition: Mapping[str, Any], robot: RobotParameters, limits: FeasibilityLimits, horizon: float,
    time_scaling: str = "none",
) -> tuple[dict[str, Any], FeasibilityReport]:
    """The definition with the time scale that makes it feasible over [0, horizon], and its check.

    ``robot.tau_max`` is not used (``limits.tau_max`` is the limit).

    Raises:
        ReferenceRequestError: the reference stops or falls below limits.min_speed (before or
            after scaling), or no scaling meets the limits; ``key`` names the offending key.
        ValueError: parameters a reference refuses (the message names the parameter).
    """
    if time_scaling not in TIME_SCALINGS:
        raise ValueError(f"time_scaling must be one of {', '.join(TIME_SCALINGS)}, got {time_scaling!r}")
    plain = {k: v for k, v in definition.items() if k != "time_scale"}
    reference = base_reference(plain, robot)
    t = check_grid(horizon)
    flat = reference.flat_outputs(t)  # sampled once: for the stop, then for the check
    stop = stop_in(t, flat)
    if stop is not None:
        raise ReferenceRequestError(
            "kind", "a path that keeps moving (flatness (33) is singular where the robot stops)",
            f"a {plain['kind']} reference whose speed is {stop[1]:g} m/s at t = {stop[0]:g} s",
        )
    unscaled = report_of(reference.sample_from(t, flat), limits, horizon)
    if time_scaling == "none":
        report = unscaled
        resolved = plain
    elif time_scaling == "uniform":
        factor, report = scale_uniformly(reference, limits, horizon, unscaled)
        resolved = plain if factor == 1.0 else {**plain, "time_scale": {"factor": float(factor)}}
    else:
        profile, factor, report = along_path_profile(reference, limits, horizon, unscaled=unscaled)
        if factor == 1.0 and min(profile.rates) == 1.0:
            resolved = plain
        else:
            knots, rates = [float(k) for k in profile.knots], [float(r) for r in profile.rates]
            scale = {"factor": float(factor), "knots": knots, "rates": rates}
            resolved = {**plain, "time_scale": scale}
    if not report.speed_ok:
        raise ReferenceRequestError(
            "feasibility.min_speed",
            f"a reference whose speed stays ≥ min_speed = {limits.min_speed:g} m/s "
            "(flatness (33) is singular where the robot stops)",
            f"v_d = {report.min_speed:.4g} m/s at t = {report.t_min_speed:.3f} s",
        )
    return resolved, report
