"""The prediction model: eq. (1) linearised along the reference, eqs. (7), (8), (11)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from plant_models.parameters import RobotParameters


@dataclass(frozen=True)
class ErrorModel:
    """The parts of the error model (7) that do not change along the reference.

    Attributes:
        B1: (5, 2) disturbance input matrix ∂f/∂w of (8).
        B2: (5, 2) control input matrix ∂f/∂u of (8).
        C: (5, 5) performance output matrix of (7b), diag(c_weights).
    D1 = D2 = 0 in Section IV and are not stored.
    """

    B1: np.ndarray
    B2: np.ndarray
    C: np.ndarray

    @classmethod
    def from_parameters(cls, p: RobotParameters, c_weights: Sequence[float]) -> ErrorModel:
        """Build B1, B2 of (8) from the robot's β and C = diag(c_weights)."""
        B1 = np.zeros((5, 2))
        B1[3, 0] = p.beta3
        B1[4, 1] = p.beta4
        B2 = np.zeros((5, 2))
        B2[3, :] = (p.beta1, p.beta1)
        B2[4, :] = (p.beta2, -p.beta2)
        return cls(B1=B1, B2=B2, C=np.diag(np.asarray(c_weights, dtype=float)))


def state_matrix(xi_d: np.ndarray) -> np.ndarray:
    """A(t) = ∂f/∂ξ of eq. (1) at the reference state, eq. (8) and Section IV.

    Args:
        xi_d: (5,) reference state [x_d, y_d, φ_d, v_d, ω_d].

    Returns:
        (5, 5) matrix A with A[0,2] = −v_d sin φ_d, A[0,3] = cos φ_d,
        A[1,2] = v_d cos φ_d, A[1,3] = sin φ_d, A[2,4] = 1, zeros elsewhere.
    """
    phi_d, v_d = float(xi_d[2]), float(xi_d[3])
    s, c = math.sin(phi_d), math.cos(phi_d)
    A = np.zeros((5, 5))
    A[0, 2] = -v_d * s
    A[0, 3] = c
    A[1, 2] = v_d * c
    A[1, 3] = s
    A[2, 4] = 1.0
    return A
