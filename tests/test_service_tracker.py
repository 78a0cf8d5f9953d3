"""The per-run tracker: identification fed sample by sample, gaps, cadence, the answer."""

import numpy as np
import pytest
from flutterscope.ident.identifiability import FREE_DECAY
from flutterscope.online.records import EstimateRecord, PredictionRecord, RunDescription
from flutterscope.online.schedule import prediction_spacing
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import RunTracker
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.convert import run_description, sample_block

from tests.reference_systems import JONES_LAGS, released_decay, samples_of, typical_section
from tests.service_runs import MODES, drifting_jones_run, growing_schedule, jones_run


def tracker(run, **options):
    """Predicting every 500 samples (a fixed cadence: no growth) unless told otherwise."""
    defaults = dict(predict_every=500, predict_growth=0.0, estimate_every=250, window=3)
    return RunTracker(run_description(run.info), TrackerSettings(**{**defaults, **options}))


def settle_samples(run) -> int:
    """Samples the lag filters run after a restart before the fit: the slowest lag root
    (beta = 0.05) to 1e-4 of its start-up error, ln(1e4) b / (V beta), read off the rule."""
    return int(np.ceil(np.log(1e4) * run.info.reference_length
                       / (run.info.velocity * 0.05) / run.info.dt))


def predictions(records):
    return [record for record in records if isinstance(record, PredictionRecord)]


@pytest.fixture(scope="module")
def fed_at_once():
    run = jones_run()
    follower = tracker(run)
    return run, follower, follower.add_samples(*run.arrays())


def test_predicts_the_exact_flutter_dynamic_pressure_within_one_percent_and_converges(fed_at_once):
    run, follower, records = fed_at_once
    last = predictions(records)[-1]
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)
    assert last.flutter_mode is not None
    low, high = last.flutter_interval
    assert low < last.flutter_dynamic_pressure < high
    assert follower.monitor_.converged_ and last.converged
    assert follower.monitor_.converged_at_step_ < run.n_steps - 1


def test_the_drift_term_makes_a_run_with_a_drifting_force_converge_on_the_exact_flutter():
    # The built-in simulation with a constant and a drifting force no motion explains (a
    # flow solver's mean force), felt and published: the defaults' estimate is off by
    # ~3 % and never converges; with the drift term it is where the clean run's is.
    run = drifting_jones_run()
    exact = run.exact_flutter_dynamic_pressure
    for drift_terms, converges in ((0, False), (2, True)):
        follower = RunTracker(run_description(run.info), TrackerSettings(drift_terms=drift_terms))
        last = predictions(follower.add_samples(*run.arrays()))[-1]
        assert follower.monitor_.converged_ is converges
        error = abs(last.flutter_dynamic_pressure / exact - 1)
        assert error > 0.01 if not converges else error < 1e-3


def test_every_prediction_carries_a_damping_band_around_each_branch(fed_at_once):
    _, _, records = fed_at_once
    for record in predictions(records):
        assert record.damping_ratio_low.shape == record.damping_ratio.shape
        assert np.all(record.damping_ratio_low <= record.damping_ratio)
        assert np.all(record.damping_ratio <= record.damping_ratio_high)
        # no aerodynamics at q = 0: the structure's own damping, known exactly
        np.testing.assert_allclose(record.damping_ratio_high[0] - record.damping_ratio_low[0],
                                   0.0, atol=1e-12)
        # open on both sides away from q = 0 (none of the section's roots turns real here)
        assert np.all(record.damping_ratio_low[1:] < record.damping_ratio[1:])
        assert np.all(record.damping_ratio[1:] < record.damping_ratio_high[1:])


def test_current_estimate_matches_the_exact_modes_at_the_run_condition(fed_at_once):
    run, _, records = fed_at_once
    estimate = [record for record in records if isinstance(record, EstimateRecord)][-1]
    assert estimate.identifiable
    np.testing.assert_allclose(estimate.frequency, run.info.reference_frequency, rtol=0.01)
    np.testing.assert_allclose(estimate.damping_ratio, run.info.reference_damping_ratio,
                               atol=0.005)


def test_records_come_at_the_cadence_in_samples(fed_at_once):
    _, _, records = fed_at_once
    assert [r.step for r in records if isinstance(r, PredictionRecord)] == [
        499, 999, 1499, 1999, 2499, 2999]
    assert [r.step for r in records if isinstance(r, EstimateRecord)][:3] == [249, 499, 749]


def test_block_size_never_changes_a_number(fed_at_once):
    run, _, at_once = fed_at_once
    follower = tracker(run)
    edges = [0, 1, 7, 250, 251, 999, 1000, 1733, 2500, run.n_steps]
    in_blocks = []
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        in_blocks += follower.add_samples(*run.arrays(slice(start, end)))
    assert len(in_blocks) == len(at_once)
    for one, other in zip(in_blocks, at_once, strict=True):
        assert type(one) is type(other) and one.step == other.step
        if isinstance(one, PredictionRecord):
            assert one.flutter_dynamic_pressure == other.flutter_dynamic_pressure
            assert one.flutter_interval == other.flutter_interval
            np.testing.assert_array_equal(one.damping_ratio, other.damping_ratio)
            np.testing.assert_array_equal(one.damping_ratio_low, other.damping_ratio_low)
            np.testing.assert_array_equal(one.damping_ratio_high, other.damping_ratio_high)


def test_samples_held_until_a_record_is_due_give_the_numbers_of_one_block(fed_at_once):
    """A call on a few samples holds them (copied) until an estimate or a prediction is due:
    fed one at a time from arrays the caller overwrites, with the estimator read on the way,
    the records, the estimator and the count to the next prediction are those of one block."""
    run, at_once_tracker, at_once = fed_at_once
    follower = tracker(run)
    arrays = run.arrays()
    reused = [np.empty_like(array[:1]) for array in arrays]
    records, left = [], follower.samples_to_next_prediction()
    for k in range(run.n_steps):
        for buffer, array in zip(reused, arrays, strict=True):
            buffer[:] = array[k : k + 1]
        new = follower.add_samples(*reused)
        records += new
        expected = left - 1 if not predictions(new) else 500
        left = follower.samples_to_next_prediction()
        assert left == expected
        if k == 1234:  # reading the estimator identifies what is held: all 1,235 samples
            assert follower._pending_count > 0  # held, not identified yet
            prefix = tracker(run)
            prefix.add_samples(*(array[: k + 1] for array in arrays))
            np.testing.assert_array_equal(follower.estimator_.coefficients_,
                                          prefix.estimator_.coefficients_)
            assert follower._pending_count == 0
    assert follower.n_samples_ == at_once_tracker.n_samples_ == run.n_steps
    assert [(type(r), r.step) for r in records] == [(type(r), r.step) for r in at_once]
    for one, other in zip(predictions(records), predictions(at_once), strict=True):
        assert one.flutter_dynamic_pressure == other.flutter_dynamic_pressure
        np.testing.assert_array_equal(one.damping_ratio_high, other.damping_ratio_high)
    np.testing.assert_array_equal(follower.estimator_.coefficients_,
                                  at_once_tracker.estimator_.coefficients_)


def test_a_gap_is_counted_and_restarts_the_identification():
    run = jones_run()
    follower = tracker(run)
    follower.add_samples(*run.arrays(slice(0, 700)))
    first_estimator = follower.estimator_
    records = follower.add_samples(*run.arrays(slice(710, 2000)))
    assert (follower.n_gaps_, follower.n_missing_) == (1, 10)
    assert follower.estimator_ is not first_estimator
    assert follower.n_samples_ == 700 + 1290
    # After the restart the lag filters settle first (the slowest lag, beta = 0.05, to
    # 1e-4 of its start-up error), then the cadence counts 500 fitted samples.
    settle = settle_samples(run)
    assert [r.step for r in predictions(records)] == [710 + settle + 499]


def test_by_default_predictions_come_early_then_spread_to_predict_every():
    run = jones_run()
    records = RunTracker(run_description(run.info)).add_samples(*run.arrays())
    steps = [r.step for r in predictions(records)]
    assert steps == growing_schedule(run.n_steps, most=500, growth=0.125)
    # 25 apart for the first 200 samples, 1/8 of those taken up to 4000, then 500
    assert steps[:9] == [24, 49, 74, 99, 124, 149, 174, 199, 224]
    spacing = np.diff(steps)
    assert np.all(np.diff(spacing) >= 0) and spacing.max() <= 500


@pytest.mark.parametrize("first", [0, 1000])  # from rest, and joined late (a warm-up)
def test_samples_to_next_prediction_end_exactly_at_each_prediction(first):
    run = jones_run()
    follower = RunTracker(run_description(run.info))  # the growing default schedule
    expected = [step for step in (
        first + settle_samples(run) * (first > 0) + taken
        for taken in growing_schedule(run.n_steps, most=500, growth=0.125))
        if step < run.n_steps]
    start, ends = first, []
    while start < run.n_steps:
        end = min(run.n_steps, start + follower.samples_to_next_prediction())
        records = follower.add_samples(*run.arrays(slice(start, end)))
        # each cut ends on the prediction: nothing after it in the records
        assert not records or records[-1] is follower.latest_prediction_ or end == run.n_steps
        ends += [r.step for r in predictions(records)]
        # before its first sample the tracker cannot know whether it warms up first
        assert end == run.n_steps or start == first > 0 or ends[-1] == end - 1
        start = end
    assert ends == expected


def test_a_growing_schedule_stops_growing_at_predict_every():
    # 1/8 of the samples reaches 100 at 800 samples: from there every 100
    run = jones_run()
    records = tracker(run, predict_every=100, predict_growth=0.125).add_samples(*run.arrays())
    steps = [r.step for r in predictions(records)]
    assert steps == growing_schedule(run.n_steps, most=100, growth=0.125)
    assert np.diff(steps)[-15:].tolist() == [100] * 15
    assert prediction_spacing(10_000, 500, 0.125) == 500
    assert prediction_spacing(25, 500, 1e308) == 500  # no overflow in ceil
    assert prediction_spacing(0, 20, 0.125) == 20  # fewer than 25 apart when told so


@pytest.mark.parametrize("growth", [0.0, 0.125])
def test_block_size_never_changes_where_predictions_come(growth):
    run = jones_run()
    at_once = tracker(run, predict_growth=growth).add_samples(*run.arrays())
    follower = tracker(run, predict_growth=growth)
    edges = [0, 1, 7, 24, 26, 250, 251, 999, 1000, 1733, 2500, run.n_steps]
    in_blocks = []
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        in_blocks += follower.add_samples(*run.arrays(slice(start, end)))
    assert [(type(r), r.step) for r in in_blocks] == [(type(r), r.step) for r in at_once]
    assert [r.flutter_dynamic_pressure for r in predictions(in_blocks)] == [
        r.flutter_dynamic_pressure for r in predictions(at_once)]


def test_after_a_gap_the_growing_schedule_starts_again_from_its_fewest_samples():
    run = jones_run()
    follower = tracker(run, predict_growth=0.125)
    follower.add_samples(*run.arrays(slice(0, 700)))
    records = follower.add_samples(*run.arrays(slice(710, 2000)))
    settle = settle_samples(run)
    first = 710 + settle
    assert [r.step for r in predictions(records)] == [
        first + step for step in growing_schedule(2000 - first, most=500, growth=0.125)]


@pytest.mark.parametrize("growth", [-0.1, float("nan"), float("inf")])
def test_a_negative_infinite_or_nan_growth_is_refused_naming_it(growth):
    with pytest.raises(ValueError, match=r"predict_growth: expected a finite number >= 0"):
        RunTracker(run_description(jones_run().info), TrackerSettings(predict_growth=growth))


def fast_follower(run, **options):
    """A tracker predicting every 25 samples (a flow solver's cadence)."""
    return tracker(run, predict_every=25, estimate_every=25, window=5, **options)


def test_the_window_fraction_reaches_the_stop_decision():
    # The last-half window holds the last 5 predictions and more: it can only stop later.
    run = jones_run()
    count_only, halves = fast_follower(run, window_fraction=0.0), fast_follower(run)
    for follower in (count_only, halves):
        follower.add_samples(*run.arrays())
    assert (count_only.monitor_.window_fraction, halves.monitor_.window_fraction) == (0.0, 0.5)
    assert count_only.monitor_.converged_at_step_ < halves.monitor_.converged_at_step_


def test_after_a_gap_the_stop_decision_is_that_of_a_run_joined_there():
    # Samples count from the restart: the predictions and the stop after a gap are those
    # of a tracker that joined the run at the step after it.
    run = jones_run()
    gapped, joined = fast_follower(run), fast_follower(run)
    gapped.add_samples(*run.arrays(slice(0, 150)))  # too short to converge
    after_gap = predictions(gapped.add_samples(*run.arrays(slice(700, None))))
    from_join = predictions(joined.add_samples(*run.arrays(slice(700, None))))
    assert [(p.step, p.flutter_dynamic_pressure, p.converged, p.reason) for p in after_gap] == [
        (p.step, p.flutter_dynamic_pressure, p.converged, p.reason) for p in from_join]
    assert gapped.monitor_.converged_at_step_ == joined.monitor_.converged_at_step_ is not None


def test_the_stop_decision_does_not_depend_on_the_step_numbers():
    # The same late-joined samples labelled 1,000 steps later stop 1,000 steps later.
    run = jones_run()
    stops = []
    for offset in (0, 1000):
        step, time, *signals = run.arrays(slice(700, None))
        follower = fast_follower(run)
        follower.add_samples(step + offset, time + offset * run.info.dt, *signals)
        stops.append(follower.monitor_.converged_at_step_)
    assert stops[0] is not None and stops[1] == stops[0] + 1000


def test_a_convergence_declared_before_a_gap_stands():
    run = jones_run()
    follower = fast_follower(run)
    follower.add_samples(*run.arrays(slice(0, 1500)))
    converged_at = follower.monitor_.converged_at_step_
    assert converged_at is not None
    after_gap = predictions(follower.add_samples(*run.arrays(slice(1600, None))))
    assert follower.n_gaps_ == 1 and follower.monitor_.converged_at_step_ == converged_at
    assert after_gap and all(p.converged for p in after_gap)


def test_a_late_join_settles_the_lag_filters_and_still_predicts_within_one_percent():
    run = jones_run(n_steps=3500)
    follower = tracker(run)
    records = follower.add_samples(*run.arrays(slice(1000, None)))
    last = predictions(records)[-1]
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)


def test_steps_that_do_not_increase_are_refused():
    run = jones_run()
    follower = tracker(run)
    follower.add_samples(*run.arrays(slice(0, 10)))
    with pytest.raises(ValueError, match=r"expected steps increasing strictly; found \[5 6 7\]"):
        follower.add_samples(*run.arrays(slice(5, 20)))


def test_a_bad_sample_is_refused_by_the_call_that_brings_it_though_its_samples_are_held():
    run = jones_run()
    follower = tracker(run)
    follower.add_samples(*run.arrays(slice(0, 10)))  # held from here on: nothing due
    step, time, q, qdot, force, qddot = run.arrays(slice(10, 11))
    with pytest.raises(ValueError, match=r"Samples.qdot: expected finite values"):
        follower.add_samples(step, time, q, np.full_like(qdot, np.nan), force, qddot)
    with pytest.raises(ValueError, match=r"Samples: expected 2 modes like the RunCondition"):
        follower.add_samples(step, time, *(np.hstack([s, s[:, :1]])
                                           for s in (q, qdot, force, qddot)))
    with pytest.raises(ValueError, match=r"add_samples: expected signals of shape \(1, 2\)"):
        follower.add_samples(step, time, *run.arrays(slice(10, 12))[2:])
    assert follower.add_samples(step, time, q, qdot, force, qddot) == []
    assert follower.n_samples_ == 11 and follower.last_step_ == 10


def test_unknown_model_and_bad_cadence_are_rejected_with_the_allowed_values():
    info = jones_run().info
    with pytest.raises(ValueError, match=r"model: expected one of \{rational, mimo, mimo0, "
                                         r"mimo-ar, coupled\}; found 'arx'"):
        RunTracker(run_description(info), TrackerSettings(model="arx"))
    with pytest.raises(ValueError, match=r"predict_every: expected an integer >= 1; found 0"):
        RunTracker(run_description(info), TrackerSettings(predict_every=0))
    with pytest.raises(ValueError, match=r"grid_points: expected an integer >= 2; found True"):
        RunTracker(run_description(info), TrackerSettings(grid_points=True))


@pytest.mark.parametrize(("options", "message"), [
    # predict needs two grid points at least
    (dict(grid_points=1), r"grid_points: expected an integer >= 2; found 1"),
    (dict(grid_max_ratio=0.0), r"grid_max_ratio: expected a finite number > 0 \[-\] \(times "
                               r"the run's dynamic pressure\); found 0.0"),
    (dict(grid_max_ratio=-4.0), r"grid_max_ratio: expected a finite number > 0 .*; found -4.0"),
    (dict(grid_max_ratio=float("inf")), r"grid_max_ratio: expected a finite number > 0 .*; "
                                        r"found inf"),
])
def test_a_grid_predict_cannot_use_is_rejected_when_the_tracker_is_built(options, message):
    with pytest.raises(ValueError, match=message):
        RunTracker(run_description(jones_run().info), TrackerSettings(**options))


def test_fixed_lags_keep_the_given_roots_where_the_default_estimates_them(fed_at_once):
    run, estimating, _ = fed_at_once
    assert estimating.estimator_.lag_estimate_ is not None  # the default estimated its roots
    # The simulated section's own roots (R.T. Jones'): the fit with them fixed is exact.
    fixed = tracker(run, fixed_lags=tuple(JONES_LAGS))
    last = predictions(fixed.add_samples(*run.arrays()))[-1]
    np.testing.assert_array_equal(fixed.estimator_.lags_, JONES_LAGS)
    assert fixed.estimator_.lag_estimate_ is None
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)


@pytest.mark.parametrize(("options", "message"), [
    (dict(fixed_lags=(0.05, -0.2)), r"distinct finite reduced frequencies > 0; "
                                    r"found \(0.05, -0.2\)"),
    (dict(fixed_lags=(0.3, 0.3)), r"distinct finite reduced frequencies > 0"),
    (dict(fixed_lags=(0.3,), model="mimo"), r"expected the 'rational' model .* found model 'mimo'"),
])
def test_bad_fixed_lags_are_rejected_when_the_tracker_is_built(options, message):
    with pytest.raises(ValueError, match=message):
        RunTracker(run_description(jones_run().info), TrackerSettings(**options))


def test_the_prefilter_low_passes_at_its_multiple_of_the_highest_structural_frequency():
    # --prefilter 2: the model's cutoff is twice the structure's highest natural frequency
    # (sqrt of the largest eigenvalue of K u = w^2 M u, undamped here), and the tracker's
    # fit is the prefiltered model's on the same samples.
    import scipy.linalg
    from flutterscope.ident.data import Samples
    from flutterscope.ident.rational import RationalModel

    run = jones_run()
    filtered = tracker(run, prefilter=2.0)
    filtered.add_samples(*run.arrays())
    condition = filtered.run.condition
    highest = np.sqrt(scipy.linalg.eigh(condition.stiffness, condition.mass,
                                        eigvals_only=True).max())
    assert filtered.estimator_.prefilter_cutoff == pytest.approx(2 * highest, rel=1e-12)
    _, _, q, qdot, force, qddot = run.arrays()
    direct = RationalModel(prefilter_cutoff=2 * highest).reset(condition).update(
        Samples(dt=run.info.dt, q=q, qdot=qdot, qddot=qddot, force=force))
    np.testing.assert_array_equal(filtered.estimator_.coefficients_, direct.coefficients_)
    assert tracker(run).settings.prefilter == 0.0  # the default: no prefilter


@pytest.mark.parametrize("prefilter", [0.3, 0.1])
def test_a_prefilter_that_leaves_few_rows_is_followed_to_the_end(prefilter):
    # A low cutoff against the step (as a flow solver's small dt with --prefilter 3 gives)
    # decimates to a few rows per estimate: the lag-root estimate's QR triangle is then not
    # square, and the fit may have fewer rows than parameters at an estimate's step. The
    # run is followed to its end, and an estimate is reported only once its residual's RMS
    # exists (more rows than parameters), finite.
    run = jones_run()
    followed = tracker(run, prefilter=prefilter)
    records = followed.add_samples(*run.arrays())
    estimates = [record for record in records if isinstance(record, EstimateRecord)]
    fit = followed.estimator_.rls_
    assert fit is not None and fit.effective_samples_ > fit.n_parameters
    assert all(np.isfinite(record.residual_rms) for record in estimates)
    assert followed.finish() is not None


@pytest.mark.parametrize(("options", "message"), [
    (dict(prefilter=-1.0), r"prefilter: expected a finite number >= 0 \[-\] \(a multiple of "
                           r"the highest structural frequency"),
    (dict(prefilter=float("nan")), r"prefilter: expected a finite number >= 0"),
    (dict(prefilter=3.0, model="coupled"), r"not to the coupled model"),
])
def test_bad_prefilters_are_rejected_when_the_tracker_is_built(options, message):
    with pytest.raises(ValueError, match=message):
        RunTracker(run_description(jones_run().info), TrackerSettings(**options))


def test_an_unknown_model_is_refused_by_the_tracker_and_the_estimator_factory_alike():
    from flutterscope.online.estimator_setup import make_estimator

    message = r"model: expected one of \{rational, mimo, mimo0, mimo-ar, coupled\}; found 'arx'"
    with pytest.raises(ValueError, match=message):
        RunTracker(run_description(jones_run().info), TrackerSettings(model="arx"))
    with pytest.raises(ValueError, match=message):
        make_estimator("arx", has_acceleration=True)


def test_samples_without_acceleration_are_reported_once_as_a_fit_without_apparent_mass(caplog):
    run = jones_run()
    step, time, q, qdot, force, _ = run.arrays(slice(0, 1200))
    follower = tracker(run)
    with caplog.at_level("WARNING", logger="flutterscope.online.tracker"):
        follower.add_samples(step[:600], time[:600], q[:600], qdot[:600], force[:600])
        follower.add_samples(step[600:], time[600:], q[600:], qdot[600:], force[600:])
    warnings = [r.getMessage() for r in caplog.records if "no q''" in r.getMessage()]
    assert warnings == [f"run {run.info.run_id!r}: the samples carry no q''; the rational model "
                        "is fitted without its apparent-mass term A2 (biased when the "
                        "aerodynamics has one: publish q'' if the solver has it)"]
    assert not follower.estimator_.use_acceleration


def test_each_run_gets_the_first_of_the_analyses_repeated_warnings(caplog):
    # a long-lived service follows many runs: a repeated analysis warning (ambiguous mode
    # tracking, p-k) is a WARNING once per run, not once per process
    import logging

    log = logging.getLogger("flutterscope.model.flutter")
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.flutter"):
        first = tracker(jones_run())
        first.warn_once_(log, "ambiguous at %d", 1)
        first.warn_once_(log, "ambiguous at %d", 2)
        second = tracker(jones_run(run_id="next"))
        second.warn_once_(log, "ambiguous at %d", 3)
    levels = [(r.levelno, r.getMessage().split(" (")[0]) for r in caplog.records
              if r.getMessage().startswith("ambiguous")]
    assert levels == [(logging.WARNING, "ambiguous at 1"), (logging.DEBUG, "ambiguous at 2"),
                      (logging.WARNING, "ambiguous at 3")]


def test_a_run_joining_neither_rearms_nor_silences_another_runs_warnings(caplog):
    # Two runs in one process: the second tracker's start does not make the first warn
    # again, and the first having warned does not keep the second quiet.
    import logging

    log = logging.getLogger("flutterscope.model.flutter")
    first = tracker(jones_run())
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.flutter"):
        first.warn_once_(log, "ambiguous in run %s", "first")
        second = tracker(jones_run(run_id="next"))
        first.warn_once_(log, "ambiguous in run %s", "first")
        second.warn_once_(log, "ambiguous in run %s", "next")
        second.warn_once_(log, "ambiguous in run %s", "next")
        first.warn_once_(log, "ambiguous in run %s", "first")
    levels = [(r.levelno, r.getMessage().split(" (")[0]) for r in caplog.records
              if r.getMessage().startswith("ambiguous")]
    assert levels == [(logging.WARNING, "ambiguous in run first"),
                      (logging.DEBUG, "ambiguous in run first"),
                      (logging.WARNING, "ambiguous in run next"),
                      (logging.DEBUG, "ambiguous in run next"),
                      (logging.DEBUG, "ambiguous in run first")]


def test_a_prediction_without_a_crossing_says_which_range_it_searched():
    # the run is at half its flutter dynamic pressure: a range up to 1.5 x misses it
    run = jones_run()
    follower = tracker(run, grid_max_ratio=1.5)
    last = predictions(follower.add_samples(*run.arrays()))[-1]
    assert last.flutter_dynamic_pressure is None and not last.converged
    run_pressure = run.info.dynamic_pressure
    assert last.reason == (f"no flutter crossing in the prediction range, 0 .. "
                           f"{1.5 * run_pressure:.4g} Pa (1.5 x the run's dynamic pressure)")


def diverging(run, growth_per_step: float, from_step: int):
    """The run's arrays with every channel multiplied by ``growth_per_step**(k - from_step)``
    from ``from_step`` on: a response that grows without bound, as above flutter."""
    step, time, q, qdot, force, qddot = run.arrays()
    factor = growth_per_step ** np.clip(np.arange(step.size) - from_step, 0, None)[:, None]
    return step, time, q * factor, qdot * factor, force * factor, qddot * factor


def test_a_diverged_response_ends_the_identification_at_the_first_sample_beyond_the_limit():
    from flutterscope.online.tracker import DIVERGENCE_GROWTH, DIVERGENCE_REFERENCE_SAMPLES

    run = jones_run()
    arrays = diverging(run, 1.02, 600)
    step, q = arrays[0], arrays[2]
    # the limit read off the samples, independently of the tracker: the early amplitude of
    # the first samples with motion, and the first later sample beyond a million times it
    amplitude = np.abs(q).max(axis=1)
    moving = np.flatnonzero(amplitude > 0)[:DIVERGENCE_REFERENCE_SAMPLES]
    limit = DIVERGENCE_GROWTH * amplitude[moving].max()
    later = np.arange(step.size) > moving[-1]
    expected = int(step[np.flatnonzero(later & (amplitude > limit))[0]])
    in_one = tracker(run)
    in_one.add_samples(*arrays)
    in_blocks = tracker(run)
    for start in range(0, step.size, 97):
        in_blocks.add_samples(*(None if a is None else a[start:start + 97] for a in arrays))
    assert in_one.diverged_at_step_ == in_blocks.diverged_at_step_ == expected
    assert in_one.n_samples_ == expected - int(step[0])  # nothing from there on
    assert f"diverged at step {expected}" in in_one.divergence_reason_
    last = in_one.finish()
    assert last is not None and last.step == expected - 1


def test_a_response_within_the_limit_never_counts_as_diverged(fed_at_once):
    _, follower, _ = fed_at_once
    assert follower.diverged_at_step_ is None and follower.divergence_reason_ == ""


def _singular_reasons(tracker, signals, excitation):
    """The reasons of the tracker's singular predictions, one per sample, over ``signals``
    (step, time, q, qdot, force, qddot) with ``excitation`` published beside them."""
    records = tracker.add_samples(*signals, excitation)
    reasons = [record.reason for record in records if "numerically singular" in record.reason]
    assert reasons, "no singular start: the test means nothing"
    return reasons


def test_an_early_forced_run_has_too_few_samples_yet_and_a_free_decay_is_named_as_one():
    # Every sample predicts, from the first: the first rows with more samples than
    # regressors are singular (13-23 here, fewer than 10 per regressor).
    every_sample = TrackerSettings(predict_every=1, predict_growth=0, estimate_every=1000)
    # Jones' section forced from step 0 by random forces on both modes, published as the
    # samples' excitation: forced, only too few samples yet
    run = jones_run()
    early = slice(0, 40)
    assert np.all(np.abs(run.trajectory.excitation[early]).max(axis=0) > 0)
    reasons = _singular_reasons(RunTracker(run_description(run.info), every_sample),
                                run.arrays(early), run.trajectory.excitation[early])
    assert all("the run is forced" in reason and "too few samples yet" in reason
               and "free decay" not in reason for reason in reasons)
    # the same section released from a displacement, nothing applied (the excitation
    # channel there and zero): a free decay however few the samples, never "too few"
    section, dt = typical_section(), run.info.dt
    condition = section.condition(run.info.dynamic_pressure, dt)
    decay = samples_of(released_decay(section, run.info.dynamic_pressure, dt, 40,
                                      np.array([0.1, 0.05])), dt)
    step = np.arange(40)
    tracker = RunTracker(RunDescription("decay", MODES, condition), every_sample)
    reasons = _singular_reasons(tracker, (step, step * dt, decay.q, decay.qdot, decay.force,
                                          decay.qddot), np.zeros_like(decay.q))
    assert all(reason.endswith("the samples carry no excitation (absent or zero): "
                               + FREE_DECAY) for reason in reasons)
    # without an excitation channel at all: the same
    tracker = RunTracker(RunDescription("decay", MODES, condition), every_sample)
    assert _singular_reasons(tracker, (step, step * dt, decay.q, decay.qdot, decay.force,
                                       decay.qddot), None) == reasons


def test_the_samples_excitation_reaches_the_tracker_when_every_sample_carries_it():
    messages = [pb.Sample(step=step, time=0.1 * step, q=[1.0, 2.0], qdot=[0.0, 0.0],
                          force=[0.0, 0.0], excitation=[step, -step]) for step in range(3)]
    block = sample_block(messages, 2)
    np.testing.assert_array_equal(block.excitation, [[0, 0], [1, -1], [2, -2]])
    np.testing.assert_array_equal(block.part(1, 3).excitation, [[1, -1], [2, -2]])
    messages.append(pb.Sample(step=3, time=0.3, q=[1.0, 2.0], qdot=[0.0, 0.0],
                              force=[0.0, 0.0]))
    assert sample_block(messages, 2).excitation is None


def test_a_followed_flutter_point_is_the_traced_diagram_s_on_the_same_model():
    # The default (growing) schedule: between two diagrams a prediction follows the flutter
    # point alone. On the same estimator the whole traced diagram (another search: every
    # branch over the grid, Newton between grid points) gives the same point, interval and
    # current modes.
    from flutterscope.online.predictions import predicted_record

    run = jones_run()
    follower = RunTracker(run_description(run.info))
    arrays, fed, compared = run.arrays(), 0, 0
    while compared < 4:
        count = follower.samples_to_next_prediction()
        follower.add_samples(*(array[fed:fed + count] for array in arrays))
        fed += count
        latest = follower.latest_prediction_
        if latest is None or not latest.flutter_point_only:
            continue
        assert latest.step == fed - 1 and latest.dynamic_pressure.shape == (0,)
        traced = predicted_record(follower.estimator_, follower.run.condition, follower.grid,
                                  np.zeros(2), step=latest.step, time=latest.time,
                                  model_name="rational")
        assert not traced.flutter_point_only and traced.dynamic_pressure.size == 41
        assert latest.flutter_mode == traced.flutter_mode
        assert latest.flutter_dynamic_pressure == pytest.approx(
            traced.flutter_dynamic_pressure, rel=1e-9)
        assert latest.flutter_frequency == pytest.approx(traced.flutter_frequency, rel=1e-9)
        np.testing.assert_allclose(latest.flutter_interval, traced.flutter_interval, rtol=1e-7)
        np.testing.assert_allclose(latest.current_frequency, traced.current_frequency,
                                   rtol=1e-9)
        np.testing.assert_allclose(latest.current_damping_ratio, traced.current_damping_ratio,
                                   rtol=1e-7)
        compared += 1


def test_the_stop_and_the_end_of_a_run_are_decided_on_a_traced_diagram():
    run = jones_run()
    follower = RunTracker(run_description(run.info))  # the growing schedule
    arrays, fed, records = run.arrays(), 0, []
    while not (follower.monitor_.converged_ and records[-1].flutter_point_only):
        count = follower.samples_to_next_prediction()
        records += predictions(follower.add_samples(*(array[fed:fed + count]
                                                      for array in arrays)))
        fed += count
    (at_stop,) = [r for r in records if r.step == follower.monitor_.converged_at_step_]
    assert at_stop.converged and not at_stop.flutter_point_only
    assert at_stop.dynamic_pressure.size == 41
    assert any(r.flutter_point_only for r in records if r.step < at_stop.step)
    # The run ends on a followed point: finish traces its diagram at the same step, with
    # the same verdict.
    last = records[-1]
    assert last.step == fed - 1 and last.converged
    final = follower.finish()
    assert not final.flutter_point_only and final.step == last.step
    assert final.converged and final.dynamic_pressure.size == 41
    assert final.flutter_dynamic_pressure == pytest.approx(last.flutter_dynamic_pressure,
                                                           rel=1e-9)
    assert follower.monitor_.n_predictions_ == len(records)  # no second decision


@pytest.mark.parametrize("options", [{"model": "mimo"}, {"sweep": "velocity"}])
def test_models_and_sweeps_without_the_density_derivative_trace_every_prediction(options):
    # The FIR models' eigenproblem has no d lambda / d q2, and a velocity sweep is not
    # along the density: each of their predictions is a whole diagram.
    run = jones_run()
    follower = RunTracker(run_description(run.info), TrackerSettings(**options))
    records = [r for r in predictions(follower.add_samples(*run.arrays(slice(0, 1500))))
               if r.identifiable]
    assert len(records) > 10
    assert not any(r.flutter_point_only for r in records)
    assert all(r.dynamic_pressure.size == 41 for r in records)
