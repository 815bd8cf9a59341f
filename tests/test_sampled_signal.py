"""The sampled-signal FMUs (cosim/export/sampled_signal.py and its C twin
fmus/native/signal/sampled.c): the table is what the master's input manipulators give at every
base step, it survives its text to the bit, both FMUs give it back at the communication points
(and hold it between them), pick their column, refuse a column beyond the table and a file that
does not parse (naming it and the line, with no crash), and carry their clock through the FMU
state.
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from cosim.export.fmu_copy import with_samples
from cosim.export.sampled_signal import SAMPLES_CSV, SampleTable, read_samples, samples
from cosim.fmu_build import build
from cosim.master.manipulators import Event, InputManipulator
from cosim.master.signals import GaussianNoise, Pulse, Ramp, Step, WindowedSine
from cosim.master.slave import FMIError
from tests.fmu_support import OK, Slave, built_fmus  # noqa: F401

KINDS = ("SampledSignal", "SampledSignalNative")
H, STOP = 0.01, 3.0  # s


def manipulators() -> dict[str, InputManipulator]:
    """Two inputs with every kind of signal and the events that keep state (hold) or end others."""
    return {
        "plant_w1": InputManipulator(
            [WindowedSine(amplitude=3.2, period=0.7, start=0.5, stop=2.0), Step(amplitude=0.25, start=1.0),
             GaussianNoise(std=0.1, seed=7, sample_time=0.05, start=0.2, stop=2.5)],
            [Event(time=1.5, action="hold", until=1.8),
             Event(time=2.2, action="override", value=-1.0, until=2.4)],
        ),
        "plant_w2": InputManipulator(
            [Ramp(slope=0.5, start=0.3, stop=1.2), Pulse(amplitude=-0.4, width=0.1, period=0.3, start=1.0)],
            [Event(time=2.0, action="scale", value=2.0)],
        ),
    }


def table() -> SampleTable:
    fresh = manipulators()
    return samples({name: (lambda t, m=m: m(t, None)) for name, m in fresh.items()}, H, STOP)


def expected() -> dict[str, list[float]]:
    """The master's values of each input at n·H, from fresh manipulators called in order."""
    return {name: [m(n * H, None) for n in range(round(STOP / H) + 1)] for name, m in manipulators().items()}


def same(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def test_the_table_is_the_master_at_every_base_step_in_rows_of_change() -> None:
    tab, want = table(), expected()
    assert tab.names == ("plant_w1", "plant_w2")
    assert 10 < len(tab.times) < round(STOP / H) + 1  # rows only where a value changes
    for j, name in enumerate(tab.names, start=1):
        for n, value in enumerate(want[name]):
            assert same(tab.at(n * H, j), value), f"{name} at {n * H}"
    for i in range(1, len(tab.rows)):
        assert tab.rows[i] != tab.rows[i - 1]


def test_the_text_reads_back_to_the_same_doubles(tmp_path: Path) -> None:
    tab = table()
    path = tmp_path / SAMPLES_CSV
    path.write_text(tab.text())
    assert read_samples(path) == tab


@pytest.mark.parametrize(
    ("text", "line", "what"),
    [
        ('"t","a"\n0.0,1.0\n', 1, "header"),
        ('"time","a"\n0.0,1.0\n0.5,1e999\n', 3, "not finite"),
        ('"time","a"\n0.0,1.0\n0.0,2.0\n', 3, "does not come after"),
        ('"time","a","b"\n0.0,1.0\n', 2, "numbers"),
    ],
)
def test_a_bad_table_names_the_file_and_the_line(tmp_path: Path, text: str, line: int, what: str) -> None:
    path = tmp_path / SAMPLES_CSV
    path.write_text(text)
    with pytest.raises(ValueError, match=rf"{SAMPLES_CSV}: line {line}: .*{what}"):
        read_samples(path)


@pytest.fixture(scope="module")
def fmus(built_fmus: dict[str, Path]) -> dict[str, Path]:
    out = built_fmus["WMRPlant"].parent
    return {p.stem: p for p in build(list(KINDS), out, log=lambda _m: None)}


@pytest.mark.parametrize("kind", KINDS)
def test_each_fmu_gives_its_column_at_every_point_and_holds_between(
    fmus: dict[str, Path], tmp_path: Path, kind: str
) -> None:
    fmu = with_samples(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
    want = expected()
    for column, name in enumerate(("plant_w1", "plant_w2"), start=1):
        with Slave(fmu, name) as s:
            s.initialize(values={"column": column})
            for n, value in enumerate(want[name][:-1]):
                assert same(s.get("y"), value), f"{kind} {name} at {n * H}"
                assert s.do_step(n * H, H) == OK
        with Slave(fmu, f"{name}_coarse") as s:  # a host at 3·H: the last sample at or before t
            s.initialize(values={"column": column})
            for n in range(0, len(want[name]) - 3, 3):
                assert same(s.get("y"), want[name][n])
                assert s.do_step(n * H, 3 * H) == OK


@pytest.mark.parametrize("kind", KINDS)
def test_a_column_beyond_the_table_is_refused(fmus: dict[str, Path], tmp_path: Path, kind: str) -> None:
    fmu = with_samples(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
    with Slave(fmu, "w") as s:
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.set({"column": 3})
        try:  # the native layer returns fmi2Error, the pythonfmu one logs it; both then discard
            s.fmu.exitInitializationMode()
        except FMICallException:
            assert kind == "SampledSignalNative"
        assert any("column = 3" in m and "2 value column" in m for m in s.logged()), s.logged()
        assert s.do_step(0.0, H) != OK


@pytest.mark.parametrize("kind", KINDS)
def test_a_bad_file_fails_the_instantiation_with_its_line(
    fmus: dict[str, Path], tmp_path: Path, kind: str
) -> None:
    fmu = with_samples(fmus[kind], '"time","a"\n0.0,1.0\n0.5,oops\n', tmp_path / f"{kind}.fmu")
    why = r"(?s)fmi2Instantiate .*resources/samples\.csv: line 3: expected 2 numbers separated by commas"
    with pytest.raises(FMIError, match=why):
        Slave(fmu, "w")


@pytest.mark.parametrize("kind", KINDS)
def test_the_clock_travels_in_the_fmu_state(fmus: dict[str, Path], tmp_path: Path, kind: str) -> None:
    fmu = with_samples(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
    want = expected()["plant_w2"]
    with Slave(fmu, "w") as s:
        s.initialize(values={"column": 2})
        for n in range(120):
            assert s.do_step(n * H, H) == OK
        state = s.fmu.getFMUstate()
        later = []
        for n in range(120, 200):
            later.append(s.get("y"))
            assert s.do_step(n * H, H) == OK
        s.fmu.setFMUstate(state)
        again = []
        for n in range(120, 200):
            again.append(s.get("y"))
            assert s.do_step(n * H, H) == OK
        s.fmu.freeFMUstate(state)
    assert all(same(a, b) for a, b in zip(later, again, strict=True))
    assert all(same(a, b) for a, b in zip(later, want[120:200], strict=True))


#: samples.csv texts at the edges of the grammar (cosim/export/sampled_signal.py), each with
#: whether it is a table: rows at t = 0, 1, 2 where it is.
EDGES = {
    "plain": ('"time","y"\n0.0,1.0\n1.0,2.5\n2.0,-3.0\n', True),
    "CR LF": ('"time","y"\r\n0.0,1.0\r\n1.0,2.5\r\n', True),
    "no final newline": ('"time","y"\n0.0,1.0\n1.0,2.5', True),
    "blank lines": ('"time","y"\n\n0.0,1.0\n\r\n1.0,2.5\n\n', True),
    "header only": ('"time","y"\n', True),
    "forms of numbers": ('"time","y"\n+0,.5\n1.,1E3\n2e0,-1e-400\n', True),
    "a name of punctuation": ('"time","w(t) [N]"\n0.0,1.0\n', True),
    "hexadecimal": ('"time","y"\n0.0,0x10\n', False),
    "an underscore": ('"time","y"\n0.0,1_0\n', False),
    "a space before": ('"time","y"\n0.0, 1.0\n', False),
    "a space after": ('"time","y"\n0.0,1.0 \n', False),
    "a tab": ('"time","y"\n0.0,1.0\t\n', False),
    "a trailing comma": ('"time","y"\n0.0,1.0,\n', False),
    "too few numbers": ('"time","a","b"\n0.0,1.0\n', False),
    "not finite": ('"time","y"\n0.0,1e400\n', False),
    "nan": ('"time","y"\n0.0,nan\n', False),
    "a number too long": ('"time","y"\n0.0,' + "1" * 65 + "\n", False),
    "a non-ASCII digit": ('"time","y"\n0.0,\u0661\n', False),
    "a NUL": ('"time","y"\n0.0,1.0\0\n', False),
    "CR line ends only": ('"time","y"\r0.0,1.0\r', False),
    "a comma in a name": ('"time","a,b"\n0.0,1.0,2.0\n', False),
    "a quote in a name": ('"time","a""b"\n0.0,1.0\n', False),
    "a space before the header": (' "time","y"\n0.0,1.0\n', False),
    "no columns": ('"time"\n0.0\n', False),
    "empty": ("", False),
    "time going back": ('"time","y"\n1.0,1.0\n0.5,2.0\n', False),
}


def verdict(text: str) -> str:
    """'line N: <first two words>' of read_samples' refusal of ``text``, or 'ok'."""
    import re
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / SAMPLES_CSV
        path.write_bytes(text.encode("utf-8"))
        try:
            read_samples(path)
        except ValueError as exc:
            found = re.search(r"line (\d+): (\S+ \S+)", str(exc))
            assert found, exc
            return f"line {found.group(1)}: {found.group(2)}"
    return "ok"


@pytest.mark.parametrize("case", sorted(EDGES))
def test_both_twins_accept_and_refuse_the_same_files(
    fmus: dict[str, Path], tmp_path: Path, case: str
) -> None:
    import re

    text, is_table = EDGES[case]
    python = verdict(text)
    assert (python == "ok") == is_table, python
    fmu = with_samples(fmus["SampledSignalNative"], text, tmp_path / "native.fmu")
    try:
        slave = Slave(fmu, "w")
    except FMIError as exc:
        found = re.search(r"line (\d+): (\S+ \S+)", str(exc))
        assert found, str(exc)
        assert f"line {found.group(1)}: {found.group(2)}" == python
        return
    assert python == "ok", f"the C twin took what Python refused ({python})"
    path = tmp_path / SAMPLES_CSV
    path.write_bytes(text.encode("utf-8"))
    table = read_samples(path)
    with slave as s:
        s.initialize()
        for n in range(3):
            assert same(s.get("y"), table.at(float(n))), n
            assert s.do_step(float(n), 1.0) == OK


def test_the_native_twin_reads_the_table_in_a_comma_decimal_locale(
    fmus: dict[str, Path], tmp_path: Path
) -> None:
    """A host that set LC_NUMERIC to a locale with a decimal comma (as Qt applications do) gets
    the same doubles: a child process sets de_DE's, built here with localedef, and reads the
    table through fmpy."""
    import shutil
    import subprocess
    import sys

    if shutil.which("localedef") is None or not Path("/usr/share/i18n/locales/de_DE").exists():
        pytest.skip("no localedef or no de_DE locale source here to build a comma-decimal locale")
    locales = tmp_path / "locales"
    locales.mkdir()
    made = subprocess.run(["localedef", "-i", "de_DE", "-f", "UTF-8", str(locales / "de_DE.UTF-8")],
                          capture_output=True, text=True)
    if made.returncode not in (0, 1) or not (locales / "de_DE.UTF-8").exists():
        pytest.skip(f"localedef could not build de_DE.UTF-8: {made.stderr[-300:]}")
    tab = table()
    fmu = with_samples(fmus["SampledSignalNative"], tab.text(), tmp_path / "w.fmu")
    child = f"""
import locale, sys
sys.path.insert(0, {str(Path(__file__).resolve().parent.parent)!r})
locale.setlocale(locale.LC_NUMERIC, "de_DE.UTF-8")
assert locale.localeconv()["decimal_point"] == ","
from tests.fmu_support import Slave
with Slave({str(fmu)!r}, "w") as s:
    s.initialize(values={{"column": 1}})
    for n in range({round(STOP / H)}):
        print(repr(s.get("y")))
        s.do_step(n * {H!r}, {H!r})
"""
    done = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=120,
                          env={"LOCPATH": str(locales), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr[-2000:]
    got = [float(line) for line in done.stdout.split()]
    want = expected()["plant_w1"][: len(got)]
    assert len(got) == round(STOP / H) and all(same(a, b) for a, b in zip(got, want, strict=True))


#: Resource locations fmi2Instantiate is given, and whether the native twin takes them: file URIs
#: of a local folder only (any case of the scheme); none at all is an empty table.
LOCATIONS = {
    "{uri}": True, "FILE:{path}": True, "file://localhost{path}": True, "file:{path}": True, "": True,
    "http://example.org/r/": False, "file://server/share/r": False, "file:": False,
    "{uri}?query": False, "file://{path}%00x": False,
}


def test_the_native_twin_takes_file_uris_of_local_folders_only(fmus: dict[str, Path], tmp_path: Path) -> None:
    import ctypes

    folder = tmp_path / "resources"
    folder.mkdir()
    (folder / SAMPLES_CSV).write_text('"time","y"\n0.0,4.5\n')
    with zipfile.ZipFile(fmus["SampledSignalNative"]) as z:
        guid = read_guid(z.read("modelDescription.xml"))
        so = tmp_path / "SampledSignalNative.so"
        so.write_bytes(z.read("binaries/linux64/SampledSignalNative.so"))
    lib = ctypes.CDLL(str(so))
    text = ctypes.c_char_p
    logger_type = ctypes.CFUNCTYPE(None, ctypes.c_void_p, text, ctypes.c_int, text, text)
    messages: list[str] = []
    logger = logger_type(lambda _env, _name, _status, _category, message: messages.append(message.decode()))

    class Callbacks(ctypes.Structure):
        _fields_ = [("logger", logger_type), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                    ("finished", ctypes.c_void_p), ("env", ctypes.c_void_p)]

    callbacks = Callbacks(logger, None, None, None, None)
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    for pattern, taken in LOCATIONS.items():
        location = pattern.format(uri=folder.as_uri(), path=str(folder))
        messages.clear()
        c = lib.fmi2Instantiate(b"w", 1, guid.encode(), location.encode(), ctypes.byref(callbacks), 0, 1)
        assert bool(c) == taken, (location, messages)
        if c:
            lib.fmi2FreeInstance(ctypes.c_void_p(c))
        else:
            assert any("is not a file URI of a local folder" in m for m in messages), (location, messages)


def read_guid(description: bytes) -> str:
    import xml.etree.ElementTree as ET

    return ET.fromstring(description).get("guid", "")
