"""Per-instant time of the native controller core (fmus/native/controller/mhhinf.c) beside
MovingHorizonHinf, in the same run.

The paper's run (scenarios/paper_fig4.toml) on the Python engine, closed by the Python
controller; at every communication point (here every sampling instant, step = Ts) both
controllers are called with the same measurement, each timed with perf_counter around its
evaluate call (the C core through ctypes: the binding's cost, a few µs, is included). Repeated
``--repeat`` times; medians and p99 over all instants of all repeats.

    python benchmarks/bench_native_core.py [--repeat 5] [--scenario scenarios/paper_fig4.toml]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.engine import LoopObjects, build_objects, run_python
from cosim.scenario.format import load_scenario
from fmus.native.controller import binding


def one_run(lib, scenario: Path) -> tuple[list[float], list[float], list[float], list[float]]:
    sc = load_scenario(scenario)
    objects = build_objects(sc)
    py = objects.controller
    spec = sc.controller
    core = binding.NativeCore(lib, spec.config, spec.model)
    t_py: list[float] = []
    t_c: list[float] = []
    cpu_py: list[float] = []
    cpu_c: list[float] = []

    class Timed:
        def reset(self) -> None:
            py.reset()
            core.reset()

        def evaluate(self, t: float, xi: np.ndarray):
            c0, s0 = time.thread_time(), time.perf_counter()
            out = py.evaluate(t, xi)
            c1, s1 = time.thread_time(), time.perf_counter()
            core.evaluate(t, xi)
            c2, s2 = time.thread_time(), time.perf_counter()
            t_py.append(s1 - s0)
            t_c.append(s2 - s1)
            cpu_py.append(c1 - c0)
            cpu_c.append(c2 - c1)
            return out

    run_python(sc, objects=LoopObjects(objects.reference, Timed(), objects.robot))
    core.close()
    return t_py, t_c, cpu_py, cpu_c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--scenario", type=Path, default=Path(__file__).resolve().parents[1] / "scenarios/paper_fig4.toml"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        lib = binding.load(binding.build(Path(tmp)))
        sums: list[list[float]] = [[], [], [], []]
        for _ in range(args.repeat):
            for acc, new in zip(sums, one_run(lib, args.scenario), strict=True):
                acc += new
    py, c, cpu_py, cpu_c = (np.array(x) * 1e3 for x in sums)
    print(
        f"{args.scenario.name}: {len(c)} instants ({args.repeat} runs); wall time (perf_counter), "
        "and the thread's CPU time (thread_time), less sensitive to other load"
    )
    for name, x in (
        ("C core", c),
        ("MovingHorizonHinf", py),
        ("C core, CPU", cpu_c),
        ("MovingHorizonHinf, CPU", cpu_py),
    ):
        print(
            f"  {name:24s} median {np.median(x):.3f} ms  p99 {np.percentile(x, 99):.3f} ms  "
            f"max {x.max():.3f} ms"
        )
    print(
        f"  ratio of medians (Python / C): wall {np.median(py) / np.median(c):.2f}, "
        f"CPU {np.median(cpu_py) / np.median(cpu_c):.2f}"
    )


if __name__ == "__main__":
    main()
