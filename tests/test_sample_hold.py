"""sample_hold = 1 on the MH-H∞ controller FMUs (pythonfmu and native): between sampling
instants the outputs of the last instant are held whatever the inputs do; at the instant itself
new inputs still replace the evaluation (roll-back, one LMI); with 0, direct feedthrough at every
communication point. (The closed loops: tests/test_libcosim.py.)
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.fmu_build import build
from cosim.master.slave import FMIError
from tests.fmu_support import OK, Slave, built_fmus  # noqa: F401
from tests.test_fmus import measurement

pytestmark = pytest.mark.slow  # the native FMU is compiled first (6 s)

H = 0.05  # s, the master's step: four per sampling interval Ts = 0.2 s
NAMES = ("MHHinfController", "MHHinfControllerNative")


@pytest.fixture(scope="module")
def fmu_dir(built_fmus: dict[str, Path]) -> Path:
    folder = built_fmus["WMRPlant"].parent
    build(["MHHinfControllerNative"], folder, log=lambda _m: None)
    return folder


def torques(fmu: Path, hold: int) -> list[tuple[float, float, int]]:
    """(tau1, at the instant after new inputs, solves) at t = 0, h, 2h, …, 8h (two sampling
    instants and the points between), the inputs changing at every point."""
    out = []
    with Slave(fmu, "c") as c:
        c.initialize(values={"sample_hold": hold})
        for n in range(9):
            c.set(measurement(n))
            first = c.get("tau1")
            c.set(measurement(n + 20))  # the inputs change again at the same point
            out.append((first, c.get("tau1"), c.get("solves")))
            assert c.do_step(n * H, H) == OK
    return out


@pytest.mark.parametrize("name", NAMES)
def test_outputs_are_held_between_sampling_instants_and_replaced_at_them(fmu_dir: Path, name: str) -> None:
    held, fed = torques(fmu_dir / f"{name}.fmu", 1), torques(fmu_dir / f"{name}.fmu", 0)
    for n, (first, second, solves) in enumerate(held):
        if n % 4 == 0:  # a sampling instant: the newest inputs win, one LMI instance set per evaluation
            assert second != first and solves >= 1
            assert (first, second) == fed[n][:2]  # as without the hold
        else:  # between: the torque of the last instant's final inputs, whatever the inputs now
            assert first == second == held[n - n % 4][1]
            assert solves == held[n - n % 4][2]  # every output is held, the solve count with it
    assert any(fed[n][0] != fed[n - n % 4][1] for n in range(9) if n % 4)  # without it, it moves


@pytest.mark.parametrize("name", NAMES)
def test_sample_hold_takes_0_or_1(fmu_dir: Path, name: str) -> None:
    """Refused, naming the variable: the native FMU at the call (fmi2Error), the pythonfmu one
    in its log (and it discards the next step)."""
    with Slave(fmu_dir / f"{name}.fmu", "c") as c:
        try:
            c.initialize(values={"sample_hold": 2})
        except FMIError as exc:
            assert "sample_hold must be 0 or 1" in str(exc)
        else:
            assert any("sample_hold" in m for m in c.logged())
