"""Ctrl-C or SIGTERM while ``watch`` or ``record`` is still opening its zenoh client
session (which blocks, waiting for a router, until zenoh's timeout) ends the command as
interrupted, not with the open's error ("no zenoh router", exit 2) once the timeout is over."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from flutterscope.wire.session import free_port

from tests.service_runs import wait_until

FLUTTERSCOPE = str(Path(sys.executable).parent / "flutterscope")


def catches(pid: int, number: int) -> bool:
    """Whether process ``pid`` has a handler of its own for signal ``number`` (its SigCgt
    mask in /proc): Python catches SIGINT from its start, SIGTERM only once a command
    installs its handler."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (number - 1) & 1)
    return False


@pytest.mark.parametrize(("command", "name", "status"), [
    (["record", "-o", "{tmp}/run.mcap"], "SIGINT", 130),
    (["watch", "--viewer", "none", "--record", "{tmp}/run.mcap"], "SIGTERM", 143),
])
def test_a_signal_while_the_session_opens_ends_the_command_as_interrupted(tmp_path, command,
                                                                           name, status):
    earlier = tmp_path / "run.mcap"
    earlier.write_bytes(b"an earlier recording")
    argv = [FLUTTERSCOPE, *(part.format(tmp=tmp_path) for part in command),
            "--zenoh-role", "client", "--zenoh-port", str(free_port())]  # no router there
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        # its handler is in: the command is past its set-up, at (or just before) the open
        assert wait_until(lambda: process.poll() is not None
                          or catches(process.pid, signal.SIGTERM), 60, poll=0.01)
        process.send_signal(getattr(signal, name))
        _, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == status, stderr[-2000:]
    assert "no zenoh router" not in stderr and "Traceback" not in stderr
    # the session comes before the recording: an earlier file of that name is left alone
    assert earlier.read_bytes() == b"an earlier recording"
