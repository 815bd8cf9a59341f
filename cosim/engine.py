"""The direct Python engine: the scenario's robot and controller stepped in-process.

It follows the master's semantics (ARCHITECTURE.md) with the same Python objects the
FMUs wrap, so that it is the reference the FMU co-simulation is checked against:

    for n = 0 … N (t_n = n·h, h the base step):
        ξ(t_n)  ← robot outputs                                  (plant first)
        w(t_n)  ← scenario disturbances
        if t_n is a controller communication point:
            τ ← controller.evaluate(t_n, ξ(t_n))                 (direct feedthrough)
        robot inputs ← τ, w;  observers record the row at t_n
        robot.do_step(h)                                         (inputs held over [t_n, t_n+1))

Between its communication points the controller's outputs are held, as an FMU's are.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from cosim.scenario.format import ControllerSpec, ReferenceSpec, Scenario
from cosim.scenario.wiring import default_links
from fmu_controller.base import Controller, ControllerOutput
from fmu_controller.config import DFLConfig, MHHinfConfig
from plant_models.parameters import RobotParameters
from plant_models.robot import STATE_NAMES, Robot
from references.flat import FlatReference
from references.library import build_reference

#: The robot's parameters that events and signals may change during a run (as in WMRPlant).
TUNABLE = ("m", "I", "tau_max")

#: An observer receives each recorded row, in the order of ``cosim.results.writer.COLUMNS``.
Observer = Callable[[Sequence[float]], None]


def make_reference(spec: ReferenceSpec, model: RobotParameters) -> FlatReference:
    """The flat reference of a scenario, time-scaled as resolved at load; u_d is computed with
    the controller's ``model`` (the same object the controller FMU builds)."""
    return build_reference(spec.definition if spec.definition is not None else spec.plain(), model)


def make_controller(spec: ControllerSpec, reference: FlatReference) -> Controller:
    """The controller object of a scenario (the same one its FMU wraps).

    Its module is imported here, not with this one: the FMU engine, which uses this module's
    other functions, never loads the controllers' numerics into the master's process.
    """
    if isinstance(spec.config, MHHinfConfig):
        from fmu_controller.mh_hinf import MovingHorizonHinf

        return MovingHorizonHinf(spec.config, reference, spec.model)
    if isinstance(spec.config, DFLConfig):
        from fmu_controller.dfl import DFLController

        return DFLController(spec.config, reference, spec.model)
    raise TypeError(f"unknown controller configuration {type(spec.config).__name__}")


def initial_state(scenario: Scenario, reference: FlatReference) -> np.ndarray:
    """ξ(0), (5,): ξ_d(0) + ξ_e(0) in "error" mode, or the given state in "absolute" mode."""
    value = np.asarray(scenario.plant.initial.value, dtype=float)
    if scenario.plant.initial.mode == "error":
        return reference.at(0.0)[0] + value
    return value


@dataclass
class RunStatistics:
    """Counts and timings the engine collects beside the recorded rows.

    Attributes:
        lmi_solves: LMI solves over the run.  iterations: solver iterations over the run.
        controller_time: wall time in ``controller.evaluate`` [s].
        plant_time: wall time in the robot's integration [s].
        wall_time: wall time of the whole loop [s].
        solve_times: wall time of the LMI solves at each sampling instant [s].
    """

    lmi_solves: int = 0
    iterations: int = 0
    controller_time: float = 0.0
    plant_time: float = 0.0
    wall_time: float = 0.0
    solve_times: list[float] = field(default_factory=list)


class ReferenceColumns:
    """The ``reference.*`` columns ξ_d(t_n) at the base steps t_n = n·h, for the rows of both
    engines (the FMU master's and :func:`run_python`).

    Evaluated vectorised, :data:`CHUNK` base steps at a time (the times n·h as the master
    computes them), instead of one :meth:`FlatReference.at` per row; element by element the
    same arithmetic, so the same doubles.

    Args:
        reference: the scenario's reference.
        base_step: h [s].
    """

    CHUNK = 1000

    def __init__(self, reference: FlatReference, base_step: float) -> None:
        self.reference = reference
        self.base_step = base_step
        self._first = 0
        self._rows: list[list[float]] = []

    def __call__(self, t: float) -> list[float]:
        """ξ_d at t = n·h [m, m, rad, m/s, rad/s] as 5 floats."""
        n = round(t / self.base_step)
        i = n - self._first
        if not 0 <= i < len(self._rows):
            self._first, i = n, 0
            times = np.arange(n, n + self.CHUNK, dtype=float) * self.base_step
            self._rows = self.reference.sample(times).xi_d.tolist()
        return self._rows[i]


def record(
    t: float, robot: Robot, xi_meas: np.ndarray, out: ControllerOutput, xi_d: Sequence[float]
) -> list[float]:
    """One row in the order of ``cosim.results.writer.COLUMNS``; ``xi_d`` is the reference at t, (5,)."""
    return [
        t,
        *robot.xi,
        *robot.tau_cmd,
        *robot.w,
        *robot.tau_applied,
        *xi_meas,
        *out.tau,
        out.gamma,
        out.eps,
        out.lyapunov_ratio,
        *out.xi_d,
        out.status,
        out.solve_time,
        *xi_d,
    ]


@dataclass(frozen=True)
class LoopObjects:
    """The Python objects of one run: what the FMUs wrap, built from a scenario."""

    reference: FlatReference
    controller: Controller
    robot: Robot


def build_objects(scenario: Scenario) -> LoopObjects:
    """The reference, controller and robot of ``scenario``, at their initial state."""
    reference = make_reference(scenario.reference, scenario.controller.model)
    controller = make_controller(scenario.controller, reference)
    robot = Robot(scenario.plant.robot, initial_state(scenario, reference), scenario.plant.integration_step)
    return LoopObjects(reference, controller, robot)


def run_python(
    scenario: Scenario,
    observers: Sequence[Observer] = (),
    progress: Callable[[float], None] | None = None,
    objects: LoopObjects | None = None,
) -> RunStatistics:
    """Run ``scenario`` in-process; every row goes to each observer. Returns the statistics.

    ``progress`` (optional) is called with the fraction done, about a hundred times.
    ``objects`` (optional) are the objects to run, from :func:`build_objects`, for a
    caller that inspects them afterwards.
    """
    if scenario.fmus or set(scenario.links) != set(default_links()) or scenario.plant.fmu is not None:
        raise ValueError(
            f"{scenario.path}: the python engine runs the plant and controller objects only; "
            "this scenario adds FMUs or connections, or its robot is an FMU: use --engine fmu"
        )
    h = scenario.step
    n_steps = round(scenario.stop_time / h)
    ctrl_every = round(scenario.controller.step / h)
    manipulators = scenario.manipulators()
    meas = [manipulators.get(("controller", name)) for name in STATE_NAMES]
    actuation = [manipulators.get(("plant", name)) for name in ("tau1", "tau2", "w1", "w2")]
    tuned = {name: m for (inst, name), m in manipulators.items() if inst == "plant" and name in TUNABLE}
    loop = objects if objects is not None else build_objects(scenario)
    reference, controller, robot = loop.reference, loop.controller, loop.robot
    reference_columns = ReferenceColumns(reference, h)  # the same doubles as the FMU engine's
    stats = RunStatistics()
    out: ControllerOutput | None = None
    xi_meas = robot.xi.copy()
    report_every = max(1, n_steps // 100)
    start = time.perf_counter()
    for n in range(n_steps + 1):
        t = n * h
        if n % ctrl_every == 0:  # the controller's communication point: its inputs, manipulated
            xi_meas = np.array([x if m is None else m(t, x) for x, m in zip(robot.xi, meas, strict=True)])
            c0 = time.perf_counter()
            out = controller.evaluate(t, xi_meas)
            stats.controller_time += time.perf_counter() - c0
            if out.solves:
                stats.lmi_solves += out.solves
                stats.iterations += out.iterations
                stats.solve_times.append(out.solve_time)
        assert out is not None
        if tuned:  # the robot's tunable parameters, as the FMU's master sets them
            base = scenario.plant.robot
            robot.params = replace(base, **{k: m(t, getattr(base, k)) for k, m in tuned.items()})
        u = [*out.tau, None, None]  # tau1, tau2 from the controller; w1, w2 unconnected
        u = [(0.0 if x is None else x) if m is None else m(t, x) for x, m in zip(u, actuation, strict=True)]
        robot.set_inputs(np.array(u[:2]), np.array(u[2:]))
        row = record(t, robot, xi_meas, out, reference_columns(t))
        for observer in observers:
            observer(row)
        if n < n_steps:
            p0 = time.perf_counter()
            robot.do_step(h)
            stats.plant_time += time.perf_counter() - p0
        if progress is not None and n % report_every == 0:
            progress(n / n_steps)
    stats.wall_time = time.perf_counter() - start
    return stats
