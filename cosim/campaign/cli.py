"""``wmr-cosim sweep CAMPAIGN.toml --out DIR [--workers N] [--scheduler ADDRESS]``.

Every case is validated before anything is written or run. The results folder holds
``campaign.json`` (what made it), ``cases/<id>.json``, ``cases.csv``, ``summary.md`` and the
figures; a folder that holds anything else, or another campaign's results, is refused. Exit
status: 0 when every case succeeded and met the campaign's [expect], 1 when some did not
(everything is still written), 2 for a bad campaign file or argument.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cosim.scenario.toml_table import ScenarioError

#: What a campaign results folder may hold besides the hidden partial files.
OWN_ENTRIES = frozenset({"campaign.json", "runs.json", "cases", "cases.csv", "summary.md", "vs_inputs.png",
                         "tradeoff.png", "worst_cases.png"})


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a number of workers ≥ 1, got {text!r}")
    return value


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def add_sweep_parser(sub: Any, func: Callable[[argparse.Namespace], int], fmu_dir: Path) -> None:
    """The ``sweep`` subcommand on the subparsers ``sub``."""
    p = sub.add_parser("sweep", help="run a campaign: many variations of a scenario, in parallel")
    p.add_argument("campaign", type=Path, metavar="CAMPAIGN", help="campaign TOML file")
    p.add_argument("--out", type=Path, required=True, help="results folder (a re-run skips cases done)")
    p.add_argument("--workers", type=_workers, default=None,
                   help="local worker processes (default: one per core); not with --scheduler")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask distributed cluster of this scheduler, e.g. tcp://host:8786")
    p.add_argument("--engine", choices=["fmu", "python"], default="fmu", help="as for run (default fmu)")
    p.add_argument("--fmu-dir", type=Path, default=fmu_dir, help="as for run; the workers must see it")
    p.add_argument("--retry-failed", action="store_true", help="run the failed cases again")
    p.add_argument("--no-figures", action="store_true", help="no summary figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=func)


def _check_out(out: Path, marker: dict[str, Any]) -> None:
    """Refuse a folder that is not empty and not this campaign's results folder."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ScenarioError(f"{out}: expected a folder for the campaign's results, got a file")
    foreign = sorted(
        p.name for p in out.iterdir() if p.name not in OWN_ENTRIES and not p.name.startswith(".")
    )
    if foreign:
        raise ScenarioError(
            f"{out}: expected an empty folder or this campaign's results folder, got one holding "
            f"{', '.join(foreign[:3])}: choose another --out"
        )
    try:
        stored = json.loads((out / "campaign.json").read_text())
    except FileNotFoundError:
        return
    except (OSError, ValueError):
        stored = {}
    if stored.get("campaign") != marker["campaign"]:
        raise ScenarioError(
            f"{out}: expected the results folder of campaign {marker['campaign']!r}, got one of "
            f"{stored.get('campaign')!r}: choose another --out"
        )


def sweep(args: argparse.Namespace, run_error: type[Exception]) -> int:
    """The ``sweep`` command; ``run_error`` is the CLI's exception for a failed step before the runs."""
    from cosim.campaign.report import collect, run_entry, write_figures, write_summary, write_table
    from cosim.campaign.spec import expand, load_campaign
    from cosim.campaign.sweep import dask_pool, local_pool, run_cases, write_json

    if args.scheduler is not None and args.workers is not None:
        raise ScenarioError("--workers: expected no number of workers with --scheduler (its cluster's "
                            "workers run the cases)")
    campaign = load_campaign(args.campaign)
    cases = expand(campaign)
    marker = {"campaign": campaign.name, "file": str(campaign.path.resolve()), "base": str(campaign.base),
              "engine": args.engine, "cases": len(cases)}
    _check_out(args.out, marker)
    fmu_dir = None
    if args.engine == "fmu":
        from cosim.fmu_build import build_for_command
        from cosim.system import fmus_needed

        build_for_command(fmus_needed([c.scenario for c in cases]), args.fmu_dir, args.quiet, run_error)
        fmu_dir = args.fmu_dir
    def log(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr)

    with contextlib.ExitStack() as stack:
        if args.scheduler is not None:
            try:  # connected before anything is written
                pool = stack.enter_context(dask_pool(args.scheduler))
            except (OSError, RuntimeError) as exc:
                raise run_error(f"--scheduler {args.scheduler}: {type(exc).__name__}: {exc}") from exc
        else:
            pool = local_pool(args.workers or default_workers())
        args.out.mkdir(parents=True, exist_ok=True)
        write_json(args.out / "campaign.json", marker)
        report = run_cases(campaign, cases, args.out, pool, args.engine, fmu_dir, args.retry_failed, log)
    runs_file = args.out / "runs.json"
    try:
        runs = json.loads(runs_file.read_text())
    except (OSError, ValueError):
        runs = []
    runs = runs if isinstance(runs, list) else []
    if report.ran:
        runs.append(run_entry(report))
        write_json(runs_file, runs)
    records = collect(campaign, cases, args.out, args.engine)
    write_table(campaign, records, args.out)
    figures = [] if args.no_figures else write_figures(campaign, records, args.out)
    summary = write_summary(campaign, records, args.out, runs, args.engine, figures)
    bad = [r for r in records if r["status"] != "ok" or r.get("expect_failures")]
    if not args.quiet:
        print(f"{campaign.name}: {len(records)} of {len(cases)} case(s) done, {len(bad)} failed or missed "
              f"[expect]; {report.ran} run now, {report.skipped} skipped; wrote {summary}")
    return 1 if bad or len(records) < len(cases) else 0
