"""The built-in simulation (`flutterscope sim --publish`, another process) obeys the
service's Control STOP."""

import subprocess
import sys

import pytest
from flutterscope.live.service import WatchService
from flutterscope.online.settings import TrackerSettings
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import CLI_CODE, serve_until

LIMIT = 200_000


def test_the_built_in_simulation_stops_when_the_service_says_converged():
    port = free_port()
    with open_session(role="router", port=port) as session, \
            WatchService(session, settings=TrackerSettings(predict_every=500, window=3),
                         intake_capacity=1000) as service:
        simulation = subprocess.Popen(
            [sys.executable, "-c", CLI_CODE, "sim", "typical-section", "--set", "theodorsen=jones",
             "--lags", "0.0455,0.3", "--dynamic-pressure", "0.01933", "--steps", str(LIMIT),
             "--publish", "--run-id", "obedient", "--zenoh-role", "client", "--zenoh-port",
             str(port)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            serve_until(service, lambda: "obedient" in service.finished, timeout=120)
            output, errors = simulation.communicate(timeout=60)
        finally:
            if simulation.poll() is None:
                simulation.kill()
        # the decision is a state: asked on the run's control key, the service answers it
        # (a run cut off when the STOP was put learns it so), after the run has left too
        with open_session(role="client", port=port) as other:
            replies = list(other.get(run_key("obedient", "control"), timeout=10))
        (answer,) = [pb.Control.FromString(reply.ok.payload.to_bytes()) for reply in replies]
        assert answer.action == pb.Control.STOP and answer.source == "flutterscope watch"
    tracker = service.finished["obedient"]
    assert simulation.returncode == 0 and "stopped by control" in output
    # who stopped it, at which step and why: in its log as it came, and at its end
    stop = (f"STOP from 'flutterscope watch' at step {tracker.monitor_.converged_at_step_}: "
            "converged: flutter dynamic pressure ")
    assert f"stopped by control: {stop}" in output
    assert f"run 'obedient': {stop}" in errors
    assert errors.count(stop) == 1  # said once, however many times it came
    assert answer.step == tracker.monitor_.converged_at_step_
    assert tracker.monitor_.converged_ and tracker.n_gaps_ == 0
    assert tracker.n_samples_ < LIMIT
    info = tracker.run
    assert tracker.latest_prediction_.flutter_dynamic_pressure == pytest.approx(
        info.reference_flutter_dynamic_pressure, rel=0.01)
