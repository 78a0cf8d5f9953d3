"""Instrumental variables against their batch formula, against least squares when the
instruments are the regressors, and against the errors-in-variables attenuation that
least squares suffers and they remove."""

import copy

import numpy as np
import pytest
from flutterscope.ident.iv import RecursiveInstrumentalVariables, batch_instrumental_variables
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.rls import RecursiveLeastSquares

from tests.reference_systems import (
    acceptance_run,
    add_noise,
    bah_section,
    correlated_regression,
    relative_error,
    run_setting,
    samples_of,
    white_force_response,
)


def delayed_instruments(regressors, own=()):
    """The instruments the estimator uses: each row's predecessor, ``own`` columns current."""
    instruments = regressors[:-1].copy()
    instruments[:, own] = regressors[1:, own]
    return instruments


@pytest.mark.parametrize("forgetting_factor", [1.0, 0.995])
def test_recursive_iv_equals_the_batch_formula_on_the_same_rows(forgetting_factor):
    regressors, targets = correlated_regression(3000, 8, 3, seed=5)
    own = [6, 7]
    ridge = 1e-14 * np.sum(regressors**2, axis=0)
    iv = RecursiveInstrumentalVariables(
        n_parameters=8, n_outputs=3, forgetting_factor=forgetting_factor,
        prior_information=ridge, own_instruments=own,
    ).update_many(regressors, targets)
    weights = forgetting_factor ** np.arange(len(targets) - 2, -1, -1.0)[:, None]
    instruments = weights * delayed_instruments(regressors, own)
    expected = np.linalg.solve(instruments.T @ regressors[1:], instruments.T @ targets[1:]).T
    assert iv.n_samples_seen_ == len(targets) - 1  # the first row only primes
    # Both solve normal equations of condition ~1e11 (random-walk columns; ~1e12 with the
    # ~200 effective rows of forgetting), summed in another order: round-off ~1e-8.
    assert relative_error(iv.coefficients_, expected) < 1e-6
    # The sandwich covariance, formed here from the rows themselves.
    inverse = np.linalg.inv(instruments.T @ regressors[1:])
    zz = (instruments / np.sqrt(weights)).T @ (instruments / np.sqrt(weights))
    assert relative_error(iv.covariance_, inverse @ zz @ inverse.T) < 1e-6


def test_the_batch_form_is_the_recursion_without_prior():
    regressors, targets = correlated_regression(2000, 6, 2, seed=11)
    recursive = RecursiveInstrumentalVariables(
        n_parameters=6, n_outputs=2, prior_information=1e-16, own_instruments=[5],
    ).update_many(regressors, targets)
    batch = batch_instrumental_variables(regressors, targets, own_instruments=[5])
    assert relative_error(recursive.coefficients_, batch) < 1e-6


def test_with_the_regressors_as_their_own_instruments_iv_is_least_squares():
    regressors, targets = correlated_regression(2000, 6, 2, seed=6)
    iv = RecursiveInstrumentalVariables(
        n_parameters=6, n_outputs=2, own_instruments=range(6)
    ).update_many(regressors, targets)
    rls = RecursiveLeastSquares(n_parameters=6, n_outputs=2).update_many(regressors[1:],
                                                                         targets[1:])
    assert relative_error(iv.coefficients_, rls.coefficients_) < 1e-8
    assert relative_error(iv.covariance_, rls.covariance_) < 1e-8
    factor = iv.parameter_covariance_factor()
    assert relative_error(factor @ factor.T, rls.parameter_covariance_) < 1e-6


@pytest.mark.parametrize("noise", [1e-2, 1e-9])
def test_residual_cost_is_the_rows_own_even_when_the_fit_is_nearly_exact(noise):
    # Formed from the sums, the cost of a nearly exact fit (noise 1e-9 of a signal ~10)
    # would be round-off; through the least-squares cost it keeps its digits.
    regressors, _ = correlated_regression(1500, 5, 2, seed=7)
    rng = np.random.default_rng(8)
    targets = regressors @ rng.standard_normal((2, 5)).T + noise * rng.standard_normal((1500, 2))
    iv = RecursiveInstrumentalVariables(n_parameters=5, n_outputs=2).update_many(regressors,
                                                                                 targets)
    residual = targets[1:] - regressors[1:] @ iv.coefficients_.T
    np.testing.assert_allclose(np.diag(iv.residual_cost_), np.sum(residual**2, axis=0),
                               rtol=1e-4)


def test_iv_removes_the_errors_in_variables_attenuation_of_least_squares():
    # y = a x0 + v, x = x0 + e, e white: least squares tends to a var(x0) / (var(x0) +
    # var(e)) (the textbook attenuation); the previous x is uncorrelated with e and v.
    rng = np.random.default_rng(9)
    n_samples, slope, pole = 200_000, 2.0, 0.95
    innovations = rng.standard_normal(n_samples)
    signal = np.empty(n_samples)
    signal[0] = 0.0
    for k in range(1, n_samples):
        signal[k] = pole * signal[k - 1] + innovations[k]
    signal_variance, noise_std = 1.0 / (1.0 - pole**2), 2.0
    measured = (signal + noise_std * rng.standard_normal(n_samples))[:, None]
    targets = (slope * signal + 0.1 * rng.standard_normal(n_samples))[:, None]
    least_squares = RecursiveLeastSquares(n_parameters=1, n_outputs=1).update_many(measured,
                                                                                   targets)
    iv = RecursiveInstrumentalVariables(n_parameters=1, n_outputs=1).update_many(measured,
                                                                                 targets)
    attenuated = slope * signal_variance / (signal_variance + noise_std**2)
    assert least_squares.coefficients_[0, 0] == pytest.approx(attenuated, rel=0.02)
    assert iv.coefficients_[0, 0] == pytest.approx(slope, rel=0.02)
    # ... and its standard deviation says how far it may be off.
    sigma = abs(iv.parameter_covariance_factor()[0, 0])
    assert abs(iv.coefficients_[0, 0] - slope) < 4 * sigma


def test_a_deep_copy_continues_exactly_like_the_original():
    regressors, targets = correlated_regression(600, 4, 2, seed=10)
    iv = RecursiveInstrumentalVariables(n_parameters=4, n_outputs=2).update_many(
        regressors[:300], targets[:300])
    twin = copy.deepcopy(iv)
    iv.update_many(regressors[300:], targets[300:])
    twin.update_many(regressors[300:], targets[300:])
    np.testing.assert_array_equal(iv.coefficients_, twin.coefficients_)
    np.testing.assert_array_equal(iv.sqrt_covariance_, twin.sqrt_covariance_)


def test_bad_inputs_name_what_was_expected():
    with pytest.raises(ValueError, match=r"RecursiveInstrumentalVariables.own_instruments: "
                                         r"expected regressor columns in \[0, 3\); "
                                         r"found \(3,\)"):
        RecursiveInstrumentalVariables(n_parameters=3, n_outputs=1, own_instruments=(3,))
    iv = RecursiveInstrumentalVariables(n_parameters=3, n_outputs=2)
    with pytest.raises(ValueError, match="regressor of 3 values and a target of 2; found 4 and 2"):
        iv.update(np.ones(4), np.ones(2))
    with pytest.raises(ValueError, match=r"RationalModel.regression: expected one "
                                         r"of \('least_squares', 'instrumental_variables'\); "
                                         r"found 'iv'"):
        RationalModel(regression="iv")._check_options()


def test_on_noisy_bah_runs_iv_removes_the_bias_that_least_squares_shows():
    # 1 % noise on every channel of the BAH wing (4 elastic modes, 3-lag Roger truth), 30
    # slowest periods, three seeds, against the exact flutter point (the truth system's
    # eigenvalues): least squares is biased by about +8 % (30 seeds: +7.7 %, its 95 %
    # interval covering none); IV's error is within three of its own standard deviations
    # (1.5 half-widths of its 95 % interval) on every seed, and a fraction of the bias
    # (30 seeds: +1.6 %). test_iv_removes_the_coefficient_bias_of_noise_on_q_at_the_truths_roots
    # isolates what IV itself removes.
    run = run_setting(bah_section(), upper=1e6)
    grid = np.linspace(0.0, 1.5 * run.flutter, 31)
    errors = {"least_squares": [], "instrumental_variables": []}
    for seed in range(3):
        signals = white_force_response(run.section, run.run_pressure, run.dt,
                                       np.random.default_rng(seed), 1, run.n_samples(30))
        noisy = samples_of(add_noise(signals, 0.01, np.random.default_rng(100 + seed)), run.dt)
        for regression, found in errors.items():
            model = RationalModel(regression=regression).fit(noisy, run.condition)
            prediction = predict(model, run.condition, grid, damping_intervals=False)
            error = prediction.flutter_dynamic_pressure - run.flutter
            found.append(error / run.flutter)
            if regression == "instrumental_variables":
                half_width = 0.5 * (prediction.flutter_high - prediction.flutter_low)
                assert abs(error) < 1.5 * half_width
    assert np.mean(errors["least_squares"]) > 0.025
    assert np.mean(np.abs(errors["instrumental_variables"])) < 0.4 * np.mean(
        errors["least_squares"])


@pytest.mark.parametrize("forgetting_factor", [1.0, 0.999])
def test_the_lag_gradient_is_that_of_the_recursive_iv_fit_at_moved_roots(forgetting_factor):
    # The interval moves the IV coefficients with the roots along d Theta / d ln beta; the
    # reference is a central difference of two independent fixed-root recursive IV fits.
    run = acceptance_run()
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(3), 1, run.n_samples(4))
    noisy = samples_of(add_noise(signals, 0.01, np.random.default_rng(4)), run.dt)
    options = {"regression": "instrumental_variables", "forgetting_factor": forgetting_factor}
    model = RationalModel(**options).fit(noisy, run.condition)
    estimate = model.lag_estimate_
    assert estimate.converged
    step = 1e-3
    for j, direction in enumerate(np.eye(estimate.lags.size)):
        moved = [RationalModel(lags=tuple(estimate.lags * np.exp(sign * step * direction)),
                               estimate_lags=False, **options).fit(noisy, run.condition)
                 for sign in (1.0, -1.0)]
        reference = (moved[0].coefficients_ - moved[1].coefficients_) / (2 * step)
        assert relative_error(estimate.coefficient_gradient[j], reference) < 1e-3


def test_a_regressor_without_a_correlated_instrument_is_reported_weak():
    # Column 2 moves only at the last row: least squares has its information, but no row
    # before any other is an instrument for it.
    regressors, targets = correlated_regression(400, 3, 1, seed=12)
    regressors[:, 2] = 0.0
    regressors[-1, 2] = 1.0
    iv = RecursiveInstrumentalVariables(n_parameters=3, n_outputs=1).update_many(regressors,
                                                                                 targets)
    assert iv.least_squares_.information_diagonal_[2] == pytest.approx(1.0)
    assert iv.instrument_reciprocal_condition_ < 1e-10
    smooth, _ = correlated_regression(400, 3, 1, seed=12)
    strong = RecursiveInstrumentalVariables(n_parameters=3, n_outputs=1).update_many(smooth,
                                                                                     targets)
    assert strong.instrument_reciprocal_condition_ > 1e-6


def test_iv_removes_the_coefficient_bias_of_noise_on_q_at_the_truths_roots():
    # Noise on q alone, lag roots fixed at the truth's: least squares' coefficients are
    # biased (several per cent in the flutter point, bench_ident_noise_channels); IV's are
    # not.
    run = run_setting(bah_section(), upper=1e6)
    grid = np.linspace(0.0, 1.5 * run.flutter, 31)
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(0), 1, run.n_samples(60))
    roots = run.section.lags
    noisy = dict(signals, q=add_noise({"q": signals["q"]}, 0.01, np.random.default_rng(1))["q"])
    errors = {}
    for regression in ("least_squares", "instrumental_variables"):
        model = RationalModel(lags=tuple(roots), estimate_lags=False, regression=regression)
        model.fit(samples_of(noisy, run.dt), run.condition)
        prediction = predict(model, run.condition, grid, damping_intervals=False)
        errors[regression] = prediction.flutter_dynamic_pressure / run.flutter - 1
        if regression == "instrumental_variables":
            assert prediction.flutter_low <= run.flutter <= prediction.flutter_high
    assert abs(errors["least_squares"]) > 0.03
    assert abs(errors["instrumental_variables"]) < 0.015
