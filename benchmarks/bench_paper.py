"""Benchmark of the paper's scenario on the direct Python engine.

    python benchmarks/bench_paper.py [--repeat 5] [--scenario scenarios/paper_fig4.toml]

    python benchmarks/bench_paper.py --formulations      # also: direct conic data vs cvxpy

Prints, over the repeated runs: per-solve wall time (median, p95, p99, max) and solver
iterations of the LMI problem (31), how many solves the controller's interior-point method
(``fmu_controller/sdp_ipm.c``) finished and how many went on to Clarabel, solves per
sampling instant, the time per sampling instant spent in the LMI solves (median, p99), and
the median wall time of the whole 50 s run on the Python engine with its split between
controller, robot and the rest.
With ``--formulations`` it then solves every instance of the last run again, interleaved:
with the controller's solvers (the interior-point method, Clarabel where it stops), with
the same conic data handed to Clarabel alone, and through cvxpy
(``fmu_controller.lmi_cvxpy``), and prints the medians and their ratios. The paper reports
93 s of CPU for this run (MATLAB mincx, 2.4 GHz).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from cosim.engine import build_objects, run_python
from cosim.scenario.format import load_scenario
from fmu_controller.mh_hinf import MovingHorizonHinf

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="number of runs (default 5)")
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_fig4.toml")
    parser.add_argument("--formulations", action="store_true",
                        help="also time the direct conic form against the cvxpy form, interleaved")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    solve_times: list[float] = []
    iterations: list[int] = []
    by_ipm = 0
    walls, ctrl, plant, per_instant, instant_times = [], [], [], [], []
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
                instant_times.append(sum(s.solve_time for s in rec.solutions))
                solve_times += [s.solve_time for s in rec.solutions]
                iterations += [s.iterations for s in rec.solutions]
                by_ipm += sum(s.solver == "sdp_ipm" for s in rec.solutions)
    wall = statistics.median(walls)
    print(f"scenario {scenario.name}: {scenario.stop_time:g} s simulated, {args.repeat} runs")
    print(f"machine  {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    if solve_times:
        st = np.array(solve_times) * 1e3
        it = np.array(iterations)
        print(f"LMI solve [ms]      median {np.median(st):.2f}  p95 {np.percentile(st, 95):.2f}  "
              f"p99 {np.percentile(st, 99):.2f}  max {st.max():.2f}  ({st.size} solves)")
        print(f"solver iterations   median {np.median(it):.0f}  max {it.max()}")
        print(f"solved by sdp_ipm   {by_ipm} of {st.size} (the rest: Clarabel)")
        print(f"solves per instant  {statistics.median(per_instant):.3f}")
        inst = np.array(instant_times) * 1e3
        print(f"LMI time per instant [ms]  median {np.median(inst):.2f}  p99 {np.percentile(inst, 99):.2f}  "
              f"max {inst.max():.2f}")
    print(f"run wall time [s]   median {wall:.3f}  (min {min(walls):.3f}, max {max(walls):.3f})"
          f"  real-time factor {scenario.stop_time / wall:.1f}")
    c, p = statistics.median(ctrl), statistics.median(plant)
    print(f"split [s]           controller {c:.3f} ({100 * c / wall:.0f} %)  robot {p:.3f} "
          f"({100 * p / wall:.0f} %)  rest {wall - c - p:.3f} ({100 * (wall - c - p) / wall:.0f} %)")
    if args.formulations and isinstance(objects.controller, MovingHorizonHinf):
        compare_formulations(objects.controller)


def compare_formulations(controller: MovingHorizonHinf) -> None:
    """Solve every instance of the run with each solver path, interleaved, and print the ratios."""
    from fmu_controller.lmi import HinfLMI
    from fmu_controller.lmi_cvxpy import CvxpyHinfLMI

    ours = controller.lmi
    args = (ours.model, ours.r_c, ours.q1, ours.q2, ours.margin, ours.check_tol)
    solvers = {"controller": ours, "clarabel": HinfLMI(*args, native=False), "cvxpy": CvxpyHinfLMI(*args)}
    instances = [rec.data for rec in controller.records if rec.data is not None]
    solvers["cvxpy"].solve(instances[0])  # the first cvxpy solve compiles the problem
    times: dict[str, list[float]] = {name: [] for name in solvers}
    for data in instances:
        for name, solver in solvers.items():
            times[name].append(solver.solve(data).solve_time)
    med = {name: statistics.median(t) * 1e3 for name, t in times.items()}
    print(f"formulations [ms]   controller {med['controller']:.2f}  Clarabel alone {med['clarabel']:.2f}  "
          f"cvxpy {med['cvxpy']:.2f}  Clarabel/controller {med['clarabel'] / med['controller']:.2f}  "
          f"cvxpy/controller {med['cvxpy'] / med['controller']:.2f}  "
          f"({len(instances)} instances, interleaved)")


if __name__ == "__main__":
    main()
