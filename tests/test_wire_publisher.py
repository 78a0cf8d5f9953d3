"""RunPublisher over real zenoh sessions on loopback."""

import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh
from flutterscope.adapters.publisher import (
    RunIdInUse,
    RunPublisher,
    default_run_id,
    describe_undelivered,
)
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import StreamValidator, encode, make_sample
from flutterscope.wire.keys import ALL_ALIVE, ALL_RUNS, alive_key, run_key, validate_run_id
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import live_run_id, one_mode_run_info, run_id_in_use, wait_for_token


@pytest.fixture
def router():
    port = free_port()
    with open_session(role="router", port=port) as session:
        yield session, port


def test_a_subscriber_gets_info_then_every_sample_in_order(router):
    session, port = router
    subscriber = session.declare_subscriber(ALL_RUNS, zenoh.handlers.FifoChannel(10_000))
    try:
        with RunPublisher(one_mode_run_info("pub1"), role="client", port=port,
                          wait_for_subscriber=5) as run:
            assert run.matched
            for step in range(500):
                run.publish(make_sample(step, 0.1 * step, [float(step)]))
        validator = StreamValidator()
        received = []
        while len(received) < 501:
            zenoh_sample = subscriber.recv()
            accepted = validator.accept(str(zenoh_sample.key_expr), zenoh_sample.payload.to_bytes())
            received.append(accepted)
    finally:
        subscriber.undeclare()
    assert received[0].channel == "info" and received[0].message == one_mode_run_info("pub1")
    assert [item.message.step for item in received[1:]] == list(range(500))
    assert not validator.rejections


def test_late_joiner_gets_info_from_the_queryable_and_sees_the_token(router):
    session, port = router
    with RunPublisher(one_mode_run_info("late"), role="client", port=port, wait_for_subscriber=0):
        # The client's queryable and token reach the router a moment after the publisher
        # opens (later under load): ask again until they answer, as the service does.
        deadline = time.monotonic() + 10
        replies, tokens = [], []
        while not (replies and tokens) and time.monotonic() < deadline:
            replies = list(session.get(run_key("late", "info"), timeout=2))
            tokens = [str(r.ok.key_expr)
                      for r in session.liveliness().get(ALL_ALIVE, timeout=2)]
    assert len(replies) == 1
    assert pb.RunInfo.FromString(replies[0].ok.payload.to_bytes()) == one_mode_run_info("late")
    assert tokens == [alive_key("late")]
    # after exit the token is gone
    assert list(session.liveliness().get(ALL_ALIVE, timeout=1)) == []


def test_stop_control_sets_stop_requested(router):
    session, port = router
    with RunPublisher(one_mode_run_info("stoppable"), session=session,
                      wait_for_subscriber=0) as run:
        assert not run.stop_requested
        session.put(run_key("stoppable", "control"), b"\xff\xff")  # malformed: ignored
        stop = pb.Control(action=pb.Control.STOP, reason="converged", step=42)
        session.put(run_key("stoppable", "control"), encode(stop))
        deadline = time.monotonic() + 5
        while not run.stop_requested and time.monotonic() < deadline:
            time.sleep(0.01)
        assert run.stop_requested
        assert run.control.step == 42 and run.control.reason == "converged"


def test_a_run_learns_a_stop_decision_by_asking_its_control_key(router):
    # no put reaches it (as when the STOP was put during a router outage): the answer to
    # its own query on the control key stops it, within CONTROL_QUERY_INTERVAL of publishing
    session, port = router
    stop = pb.Control(action=pb.Control.STOP, reason="converged earlier", step=7,
                      source="flutterscope watch")
    asked = []

    def answer(query):
        asked.append(str(query.key_expr))
        query.reply(run_key("asking", "control"), encode(stop))

    queryable = session.declare_queryable(run_key("asking", "control"), answer)
    try:
        with RunPublisher(one_mode_run_info("asking"), role="client", port=port,
                          wait_for_subscriber=0) as run:
            # bounded by samples: 0.5 s of 2 ms steps is 250 of them
            for step in range(5000):
                if run.stop_requested:
                    break
                run.publish(make_sample(step, 0.1 * step, [0.0]))
                time.sleep(0.002)
            assert run.stop_requested and run.control == stop
    finally:
        queryable.undeclare()
    assert asked and set(asked) == {run_key("asking", "control")}


def test_close_waits_for_the_answer_of_its_control_query(router):
    # the closing barrier: close returns only once the queryable has answered (the answer
    # travels behind the samples), here held back until the test lets it go
    session, port = router
    stop = pb.Control(action=pb.Control.STOP, reason="at close", step=3)
    asked, release = threading.Event(), threading.Event()

    def answer(query):
        asked.set()
        release.wait(30)
        query.reply(run_key("closing", "control"), encode(stop))

    subscriber = session.declare_subscriber(run_key("closing", "sample"),
                                            zenoh.handlers.FifoChannel(100))
    queryable = session.declare_queryable(run_key("closing", "control"), answer)
    try:
        run = RunPublisher(one_mode_run_info("closing"), role="client", port=port,
                           wait_for_subscriber=10).__enter__()
        run.publish(make_sample(0, 0.0, [0.0]))
        closing = threading.Thread(target=run.close)
        closing.start()
        assert asked.wait(30)
        assert closing.is_alive() and not run.stop_requested  # held by the unanswered query
        release.set()
        closing.join(30)
        assert not closing.is_alive() and run.stop_requested and run.control == stop
    finally:
        release.set()
        queryable.undeclare()
        subscriber.undeclare()


def test_without_subscriber_it_gives_up_waiting_after_the_timeout(router):
    _, port = router
    started = time.monotonic()
    with RunPublisher(one_mode_run_info("alone"), role="client", port=port,
                      wait_for_subscriber=0.2) as run:
        assert not run.matched
    # it waited its 0.2 s (load cannot shorten that); the upper bound only catches a hang
    assert 0.2 <= time.monotonic() - started < 60


def test_an_invalid_run_info_is_refused_before_opening_anything():
    info = one_mode_run_info("pub1")
    info.dt = -1
    with pytest.raises(ValueError, match="RunInfo.dt"):
        RunPublisher(info)


def test_a_second_publisher_of_a_live_run_id_is_refused_naming_the_id_and_the_option():
    with live_run_id("twice") as (session, port):
        second = RunPublisher(one_mode_run_info("twice"), role="client", port=port,
                              wait_for_subscriber=0)
        with pytest.raises(RunIdInUse) as refused:
            second.__enter__()
        assert str(refused.value) == run_id_in_use("twice")
        # the refused publisher left nothing of its own behind: one token, the first one's
        assert second._session is None
        assert [str(r.ok.key_expr) for r in session.liveliness().get(ALL_ALIVE, timeout=2)] \
            == [alive_key("twice")]
        # a run under another id starts beside it
        with RunPublisher(one_mode_run_info("other"), role="client", port=port,
                          wait_for_subscriber=0):
            pass


def test_a_run_killed_with_9_can_be_restarted_under_its_id_at_once(router):
    # the router drops a dead client's token with its link: the check does not hold it
    session, port = router
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; sys.path.insert(0, sys.argv[1])\n"
        "from tests.service_runs import one_mode_run_info\n"
        "from flutterscope.adapters.publisher import RunPublisher\n"
        f"with RunPublisher(one_mode_run_info('killed'), role='client', port={port}, "
        "wait_for_subscriber=0):\n"
        "    time.sleep(60)\n"
    ), str(Path(__file__).parent.parent)])
    try:
        wait_for_token(session, "killed")
    finally:
        holder.kill()
        holder.wait()
    with RunPublisher(one_mode_run_info("killed"), role="client", port=port, wait_for_subscriber=0):
        wait_for_token(session, "killed")


def test_default_run_ids_differ_within_one_second_and_are_valid_run_ids():
    ids = [default_run_id("sim") for _ in range(50)]
    assert len(set(ids)) == 50
    assert len({run_id[: -len("-abcdef")] for run_id in ids}) <= 2  # one or two seconds
    for run_id in ids:
        assert validate_run_id(run_id) == run_id
        assert re.fullmatch(r"sim-\d{8}T\d{6}Z-[0-9a-f]{6}", run_id)


def _receiver(session, run_id):
    return session.declare_subscriber(run_key(run_id, "sample"), zenoh.handlers.FifoChannel(10000))


def _receive(subscriber, n_samples):
    """The steps of ``n_samples`` samples, as they come (counted; 30 s bound a failure)."""
    steps, deadline = [], time.monotonic() + 30
    while len(steps) < n_samples:
        sample = subscriber.try_recv()
        if sample is None:
            assert time.monotonic() < deadline, f"received {len(steps)} of {n_samples}"
            time.sleep(0.002)
            continue
        steps.append(pb.Sample.FromString(sample.payload.to_bytes()).step)
    return steps


def _until(condition, what):
    # a bounded wait on a state zenoh reports (matching), never a time that decides a pass
    deadline = time.monotonic() + 30
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def _matching(run):
    # the publisher's own view (its matching listener), which publish goes by: a poll of
    # zenoh's matching status can change before the listener has told the publisher
    return run.subscribed


def test_steps_put_while_no_subscriber_matches_are_counted_as_not_delivered(router):
    session, port = router
    subscriber = _receiver(session, "lonely")
    with RunPublisher(one_mode_run_info("lonely"), role="client", port=port,
                      wait_for_subscriber=10, on_disconnect="drop") as run:
        assert run.matched
        for step in range(100):
            run.publish(make_sample(step, 0.1 * step, [0.0]))
        assert _receive(subscriber, 100) == list(range(100))
        subscriber.undeclare()  # the only subscriber goes: steps 100..149 reach nobody
        _until(lambda: not _matching(run), "the publisher to see no subscriber")
        for step in range(100, 150):
            run.publish(make_sample(step, 0.1 * step, [0.0]))
        subscriber = _receiver(session, "lonely")
        _until(lambda: _matching(run), "the publisher to see the subscriber again")
        for step in range(150, 200):
            run.publish(make_sample(step, 0.1 * step, [0.0]))
        assert _receive(subscriber, 50) == list(range(150, 200))
    subscriber.undeclare()
    assert run.undelivered == [[100, 149]] and run.n_undelivered == 50
    assert describe_undelivered(run.n_undelivered, 200, run.undelivered) == (
        "50 of 200 steps were not delivered (no subscriber from step 100 to 149)")


def test_a_run_that_waits_on_disconnect_holds_its_step_until_a_subscriber_is_back(router):
    session, port = router
    subscriber = _receiver(session, "patient")
    with RunPublisher(one_mode_run_info("patient"), role="client", port=port,
                      wait_for_subscriber=10, on_disconnect="wait") as run:
        run.publish(make_sample(0, 0.0, [0.0]))
        assert _receive(subscriber, 1) == [0]
        subscriber.undeclare()
        _until(lambda: not _matching(run), "the publisher to see no subscriber")
        sender = threading.Thread(target=lambda: [
            run.publish(make_sample(step, 0.1 * step, [0.0])) for step in range(1, 11)])
        sender.start()
        # however long it is left alone, it holds step 1 (it cannot go on: nobody takes it)
        sender.join(0.5)
        assert sender.is_alive() and run.n_published == 1
        subscriber = _receiver(session, "patient")
        assert _receive(subscriber, 10) == list(range(1, 11))  # every held step, in order
        sender.join(30)
    subscriber.undeclare()
    assert run.undelivered == [] and run.n_published == 11
