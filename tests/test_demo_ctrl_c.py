"""Ctrl-C ends `flutterscope demo` at once: its simulation thread (not a daemon, so that
zenoh's threads of its session are not either) stops at its next sample, the run is not
played on to --max-steps."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from flutterscope.files.recording import read_recording

from tests.service_runs import wait_until

FLUTTERSCOPE = str(Path(sys.executable).parent / "flutterscope")
MAX_STEPS = 1000
# Slow enough that the service cannot have converged (at step ~320 with the default seed,
# 32 s) when the recording first holds samples (after its first flush, 1 s); a run played
# on to MAX_STEPS (100 s) would say it stopped after all of them.
PACE = 10


def recorded_steps(runs: Path) -> list[int]:
    """The steps of the samples the demo's recording holds so far (up to its last flush)."""
    paths = list(runs.glob("*/recording.mcap"))
    if not paths:
        return []
    return [m.message.step for m in read_recording(paths[0]) if m.channel == "sample"]


@pytest.mark.parametrize(("name", "status", "said"), [("SIGINT", 130, "interrupted"),
                                                     ("SIGTERM", 143, "ended by SIGTERM")])
def test_ctrl_c_ends_the_demo_at_the_next_sample_not_at_the_end_of_its_run(tmp_path, name,
                                                                          status, said):
    # Ctrl-C, and the SIGTERM of a batch scheduler or docker stop (which ended the process
    # on the spot, its recording without a summary): the same clean end
    runs = tmp_path / "runs"
    process = subprocess.Popen(
        [FLUTTERSCOPE, "demo", "--runs-dir", str(runs), "--viewer", "none", "--max-steps",
         str(MAX_STEPS), "--pace", str(PACE)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # until the service has recorded samples: the simulation is running (the count
        # waited for; the timeout only bounds a failure)
        assert wait_until(lambda: recorded_steps(runs) or process.poll() is not None,
                          120, poll=0.1), "no sample recorded within 120 s"
        before = len(recorded_steps(runs))
        process.send_signal(getattr(signal, name))
        stdout, stderr = process.communicate(timeout=150)
    finally:
        process.kill()
    assert process.returncode == status, stderr[-2000:]
    (line,) = re.findall(rf"flutterscope demo: {said}; the simulation stopped after (\d+) "
                         rf"of its {MAX_STEPS} steps", stderr)
    n_published = int(line)
    assert 0 < before <= n_published < MAX_STEPS
    steps = recorded_steps(runs)  # the file closed: every sample the service took
    assert steps == list(range(len(steps))) and before <= len(steps) <= n_published
    assert "Traceback" not in stderr and "steps used" not in stdout
