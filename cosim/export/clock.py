"""The clock of a signal source's communication points: ``t0 + n·h`` after n equal steps h.

A fixed-step master counts its points so (the Python master's ``n·base_step``); a sum of steps
would carry round-off that can move a point across a window edge or a table row. After a step
of another size, or from another time, it counts anew from that step's start. Used by the
signal-source FMUs (:mod:`cosim.export.signal_source`, :mod:`cosim.export.sampled_signal`);
``fmus/native/signal/sampled.c`` counts the same way.
"""

from __future__ import annotations

from plant_models.timing import same_instant


class PointClock:
    """The time of the current communication point [s]: ``origin + steps·h``."""

    def __init__(self, start_time: float = 0.0) -> None:
        self.start(start_time)

    def start(self, start_time: float) -> None:
        """Back to the start of an experiment at ``start_time`` [s]."""
        self.origin, self.steps, self.h = float(start_time), 0, 0.0

    def now(self) -> float:
        return self.origin + self.steps * self.h

    def advance(self, t: float, h: float) -> None:
        """A step from ``t`` by ``h`` [s]: the next point, counted anew if the step differs."""
        if not (same_instant(h, self.h) and same_instant(t, self.now())):
            self.origin, self.steps, self.h = t, 0, h
        self.steps += 1

    def state(self) -> list[float | int]:
        """[origin, steps, h], JSON-ready."""
        return [self.origin, self.steps, self.h]

    def restore(self, state: list[float | int]) -> None:
        origin, steps, h = state
        self.origin, self.steps, self.h = float(origin), int(steps), float(h)
