"""The ``wmr-cosim`` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cosim.scenario import ScenarioError, load_scenario

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
DEFAULT_FMU_DIR = Path("build") / "fmus"


class Progress:
    """A one-line progress bar on stderr, shown only on a terminal and after one second."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled or time.perf_counter() - self.start < 1.0:
            return
        filled = int(30 * fraction)
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:3.0f}%")
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\r\033[K")
            sys.stderr.flush()


def _out_dirs(names: list[str], out: Path | None) -> list[Path]:
    """One scenario: ``--out`` itself (default results/<name>); several: <out>/<name> each."""
    if len(names) == 1 and out is not None:
        return [out]
    root = out if out is not None else Path("results")
    return [root / name for name in names]


def cmd_run(args: argparse.Namespace) -> int:
    from cosim.metrics import format_summary
    from cosim.run import run_scenario

    scenarios = [load_scenario(path) for path in args.scenarios]  # all validated before any runs
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        repeated = ", ".join(names)
        raise ScenarioError(f"scenario names repeat ({repeated}): their results would overwrite each other")
    fmu_dir = None
    if args.engine == "fmu":
        from cosim.fmu_build import BuildError, build
        from cosim.system import fmus_needed

        fmu_dir = args.fmu_dir
        try:
            build(
                fmus_needed(scenarios),
                fmu_dir,
                log=(lambda _msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr)),
            )
        except BuildError as exc:
            print(f"wmr-cosim: building the FMUs failed: {exc}", file=sys.stderr)
            return EXIT_FAILED
    for scenario, out_dir in zip(scenarios, _out_dirs(names, args.out), strict=True):
        progress = Progress(scenario.name, enabled=not args.quiet)
        try:
            metrics = run_scenario(scenario, out_dir, args.engine, fmu_dir, not args.no_figures, progress)
        finally:
            progress.close()
        if not args.quiet:
            print(f"== {scenario.name} ({scenario.controller.kind}, engine {args.engine}) -> {out_dir}")
            print(format_summary(metrics))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wmr-cosim",
        description="Moving-horizon H∞ tracking of a differential-drive robot: run scenario files.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one or more scenario files and write results, metrics and figures")
    run.add_argument("scenarios", nargs="+", type=Path, metavar="SCENARIO", help="scenario TOML file(s)")
    run.add_argument(
        "--engine",
        choices=["fmu", "python"],
        default="fmu",
        help="fmu (default): co-simulate the FMUs with fmpy, building missing or stale ones first; "
        "python: the same objects in-process",
    )
    run.add_argument(
        "--fmu-dir",
        type=Path,
        default=DEFAULT_FMU_DIR,
        help="where the FMUs are built and found (default build/fmus)",
    )
    run.add_argument(
        "--out",
        type=Path,
        default=None,
        help="results folder (one scenario) or parent of one folder per scenario (default results/)",
    )
    run.add_argument("--no-figures", action="store_true", help="write results.csv and metrics.json only")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"wmr-cosim: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("wmr-cosim: interrupted; the results folder says the run is incomplete", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a failed run: one line, no traceback; the folder says why
        print(f"wmr-cosim: run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
