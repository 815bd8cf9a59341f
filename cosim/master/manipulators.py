"""What the scenario does to FMU inputs at communication points: signals and events.

After libcosim's scenarios: a signal adds a disturbance to an input at every communication
point; an event acts on it from a time on (until another time, or to the end):

* ``override``: the input takes ``value``;
* ``bias``: ``value`` is added (a sensor bias);
* ``scale``: the value is multiplied by ``value`` (an actuator that loses torque);
* ``hold``: the input keeps the value it had when the event began (a lost measurement);
* ``reset``: the events on this input that began before this one end.

:class:`InputManipulator` applies them, in that order of time, to the value the input would
get otherwise (from its connection, or 0): ``u = events(connected + Σ signals)``. Both
engines call it at the input's communication points, and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from cosim.master.signals import Signal, WindowedSignal
from fmu_controller.base import same_instant

ACTIONS: tuple[str, ...] = ("override", "bias", "scale", "hold", "reset")


@dataclass(frozen=True)
class Event:
    """An action on one input from ``time`` until ``until`` [s].

    Attributes:
        time: when it begins [s].
        action: one of :data:`ACTIONS`.
        value: the override value, bias or scale factor (unused for hold and reset).
        until: when it ends [s]; +inf for never.
    """

    time: float
    action: str
    value: float = 0.0
    until: float = math.inf

    def active(self, t: float) -> bool:
        """Whether the event acts at time t (from ``time`` on, before ``until``)."""
        started = t > self.time or same_instant(t, self.time)
        ended = math.isfinite(self.until) and (t > self.until or same_instant(t, self.until))
        return started and not ended


@dataclass
class InputManipulator:
    """Signals and events on one input (see the module docstring)."""

    signals: Sequence[Signal] = ()
    events: Sequence[Event] = ()
    _held: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.events = sorted(self.events, key=lambda e: e.time)
        # Where no signal is on and no event acts, the input is its connected value: the
        # windows of the signals (all zero outside start ≤ t ≤ stop), to skip evaluating them.
        windowed = [s for s in self.signals if isinstance(s, WindowedSignal)]
        self._quiet: tuple[float, float] | None = None
        if len(windowed) == len(self.signals) and not self.events:
            starts, stops = [s.start for s in windowed], [s.stop for s in windowed]
            self._quiet = (min(starts, default=math.inf), max(stops, default=-math.inf))

    def __call__(self, t: float, value: float | None) -> float:
        """The value the input gets at t, given what its connection delivers (None: nothing)."""
        quiet = self._quiet
        if quiet is not None and not (quiet[0] <= t <= quiet[1]):
            # value + fsum of zeros, the same double: −0.0 becomes 0.0; any other value is returned
            # itself (and nothing, the constant 0.0), which lets the master skip setting it again
            return value if value else 0.0
        u = (0.0 if value is None else value) + math.fsum([s.value(t) for s in self.signals])
        for i, event in enumerate(self.events):
            if not event.active(t) or self._cancelled(i, t):
                continue
            if event.action == "override":
                u = event.value
            elif event.action == "bias":
                u += event.value
            elif event.action == "scale":
                u *= event.value
            elif event.action == "hold":
                u = self._held.setdefault(i, u)
        return u

    def _cancelled(self, i: int, t: float) -> bool:
        """Whether a later reset event that is active at t ends event i."""
        return any(
            e.action == "reset" and e.active(t) for e in self.events[i + 1 :]
        )


def event_definition(event: Event) -> dict[str, object]:
    """An event as JSON-ready values (``until`` left out when it is +inf, the default)."""
    out: dict[str, object] = {"time": event.time, "action": event.action, "value": event.value}
    if math.isfinite(event.until):
        out["until"] = event.until
    return out


def event_from_definition(definition: object) -> Event:
    """The event of an :func:`event_definition`; ValueError if it is not one."""
    keys = {"time", "action", "value", "until"}
    if not isinstance(definition, dict) or not {"time", "action"} <= set(definition) <= keys:
        raise ValueError("an event definition is an object with 'time', 'action' and maybe 'value', 'until'")
    if definition["action"] not in ACTIONS:
        raise ValueError(f"unknown event action {definition['action']!r}; valid: {', '.join(ACTIONS)}")
    numbers = {k: definition[k] for k in ("time", "value", "until") if k in definition}
    for key, value in numbers.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise ValueError(f"event {key} must be a number, got {value!r}")
    return Event(float(numbers["time"]), str(definition["action"]), float(numbers.get("value", 0.0)),
                 float(numbers.get("until", math.inf)))
