"""The built FMUs through fmpy: model description, feedthrough, sampling, FMU state, life cycle,
bad input, and the closed loop against the Python engine.

The FMUs are built once per session (``built_fmus``); every instance is freed by a ``with``
block (a pythonfmu instance alive at interpreter exit can crash it).
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
import subprocess
import sys
import textwrap
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.engine import build_objects, initial_state, make_controller, make_reference, run_python
from cosim.run import ColumnRecorder
from cosim.scenario.format import Scenario, load_scenario
from fmu_controller.base import Controller, same_instant
from fmu_controller.lyapunov import feedback
from fmu_controller.mh_hinf import MovingHorizonHinf, tracking_error
from tests.fmu_support import DISCARD, ERROR, OK, STATE, Slave, built_fmus  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
NAMES = ("MHHinfController", "DFLController", "WMRPlant")
CONTROLLERS = ("MHHinfController", "DFLController")
#: Outputs that are wall-clock measurements, different on every run.
WALL_CLOCK = frozenset({"solve_time"})


# -- helpers ---------------------------------------------------------------------------------------
@functools.cache
def paper() -> Scenario:
    return load_scenario(SCENARIOS / "paper_fig4.toml")


@functools.cache
def paper_dfl() -> Scenario:
    return load_scenario(SCENARIOS / "paper_fig4_dfl_a.toml")


def scenario_for(name: str) -> Scenario:
    return paper_dfl() if name == "DFLController" else paper()


def controller_parameters(scenario: Scenario, variables: Sequence[str]) -> dict[str, float]:
    """The controller FMU's parameters for ``scenario`` (every config field the FMU exposes)."""
    spec = scenario.controller
    model = spec.model
    values: dict[str, float] = {"m": model.m, "I": model.I, "b": model.b, "l": model.l}
    values.update(scenario.reference.params)
    for field in dataclasses.fields(spec.config):
        value = getattr(spec.config, field.name)
        if field.name == "c_weights":
            values.update({f"c{j}": c for j, c in enumerate(value, start=1)})
        elif field.name in variables and not isinstance(value, str):  # relaxation: its start value
            values[field.name] = value
    missing = [n for n in values if n not in variables]
    assert not missing, f"the FMU lacks parameters {missing}"
    return values


def plant_parameters(scenario: Scenario) -> dict[str, float]:
    """The plant FMU's parameters for ``scenario``, its initial state included."""
    robot = scenario.plant.robot
    reference = make_reference(scenario.reference, scenario.controller.model)
    xi0 = initial_state(scenario, reference)
    return {
        "m": robot.m, "I": robot.I, "b": robot.b, "l": robot.l, "tau_max": robot.tau_max,
        "integration_step": scenario.plant.integration_step,
        **{f"{s}0": float(v) for s, v in zip(STATE, xi0, strict=True)},
    }


def python_controller(scenario: Scenario) -> Controller:
    """A fresh controller object as the engine builds it for ``scenario``."""
    return make_controller(scenario.controller, make_reference(scenario.reference, scenario.controller.model))


def open_controller(fmus: dict[str, Path], name: str, scenario: Scenario, instance: str = "c") -> Slave:
    """A controller instance, initialised with ``scenario``'s parameters (use in ``with``)."""
    slave = Slave(fmus[name], instance)
    try:
        slave.initialize(values=controller_parameters(scenario, list(slave.variables)))
    except BaseException:
        slave.close()
        raise
    return slave


def same(a: dict[str, float], b: dict[str, float]) -> bool:
    """Bitwise equality of two output records (NaN equal to NaN), wall-clock outputs left out."""
    keys = sorted(set(a) - WALL_CLOCK)
    if keys != sorted(set(b) - WALL_CLOCK):
        return False
    x = np.array([a[k] for k in keys], dtype=float)
    y = np.array([b[k] for k in keys], dtype=float)
    return bool(np.array_equal(x, y, equal_nan=True))


def names_variable(message: str, name: str) -> bool:
    return re.search(rf"(?<![\w.]){re.escape(name)}(?![\w.])", message) is not None


def xi_ref0() -> np.ndarray:
    """ξ(0) of the paper's case: ξ_d(0) + ξ_e(0)."""
    sc = paper()
    return initial_state(sc, make_reference(sc.reference, sc.controller.model))


def measurement(k: int) -> dict[str, float]:
    """A measurement sequence near the paper's initial state (k = 0, 1, …)."""
    xi = xi_ref0() + np.array((0.02 * k, 0.03 * math.sin(k), -0.01 * k, 0.05 * math.cos(k), 0.02 * k))
    return dict(zip(STATE, map(float, xi), strict=True))


# -- drivers: one step of each FMU with inputs that depend on the step index ----------------------------
def plant_inputs(k: int) -> dict[str, float]:
    return {"tau1": 1.5 + 3.0 * math.sin(0.7 * k), "tau2": -1.0 + 2.5 * math.cos(0.3 * k),
            "w1": 0.5 * k, "w2": -0.2 * k}


DRIVERS: dict[str, tuple[float, Callable[[int], dict[str, float]]]] = {
    "MHHinfController": (0.2, measurement),
    "DFLController": (0.01, measurement),
    "WMRPlant": (0.01, plant_inputs),
}


def open_instance(fmus: dict[str, Path], name: str, instance: str = "i", unzip_dir=None) -> Slave:
    """An initialised instance: controllers with the paper's parameters, the plant with its ξ(0)."""
    slave = Slave(fmus[name], instance, unzip_dir=unzip_dir)
    try:
        if name == "WMRPlant":
            slave.initialize(values=plant_parameters(paper()))
        else:
            slave.initialize(values=controller_parameters(scenario_for(name), list(slave.variables)))
    except BaseException:
        slave.close()
        raise
    return slave


def drive(slave: Slave, name: str, k0: int, n: int) -> list[dict[str, float]]:
    """Steps k0 … k0+n−1 at t = k·h: set the inputs, record every output, doStep (must be OK)."""
    h, inputs = DRIVERS[name]
    records = []
    for k in range(k0, k0 + n):
        slave.set(inputs(k))
        records.append(slave.outputs())
        status = slave.do_step(k * h, h)
        assert status == OK, slave.messages[-3:]
    return records


# -- 1. model description ---------------------------------------------------------------------------
_N_M = {"kg": 1, "m": 1, "s": -2}


def base_units(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit written as in this project (``N.m``, ``kg.m2``, ``1/s2``…)."""
    exponents: dict[str, int] = {}
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split(".")):
            if factor == "1":
                continue
            m = re.fullmatch(r"([A-Za-z]+)(\d*)", factor)
            assert m, f"cannot read unit {unit!r}"
            power = sign * int(m.group(2) or 1)
            for base, e in ({"N": _N_M}.get(m.group(1), {m.group(1): 1})).items():
                exponents[base] = exponents.get(base, 0) + e * power
    return {k: v for k, v in exponents.items() if v}


@pytest.mark.parametrize("name", [*NAMES, "SignalSource"])
def test_fmu_validates(built_fmus, name):
    assert validate_fmu(str(built_fmus[name])) == []


def test_signal_source_declares_what_its_output_starts_from(built_fmus):
    """The disturbance source's y depends on no input (it has none) and, in initialisation mode,
    on its String parameters signals and events only."""
    md = read_model_description(str(built_fmus["SignalSource"]))
    assert [(u.variable.name, u.dependencies) for u in md.outputs] == [("y", [])]
    assert declared_initial_dependencies(md) == {"y": {"signals", "events"}}


@pytest.mark.parametrize("name", NAMES)
def test_model_description(built_fmus, name):
    path = built_fmus[name]
    md = read_model_description(str(path))
    assert md.fmiVersion == "2.0"
    assert md.version and md.generationDateAndTime
    assert md.coSimulation is not None
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    declared = {u.name: u for u in md.unitDefinitions}
    for unit in declared.values():
        base = unit.baseUnit
        got = {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")} if base else {}
        got = {k: v for k, v in got.items() if v}
        assert base is None or (base.factor, base.offset) == (1.0, 0.0), unit.name
        assert got == base_units(unit.name), unit.name
    for v in md.modelVariables:
        assert v.description, f"{v.name} has no description"
        if v.type == "Real":
            assert v.unit in declared, f"{v.name}: unit {v.unit!r} not in UnitDefinitions"
        elif v.type == "String":  # the controllers' reference definition, MH-H∞'s relaxation policy
            assert v.name in ("reference", "relaxation"), v.name
            assert (v.causality, v.variability) == ("parameter", "fixed"), v.name
        else:
            assert v.type == "Integer", v.name
            expected = "discrete" if v.causality in ("output", "input", "local") else "fixed"
            assert v.variability == expected, v.name
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert [u.variable for u in md.outputs] == outputs
    assert [u.variable for u in md.initialUnknowns] == outputs
    with zipfile.ZipFile(path) as z:
        requirements = z.read("resources/requirements.txt").decode().split()
    packages = {re.split(r"[<>=!~ ;\[]", r, maxsplit=1)[0].lower() for r in requirements}
    assert "numpy" in packages
    if name == "MHHinfController":
        assert {"clarabel", "scipy"} <= packages


def test_default_experiment_and_units(built_fmus):
    steps = {n: read_model_description(str(built_fmus[n])).defaultExperiment.stepSize for n in NAMES}
    assert float(steps["MHHinfController"]) == 0.2
    assert float(steps["WMRPlant"]) == 0.01
    units = {
        "WMRPlant": {"tau1": "N.m", "w1": "N", "w2": "N.m", "x": "m", "phi": "rad", "v": "m/s",
                     "omega": "rad/s", "m": "kg", "I": "kg.m2", "integration_step": "s"},
        "MHHinfController": {"x": "m", "omega": "rad/s", "tau1": "N.m", "tau2": "N.m", "Ts": "s",
                             "tau_max": "N.m", "v_d": "m/s"},
        "DFLController": {"tau1": "N.m", "k_a": "1/s", "k_p": "1/s2", "k_d": "1/s3"},
    }
    for name, expected in units.items():
        md = read_model_description(str(built_fmus[name]))
        got = {v.name: v.unit for v in md.modelVariables if v.name in expected}
        assert got == expected, name


@pytest.mark.parametrize("name", NAMES)
def test_declared_independent_outputs_do_not_depend_on_inputs(built_fmus, name):
    """Outputs declared with no dependency (ModelStructure) do not change with the inputs at an instant."""
    md = read_model_description(str(built_fmus[name]))
    independent = [u.variable.name for u in md.outputs if u.dependencies == []]
    dependent = [u.variable.name for u in md.outputs if u.dependencies != []]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs and dependent
    make = DRIVERS[name][1]
    with open_instance(built_fmus, name) as s:
        drive(s, name, 0, 2)
        s.set(make(2))
        before = s.outputs()
        s.set({n: v + 0.5 for n, v in make(2).items()})
        after = s.outputs()
    assert {n: after[n] for n in independent} == {n: before[n] for n in independent}
    assert any(after[n] != before[n] for n in dependent if n not in WALL_CLOCK)


def declared_initial_dependencies(md) -> dict[str, set[str] | None]:
    """{output: the knowns its InitialUnknowns entry lists} (None: every known, nothing declared)."""
    return {u.variable.name: None if u.dependencies is None else {d.name for d in u.dependencies}
            for u in md.initialUnknowns}


def initial_responses(slave: Slave, base: dict[str, float], knowns: Sequence[str]) -> dict[str, set[str]]:
    """{output: the knowns whose change, in initialisation mode, changes it} (Real knowns only)."""
    slave.fmu.setupExperiment(startTime=0.0)
    slave.fmu.enterInitializationMode()
    slave.set(base)
    before = slave.outputs()
    moved: dict[str, set[str]] = {name: set() for name in before}
    for known in knowns:
        value = base[known]  # an input 0.5 lower, a (positive) parameter 25 % and 0.3 higher
        slave.set({known: value - 0.5 if slave.variables[known].causality == "input" else value * 1.25 + 0.3})
        after = slave.outputs()
        for name in moved:
            if name not in WALL_CLOCK and not np.array_equal(after[name], before[name], equal_nan=True):
                moved[name].add(known)
        slave.set({known: value})
    slave.fmu.exitInitializationMode()
    return moved


@pytest.mark.parametrize("name", NAMES)
def test_initial_unknowns_declare_what_initialisation_depends_on(built_fmus, name):
    """Every known (input or Real parameter) whose change moves an output in initialisation mode is
    in that output's InitialUnknowns dependencies, and the robot's state depends on its ξ(0)
    alone: no torque, so a master sees no algebraic loop robot → controller → robot at start."""
    md = read_model_description(str(built_fmus[name]))
    declared = declared_initial_dependencies(md)
    reals = [v for v in md.modelVariables if v.type == "Real" and v.causality in ("input", "parameter")]
    if name == "WMRPlant":
        # both torques beyond tau_max = 4 but back within it 0.5 lower: tau_j and tau_max both tell
        base = {**plant_parameters(paper()), "tau1": 4.2, "tau2": 4.3, "w1": 3.0, "w2": -2.0}
    else:
        base = {**controller_parameters(scenario_for(name), [v.name for v in reals]), **measurement(1)}
    knowns = [v.name for v in reals if v.name in base]
    assert len(knowns) == len(reals), sorted({v.name for v in reals} - set(knowns))
    with Slave(built_fmus[name], "init") as s:
        moved = initial_responses(s, base, knowns)
    for output, moving in moved.items():
        listed = declared[output]
        assert listed is None or moving <= listed, f"{output} moved with undeclared {moving - listed}"
    if name == "WMRPlant":  # what it declares is exactly what moves it
        assert {o: declared[o] for o in moved} == moved == {
            **{s_: {f"{s_}0"} for s_ in STATE}, "tau1_applied": {"tau1", "tau_max"},
            "tau2_applied": {"tau2", "tau_max"}}
    else:
        # ξ_d(0) of the eight: x_d = 0 whatever a1; v_d needs a1, a2, a3 (the reference alone)
        assert set().union(*(moved[f"{s_}_d"] for s_ in STATE)) == moved["v_d"] == {"a1", "a2", "a3"}
        assert {"x", "y", "phi", "v", "omega"} <= moved["tau1"] and declared["tau1"] is None


@pytest.mark.parametrize("name", NAMES)
def test_initial_unknowns_and_outputs_agree_on_the_inputs(built_fmus, name):
    """One derivation: an output's InitialUnknowns dependencies hold exactly the inputs of its
    ModelStructure/Outputs dependencies, and otherwise parameters only."""
    md = read_model_description(str(built_fmus[name]))
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    parameters = {v.name for v in md.modelVariables if v.causality == "parameter"}
    initial = declared_initial_dependencies(md)
    for unknown in md.outputs:
        at_steps = inputs if unknown.dependencies is None else {d.name for d in unknown.dependencies}
        at_start = initial[unknown.variable.name]
        if at_start is None:
            assert unknown.dependencies is None, unknown.variable.name
            continue
        assert at_start & inputs == at_steps, unknown.variable.name
        assert at_start - inputs <= parameters, unknown.variable.name


def test_one_derivation_gives_both_dependency_lists():
    """cosim.fmu_build.output_dependencies: the Outputs list (inputs) and the InitialUnknowns list
    (those inputs and the declared parameters, or all of them) of each output, 1-based indices in
    ascending order; None where nothing is declared; a wrong name is a BuildError."""
    from xml.etree.ElementTree import Element

    from cosim.fmu_build import FMUS, BuildError, output_dependencies

    names = [("p", "parameter"), ("u1", "input"), ("q", "parameter"), ("u2", "input"),
             ("y_state", "output"), ("y_feed", "output"), ("y_all", "output"), ("y_inputs", "output")]
    variables = [Element("ScalarVariable", name=n, causality=c) for n, c in names]
    declared = {"y_state": ((), ("q",)), "y_feed": (("u2",), None), "y_all": (None, None),
                "y_inputs": (None, ("p",))}
    spec = FMUS["WMRPlant"]
    assert output_dependencies(variables, declared, spec) == {
        5: ([], [3]), 6: ([4], [1, 3, 4]), 7: (None, None), 8: (None, [1, 2, 4])}
    with pytest.raises(BuildError, match=r"y_feed is declared to depend on \['p'\], which are not inputs"):
        output_dependencies(variables, {"y_feed": (("p",), ())}, spec)
    with pytest.raises(BuildError, match=r"y_state is declared to depend on \['u1'\], which are not param"):
        output_dependencies(variables, {"y_state": ((), ("u1",))}, spec)


# -- 2. direct feedthrough ------------------------------------------------------------------------------
def python_outputs(controller: Controller, calls: Sequence[tuple[float, dict[str, float]]]):
    """The controller object's output at the last of ``calls`` (t, measurement)."""
    out = None
    for t, xi in calls:
        out = controller.evaluate(t, np.array([xi[s] for s in STATE]))
    assert out is not None
    return out


def check_against(slave: Slave, out) -> None:
    got = slave.outputs()
    assert got["tau1"] == out.tau[0] and got["tau2"] == out.tau[1]
    assert [got[f"{s}_d"] for s in STATE] == list(out.xi_d)
    assert got["status"] == out.status
    assert np.array_equal([got["gamma"], got["eps"], got["lyapunov_ratio"]],
                          [out.gamma, out.eps, out.lyapunov_ratio], equal_nan=True)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_direct_feedthrough(built_fmus, name):
    """Inputs set at a communication point are reflected by the outputs read next, at that instant;
    inputs set again at the same instant replace them as if the first had never been set."""
    scenario = scenario_for(name)
    h = DRIVERS[name][0]
    a, b, c, d = (measurement(k) for k in (0, 3, 5, 7))
    with open_controller(built_fmus, name, scenario) as s:
        s.set(a)
        check_against(s, python_outputs(python_controller(scenario), [(0.0, a)]))
        s.set(b)
        check_against(s, python_outputs(python_controller(scenario), [(0.0, b)]))
        assert s.do_step(0.0, h) == OK
        s.set(c)
        check_against(s, python_outputs(python_controller(scenario), [(0.0, b), (h, c)]))
        s.set(d)
        check_against(s, python_outputs(python_controller(scenario), [(0.0, b), (h, d)]))
        s.set(c)  # and back
        check_against(s, python_outputs(python_controller(scenario), [(0.0, b), (h, c)]))
        assert s.do_step(h, h) == OK
        s.set(a)
        check_against(s, python_outputs(python_controller(scenario), [(0.0, b), (h, c), (2 * h, a)]))


# -- 3. sampling instants ---------------------------------------------------------------------------------
def test_lmi_solved_at_sampling_instants_only(built_fmus, paper_run):
    """Open loop on the recorded plant states of the paper's run (first 2 s) with communication steps
    0.2, 0.1 and 0.05 s: the same solution at every instant k·0.2; in between, (16) with the newest
    measurement and the gain of the last instant."""
    scenario = paper()
    recorded = np.column_stack([paper_run.columns[f"plant.{s}"] for s in STATE])
    base = scenario.step
    Ts, tau_max = scenario.controller.config.Ts, scenario.controller.config.tau_max
    at_instants: dict[float, list[dict]] = {}
    for h in (0.2, 0.1, 0.05):
        per_instant = round(Ts / h)
        obj = python_controller(scenario)
        assert isinstance(obj, MovingHorizonHinf)
        t_fmu = 0.0  # the FMU's own clock: the sum of its steps
        rows = []
        with open_controller(built_fmus, "MHHinfController", scenario) as s:
            for n in range(round(2.0 / h) + 1):
                xi = recorded[round(n * h / base)]
                s.set(dict(zip(STATE, map(float, xi), strict=True)))
                got = s.outputs()
                k_before = obj.k
                out = obj.evaluate(t_fmu, xi)
                assert got["tau1"] == out.tau[0] and got["tau2"] == out.tau[1], (h, n)
                assert got["status"] == out.status and np.array_equal(got["gamma"], out.gamma, equal_nan=True)
                if n % per_instant == 0:
                    assert obj.k == k_before + 1 and got["solves"] >= 1, (h, n)
                    rows.append(got)
                else:
                    assert obj.k == k_before and got["solves"] == 0, (h, n)
                    assert same_instant(t_fmu, n * h)
                    xi_d, u_d = obj.reference.at(t_fmu)
                    u = np.clip(feedback(obj.K, tracking_error(xi, xi_d), u_d), -tau_max, tau_max)  # (16)
                    assert np.array_equal([got["tau1"], got["tau2"]], u), (h, n)
                    assert got["gamma"] == rows[-1]["gamma"]
                assert s.do_step(n * h, h) == OK
                t_fmu += h
        at_instants[h] = rows
    keys = ("gamma", "eps", "status", "tau1", "tau2", "lyapunov_ratio", "solves", "iterations")
    for h in (0.1, 0.05):
        assert len(at_instants[h]) == len(at_instants[0.2]) == 11
        for k, (x, y) in enumerate(zip(at_instants[0.2], at_instants[h], strict=True)):
            assert [x[key] for key in keys] == [y[key] for key in keys], (h, k)


def test_step_over_sampling_instant_discarded(built_fmus):
    with open_controller(built_fmus, "MHHinfController", paper()) as s:
        check_a_step_over_an_instant_is_discarded(s)


def check_a_step_over_an_instant_is_discarded(s: Slave) -> None:
    """On a controller instance just initialised (Ts = 0.2 s): a step over an instant is
    discarded, saying why, with the outputs unchanged; back to the state before it, shorter
    steps go on (tests/test_native_fmus.py runs the same on the native FMU)."""
    s.set(measurement(0))
    tau = s.get_many(["tau1", "tau2"])
    state = s.fmu.getFMUstate()
    try:
        assert s.do_step(0.0, 0.3) == DISCARD
        assert any("sampling instant" in m for m in s.logged(DISCARD))
        assert s.get_many(["tau1", "tau2"]) == tau
        s.fmu.setFMUstate(state)  # as FMI 2.0 has it: back to before the step, then a shorter one
        assert s.do_step(0.0, 0.2) == OK
        assert s.do_step(0.2, 0.15) == OK
    finally:
        s.fmu.freeFMUstate(state)
    state = s.fmu.getFMUstate()
    try:
        assert s.do_step(0.35, 0.1) == DISCARD  # would pass over 0.4
        s.fmu.setFMUstate(state)
        assert s.do_step(0.35, 0.05) == OK
    finally:
        s.fmu.freeFMUstate(state)
    assert all(math.isfinite(v) for v in tau)


def test_controller_starts_at_a_start_time_other_than_zero(built_fmus):
    with Slave(built_fmus["MHHinfController"], "late") as s:
        s.initialize(start_time=10.0)  # 10 s = 50 Ts, a sampling instant
        s.set(measurement(0))
        solves = s.get("solves")
        assert s.do_step(10.0, 0.2) == OK, s.messages
        assert not s.logged(ERROR)
        assert solves >= 1


# -- 4. FMU state -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_fmu_state_get_set_and_serialize(built_fmus, name):
    with open_instance(built_fmus, name, "a") as s, open_instance(built_fmus, name, "b") as other:
        fmu = s.fmu
        drive(s, name, 0, 3)
        state = fmu.getFMUstate()
        try:
            first = drive(s, name, 3, 5)
            fmu.setFMUstate(state)
            again = drive(s, name, 3, 5)
            serialized = fmu.serializeFMUstate(state)
        finally:
            fmu.freeFMUstate(state)
        assert all(same(x, y) for x, y in zip(first, again, strict=True))
        restored = fmu.deSerializeFMUstate(serialized)
        try:
            fmu.setFMUstate(restored)
            third = drive(s, name, 3, 5)
        finally:
            fmu.freeFMUstate(restored)
        assert all(same(x, y) for x, y in zip(first, third, strict=True))
        # and in another instance of the FMU
        into = other.fmu.deSerializeFMUstate(serialized)
        try:
            other.fmu.setFMUstate(into)
            fourth = drive(other, name, 3, 5)
        finally:
            other.fmu.freeFMUstate(into)
        assert all(same(x, y) for x, y in zip(first, fourth, strict=True))


# -- 5. life cycle -----------------------------------------------------------------------------------------
BEFORE_RESET = {  # parameters changed and a fault raised before fmi2Reset: the reset forgets them
    "MHHinfController": {"r_c": 2.0, "q1": 3.0},
    "DFLController": {"k_p": 10.0},
    "WMRPlant": {"m": 90.0, "x0": 1.0},
}


@pytest.mark.parametrize("name", NAMES)
def test_reset_equals_fresh_instance(built_fmus, name):
    with Slave(built_fmus[name], "r") as s:
        s.initialize(values=BEFORE_RESET[name])
        drive(s, name, 0, 3)
        s.set({next(v.name for v in s.md.modelVariables if v.causality == "input"): math.nan})
        assert s.step(DRIVERS[name][0]) == DISCARD
        assert s.reset() == OK
        if name == "WMRPlant":
            s.initialize(values=plant_parameters(paper()))
        else:
            s.initialize(values=controller_parameters(scenario_for(name), list(s.variables)))
        after_reset = drive(s, name, 0, 4)
    with open_instance(built_fmus, name, "fresh") as f:
        fresh = drive(f, name, 0, 4)
    assert all(same(x, y) for x, y in zip(after_reset, fresh, strict=True))


def test_two_controller_instances_are_independent(built_fmus):
    scenario = paper()
    seq_a = [measurement(k) for k in range(6)]
    seq_b = [measurement(10 + 2 * k) for k in range(6)]

    def solo(seq):
        with open_controller(built_fmus, "MHHinfController", scenario, "solo") as s:
            out = []
            for k, xi in enumerate(seq):
                s.set(xi)
                out.append(s.outputs())
                assert s.do_step(0.2 * k, 0.2) == OK
            return out

    with (
        open_controller(built_fmus, "MHHinfController", scenario, "a") as a,
        open_controller(built_fmus, "MHHinfController", scenario, "b") as b,
    ):
        got_a, got_b = [], []
        for k in range(6):
            a.set(seq_a[k])
            b.set(seq_b[k])
            got_b.append(b.outputs())
            got_a.append(a.outputs())
            assert a.do_step(0.2 * k, 0.2) == OK
            assert b.do_step(0.2 * k, 0.2) == OK
    assert all(same(x, y) for x, y in zip(got_a, solo(seq_a), strict=True))
    assert all(same(x, y) for x, y in zip(got_b, solo(seq_b), strict=True))
    assert not same(got_a[-1], got_b[-1])


@pytest.mark.parametrize("name", NAMES)
def test_free_and_instantiate_again(built_fmus, name):
    runs = []
    for i in range(5):
        with open_instance(built_fmus, name, f"again{i}") as s:
            runs.append(drive(s, name, 0, 2))
    assert all(same(x, y) for run in runs[1:] for x, y in zip(runs[0], run, strict=True))


_SUBPROCESS = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    from fmpy import extract
    from tests.fmu_support import Slave
    scratch, paths = Path(sys.argv[1]), sys.argv[2:]
    folders = {p: extract(p, scratch / Path(p).stem) for p in paths}
    for i in range(20):
        p = paths[i % len(paths)]
        with Slave(p, f"i{i}", unzip_dir=folders[p]) as s:
            s.initialize()
            s.set({v.name: 0.1 for v in s.md.modelVariables if v.causality == "input"})
            s.outputs()
            assert s.do_step(0.0, 0.01) == 0, s.messages
    print("done", flush=True)
    # Ends without interpreter finalisation: pythonfmu 0.7's library destructors run after it and
    # abort about 1 % of such processes (README, "Known problems"); wmr-cosim ends the same way.
    import os
    os._exit(0)
    """
)


def test_instantiate_and_free_20_times_in_a_subprocess(built_fmus, tmp_path):
    paths = [str(built_fmus[n]) for n in NAMES]
    proc = subprocess.run(
        [sys.executable, "-c", _SUBPROCESS, str(tmp_path), *paths],
        cwd=ROOT, capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    where = "after every instance was freed" if "done" in proc.stdout else "while running"
    assert proc.returncode == 0, f"return code {proc.returncode} {where}: {proc.stderr[-2000:]}"
    assert proc.stdout.strip() == "done"


_TWO_SIMULATIONS = textwrap.dedent(
    """
    import sys
    from fmpy import simulate_fmu
    simulate_fmu(sys.argv[1], stop_time=0.4)   # extracts into a temporary folder, removed at the end
    print("first done", flush=True)
    simulate_fmu(sys.argv[2], stop_time=0.05)
    print("second done", flush=True)
    """
)


def test_fmus_do_not_depend_on_each_others_resources(built_fmus):
    first, second = (str(built_fmus[n]) for n in ("MHHinfController", "WMRPlant"))
    proc = subprocess.run(
        [sys.executable, "-c", _TWO_SIMULATIONS, first, second],
        cwd="/", capture_output=True, text=True, timeout=120,
    )
    if "first done" not in proc.stdout:  # not the failure this test is about: a real failure
        pytest.fail(f"the first simulation failed: {proc.stderr[-2000:]}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["first", "done", "second", "done"]


# -- 6. bad input ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "variable", "value"),
    [
        ("MHHinfController", "x", math.nan),
        ("MHHinfController", "omega", math.inf),
        ("DFLController", "v", -math.inf),
        ("WMRPlant", "tau1", math.inf),
        ("WMRPlant", "w2", math.nan),
    ],
)
def test_nonfinite_input_refused(built_fmus, name, variable, value):
    h, inputs = DRIVERS[name]
    with open_instance(built_fmus, name) as s:
        drive(s, name, 0, 2)
        s.set(inputs(2))
        before = s.outputs()
        n_logged = len(s.messages)
        s.set({variable: value})
        errors = [m for st, m in s.messages[n_logged:] if st == ERROR]
        assert errors and all(names_variable(m, variable) for m in errors), s.messages[n_logged:]
        after = s.outputs()
        assert same(after, before)
        assert all(math.isfinite(v) for k, v in after.items() if k not in ("gamma", "lyapunov_ratio"))
        n_logged = len(s.messages)
        assert s.do_step(2 * h, h) == DISCARD
        assert any(names_variable(m, variable) for st, m in s.messages[n_logged:] if st >= DISCARD)
        assert same(s.outputs(), before)


def test_messages_reach_the_instance_that_logged_them(built_fmus):
    with open_instance(built_fmus, "WMRPlant", "a") as a, open_instance(built_fmus, "WMRPlant", "b") as b:
        a.set(tau1=math.inf)
        b.set(w1=math.nan)
        assert len(a.logged(ERROR)) == 1 and names_variable(a.logged(ERROR)[0], "tau1")
        assert len(b.logged(ERROR)) == 1 and names_variable(b.logged(ERROR)[0], "w1")
        assert b.step(0.01) == a.step(0.01) == DISCARD
        assert not any(names_variable(m, "w1") for m in a.logged())
        assert not any(names_variable(m, "tau1") for m in b.logged())


@pytest.mark.parametrize(
    ("name", "variable", "value"),
    [
        ("WMRPlant", "m", -1.0),
        ("WMRPlant", "m", 0.0),
        ("WMRPlant", "integration_step", 0.0),
        ("WMRPlant", "x0", math.nan),
        ("MHHinfController", "r_c", 0.0),
        ("MHHinfController", "Ts", 0.0),
        ("MHHinfController", "tau_max", -4.0),
        ("DFLController", "k_p", -6.0),
    ],
)
def test_bad_parameter_refused(built_fmus, name, variable, value):
    with Slave(built_fmus[name], "bad") as s:
        start = float(s.variables[variable].start)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set({variable: value})
        s.fmu.exitInitializationMode()
        errors = [m for st, m in s.messages if st == ERROR]
        assert errors and names_variable(errors[0], variable), s.messages
        assert s.get(variable) == start  # not taken
        s.set(DRIVERS[name][1](0))
        outputs = s.outputs()
        assert all(math.isfinite(v) for k, v in outputs.items() if k not in ("gamma", "lyapunov_ratio"))
        assert s.do_step(0.0, DRIVERS[name][0]) == DISCARD
        assert any(names_variable(m, variable) for st, m in s.messages if st == DISCARD)


# fixed parameters only: the robot's m, I and tau_max are tunable
@pytest.mark.parametrize(("name", "variable"), [("WMRPlant", "b"), ("MHHinfController", "r_c")])
def test_parameter_change_after_initialisation_refused(built_fmus, name, variable):
    with open_instance(built_fmus, name) as s:
        drive(s, name, 0, 1)
        start = s.get(variable)
        s.set({variable: 2.0 * start})
        assert any(names_variable(m, variable) for st, m in s.messages if st == ERROR)
        assert s.get(variable) == start
        assert s.step(DRIVERS[name][0]) == DISCARD


# -- 7. closed loop through the FMUs ------------------------------------------------------------------------
def fmu_loop(fmus: dict[str, Path], scenario: Scenario) -> dict[str, np.ndarray]:
    """The scenario's loop through the plant and controller FMUs, as the Python engine runs it:
    at t_n = n·h the plant's state → the controller (at its communication points) → the plant."""
    h = scenario.step
    n_steps = round(scenario.stop_time / h)
    every = round(scenario.controller.step / h)
    name = "DFLController" if scenario.controller.kind == "dfl" else "MHHinfController"
    rows = []
    with Slave(fmus["WMRPlant"], "plant") as plant, Slave(fmus[name], "controller") as ctrl:
        plant.initialize(values=plant_parameters(scenario))
        ctrl.initialize(values=controller_parameters(scenario, list(ctrl.variables)))
        tau = [math.nan, math.nan]
        for n in range(n_steps + 1):
            t = n * h
            xi = plant.get_many(STATE)
            w = scenario.disturbance(t)
            if n % every == 0:
                ctrl.set(dict(zip(STATE, xi, strict=True)))
                tau = ctrl.get_many(["tau1", "tau2"])
                if n < n_steps:
                    assert ctrl.do_step(t, every * h) == OK, ctrl.messages[-3:]
            plant.set(tau1=tau[0], tau2=tau[1], w1=float(w[0]), w2=float(w[1]))
            rows.append([*xi, *tau])
            if n < n_steps:
                assert plant.do_step(t, h) == OK, plant.messages[-3:]
    table = np.array(rows)
    return {"state": table[:, :5], "tau": table[:, 5:]}


def engine_columns(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {
        "state": np.column_stack([columns[f"plant.{s}"] for s in STATE]),
        "tau": np.column_stack([columns["controller.tau1"], columns["controller.tau2"]]),
    }


def test_closed_loop_paper_matches_python_engine_bitwise(built_fmus, paper_run):
    got = fmu_loop(built_fmus, paper_run.scenario)
    expected = engine_columns(paper_run.columns)
    assert got["state"].shape == expected["state"].shape == (5001, 5)
    assert np.array_equal(got["state"], expected["state"])
    assert np.array_equal(got["tau"], expected["tau"])
    assert np.all(np.abs(got["tau"]) <= paper_run.scenario.controller.config.tau_max)


#: Tolerance of the DFL loop against the engine over 10 s, relative to each column's largest magnitude
#: (measured: 1.0e-13 in the state, 5.0e-14 in the torque). The FMU's clock is the sum of its steps,
#: the engine's n·h, and η is integrated over differences of these times; on the FMU's clock the
#: same objects give the FMU's results bitwise.
DFL_RTOL = 2e-13


def test_closed_loop_dfl_matches_python_engine(built_fmus):
    scenario = dataclasses.replace(paper_dfl(), stop_time=10.0)
    recorder = ColumnRecorder()
    run_python(scenario, observers=(recorder,))
    expected = engine_columns(recorder.columns())
    got = fmu_loop(built_fmus, scenario)
    assert got["state"].shape == (1001, 5)
    for key in ("state", "tau"):
        scale = np.abs(expected[key]).max(axis=0)
        assert np.all(np.abs(got[key] - expected[key]) <= DFL_RTOL * scale), key
    # the engine's loop with the FMU's clock: bitwise
    objects = build_objects(scenario)
    h, clock, rows = scenario.step, 0.0, []
    for n in range(1001):
        xi = objects.robot.xi.copy()
        out = objects.controller.evaluate(clock, xi)
        objects.robot.set_inputs(out.tau, scenario.disturbance(n * h))
        rows.append([*xi, *out.tau])
        if n < 1000:
            objects.robot.do_step(h)
            clock += h
    table = np.array(rows)
    assert np.array_equal(got["state"], table[:, :5])
    assert np.array_equal(got["tau"], table[:, 5:])
