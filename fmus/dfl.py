"""DFLController: the comparison controller (34)–(35) as an FMI 2.0 co-simulation slave."""

from __future__ import annotations

from typing import Any

from pythonfmu import DefaultExperiment

from fmu_controller.config import DFLConfig
from fmu_controller.dfl import DFLController as DFLLaw
from fmus.controller import ControllerSlave


class DFLController(ControllerSlave):
    """Dynamic feedback linearisation (34)–(35), the paper's comparison controller.

    The torque is not limited (as in the paper); where |v| < v_min the division by v
    uses ±v_min and the status says so (bit 16). The compensator state η is advanced
    over each communication step with η̇ held.
    """

    description = "Dynamic feedback linearisation tracking controller (comparison of Chen et al. 2009)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=50.0, step_size=0.01)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        d = DFLConfig()
        self.add_parameter("k_a", d.k_a, "1/s", "gain on the acceleration error")
        self.add_parameter("k_p", d.k_p, "1/s2", "gain on the velocity error")
        self.add_parameter("k_d", d.k_d, "1/s3", "gain on the position error")
        self.add_parameter("v_min", d.v_min, "m/s", "low-speed guard of the division by v in (34)")

    def make_controller(self) -> DFLLaw:
        v = self.values
        config = DFLConfig(k_a=v["k_a"], k_p=v["k_p"], k_d=v["k_d"], v_min=v["v_min"])
        return DFLLaw(config, self.reference(), self.model(), self.start_time)

    def advance(self, t: float, h: float) -> str | None:
        return None
