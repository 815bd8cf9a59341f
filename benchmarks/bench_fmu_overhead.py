"""Per-call overhead of the FMUs through fmpy against the same objects called directly.

    python benchmarks/bench_fmu_overhead.py [--calls 2000] [--repeat 5]

For each FMU, one communication point as a master does it (set inputs, get outputs,
fmi2DoStep) against the wrapped Python object doing the same work, timed in the same run,
interleaved; reports medians over the repeats of the mean time per call and their ratio.
The MH-H∞ controller is stepped at 0.01 s between sampling instants (no LMI solve), so
the figure is the adapter's overhead, not the solver's. Builds the FMUs if needed.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cosim.fmu_build import DEFAULT_OUT, build
from cosim.master.slave import Slave
from fmu_controller.config import DFL_GAIN_SETS, MHHinfConfig
from fmu_controller.dfl import DFLController
from fmu_controller.mh_hinf import MovingHorizonHinf
from plant_models import Robot, RobotParameters
from references.flat import EightReference

STATE = ["x", "y", "phi", "v", "omega"]
P = RobotParameters()


def per_call(fn: Callable[[int], None], calls: int, offset: int) -> float:
    """Mean wall time of fn(offset), fn(offset + 1), … over ``calls`` calls [s]."""
    start = time.perf_counter()
    for i in range(offset, offset + calls):
        fn(i)
    return (time.perf_counter() - start) / calls


def bench_plant(fmu_dir: Path, calls: int) -> tuple[Callable[[int], None], Callable[[int], None], Slave]:
    slave = Slave(fmu_dir / "WMRPlant.fmu", "plant")
    slave.instantiate()
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set(["v0"], [0.3])
    slave.exit_initialization_mode()
    robot = Robot(P, [0, 0, 0, 0.3, 0])
    outputs = [*STATE, "tau1_applied", "tau2_applied"]

    def via_fmu(i: int) -> None:
        slave.set(["tau1", "tau2", "w1", "w2"], [0.1, 0.05, 0.0, 0.0])
        slave.get(outputs)
        slave.do_step(i * 0.01, 0.01)

    def direct(i: int) -> None:
        robot.set_inputs(np.array([0.1, 0.05]), np.zeros(2))
        _ = (*robot.xi, *robot.tau_applied)
        robot.do_step(0.01)

    return via_fmu, direct, slave


def bench_controller(fmu_dir: Path, kind: str) -> tuple[Callable[[int], None], Callable[[int], None], Slave]:
    name = "MHHinfController" if kind == "mh_hinf" else "DFLController"
    slave = Slave(fmu_dir / f"{name}.fmu", "controller")
    slave.instantiate()
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    if kind == "mh_hinf":
        slave.set(["Ts"], [1e6])  # one sampling instant at t = 0, none during the benchmark
    slave.exit_initialization_mode()
    reference = EightReference(P)
    xi0 = reference.at(0.0)[0]
    obj = (
        MovingHorizonHinf(MHHinfConfig(Ts=1e6), reference, P)
        if kind == "mh_hinf"
        else DFLController(DFL_GAIN_SETS["A"], reference, P)
    )
    outputs = [
        "tau1",
        "tau2",
        "x_d",
        "y_d",
        "phi_d",
        "v_d",
        "omega_d",
        "status",
        "gamma",
        "eps",
        "lyapunov_ratio",
        "solve_time",
    ]

    def via_fmu(i: int) -> None:
        slave.set(STATE, list(xi0 + 1e-3))
        slave.get(outputs)
        slave.do_step(i * 0.01, 0.01)

    def direct(i: int) -> None:
        obj.evaluate(i * 0.01, xi0 + 1e-3)

    return via_fmu, direct, slave


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    build(["WMRPlant", "MHHinfController", "DFLController"], DEFAULT_OUT, log=lambda _m: None)
    print(f"{'FMU':<18}{'via fmpy [µs/call]':>20}{'direct [µs/call]':>18}{'overhead [µs]':>15}{'ratio':>8}")
    for label, make in (
        ("WMRPlant", lambda: bench_plant(DEFAULT_OUT, args.calls)),
        ("MHHinfController", lambda: bench_controller(DEFAULT_OUT, "mh_hinf")),
        ("DFLController", lambda: bench_controller(DEFAULT_OUT, "dfl")),
    ):
        via_fmu, direct, slave = make()
        try:
            via_fmu(0)  # t = 0: the MH-H∞ controller's one sampling instant, not timed
            direct(0)
            fmu_times, direct_times = [], []
            for r in range(args.repeat):
                offset = 1 + r * args.calls
                fmu_times.append(per_call(via_fmu, args.calls, offset))
                direct_times.append(per_call(direct, args.calls, offset))
            if any(e.status >= 2 for e in slave.log):
                raise RuntimeError(f"{label} reported a problem: {slave.log[-1].message}")
        finally:
            slave.free()
        f, d = statistics.median(fmu_times) * 1e6, statistics.median(direct_times) * 1e6
        print(f"{label:<18}{f:>20.1f}{d:>18.1f}{f - d:>15.1f}{f / d:>8.2f}")


if __name__ == "__main__":
    main()
