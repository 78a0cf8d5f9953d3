"""Exact root derivatives of the closed loop against central differences of its eigenvalues."""

import numpy as np
import pytest
from flutterscope.ident.models import MimoModel, RationalModel
from flutterscope.ident.sensitivity import null_vectors
from ident_simulation import acceptance_run, add_noise, samples_of, white_force_response

#: Central-difference step, relative to the coefficients' size (truncation ~1e-12, round-off
#: of the eigenvalues ~1e-16 / 1e-6).
STEP = 1e-6


@pytest.fixture(scope="module")
def run():
    return acceptance_run()


@pytest.fixture(scope="module")
def noisy_samples(run):
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(3), 1, run.n_samples(6))
    return samples_of(add_noise(signals, 0.01, np.random.default_rng(4)), run.dt)


def nearest(roots, target):
    return roots[np.argmin(np.abs(roots - target))]


def structural_roots(eigenproblem, velocity, density, run):
    """The closed loop's roots nearest the section's own modes at this condition."""
    roots = eigenproblem(velocity, density)[0]
    exact = run.section.structural_eigenvalues(0.5 * density * velocity**2)
    return [nearest(roots, target) for target in exact]


def central_difference(make_eigenproblem, root, velocity, density, step):
    """``(lambda(+step) - lambda(-step)) / (2 step)`` of the root nearest ``root``."""
    plus = nearest(make_eigenproblem(step)(velocity, density)[0], root)
    minus = nearest(make_eigenproblem(-step)(velocity, density)[0], root)
    return (plus - minus) / (2 * step)


MODELS = {
    "rational": lambda: RationalModel(),
    "rational without q''": lambda: RationalModel(use_acceleration=False),
    "mimo": lambda: MimoModel(order=4),
    "mimo*": lambda: MimoModel(order=4, autoregressive=2),
    "mimo0": lambda: MimoModel(order=1),
}


@pytest.mark.parametrize("name", MODELS)
def test_root_derivatives_match_central_differences_of_the_closed_loop(
    run, noisy_samples, name
):
    model = MODELS[name]().fit(noisy_samples, run.condition)
    velocity, density = run.condition.velocity, 1.6 * run.condition.density  # q2 != q1
    coefficients = model.coefficients_
    size = np.linalg.norm(coefficients)
    roots = structural_roots(model.eigenproblem(), velocity, density, run)
    found_all = model.root_derivatives()(velocity, density, np.array(roots))  # all at once
    for k, root in enumerate(roots):
        expected = np.zeros(coefficients.shape, dtype=complex)
        for index in np.ndindex(coefficients.shape):
            unit = np.zeros(coefficients.shape)
            unit[index] = 1.0
            expected[index] = central_difference(
                lambda h, unit=unit: model.eigenproblem(coefficients + h * unit),
                root, velocity, density, STEP * size,
            )
        scale = np.abs(expected).max()
        assert scale > 0
        np.testing.assert_allclose(found_all.coefficients[k], expected, rtol=0,
                                   atol=1e-5 * scale)
        pressure_step = STEP * 0.5 * density * velocity**2
        expected_pressure = central_difference(
            lambda h: lambda v, rho: model.eigenproblem()(v, rho + 2 * h / v**2),
            root, velocity, density, pressure_step,
        )
        found_pressure = found_all.dynamic_pressure[k]
        assert abs(found_pressure - expected_pressure) < 1e-5 * abs(expected_pressure)


def test_lag_root_derivatives_match_central_differences_in_ln_beta(run, noisy_samples):
    model = RationalModel().fit(noisy_samples, run.condition)
    velocity, density = run.condition.velocity, 1.6 * run.condition.density
    lags = model.lags_
    assert lags.size >= 1
    roots = structural_roots(model.eigenproblem(), velocity, density, run)
    for root in roots:
        found = model.root_derivatives()(velocity, density, np.array([root])).log_lags[0]
        for j in range(lags.size):
            unit = np.zeros(lags.size)
            unit[j] = 1.0
            expected = central_difference(
                lambda h, unit=unit: model.eigenproblem(lags=lags * np.exp(h * unit)),
                root, velocity, density, STEP,
            )
            assert abs(found[j] - expected) < 1e-5 * max(abs(expected), 1e-3 * abs(root))


def test_null_vectors_of_singular_matrices_annihilate_them_from_both_sides():
    rng = np.random.default_rng(0)
    tall = rng.standard_normal((5, 4, 3)) + 1j * rng.standard_normal((5, 4, 3))
    matrices = tall @ rng.standard_normal((5, 3, 4))  # complex, rank 3, a stack of five
    lefts, rights = null_vectors(matrices)
    for matrix, left, right in zip(matrices, lefts, rights, strict=True):
        assert np.linalg.norm(matrix @ right) < 1e-12 * np.linalg.norm(matrix)
        assert np.linalg.norm(left.conj() @ matrix) < 1e-12 * np.linalg.norm(matrix)
        assert abs(np.linalg.norm(left) - 1) < 1e-12 and abs(np.linalg.norm(right) - 1) < 1e-12
