"""SignalSource: a scenario's disturbance signals (and events) on one input, as an FMU.

A thin adapter: the signals are :mod:`cosim.master.signals`' classes and the value is what
:class:`cosim.master.manipulators.InputManipulator` gives an input that nothing else feeds, so the
FMU and the Python master compute the same number from the same code. Its one output ``y``
is ``events(Σ signals(t))`` at the communication point t; an SSP export connects it to the
plant's ``w1`` or ``w2`` (see :mod:`cosim.export.ssp`).

Parameters (String, fixed), JSON text:

* ``signals``: a list of :func:`cosim.master.signals.signal_definition` objects, e.g.
  ``[{"kind": "sine", "amplitude": 32.04, "period": 10.0, "start": 15.0, "stop": 20.0}]``;
* ``events``: a list of :func:`cosim.master.manipulators.event_definition` objects, e.g.
  ``[{"time": 5.0, "action": "override", "value": 0.0, "until": 8.0}]``.

A definition that does not parse is refused (logged at fmi2Error; every step is then
discarded, as for the other FMUs of the project).

The time of a communication point is ``t0 + n·h`` after n equal steps h from t0
(:class:`cosim.export.clock.PointClock`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from pythonfmu import DefaultExperiment, Fmi2Variability

from cosim.export.clock import PointClock
from cosim.master.manipulators import InputManipulator, event_definition, event_from_definition
from cosim.master.signals import signal_definition, signal_from_definition
from fmus.guard import GuardedSlave, TextCheck

#: The unit written for ``y``: none, since one FMU drives inputs in N or N·m alike.
NO_UNIT = ""


class SignalSource(GuardedSlave):
    """Disturbance signals and events of one input: output ``y`` (see the module docstring)."""

    description = "Scenario disturbance signals and events of one input (wmr-cosim signal source)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=50.0, step_size=0.01)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.manipulator = InputManipulator()
        self.add_string_parameter(
            "signals", "[]", "JSON list of signal definitions (cosim.master.signals), summed",
            _json_list_of(signal_from_definition),
        )
        self.add_string_parameter(
            "events", "[]", "JSON list of event definitions (cosim.master.manipulators.event_definition)",
            _json_list_of(event_from_definition),
        )
        self.add_output(
            "y",
            lambda: self.value,
            NO_UNIT,
            "events(sum of the signals) at the communication point, in the unit of the input it drives",
            variability=Fmi2Variability.discrete,
            depends_on=(),
            set_by=("signals", "events"),
        )
        self.value = 0.0
        self.clock = PointClock()

    @staticmethod
    def encode(signals: list, events: list) -> dict[str, str]:
        """{"signals": JSON, "events": JSON} of signal and event objects: the parameter values."""
        return {
            "signals": json.dumps([signal_definition(s) for s in signals]),
            "events": json.dumps([event_definition(e) for e in events]),
        }

    def setup_experiment(self, start_time: float, *args: Any) -> None:
        super().setup_experiment(start_time, *args)
        self.clock.start(start_time)

    def refresh(self) -> None:
        self.value = self.manipulator(self.clock.now(), None)

    def advance(self, t: float, h: float) -> str | None:
        self.clock.advance(t, h)
        return None

    def snapshot(self) -> Any:
        return {"clock": self.clock.state(), "held": dict(self.manipulator._held)}

    def restore(self, state: Any) -> None:  # after invalidate(): GuardedSlave rebuilt the manipulator
        self.clock.restore(state["clock"])
        self.manipulator._held.update({int(k): float(v) for k, v in state["held"].items()})

    def invalidate(self) -> None:
        """Rebuild the manipulator from the texts (checked when set; fresh events)."""
        signals = [signal_from_definition(d) for d in json.loads(self.texts["signals"])]
        events = [event_from_definition(d) for d in json.loads(self.texts["events"])]
        self.manipulator = InputManipulator(signals, events)


def _json_list_of(parse: Callable[[Any], object]) -> TextCheck:
    """A check of a String parameter: a JSON list whose every item ``parse`` accepts."""

    def check(text: str) -> str | None:
        try:
            items = json.loads(text)
            if not isinstance(items, list):
                return "expected a JSON list"
            for item in items:
                parse(item)
        except ValueError as exc:  # json.JSONDecodeError is a ValueError
            return str(exc)
        return None

    return check
