"""Tests of cosim.results.writer: CSV format, exact round trip, atomic replacement, abort."""

from __future__ import annotations

import json
import math
import os
import stat
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.results.writer import COLUMNS, UNITS, ResultsWriter, read_results

STATUS = COLUMNS.index("controller.status")


def _rows(n: int, seed: int = 0) -> np.ndarray:
    """(n, len(COLUMNS)) rows of awkward floats, with integer status."""
    rng = np.random.default_rng(seed)
    rows = rng.standard_normal((n, len(COLUMNS))) * 10.0 ** rng.integers(-300, 300, (n, len(COLUMNS)))
    rows[:, 0] = np.arange(n) * 0.01
    rows[:, STATUS] = rng.integers(0, 32, n)
    return rows


def _bits(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.int64)


def _leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_columns_and_units_agree() -> None:
    assert COLUMNS[0] == "time" and len(COLUMNS) == 34 and len(set(COLUMNS)) == 34
    assert list(UNITS) == list(COLUMNS)
    assert UNITS["plant.w1"] == "N" and UNITS["plant.w2"] == "N·m"
    assert UNITS["controller.phi_d"] == "rad" and UNITS["controller.solve_time"] == "s"
    assert UNITS["reference.v_d"] == "m/s"
    assert COLUMNS[-5:] == tuple(f"reference.{a}_d" for a in ("x", "y", "phi", "v", "omega"))


def test_header_is_quoted_and_status_is_integer(tmp_path: Path) -> None:
    row = [0.1] * len(COLUMNS)
    row[STATUS] = 5.0
    with ResultsWriter(tmp_path / "run") as w:
        w.add_row(row)
        w.commit({})
    lines = (tmp_path / "run" / "results.csv").read_text().splitlines()
    assert lines[0] == ",".join(f'"{c}"' for c in COLUMNS)
    fields = lines[1].split(",")
    assert fields[STATUS] == "5" and fields[0] == "0.1"
    cols = read_results(tmp_path / "run")
    assert cols["controller.status"].dtype == np.int64 and cols["controller.status"][0] == 5


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    rows = _rows(300)
    rows[3, 1] = -0.0
    rows[4, 2] = 5e-324
    rows[5, 3] = np.nextafter(1.0, 2.0)
    rows[6, 4] = math.nan
    rows[7, 5] = -math.inf
    with ResultsWriter(tmp_path / "run", flush_every=7) as w:
        for r in rows:
            w.add_row(r)
        w.commit({"note": "x"})
    cols = read_results(tmp_path / "run" / "results.csv")
    assert list(cols) == list(COLUMNS)
    for j, name in enumerate(COLUMNS):
        if name == "controller.status":
            assert np.array_equal(cols[name], rows[:, j].astype(np.int64))
        else:
            nan = np.isnan(rows[:, j])
            assert np.array_equal(np.isnan(cols[name]), nan)
            assert np.array_equal(_bits(cols[name][~nan]), _bits(rows[~nan, j])), name


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(allow_nan=False), min_size=1, max_size=20))
def test_round_trip_property(values: list[float]) -> None:
    with tempfile.TemporaryDirectory() as d:
        with ResultsWriter(Path(d) / "r", columns=("time", "plant.x")) as w:
            for v in values:
                w.add_row([0.0, v])
            w.commit({})
        back = read_results(Path(d) / "r")["plant.x"]
    assert np.array_equal(_bits(back), _bits(np.array(values)))


def test_rows_that_share_values_with_the_row_before_are_written_right(tmp_path: Path) -> None:
    """A row keeps the text of values that are the very objects of the row before (held
    outputs); new objects, values changed in place and integer columns are written anew."""
    held = [0.1 + 0.2, -0.0, 5e-324]
    scalar = np.array(2.5)  # an array changed in place between rows
    status = 3.0
    rows_in = []
    with ResultsWriter(tmp_path / "run", columns=("time", "a", "b", "c", "d", "controller.status")) as w:
        for k in range(6):
            row = [k * 0.01, *held, scalar, status]
            w.add_row(row)
            rows_in.append([float(v) for v in row])
            if k == 1:
                held[0] = 0.0  # a new object where the row before had 0.30000000000000004
            if k == 2:
                held[1] = 0.0  # equal to -0.0, but another text
            if k == 3:
                scalar[()] = -7.25
                status = 4.0
        w.commit({})
    cols = read_results(tmp_path / "run")
    back = np.column_stack([cols[n] for n in cols])
    assert np.array_equal(_bits(back), _bits(np.array(rows_in)))
    text = (tmp_path / "run" / "results.csv").read_text().splitlines()
    assert text[1].split(",")[2] == "-0.0" and text[4].split(",")[2] == "0.0"
    assert [line.split(",")[5] for line in text[1:]] == ["3", "3", "3", "3", "4", "4"]


def test_add_row_checks_length_and_integers(tmp_path: Path) -> None:
    with ResultsWriter(tmp_path / "run") as w:
        with pytest.raises(ValueError, match="expected 34"):
            w.add_row([0.0] * (len(COLUMNS) - 1))
        row = [0.0] * len(COLUMNS)
        row[STATUS] = 1.5
        with pytest.raises(ValueError, match="integers"):
            w.add_row(row)
        w.commit({})
    assert read_results(tmp_path / "run")["time"].size == 0
    with pytest.raises(RuntimeError):
        w.add_row([0.0] * len(COLUMNS))


def test_commit_replaces_old_folder_whole(tmp_path: Path) -> None:
    target = tmp_path / "run"
    target.mkdir()
    (target / "marker.png").write_text("old")  # a figure of the earlier run: gone after the commit
    (target / "results.csv").write_text("old")
    w = ResultsWriter(target)
    for r in _rows(10):
        w.add_row(r)
    # while the run is going, the old folder is untouched and the rows go to a hidden sibling
    assert (target / "marker.png").read_text() == "old"
    assert w.staging.parent == tmp_path and w.staging.name.startswith(".run.partial-")

    def figures(folder: Path) -> None:
        assert folder == w.staging
        (folder / "fig.png").write_bytes(b"png")

    w.commit({"peak": np.float64(3.5), "gamma": {"min": math.nan}}, figures)
    assert sorted(p.name for p in target.iterdir()) == ["fig.png", "metrics.json", "results.csv"]
    assert _leftovers(tmp_path) == []
    metrics = json.loads((target / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert metrics == {"peak": 3.5, "gamma": {"min": None}, "complete": True, "rows": 10}
    assert read_results(target)["time"].size == 10


def test_abort_keeps_rows_and_marks_incomplete(tmp_path: Path) -> None:
    target = tmp_path / "run"
    target.mkdir()
    (target / "marker.png").write_text("old")
    rows = _rows(25)
    w = ResultsWriter(target)
    for r in rows:
        w.add_row(r)
    w.abort({"wall_time": 1.0}, error="solver exploded")
    assert not (target / "marker.png").exists()
    assert _leftovers(tmp_path) == []
    metrics = json.loads((target / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["error"] == "solver exploded"
    assert metrics["rows"] == 25 and metrics["wall_time"] == 1.0
    cols = read_results(target)
    assert np.array_equal(_bits(cols["plant.x"]), _bits(rows[:, 1]))


def test_exception_in_context_aborts_with_its_text(tmp_path: Path) -> None:
    with pytest.raises(ZeroDivisionError), ResultsWriter(tmp_path / "run") as w:
        w.add_row(_rows(1)[0])
        w.add_row(_rows(1)[0])
        raise ZeroDivisionError("step 3 failed")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["complete"] is False and "step 3 failed" in metrics["error"]
    assert read_results(tmp_path / "run")["time"].size == 2


def test_leaving_without_commit_is_incomplete(tmp_path: Path) -> None:
    with ResultsWriter(tmp_path / "run") as w:
        w.add_row(_rows(1)[0])
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["complete"] is False


def test_failing_figures_abort_and_propagate(tmp_path: Path) -> None:
    def figures(folder: Path) -> None:
        raise OSError("disk full")

    w = ResultsWriter(tmp_path / "run")
    w.add_row(_rows(1)[0])
    with pytest.raises(OSError, match="disk full"):
        w.commit({"a": 1}, figures)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["complete"] is False and "disk full" in metrics["error"] and metrics["a"] == 1
    with pytest.raises(RuntimeError):
        w.commit({})


def test_read_results_rejects_ragged_rows(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_text('"time","plant.x"\n0.0,1.0\n0.01\n')
    with pytest.raises(ValueError, match=":3:"):
        read_results(path)


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o027, 0o077])
def test_results_folder_follows_the_umask(tmp_path: Path, umask: int) -> None:
    """The results folder gets 0o777 less the umask, as ``mkdir`` gives any folder (it was
    always 0o700, the mode of the temporary folder it was staged in), and so do its files
    (0o666 less the umask); committed or aborted alike."""
    previous = os.umask(umask)
    try:
        committed = tmp_path / "ok"
        with ResultsWriter(committed) as writer:
            writer.add_row(_rows(1)[0])
            writer.commit({})
        replaced = tmp_path / "ok"  # a second run into the same folder: the replacement too
        with ResultsWriter(replaced) as writer:
            writer.commit({})
        aborted = tmp_path / "failed"
        with ResultsWriter(aborted) as writer:
            writer.abort(error="test")
    finally:
        os.umask(previous)
    for folder in (replaced, aborted):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~umask, folder
        for name in ("results.csv", "metrics.json"):
            assert stat.S_IMODE((folder / name).stat().st_mode) == 0o666 & ~umask, name
    assert _leftovers(tmp_path) == []
