"""The paper's run through the fmpy master on the native FMUs against the pythonfmu FMUs
(issue 16, item 8), interleaved in one session so that both see the same machine.

    python benchmarks/bench_native_run.py [--repeat 5] [--scenario scenarios/paper_fig4.toml]

Each run is a fresh ``wmr-cosim run SCENARIO --fmus KIND --no-figures --quiet`` process, start-up
included (interpreter, imports, FMU instantiation); the FMUs are built before the first run.
Prints, per kind, the median wall time of the command and, from its metrics.json, the time in
the controller's and the robot's FMU calls and the LMI solve time, then the ratio of the medians.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KINDS = ("pythonfmu", "native")


def one_run(scenario: Path, kind: str, out: Path) -> dict[str, float]:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--fmus", kind, "--no-figures", "--quiet",
         "--out", str(out)],
        check=True, cwd=ROOT,
    )
    wall = time.perf_counter() - start
    m = json.loads((out / "metrics.json").read_text())
    return {"command": wall, "master": float(m["wall_time"]), "controller": float(m["controller_time"]),
            "plant": float(m["plant_time"]), "solves": float(m["solve_time"]["total"])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_fig4.toml")
    args = parser.parse_args(argv)
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in KINDS}
    with tempfile.TemporaryDirectory(prefix="bench_native_run_") as tmp:
        for kind in KINDS:  # builds the FMUs (not timed)
            one_run(args.scenario, kind, Path(tmp) / f"warm_{kind}")
        for i in range(args.repeat):
            for kind in KINDS:
                runs[kind].append(one_run(args.scenario, kind, Path(tmp) / f"{kind}_{i}"))
                print(f"run {i + 1}/{args.repeat} {kind}: {runs[kind][-1]['command']:.3f} s", file=sys.stderr)
    med = {k: {f: statistics.median(r[f] for r in runs[k]) for f in runs[k][0]} for k in KINDS}
    print(f"{args.scenario.name}, {args.repeat} runs of each, interleaved; medians [s]")
    fields = ("command", "master", "controller", "solves", "plant")
    print(f"{'':10s}" + "".join(f"{f:>12s}" for f in fields))
    for k in KINDS:
        print(f"{k:10s}" + "".join(f"{med[k][f]:12.3f}" for f in fields))
    print(f"{'ratio':10s}" + "".join(f"{med['pythonfmu'][f] / med['native'][f]:12.2f}" for f in fields))
    print("command: the whole process; master: the co-simulation loop (wall_time of metrics.json); "
          "controller / robot: in their FMU calls; solves: the LMI solves "
          "(CPU for native, wall for pythonfmu)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
