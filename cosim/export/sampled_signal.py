"""SampledSignal: disturbances as a table of samples, an FMU with one Integer parameter.

The exports with native FMUs (``--fmus native``) carry a scenario's disturbances this way, so
that no FMU of the archive needs Python and no String parameter is needed to define them
(OMSimulator sets no String parameter: its importer takes Real, Integer and Boolean values
only). The table is the FMU's resource ``resources/samples.csv``, a column per disturbed
input::

    "time","plant_w1","plant_w2"
    0.0,0.0,0.0
    15.0,1.1771305033404358e-14,6.79678974e-15
    15.01,-0.2013119326564845,-0.11623816...

one row per change: the values that the Python master's input manipulators
(:class:`cosim.master.manipulators.InputManipulator`) give the inputs at the communication
points ``n·h`` of the scenario's base step h, n = 0 … round(stop/h), written where any differs
from the row before (:func:`samples`). Every number is written as Python's ``repr`` (which
C's ``strtod`` reads back to the same double, in any locale: the C twin turns the '.' into the
locale's decimal point first). The grammar, which both twins hold to, accepting and refusing
the same files:

* ASCII text without NUL bytes; lines end with LF or CR LF (the last one may have neither);
  an empty line is skipped;
* line 1 is ``"time"`` and then, for each of k ≥ 1 columns, ``,"name"``, a name of at least one
  printable ASCII character other than ``"`` and ``,``; nothing else, no spaces around;
* every other line holds 1 + k numbers separated by single commas, no spaces: each
  ``[+-]?(d+(.d*)?|.d+)([eE][+-]?d+)?`` (decimal digits d), at most :data:`MAX_NUMBER`
  characters, finite as a double; the times strictly increase.
All the sources of an archive are one FMU file with one table: a component picks its column
with the parameter ``column`` (1 for the first value column). One file, not one per source,
because hosts may share one extraction among FMUs of one GUID (libcosim does).

The output ``y`` at a communication point t is the column's value in the last row whose time
is at or before t (times within round-off of t count as t:
:func:`plant_models.timing.same_instant`); before the first row it is 0. At the points ``n·h``
it is therefore what the master and the String-defined
:class:`cosim.export.signal_source.SignalSource` give; between them (a host stepping at another
step) it holds the last sample. The clock of the communication points is
:class:`cosim.export.clock.PointClock`'s, ``t0 + n·h``.

An instance made without a resource folder (the builders' probes) has an empty table of one
column (y = 0). One whose folder has no ``samples.csv``, or a file that does not parse, is not
made: the error names the file and the line. A ``column`` beyond the table's is refused at
fmi2ExitInitializationMode. ``fmus/native/signal/sampled.c`` is its C twin.
"""

from __future__ import annotations

import bisect
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pythonfmu import DefaultExperiment, Fmi2Variability

from cosim.export.clock import PointClock
from fmus.guard import GuardedSlave
from plant_models.timing import same_instant

#: The resource file of the samples.
SAMPLES_CSV = "samples.csv"
#: The longest number of a row [characters] (Python's repr of a double has at most 24).
MAX_NUMBER = 64
#: A number and the header of the grammar (module docstring).
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME = r'"[\x20\x21\x23-\x2b\x2d-\x7e]+"'
_HEADER = re.compile(rf'"time"(?:,{_NAME})+')
#: The unit written for ``y``: none, since one FMU drives inputs in N or N·m alike.
NO_UNIT = ""


@dataclass(frozen=True)
class SampleTable:
    """Samples of piecewise-constant signals.

    Attributes:
        names: (k,) the columns' names (the source components).
        times: (n,) strictly increasing times [s].
        rows: (n, k) the values from each time on, in the units of the inputs they drive.
    """

    names: tuple[str, ...] = ("y",)
    times: tuple[float, ...] = ()
    rows: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        if not _HEADER.fullmatch(self.header):  # the grammar's names, so that what is written reads back
            raise ValueError("column names must be given, of printable ASCII but quotes and commas: "
                             f"{self.names}")
        if len(self.times) != len(self.rows):
            raise ValueError(f"{len(self.times)} times but {len(self.rows)} rows")
        for i, (t, row) in enumerate(zip(self.times, self.rows, strict=True)):
            if len(row) != len(self.names):
                raise ValueError(f"row {i + 1}: {len(row)} values for {len(self.names)} columns")
            if not (math.isfinite(t) and all(math.isfinite(v) for v in row)):
                raise ValueError(f"row {i + 1}: times and values must be finite, got {t!r}, {row!r}")
            if i and not t > self.times[i - 1]:
                raise ValueError(f"row {i + 1}: time {t!r} does not come after {self.times[i - 1]!r}")

    @property
    def header(self) -> str:
        return ",".join(f'"{n}"' for n in ("time", *self.names))

    def at(self, t: float, column: int = 1) -> float:
        """The value of ``column`` (1 … k) at time ``t`` [s]: that of the last row at or before
        t (0 before the first)."""
        i = bisect.bisect_right(self.times, t)
        if i < len(self.times) and same_instant(self.times[i], t):
            i += 1
        return self.rows[i - 1][column - 1] if i else 0.0

    def text(self) -> str:
        """The table as ``samples.csv`` text."""
        lines = [self.header, *(",".join(repr(x) for x in (t, *row)) for t, row in zip(self.times, self.rows,
                                                                                      strict=True))]
        return "\n".join(lines) + "\n"


def _same(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def samples(columns: Mapping[str, Callable[[float], float]], step: float, stop_time: float) -> SampleTable:
    """The table of the functions ``columns`` ({name: f(t)}) at ``n·step``, n = 0 …
    round(stop_time/step), each called in that order (as the master calls an input
    manipulator), with a row where any value changes."""
    times: list[float] = []
    rows: list[tuple[float, ...]] = []
    for n in range(round(stop_time / step) + 1):
        t = n * step
        row = tuple(float(f(t)) for f in columns.values())
        if not rows or not all(_same(a, b) for a, b in zip(row, rows[-1], strict=True)):
            times.append(t)
            rows.append(row)
    return SampleTable(tuple(columns), tuple(times), tuple(rows))


def read_samples(path: Path) -> SampleTable:
    """The table of a ``samples.csv`` file, by the grammar of the module docstring.

    Raises:
        ValueError: naming the file and the line (the messages of the C twin): text that is not
            ASCII, a header that is not ``"time"`` and quoted names, a row that is not 1 + k
            numbers of the grammar, a number that is not finite, a time that does not increase.
        OSError: the file cannot be read.
    """
    data = path.read_bytes()
    bad = next((i for i, byte in enumerate(data) if byte > 0x7F or byte == 0), None)
    if bad is not None:
        at = data.count(b"\n", 0, bad) + 1
        raise ValueError(f"{path}: line {at}: not ASCII")
    lines = [line.removesuffix("\r") for line in data.decode("ascii").split("\n")]
    if not _HEADER.fullmatch(lines[0]):
        raise ValueError(f'{path}: line 1: expected the header "time","<name>",... '
                         "(names of printable ASCII but quotes and commas)")
    names = tuple(name[1:-1] for name in lines[0].split(",")[1:])
    times: list[float] = []
    rows: list[tuple[float, ...]] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line:
            continue
        fields = line.split(",")
        if len(fields) != len(names) + 1 or not all(
            len(f) <= MAX_NUMBER and _NUMBER.fullmatch(f) for f in fields
        ):
            raise ValueError(f"{path}: line {number}: expected {len(names) + 1} numbers separated by commas")
        t, *row = (float(f) for f in fields)
        if not (math.isfinite(t) and all(math.isfinite(v) for v in row)):
            raise ValueError(f"{path}: line {number}: a number is not finite")
        if times and not t > times[-1]:
            raise ValueError(f"{path}: line {number}: time {t!r} does not come after {times[-1]!r}")
        times.append(t)
        rows.append(tuple(row))
    return SampleTable(names, tuple(times), tuple(rows))


class SampledSignal(GuardedSlave):
    """A disturbance from a column of ``resources/samples.csv``: output ``y`` (see the module
    docstring)."""

    description = "A disturbance of one input: a column of resources/samples.csv (wmr-cosim sampled signal)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=50.0, step_size=0.01)
    #: The FMU as built carries an empty table (cosim.fmu_build writes these into resources/);
    #: the exports replace it.
    resource_files: ClassVar[dict[str, str]] = {SAMPLES_CSV: SampleTable().text()}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        folder = getattr(self, "resources", None)
        self.table = SampleTable() if folder is None else read_samples(Path(folder) / SAMPLES_CSV)
        self.add_integer_parameter("column", 1, "the column of resources/samples.csv this output gives "
                                   "(1: the first after time)", minimum=1)
        self.add_output(
            "y",
            lambda: self.value,
            NO_UNIT,
            "the last sample at or before the communication point, in the unit of the input it drives",
            variability=Fmi2Variability.discrete,
            depends_on=(),
            set_by=("column",),
        )
        self.value = 0.0
        self.clock = PointClock()

    def setup_experiment(self, start_time: float, *args: Any) -> None:
        super().setup_experiment(start_time, *args)
        self.clock.start(start_time)

    def prepare(self) -> None:
        column, columns = int(self.values["column"]), len(self.table.names)
        if column > columns:
            raise ValueError(f"column = {column}, but resources/{SAMPLES_CSV} has {columns} value column(s)")

    def refresh(self) -> None:
        if int(self.values["column"]) <= len(self.table.names):
            self.value = self.table.at(self.clock.now(), int(self.values["column"]))

    def advance(self, t: float, h: float) -> str | None:
        self.clock.advance(t, h)
        return None

    def snapshot(self) -> Any:
        return {"clock": self.clock.state()}

    def restore(self, state: Any) -> None:
        self.clock.restore(state["clock"])
