"""The co-simulation master: an execution steps FMU slaves, fixed-step and multi-rate.

Vocabulary after libcosim: an :class:`Execution` steps :class:`~cosim.fmi.Slave` s; observers
record rows; manipulators change input values at communication points. The loop, for the
base step h and slaves that each step every ``k_i`` base steps:

    for n = 0 … N (t_n = n·h):
        D ← the slaves whose communication point t_n is (n mod k_i = 0)
        for each level of the connection graph (dependency order, see below):
            read the connected outputs of the slaves in D      (others: as last read)
            write them, through the manipulators, to the inputs of the slaves in D
        observers record the row at t_n (outputs of slaves not in D: as last read)
        fmi2DoStep(t_n, k_i·h) for every slave in D

A connection's output may depend on its slave's inputs (direct feedthrough, from each
ModelStructure's dependencies; none declared means all). A connection comes after those
that write the inputs its output depends on; the levels of that order are computed once,
and a loop in it (an algebraic loop) is refused. No connection adds a delay.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from cosim.fmi import FMIError, Slave

#: A manipulator maps (t, value written by connections or None) to the value to write.
Manipulator = Callable[[float, float | None], float]


@dataclass(frozen=True)
class Connection:
    """An output of one slave feeding an input of another: ``source.output → target.input``."""

    source: str
    output: str
    target: str
    input: str

    def __str__(self) -> str:
        return f"{self.source}.{self.output} -> {self.target}.{self.input}"


@dataclass
class Member:
    """A slave in an execution, with its communication step as a multiple of the base step."""

    slave: Slave
    every: int
    parameters: dict[str, float] = field(default_factory=dict)
    time_in_calls: float = 0.0


class MasterError(Exception):
    """The co-simulation stopped: which slave, at what time, and what it logged."""

    def __init__(self, instance: str, t: float, message: str) -> None:
        self.instance, self.time = instance, t
        super().__init__(f"{instance} at t = {t:g} s: {message}")


def dependency_levels(
    members: Mapping[str, Member], connections: Sequence[Connection]
) -> list[list[Connection]]:
    """Group connections in levels: each depends only on connections of earlier levels.

    Raises:
        ValueError: an algebraic loop, or a connection naming a variable a slave lacks.
    """
    depends_on_input: dict[tuple[str, str], set[str] | None] = {}
    for c in connections:
        for name, var, causality in ((c.source, c.output, "output"), (c.target, c.input, "input")):
            slave = members[name].slave
            if var not in slave.variables or slave.variables[var].causality != causality:
                raise ValueError(f"connection {c}: {name} has no {causality} {var!r} ({slave.path.name})")
        sv = members[c.source].slave.variables[c.output]
        deps = None
        for out in members[c.source].slave.description.outputs:
            if out.variable is sv and out.dependencies is not None:
                deps = {d.name for d in out.dependencies}
        depends_on_input[(c.source, c.output)] = deps
    remaining = list(connections)
    levels: list[list[Connection]] = []
    written: set[tuple[str, str]] = set()
    inputs_fed = {(c.target, c.input) for c in connections}
    while remaining:
        level = []
        for c in remaining:
            deps = depends_on_input[(c.source, c.output)]
            needed = (
                {(c.source, i) for i in deps}
                if deps is not None
                else {(c.source, i) for i in members[c.source].slave.names("input")}
            )
            if (needed & inputs_fed) <= written:
                level.append(c)
        if not level:
            raise ValueError("algebraic loop among the connections: " + ", ".join(map(str, remaining)))
        levels.append(level)
        written |= {(c.target, c.input) for c in level}
        remaining = [c for c in remaining if c not in level]
    return levels


class Execution:
    """Slaves, connections and manipulators, stepped from t = 0 by a fixed base step.

    Args:
        base_step: h [s].
        members: slaves by instance name, with their step multiple and parameters.
        connections: output → input links.
        manipulators: (instance, input) → function of (t, connected value or None).
        recorded: (instance, variable) pairs the observers receive, in this order, after "time".
        probes: outputs read like recorded ones, into :attr:`values`, but not given to observers.
    """

    def __init__(
        self,
        base_step: float,
        members: Mapping[str, Member],
        connections: Sequence[Connection],
        manipulators: Mapping[tuple[str, str], Manipulator],
        recorded: Sequence[tuple[str, str]],
        probes: Sequence[tuple[str, str]] = (),
    ) -> None:
        self.base_step = base_step
        self.members = dict(members)
        self.levels = dependency_levels(self.members, connections)
        self.manipulators = dict(manipulators)
        self.recorded = list(recorded)
        self.values: dict[tuple[str, str], float] = {}  # the last value read or written
        for name, var in [*self.manipulators, *self.recorded]:
            if var not in self.members[name].slave.variables:
                raise ValueError(f"{name} has no variable {var!r} ({self.members[name].slave.path.name})")
        fed = {(c.target, c.input) for level in self.levels for c in level}
        self._unconnected = [k for k in self.manipulators if k not in fed]
        # a manipulated parameter starts from its configured value (an input: from nothing)
        self._base: dict[tuple[str, str], float | None] = {
            (name, var): self._parameter_value(name, var)
            if self.members[name].slave.variables[var].causality == "parameter"
            else None
            for (name, var) in self._unconnected
        }
        self._outputs_read = {
            name: [
                v
                for (n, v) in [*self.recorded, *probes]
                if n == name and m.slave.variables[v].causality == "output"
            ]
            for name, m in self.members.items()
        }

    def _parameter_value(self, name: str, var: str) -> float:
        member = self.members[name]
        if var in member.parameters:
            return float(member.parameters[var])
        start = member.slave.variables[var].start
        return float(start) if start is not None else 0.0

    # -- life cycle ------------------------------------------------------------------
    def initialize(self) -> None:
        """Instantiate every slave, set its parameters and initialise it at t = 0."""
        for name, m in self.members.items():
            m.slave.instantiate()
            m.slave.setup_experiment(0.0)
            m.slave.enter_initialization_mode()
            if m.parameters:
                m.slave.set(list(m.parameters), list(m.parameters.values()))
            m.slave.exit_initialization_mode()
            self._check_log(name, 0.0)
            variables = m.slave.variables
            inputs = [v for (n, v) in self.recorded if n == name and variables[v].causality == "input"]
            if inputs:  # an input that nothing writes is recorded at its start value
                self.values.update(((name, v), x) for v, x in zip(inputs, m.slave.get(inputs), strict=True))

    def free(self) -> None:
        """Terminate and free every slave (safe to call more than once)."""
        for m in self.members.values():
            m.slave.free()

    def _check_log(self, name: str, t: float) -> None:
        errors = [e.message for e in self.members[name].slave.log if e.status >= 3]
        if errors:
            raise MasterError(name, t, "; ".join(errors[-3:]))

    # -- one communication point ----------------------------------------------------------
    def _write(self, due: set[str], t: float, writes: dict[str, dict[str, float]]) -> None:
        for target, values in writes.items():
            if target in due and values:
                start = time.perf_counter()
                self.members[target].slave.set(list(values), list(values.values()))
                self.members[target].time_in_calls += time.perf_counter() - start
                for var, value in values.items():
                    self.values[(target, var)] = value

    def exchange(self, n: int) -> float:
        """Connections and manipulators at the base step n; returns t_n."""
        t = n * self.base_step
        due = {name for name, m in self.members.items() if n % m.every == 0}
        writes: dict[str, dict[str, float]] = {}
        for key in self._unconnected:
            if key[0] not in due:
                continue
            value = self.manipulators[key](t, self._base[key])
            if self._base[key] is None or self.values.get(key) != value:  # a parameter: when it changes
                writes.setdefault(key[0], {})[key[1]] = value
        self._write(due, t, writes)
        for level in self.levels:
            by_source: dict[str, list[Connection]] = {}
            for c in level:
                by_source.setdefault(c.source, []).append(c)
            writes = {}
            for source, conns in by_source.items():
                if source in due:
                    start = time.perf_counter()
                    got = self.members[source].slave.get([c.output for c in conns])
                    self.members[source].time_in_calls += time.perf_counter() - start
                    for c, value in zip(conns, got, strict=True):
                        self.values[(source, c.output)] = value
                for c in conns:
                    if c.target not in due:
                        continue  # manipulators act at the target's communication points only
                    value = self.values[(c.source, c.output)]
                    manipulate = self.manipulators.get((c.target, c.input))
                    writes.setdefault(c.target, {})[c.input] = manipulate(t, value) if manipulate else value
            self._write(due, t, writes)
        for name in due:
            names = self._outputs_read[name]
            if names:
                start = time.perf_counter()
                got = self.members[name].slave.get(names)
                self.members[name].time_in_calls += time.perf_counter() - start
                self.values.update(((name, v), x) for v, x in zip(names, got, strict=True))
        return t

    def step(self, n: int, t: float) -> None:
        """fmi2DoStep for every slave whose communication point t_n is."""
        for name, m in self.members.items():
            if n % m.every == 0:
                start = time.perf_counter()
                status = m.slave.do_step(t, m.every * self.base_step)
                m.time_in_calls += time.perf_counter() - start
                if status >= 2:
                    log = [e.message for e in m.slave.log if e.status >= 2]
                    raise MasterError(
                        name,
                        t,
                        f"fmi2DoStep returned {('Discard', 'Error', 'Fatal')[min(status, 4) - 2]}: "
                        + ("; ".join(log[-3:]) or "no message logged"),
                    )

    def row(self, t: float) -> list[float]:
        """The recorded values at t, after "time"."""
        return [t, *(self.values.get(key, float("nan")) for key in self.recorded)]

    def run(
        self,
        stop_time: float,
        observers: Sequence[Callable[[Sequence[float]], None]] = (),
        extra_columns: Callable[[float], Sequence[float]] | None = None,
        progress: Callable[[float], None] | None = None,
    ) -> float:
        """Run from 0 to ``stop_time``; returns the wall time [s]. Frees the slaves at the end."""
        n_steps = round(stop_time / self.base_step)
        report_every = max(1, n_steps // 100)
        start = time.perf_counter()
        try:
            try:
                self.initialize()
            except FMIError as exc:
                raise MasterError(exc.instance, 0.0, str(exc)) from None
            for n in range(n_steps + 1):
                try:
                    t = self.exchange(n)
                except FMIError as exc:
                    raise MasterError(exc.instance, n * self.base_step, str(exc)) from None
                row = self.row(t)
                if extra_columns is not None:
                    row.extend(extra_columns(t))
                for observer in observers:
                    observer(row)
                if n < n_steps:
                    self.step(n, t)
                if progress is not None and n % report_every == 0:
                    progress(n / n_steps)
        finally:
            self.free()
        return time.perf_counter() - start
