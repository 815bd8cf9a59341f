"""The wmr-cosim command line: a run writes a whole results folder; bad input writes nothing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.results.writer import read_results
from tests.conftest import SCENARIOS

SHORT = """
[scenario]
name = "short"
stop_time = 3.0
[plant.initial_state]
value = [0.0, -0.2, 0.1, 0.1, 0.0]
[controller]
kind = "mh_hinf"
[[disturbance]]
input = "w1"
kind = "step"
amplitude = 5.0
start = 1.0
"""


def test_run_writes_results_metrics_and_figures(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    out = tmp_path / "out"
    assert main(["run", str(scenario), "--engine", "python", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "fig3_trajectory.png",
        "fig4_errors_torques.png",
        "fig5_gamma_lyapunov.png",
        "metrics.json",
        "results.csv",
    ]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is True and metrics["rows"] == 301 and metrics["engine"] == "python"
    assert metrics["sampling_instants"] == 16 and metrics["limit_held"] is True
    cols = read_results(out)
    assert np.allclose(cols["plant.w1"][cols["time"] >= 1.0], 5.0)
    assert "short" in capsys.readouterr().out  # the summary


def test_same_scenario_twice_gives_identical_results(tmp_path: Path) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    for name in ("a", "b"):
        assert (
            main(
                [
                    "run",
                    str(scenario),
                    "--engine",
                    "python",
                    "--out",
                    str(tmp_path / name),
                    "--quiet",
                    "--no-figures",
                ]
            )
            == 0
        )
    a, b = read_results(tmp_path / "a"), read_results(tmp_path / "b")
    for name in a:
        if name != "controller.solve_time":
            assert np.array_equal(a[name], b[name], equal_nan=True), name
    # byte for byte, once the solve times (wall-clock) are blanked out
    texts = []
    for name in ("a", "b"):
        lines = (tmp_path / name / "results.csv").read_text().splitlines()
        i = lines[0].split(",").index('"controller.solve_time"')
        texts.append([",".join(f if j != i else "" for j, f in enumerate(line.split(","))) for line in lines])
    assert texts[0] == texts[1]
    timing = {"wall_time", "controller_time", "plant_time", "real_time_factor", "solve_time"}
    ma, mb = (json.loads((tmp_path / n / "metrics.json").read_text()) for n in ("a", "b"))
    assert {k: v for k, v in ma.items() if k not in timing} == {k: v for k, v in mb.items() if k not in timing}  # noqa: E501


def test_bad_scenario_exits_2_with_one_line_and_writes_nothing(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SHORT.replace('kind = "mh_hinf"', 'kind = "mh_hinf"\nr_c = -1.0'))
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cosim.cli",
            "run",
            str(SCENARIOS / "paper_fig4.toml"),
            str(bad),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and "controller.r_c" in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()  # validated before anything ran: the good scenario did not run either


def test_missing_file_exits_2(tmp_path: Path, capsys) -> None:
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


@pytest.mark.slow
def test_compare_writes_a_table_and_an_overlay(tmp_path: Path) -> None:
    paths = []
    for name, kind in (("mh", "mh_hinf"), ("dfl", "dfl")):
        path = tmp_path / f"{name}.toml"
        path.write_text(
            SHORT.replace('name = "short"', f'name = "{name}"').replace(
                'kind = "mh_hinf"', f'kind = "{kind}"'
            )
        )
        paths.append(str(path))
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--engine", "python", "--out", str(out), "--quiet"]) == 0
    table = (out / "comparison.md").read_text().splitlines()
    rows = [line for line in table if line.startswith("| mh ") or line.startswith("| dfl ")]
    assert len(rows) == 2 and "RMS e_p all" in table[2]
    mh_peak = json.loads((out / "mh" / "metrics.json").read_text())["peak_tau_commanded"]
    assert f"{mh_peak:.4g} N·m" in rows[0]
    assert (out / "compare_errors_torques.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_sigterm_leaves_a_folder_that_says_it_is_incomplete(tmp_path: Path) -> None:
    """A run stopped by SIGTERM: exit 130, the rows so far valid, metrics.json complete = false."""
    import signal
    import time

    scenario = tmp_path / "long.toml"
    scenario.write_text(SHORT.replace("stop_time = 3.0", "stop_time = 60.0"))
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--engine", "python", "--out", str(out),
         "--quiet", "--no-figures"],
        stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 60
    while not any(p.joinpath("results.csv").exists() for p in tmp_path.glob(".out.partial-*")):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    time.sleep(1.0)  # some rows in
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "incomplete" in err and "Traceback" not in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["complete"] is False and "KeyboardInterrupt" in metrics["error"]
    cols = read_results(out)
    assert 0 < len(cols["time"]) < 6001 and np.allclose(np.diff(cols["time"]), 0.01)
    assert not list(tmp_path.glob(".out.partial-*"))  # the staging folder was moved into place


def test_a_folder_that_is_not_a_results_folder_is_never_replaced(tmp_path: Path, capsys) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["run", str(scenario), "--engine", "python", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "not a results folder" in err and "notes.txt" in err
    assert (out / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert not list(tmp_path.glob(".mine.partial-*"))


def test_export_ssp_writes_an_archive_or_refuses_in_one_line(tmp_path: Path, capsys) -> None:
    loop = tmp_path / "loop.toml"
    loop.write_text(SHORT[: SHORT.index("[[disturbance]]")])
    fmus = tmp_path / "fmus"
    assert main(["export-ssp", str(loop), "-o", str(tmp_path / "loop.ssp"), "--fmu-dir", str(fmus)]) == 0
    import zipfile

    names = set(zipfile.ZipFile(tmp_path / "loop.ssp").namelist())
    assert names == {"SystemStructure.ssd", "resources/WMRPlant.fmu", "resources/MHHinfController.fmu"}
    disturbed = tmp_path / "short.toml"
    disturbed.write_text(SHORT)  # its step on w1 travels as a SignalSource component, its own copy
    assert main(["export-ssp", str(disturbed), "-o", str(tmp_path / "d.ssp"), "--fmu-dir", str(fmus)]) == 0
    names = set(zipfile.ZipFile(tmp_path / "d.ssp").namelist())
    assert "resources/SignalSource_plant_w1.fmu" in names
    faulty = tmp_path / "faulty.toml"  # an event on a connected input: no place in an SSP
    faulty.write_text(SHORT + '[[event]]\ntime = 1.0\ntarget = "plant.tau1"\naction = "scale"\nvalue = 0.5\n')
    capsys.readouterr()
    assert main(["export-ssp", str(faulty), "-o", str(tmp_path / "f.ssp"), "--fmu-dir", str(fmus)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "faulty.toml" in err[0] and "plant.tau1, which a connection feeds" in err[0]
    assert not (tmp_path / "f.ssp").exists()
