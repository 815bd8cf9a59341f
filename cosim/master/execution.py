"""The co-simulation master: an execution steps FMU slaves, fixed-step and multi-rate.

Vocabulary after libcosim: an :class:`Execution` steps :class:`~cosim.master.slave.Slave` s; observers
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

import math
import operator
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from cosim.master.slave import FMIError, Slave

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
    parameters: Mapping[str, float | str] = field(default_factory=dict)  # String parameters too
    time_in_calls: float = 0.0


class MasterError(Exception):
    """The co-simulation stopped: which slave, at what time, and what it logged."""

    def __init__(self, instance: str, t: float, message: str) -> None:
        self.instance, self.time = instance, t
        super().__init__(f"{instance} at t = {t:g} s: {message}")


def output_dependencies(slave: Slave) -> dict[str, frozenset[str]]:
    """{output: the inputs it depends on at the same instant}, from the ModelStructure
    (none declared: all inputs)."""
    inputs = frozenset(slave.names("input"))
    out = {}
    for o in slave.description.outputs:
        deps = o.dependencies
        out[o.variable.name] = inputs if deps is None else frozenset(d.name for d in deps) & inputs
    for name in slave.names("output"):
        out.setdefault(name, inputs)
    return out


def dependency_levels(
    members: Mapping[str, Member], connections: Sequence[Connection],
    depends: Mapping[str, Mapping[str, frozenset[str]]] | None = None,
) -> list[list[Connection]]:
    """Group connections in levels: each depends only on connections of earlier levels.

    ``depends``: :func:`output_dependencies` of each member (derived here if not given).

    Raises:
        ValueError: an algebraic loop, a connection naming a variable a slave lacks, or two
            connections into one input.
    """
    fed: dict[tuple[str, str], Connection] = {}
    for c in connections:
        for name, var, causality in ((c.source, c.output, "output"), (c.target, c.input, "input")):
            slave = members[name].slave
            if var not in slave.variables or slave.variables[var].causality != causality:
                raise ValueError(f"connection {c}: {name} has no {causality} {var!r} ({slave.path.name})")
        if (c.target, c.input) in fed:
            raise ValueError(f"connections {fed[c.target, c.input]} and {c} both feed {c.target}.{c.input}")
        fed[c.target, c.input] = c
    if depends is None:
        depends = {name: output_dependencies(m.slave) for name, m in members.items()}
    remaining = list(connections)
    levels: list[list[Connection]] = []
    written: set[tuple[str, str]] = set()
    inputs_fed = {(c.target, c.input) for c in connections}
    while remaining:
        level = [
            c for c in remaining
            if ({(c.source, i) for i in depends[c.source][c.output]} & inputs_fed) <= written
        ]
        if not level:
            raise ValueError("algebraic loop among the connections: " + ", ".join(map(str, remaining)))
        levels.append(level)
        written |= {(c.target, c.input) for c in level}
        remaining = [c for c in remaining if c not in level]
    return levels


#: A value delivered to an input at a communication point: (where the value is in what is
#: delivered: its position among the values read, or its (instance, output) key among
#: :attr:`Execution.values`; (target, input); manipulator or None; the target's pending
#: writes; the target's values last set). The two dicts are :class:`Execution`'s, held here
#: to save two look-ups per value.
_Feed = tuple[int | tuple[str, str], tuple[str, str], Manipulator | None, dict[str, float], dict[str, float]]


@dataclass
class _Read:
    """One batched read of a slave's outputs in a plan (see :class:`Execution`).

    ``flush_if``: its inputs that the outputs read depend on; a pending write of any of them
    is set first. ``feeds``: the connections its values go on to, those into slaves that are
    due only (see :class:`_Feed`). ``keys``: the (instance, output) keys of
    :attr:`Execution.values` it sets, in order.
    ``call``: the slave's reader of ``outputs`` (made at the first read; plans are dropped
    when the slaves are instantiated again).
    """

    name: str
    outputs: list[str]
    flush_if: frozenset[str]
    feeds: list[_Feed]
    keys: list[tuple[str, str]] = field(init=False)
    call: Callable[[], list[float]] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.keys = [(self.name, o) for o in self.outputs]


@dataclass
class _Plan:
    """What one communication point does, for one set of due slaves, made once.

    ``steps``: the due slaves, in order, as (instance, member, its step k_i·h [s]).
    ``manipulated``: the manipulated inputs that no connection writes, as deliveries of the
    values ``nothing`` (None: no connected value). ``parameters``: the manipulated
    parameters, as ((instance, parameter), manipulator, configured value).
    ``held``: the connections from slaves that are not due into due ones, which deliver the
    values last read (from :attr:`Execution.values`); those values cannot change at this
    point, so they are written first, with the unconnected manipulated inputs. Left out: those
    without a manipulator whose target is due at every point of their source (the value was
    delivered there).
    ``levels``: the reads of due slaves, level by level. ``final``: the recorded outputs still
    to read at the end.
    """

    steps: list[tuple[str, Member, float]]
    manipulated: list[_Feed]
    nothing: list[None]
    parameters: list[tuple[tuple[str, str], Manipulator, float | None]]
    held: list[_Feed]
    levels: list[list[_Read]]
    final: list[_Read]


def _same(last: float | None, value: float) -> bool:
    """Whether ``value`` is bitwise the value ``last`` set (None: nothing set yet): equal and of
    the same sign, so that 0.0 → −0.0 is set; NaN is never the same."""
    return last is not None and last == value and math.copysign(1.0, last) == math.copysign(1.0, value)


class Execution:
    """Slaves, connections and manipulators, stepped from t = 0 by a fixed base step.

    Args:
        base_step: h [s].
        members: slaves by instance name, with their step multiple and parameters.
        connections: output → input links.
        manipulators: (instance, input) → function of (t, connected value or None).
        recorded: (instance, variable) pairs the observers receive, in this order, after "time".
        probes: outputs read like recorded ones, into :attr:`values`, but not given to observers.

    What a communication point does depends only on which slaves are due; for each such set
    a plan is made once (:class:`_Plan`): the batched reads in dependency order, and the
    recorded outputs still to read at the end. A read for a connection also takes the
    slave's recorded outputs that depend on none of its inputs written by a read at that
    level or a later one (held values and manipulated unconnected inputs are written
    before any read), so that a slave that nothing due feeds is read once.
    Writes into inputs wait until the slave's outputs that depend on them are read, or
    until its step, so that a slave gets one fmi2SetReal where the levels would make
    several, and an input whose value is bitwise the one last set is not set again;
    parameters (events on tunable ones) are set at once.
    """

    #: The longest period lcm(k_i) [base steps] whose plans are kept by phase.
    MAX_PHASES = 10_000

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
        self._depends = {name: output_dependencies(m.slave) for name, m in self.members.items()}
        self.levels = dependency_levels(self.members, connections, self._depends)
        self.manipulators = dict(manipulators)
        self.recorded = list(recorded)
        # the row in one call (itemgetter of two keys or more returns a tuple)
        self._recorded_values = operator.itemgetter(*self.recorded) if len(self.recorded) >= 2 else None
        for name, var in [*self.manipulators, *self.recorded]:
            if var not in self.members[name].slave.variables:
                raise ValueError(f"{name} has no variable {var!r} ({self.members[name].slave.path.name})")
        nan = float("nan")
        #: The last value read or written of every recorded variable (NaN before any).
        self.values: dict[tuple[str, str], float] = dict.fromkeys(self.recorded, nan)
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
        self._plans: dict[tuple[bool, ...], _Plan] = {}
        # which slaves are due repeats with the period lcm(k_i): the plan of each phase n mod it,
        # kept where that period is short (co-prime steps may make it millions of base steps)
        period = math.lcm(*(m.every for m in self.members.values()))
        self._period = period if period <= self.MAX_PHASES else 0
        self._by_phase: dict[int, _Plan] = {}
        self._pending: dict[str, dict[str, float]] = {name: {} for name in self.members}
        # the input values last set on each slave: an input whose value did not change is not
        # set again (an FMI 2.0 input keeps its value until it is set)
        self._written: dict[str, dict[str, float]] = {name: {} for name in self.members}

    def _parameter_value(self, name: str, var: str) -> float:
        member = self.members[name]
        if var in member.parameters:
            return float(member.parameters[var])
        start = member.slave.variables[var].start
        return float(start) if start is not None else 0.0

    # -- plans -------------------------------------------------------------------------
    def _plan(self, n: int) -> _Plan:
        phase = n % self._period if self._period else -1
        plan = self._by_phase.get(phase)
        if plan is None:
            key = tuple(n % m.every == 0 for m in self.members.values())
            plan = self._plans.get(key)
            if plan is None:
                due = {name for name, is_due in zip(self.members, key, strict=True) if is_due}
                plan = self._plans[key] = self._make_plan(due)
            if phase >= 0:
                self._by_phase[phase] = plan
        return plan

    def _feed(self, i: int | tuple[str, str], target: str, input_: str) -> _Feed:
        """The delivery of the value at ``i`` (see :data:`_Feed`) to ``target.input_``."""
        key = (target, input_)
        return i, key, self.manipulators.get(key), self._pending[target], self._written[target]

    def _make_plan(self, due: set[str]) -> _Plan:
        variables = {name: m.slave.variables for name, m in self.members.items()}
        unconnected = [k for k in self._unconnected if k[0] in due]
        inputs = [k for k in unconnected if variables[k[0]][k[1]].causality == "input"]
        manipulated = [self._feed(i, *k) for i, k in enumerate(inputs)]
        parameters = [(k, self.manipulators[k], self._base[k]) for k in unconnected if k not in inputs]
        # A held value without a manipulator was delivered at the source's last point already
        # when the target is due at every point of the source: nothing to write again.
        held = [
            self._feed((c.source, c.output), c.target, c.input)
            for level in self.levels
            for c in level
            if c.source not in due and c.target in due
            and ((c.target, c.input) in self.manipulators
                 or self.members[c.source].every % self.members[c.target].every != 0)
        ]
        # what the reads of due slaves write, level by level (manipulators act at the target's
        # communication points only, so connections into slaves that are not due are not written)
        feeding = [[c for c in level if c.source in due] for level in self.levels]
        levels: list[list[_Read]] = []
        read: set[tuple[str, str]] = set()  # outputs read whose value cannot change afterwards
        for i, level in enumerate(feeding):
            reads: list[_Read] = []
            by_source: dict[str, list[Connection]] = {}
            for c in level:
                by_source.setdefault(c.source, []).append(c)
            for source, conns in by_source.items():
                deps = self._depends[source]
                # its inputs written by reads at this level or a later one (at this level, a
                # read of another slave may come after this one)
                later = {c.input for rest in feeding[i:] for c in rest if c.target == source}
                outputs = list(dict.fromkeys(c.output for c in conns))
                outputs += [
                    v for v in self._outputs_read[source]
                    if v not in outputs and (source, v) not in read and deps[v].isdisjoint(later)
                ]
                feeds = [
                    self._feed(outputs.index(c.output), c.target, c.input) for c in conns if c.target in due
                ]
                reads.append(_Read(source, outputs, frozenset().union(*(deps[o] for o in outputs)), feeds))
                # none of these outputs can change later at this point: a connection's output depends
                # only on inputs written at earlier levels (dependency_levels), the others were taken
                # only if they depend on none written at this level or a later one
                read |= {(source, o) for o in outputs}
            levels.append(reads)
        final = []
        for name in self.members:
            outputs = [v for v in self._outputs_read[name] if (name, v) not in read]
            if name in due and outputs:
                deps = self._depends[name]
                final.append(_Read(name, outputs, frozenset().union(*(deps[o] for o in outputs)), []))
        steps = [(name, m, m.every * self.base_step) for name, m in self.members.items() if name in due]
        nothing = [None] * len(manipulated)
        return _Plan(steps, manipulated, nothing, parameters, held, levels, final)

    # -- life cycle ------------------------------------------------------------------
    def initialize(self) -> None:
        """Instantiate every slave, set its parameters and initialise it at t = 0."""
        for name in self.members:
            self._written[name].clear()  # new instances: nothing set on them yet
            self._pending[name].clear()  # (what the last point of a run wrote, not stepped)
        self._plans.clear()  # their readers belong to the instances of the last run
        self._by_phase.clear()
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
    def _flush(self, name: str) -> None:
        """Set the inputs of ``name`` written since its last set whose values changed, in one call."""
        pending = self._pending[name]
        if pending:
            written = self._written[name]
            changed = {k: v for k, v in pending.items() if not _same(written.get(k), v)}
            if changed:
                member = self.members[name]
                start = time.perf_counter()
                member.slave.writer(tuple(changed))(list(changed.values()))
                member.time_in_calls += time.perf_counter() - start
            written.update(pending)  # the values set, or bitwise the same: kept for _deliver's test
            pending.clear()

    def _read(self, read: _Read) -> list[float]:
        if read.flush_if and not read.flush_if.isdisjoint(self._pending[read.name]):
            self._flush(read.name)
        member = self.members[read.name]
        call = read.call
        if call is None:
            call = read.call = member.slave.reader(read.outputs)
        start = time.perf_counter()
        got = call()
        member.time_in_calls += time.perf_counter() - start
        return got

    def _deliver(
        self, t: float, got: Sequence[float | None] | Mapping[tuple[str, str], float], feeds: Sequence[_Feed]
    ) -> None:
        """Write the values ``got`` through their manipulators to the inputs of ``feeds``.

        A value that is the very object last set on its input (a value held, or a
        manipulator's constant) is not made pending; any other goes through :meth:`_flush`'s
        bitwise test. NaN is not equal to itself, so it is always set, as there.
        """
        values = self.values
        source: Any = got  # indexed by position or by (instance, output) key, as each feed says
        for i, key, manipulate, pending, written in feeds:
            value = source[i]
            if manipulate is not None:
                value = manipulate(t, value)
            if value is not written.get(key[1]) or value != value:
                pending[key[1]] = value
            values[key] = value

    def _set_parameters(
        self, t: float, parameters: Sequence[tuple[tuple[str, str], Manipulator, float | None]]
    ) -> None:
        """The manipulated parameters at t, each set at once where its value changes."""
        changed: dict[str, dict[str, float]] = {}
        for key, manipulate, base in parameters:
            value = manipulate(t, base)
            if self.values.get(key) != value:
                changed.setdefault(key[0], {})[key[1]] = value
            self.values[key] = value
        for target, written in changed.items():
            member = self.members[target]
            start = time.perf_counter()
            member.slave.set(list(written), list(written.values()))
            member.time_in_calls += time.perf_counter() - start

    def exchange(self, n: int) -> float:
        """Connections and manipulators at the base step n; returns t_n.

        Inputs written here may still be pending; :meth:`step` sets them before stepping.
        """
        t = n * self.base_step
        plan = self._plan(n)
        values = self.values
        if plan.parameters:
            self._set_parameters(t, plan.parameters)
        if plan.manipulated:
            self._deliver(t, plan.nothing, plan.manipulated)
        if plan.held:
            self._deliver(t, values, plan.held)
        for level in plan.levels:
            for read in level:
                got = self._read(read)
                values.update(zip(read.keys, got, strict=True))
                if read.feeds:
                    self._deliver(t, got, read.feeds)
        for read in plan.final:
            values.update(zip(read.keys, self._read(read), strict=True))
        return t

    def step(self, n: int, t: float) -> None:
        """Set what is pending, then fmi2DoStep for every slave whose communication point t_n is."""
        pending = self._pending
        for name, m, h in self._plan(n).steps:
            if pending[name]:
                self._flush(name)
            start = time.perf_counter()
            status = m.slave.do_step(t, h)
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
        if self._recorded_values is None:
            return [t, *(self.values[key] for key in self.recorded)]
        return [t, *self._recorded_values(self.values)]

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
                    try:
                        self.step(n, t)
                    except FMIError as exc:
                        raise MasterError(exc.instance, t, str(exc)) from None
                if progress is not None and n % report_every == 0:
                    progress(n / n_steps)
        finally:
            self.free()
        return time.perf_counter() - start
