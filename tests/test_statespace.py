"""The state-space form of rational aerodynamics against the formulas it encodes."""

import numpy as np
from flutterscope.model.statespace import (
    RationalAerodynamics,
    aeroelastic_system,
    modal_eigenvalue,
    modal_properties,
)


def random_roger(n_modes: int, lags: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(3 + len(lags), n_modes, n_modes))


def test_roger_state_space_evaluates_to_roger_formula_on_frequency_axis():
    lags = np.array([0.1, 0.4])
    coefficients = random_roger(3, lags)
    k = np.array([0.01, 0.3, 1.7])
    # method.md 2.1: at p = ik the lag term is (k^2 + i k beta) / (k^2 + beta^2).
    expected = (
        coefficients[0]
        + 1j * k[:, None, None] * coefficients[1]
        - (k**2)[:, None, None] * coefficients[2]
    )
    for beta, a in zip(lags, coefficients[3:], strict=True):
        expected = expected + ((k**2 + 1j * k * beta) / (k**2 + beta**2))[:, None, None] * a
    aerodynamics = RationalAerodynamics.from_roger(coefficients, lags)
    np.testing.assert_allclose(aerodynamics.evaluate(1j * k), expected, rtol=1e-12, atol=1e-12)


def test_system_eigenvalues_are_roots_of_the_flutter_determinant():
    rng = np.random.default_rng(3)
    n_modes = 2
    mass = np.diag([2.0, 1.0])
    stiffness = np.diag([50.0, 300.0])
    damping = 0.01 * stiffness
    lags = np.array([0.2])
    aerodynamics = RationalAerodynamics.from_roger(0.1 * rng.normal(size=(4, 2, 2)), lags)
    b, velocity, dynamic_pressure = 0.5, 30.0, 40.0
    eigenvalues = np.linalg.eigvals(
        aeroelastic_system(mass, damping, stiffness, aerodynamics, b, velocity, dynamic_pressure)
    )
    assert eigenvalues.shape == (2 * n_modes + n_modes * len(lags),)
    for lam in eigenvalues:
        q_of_p = aerodynamics.evaluate(np.array([lam * b / velocity]))[0]
        flutter_matrix = lam**2 * mass + lam * damping + stiffness - dynamic_pressure * q_of_p
        # Smallest singular value relative to the matrix norm: zero at a root.
        singular_values = np.linalg.svd(flutter_matrix, compute_uv=False)
        assert singular_values[-1] / singular_values[0] < 1e-9


def test_modal_properties_follow_the_stable_positive_convention():
    frequency, damping_ratio = modal_properties(np.array([-1 + 10j, 2 - 5j, 0.0]))
    np.testing.assert_allclose(frequency, [10.0, 5.0, 0.0])
    np.testing.assert_allclose(damping_ratio, [1 / np.sqrt(101), -2 / np.sqrt(29), 0.0])


def test_modal_eigenvalue_inverts_modal_properties_for_oscillatory_roots():
    roots = np.array([-0.3 + 2.0j, 0.05 + 7.0j, -4.0 + 1.0j])
    frequency, damping_ratio = modal_properties(roots)
    np.testing.assert_allclose(modal_eigenvalue(frequency, damping_ratio), roots, rtol=1e-12)
