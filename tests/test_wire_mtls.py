"""Mutual TLS and access control with the configurations docker/zenoh/ ships (router-mtls.json5,
client-mtls.json5), on loopback, with a CA and certificates made by openssl at test time: a
run over mutual TLS is followed and stopped by the service; a plain-TCP client and a client
whose certificate another CA signed are refused; a client without the service's identity
cannot stop a run."""

import json
import shutil
import subprocess
import threading
from pathlib import Path

import pytest
import zenoh
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.adapters.simulation_run import stream_run
from flutterscope.live.service import WatchService
from flutterscope.online.settings import TrackerSettings
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import encode, make_sample
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port

from tests.service_runs import jones_run, one_mode_run_info, serve_until, wait_until

DOCKER_ZENOH = Path(__file__).resolve().parents[1] / "docker" / "zenoh"
NAMES = {"service": "flutterscope-service", "solver": "flutterscope-solver",
         "recorder": "flutterscope-recorder"}

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="openssl is not installed: no certificates to test with")


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def certificate(folder, ca, name, common_name):
    """``name.pem``/``name.key`` for ``common_name``, signed by ``ca`` (``ca.pem``/``ca.key``),
    valid for 127.0.0.1 (the router's name is checked on connect)."""
    openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
            "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={common_name}",
            cwd=folder)
    (folder / "san.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    openssl("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key",
            "-CAcreateserial", "-out", f"{name}.pem", "-days", "1", "-extfile", "san.ext",
            cwd=folder)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """The deployment's CA and its certificates (router, service, solver, recorder), and a
    stranger's CA with a certificate that claims the service's name."""
    folder = tmp_path_factory.mktemp("pki")
    for ca in ("ca", "other-ca"):
        openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                "-nodes", "-keyout", f"{ca}.key", "-out", f"{ca}.pem", "-days", "1", "-subj",
                f"/CN=flutterscope test {ca}", cwd=folder)
    certificate(folder, "ca", "router", "router")
    for name, common_name in NAMES.items():
        certificate(folder, "ca", name, common_name)
    certificate(folder, "other-ca", "stranger", NAMES["service"])
    return folder


def router_config(pki, port):
    """docker/zenoh/router-mtls.json5 with its files in ``pki`` and its listener on
    127.0.0.1:``port``."""
    config = zenoh.Config.from_file(str(DOCKER_ZENOH / "router-mtls.json5"))
    config.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for key, file in (("root_ca_certificate", "ca.pem"), ("listen_certificate", "router.pem"),
                      ("listen_private_key", "router.key")):
        config.insert_json5(f"transport/link/tls/{key}", json.dumps(str(pki / file)))
    return config


def client_config(pki, port, name, *, ca="ca", protocol="tls"):
    """docker/zenoh/client-mtls.json5 showing certificate ``name``, trusting ``ca``."""
    config = zenoh.Config.from_file(str(DOCKER_ZENOH / "client-mtls.json5"))
    config.insert_json5("connect/endpoints", json.dumps([f"{protocol}/127.0.0.1:{port}"]))
    config.insert_json5("connect/timeout_ms", "2000")
    for key, file in (("root_ca_certificate", f"{ca}.pem"),
                      ("connect_certificate", f"{name}.pem"),
                      ("connect_private_key", f"{name}.key")):
        config.insert_json5(f"transport/link/tls/{key}", json.dumps(str(pki / file)))
    return config


def test_a_run_over_mutual_tls_is_followed_and_stopped_by_the_service(pki):
    port = free_port()
    run = jones_run(run_id="secure", n_steps=100_000)
    outcome = {}

    def solver(session):
        with RunPublisher(run.info, session=session, wait_for_subscriber=30) as publisher:
            outcome["matched"] = publisher.matched
            outcome["result"] = stream_run(run, publisher=publisher, pace=5000.0)
            outcome["control"], outcome["undelivered"] = publisher.control, publisher.undelivered

    with zenoh.open(router_config(pki, port)), \
            zenoh.open(client_config(pki, port, "service")) as service_session, \
            zenoh.open(client_config(pki, port, "solver")) as solver_session, \
            WatchService(service_session, settings=TrackerSettings(predict_every=500, window=3),
                         intake_capacity=1000) as service:
        thread = threading.Thread(target=solver, args=(solver_session,), daemon=True)
        thread.start()
        serve_until(service, lambda: not thread.is_alive(), timeout=120)
        thread.join(10)
    n_samples, stopped = outcome["result"]
    assert outcome["matched"] and stopped and n_samples < run.n_steps
    assert outcome["control"].source == "flutterscope watch"
    assert outcome["undelivered"] == []
    tracker = service.finished.get("secure") or service.runs["secure"].tracker
    assert tracker.monitor_.converged_


@pytest.mark.parametrize("stranger", ["plain TCP", "another CA's certificate"])
def test_a_client_without_a_certificate_of_the_deployment_is_refused(pki, stranger):
    port = free_port()
    with zenoh.open(router_config(pki, port)):
        if stranger == "plain TCP":
            config = client_config(pki, port, "service", protocol="tcp")
        else:
            config = client_config(pki, port, "stranger", ca="ca")
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(config).close()


def test_only_the_service_s_identity_can_stop_a_run(pki):
    port = free_port()
    with zenoh.open(router_config(pki, port)), \
            zenoh.open(client_config(pki, port, "service")) as service_session, \
            zenoh.open(client_config(pki, port, "solver")) as solver_session, \
            zenoh.open(client_config(pki, port, "recorder")) as recorder_session, \
            zenoh.open(client_config(pki, port, "solver")) as forger:
        # another solver's process (a session's own puts reach its own subscribers without
        # the router, so the forger is not the run's session)
        seen = []  # what the router lets through to a recorder, in its order
        observer = recorder_session.declare_subscriber(
            "flutterscope/run/guarded/*",
            lambda sample: seen.append(str(sample.key_expr).rsplit("/", 1)[-1]))
        with RunPublisher(one_mode_run_info("guarded"), session=solver_session,
                          wait_for_subscriber=30) as run:
            forged = pb.Control(action=pb.Control.STOP, reason="forged", source="a solver")
            forger.put(run_key("guarded", "control"), encode(forged))
            # then a sample on the same link, which a solver may put: once it is through,
            # the STOP before it was taken, and dropped, by the router
            forger.put(run_key("guarded", "sample"), encode(make_sample(0, 0.0, [0.0])))
            assert wait_until(lambda: "sample" in seen, 30)
            assert "control" not in seen and not run.stop_requested
            stop = pb.Control(action=pb.Control.STOP, reason="converged", step=0,
                              source="flutterscope watch")
            service_session.put(run_key("guarded", "control"), encode(stop))
            assert wait_until(lambda: run.stop_requested, 30)
            assert run.control == stop
        observer.undeclare()
    assert seen.count("control") == 1
