"""The online service over real zenoh sessions on loopback: follow, predict, stop, late join,
eight runs at once, a run whose tracker fails dropped while the others go on."""

import logging
import re
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
import zenoh
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.adapters.simulation_run import encoded_samples
from flutterscope.live.service import LEAVE_QUIET, WatchService
from flutterscope.online.records import PredictionRecord
from flutterscope.online.settings import TrackerSettings
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import encode, encode_samples, make_sample
from flutterscope.wire.keys import alive_key, run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import (
    Leash,
    Observer,
    PublishedRun,
    SimulatedRun,
    jones_run,
    serve_until,
    wait_for_token,
)

TRACKING = TrackerSettings(predict_every=500, estimate_every=250, window=3)
#: For the tests of runs coming and going: a prediction every 1000 samples, no more.
FEW_PREDICTIONS = TrackerSettings(predict_every=1000, predict_growth=0.0)


def watched(run: SimulatedRun, *, pace: float | None = 1000.0, on_samples=None,
            **service_options) -> tuple[WatchService, PublishedRun, Observer]:
    """``run`` published at ``pace`` [samples/s] (:class:`PublishedRun`, on a
    :class:`Leash`: never more than its ``lead`` past the service, so that it cannot end
    before a loaded service decided) to a router on a free loopback port whose WatchService
    (``TRACKING``, ``on_samples``, ``service_options``) serves until the run has finished,
    with an :class:`Observer` in another session: (service, publisher, observer), all
    closed, the publisher's thread ended without an error. ``pace=None``: as fast as zenoh
    takes the samples, unleashed."""
    port = free_port()
    leash = Leash()

    def samples_taken(run_id, last_step, n_samples) -> None:
        leash.on_samples(run_id, last_step, n_samples)
        if on_samples is not None:
            on_samples(run_id, last_step, n_samples)

    with open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as observer_session:
        observer = Observer(observer_session)
        with WatchService(session, settings=TRACKING, on_samples=samples_taken,
                          **service_options) as service:
            publisher = PublishedRun(run, port, pace=pace, may_publish=None if pace is None
                                     else leash.may_publish(run.info.run_id))
            publisher.start()
            serve_until(service, lambda: run.info.run_id in service.finished)
            leash.release()
            publisher.join(10)
        observer.close()
    assert publisher.error is None
    return service, publisher, observer


def test_follows_a_run_publishes_predictions_and_stops_it_when_converged():
    # A solver slower than the service (as CFD is), with room to run far past convergence.
    run = jones_run(run_id="followed", n_steps=30000)
    service, publisher, observer = watched(run)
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


def test_the_stop_goes_out_before_the_service_takes_a_sample_past_its_decision():
    # A run published as fast as zenoh takes it: the service falls behind, its batches
    # hold samples past the decision, and the STOP must not wait for them.
    run = jones_run(run_id="burst", n_steps=30000)
    taken_to = {}  # the step of the last sample the service had fed the run's tracker
    taken_at = {}

    def on_samples(run_id, last_step, n_samples) -> None:
        taken_to["step"] = last_step

    def on_record(run_id, record) -> None:
        if isinstance(record, PredictionRecord) and record.converged and not taken_at:
            # the STOP went out just before this record's callback
            taken_at["stop"] = taken_to["step"]

    service, publisher, observer = watched(run, pace=None, on_samples=on_samples,
                                           on_record=on_record)
    tracker = service.finished["burst"]
    (control,) = observer.messages["control"]
    assert control.step == tracker.monitor_.converged_at_step_
    # a count, not a time: the samples taken when the STOP was published end at its step
    assert taken_at["stop"] == control.step
    assert tracker.n_samples_ > control.step + 1  # and more were on their way


def test_a_service_started_halfway_gets_the_info_converges_and_stops_the_run(caplog):
    run = jones_run(run_id="late", n_steps=30000)
    port = free_port()
    caplog.set_level(logging.INFO, logger="flutterscope.live.service")
    # The run against the service by counts, not by the clock, on a Leash: its first
    # join_at samples (the leash's lead, which no step the service took has moved yet) at
    # its pace, then it waits until the service, joined, has taken its latest sample, and
    # from then on it never leads the service's tracker by join_at samples or more. Paced
    # freely, a service that took 24 s to start on a loaded machine joined at step 26006 of
    # 30000, and the run ended before the STOP reached it.
    join_at = 2000
    leash = Leash(lead=join_at)
    with open_session(role="router", port=port) as router:
        publisher = PublishedRun(run, port, wait_for_subscriber=0.0,
                                 may_publish=leash.may_publish("late"))
        publisher.start()
        while publisher.n_published < join_at:
            time.sleep(0.01)
        with open_session(role="client", port=port) as session, \
                WatchService(session, settings=TRACKING, on_samples=leash.on_samples) as service:
            serve_until(service, lambda: "late" in service.finished)
            # The record of its info fetch goes once it no longer rate-limits a fetch (a
            # state of the clock, RECONCILE_INTERVAL; the timeout only bounds a failure).
            serve_until(service, lambda: "late" not in service._membership.last_fetch)
        leash.release()  # nothing holds the run any longer
        publisher.join(10)
        del router
    tracker = service.finished["late"]
    assert publisher.error is None and publisher.stopped_at is not None
    last = tracker.latest_prediction_
    assert last.converged  # ... and still converged, on the info fetched from the queryable
    assert last.flutter_dynamic_pressure == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=0.01)
    # It joined late: at the run's latest sample when it subscribed (the one it asks the
    # run's cache for; the run on its leash waited for it there); none of the run's first
    # samples came to it.
    first_step = publisher.stopped_at - tracker.n_samples_
    assert first_step == join_at - 1
    # the person at the terminal is told it joined late, and where
    (joined,) = [r.getMessage() for r in caplog.records if "joined" in r.getMessage()]
    assert joined == f"run 'late': joined late, at step {first_step} (2 modes)"


def test_eight_runs_at_once_arrive_complete_and_each_gets_its_prediction():
    runs = [jones_run(run_id=f"run{index}", n_steps=1200, seed=index) for index in range(8)]
    port = free_port()
    with open_session(role="router", port=port) as session:
        with WatchService(session, stop_when="never",
                          settings=replace(FEW_PREDICTIONS, estimate_every=1000)) as service:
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
                         settings=FEW_PREDICTIONS) as service:
        # nothing subscribes to the other run's samples: it does not wait for a subscriber
        publishers = [PublishedRun(chosen, port, pace=None),
                      PublishedRun(other, port, pace=None, wait_for_subscriber=0.0)]
        for publisher in publishers:
            publisher.start()
        serve_until(service, lambda: "chosen" in service.finished)
        for publisher in publishers:
            publisher.join(10)
        # a reconciliation of the live tokens passes, too: asked once the runs ended (after
        # any in flight), answered and applied
        serve_until(service, lambda: not service._reconciling)
        service._reconcile()
        serve_until(service, lambda: not service._reconciling)
    assert list(service.finished) == ["chosen"] and not service.runs
    assert service.finished["chosen"].n_samples_ == 600


def test_a_key_that_selects_no_run_channel_is_refused():
    with pytest.raises(ValueError, match=r"key: expected flutterscope/run/<run id or \*>/"
                                         r"<channel or \*>; found 'flutterscope/alive/run/x'"):
        WatchService(None, key="flutterscope/alive/run/x")


def test_a_run_whose_info_never_comes_does_not_hold_up_another_run():
    run = jones_run(run_id="healthy", n_steps=3000)
    port = free_port()
    # per batch of the healthy run that reached its tracker: whether a fetch of the ghost's
    # info was in flight then (a fetch that blocked the service would allow none)
    batches = []
    unanswered = []  # the ghost's info queries, kept open: no reply, no final

    def on_samples(run_id, last_step, n_samples):
        if run_id == "healthy":
            batches.append("ghost" in service._pending_info)

    with open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as ghost:
        token = ghost.liveliness().declare_token(alive_key("ghost"))
        queryable = ghost.declare_queryable(run_key("ghost", "info"), unanswered.append)
        stop_ghost = threading.Event()

        def ghost_samples():
            step = 0
            while not stop_ghost.wait(0.05):
                ghost.put(run_key("ghost", "sample"), encode(make_sample(step, 0.01 * step, [0.0])))
                step += 1

        with WatchService(session, stop_when="never", on_samples=on_samples,
                          settings=FEW_PREDICTIONS) as service:
            sender = threading.Thread(target=ghost_samples, daemon=True)
            sender.start()
            publisher = PublishedRun(run, port, pace=1000.0)
            publisher.start()
            serve_until(service, lambda: "healthy" in service.finished, timeout=60)
            held = service.held_samples.get("ghost", 0)
            stop_ghost.set()
            sender.join(5)
            publisher.join(10)
        unanswered.clear()
        queryable.undeclare()
        token.undeclare()
    assert publisher.error is None
    assert service.finished["healthy"].n_samples_ == 3000
    # The ghost's fetch (5 s timeout) never blocked the service: the healthy run's samples
    # reached its tracker while it was in flight (counted in batches, not timed: a blocking
    # fetch left gaps of ~5 s, and a loaded machine gaps of 3 s without one).
    assert sum(batches) >= 2, f"{sum(batches)} of {len(batches)} batches during a fetch"
    assert "ghost" not in service.runs and held > 0  # its samples wait for an info


class StallingSolver(threading.Thread):
    """A solver that publishes ``STALL_AT`` samples of its run, stalls (its token declared, no
    samples) until ``resume`` is set, then publishes the rest. When ``reconnect`` is set
    during the stall its session closes (the token's DELETE) and a new one opens (the
    token's PUT, the same RunInfo again) to publish the rest; then ``reconnected`` is set."""

    STALL_AT = 600

    def __init__(self, run, port):
        super().__init__(daemon=True)
        self.info, self.port = run.info, port
        self.samples = encoded_samples(0, run.info.dt, run.trajectory)
        self.reconnect, self.reconnected, self.resume = (threading.Event() for _ in range(3))
        self.error = None

    def run(self):
        try:
            with RunPublisher(self.info, role="client", port=self.port,
                              wait_for_subscriber=30.0) as publisher:
                self.publish(publisher, self.samples[: self.STALL_AT])
                while not (self.resume.wait(0.01) or self.reconnect.is_set()):
                    pass
                if self.resume.is_set():
                    self.publish(publisher, self.samples[self.STALL_AT :])
                    return
            with RunPublisher(self.info, role="client", port=self.port,
                              wait_for_subscriber=30.0) as publisher:
                self.reconnected.set()
                self.resume.wait(60)
                self.publish(publisher, self.samples[self.STALL_AT :])
        except Exception as error:  # reported by the test
            self.error = error

    @staticmethod
    def publish(publisher, samples):
        for data in samples:
            publisher.publish_encoded(data)


def empty_liveliness_replies(service, solver):
    # Twice the reply zenoh gave a client under load: no token at all.
    for _ in range(2):
        service._apply_reconciliation(set())
        service.poll()


def session_reconnecting(service, solver):
    # The token's DELETE, then its PUT (the solver's session reconnecting): the PUT must
    # cancel the pending leave. Not served meanwhile, so that both reach the service before
    # it looks again: served, a reconnection slower than LEAVE_QUIET (a loaded machine's)
    # would rightly let the run leave first.
    solver.reconnect.set()
    assert solver.reconnected.wait(60), "the solver did not reconnect"
    wait_for_token(service.session, "stalling")


@pytest.mark.parametrize("mislead", [empty_liveliness_replies, session_reconnecting])
def test_a_stalled_run_keeps_its_tracker_through_misleading_liveliness(mislead):
    run = jones_run(run_id="stalling", n_steps=1200)
    port = free_port()
    with open_session(role="router", port=port) as session, \
            WatchService(session, stop_when="never",
                         settings=FEW_PREDICTIONS) as service:
        solver = StallingSolver(run, port)
        solver.start()
        serve_until(service, lambda: "stalling" in service.runs
                    and service.runs["stalling"].tracker.n_samples_ == solver.STALL_AT)
        tracker = service.runs["stalling"].tracker
        # Two real reconciliations pass during the stall, then the misleading liveliness,
        # then quiet for longer than LEAVE_QUIET (a run marked leaving would leave in it).
        stall_ends = time.monotonic() + 2.5
        serve_until(service, lambda: time.monotonic() > stall_ends)
        mislead(service, solver)
        quiet_until = time.monotonic() + 1.5
        serve_until(service, lambda: time.monotonic() > quiet_until)
        assert "stalling" in service.runs and "stalling" not in service.finished
        solver.resume.set()
        serve_until(service, lambda: "stalling" in service.finished)
        solver.join(10)
    assert solver.error is None
    assert service.finished["stalling"] is tracker  # the same tracker, never re-joined
    assert (tracker.n_samples_, tracker.n_gaps_, tracker.last_step_) == (1200, 0, 1199)


class ShapeChangingSolver(threading.Thread):
    """A solver whose samples carry ``qddot`` until ``HALF`` and then stop carrying it: the
    tracker built for accelerations cannot take them (ValueError). The second half waits
    for ``taken`` (the service took the first), so that no batch mixes the two."""

    HALF = 600

    def __init__(self, run, port):
        super().__init__(daemon=True)
        self.info, self.port, self.trajectory = run.info, port, run.trajectory
        self.taken = threading.Event()
        self.error = None

    def run(self):
        t, half = self.trajectory, self.HALF
        time_of = self.info.dt * np.arange(t.n_steps)
        none = np.zeros((t.n_steps, 0))
        with_acceleration = encode_samples(0, time_of[:half], (
            t.q[:half], t.qdot[:half], t.qddot[:half], t.force[:half], none[:half]))
        without = encode_samples(half, time_of[half:], (
            t.q[half:], t.qdot[half:], none[half:], t.force[half:], none[half:]))
        try:
            with RunPublisher(self.info, role="client", port=self.port,
                              wait_for_subscriber=30.0) as publisher:
                StallingSolver.publish(publisher, with_acceleration)
                self.taken.wait(30)
                StallingSolver.publish(publisher, without)
        except Exception as error:  # reported by the test
            self.error = error


def test_a_run_whose_tracker_fails_is_dropped_and_every_other_run_goes_on(caplog):
    healthy = jones_run(run_id="healthy", n_steps=3000)
    singular_info = pb.RunInfo()
    singular_info.CopyFrom(jones_run(run_id="singular", n_steps=1200).info)
    singular_info.mass[:] = [0.0] * 4  # finite, so the wire lets it through; no inverse
    singular = SimulatedRun(singular_info, healthy.exact_flutter_dynamic_pressure,
                            jones_run(run_id="singular", n_steps=1200).trajectory)
    changing = ShapeChangingSolver(jones_run(run_id="changing", n_steps=1200), None)
    windless = pb.RunInfo()  # what `sim --dynamic-pressure 0` would publish: the wire refuses
    windless.CopyFrom(jones_run(run_id="windless", n_steps=1200).info)
    windless.dynamic_pressure = windless.density = 0.0
    port = free_port()
    changing.port = port
    with caplog.at_level(logging.WARNING, logger="flutterscope.live.service"), \
            open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as other, \
            WatchService(session, stop_when="never",
                         settings=FEW_PREDICTIONS) as service:
        publishers = [PublishedRun(run, port, pace=2000.0) for run in (healthy, singular)]
        for thread in (*publishers, changing):
            thread.start()
        other.put(run_key("windless", "info"), encode(windless))
        serve_until(service, lambda: "changing" in service.runs
                    and service.runs["changing"].tracker.n_samples_ == changing.HALF)
        changing.taken.set()
        serve_until(service, lambda: "healthy" in service.finished
                    and {"singular", "changing"} <= set(service.dropped))
        for thread in (*publishers, changing):
            thread.join(10)
        assert service.poll() >= 0 and not service.runs  # still serving, nothing left over
    assert all(thread.error is None for thread in (*publishers, changing))
    tracker = service.finished["healthy"]
    assert (tracker.n_samples_, tracker.n_gaps_, tracker.last_step_) == (3000, 0, 2999)
    assert tracker.latest_prediction_.flutter_dynamic_pressure == pytest.approx(
        healthy.exact_flutter_dynamic_pressure, rel=0.01)
    assert set(service.finished) == {"healthy"}
    assert service.dropped["singular"] == "building its tracker failed: LinAlgError: " \
                                          "Singular matrix"
    # the first block without qddot fails; where it ends depends on how the samples arrived
    dropped = re.match(r"taking its samples up to step (\d+) failed: ValueError: Samples.qddot: "
                       r"expected an array \(RationalModel with use_acceleration=True",
                       service.dropped["changing"])
    assert dropped and ShapeChangingSolver.HALF <= int(dropped.group(1)) <= 1199
    warnings = [record.getMessage() for record in caplog.records
                if record.levelno == logging.WARNING and "dropped" in record.getMessage()]
    assert sorted(warnings) == [f"run {run_id!r} dropped: {service.dropped[run_id]}"
                                for run_id in ("changing", "singular")]
    assert service.validator.rejections["invalid_info"] == 1 and "windless" not in service.runs
    # the dropped runs' samples were still accepted (recorded), only no tracker took them
    assert set(service.validator.rejections) <= {"invalid_info", "duplicate_info"}


def test_samples_that_come_before_the_run_answers_for_its_info_wait_for_it():
    # A run whose samples arrive while its queryable does not answer yet (with 8 runs
    # starting at once on a loaded machine, a fetch came back empty and the 911 samples
    # meanwhile were rejected: the run was joined late).
    run = jones_run(run_id="shy", n_steps=1200)
    port = free_port()
    with open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as solver, \
            WatchService(session, stop_when="never", settings=FEW_PREDICTIONS) as service:
        token = solver.liveliness().declare_token(alive_key("shy"))
        for data in encoded_samples(0, run.info.dt, run.trajectory):
            solver.put(run_key("shy", "sample"), data,
                       congestion_control=zenoh.CongestionControl.BLOCK)
        # every sample held, though the fetch each first sample started found no queryable
        serve_until(service, lambda: service.held_samples.get("shy") == 1200)
        queryable = solver.declare_queryable(
            run_key("shy", "info"),
            lambda query: query.reply(run_key("shy", "info"), encode(run.info)))
        serve_until(service, lambda: "shy" in service.runs
                    and service.runs["shy"].tracker.n_samples_ == 1200)
        token.undeclare()
        serve_until(service, lambda: "shy" in service.finished)
        queryable.undeclare()
    tracker = service.finished["shy"]
    assert (tracker.n_samples_, tracker.n_gaps_, tracker.last_step_) == (1200, 0, 1199)
    assert not service.validator.rejections


def test_a_run_still_going_when_the_service_ends_is_not_said_to_have_ended(caplog):
    # the service's close said 'ended at step N' of every run it still followed, as of a
    # solver that had finished (a docker stop of the service, a watch killed by SIGTERM)
    run = jones_run(run_id="going", n_steps=2000)
    port = free_port()
    caplog.set_level(logging.INFO, logger="flutterscope.live.service")
    released = threading.Event()  # the run's first 500 samples, then until the service ends
    with open_session(role="router", port=port):
        publisher = PublishedRun(run, port, pace=None,
                                 may_publish=lambda n: n < 500 or released.is_set())
        with open_session(role="client", port=port) as session, \
                WatchService(session, stop_when="never", settings=FEW_PREDICTIONS) as service:
            publisher.start()
            serve_until(service, lambda: "going" in service.runs
                        and service.runs["going"].tracker.n_samples_ == 500)
        released.set()
        publisher.join(30)
    assert publisher.error is None and publisher.n_published == 2000
    said = [r.getMessage() for r in caplog.records if r.name == "flutterscope.live.service"]
    assert said == ["run 'going': joined at step 0 (2 modes)",
                    "run 'going': left at step 499 after 500 samples, the service ending (the "
                    "run may go on)"]


def test_a_run_is_kept_while_the_service_has_lost_its_router(caplog):
    # The router goes: every token the service's client session learnt from it goes at
    # once, the run's too; the run is not over, and once the router is back it goes on
    # with the same tracker, instead of a last prediction and a fresh late join.
    # 8 s at its pace: it goes on through the outage (its samples reach nobody) and after
    run = jones_run(run_id="through", n_steps=8000)
    port = free_port()
    caplog.set_level(logging.INFO, logger="flutterscope.live.service")
    router = open_session(role="router", port=port)
    with open_session(role="client", port=port) as session, \
            WatchService(session, stop_when="never", settings=FEW_PREDICTIONS) as service:
        publisher = PublishedRun(run, port, pace=1000.0)
        publisher.start()
        # the router goes 1000 steps into the run (counted where they are put: the service
        # can be far behind on a loaded machine), 7000 before its end
        serve_until(service, lambda: "through" in service.runs and publisher.n_published >= 1000)
        router.close()
        serve_until(service, lambda: publisher.publisher.undelivered)  # the run saw it go
        # the outage outlasts LEAVE_QUIET, served (a run let leave would leave in it)
        deadline = time.monotonic() + 4 * LEAVE_QUIET
        serve_until(service, lambda: time.monotonic() > deadline)
        router = open_session(role="router", port=port)
        serve_until(service, lambda: not publisher.is_alive())  # the run to its end
        serve_until(service, lambda: "through" in service.finished and not service.runs)
    router.close()
    assert publisher.error is None
    ended = [r.getMessage() for r in caplog.records if "ended at step" in r.getMessage()]
    joined = [r.getMessage() for r in caplog.records if "joined" in r.getMessage()]
    assert len(ended) == 1 and joined == ["run 'through': joined at step 0 (2 modes)"]
    assert any("the zenoh router is gone" in r.getMessage() for r in caplog.records)
    # the samples put in the outage reached nobody then, and came back from the run's
    # cache (SAMPLE_CACHE, more than the outage's steps) once the router was: none missing
    assert publisher.publisher.n_undelivered > 0
    tracker = service.finished["through"]
    assert (tracker.n_samples_, tracker.n_gaps_, tracker.last_step_) == (8000, 0, 7999)
    assert service.sample_misses.counts == {}
