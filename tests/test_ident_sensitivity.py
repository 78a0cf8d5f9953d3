"""Exact root derivatives of the closed loop against central differences of its eigenvalues."""

from dataclasses import astuple
from functools import partial

import numpy as np
import pytest
from flutterscope.ident.closedloop import rational_eigenproblem
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.mimo import MimoModel
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.sensitivity import (
    left_null_vectors,
    null_vectors,
    rational_root_derivatives,
)
from flutterscope.model.statespace import RationalAerodynamics, damping_ratio_derivative
from flutterscope.wire.convert import run_description

from tests.finite_differences import finite_differences
from tests.reference_systems import (
    JONES_LAGS,
    Section,
    acceptance_run,
    add_noise,
    samples_of,
    typical_section,
    white_force_response,
)

#: Central-difference step, relative to the coefficients' size: on the Jones section both
#: its truncation and the eigenvalues' round-off (~1e-16 / 1e-6) stay below 1e-6 relative
#: (on 4 BAH modes the MIMO* derivatives want a smaller step).
STEP = 1e-6


@pytest.fixture(scope="module")
def run():
    return acceptance_run()


@pytest.fixture(scope="module")
def noisy_samples(run):
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(3), 1, run.n_samples(6))
    # (noise seed 7: its lag estimate converges; with seed 4's the data need two roots
    # but pin none, the start is held and the interval has no lag-root term to check)
    return samples_of(add_noise(signals, 0.01, np.random.default_rng(7)), run.dt)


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
    found_all = model.root_derivatives()(velocity, density, np.array(roots)).log_lags
    for root, found in zip(roots, found_all, strict=True):
        for j in range(lags.size):
            unit = np.zeros(lags.size)
            unit[j] = 1.0
            expected = central_difference(
                lambda h, unit=unit: model.eigenproblem(lags=lags * np.exp(h * unit)),
                root, velocity, density, STEP,
            )
            assert abs(found[j] - expected) < 1e-5 * max(abs(expected), 1e-3 * abs(root))


def _singular(size: int, count: int = 5) -> np.ndarray:
    """A stack of ``count`` complex ``size x size`` matrices of rank ``size - 1``."""
    rng = np.random.default_rng(size)
    tall = (rng.standard_normal((count, size, size - 1))
            + 1j * rng.standard_normal((count, size, size - 1)))
    return tall @ rng.standard_normal((count, size - 1, size))


@pytest.mark.parametrize("size", [2, 4])  # 2 x 2 in closed form, larger by the SVD
def test_null_vectors_of_singular_matrices_annihilate_them_from_both_sides(size):
    matrices = _singular(size)
    lefts, rights = null_vectors(matrices)
    for matrix, left, right in zip(matrices, lefts, rights, strict=True):
        assert np.linalg.norm(matrix @ right) < 1e-12 * np.linalg.norm(matrix)
        assert np.linalg.norm(left.conj() @ matrix) < 1e-12 * np.linalg.norm(matrix)
        assert abs(np.linalg.norm(left) - 1) < 1e-12 and abs(np.linalg.norm(right) - 1) < 1e-12


def test_null_vectors_of_the_zero_matrix_are_the_svds():
    # T = 0 at a double root of two equal undamped modes at q2 = 0: any vector, no NaN
    for zero in (np.zeros((1, 2, 2), dtype=complex), np.zeros((2, 2), dtype=complex)):
        left, _, right_h = np.linalg.svd(zero)
        svds = (left[..., :, -1], right_h[..., -1, :].conj())
        for found, expected in zip(null_vectors(zero), svds, strict=True):
            np.testing.assert_array_equal(found, expected)


def test_left_null_vectors_from_the_right_ones_are_the_svds_scaled_by_the_slope():
    matrices = _singular(4)
    rng = np.random.default_rng(1)
    slopes = rng.standard_normal((5, 4, 4)) + 1j * rng.standard_normal((5, 4, 4))
    lefts, rights = null_vectors(matrices)
    found = left_null_vectors(matrices, rights * np.exp(0.3j), slopes)  # any phase of x
    for matrix, slope, left, right, vector in zip(matrices, slopes, lefts, rights, found,
                                                  strict=True):
        assert np.linalg.norm(vector.conj() @ matrix) < 1e-12 * np.linalg.norm(matrix) * \
            np.linalg.norm(vector)
        # the SVD's unit left vector, scaled so that xl^H T' x = 1
        expected = left / (left.conj() @ slope @ (right * np.exp(0.3j))).conj()
        np.testing.assert_allclose(vector, expected, rtol=1e-12, atol=1e-12 * abs(expected).max())
    singular = np.zeros((1, 4, 4), dtype=complex)  # T' x = 0 too: a defective root
    assert left_null_vectors(singular, rights[:1], singular) is None


@pytest.mark.parametrize("name", ["rational", "mimo*"])
def test_intervals_equal_those_of_central_differences_along_the_covariance(
    run, noisy_samples, name
):
    # The whole chain after the derivatives (damping-ratio derivative, covariance factor,
    # lag roots with their refit, the flutter slope) against the method it replaced.
    model = MODELS[name]().fit(noisy_samples, run.condition)
    grid = np.linspace(0.0, 1.5 * run.flutter, 7)
    exact = predict(model, run.condition, grid)
    with finite_differences(relative_step=1e-4):
        reference = predict(model, run.condition, grid)
    if name == "rational":  # the lag roots' term is in the interval
        assert model.lag_estimate_.converged
    for high, nominal in (("damping_ratio_high", "damping_ratio"),
                          ("frequency_high", "frequency")):
        band, reference_band = (getattr(p, high) - getattr(p, nominal)
                                for p in (exact, reference))
        np.testing.assert_allclose(band[1:], reference_band[1:], rtol=1e-5)
        np.testing.assert_allclose(band[0], 0.0, atol=1e-12)  # q = 0: the structure alone
    width, reference_width = ((p.flutter_high - p.flutter_low) for p in (exact, reference))
    assert width == pytest.approx(reference_width, rel=1e-5)


def test_damping_ratio_derivative_is_that_of_zeta_of_lambda():
    roots = np.array([-0.3 + 2.0j, 0.1 + 0.5j, -1.5 + 0.0j])
    directions = np.array([1.0 + 0.0j, 0.3 - 0.7j, -0.2 + 0.4j])

    def zeta(root):
        return -root.real / abs(root)

    for root in roots:
        expected = [(zeta(root + 1e-7 * d) - zeta(root - 1e-7 * d)) / 2e-7 for d in directions]
        found = damping_ratio_derivative(np.array([root]), directions[None, :])[0]
        np.testing.assert_allclose(found, expected, rtol=1e-6, atol=1e-9)
    at_zero = damping_ratio_derivative(np.zeros(1, dtype=complex), np.ones((1, 2)))
    assert at_zero[0].tolist() == [0, 0]


def test_a_rigid_body_root_at_zero_dynamic_pressure_has_no_model_derivative():
    # Plunge without a spring: a double root at 0, defective, where the derivative's
    # denominator vanishes. At q = 0 the loop does not depend on the model: zeros, not NaN.
    section = typical_section(sigma=0.0)
    dt = 2 * np.pi / 40
    condition = section.condition(1.0, dt)
    signals = white_force_response(section, 1.0, dt, np.random.default_rng(0), 1, 4000)
    samples = samples_of(add_noise(signals, 0.01, np.random.default_rng(1)), dt)
    for model in (RationalModel(lags=tuple(JONES_LAGS), estimate_lags=False),
                  MimoModel(order=4)):
        model.fit(samples, condition)
        derivatives = model.root_derivatives()(condition.velocity, 0.0,
                                               np.array([0.0 + 0.0j, 1.0215j]))
        assert np.all(derivatives.coefficients == 0)
        prediction = predict(model, condition, np.linspace(0.0, 3.0, 4))
        assert np.all(np.isfinite(prediction.damping_ratio_low))
        assert np.all(np.isfinite(prediction.damping_ratio_high))


#: A 3-mode structure with small random Roger aerodynamics (two lags), stable at rest.
THREE_MODES = dict(mass=np.eye(3) + 0.05 * np.ones((3, 3)), damping=0.01 * np.eye(3),
                   stiffness=np.diag([1.0, 4.0, 9.0]) + 0.1 * np.ones((3, 3)),
                   reference_length=0.5, velocity=30.0)
THREE_MODE_ROGER = 0.01 * np.random.default_rng(5).standard_normal((5, 3, 3))
THREE_MODE_LAGS = np.array([0.2, 0.7])


def test_roger_derivatives_from_the_tracked_shapes_equal_those_of_the_svds():
    # Three modes: the left null vectors by the bordered solve on the eigenvectors' q parts
    # (a zero row: not known, by the SVD) against the SVDs of every root.
    condition = RunCondition(dynamic_pressure=0.5 * 1.2 * 30.0**2, density=1.2, dt=0.01,
                             **THREE_MODES)
    lags, roger = THREE_MODE_LAGS, THREE_MODE_ROGER
    eigenproblem = rational_eigenproblem(roger, lags, condition)
    roots, shapes, density = [], [], []
    for rho in (0.0, 0.6, 1.2, 2.4):
        values, vectors = eigenproblem(condition.velocity, rho)
        upper = values.imag > 0
        roots += list(values[upper])
        shapes += list(vectors[:, upper].T)
        density += [rho] * int(np.count_nonzero(upper))
    roots, shapes, density = np.array(roots), np.array(shapes), np.array(density)
    shapes[-1] = 0.0  # this one by the SVD, in the same call

    def derivatives(*shape):
        weights, values, log_lags, pressure = rational_root_derivatives(
            roger, lags, condition, condition.velocity, density, roots, *shape)
        # d lambda / d A_c[r, m]: the rank-one factors' product (each alone has a phase)
        return weights[:, None, :, None] * values[:, :, None, :], log_lags, pressure

    for by_svd, by_shape in zip(derivatives(), derivatives(shapes), strict=True):
        np.testing.assert_allclose(by_shape, by_svd, rtol=1e-10,
                                   atol=1e-10 * np.abs(by_svd).max())


def three_mode_section() -> Section:
    """:data:`THREE_MODES` as a section."""
    return Section(aerodynamics=RationalAerodynamics.from_roger(THREE_MODE_ROGER,
                                                                THREE_MODE_LAGS),
                   **THREE_MODES)


@pytest.mark.parametrize("section", [typical_section, three_mode_section])
def test_root_derivatives_use_the_shapes_given_exactly_where_the_model_says(section):
    # Arbitrary shapes leave the derivatives as without any, to the bit, where the model
    # says it does not use them (FIR: its null vectors are of [s, f]; the rational model of
    # 2 modes: closed forms); where it says it does (rational, 3 modes: the bordered solve
    # takes them for the SVDs) they change them (that the true shapes give the SVDs' result:
    # test_roger_derivatives_from_the_tracked_shapes_equal_those_of_the_svds).
    section = section()
    dt = 0.05
    condition = section.condition(0.5 * 1.2 * section.velocity**2 / 4, dt)
    signals = white_force_response(section, condition.dynamic_pressure, dt,
                                   np.random.default_rng(0), 1, 3000)
    samples = samples_of(add_noise(signals, 0.01, np.random.default_rng(1)), dt)
    n_modes = section.mass.shape[0]
    models = (RationalModel(lags=tuple(section.lags), estimate_lags=False),
              MimoModel(order=4), MimoModel(order=4, autoregressive=2))
    for model in models:
        model.fit(samples, condition)
        density = 1.5 * condition.density
        roots = model.eigenproblem()(condition.velocity, density)[0]
        roots = roots[roots.imag > 0]
        rng = np.random.default_rng(2)
        arbitrary = rng.standard_normal((len(roots), n_modes, 2)) @ np.array([1.0, 1j])
        derivatives = partial(model.root_derivatives(), condition.velocity, density, roots)
        if not model.root_derivatives_use_shapes(n_modes):
            for without, given in zip(astuple(derivatives()), astuple(derivatives(arbitrary)),
                                      strict=True):
                assert np.array_equal(given, without)
            continue
        # The rank-one factors' product (each alone has a phase)
        without, given = ((found.coefficients, found.log_lags, found.dynamic_pressure)
                          for found in (derivatives(), derivatives(arbitrary)))
        change = max(np.abs(by_shape - by_svd).max() / np.abs(by_svd).max()
                     for by_svd, by_shape in zip(without, given, strict=True))
        assert change > 1e-3  # the arbitrary shapes were used


def test_the_divergence_interval_equals_that_of_central_differences():
    # The section at a = 0.2 diverges before it flutters (tests/test_ident_prediction.py);
    # its identified model's divergence interval, from the real root's exact derivatives,
    # against central differences of that root's Re lambda along the covariance and in q.
    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.sweep import fit_table

    section = build_case("typical-section", {"a": 0.2, "e": 0.1})
    divergence = 0.24 / (2 * np.pi * 2 * 0.7)
    run = SimulationRun(section, fit_table(section).aerodynamics, SimulationSettings(
        dynamic_pressure=0.5 * divergence, n_steps=2000, seed=1), run_id="divergent")
    ((_, trajectory),) = list(run.chunks())
    condition = run_description(run.info).condition
    samples = Samples(dt=run.dt, q=trajectory.q, qdot=trajectory.qdot, force=trajectory.force,
                      qddot=trajectory.qddot)
    model = RationalModel().fit(samples, condition)
    grid = np.linspace(0.0, 4 * condition.dynamic_pressure, 41)
    exact = predict(model, condition, grid, damping_intervals=False)
    with finite_differences(relative_step=1e-4):
        reference = predict(model, condition, grid, damping_intervals=False)
    assert exact.divergence_dynamic_pressure == reference.divergence_dynamic_pressure
    assert exact.divergence_dynamic_pressure == pytest.approx(divergence, rel=0.05)
    width, reference_width = ((p.divergence_high - p.divergence_low) for p in (exact, reference))
    assert 0 < width == pytest.approx(reference_width, rel=1e-5)
