"""Speed of a whole run of the paper's scenario through the FMUs (issue 9's figures).

    python benchmarks/bench_run.py [--repeat 5] [--scenario FILE ...] [--skip-cli]

For each scenario (default: scenarios/paper_fig4.toml and its DFL comparison
scenarios/paper_fig4_dfl_a.toml) it prints medians over ``--repeat`` runs of:

* the CLI: wall time of ``wmr-cosim run SCENARIO --no-figures`` in a fresh process, Python
  start-up and imports included, with the FMUs already built; and the time the figures add;
* one co-simulation in this process: its wall time and the time spent in each FMU's calls
  (controller, robot; FMI calls included) as the master measures them, the master being the
  rest; the robot's share is also given of the CLI's wall time;
* the numerics inside the FMUs, timed in the same runs (the FMUs' own classes, as this
  process imported them, are wrapped with timers after an untimed run): building the
  reference, controller and robot at fmi2ExitInitializationMode, the controller's evaluate
  and the robot's do_step. The FMI and master overhead is each run's wall time minus those,
  and minus what the timers themselves add outside the time they measure (calibrated on an
  empty method in the same process, times the timed calls of the run: about 5250);
  the Python engine doing the same work is timed too, for comparison, and the master alone,
  with every FMU call a stub;
* the controller's latency at its sampling instants through its FMU alone: from setting the
  measured state (fmi2SetReal) to the torque read back (fmi2GetReal), p50 and p99, and the same
  with the fmi2DoStep that follows. The inputs are the measurements the co-simulation gave the
  controller, replayed, so the FMU solves the same problems as in the run.

The machine is shared; the spread (min–max) is printed beside each median. Python writes
bytecode caches here, as a normal installation does, also when ``PYTHONDONTWRITEBYTECODE``
is set (as on the machines this project is developed on): the first CLI run, not timed,
writes them.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.engine import build_objects, run_python  # noqa: E402
from cosim.fmu_build import build  # noqa: E402
from cosim.master.slave import Slave  # noqa: E402
from cosim.run import ColumnRecorder  # noqa: E402
from cosim.scenario.format import Scenario, load_scenario  # noqa: E402
from cosim.system import (  # noqa: E402
    FMU_NAMES,
    build_execution,
    controller_parameters,
    fmus_needed,
    recorded_columns,
    run_fmu,
)
from plant_models.robot import STATE_NAMES  # noqa: E402

DEFAULT_SCENARIOS = (ROOT / "scenarios" / "paper_fig4.toml", ROOT / "scenarios" / "paper_fig4_dfl_a.toml")


def spread(values: Sequence[float], unit: str = "s", scale: float = 1.0, digits: int = 3) -> str:
    """'median unit (min–max)' of ``values`` times ``scale``."""
    v = [x * scale for x in values]
    return f"{statistics.median(v):.{digits}f} {unit} ({min(v):.{digits}f}–{max(v):.{digits}f})"


def cli_wall(scenario: Path, fmu_dir: Path, figures: bool, repeat: int) -> list[float]:
    """Wall times of ``python -m cosim.cli run`` in fresh processes [s], after one untimed run."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(-1, repeat):
            cmd = [sys.executable, "-m", "cosim.cli", "run", str(scenario), "--quiet",
                   "--fmu-dir", str(fmu_dir), "--out", str(Path(tmp) / f"run{i}")]
            if not figures:
                cmd.append("--no-figures")
            start = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, cwd=tmp)
            if i >= 0:
                times.append(time.perf_counter() - start)
    return times


def controller_inputs(scenario: Scenario, columns: dict[str, np.ndarray]) -> list[tuple[float, list[float]]]:
    """(t_k, measured state given to the controller) at each of its communication points."""
    every = round(scenario.controller.step / scenario.step)
    t = columns["time"]
    states = np.column_stack([columns[f"controller.{s}"] for s in STATE_NAMES])
    return [(float(t[i]), states[i].tolist()) for i in range(0, len(t) - 1, every)]


def latencies(
    scenario: Scenario, fmu_dir: Path, inputs: list[tuple[float, list[float]]]
) -> tuple[list[float], list[float]]:
    """Per communication point: set inputs → tau read [s], and the same up to fmi2DoStep's end [s]."""
    slave = Slave(fmu_dir / f"{FMU_NAMES[scenario.controller.kind]}.fmu", "controller")
    to_tau, to_step = [], []
    try:
        slave.instantiate()
        slave.setup_experiment(0.0)
        slave.enter_initialization_mode()
        params = controller_parameters(scenario)
        slave.set(list(params), list(params.values()))
        slave.exit_initialization_mode()
        set_state = slave.writer(list(STATE_NAMES))
        get_tau = slave.reader(["tau1", "tau2"])
        h = scenario.controller.step
        for t, xi in inputs:
            start = time.perf_counter()
            set_state(xi)
            get_tau()
            mid = time.perf_counter()
            status = slave.do_step(t, h)
            end = time.perf_counter()
            if status >= 2:
                raise RuntimeError(f"the controller FMU refused the step at t = {t:g} s: {slave.log[-1:]}")
            to_tau.append(mid - start)
            to_step.append(end - start)
    finally:
        slave.free()
    return to_tau, to_step


class InsideTimer:
    """Time spent in the numerics inside the FMUs of this process [s], by wrapping the methods
    of their vendored classes (``wmr_<hash>.…`` in ``sys.modules``, imported by a first run)."""

    METHODS = (
        ("fmus.controller", "ControllerSlave", "prepare", "build"),
        ("fmus.plant", "WMRPlant", "prepare", "build"),
        ("fmu_controller.mh_hinf", "MovingHorizonHinf", "evaluate", "controller"),
        ("fmu_controller.dfl", "DFLController", "evaluate", "controller"),
        ("plant_models.robot", "Robot", "do_step", "robot"),
    )

    def __init__(self) -> None:
        self.totals = {"build": 0.0, "controller": 0.0, "robot": 0.0}
        self.calls = 0  # timed calls since the last take()
        self.wrapped: set[tuple[str, str]] = set()

    def scan(self) -> None:
        """Wrap the methods of the FMUs' classes imported since the last scan."""
        for name, module in list(sys.modules.items()):
            if not name.startswith("wmr_"):
                continue
            for suffix, cls_name, method, kind in self.METHODS:
                if name.endswith("." + suffix) and (name, cls_name) not in self.wrapped:
                    cls = getattr(module, cls_name, None)
                    if cls is not None and method in cls.__dict__:
                        self._wrap(cls, method, kind)
                        self.wrapped.add((name, cls_name))

    def _wrap(self, cls: type, method: str, kind: str) -> None:
        setattr(cls, method, self._timed(cls.__dict__[method], kind))

    def _timed(self, inner, kind: str):
        totals = self.totals

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                totals[kind] += time.perf_counter() - start
                self.calls += 1

        return timed

    def take(self) -> tuple[dict[str, float], int]:
        """The totals since the last call and the number of timed calls, then zero."""
        out, calls = dict(self.totals), self.calls
        for key in self.totals:
            self.totals[key] = 0.0
        self.calls = 0
        return out, calls

    def cost_per_call(self, calls: int = 20000, repeat: int = 7) -> float:
        """The time a timer adds to a call that it does not measure itself [s], and that so
        counts as overhead: over a timed empty method, the wall time not recorded, less the
        wall time of the same method untimed. Median of ``repeat`` interleaved sets."""

        class Empty:
            def method(self) -> None:
                return None

        plain = Empty().method
        timed = type("Timed", (), {"method": self._timed(Empty.method, "build")})().method
        saved = self.take()
        extra = []
        for _ in range(repeat):
            start = time.perf_counter()
            for _ in range(calls):
                plain()
            middle = time.perf_counter()
            for _ in range(calls):
                timed()
            end = time.perf_counter()
            recorded = self.take()[0]["build"]
            extra.append(((end - middle - recorded) - (middle - start)) / calls)
        self.totals.update(saved[0])
        self.calls = saved[1]
        return max(0.0, statistics.median(extra))


class _StubSlave:
    """Stands in for a :class:`~cosim.master.slave.Slave` with every FMI call doing nothing: reads give
    0.5, steps return OK. The rest (names, variables, model description) is the real FMU's."""

    def __init__(self, slave: Slave) -> None:
        self._slave = slave

    def __getattr__(self, name: str):
        return getattr(self._slave, name)

    def instantiate(self) -> None: ...
    def setup_experiment(self, start_time: float) -> None: ...
    def enter_initialization_mode(self) -> None: ...
    def exit_initialization_mode(self) -> None: ...
    def free(self) -> None: ...
    def set(self, names: Sequence[str], values: Sequence[float]) -> None: ...

    def get(self, names: Sequence[str]) -> list[float]:
        return [0.5] * len(names)

    def reader(self, names: Sequence[str]):
        values = [0.5] * len(names)
        return lambda: [v * 1.0 for v in values]  # new float objects at each read, as an FMU's

    def writer(self, names: Sequence[str]):
        return lambda values: None

    def do_step(self, t: float, h: float) -> int:
        return 0


def master_alone(scenario: Scenario, fmu_dir: Path, repeat: int) -> list[float]:
    """Wall times [s] of the scenario's execution with every FMU call a stub: the master's own
    Python (plans, manipulators, rows, the reference columns, observers), without the FMUs."""

    def stub(fmu: Path, name: str) -> _StubSlave:
        return _StubSlave(Slave(fmu, name))

    walls = []
    for _ in range(repeat):
        execution, reference_columns = build_execution(scenario, fmu_dir, stub)  # type: ignore[arg-type]
        recorder = ColumnRecorder(recorded_columns(scenario))
        walls.append(execution.run(scenario.stop_time, [recorder], reference_columns))
    return walls


def bench(path: Path, fmu_dir: Path, repeat: int, skip_cli: bool, timer: InsideTimer) -> None:
    scenario = load_scenario(path)
    print(f"\n== {scenario.name} ({scenario.controller.kind}): {scenario.stop_time:g} s simulated, "
          f"base step {scenario.step:g} s, controller step {scenario.controller.step:g} s, {repeat} runs")
    cli = []
    if not skip_cli:
        cli = cli_wall(path, fmu_dir, figures=False, repeat=repeat)
        with_figures = cli_wall(path, fmu_dir, figures=True, repeat=repeat)
        extra = statistics.median(with_figures) - statistics.median(cli)
        print(f"CLI run --no-figures        {spread(cli)}")
        print(f"CLI run with figures        {spread(with_figures)}: the figures add {extra:.3f} s")
    run_fmu(scenario, fmu_dir)  # untimed: imports the FMUs' modules into this process
    timer.scan()
    walls, ctrl, plant, inside, timed_calls, columns = [], [], [], [], [], None
    for _ in range(repeat):
        recorder = ColumnRecorder(recorded_columns(scenario))
        timer.take()
        stats = run_fmu(scenario, fmu_dir, observers=(recorder,))
        totals, calls = timer.take()
        inside.append(totals)
        timed_calls.append(calls)
        walls.append(stats.wall_time)
        ctrl.append(stats.controller_time)
        plant.append(stats.plant_time)
        columns = recorder.columns()
    master = [w - c - p for w, c, p in zip(walls, ctrl, plant, strict=True)]
    wall = statistics.median(walls)

    def share(values: list[float], of: float) -> str:
        return f"{100 * statistics.median(values) / of:4.1f} %"

    print(f"co-simulation in-process    {spread(walls)}")
    print(f"  controller FMU calls      {spread(ctrl)}  {share(ctrl, wall)}")
    print(f"  robot FMU calls           {spread(plant)}  {share(plant, wall)}"
          + (f"  ({share(plant, statistics.median(cli))} of the CLI run)" if cli else ""))
    print(f"  master (the rest)         {spread(master)}  {share(master, wall)}")
    if any(inside_run.values() for inside_run in inside):
        parts = {k: [d[k] for d in inside] for k in ("build", "controller", "robot")}
        per_call = timer.cost_per_call()
        timers = [per_call * c for c in timed_calls]
        overheads = [w - sum(d.values()) - x for w, d, x in zip(walls, inside, timers, strict=True)]
        shares = [100 * o / w for o, w in zip(overheads, walls, strict=True)]
        print(f"numerics inside the FMUs    building {spread(parts['build'])}, controller "
              f"{spread(parts['controller'])}, robot {spread(parts['robot'])}")
        print(f"  FMI and master overhead   {spread(overheads)}, "
              f"{statistics.median(shares):4.1f} % of the run ({min(shares):.1f}–{max(shares):.1f} %)")
        print(f"    (less the timers' own cost: {statistics.median(timed_calls)} timed calls a run at "
              f"{per_call * 1e6:.2f} µs, {statistics.median(timers) * 1e3:.1f} ms)")
    alone = master_alone(scenario, fmu_dir, repeat)
    steps = round(scenario.stop_time / scenario.step)
    print(f"the master alone (every FMU call a stub) {spread(alone)}, "
          f"{1e6 * statistics.median(alone) / steps:.1f} µs a base step")
    num_build, num_ctrl, num_plant = [], [], []
    for _ in range(repeat):
        start = time.perf_counter()
        objects = build_objects(scenario)
        num_build.append(time.perf_counter() - start)
        numerics = run_python(scenario, objects=objects)
        num_ctrl.append(numerics.controller_time)
        num_plant.append(numerics.plant_time)
    print(f"the same on the Python engine: building {spread(num_build)}, "
          f"controller.evaluate {spread(num_ctrl)}, Robot.do_step {spread(num_plant)}")
    assert columns is not None
    inputs = controller_inputs(scenario, columns)
    to_tau, to_step = [], []
    for _ in range(repeat):
        a, b = latencies(scenario, fmu_dir, inputs)
        to_tau.append(a)
        to_step.append(b)
    for label, runs in (("set inputs → tau read", to_tau), ("  … → fmi2DoStep done", to_step)):
        p50 = [float(np.percentile(r, 50)) for r in runs]
        p99 = [float(np.percentile(r, 99)) for r in runs]
        print(f"latency {label:<24}p50 {spread(p50, 'ms', 1e3, 2)}  p99 {spread(p99, 'ms', 1e3, 2)}"
              f"  ({len(inputs)} instants)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure (default 5)")
    parser.add_argument("--scenario", type=Path, nargs="+", default=list(DEFAULT_SCENARIOS))
    parser.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("--skip-cli", action="store_true", help="no CLI runs (in-process figures only)")
    args = parser.parse_args()
    sys.dont_write_bytecode = False  # the FMUs' modules, imported in this process (see above)
    args.scenario = [p.resolve() for p in args.scenario]  # the CLI runs in a temporary folder
    scenarios = [load_scenario(p) for p in args.scenario]
    build(fmus_needed(scenarios), args.fmu_dir, log=lambda _msg: None)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"machine {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, load average {load:.2f} at the start")
    timer = InsideTimer()
    for path in args.scenario:
        bench(path, args.fmu_dir, args.repeat, args.skip_cli, timer)
    sys.stdout.flush()
    os._exit(0)  # pythonfmu 0.7's exit-time destructors after many instances (see cosim.cli)


if __name__ == "__main__":
    main()
