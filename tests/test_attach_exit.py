"""``attach --publish --record`` ends with status 0, its recording complete, every time.

zenoh runs each Python callback on a ``threading.Thread`` it starts from the declaring
thread, which passes its daemon flag on. A daemon one, undeclared just before the process
exits, took the interpreter back after finalization had begun and was force-unwound
through pyo3's frame: SIGABRT, "FATAL: exception not rethrown", after the command's last
line (3 of 345 runs of the OpenFOAM command under load, each recording complete). Whether a
process aborts so is a race at its exit; whether the threads are daemons is not, so the
test checks that for the whole command with ``--record`` (its zenoh session, publisher and
:class:`~flutterscope.live.recorder.RunRecorder`), every thread it starts seen as it starts.
"""

from __future__ import annotations

import re
import sys
import threading

from flutterscope.cli import main
from flutterscope.files.recording import read_recording
from flutterscope.wire.session import free_port

from tests.test_tail_follow import map_file, su2_history

N_ROWS = 40
#: The daemon threads the command may start: the sample intake and the drain of an
#: undeclared subscription (``flutterscope.wire.session``), each joined by what starts it.
JOINED_DAEMONS = {"flutterscope sample intake", "(drain)"}


def test_attach_publish_record_starts_no_daemon_thread_but_those_it_joins(tmp_path):
    """The command in this process's main thread, as in its own process: each thread it
    starts runs ``threading.setprofile``'s function before its target, so even one that
    ends at once is seen (on the recorder of a daemon thread this failed every time, where
    six processes at once on one CPU aborted one time in three)."""
    history = su2_history(tmp_path / "history.csv", lambda row: (1e-3 * row, 0.0), (0.5, 0.1),
                          N_ROWS)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    recording = tmp_path / "run.mcap"
    started: list[threading.Thread] = []

    def seen(frame, event, arg) -> None:
        started.append(threading.current_thread())
        sys.setprofile(None)  # once per thread

    threading.setprofile(seen)
    try:
        assert main(["attach", "tail", str(history), "--map", str(map_path),
                     "--idle-timeout", "0.2", "--publish", "--wait-for-subscriber", "0",
                     "--run-id", "exit-run", "--record", str(recording),
                     "--zenoh-role", "router", "--zenoh-port", str(free_port())]) == 0
    finally:
        threading.setprofile(None)
    # zenoh's callback threads and the recorder's were among those seen: the check saw
    # what it is about
    assert any(thread.name.endswith("(pyo3-closure)") for thread in started)
    assert {"flutterscope run recorder", "flutterscope sample intake"} <= {
        thread.name for thread in started}
    daemons = {re.sub(r"^Thread-\d+ ", "", thread.name) for thread in started if thread.daemon}
    assert daemons - JOINED_DAEMONS == set()
    assert not any(thread.is_alive() for thread in started if thread.daemon)
    samples = [m.message for m in read_recording(recording) if m.channel == "sample"]
    # the first two rows only start the derived rate (no qdot column)
    assert [sample.step for sample in samples] == list(range(N_ROWS - 2))
