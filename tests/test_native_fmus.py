"""The native FMUs (fmus/native: C99, libc and libm only) through fmpy, in a C host with an empty
environment, and under AddressSanitizer, UBSan and valgrind.

* packaging: fmpy validation, the .so needs libc and libm only and exports the FMI 2.0
  co-simulation functions, sources/ compiles on its own, the win64 DLL's exports;
* the variables are the pythonfmu twin's, attribute for attribute;
* the robot equals plant_models.robot.Robot bitwise over the paper's 50 s with the paper's
  torques and disturbances;
* FMI behaviour: calls out of order, NaN and bad parameters refused (fmi2Error, a log naming the
  variable), a step over a sampling instant discarded, the state round trip (get/set, serialised,
  into another instance), reset, two instances independent, the lazy evaluation with roll-back,
  one LMI per sampling instant whatever the step;
* 1000 instantiate/free cycles with every error path, without a leak or an error under ASan and
  UBSan (compiled from the FMU's sources/) and under valgrind (the shipped .so).

The controller FMU is built with the controller core of fmus/native/controller/ (mhhinf.c); where
it is absent, with the stand-in of tests/native/stub_core/ (the adapter's behaviour is tested
either way; the core's equality with the Python controller is tests/test_native_core.py's).
"""
# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from fmus.native import build as native
from plant_models.robot import Robot
from tests.c_host_support import compile_host, host_arguments, host_rows
from tests.fmu_support import DISCARD, ERROR, OK, STATE, Slave, built_fmus, extracted  # noqa: F401
from tests.test_fmus import (
    DRIVERS,
    check_a_step_over_an_instant_is_discarded,
    controller_parameters,
    measurement,
    names_variable,
    paper,
    plant_parameters,
    same,
)

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
STUB_CORE = HERE / "native" / "stub_core"
CYCLES = HERE / "native" / "fmi2_cycles.c"
COMPILER = shutil.which("cc") or shutil.which("gcc")
PLANT, CONTROLLER, SAMPLED = "WMRPlantNative", "MHHinfControllerNative", "SampledSignalNative"
TWIN = {PLANT: "WMRPlant", CONTROLLER: "MHHinfController", SAMPLED: "SampledSignal"}
#: The real core when its source is there, else the tests' stand-in (WMR_NATIVE_STUB=1: the stand-in).
CORE = native.CORE if (native.CORE / "mhhinf.c").exists() and not os.environ.get("WMR_NATIVE_STUB") \
    else STUB_CORE

# slow: every test here needs the native FMUs, built by a C compiler (about 10 s)
pytestmark = [pytest.mark.skipif(COMPILER is None, reason="no C compiler (cc) here"), pytest.mark.slow]


@pytest.fixture(scope="session")
def native_fmus(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The native FMUs, built once per session from the session's twins: {name: path}."""
    out = tmp_path_factory.mktemp("native_fmus")
    return {name: native.build_native(native.NATIVE[name], built_fmus[TWIN[name]], out,
                                      core=CORE if name == CONTROLLER else None, log=lambda _m: None)
            for name in (PLANT, CONTROLLER, SAMPLED)}


def status_of(call, *args) -> int:
    """The fmi2Status of an fmpy call (fmpy raises on Discard and worse)."""
    try:
        call(*args)
    except FMICallException as exc:
        return int(exc.status)
    return OK


def initialize(slave: Slave, values: dict, start_time: float = 0.0) -> None:
    """Slave.initialize with String values too (set with fmi2SetString)."""
    texts = {k: v for k, v in values.items() if isinstance(v, str)}
    assert slave.fmu is not None
    slave.fmu.setupExperiment(startTime=start_time)
    slave.fmu.enterInitializationMode()
    slave.set({k: v for k, v in values.items() if k not in texts})
    if texts:
        slave.fmu.setString([slave.variables[k].valueReference for k in texts], list(texts.values()))
    slave.fmu.exitInitializationMode()
    slave.time = start_time


def open_native(fmus: dict[str, Path], name: str, instance: str = "n") -> Slave:
    """An initialised instance with the paper's parameters (the robot at its ξ(0))."""
    slave = Slave(fmus[name], instance)
    try:
        if name == PLANT:
            slave.initialize(values=plant_parameters(paper()))
        else:
            initialize(slave, controller_parameters(paper(), list(slave.variables)))
    except BaseException:
        slave.close()
        raise
    return slave


def drive(slave: Slave, name: str, k0: int, n: int) -> list[dict[str, float]]:
    """Steps k0 … k0+n−1 as tests.test_fmus.drive, with the twin's driver."""
    h, inputs = DRIVERS[TWIN[name]]
    records = []
    for k in range(k0, k0 + n):
        slave.set(inputs(k))
        records.append(slave.outputs())
        assert slave.do_step(k * h, h) == OK, slave.messages[-3:]
    return records


# -- packaging -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_native_fmu_validates_and_needs_only_libc_and_libm(native_fmus, name):
    path = native_fmus[name]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.coSimulation.modelIdentifier == name and not md.coSimulation.needsExecutionTool
    unzipped = extracted(path)
    so = unzipped / "binaries" / "linux64" / f"{name}.so"
    dynamic = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = re.findall(r"\(NEEDED\).*\[(.+)\]", dynamic)
    assert set(needed) <= {"libc.so.6", "libm.so.6"} and "libc.so.6" in needed, needed
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True, check=True).stdout
    assert "python" not in ldd.lower(), ldd
    exported = set(re.findall(r"\sT\s+(\w+)", subprocess.run(["nm", "-D", "--defined-only", str(so)],
                                                             capture_output=True, text=True).stdout))
    assert exported == set(native.FMI2_FUNCTIONS), exported ^ set(native.FMI2_FUNCTIONS)
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    listed = re.findall(r'<File name="([^"]+)"', (unzipped / "modelDescription.xml").read_text())
    assert listed and all(f"sources/{f}" in names for f in listed)
    if shutil.which(native.MINGW):
        assert f"binaries/win64/{name}.dll" in names


@pytest.mark.slow
@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_sources_compile_on_their_own_warning_free(native_fmus, name, tmp_path):
    """sources/ as another tool would compile it: `cc -shared sources/<SourceFiles> -lm`, with
    -Wall -Wextra -pedantic -Werror for the FMI layer and the model (the core's own warnings are
    its own tests' business)."""
    unzipped = extracted(native_fmus[name])
    listed = re.findall(r'<File name="([^"]+)"', (unzipped / "modelDescription.xml").read_text())
    ours = [f for f in listed if f in ("cosim.c", "plant.c", "controller_fmu.c")]
    for strict in ours:
        subprocess.run([COMPILER, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-fPIC",
                        "-c", str(unzipped / "sources" / strict), "-o", str(tmp_path / "x.o")], check=True)
    subprocess.run([COMPILER, "-std=c99", "-O2", "-fPIC", "-shared", "-o", str(tmp_path / "m.so"),
                    *(str(unzipped / "sources" / f) for f in listed), "-lm"], check=True)


@pytest.mark.skipif(shutil.which(native.MINGW) is None, reason="no mingw-w64 cross compiler")
def test_win64_dll_exports_the_fmi_functions(native_fmus):
    for name in (PLANT, CONTROLLER):
        dll = extracted(native_fmus[name]) / "binaries" / "win64" / f"{name}.dll"
        dump = subprocess.run([native.MINGW_OBJDUMP, "-p", str(dll)], capture_output=True, text=True,
                              check=True).stdout
        assert "pei-x86-64" in dump
        assert all(re.search(rf"\]\s+{f}\b", dump) for f in native.FMI2_FUNCTIONS), name
        assert {d.lower() for d in re.findall(r"DLL Name: (\S+)", dump)} <= native.ALLOWED_DLLS


def _variables(md: ET.Element) -> list[tuple]:
    return [(sv.attrib, [(c.tag, c.attrib) for c in sv]) for sv in md.iter("ScalarVariable")]


@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_the_variables_are_the_twins(native_fmus, built_fmus, name):
    def root(path: Path) -> ET.Element:
        with zipfile.ZipFile(path) as z:
            return ET.fromstring(z.read("modelDescription.xml"))

    ours, twin = root(native_fmus[name]), root(built_fmus[TWIN[name]])
    assert _variables(ours) == _variables(twin)
    for tag in ("ModelStructure", "UnitDefinitions", "DefaultExperiment", "LogCategories"):
        assert ET.tostring(ours.find(tag)) == ET.tostring(twin.find(tag)), tag
    assert len(_variables(ours)) >= 22


@pytest.mark.slow
def test_build_fmu_builds_a_native_fmu_and_its_twin(tmp_path):
    """`python build_fmu.py WMRPlantNative`: the twin is built first, the native FMU from it; a
    second call finds both up to date."""
    import build_fmu

    lines: list[str] = []
    paths = build_fmu.build(["WMRPlantNative"], tmp_path, log=lines.append)
    assert [p.name for p in paths] == ["WMRPlantNative.fmu"] and (tmp_path / "WMRPlant.fmu").exists()
    assert validate_fmu(str(paths[0])) == []
    lines.clear()
    build_fmu.build(["WMRPlantNative"], tmp_path, log=lines.append)
    built = [line for line in lines if line.startswith(("WMRPlant:", "WMRPlantNative:"))]
    assert len(built) == 2 and all("up to date" in line for line in built), lines


# -- the robot -------------------------------------------------------------------------------------
def test_robot_equals_the_python_robot_bitwise_over_the_paper_run(native_fmus, paper_run):
    """The paper's 50 s with the torques and disturbances of the paper's run: the native robot's
    outputs equal plant_models.robot.Robot's, and the run's recorded states, to the bit."""
    cols = paper_run.columns
    params = plant_parameters(paper())
    robot = Robot(paper().plant.robot, [params[f"{s}0"] for s in STATE], params["integration_step"])
    h = paper().step
    names = [*STATE, "tau1_applied", "tau2_applied"]
    worst = 0.0
    with open_native(native_fmus, PLANT) as s:
        for n in range(len(cols["time"])):
            inputs = {k: float(cols[f"plant.{k}"][n]) for k in ("tau1", "tau2", "w1", "w2")}
            s.set(inputs)
            robot.set_inputs((inputs["tau1"], inputs["tau2"]), (inputs["w1"], inputs["w2"]))
            got = np.array(s.get_many(names))
            want = np.array([*robot.xi, *robot.tau_applied])
            recorded = np.array([cols[f"plant.{k}"][n] for k in names])
            worst = max(worst, float(np.max(np.abs(got - want))))
            assert np.array_equal(got, want) and np.array_equal(got, recorded), (n, got - want)
            assert s.do_step(n * h, h) == OK
            robot.do_step(h)
    assert worst == 0.0
    assert np.max(np.abs(cols["plant.tau1_applied"])) == paper().plant.robot.tau_max  # saturation was hit


def test_robot_tunable_parameters_apply_from_the_next_step(native_fmus):
    with open_native(native_fmus, PLANT) as s:
        s.set(tau1=3.5, tau2=3.0, w1=0.0, w2=0.0)
        assert s.get("tau1_applied") == 3.5
        s.set(tau_max=2.0)  # tunable: a weak motor
        assert s.get("tau1_applied") == 2.0 and s.get("tau2_applied") == 2.0
        assert status_of(s.fmu.setReal, [s.variables["b"].valueReference], [0.1]) == ERROR  # fixed
        assert any(names_variable(m, "b") for m in s.logged(ERROR))
        assert s.get("b") == paper().plant.robot.b


# -- FMI behaviour -----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_calls_out_of_order_are_refused_and_reset_recovers(native_fmus, name):
    h, inputs = DRIVERS[TWIN[name]]
    with Slave(native_fmus[name], "order") as s:
        assert s.do_step(0.0, h) == ERROR
        assert any("before initialisation" in m for m in s.logged(ERROR))
        assert status_of(s.fmu.exitInitializationMode) == ERROR
        assert status_of(s.fmu.terminate) == ERROR
    with open_native(native_fmus, name) as s:
        fresh = drive(s, name, 0, 2)
        assert status_of(s.fmu.enterInitializationMode) == ERROR
        assert any("fmi2EnterInitializationMode" in m for m in s.logged(ERROR))
        assert status_of(s.fmu.setupExperiment, None, 0.0) == ERROR
        s.set(inputs(2))
        assert s.do_step(2 * h, h) == DISCARD  # until reset, saying why
        assert any("fmi2EnterInitializationMode" in m for m in s.logged(DISCARD))
        assert s.reset() == OK
        initialize(s, plant_parameters(paper()) if name == PLANT else
                   controller_parameters(paper(), list(s.variables)))
        assert all(same(a, b) for a, b in zip(drive(s, name, 0, 2), fresh, strict=True))
        assert status_of(s.fmu.terminate) == OK
        assert s.do_step(2 * h, h) == ERROR
        assert any("after fmi2Terminate" in m for m in s.logged(ERROR))
        assert status_of(s.fmu.setReal, [s.variables[next(iter(inputs(0)))].valueReference], [1.0]) == ERROR
        assert s.reset() == OK


@pytest.mark.parametrize(
    ("name", "variable", "value"),
    [(CONTROLLER, "x", math.nan), (CONTROLLER, "omega", math.inf), (PLANT, "tau1", math.inf),
     (PLANT, "w2", -math.inf)],
)
def test_nonfinite_input_refused(native_fmus, name, variable, value):
    h, inputs = DRIVERS[TWIN[name]]
    with open_native(native_fmus, name) as s:
        drive(s, name, 0, 2)
        s.set(inputs(2))
        before = s.outputs()
        n = len(s.messages)
        assert status_of(s.fmu.setReal, [s.variables[variable].valueReference], [value]) == ERROR
        errors = [m for st, m in s.messages[n:] if st == ERROR]
        assert errors and all(names_variable(m, variable) for m in errors), s.messages[n:]
        assert s.get(variable) == inputs(2)[variable]  # not taken
        assert same(s.outputs(), before)
        n = len(s.messages)
        assert s.do_step(2 * h, h) == DISCARD
        assert any(names_variable(m, variable) for st, m in s.messages[n:] if st == DISCARD)


@pytest.mark.parametrize(
    ("name", "variable", "value"),
    [(PLANT, "m", -1.0), (PLANT, "integration_step", 0.0), (PLANT, "x0", math.nan),
     (CONTROLLER, "r_c", 0.0), (CONTROLLER, "Ts", 0.0), (CONTROLLER, "tau_max", -4.0),
     (CONTROLLER, "c3", -0.5), (CONTROLLER, "umax_grid", 1)],
)
def test_bad_parameter_refused(native_fmus, name, variable, value):
    with Slave(native_fmus[name], "bad") as s:
        var = s.variables[variable]
        start = float(var.start)
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        setter = s.fmu.setInteger if var.type == "Integer" else s.fmu.setReal
        given = int(value) if var.type == "Integer" else value
        assert status_of(setter, [var.valueReference], [given]) == ERROR
        s.fmu.exitInitializationMode()
        errors = s.logged(ERROR)
        assert errors and names_variable(errors[0], variable), s.messages
        assert s.get(variable) == start
        s.set(DRIVERS[TWIN[name]][1](0))
        outputs = s.outputs()
        assert all(math.isfinite(v) for k, v in outputs.items() if k not in ("gamma", "lyapunov_ratio"))
        assert s.do_step(0.0, DRIVERS[TWIN[name]][0]) == DISCARD
        assert any(names_variable(m, variable) for m in s.logged(DISCARD))


def test_a_reference_that_is_not_one_is_refused(native_fmus):
    with Slave(native_fmus[CONTROLLER], "ref") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        vr = s.variables["reference"].valueReference
        assert status_of(s.fmu.setString, [vr], ["this is no reference"]) == ERROR
        assert any(names_variable(m, "reference") for m in s.logged(ERROR))
        assert s.fmu.getString([vr]) == [b""] or s.fmu.getString([vr]) == [""]


def test_parameters_map_onto_mh_config_by_name(tmp_path):
    """fmu_config_map.h: by name, c1 … c5 onto c[5]; a parameter the core has no field for is kept
    at its start value only; a field of another type fails the build."""
    header = tmp_path / "mhhinf.h"
    header.write_text("typedef struct {\n  double m, c[2]; /* kg */\n  int grid;\n  const char *reference;\n"
                      "} mh_config;\n")

    def var(name: str, kind: str = "Real") -> native.Variable:
        return native.Variable(name, 0, kind, "parameter", "fixed", "1")

    params = [var("m"), var("c1"), var("c2"), var("grid", "Integer"), var("reference", "String"), var("new")]
    text, unmapped = native.config_map_header(params, header)
    assert "offsetof(mh_config, c) + 1 * sizeof(double)" in text and unmapped == ["new"]
    assert "{FMU_VR_new, 0, FMU_MAP_START_ONLY}" in text
    assert "{FMU_VR_grid, offsetof(mh_config, grid), FMU_MAP_INT}" in text
    with pytest.raises(native.NativeBuildError, match="grid"):
        native.config_map_header([var("grid")], header)  # a Real onto an int field


def test_the_core_takes_every_parameter_of_its_twin(native_fmus):
    """No parameter of MHHinfController is mapped "start value only": the native FMU takes every
    value its twin takes (relaxation, eps_step, ladder_steps included), and sample_hold is the
    adapter's own. (The start-only mapping itself: the test above.)"""
    unzipped = extracted(native_fmus[CONTROLLER])
    generated = (unzipped / "sources" / "fmu_config_map.h").read_text()
    assert re.findall(r"FMU_VR_(\w+), 0, FMU_MAP_START_ONLY", generated) == []
    assert re.findall(r"FMU_VR_(\w+), 0, FMU_MAP_ADAPTER", generated) == ["sample_hold"]
    with Slave(native_fmus[CONTROLLER], "every") as s:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        relaxation = s.variables["relaxation"].valueReference
        assert status_of(s.fmu.setString, [relaxation], ["ladder"]) == OK
        assert status_of(s.fmu.setString, [relaxation], ["steepest"]) == ERROR
        assert any(names_variable(m, "relaxation") for m in s.logged(ERROR))


def test_wrong_guid_and_garbled_states_are_refused(native_fmus):
    path = native_fmus[PLANT]
    md = read_model_description(str(path))
    other = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=str(extracted(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="wrong")
    with pytest.raises(Exception, match="nstantiate"):
        other.instantiate()
    other.freeLibrary()
    with open_native(native_fmus, PLANT) as s:
        drive(s, PLANT, 0, 2)
        state = s.fmu.getFMUstate()
        blob = bytes(s.fmu.serializeFMUstate(state))
        s.fmu.freeFMUstate(state)
        for bad in (blob[: len(blob) // 2], blob + b"\0", b"WMRFMUS1" + b"\0" * 64, bytes(len(blob))):
            with pytest.raises(FMICallException):
                s.fmu.deSerializeFMUstate(bad)
        assert drive(s, PLANT, 2, 1)  # the instance is unharmed


def test_a_step_over_a_sampling_instant_is_discarded(native_fmus):
    with open_native(native_fmus, CONTROLLER) as s:
        check_a_step_over_an_instant_is_discarded(s)


@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_fmu_state_get_set_and_serialize(native_fmus, name):
    with open_native(native_fmus, name, "a") as s, open_native(native_fmus, name, "b") as other:
        drive(s, name, 0, 3)
        state = s.fmu.getFMUstate()
        try:
            first = drive(s, name, 3, 5)
            s.fmu.setFMUstate(state)
            again = drive(s, name, 3, 5)
            serialized = s.fmu.serializeFMUstate(state)
        finally:
            s.fmu.freeFMUstate(state)
        assert all(same(x, y) for x, y in zip(first, again, strict=True))
        restored = s.fmu.deSerializeFMUstate(serialized)
        try:
            s.fmu.setFMUstate(restored)
            assert all(same(x, y) for x, y in zip(first, drive(s, name, 3, 5), strict=True))
        finally:
            s.fmu.freeFMUstate(restored)
        into = other.fmu.deSerializeFMUstate(serialized)
        try:
            other.fmu.setFMUstate(into)
            assert all(same(x, y) for x, y in zip(first, drive(other, name, 3, 5), strict=True))
        finally:
            other.fmu.freeFMUstate(into)


def test_the_state_holds_the_fault_and_the_parameters(native_fmus):
    with open_native(native_fmus, CONTROLLER) as s:
        drive(s, CONTROLLER, 0, 1)
        good = s.fmu.getFMUstate()
        assert status_of(s.fmu.setReal, [s.variables["x"].valueReference], [math.nan]) == ERROR
        faulty = s.fmu.getFMUstate()
        s.fmu.setFMUstate(good)
        assert s.do_step(0.2, 0.2) == OK
        s.fmu.setFMUstate(faulty)
        assert s.do_step(0.2, 0.2) == DISCARD
        s.fmu.freeFMUstate(good)
        s.fmu.freeFMUstate(faulty)
    with Slave(native_fmus[CONTROLLER], "p") as s:  # a state with other parameters, into an instance
        initialize(s, {**controller_parameters(paper(), list(s.variables)), "r_c": 2.0})
        drive(s, CONTROLLER, 0, 2)
        state = s.fmu.getFMUstate()
        blob = s.fmu.serializeFMUstate(state)
        s.fmu.freeFMUstate(state)
        expected = drive(s, CONTROLLER, 2, 2)
    with open_native(native_fmus, CONTROLLER, "q") as q:
        into = q.fmu.deSerializeFMUstate(blob)
        q.fmu.setFMUstate(into)
        q.fmu.freeFMUstate(into)
        assert q.get("r_c") == 2.0
        assert all(same(x, y) for x, y in zip(expected, drive(q, CONTROLLER, 2, 2), strict=True))


@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_reset_equals_fresh_instance(native_fmus, name):
    changed = {"r_c": 2.0, "q1": 3.0} if name == CONTROLLER else {"m": 90.0, "x0": 1.0}
    with Slave(native_fmus[name], "r") as s:
        s.initialize(values=changed)
        drive(s, name, 0, 3)
        assert status_of(s.fmu.setReal, [s.variables[next(iter(DRIVERS[TWIN[name]][1](0)))].valueReference],
                         [math.nan]) == ERROR
        assert s.reset() == OK
        assert all(s.get(k) == float(s.variables[k].start) for k in changed)  # the start values again
        initialize(s, plant_parameters(paper()) if name == PLANT else
                   controller_parameters(paper(), list(s.variables)))
        after_reset = drive(s, name, 0, 4)
    with open_native(native_fmus, name, "fresh") as f:
        fresh = drive(f, name, 0, 4)
    assert all(same(x, y) for x, y in zip(after_reset, fresh, strict=True))


def test_two_controller_instances_are_independent(native_fmus):
    seq_a = [measurement(k) for k in range(6)]
    seq_b = [measurement(10 + 2 * k) for k in range(6)]

    def solo(seq):
        with open_native(native_fmus, CONTROLLER, "solo") as s:
            out = []
            for k, xi in enumerate(seq):
                s.set(xi)
                out.append(s.outputs())
                assert s.do_step(0.2 * k, 0.2) == OK
            return out

    with open_native(native_fmus, CONTROLLER, "a") as a, open_native(native_fmus, CONTROLLER, "b") as b:
        got_a, got_b = [], []
        for k in range(6):
            a.set(seq_a[k])
            b.set(seq_b[k])
            got_b.append(b.outputs())
            got_a.append(a.outputs())
            assert a.do_step(0.2 * k, 0.2) == OK
            assert b.do_step(0.2 * k, 0.2) == OK
        assert status_of(a.fmu.setReal, [a.variables["x"].valueReference], [math.nan]) == ERROR
        assert a.do_step(1.2, 0.2) == DISCARD and b.do_step(1.2, 0.2) == OK  # a fault in one only
    assert all(same(x, y) for x, y in zip(got_a, solo(seq_a), strict=True))
    assert all(same(x, y) for x, y in zip(got_b, solo(seq_b), strict=True))
    assert not same(got_a[-1], got_b[-1])


def test_direct_feedthrough_with_roll_back(native_fmus):
    """Inputs set at a communication point are what the outputs read next belong to; inputs set
    again at the same instant replace them as if the first had never been set (the outputs equal
    those of an instance that saw only the last ones)."""
    a, b, c, d = (measurement(k) for k in (0, 3, 5, 7))

    def only(calls):
        with open_native(native_fmus, CONTROLLER, "only") as s:
            for k, xi in enumerate(calls):
                s.set(xi)
                out = s.outputs()
                if k < len(calls) - 1:
                    assert s.do_step(0.2 * k, 0.2) == OK
            return out

    with open_native(native_fmus, CONTROLLER) as s:
        s.set(a)
        first = s.outputs()
        assert first["solves"] >= 1
        s.set(b)
        assert same(s.outputs(), only([b])) and not same(s.outputs(), first)
        assert s.do_step(0.0, 0.2) == OK
        s.set(c)
        s.outputs()
        s.set(d)
        assert same(s.outputs(), only([b, d]))
        s.set(c)
        assert same(s.outputs(), only([b, c]))
        assert s.do_step(0.2, 0.2) == OK
        s.set(a)
        assert same(s.outputs(), only([b, c, a]))


def test_one_lmi_per_sampling_instant_whatever_the_step(native_fmus):
    """Communication steps 0.2, 0.1 and 0.05 s with the measurement held between instants: the
    same outputs at every instant k·Ts; no solve in between."""
    at_instants = {}
    for h in (0.2, 0.1, 0.05):
        per = round(0.2 / h)
        rows = []
        with open_native(native_fmus, CONTROLLER) as s:
            for n in range(round(2.0 / h) + 1):
                s.set(measurement(n // per))
                got = s.outputs()
                if n % per == 0:
                    assert got["solves"] >= 1, (h, n)
                    rows.append(got)
                else:
                    assert got["solves"] == 0 and got["gamma"] == rows[-1]["gamma"], (h, n)
                assert s.do_step(n * h, h) == OK
        at_instants[h] = rows
    assert len(at_instants[0.2]) == 11
    keys = ("gamma", "eps", "status", "tau1", "tau2", "lyapunov_ratio", "solves", "iterations")
    for h in (0.1, 0.05):
        for k, (x, y) in enumerate(zip(at_instants[0.2], at_instants[h], strict=True)):
            assert np.array_equal([x[key] for key in keys], [y[key] for key in keys], equal_nan=True), (h, k)


def test_outputs_before_any_evaluation_are_the_reference(native_fmus):
    with Slave(native_fmus[CONTROLLER], "before") as s, Slave(native_fmus[CONTROLLER], "ref") as r:
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.fmu.exitInitializationMode()
        r.initialize()
        r.set(measurement(0))
        out = r.outputs()  # an evaluation: its reference is the reference at t = 0
        assert [s.fmu.getReal([s.variables[f"{n}_d"].valueReference])[0] for n in STATE] == \
            [out[f"{n}_d"] for n in STATE]


@pytest.fixture(scope="module")
def native_loop(native_fmus, paper_run) -> dict[str, np.ndarray]:
    """The paper's 50 s with both native FMUs through fmpy, as tests.test_fmus.fmu_loop runs the
    pythonfmu ones, beside the Python engine's run: {"got", "state", "torque", "status",
    "expected_status"}."""
    if CORE == STUB_CORE:
        pytest.skip("the controller FMU is built with the stand-in core")
    scenario = paper_run.scenario
    h, cols = scenario.step, paper_run.columns
    every = round(scenario.controller.step / h)
    n_steps = round(scenario.stop_time / h)
    rows, status = [], []
    with Slave(native_fmus[PLANT], "plant") as plant, Slave(native_fmus[CONTROLLER], "controller") as ctrl:
        plant.initialize(values=plant_parameters(scenario))
        initialize(ctrl, controller_parameters(scenario, list(ctrl.variables)))
        tau = [math.nan, math.nan]
        for n in range(n_steps + 1):
            t = n * h
            xi = plant.get_many(STATE)
            w = scenario.disturbance(t)
            if n % every == 0:
                ctrl.set(dict(zip(STATE, xi, strict=True)))
                tau = ctrl.get_many(["tau1", "tau2"])
                status.append(ctrl.get("status"))
                if n < n_steps:
                    assert ctrl.do_step(t, every * h) == OK, ctrl.messages[-3:]
            plant.set(tau1=tau[0], tau2=tau[1], w1=float(w[0]), w2=float(w[1]))
            rows.append([*xi, *tau])
            if n < n_steps:
                assert plant.do_step(t, h) == OK, plant.messages[-3:]
    return {"got": np.array(rows), "state": np.column_stack([cols[f"plant.{k}"] for k in STATE]),
            "torque": np.column_stack([cols["controller.tau1"], cols["controller.tau2"]]),
            "status": np.array(status), "expected_status": cols["controller.status"][::every].astype(int),
            "tau_max": np.array(scenario.controller.config.tau_max)}


@pytest.mark.slow
def test_closed_loop_of_both_native_fmus_has_the_python_engines_status_at_every_instant(native_loop):
    """The paper's run with no Python in either FMU: the same status bits at all 251 instants as
    the Python engine, never a torque beyond tau_max (the next test: the same run, bitwise)."""
    got = native_loop["got"]
    assert len(native_loop["status"]) == 251
    assert np.array_equal(native_loop["status"], native_loop["expected_status"])
    assert np.all(np.abs(got[:, 5:]) <= native_loop["tau_max"])


@pytest.mark.slow
def test_closed_loop_of_both_native_fmus_equals_the_python_engine_bitwise(native_loop):
    """The issue asks for 1e-6 N.m and 1e-6 m; the native core and MovingHorizonHinf take the same
    operations where the LMI's solution is sensitive (fmu_controller/lyapunov.py), the robot is
    RK4 in the same order, so the run is the same to the bit (measured: 0 and 0)."""
    got = native_loop["got"]
    np.testing.assert_array_equal(got[:, :5], native_loop["state"])
    np.testing.assert_array_equal(got[:, 5:], native_loop["torque"])


# -- outside Python ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return compile_host(COMPILER or "cc", tmp_path_factory.mktemp("c_host") / "fmi2_host", "-ldl")


@pytest.mark.parametrize("name", [PLANT, CONTROLLER])
def test_the_c_host_runs_the_native_fmu_with_an_empty_environment(native_fmus, c_host, name, tmp_path):
    """examples/c_host under `env -i`: no variable at all, no Python; the same numbers as fmpy."""
    path = native_fmus[name]
    unzipped = Path(shutil.copytree(extracted(path), tmp_path / "unzipped"))
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    if name == CONTROLLER:
        settings, outputs, step, n = measurement(0), ("tau1", "tau2", "gamma", "x_d"), 0.2, 5
    else:
        settings = {"x0": 0.1, "y0": -1.0, "phi0": 0.4, "v0": 0.6, "omega0": 0.4, "tau1": 3.0, "tau2": -1.0,
                    "w1": 2.0}
        outputs, step, n = ("x", "y", "phi", "v", "omega", "tau1_applied"), 0.01, 50
    command = ["env", "-i", str(c_host), str(unzipped),
               *host_arguments(md.coSimulation.modelIdentifier, md.guid, vr, step, n, settings, outputs)]
    run = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    from_c = host_rows(run.stdout)
    rows = []
    with Slave(path, "fmpy") as s:
        s.initialize(0.0, settings)
        for k in range(n + 1):
            rows.append([k * step, *s.get_many(outputs)])
            if k < n:
                assert s.do_step(k * step, step) == OK
    assert from_c.shape == (n + 1, 1 + len(outputs))
    assert np.array_equal(from_c, np.array(rows))
    assert np.any(from_c[:, 1] != from_c[0, 1])  # something moved


# -- leaks and sanitisers ----------------------------------------------------------------------------
def cycle_arguments(path: Path, every: int) -> list[str]:
    """fmi2_cycles's arguments for the FMU at ``path`` (tests/native/fmi2_cycles.c)."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    name = md.coSimulation.modelIdentifier
    if name == PLANT:
        params = {"m": 80.0, "x0": 0.1, "y0": -1.0, "phi0": 0.4}
        inputs = {"tau1": 1.5, "tau2": -1.0, "w1": 0.5, "w2": 0.1}
        step = 0.01
    elif name == SAMPLED:  # no Real parameter, no input: the table of cycle_resources
        params, inputs, step = {}, {}, 0.01
    else:
        params = {"m": 80.0, "r_c": 1.0}
        inputs = measurement(0)
        step = 0.2
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    reals = [str(v.valueReference) for v in outputs if v.type == "Real"]
    ints = [str(v.valueReference) for v in outputs if v.type == "Integer"]
    return [md.guid, "1000", str(every), repr(step), "--", *(f"{vr[k]}={v!r}" for k, v in params.items()),
            "--", *(f"{vr[k]}={v!r}" for k, v in inputs.items()), "--", *reals, "--", *ints]


EVERY = {PLANT: 1, CONTROLLER: 50, SAMPLED: 1}  # cycles with steps and error paths: every one / 50th
#: A table of two columns, and ones that must fail the instantiation (read under the sanitisers).
TABLE = '"time","a","b"\n0.0,0.0,1.5\n0.01,-2.5,1.5\n0.015,3.0,1e-300\n'
BAD_TABLES = {
    "no header": "0.0,1.0\n", "a short row": '"time","a","b"\n0.0,1.0\n', "empty": "",
    "a line too long": '"time","a"\n' + "0" * 5000 + ",1.0\n", "a name unquoted": '"time",a\n',
    "time going back": '"time","a"\n1.0,1.0\n0.5,2.0\n', "not ASCII": '"time","\u00e9"\n',
    "a NUL": '"time","a"\n0.0,1\0\n', "unterminated header": '"time","a', "not finite": '"time","a"\n0,1e999',
}


#: Configured starts of the controller's reference (fmus/native/fmi2/cosim.h FMU_START_VALUES):
#: one it takes, and ones that must fail the instantiation.
#: {what: (bytes, what the log says)}; but for the first, the circle the check would take.
REFERENCE = '{"kind": "circle", "radius": 1.0, "speed": 0.3, "clockwise": false}'
BAD_REFERENCES = {
    "refused": (b'{"kind": "spiral"}', "reference refused"),
    "not UTF-8": (REFERENCE.encode() + b"\xc3", "must be UTF-8"),
    "a NUL": (REFERENCE.encode() + b"\0", "must be UTF-8"),
    "too long": (REFERENCE.encode() + b" " * ((16 << 20) + 1 - len(REFERENCE)), "must be UTF-8"),
}


def start_resources(folder: Path, data: bytes) -> dict[str, str]:
    """The environment of the cycle driver with a resource folder whose configured start of the
    reference is ``data``."""
    (folder / "start_values").mkdir(parents=True, exist_ok=True)
    (folder / "start_values" / "reference.txt").write_bytes(data)
    return {"CYCLES_RESOURCES": folder.as_uri()}


def cycle_resources(folder: Path, text: str = TABLE) -> dict[str, str]:
    """The environment of the cycle driver with a resource folder holding samples.csv ``text``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "samples.csv").write_bytes(text.encode("utf-8"))
    return {"CYCLES_RESOURCES": folder.as_uri()}


@pytest.mark.slow
@pytest.mark.parametrize("name", [PLANT, CONTROLLER, SAMPLED])
def test_1000_cycles_clean_under_address_and_undefined_behaviour_sanitizers(native_fmus, name, tmp_path):
    """The FMU's own sources/ compiled with -fsanitize=address,undefined into the cycle driver:
    1000 instantiate/free cycles with every error path; LeakSanitizer reports any leak at exit,
    and any finding fails the run. The sampled signal also reads every bad table once, each
    refused at fmi2Instantiate with no finding; the controller runs its cycles again with a
    configured start of its reference, and reads every bad one once, refused alike."""
    unzipped = extracted(native_fmus[name])
    listed = re.findall(r'<File name="([^"]+)"', (unzipped / "modelDescription.xml").read_text())
    binary = tmp_path / "cycles"
    subprocess.run([COMPILER, "-std=c99", "-O2", "-g", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-ffp-contract=off",
                    f"-I{unzipped / 'sources'}", "-o", str(binary), str(CYCLES),
                    *(str(unzipped / "sources" / f) for f in listed), "-lm"], check=True)
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:exitcode=23",
           "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1:exitcode=24", "PATH": "/usr/bin:/bin"}
    if name == SAMPLED:
        env.update(cycle_resources(tmp_path / "resources"))
    run = subprocess.run([str(binary), *cycle_arguments(native_fmus[name], EVERY[name])], env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and run.stdout.strip() == "done 1000", run.stderr[-4000:]
    assert "ERROR: " not in run.stderr and "runtime error" not in run.stderr, run.stderr[-4000:]
    if name == CONTROLLER:
        configured = {**env, **start_resources(tmp_path / "configured", REFERENCE.encode())}
        run = subprocess.run([str(binary), *cycle_arguments(native_fmus[name], EVERY[name])], env=configured,
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0 and run.stdout.strip() == "done 1000", run.stderr[-4000:]
        assert "ERROR: " not in run.stderr and "runtime error" not in run.stderr, run.stderr[-4000:]
        for why, (data, said) in BAD_REFERENCES.items():
            bad = {**env, **start_resources(tmp_path / why.replace(" ", "_"), data), "CYCLES_LOG": "1"}
            run = subprocess.run([str(binary), *cycle_arguments(native_fmus[name], EVERY[name])], env=bad,
                                 capture_output=True, text=True, timeout=600)
            failed = run.returncode == 1 and "cycle 0: fmi2Instantiate failed" in run.stderr
            named = "start_values/reference.txt" in run.stderr and said in run.stderr
            assert failed and named, (why, run.stderr[-2000:])
            clean = "ERROR: " not in run.stderr and "runtime error" not in run.stderr
            assert clean, (why, run.stderr[-4000:])
    if name != SAMPLED:
        return
    for why, text in BAD_TABLES.items():
        bad = {**env, **cycle_resources(tmp_path / why.replace(" ", "_"), text), "CYCLES_LOG": "1"}
        run = subprocess.run([str(binary), *cycle_arguments(native_fmus[name], EVERY[name])], env=bad,
                             capture_output=True, text=True, timeout=600)
        failed = run.returncode == 1 and "cycle 0: fmi2Instantiate failed" in run.stderr
        assert failed, (why, run.stderr[-2000:])
        assert "samples.csv: line " in run.stderr, (why, run.stderr[-2000:])
        assert "ERROR: " not in run.stderr and "runtime error" not in run.stderr, (why, run.stderr[-4000:])


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="no valgrind")
@pytest.mark.parametrize("name", [PLANT, CONTROLLER, SAMPLED])
def test_1000_cycles_of_the_shipped_library_leak_nothing_under_valgrind(native_fmus, name, tmp_path):
    """The shipped binaries/linux64/<id>.so, linked into the cycle driver, under valgrind
    --leak-check=full: no error, nothing definitely, indirectly or possibly lost."""
    unzipped = extracted(native_fmus[name])
    so = unzipped / "binaries" / "linux64" / f"{name}.so"
    binary = tmp_path / "cycles"
    subprocess.run([COMPILER, "-std=c99", "-O2", f"-I{unzipped / 'sources'}", "-o", str(binary), str(CYCLES),
                    str(so), f"-Wl,-rpath,{so.parent}"], check=True)
    every = {PLANT: 1, CONTROLLER: 250, SAMPLED: 1}[name]
    env = {"PATH": "/usr/bin:/bin", **(cycle_resources(tmp_path / "resources") if name == SAMPLED else {})}
    run = subprocess.run(["valgrind", "--leak-check=full", "--show-leak-kinds=all",
                          "--errors-for-leak-kinds=all", "--error-exitcode=25", str(binary),
                          *cycle_arguments(native_fmus[name], every)],
                         capture_output=True, text=True, timeout=900, env=env)
    assert run.returncode == 0 and run.stdout.strip() == "done 1000", run.stderr[-4000:]
    assert "ERROR SUMMARY: 0 errors" in run.stderr, run.stderr[-4000:]
    assert "All heap blocks were freed" in run.stderr, run.stderr[-3000:]
