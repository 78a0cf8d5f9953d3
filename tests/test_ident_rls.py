"""Recursive least squares in square-root form (Potter's per sample, the information factor's
per block) against batch least squares and each other; the rational regressor's rows against
the exact lag filter; the trusted Samples slice against validation."""

import copy

import numpy as np
import pytest
import scipy.integrate
from flutterscope.ident.data import Samples
from flutterscope.ident.regressors import RationalRegressor, build_regressors
from flutterscope.ident.rls import (
    BlockRecursiveLeastSquares,
    RecursiveLeastSquares,
    batch_least_squares,
)

from tests.reference_systems import correlated_regression, relative_error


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


@pytest.mark.parametrize("forgetting_factor", [1.0, 0.995])
def test_block_update_equals_potter_and_batch_least_squares(forgetting_factor):
    # The same rows through Potter's per-sample update, through the information factor's
    # QR per block, and through batch least squares (SVD): all three agree to 1e-10 (the
    # regression's condition number is ~1e5, so each is ~1e-11 from the exact solution).
    regressors, targets = correlated_regression(3000, 12, 3, seed=9)
    options = dict(n_parameters=12, n_outputs=3, forgetting_factor=forgetting_factor,
                   prior_information=1e-10)
    potter = RecursiveLeastSquares(**options).update_many(regressors, targets)
    block = BlockRecursiveLeastSquares(**options, block_rows=50)
    for row in range(len(targets)):  # one row at a time: full blocks and a held rest of 0
        block.update(regressors[row], targets[row])
    batch = batch_least_squares(regressors, targets, forgetting_factor=forgetting_factor,
                                ridge=1e-10)
    assert relative_error(block.coefficients_, batch) < 1e-10
    assert relative_error(block.coefficients_, potter.coefficients_) < 1e-10
    for name in ("residual_cost_", "information_", "covariance_", "information_diagonal_"):
        assert relative_error(getattr(block, name), getattr(potter, name)) < 1e-10, name
    assert block.effective_samples_ == pytest.approx(potter.effective_samples_, rel=1e-12)
    assert block.n_samples_seen_ == potter.n_samples_seen_ == 3000


def test_block_update_is_the_same_bit_for_bit_whatever_the_chunks_and_reads():
    # The blocks are cut at row counts from the start, and reading takes the held rows in
    # without changing the factor: chunks of any length, with reads between them, give the
    # numbers of one update of every row.
    regressors, targets = correlated_regression(1000, 6, 2, seed=10)
    whole = BlockRecursiveLeastSquares(n_parameters=6, n_outputs=2).update_many(regressors,
                                                                               targets)
    chunked = BlockRecursiveLeastSquares(n_parameters=6, n_outputs=2)
    rng = np.random.default_rng(11)
    cuts = np.unique(rng.integers(1, 1000, 40))
    for start, end in zip(np.r_[0, cuts], np.r_[cuts, 1000], strict=True):
        chunked.update_many(regressors[start:end], targets[start:end])
        _ = chunked.coefficients_, chunked.information_, chunked.residual_cost_
    for name in ("coefficients_", "sqrt_covariance_", "residual_cost_", "information_"):
        np.testing.assert_array_equal(getattr(chunked, name), getattr(whole, name))
    held = BlockRecursiveLeastSquares(n_parameters=6, n_outputs=2).update_many(
        regressors[:1000 - 37], targets[:1000 - 37])  # 963 rows: 7 full blocks and 67 held
    assert relative_error(held.coefficients_, batch_least_squares(
        regressors[:963], targets[:963], ridge=1e-8)) < 1e-10


def test_block_update_says_a_regressor_never_excited_has_no_information():
    regressors, targets = correlated_regression(300, 4, 1, seed=12)
    regressors[:, 2] = 0.0
    block = BlockRecursiveLeastSquares(n_parameters=4, n_outputs=1, block_rows=64)
    block.update_many(regressors, targets)
    assert block.information_diagonal_[2] == 0.0
    assert np.all(block.information_diagonal_[[0, 1, 3]] > 0)
    with pytest.raises(ValueError, match=r"BlockRecursiveLeastSquares.block_rows: expected an "
                                         r"integer >= 1; found 0"):
        BlockRecursiveLeastSquares(n_parameters=4, n_outputs=1, block_rows=0)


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
        ({"forgetting_factor": 1.5}, r"RecursiveLeastSquares.forgetting_factor: expected a "
                                     r"finite number in \(0, 1\] \[-\]; found 1.5"),
        ({"prior_information": -1.0}, r"RecursiveLeastSquares.prior_information: expected "
                                      r"finite numbers > 0 \[-\] .*; found -1.0"),
        ({"n_parameters": 0}, r"RecursiveLeastSquares.n_parameters: expected an integer >= 1; "
                              r"found 0"),
        ({"n_outputs": 2.0}, r"RecursiveLeastSquares.n_outputs: expected an integer >= 1; "
                             r"found 2.0"),
    ],
)
def test_bad_options_name_the_parameter_and_the_value(options, message):
    with pytest.raises(ValueError, match=message):
        RecursiveLeastSquares(**{"n_parameters": 2, "n_outputs": 1, **options})


def test_residual_variance_before_enough_samples_says_how_many_are_needed():
    rls = RecursiveLeastSquares(n_parameters=3, n_outputs=1).update(np.ones(3), np.ones(1))
    with pytest.raises(ValueError, match="more than 3 effective samples; found 1.0"):
        _ = rls.residual_variance_


def test_update_rejects_a_regressor_or_target_of_the_wrong_length():
    rls = RecursiveLeastSquares(n_parameters=3, n_outputs=2)
    with pytest.raises(ValueError, match="regressor of 3 values and a target of 2; found 4 and 2"):
        rls.update(np.ones(4), np.ones(2))
    with pytest.raises(ValueError, match="found 3 and 1"):
        rls.update(np.ones(3), np.ones(1))


@pytest.mark.parametrize("fit", [RecursiveLeastSquares, BlockRecursiveLeastSquares])
def test_learned_matrices_are_read_only(fit):
    rls = fit(n_parameters=3, n_outputs=2).update(np.ones(3), np.ones(2))
    for matrix in (rls.coefficients_, rls.sqrt_covariance_):
        with pytest.raises(ValueError, match="read-only"):
            matrix[0, 0] = 1.0


def lag_state_by_quadrature(velocity, rate, end):
    """``y(end) = int_0^end e^(-rate (end - s)) q'(s) ds``: the lag filter from rest."""
    return scipy.integrate.quad(lambda s: np.exp(-rate * (end - s)) * velocity(s), 0.0, end,
                                epsabs=1e-14, epsrel=1e-13)[0]


@pytest.mark.parametrize("use_acceleration", [True, False])
def test_rational_regressor_rows_equal_the_exact_lag_filter(use_acceleration):
    # The cubic hold is exact for a cubic q', the first-order hold for a linear one; the
    # reference integrates y' = q' - (V/b) beta y by quadrature of its convolution integral.
    lags, time_scale, dt, dynamic_pressure = np.array([0.05, 0.7]), 0.02, 0.004, 800.0
    degree = 3 if use_acceleration else 1
    rng = np.random.default_rng(5)
    velocities = [np.polynomial.Polynomial(rng.standard_normal(degree + 1)) for _ in range(2)]
    builder = RationalRegressor(n_modes=2, lags=lags, use_acceleration=use_acceleration,
                                time_scale=time_scale, dynamic_pressure=dynamic_pressure, dt=dt)
    times = dt * np.arange(60)
    qdot = np.stack([v(times) for v in velocities], axis=1)
    qddot = np.stack([v.deriv()(times) for v in velocities], axis=1)
    q = np.stack([v.integ()(times) for v in velocities], axis=1)
    force = rng.standard_normal(q.shape)
    regressors, targets = build_regressors(
        builder, Samples(dt=dt, q=q, qdot=qdot, qddot=qddot, force=force)
    )
    n_direct = 2 + int(use_acceleration)
    direct = [q, time_scale * qdot, time_scale**2 * qddot][:n_direct]
    np.testing.assert_array_equal(regressors[:, : 2 * n_direct], np.hstack(direct))
    np.testing.assert_allclose(targets, force / dynamic_pressure, rtol=1e-15, atol=0)
    lag_part = regressors[:, 2 * n_direct :].reshape(len(times), len(lags), 2)
    for k in (0, 1, 17, 59):
        for j, beta in enumerate(lags):
            for mode, velocity in enumerate(velocities):
                expected = lag_state_by_quadrature(velocity, beta / time_scale, times[k])
                assert abs(lag_part[k, j, mode] - expected) < 1e-12 * (1 + abs(expected))
    assert builder.names[2 * n_direct] == "y(beta=0.05)[0]"


def test_sliced_samples_equal_the_validated_construction_bit_for_bit():
    rng = np.random.default_rng(6)
    signals = {name: rng.standard_normal((20, 3)) for name in ("q", "qdot", "qddot", "force")}
    samples = Samples(dt=0.01, **signals)
    for index in (slice(4, 5), slice(2, 17, 3), slice(15, 3, -2), slice(30, 40)):
        rows = samples[index]
        validated = Samples(dt=0.01, **{name: value[index] for name, value in signals.items()})
        assert rows.dt == validated.dt and type(rows.dt) is type(validated.dt)
        for name in signals:
            found, expected = getattr(rows, name), getattr(validated, name)
            assert found.dtype == expected.dtype
            np.testing.assert_array_equal(found, expected, strict=True)
    without_acceleration = Samples(dt=0.01, q=signals["q"], qdot=signals["qdot"],
                                   force=signals["force"])
    assert without_acceleration[1:2].qddot is None


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"force": [[1.0, np.nan]]}, r"Samples.force: expected finite values; found NaN"),
        ({"q": [np.inf, 1.0]}, r"Samples.q: expected finite values; found NaN or infinity"),
        ({"qddot": [[0.0, -np.inf]]},
         r"Samples.qddot: expected finite values; found NaN or infinity"),
        ({"dt": "fast"}, r"Samples.dt: expected a finite number > 0 \[s\]; found 'fast'"),
        ({"dt": -0.1}, r"Samples.dt: expected a finite number > 0 \[s\]; found -0.1"),
        ({"qdot": [1.0, 2.0, 3.0]}, r"Samples.qdot: expected 2 columns .* found shape \(1, 3\)"),
    ],
)
def test_public_samples_construction_still_validates_every_field(fields, message):
    values = {"dt": 0.01, "q": [1.0, 2.0], "qdot": [0.0, 0.0], "force": [[0.5, 0.5]]}
    with pytest.raises(ValueError, match=message):
        Samples(**(values | fields))


@pytest.mark.parametrize("fit", [RecursiveLeastSquares, BlockRecursiveLeastSquares])
def test_a_deep_copy_continues_exactly_like_the_original(fit):
    # The update works on preallocated buffers in place: a copy must own its own.
    regressors, targets = correlated_regression(300, 6, 2, seed=7)
    original = fit(n_parameters=6, n_outputs=2)
    original.update_many(regressors[:100], targets[:100])
    twin = copy.deepcopy(original)
    original.update_many(regressors[100:], targets[100:])
    twin.update_many(regressors[100:], targets[100:])
    np.testing.assert_array_equal(twin.coefficients_, original.coefficients_)
    np.testing.assert_array_equal(twin.sqrt_covariance_, original.sqrt_covariance_)
    np.testing.assert_array_equal(twin.residual_cost_, original.residual_cost_)
    builder = RationalRegressor(n_modes=1, lags=np.array([0.2]), use_acceleration=True,
                                time_scale=0.1, dynamic_pressure=1.0, dt=0.01)
    signals = np.random.default_rng(8).standard_normal((40, 4, 1))
    for sample in signals[:20]:
        builder.push(*sample)
    builder_twin = copy.deepcopy(builder)
    for sample in signals[20:]:
        np.testing.assert_array_equal(builder_twin.push(*sample)[0], builder.push(*sample)[0])
