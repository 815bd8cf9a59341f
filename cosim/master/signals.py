"""Disturbance signals: windowed sine (the paper's w1, w2), step, ramp, pulse, seeded noise, table.

Every signal is a frozen dataclass with a window ``start`` ≤ t ≤ ``stop`` [s] outside which it
is 0. ``value(t)`` gives one value, ``values(t)`` an array of the same shape as ``t``.
Times are absolute simulation times [s]; values are in the unit of the input they drive
(N for w1, N·m for w2).

Edges that fall on a grid (pulse edges, noise sample boundaries) are snapped with a relative
tolerance of 1e-9 so that a communication point such as t = 0.3 lands in the interval that
starts at 0.3, not in the one before it because 0.3 / 0.1 = 2.9999999999999996.
"""

from __future__ import annotations

import csv
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

#: Relative tolerance with which times are snapped onto pulse and noise grids [-].
GRID_TOL = 1e-9


@runtime_checkable
class Signal(Protocol):
    """A scalar function of time."""

    def value(self, t: float) -> float:
        """The signal at time ``t`` [s]."""
        ...

    def values(self, t: np.ndarray) -> np.ndarray:
        """The signal at the times ``t`` [s] (any shape); the result has the shape of ``t``."""
        ...


def _finite(owner: object, name: str, *, positive: bool = False, nonnegative: bool = False) -> None:
    """Check that field ``name`` is a finite real number (not bool) and store it as float."""
    value = getattr(owner, name)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and positive:
        ok = value > 0
    if ok and nonnegative:
        ok = value >= 0
    if not ok:
        what = "a positive" if positive else "a non-negative" if nonnegative else "a"
        raise ValueError(f"{type(owner).__name__}.{name} must be {what} finite number, got {value!r}")
    object.__setattr__(owner, name, float(value))


@dataclass(frozen=True, kw_only=True)
class WindowedSignal(ABC):
    """Base of the signals: zero outside the window start ≤ t ≤ stop.

    Attributes:
        start: first time at which the signal is on [s], ≥ 0.
        stop: last time at which the signal is on [s], > start; may be +inf.
    """

    start: float = 0.0
    stop: float = math.inf

    def __post_init__(self) -> None:
        _finite(self, "start", nonnegative=True)
        stop = self.stop
        if not (isinstance(stop, (int, float)) and not isinstance(stop, bool) and stop > self.start):
            raise ValueError(f"{type(self).__name__}.stop must be a time greater than start, got {stop!r}")
        object.__setattr__(self, "stop", float(stop))

    @abstractmethod
    def _inside(self, t: np.ndarray) -> np.ndarray:
        """The signal at the times ``t`` ((n,) array, all inside the window); (n,) array."""

    def values(self, t: np.ndarray) -> np.ndarray:
        """The signal at the times ``t`` [s] (any shape); the result has the shape of ``t``."""
        t_arr = np.asarray(t, dtype=float)
        flat = t_arr.reshape(-1)
        out = np.zeros(flat.shape)
        on = (flat >= self.start) & (flat <= self.stop)
        if np.any(on):
            out[on] = self._inside(flat[on])
        return out.reshape(t_arr.shape)

    def value(self, t: float) -> float:
        """The signal at time ``t`` [s] (0 outside the window, without evaluating it)."""
        if not (self.start <= t <= self.stop):
            return 0.0
        return float(self._inside(np.array([t], dtype=float))[0])  # what values() does inside


@dataclass(frozen=True)
class WindowedSine(WindowedSignal):
    """amplitude · sin(2π t / period + phase), with t the absolute time.

    Attributes:
        amplitude: peak value [unit of the input].
        period: period [s], > 0.
        phase: phase at t = 0 [rad].
    """

    amplitude: float
    period: float
    phase: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite(self, "amplitude")
        _finite(self, "period", positive=True)
        _finite(self, "phase")

    def _inside(self, t: np.ndarray) -> np.ndarray:
        return self.amplitude * np.sin(2.0 * np.pi * t / self.period + self.phase)


@dataclass(frozen=True)
class Step(WindowedSignal):
    """``amplitude`` inside the window (so from ``start`` on when ``stop`` is left at +inf).

    Attributes:
        amplitude: value after the step [unit of the input].
    """

    amplitude: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite(self, "amplitude")

    def _inside(self, t: np.ndarray) -> np.ndarray:
        return np.full(t.shape, self.amplitude)


@dataclass(frozen=True)
class Ramp(WindowedSignal):
    """slope · (t − start) inside the window.

    Attributes:
        slope: rate of change [unit of the input per s].
    """

    slope: float

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite(self, "slope")

    def _inside(self, t: np.ndarray) -> np.ndarray:
        return self.slope * (t - self.start)


@dataclass(frozen=True)
class Pulse(WindowedSignal):
    """``amplitude`` during the first ``width`` seconds of each period from ``start``, else 0.

    Attributes:
        amplitude: value while the pulse is on [unit of the input].
        width: duration of each pulse [s], > 0 (and ≤ period when there is one).
        period: time between pulse starts [s], > 0; None for a single pulse at ``start``.
    """

    amplitude: float
    width: float
    period: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite(self, "amplitude")
        _finite(self, "width", positive=True)
        if self.period is not None:
            _finite(self, "period", positive=True)
            if self.width > self.period:
                raise ValueError(
                    f"Pulse.width must be at most the period ({self.period!r}), got {self.width!r}"
                )

    def _inside(self, t: np.ndarray) -> np.ndarray:
        elapsed = t - self.start
        if self.period is not None:
            cycles = np.floor(elapsed / self.period + GRID_TOL)
            elapsed = elapsed - cycles * self.period
        scale = self.width if self.period is None else self.period
        on = elapsed < self.width - GRID_TOL * scale
        return np.where(on, self.amplitude, 0.0)


class _NormalDraws:
    """Standard normal draws z_0, z_1, … of ``default_rng(seed)``, drawn in order and cached.

    numpy's Generator gives the same sequence whether it is drawn in one call or in chunks, so
    extending the cache lazily keeps z_i independent of the order and pattern of requests.
    """

    def __init__(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._draws = np.zeros(0)

    def get(self, index: np.ndarray) -> np.ndarray:
        """z_i for the non-negative integer indices ``index`` ((n,) int array); (n,) array."""
        needed = int(index.max()) + 1 if index.size else 0
        if needed > self._draws.size:
            count = max(needed - self._draws.size, self._draws.size, 1024)
            self._draws = np.concatenate((self._draws, self._rng.standard_normal(count)))
        return self._draws[index]


@dataclass(frozen=True)
class GaussianNoise(WindowedSignal):
    """Seeded Gaussian noise, held over [i·sample_time, (i+1)·sample_time).

    Sample i is mean + std · z_i, where z_0, z_1, … is the standard normal sequence of
    ``numpy.random.default_rng(seed)``; i counts from t = 0, not from ``start``.

    Attributes:
        std: standard deviation [unit of the input], ≥ 0.
        seed: seed of the generator, a non-negative integer.
        sample_time: hold time of each sample [s], > 0.
        mean: mean [unit of the input].
    """

    std: float
    seed: int
    sample_time: float
    mean: float = 0.0
    _draws: _NormalDraws = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite(self, "std", nonnegative=True)
        _finite(self, "sample_time", positive=True)
        _finite(self, "mean")
        seed = self.seed
        if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0):
            raise ValueError(f"GaussianNoise.seed must be a non-negative integer, got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "_draws", _NormalDraws(self.seed))

    def _inside(self, t: np.ndarray) -> np.ndarray:
        index = np.floor(t / self.sample_time + GRID_TOL).astype(np.int64)
        return self.mean + self.std * self._draws.get(index)


@dataclass(frozen=True, eq=False)
class TableSignal(WindowedSignal):
    """A signal given by samples; before the first time the first value, after the last the last.

    Compared by identity (its fields are arrays).

    Attributes:
        times: (n,) strictly increasing sample times [s], n ≥ 1.
        samples: (n,) values at those times [unit of the input] (not called ``values``,
            which is the method that evaluates the signal).
        interpolation: "linear" between samples, or "previous" (zero-order hold).
    """

    times: np.ndarray
    samples: np.ndarray
    interpolation: str = "linear"

    INTERPOLATIONS = ("linear", "previous")

    def __post_init__(self) -> None:
        super().__post_init__()
        times = np.array(self.times, dtype=float)
        samples = np.array(self.samples, dtype=float)
        if times.ndim != 1 or times.size < 1 or samples.shape != times.shape:
            raise ValueError(
                f"TableSignal.samples must be one value per time ({times.size} times), "
                f"got shape {samples.shape}"
            )
        for name, array in (("times", times), ("samples", samples)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f"TableSignal.{name} must be finite numbers, got NaN or inf")
        if np.any(np.diff(times) <= 0):
            raise ValueError("TableSignal.times must be strictly increasing, got a time ≤ the one before it")
        if self.interpolation not in self.INTERPOLATIONS:
            raise ValueError(
                f"TableSignal.interpolation must be one of {', '.join(self.INTERPOLATIONS)}, "
                f"got {self.interpolation!r}"
            )
        times.flags.writeable = False
        samples.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "samples", samples)

    def _inside(self, t: np.ndarray) -> np.ndarray:
        if self.interpolation == "linear":
            return np.interp(t, self.times, self.samples)
        index = np.searchsorted(self.times, t, side="right") - 1
        return self.samples[np.clip(index, 0, None)]

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        column: str = "value",
        *,
        interpolation: str = "linear",
        start: float = 0.0,
        stop: float = math.inf,
    ) -> TableSignal:
        """Read a table from a CSV file with a header row, a ``time`` column and ``column``.

        Raises:
            ValueError: the file cannot be read, a column is missing, a cell is not a number
                (the message gives its line), or the times are not strictly increasing.
        """
        times, samples = _read_csv_columns(Path(path), column)
        return cls(times=times, samples=samples, interpolation=interpolation, start=start, stop=stop)


def _read_csv_columns(path: Path, column: str) -> tuple[np.ndarray, np.ndarray]:
    """The ``time`` column and ``column`` of a CSV file as two (n,) arrays."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the CSV file ({type(err).__name__})") from None
    rows = csv.reader(text.splitlines())
    header = next(rows, None)
    if header is None:
        raise ValueError(f"{path}: the CSV file is empty; expected a header row with 'time' and {column!r}")
    header = [name.strip() for name in header]
    for name in ("time", column):
        if name not in header:
            raise ValueError(f"{path}: no column {name!r} in the header (columns: {', '.join(header)})")
    i_time, i_value = header.index("time"), header.index(column)
    times: list[float] = []
    samples: list[float] = []
    for line_no, row in enumerate(rows, start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line_no}: expected {len(header)} cells, got {len(row)}")
        pair = []
        for index, name in ((i_time, "time"), (i_value, column)):
            try:
                number = float(row[index])
            except ValueError:
                number = math.nan
            if not math.isfinite(number):
                raise ValueError(
                    f"{path}: line {line_no}: column {name!r}: not a finite number: {row[index]!r}"
                )
            pair.append(number)
        if times and pair[0] <= times[-1]:
            raise ValueError(
                f"{path}: line {line_no}: times must be strictly increasing, "
                f"got {pair[0]!r} after {times[-1]!r}"
            )
        times.append(pair[0])
        samples.append(pair[1])
    if not times:
        raise ValueError(f"{path}: the CSV file has a header but no data rows")
    return np.array(times), np.array(samples)


#: The signal classes by their ``kind`` in a scenario file.
SIGNAL_KINDS: dict[str, type[WindowedSignal]] = {
    "sine": WindowedSine,
    "step": Step,
    "ramp": Ramp,
    "pulse": Pulse,
    "noise": GaussianNoise,
    "table": TableSignal,
}


#: How :func:`make_signal` words an unknown parameter and a constructor's TypeError
#: (:func:`_construct`'s ``messages``).
_PARAMETER_MESSAGES = ("unknown parameters {names} for a {kind!r} signal; allowed: {allowed}",
                       "bad parameters for a {kind!r} signal: {err}")
#: How :func:`signal_from_definition` words them.
_FIELD_MESSAGES = ("unknown fields {names} of a {kind!r} signal", "bad fields of a {kind!r} signal: {err}")


def _refuse_unknown(kind: str, params: Mapping[str, object], allowed: Sequence[str], message: str) -> None:
    """ValueError (``message`` formatted with ``names``, ``kind``, ``allowed``) if ``params``
    has a name not in ``allowed``."""
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise ValueError(message.format(names=", ".join(unknown), kind=kind, allowed=", ".join(allowed)))


def _construct(kind: str, params: Mapping[str, object], messages: tuple[str, str]) -> WindowedSignal:
    """``SIGNAL_KINDS[kind](**params)``; a name that is not one of the class's fields, or a
    TypeError of its constructor, is a ValueError worded by ``messages`` (unknown, bad)."""
    cls = SIGNAL_KINDS[kind]
    _refuse_unknown(kind, params, tuple(f.name for f in fields(cls) if f.init), messages[0])
    try:
        return cls(**params)  # type: ignore[arg-type]
    except TypeError as err:
        raise ValueError(messages[1].format(kind=kind, err=err)) from None


def make_signal(kind: str, params: dict[str, object], base_dir: Path, base_step: float) -> WindowedSignal:
    """Build a signal from the parameters of a scenario's disturbance table.

    Args:
        kind: one of :data:`SIGNAL_KINDS`.
        params: the table's parameters (without ``input`` and ``kind``). For "table": ``file``
            (relative to ``base_dir``), ``column`` (default "value"), ``interpolation``, and
            the window; for the others the dataclass fields.
        base_dir: folder relative to which a table's file is found.
        base_step: the scenario's base step [s]: the noise sample time when none is given.

    Raises:
        ValueError: unknown kind (the message names the valid ones), unknown or missing
            parameters, or values the signal rejects.
    """
    if kind not in SIGNAL_KINDS:
        raise ValueError(f"unknown signal kind {kind!r}; valid kinds: {', '.join(SIGNAL_KINDS)}")
    params = dict(params)
    if kind != "table":
        if kind == "noise":
            params.setdefault("sample_time", base_step)
        return _construct(kind, params, _PARAMETER_MESSAGES)
    allowed = ("file", "column", "interpolation", "start", "stop")  # TableSignal.from_csv's arguments
    _refuse_unknown(kind, params, allowed, _PARAMETER_MESSAGES[0])
    if "file" not in params:
        raise ValueError("a 'table' signal needs a 'file'")
    file = Path(str(params.pop("file")))
    return TableSignal.from_csv(base_dir / file, **params)  # type: ignore[arg-type]


def signal_definition(signal: WindowedSignal) -> dict[str, object]:
    """A signal as JSON-ready values: ``{"kind": …, <field>: <value>, …}``.

    The fields are the dataclass's own (a table's ``times`` and ``samples`` as lists); a
    ``stop`` of +inf is left out (it is the default). :func:`signal_from_definition` builds
    an equal signal back: this is how a signal travels to the SignalSource FMU.
    """
    kinds = [kind for kind, cls in SIGNAL_KINDS.items() if type(signal) is cls]
    if not kinds:
        raise ValueError(f"{type(signal).__name__} is not one of the signal kinds {', '.join(SIGNAL_KINDS)}")
    out: dict[str, object] = {"kind": kinds[0]}
    for f in fields(signal):
        value = getattr(signal, f.name)
        if not f.init or value is None or (f.name == "stop" and value == math.inf):
            continue
        out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
    return out


def signal_from_definition(definition: object) -> WindowedSignal:
    """The signal of a :func:`signal_definition` (e.g. read back from JSON).

    Raises:
        ValueError: not a mapping with a known ``kind``, unknown or missing fields, or values
            the signal rejects (the message says which).
    """
    if not isinstance(definition, dict) or definition.get("kind") not in SIGNAL_KINDS:
        raise ValueError(f"a signal definition is an object with a 'kind' of {', '.join(SIGNAL_KINDS)}")
    params = {k: v for k, v in definition.items() if k != "kind"}
    return _construct(definition["kind"], params, _FIELD_MESSAGES)
