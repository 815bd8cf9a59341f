"""A scenario as a co-simulation of the project's FMUs: slaves, parameters, connections.

The paper's loop is two slaves, ``plant`` (WMRPlant.fmu, at the base step) and
``controller`` (MHHinfController.fmu or DFLController.fmu, at the controller's step):

    plant.x, y, phi, v, omega → controller.x, y, phi, v, omega
    controller.tau1, tau2     → plant.tau1, tau2
    scenario disturbances     → plant.w1, w2          (manipulators)

Every row records the columns of :data:`cosim.results.writer.COLUMNS`, the reference ξ_d(t)
computed from the scenario's ``[reference]`` as the Python engine does.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Collection, Sequence
from pathlib import Path

import numpy as np

from cosim.engine import ReferenceColumns, RunStatistics, initial_state, make_reference
from cosim.master.execution import Connection, Execution, Member
from cosim.master.slave import Slave
from cosim.results.writer import COLUMNS
from cosim.scenario.format import Scenario
from fmu_controller.config import DFLConfig, MHHinfConfig
from plant_models.robot import STATE_NAMES
from references.library import to_json

#: The model name (and file stem) of the pythonfmu FMU for the plant and for each controller kind.
FMU_NAMES = {"plant": "WMRPlant", "mh_hinf": "MHHinfController", "dfl": "DFLController"}
#: The native (C) twin of a pythonfmu FMU, where there is one (fmus/native).
NATIVE_TWINS = {"WMRPlant": "WMRPlantNative", "MHHinfController": "MHHinfControllerNative"}


def fmu_name(scenario: Scenario, role: str) -> str:
    """The model name of the FMU that plays ``role`` ("plant" or the controller's kind) in the
    scenario: the pythonfmu FMU, or its native twin where ``[scenario] fmus = "native"`` and
    there is one."""
    name = FMU_NAMES[role]
    return NATIVE_TWINS.get(name, name) if scenario.fmu_kind == "native" else name


def fmus_needed(scenarios: Sequence[Scenario]) -> list[str]:
    """Model names of the FMUs the scenarios run on (the robot's even where a scenario brings
    its own: the robot FMU is the one every build starts from)."""
    names = {"WMRPlant"}
    for s in scenarios:
        names.add(fmu_name(s, s.controller.kind))
        if s.plant.fmu is None:
            names.add(fmu_name(s, "plant"))
    return sorted(names, key=lambda n: (n != "WMRPlant", n))


def plant_fmu(scenario: Scenario, fmu_dir: Path) -> Path:
    """The robot's FMU file: the scenario's ``[plant] fmu``, else WMRPlant.fmu (or its native
    twin) in ``fmu_dir``."""
    return scenario.plant.fmu or fmu_dir / f"{fmu_name(scenario, 'plant')}.fmu"


def controller_fmu(scenario: Scenario, fmu_dir: Path) -> Path:
    """The controller's FMU file in ``fmu_dir``."""
    return fmu_dir / f"{fmu_name(scenario, scenario.controller.kind)}.fmu"


def plant_parameters(
    scenario: Scenario, xi0: Sequence[float] | np.ndarray, names: Collection[str] | None = None
) -> dict[str, float]:
    """The robot FMU's parameters for the scenario's robot and initial state ξ(0): WMRPlant's;
    for a user's robot FMU (``[plant] fmu``, whose parameters are ``names``) those of them it
    has, and its own ``[plant.parameters]`` (the scenario's are checked on load)."""
    r = scenario.plant.robot
    params = {
        "m": r.m,
        "I": r.I,
        "b": r.b,
        "l": r.l,
        "tau_max": r.tau_max,
        "integration_step": scenario.plant.integration_step,
    }
    params.update({f"{name}0": float(x) for name, x in zip(STATE_NAMES, xi0, strict=True)})
    if scenario.plant.fmu is not None and names is not None:
        params = {k: v for k, v in params.items() if k in names}
        params.update(scenario.plant.fmu_parameters)
    return params


def reference_parameters(scenario: Scenario) -> dict[str, float | str]:
    """The controller FMU's reference parameters: a1, a2, a3 for the plain eight, else the
    resolved definition as the JSON String parameter ``reference``."""
    ref = scenario.reference
    definition = ref.definition if ref.definition is not None else ref.plain()
    if definition == {"kind": "eight", **ref.params}:
        return dict(ref.params)
    return {"reference": to_json(definition)}


def controller_parameters(scenario: Scenario) -> dict[str, float | str]:
    """The controller FMU's parameters: its model, the reference, and its tuning."""
    spec = scenario.controller
    model = spec.model
    params = {"m": model.m, "I": model.I, "b": model.b, "l": model.l, **reference_parameters(scenario)}
    config = spec.config
    if isinstance(config, MHHinfConfig):
        params.update(
            Ts=config.Ts,
            r_c=config.r_c,
            q1=config.q1,
            q2=config.q2,
            tau_max=config.tau_max,
            umax_grid=config.umax_grid,
            lmi_margin=config.lmi_margin,
            eps_margin=config.eps_margin,
            check_tol=config.check_tol,
            relaxation=config.relaxation,
            eps_step=config.eps_step,
            ladder_steps=config.ladder_steps,
        )
        params.update({f"c{j}": c for j, c in enumerate(config.c_weights, start=1)})
    elif isinstance(config, DFLConfig):
        params.update(k_a=config.k_a, k_p=config.k_p, k_d=config.k_d, v_min=config.v_min)
    return params


def recorded_columns(scenario: Scenario) -> list[str]:
    """The columns of results.csv: :data:`COLUMNS` with the inputs and outputs of added FMUs
    inserted before the ``reference.*`` columns (which the master computes, so come last)."""
    from cosim.scenario.wiring import fmu_variables_of

    extra = [
        f"{fmu.name}.{var}"
        for fmu in scenario.fmus
        for var, causality in fmu_variables_of(fmu.path).items()
        if causality in ("input", "output")
    ]
    standard = [c for c in COLUMNS if not c.startswith("reference.")]
    return [*standard, *extra, *(c for c in COLUMNS if c.startswith("reference."))]


#: Makes the slave of an instance from its .fmu file and instance name (default: a fresh :class:`Slave`).
SlaveFactory = Callable[[Path, str], Slave]


def build_execution(
    scenario: Scenario, fmu_dir: Path, make_slave: SlaveFactory = Slave
) -> tuple[Execution, Callable[[float], list[float]]]:
    """The execution of ``scenario`` on the FMUs in ``fmu_dir``, and the reference columns.

    ``make_slave`` gives the slave of each instance, e.g. one kept loaded across runs
    (cosim.master.pool).
    """
    reference = make_reference(scenario.reference, scenario.controller.model)
    plant = make_slave(plant_fmu(scenario, fmu_dir), "plant")
    controller = make_slave(controller_fmu(scenario, fmu_dir), "controller")
    robot = plant_parameters(scenario, initial_state(scenario, reference), plant.names("parameter"))
    members = {
        "plant": Member(plant, 1, robot),
        "controller": Member(
            controller, round(scenario.controller.step / scenario.step), controller_parameters(scenario)
        ),
    }
    for extra in scenario.fmus:
        members[extra.name] = Member(
            make_slave(extra.path, extra.name), round(extra.step / scenario.step), dict(extra.parameters)
        )
    connections = [Connection(lk.source, lk.output, lk.target, lk.input) for lk in scenario.links]
    manipulators = scenario.manipulators()
    recorded = [
        tuple(c.split(".", 1)) for c in recorded_columns(scenario)[1:] if not c.startswith("reference.")
    ]
    probes = [("controller", "solves"), ("controller", "iterations")]
    execution = Execution(scenario.step, members, connections, manipulators, recorded, probes)  # type: ignore[arg-type]

    return execution, ReferenceColumns(reference, scenario.step)


def run_fmu(
    scenario: Scenario,
    fmu_dir: Path,
    observers: Sequence[Callable[[Sequence[float]], None]] = (),
    progress: Callable[[float], None] | None = None,
    make_slave: SlaveFactory = Slave,
) -> RunStatistics:
    """Co-simulate ``scenario`` through the FMUs in ``fmu_dir``; rows go to the observers.

    ``make_slave``: as for :func:`build_execution`.
    """
    execution, reference_columns = build_execution(scenario, fmu_dir, make_slave)
    stats = RunStatistics()
    every = execution.members["controller"].every
    i_solve = 1 + execution.recorded.index(("controller", "solve_time"))

    rows = itertools.count()  # one row per base step

    def count(row: Sequence[float]) -> None:
        """At the controller's points: its solves, iterations and solve time, as the Python engine counts."""
        if next(rows) % every == 0:
            solves = int(execution.values[("controller", "solves")])
            if solves:
                stats.lmi_solves += solves
                stats.iterations += int(execution.values[("controller", "iterations")])
                stats.solve_times.append(row[i_solve])

    start = time.perf_counter()
    execution.run(scenario.stop_time, [*observers, count], reference_columns, progress)
    stats.wall_time = time.perf_counter() - start
    stats.controller_time = execution.members["controller"].time_in_calls
    stats.plant_time = execution.members["plant"].time_in_calls
    return stats
