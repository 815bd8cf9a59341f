"""Time-scaling of a flat reference: the same path, travelled more slowly.

A scaled reference is p̃(τ) = p(g(τ)) for a base reference p(s) and an increasing time map
g (τ the new time, s the base's). Its flat derivatives follow by the chain rule (Faà di Bruno
up to order 3):

    p̃' = p' g'    p̃'' = p'' g'² + p' g''    p̃''' = p''' g'³ + 3 p'' g' g'' + p' g'''

and ξ_d, u_d then by (33) as for any flat reference. Two maps, composed as
g(τ) = σ(τ / c):

* uniform, by a factor c ≥ 1: all velocities scale by 1/c and u_d by exactly 1/c² (both
  v̇_d and ω̇_d scale by 1/c²; the path and its curvature do not change);
* along the path, σ with σ' = ρ(τ'), ρ a rate in (0, 1] given at knots and interpolated by a
  quintic spline with zero slope and curvature at both ends (so σ is C^3 through the knots and
  beyond the last, where the rate stays at its last value).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from references.flat import FlatOutputs, FlatReference


@dataclass(frozen=True)
class RateProfile:
    """The rate ρ(τ') = dσ/dτ' of the along-path time map, at knots.

    Attributes:
        knots: (n,) increasing times τ' [s], knots[0] = 0, n ≥ 6.
        rates: (n,) rates in (0, 1] [-]: 1 keeps the base's pace, 0.5 travels at half speed.
    """

    knots: tuple[float, ...]
    rates: tuple[float, ...]

    def __post_init__(self) -> None:
        k, r = np.asarray(self.knots, dtype=float), np.asarray(self.rates, dtype=float)
        if k.ndim != 1 or k.shape != r.shape or k.size < 6:
            raise ValueError("RateProfile.knots must be at least 6 times, as many as the rates, got "
                             f"{k.size} knots and {r.size} rates")
        if k[0] != 0.0 or not np.all(np.diff(k) > 0) or not np.all(np.isfinite(k)):
            raise ValueError("RateProfile.knots must be finite increasing times from 0, got "
                             f"{list(self.knots)[:4]} …")
        if not np.all((r > 0) & (r <= 1)):
            raise ValueError(f"RateProfile.rates must be in (0, 1], got {r.min()!r} … {r.max()!r}")


class TimeMap:
    """g(τ) = σ(τ / c) and its first three derivatives.

    Args:
        factor: the uniform factor c ≥ 1.
        profile: the along-path rate, or None for σ(τ') = τ'.
    """

    def __init__(self, factor: float, profile: RateProfile | None = None) -> None:
        if not (math.isfinite(factor) and factor >= 1.0):
            raise ValueError(f"TimeMap.factor must be a finite number ≥ 1, got {factor!r}")
        self.factor = float(factor)
        self.profile = profile
        if profile is not None:
            from scipy.interpolate import PPoly, make_interp_spline  # here: importing scipy costs ~0.3 s

            knots = np.asarray(profile.knots)
            flat_end = [(1, 0.0), (2, 0.0)]  # ρ' = ρ'' = 0: σ is C^3 where the rate stays constant
            rate = make_interp_spline(knots, np.asarray(profile.rates), k=5, bc_type=(flat_end, flat_end))
            rho = PPoly.from_spline(rate)
            self._pieces = (rho.antiderivative(1), rho, rho.derivative(1), rho.derivative(2))
            self._end = float(knots[-1])
            self._sigma_end = float(self._pieces[0](self._end))
            self._rate_end = float(profile.rates[-1])

    def __call__(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """g, g', g'', g''' at the times ``tau`` ((n,) array, s)."""
        c = self.factor
        tp = np.asarray(tau, dtype=float) / c
        if self.profile is None:
            zero = np.zeros_like(tp)
            return tp, np.full_like(tp, 1.0 / c), zero, zero
        inside = np.minimum(tp, self._end)
        sigma, rho, d_rho, dd_rho = (p(inside) for p in self._pieces)
        beyond = tp > self._end
        if np.any(beyond):  # the rate stays at its last value: σ goes on linearly
            sigma = np.where(beyond, self._sigma_end + self._rate_end * (tp - self._end), sigma)
            rho = np.where(beyond, self._rate_end, rho)
            d_rho = np.where(beyond, 0.0, d_rho)
            dd_rho = np.where(beyond, 0.0, dd_rho)
        return sigma, rho / c, d_rho / c**2, dd_rho / c**3


class TimeScaledReference(FlatReference):
    """The base reference travelled with the time map g: p̃(τ) = p(g(τ)).

    Args:
        base: the reference to slow down.
        time_map: the map g from the new time τ to the base's time s.
    """

    def __init__(self, base: FlatReference, time_map: TimeMap) -> None:
        super().__init__(base.robot)
        self.base = base
        self.time_map = time_map

    def flat_outputs(self, t: np.ndarray) -> FlatOutputs:
        g, g1, g2, g3 = self.time_map(np.atleast_1d(t))
        f = self.base.flat_outputs(g)
        return FlatOutputs(self._compose(f.x, g1, g2, g3), self._compose(f.y, g1, g2, g3))

    @staticmethod
    def _compose(p: np.ndarray, g1: np.ndarray, g2: np.ndarray, g3: np.ndarray) -> np.ndarray:
        """(4, n) derivatives of p(g(τ)) from the base's (4, n) at g(τ) (Faà di Bruno)."""
        return np.stack(
            (
                p[0],
                p[1] * g1,
                p[2] * g1 * g1 + p[1] * g2,
                p[3] * g1**3 + 3.0 * p[2] * g1 * g2 + p[1] * g3,
            )
        )


def scaled(base: FlatReference, factor: float = 1.0, profile: RateProfile | None = None) -> FlatReference:
    """``base`` itself when there is nothing to scale, else its :class:`TimeScaledReference`."""
    if factor == 1.0 and profile is None:
        return base
    return TimeScaledReference(base, TimeMap(factor, profile))


def profile_from(knots: Sequence[float], rates: Sequence[float]) -> RateProfile:
    """A :class:`RateProfile` from plain sequences (JSON lists)."""
    return RateProfile(tuple(float(k) for k in knots), tuple(float(r) for r in rates))
