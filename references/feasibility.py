"""Is a reference feasible for the robot? And how much slower must it be to become so?

The check samples ξ_d and u_d of (33) over a horizon and compares them with limits:

* torque: peak |u_d,j| ≤ (1 − margin) τ_max, so that a share ``margin`` of the actuator is left
  for the feedback K_k x_e of (16) (the room u_jk,max of (13) that the LMI (12d) bounds);
* speed: min v_d ≥ min_speed, since flatness (33) divides by v_d (it is singular where the
  robot stops);
* curvature |κ| = |ω_d| / v_d: reported (time-scaling does not change it).

Uniform time-scaling by c divides u_d by exactly c² and v_d by c, so the least factor that
meets the torque limit is c = sqrt(peak / ((1 − margin) τ_max)); it fails only if the slower
path then falls below min_speed. Along-path scaling slows down only where the torque is
needed (:func:`along_path_profile`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from references.flat import FlatOutputs, FlatReference, ReferenceSample
from references.time_scaling import RateProfile, scaled

#: Sampling step of the check [s].
CHECK_STEP = 0.005
#: Step of the along-path rate profile's knots in the base reference's time [s].
PROFILE_STEP = 0.1
#: Width of the window over which a local slow-down is spread [s of base time].
PROFILE_WINDOW = 2.0


class ReferenceRequestError(ValueError):
    """A reference request that cannot be met; ``key`` is the scenario key it is about."""

    def __init__(self, key: str, expected: str, got: str) -> None:
        super().__init__(f"{key}: expected {expected}, got {got}")
        self.key, self.expected, self.got = key, expected, got


@dataclass(frozen=True)
class FeasibilityLimits:
    """What a feasible reference must respect.

    Attributes:
        tau_max: actuator limit (2) [N·m].
        margin: share of tau_max kept for feedback, in [0, 1) [-]: |u_d| ≤ (1 − margin) tau_max.
        min_speed: lowest admissible v_d [m/s], > 0.
    """

    tau_max: float
    margin: float = 0.5
    min_speed: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau_max) and self.tau_max > 0):
            raise ValueError(f"FeasibilityLimits.tau_max must be a positive number, got {self.tau_max!r}")
        if not (math.isfinite(self.margin) and 0.0 <= self.margin < 1.0):
            raise ReferenceRequestError(
                "margin", "a share of tau_max in [0, 1) (1 leaves no torque for the reference at all)",
                repr(self.margin),
            )
        if not (math.isfinite(self.min_speed) and self.min_speed > 0):
            raise ValueError(f"FeasibilityLimits.min_speed must be a positive number, got {self.min_speed!r}")

    @property
    def torque_bound(self) -> float:
        """(1 − margin) tau_max [N·m]: the most u_d may use."""
        return (1.0 - self.margin) * self.tau_max


@dataclass(frozen=True)
class FeasibilityReport:
    """The check of one reference over [0, horizon].

    Attributes:
        horizon: end of the checked interval [s].
        limits: the limits checked against.
        peak_u: max_t max_j |u_d,j(t)| [N·m], at t_peak_u [s].
        min_speed: min_t v_d(t) [m/s], at t_min_speed [s].
        peak_curvature: max_t |ω_d / v_d| [1/m], at t_peak_curvature [s].
        factor: the uniform time-scaling factor applied (1: none) [-].
        slowest_rate: the least pace along the path relative to the unscaled reference,
            uniform factor included (1 / factor without along-path scaling) [-].
    """

    horizon: float
    limits: FeasibilityLimits
    peak_u: float
    t_peak_u: float
    min_speed: float
    t_min_speed: float
    peak_curvature: float
    t_peak_curvature: float
    factor: float = 1.0
    slowest_rate: float = 1.0

    @property
    def torque_ok(self) -> bool:
        return self.peak_u <= self.limits.torque_bound

    @property
    def speed_ok(self) -> bool:
        return self.min_speed >= self.limits.min_speed

    @property
    def feasible(self) -> bool:
        return self.torque_ok and self.speed_ok

    def lines(self) -> list[str]:
        """The report as text, one check a line."""
        lim = self.limits
        verdict = lambda ok: "ok" if ok else "NOT MET"  # noqa: E731
        return [
            f"horizon              0 … {self.horizon:g} s (sampled every {CHECK_STEP:g} s)",
            f"peak |u_d|           {self.peak_u:.4g} N·m at t = {self.t_peak_u:.3f} s; limit "
            f"(1 − {lim.margin:g}) × {lim.tau_max:g} = {lim.torque_bound:.4g} N·m: {verdict(self.torque_ok)}",
            f"lowest speed v_d     {self.min_speed:.4g} m/s at t = {self.t_min_speed:.3f} s; limit "
            f"{lim.min_speed:g} m/s: {verdict(self.speed_ok)}",
            f"peak curvature       {self.peak_curvature:.4g} 1/m at t = {self.t_peak_curvature:.3f} s "
            f"(radius {1.0 / self.peak_curvature if self.peak_curvature > 0 else math.inf:.4g} m)",
            f"time scaling         uniform factor {self.factor:.4g}; slowest pace "
            f"{self.slowest_rate:.4g} of the unscaled reference",
            f"feasible             {'yes' if self.feasible else 'no'}",
        ]


def check_grid(horizon: float) -> np.ndarray:
    """The check's times over [0, horizon] [s], both ends included."""
    n = max(2, math.ceil(horizon / CHECK_STEP) + 1)
    return np.linspace(0.0, horizon, n)


def check(reference: FlatReference, limits: FeasibilityLimits, horizon: float,
          factor: float = 1.0, slowest_rate: float | None = None) -> FeasibilityReport:
    """Sample ``reference`` over [0, ``horizon``] and compare with ``limits``."""
    return report_of(reference.sample(check_grid(horizon)), limits, horizon, factor, slowest_rate)


def report_of(s: ReferenceSample, limits: FeasibilityLimits, horizon: float,
              factor: float = 1.0, slowest_rate: float | None = None) -> FeasibilityReport:
    """:func:`check` of a sample already taken on :func:`check_grid` of ``horizon``."""
    t = s.t
    u = np.abs(s.u_d).max(axis=1)
    v = s.xi_d[:, 3]
    kappa = np.abs(s.xi_d[:, 4]) / v
    iu, iv, ik = int(np.argmax(u)), int(np.argmin(v)), int(np.argmax(kappa))
    return FeasibilityReport(
        horizon, limits, float(u[iu]), float(t[iu]), float(v[iv]), float(t[iv]), float(kappa[ik]),
        float(t[ik]), factor, 1.0 / factor if slowest_rate is None else slowest_rate,
    )


def stops(reference: FlatReference, horizon: float) -> tuple[float, float] | None:
    """(t, v_d) where the reference comes to a stop (v_d = 0 or not finite) on [0, horizon], or None."""
    t = check_grid(horizon)
    return stop_in(t, reference.flat_outputs(t))


def stop_in(t: np.ndarray, flat: FlatOutputs) -> tuple[float, float] | None:
    """:func:`stops` from the flat outputs ``flat`` at the times ``t`` ((n,) array, s)."""
    speed = np.hypot(flat.x[1], flat.y[1])
    bad = ~(speed > 0) | ~np.isfinite(speed)
    if np.any(bad):
        i = int(np.argmax(bad))
        return float(t[i]), float(speed[i])
    return None


def uniform_factor(report: FeasibilityReport) -> float:
    """The least uniform factor c ≥ 1 that brings the peak |u_d| within the torque bound."""
    return max(1.0, math.sqrt(report.peak_u / report.limits.torque_bound))


def _speed_conflict(before: FeasibilityReport, after: FeasibilityReport, how: str) -> ReferenceRequestError:
    return ReferenceRequestError(
        "feasibility.margin",
        f"a margin that time-scaling can meet with v_d ≥ min_speed = {before.limits.min_speed:g} m/s",
        f"{before.limits.margin!r}: the torque needs the reference slowed {how}, and its lowest speed "
        f"{before.min_speed:.4g} m/s would then become {after.min_speed:.4g} m/s",
    )


def _nudge(
    reference: FlatReference, limits: FeasibilityLimits, horizon: float, factor: float,
    profile: RateProfile | None = None, known: FeasibilityReport | None = None,
) -> tuple[float, FeasibilityReport]:
    """Raise the uniform ``factor`` (on top of ``profile``) until the sampled check of the scaled
    reference meets the torque bound, at most 20 times: the factor the check's samples of the
    peak give can be a little short. Returns the factor and the last check (of the factor
    before its last rise if none met the bound). ``known``: the check of ``reference`` scaled by
    ``profile`` alone, if made already; it stands for the check at the factor 1.
    """
    for _ in range(20):
        slowest = None if profile is None else min(profile.rates) / factor
        if factor == 1.0 and known is not None:  # the reference checked already: not sampled again
            report = replace(known, factor=1.0, slowest_rate=1.0 if slowest is None else slowest)
        else:
            report = check(scaled(reference, factor, profile), limits, horizon, factor, slowest)
        if report.torque_ok:
            break
        factor *= max(1.0 + 1e-6, math.sqrt(report.peak_u / limits.torque_bound))
    return factor, report


def scale_uniformly(
    reference: FlatReference, limits: FeasibilityLimits, horizon: float,
    unscaled: FeasibilityReport | None = None,
) -> tuple[float, FeasibilityReport]:
    """The least uniform factor that makes ``reference`` feasible over [0, ``horizon``] of the
    slowed time, and the check of the slowed reference. ``unscaled``: :func:`check` of
    ``reference``, if made already.

    Raises:
        ReferenceRequestError: the factor the torque needs takes the speed below min_speed.
    """
    base = check(reference, limits, horizon) if unscaled is None else unscaled
    factor, report = _nudge(reference, limits, horizon, uniform_factor(base), known=base)
    if not report.speed_ok:
        raise _speed_conflict(base, report, f"uniformly by a factor {factor:.4g}")
    return factor, report


def along_path_profile(
    reference: FlatReference, limits: FeasibilityLimits, horizon: float, iterations: int = 12,
    unscaled: FeasibilityReport | None = None,
) -> tuple[RateProfile, float, FeasibilityReport]:
    """A rate profile that slows ``reference`` where its torque exceeds the bound, and the
    uniform factor (≥ 1) that makes up for what the profile did not reach, with the check.

    The rate r(s) is kept on a grid of the base's time s: each iteration samples the scaled
    reference, takes the local need f = sqrt(|u_d| / bound) (≥ 1) at each base time, spreads
    it over ``PROFILE_WINDOW`` (moving maximum, then two moving averages) and divides r by it;
    the knots τ'_j of the profile are the scaled times of the grid, ∫ ds / r. The last
    iteration's sample is the check of the profile found (not sampled again); ``unscaled``:
    :func:`check` of ``reference``, if made already.

    Raises:
        ReferenceRequestError: the slowed reference falls below min_speed.
    """
    from scipy.ndimage import maximum_filter1d, uniform_filter1d  # here: importing scipy costs ~0.3 s

    if unscaled is None:
        unscaled = check(reference, limits, horizon)
    s_grid = np.arange(0.0, horizon + PROFILE_WINDOW + PROFILE_STEP, PROFILE_STEP)
    rate = np.ones_like(s_grid)
    width = max(1, round(PROFILE_WINDOW / PROFILE_STEP))
    t = check_grid(horizon)
    profile: RateProfile | None = None
    sample: ReferenceSample | None = None  # of the reference scaled by ``profile``
    for _ in range(iterations):
        knots = np.r_[0.0, np.cumsum(np.diff(s_grid) * 0.5 * (1.0 / rate[1:] + 1.0 / rate[:-1]))]
        profile = RateProfile(tuple(knots), tuple(rate))
        ref = scaled(reference, 1.0, profile)
        sample = ref.sample(t)
        need = np.abs(sample.u_d).max(axis=1) / limits.torque_bound
        if need.max() <= 1.0:
            break
        s_of_t = ref.time_map(t)[0]  # type: ignore[attr-defined]
        cell = np.clip(np.round(s_of_t / PROFILE_STEP).astype(int), 0, s_grid.size - 1)
        local = np.ones_like(s_grid)
        np.maximum.at(local, cell, np.sqrt(np.maximum(need, 1.0)))
        local = maximum_filter1d(local, 2 * width + 1, mode="nearest")
        for _ in range(2):
            local = uniform_filter1d(local, 2 * width + 1, mode="nearest")
        rate = rate / np.maximum(local, 1.0)
    assert profile is not None and sample is not None
    partial = report_of(sample, limits, horizon)  # the check of the profile found
    factor, report = _nudge(reference, limits, horizon, uniform_factor(partial), profile, known=partial)
    if not report.speed_ok:
        raise _speed_conflict(unscaled, report, f"along the path (to {report.slowest_rate:.4g} of its pace)")
    return profile, factor, report
