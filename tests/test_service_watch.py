"""The online service over real zenoh sessions on loopback: follow, predict, stop, late join,
eight runs at once."""

import time

import pytest
from flutterscope.watch import WatchService
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.session import free_port, open_session
from service_runs import Observer, PublishedRun, jones_run, serve_until

TRACKING = dict(predict_every=500, estimate_every=250, window=3)


def test_follows_a_run_publishes_predictions_and_stops_it_when_converged():
    # A solver slower than the service (as CFD is), with room to run far past convergence.
    run = jones_run(run_id="followed", n_steps=30000)
    port = free_port()
    with open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as observer_session:
        observer = Observer(observer_session)
        with WatchService(session, tracker_options=TRACKING) as service:
            publisher = PublishedRun(run, port)
            publisher.start()
            serve_until(service, lambda: "followed" in service.finished)
            publisher.join(10)
        observer.close()
    assert publisher.error is None
    tracker = service.finished["followed"]
    converged_at = tracker.monitor_.converged_at_step_
    # The simulation obeyed the stop: it ended early, after the step the decision was taken at.
    assert publisher.stopped_at is not None and converged_at < publisher.stopped_at < run.n_steps
    assert tracker.n_samples_ == publisher.stopped_at and tracker.n_gaps_ == 0
    (control,) = observer.messages["control"]
    assert control.action == pb.Control.STOP and control.step == converged_at
    assert "converged" in control.reason
    last = observer.messages["prediction"][-1]
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)
    assert last.flutter_dynamic_pressure_low < last.flutter_dynamic_pressure
    assert len(last.damping_ratio) == len(last.dynamic_pressure) * 2
    assert observer.messages["estimate"][-1].identifiable
    assert set(service.validator.rejections) <= {"duplicate_info"}


def test_a_service_started_halfway_gets_the_info_converges_and_stops_the_run():
    run = jones_run(run_id="late", n_steps=30000)
    port = free_port()
    with open_session(role="router", port=port) as router:
        publisher = PublishedRun(run, port, wait_for_subscriber=0.0)
        publisher.start()
        while publisher.n_published < 2000:
            time.sleep(0.01)
        with open_session(role="client", port=port) as session, \
                WatchService(session, tracker_options=TRACKING) as service:
            serve_until(service, lambda: "late" in service.finished)
        publisher.join(10)
        del router
    tracker = service.finished["late"]
    assert publisher.error is None and publisher.stopped_at is not None
    assert tracker.n_samples_ < publisher.stopped_at - 2000  # it joined late ...
    last = tracker.latest_prediction_
    assert last.converged  # ... and still converged, on the info fetched from the queryable
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)


def test_eight_runs_at_once_arrive_complete_and_each_gets_its_prediction():
    runs = [jones_run(run_id=f"run{index}", n_steps=1200, seed=index) for index in range(8)]
    port = free_port()
    with open_session(role="router", port=port) as session:
        with WatchService(session, stop_when="never",
                          tracker_options=dict(predict_every=1000, estimate_every=1000)) as service:
            publishers = [PublishedRun(run, port, pace=None) for run in runs]
            for publisher in publishers:
                publisher.start()
            serve_until(service, lambda: len(service.finished) == 8, timeout=120)
            for publisher in publishers:
                publisher.join(10)
    assert all(publisher.error is None for publisher in publishers)
    for run in runs:
        tracker = service.finished[run.info.run_id]
        assert (tracker.n_samples_, tracker.n_gaps_, tracker.last_step_) == (1200, 0, 1199)
        assert tracker.latest_prediction_.identifiable
        assert tracker.latest_prediction_.flutter_dynamic_pressure == pytest.approx(
            run.exact_flutter_dynamic_pressure, rel=0.02)
    assert set(service.validator.rejections) <= {"duplicate_info"}


def test_a_service_keyed_to_one_run_follows_only_that_run():
    chosen, other = (jones_run(run_id=name, n_steps=600) for name in ("chosen", "other"))
    port = free_port()
    with open_session(role="router", port=port) as session, \
            WatchService(session, key="flutterscope/run/chosen/*", stop_when="never",
                         tracker_options=dict(predict_every=1000)) as service:
        publishers = [PublishedRun(run, port, pace=None) for run in (chosen, other)]
        for publisher in publishers:
            publisher.start()
        serve_until(service, lambda: "chosen" in service.finished)
        for publisher in publishers:
            publisher.join(10)
        time.sleep(1.5)  # a reconciliation of the live tokens passes, too
        service.poll()
    assert list(service.finished) == ["chosen"] and not service.runs
    assert service.finished["chosen"].n_samples_ == 600


def test_a_key_that_selects_no_run_channel_is_refused():
    with pytest.raises(ValueError, match=r"The key must be flutterscope/run/<run id or \*>/"
                                         r"<channel or \*>. Got 'flutterscope/alive/run/x'"):
        WatchService(None, key="flutterscope/alive/run/x")
