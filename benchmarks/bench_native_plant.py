"""Time per communication step of the native robot FMU against the pythonfmu WMRPlant, in one run.

    python benchmarks/bench_native_plant.py [--steps 2000] [--repeat 9] [--out build/fmus]

Both FMUs go through the project's master wrapper (cosim.master.slave.Slave, over fmpy), with the
paper's integration step (1 ms, ten RK4 steps a communication step of 0.01 s): one step as the
master does it (set the four inputs, get the seven outputs, fmi2DoStep), and fmi2DoStep alone.
The two FMUs are timed interleaved, block by block (``--steps`` steps a block, ``--repeat``
blocks each); the report gives the median over the blocks of the mean time per step and the
ratio of the medians. Last, where the native step's time goes: fmi2DoStep called through the
bare ctypes function (no fmpy wrapper, no master wrapper). Builds the FMUs if needed.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.fmu_build import DEFAULT_OUT, build
from cosim.master.slave import Slave

STATE = ["x", "y", "phi", "v", "omega"]
OUTPUTS = [*STATE, "tau1_applied", "tau2_applied"]
INPUTS = ["tau1", "tau2", "w1", "w2"]
H = 0.01


def start(path: Path, name: str) -> Slave:
    slave = Slave(path, name)
    slave.instantiate()
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.set(["x0", "y0", "phi0", "v0", "omega0"], [0.0, -1.0, 0.44, 0.89, 0.4])
    slave.exit_initialization_mode()
    return slave


def stepper(slave: Slave, full: bool) -> Callable[[int], None]:
    """One communication step n (inputs that change every step, as the controller's do)."""
    set_inputs, get_outputs = slave.writer(INPUTS), slave.reader(OUTPUTS)

    def step(n: int) -> None:
        if full:
            set_inputs([1.5 + 1e-4 * (n % 100), -1.0, 0.5, 0.1])
            get_outputs()
        slave.do_step(n * H, H)

    return step


def block(step: Callable[[int], None], n0: int, steps: int) -> float:
    """Mean wall time of step(n0) … step(n0 + steps − 1) [s]."""
    t0 = time.perf_counter()
    for n in range(n0, n0 + steps):
        step(n)
    return (time.perf_counter() - t0) / steps


def bare_do_step(path: Path, steps: int, repeat: int) -> list[float]:
    """Mean time [s] of fmi2DoStep through the bare ctypes function, per block."""
    md = read_model_description(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bare")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    do_step, component = fmu._functions["fmi2DoStep"], fmu.component  # the ctypes function itself
    times, n = [], 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        for k in range(n, n + steps):
            do_step(component, k * H, H, 1)
        times.append((time.perf_counter() - t0) / steps)
        n += steps
    fmu.terminate()
    fmu.freeInstance()
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps a block (default 2000)")
    parser.add_argument("--repeat", type=int, default=9, help="blocks per FMU and kind (default 9)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="FMU folder (default build/fmus)")
    args = parser.parse_args()
    paths = dict(zip(("WMRPlant", "WMRPlantNative"), build(["WMRPlant", "WMRPlantNative"], args.out,
                                                           log=lambda _m: None), strict=True))
    slaves = {name: start(path, name) for name, path in paths.items()}
    try:
        for full, title in ((True, "set inputs + get outputs + fmi2DoStep"), (False, "fmi2DoStep alone")):
            steps = {name: stepper(slave, full) for name, slave in slaves.items()}
            times: dict[str, list[float]] = {name: [] for name in slaves}
            n = 0
            for name in slaves:  # warm-up
                block(steps[name], n, 200)
            n += 200
            for _ in range(args.repeat):
                for name in slaves:  # interleaved, the same step indices for both
                    times[name].append(block(steps[name], n, args.steps))
                n += args.steps
            med = {name: statistics.median(t) for name, t in times.items()}
            print(f"{title} ({args.repeat} blocks of {args.steps} steps, h = {H} s, 10 RK4 steps each):")
            for name, m in med.items():
                spread = f"{min(times[name]) * 1e6:.2f}-{max(times[name]) * 1e6:.2f}"
                print(f"  {name:16s} median {m * 1e6:8.2f} us/step  (blocks {spread} us)")
            ratio = med["WMRPlant"] / med["WMRPlantNative"]
            print(f"  ratio of medians WMRPlant / WMRPlantNative: {ratio:.1f}")
    finally:
        for slave in slaves.values():
            slave.free()
    bare = statistics.median(bare_do_step(paths["WMRPlantNative"], args.steps, args.repeat))
    print(f"WMRPlantNative fmi2DoStep through the bare ctypes function: median {bare * 1e6:.2f} us/step")


if __name__ == "__main__":
    main()
