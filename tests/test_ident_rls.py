"""Recursive least squares in square-root form against batch least squares."""

import numpy as np
import pytest
from flutterscope.ident.rls import RecursiveLeastSquares, batch_least_squares


def correlated_regression(n_samples, n_parameters, n_outputs, seed=0):
    """Smooth, correlated regressors of very different scales, like sampled motion."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.standard_normal(n_samples + n_parameters), axis=0)
    regressors = np.stack([walk[i : i + n_samples] for i in range(n_parameters)], axis=1)
    regressors *= np.logspace(-3, 1, n_parameters)
    coefficients = rng.standard_normal((n_outputs, n_parameters))
    targets = regressors @ coefficients.T + 0.01 * rng.standard_normal((n_samples, n_outputs))
    return regressors, targets


def relative_error(found, expected):
    return np.max(np.abs(found - expected)) / np.max(np.abs(expected))


@pytest.mark.parametrize("forgetting_factor", [1.0, 0.995])
def test_rls_equals_batch_least_squares_with_the_same_ridge(forgetting_factor):
    regressors, targets = correlated_regression(3000, 12, 3)
    ridge = 1e-10
    rls = RecursiveLeastSquares(
        n_parameters=12, n_outputs=3, forgetting_factor=forgetting_factor, prior_information=ridge
    ).update_many(regressors, targets)
    expected = batch_least_squares(
        regressors, targets, forgetting_factor=forgetting_factor, ridge=ridge
    )
    assert relative_error(rls.coefficients_, expected) < 1e-8
    weights = forgetting_factor ** np.arange(len(targets) - 1, -1, -1.0)
    residual = targets - regressors @ expected.T
    ridge_weight = ridge * forgetting_factor ** len(targets)
    cost = (residual * weights[:, None]).T @ residual + ridge_weight * expected @ expected.T
    assert relative_error(rls.residual_cost_, cost) < 1e-8
    information = (regressors * weights[:, None]).T @ regressors + ridge_weight * np.eye(12)
    assert relative_error(rls.information_, information) < 1e-8


def test_rls_with_negligible_prior_equals_plain_least_squares():
    regressors, targets = correlated_regression(2000, 8, 2, seed=1)
    prior = 1e-12 * np.sum(regressors[:8] ** 2, axis=0)
    rls = RecursiveLeastSquares(n_parameters=8, n_outputs=2, prior_information=prior)
    rls.update_many(regressors, targets)
    assert relative_error(rls.coefficients_, batch_least_squares(regressors, targets)) < 1e-8


def test_one_gain_serves_every_output_like_separate_fits():
    regressors, targets = correlated_regression(500, 6, 4, seed=2)
    shared = RecursiveLeastSquares(n_parameters=6, n_outputs=4).update_many(regressors, targets)
    for output in range(4):
        alone = RecursiveLeastSquares(n_parameters=6, n_outputs=1)
        alone.update_many(regressors, targets[:, output : output + 1])
        np.testing.assert_allclose(shared.coefficients_[output], alone.coefficients_[0],
                                   rtol=1e-12, atol=0)


@pytest.mark.parametrize("forgetting_factor", [1.0, 0.999])
def test_covariance_stays_symmetric_positive_definite_over_1e5_updates(forgetting_factor):
    # 1e5 here (about 1.5 s); bench/bench_ident_rls.py runs the 1e6-update check.
    rng = np.random.default_rng(3)
    n_samples = 100_000
    regressors = rng.standard_normal((n_samples, 4)) * [1.0, 1e-2, 1e2, 1.0]
    regressors[:, 3] = regressors[:, 0] + 1e-3 * regressors[:, 3]  # nearly collinear pair
    targets = regressors @ np.array([[1.0, -2.0, 0.5, 3.0]]).T
    rls = RecursiveLeastSquares(
        n_parameters=4, n_outputs=1, forgetting_factor=forgetting_factor
    ).update_many(regressors, targets)
    covariance = rls.covariance_
    np.testing.assert_array_equal(covariance, covariance.T)
    np.linalg.cholesky(covariance)  # raises unless positive definite
    assert np.min(np.linalg.eigvalsh(covariance)) > 0
    weights = forgetting_factor ** np.arange(n_samples - 1, -1, -1.0)
    information = (regressors * weights[:, None]).T @ regressors
    assert relative_error(rls.information_, information) < 1e-8


def test_parameter_covariance_is_residual_variance_times_inverse_information():
    regressors, targets = correlated_regression(400, 5, 2, seed=4)
    rls = RecursiveLeastSquares(n_parameters=5, n_outputs=2).update_many(regressors, targets)
    factor = rls.parameter_covariance_factor()
    expected = np.kron(rls.residual_variance_, np.linalg.inv(rls.information_))
    assert relative_error(factor @ factor.T, expected) < 1e-8
    theta = rls.coefficients_
    residual = targets - regressors @ theta.T
    cost = residual.T @ residual + 1e-8 * theta @ theta.T  # the default ridge is in the cost
    np.testing.assert_allclose(rls.residual_variance_, cost / (400 - 5), rtol=1e-8)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"forgetting_factor": 1.5}, r"'forgetting_factor' parameter must be positive and at "),
        ({"prior_information": -1.0}, r"'prior_information' parameter must be positive"),
    ],
)
def test_bad_options_name_the_parameter_and_the_value(options, message):
    with pytest.raises(ValueError, match=message):
        RecursiveLeastSquares(n_parameters=2, n_outputs=1, **options)


def test_residual_variance_before_enough_samples_says_how_many_are_needed():
    rls = RecursiveLeastSquares(n_parameters=3, n_outputs=1).update(np.ones(3), np.ones(1))
    with pytest.raises(ValueError, match="more than 3 effective samples; found 1.0"):
        _ = rls.residual_variance_
