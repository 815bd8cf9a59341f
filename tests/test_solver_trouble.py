"""Solver trouble, forced: the controller keeps its last valid gain, never exceeds the limit,
says so in ``status``, and recovers once the problem is solvable again."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fmu_controller import ipm
from fmu_controller import lmi as lmi_module
from fmu_controller.base import Status
from fmu_controller.config import MHHinfConfig
from fmu_controller.lmi import HinfLMI, LMISolution
from fmu_controller.mh_hinf import MovingHorizonHinf
from plant_models import Robot, RobotParameters
from references.flat import EightReference

P = RobotParameters()
BROKEN = (1.0, 2.0)  # s: the interval in which every solve goes wrong


CLOCK = [0.0]  # the time of the sampling instant being solved, set by the test's loop


def broken_solve(kind: str):
    """HinfLMI.solve that, inside BROKEN, reports infeasible or returns a point failing the check."""
    real = HinfLMI.solve

    def solve(self: HinfLMI, data, native: bool = True):
        if not BROKEN[0] <= CLOCK[0] < BROKEN[1]:
            return real(self, data, native)
        if kind == "infeasible":
            return LMISolution("infeasible", None, None, math.nan, math.nan, 3, 0.0, "forced")
        good = real(self, data, native)  # "inaccurate": a point that fails the eigenvalue check
        return replace(good, status="inaccurate", Y=None if good.Y is None else good.Y * 100.0)

    return solve


def raising_solver():
    """clarabel.DefaultSolver whose solve raises inside BROKEN (as a crash in the solver would)."""
    real = lmi_module.clarabel.DefaultSolver

    class Solver:
        def __init__(self, *args: object) -> None:
            self.inner = real(*args)

        def update(self, **data: object) -> None:  # the controller keeps its solver between instants
            self.inner.update(**data)

        def solve(self) -> object:
            if BROKEN[0] <= CLOCK[0] < BROKEN[1]:
                raise RuntimeError("the solver crashed")  # anything may come out of it
            return self.inner.solve()

    return Solver


def raising_ipm(monkeypatch: pytest.MonkeyPatch) -> None:
    """The controller's interior-point method raising inside BROKEN (a ctypes error, say)."""
    real = ipm.ConicIPM.solve

    def solve(self, values, h):
        if BROKEN[0] <= CLOCK[0] < BROKEN[1]:
            raise OSError("the native solver crashed")
        return real(self, values, h)

    monkeypatch.setattr(ipm.ConicIPM, "solve", solve)


@pytest.mark.parametrize("kind", ["infeasible", "inaccurate", "raises"])
def test_solver_trouble_keeps_the_gain_limits_and_recovers(kind: str, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: E501
    if kind == "raises":  # both solvers: the interior-point method first, then Clarabel
        raising_ipm(monkeypatch)
        monkeypatch.setattr(lmi_module.clarabel, "DefaultSolver", raising_solver())
    else:
        monkeypatch.setattr(HinfLMI, "solve", broken_solve(kind))
    reference = EightReference(P)
    ctrl = MovingHorizonHinf(MHHinfConfig(), reference, P)
    robot = Robot(P, reference.at(0.0)[0] + np.array([0.0, -0.1, 0.05, 0.0, 0.0]))
    rows = []
    for n in range(0, 301):  # 3 s at 0.01 s, controller every 0.2 s
        t = n * 0.01
        if n % 20 == 0:
            CLOCK[0] = t
            gain_before = ctrl.K.copy()
            out = ctrl.evaluate(t, robot.xi)
            rows.append((t, out.status, np.abs(out.tau).max(), np.array_equal(ctrl.K, gain_before)))
        robot.set_inputs(out.tau, np.zeros(2))
        robot.do_step(0.01)
    for t, status, peak, kept in rows:
        assert peak <= 4.0
        failed = bool(status & Status.SOLVER_FAILED)
        if BROKEN[0] <= t < BROKEN[1]:
            assert failed and kept, (t, status)  # the last valid gain, and it says so
        else:
            assert not failed, (t, status)  # before and after: solved again
    after = [r for r in rows if r[0] >= BROKEN[1]]
    assert not after[0][3]  # a new gain at the first instant after the trouble


def test_a_failing_interior_point_method_leaves_the_instances_to_clarabel(monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: E501
    """Only the compiled method raises: every instance is still solved, by Clarabel, and the
    solutions say so."""
    raising_ipm(monkeypatch)
    reference = EightReference(P)
    ctrl = MovingHorizonHinf(MHHinfConfig(), reference, P)
    assert ctrl.lmi.native is not None
    robot = Robot(P, reference.at(0.0)[0] + np.array([0.0, -0.1, 0.05, 0.0, 0.0]))
    for n in range(0, 301, 20):
        CLOCK[0] = t = n * 0.01
        out = ctrl.evaluate(t, robot.xi)
        assert not out.status & Status.SOLVER_FAILED, (t, out.status)
        robot.set_inputs(out.tau, np.zeros(2))
        robot.do_step(0.2)
    for rec in ctrl.records:
        inside = BROKEN[0] <= rec.t < BROKEN[1]
        assert rec.accepted is not None
        assert rec.accepted.solver == ("clarabel" if inside else "sdp_ipm"), (rec.t, rec.accepted.message)
        assert ("OSError" in rec.accepted.message) == inside, (rec.t, rec.accepted.message)
