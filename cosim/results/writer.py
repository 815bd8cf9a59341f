"""Results of one run: ``results.csv``, ``metrics.json`` and figures, written atomically.

A run streams its rows into ``results.csv`` (the FMI cross-check CSV convention: comma
separated, every name double-quoted in the header, no unit row). Floats are written with
``repr(float)``, the shortest text that reads back to the same double, so two runs can be
compared to round-off; the integer columns (``controller.status``) are written as integers.

Atomicity: a :class:`ResultsWriter` for ``<parent>/<name>`` writes into a staging folder
``<parent>/.<name>.partial-<random>`` and only moves it into place when the run ends, so an
earlier results folder is never half-overwritten: the old folder is renamed away, the new one
renamed into place, then the old one deleted. A failed run (:meth:`ResultsWriter.abort`) is
moved into place too, with ``"complete": false`` and the error in ``metrics.json``: the rows up
to the failure are kept because they are what explains it. A process that is killed outright
leaves its hidden staging folder behind and the old results untouched.

The staging folder, and so the results folder, gets the mode of any folder the user makes
(0o777 less the umask), not ``tempfile.mkdtemp``'s 0o700: others may read the results where
the umask lets them.
"""

from __future__ import annotations

import csv
import json
import math
import os
import secrets
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType

import numpy as np

COLUMNS: tuple[str, ...] = (
    "time",
    "plant.x",
    "plant.y",
    "plant.phi",
    "plant.v",
    "plant.omega",
    "plant.tau1",
    "plant.tau2",
    "plant.w1",
    "plant.w2",
    "plant.tau1_applied",
    "plant.tau2_applied",
    "controller.x",
    "controller.y",
    "controller.phi",
    "controller.v",
    "controller.omega",
    "controller.tau1",
    "controller.tau2",
    "controller.gamma",
    "controller.eps",
    "controller.lyapunov_ratio",
    "controller.x_d",
    "controller.y_d",
    "controller.phi_d",
    "controller.v_d",
    "controller.omega_d",
    "controller.status",
    "controller.solve_time",
    "reference.x_d",
    "reference.y_d",
    "reference.phi_d",
    "reference.v_d",
    "reference.omega_d",
)
"""Recorded columns in file order; one row per base step.

``plant.*`` and ``controller.*`` are the FMUs' inputs and outputs as a master sees them
(a controller's outputs are held between its communication points); ``reference.*`` is
the scenario's reference ξ_d evaluated by the master at every row, so that tracking
errors are taken at the same instant as the robot's state.
"""

_STATE_UNITS = ("m", "m", "rad", "m/s", "rad/s")

UNITS: dict[str, str] = dict(
    zip(
        COLUMNS,
        (
            "s",
            *_STATE_UNITS,
            *("N·m", "N·m", "N", "N·m", "N·m", "N·m"),
            *_STATE_UNITS,
            *("N·m", "N·m", "-", "-", "-"),
            *_STATE_UNITS,
            *("-", "s"),
            *_STATE_UNITS,
        ),
        strict=True,
    )
)
"""Unit of every column of :data:`COLUMNS` ("-" for dimensionless)."""

INTEGER_COLUMNS: frozenset[str] = frozenset({"controller.status"})
"""Columns written as integer literals."""

RESULTS_CSV = "results.csv"
METRICS_JSON = "metrics.json"

FiguresWriter = Callable[[Path], object]
"""Called with the staging folder; writes figure files into it (return value ignored)."""


def json_ready(value: object) -> object:
    """``value`` with numpy scalars/arrays turned into Python ones and non-finite floats into None."""
    if isinstance(value, Mapping):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [json_ready(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Path):
        return str(value)
    return value


def write_text_atomic(path: Path, text: str, newline: str | None = None) -> None:
    """``path`` written atomically: ``text`` into a hidden file beside it, then renamed over it.

    ``newline`` is :meth:`Path.write_text`'s (``""`` for CSV text, whose line ends are its own).
    """
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    partial.write_text(text, newline=newline)
    partial.replace(path)


def new_folder(parent: Path, prefix: str) -> Path:
    """A new empty folder ``<parent>/<prefix><random hex>``, made with mode 0o777 less the umask
    (as ``mkdir`` makes any folder; ``tempfile.mkdtemp`` makes 0o700 ones).

    Raises:
        FileExistsError: no free name in 100 draws (not expected).
    """
    for _ in range(100):
        folder = parent / f"{prefix}{secrets.token_hex(6)}"
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        return folder
    raise FileExistsError(f"no free name {prefix}… in {parent}")


def check_replaceable(target: Path) -> None:
    """Refuse a target that exists and is not an earlier results folder (which is replaced whole).

    Raises:
        FileExistsError: ``target`` is a file, or a folder holding anything but results.csv,
            metrics.json and PNG figures (for instance a folder of several runs).
    """
    if not (target.exists() or target.is_symlink()):
        return
    if not target.is_dir():
        raise FileExistsError(f"{target} exists and is not a folder")
    foreign = sorted(p.name for p in target.iterdir() if p.name not in (RESULTS_CSV, METRICS_JSON)
                     and not (p.is_file() and p.suffix == ".png"))
    if foreign:
        raise FileExistsError(
            f"{target} is not a results folder (it holds {', '.join(foreign[:3])}); "
            "it would be replaced whole: choose another --out"
        )


class ResultsWriter:
    """Streams rows of one run into ``<target>/results.csv`` and moves the folder into place.

    Use :meth:`add_row` per base step, then exactly one of :meth:`commit` (success) or
    :meth:`abort` (failure). As a context manager, an exception inside the block aborts with
    the exception's text (and propagates); leaving the block without a commit aborts too.

    Args:
        target: the results folder to create or replace, e.g. ``results/<scenario>``.
        columns: column names in file order; defaults to :data:`COLUMNS`.
        flush_every: rows between flushes of the CSV file to disk.
    """

    def __init__(self, target: Path | str, columns: Sequence[str] = COLUMNS, flush_every: int = 100) -> None:
        self.target = Path(target).absolute()
        check_replaceable(self.target)
        self.columns: tuple[str, ...] = tuple(columns)
        if not self.columns or len(set(self.columns)) != len(self.columns):
            raise ValueError("columns must be a non-empty sequence of distinct names")
        if any('"' in c or "," in c or "\n" in c for c in self.columns):
            raise ValueError("column names must not contain quotes, commas or newlines")
        if flush_every < 1:
            raise ValueError("flush_every must be at least 1")
        self._flush_every = int(flush_every)
        self._integer_positions = tuple(i for i, c in enumerate(self.columns) if c in INTEGER_COLUMNS)
        self._float_positions = tuple(i for i, c in enumerate(self.columns) if c not in INTEGER_COLUMNS)
        self._fields = [""] * len(self.columns)  # the text of each value of the last row
        self._last: list[object] = [None] * len(self.columns)  # and the value it is the text of (floats)
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.staging = new_folder(self.target.parent, f".{self.target.name}.partial-")
        self._file = open(self.staging / RESULTS_CSV, "w", encoding="utf-8", newline="")  # noqa: SIM115
        self._file.write(",".join(f'"{c}"' for c in self.columns) + "\n")
        self.rows = 0
        self._finished = False

    def add_row(self, values: Sequence[float]) -> None:
        """Append one row; ``values`` has one entry per column, in column order."""
        if self._finished:
            raise RuntimeError("the results have already been committed or aborted")
        if len(values) != len(self.columns):
            raise ValueError(f"row has {len(values)} values, expected {len(self.columns)}")
        fields, last = self._fields, self._last
        for i in self._integer_positions:  # checked before any other value is converted
            f = float(values[i])
            if not f.is_integer():
                raise ValueError(f"column {self.columns[i]!r} takes integers, got {values[i]!r}")
            fields[i] = str(int(f))
        # repr(float) (shortest round-trip text) is the cost of a row: a value that is the very
        # same float object as in the previous row (an output held between communication
        # points) keeps its text.
        for i in self._float_positions:
            value = values[i]
            if value is not last[i] or type(value) is not float:
                fields[i] = repr(float(value))
                last[i] = value
        self._file.write(",".join(fields) + "\n")
        self.rows += 1
        if self.rows % self._flush_every == 0:
            self._file.flush()

    def commit(self, metrics: Mapping[str, object], figures: FiguresWriter | None = None) -> Path:
        """Finish a successful run: write figures and ``metrics.json``, move the folder into place.

        ``metrics.json`` gets ``metrics`` plus ``"complete": true`` and ``"rows"``. If the
        figures fail, the run is aborted (marked incomplete, moved into place) and the error
        propagates. Returns the target folder.
        """
        self._close_csv()
        if figures is not None:
            try:
                figures(self.staging)
            except Exception as exc:
                self._write_metrics(metrics, complete=False, error=f"writing figures failed: {exc!r}")
                self._move_into_place()
                raise
        self._write_metrics(metrics, complete=True, error=None)
        self._move_into_place()
        return self.target

    def abort(self, metrics: Mapping[str, object] | None = None, error: str = "run aborted") -> Path:
        """Finish a failed run: keep the rows so far, write ``metrics.json`` with
        ``"complete": false`` and ``"error"``, and move the folder into place anyway.

        Returns the target folder.
        """
        self._close_csv()
        self._write_metrics(metrics or {}, complete=False, error=error)
        self._move_into_place()
        return self.target

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._finished:
            return
        if exc is not None:
            self.abort(error=f"{type(exc).__name__}: {exc}")
        else:
            self.abort(error="the results were closed without a commit")

    def _close_csv(self) -> None:
        if self._finished:
            raise RuntimeError("the results have already been committed or aborted")
        self._finished = True
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def _write_metrics(self, metrics: Mapping[str, object], complete: bool, error: str | None) -> None:
        data = dict(json_ready(metrics))  # type: ignore[call-overload]
        data["complete"] = complete
        data["rows"] = self.rows
        if error is not None:
            data["error"] = error
        text = json.dumps(data, indent=2, allow_nan=False)
        (self.staging / METRICS_JSON).write_text(text + "\n", encoding="utf-8")

    def _move_into_place(self) -> None:
        old: Path | None = None
        if self.target.exists() or self.target.is_symlink():
            if not self.target.is_dir():
                raise FileExistsError(f"{self.target} exists and is not a folder")
            old = new_folder(self.target.parent, f".{self.target.name}.old-")
            old.rmdir()  # only its unique name is wanted; renaming onto a folder is not portable
            os.rename(self.target, old)
        try:
            os.rename(self.staging, self.target)
        except BaseException:
            if old is not None:
                os.rename(old, self.target)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def read_results(path: Path | str) -> dict[str, np.ndarray]:
    """Read a results CSV back into columns.

    Args:
        path: a ``results.csv`` file or a results folder holding one.

    Returns:
        {name: (n,) array} in file order; float64 columns, except columns whose every entry is
        an integer literal (``controller.status``), which are int64.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_CSV
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{path} is empty") from None
        rows = []
        for line, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise ValueError(f"{path}:{line}: {len(row)} fields, expected {len(header)}")
            rows.append(row)
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        texts = [row[j] for row in rows]
        if texts and all(_is_int_literal(s) for s in texts):
            columns[name] = np.array([int(s) for s in texts], dtype=np.int64)
        else:
            columns[name] = np.array([float(s) for s in texts], dtype=np.float64)
    return columns


def _is_int_literal(text: str) -> bool:
    s = text.strip()
    if s[:1] in "+-":
        s = s[1:]
    return s.isdigit()
