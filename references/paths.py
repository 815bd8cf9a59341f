"""Flat references beyond the paper's eight: a circle, straight lines with rounded turns, and a
smooth spline through waypoints. Each gives x_d(t), y_d(t) with derivatives up to third order,
continuous, as (33) and the comparison controller (34)–(35) need.

The piecewise paths are piecewise polynomials of position against time
(:class:`PiecewisePolynomial`): a closed path repeats with its period; an open path goes on
straight at its final velocity after its last point (its acceleration and jerk are zero there,
so the continuation keeps x_d, y_d three times continuously differentiable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from plant_models.parameters import RobotParameters
from references.flat import FlatOutputs, FlatReference

#: Degree of the turn blends and of the waypoint spline: a septic (C^6) minimum-snap spline,
#: clamped with zero acceleration and jerk at the ends of an open path.
DEGREE = 7


def _positive(owner: str, name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.{name} must be a positive finite number, got {value!r}")
    return float(value)


def _points(owner: str, points: Sequence[Sequence[float]], closed: bool) -> np.ndarray:
    """(n, 2) array of finite points, n ≥ 2 (open) or 3 (closed), none equal to the one before it
    (closed: nor the last to the first, since the path closes itself)."""
    at_least = 3 if closed else 2
    arr = np.asarray(points, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < at_least:
        raise ValueError(f"{owner}.points must be at least {at_least} [x, y] pairs, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner}.points must be finite numbers, got {arr.tolist()!r}")
    legs = np.hypot(*np.diff(np.vstack((arr, arr[:1])) if closed else arr, axis=0).T)
    if np.any(legs == 0.0):
        i = int(np.argmax(legs == 0.0))
        j = (i + 1) % len(arr)
        raise ValueError(
            f"{owner}.points must be points that differ from the one before, got point {j} equal to "
            f"point {i} ({arr[i].tolist()}): the path would stop there"
            + (" (a closed path returns to its first point by itself)" if j == 0 else "")
        )
    return arr


class CircleReference(FlatReference):
    """A circle at constant speed, from the origin, heading along +x.

    x_d = R sin(θ), y_d = ±R (1 − cos θ), θ = v t / R (+ counter-clockwise, − clockwise).
    Its u_d is zero: at constant speed and turn rate the model (1) needs no torque.

    Args:
        robot: parameters that map accelerations to torques in (33).
        radius: R [m].  speed: v [m/s].  clockwise: the direction of travel.
    """

    def __init__(self, robot: RobotParameters, radius: float, speed: float, clockwise: bool = False) -> None:
        super().__init__(robot)
        self.radius = _positive("CircleReference", "radius", radius)
        self.speed = _positive("CircleReference", "speed", speed)
        self.clockwise = bool(clockwise)

    def flat_outputs(self, t: np.ndarray) -> FlatOutputs:
        R, v = self.radius, self.speed
        w = v / R
        th = w * np.asarray(t, dtype=float)
        s, c = np.sin(th), np.cos(th)
        sign = -1.0 if self.clockwise else 1.0
        x = np.stack((R * s, v * c, -v * w * s, -v * w * w * c))
        y = sign * np.stack((R * (1.0 - c), v * s, v * w * c, -v * w * w * s))
        return FlatOutputs(x, y)


class PiecewisePolynomial:
    """A C^3 curve [x(t), y(t)] made of polynomial pieces, with its derivatives up to order 3.

    Args:
        starts: (m,) increasing start times of the pieces [s], starts[0] = 0.
        end: the end of the curve [s]: its period if closed; if open, the last piece starts
            there and goes on for ever (so starts[-1] = end).
        coefficients: (m, k + 1, 2) ascending power coefficients of each piece in (t − starts[i]).
        closed: repeat with period ``end``.
    """

    def __init__(self, starts: np.ndarray, end: float, coefficients: np.ndarray, closed: bool) -> None:
        self.starts = np.asarray(starts, dtype=float)
        self.end = float(end)
        self.closed = closed
        c = np.asarray(coefficients, dtype=float)
        powers = np.arange(c.shape[1])
        self._coef = [c]  # derivative n: ascending coefficients, one order fewer each time
        for _ in range(3):
            prev = self._coef[-1]
            self._coef.append(prev[:, 1:, :] * powers[1 : prev.shape[1], None])

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """(4, 2, n): derivative order, coordinate (x, y), time."""
        t = np.asarray(t, dtype=float)
        if self.closed:
            t = np.mod(t, self.end)
        i = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.starts) - 1)
        u = t - self.starts[i]
        out = np.empty((4, 2, t.size))
        for order, coef in enumerate(self._coef):
            acc = coef[i, -1, :]  # Horner on (n, 2)
            for j in range(coef.shape[1] - 2, -1, -1):
                acc = acc * u[:, None] + coef[i, j, :]
            out[order] = acc.T
        return out


class PiecewiseReference(FlatReference):
    """A flat reference given by a :class:`PiecewisePolynomial`."""

    def __init__(self, robot: RobotParameters, curve: PiecewisePolynomial) -> None:
        super().__init__(robot)
        self.curve = curve

    @property
    def duration(self) -> float:
        """Time of one lap (closed) or to the last point (open) [s]."""
        return self.curve.end

    def flat_outputs(self, t: np.ndarray) -> FlatOutputs:
        d = self.curve.evaluate(np.atleast_1d(t))
        return FlatOutputs(d[:, 0, :], d[:, 1, :])


def hermite_blend(a: np.ndarray, va: np.ndarray, b: np.ndarray, vb: np.ndarray, T: float) -> np.ndarray:
    """(8, 2) ascending coefficients of the septic from a (velocity va) to b (velocity vb) in T [s],
    with zero acceleration and jerk at both ends."""
    rows = []
    rhs = []
    for tt, p, v in ((0.0, a, va), (T, b, vb)):
        for order, value in ((0, p), (1, v), (2, np.zeros(2)), (3, np.zeros(2))):
            row = [
                0.0 if j < order else math.factorial(j) / math.factorial(j - order) * tt ** (j - order)
                for j in range(DEGREE + 1)
            ]
            rows.append(row)
            rhs.append(value)
    return np.linalg.solve(np.array(rows), np.array(rhs))


def _line(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    coef = np.zeros((DEGREE + 1, 2))
    coef[0], coef[1] = a, v
    return coef


class PolylineReference(PiecewiseReference):
    """Straight lines at constant speed between corner points, with rounded turns.

    Each turn starts ``turn_distance`` before its corner on the incoming line and ends as far
    after it on the outgoing one; it is the septic that joins the two lines with the same
    position, velocity, zero acceleration and zero jerk (so x_d, y_d are C^3), taking the time
    2 ``turn_distance`` / ``speed``. An open polyline starts at its first point and goes on
    straight after its last; a closed one turns at every point and starts just after the
    turn at its first point.

    Args:
        robot: parameters that map accelerations to torques in (33).
        points: (n, 2) corner points [m]; n ≥ 2 (open) or ≥ 3 (closed).
        speed: speed on the straight lines [m/s].
        turn_distance: where turns begin and end, from their corner [m]; at most half of
            every line adjoining a turn.
        closed: a loop through every point.
    """

    def __init__(
        self,
        robot: RobotParameters,
        points: Sequence[Sequence[float]],
        speed: float,
        turn_distance: float,
        closed: bool = False,
    ) -> None:
        owner = "PolylineReference"
        self.points = _points(owner, points, closed)
        self.speed = _positive(owner, "speed", speed)
        self.turn_distance = _positive(owner, "turn_distance", turn_distance)
        self.closed = bool(closed)
        pts = np.vstack((self.points, self.points[:1])) if closed else self.points
        legs = np.diff(pts, axis=0)
        lengths = np.hypot(*legs.T)
        dirs = legs / lengths[:, None]
        d, v = self.turn_distance, self.speed
        n_legs = len(lengths)
        starts: list[float] = []
        pieces: list[np.ndarray] = []
        t = 0.0

        def add(coef: np.ndarray, duration: float) -> None:
            nonlocal t
            if duration > 0:
                starts.append(t)
                pieces.append(coef)
                t += duration

        for i in range(n_legs):
            turn_before, turn_after = closed or i > 0, closed or i < n_legs - 1
            straight = lengths[i] - d * (turn_before + turn_after)
            if straight < 0:
                raise ValueError(
                    f"{owner}.turn_distance must be at most half of every line between two turns (all of "
                    f"a line with one turn), got {d!r} m with line {i} {lengths[i]:.6g} m long"
                )
            add(_line(pts[i] + (d * dirs[i] if turn_before else 0.0), v * dirs[i]), straight / v)
            if turn_after:
                j = (i + 1) % n_legs
                corner = pts[i + 1]
                a, b = corner - d * dirs[i], corner + d * dirs[j]
                add(hermite_blend(a, v * dirs[i], b, v * dirs[j], 2 * d / v), 2 * d / v)
        if not closed:  # on straight beyond the last point
            starts.append(t)
            pieces.append(_line(pts[-1], v * dirs[-1]))
        super().__init__(robot, PiecewisePolynomial(np.array(starts), t, np.array(pieces), closed))


class WaypointReference(PiecewiseReference):
    """A septic spline of position against time through user waypoints.

    Waypoint i is passed at t_i = (length of the polygon up to it) / ``speed``; between them
    the spline is the C^6 septic interpolant (minimum snap). An open path leaves its first
    point and reaches its last one along the first and last polygon sides at ``speed``, with
    zero acceleration and jerk, and goes on straight after its last point. A closed path is
    the periodic spline through the points and back to the first.

    Args:
        robot: parameters that map accelerations to torques in (33).
        points: (n, 2) waypoints [m]; n ≥ 2 (open) or ≥ 3 (closed); no point equal to the one
            before it (nor, closed, the last to the first).
        speed: nominal speed that sets the times t_i [m/s].
        closed: a loop.
    """

    def __init__(
        self, robot: RobotParameters, points: Sequence[Sequence[float]], speed: float, closed: bool = False
    ) -> None:
        owner = "WaypointReference"
        self.points = _points(owner, points, closed)
        self.speed = _positive(owner, "speed", speed)
        self.closed = bool(closed)
        pts = np.vstack((self.points, self.points[:1])) if closed else self.points
        chords = np.hypot(*np.diff(pts, axis=0).T)
        self.times = np.r_[0.0, np.cumsum(chords)] / self.speed
        from scipy.interpolate import PPoly, make_interp_spline  # here: importing scipy costs ~0.3 s

        if closed:
            spline = make_interp_spline(self.times, pts, k=DEGREE, bc_type="periodic")
        else:
            v0 = self.speed * (pts[1] - pts[0]) / chords[0]
            v1 = self.speed * (pts[-1] - pts[-2]) / chords[-1]
            zero = np.zeros(2)
            bc = ([(1, v0), (2, zero), (3, zero)], [(1, v1), (2, zero), (3, zero)])
            spline = make_interp_spline(self.times, pts, k=DEGREE, bc_type=bc)
        per_axis = [PPoly.from_spline((spline.t, spline.c[:, j], spline.k)) for j in range(2)]
        x = per_axis[0].x
        keep = np.flatnonzero((np.diff(x) > 0) & (x[:-1] >= 0.0) & (x[1:] <= self.times[-1]))
        starts = x[keep]
        coef = np.stack([p.c[::-1, keep].T for p in per_axis], axis=-1)  # (m, k+1, 2), ascending
        if not closed:  # on straight beyond the last point
            starts = np.r_[starts, self.times[-1]]
            coef = np.concatenate((coef, _line(pts[-1], spline(self.times[-1], 1))[None]), axis=0)
        super().__init__(robot, PiecewisePolynomial(starts, self.times[-1], coef, closed))

