"""The interior-point method of today against that of a git revision, on the paper's solves.

    python benchmarks/bench_ipm.py [--against HEAD~1] [--against-opt=-O2] [--repeat 5]
                                   [--scenario scenarios/paper_fig4.toml]

Records every instance the controller hands ``fmu_controller/sdp_ipm.c`` in one run of the
scenario on the Python engine, compiles the working tree's sdp_ipm.c and the one of
``--against`` (``git show REV:fmu_controller/sdp_ipm.c``) with the native FMUs' flags (the
other's optimisation level replaced by ``--against-opt`` where given), and
solves each instance with both, interleaved, ``--repeat`` times, timed by the thread's CPU time
(ctypes' call included, a few µs). Prints the median and p99 per solve of each, the ratio of
the medians, the iterations, and whether the two give the same point and status to the bit.
"""

from __future__ import annotations

import argparse
import ctypes
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.engine import run_python  # noqa: E402
from cosim.scenario.format import load_scenario  # noqa: E402
from fmu_controller import ipm  # noqa: E402
from fmus.native.build import CFLAGS  # noqa: E402


def record(scenario: Path) -> list[tuple]:
    """(solver, values, h) of every solve of the run, in order."""
    seen: list[tuple] = []
    solve = ipm.ConicIPM.solve

    def recording(self, values, h):  # type: ignore[no-untyped-def]
        seen.append((self, np.array(values, dtype=float), np.array(h, dtype=float)))
        return solve(self, values, h)

    ipm.ConicIPM.solve = recording  # type: ignore[method-assign]
    try:
        run_python(load_scenario(scenario))
    finally:
        ipm.ConicIPM.solve = solve  # type: ignore[method-assign]
    return seen


def compile_library(source: Path, out: Path, opt: str | None = None) -> ctypes.CDLL:
    """The library of ``source`` with the native FMUs' flags, ``opt`` (e.g. "-O2") for theirs."""
    flags = [f for f in CFLAGS if f != "-pedantic" and not (opt and f.startswith("-O"))]
    flags += [opt] if opt else []
    subprocess.run(["cc", *flags, "-fPIC", "-shared", "-o", str(out), str(source), "-lm"], check=True)
    lib = ipm.load(out)
    if lib is None:
        raise SystemExit(f"{out} does not load")
    return lib


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", default="HEAD~1", help="git revision of the other sdp_ipm.c")
    parser.add_argument("--against-opt", default=None,
                        help="the other library's optimisation level instead of the FMUs' (e.g. -O2)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_fig4.toml")
    args = parser.parse_args()
    if args.against_opt is not None and not re.fullmatch(r"-O[0-3sgz]?", args.against_opt):
        parser.error(f"--against-opt: expected an optimisation level such as -O2, got {args.against_opt!r}")
    seen = record(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        old_source = Path(tmp) / "old_sdp_ipm.c"
        old_source.write_bytes(subprocess.run(["git", "show", f"{args.against}:fmu_controller/sdp_ipm.c"],
                                              cwd=ROOT, check=True, capture_output=True).stdout)
        other = args.against + (f" {args.against_opt}" if args.against_opt else "")
        libs = {"working tree": compile_library(ROOT / "fmu_controller" / "sdp_ipm.c", Path(tmp) / "new.so"),
                other: compile_library(old_source, Path(tmp) / "old.so", args.against_opt)}
        times: dict[str, list[float]] = {name: [] for name in libs}
        iterations: dict[str, list[int]] = {name: [] for name in libs}
        points: dict[str, list[tuple[int, bytes]]] = {name: [] for name in libs}
        for r in range(args.repeat):
            for solver, values, h in seen:
                for name, lib in libs.items():
                    other = ipm.ConicIPM(lib, list(solver.sizes), solver.colptr, solver.rowidx, solver.c)
                    other.settings = solver.settings
                    start = time.thread_time()
                    code, z, spent = other.solve(values, h)
                    times[name].append(time.thread_time() - start)
                    if r == 0:
                        iterations[name].append(spent)
                        points[name].append((code, z.tobytes()))
    names = list(libs)
    print(f"{args.scenario.name}: {len(seen)} solves, {args.repeat} repeats, interleaved; CPU time per solve")
    for name in names:
        t = np.array(times[name]) * 1e3
        print(f"  {name:14s} median {np.median(t):.3f} ms  p99 {np.percentile(t, 99):.3f} ms  "
              f"iterations: median {np.median(iterations[name]):.0f}, mean {np.mean(iterations[name]):.2f}")
    ratio = np.median(times[names[1]]) / np.median(times[names[0]])
    print(f"  ratio of medians ({names[1]} / working tree): {ratio:.2f}")
    same = sum(a == b for a, b in zip(points[names[0]], points[names[1]], strict=True))
    print(f"  the same status and point to the bit: {same} of {len(seen)}")


if __name__ == "__main__":
    main()
