"""Flutter prediction and its interval against the exact Jones section over noise seeds."""

import numpy as np
import pytest
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel

from tests.reference_systems import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    condition_prefilter_cutoff,
    exact_velocity_sweep_flutter,
    samples_of,
    white_force_response,
)

N_SEEDS = 50


@pytest.fixture(scope="module")
def acceptance():
    return acceptance_run()


def seeded_runs(acceptance, periods, seed):
    """N_SEEDS runs, each with its own excitation and noise realization."""
    rng = np.random.default_rng(seed)
    signals = white_force_response(acceptance.section, acceptance.run_pressure, acceptance.dt,
                                   rng, N_SEEDS, acceptance.n_samples(periods))
    return signals, rng


def predictions(acceptance, signals, model_options):
    condition, dt = acceptance.condition, acceptance.dt
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    results = []
    for run in range(N_SEEDS):
        model = RationalModel(**model_options).fit(samples_of(signals, dt, run), condition)
        results.append(predict(model, condition, grid, damping_intervals=False))
    estimate = np.array([p.flutter_dynamic_pressure for p in results])
    low = np.array([p.flutter_low for p in results])
    high = np.array([p.flutter_high for p in results])
    quantile = np.array([p.quantile for p in results])
    return estimate, low, high, quantile


@pytest.fixture(scope="module")
def force_noise_only(acceptance):
    """N_SEEDS runs of three slowest periods, 1 % noise on the force only: with the
    section's own lags (no lag estimate) the textbook setting of the parameter covariance."""
    signals, rng = seeded_runs(acceptance, 3, seed=20)
    return dict(signals, force=add_noise({"f": signals["force"]}, 0.01, rng)["f"])


def test_interval_matches_the_spread_over_noise_seeds_when_the_model_holds_the_truth(
    acceptance, force_noise_only
):
    # The standardized errors must look like N(0, 1).
    flutter = acceptance.flutter
    estimate, low, high, quantile = predictions(
        acceptance, force_noise_only, {"lags": tuple(JONES_LAGS), "estimate_lags": False})
    sigma = (high - low) / (2 * quantile)
    standardized = (estimate - flutter) / sigma
    assert np.mean((low <= flutter) & (flutter <= high)) >= 0.9
    assert 0.7 < np.std(standardized) < 1.3
    assert abs(np.mean(standardized)) < 0.5


@pytest.fixture(scope="module")
def noisy_on_every_channel(acceptance):
    """The acceptance data: 1 % noise on q, q', q'' and f; ten slowest periods."""
    signals, rng = seeded_runs(acceptance, 10, seed=21)
    return add_noise(signals, 0.01, rng)


@pytest.fixture(scope="module")
def prefiltered_predictions(acceptance, noisy_on_every_channel):
    # `--prefilter 2`: the common low-pass at twice the structure's highest frequency (and
    # every 10th row) takes the noise out of the regressors, where it biases least squares.
    # The lag roots are estimated from the data (the default), not the section's own: their
    # uncertainty is in the interval.
    condition = acceptance.condition
    cutoff = condition_prefilter_cutoff(condition, 2.0)
    return predictions(acceptance, noisy_on_every_channel, {"prefilter_cutoff": cutoff})


def test_one_percent_noise_on_every_channel_within_one_percent_with_a_near_nominal_interval(
    acceptance, prefiltered_predictions
):
    estimate, low, high, quantile = prefiltered_predictions
    flutter = acceptance.flutter
    assert np.percentile(np.abs(estimate / flutter - 1), 90) < 0.01
    standardized = (estimate - flutter) / ((high - low) / (2 * quantile))
    assert np.std(standardized) < 1.3 and abs(np.mean(standardized)) < 0.5
    assert np.mean((low <= flutter) & (flutter <= high)) >= 0.85


def test_one_percent_noise_on_every_channel_interval_covers_in_90_percent_of_seeds(
    acceptance, prefiltered_predictions
):
    # The acceptance test, without the section's lags. Needs the cubic hold of q' in the
    # lag states (no +0.06 % discretization bias), the Student quantile for the estimated
    # residual variance and the lag roots' covariance in the interval.
    estimate, low, high, _ = prefiltered_predictions
    flutter = acceptance.flutter
    assert np.mean((low <= flutter) & (flutter <= high)) >= 0.9


def test_frequency_intervals_cover_the_exact_frequencies_in_95_percent_of_seeds(
    acceptance, force_noise_only
):
    # Each branch's frequency interval at the run and beyond it (1.3 times the run's dynamic
    # pressure, 65 % of flutter), against the exact eigenvalues of the section there: over
    # N_SEEDS noise seeds the exact frequency is inside in 95 % of them, within the central
    # 99.8 % of the binomial count, and the standardized errors look like N(0, 1).
    from scipy.stats import binom

    section, condition, dt = acceptance.section, acceptance.condition, acceptance.dt
    pressures = acceptance.run_pressure * np.array([1.0, 1.3])
    grid = np.array([0.0, *pressures])
    exact = np.array([section.structural_eigenvalues(q).imag for q in pressures])
    inside, standardized = [], []
    for run in range(N_SEEDS):
        model = RationalModel(lags=tuple(JONES_LAGS), estimate_lags=False).fit(
            samples_of(force_noise_only, dt, run), condition)
        prediction = predict(model, condition, grid)
        frequency = prediction.frequency[1:]
        low, high = prediction.frequency_low[1:], prediction.frequency_high[1:]
        assert np.all(low < frequency) and np.all(frequency < high)
        # the branch of each exact root: the nearest predicted frequency
        branch = np.argmin(np.abs(frequency[:, :, None] - exact[:, None, :]), axis=1)
        nearest = np.take_along_axis(frequency, branch, axis=1)
        half = 0.5 * np.take_along_axis(high - low, branch, axis=1)
        inside.append(np.abs(nearest - exact) <= half)
        standardized.append((nearest - exact) / half * prediction.quantile)
    inside, standardized = np.array(inside), np.array(standardized)
    bounds = binom.ppf([0.001, 0.999], N_SEEDS, 0.95)
    for count in inside.sum(axis=0).ravel():  # each branch at each pressure
        assert bounds[0] <= count <= bounds[1]
    assert 0.7 < np.std(standardized) < 1.3
    assert abs(np.mean(standardized)) < 0.5


def test_damping_intervals_bracket_the_exact_damping_at_the_run(acceptance):
    section, run_pressure, dt = acceptance.section, acceptance.run_pressure, acceptance.dt
    signals, rng = seeded_runs(acceptance, 3, seed=22)
    signals = dict(signals, force=add_noise({"f": signals["force"]}, 0.01, rng)["f"])
    condition = acceptance.condition
    exact = section.structural_eigenvalues(run_pressure)
    exact_damping = -exact.real / np.abs(exact)
    grid = np.array([0.0, run_pressure, 2 * run_pressure])
    covered = []
    for run in range(20):
        model = RationalModel().fit(samples_of(signals, dt, run), condition)
        prediction = predict(model, condition, grid)
        np.testing.assert_allclose(prediction.current_damping_ratio,
                                   prediction.damping_ratio[1], rtol=1e-6)
        covered.append((prediction.damping_ratio_low[1] <= exact_damping)
                       & (exact_damping <= prediction.damping_ratio_high[1]))
    assert np.mean(covered) >= 0.85


def test_prediction_exposes_the_student_quantile_of_its_intervals(acceptance):
    from scipy.stats import t as student

    signals, rng = seeded_runs(acceptance, 3, seed=23)
    samples = samples_of(add_noise(signals, 0.01, rng), acceptance.dt, 0)
    model = RationalModel().fit(samples, acceptance.condition)
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    prediction = predict(model, acceptance.condition, grid, confidence=0.9)
    dof = model.rls_.effective_samples_ - model.rls_.n_parameters
    assert prediction.quantile == pytest.approx(student.ppf(0.95, dof), rel=1e-12)
    assert predict(model, acceptance.condition, grid, uncertainty=False).quantile is None


def test_flutter_interval_alone_is_the_one_with_the_damping_bands(acceptance):
    # The stop decision asks only for the flutter interval: skipping the bands at every grid
    # point must not change it.
    signals, rng = seeded_runs(acceptance, 3, seed=24)
    samples = samples_of(add_noise(signals, 0.01, rng), acceptance.dt, 0)
    model = RationalModel().fit(samples, acceptance.condition)
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    full = predict(model, acceptance.condition, grid)
    alone = predict(model, acceptance.condition, grid, damping_intervals=False)
    assert alone.damping_ratio_low is None and alone.damping_ratio_high is None
    assert full.flutter_low < full.flutter_dynamic_pressure < full.flutter_high
    assert (alone.flutter_low, alone.flutter_high) == (full.flutter_low, full.flutter_high)
    assert alone.quantile == full.quantile


def test_flutter_point_is_located_on_the_identified_model_not_on_the_grid(acceptance):
    # Noise-free exact samples: the interval is ~1e-8 wide, so a flutter point bracketed to
    # 1e-4 between two grid points printed digits that meant nothing (docs/method.md §7.4).
    # Located by root finding on the model, it is the same on a coarse and a fine grid, the
    # identified model's own damping is zero there, and it is within 1e-6 of the exact answer
    # (the regression's own bias at 40 samples per period: 2.5e-7).
    signals, _ = seeded_runs(acceptance, 4, seed=25)
    samples = samples_of(signals, acceptance.dt, 0)
    condition = acceptance.condition
    model = RationalModel(lags=JONES_LAGS, estimate_lags=False).fit(samples, condition)
    top = 4 * acceptance.run_pressure
    coarse = predict(model, condition, np.linspace(0.0, top, 41))
    fine = predict(model, condition, np.linspace(0.0, top, 401))
    flutter = coarse.flutter_dynamic_pressure
    assert flutter == pytest.approx(fine.flutter_dynamic_pressure, rel=1e-9)
    velocity = condition.velocity
    roots = model.eigenproblem()(velocity, 2 * flutter / velocity**2)[0]
    root = roots[np.argmin(np.abs(roots - 1j * coarse.flutter_frequency))]
    assert abs(root.real / abs(root)) < 1e-9
    half_width = 0.5 * (coarse.flutter_high - coarse.flutter_low)
    assert half_width < 1e-6 * flutter  # noise-free: the test means something
    assert flutter == pytest.approx(acceptance.flutter, rel=1e-6)


def test_a_velocity_sweep_predicts_the_exact_fixed_density_flutter_point_with_its_interval(
        acceptance):
    # Jones' section is incompressible: the rational model identified at the run's speed
    # holds at any other. At the run's density, velocity varied, flutter is elsewhere than
    # along the run's velocity; the prediction finds the exact fixed-density point and its
    # interval covers it over noise seeds.
    condition = acceptance.condition
    exact = exact_velocity_sweep_flutter(acceptance.section, condition.density,
                                         4 * acceptance.run_pressure)
    assert abs(exact / acceptance.flutter - 1) > 0.01  # the two sweeps differ
    grid = np.linspace(0.0, 4 * acceptance.run_pressure, 41)
    signals, rng = seeded_runs(acceptance, 4, seed=26)
    clean = RationalModel(lags=JONES_LAGS, estimate_lags=False).fit(
        samples_of(signals, acceptance.dt, 0), condition)
    swept = predict(clean, condition, grid, sweep="velocity")
    assert swept.sweep == "velocity"
    assert swept.flutter_dynamic_pressure == pytest.approx(exact, rel=1e-6)
    assert swept.flutter_density == condition.density
    assert swept.flutter_velocity == pytest.approx(
        np.sqrt(2 * exact / condition.density), rel=1e-6)
    np.testing.assert_allclose(swept.velocity[1:], np.sqrt(2 * grid[1:] / condition.density))
    # the run's own point is the same on either sweep
    along = predict(clean, condition, grid)
    run_point = int(np.argmin(np.abs(grid - acceptance.run_pressure)))
    np.testing.assert_allclose(swept.damping_ratio[run_point], along.damping_ratio[run_point],
                               rtol=1e-9)
    noisy = dict(signals, force=add_noise({"f": signals["force"]}, 0.01, rng)["f"])
    standardized = []
    for run in range(20):
        model = RationalModel(lags=JONES_LAGS, estimate_lags=False).fit(
            samples_of(noisy, acceptance.dt, run), condition)
        prediction = predict(model, condition, grid, sweep="velocity", damping_intervals=False)
        sigma = (prediction.flutter_high - prediction.flutter_low) / (2 * prediction.quantile)
        standardized.append((prediction.flutter_dynamic_pressure - exact) / sigma)
    # an interval of the right width: the errors look like N(0, 1) in its units
    assert np.mean(np.abs(standardized) <= 1.96) >= 0.85
    assert 0.6 < np.std(standardized) < 1.4


def test_a_velocity_sweep_is_refused_for_a_model_tied_to_the_runs_velocity(acceptance):
    from flutterscope.ident.mimo import MimoModel

    signals, _ = seeded_runs(acceptance, 3, seed=27)
    model = MimoModel(order=1).fit(samples_of(signals, acceptance.dt, 0), acceptance.condition)
    with pytest.raises(ValueError, match=r"^sweep: expected 'density' for a MimoModel .*; "
                                         r"found 'velocity'$"):
        predict(model, acceptance.condition, [0.0, 1.0], sweep="velocity")
    with pytest.raises(ValueError, match=r"^sweep: expected one of \('density', 'velocity'\); "
                                         r"found 'mach'$"):
        predict(model, acceptance.condition, [0.0, 1.0], sweep="mach")
    # an empty or one-point grid has no crossing to look for: a clear error, not a division
    for grid in ([], [1.0]):
        with pytest.raises(ValueError, match=r"^dynamic_pressures: expected at least 2 finite"):
            predict(model, acceptance.condition, grid)
    with pytest.raises(ValueError, match=r"^sweep_density: expected only with "
                                         r"sweep='velocity'"):
        predict(model, acceptance.condition, [0.0, 1.0], sweep_density=1.0)


def test_the_reference_length_matters_only_through_its_product_with_the_lag_roots(acceptance):
    # A lag's time constant is b / (V beta): the chord instead of the semichord, with every
    # root doubled, is the same model (docs/attaching-solvers.md, reference_length)
    import dataclasses

    signals, _ = seeded_runs(acceptance, 3, seed=31)
    samples = samples_of(signals, acceptance.dt, 0)
    condition = acceptance.condition
    chord = dataclasses.replace(condition, reference_length=2 * condition.reference_length)
    grid = np.linspace(0.0, 1.5 * acceptance.flutter, 16)
    answers = []
    for run, lags in ((condition, JONES_LAGS), (chord, 2 * JONES_LAGS)):
        model = RationalModel(lags=tuple(lags), estimate_lags=False).fit(samples, run)
        answers.append(predict(model, run, grid, damping_intervals=False))
    assert answers[0].flutter_dynamic_pressure == pytest.approx(
        answers[1].flutter_dynamic_pressure, rel=1e-9)
    np.testing.assert_allclose(answers[0].damping_ratio, answers[1].damping_ratio, atol=1e-9)
    assert answers[0].flutter_dynamic_pressure == pytest.approx(acceptance.flutter, rel=0.01)


def test_the_modes_at_the_run_are_the_same_on_or_off_the_grid_and_exact(acceptance):
    # On a grid through the run's dynamic pressure the prediction takes the modes there from
    # its diagram; off it, it tracks them from q2 = 0 on their own: the same roots. The
    # identified model of noise-free samples has the section's exact roots (its bias at 40
    # samples per period: ~1e-7).
    signals, _ = seeded_runs(acceptance, 4, seed=25)
    condition = acceptance.condition
    model = RationalModel(lags=JONES_LAGS, estimate_lags=False).fit(
        samples_of(signals, acceptance.dt, 0), condition)
    top = 4 * acceptance.run_pressure
    on_grid = predict(model, condition, np.linspace(0.0, top, 41), uncertainty=False)
    assert np.any(np.isclose(on_grid.dynamic_pressure, acceptance.run_pressure, rtol=1e-12))
    off_grid = predict(model, condition, np.linspace(0.0, top, 40), uncertainty=False)
    assert not np.any(np.isclose(off_grid.dynamic_pressure, acceptance.run_pressure,
                                 rtol=1e-3))
    for name in ("current_frequency", "current_damping_ratio"):
        np.testing.assert_allclose(getattr(on_grid, name), getattr(off_grid, name), rtol=1e-9)
    exact = acceptance.section.structural_eigenvalues(acceptance.run_pressure)
    np.testing.assert_allclose(on_grid.current_frequency, np.abs(exact.imag), rtol=1e-5)


def test_an_identified_model_that_diverges_before_it_flutters_says_so(caplog):
    # Hodges & Pierce's section with its elastic axis at a = 0.2 diverges at the
    # quasi-steady q_D = K_theta / (2 pi 2b b (1/2 + a)) = 0.0273 Pa, before its pitch
    # branch flutters (tests/test_model_flutter.py); the simulated fit of its table at the
    # RunInfo's exact divergence. A model identified from a run at half of q_D keeps
    # predicting its oscillating branches' flutter point (the intervals follow a tracked
    # root) and says, once it has converged, that the divergence comes first, near q_D.
    import logging
    import re

    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.sweep import fit_table
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    model = build_case("typical-section", {"a": 0.2, "e": 0.1})
    divergence = 0.24 / (2 * np.pi * 2 * 0.7)
    run = SimulationRun(model, fit_table(model).aerodynamics, SimulationSettings(
        dynamic_pressure=0.5 * divergence, n_steps=3000, seed=1), run_id="divergent")
    exact = run.info.reference_flutter_dynamic_pressure  # the fit's own first instability
    assert exact == pytest.approx(divergence, rel=0.05)
    ((first, trajectory),) = list(run.chunks())
    step = np.arange(first, first + trajectory.n_steps)
    tracker = RunTracker(run_description(run.info))
    with caplog.at_level(logging.WARNING):
        records = tracker.add_samples(step, step * run.dt, trajectory.q, trajectory.qdot,
                                      trajectory.force, trajectory.qddot)
    assert tracker.monitor_.converged_
    (at_stop,) = [record for record in records
                  if getattr(record, "converged", False)
                  and record.step == tracker.monitor_.converged_at_step_]
    flutter = at_stop.flutter_dynamic_pressure
    assert flutter > 1.1 * divergence  # the pitch branch's flutter point, as before
    (said,) = [r.getMessage() for r in caplog.records if "diverges statically" in r.getMessage()]
    assert said.startswith("run 'divergent': the identified model diverges statically at ")
    said_at, low, high = (float(value) for value in re.findall(
        r"at ([\d.]+) Pa \(95% interval \[([\d.]+), ([\d.]+)\] Pa\)", said)[0])
    assert low < said_at < high < flutter  # the data put it first
    # within 3 % of the exact divergence (the interval covers the fit's noise, not the
    # model's bias: 1.1 % off here, half-width 0.8 %)
    assert said_at == pytest.approx(exact, rel=0.03)
    # the STOP's reason (the converged prediction's, a traced diagram's) says it too
    assert not at_stop.flutter_point_only
    assert "diverges statically" in at_stop.reason


def test_an_early_model_s_lag_root_is_not_said_to_diverge(caplog):
    # The demo's wing section flutters and does not diverge (its exact first instability,
    # the RunInfo's, is the flutter of a tracked branch). With the forcing of seed 5, an
    # early model has a real root crossing zero at 13 % of the run's dynamic pressure
    # (unstable at the run's own condition, which the run is not), later ones at 150-190 %,
    # whose intervals reach the flutter point's: none is said, neither in a warning nor in
    # the converged prediction's reason.
    import logging

    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.rfa import fit_roger
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    model = build_case("wing-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=np.array(JONES_LAGS)).aerodynamics
    probe = SimulationRun(model, aerodynamics, SimulationSettings(
        dynamic_pressure=model.dynamic_pressure, n_steps=1), run_id="probe")
    exact = probe.info.reference_flutter_dynamic_pressure
    run = SimulationRun(model, aerodynamics, SimulationSettings(
        dynamic_pressure=0.5 * exact, n_steps=1000, excitation="random", seed=5), run_id="early")
    ((first, trajectory),) = list(run.chunks())
    tracker = RunTracker(run_description(run.info))
    with caplog.at_level(logging.DEBUG, logger="flutterscope.ident.prediction"):
        for start in range(0, trajectory.n_steps, 25):  # as a service that keeps up
            part = slice(start, start + 25)
            step = np.arange(first + start, first + min(start + 25, trajectory.n_steps))
            tracker.add_samples(step, step * run.dt, trajectory.q[part], trajectory.qdot[part],
                                trajectory.force[part], trajectory.qddot[part])
            if tracker.monitor_.converged_:
                break
    assert tracker.monitor_.converged_
    assert tracker.latest_prediction_.flutter_dynamic_pressure == pytest.approx(exact,
                                                                                rel=0.01)
    messages = [r.getMessage() for r in caplog.records]
    assert not [m for m in messages if "diverges statically" in m]
    assert "diverges" not in tracker.latest_prediction_.reason
    # the early models' crossings were there, and were looked at
    assert [m for m in messages if "unstable at the run's own condition already" in m]
    assert [m for m in messages if "not below the flutter point's" in m]
