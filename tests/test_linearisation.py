"""The linearisation (8) of the robot (1): A(t), B1, B2 are the Jacobians of (1), C = diag(c).

Written against the mutants of fmu_controller/linearisation.py that the other tests let live
(benchmarks/mutation.sh): A[1,2] = v_d / cos φ_d for v_d cos φ_d, and C built without
dtype=float (an integer or object C for weights that are not floats).
"""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest

from fmu_controller.linearisation import ErrorModel, state_matrix
from fmu_controller.lmi import LMIData, lmi_matrices
from plant_models import RobotParameters
from plant_models.robot import dynamics

EPS = np.finfo(float).eps
#: not the LABMATE robot: β1..β4 all different from the defaults and from each other
ROBOT = RobotParameters(m=37.0, I=3.3, b=0.11, l=0.42)

#: reference states [x_d, y_d, φ_d, v_d, ω_d]: φ_d in every quadrant and beside ±π (where
#: cos φ_d < 0 and a wrong sign or a division by cos shows), v_d of either sign, x_d, y_d, ω_d
#: all different from φ_d and v_d (an index slip reads the wrong one)
STATES = [
    (0.3, -1.2, 0.5, 0.7, 0.1),
    (2.0, 0.4, 2.6, 1.3, -0.4),
    (-1.1, 0.9, -2.2, 0.25, 0.8),
    (0.0, 0.0, -0.9, -0.6, 0.05),
    (1.7, -0.3, np.pi - 0.01, 0.9, -1.5),
    (-0.8, 2.5, -np.pi + 0.02, 2.1, 0.3),
]


def f(xi: np.ndarray, u: np.ndarray, w: np.ndarray, p: RobotParameters) -> np.ndarray:
    """Eq. (1) as ../shared/paper/NOTES.md restates it, in numpy so it takes complex arguments."""
    return np.array(
        [
            xi[3] * np.cos(xi[2]),
            xi[3] * np.sin(xi[2]),
            xi[4],
            p.beta1 * (u[0] + u[1]) + p.beta3 * w[0],
            p.beta2 * (u[0] - u[1]) + p.beta4 * w[1],
        ]
    )


def complex_step_jacobian(g, x: np.ndarray) -> np.ndarray:
    """∂g/∂x by the complex step Im g(x + i h e_j) / h: no difference is taken, so with h = 1e-30
    the truncation error (h² times a third derivative, ~1e-60 here) is far below round-off and
    the result is the derivative to a few ulps of each entry."""
    h = 1e-30
    x = np.asarray(x, dtype=complex)
    return np.stack([np.imag(g(x + 1j * h * e)) / h for e in np.eye(x.size)], axis=1)


def test_restated_eq_1_is_the_plant_model() -> None:
    """The f above is the plant's own (1) (math.cos against np.cos: a few ulps apart at most)."""
    rng = np.random.default_rng(8)
    for xi in STATES:
        u, w = rng.normal(size=2), rng.normal(size=2)
        want = dynamics(np.array(xi), u, w, ROBOT)
        assert np.allclose(f(np.array(xi), u, w, ROBOT), want, rtol=4 * EPS, atol=4 * EPS)


@pytest.mark.parametrize("xi_d", STATES)
def test_eq_8_is_the_jacobian_of_eq_1(xi_d: tuple[float, ...]) -> None:
    """A = ∂f/∂ξ, B2 = ∂f/∂u, B1 = ∂f/∂w at the reference (the inputs do not enter A: f is
    affine in u and w), every entry. Entries are products of at most two rounded factors
    (v_d, sin or cos), the complex step's the same up to the ulp in which libm and numpy's
    complex sin, cos may differ: 4 ulps of the largest entry bound the difference."""
    xi = np.array(xi_d)
    u, w = np.array([0.8, -1.9]), np.array([3.0, -0.7])
    A = complex_step_jacobian(lambda z: f(z, u, w, ROBOT), xi)
    B2 = complex_step_jacobian(lambda z: f(xi, z, w, ROBOT), u)
    B1 = complex_step_jacobian(lambda z: f(xi, u, z, ROBOT), w)
    model = ErrorModel.from_parameters(ROBOT, (2, 2, 0.7, 0.5, 0.5))
    got = state_matrix(xi)
    assert got.shape == (5, 5) and model.B1.shape == (5, 2) and model.B2.shape == (5, 2)
    tol = 4 * EPS * max(1.0, abs(xi[3]))
    np.testing.assert_allclose(got, A, rtol=0, atol=tol)
    tol_b = 4 * EPS * max(ROBOT.beta1, ROBOT.beta2, ROBOT.beta3, ROBOT.beta4)
    np.testing.assert_allclose(model.B2, B2, rtol=0, atol=tol_b)
    np.testing.assert_allclose(model.B1, B1, rtol=0, atol=tol_b)


@pytest.mark.parametrize("xi_d", STATES)
def test_position_rows_of_a_are_the_heading_frame(xi_d: tuple[float, ...]) -> None:
    """Rows x, y of A: a speed error moves the robot along its heading (A[:2,3] = the unit
    heading vector), a heading error moves it sideways at the reference speed (A[:2,2] =
    v_d times that vector turned by +90°). So |A[:2,2]| = |v_d| and the columns are
    orthogonal, whatever φ_d. Each entry carries ~1 ulp of rounding: 4 ulps bound the sums."""
    phi, v = xi_d[2], xi_d[3]
    A = state_matrix(np.array(xi_d))
    heading, sideways = A[:2, 3], A[:2, 2]
    assert np.allclose(heading, [np.cos(phi), np.sin(phi)], rtol=0, atol=4 * EPS)
    assert abs(heading @ heading - 1.0) <= 4 * EPS
    assert abs(sideways @ sideways - v * v) <= 4 * EPS * v * v
    assert abs(heading @ sideways) <= 4 * EPS * abs(v)
    assert np.allclose(sideways, v * np.array([-heading[1], heading[0]]), rtol=0, atol=4 * EPS * abs(v))


@pytest.mark.parametrize(
    "weights",
    [
        (2, 2, 1, 1, 1),  # ints: MHHinfConfig accepts them (math.isfinite, ≥ 0)
        np.array([3, 1, 0, 2, 5]),  # an integer array, a zero weight included
        tuple(Decimal(c) for c in ("2", "2", "0.7", "0.5", "0.5")),  # accepted by MHHinfConfig too
        tuple(Fraction(c) for c in ("2", "2", "7/10", "1/2", "1/2")),
    ],
    ids=["int", "int_array", "decimal", "fraction"],
)
def test_c_is_the_float_diagonal_for_any_numeric_weights(weights) -> None:
    """C of (7b) is the float64 diag(c) whatever number type the weights come in, and (12b)
    at a point is the one float weights give (an integer C cannot be scaled in place, and
    with an object C of Decimals, Q Cᵀ raises TypeError). float(c) is the value
    np.asarray(..., dtype=float) takes, so the comparisons are exact."""
    as_float = [float(c) for c in weights]
    model = ErrorModel.from_parameters(ROBOT, weights)
    assert model.C.dtype == np.float64
    assert np.array_equal(model.C, np.diag(as_float))
    reference = ErrorModel.from_parameters(ROBOT, as_float)
    rng = np.random.default_rng(31)
    M = rng.normal(size=(5, 5))
    Q, Y = M @ M.T + np.eye(5), rng.normal(size=(2, 5))
    data = LMIData(state_matrix(np.array(STATES[1])), rng.normal(size=5), np.array([1.5, 2.5]), None, 1.0)
    got = lmi_matrices(model, 1.0, data, Q, Y, 0.8, 1.1)["12b"]
    want = lmi_matrices(reference, 1.0, data, Q, Y, 0.8, 1.1)["12b"]
    assert np.array_equal(got, want)
