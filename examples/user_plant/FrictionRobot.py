"""FrictionRobot: a user's own robot FMU for wmr-cosim, the example of docs/import_guide.md.

A differential-drive robot like the paper's eq. (1), with viscous friction on both motions
that the controller's model does not know:

    ẋ = v cos φ,   ẏ = v sin φ,   φ̇ = ω,
    v̇ = (τ1 + τ2)/(m b) − (c_v/m) v + w1/m,
    ω̇ = l (τ1 − τ2)/(I b) − (c_w/I) ω + w2/I,

with each commanded torque clipped to ±tau_max. It has the interface wmr-cosim asks of a robot
given as ``[plant] fmu`` (WMRPlant's): inputs tau1, tau2 [N.m], w1 [N], w2 [N.m]; outputs x, y
[m], phi [rad], v [m/s], omega [rad/s], tau1_applied, tau2_applied [N.m]; parameters x0 …
omega0 (the initial state). Its other parameters are its own.

Its outputs declare what they depend on (pythonfmu 0.7 declares nothing, which means "every
input", and the master then refuses the loop robot → controller → robot as algebraic): the
state depends on no input of the same instant, ``tau<j>_applied`` on ``tau<j>``.

Self-contained (pythonfmu and the standard library, nothing of wmr-cosim); build it with

    pythonfmu build -f FrictionRobot.py       # writes FrictionRobot.fmu here
"""

from __future__ import annotations

import math
from xml.etree.ElementTree import Element

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

STATE = ("x", "y", "phi", "v", "omega")


def _plus(xi: list[float], h: float, rate: list[float]) -> list[float]:
    """xi + h·rate, element by element."""
    return [a + h * b for a, b in zip(xi, rate, strict=True)]


class FrictionRobot(Fmi2Slave):
    """The robot with viscous friction (see the module docstring); RK4 with steps ≤ 1 ms."""

    author = "a user of wmr-cosim"
    description = "Differential-drive robot with viscous friction (wmr-cosim example user plant)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m, self.I, self.b, self.l, self.tau_max = 80.0, 2.0, 0.075, 0.325, 4.0
        self.c_v, self.c_w = 8.0, 0.4  # N·s/m, N·m·s/rad
        self.x0 = self.y0 = self.phi0 = self.v0 = self.omega0 = 0.0
        self.tau1 = self.tau2 = self.w1 = self.w2 = 0.0
        self.xi = [0.0] * 5
        self.started = False
        fixed = {"causality": Fmi2Causality.parameter, "variability": Fmi2Variability.fixed}
        for name in ("m", "I", "b", "l", "tau_max", "c_v", "c_w", *(f"{s}0" for s in STATE)):
            self.register_variable(Real(name, **fixed))
        for name in ("tau1", "tau2", "w1", "w2"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        output = Fmi2Causality.output
        for i, name in enumerate(STATE):
            self.register_variable(Real(name, causality=output, getter=lambda i=i: self.state()[i]))
        for j in (1, 2):
            applied = Real(f"tau{j}_applied", causality=output, getter=lambda j=j: self.applied()[j - 1])
            self.register_variable(applied)

    def state(self) -> list[float]:
        if not self.started:  # before the first step: the initial state set in initialisation
            return [self.x0, self.y0, self.phi0, self.v0, self.omega0]
        return self.xi

    def applied(self) -> tuple[float, float]:
        clip = lambda u: max(-self.tau_max, min(self.tau_max, u))  # noqa: E731
        return clip(self.tau1), clip(self.tau2)

    def rates(self, xi: list[float], tau: tuple[float, float]) -> list[float]:
        _, _, phi, v, omega = xi
        return [
            v * math.cos(phi),
            v * math.sin(phi),
            omega,
            (tau[0] + tau[1]) / (self.m * self.b) - self.c_v / self.m * v + self.w1 / self.m,
            self.l * (tau[0] - tau[1]) / (self.I * self.b) - self.c_w / self.I * omega + self.w2 / self.I,
        ]

    def do_step(self, current_time: float, step_size: float) -> bool:
        values = (self.tau1, self.tau2, self.w1, self.w2)
        if not all(math.isfinite(u) for u in values) or step_size <= 0:
            self.log(f"step at t = {current_time:g} s refused: inputs {values}, step {step_size}",
                     Fmi2Status.discard)
            return False
        xi, tau = list(self.state()), self.applied()
        n = max(1, math.ceil(step_size / 1e-3 - 1e-9))
        h = step_size / n
        for _ in range(n):
            k1 = self.rates(xi, tau)
            k2 = self.rates(_plus(xi, h / 2, k1), tau)
            k3 = self.rates(_plus(xi, h / 2, k2), tau)
            k4 = self.rates(_plus(xi, h, k3), tau)
            slope = [(p + 2 * q + 2 * r + s) / 6 for p, q, r, s in zip(k1, k2, k3, k4, strict=True)]
            xi = _plus(xi, h, slope)
        self.xi, self.started = xi, True
        return True

    def to_xml(self, model_options=None) -> Element:
        """pythonfmu's modelDescription with the outputs' dependencies (see the module docstring)."""
        root = super().to_xml(model_options or {})
        index = {v.get("name"): str(i) for i, v in enumerate(root.iter("ScalarVariable"), start=1)}
        depends = {"tau1_applied": index["tau1"], "tau2_applied": index["tau2"]}
        name_of = {i: name for name, i in index.items()}
        for unknown in root.find("ModelStructure").find("Outputs"):
            uses = depends.get(name_of[unknown.get("index")], "")
            unknown.set("dependencies", uses)
            unknown.set("dependenciesKind", "dependent" if uses else "")
        return root
