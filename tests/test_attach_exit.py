"""``attach --publish --record`` ends with status 0, its recording complete, every time.

zenoh runs each Python callback on a ``threading.Thread`` it starts from the declaring
thread, which passes its daemon flag on. A daemon one, undeclared just before the process
exits, took the interpreter back after finalization had begun and was force-unwound
through pyo3's frame: SIGABRT, "FATAL: exception not rethrown", after the command's last
line (3 of 345 runs of the OpenFOAM command under load, each recording complete). The
first test checks the cause (no daemon thread of the recorder's but its own sample intake,
which it joins); the second runs the command six times at once on one CPU, its exit status
and recording read back each time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

from flutterscope.files.recording import read_recording
from flutterscope.live.recorder import RunRecorder
from flutterscope.wire.session import free_port, open_session

from tests.test_tail_follow import map_file, su2_history

FLUTTERSCOPE = str(Path(sys.executable).parent / "flutterscope")
N_ROWS = 40
N_RUNS = 6  # at the same time, on one CPU: each delays the others' threads


def test_the_recorders_threads_are_all_waited_for_at_exit_but_the_intake_it_joins(tmp_path):
    before = set(threading.enumerate())
    with open_session(role="router", port=free_port()) as session:
        with RunRecorder(session, str(tmp_path / "run.mcap"), "exit-run"):
            started = [thread for thread in threading.enumerate() if thread not in before]
    # the recorder's own thread and zenoh's callback threads (miss listener, publisher
    # detection) at least
    assert len(started) >= 3
    daemons = [thread.name for thread in started
               if thread.daemon and thread.name != "flutterscope sample intake"]
    assert daemons == []
    assert not any(thread.is_alive() for thread in started if thread.daemon)


def on_one_cpu() -> None:
    """Run the process on one CPU (of those this one may use), with the others: a thread
    woken at its exit then waits its turn, as on a loaded machine (on main 12 of 60 exits
    of a recorder aborted so, 4 at a time; none on all CPUs of an idle machine)."""
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})


def test_attach_publish_record_exits_0_its_recording_complete_six_at_once_on_one_cpu(tmp_path):
    history = su2_history(tmp_path / "history.csv", lambda row: (1e-3 * row, 0.0), (0.5, 0.1),
                          N_ROWS)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    runs = []
    for index in range(N_RUNS):
        recording = tmp_path / f"run-{index}.mcap"
        command = [
            FLUTTERSCOPE, "attach", "tail", str(history), "--map", str(map_path),
            "--idle-timeout", "0.2", "--publish", "--wait-for-subscriber", "0",
            "--run-id", f"exit-{index}", "--record", str(recording),
            "--zenoh-role", "router", "--zenoh-port", str(free_port()),
        ]  # fmt: skip
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True, preexec_fn=on_one_cpu)
        runs.append((process, recording))
    for process, recording in runs:
        _, stderr = process.communicate(timeout=120)
        assert process.returncode == 0, stderr[-2000:]
        samples = [m.message for m in read_recording(recording) if m.channel == "sample"]
        # the first two rows only start the derived rate (no qdot column)
        assert [sample.step for sample in samples] == list(range(N_ROWS - 2))
