"""The ``wmr-cosim`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
import sys
import time
from pathlib import Path

from cosim.scenario.format import FMU_KINDS, Scenario, ScenarioError, load_scenario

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


def fmu_kinds(text: str) -> tuple[str, ...]:
    """``--fmus``: one kind of FMU or several, comma-separated (pythonfmu, native)."""
    kinds = tuple(k.strip() for k in text.split(","))
    if any(k not in FMU_KINDS for k in kinds) or len(set(kinds)) != len(kinds):
        expected = f"{' or '.join(FMU_KINDS)}, or both comma-separated"
        raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
    return kinds


def with_fmu_kinds(scenarios: list, kinds: tuple[str, ...] | None) -> list:
    """The scenarios run on each kind of FMU in ``kinds`` (None: each on its own ``[scenario] fmus``).
    With several kinds a native run is named ``<name>_native``."""
    if kinds is None:
        return scenarios
    runs = []
    for s in scenarios:
        for kind in kinds:
            name = f"{s.name}_native" if kind == "native" and len(kinds) > 1 else s.name
            runs.append(dataclasses.replace(s, fmu_kind=kind, name=name))
    return runs


def _load_and_build(args: argparse.Namespace) -> tuple[list, Path | None]:
    """Validate every scenario (nothing runs before all are valid); build FMUs for the fmu engine."""
    scenarios = [load_scenario(path) for path in args.scenarios]
    if args.fmus is not None and args.engine != "fmu":
        raise RunError("--fmus chooses the FMUs of the fmu engine; the python engine runs none")
    scenarios = with_fmu_kinds(scenarios, args.fmus)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        repeated = ", ".join(names)
        raise ScenarioError(f"scenario names repeat ({repeated}): their results would overwrite each other")
    if args.engine != "fmu":
        return scenarios, None
    from cosim.fmu_build import build_for_command
    from cosim.system import fmus_needed

    build_for_command(fmus_needed(scenarios), args.fmu_dir, args.quiet, RunError)
    return scenarios, args.fmu_dir


class RunError(Exception):
    """A step before the runs failed; the message says which and why."""


def _run_all(
    args: argparse.Namespace, scenarios: list, fmu_dir: Path | None, out_dirs: list[Path]
) -> list[dict]:
    from cosim.results.metrics import format_summary
    from cosim.run import run_scenario

    all_metrics = []
    for scenario, out_dir in zip(scenarios, out_dirs, strict=True):
        progress = Progress(scenario.name, enabled=not args.quiet)
        try:
            metrics = run_scenario(scenario, out_dir, args.engine, fmu_dir, not args.no_figures, progress)
        finally:
            progress.close()
        all_metrics.append(metrics)
        if not args.quiet:
            print(f"== {scenario.name} ({scenario.controller.kind}, engine {args.engine}) -> {out_dir}")
            print(format_summary(metrics))
    return all_metrics


def cmd_run(args: argparse.Namespace) -> int:
    scenarios, fmu_dir = _load_and_build(args)
    _run_all(args, scenarios, fmu_dir, _out_dirs([s.name for s in scenarios], args.out))
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from cosim.results.compare import metrics_table
    from cosim.results.plots import write_overlay
    from cosim.results.writer import read_results, write_text_atomic

    scenarios, fmu_dir = _load_and_build(args)
    windows = [w.name for w in scenarios[0].windows]
    for s in scenarios[1:]:
        if [w.name for w in s.windows] != windows:
            raise ScenarioError(
                f"{s.path}: metrics.window: expected the windows of {scenarios[0].path.name} "
                f"({', '.join(windows)}) to compare with, got {', '.join(w.name for w in s.windows)}"
            )
    out_dirs = [args.out / s.name for s in scenarios]
    all_metrics = _run_all(args, scenarios, fmu_dir, out_dirs)
    table = metrics_table({s.name: m for s, m in zip(scenarios, all_metrics, strict=True)}, windows)
    write_text_atomic(args.out / "comparison.md", f"# Comparison\n\n{table}")
    runs = {s.name: read_results(d) for s, d in zip(scenarios, out_dirs, strict=True)}
    write_overlay(runs, args.out, scenarios[0].plant.robot.tau_max, "comparison")
    if not args.quiet:
        print(table)
        print(f"wrote {args.out / 'comparison.md'} and {args.out / 'compare_errors_torques.png'}")
    return EXIT_OK


def _export_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario of an export command, on the FMUs its ``--fmus`` names (one kind)."""
    scenario = load_scenario(args.scenario)
    if args.fmus is None:
        return scenario
    if len(args.fmus) != 1:
        raise RunError(f"--fmus: an export holds one kind of FMU, got {','.join(args.fmus)}")
    return dataclasses.replace(scenario, fmu_kind=args.fmus[0])


def cmd_export_ssp(args: argparse.Namespace) -> int:
    from cosim.export.ssp import export_fmus, export_ssp
    from cosim.fmu_build import build_for_command

    scenario = _export_scenario(args)
    build_for_command(export_fmus(scenario), args.fmu_dir, True, RunError)
    try:
        path = export_ssp(scenario, args.fmu_dir, args.output)
    except ValueError as exc:
        raise ScenarioError(f"{scenario.path}: cannot be exported as SSP: {exc}") from exc
    print(f"wrote {path}")
    return EXIT_OK


def cmd_export_osp(args: argparse.Namespace) -> int:
    from cosim.export.osp import export_osp
    from cosim.export.ssp import export_fmus
    from cosim.fmu_build import build_for_command

    scenario = _export_scenario(args)
    build_for_command(export_fmus(scenario), args.fmu_dir, True, RunError)
    try:
        path = export_osp(scenario, args.fmu_dir, args.output, args.controller_step)
    except (ValueError, FileExistsError) as exc:
        raise ScenarioError(f"{scenario.path}: cannot be exported as an OSP system structure: {exc}") from exc
    print(f"wrote {path}")
    return EXIT_OK


def cmd_reference(args: argparse.Namespace) -> int:
    from cosim.reference_check import check_lines, write_reference_figure

    scenario = load_scenario(args.scenario)
    print("\n".join(check_lines(scenario)))
    out = args.out / f"{scenario.name}_reference.png"
    print(f"wrote {write_reference_figure(scenario, out)}")
    assert scenario.reference.report is not None
    return EXIT_OK if scenario.reference.report.feasible else EXIT_FAILED


def cmd_export_crosscheck(args: argparse.Namespace) -> int:
    from cosim.export.crosscheck import DEFAULT_SCENARIO, CrossCheckError, export_crosscheck

    scenario = load_scenario(args.scenario or DEFAULT_SCENARIO)
    try:
        export_crosscheck(scenario, args.out)
    except CrossCheckError as exc:
        raise RunError(str(exc)) from exc
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from cosim.campaign.cli import sweep

    return sweep(args, RunError)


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
    run.add_argument(
        "--fmus", type=fmu_kinds, default=None, metavar="KIND",
        help="pythonfmu or native (the C FMUs, no Python inside), or pythonfmu,native for both "
        "(native runs named <name>_native); default: each scenario's [scenario] fmus",
    )
    run.add_argument("--no-figures", action="store_true", help="write results.csv and metrics.json only")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    run.set_defaults(func=cmd_run)
    compare = sub.add_parser(
        "compare", help="run several scenarios; overlay figures and a table of their metrics"
    )
    compare.add_argument("scenarios", nargs="+", type=Path, metavar="SCENARIO", help="scenario TOML files")
    compare.add_argument(
        "--out", type=Path, required=True, help="folder for the runs, the table and the figure"
    )
    compare.add_argument("--engine", choices=["fmu", "python"], default="fmu", help="as for run")
    compare.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR, help="as for run")
    compare.add_argument(
        "--fmus", type=fmu_kinds, default=None, metavar="KIND",
        help="pythonfmu or native (the C FMUs, no Python inside), or pythonfmu,native for both "
        "(native runs named <name>_native); default: each scenario's [scenario] fmus",
    )
    compare.add_argument("--quiet", action="store_true", help="no progress bar and no summaries")
    compare.set_defaults(func=cmd_compare, no_figures=False)
    ssp = sub.add_parser("export-ssp", help="write the scenario's co-simulation as an SSP 1.0 archive")
    ssp.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    ssp.add_argument("-o", "--output", type=Path, required=True, help="the .ssp file to write")
    ssp.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR, help="as for run")
    ssp.add_argument(
        "--fmus", type=fmu_kinds, default=None, metavar="KIND",
        help="pythonfmu or native (default: the scenario's [scenario] fmus)",
    )
    ssp.set_defaults(func=cmd_export_ssp, quiet=True)
    osp = sub.add_parser(
        "export-osp",
        help="write the scenario's co-simulation as an OSP system structure (OspSystemStructure.xml and "
        "its FMUs, for libcosim)",
    )
    osp.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    osp.add_argument("-o", "--output", type=Path, required=True, help="the folder to write (new or empty)")
    osp.add_argument("--fmu-dir", type=Path, default=DEFAULT_FMU_DIR, help="as for run")
    osp.add_argument(
        "--controller-step", type=float, default=None, metavar="S",
        help="the controller's step [s], a multiple of the scenario's step (default: the scenario's "
        "step, for a master that reads outputs before it sets inputs, as libcosim does)",
    )
    osp.add_argument(
        "--fmus", type=fmu_kinds, default=None, metavar="KIND",
        help="pythonfmu or native (default: the scenario's [scenario] fmus)",
    )
    osp.set_defaults(func=cmd_export_osp, quiet=True)
    ref = sub.add_parser(
        "reference",
        help="check the scenario's reference (|u_d| against tau_max, lowest speed, curvature, time scale) "
        "and draw u_d against the limits; exit 1 if it is not feasible",
    )
    ref.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario TOML file")
    ref.add_argument(
        "--out", type=Path, default=Path("results"), help="folder for <name>_reference.png (default results/)"
    )
    ref.set_defaults(func=cmd_reference)

    xc = sub.add_parser(
        "export-crosscheck", help="lay out the controller and robot FMUs by the FMI cross-check rules"
    )
    xc.add_argument("--out", type=Path, required=True, help="the folder that gets fmus/2.0/cs/...")
    xc.add_argument(
        "--scenario", type=Path, default=None,
        help="the run to take the CSVs from (default: the paper's)",
    )
    xc.set_defaults(func=cmd_export_crosscheck, quiet=True)

    from cosim.campaign.cli import add_sweep_parser

    add_sweep_parser(sub, cmd_sweep, DEFAULT_FMU_DIR)
    return parser


def _terminate(signum: int, _frame: object) -> None:
    """SIGTERM as Ctrl-C: the run in progress is recorded as incomplete, and the exit is 130."""
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.func(args)
    except ScenarioError as exc:
        print(f"wmr-cosim: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RunError as exc:
        print(f"wmr-cosim: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("wmr-cosim: interrupted; the results folder says the run is incomplete", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a failed run: one line, no traceback; the folder says why
        print(f"wmr-cosim: run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)


def entry_point() -> None:
    """The ``wmr-cosim`` command: :func:`main`, then exit with its status.

    After FMUs were loaded the process ends with ``os._exit`` once its output is flushed and
    its files closed: pythonfmu 0.7's library destructors run after Python has finalised
    and corrupt the heap in about 1 % of processes that instantiated MHHinfController many
    times (``corrupted double-linked list``, exit 134, after all results were written).
    """
    code = main()
    if "cosim.master.slave" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry_point()
