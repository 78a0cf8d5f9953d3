"""Lag roots estimated by variable projection, on the exactly simulated Jones section.

Independent references: R.T. Jones' constants (0.0455, 0.3) for the roots, the exact
eigenvalues of the simulated state space for the flutter point, and the streaming
regressor and matrix-exponential hold steps of ``regressors.py`` for the vectorized path.
"""

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal
from flutterscope.ident.data import Samples
from flutterscope.ident.lags import (
    _BLOCK_EXPONENT,
    _LagFilter,
    _Projection,
    estimate_lags,
    rational_design,
    reduction_test,
)
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.regressors import (
    RationalRegressor,
    build_regressors,
    cubic_hold_weights,
    first_order_hold_weights,
)
from flutterscope.ident.trust_region import qr_factors

from tests.reference_systems import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    bah_section,
    run_setting,
    samples_of,
    theodorsen_section,
    typical_section,
    white_force_response,
)
from tests.service_runs import jones_run


@pytest.fixture(scope="module")
def acceptance():
    return acceptance_run()


def excited(acceptance, periods, n_runs, seed):
    rng = np.random.default_rng(seed)
    return white_force_response(acceptance.section, acceptance.run_pressure, acceptance.dt,
                                rng, n_runs, acceptance.n_samples(periods))


def fed(model, samples, block):
    """Feed ``samples`` in blocks of ``block`` (fewer than between two estimates); each new
    lag estimate with the roots in use before it and the samples fed when it came."""
    found = []
    for start in range(0, samples.n_samples, block):
        before, in_use = model.lag_estimate_, model.lags_
        model.update(samples[start : start + block])
        if model.lag_estimate_ is not before:
            found.append((model.lag_estimate_, in_use, min(start + block, samples.n_samples)))
    return found


@pytest.mark.parametrize("rate", [1e-4, 0.05, 1.9, 2.1, 30.0])
@pytest.mark.parametrize("dt", [0.01, 0.2])
@pytest.mark.parametrize("use_acceleration", [True, False])
def test_the_filters_hold_steps_equal_the_matrix_exponential_ones(rate, dt, use_acceleration):
    # one root at a time, over rate dt from 1e-6 to 6 (the slopes' central differences are
    # too coarse below 1e-3: the test below takes them)
    signal = np.zeros((3, 1))
    samples = Samples(dt=dt, q=signal, qdot=signal, force=signal, qddot=signal)
    time_scale = 0.5
    hold = _LagFilter(samples, time_scale, use_acceleration=use_acceleration).hold(
        np.array([rate * time_scale]))
    reference = cubic_hold_weights if use_acceleration else first_order_hold_weights
    exact = reference(rate, dt)
    np.testing.assert_allclose(hold.weights[0], exact[1:], rtol=1e-12)
    assert hold.decays[0, 0, 1] == pytest.approx(exact[0], rel=1e-15)


@pytest.mark.parametrize("rate_steps", [(1e-3, 1.5e-3), (0.3, 1.9), (1.9, 1.99), (1.9, 2.1),
                                        (2.1, 30.0)])
@pytest.mark.parametrize("use_acceleration", [True, False])
def test_the_filters_hold_and_its_slopes_equal_the_matrix_exponential_steps(rate_steps,
                                                                           use_acceleration):
    # The lag filter's own hold at two roots (the series when both rate dt are below 2, up
    # to 1.99; the recursion otherwise, for (1.9, 2.1) with the series inside it): its tap
    # weights against the matrix exponential's, their slopes and the decay's in ln rate
    # against the matrix exponential's central differences, the decay powers of its
    # blocks (400 steps at the smallest rates: beyond the powers taken one by one) against
    # the decay multiplied step by step.
    dt, time_scale, n_samples = 0.01, 0.5, 400
    signal = np.random.default_rng(0).standard_normal((n_samples, 1))
    samples = Samples(dt=dt, q=signal, qdot=signal, force=signal, qddot=signal)
    reference = cubic_hold_weights if use_acceleration else first_order_hold_weights
    rates = np.array(rate_steps) / dt  # [1/s]
    hold = _LagFilter(samples, time_scale, use_acceleration=use_acceleration).hold(
        rates * time_scale)
    exact = np.array([reference(rate, dt) for rate in rates])
    step = 1e-5
    slopes = (np.array([reference(rate * np.exp(step), dt) for rate in rates])
              - np.array([reference(rate * np.exp(-step), dt) for rate in rates])) / (2 * step)
    np.testing.assert_allclose(hold.weights, exact[:, 1:], rtol=1e-12)
    np.testing.assert_allclose(hold.weight_slopes, slopes[:, 1:], rtol=1e-7,
                               atol=1e-9 * np.abs(slopes[:, 1:]).max())
    np.testing.assert_allclose(hold.decay_slopes.ravel(), slopes[:, 0], rtol=1e-7)
    # e^(-x i) as i products of e^-x: round-off below i eps (i <= 400), the filter's own
    # e^(-x i) below (x i / 2 + 2) eps (x i < _BLOCK_EXPONENT + x): both below 1e-13
    n_powers = hold.decays.shape[-1]
    powers = np.ones((rates.size, n_powers))
    for power in range(1, n_powers):
        powers[:, power] = powers[:, power - 1] * [math.exp(-rate * dt) for rate in rates]
    np.testing.assert_allclose(hold.decays[:, 0], powers, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(hold.growths[:, 0], 1.0 / powers[:, :-1], rtol=1e-12)


@pytest.mark.parametrize("drift_terms", [0, 2])
@pytest.mark.parametrize("use_acceleration", [True, False])
def test_vectorized_design_equals_the_streaming_regressor_rows(acceptance, use_acceleration,
                                                               drift_terms):
    samples = samples_of(excited(acceptance, 3, 1, 0), acceptance.dt)
    condition = acceptance.condition
    lags = np.array([0.03, 0.2, 0.9])
    streaming = RationalRegressor(
        n_modes=2, lags=lags, use_acceleration=use_acceleration,
        time_scale=condition.time_scale, dynamic_pressure=condition.dynamic_pressure,
        dt=condition.dt, drift_terms=drift_terms,
    )
    expected_rows, expected_targets = build_regressors(streaming, samples)
    rows, targets = rational_design(samples, lags, condition, use_acceleration=use_acceleration,
                                    drift_terms=drift_terms)
    motion = streaming.n_motion_parameters
    np.testing.assert_allclose(rows[:, :motion], expected_rows[:, :motion], rtol=0,
                               atol=1e-13 * np.abs(rows[:, :motion]).max())
    # the drift: 1 and t/tau with t from the first sample, the same numbers
    np.testing.assert_array_equal(rows[:, motion:], expected_rows[:, motion:])
    if drift_terms:
        time = np.arange(samples.n_samples) * condition.dt / condition.time_scale
        np.testing.assert_allclose(rows[:, motion:], np.stack([time**0, time], 1),
                                   rtol=1e-14)
    np.testing.assert_allclose(targets, expected_targets, rtol=1e-15)


def test_two_roots_noise_free_recover_jones_constants_from_a_generic_start(acceptance):
    samples = samples_of(excited(acceptance, 3, 1, 1), acceptance.dt)
    estimate = estimate_lags(samples, acceptance.condition, initial=(0.1, 0.5),
                             use_acceleration=True)
    assert estimate.converged, estimate.reason
    # Only the cubic hold of q' between samples is approximate (O(dt^4)).
    np.testing.assert_allclose(estimate.lags, JONES_LAGS, rtol=1e-4)
    assert estimate.residual_cost < 1e-8 * estimate.initial_cost
    # Two unknowns, and Kaufman's Jacobian needs no residual evaluation (the count leaves
    # out its filter runs): about one an iteration plus the covariance's four, where a
    # difference Jacobian needed three an iteration.
    assert estimate.n_evaluations < 20


def test_a_redundant_third_root_is_dropped_and_the_other_two_are_jones(acceptance):
    # The Jones section has two lag states: the third root's term carries no force.
    samples = samples_of(excited(acceptance, 3, 1, 2), acceptance.dt)
    estimate = estimate_lags(samples, acceptance.condition, initial=(0.05, 0.2, 0.6),
                             use_acceleration=True)
    assert estimate.converged, estimate.reason
    assert estimate.dropped.size == 1
    np.testing.assert_allclose(estimate.lags, JONES_LAGS, rtol=1e-4)


def test_two_roots_run_together_from_the_default_start_are_split_and_find_the_truth():
    # Noise-free BAH over three periods: from the default start two roots press together
    # at the separation bound (a local minimum; merged and refitted, two roots leave a
    # residual 1e11 times the truth's). The refit from the pair split finds the three roots
    # of the BAH Roger fit, which generated the data.
    bah = bah_section()
    run = run_setting(bah, upper=1e6)
    signals = white_force_response(bah, run.run_pressure, run.dt, np.random.default_rng(0), 1,
                                   run.n_samples(3))
    estimate = estimate_lags(samples_of(signals, run.dt), bah.condition(run.run_pressure, run.dt),
                             initial=(0.05, 0.2, 0.6), use_acceleration=True)
    assert estimate.converged, estimate.reason
    assert estimate.dropped.size == 0
    np.testing.assert_allclose(estimate.lags, bah.lags, rtol=1e-5)


def test_quasi_steady_data_pin_no_root_and_fall_back_to_the_start():
    # No lag states in the truth: every lag term fits zero force, the roots are free.
    section = typical_section(jones=False)
    run_pressure = 0.5 * section.flutter_dynamic_pressure()
    modes = section.structural_eigenvalues(run_pressure)
    dt = 2 * np.pi / modes.imag.max() / 40
    n_samples = int(3 * 2 * np.pi / modes.imag.min() / dt)
    signals = white_force_response(section, run_pressure, dt, np.random.default_rng(3), 1,
                                   n_samples)
    estimate = estimate_lags(samples_of(signals, dt), section.condition(run_pressure, dt),
                             initial=(0.1, 0.5), use_acceleration=True)
    assert not estimate.converged
    assert "no root is pinned" in estimate.reason and "term below" in estimate.reason
    np.testing.assert_array_equal(estimate.lags, [0.1, 0.5])
    assert estimate.log_lag_covariance is None


def test_too_few_rows_fall_back_with_a_reason(acceptance):
    samples = samples_of(excited(acceptance, 3, 1, 3), acceptance.dt)[:8]
    estimate = estimate_lags(samples, acceptance.condition, initial=(0.1, 0.5),
                             use_acceleration=True)
    assert not estimate.converged and "too few" in estimate.reason


def flutter_errors(acceptance, signals, n_runs, **options):
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    errors = []
    for run in range(n_runs):
        model = RationalModel(**options).fit(samples_of(signals, acceptance.dt, run),
                                             acceptance.condition)
        prediction = predict(model, acceptance.condition, grid, uncertainty=False)
        errors.append(prediction.flutter_dynamic_pressure / acceptance.flutter - 1)
    return np.array(errors)


def test_default_model_predicts_flutter_within_half_percent_noise_free_from_three_periods(
    acceptance,
):
    # The acceptance test without passing the section's lags: the default estimates them
    # (fixed generic lags erred up to 1.0 % on single realizations here).
    errors = flutter_errors(acceptance, excited(acceptance, 3, 5, 4), 5)
    assert np.max(np.abs(errors)) < 5e-3
    assert np.max(np.abs(errors)) < 2e-4  # the roots are found, so only the hold errs


def test_estimated_roots_beat_fixed_generic_ones_on_exact_theodorsen_aerodynamics():
    # Theodorsen's function is not rational: no root set is exact, the best two are fitted.
    section = theodorsen_section()
    flutter = section.flutter_dynamic_pressure()
    run_pressure = 0.5 * flutter
    roots = section.eigenvalues(run_pressure)
    modes = roots[(roots.imag > 0) & (-roots.real / np.abs(roots) < 0.5)]
    dt = 2 * np.pi / modes.imag.max() / 40
    n_samples = int(10 * 2 * np.pi / modes.imag.min() / dt)
    signals = white_force_response(section, run_pressure, dt, np.random.default_rng(6), 4,
                                   n_samples)
    condition = section.condition(run_pressure, dt)
    grid = np.linspace(0.0, 1.5 * flutter, 16)

    def errors(**options):
        found = []
        for run in range(4):
            model = RationalModel(**options).fit(samples_of(signals, dt, run), condition)
            found.append(predict(model, condition, grid, uncertainty=False)
                         .flutter_dynamic_pressure / flutter - 1)
        return np.abs(found)

    estimated = errors()
    fixed = errors(lags=(0.05, 0.2, 0.6), estimate_lags=False)
    assert np.max(estimated) < 3e-3
    assert np.median(estimated) < np.median(fixed)


def test_online_estimates_follow_the_doubling_schedule_whatever_the_block_size(acceptance):
    samples = samples_of(excited(acceptance, 6, 1, 7), acceptance.dt)
    condition = acceptance.condition
    one_by_one = RationalModel().reset(condition)
    thresholds = [n_fed for _, _, n_fed in fed(one_by_one, samples, 1)]
    blocks = RationalModel().reset(condition)
    for start in range(0, samples.n_samples, 37):
        blocks.update(samples[start : start + 37])
    first = thresholds[0]
    assert thresholds == [first * 2**i for i in range(len(thresholds))]
    assert len(thresholds) >= 2
    np.testing.assert_array_equal(blocks.lags_, one_by_one.lags_)
    np.testing.assert_array_equal(blocks.coefficients_, one_by_one.coefficients_)
    np.testing.assert_array_equal(blocks.rls_.sqrt_covariance_, one_by_one.rls_.sqrt_covariance_)
    # The last estimate saw the samples up to its threshold, no more.
    assert one_by_one.lag_estimate_.n_rows == thresholds[-1]
    np.testing.assert_allclose(one_by_one.lags_, JONES_LAGS, rtol=1e-3)


def test_settled_samples_run_the_filters_but_stay_out_of_the_lag_fit(acceptance):
    # A late join settles the lag filters on the first samples; the estimate must use the
    # rows after them only, with the filters started at the first settled sample.
    samples = samples_of(excited(acceptance, 4, 1, 8), acceptance.dt)
    condition = acceptance.condition
    n_settle = 50
    model = RationalModel().reset(condition).settle(samples[:n_settle])
    for index in range(n_settle, samples.n_samples):  # to the first estimate (one start)
        model.update(samples[index : index + 1])
        if model.lag_estimate_ is not None:
            break
    rows = np.arange(n_settle, n_settle + model.lag_estimate_.n_rows)
    direct = estimate_lags(samples[: rows[-1] + 1], condition, initial=RationalModel().lags,
                           use_acceleration=True, rows=rows)
    np.testing.assert_array_equal(model.lag_estimate_.lags, direct.lags)


def test_interval_with_estimated_roots_widens_by_their_uncertainty(acceptance):
    signals = add_noise(excited(acceptance, 3, 1, 9), 0.01, np.random.default_rng(109))
    samples = samples_of(signals, acceptance.dt)
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    model = RationalModel().fit(samples, acceptance.condition)
    assert model.lag_estimate_.converged
    with_lags = predict(model, acceptance.condition, grid)
    fixed = RationalModel(lags=tuple(model.lags_), estimate_lags=False).fit(
        samples, acceptance.condition)
    without = predict(fixed, acceptance.condition, grid)
    assert with_lags.flutter_dynamic_pressure == pytest.approx(
        without.flutter_dynamic_pressure, rel=1e-6)
    width = with_lags.flutter_high - with_lags.flutter_low
    assert width > 1.001 * (without.flutter_high - without.flutter_low)
    assert with_lags.quantile == pytest.approx(without.quantile)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"lags": (0.1, 0.102)}, r"each 5% above the previous"),
        ({"lags": ()}, r"at least one starting root"),
        ({"estimate_lags": 1},
         r"RationalModel.estimate_lags: expected one of \{True, False\}; found 1"),
        ({"lag_estimation_periods": 0},
         r"RationalModel.lag_estimation_periods: expected a finite number > 0 \[-\]; found 0"),
        ({"max_lag_samples": 0.5},
         r"RationalModel.max_lag_samples: expected an integer >= 1; found 0.5"),
        ({"lag_tolerance": -0.1},
         r"RationalModel.lag_tolerance: expected a finite number >= 0 \[-\]; found -0.1"),
    ],
)
def test_bad_lag_options_are_reported_at_reset_with_what_was_found(acceptance, options, message):
    with pytest.raises(ValueError, match=message):
        RationalModel(**options).reset(acceptance.condition)


def test_estimates_stop_once_the_next_would_exceed_max_lag_samples(acceptance):
    samples = samples_of(excited(acceptance, 8, 1, 10), acceptance.dt)
    # The first estimate comes after one period of the structure's slowest mode (M, K only).
    section = acceptance.section
    slowest = np.sqrt(np.min(np.linalg.eigvals(np.linalg.solve(section.mass, section.stiffness)
                                               ).real))
    first = int(np.ceil(2 * np.pi / slowest / acceptance.dt))
    capped = RationalModel(max_lag_samples=2 * first - 1).reset(acceptance.condition)
    capped.update(samples[:first])
    estimate = capped.lag_estimate_
    assert estimate is not None and estimate.n_rows == first
    capped.update(samples[first:])
    assert capped.lag_estimate_ is estimate  # no second estimate at 2 * first
    uncapped = RationalModel().fit(samples, acceptance.condition)
    assert uncapped.lag_estimate_.n_rows == samples.n_samples


def test_a_deterministic_misfit_inflates_the_interval_and_measurement_noise_does_not(
    acceptance,
):
    # Noise-free, the only misfit is the cubic hold's (smooth, serially correlated); with
    # white noise on the force the residual is white and the covariance stands as it is.
    from flutterscope.ident.prediction import serial_correlation_inflation

    signals = excited(acceptance, 10, 1, 11)
    clean = RationalModel().fit(samples_of(signals, acceptance.dt), acceptance.condition)
    assert clean.lag_estimate_.residual_autocorrelation.max() > 0.9
    assert serial_correlation_inflation(clean) > 3.0
    noisy_force = dict(signals, force=add_noise({"f": signals["force"]}, 0.01,
                                                np.random.default_rng(111))["f"])
    noisy = RationalModel().fit(samples_of(noisy_force, acceptance.dt), acceptance.condition)
    rho = noisy.lag_estimate_.residual_autocorrelation
    assert np.all(np.abs(rho) < 3 / np.sqrt(noisy.lag_estimate_.n_rows))
    assert serial_correlation_inflation(noisy) == 1.0
    fixed = RationalModel(estimate_lags=False).fit(samples_of(signals, acceptance.dt),
                                                   acceptance.condition)
    assert serial_correlation_inflation(fixed) == 1.0


def test_estimates_stop_once_the_roots_settle(acceptance):
    # Noise-free Jones data pin two roots at the first estimate; the second moves them by
    # far less than 1 %, and no third follows however long the run. (Started from the two
    # roots the data hold: from three, the exact data also keep a weak third near 0.61.)
    samples = samples_of(excited(acceptance, 20, 1, 12), acceptance.dt)
    model = RationalModel(lags=(0.05, 0.5)).reset(acceptance.condition)
    estimates = [estimate for estimate, _, _ in fed(model, samples, 50)]
    assert len(estimates) == 2
    np.testing.assert_allclose(model.lags_, JONES_LAGS, rtol=1e-4)
    assert model.n_samples_seen_ == samples.n_samples  # the fit goes on with the roots kept
    never = RationalModel(lags=(0.05, 0.5), lag_tolerance=0.0).reset(acceptance.condition)
    never.update(samples)
    assert never.lag_estimate_.n_rows > estimates[-1].n_rows  # a zero tolerance goes on


def test_default_start_recovers_a_three_lag_four_mode_truth_online():
    # Four elastic BAH modes with a 3-lag Roger fit as exact aerodynamics: the default
    # three starting roots are what such a flow needs (two give a 4 % error here).
    bah = bah_section()
    run = run_setting(bah, upper=1e6)
    condition = bah.condition(run.run_pressure, run.dt)
    signals = white_force_response(bah, run.run_pressure, run.dt, np.random.default_rng(0), 1,
                                   run.n_samples(6))
    samples = samples_of(signals, run.dt)
    model = RationalModel().reset(condition)
    for start in range(0, samples.n_samples, 100):
        model.update(samples[start : start + 100])
    assert len(model.lags_) == 3
    grid = np.linspace(0.0, 1.5 * run.flutter, 31)
    prediction = predict(model, condition, grid, uncertainty=False)
    assert prediction.flutter_dynamic_pressure == pytest.approx(run.flutter, rel=1e-3)


def test_noisy_roots_do_not_settle_by_moving_less_than_their_standard_deviation(acceptance):
    # With 1 % noise a root moves about its standard deviation from estimate to estimate; a
    # move inside it but above lag_tolerance does not end the estimates (it used to, and the
    # covariance of those few rows then stayed in every later interval).
    signals = add_noise(excited(acceptance, 150, 1, 0), 0.01, np.random.default_rng(100))
    samples = samples_of(signals, acceptance.dt)
    model = RationalModel(lags=(0.05, 0.5)).reset(acceptance.condition)
    estimates = fed(model, samples, 25)
    rows = [estimate.n_rows for estimate, _, _ in estimates]
    moves = []  # per estimate that kept the root count: within its sigma, within tolerance
    for estimate, in_use, _ in estimates:
        if estimate.lags.shape == in_use.shape:
            moved = np.abs(np.log(estimate.lags / in_use))
            sigma = np.sqrt(np.diag(estimate.log_lag_covariance))
            moves.append((np.all(moved <= sigma), np.all(moved <= model.lag_tolerance)))
    # Some estimate moved within its sigma but above the tolerance, and the estimates went on
    # at every doubling to the end of the run.
    assert any(inside and not settled for inside, settled in moves)
    assert rows == [rows[0] * 2**i for i in range(len(rows))]
    assert 2 * rows[-1] > samples.n_samples


def test_an_early_estimate_that_pins_no_roots_holds_the_start_and_later_ones_find_jones():
    # A Newmark run of the Jones section fed in blocks: the first estimate, after one
    # slowest period (the default; 100 rows), ends with two roots at the band's low edge;
    # the one root left without them fits six times worse, significantly worse than the
    # start (it used to be kept), so the start is held; later estimates find Jones' two.
    run = jones_run()
    _, _, q, qdot, force, qddot = run.arrays()
    samples = Samples(dt=run.info.dt, q=q, qdot=qdot, qddot=qddot, force=force)
    condition = typical_section().condition(run.info.dynamic_pressure, run.info.dt)
    model = RationalModel().reset(condition)
    estimates = [estimate for estimate, _, _ in fed(model, samples, 50)]
    first = estimates[0]
    assert first.held_at_start and not first.converged
    np.testing.assert_array_equal(first.lags, RationalModel().lags)
    assert estimates[-1].lags.size == 2
    np.testing.assert_allclose(model.lags_, JONES_LAGS, rtol=0.01)


def test_the_kaufman_jacobian_is_the_residual_derivative_at_a_zero_residual(acceptance):
    # Kaufman's approximation drops a term proportional to the residual: at the noise-free
    # optimum (Jones' own roots) it is the derivative itself (central differences).
    samples = samples_of(excited(acceptance, 3, 1, 1), acceptance.dt)
    rows = np.arange(samples.n_samples)
    problem = _Projection(samples, acceptance.condition, rows, np.ones(rows.size), True)
    log_lags = np.log(JONES_LAGS)
    step = 1e-6
    differences = np.stack([
        (problem.residual(log_lags + h) - problem.residual(log_lags - h)) / (2 * step)
        for h in step * np.eye(log_lags.size)
    ], axis=1)
    problem.residual(log_lags)
    jacobian = problem.jacobian_with_residual(log_lags)[:, :-1]
    np.testing.assert_allclose(jacobian, differences, rtol=0,
                               atol=1e-4 * np.abs(differences).max())


def test_residual_and_jacobian_on_random_data_match_the_streaming_design_and_its_cost(
        acceptance):
    # Independent references on random signals: the residual of a plain least-squares fit
    # of the streaming regressor's rows (per-sample recursion, matrix-exponential holds),
    # weighted and scaled as the projection's; the optimizer's gradient J^T r, exact even
    # for Kaufman's J, against central differences of that reference cost; and the QR
    # factors handed to the optimizer against J itself. A fast root makes the closed-form
    # filter run in blocks, every 3rd row and a forgetting factor the layouts' strides.
    rng = np.random.default_rng(11)
    condition, n_samples, n_modes = acceptance.condition, 700, 3
    signals = {name: rng.standard_normal((n_samples, n_modes))
               for name in ("q", "qdot", "qddot", "force")}
    samples = Samples(dt=condition.dt, **signals)
    lags = np.array([0.02, 0.3, 8.0])
    assert lags[-1] / condition.time_scale * condition.dt * n_samples > _BLOCK_EXPONENT
    rows = np.arange(5, n_samples, 3)
    weights = np.sqrt(0.999 ** np.arange(rows.size - 1, -1, -1.0))
    problem = _Projection(samples, condition, rows, weights, True)

    def reference_residual(log_lags):
        streaming = RationalRegressor(
            n_modes=n_modes, lags=np.exp(log_lags), use_acceleration=True,
            time_scale=condition.time_scale, dynamic_pressure=condition.dynamic_pressure,
            dt=condition.dt)
        design, targets = build_regressors(streaming, samples)
        targets = targets[rows] / np.sqrt(np.mean(targets[rows] ** 2, axis=0))
        design, targets = weights[:, None] * design[rows], weights[:, None] * targets
        fit = np.linalg.lstsq(design, targets, rcond=None)[0]
        return (targets - design @ fit).T.ravel()  # output by output, as the optimizer's

    log_lags = np.log(lags)
    expected = reference_residual(log_lags)
    found = problem.residual(log_lags)
    np.testing.assert_allclose(found, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    augmented = problem.jacobian_with_residual(log_lags)
    jacobian, residual = augmented[:, :-1].copy(), augmented[:, -1].copy()
    np.testing.assert_array_equal(residual, found)
    step = 1e-5
    half_cost_slope = np.array([
        (np.sum(reference_residual(log_lags + h) ** 2)
         - np.sum(reference_residual(log_lags - h) ** 2)) / (4 * step)
        for h in step * np.eye(lags.size)])
    np.testing.assert_allclose(jacobian.T @ residual, half_cost_slope, rtol=1e-6)
    triangle, rotated = qr_factors(augmented)
    np.testing.assert_allclose(triangle.T @ triangle, jacobian.T @ jacobian, rtol=1e-12,
                               atol=1e-12 * np.abs(jacobian.T @ jacobian).max())
    np.testing.assert_allclose(triangle.T @ rotated, jacobian.T @ residual, rtol=1e-10)


def test_lag_term_shares_are_the_unweighted_terms_of_the_full_design(acceptance):
    # The shares come from the projection's own lag rows and coefficients; the reference
    # rebuilds every column through rational_design and weighs the rows alike, although
    # the fit forgets (the forgetting weights order the fit, not the shares).
    samples = samples_of(excited(acceptance, 3, 1, 2), acceptance.dt)
    rows = np.arange(5, samples.n_samples, 2)
    weights = np.sqrt(0.99 ** np.arange(rows.size - 1, -1, -1.0))
    problem = _Projection(samples, acceptance.condition, rows, weights, True)
    lags = np.array([0.05, 0.2, 0.6])
    theta, _ = problem.solve(lags)
    design, targets = rational_design(samples, lags, acceptance.condition,
                                      use_acceleration=True)
    first = 3 * samples.n_modes  # q, (b/V) q', (b/V)^2 q''
    blocks = [slice(first + j * samples.n_modes, first + (j + 1) * samples.n_modes)
              for j in range(lags.size)]
    expected = [np.sqrt(np.mean((design[rows][:, block] @ theta[:, block].T) ** 2))
                for block in blocks] / np.sqrt(np.mean(targets[rows] ** 2))
    np.testing.assert_allclose(problem.lag_term_shares(lags), expected, rtol=1e-12)
    assert np.all(expected > 1e-3)  # every term carries force here: the check bites


def test_bic_keeps_the_smaller_root_set_unless_the_larger_fits_clearly_better(acceptance):
    # Two candidates of one estimate: a third root that lowers the residual by a hair (noise)
    # loses; one that halves it wins.
    signals = add_noise(excited(acceptance, 10, 1, 3), 0.01, np.random.default_rng(103))
    samples = samples_of(signals, acceptance.dt)
    model = RationalModel().reset(acceptance.condition)  # _criterion needs only the run
    two = estimate_lags(samples, acceptance.condition, initial=(0.05, 0.5),
                        use_acceleration=True)
    three = dataclasses.replace(two, lags=np.array([0.04, 0.2, 0.35]))
    criterion = model._criterion
    hair = dataclasses.replace(three, residual_cost=0.999 * two.residual_cost)
    half = dataclasses.replace(three, residual_cost=0.5 * two.residual_cost)
    assert criterion(two) < criterion(hair)
    assert criterion(half) < criterion(two)


def test_a_first_estimate_in_a_local_minimum_is_left_by_the_restart_from_the_configured_roots(
    acceptance,
):
    # Exact Jones data: the first estimate (one slowest period, 87 rows) ends in three roots
    # that are a local minimum (0.0415, 0.1004, 0.3007); an estimate started from them
    # stays there, the next estimate's second start from (0.05, 0.2, 0.6) finds Jones' two.
    samples = samples_of(excited(acceptance, 6, 1, 7), acceptance.dt)
    model = RationalModel().reset(acceptance.condition)
    estimates = [estimate for estimate, _, _ in fed(model, samples, 1)]
    first = estimates[0]
    assert first.lags.size == 3
    rows = np.arange(2 * first.n_rows)
    stuck = estimate_lags(samples[: rows.size], acceptance.condition, initial=first.lags,
                          use_acceleration=True, rows=rows)
    assert stuck.lags.size == 3  # from the local minimum alone: still three roots
    np.testing.assert_allclose(estimates[1].lags, JONES_LAGS, rtol=1e-3)
    np.testing.assert_allclose(model.lags_, JONES_LAGS, rtol=1e-3)


def test_the_reduction_test_keeps_its_significance_with_white_and_serially_correlated_noise():
    # Nested linear fits of a signal the smaller model holds exactly, plus noise: with white
    # noise F is Fisher's, so about 1 % of the trials reject; AR(1) noise (rho 0.9) on slow
    # regressors fools the white count of residuals into rejecting most trials, the serial
    # correlation's count does not; a term the data do hold is found in nearly every trial.
    rng = np.random.default_rng(0)
    n_rows = 400
    time = np.arange(n_rows) / n_rows
    small = np.column_stack([np.sin(2 * np.pi * 3 * time), np.cos(2 * np.pi * 5 * time)])
    full = np.hstack([small, np.column_stack([np.sin(2 * np.pi * k * time + k)
                                              for k in (1, 2, 4)])])

    def rejections(rho, extra_term, counted):
        found = 0
        for _ in range(500):
            noise = scipy.signal.lfilter([1.0], [1.0, -rho], rng.standard_normal(n_rows))
            signal = small @ [1.0, -0.5] + extra_term * full[:, 2] + 0.1 * noise
            costs, residuals = [], []
            for design in (full, small):
                solution, *_ = np.linalg.lstsq(design, signal, rcond=None)
                residuals.append(signal - design @ solution)
                costs.append(float(residuals[-1] @ residuals[-1]))
            residual = residuals[0]
            autocorrelation = np.array([residual[1:] @ residual[:-1] / (residual @ residual)])
            test = reduction_test(costs[0], costs[1], n_rows, 5, 2,
                                  autocorrelation if counted else np.zeros(1))
            found += test.rejected
        return found / 500

    assert rejections(0.0, 0.0, counted=True) < 0.03
    assert rejections(0.9, 0.0, counted=False) > 0.5
    assert rejections(0.9, 0.0, counted=True) < 0.1
    assert rejections(0.0, 0.05, counted=True) > 0.95


def test_after_two_agreeing_restarts_the_estimates_start_from_the_roots_in_use_alone(
    acceptance, monkeypatch,
):
    # Jones with 3 % noise: at 348 and 696 samples the start from the configured roots
    # finds the roots the start from the roots in use finds; the estimate at 1,392 takes
    # the latter alone, and loses nothing: a start from the configured roots on the same
    # rows (run here, independently) finds its roots within the model's lag tolerance.
    import flutterscope.ident.rational as rational

    samples = samples_of(add_noise(excited(acceptance, 32, 1, 9), 0.03,
                                   np.random.default_rng(5)), acceptance.dt)
    starts = []

    def counted(stored, *args, **kwargs):
        starts.append((stored.n_samples, tuple(kwargs["initial"])))
        return estimate_lags(stored, *args, **kwargs)

    monkeypatch.setattr(rational, "estimate_lags", counted)
    model = RationalModel().reset(acceptance.condition)
    estimates = fed(model, samples, 25)
    configured = tuple(RationalModel().lags)
    by_count = {}
    for n_samples, initial in starts:
        by_count.setdefault(n_samples, []).append(initial)
    counts = sorted(by_count)
    assert len(counts) >= 5  # 87, 174, 348, 696, 1392
    assert [configured in by_count[n] for n in counts[2:4]] == [True, True]
    last, in_use, _ = estimates[-1]
    assert by_count[counts[-1]] == [tuple(in_use)]  # one start, from the roots in use
    monkeypatch.undo()
    rows = np.arange(last.n_rows)
    again = estimate_lags(samples[: last.n_rows], acceptance.condition, initial=configured,
                          use_acceleration=True, rows=rows)
    assert again.lags.shape == last.lags.shape
    np.testing.assert_allclose(np.log(again.lags), np.log(last.lags),
                               atol=model.lag_tolerance)
