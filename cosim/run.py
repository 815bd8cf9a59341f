"""One scenario run, end to end: engine, results folder, metrics and figures."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from cosim.engine import RunStatistics, run_python
from cosim.master.execution import MasterError
from cosim.results.metrics import compute_metrics
from cosim.results.writer import COLUMNS, ResultsWriter
from cosim.scenario.format import Scenario
from cosim.system import recorded_columns, run_fmu
from fmu_controller.config import MHHinfConfig


class ColumnRecorder:
    """An observer that keeps every row in memory, for metrics and figures."""

    def __init__(self, columns: Sequence[str] = COLUMNS) -> None:
        self.names = tuple(columns)
        self.rows: list[Sequence[float]] = []

    def __call__(self, row: Sequence[float]) -> None:
        self.rows.append(row)

    def columns(self) -> dict[str, np.ndarray]:
        """The recorded rows as one (n,) array per column name."""
        table = np.array(self.rows, dtype=float).reshape(len(self.rows), len(self.names))
        return {name: table[:, i] for i, name in enumerate(self.names)}


def scenario_metrics(
    scenario: Scenario, columns: dict[str, np.ndarray], stats: RunStatistics, engine: str
) -> dict:
    """metrics.json of a run: the recorded figures plus the engine's counts and timings."""
    config = scenario.controller.config
    windows = [(w.name, w.start, w.stop) for w in scenario.windows]
    if isinstance(config, MHHinfConfig):
        metrics = compute_metrics(columns, windows, scenario.plant.robot.tau_max, config.Ts,
                                  c_weights=config.c_weights, r_c=config.r_c)
    else:  # DFL: the paper's C and r_c
        metrics = compute_metrics(columns, windows, scenario.plant.robot.tau_max, None)
    stop = scenario.stop_time
    metrics.update(
        scenario=scenario.name,
        controller=scenario.controller.kind,
        engine=engine,
        stop_time=stop,
        lmi_solves=stats.lmi_solves,
        solver_iterations=stats.iterations,
        solves_per_instant=(stats.lmi_solves / len(stats.solve_times)) if stats.solve_times else None,
        wall_time=stats.wall_time,
        controller_time=stats.controller_time,
        plant_time=stats.plant_time,
        real_time_factor=stop / stats.wall_time if stats.wall_time > 0 else None,
    )
    return metrics


ENGINES = ("fmu", "python")


def run_scenario(
    scenario: Scenario,
    out_dir: Path,
    engine: str = "python",
    fmu_dir: Path | None = None,
    figures: bool = True,
    progress: Callable[[float], None] | None = None,
) -> dict:
    """Run ``scenario`` into ``out_dir`` with the ``engine`` "python" or "fmu"; returns its metrics.

    ``fmu_dir`` holds the built FMUs (for "fmu"). ``out_dir`` is replaced as a whole when
    the run ends; a run that fails leaves a folder whose metrics.json says
    ``"complete": false``, the error, and for an FMU, which one and when, with every
    row up to the failure.
    """
    from cosim.results.plots import write_figures  # matplotlib only when figures are made

    columns_recorded = recorded_columns(scenario) if engine == "fmu" else list(COLUMNS)
    recorder = ColumnRecorder(columns_recorded)
    writer = ResultsWriter(out_dir, columns_recorded)
    observers = (writer.add_row, recorder)
    try:
        if engine == "fmu":
            assert fmu_dir is not None, "the fmu engine needs the folder of the built FMUs"
            stats = run_fmu(scenario, fmu_dir, observers=observers, progress=progress)
        else:
            stats = run_python(scenario, observers=observers, progress=progress)
        columns = recorder.columns()
        metrics = scenario_metrics(scenario, columns, stats, engine)
    except BaseException as exc:
        failure: dict[str, object] = {"scenario": scenario.name, "engine": engine}
        if isinstance(exc, MasterError):
            failure.update(failed_fmu=exc.instance, failed_at=exc.time)
        writer.abort(failure, error=f"{type(exc).__name__}: {exc}")
        raise
    draw = None
    if figures:

        def draw(folder: Path) -> None:
            write_figures(columns, folder, scenario.plant.robot.tau_max, scenario.name)

    writer.commit(metrics, figures=draw)
    return metrics
