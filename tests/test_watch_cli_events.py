"""What ``flutterscope watch`` (the real CLI, another process) tells the person at its
terminal on stderr at the default verbosity: where a served viewer is, and each run's
join, the STOP sent to it and its end, once each."""

import signal
import socket
import subprocess
import sys
import threading

from flutterscope.viewer_sinks import grpc_url
from flutterscope.wire.session import free_port
from service_runs import wait_until

SERVICE = "import sys; from flutterscope.cli import main; sys.exit(main())"


def start_watch(*options: str):
    """The watch CLI in another process, its stderr and stdout lines collected as they come
    (lists that grow), and the threads that collect them."""
    service = subprocess.Popen([sys.executable, "-c", SERVICE, "watch", *options],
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
