"""``attach tail --on-stop CMD``: the service's stop decision reaches a solver flutterscope
did not start, through a command of the user's, run once with the stop in its environment."""

from __future__ import annotations

import threading
import time

from flutterscope.cli import main
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import encode
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import wait_for_token
from tests.test_tail_follow import map_file, su2_history, su2_row

RUN_ID = "tail-on-stop"
#: Rows appended at most while waiting for the hook (each after one STOP put).
MOST_ROWS = 3000


def test_on_stop_runs_once_with_the_stop_in_its_environment(tmp_path):
    history = su2_history(tmp_path / "history.csv", lambda step: (1e-3 * step, 0.0),
                          (0.5, 0.1), 10)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    marker = tmp_path / "stopped.txt"
    port = free_port()
    # appends, so a hook run twice would show as two lines
    hook = f"printf '%s\\n' \"$FLUTTERSCOPE_STOP\" >> {marker}"
    outcome = []
    with open_session(role="router", port=port) as session:
        attach = threading.Thread(target=lambda: outcome.append(main([
            "attach", "tail", str(history), "--map", str(map_path), "--publish",
            "--wait-for-subscriber", "0", "--run-id", RUN_ID, "--idle-timeout", "1",
            "--on-stop", hook, "--zenoh-role", "client", "--zenoh-port", str(port)])))
        attach.start()
        try:
            wait_for_token(session, RUN_ID)
            stop = encode(pb.Control(action=pb.Control.STOP, reason="converged", step=12,
                                     source="the test"))
            step = 10
            # the stop is acted on after a published step: a row after each STOP put,
            # until the hook has run (counted in rows, not seconds)
            while not marker.exists() and step < MOST_ROWS:
                session.put(run_key(RUN_ID, "control"), stop)
                with open(history, "a") as stream:
                    stream.write(su2_row(step, 0, 0.01 * (step + 1), (1e-3 * step, 0.0),
                                         (0.5, 0.1)))
                step += 1
                time.sleep(0.01)  # lets attach read the row: no bound is asserted on it
            for _ in range(5):  # more STOPs and rows after it ran: it must not run again
                session.put(run_key(RUN_ID, "control"), stop)
                with open(history, "a") as stream:
                    stream.write(su2_row(step, 0, 0.01 * (step + 1), (1e-3 * step, 0.0),
                                         (0.5, 0.1)))
                step += 1
        finally:
            attach.join(timeout=120)
    assert outcome == [0]
    assert marker.read_text() == "STOP from 'the test' at step 12: converged\n"
