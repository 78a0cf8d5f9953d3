"""Session configuration: loopback only, auto role, user config file replaces the defaults."""

import json
import time

import pytest
import zenoh
from flutterscope.wire.session import free_port, loopback_config, open_session


def test_defaults_listen_on_loopback_only_and_never_scout():
    config = loopback_config("router", 7447)
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    wait = json.loads(config.get_json("transport/link/tx/queue/congestion_control/block"))
    assert wait["wait_before_close"] >= 60_000_000  # far above the 5 s default


def test_auto_role_makes_the_first_session_the_router_and_the_next_a_client():
    port = free_port()
    with open_session(port=port) as first, open_session(port=port) as second:
        received = []
        subscriber = first.declare_subscriber("t/x", zenoh.handlers.FifoChannel(10))
        publisher = second.declare_publisher("t/x")
        deadline = time.monotonic() + 10
        while not publisher.matching_status.matching:
            assert time.monotonic() < deadline, "the client's publisher never matched"
            time.sleep(0.001)
        publisher.put(b"hello")
        received.append(subscriber.recv().payload.to_bytes())
        publisher.undeclare()
        subscriber.undeclare()
        assert str(first.info.zid()) in [str(z) for z in second.info.routers_zid()]
    assert received == [b"hello"]


def test_a_config_file_replaces_the_defaults(tmp_path):
    port = free_port()
    path = tmp_path / "zenoh.json5"
    path.write_text(
        "// a user deployment\n{ mode: 'router', listen: { endpoints: ['tcp/127.0.0.1:"
        f"{port}'] }},\n scouting: {{ multicast: {{ enabled: false }},"
        " gossip: { enabled: false } } }"
    )
    with open_session(path, role="client", port=1) as router:  # role/port ignored
        with open_session(role="client", port=port) as client:
            assert str(router.info.zid()) in [str(z) for z in client.info.routers_zid()]


def test_missing_config_file_and_bad_role_are_reported():
    with pytest.raises(FileNotFoundError, match="does not exist"):
        open_session("/nonexistent/zenoh.json5")
    with pytest.raises(ValueError, match="role: expected one of"):
        open_session(role="server")


def _one_line_error(capsys, argv):
    from flutterscope.cli import main

    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1, error
    return error


@pytest.mark.parametrize(
    "argv",
    [["watch", "--viewer", "none"], ["record", "-o", "r.mcap"], ["replay", __file__],
     ["sim", "typical-section", "--dynamic-pressure", "0.01", "--steps", "10", "--publish"]],
    ids=lambda argv: argv[0],
)
def test_a_zenoh_port_out_of_range_is_a_usage_error_naming_the_option(argv, tmp_path, capsys,
                                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    error = _one_line_error(capsys, [*argv, "--zenoh-port", "0"])
    assert error == f"flutterscope {argv[0]}: error: --zenoh-port: expected an integer in " \
        "1..65535; found 0\n"
    assert not (tmp_path / "r.mcap").exists()


def test_a_missing_or_malformed_zenoh_config_is_a_usage_error_naming_the_option(tmp_path,
                                                                               capsys):
    output = str(tmp_path / "r.mcap")
    missing = str(tmp_path / "missing.json5")
    error = _one_line_error(capsys, ["record", "-o", output, "--zenoh-config", missing])
    assert error.endswith(f"--zenoh-config: zenoh config file '{missing}' does not exist\n")
    malformed = tmp_path / "bad.json5"
    malformed.write_text("{mode: 3")
    error = _one_line_error(capsys, ["record", "-o", output, "--zenoh-config", str(malformed)])
    assert f"--zenoh-config {malformed}: zenoh cannot open a session from it: " in error
    assert ".rs:" not in error  # no Rust source locations


def test_a_router_on_a_held_port_is_a_usage_error_naming_the_role(tmp_path, capsys):
    port = free_port()
    with open_session(role="router", port=port):
        error = _one_line_error(capsys, ["record", "-o", str(tmp_path / "r.mcap"),
                                         "--zenoh-role", "router", "--zenoh-port", str(port)])
    assert f"cannot listen on 127.0.0.1:{port} (--zenoh-role router): " in error
    assert "Address already in use" in error


def test_a_port_held_by_something_that_is_not_a_router_is_a_usage_error(tmp_path, capsys):
    import socket

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]
        error = _one_line_error(capsys, ["record", "-o", str(tmp_path / "r.mcap"),
                                         "--zenoh-port", str(port)])
    assert error.endswith(f"error: 127.0.0.1:{port} is taken, but no zenoh router answers on "
                          f"it (--zenoh-role auto, --zenoh-port {port})\n")


def test_a_client_without_a_router_is_a_usage_error_and_leaves_the_output_alone(tmp_path,
                                                                               capsys):
    # zenoh 1.10 tries for CONNECT_TIMEOUT_MS (10 s), then raises ZError "Unable to connect"
    output = tmp_path / "r.mcap"
    output.write_bytes(b"an earlier recording")
    port = free_port()
    error = _one_line_error(capsys, ["record", "-o", str(output), "--zenoh-role", "client",
                                     "--zenoh-port", str(port)])
    assert error == (f"flutterscope record: error: no zenoh router on 127.0.0.1:{port} "
                     "(--zenoh-role client)\n")
    assert output.read_bytes() == b"an earlier recording"


def test_a_client_tries_its_router_again_within_half_a_second():
    # zenoh's defaults (1 s doubling to 4 s) made a 3.1 s router outage a 7 s data gap
    for role in ("client", "peer"):
        retry = json.loads(loopback_config(role, 7447).get_json("connect/retry"))
        assert retry["period_init_ms"] == 250 and retry["period_max_ms"] == 500


@pytest.mark.parametrize("protocol", ["tls", "tcp"])
def test_a_session_that_cannot_reach_a_tls_endpoint_says_tls_may_be_why(protocol, tmp_path,
                                                                        capsys):
    # zenoh says only "Unable to connect ... Timeout!"; the router's log would say UnknownCA
    port = free_port()  # nothing listens on it
    config = tmp_path / "client.json5"
    config.write_text(json.dumps({
        "mode": "client", "connect": {"endpoints": [f"{protocol}/127.0.0.1:{port}"],
                                      "timeout_ms": 300},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    error = _one_line_error(capsys, ["record", "-o", str(tmp_path / "r.mcap"),
                                     "--zenoh-config", str(config)])
    assert "Unable to connect" in error
    hint = (f"; tls/127.0.0.1:{port} is a TLS endpoint: TLS may be the reason (a certificate "
            "of another CA, none where the router wants one, or a name that does not match; "
            "the router's log says which, e.g. UnknownCA or 'peer sent no certificates')\n")
    assert error.endswith(hint) == (protocol == "tls")


def _wait_for(condition, what, timeout=30.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.001)


def test_the_sample_intake_copies_every_sample_in_order_and_holds_back_the_publisher():
    import threading

    from flutterscope.wire.session import SampleIntake, SampleMisses, declare_sample_publisher

    # 10 MB in all: more than the socket buffers and zenoh's queues on the way can hold
    n_samples, capacity, padding = 10_000, 100, bytes(1000)
    port = free_port()
    key = "flutterscope/run/intake/sample"
    with open_session(role="router", port=port) as service, \
            open_session(role="client", port=port) as solver:
        intake = SampleIntake(service, key, SampleMisses("test"), capacity=capacity, fifo=10)
        publisher = declare_sample_publisher(solver, key)
        matching = solver.declare_publisher(key)  # the advanced one has no matching status
        try:
            _wait_for(lambda: matching.matching_status.matching, "the publisher's match")
            put = []

            def publish() -> None:
                for index in range(n_samples):
                    publisher.put(index.to_bytes(4, "little") + padding)
                    put.append(index)

            thread = threading.Thread(target=publish, daemon=True)
            thread.start()
            # nobody takes: the queue fills to its capacity and stays there, the rest waits
            _wait_for(lambda: len(intake) == capacity, "a full intake")
            assert len(put) < n_samples and len(intake) == capacity
            taken = []
            while len(taken) < n_samples:
                batch = intake.take(37)
                assert len(intake) <= capacity
                taken += batch
                if not batch:
                    time.sleep(0.001)
            thread.join(30)
            # everything taken, zenoh's FIFO runs dry: the count a leaving run waits to see
            # move (WatchService._let_leave) moves
            polls = intake.dry_polls
            _wait_for(lambda: intake.dry_polls > polls, "a poll of an empty FIFO")
            assert {key_ for key_, _ in taken} == {key}
            assert [int.from_bytes(payload[:4], "little") for _, payload in taken] \
                == list(range(n_samples))
            # closed while full and the publisher still putting: no deadlock, thread gone
            for index in range(2 * capacity):
                publisher.put(index.to_bytes(4, "little"))
            _wait_for(lambda: len(intake) == capacity, "a full intake again")
            # what was received and not taken comes back from close, in order (the queue's,
            # then zenoh's FIFO's); what was still on its way is discarded
            rest = [int.from_bytes(payload[:4], "little") for _, payload in intake.close()]
            assert capacity <= len(rest) <= 2 * capacity and rest == list(range(len(rest)))
            assert intake.close() == []
        finally:
            intake.close()
            matching.undeclare()
            publisher.undeclare()
        assert len(intake) == 0 and not intake._thread.is_alive()


def test_a_subscriber_that_joins_a_paused_run_starts_at_its_latest_sample():
    # A subscriber with no number yet of a run's publisher took the publisher's first
    # heartbeat as samples missed since the run's start and pulled the whole cache, but only
    # when that heartbeat came before the run's next sample: always while the run is paused.
    # Waited for here by counts and events, not by time: a heartbeat that reached the
    # subscriber's session, then the first sample it delivers.
    from flutterscope.wire.session import (
        SampleIntake,
        SampleMisses,
        declare_sample_publisher,
    )

    n_before, n_after = 2000, 10
    port = free_port()
    key = "flutterscope/run/paused/sample"
    with open_session(role="router", port=port) as solver, \
            open_session(role="client", port=port) as service:
        publisher = declare_sample_publisher(solver, key)
        for index in range(n_before):
            publisher.put(index.to_bytes(4, "little"))
        intake = SampleIntake(service, key, SampleMisses("test"))
        heartbeats = []  # the run's heartbeats that reached the intake's session after it
        watcher = service.declare_subscriber(f"{key}/@adv/pub/**", heartbeats.append)
        try:
            _wait_for(lambda: heartbeats, "a heartbeat of the paused run")
            _wait_for(lambda: len(intake), "a first sample")
            taken = intake.take(n_before)
            for index in range(n_before, n_before + n_after):  # the run goes on
                publisher.put(index.to_bytes(4, "little"))
            while not taken or int.from_bytes(taken[-1][1], "little") < n_before + n_after - 1:
                taken += intake.take(n_before)
                time.sleep(0.001)
        finally:
            watcher.undeclare()
            intake.close()
            publisher.undeclare()
    steps = [int.from_bytes(payload, "little") for _, payload in taken]
    # from the run's latest sample on: the one before the join, then every later one
    assert steps == list(range(n_before - 1, n_before + n_after))
