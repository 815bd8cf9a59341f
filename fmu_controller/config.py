"""Tuning parameters of the two controllers, as frozen dataclasses with units."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields


def _check_positive(owner: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{type(owner).__name__}.{name} must be a positive finite number, got {value!r}")


#: The relaxation policies of S3 (MHHinfConfig.relaxation), in the order of the docs' table.
RELAXATION_POLICIES = ("least_r", "joint", "ladder")


@dataclass(frozen=True)
class MHHinfConfig:
    """Moving-horizon H∞ controller of Section III, Algorithm 1.

    Attributes:
        Ts: sampling time T at which the LMI problem (31) is solved [s].
        r_c: ellipsoid level r_c of (12c)/(31a) [-].
        q1: weight of r in the cost of (31) [-].
        q2: weight of γ² in the cost of (31) [-].
        c_weights: diagonal of the performance output matrix C of (7b), one per state
            [1/m, 1/m, 1/rad, s/m, s/rad]; Section IV uses (2, 2, 0.7, 0.5, 0.5).
        tau_max: torque limit the controller commands within [N·m].
        umax_grid: number of points on [t_k, t_k + Ts] on which the minimum of (13) is taken [-].
        lmi_margin: margin δ that makes the strict inequalities of (12b) and Q ≻ 0 numerical:
            (12b) ⪯ −δ I, Q ⪰ δ I [-].
        eps_margin: relative slack added to the least feasible r when ε > 0 is needed
            (policy "least_r") [-].
        check_tol: tolerance of the eigenvalue check of every accepted solution [-].
        relaxation: how S3 of Algorithm 1 chooses ε > 0 where ε = 0 gives no valid point, one
            of :data:`RELAXATION_POLICIES` (the algorithms: ``MovingHorizonHinf._solve``):
            "least_r", the least feasible r times (1 + eps_margin) (with eps_margin 1e-4,
            the controller before the policies, bitwise); "joint" (default), the joint
            optimum of q1 r + q2 γ² with r free; "ladder", the paper's ε = eps_step,
            2 eps_step, … up to ladder_steps rungs. Chosen by the table in
            docs/control_quality.md: the joint optimum has the smallest γ̄ (with least_r at
            eps_margin ≥ 0.05, equal tracking and torque) and the fewest solves.
        eps_step: the ladder's step Δε [-].
        ladder_steps: the ladder's number of rungs after ε = 0 [-].
    """

    Ts: float = 0.2
    r_c: float = 1.0
    q1: float = 2.0
    q2: float = 1.0
    c_weights: tuple[float, float, float, float, float] = (2.0, 2.0, 0.7, 0.5, 0.5)
    tau_max: float = 4.0
    umax_grid: int = 11
    lmi_margin: float = 1e-6
    eps_margin: float = 1e-4
    check_tol: float = 1e-7
    relaxation: str = "joint"
    eps_step: float = 0.1
    ladder_steps: int = 100

    def __post_init__(self) -> None:
        _check_positive(
            self, ("Ts", "r_c", "q1", "q2", "tau_max", "lmi_margin", "eps_margin", "check_tol", "eps_step")
        )
        if self.relaxation not in RELAXATION_POLICIES:
            choices = ", ".join(RELAXATION_POLICIES)
            raise ValueError(f"MHHinfConfig.relaxation must be one of {choices}, got {self.relaxation!r}")
        if not (isinstance(self.ladder_steps, int) and not isinstance(self.ladder_steps, bool)
                and self.ladder_steps >= 1):
            raise ValueError(f"MHHinfConfig.ladder_steps must be an integer ≥ 1, got {self.ladder_steps!r}")
        if (
            len(self.c_weights) != 5
            or not all(math.isfinite(c) and c >= 0 for c in self.c_weights)
            or not any(c > 0 for c in self.c_weights)
        ):
            raise ValueError(
                f"MHHinfConfig.c_weights must be 5 non-negative numbers, not all zero, got {self.c_weights!r}"
            )
        if not (isinstance(self.umax_grid, int) and self.umax_grid >= 2):
            raise ValueError(f"MHHinfConfig.umax_grid must be an integer ≥ 2, got {self.umax_grid!r}")


@dataclass(frozen=True)
class DFLConfig:
    """Dynamic feedback linearisation controller of eqs. (34)–(35).

    Attributes:
        k_a: gain on the acceleration error ẍ_d − ẍ [1/s].
        k_p: gain on the velocity error ẋ_d − ẋ [1/s²].
        k_d: gain on the position error x_d − x [1/s³].
        v_min: low-speed guard [m/s]: where |v| < v_min the division by v in (34)
            uses ±v_min instead, and the controller's status says so.
    """

    k_a: float = 4.0
    k_p: float = 6.0
    k_d: float = 4.0
    v_min: float = 0.05

    def __post_init__(self) -> None:
        _check_positive(self, tuple(f.name for f in fields(self)))


#: The gain sets of Fig. 4(b).
DFL_GAIN_SETS: dict[str, DFLConfig] = {
    "A": DFLConfig(k_a=4.0, k_p=6.0, k_d=4.0),
    "B": DFLConfig(k_a=4.0, k_p=10.0, k_d=4.0),
    "C": DFLConfig(k_a=4.0, k_p=4.0, k_d=4.0),
}
