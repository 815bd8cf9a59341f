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
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.signals import SIGNAL_KINDS, Signal, TableSignal, make_signal
from fmu_controller.config import DFL_GAIN_SETS, DFLConfig, MHHinfConfig
from plant_models.parameters import RobotParameters

#: The disturbance inputs of the plant, in the order of :meth:`Scenario.disturbance`.
INPUTS: tuple[str, ...] = ("w1", "w2")
REFERENCE_KINDS: tuple[str, ...] = ("eight",)
EIGHT_DEFAULTS: dict[str, float] = {"a1": 2.0, "a2": 0.5, "a3": 7.0}
CONTROLLER_KINDS: tuple[str, ...] = ("mh_hinf", "dfl")
INITIAL_MODES: tuple[str, ...] = ("error", "absolute")
DEFAULT_STEP = 0.01  # base communication step [s]
DEFAULT_INTEGRATION_STEP = 0.001  # plant's internal RK4 step [s]
#: Relative tolerance of "is an integer multiple of" [-].
MULTIPLE_TOL = 1e-9


class ScenarioError(Exception):
    """A scenario file that cannot be used; ``str`` is one line naming the file and the key."""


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
    """

    robot: RobotParameters
    integration_step: float
    initial: InitialState


@dataclass(frozen=True)
class ReferenceSpec:
    """The reference trajectory.

    Attributes:
        kind: "eight".
        params: for "eight": a1 [m], a2 [m], a3 [s], always all three.
    """

    kind: str
    params: dict[str, float]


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
    """A signal added to one disturbance input.

    Attributes:
        input: "w1" [N] or "w2" [N·m].
        signal: the signal, in the unit of the input.
    """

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

    def disturbance(self, t: float) -> np.ndarray:
        """(2,) disturbance [w1 N, w2 N·m] at time ``t`` [s]: the sum of the signals on each input."""
        w = np.zeros(len(INPUTS))
        for item in self.disturbances:
            w[INPUTS.index(item.input)] += item.signal.value(t)
        return w


class _Required:
    """Marker of a key without a default."""


_REQUIRED = _Required()
#: "Cls.field must be <what>, got <value>": how the parameter dataclasses phrase a refusal.
_REFUSAL = re.compile(r"^\w+\.(\w+) must be (.+?), got (.+)$")


def _describe(value: object) -> str:
    """A short one-line description of a TOML value for an error message."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        text = repr(value)
        return f"the array {text}" if len(text) <= 60 else f"an array of {len(value)} items"
    if isinstance(value, dict):
        return "a table"
    return f"the {type(value).__name__} {value}"


def _is_multiple(value: float, base: float) -> bool:
    """Whether ``value`` is k·``base`` for an integer k ≥ 1, to a relative MULTIPLE_TOL."""
    ratio = value / base
    k = round(ratio)
    return k >= 1 and abs(ratio - k) <= MULTIPLE_TOL * ratio


class _Table:
    """Reads one TOML table: typed getters that know the file and the dotted key prefix.

    Every key asked for (present or not) is allowed; :meth:`finish` refuses the others.
    """

    def __init__(self, path: Path, prefix: str, data: dict[str, Any]) -> None:
        self.path = path
        self.prefix = prefix
        self.data = data
        self._allowed: list[str] = []

    def key(self, name: str | None) -> str:
        """The dotted key of ``name`` in this table (the table's own key for None)."""
        if name is None:
            return self.prefix
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str | None, expected: str, got: str) -> ScenarioError:
        """A ScenarioError for key ``name``: "<path>: <key>: expected <expected>, got <got>"."""
        message = f"{self.path}: {self.key(name)}: expected {expected}, got {got}"
        return ScenarioError(" ".join(message.split()))

    def has(self, name: str) -> bool:
        """Whether the table has key ``name`` (which becomes an allowed key)."""
        self._allow(name)
        return name in self.data

    def _allow(self, name: str) -> None:
        if name not in self._allowed:
            self._allowed.append(name)

    def _take(self, name: str, default: object, expected: str) -> object:
        self._allow(name)
        if name in self.data:
            return self.data[name]
        if isinstance(default, _Required):
            raise self.error(name, expected, "nothing (the key is required)")
        return default

    def _check_number(
        self, name: str, value: object, expected: str, positive: bool, nonnegative: bool
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, expected, _describe(value))
        if not math.isfinite(value):
            raise self.error(name, f"{expected} (finite)", _describe(value))
        if (positive and value <= 0) or (nonnegative and value < 0):
            raise self.error(name, expected, _describe(value))
        return float(value)

    def number(
        self, name: str, default: float | _Required = _REQUIRED, *, positive: bool = False,
        nonnegative: bool = False,
    ) -> float:
        """A finite real number (an integer is accepted, a boolean is not)."""
        expected = "a positive number" if positive else "a non-negative number" if nonnegative else "a number"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        return self._check_number(name, value, expected, positive, nonnegative)

    def numbers(
        self, name: str, n: int, default: tuple[float, ...] | _Required = _REQUIRED, *,
        nonnegative: bool = False,
    ) -> tuple[float, ...]:
        """An array of exactly ``n`` finite numbers; an element's key is ``name[i]``."""
        kind = "non-negative numbers" if nonnegative else "numbers"
        value = self._take(name, default, f"an array of {n} {kind}")
        if value is default:
            return value  # type: ignore[return-value]
        if not isinstance(value, list) or len(value) != n:
            raise self.error(name, f"an array of {n} {kind}", _describe(value))
        expected = "a non-negative number" if nonnegative else "a number"
        return tuple(
            self._check_number(f"{name}[{i}]", item, expected, False, nonnegative)
            for i, item in enumerate(value)
        )

    def positives(self, names: tuple[str, ...], defaults: object) -> dict[str, float]:
        """Positive numbers ``names``, each defaulting to the attribute of that name of ``defaults``."""
        return {name: self.number(name, getattr(defaults, name), positive=True) for name in names}

    def integer(self, name: str, default: int | _Required = _REQUIRED, *, minimum: int | None = None) -> int:
        """An integer, ≥ ``minimum`` when one is given."""
        expected = "an integer" if minimum is None else f"an integer ≥ {minimum}"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
            raise self.error(name, expected, _describe(value))
        return value

    def string(
        self, name: str, default: str | _Required = _REQUIRED, *, choices: tuple[str, ...] | None = None,
        allow_empty: bool = False,
    ) -> str:
        """A string (non-empty unless ``allow_empty``), one of ``choices`` when they are given."""
        if choices is not None:
            expected = "one of " + ", ".join(repr(c) for c in choices)
        else:
            expected = "a string" if allow_empty else "a non-empty string"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        if not isinstance(value, str) or not (value or allow_empty) or (choices and value not in choices):
            raise self.error(name, expected, _describe(value))
        return value

    def subtable(self, name: str, *, required: bool = False) -> _Table:
        """The sub-table ``name``; an empty one when it is missing and not required."""
        value = self._take(name, _REQUIRED if required else {}, f"a table [{self.key(name)}]")
        if not isinstance(value, dict):
            raise self.error(name, f"a table [{self.key(name)}]", _describe(value))
        return _Table(self.path, self.key(name), value)

    def tables(self, name: str) -> list[_Table]:
        """The array of tables ``name`` (``[[name]]``); empty when it is missing."""
        expected = f"an array of tables [[{self.key(name)}]]"
        value = self._take(name, [], expected)
        if not isinstance(value, list):
            raise self.error(name, expected, _describe(value))
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"{name}[{i}]", "a table", _describe(item))
            out.append(_Table(self.path, self.key(f"{name}[{i}]"), item))
        return out

    def finish(self) -> None:
        """Refuse any key that was not asked for."""
        for name in self.data:
            if name not in self._allowed:
                known = ", ".join(self._allowed) if self._allowed else "none"
                raise self.error(name, f"one of the known keys [{known}]", f"the unknown key {name!r}")

    def rejected(self, err: ValueError) -> ScenarioError:
        """A ValueError of a parameter dataclass as a ScenarioError naming the key it is about."""
        match = _REFUSAL.match(str(err))
        if match is None:
            return self.error(None, "valid parameters", str(err))
        return self.error(match.group(1), match.group(2), match.group(3))

    def build(self, cls: type, **kwargs: Any) -> Any:
        """``cls(**kwargs)``, with a refusal of ``cls`` reported as :meth:`rejected`."""
        try:
            return cls(**kwargs)
        except ValueError as err:
            raise self.rejected(err) from err


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: file not found") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read the file ({err.strerror})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: TOML syntax error: the file is not valid UTF-8") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(" ".join(f"{path}: TOML syntax error: {err}".split())) from None


def _read_plant(tab: _Table, base_step: float) -> PlantSpec:
    robot = tab.build(RobotParameters, **tab.positives(("m", "I", "b", "l", "tau_max"), RobotParameters()))
    h = tab.number("integration_step", min(DEFAULT_INTEGRATION_STEP, base_step), positive=True)
    if h > base_step:
        raise tab.error("integration_step", f"a step ≤ scenario.step ({base_step!r})", _describe(h))
    init = tab.subtable("initial_state")
    mode = init.string("mode", "error", choices=INITIAL_MODES)
    value = init.numbers("value", 5, (0.0,) * 5)
    init.finish()
    tab.finish()
    return PlantSpec(robot, h, InitialState(mode, value))  # type: ignore[arg-type]


def _read_reference(tab: _Table) -> ReferenceSpec:
    kind = tab.string("kind", "eight", choices=REFERENCE_KINDS)
    params = {name: tab.number(name, default, positive=True) for name, default in EIGHT_DEFAULTS.items()}
    tab.finish()
    return ReferenceSpec(kind, params)


def _read_mh_hinf(tab: _Table, plant: RobotParameters) -> MHHinfConfig:
    d = MHHinfConfig(tau_max=plant.tau_max)  # the controller's limit defaults to the robot's
    positive = ("Ts", "r_c", "q1", "q2", "tau_max", "lmi_margin", "eps_margin", "check_tol")
    params: dict[str, Any] = tab.positives(positive, d)
    params["c_weights"] = tab.numbers("c_weights", 5, d.c_weights, nonnegative=True)
    params["umax_grid"] = tab.integer("umax_grid", d.umax_grid, minimum=2)
    return tab.build(MHHinfConfig, **params)


def _read_dfl(tab: _Table) -> DFLConfig:
    base = DFLConfig()
    if tab.has("gains"):
        base = DFL_GAIN_SETS[tab.string("gains", choices=tuple(DFL_GAIN_SETS))]
    return tab.build(DFLConfig, **tab.positives(("k_a", "k_p", "k_d", "v_min"), base))


def _read_controller(tab: _Table, base_step: float, plant: RobotParameters) -> ControllerSpec:
    kind = tab.string("kind", choices=CONTROLLER_KINDS)
    config: MHHinfConfig | DFLConfig = _read_mh_hinf(tab, plant) if kind == "mh_hinf" else _read_dfl(tab)
    if isinstance(config, MHHinfConfig) and not tab.has("step") and not _is_multiple(config.Ts, base_step):
        raise tab.error("Ts", f"an integer multiple of scenario.step ({base_step!r})", _describe(config.Ts))
    step = tab.number("step", config.Ts if isinstance(config, MHHinfConfig) else base_step, positive=True)
    if not _is_multiple(step, base_step):
        raise tab.error("step", f"an integer multiple of scenario.step ({base_step!r})", _describe(step))
    if isinstance(config, MHHinfConfig) and not _is_multiple(config.Ts, step):
        raise tab.error("Ts", f"an integer multiple of controller.step ({step!r})", _describe(config.Ts))
    model_tab = tab.subtable("model")
    params = model_tab.positives(("m", "I", "b", "l"), plant)
    model_tab.finish()
    tau_max = config.tau_max if isinstance(config, MHHinfConfig) else plant.tau_max
    model = model_tab.build(RobotParameters, tau_max=tau_max, **params)
    tab.finish()
    return ControllerSpec(kind, step, config, model)


def _read_window(tab: _Table, stop_time: float, default_stop: float) -> tuple[float, float]:
    """(start, stop) of a window inside [0, stop_time] [s]."""
    start = tab.number("start", 0.0, nonnegative=True)
    if start >= stop_time:
        raise tab.error("start", f"a time before scenario.stop_time ({stop_time!r})", _describe(start))
    stop = tab.number("stop", default_stop, positive=True)
    if stop <= start:
        raise tab.error("stop", f"a time after start ({start!r})", _describe(stop))
    if math.isfinite(stop) and stop > stop_time:
        raise tab.error("stop", f"a time ≤ scenario.stop_time ({stop_time!r})", _describe(stop))
    return start, stop


def _read_signal_params(tab: _Table, kind: str) -> dict[str, Any]:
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


def _read_disturbance(tab: _Table, stop_time: float, base_step: float) -> Disturbance:
    name = tab.string("input", choices=INPUTS)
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
    return Disturbance(name, signal)


def _read_windows(tab: _Table, stop_time: float) -> tuple[MetricWindow, ...]:
    windows: list[MetricWindow] = []
    for item in tab.tables("window"):
        name = item.string("name")
        if any(w.name == name for w in windows):
            raise item.error("name", "a name no earlier window has", _describe(name))
        start, stop = _read_window(item, stop_time, stop_time)
        item.finish()
        windows.append(MetricWindow(name, start, stop))
    tab.finish()
    return tuple(windows) if windows else (MetricWindow("all", 0.0, stop_time),)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises:
        ScenarioError: any problem, with a one-line message naming the file and the key.
    """
    path = Path(path)
    root = _Table(path, "", _read_toml(path))
    head = root.subtable("scenario", required=True)
    name = head.string("name", path.stem)
    if "/" in name or "\\" in name:
        raise head.error("name", "a name without path separators", _describe(name))
    description = head.string("description", "", allow_empty=True)
    stop_time = head.number("stop_time", positive=True)
    step = head.number("step", DEFAULT_STEP, positive=True)
    if not _is_multiple(stop_time, step):
        expected = f"an integer multiple of scenario.step ({step!r})"
        raise head.error("stop_time", expected, _describe(stop_time))
    head.finish()
    plant = _read_plant(root.subtable("plant"), step)
    reference = _read_reference(root.subtable("reference"))
    controller = _read_controller(root.subtable("controller", required=True), step, plant.robot)
    disturbances = tuple(_read_disturbance(item, stop_time, step) for item in root.tables("disturbance"))
    windows = _read_windows(root.subtable("metrics"), stop_time)
    root.finish()
    return Scenario(
        path, name, description, stop_time, step, plant, reference, controller, disturbances, windows
    )
