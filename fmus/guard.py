"""A pythonfmu slave that never crashes its host: the base of this project's FMU classes.

The FMU classes of this project are thin adapters: they map FMI variables onto a plain
Python object (a :class:`~plant_models.robot.Robot` or a controller) that has no FMI in
it. This base class holds what they share:

* variables declared with a unit and a description (``build_fmu.py`` writes the units
  into ``modelDescription.xml``; pythonfmu writes none);
* input and parameter checks: a NaN or infinite input, or a parameter out of range, is
  logged at fmi2Error level, the value is not taken, and every ``fmi2DoStep`` returns
  ``fmi2Discard`` with the reason logged, until ``fmi2Reset`` or ``fmi2SetFMUstate``.
  (pythonfmu can report only fmi2Fatal from a setter, which would declare every FMU of the
  process unusable, so the refusal comes at the step.) Outputs keep their last valid values
  meanwhile;
* ``fmi2DoStep`` never raises: an exception in the model is logged and the step discarded;
* calls out of the order of the FMI 2.0 state machine are refused, logged at fmi2Error
  level: ``fmi2DoStep`` before initialisation or after ``fmi2Terminate`` returns
  fmi2Discard; a second ``fmi2EnterInitializationMode`` or ``fmi2SetupExperiment`` after
  initialisation makes every later step return fmi2Discard until ``fmi2Reset``. (pythonfmu
  0.7 turns an exception in any Python callback into fmi2Fatal, and a step's result into
  fmi2OK or fmi2Discard, so fmi2Discard with an error message is the strongest answer that
  leaves the host's other FMUs usable.) Getters before initialisation return the start
  values; calls on a freed instance cannot be answered by any FMU (the pointer is gone);
* the FMU state (``fmi2GetFMUstate``/``fmi2SetFMUstate`` and their serialisation) is
  what :meth:`snapshot` returns, plain JSON-ready Python values;
* configured String starts: a String parameter whose file
  ``resources/start_values/<name>.txt`` exists starts with that file's text (UTF-8, no NUL,
  at most :data:`MAX_START_TEXT` bytes), checked as a set value is; a file that cannot be
  read or is refused fails the instantiation, naming the file and why
  (:func:`configured_start`; the native FMUs' layer, fmus/native/fmi2/cosim.h, does the same).
  ``cosim/export/fmu_copy.py`` makes such a copy of an FMU, for hosts that set no String.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from plant_models import __version__
from plant_models.timing import same_instant

Check = Callable[[float], str | None]
TextCheck = Callable[[str], str | None]


def positive(value: float) -> str | None:
    """A check: None if ``value`` is a positive finite number, else why not."""
    return None if math.isfinite(value) and value > 0 else "must be a positive finite number"


def non_negative(value: float) -> str | None:
    """A check: None if ``value`` is a non-negative finite number, else why not."""
    return None if math.isfinite(value) and value >= 0 else "must be a non-negative finite number"


#: The folder of configured String starts under an FMU's resources, and their largest size [bytes].
START_VALUES = "start_values"
MAX_START_TEXT = 16 << 20


def configured_start(resources: str | Path | None, name: str, start: str, check: TextCheck) -> str:
    """The start of String parameter ``name``: the text of ``resources/start_values/<name>.txt``
    where that file exists, else ``start``.

    Raises ValueError naming the file where it is not UTF-8 text of at most
    :data:`MAX_START_TEXT` bytes without NUL, or ``check`` refuses it.
    """
    if resources is None:
        return start
    path = Path(resources) / START_VALUES / f"{name}.txt"
    try:
        with open(path, "rb") as file:
            data = file.read(MAX_START_TEXT + 1)  # no more: a longer file is refused unread
    except FileNotFoundError:
        return start
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or len(data) > MAX_START_TEXT or "\0" in text:
        raise ValueError(f"{path}: the start value of {name} must be UTF-8 text of at most {MAX_START_TEXT} "
                         "bytes without NUL")
    try:
        problem = check(text)
    except Exception as exc:  # a check that raises is a refusal
        problem = f"{type(exc).__name__}: {exc}"
    if problem is not None:
        raise ValueError(f"resources/{START_VALUES}/{name}.txt: {name} refused: {problem}")
    return text


def finite(value: float) -> str | None:
    """A check: None if ``value`` is finite, else why not."""
    return None if math.isfinite(value) else "must be finite"


class GuardedSlave(Fmi2Slave):
    """Base class of the project's FMUs (see the module docstring).

    Subclasses declare variables with :meth:`add_input`, :meth:`add_parameter`,
    :meth:`add_output`, and implement :meth:`advance` (the step), and optionally
    :meth:`prepare` (build the model once the parameters are final),
    :meth:`refresh` (outputs that depend on inputs at the same instant),
    :meth:`snapshot` / :meth:`restore` (the model's state) and :meth:`invalidate`
    (forget objects built from parameters).
    """

    author = "wmr-mhhinf"
    license = "MIT"
    version = __version__

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.units: dict[str, str] = {}
        self.values: dict[str, float] = {}
        self.texts: dict[str, str] = {}
        self.parameters: set[str] = set()
        self.tunable: set[str] = set()
        self.dependencies: dict[str, tuple[str, ...] | None] = {}
        self.initial_dependencies: dict[str, tuple[str, ...] | None] = {}
        self.time = self.start_time = 0.0
        self.initialized = False
        self.terminated = False
        self.fault: str | None = None
        self._real_getters: dict[int, Callable[[], float]] | None = None  # by value reference
        self._real_setters: dict[int, Callable[[float], None]] = {}

    # -- declaring variables -------------------------------------------------
    def _add(
        self,
        name: str,
        start: float,
        unit: str,
        description: str,
        causality: Fmi2Causality,
        variability: Fmi2Variability,
        check: Check | None,
    ) -> None:
        self.units[name] = unit
        self.values[name] = float(start)
        if causality == Fmi2Causality.parameter:
            self.parameters.add(name)
        self.register_variable(
            Real(
                name,
                causality=causality,
                variability=variability,
                description=description,
                getter=lambda: self.values[name],
                setter=lambda v: self._set(name, float(v), check),
            )
        )

    def add_input(self, name: str, start: float, unit: str, description: str) -> None:
        """A continuous Real input; NaN and ±inf are refused."""
        self._add(name, start, unit, description, Fmi2Causality.input, Fmi2Variability.continuous, finite)

    def add_parameter(
        self,
        name: str,
        start: float,
        unit: str,
        description: str,
        check: Check = positive,
        tunable: bool = False,
    ) -> None:
        """A Real parameter, checked with ``check`` (positive by default).

        Fixed, or ``tunable``: then it may change during the run, and :meth:`retune` is called.
        """
        variability = Fmi2Variability.tunable if tunable else Fmi2Variability.fixed
        if tunable:
            self.tunable.add(name)
        self._add(name, start, unit, description, Fmi2Causality.parameter, variability, check)

    def add_integer_parameter(
        self, name: str, start: int, description: str, minimum: int, maximum: int | None = None
    ) -> None:
        """A fixed Integer parameter, at least ``minimum`` (and at most ``maximum``); its value is
        kept in ``values`` as a float."""
        self.values[name] = float(start)
        self.parameters.add(name)

        def check(value: float) -> str | None:
            if maximum is not None and not minimum <= value <= maximum:
                return f"must be an integer from {minimum} to {maximum}"
            return None if value >= minimum else f"must be an integer ≥ {minimum}"

        self.register_variable(
            Integer(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description=description,
                getter=lambda: int(self.values[name]),
                setter=lambda v: self._set(name, float(int(v)), check),
            )
        )

    def add_string_parameter(self, name: str, start: str, description: str, check: TextCheck) -> None:
        """A fixed String parameter, checked with ``check``; its value is kept in ``texts``. Its
        start is :func:`configured_start` (the declared ``start`` unless the resources say)."""
        start = configured_start(getattr(self, "resources", None), name, start, check)
        self.texts[name] = start
        self.parameters.add(name)
        self.register_variable(
            String(
                name,
                start=start,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description=description,
                getter=lambda: self.texts[name],
                setter=lambda v: self._set_text(name, str(v), check),
            )
        )

    def add_output(
        self,
        name: str,
        getter: Callable[[], float],
        unit: str,
        description: str,
        variability: Fmi2Variability = Fmi2Variability.continuous,
        depends_on: tuple[str, ...] | None = None,
        set_by: tuple[str, ...] | None = None,
    ) -> None:
        """A Real output read through ``getter`` (after :meth:`refresh`).

        ``depends_on``: the inputs it depends on at the same instant (direct feedthrough);
        () for none, None for all. ``set_by``: the parameters it depends on in initialisation
        mode besides those inputs; None for all. build_fmu.py writes both into ModelStructure:
        ``depends_on`` into Outputs, ``depends_on`` and ``set_by`` into InitialUnknowns.
        """
        self.units[name] = unit
        self._declare_dependencies(name, depends_on, set_by)
        self.register_variable(
            Real(
                name,
                causality=Fmi2Causality.output,
                variability=variability,
                description=description,
                getter=getter,
            )
        )

    def add_integer_output(
        self,
        name: str,
        getter: Callable[[], int],
        description: str,
        depends_on: tuple[str, ...] | None = None,
        set_by: tuple[str, ...] | None = None,
    ) -> None:
        """A discrete Integer output; ``depends_on`` and ``set_by`` as for :meth:`add_output`."""
        self._declare_dependencies(name, depends_on, set_by)
        self.register_variable(
            Integer(
                name,
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.discrete,
                description=description,
                getter=getter,
            )
        )

    def _declare_dependencies(
        self, name: str, depends_on: tuple[str, ...] | None, set_by: tuple[str, ...] | None
    ) -> None:
        """Record what output ``name`` depends on (see :meth:`add_output`)."""
        self.dependencies[name] = None if depends_on is None else tuple(depends_on)
        self.initial_dependencies[name] = None if set_by is None else tuple(set_by)

    # -- setting values ------------------------------------------------------
    def _set(self, name: str, value: float, check: Check | None) -> None:
        is_parameter = name in self.parameters
        if is_parameter and self.initialized and name not in self.tunable:
            self.refuse(f"parameter {name} cannot change after initialisation (variability fixed)")
            return
        problem = check(value) if check is not None else None
        if problem is not None:
            self.refuse(f"{name} = {value!r} refused: {problem}")
            return
        if is_parameter and self.values[name] == value:
            return
        self.values[name] = value
        if is_parameter and self.initialized:
            self.retune(name)
        elif is_parameter:
            self.invalidate()

    def _set_text(self, name: str, value: str, check: TextCheck) -> None:
        if self.initialized:
            self.refuse(f"parameter {name} cannot change after initialisation (variability fixed)")
            return
        if self.texts[name] == value:
            return
        try:
            problem = check(value)
        except Exception as exc:  # a check that raises is a refusal, never an exception into the host
            problem = f"{type(exc).__name__}: {exc}"
        if problem is not None:
            self.refuse(f"{name} refused: {problem}")
            return
        self.texts[name] = value
        self.invalidate()

    def refuse(self, message: str) -> None:
        """Log ``message`` as an error and make the next step return fmi2Discard."""
        self.log(message, Fmi2Status.error)
        if self.fault is None:
            self.fault = message

    # -- FMI calls -------------------------------------------------------------
    def setup_experiment(self, start_time: float, *args: Any) -> None:
        if self.initialized or self.terminated:
            self.refuse("fmi2SetupExperiment called after initialisation: call fmi2Reset first")
            return
        self.time = self.start_time = float(start_time)
        self.invalidate()

    def enter_initialization_mode(self) -> None:
        if self.initialized or self.terminated:
            self.refuse("fmi2EnterInitializationMode called twice: call fmi2Reset first")

    def exit_initialization_mode(self) -> None:
        if not self.terminated:
            self.initialized = True
            try:  # the parameters are final: build the model now, not at the first step
                self.prepare()
            except (KeyboardInterrupt, SystemExit, GeneratorExit):
                raise
            except BaseException as exc:  # never into the host (a Rust panic included): log, refuse
                self.refuse(f"building the model failed: {type(exc).__name__}: {exc}")

    def terminate(self) -> None:
        self.terminated = True

    def get_real(self, vrs: list[int]) -> list[float]:
        self._refresh_safely()
        getters = self._real_accessors()
        try:
            return [float(getters[vr]()) for vr in vrs]
        except KeyError as exc:  # as pythonfmu's own get_real: not a Real
            raise TypeError(f"Variable with valueReference={exc.args[0]} is not of type Real!") from None

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        getters, setters = self._real_accessors(), self._real_setters
        for vr, value in zip(vrs, values, strict=True):
            if vr not in setters:  # a TypeError, as pythonfmu's own set_real raises
                what = "cannot be set" if vr in getters else "is not of type Real!"
                raise TypeError(f"Variable with valueReference={vr} {what}")
            setters[vr](value)

    def register_variable(self, var: Any, nested: bool = True) -> None:
        super().register_variable(var, nested=nested)
        self._real_getters = None  # collected again at the next get or set

    def _real_accessors(self) -> dict[int, Callable[[], float]]:
        """The getters of the Real variables by value reference (and the setters, in
        ``_real_setters``), collected at the first call: the variables are all declared by then."""
        if self._real_getters is None:
            reals = {vr: var for vr, var in self.vars.items() if isinstance(var, Real)}
            self._real_setters = {vr: var.setter for vr, var in reals.items() if var.setter is not None}
            self._real_getters = {vr: var.getter for vr, var in reals.items()}
        return self._real_getters

    def get_integer(self, vrs: list[int]) -> list[int]:
        self._refresh_safely()
        return super().get_integer(vrs)

    def _refresh_safely(self) -> None:
        if self.fault is not None:
            return
        try:
            self.refresh()
        except Exception as exc:  # never into the host: log, keep the last outputs
            self.refuse(f"computing the outputs at t = {self.time:g} s failed: {type(exc).__name__}: {exc}")

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self.initialized or self.terminated:
            when = "after fmi2Terminate" if self.terminated else (
                "before initialisation (fmi2EnterInitializationMode, fmi2ExitInitializationMode)")
            self.log(f"fmi2DoStep at t = {current_time:g} s refused: called {when}", Fmi2Status.error)
            return False
        if self.fault is not None:
            self.log(f"step at t = {current_time:g} s discarded: {self.fault}", Fmi2Status.discard)
            return False
        if not (math.isfinite(step_size) and step_size > 0):
            self.log(f"step size {step_size!r} s refused: must be positive", Fmi2Status.discard)
            return False
        if not same_instant(current_time, self.time):
            self.time = float(current_time)  # else keep our own time: it differs by round-off only
        try:
            self.refresh()
            problem = self.advance(self.time, float(step_size))
        except Exception as exc:
            self.refuse(f"step at t = {current_time:g} s failed: {type(exc).__name__}: {exc}")
            self.log(f"step at t = {current_time:g} s discarded: {self.fault}", Fmi2Status.discard)
            return False
        if problem is not None:
            self.log(problem, Fmi2Status.discard)
            return False
        self.time += float(step_size)
        return True

    def _get_fmu_state(self) -> dict[str, Any]:
        state: dict[str, Any] = {
            "time": self.time,
            "start_time": self.start_time,
            "initialized": self.initialized,
            "terminated": self.terminated,
            "fault": self.fault,
            "values": dict(self.values),
            "texts": dict(self.texts),
            "model": None,
        }
        try:
            state["model"] = self.snapshot()
        except Exception as exc:  # never into the host: the state then restores the values only
            self.refuse(f"saving the FMU state failed: {type(exc).__name__}: {exc}")
            state["fault"] = self.fault
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            self.time = float(state["time"])
            self.start_time = float(state["start_time"])
            self.initialized = bool(state["initialized"])
            self.terminated = bool(state.get("terminated", False))
            self.fault = state["fault"]
            self.values = dict(state["values"])
            self.texts = dict(state.get("texts", self.texts))
            self.invalidate()
            if state["model"] is not None:
                self.restore(state["model"])
        except Exception as exc:
            self.refuse(f"restoring the FMU state failed: {type(exc).__name__}: {exc}")

    # -- for subclasses ----------------------------------------------------------
    def advance(self, t: float, h: float) -> str | None:
        """Advance the model from t by h [s]; return None, or why the step is discarded."""
        raise NotImplementedError

    def prepare(self) -> None:
        """Build what the parameters determine (at fmi2ExitInitializationMode)."""

    def refresh(self) -> None:
        """Bring the outputs up to date with the inputs at ``self.time``."""

    def retune(self, name: str) -> None:
        """The tunable parameter ``name`` changed during the run: apply it without a restart."""
        raise NotImplementedError(f"{name} is tunable but {type(self).__name__} does not retune it")

    def invalidate(self) -> None:
        """A parameter changed: forget whatever was built from the parameters."""

    def snapshot(self) -> Any:
        """The model's state beyond ``self.values``, as JSON-ready values."""
        return None

    def restore(self, state: Any) -> None:
        """Restore a state from :meth:`snapshot`."""
