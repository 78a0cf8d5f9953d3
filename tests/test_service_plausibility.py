"""The plausibility check of an identified model against the run's own response
(docs/method.md §8.3): the dimensional section published right, with its plunge force's
sign flipped, and with the excitation inside the force, through the tracker as the service
and analyze run it."""

import numpy as np
import pytest
from flutterscope.online.plausibility import BLOCK_SAMPLES, ResponseCheck
from flutterscope.online.records import PredictionRecord
from flutterscope.online.tracker import RunTracker
from flutterscope.wire.convert import run_description

from tests.service_runs import section_run


def tracked(run, block: int | None = None) -> tuple[RunTracker, list[PredictionRecord]]:
    tracker = RunTracker(run_description(run.info))
    step, time, q, qdot, force, qddot = run.arrays()
    records = []
    for start in range(0, len(step), block or len(step)):
        part = slice(start, start + (block or len(step)))
        records += tracker.add_samples(step=step[part], time=time[part], q=q[part],
                                       qdot=qdot[part], force=force[part], qddot=qddot[part])
    return tracker, [r for r in records if isinstance(r, PredictionRecord)]


def test_a_healthy_run_is_plausible_throughout_and_converges_on_its_exact_answer():
    run = section_run("healthy")
    tracker, predictions = tracked(run)
    assert tracker.implausible_reason_ == ""
    assert not any("implausible" in p.reason for p in predictions)
    assert tracker.monitor_.converged_
    assert predictions[-1].flutter_dynamic_pressure == pytest.approx(
        run.exact_flutter_dynamic_pressure, rel=0.01)


def test_a_flipped_plunge_force_is_named_and_never_stops_the_run():
    run = section_run("flipped", plunge_force_sign=-1.0)
    tracker, predictions = tracked(run)
    # the model says plunge is unstable where the run is (the section's exact plunge
    # damping there is positive): the contradiction the check is about
    exact_damping = np.asarray(run.info.reference_damping_ratio)
    assert exact_damping[0] > 0 > predictions[-1].current_damping_ratio[0]
    reason = tracker.implausible_reason_
    assert reason.startswith("implausible input: the identified model has mode 0 (plunge) "
                             "unstable at the run's own dynamic pressure")
    assert "likely the sign or the units of a force component" in reason
    assert "force[0] (plunge) does net positive work" in reason
    assert "force[1]" not in reason and "excitation" not in reason
    assert not tracker.monitor_.converged_
    assert predictions[-1].reason.startswith("implausible input")
    # an undamped structure made unstable by its own force: flutter at no air at all
    assert predictions[-1].flutter_dynamic_pressure == 0.0


def test_the_excitation_inside_the_force_is_named_and_never_stops_the_run():
    run = section_run("inside", excitation_in_force=True)
    tracker, predictions = tracked(run)
    reason = tracker.implausible_reason_
    assert reason.startswith("implausible input: the identified model has mode")
    assert ("flutter is predicted at the run's own dynamic pressure (3784 Pa): the force "
            "seems to include the applied excitation") in reason
    assert not tracker.monitor_.converged_
    # the signature it is named by: a crossing on the run's own dynamic pressure
    assert predictions[-1].flutter_dynamic_pressure == pytest.approx(
        run.info.dynamic_pressure, rel=1e-6)


def test_the_verdict_does_not_depend_on_the_blocks_the_samples_came_in():
    run = section_run("flipped", plunge_force_sign=-1.0)
    whole, in_one = tracked(run)
    blocks, in_97 = tracked(run, block=97)
    assert whole.implausible_reason_ == blocks.implausible_reason_ != ""
    assert [p.reason for p in in_one] == [p.reason for p in in_97]


def test_the_response_sums_and_maxima_do_not_depend_on_the_blocks_bit_for_bit():
    rng = np.random.default_rng(3)
    q, qdot, force = rng.standard_normal((3, 1234, 2)) * [1.0, 1e-3]
    at_once, in_parts = ResponseCheck(0.01, ("h", "a")), ResponseCheck(0.01, ("h", "a"))
    at_once.update(q, qdot, force)
    edges = np.unique(np.concatenate([[0, 1, 2, 49, 50, 51, 1234],
                                      rng.integers(0, 1234, 40)]))
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        in_parts.update(q[start:end], qdot[start:end], force[start:end])
    fortran = ResponseCheck(0.01, ("h", "a"))  # another memory layout of the same samples
    fortran.update(*(np.asfortranarray(signal) for signal in (q, qdot, force)))
    for other in (in_parts, fortran):
        np.testing.assert_array_equal(other.work_correlation(), at_once.work_correlation())
        np.testing.assert_array_equal(other._block_maxima, at_once._block_maxima)
    # and they are what they say: the correlation of every sample, each whole block's maximum
    expected = np.sum(force * qdot, axis=0) / np.sqrt(
        np.sum(force**2, axis=0) * np.sum(qdot**2, axis=0))
    np.testing.assert_allclose(at_once.work_correlation(), expected, rtol=1e-12)
    whole = 1234 // BLOCK_SAMPLES * BLOCK_SAMPLES
    np.testing.assert_array_equal(
        at_once._block_maxima, np.abs(q[:whole]).reshape(-1, BLOCK_SAMPLES, 2).max(axis=1))
