"""The LMI problem (31): solutions pass the eigenvalue check, bad ones are caught."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import HinfLMI, LMIData
from fmu_controller.reference import EightReference
from plant_models import RobotParameters

P = RobotParameters()
XE0 = np.array([0.0, -1.0, np.pi / 10, 0.6, 0.4])


@pytest.fixture(scope="module")
def lmi() -> HinfLMI:
    return HinfLMI(ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5)), 1.0, 2.0, 1.0, 1e-6, 1e-7)


def data_at(t: float, x_e: np.ndarray, r_max: float | None, dissipation: float | None = None) -> LMIData:
    xi_d, u_d = EightReference(P).at(t)
    return LMIData(state_matrix(xi_d), x_e, 4.0 - np.abs(u_d), dissipation, r_max)


def test_error_model_matches_eq_8() -> None:
    em = ErrorModel.from_parameters(P, (2, 2, 0.7, 0.5, 0.5))
    assert np.allclose(em.B2[3], [P.beta1, P.beta1]) and np.allclose(em.B2[4], [P.beta2, -P.beta2])
    assert np.allclose(em.B1[3:], [[P.beta3, 0], [0, P.beta4]]) and not em.B1[:3].any()
    A = state_matrix(np.array([0.0, 0.0, 0.5, 0.3, 0.1]))
    assert A[0, 2] == pytest.approx(-0.3 * np.sin(0.5)) and A[1, 3] == pytest.approx(np.sin(0.5))
    assert A[2, 4] == 1.0 and np.count_nonzero(A) == 5


def test_small_error_is_feasible_without_relaxation(lmi: HinfLMI) -> None:
    data = data_at(3.0, np.array([0.01, -0.02, 0.01, 0.0, 0.01]), r_max=1.0)
    sol = lmi.solve(data)
    assert sol.ok and lmi.check_solution(data, sol) == []
    assert sol.r <= 1.0 + 1e-7 and sol.g > 0
    # (31a): x_eᵀ Q⁻¹ x_e ≤ r, and (12d): |K x| ≤ u_max on the ellipsoid x_eᵀ Q⁻¹ x ≤ r_c
    Q_inv = np.linalg.inv(sol.Q)
    assert data.x_e @ Q_inv @ data.x_e <= sol.r * (1 + 1e-6)
    K = sol.Y @ Q_inv
    bound = np.sqrt(np.einsum("ij,jk,ik->i", K, sol.Q, K) * 1.0)  # max |K_j x| over xᵀQ⁻¹x ≤ r_c
    assert np.all(bound <= data.u_max * (1 + 1e-6))


def test_paper_initial_error_needs_relaxation_and_least_r_gives_it(lmi: HinfLMI) -> None:
    strict = data_at(0.0, XE0, r_max=1.0)
    assert lmi.solve(strict).status == "infeasible"
    least = lmi.solve(replace(strict, r_max=None))
    assert least.ok and least.r > 1.0
    relaxed = replace(strict, r_max=least.r * (1 + 1e-4))
    sol = lmi.solve(relaxed)
    assert sol.ok and lmi.check_solution(relaxed, sol) == []
    # nothing below the least r is accepted; well below it, infeasibility is certified
    # (near the boundary Clarabel may stop with a numerical error instead)
    for factor in (0.9, 0.97, 0.999):
        below = replace(strict, r_max=least.r * factor)
        sol = lmi.solve(below)
        assert not sol.ok or lmi.check_solution(below, sol) != []
    for factor in (0.5, 0.8):
        assert lmi.solve(replace(strict, r_max=least.r * factor)).status == "infeasible"


def test_check_rejects_a_perturbed_solution(lmi: HinfLMI) -> None:
    data = data_at(3.0, np.array([0.01, -0.02, 0.01, 0.0, 0.01]), r_max=1.0)
    sol = lmi.solve(data)
    assert lmi.check_solution(data, replace(sol, Y=sol.Y * 50)) != []  # breaks (12d)
    assert lmi.check_solution(data, replace(sol, g=sol.g * 1e-3)) != []  # breaks (12b)
    assert lmi.check_solution(data, replace(sol, r=2.0)) != []  # breaks r ≤ r_c
    assert any("12e" in v for v in lmi.check_solution(replace(data, dissipation=1e-9), sol))
