"""WMRPlant: the robot (1) as an FMI 2.0 co-simulation slave, a thin adapter over Robot."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pythonfmu import DefaultExperiment

from fmus.guard import GuardedSlave, finite
from plant_models.parameters import RobotParameters
from plant_models.robot import STATE_NAMES, STATE_TEXT, STATE_UNITS, Robot


class WMRPlant(GuardedSlave):
    """The differential-drive robot of eq. (1) with actuator saturation (2).

    Inputs tau1, tau2 [N·m] (commanded), w1 [N], w2 [N·m]; outputs the state x, y, phi,
    v, omega and the applied torques tau1_applied, tau2_applied (a direct function of
    tau1, tau2). Parameters: m, I, b, l, tau_max, the initial state x0 … omega0 and
    the internal RK4 step. The inputs are held over each communication step.
    """

    description = "Differential-drive robot, eq. (1) of Chen et al. 2009, with actuator saturation (2)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=50.0, step_size=0.01)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        p = RobotParameters()
        self.add_parameter("m", p.m, "kg", "mass (tunable: a payload)", tunable=True)
        self.add_parameter(
            "I", p.I, "kg.m2", "moment of inertia about the vertical axis (tunable)", tunable=True
        )
        self.add_parameter("b", p.b, "m", "wheel radius")
        self.add_parameter("l", p.l, "m", "half the length of the wheel axis")
        self.add_parameter(
            "tau_max",
            p.tau_max,
            "N.m",
            "actuator limit |tau_j| <= tau_max (tunable: a weak motor)",
            tunable=True,
        )
        self.add_parameter("integration_step", 1e-3, "s", "longest internal RK4 step")
        for name, unit, text in zip(STATE_NAMES, STATE_UNITS, STATE_TEXT, strict=True):
            self.add_parameter(f"{name}0", 0.0, unit, f"initial {text}", check=finite)
        self.add_input("tau1", 0.0, "N.m", "commanded torque of wheel 1")
        self.add_input("tau2", 0.0, "N.m", "commanded torque of wheel 2")
        self.add_input("w1", 0.0, "N", "disturbance force along the heading")
        self.add_input("w2", 0.0, "N.m", "disturbance torque about the vertical axis")
        for i, (name, unit, text) in enumerate(zip(STATE_NAMES, STATE_UNITS, STATE_TEXT, strict=True)):
            self.add_output(  # the state: ξ(0) in initialisation mode, no input at any instant
                name, self._output_reader(i), unit, text,
                depends_on=(), set_by=(f"{name}0",),
            )
        for j in (1, 2):
            self.add_output(
                f"tau{j}_applied",
                self._output_reader(4 + j),
                "N.m",
                f"torque of wheel {j} after saturation",
                depends_on=(f"tau{j}",),
                set_by=("tau_max",),
            )
        self._robot: Robot | None = None
        self._inputs: tuple[float, ...] | None = None  # the inputs last given to the robot
        self._outputs: list[float] | None = None  # see outputs(); None: to be computed

    def parameters_now(self) -> RobotParameters:
        v = self.values
        return RobotParameters(m=v["m"], I=v["I"], b=v["b"], l=v["l"], tau_max=v["tau_max"])

    @property
    def robot(self) -> Robot:
        """The Robot object, built from the parameters on first use."""
        if self._robot is None:
            xi0 = [self.values[f"{name}0"] for name in STATE_NAMES]
            self._robot = Robot(self.parameters_now(), xi0, self.values["integration_step"])
        return self._robot

    def _output_reader(self, i: int) -> Callable[[], float]:
        """The getter of output ``i`` of :meth:`outputs`."""
        return lambda: (self._outputs or self.outputs())[i]

    def outputs(self) -> list[float]:
        """The outputs x, y, phi, v, omega, tau1_applied, tau2_applied, computed once after each
        change of the robot's state, inputs or parameters (they are read at every base step)."""
        robot = self.robot
        self._outputs = [*robot.xi.tolist(), robot.applied_torque(0), robot.applied_torque(1)]
        return self._outputs

    def invalidate(self) -> None:
        self._robot = None
        self._inputs = None
        self._outputs = None

    def prepare(self) -> None:
        self.robot  # noqa: B018  (built with the final parameters)

    def retune(self, name: str) -> None:
        self.robot.params = self.parameters_now()  # m, I or tau_max, from the next step on
        self._outputs = None  # tau_max: the applied torques now

    def refresh(self) -> None:
        v = self.values
        inputs = (v["tau1"], v["tau2"], v["w1"], v["w2"])
        if inputs != self._inputs:  # called at every fmi2GetReal: only new inputs are passed on
            self.robot.set_inputs(inputs[:2], inputs[2:])
            self._inputs = inputs
            self._outputs = None

    def advance(self, t: float, h: float) -> str | None:
        self.robot.do_step(h)
        self._outputs = None
        return None

    def snapshot(self) -> Any:
        return {"xi": self.robot.xi.tolist(), "time": self.robot.time}

    def restore(self, state: Any) -> None:
        self.robot.xi = np.array(state["xi"], dtype=float)
        self.robot.time = float(state["time"])
        self._outputs = None
