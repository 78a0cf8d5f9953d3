"""A run whose force has the wrong sign beside a healthy one, in one service over real zenoh
on loopback: the service survives it, the healthy run converges and is stopped, the bad one
is reported (the user's first solver: a dimensional section, plunge force published as the
lift, positive up, for a plunge positive down)."""

import logging

import pytest
from flutterscope.live.service import WatchService
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import Leash, Observer, PublishedRun, section_run, serve_until


def test_a_run_with_a_flipped_force_is_reported_while_a_healthy_one_beside_it_stops(caplog):
    healthy = section_run("healthy-section", n_steps=30000)  # room to run past the stop
    flipped = section_run("flipped-section", n_steps=3000, plunge_force_sign=-1.0)
    runs = {"healthy-section", "flipped-section"}
    port = free_port()
    with caplog.at_level(logging.WARNING, logger="flutterscope.online.tracker"), \
            open_session(role="router", port=port) as session, \
            open_session(role="client", port=port) as observer_session:
        observer = Observer(observer_session)
        # the runs on a leash: a service the machine's load slows still decides in time
        leash = Leash()
        with WatchService(session, on_samples=leash.on_samples) as service:  # `watch` settings
            publishers = {run.info.run_id: PublishedRun(run, port, pace=2000.0,
                                                        may_publish=leash.may_publish(
                                                            run.info.run_id))
                          for run in (healthy, flipped)}
            for publisher in publishers.values():
                publisher.start()
            serve_until(service, lambda: runs <= set(service.finished))
            leash.release()
            for publisher in publishers.values():
                publisher.join(10)
            assert service.poll() >= 0  # still serving
        observer.close()
    assert all(publisher.error is None for publisher in publishers.values())
    assert not service.dropped
    # the healthy run converged on its exact answer and was stopped, early
    good = service.finished["healthy-section"]
    stopped_at = publishers["healthy-section"].stopped_at
    assert stopped_at is not None and good.monitor_.converged_at_step_ < stopped_at < 30000
    assert good.implausible_reason_ == ""
    assert good.latest_prediction_.flutter_dynamic_pressure == pytest.approx(
        healthy.exact_flutter_dynamic_pressure, rel=0.01)
    (control,) = observer.by_run["healthy-section"]["control"]
    assert control.action == pb.Control.STOP
    # what the flutter pressure it stopped on is along (a density sweep, not a V-g one)
    assert control.reason.startswith("converged: flutter dynamic pressure")
    # ... and the density it flutters at there
    stopped_on = float(control.reason.split()[4])  # "converged: flutter dynamic pressure Q Pa"
    along, flutter_density = control.reason.removesuffix(" kg/m^3)").split(" (")[-1].split(
        ": rho = ")
    assert along == "at the run's velocity 78.6 m/s with the density varied"
    assert float(flutter_density) == pytest.approx(2 * stopped_on / 78.6**2, rel=1e-3)
    # the flipped one ran to its end, never stopped on a wrong answer, and was reported
    bad = service.finished["flipped-section"]
    assert publishers["flipped-section"].stopped_at is None and bad.n_samples_ == 3000
    assert "control" not in observer.by_run["flipped-section"]
    assert not bad.monitor_.converged_
    assert bad.implausible_reason_.startswith(
        "implausible input: the identified model has mode 0 (plunge) unstable at the run's "
        "own dynamic pressure")
    assert "likely the sign or the units of a force component" in bad.implausible_reason_
    assert "force[0] (plunge) does net positive work" in bad.implausible_reason_
    last = observer.by_run["flipped-section"]["prediction"][-1]
    assert last.reason.startswith("implausible input") and not last.converged
    said = [record.getMessage() for record in caplog.records
            if "implausible input" in record.getMessage()]
    assert said == [f"run 'flipped-section': {bad.implausible_reason_}"]  # once
