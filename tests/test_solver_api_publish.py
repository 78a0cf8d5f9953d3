"""The Python API for in-process solvers, over real zenoh sessions on loopback."""

from __future__ import annotations

import numpy as np
import pytest
import zenoh
from flutterscope.adapters.solver import SolverRun, run_info
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.keys import alive_key, run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import wait_until

N_STEPS = 300


def wing_info(run_id: str = "py-solver") -> pb.RunInfo:
    return run_info(
        run_id=run_id,
        modes=("plunge", "pitch"),
        dt=1e-3,
        mass=np.diag([2.0, 0.5]),
        damping=np.zeros((2, 2)),
        stiffness=np.diag([800.0, 300.0]),
        dynamic_pressure=1000.0,
        velocity=50.0,
        density=0.8,
        reference_length=0.5,
        source="test loop",
    )


@pytest.fixture
def router():
    port = free_port()
    with open_session(role="router", port=port) as session:
        yield session, port



def test_a_solver_loop_publishes_every_step_in_order_with_its_arrays(router):
    session, port = router
    subscriber = session.declare_subscriber(
        run_key("py-solver", "sample"), zenoh.handlers.FifoChannel(10_000)
    )
    times = 1e-3 * np.arange(N_STEPS)
    q = np.column_stack([np.sin(50 * times), np.cos(70 * times)])
    with SolverRun(wing_info(), role="client", port=port, wait_for_subscriber=10.0) as run:
        assert run.publisher.matched
        # late joiners get the description from the queryable, and see the run alive; the
        # client's queryable reaches the router a moment after its publisher matched, so
        # ask again until it answers (as the service does for a late join)
        replies = []
        assert wait_until(lambda: replies.extend(
            session.get(run_key("py-solver", "info"), timeout=1.0)) or replies)
        info = pb.RunInfo.FromString(replies[0].ok.payload.to_bytes())
        assert list(info.stiffness) == [800.0, 0.0, 0.0, 300.0]
        assert list(session.liveliness().get(alive_key("py-solver"), timeout=5.0))
        for k in range(N_STEPS):
            run.publish_step(times[k], q=q[k], qdot=-q[k], force=2 * q[k])
    received = []
    assert wait_until(lambda: _drain(subscriber, received) >= N_STEPS)
    assert [sample.step for sample in received] == list(range(N_STEPS))
    np.testing.assert_array_equal([sample.q for sample in received], q)
    np.testing.assert_array_equal([sample.force for sample in received], 2 * q)
    subscriber.undeclare()


def test_the_services_stop_decision_reaches_the_solver_loop(router):
    session, port = router
    subscriber = session.declare_subscriber(
        run_key("py-solver", "sample"), zenoh.handlers.FifoChannel(100)
    )
    with SolverRun(wing_info(), role="client", port=port, wait_for_subscriber=10.0) as run:
        run.publish_step(0.0, q=[0.0, 0.0], qdot=[0.0, 0.0], force=[0.0, 0.0])
        assert not run.stop_requested
        stop = pb.Control(action=pb.Control.STOP, reason="converged", step=0, source="test")
        # as the service does: put once the run's control subscriber is known to match
        control = session.declare_publisher(run_key("py-solver", "control"))
        assert wait_until(lambda: control.matching_status.matching)
        control.put(stop.SerializeToString())
        assert wait_until(lambda: run.stop_requested)
        control.undeclare()
        assert run.control.reason == "converged"
    subscriber.undeclare()


def test_a_vector_of_the_wrong_length_is_refused_naming_the_field(router):
    _, port = router
    with SolverRun(wing_info(), role="client", port=port, wait_for_subscriber=0) as run:
        with pytest.raises(ValueError, match=r"force: expected shape \(2,\) .* found \(3,\)"):
            run.publish_step(0.0, q=[0.0, 0.0], force=[1.0, 2.0, 3.0])
        assert run.next_step == 0


def test_a_value_that_is_not_finite_is_refused_in_the_loop_not_by_every_subscriber(router):
    # a diverged solver's NaN went out, every subscriber refused the sample (not_finite)
    # and its step was a gap; the loop heard nothing
    _, port = router
    with SolverRun(wing_info(), role="client", port=port, wait_for_subscriber=0) as run:
        # in the words of the subscribers' own rule (validate_sample)
        with pytest.raises(ValueError, match=r"^Sample.q contains NaN or infinity: found "
                           r"\[nan, 0\] at t = 0.002 s \(has the solver diverged\?\): not sent$"):
            run.publish_step(0.002, q=[np.nan, 0.0], qdot=[0.0, 0.0], force=[1.0, 2.0])
        with pytest.raises(ValueError, match=r"^Sample.excitation contains NaN or infinity: "
                           r"found \[0, -inf\] at t = 0.002 s"):
            run.publish_step(0.002, q=[0.0, 0.0], qdot=[0.0, 0.0], force=[1.0, 2.0],
                             excitation=[0.0, -np.inf])
        with pytest.raises(ValueError, match=r"^Sample.time is nan \(has the solver diverged"):
            run.publish_step(float("nan"), q=[0.0, 0.0], qdot=[0.0, 0.0], force=[1.0, 2.0])
        assert run.next_step == 0  # nothing sent


def test_run_info_refuses_a_structure_matrix_of_the_wrong_shape():
    with pytest.raises(ValueError, match=r"stiffness matrix; expected \(2, 2\) .* found \(3,\)"):
        run_info(
            run_id="x", modes=("a", "b"), dt=1e-3, mass=np.eye(2), damping=np.eye(2),
            stiffness=np.ones(3), dynamic_pressure=1.0, velocity=1.0, density=1.0,
            reference_length=1.0,
        )  # fmt: skip


def _drain(subscriber, received: list) -> int:
    while (message := subscriber.try_recv()) is not None:
        received.append(pb.Sample.FromString(message.payload.to_bytes()))
    return len(received)


def test_run_info_derives_the_dynamic_pressure_and_takes_one_rounded_to_seven_digits():
    fields = dict(run_id="x", modes=("a", "b"), dt=1e-3, mass=np.eye(2), damping=np.eye(2),
                  stiffness=np.eye(2), velocity=78.6, density=1.225, reference_length=0.5)
    exact = 0.5 * 1.225 * 78.6**2
    assert run_info(**fields).dynamic_pressure == exact
    # 3784.0 Pa written with the solver's 7 digits: the wire's 1e-9 check would refuse it
    rounded = float(f"{exact:.7g}")
    assert abs(rounded / exact - 1) > 1e-9
    assert run_info(**fields, dynamic_pressure=rounded).dynamic_pressure == exact
    with pytest.raises(ValueError, match=r"^invalid_info: RunInfo.dynamic_pressure: expected "
                       r"density \* velocity\*\*2 / 2 = 3784.0\d* \[Pa\] to 1e-06 relative "
                       r"\(or none: derived\); found 3800.0$"):
        run_info(**fields, dynamic_pressure=3800.0)


def test_run_info_checks_what_the_service_checks_and_takes_the_reference_answer():
    fields = dict(run_id="x", modes=("a", "b"), dt=1e-3, mass=np.eye(2), damping=np.eye(2),
                  stiffness=np.eye(2), density=1.225, reference_length=0.5)
    with pytest.raises(ValueError, match=r"RunCondition.velocity: expected a finite number > 0 "
                       r"\[m/s\]; found -78.6"):
        run_info(**fields, velocity=-78.6)  # refused here, not at SolverRun
    info = run_info(**fields, velocity=78.6, reference_frequency=[31.4, 62.8],
                    reference_damping_ratio=[0.01, 0.02],
                    reference_flutter_dynamic_pressure=6226.76,
                    reference_flutter_frequency=44.77)
    assert list(info.reference_frequency) == [31.4, 62.8]
    assert list(info.reference_damping_ratio) == [0.01, 0.02]
    assert info.reference_flutter_dynamic_pressure == 6226.76
    assert info.reference_flutter_frequency == 44.77
    with pytest.raises(ValueError, match=r"^reference_frequency: expected shape \(2,\) \(one "
                       r"value per mode\); found \(3,\)$"):
        run_info(**fields, velocity=78.6, reference_frequency=[1.0, 2.0, 3.0])
