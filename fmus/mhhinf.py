"""MHHinfController: Algorithm 1 as an FMI 2.0 co-simulation slave (a thin adapter)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

from pythonfmu import DefaultExperiment

from fmu_controller.base import same_instant
from fmu_controller.config import RELAXATION_POLICIES, MHHinfConfig
from fmus.controller import ControllerSlave
from fmus.guard import non_negative

if TYPE_CHECKING:  # imported by make_controller: the class alone, whose variables a scenario's
    # check reads, then imports no solver (scipy, Clarabel)
    from fmu_controller.mh_hinf import MovingHorizonHinf

_C_UNITS = ("1/m", "1/m", "1/rad", "s/m", "s/rad")


def _check_relaxation(text: str) -> str | None:
    """None if ``text`` names a relaxation policy, else why not."""
    if text in RELAXATION_POLICIES:
        return None
    return f"expected one of {', '.join(RELAXATION_POLICIES)}, got {text!r}"


class MHHinfController(ControllerSlave):
    """The moving-horizon H∞ tracking controller of Chen et al. 2009, Algorithm 1.

    Solves the LMI problem (31) once per sampling instant k·Ts and applies
    u = K_k (ξ − ξ_d) + u_d (16) to the newest measurement at every communication
    point, never beyond tau_max. A step that would pass over a sampling instant is
    refused with fmi2Discard: the master's step must divide Ts.
    """

    description = (
        "Moving-horizon H-infinity tracking controller for a differential-drive robot (Chen et al. 2009)"
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=50.0, step_size=0.2)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        c = MHHinfConfig()
        self.add_parameter("Ts", c.Ts, "s", "sampling time of the LMI problem (31)")
        self.add_parameter("r_c", c.r_c, "1", "ellipsoid level r_c of (31a)")
        self.add_parameter("q1", c.q1, "1", "weight of r in the cost of (31)")
        self.add_parameter("q2", c.q2, "1", "weight of gamma^2 in the cost of (31)")
        self.add_parameter("tau_max", c.tau_max, "N.m", "torque limit the controller commands within")
        for j, (weight, unit) in enumerate(zip(c.c_weights, _C_UNITS, strict=True), start=1):
            self.add_parameter(
                f"c{j}", weight, unit, f"performance output weight C[{j},{j}] of (7b)", check=non_negative
            )
        self.add_integer_parameter(
            "umax_grid", c.umax_grid, "points on [t_k, t_k + Ts] for the minimum of (13)", 2
        )
        self.add_parameter("lmi_margin", c.lmi_margin, "1", "margin of the strict inequalities of (31)")
        self.add_parameter("eps_margin", c.eps_margin, "1", "relative slack on the least feasible r")
        self.add_parameter(
            "check_tol", c.check_tol, "1", "tolerance of the eigenvalue check of each solution"
        )
        self.add_string_parameter(
            "relaxation", c.relaxation,
            "how epsilon > 0 is chosen where epsilon = 0 is infeasible: " + ", ".join(RELAXATION_POLICIES)
            + " (least r times 1 + eps_margin; joint optimum of q1 r + q2 gamma^2, r free; "
            "epsilon = eps_step, 2 eps_step, ...)",
            _check_relaxation,
        )
        self.add_parameter("eps_step", c.eps_step, "1", "step of epsilon of the ladder policy")
        self.add_integer_parameter(
            "ladder_steps", c.ladder_steps, "rungs of the ladder policy after epsilon = 0", 1
        )
        self.add_integer_parameter(
            "sample_hold", 0,
            "1: between sampling instants the outputs of the last one are held (the paper's loop at "
            "any communication step, also where the master reads outputs before it sets inputs, as "
            "Jacobi masters do); 0: direct feedthrough at every communication point",
            0, maximum=1,
        )

    def model_tau_max(self) -> float:
        return self.values["tau_max"]

    def config(self) -> MHHinfConfig:
        v = self.values
        return MHHinfConfig(
            Ts=v["Ts"],
            r_c=v["r_c"],
            q1=v["q1"],
            q2=v["q2"],
            tau_max=v["tau_max"],
            c_weights=(v["c1"], v["c2"], v["c3"], v["c4"], v["c5"]),
            umax_grid=int(v["umax_grid"]),
            lmi_margin=v["lmi_margin"],
            eps_margin=v["eps_margin"],
            check_tol=v["check_tol"],
            relaxation=self.texts["relaxation"],
            eps_step=v["eps_step"],
            ladder_steps=int(v["ladder_steps"]),
        )

    def make_controller(self) -> MovingHorizonHinf:
        from fmu_controller.mh_hinf import MovingHorizonHinf

        return MovingHorizonHinf(self.config(), self.reference(), self.model(), self.start_time)

    @property
    def _mh(self) -> MovingHorizonHinf:
        """The controller, as the class that :meth:`make_controller` makes."""
        return cast("MovingHorizonHinf", self.controller)

    def hold_until(self) -> float | None:
        """With ``sample_hold`` = 1, the next sampling instant: the outputs are held until then."""
        if not self.values["sample_hold"]:
            return None
        return self._mh.next_sample_time()

    def advance(self, t: float, h: float) -> str | None:
        controller = self._mh
        t_next = controller.next_sample_time()  # the instant after the one just evaluated
        if t + h > t_next and not same_instant(t + h, t_next):
            return (
                f"step from t = {t:g} s by {h:g} s would pass over the sampling instant "
                f"t = {t_next:g} s: the communication step must divide Ts = {controller.config.Ts:g} s"
            )
        return None
