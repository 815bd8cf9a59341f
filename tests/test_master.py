"""The master's work per communication point (issue 9): batched FMI calls, the reference columns.

The co-simulation's results are checked elsewhere against the Python engine, to the bit
(tests/test_engines.py, tests/test_wiring.py); here: that the master reaches them with one
fmi2SetReal and one fmi2GetReal per base step on the robot (two at the controller's points),
and that the reference columns it evaluates in blocks are the values
:meth:`FlatReference.at` gives row by row.
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cosim.engine import ReferenceColumns, make_reference
from cosim.scenario.format import load_scenario
from cosim.system import build_execution
from tests.conftest import ROOT, SCENARIOS
from tests.fmu_support import built_fmus  # noqa: F401 - the session fixture

H = 0.01  # the paper's base step [s]


def test_reference_columns_are_the_reference_row_by_row() -> None:
    """Blocks of ReferenceColumns.CHUNK rows against FlatReference.at at each t = n·h, to the bit,
    across block boundaries."""
    scenario = load_scenario(SCENARIOS / "paper_fig4.toml")
    columns = ReferenceColumns(make_reference(scenario.reference, scenario.controller.model), H)
    one_by_one = make_reference(scenario.reference, scenario.controller.model)
    n_rows = 2 * ReferenceColumns.CHUNK + 7
    got = np.array([columns(n * H) for n in range(n_rows)])
    want = np.array([one_by_one.at(n * H)[0] for n in range(n_rows)])
    assert got.shape == (n_rows, 5)
    assert np.array_equal(got, want)


def counted(slave, calls: Counter) -> None:
    """Count the FMI calls the master makes on ``slave`` (its readers, writers and steps)."""
    reader, writer, do_step = slave.reader, slave.writer, slave.do_step

    def counting_reader(names):
        read = reader(names)

        def call():
            calls["get"] += 1
            return read()

        return call

    def counting_writer(names):
        write = writer(names)

        def call(values):
            calls["set"] += 1
            calls["set " + ",".join(names)] += 1
            return write(values)

        return call

    def counting_step(t, h):
        calls["step"] += 1
        return do_step(t, h)

    slave.reader, slave.writer, slave.do_step = counting_reader, counting_writer, counting_step


def test_the_robot_gets_one_get_per_base_step_and_a_set_when_an_input_changes(built_fmus: dict[str, Path]) -> None:  # noqa: F811, E501
    """The paper's loop, 1 s: per base step the robot's outputs are read in one call; its four
    inputs (w1, w2 from the disturbances, tau1, tau2 from the controller) are set in one call
    where any changed, here at the first point (all four) and where the controller's torques
    are new (tau1, tau2: the disturbances are zero until 15 s). Only at the controller's 0.2 s
    points are the state (for the controller) and the applied torques (after) two reads. The
    controller is called at its points only, its outputs read once."""
    scenario = dataclasses.replace(load_scenario(SCENARIOS / "paper_fig4.toml"), stop_time=1.0)
    execution, _ = build_execution(scenario, next(iter(built_fmus.values())).parent)
    plant, controller = Counter(), Counter()
    counted(execution.members["plant"].slave, plant)
    counted(execution.members["controller"].slave, controller)
    rows: list = []
    execution.run(scenario.stop_time, [rows.append])
    exchanges, steps = 101, 100
    assert len(rows) == exchanges
    initial = 1  # at initialisation: the parameters set, the start values of the recorded inputs read
    points = 6  # t = 0, 0.2, …, 1.0
    assert plant["step"] == steps and plant["get"] == initial + exchanges + points
    assert plant["set"] == initial + points
    assert plant["set w1,w2,tau1,tau2"] == 1 and plant["set tau1,tau2"] == points - 1
    assert controller["set"] == initial + points and controller["step"] == points - 1
    assert controller["get"] == initial + points  # the torques for the robot and the rest, at once


@pytest.mark.slow
def test_a_dfl_run_loads_neither_the_solver_nor_matplotlib(tmp_path: Path) -> None:
    """Loading a DFL scenario and running it through the FMUs without figures imports no cvxpy,
    scipy or matplotlib into the master's process (the FMU's own modules included)."""
    script = textwrap.dedent(
        f"""
        import os, sys
        from pathlib import Path
        from cosim.cli import main
        code = main(["run", {str(SCENARIOS / "paper_fig4_dfl_a.toml")!r}, "--no-figures", "--quiet",
                     "--out", {str(tmp_path / "out")!r}, "--fmu-dir", {str(tmp_path / "fmus")!r}])
        heavy = sorted(m for m in ("cvxpy", "scipy", "matplotlib") if m in sys.modules)
        print(code, " ".join(heavy) or "none", flush=True)
        os._exit(0)
        """
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.stdout.split() == ["0", "none"], proc.stderr[-2000:]


def test_calls_on_a_freed_instance_are_refused_before_they_reach_the_fmu(built_fmus: dict[str, Path]) -> None:  # noqa: F811
    """A call on a freed FMU instance would be a use after free in the FMU's library (an FMU
    cannot answer it); the master's Slave refuses it with an error naming the instance."""
    import pytest

    from cosim.master.slave import Slave

    slave = Slave(built_fmus["WMRPlant"], "freed")
    with pytest.raises(RuntimeError, match=r"freed.*not instantiated"):
        slave.get(["x"])  # before fmi2Instantiate
    slave.instantiate()
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    assert slave.do_step(0.0, 0.01) == 0
    slave.free()
    for call in (lambda: slave.get(["x"]), lambda: slave.set(["tau1"], [1.0]),
                 lambda: slave.do_step(0.01, 0.01), lambda: slave.setup_experiment(0.0)):
        with pytest.raises(RuntimeError, match=r"freed.*not instantiated"):
            call()
    slave.free()  # twice is harmless


def test_extracted_copies_of_old_builds_are_pruned(built_fmus: dict[str, Path], tmp_path: Path) -> None:  # noqa: F811
    """Each build of an FMU is extracted once beside it; folders without a lock file (an earlier
    version's) unused for a day go, of any FMU, recent ones stay."""
    from cosim.master.slave import STALE_AFTER, extracted

    fmu = tmp_path / "WMRPlant.fmu"
    fmu.write_bytes(built_fmus["WMRPlant"].read_bytes())
    cache = tmp_path / ".extracted"
    cache.mkdir()
    old, recent = cache / "WMRPlant-0123456789ab", cache / "WMRPlant-ba9876543210"
    other = cache / "Other-0123456789ab"
    for folder in (old, recent, other):
        folder.mkdir()
    past = time.time() - STALE_AFTER - 60
    for folder in (old, other):
        os.utime(folder, (past, past))
    target = Path(extracted(fmu))
    assert target.parent == cache and (target / "modelDescription.xml").is_file()
    assert not old.exists() and not other.exists() and recent.is_dir()
    assert Path(extracted(fmu)) == target  # the same build: the same folder, extracted once


class _Var:
    def __init__(self, name: str, causality: str) -> None:
        self.name, self.causality, self.start, self.valueReference = name, causality, 0.0, 0


class _Output:
    def __init__(self, variable: _Var, dependencies: list[_Var] | None) -> None:
        self.variable, self.dependencies = variable, dependencies


class _Description:
    def __init__(self, variables: list[_Var], outputs: list[_Output]) -> None:
        self.modelVariables, self.outputs = variables, outputs


class FakeSlave:
    """The part of cosim.master.slave.Slave the master uses, on a Python function of the inputs: an
    output is f(inputs) with the dependencies it declares (None: all inputs)."""

    def __init__(self, name: str, inputs: list[str], outputs: dict[str, tuple]) -> None:
        self.path = Path(f"{name}.fmu")
        ins = [_Var(n, "input") for n in inputs]
        outs = {n: _Var(n, "output") for n in outputs}
        by_name = {v.name: v for v in ins}
        self.functions = {n: f for n, (f, _) in outputs.items()}
        declared = [
            _Output(outs[n], None if deps is None else [by_name[d] for d in deps])
            for n, (_, deps) in outputs.items()
        ]
        self.description = _Description([*ins, *outs.values()], declared)
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.inputs = dict.fromkeys(inputs, 0.0)
        self.log: list = []

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.description.modelVariables if v.causality == causality]

    def get(self, names):
        return [self.inputs[n] if n in self.inputs else self.functions[n](self.inputs) for n in names]

    def set(self, names, values) -> None:
        self.inputs.update(zip(names, values, strict=True))

    def reader(self, names):
        return lambda: self.get(names)

    def writer(self, names):
        return lambda values: self.set(names, values)

    def do_step(self, t: float, h: float) -> int:
        return 0

    def instantiate(self) -> None: ...
    def setup_experiment(self, t: float) -> None: ...
    def enter_initialization_mode(self) -> None: ...
    def exit_initialization_mode(self) -> None: ...
    def free(self) -> None: ...


def test_a_recorded_output_is_read_after_the_inputs_it_depends_on() -> None:
    """S.y feeds C and D.d feeds S.w at the same level; S.yw depends on w and is recorded: it must
    be read after w is written at that point, never with the w of the point before."""
    from cosim.master.execution import Connection, Execution, Member

    source = FakeSlave("S", ["w"], {"y": (lambda u: 0.1, ()), "yw": (lambda u: u["w"] + 0.1, ("w",))})
    feeder = FakeSlave("D", [], {"d": (lambda u: 100.0, ())})
    sink = FakeSlave("C", ["u"], {})
    members = {"S": Member(source, 1), "D": Member(feeder, 1), "C": Member(sink, 1)}
    connections = [Connection("S", "y", "C", "u"), Connection("D", "d", "S", "w")]
    execution = Execution(0.01, members, connections, {}, [("S", "yw"), ("S", "w")])
    rows: list = []
    execution.run(0.03, [rows.append])
    assert [row[1:] for row in rows] == [[100.1, 100.0]] * 4


def test_an_input_is_set_only_when_its_value_changes_and_a_sign_of_zero_is_a_change() -> None:
    """The master sets an input again only when its value changed, bitwise: 0.0 → −0.0 is set
    (the FMU would otherwise keep +0.0), NaN is always set, and a new run sets everything again."""
    from cosim.master.execution import Connection, Execution, Member

    values = iter([1.0, 1.0, 0.0, -0.0, -0.0, math.nan, math.nan, 2.0, 2.0])
    source = FakeSlave("S", [], {"y": (lambda u: next(values), ())})
    sink = FakeSlave("C", ["u"], {})
    sets: list[float] = []
    writer = sink.writer
    sink.writer = lambda names: (lambda vals: (sets.extend(vals), writer(names)(vals)))
    execution = Execution(0.01, {"S": Member(source, 1), "C": Member(sink, 1)},
                          [Connection("S", "y", "C", "u")], {}, [])
    execution.run(0.08)
    assert [repr(v) for v in sets] == ["1.0", "0.0", "-0.0", "nan", "nan", "2.0"]
    values = iter([2.0, 2.0])
    execution.run(0.01)
    assert [repr(v) for v in sets[6:]] == ["2.0"]  # new instances: set again


@pytest.mark.parametrize("source_every, target_every", [(2, 3), (4, 2), (2, 1)])
def test_a_held_value_reaches_a_slave_whose_points_are_not_its_sources(source_every, target_every) -> None:
    """S (every ``source_every`` base steps) counts its steps in y, which feeds C.u (every
    ``target_every``). At a point of C where S is not due, C gets the y last read; a target due at
    every point of its source got it there already (left out of the plan), one that is not must
    get it at its own next point. C's input, as set on the slave and as recorded, is the y of
    S's last point at or before C's."""
    from cosim.master.execution import Connection, Execution, Member

    steps = {"S": 0}
    source = FakeSlave("S", [], {"y": (lambda u: float(steps["S"]), ())})
    source.do_step = lambda t, h: steps.__setitem__("S", steps["S"] + 1) or 0
    sink = FakeSlave("C", ["u"], {})
    seen: list[float] = []
    sink.do_step = lambda t, h: seen.append(sink.inputs["u"]) or 0
    members = {"S": Member(source, source_every), "C": Member(sink, target_every)}
    execution = Execution(0.01, members, [Connection("S", "y", "C", "u")], {}, [("C", "u")])
    rows: list = []
    execution.run(0.24, [rows.append])
    want = []
    for n in range(25):
        last_c = n - n % target_every  # C's last point
        want.append(float((last_c - last_c % source_every) // source_every))  # S's steps by then
    assert [row[1] for row in rows] == want
    assert seen == want[:-1:target_every]


def test_two_connections_into_one_input_are_refused() -> None:
    from cosim.master.execution import Connection, Execution, Member

    members = {name: Member(FakeSlave(name, [], {"y": (lambda u: 1.0, ())}), 1) for name in ("A", "B")}
    members["C"] = Member(FakeSlave("C", ["u"], {}), 1)
    connections = [Connection("A", "y", "C", "u"), Connection("B", "y", "C", "u")]
    with pytest.raises(ValueError, match=r"A.y -> C.u and B.y -> C.u both feed C.u"):
        Execution(0.01, members, connections, {}, [])


def test_a_manipulated_held_value_is_written_at_every_point_of_its_target() -> None:
    """S (every 4) feeds C.u (every 2) through a manipulator that adds t: C is due at every
    point of S, but the manipulated value changes with t, so it is written at each of C's
    points, not only at S's."""
    from cosim.master.execution import Connection, Execution, Member

    source = FakeSlave("S", [], {"y": (lambda u: 1.0, ())})
    sink = FakeSlave("C", ["u"], {})
    seen: list[float] = []
    sink.do_step = lambda t, h: seen.append(sink.inputs["u"]) or 0
    members = {"S": Member(source, 4), "C": Member(sink, 2)}
    execution = Execution(0.5, members, [Connection("S", "y", "C", "u")],
                          {("C", "u"): lambda t, value: value + t}, [])
    execution.run(4.0)
    assert seen == [1.0 + n * 0.5 for n in range(0, 8, 2)]


def test_plans_are_kept_by_phase_only_for_a_short_period() -> None:
    """Steps of 101 and 103 base steps repeat only every 10403: the plans are then looked up by
    which slaves are due (four kinds here), not kept for every phase; each slave still steps at
    its own points."""
    from cosim.master.execution import Connection, Execution, Member

    source = FakeSlave("S", [], {"y": (lambda u: 1.0, ())})
    sink = FakeSlave("C", ["u"], {})
    points: dict[str, list[int]] = {"S": [], "C": []}
    for name, slave in (("S", source), ("C", sink)):
        slave.do_step = lambda t, h, name=name: points[name].append(round(t / 0.01)) or 0
    members = {"S": Member(source, 101), "C": Member(sink, 103)}
    execution = Execution(0.01, members, [Connection("S", "y", "C", "u")], {}, [])
    execution.run(21.0)
    assert points == {"S": list(range(0, 2100, 101)), "C": list(range(0, 2100, 103))}
    assert not execution._by_phase and len(execution._plans) == 4  # both, S, C, neither


def _random_system(data) -> tuple[dict, list, list, dict]:
    """Slaves S0 … with random inputs, outputs, declared dependencies and steps, and random
    connections (each input fed at most once): (members, connections, recorded, steps taken)."""
    from hypothesis import strategies as st

    from cosim.master.execution import Connection, Member

    n = data.draw(st.integers(2, 4))
    steps = dict.fromkeys(range(n), 0)
    members, outputs = {}, []
    for i in range(n):
        inputs = [f"u{j}" for j in range(data.draw(st.integers(0, 2)))]
        declared = {}
        for k in range(data.draw(st.integers(1, 3))):
            deps = data.draw(st.one_of(st.none(), st.lists(st.sampled_from(inputs), unique=True)) if inputs
                             else st.just(()))
            weight = 0.5 + k

            def f(u, i=i, deps=deps, weight=weight):  # depends on exactly what it declares
                used = u if deps is None else {d: u[d] for d in deps}
                return weight * sum(used.values()) + steps[i] + 0.25 * i

            declared[f"y{k}"] = (f, deps)
        slave = FakeSlave(f"S{i}", inputs, declared)
        slave.do_step = lambda t, h, i=i: steps.__setitem__(i, steps[i] + 1) or 0
        members[f"S{i}"] = Member(slave, data.draw(st.sampled_from([1, 1, 2, 3])))
        outputs += [(f"S{i}", y) for y in declared]
    connections = []
    for name, m in members.items():
        for u in m.slave.names("input"):
            if data.draw(st.booleans()):
                source, y = data.draw(st.sampled_from([o for o in outputs if o[0] != name]))
                connections.append(Connection(source, y, name, u))
    recorded = [(name, v) for name, m in members.items() for v in m.slave.variables]
    return members, connections, recorded, steps


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_every_output_a_plan_reads_keeps_its_value_for_the_rest_of_the_point(data) -> None:
    """Why a plan marks every output it reads at a level as read (the filter on "depends on no
    input written at this level or a later one" never removed one, so it was dropped): in every
    plan of random systems, no output read at a level depends on an input of its slave that a
    read at that level or a later one writes. And with every slave due at every point, the
    recorded values are those of a master that settles all connections before recording."""
    from cosim.master.execution import Execution, output_dependencies

    members, connections, recorded, steps = _random_system(data)
    try:
        execution = Execution(0.1, members, connections, {}, recorded)
    except ValueError as exc:  # an algebraic loop
        assert "algebraic loop" in str(exc)
        return
    depends = {name: output_dependencies(m.slave) for name, m in members.items()}
    for n in range(math.lcm(*(m.every for m in members.values()))):
        plan = execution._plan(n)
        for i, level in enumerate(plan.levels):
            for read in level:
                written = {key[1] for rest in plan.levels[i:] for r in rest for _, key, *_ in r.feeds
                           if key[0] == read.name}
                for output in read.outputs:
                    assert depends[read.name][output].isdisjoint(written), (n, read.name, output)
    if any(m.every != 1 for m in members.values()):
        return
    rows: list = []
    execution.run(0.3, [rows.append])
    steps.update(dict.fromkeys(steps, 0))
    want = []
    for _ in range(4):  # settle: as many passes as there are connections, then record and step
        for _ in range(len(connections) + 1):
            for c in connections:
                members[c.target].slave.inputs[c.input] = members[c.source].slave.get([c.output])[0]
        want.append([members[name].slave.get([v])[0] for name, v in recorded])
        for i in steps:
            steps[i] += 1
    assert [row[1:] for row in rows] == want


def _build(fmu: Path, folder: Path, n: int) -> Path:
    """``fmu`` copied into ``folder`` as build ``n``: the same FMU with another zip comment, so
    another content hash."""
    import shutil
    import zipfile

    folder.mkdir(exist_ok=True)
    copy = folder / fmu.name
    shutil.copy(fmu, copy)
    with zipfile.ZipFile(copy, "a") as archive:
        archive.comment = f"build {n}".encode()
    return copy


def _extract_elsewhere(fmu: Path) -> tuple[subprocess.Popen, str]:
    """Another process that extracts ``fmu`` (cosim.master.slave.extracted) and lives on until
    its stdin is closed: (the process, the folder it uses)."""
    code = ("import sys; from pathlib import Path; from cosim.master.slave import extracted; "
            "print(extracted(Path(sys.argv[1])), flush=True); sys.stdin.read()")
    process = subprocess.Popen([sys.executable, "-c", code, str(fmu)], cwd=ROOT, text=True,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert process.stdout is not None
    return process, process.stdout.readline().strip()


def _end(process: subprocess.Popen) -> None:
    assert process.stdin is not None
    process.stdin.close()
    assert process.wait(timeout=60) == 0


@pytest.mark.slow
def test_extracted_builds_no_process_uses_are_removed(built_fmus, tmp_path: Path) -> None:  # noqa: F811
    """build/fmus/.extracted holds the builds in use, not one folder per build ever made: each
    new build extracted removes the folders of the others that no live process holds (they were
    kept for a day), and keeps those that one does, until it ends."""
    fmus = tmp_path / "fmus"
    cache = fmus / ".extracted"
    for n in range(3):  # builds used by processes that ended: only the newest is left
        process, folder = _extract_elsewhere(_build(built_fmus["WMRPlant"], fmus, n))
        _end(process)
        assert [p.name for p in cache.iterdir()] == [Path(folder).name]
    holder, held = _extract_elsewhere(_build(built_fmus["WMRPlant"], fmus, 3))
    try:
        process, newer = _extract_elsewhere(_build(built_fmus["WMRPlant"], fmus, 4))
        _end(process)
        assert sorted(p.name for p in cache.iterdir()) == sorted({Path(held).name, Path(newer).name})
    finally:
        _end(holder)
    from cosim.master.slave import extracted

    mine = extracted(_build(built_fmus["WMRPlant"], fmus, 5))  # held by this process from now on
    assert [p.name for p in cache.iterdir()] == [Path(mine).name]
    assert (Path(mine) / "modelDescription.xml").is_file()
    assert extracted(fmus / "WMRPlant.fmu") == mine  # once per build


def test_staging_folders_of_extractions_that_died_are_removed(built_fmus, tmp_path: Path) -> None:  # noqa: F811
    """A staging folder whose extraction died (its lock file unheld) goes with the next new build;
    one without a lock file (an earlier version's) only when unused for STALE_AFTER; anything
    else in the folder stays."""
    from cosim.master.slave import IN_USE, STALE_AFTER, extracted

    fmus = tmp_path / "fmus"
    cache = fmus / ".extracted"
    cache.mkdir(parents=True)
    died = cache / ".WMRPlant-k3x9_q2a"
    died.mkdir()
    (died / IN_USE).touch()
    old, recent = cache / "WMRPlant-0123456789ab", cache / ".WMRPlant-abcdefgh"
    for folder in (old, recent):
        folder.mkdir()
    long_ago = time.time() - STALE_AFTER - 60
    os.utime(old, (long_ago, long_ago))
    (cache / "notes").mkdir()
    mine = extracted(_build(built_fmus["WMRPlant"], fmus, 0))
    assert sorted(p.name for p in cache.iterdir()) == sorted([Path(mine).name, recent.name, "notes"])


def test_the_fmu_tests_drive_the_masters_slave(built_fmus) -> None:  # noqa: F811
    """tests/fmu_support.Slave is cosim.master.slave.Slave with a test's conveniences (it was a
    second fmpy wrapper): what the FMU tests check of messages, gets and sets is what the master
    sees through the same object. A refused input's error is in the master's log, where
    MasterError takes it from."""
    from cosim.master.slave import LogEntry
    from cosim.master.slave import Slave as MasterSlave
    from tests.fmu_support import ERROR, Slave

    assert issubclass(Slave, MasterSlave)
    with Slave(built_fmus["WMRPlant"], "refused") as s:
        s.initialize()
        s.set(tau1=math.inf)
        assert s.log and all(isinstance(e, LogEntry) for e in s.log)
        assert [m for st, m in s.messages if st == ERROR] == [e.message for e in s.log if e.status == ERROR]
        assert any("tau1" in e.message for e in s.log if e.status == ERROR)
        assert s.get("x") == s.reader(["x"])()[0]
    assert s.fmu is None  # freed


def test_a_message_that_is_not_utf8_is_kept() -> None:
    """The logger callback decodes what an FMU logs with replacement characters: a message in
    another encoding is kept, not lost in an exception inside the callback."""
    from cosim.master.slave import Slave

    slave = Slave.__new__(Slave)  # the callback alone, without an FMU
    slave.log = []
    slave._on_log(None, b"i", 3, b"logStatusError", "tau1 = 1 N\u00b7m".encode("latin-1", "replace"))
    assert [(e.status, e.category) for e in slave.log] == [(3, "logStatusError")]
    assert slave.log[0].message.startswith("tau1 = 1 N") and "\ufffd" in slave.log[0].message


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_an_extracted_build_follows_the_umask(built_fmus, tmp_path: Path, umask: int) -> None:  # noqa: F811
    """The folder a build is extracted into gets 0o777 less the umask (it was tempfile.mkdtemp's
    0o700), so that the other users of a shared FMU folder can load it; its lock file too."""
    from cosim.master.slave import IN_USE, extracted

    fmu = _build(built_fmus["WMRPlant"], tmp_path / "fmus", umask)
    previous = os.umask(umask)
    try:
        folder = Path(extracted(fmu))
    finally:
        os.umask(previous)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~umask
    assert stat.S_IMODE((folder / IN_USE).stat().st_mode) == 0o666 & ~umask
