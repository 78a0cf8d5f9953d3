"""What ``flutterscope watch`` (the real CLI, another process) tells the person at its
terminal on stderr at the default verbosity: where a served viewer is, and each run's
join, the STOP sent to it and its end, once each."""

import signal
import socket
import subprocess
import sys
import threading

import pytest
from flutterscope.live.viewer_sinks import grpc_url
from flutterscope.wire.session import free_port

from tests.service_runs import CLI_CODE, PublishedRun, jones_run, wait_until


def start_watch(*options: str):
    """The watch CLI in another process, its stderr and stdout lines collected as they come
    (lists that grow), and the threads that collect them."""
    service = subprocess.Popen([sys.executable, "-c", CLI_CODE, "watch", *options],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    errors: list[str] = []
    output: list[str] = []
    readers = [threading.Thread(target=lambda: errors.extend(service.stderr), daemon=True),
               threading.Thread(target=lambda: output.extend(service.stdout), daemon=True)]
    for reader in readers:
        reader.start()
    return service, errors, output, readers


def end(service, readers) -> None:
    if service.poll() is None:
        service.kill()
        service.wait(10)
    for reader in readers:
        reader.join(10)


def test_a_served_viewer_is_announced_with_the_url_a_viewer_connects_to():
    viewer_port = free_port()
    service, errors, _, readers = start_watch(
        "--zenoh-role", "router", "--zenoh-port", str(free_port()), "--viewer", "serve",
        "--viewer-port", str(viewer_port))
    try:
        url = grpc_url(viewer_port)
        assert wait_until(lambda: any(url in line for line in errors), 60, poll=0.05), errors
        # the URL is the served viewer's: something accepts connections there
        with socket.create_connection(("127.0.0.1", viewer_port), timeout=5):
            pass
        service.send_signal(signal.SIGTERM)
        assert service.wait(30) == 0
    finally:
        end(service, readers)
    assert errors[0].startswith("flutterscope watch: following flutterscope/run/*/*")
    assert errors[1] == f"flutterscope watch: viewer served; look with: rerun {url}\n"


def test_a_run_joining_its_stop_and_its_end_are_one_line_each_on_stderr():
    zenoh_port = free_port()
    service, errors, output, readers = start_watch(
        "--zenoh-role", "router", "--zenoh-port", str(zenoh_port), "--viewer", "none",
        "--predict-every", "500", "--predict-growth", "0", "--window", "3",
        "--exit-after-runs", "1")
    published = None
    try:
        assert wait_until(lambda: errors, 60, poll=0.05)  # the start line: subscribed
        # paced, so that the STOP arrives long before the run's own end
        published = PublishedRun(jones_run(run_id="told", n_steps=20000), zenoh_port,
                                 pace=2000.0, wait_for_subscriber=30.0)
        published.start()
        assert service.wait(120) == 0
    finally:
        end(service, readers)
        if published is not None:
            published.join(30)
    assert published.error is None and published.stopped_at is not None, errors
    events = [line for line in errors if "'told'" in line]
    assert len(events) == 3, errors
    joined, stop, ended = events
    assert joined == "INFO flutterscope.live.service: run 'told': joined at step 0 (2 modes)\n"
    assert stop.startswith("INFO flutterscope.live.service: run 'told': stop sent at step ")
    stop_step = int(stop.split("stop sent at step ")[1].split(":")[0])
    assert ended == (f"INFO flutterscope.live.service: run 'told': ended at step "
                     f"{published.stopped_at - 1} after {published.stopped_at} samples\n")
    # the STOP went out at the step of the converged prediction stdout shows, and only
    # stdout has the predictions
    assert any(line.startswith(f"told step {stop_step}: flutter") and "converged" in line
               for line in output), output
    assert not any("told step" in line for line in errors)


@pytest.mark.parametrize(("stop_when", "said"), [
    ("converged", "a run stopped once its prediction has converged"),
    ("never", "no run stopped (--stop-when never)")])
def test_the_start_line_says_whether_runs_are_stopped(stop_when, said):
    service, errors, _, readers = start_watch(
        "--zenoh-role", "router", "--zenoh-port", str(free_port()), "--viewer", "none",
        "--stop-when", stop_when)
    try:
        assert wait_until(lambda: any("Ctrl-C ends" in line for line in errors), 60,
                          poll=0.05), errors
        (line,) = [line for line in errors if "Ctrl-C ends" in line]
        assert f", {said}; Ctrl-C ends" in line
    finally:
        service.send_signal(signal.SIGTERM)
        end(service, readers)
