"""MotorLag: a first-order lag on two torques, an FMI 2.0 co-simulation FMU for the wiring tests.

Inputs u1, u2 [N.m]; outputs y1, y2 [N.m], the lag's state (they depend on no input, as the
ModelStructure says); parameter T [s], the time constant. Each fmi2DoStep of h advances the
lag exactly for an input held over the step:

    y ← u + (y − u)·exp(−h/T)

Built by the tests with ``pythonfmu.FmuBuilder.build_FMU``; it needs pythonfmu only.
"""

from __future__ import annotations

import math
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

UNITS = {"u1": "N.m", "u2": "N.m", "y1": "N.m", "y2": "N.m", "T": "s"}


def declare_units(root: Element, units: dict[str, str]) -> Element:
    """Add ``unit`` to the Real of every variable in ``units`` and the UnitDefinitions they need."""
    for var in root.iter("ScalarVariable"):
        unit = units.get(var.get("name", ""))
        real = var.find("Real")
        if unit is not None and real is not None:
            real.set("unit", unit)
    definitions = Element("UnitDefinitions")
    for name in sorted(set(units.values())):
        SubElement(definitions, "Unit", attrib={"name": name})
    children = list(root)
    after = next(i for i, child in enumerate(children) if child.tag == "CoSimulation")
    root.insert(after + 1, definitions)  # the schema's order: CoSimulation, UnitDefinitions, …
    return root


class MotorLag(Fmi2Slave):
    """Two first-order lags with a common time constant T."""

    author = "wmr-mhhinf tests"
    description = "First-order lag y' = (u - y)/T on two torques, discretised exactly per step"

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.u1 = 0.0
        self.u2 = 0.0
        self.y1 = 0.0
        self.y2 = 0.0
        self.T = 0.05
        for j in (1, 2):
            self.register_variable(
                Real(f"u{j}", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                     description=f"commanded torque {j} [N.m]")
            )
        for j in (1, 2):
            self.register_variable(
                Real(f"y{j}", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                     description=f"lagged torque {j} [N.m], the lag's state")
            )
        self.register_variable(
            Real("T", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                 description="time constant of the lag [s], > 0")
        )

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not (self.T > 0 and math.isfinite(self.T)):
            self.log(f"T = {self.T!r} s refused: must be a positive finite number", Fmi2Status.discard)
            return False
        decay = math.exp(-step_size / self.T)
        self.y1 = self.u1 + (self.y1 - self.u1) * decay
        self.y2 = self.u2 + (self.y2 - self.u2) * decay
        return True

    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        structure = root.find("ModelStructure")
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in structure.find("Outputs"):  # y1, y2 are states: no direct feedthrough
            unknown.set("dependencies", "")
            SubElement(initial, "Unknown", attrib={"index": unknown.get("index"), "dependencies": ""})
        return declare_units(root, UNITS)
