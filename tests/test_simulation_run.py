"""The checks of a built-in simulation run's settings: its measurement noise (``sim
--noise``) and the pace of :func:`stream_run`, with the messages every numeric field of the
project gives (``statespace.validate_number``)."""

import math
from pathlib import Path

import pytest
from flutterscope.adapters.publisher import PACE_SLACK, RunPublisher, pace_wait
from flutterscope.adapters.simulation_run import stream_run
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


@pytest.mark.parametrize("pace, cost", [(1000.0, 30e-6), (5000.0, 30e-6), (20.0, 30e-6),
                                         (1000.0, 2e-3)])
def test_a_paced_stream_sleeps_once_per_slack_and_sends_no_sample_more_than_it_early(pace,
                                                                                     cost):
    # stream_run's loop on a clock of its own: each sample costs `cost` seconds to send, each
    # wait is slept exactly
    elapsed, waits, earliest = 0.0, 0, 0.0
    n_samples = 3000
    for index in range(n_samples):
        wait = pace_wait(index / pace, elapsed)
        waits += wait > 0
        elapsed += wait
        earliest = max(earliest, index / pace - elapsed)  # how early it goes out
        elapsed += cost
    assert earliest <= PACE_SLACK
    period = 1.0 / pace
    if cost >= period:  # slower than its pace: it never waits, and falls behind
        assert waits == 0 and elapsed > n_samples * period
    elif period > PACE_SLACK:  # each sample waits until it is due
        assert waits == n_samples - 1
    else:  # one wait per slack: after it, the samples that send within the slack of due
        per_wait = math.floor(PACE_SLACK / (period - cost)) + 1
        assert waits == pytest.approx(n_samples / per_wait, abs=2)


@pytest.mark.parametrize("command", ["sim", "demo", "replay"])
def test_the_help_and_the_docs_give_the_pace_slack_the_stream_has(command, capsys):
    # (the --help texts say it in words: the CLI does not import the publishers to show them)
    slack = f"within {1e3 * PACE_SLACK:g} ms"
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert slack in " ".join(capsys.readouterr().out.split())
    commands = (Path(__file__).parents[1] / "docs" / "commands.md").read_text()
    assert commands.count(slack) == 3  # sim's and demo's --pace rows, replay's --speed row


def test_stream_run_refuses_a_pace_without_a_publisher():
    with pytest.raises(ValueError, match="pace needs a publisher"):
        stream_run(jones_run(run_id="paced", n_steps=10), pace=100.0)


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_a_signal_during_a_stream_is_taken_between_two_samples_and_the_handler_restored(name):
    # A SIGINT (Ctrl-C) or SIGTERM (a batch scheduler's, docker stop's) sets the event
    # instead of ending the process wherever the interpreter is (between a sample's put and
    # its count it would leave a published sample unrecorded; SIGTERM's default, the whole
    # recording); the stream raises KeyboardInterrupt itself before its next sample.
    import os
    import signal

    from flutterscope.live.signals import stop_on_signals

    number = signal.Signals[name]
    before = {n: signal.getsignal(n) for n in (signal.SIGINT, signal.SIGTERM)}
    with stop_on_signals() as interruption:
        assert not interruption.event.is_set()
        os.kill(os.getpid(), number)  # would end the test here otherwise
        assert interruption.event.wait(5)
        assert interruption.signal_number == number
    assert {n: signal.getsignal(n) for n in before} == before


def test_runs_of_one_model_sharing_a_warn_once_log_the_reference_sweeps_warning_once(caplog):
    # The demo's probe and its run of bah: both track the rigid-body pair ambiguously in
    # their reference sweeps (at the run's condition and to flutter), one warning for all.
    import logging

    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.flutter import WarnOnce
    from flutterscope.model.sweep import rational_fit

    model = build_case("bah")
    aerodynamics = rational_fit(model)[0].aerodynamics
    warn_once = WarnOnce()
    caplog.clear()  # the fit's own warning
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.flutter"):
        for fraction in (1.0, 0.5):
            SimulationRun(model, aerodynamics,
                          SimulationSettings(dynamic_pressure=fraction * model.dynamic_pressure,
                                             n_steps=1),
                          run_id=f"run-{fraction}", warn_once=warn_once)
    summaries = [r for r in caplog.records if "stayed ambiguous" in r.getMessage()]
    assert len(summaries) >= 3
    assert [r.levelno for r in summaries] == [logging.WARNING] + [logging.DEBUG] * (
        len(summaries) - 1)
