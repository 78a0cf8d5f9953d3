"""The checks of a built-in simulation run's settings: its measurement noise (``sim
--noise``) and the pace of :func:`stream_run`, with the messages every numeric field of the
project gives (``statespace.validate_number``)."""

import math

import pytest
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.adapters.simulation_run import PACE_SLACK, pace_wait, stream_run
from flutterscope.cli import main
from flutterscope.wire.session import free_port

from tests.service_runs import jones_run


@pytest.mark.parametrize("noise", ["-0.1", "nan"])
def test_sim_refuses_a_negative_or_undefined_noise_in_one_line(noise, tmp_path, capsys):
    path = tmp_path / "refused.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.025", "--steps", "10",
                 "--noise", noise, "--record", str(path)]) == 2
    assert capsys.readouterr().err == (f"flutterscope sim: error: --noise: expected a finite "
                                       f"number >= 0 [-]; found {float(noise)!r}\n")
    assert not path.exists()  # refused before anything was written


@pytest.mark.parametrize("pace", [0.0, -5.0, math.inf])
def test_stream_run_refuses_a_pace_that_is_not_a_finite_positive_rate(pace):
    run = jones_run(run_id="paced", n_steps=10)
    with RunPublisher(run.info, role="router", port=free_port(), wait_for_subscriber=0) \
            as publisher:
        with pytest.raises(ValueError, match=r"^pace: expected a finite number > 0 "
                           rf"\[samples/s\]; found {pace!r}$"):
            stream_run(run, publisher=publisher, pace=pace)
        assert publisher.n_published == 0


@pytest.mark.parametrize("pace", [20.0, 1000.0, 5000.0])
def test_a_paced_sample_goes_out_at_once_within_the_slack_and_else_waits_until_it_is_due(pace):
    for index in range(1, 200):
        due = index / pace
        early = (due - 2 * PACE_SLACK, due - PACE_SLACK - 1e-6)
        in_time = (due - PACE_SLACK + 1e-6, due - 0.5 * PACE_SLACK, due, due + 1.0 / pace)
        for elapsed in early:  # too early: waits until it is due
            if elapsed >= 0:
                assert pace_wait(index, pace, elapsed) == pytest.approx(due - elapsed, abs=1e-12)
        for elapsed in in_time:  # due within the slack, or late: at once
            assert pace_wait(index, pace, elapsed) == 0.0
    # a pace slower than the slack paces every sample (its period is longer than the slack)
    assert all(pace_wait(index, 20.0, (index - 1) / 20.0) > 0 for index in range(1, 50))


def test_stream_run_refuses_a_pace_without_a_publisher():
    with pytest.raises(ValueError, match="pace needs a publisher"):
        stream_run(jones_run(run_id="paced", n_steps=10), pace=100.0)


def test_ctrl_c_during_a_stream_is_taken_between_two_samples_and_the_handler_restored():
    # A SIGINT sets the event instead of raising wherever the interpreter is (between a
    # sample's put and its count it would leave a published sample unrecorded); the stream
    # raises KeyboardInterrupt itself before its next sample.
    import os
    import signal

    from flutterscope.adapters.simulation_run import interrupts_between_samples

    before = signal.getsignal(signal.SIGINT)
    with interrupts_between_samples() as interrupted:
        assert not interrupted.is_set()
        os.kill(os.getpid(), signal.SIGINT)  # would raise KeyboardInterrupt here otherwise
        assert interrupted.wait(5)
    assert signal.getsignal(signal.SIGINT) is before
