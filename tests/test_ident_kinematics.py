"""A run's q and q' checked against each other: a solver's own state agrees with the
trapezoidal rule, noisy measurements do not, and the service says so once per run."""

import logging

import numpy as np
import pytest
from flutterscope.ident.kinematics import NOISY_MISFIT, KinematicCheck, noisy_misfit_limit
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import KINEMATIC_CHECK_SAMPLES, RunTracker
from flutterscope.wire.convert import run_description

from tests.service_runs import jones_run


def test_a_sampled_sinusoid_misses_the_trapezoidal_rule_by_one_minus_h_cot_h():
    # q = sin(w t), q' = w cos(w t): per step the rule's residual over the change in q is
    # 1 - h cot h with h = w dt / 2, whatever the phase (sum-to-product identities)
    omega, dt = 2.0, 2 * np.pi / 2.0 / 40  # 40 samples per period
    time = dt * np.arange(200)
    q = np.column_stack([np.sin(omega * time), 0.3 * np.sin(omega * time + 1.0)])
    qdot = np.column_stack([omega * np.cos(omega * time), 0.3 * omega * np.cos(omega * time + 1.0)])
    check = KinematicCheck(200).update(q, qdot, dt)
    h = omega * dt / 2
    np.testing.assert_allclose(check.misfit_, 1 - h / np.tan(h), rtol=1e-9)


def test_the_newmark_state_satisfies_the_rule_exactly_and_blocks_change_nothing():
    run = jones_run()
    _, _, q, qdot, _, _ = run.arrays()
    at_once = KinematicCheck(300).update(q, qdot, run.info.dt)
    assert np.max(at_once.misfit_) < 1e-10  # average acceleration: the rule is its update
    in_blocks = KinematicCheck(300)
    for start, stop in ((0, 1), (1, 7), (7, 150), (150, 1000)):
        assert in_blocks.misfit_ is None
        in_blocks.update(q[start:stop], qdot[start:stop], run.info.dt)
    np.testing.assert_array_equal(in_blocks.misfit_, at_once.misfit_)


def noisy(run, level, seed=0):
    """``run.arrays()`` with Gaussian noise of ``level`` times each signal's RMS."""
    rng = np.random.default_rng(seed)
    step, time, *signals = run.arrays()
    return step, time, *(s + level * np.sqrt(np.mean(s**2, axis=0)) * rng.standard_normal(
        s.shape) for s in signals)


@pytest.mark.parametrize("level, warned", [(0.0, False), (0.001, False), (0.01, True)])
def test_the_tracker_says_once_when_q_and_qdot_look_noisy(level, warned, caplog):
    run = jones_run()
    tracker = RunTracker(run_description(run.info),
                         TrackerSettings(predict_every=10**9, predict_growth=0.0))
    with caplog.at_level(logging.WARNING, logger="flutterscope.online.tracker"):
        tracker.add_samples(*noisy(run, level))
    messages = [r.getMessage() for r in caplog.records if "disagree" in r.getMessage()]
    assert bool(np.max(tracker.kinematic_misfit_) > NOISY_MISFIT) is warned
    assert len(messages) == (1 if warned else 0)
    if warned:
        assert f"the first {KINEMATIC_CHECK_SAMPLES} samples" in messages[0]
        assert "--predict-growth 0" in messages[0] and "--instruments" in messages[0]


def test_a_gap_before_the_check_is_done_starts_it_again_after_the_gap():
    run = jones_run()
    tracker = RunTracker(run_description(run.info),
                         TrackerSettings(predict_every=10**9, predict_growth=0.0))
    step, time, *signals = noisy(run, 0.01)
    tracker.add_samples(step[:100], time[:100], *(s[:100] for s in signals))
    assert tracker.kinematic_misfit_ is None
    # the first samples after the gap are compared with each other, not with step 99
    after = slice(150, 150 + KINEMATIC_CHECK_SAMPLES)
    tracker.add_samples(step[after], time[after], *(s[after] for s in signals))
    _, _, q, qdot, _, _ = (s[after] for s in noisy(run, 0.01))
    expected = KinematicCheck(KINEMATIC_CHECK_SAMPLES).update(q, qdot, run.info.dt).misfit_
    np.testing.assert_allclose(tracker.kinematic_misfit_, expected, rtol=1e-12)


@pytest.mark.parametrize("per_period", [10, 20, 40])
def test_a_velocity_differenced_from_q_stays_below_the_limit_at_its_sampling(per_period):
    # the tail adapter's second-order backward difference misses the rule by (w dt)^2 / 4
    omega = 3.0
    dt = 2 * np.pi / omega / per_period
    q = np.sin(omega * dt * np.arange(400))[:, None]
    qdot = (3 * q[2:] - 4 * q[1:-1] + q[:-2]) / (2 * dt)
    misfit = KinematicCheck(300).update(q[2:302], qdot[:300], dt).misfit_[0]
    assert misfit == pytest.approx((omega * dt) ** 2 / 4, rel=0.05)
    assert misfit < noisy_misfit_limit(omega, dt) / 3.9
