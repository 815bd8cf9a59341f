"""Physical parameters of the differential-drive robot of eq. (1)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotParameters:
    """Parameters of the robot model (1); defaults are the LABMATE robot of Section IV.

    Attributes:
        m: mass [kg].
        I: moment of inertia about the vertical axis [kg·m²].
        b: wheel radius [m].
        l: half the length of the rear wheel axis [m].
        tau_max: actuator limit |τ_j| ≤ tau_max of eq. (2) [N·m].
    """

    m: float = 80.0
    I: float = 2.0  # noqa: E741 - the paper's symbol
    b: float = 0.075
    l: float = 0.325  # noqa: E741 - the paper's symbol
    tau_max: float = 4.0

    def __post_init__(self) -> None:
        for name in ("m", "I", "b", "l", "tau_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and value < float("inf")):
                raise ValueError(f"RobotParameters.{name} must be a positive finite number, got {value!r}")

    @property
    def beta1(self) -> float:
        """β1 = 1/(b m) [1/(kg·m)]: torque sum to linear acceleration."""
        return 1.0 / (self.b * self.m)

    @property
    def beta2(self) -> float:
        """β2 = l/(b I) [1/(kg·m²)]: torque difference to angular acceleration."""
        return self.l / (self.b * self.I)

    @property
    def beta3(self) -> float:
        """β3 = 1/m [1/kg]: disturbance force w1 to linear acceleration."""
        return 1.0 / self.m

    @property
    def beta4(self) -> float:
        """β4 = 1/I [1/(kg·m²)]: disturbance torque w2 to angular acceleration."""
        return 1.0 / self.I
