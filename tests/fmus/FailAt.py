"""FailAt: passes its input through, and refuses every step from t_fail on (wiring tests).

Input u, output y = u (direct feedthrough, declared in the ModelStructure), parameter t_fail
[s]. From ``current_time ≥ t_fail`` on, fmi2DoStep logs why at fmi2Discard level and returns
False, which pythonfmu reports to the master as fmi2Discard.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

#: Relative tolerance with which current_time is compared with t_fail.
TIME_TOL = 1e-9


class FailAt(Fmi2Slave):
    """y = u until t_fail; then every step is discarded."""

    author = "wmr-mhhinf tests"
    description = "Pass-through y = u whose steps fail from t_fail on"

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.u = 0.0
        self.t_fail = 1.0
        self.register_variable(
            Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                 description="input [N.m]")
        )
        self.register_variable(
            Real("y", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                 description="output [N.m], equal to u", getter=lambda: self.u)
        )
        self.register_variable(
            Real("t_fail", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                 description="time from which every step fails [s]")
        )

    def do_step(self, current_time: float, step_size: float) -> bool:
        if current_time >= self.t_fail - TIME_TOL * max(1.0, abs(self.t_fail)):
            self.log(
                f"FailAt: step at t = {current_time:.6g} s refused (t_fail = {self.t_fail:g} s)",
                Fmi2Status.discard,
            )
            return False
        return True

    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        index = {var.get("name"): i + 1 for i, var in enumerate(root.iter("ScalarVariable"))}
        structure = root.find("ModelStructure")
        initial = SubElement(structure, "InitialUnknowns")
        for unknown in structure.find("Outputs"):  # y depends on u
            unknown.set("dependencies", str(index["u"]))
            unknown.set("dependenciesKind", "dependent")
            attrib = {"index": unknown.get("index"), "dependencies": str(index["u"])}
            SubElement(initial, "Unknown", attrib=attrib)
        return root
