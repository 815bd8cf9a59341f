"""The FMUs in a host that misuses them, through fmpy: calls out of the order of the FMI 2.0
state machine and absurd inputs are answered with a non-OK status and a logged error, the
host process survives, and the instance is usable again after fmi2Reset.

(NaN and infinite inputs, bad parameters and repeated instantiate/free cycles are in
tests/test_fmus.py. A call on a freed instance cannot be answered by any FMU: the pointer is
gone; the master refuses it before it reaches the FMU, see cosim/master/slave.py.)
"""

# ruff: noqa: F811 - the fixture built_fmus is imported from tests.fmu_support and used as a parameter
from __future__ import annotations

import math

import numpy as np
import pytest

from tests.fmu_support import DISCARD, ERROR, OK, Slave, built_fmus  # noqa: F401
from tests.test_fmus import (
    DRIVERS,
    controller_parameters,
    drive,
    open_instance,
    paper,
    plant_parameters,
    scenario_for,
)

NAMES = ("MHHinfController", "DFLController", "WMRPlant")


def start_values(name: str, slave: Slave) -> dict[str, float]:
    if name == "WMRPlant":
        return plant_parameters(paper())
    return controller_parameters(scenario_for(name), list(slave.variables))


@pytest.mark.parametrize("name", NAMES)
def test_step_before_initialisation_is_refused_and_initialisation_still_works(built_fmus, name):
    h, _ = DRIVERS[name]
    with Slave(built_fmus[name], "early") as s:
        assert s.do_step(0.0, h) == DISCARD
        assert any("before initialisation" in m for m in s.logged(ERROR)), s.messages
        s.initialize(values=start_values(name, s))
        drive(s, name, 0, 2)  # asserts fmi2OK at each step


@pytest.mark.parametrize("name", NAMES)
def test_step_after_terminate_is_refused_until_reset(built_fmus, name):
    h, inputs = DRIVERS[name]
    with open_instance(built_fmus, name) as s:
        drive(s, name, 0, 2)
        s.fmu.terminate()
        s.set(inputs(2))
        assert s.do_step(2 * h, h) == DISCARD
        assert any("after fmi2Terminate" in m for m in s.logged(ERROR)), s.messages
        assert s.reset() == OK
        s.initialize(values=start_values(name, s))
        drive(s, name, 0, 2)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("call", ["enterInitializationMode", "setupExperiment"])
def test_initialisation_again_is_refused_until_reset(built_fmus, name, call):
    h, inputs = DRIVERS[name]
    with open_instance(built_fmus, name) as s:
        records = drive(s, name, 0, 2)
        n = len(s.messages)
        getattr(s.fmu, call)()
        assert any(call.replace("setup", "Setup").replace("enter", "Enter") in m
                   for m in s.logged(ERROR)[-1:]), s.messages[n:]
        s.set(inputs(2))
        assert s.do_step(2 * h, h) == DISCARD  # refused until reset, and it says why
        assert s.reset() == OK
        s.initialize(values=start_values(name, s))
        again = drive(s, name, 0, 2)
        assert [r["tau1"] if "tau1" in r else r["x"] for r in again] == \
            [r["tau1"] if "tau1" in r else r["x"] for r in records]  # as fresh after the reset


@pytest.mark.parametrize("name", ["MHHinfController", "DFLController"])
@pytest.mark.parametrize(
    "measurement",
    [
        {"x": 1e12, "y": -1e12},
        {"v": 1e300, "omega": -1e300},
        {"phi": 1e9},
        {"x": 5e-324, "y": -5e-324, "phi": 0.0, "v": 0.0, "omega": 0.0},  # subnormal, standing still
    ],
)
def test_absurd_measurements_never_command_beyond_the_limit(built_fmus, name, measurement):
    """MH-H∞ commands within its limit whatever it measures. The comparison controller (34)–(35)
    has no limit by design (the paper's point: its commands exceed the bound, and the robot's
    saturation (2) clips them), so for it the commands must only stay finite."""
    h, inputs = DRIVERS[name]
    tau_max = scenario_for(name).controller.config.tau_max if name == "MHHinfController" else math.inf
    with open_instance(built_fmus, name) as s:
        drive(s, name, 0, 2)
        for k in range(2, 5):
            s.set({**inputs(k), **measurement})
            out = s.outputs()
            status = s.do_step(k * h, h)
            assert status in (OK, DISCARD), s.messages[-3:]
            for tau in (out["tau1"], out["tau2"]):
                assert math.isfinite(tau) and abs(tau) <= tau_max, (out, s.messages[-3:])
            if status == DISCARD:
                assert s.logged(ERROR) or s.logged(DISCARD)
                break


def test_absurd_torque_is_saturated_by_the_robot(built_fmus):
    with open_instance(built_fmus, "WMRPlant") as s:
        tau_max = paper().plant.robot.tau_max
        for k, (tau1, tau2) in enumerate([(1e300, -1e300), (-1e12, 1e12), (5e-324, -0.0)]):
            s.set(tau1=tau1, tau2=tau2, w1=0.0, w2=0.0)
            out = s.outputs()
            assert abs(out["tau1_applied"]) <= tau_max and abs(out["tau2_applied"]) <= tau_max
            assert s.do_step(k * 0.01, 0.01) == OK
        state = s.get_many(["x", "y", "phi", "v", "omega"])
        assert np.all(np.isfinite(state))


class _Panic(BaseException):
    """What a Rust panic inside a compiled solver raises in Python (pyo3's PanicException)."""


@pytest.mark.parametrize("error", [RuntimeError("no model"), _Panic("solver set-up panicked")])
def test_a_model_that_cannot_be_built_is_refused_at_initialisation(error: BaseException) -> None:
    """GuardedSlave builds its model at fmi2ExitInitializationMode; if that fails (with any
    exception, a panic included), the call still returns and every step is discarded, saying why."""
    from fmus.guard import GuardedSlave

    class Unbuildable(GuardedSlave):
        def __init__(self, **kwargs) -> None:
            super().__init__(**kwargs)
            self.add_input("u", 0.0, "1", "an input")

        def prepare(self) -> None:
            raise error

        def advance(self, t: float, h: float) -> str | None:
            return None

    slave = Unbuildable(instance_name="unbuildable")
    slave.setup_experiment(0.0)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()  # does not raise into the host
    assert slave.fault == f"building the model failed: {type(error).__name__}: {error}"
    assert slave.do_step(0.0, 0.1) is False and slave.do_step(0.1, 0.1) is False
