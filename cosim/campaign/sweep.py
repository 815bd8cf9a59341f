"""Running a campaign's cases on a pool of worker processes or a Dask cluster.

One code path for both: the cases go to a :class:`concurrent.futures.Executor`, either a
local :class:`~concurrent.futures.ProcessPoolExecutor` (the default: no extra dependency,
one worker process per core) or the ``concurrent.futures`` executor of a
``dask.distributed`` client connected to ``--scheduler``. At most a few cases per worker are
in flight; each result comes back to this process, which writes ``cases/<id>.json``
atomically as soon as it arrives, so an interrupted campaign keeps what it finished and a
re-run skips every case whose file holds the same inputs (the same base file, engine and
overrides).

A worker process keeps its FMUs loaded (cosim.master.pool): the first case it runs
instantiates them, the next ones reset them. A case that fails (an invalid value, a failed
FMU, an exception) is recorded with its error; a worker process that dies takes its
running cases with it: they are run again one at a time in a fresh pool, and a case that
kills its worker again is recorded as failed. Worker processes that loaded FMUs end without
interpreter finalisation (pythonfmu 0.7's exit-time heap corruption, README).
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import json
import multiprocessing
import os
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.campaign.spec import Campaign, Case
from cosim.results.writer import json_ready, write_text_atomic
from cosim.scenario.expect import Expectation, check

CASES_DIR = "cases"
#: metrics.json keys that are wall-clock timings (kept apart: they differ from run to run).
TIMING_KEYS = frozenset({"wall_time", "controller_time", "plant_time", "real_time_factor", "solve_time"})
#: metrics.json keys that describe the run rather than measure it.
LABEL_KEYS = frozenset({"scenario", "controller", "engine", "stop_time"})


@dataclass(frozen=True)
class CaseTask:
    """What a worker needs to run one case (plain data, so that it pickles to any worker).

    Attributes:
        case_id: the case's name.  data: the scenario's TOML, overrides applied.
        base: the base scenario's path (errors name it; relative files are found beside it).
        engine: "fmu" or "python".  fmu_dir: the built FMUs (for "fmu"), a path the worker sees.
        expectations: the campaign's [expect].
    """

    case_id: str
    data: dict[str, Any]
    base: str
    engine: str
    fmu_dir: str | None
    expectations: tuple[Expectation, ...]


def flatten(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """The scalar entries of a nested metrics dict, keyed by dotted path (timings and labels left out)."""
    out: dict[str, Any] = {}
    for key, value in metrics.items():
        if not prefix and key in TIMING_KEYS | LABEL_KEYS:
            continue
        path = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{path}."))
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[path] = value
    return out


# -- the worker side ------------------------------------------------------------------------------------
_LOCAL = threading.local()  # this worker thread's FMU instances (one SlavePool per thread)


def _end_without_finalisation() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _slave_pool() -> Any:
    """This thread's SlavePool, made at its first FMU case."""
    pool = getattr(_LOCAL, "pool", None)
    if pool is None:
        from cosim.master.pool import SlavePool

        pool = _LOCAL.pool = SlavePool()
        if multiprocessing.parent_process() is not None:  # a worker process (pool or Dask nanny)
            atexit.register(_end_without_finalisation)
    return pool


def run_case(task: CaseTask) -> dict[str, Any]:
    """Run one case; never raises for a failed case: returns its record (status, error, metrics)."""
    from cosim.engine import run_python
    from cosim.run import ColumnRecorder, scenario_metrics
    from cosim.scenario.format import parse_scenario
    from cosim.system import recorded_columns, run_fmu

    start = time.perf_counter()
    record: dict[str, Any] = {"status": "failed", "error": None, "expect_failures": [], "metrics": {}}
    run_time = None
    try:
        scenario = parse_scenario(task.data, Path(task.base))
        if task.engine == "fmu":
            assert task.fmu_dir is not None, "the fmu engine needs the folder of the built FMUs"
            recorder = ColumnRecorder(recorded_columns(scenario))
            stats = run_fmu(scenario, Path(task.fmu_dir), observers=(recorder,), make_slave=_slave_pool())
        else:
            recorder = ColumnRecorder()
            stats = run_python(scenario, observers=(recorder,))
        run_time = stats.wall_time
        metrics = json_ready(scenario_metrics(scenario, recorder.columns(), stats, task.engine))
        assert isinstance(metrics, dict)
        record["metrics"] = flatten(metrics)
        record["expect_failures"] = check(metrics, task.expectations)
        record["status"] = "ok"
    except Exception as exc:  # a failed case is a result, not the end of the campaign
        record["error"] = " ".join(f"{type(exc).__name__}: {exc}".split())
    record["timing"] = {
        "case_time": time.perf_counter() - start,
        "run_time": run_time,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    return record


# -- executors ----------------------------------------------------------------------------------------
@dataclass
class Pool:
    """An executor factory, how many cases to keep in flight on it, and how many run at once;
    ``make_single``, if given, makes an executor of one worker (for retrying a case alone)."""

    make: Callable[[], cf.Executor]
    in_flight: int
    label: str
    slots: int
    make_single: Callable[[], cf.Executor] | None = None


def local_pool(workers: int) -> Pool:
    """``workers`` local worker processes (started by forkserver: their ends skip finalisation)."""
    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    context = multiprocessing.get_context(method)

    def make(size: int = workers) -> cf.Executor:
        return cf.ProcessPoolExecutor(max_workers=size, mp_context=context)

    return Pool(make, workers, f"{workers} local worker process(es)", workers, lambda: make(1))


@contextmanager
def dask_pool(address: str) -> Iterator[Pool]:
    """The workers of the Dask scheduler at ``address``, through the client's executor."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise RuntimeError("--scheduler needs dask.distributed: pip install 'wmr-mhhinf[campaign]'") from exc
    client = Client(address, timeout="10s")
    try:
        threads = sum(client.nthreads().values())
        yield Pool(
            lambda: client.get_executor(pure=False),
            max(2, 2 * threads),
            f"Dask scheduler {address} ({len(client.nthreads())} worker(s), {threads} thread(s))",
            max(1, threads),
        )
    finally:
        client.close()


# -- case files --------------------------------------------------------------------------------------
def identity(campaign: Campaign, case: Case, engine: str) -> dict[str, Any]:
    """What a stored case must match to be skipped, JSON-normalised: its inputs and the
    campaign's [expect] (a case's verdict is stored with it, so new bounds mean a new run)."""
    raw = {"base": str(campaign.base), "base_digest": campaign.base_digest, "engine": engine,
           "overrides": case.overrides, "expect": [repr(e) for e in campaign.expectations]}
    return json.loads(json.dumps(json_ready(raw)))


def case_path(out_dir: Path, case: Case) -> Path:
    return out_dir / CASES_DIR / f"{case.case_id}.json"


def read_case(path: Path) -> dict[str, Any] | None:
    """A stored case record, or None if there is none or it cannot be read."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def write_json(path: Path, data: Any) -> None:
    """``path`` written atomically (a temporary file beside it, then renamed)."""
    write_text_atomic(path, json.dumps(json_ready(data), indent=1, sort_keys=False) + "\n")


@dataclass
class SweepReport:
    """What one ``sweep`` invocation did.

    Attributes:
        total: cases in the campaign.  skipped: already done.  ran: run now.  failed: of those run.
        elapsed: wall time of running them [s].  workers: label of the pool.
        slots: cases the pool runs at once.
        case_times: each run case's time in its worker [s].  run_times: each one's run loop [s].
    """

    total: int
    skipped: int = 0
    ran: int = 0
    failed: int = 0
    elapsed: float = 0.0
    workers: str = ""
    slots: int = 1
    case_times: list[float] | None = None
    run_times: list[float] | None = None


def _submit_all(
    pool: Pool, tasks: Sequence[CaseTask], done: Callable[[CaseTask, dict[str, Any]], None]
) -> tuple[list[CaseTask], list[CaseTask]]:
    """Run ``tasks`` on a fresh executor of ``pool``, ``done`` called per result.

    Returns the tasks that were running when a worker process died and those not yet
    submitted then (both empty if none died).
    """
    queue = deque(tasks)
    running: dict[cf.Future, CaseTask] = {}
    with pool.make() as executor:
        try:
            while queue or running:
                while queue and len(running) < pool.in_flight:
                    future = executor.submit(run_case, queue[0])  # raises if the pool broke:
                    running[future] = queue.popleft()  # the task stays queued, not lost
                finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                for future in finished:
                    task = running[future]
                    try:
                        record = future.result()
                    except cf.BrokenExecutor:
                        raise
                    except Exception as exc:  # e.g. a Dask worker lost more often than allowed
                        record = _failure(f"{type(exc).__name__}: {exc}")
                    del running[future]
                    done(task, record)
        except cf.BrokenExecutor:
            return list(running.values()), list(queue)
        except BaseException:
            for future in running:
                future.cancel()
            raise
    return [], []


def _failure(error: str) -> dict[str, Any]:
    return {"status": "failed", "error": error, "expect_failures": [], "metrics": {}, "timing": {}}


def run_cases(
    campaign: Campaign,
    cases: Sequence[Case],
    out_dir: Path,
    pool: Pool,
    engine: str,
    fmu_dir: Path | None,
    retry_failed: bool = False,
    log: Callable[[str], None] = lambda _msg: None,
) -> SweepReport:
    """Run the cases of ``campaign`` not yet in ``out_dir``/cases; write each one as it ends."""
    cases_dir = out_dir / CASES_DIR
    cases_dir.mkdir(parents=True, exist_ok=True)
    report = SweepReport(total=len(cases), workers=pool.label, slots=pool.slots, case_times=[], run_times=[])
    by_id = {c.case_id: c for c in cases}
    todo: list[CaseTask] = []
    for case in cases:
        stored = read_case(case_path(out_dir, case))
        same = stored is not None and stored.get("identity") == identity(campaign, case, engine)
        if same and (stored["status"] == "ok" or not retry_failed):  # type: ignore[index]
            report.skipped += 1
            continue
        todo.append(CaseTask(case.case_id, dict(case.scenario_data), str(campaign.base), engine,
                             None if fmu_dir is None else str(fmu_dir.resolve()), campaign.expectations))

    def done(task: CaseTask, record: dict[str, Any]) -> None:
        case = by_id[task.case_id]
        full = {
            "case": case.case_id, "index": case.index, "grid_point": case.grid_point, "sample": case.sample,
            "inputs": case.inputs, "identity": identity(campaign, case, engine), **record,
        }
        write_json(case_path(out_dir, case), full)
        report.ran += 1
        report.failed += record["status"] != "ok"
        timing = record.get("timing") or {}
        if timing.get("case_time") is not None:
            report.case_times.append(timing["case_time"])  # type: ignore[union-attr]
        if timing.get("run_time") is not None:
            report.run_times.append(timing["run_time"])  # type: ignore[union-attr]
        status = "ok" if record["status"] == "ok" else f"FAILED: {record['error']}"
        log(f"[{report.skipped + report.ran}/{report.total}] {case.case_id} {status}")

    start = time.perf_counter()
    pending = todo
    while pending:
        suspects, pending = _submit_all(pool, pending, done)
        alone = Pool(pool.make_single or pool.make, 1, pool.label, pool.slots)
        for task in suspects:  # alone in a fresh pool each: one that kills its worker again is the culprit
            if any(_submit_all(alone, [task], done)):
                done(task, _failure("the worker process running this case died"))
    report.elapsed = time.perf_counter() - start
    return report
