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
        ('"time","a"\n0.0,1.0\n0.5,nan\n', 3, "finite"),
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


def with_table(fmu: Path, text: str, target: Path) -> Path:
    """``fmu`` with ``resources/samples.csv`` replaced by ``text``."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w") as dst:
        for item in src.infolist():
            if item.filename != f"resources/{SAMPLES_CSV}":
                dst.writestr(item, src.read(item))
        dst.writestr(f"resources/{SAMPLES_CSV}", text)
    return target


@pytest.mark.parametrize("kind", KINDS)
def test_each_fmu_gives_its_column_at_every_point_and_holds_between(
    fmus: dict[str, Path], tmp_path: Path, kind: str
) -> None:
    fmu = with_table(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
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
    fmu = with_table(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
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
    fmu = with_table(fmus[kind], '"time","a"\n0.0,1.0\n0.5,oops\n', tmp_path / f"{kind}.fmu")
    why = r"(?s)fmi2Instantiate .*resources/samples\.csv: line 3: expected 2 (finite )?numbers"
    with pytest.raises(FMIError, match=why):
        Slave(fmu, "w")


@pytest.mark.parametrize("kind", KINDS)
def test_the_clock_travels_in_the_fmu_state(fmus: dict[str, Path], tmp_path: Path, kind: str) -> None:
    fmu = with_table(fmus[kind], table().text(), tmp_path / f"{kind}.fmu")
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
