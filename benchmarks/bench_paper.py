"""Benchmark of the paper's scenario on the direct Python engine.

    python benchmarks/bench_paper.py [--repeat 5] [--scenario scenarios/paper_fig4.toml]

Prints, over the repeated runs: per-solve wall time (median, p95, max) and Clarabel
iterations of the LMI problem (31), solves per sampling instant, and the median wall
time of the whole 50 s run with its split between controller, robot and the rest.
The paper reports 93 s of CPU for this run (MATLAB mincx, 2.4 GHz).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from cosim.engine import build_objects, run_python
from cosim.scenario import load_scenario
from fmu_controller.mh_hinf import MovingHorizonHinf

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="number of runs (default 5)")
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_fig4.toml")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    solve_times: list[float] = []
    iterations: list[int] = []
    walls, ctrl, plant, per_instant = [], [], [], []
    for _ in range(args.repeat):
        objects = build_objects(scenario)
        t0 = time.perf_counter()
        stats = run_python(scenario, objects=objects)
        walls.append(time.perf_counter() - t0)
        ctrl.append(stats.controller_time)
        plant.append(stats.plant_time)
        if isinstance(objects.controller, MovingHorizonHinf):
            records = objects.controller.records
            per_instant.append(sum(len(r.solutions) for r in records) / len(records))
            for rec in records:
                solve_times += [s.solve_time for s in rec.solutions]
                iterations += [s.iterations for s in rec.solutions]
    wall = statistics.median(walls)
    print(f"scenario {scenario.name}: {scenario.stop_time:g} s simulated, {args.repeat} runs")
    print(f"machine  {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    if solve_times:
        st = np.array(solve_times) * 1e3
        it = np.array(iterations)
        print(f"LMI solve [ms]      median {np.median(st):.2f}  p95 {np.percentile(st, 95):.2f}  "
              f"p99 {np.percentile(st, 99):.2f}  max {st.max():.2f}  ({st.size} solves)")
        print(f"Clarabel iterations median {np.median(it):.0f}  max {it.max()}")
        print(f"solves per instant  {statistics.median(per_instant):.3f}")
    print(f"run wall time [s]   median {wall:.3f}  (min {min(walls):.3f}, max {max(walls):.3f})"
          f"  real-time factor {scenario.stop_time / wall:.1f}")
    c, p = statistics.median(ctrl), statistics.median(plant)
    print(f"split [s]           controller {c:.3f} ({100 * c / wall:.0f} %)  robot {p:.3f} "
          f"({100 * p / wall:.0f} %)  rest {wall - c - p:.3f} ({100 * (wall - c - p) / wall:.0f} %)")


if __name__ == "__main__":
    main()
