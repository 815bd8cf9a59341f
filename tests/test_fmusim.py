"""The native FMUs in fmusim (the Modelica Reference-FMUs' simulator, a C host that nobody on this
project wrote), under an environment of PATH (/usr/bin:/bin) alone: the robot and the controller
give what fmpy gives in fmusim's order of calls, to the 16 digits fmusim writes (``%.16g``).

fmusim's co-simulation loop (``fmusim/FMI2CSSimulation.c``, ``FMI2CSSimulate``, v0.0.39): the
inputs of t are set before ``fmi2DoStep(t, h)``, and the outputs read after it are recorded at
t + h; the outputs of t0 after initialisation. Its points are t0 + n·interval and each step is
the difference of two of them (``nextCommunicationPoint - time``), which the fmpy side repeats.
Skipped, with the reason, where there is no fmusim (``$FMUSIM``, or ``fmusim`` on the PATH; CI
has none; docs/import_guide.md says how it was built here).
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import pytest

from cosim.export.tools import find_binary
from cosim.fmu_build import build
from tests.fmu_support import OK, Slave, built_fmus  # noqa: F401


def fmusim() -> Path | None:
    return find_binary("FMUSIM", "fmusim")


pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(fmusim() is None, reason="no fmusim: set $FMUSIM (docs/import_guide.md)")]

MEASUREMENTS = [(0.2 * k, 0.1 + 0.02 * k, -1.0 + 0.03 * k, 0.4 + 0.01 * k, 0.6 - 0.005 * k, 0.4 - 0.01 * k)
                for k in range(11)]  # t, x, y, phi, v, omega near the eight's start


def run_fmusim(fmu: Path, tmp: Path, interval: float, stop: float, *options: str) -> list[dict[str, float]]:
    out = tmp / f"{fmu.stem}.csv"
    exe = fmusim()
    assert exe is not None
    done = subprocess.run(
        [str(exe), "--interface-type", "cs", "--stop-time", repr(stop), "--output-interval", repr(interval),
         *options, "--output-file", str(out), str(fmu)],
        capture_output=True, text=True, timeout=300, env={"PATH": "/usr/bin:/bin"}, cwd=tmp,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    with out.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def as_written(value: float) -> float:
    """``value`` as fmusim writes it: 16 significant digits."""
    return float(f"{value:.16g}")


def test_the_robot_in_fmusim_is_fmpys(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    fmu = build(["WMRPlantNative"], built_fmus["WMRPlant"].parent, log=lambda _m: None)[0]
    torque = ("--start-value", "tau1", "1.0", "--start-value", "tau2", "0.5")
    rows = run_fmusim(fmu, tmp_path, 0.01, 2.0, *torque)
    states = ("x", "y", "phi", "v", "omega")
    with Slave(fmu, "fmpy") as s:
        s.initialize(values={"tau1": 1.0, "tau2": 0.5})
        for n, row in enumerate(rows):
            assert row["time"] == pytest.approx(n * 0.01, abs=1e-12)
            assert {v: row[v] for v in states} == {v: as_written(float(s.get(v))) for v in states}, n
            if n < len(rows) - 1:  # its step is the difference of two points, each t0 + n·interval
                assert s.do_step(n * 0.01, (n + 1) * 0.01 - n * 0.01) == OK
    assert rows[-1]["x"] != 0.0


def test_the_controller_in_fmusim_is_fmpys_in_its_order(built_fmus: dict[str, Path], tmp_path: Path) -> None:
    fmu = build(["MHHinfControllerNative"], built_fmus["WMRPlant"].parent, log=lambda _m: None)[0]
    names = ("x", "y", "phi", "v", "omega")
    table = tmp_path / "measurements.csv"
    lines = ["time,x,y,phi,v,omega", *(",".join(repr(v) for v in r) for r in MEASUREMENTS)]
    table.write_text("\n".join(lines) + "\n")
    rows = run_fmusim(fmu, tmp_path, 0.2, 2.0, "--input-file", str(table))
    outputs = ("tau1", "tau2", "gamma", "x_d", "y_d", "eps")
    with Slave(fmu, "fmpy") as s:
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        s.set(dict(zip(names, MEASUREMENTS[0][1:], strict=True)))
        s.exit_initialization_mode()
        expected = [{v: as_written(float(s.get(v))) for v in outputs}]
        for k, (_, *measured) in enumerate(MEASUREMENTS[:-1]):
            s.set(dict(zip(names, measured, strict=True)))
            assert s.do_step(k * 0.2, (k + 1) * 0.2 - k * 0.2) == OK, k
            expected.append({v: as_written(float(s.get(v))) for v in outputs})
    assert len(rows) == len(expected)
    for k, (row, want) in enumerate(zip(rows, expected, strict=True)):
        assert {v: row[v] for v in outputs} == want, k
    assert len({row["tau1"] for row in rows}) > 3  # the torque moved with the measurements
