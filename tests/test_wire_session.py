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
    with pytest.raises(ValueError, match="role must be one of"):
        open_session(role="server")
