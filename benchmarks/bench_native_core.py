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


def one_run(lib, scenario: Path) -> tuple[list[float], list[float]]:
    sc = load_scenario(scenario)
    objects = build_objects(sc)
    py = objects.controller
    spec = sc.controller
    core = binding.NativeCore(lib, spec.config, spec.model)
    t_py: list[float] = []
    t_c: list[float] = []

    class Timed:
        def reset(self) -> None:
            py.reset()
            core.reset()

        def evaluate(self, t: float, xi: np.ndarray):
            s0 = time.perf_counter()
            out = py.evaluate(t, xi)
            s1 = time.perf_counter()
            core.evaluate(t, xi)
            s2 = time.perf_counter()
            t_py.append(s1 - s0)
            t_c.append(s2 - s1)
            return out

    run_python(sc, objects=LoopObjects(objects.reference, Timed(), objects.robot))
    core.close()
    return t_py, t_c


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument(
        "--scenario", type=Path, default=Path(__file__).resolve().parents[1] / "scenarios/paper_fig4.toml"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        lib = binding.load(binding.build(Path(tmp)))
        all_py: list[float] = []
        all_c: list[float] = []
        for _ in range(args.repeat):
            t_py, t_c = one_run(lib, args.scenario)
            all_py += t_py
            all_c += t_c
    py, c = np.array(all_py) * 1e3, np.array(all_c) * 1e3
    print(f"{args.scenario.name}: {len(c)} instants ({args.repeat} runs)")
    for name, x in (("C core", c), ("MovingHorizonHinf", py)):
        print(
            f"  {name:18s} median {np.median(x):.3f} ms  p99 {np.percentile(x, 99):.3f} ms  "
            f"max {x.max():.3f} ms"
        )
    print(f"  ratio of medians (Python / C): {np.median(py) / np.median(c):.1f}")


if __name__ == "__main__":
    main()
