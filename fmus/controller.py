"""What the two controller FMUs share: inputs, reference outputs, and when to evaluate.

The controller object (:class:`~fmu_controller.mh_hinf.MovingHorizonHinf` or
:class:`~fmu_controller.dfl.DFLController`) is evaluated lazily, when an output is read or a
step is taken, at the current communication point with the newest inputs (direct
feedthrough). If the inputs change again at the same instant (a master that reads outputs
before it sets inputs, or iterates), the controller's state from before that instant is
restored and it is evaluated again, so its outputs always belong to the inputs set last.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from fmu_controller.base import Controller, ControllerOutput, same_instant
from fmus.guard import GuardedSlave
from plant_models.parameters import RobotParameters
from plant_models.robot import STATE_NAMES, STATE_TEXT, STATE_UNITS
from references.flat import EightReference, FlatReference
from references.library import from_json

#: The parameters that define the reference ξ_d(t): the eight's, or the JSON definition.
REFERENCE_PARAMETERS = ("a1", "a2", "a3", "reference")


class StatefulController(Controller, Protocol):
    """A controller whose whole state can be taken and put back (the FMU state, the roll-back)."""

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...


class ControllerSlave(GuardedSlave):
    """Base of the controller FMUs: measured state in, torques and reference out.

    Subclasses add their tuning parameters and implement :meth:`make_controller`.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        p = RobotParameters()
        self.add_parameter("m", p.m, "kg", "mass of the controller's robot model")
        self.add_parameter("I", p.I, "kg.m2", "moment of inertia of the controller's robot model")
        self.add_parameter("b", p.b, "m", "wheel radius of the controller's robot model")
        self.add_parameter("l", p.l, "m", "half axle of the controller's robot model")
        self.add_parameter("a1", 2.0, "m", "eight-shaped reference x_d = a1 sin(t/a3): amplitude")
        self.add_parameter("a2", 0.5, "m", "eight-shaped reference y_d = a2 sin(t/(2 a3)): amplitude")
        self.add_parameter("a3", 7.0, "s", "eight-shaped reference: time scale")
        self.add_string_parameter(
            "reference",
            "",
            "the reference as a JSON definition (references.library: eight, circle, polyline, "
            "waypoints, time scale); empty: the eight of a1, a2, a3",
            self._check_reference,
        )
        for name, unit, text in zip(STATE_NAMES, STATE_UNITS, STATE_TEXT, strict=True):
            self.add_input(name, 0.0, unit, f"measured {text}")
        self.add_output("tau1", lambda: float(self.output.tau[0]), "N.m", "commanded torque of wheel 1")
        self.add_output("tau2", lambda: float(self.output.tau[1]), "N.m", "commanded torque of wheel 2")
        for i, (name, unit, text) in enumerate(zip(STATE_NAMES, STATE_UNITS, STATE_TEXT, strict=True)):
            self.add_output(  # ξ_d(t) of (33): the reference's parameters only (u_d needs the model)
                f"{name}_d", self._reference_reader(i), unit, f"reference {text}",
                depends_on=(), set_by=REFERENCE_PARAMETERS,
            )
        self.add_integer_output(
            "status",
            lambda: int(self.output.status),
            "status bits: 1 relaxed, 2 limited, 4 check (32) failed or no room for u_d, 8 solver failed, "
            "16 low-speed guard, 32 dissipation recursion restarted",
        )
        # The common output record (ControllerOutput): NaN or 0 where a controller has no LMI.
        self.add_output("gamma", lambda: float(self.output.gamma), "1", "H-infinity level of the last LMI")
        self.add_output("eps", lambda: float(self.output.eps), "1", "relaxation epsilon of the last LMI")
        self.add_output(
            "lyapunov_ratio",
            lambda: float(self.output.lyapunov_ratio),
            "1",
            "xi_e' P_k xi_e / r_c at this point",
        )
        self.add_output(
            "solve_time",
            lambda: float(self.output.solve_time),
            "s",
            "wall time of the LMI solves at this point",
        )
        self.add_integer_output("solves", lambda: int(self.output.solves), "LMI solves at this point")
        self.add_integer_output(
            "iterations",
            lambda: int(self.output.iterations),
            "solver iterations at this point, summed over its LMI solves",
        )
        self._controller: StatefulController | None = None
        self._output: ControllerOutput | None = None
        self._eval_time = -math.inf
        self._eval_inputs: tuple[float, ...] = ()
        self._state_before: Any = None

    # -- objects built from the parameters ------------------------------------
    def model(self) -> RobotParameters:
        """The controller's robot model; ``tau_max`` from the subclass's limit."""
        v = self.values
        return RobotParameters(m=v["m"], I=v["I"], b=v["b"], l=v["l"], tau_max=self.model_tau_max())

    def model_tau_max(self) -> float:
        return RobotParameters().tau_max

    def reference(self) -> FlatReference:
        text = self.texts["reference"]
        if text:
            return from_json(text, self.model())
        v = self.values
        return EightReference(self.model(), v["a1"], v["a2"], v["a3"])

    def _reference_reader(self, i: int) -> Callable[[], float]:
        """The getter of entry ``i`` of ξ_d."""
        return lambda: float(self.output.xi_d[i])

    def _check_reference(self, text: str) -> str | None:
        if not text:
            return None
        try:
            from_json(text, RobotParameters())
        except (ValueError, TypeError, KeyError) as err:
            return f"not a reference definition: {err}"
        return None

    def make_controller(self) -> StatefulController:
        raise NotImplementedError

    @property
    def controller(self) -> StatefulController:
        if self._controller is None:
            self._controller = self.make_controller()
        return self._controller

    def prepare(self) -> None:
        self.controller  # noqa: B018  (built here: its set-up is not the first instant's latency)

    def invalidate(self) -> None:
        self._controller = None
        self._output = None
        self._eval_time = -math.inf

    # -- evaluation --------------------------------------------------------------
    def inputs(self) -> tuple[float, ...]:
        return tuple(self.values[name] for name in STATE_NAMES)

    def hold_until(self) -> float | None:
        """Until when the outputs of the last evaluation are held between communication points,
        whatever the inputs do (the next sampling instant, where the subclass has a
        ``sample_hold`` parameter set); None: direct feedthrough, evaluated at every
        communication point. At the instant of the evaluation itself new inputs still replace
        it (as without the hold), so a master that reads before it writes gets the torque of the
        newest measurement from its next communication point on."""
        return None

    def refresh(self) -> None:
        t = self.time
        held = None if self._output is None else self.hold_until()
        between = held is not None and t < held and not same_instant(t, held)
        if between and not same_instant(t, self._eval_time):
            return  # sample and hold: this instant's outputs stand until the next
        xi = self.inputs()
        if same_instant(self._eval_time, self.time):
            if xi == self._eval_inputs:
                return
            self.controller.set_state(self._state_before)  # new inputs at the same instant
        else:
            self._state_before = self.controller.get_state()
        self._output = self.controller.evaluate(self.time, np.array(xi))
        self._eval_time, self._eval_inputs = self.time, xi

    @property
    def output(self) -> ControllerOutput:
        """The outputs at the last evaluation (before any: the reference at max(t, 0), zero torque)."""
        if self._output is None:
            xi_d, _ = self.reference().at(max(self.time, 0.0))
            return ControllerOutput(tau=np.zeros(2), xi_d=xi_d, status=0)
        return self._output

    # -- FMU state ---------------------------------------------------------------
    def snapshot(self) -> Any:
        out = self._output
        return {
            "controller": None if self._controller is None else self._controller.get_state(),
            "eval_time": self._eval_time,
            "eval_inputs": list(self._eval_inputs),
            "state_before": self._state_before,
            "output": None
            if out is None
            else {
                "tau": out.tau.tolist(),
                "xi_d": out.xi_d.tolist(),
                "status": out.status,
                "gamma": out.gamma,
                "eps": out.eps,
                "lyapunov_ratio": out.lyapunov_ratio,
                "solve_time": out.solve_time,
                "solves": out.solves,
                "iterations": out.iterations,
            },
        }

    def restore(self, state: Any) -> None:
        if state["controller"] is not None:
            self.controller.set_state(state["controller"])
        self._eval_time = float(state["eval_time"])
        self._eval_inputs = tuple(state["eval_inputs"])
        self._state_before = state["state_before"]
        out = state["output"]
        self._output = (
            None
            if out is None
            else ControllerOutput(
                tau=np.array(out["tau"]),
                xi_d=np.array(out["xi_d"]),
                status=int(out["status"]),
                gamma=float(out["gamma"]),
                eps=float(out["eps"]),
                lyapunov_ratio=float(out["lyapunov_ratio"]),
                solve_time=float(out["solve_time"]),
                solves=int(out["solves"]),
                iterations=int(out["iterations"]),
            )
        )
