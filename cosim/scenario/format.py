"""The TOML scenario format, validated on load.

:func:`load_scenario` reads a file and returns a :class:`Scenario`, or raises
:class:`ScenarioError` with a one-line message ``"<path>: <key>: expected <what>, got <what>"``
where the key is dotted (``controller.r_c``, ``disturbance[0].amplitude``; arrays of tables
are indexed from 0). Unknown keys are refused at every level. Section layout, defaults and
units are in the README of ``scenarios/``; in short: ``[scenario]`` (required), ``[plant]``,
``[plant.initial_state]``, ``[reference]``, ``[controller]`` (required), ``[controller.model]``,
``[[disturbance]]`` and ``[[metrics.window]]``. All times are in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.master.manipulators import InputManipulator
from cosim.master.signals import SIGNAL_KINDS, Signal, TableSignal, make_signal
from cosim.scenario.expect import Expectation, read_expectations
from cosim.scenario.reference_table import EIGHT_DEFAULTS, ReferenceSpec, read_reference, resolve_reference
from cosim.scenario.toml_table import MULTIPLE_TOL, ScenarioError, Table, describe, is_multiple, read_toml
from cosim.scenario.wiring import (
    PLANT_INTERFACE,
    EventSpec,
    FMUSpec,
    Link,
    Wiring,
    fmu_variables,
    missing_plant_variables,
)
from fmu_controller.config import DFL_GAIN_SETS, RELAXATION_POLICIES, DFLConfig, MHHinfConfig
from plant_models.parameters import RobotParameters

__all__ = [
    "EIGHT_DEFAULTS", "MULTIPLE_TOL", "ReferenceSpec", "Scenario", "ScenarioError", "load_scenario",
    "parse_scenario",
]

#: The disturbance inputs of the plant, in the order of :meth:`Scenario.disturbance`.
INPUTS: tuple[str, ...] = ("w1", "w2")
CONTROLLER_KINDS: tuple[str, ...] = ("mh_hinf", "dfl")
INITIAL_MODES: tuple[str, ...] = ("error", "absolute")
DEFAULT_STEP = 0.01  # base communication step [s]
DEFAULT_INTEGRATION_STEP = 0.001  # plant's internal RK4 step [s]


@dataclass(frozen=True)
class InitialState:
    """Initial plant state.

    Attributes:
        mode: "error": ξ(0) = ξ_d(0) + value; "absolute": ξ(0) = value.
        value: [x m, y m, φ rad, v m/s, ω rad/s].
    """

    mode: str
    value: tuple[float, float, float, float, float]


@dataclass(frozen=True)
class PlantSpec:
    """The robot FMU's parameters.

    Attributes:
        robot: physical parameters of (1) and the actuator limit (2).
        integration_step: longest internal RK4 step [s], ≤ the scenario's base step.
        initial: the initial state.
        fmu: a robot FMU of the user's that replaces WMRPlant.fmu (``[plant] fmu``), or None.
        fmu_parameters: values of that FMU's own parameters (``[plant.parameters]``).
        fmu_variables: {variable: causality} of that FMU, as read once at load (empty without one).
    """

    robot: RobotParameters
    integration_step: float
    initial: InitialState
    fmu: Path | None = None
    fmu_parameters: dict[str, float] = field(default_factory=dict)
    fmu_variables: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ControllerSpec:
    """The controller FMU.

    Attributes:
        kind: "mh_hinf" or "dfl".
        step: communication step [s], an integer multiple of the base step
            (and Ts an integer multiple of it for "mh_hinf").
        config: the controller's tuning.
        model: the controller's prediction model; tau_max is the config's for "mh_hinf",
            the plant's for "dfl".
    """

    kind: str
    step: float
    config: MHHinfConfig | DFLConfig
    model: RobotParameters


@dataclass(frozen=True)
class Disturbance:
    """A signal added to one input of one instance.

    Attributes:
        instance: the instance ("plant", "controller" or an added FMU's name).
        input: the input, e.g. "w1" [N] or "w2" [N·m] of the plant.
        signal: the signal, in the unit of the input.
    """

    instance: str
    input: str
    signal: Signal


@dataclass(frozen=True)
class MetricWindow:
    """A time window over which metrics are computed.

    Attributes:
        name: unique name of the window.
        start: start [s], ≥ 0.
        stop: stop [s], start < stop ≤ the scenario's stop_time.
    """

    name: str
    start: float
    stop: float


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        path: the file it was loaded from.
        name: its name (default: the file's stem).
        description: free text.
        stop_time: end of the simulation [s], > 0.
        step: base communication step [s], > 0; the plant's communication step.
        plant: the plant.
        reference: the reference trajectory.
        controller: the controller.
        disturbances: the signals on the disturbance inputs, summed per input.
        windows: the metric windows.
        fmu_kind: which FMUs the fmu engine runs, ``[scenario] fmus``: "pythonfmu" (the
            pythonfmu FMUs, the default) or "native" (the C FMUs WMRPlantNative and
            MHHinfControllerNative where the scenario uses them; a DFL controller and a user's
            robot FMU stay as they are).
    """

    path: Path
    name: str
    description: str
    stop_time: float
    step: float
    plant: PlantSpec
    reference: ReferenceSpec
    controller: ControllerSpec
    disturbances: tuple[Disturbance, ...]
    windows: tuple[MetricWindow, ...]
    fmus: tuple[FMUSpec, ...] = ()
    links: tuple[Link, ...] = ()
    events: tuple[EventSpec, ...] = ()
    expectations: tuple[Expectation, ...] = ()
    fmu_kind: str = "pythonfmu"

    def disturbance(self, t: float) -> np.ndarray:
        """(2,) signals on the plant's [w1 N, w2 N·m] at time ``t`` [s] (events not included)."""
        w = np.zeros(len(INPUTS))
        for item in self.disturbances:
            if item.instance == "plant" and item.input in INPUTS:
                w[INPUTS.index(item.input)] += item.signal.value(t)
        return w

    def manipulators(self) -> dict[tuple[str, str], InputManipulator]:
        """A fresh manipulator for every input with a disturbance or an event: {(instance, input): …}."""
        targets = {(d.instance, d.input) for d in self.disturbances} | {
            (e.instance, e.variable) for e in self.events
        }
        return {
            key: InputManipulator(
                [d.signal for d in self.disturbances if (d.instance, d.input) == key],
                [e.event for e in self.events if (e.instance, e.variable) == key],
            )
            for key in sorted(targets)
        }


#: The [plant] keys that are parameters of the robot FMU; with ``fmu``, each one given must be
#: a parameter of that FMU.
PLANT_FMU_PARAMETERS: tuple[str, ...] = ("m", "I", "b", "l", "tau_max", "integration_step")


def _read_plant_fmu(tab: Table) -> tuple[Path | None, dict[str, float], dict[str, str]]:
    """``[plant] fmu``: the user's robot FMU, checked against :data:`PLANT_INTERFACE`, the
    values of its own parameters, ``[plant.parameters]``, and its {variable: causality}."""
    if not tab.has("fmu"):
        return None, {}, {}
    path = (tab.path.parent / tab.string("fmu")).resolve()
    variables = fmu_variables(tab, "fmu", path)
    missing = missing_plant_variables(variables)
    if missing:
        lacking = f"{path.name}, which lacks {', '.join(missing)}"
        raise tab.error("fmu", "a robot FMU with WMRPlant's inputs, outputs and x0 … omega0", lacking)
    for key in PLANT_FMU_PARAMETERS:
        if tab.has(key) and variables.get(key) not in ("parameter", "tunable"):
            expected = f"a key the robot FMU has as a parameter ({path.name} has no {key!r}; leave it out)"
            raise tab.error(key, expected, describe(tab.data[key]))
    own = tab.subtable("parameters")
    values = {}
    set_by_plant = (*PLANT_FMU_PARAMETERS, *PLANT_INTERFACE["parameter"])  # x0 …: [plant.initial_state]
    for key in list(own.data):
        if variables.get(key) not in ("parameter", "tunable") or key in set_by_plant:
            expected = f"a parameter of {path.name} other than those [plant] sets"
            raise own.error(key, expected, describe(key))
        values[key] = own.number(key)
    own.finish()
    return path, values, variables


def _read_plant(tab: Table, base_step: float) -> PlantSpec:
    fmu, fmu_parameters, fmu_variables = _read_plant_fmu(tab)
    robot = tab.build(RobotParameters, **tab.positives(("m", "I", "b", "l", "tau_max"), RobotParameters()))
    h = tab.number("integration_step", min(DEFAULT_INTEGRATION_STEP, base_step), positive=True)
    if h > base_step:
        raise tab.error("integration_step", f"a step ≤ scenario.step ({base_step!r})", describe(h))
    init = tab.subtable("initial_state")
    mode = init.string("mode", "error", choices=INITIAL_MODES)
    value = init.numbers("value", 5, (0.0,) * 5)
    init.finish()
    tab.finish()
    return PlantSpec(robot, h, InitialState(mode, value), fmu, fmu_parameters, fmu_variables)  # type: ignore[arg-type]


def _read_mh_hinf(tab: Table, plant: RobotParameters) -> MHHinfConfig:
    d = MHHinfConfig(tau_max=plant.tau_max)  # the controller's limit defaults to the robot's
    positive = ("Ts", "r_c", "q1", "q2", "tau_max", "lmi_margin", "eps_margin", "check_tol", "eps_step")
    params: dict[str, Any] = tab.positives(positive, d)
    params["c_weights"] = tab.numbers("c_weights", 5, d.c_weights, nonnegative=True)
    params["umax_grid"] = tab.integer("umax_grid", d.umax_grid, minimum=2)
    params["relaxation"] = tab.string("relaxation", d.relaxation, choices=RELAXATION_POLICIES)
    params["ladder_steps"] = tab.integer("ladder_steps", d.ladder_steps, minimum=1)
    return tab.build(MHHinfConfig, **params)


def _read_dfl(tab: Table) -> DFLConfig:
    base = DFLConfig()
    if tab.has("gains"):
        base = DFL_GAIN_SETS[tab.string("gains", choices=tuple(DFL_GAIN_SETS))]
    return tab.build(DFLConfig, **tab.positives(("k_a", "k_p", "k_d", "v_min"), base))


def _read_controller(tab: Table, base_step: float, plant: RobotParameters) -> ControllerSpec:
    kind = tab.string("kind", choices=CONTROLLER_KINDS)
    config: MHHinfConfig | DFLConfig = _read_mh_hinf(tab, plant) if kind == "mh_hinf" else _read_dfl(tab)
    if isinstance(config, MHHinfConfig) and not tab.has("step") and not is_multiple(config.Ts, base_step):
        raise tab.error("Ts", f"an integer multiple of scenario.step ({base_step!r})", describe(config.Ts))
    step = tab.number("step", config.Ts if isinstance(config, MHHinfConfig) else base_step, positive=True)
    if not is_multiple(step, base_step):
        raise tab.error("step", f"an integer multiple of scenario.step ({base_step!r})", describe(step))
    if isinstance(config, MHHinfConfig) and not is_multiple(config.Ts, step):
        raise tab.error("Ts", f"an integer multiple of controller.step ({step!r})", describe(config.Ts))
    model_tab = tab.subtable("model")
    params = model_tab.positives(("m", "I", "b", "l"), plant)
    model_tab.finish()
    tau_max = config.tau_max if isinstance(config, MHHinfConfig) else plant.tau_max
    model = model_tab.build(RobotParameters, tau_max=tau_max, **params)
    tab.finish()
    return ControllerSpec(kind, step, config, model)


def _read_window(tab: Table, stop_time: float, default_stop: float) -> tuple[float, float]:
    """(start, stop) of a window inside [0, stop_time] [s]."""
    start = tab.number("start", 0.0, nonnegative=True)
    if start >= stop_time:
        raise tab.error("start", f"a time before scenario.stop_time ({stop_time!r})", describe(start))
    stop = tab.number("stop", default_stop, positive=True)
    if stop <= start:
        raise tab.error("stop", f"a time after start ({start!r})", describe(stop))
    if math.isfinite(stop) and stop > stop_time:
        raise tab.error("stop", f"a time ≤ scenario.stop_time ({stop_time!r})", describe(stop))
    return start, stop


def _read_signal_params(tab: Table, kind: str) -> dict[str, Any]:
    """The parameters of a ``kind`` signal other than its window, type-checked."""
    if kind == "sine":
        return {
            "amplitude": tab.number("amplitude"),
            "period": tab.number("period", positive=True),
            "phase": tab.number("phase", 0.0),
        }
    if kind == "step":
        return {"amplitude": tab.number("amplitude")}
    if kind == "ramp":
        return {"slope": tab.number("slope")}
    if kind == "pulse":
        params = {"amplitude": tab.number("amplitude"), "width": tab.number("width", positive=True)}
        if tab.has("period"):
            params["period"] = tab.number("period", positive=True)
        return params
    if kind == "noise":
        params = {
            "std": tab.number("std", nonnegative=True),
            "mean": tab.number("mean", 0.0),
            "seed": tab.integer("seed", minimum=0),
        }
        if tab.has("sample_time"):
            params["sample_time"] = tab.number("sample_time", positive=True)
        return params
    file = tab.string("file")
    if not (tab.path.parent / file).is_file():
        raise tab.error("file", "an existing CSV file", f"{file!r} (no file {tab.path.parent / file})")
    return {
        "file": file,
        "column": tab.string("column", "value"),
        "interpolation": tab.string("interpolation", "linear", choices=TableSignal.INTERPOLATIONS),
    }


def _read_disturbance(tab: Table, stop_time: float, base_step: float, wiring: Wiring) -> Disturbance:
    if tab.has("target") or not tab.has("input"):
        if tab.has("input"):
            raise tab.error("input", "either input (a plant disturbance) or target, not both", "both")
        instance, name = wiring.variable(tab, "target", "input", tunable=True)
    else:
        instance, name = "plant", tab.string("input", choices=INPUTS)
    kind = tab.string("kind", choices=tuple(SIGNAL_KINDS))
    start, stop = _read_window(tab, stop_time, math.inf)
    params = _read_signal_params(tab, kind)
    tab.finish()
    try:
        signal = make_signal(kind, {**params, "start": start, "stop": stop}, tab.path.parent, base_step)
    except ValueError as err:
        if kind == "table":
            raise tab.error("file", "a CSV table with a 'time' and a value column", str(err)) from err
        raise tab.rejected(err) from err
    return Disturbance(instance, name, signal)


def _read_windows(tab: Table, stop_time: float) -> tuple[MetricWindow, ...]:
    windows: list[MetricWindow] = []
    for item in tab.tables("window"):
        name = item.string("name")
        if any(w.name == name for w in windows):
            raise item.error("name", "a name no earlier window has", describe(name))
        start, stop = _read_window(item, stop_time, stop_time)
        item.finish()
        windows.append(MetricWindow(name, start, stop))
    tab.finish()
    return tuple(windows) if windows else (MetricWindow("all", 0.0, stop_time),)


#: The kinds of FMU the fmu engine can run (``[scenario] fmus``).
FMU_KINDS = ("pythonfmu", "native")


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises:
        ScenarioError: any problem, with a one-line message naming the file and the key.
    """
    path = Path(path)
    return parse_scenario(read_toml(path), path)


def parse_scenario(data: dict[str, Any], path: Path) -> Scenario:
    """Validate the parsed TOML ``data`` of a scenario; ``path`` is the file it stands for
    (errors name it, and relative file names are resolved beside it).

    Raises:
        ScenarioError: any problem, with a one-line message naming ``path`` and the key.
    """
    root = Table(path, "", data)
    head = root.subtable("scenario", required=True)
    name = head.string("name", path.stem)
    if "/" in name or "\\" in name:
        raise head.error("name", "a name without path separators", describe(name))
    description = head.string("description", "", allow_empty=True)
    stop_time = head.number("stop_time", positive=True)
    step = head.number("step", DEFAULT_STEP, positive=True)
    if not is_multiple(stop_time, step):
        expected = f"an integer multiple of scenario.step ({step!r})"
        raise head.error("stop_time", expected, describe(stop_time))
    fmu_kind = head.string("fmus", "pythonfmu", choices=FMU_KINDS)
    head.finish()
    plant = _read_plant(root.subtable("plant"), step)
    reference_tab = root.subtable("reference")
    reference = read_reference(reference_tab)
    controller = _read_controller(root.subtable("controller", required=True), step, plant.robot)
    config = controller.config
    reach = max(controller.step, config.Ts if isinstance(config, MHHinfConfig) else 0.0)
    # the controller reads the reference up to one sampling interval past the stop (13)
    reference = resolve_reference(reference, reference_tab, controller.model, stop_time + reach)
    wiring = Wiring(root, step, stop_time, controller.kind, plant.fmu_variables if plant.fmu else None)
    disturbances = tuple(
        _read_disturbance(item, stop_time, step, wiring) for item in root.tables("disturbance")
    )
    windows = _read_windows(root.subtable("metrics"), stop_time)
    expectations = read_expectations(root.subtable("expect"), [w.name for w in windows])
    root.finish()
    return Scenario(
        path,
        name,
        description,
        stop_time,
        step,
        plant,
        reference,
        controller,
        disturbances,
        windows,
        tuple(wiring.fmus),
        wiring.links,
        wiring.events,
        expectations,
        fmu_kind,
    )
