"""`flutterscope sim` end to end: recorded samples obey the equations, RunInfo carries the
exact reference, a Control STOP ends a published run with a finished recording."""

import contextlib
import itertools
import logging
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from flutterscope.adapters.publisher import PACE_SLACK
from flutterscope.cli import main
from flutterscope.files.recording import read_recording
from flutterscope.model.section import typical_section
from flutterscope.model.statespace import aeroelastic_system, modal_properties
from flutterscope.model.sweep import rational_fit
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import encode, matrix
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import live_run_id, run_id_in_use, wait_until

FLUTTERSCOPE = str(Path(sys.executable).parent / "flutterscope")


def simulate(tmp_path, *extra):
    path = tmp_path / "sim.mcap"
    status = main(["sim", "typical-section", "--dynamic-pressure", "0.025", "--record",
                   str(path), "--run-id", "cli", *extra])
    assert status == 0
    messages = list(read_recording(path))
    info = messages[0].message
    samples = [m.message for m in messages[1:]]
    return info, samples


GAP_EXPECTED = ("--freeplay: expected GAP a finite number > 0 [unit of that coordinate: m or "
                "rad] after MODE:; ")


def start_published_sim(port, path, run_id, *extra):
    """A ``sim --publish --record PATH`` process, client of the router on ``port``."""
    return subprocess.Popen(
        [FLUTTERSCOPE, "sim", "typical-section", "--dynamic-pressure", "0.02", "--publish",
         "--record", str(path), "--run-id", run_id, "--zenoh-role", "client",
         "--zenoh-port", str(port), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


@contextlib.contextmanager
def published_sim(path, run_id, queue, *extra):
    """A router session with a subscriber to ``run_id``'s samples (FIFO of ``queue``) and a
    :func:`start_published_sim` process recording to ``path``: (session, subscriber, sim)."""
    port = free_port()
    with open_session(role="router", port=port) as session:
        subscriber = session.declare_subscriber(run_key(run_id, "sample"),
                                                zenoh.handlers.FifoChannel(queue))
        try:
            yield session, subscriber, start_published_sim(port, path, run_id, *extra)
        finally:
            subscriber.undeclare()


def arrivals(subscriber, sim, deadline):
    """The subscriber's samples as they arrive, until the ``sim`` process has exited (what it
    put before drained) or ``time.monotonic()`` passes ``deadline``: a sim that dies early
    ends the loop, where a blocking ``recv`` would wait for ever."""
    while time.monotonic() < deadline:
        sample = subscriber.try_recv()
        if sample is not None:
            yield sample
        elif sim.poll() is not None:
            return
        else:
            time.sleep(0.0005)


def finished_summary(path):
    """The summary of the MCAP at ``path``: the strict reader accepts only a finished file."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return make_reader(stream).get_summary()


def arrays(samples, field):
    return np.array([list(getattr(s, field)) for s in samples])


def test_recorded_samples_satisfy_the_structural_equation_with_force_aerodynamic_only(tmp_path):
    info, samples = simulate(tmp_path, "--steps", "2000", "--excitation", "multisine")
    assert [s.step for s in samples] == list(range(2000))
    np.testing.assert_allclose([s.time for s in samples], info.dt * np.arange(2000))
    mass, damping, stiffness = (matrix(info, name) for name in ("mass", "damping", "stiffness"))
    q, qdot, qddot = arrays(samples, "q"), arrays(samples, "qdot"), arrays(samples, "qddot")
    force, excitation = arrays(samples, "force"), arrays(samples, "excitation")
    residual = qddot @ mass.T + qdot @ damping.T + q @ stiffness.T - force - excitation
    assert np.abs(residual).max() < 1e-9 * np.abs(excitation).max()
    assert np.abs(force).max() > 0.05 * np.abs(excitation).max()  # the air does act


def test_run_info_reference_fields_are_the_exact_eigenvalues_at_that_pressure(tmp_path):
    info, _ = simulate(tmp_path, "--steps", "10")
    model = typical_section()
    aerodynamics = rational_fit(model, sweep="density")[0].aerodynamics  # what sim fits
    eigenvalues = np.linalg.eigvals(aeroelastic_system(
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length,
        model.velocity, 0.025))
    frequency, damping_ratio = modal_properties(eigenvalues)
    for f, z in zip(info.reference_frequency, info.reference_damping_ratio, strict=True):
        assert np.min(np.abs(frequency - f) + np.abs(damping_ratio - z)) < 1e-9
    # default step: 40 samples per period of the fastest mode
    assert info.dt == pytest.approx(2 * np.pi / frequency.max() / 40)
    # flutter: the reference flutter pressure is where a branch's damping crosses zero
    assert info.HasField("reference_flutter_dynamic_pressure")
    at_flutter = np.linalg.eigvals(aeroelastic_system(
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length,
        model.velocity, info.reference_flutter_dynamic_pressure))
    _, zeta = modal_properties(at_flutter[np.abs(at_flutter.imag) > 0])
    assert np.min(np.abs(zeta)) < 1e-4
    assert info.density == pytest.approx(2 * 0.025 / model.velocity**2)


def test_noise_is_relative_to_the_channel_rms(tmp_path):
    info, clean = simulate(tmp_path, "--steps", "4000", "--seed", "5")
    _, noisy = simulate(tmp_path, "--steps", "4000", "--seed", "5", "--noise", "0.1")
    for field in ("q", "force"):
        difference = arrays(noisy, field) - arrays(clean, field)
        rms = np.sqrt(np.mean(arrays(clean, field)[:4000] ** 2, axis=0))
        np.testing.assert_allclose(difference.std(axis=0) / rms, 0.1, rtol=0.1)
    np.testing.assert_array_equal(arrays(noisy, "excitation"), arrays(clean, "excitation"))


def test_control_stop_ends_a_published_run_with_a_finished_recording(tmp_path):
    path = tmp_path / "stopped.mcap"
    with published_sim(path, "stop-me", 1000, "--steps", "50000000") as (session, subscriber,
                                                                           sim):
        deadline = time.monotonic() + 60
        for _ in itertools.islice(arrivals(subscriber, sim, deadline), 500):
            pass
        stop = pb.Control(action=pb.Control.STOP, reason="converged", step=500)
        session.put(run_key("stop-me", "control"), encode(stop))
        while sim.poll() is None and time.monotonic() < deadline:
            subscriber.try_recv()  # keep draining, so the publisher never blocks
            time.sleep(0.0005)
        out, err = sim.communicate(timeout=30)
    assert sim.returncode == 0, err
    assert "stopped by control" in out
    n_samples = finished_summary(path).statistics.channel_message_counts[2]
    assert 500 <= n_samples < 50_000_000


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--steps", "10"], "nothing to do: give --record FILE.mcap and/or --publish"),
        (["--steps", "10", "--record", "x.mcap", "--freeplay", "wing:0.1"],
         "--freeplay: expected MODE an index 0..1 or one of ['plunge_h', 'pitch_theta']; "
         "found 'wing' in 'wing:0.1'"),
        (["--steps", "10", "--record", "x.mcap", "--freeplay", "1:wide"],
         GAP_EXPECTED + "found 'wide' in '1:wide'"),
        (["--steps", "10", "--record", "x.mcap", "--freeplay", "1:0"],
         GAP_EXPECTED + "found '0' in '1:0'"),
        (["--steps", "10", "--record", "x.mcap", "--freeplay", "pitch_theta:-0.1"],
         GAP_EXPECTED + "found '-0.1' in 'pitch_theta:-0.1'"),
        (["--steps", "10", "--record", "x.mcap", "--cubic", "1"],
         "--cubic: expected MODE:COEF, COEF a finite number [N/m^3 or N m/rad^3]; found '1'"),
        (["--steps", "10", "--record", "x.mcap", "--cubic", "1:nan"],
         "--cubic: expected COEF a finite number [N/m^3 or N m/rad^3] after MODE:; found 'nan' in "
         "'1:nan'"),
        (["--steps", "10", "--record", "x.mcap", "--dt", "-0.1"],
         "--dt: expected a finite number > 0 [s]; found -0.1"),
        (["--steps", "10", "--record", "x.mcap", "--amplitude", "nan"],
         "--amplitude: expected a finite number > 0 [N] (impulse: [N s]); found nan"),
        (["--steps", "10", "--record", "x.mcap", "--seed", "-1"],
         "--seed: expected an integer >= 0; found -1"),
        (["--steps", "10", "--record", "x.mcap", "--lags", "0.2,0.2"],
         "--lags: expected distinct numbers > 0 [-]; found [0.2, 0.2]"),
        (["--steps", "10", "--record", "x.txt"],
         "--record 'x.txt': expected a file name ending in .mcap; found '.txt'"),
        (["--steps", "10", "--record", "x"],
         "--record 'x': expected a file name ending in .mcap; found no suffix"),
        (["--record", "x.mcap", "--duration", "-3"],
         "--duration: expected a number > 0 [s]; found -3.0"),
        (["--record", "x.mcap", "--steps", "0"],
         "--steps: expected an integer > 0 [samples]; found 0"),
        (["--steps", "10", "--record", "x.mcap", "--lags", "0.1,fast"],
         "--lags: expected comma-separated numbers (Roger lag roots [-]); found '0.1,fast'"),
    ],
    ids=["nothing-to-do", "no-such-mode", "gap-not-a-number", "zero-gap", "negative-gap",
         "no-colon", "cubic-nan", "negative-dt", "amplitude-nan", "negative-seed",
         "repeated-lag", "record-txt", "record-no-suffix", "negative-duration", "zero-steps",
         "lag-not-a-number"],
)
def test_bad_options_are_one_line_usage_errors_naming_the_option(arguments, message, capsys):
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.01", *arguments]) == 2
    assert capsys.readouterr().err == f"flutterscope sim: error: {message}\n"


@pytest.mark.parametrize("pressure", ["0", "-1"])
def test_a_wind_off_or_negative_dynamic_pressure_is_refused_before_simulating(pressure, capsys,
                                                                              tmp_path):
    path = tmp_path / "x.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", pressure, "--steps", "10",
                 "--record", str(path)]) == 2
    assert "--dynamic-pressure: expected a number > 0 [Pa]" in capsys.readouterr().err
    assert not path.exists()


def test_an_unknown_model_is_a_usage_error(capsys):
    assert main(["sim", "no-such-case", "--dynamic-pressure", "1", "--record", "x.mcap"]) == 2
    assert "neither a model file nor a built-in case" in capsys.readouterr().err


def test_a_ctrl_c_while_the_recording_is_closed_leaves_it_whole(tmp_path, monkeypatch):
    # A second Ctrl-C (or a scheduler's SIGTERM) as the run's recording is being finished:
    # the handlers stay until the file is closed, so it gets its summary and every sample.
    from flutterscope.files.recording import RecordingWriter

    finish = RecordingWriter.close

    def interrupted_close(writer) -> None:
        signal.raise_signal(signal.SIGINT)  # delivered to this (the main) thread at once
        finish(writer)

    monkeypatch.setattr(RecordingWriter, "close", interrupted_close)
    info, samples = simulate(tmp_path, "--steps", "300")
    assert len(samples) == 300 and [s.step for s in samples] == list(range(300))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # given back


def test_duration_with_the_default_step_sets_the_number_of_samples(tmp_path):
    info, samples = simulate(tmp_path, "--duration", "100")
    assert len(samples) == round(100 / info.dt) + 1
    assert samples[-1].time == pytest.approx(100, abs=info.dt)


def test_a_paced_published_run_goes_no_faster_than_its_pace(capsys):
    # The pace is the sender's promise: sample n goes out no earlier than n / pace after the
    # first is sent, less PACE_SLACK. Arrival times add the network's latency, which a loaded
    # machine makes uneven, and a first put that blocks lets the samples due meanwhile follow
    # at once, so the check is the one no load can break: from before the publisher starts
    # to after its last put, 400 samples take at least 399 / pace - PACE_SLACK.
    from tests.service_runs import PublishedRun, jones_run

    pace = 1000.0
    port = free_port()
    arrivals = []
    run = jones_run(run_id="paced", n_steps=400)
    with open_session(role="router", port=port) as session:
        subscriber = session.declare_subscriber(
            run_key("paced", "sample"),
            lambda sample: arrivals.append(pb.Sample.FromString(sample.payload.to_bytes())),
        )
        try:
            published = PublishedRun(run, port, pace=pace)
            started = time.perf_counter()
            published.start()
            published.join()
            ended = time.perf_counter()
            assert wait_until(lambda: len(arrivals) >= 400, 10)
        finally:
            subscriber.undeclare()
    assert published.error is None and published.n_published == 400
    assert [sample.step for sample in arrivals] == list(range(400))
    assert ended - started >= 399 / pace - PACE_SLACK
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--record", "x.mcap",
                 "--pace", "1000"]) == 2
    assert capsys.readouterr().err == (
        "flutterscope sim: error: --pace: expected only with --publish (it paces the published "
        "steps); found --pace 1000.0 without --publish\n"
    )


@pytest.mark.parametrize("pace", ["0", "-5", "inf"])
def test_a_bad_pace_is_one_line_before_anything_starts(pace, capsys):
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--publish",
                 "--pace", pace]) == 2
    assert "--pace: expected a finite number > 0 [steps/s]" in capsys.readouterr().err


def test_a_published_sim_whose_session_cannot_open_leaves_an_existing_recording_untouched(
    tmp_path,
):
    path = tmp_path / "sim.mcap"
    path.write_bytes(b"an earlier recording")
    port = free_port()
    # a router already holds the port, so a second router cannot listen on it
    with open_session(role="router", port=port):
        assert main(["sim", "typical-section", "--dynamic-pressure", "0.01", "--steps", "10",
                     "--record", str(path), "--publish", "--zenoh-role", "router",
                     "--zenoh-port", str(port)]) == 2
    assert path.read_bytes() == b"an earlier recording"


def test_a_sim_without_run_id_records_under_a_default_run_id(tmp_path):
    # that two default ids of one second differ is default_run_id's own test
    # (test_wire_publisher); here, that the CLI takes its id from it
    path = tmp_path / "default.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "5",
                 "--record", str(path)]) == 0
    run_id = next(iter(read_recording(path))).run_id
    assert re.fullmatch(r"sim-\d{8}T\d{6}Z-[0-9a-f]{6}", run_id)


def test_a_published_sim_under_a_live_run_id_is_refused_before_recording(tmp_path, capsys):
    path = tmp_path / "refused.mcap"
    with live_run_id("taken") as (_, port):
        assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "5",
                     "--publish", "--record", str(path), "--run-id", "taken",
                     "--zenoh-role", "client", "--zenoh-port", str(port)]) == 2
    assert capsys.readouterr().err == f"flutterscope sim: error: {run_id_in_use('taken')}\n"
    assert not path.exists()


@pytest.mark.parametrize(("name", "said"), [("SIGINT", "interrupted"),
                                           ("SIGTERM", "ended by SIGTERM")])
def test_a_signal_on_a_published_recorded_sim_records_every_published_sample(name, said,
                                                                              tmp_path):
    # Ctrl-C, and the SIGTERM of a batch scheduler or docker stop, which ended the process
    # on the spot with an empty recording (its samples are recorded a chunk at a time)
    number = signal.Signals[name]
    path = tmp_path / "interrupted.mcap"
    # 20000 steps at 2000 steps/s: the interrupt comes inside the first 16384-step chunk
    with published_sim(path, "ctrl-c", 100_000, "--steps", "20000", "--pace", "2000") as (
            _, subscriber, sim):
        received = [pb.Sample.FromString(sample.payload.to_bytes()).step for sample in
                    itertools.islice(arrivals(subscriber, sim, time.monotonic() + 60), 4000)]
        sim.send_signal(number)
        out, err = sim.communicate(timeout=30)
        while (sample := subscriber.try_recv()) is not None:
            received.append(pb.Sample.FromString(sample.payload.to_bytes()).step)
    assert sim.returncode == 128 + number, err
    n_published = len(received)
    assert received == list(range(n_published))
    assert 4000 <= n_published < 16384
    assert err == (f"flutterscope sim: {said} before step {n_published}; recorded "
                   f"{n_published} samples to {path}\n")
    assert finished_summary(path) is not None
    steps = [m.message.step for m in read_recording(path) if m.channel == "sample"]
    assert steps == list(range(n_published))


def test_a_killed_published_recorded_sim_leaves_the_samples_it_published_up_to_a_flush(
        tmp_path):
    # kill -9 (an out-of-memory kill, a node lost): the published samples were recorded a
    # chunk (16384) at a time after they went out, so the file held none of the first 16384
    path = tmp_path / "killed.mcap"
    with published_sim(path, "killed", 100_000, "--steps", "20000", "--pace", "2000") as (
            _, subscriber, sim):
        n_received = sum(1 for _ in itertools.islice(
            arrivals(subscriber, sim, time.monotonic() + 60), 4000))
        sim.kill()
        sim.communicate(timeout=30)
    assert n_received == 4000 and sim.returncode == -signal.SIGKILL
    steps = [m.message.step for m in read_recording(path) if m.channel == "sample"]
    # recorded every 1000 published (the writer's flush_messages) before the next one goes
    # out: the three records before the 4000th are flushed at every 1000 messages, each
    # flush leaving one sample behind (the RunInfo took the first one's place)
    assert len(steps) >= 3000 - 3 and steps == list(range(len(steps)))


def test_a_sim_above_flutter_records_up_to_where_it_diverged_and_says_so(tmp_path, capsys):
    from flutterscope.model.newmark import DIVERGENCE_LIMIT

    path = tmp_path / "above.mcap"
    # typical section: reference flutter 0.0391 Pa, so 0.06 Pa grows until it diverges
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.06", "--steps", "100000",
                 "--record", str(path), "--run-id", "above"]) == 1
    err = capsys.readouterr().err
    (info,) = [m.message for m in read_recording(path) if m.channel == "info"]
    reference = info.reference_flutter_dynamic_pressure
    assert 0 < reference < 0.06  # the premise: the run is above flutter
    match = re.fullmatch(
        r"flutterscope sim: the response diverged at step (\d+) \(a value beyond "
        + re.escape(f"{DIVERGENCE_LIMIT:g}") + r"\): "
        r"the system is unstable at this dynamic pressure \(above its flutter boundary, or "
        r"driven past it by a softening nonlinearity\); run "
        r"at 0.06 Pa, reference flutter " + re.escape(f"{reference:g}")
        + r"\d* Pa \(density sweep at 2 m/s\); recorded steps 0..(\d+) to (.*)\n", err)
    assert match, err
    step = int(match[1])
    assert int(match[2]) == step - 1 and match[3] == str(path)
    samples = [m.message for m in read_recording(path) if m.channel == "sample"]
    assert [s.step for s in samples] == list(range(step))
    largest = max(np.abs(arrays(samples[-10:], field)).max() for field in ("q", "qdot", "force"))
    assert DIVERGENCE_LIMIT / 1e6 < largest <= DIVERGENCE_LIMIT  # up to the divergence
    # the recording is one analyze reads through (values near 1e308 overflowed its fit)
    assert main(["analyze", str(path)]) == 0
    assert "run above:" in capsys.readouterr().out


def test_a_time_step_coarser_than_4_samples_per_period_of_the_fastest_mode_is_refused(
    tmp_path, capsys
):
    model = typical_section()
    eigenvalues = np.linalg.eigvals(aeroelastic_system(
        model.mass, model.damping, model.stiffness,
        rational_fit(model, sweep="density")[0].aerodynamics,
        model.reference_length, model.velocity, 0.02))
    period = 2 * np.pi / np.abs(eigenvalues.imag).max()  # of the fastest mode at 0.02 Pa
    path = tmp_path / "coarse.mcap"
    coarse = f"{1.01 * period / 4:.6g}"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "10",
                 "--record", str(path), "--dt", coarse]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope sim: error: --dt: expected at most {period / 4:.4g} [s] (4 samples per "
        f"period of the fastest mode, whose period is {period:.4g} s at this dynamic "
        f"pressure); found {float(coarse)!r}\n")
    assert not path.exists()
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "10",
                 "--record", str(path), "--dt", f"{0.99 * period / 4:.6g}"]) == 0


def test_sim_help_is_plain_text_stating_units_and_defaults(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["sim", "--help"])
    assert exited.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps by the terminal width
    assert "``" not in text and "flutterscope sim``" not in text  # no reST in the terminal
    for words in (
        "within +-GAP [unit of that coordinate: m or rad], GAP > 0",
        "COEF*q^3 on MODE (index or name) [N/m^3 or N m/rad^3]",
        "a generalized force [N or N m]",
        "impulse: the impulse [N s or N m s]",
        "(default random)",
        "relative to each channel's RMS [-] (default 0: none)",
        "at least 4 samples per period of the fastest mode",
    ):
        assert words in text, words


def test_a_run_id_that_cannot_name_keys_is_a_usage_error_before_any_file(tmp_path, capsys):
    path = tmp_path / "spaced.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "5",
                 "--record", str(path), "--run-id", "a b"]) == 2
    assert capsys.readouterr().err == ("flutterscope sim: error: --run-id: expected letters, "
                                       "digits, '_', '.', '-'; found 'a b'\n")
    assert not path.exists()


def reference_above(caplog, case: str, dynamic_pressure: str, path: Path) -> float:
    """The reference flutter point [Pa] a short ``sim`` above it warns of; no fit warning."""
    with caplog.at_level(logging.WARNING):
        assert main(["sim", case, "--dynamic-pressure", dynamic_pressure, "--steps", "20",
                     "--record", str(path)]) == 0
    (above,) = [r.getMessage() for r in caplog.records if "above the reference" in
                r.getMessage()]
    assert not [r for r in caplog.records if "fit of Q(ik) is off" in r.getMessage()]
    return float(above.split("reference flutter point ")[1].split(" Pa")[0])


def test_a_sim_above_its_reference_flutter_point_or_on_a_poor_fit_says_so(tmp_path, caplog):
    # typical section: reference flutter p-k's on the table (density sweep at the model's
    # velocity), 0.0391 Pa, so 0.042 Pa is above it
    from flutterscope.model.sweep import flutter_analysis

    pk = flutter_analysis(typical_section(), sweep="density", points=41).flutter
    reference = reference_above(caplog, "typical-section", "0.042", tmp_path / "above.mcap")
    assert reference == pytest.approx(pk.dynamic_pressure, rel=1e-3)
    caplog.clear()
    # fixed roots spread over the whole table (k up to 10; weighted, flutter-matched) miss
    # the BAH QHH for k <= 1 by 33 % (roots over the flutter range reach 0.9 %)
    with caplog.at_level(logging.WARNING):
        assert main(["sim", "bah", "--dynamic-pressure", "50000", "--steps", "50",
                     "--lags", "2,4,6,10", "--record", str(tmp_path / "bah.mcap")]) == 0
    (fit,) = [r.getMessage() for r in caplog.records if "fit of Q(ik) is off" in r.getMessage()]
    assert fit.startswith("roger fit of Q(ik) is off by up to ")
    assert "reference flutter point included, follows the fit" in fit
    assert not [r for r in caplog.records if "above the reference" in r.getMessage()]


@pytest.mark.parametrize(("nonlinearity", "outcome"), [
    ([], "its response grows until it diverges"),
    # freeplay: beyond its gap the spring is the linear one, so the growth goes on
    (["--freeplay", "pitch_theta:0.01"], "its response grows until it diverges"),
    (["--cubic", "pitch_theta:-50"], "its response grows until it diverges"),
    (["--cubic", "pitch_theta:50"], "the hardening cubic stiffness (pitch_theta 50) may bound "
     "the growing motion in a limit cycle")], ids=["linear", "freeplay", "softening",
                                                   "hardening"])
def test_a_sim_above_flutter_says_a_hardening_cubic_may_bound_it_and_else_that_it_diverges(
        nonlinearity, outcome, tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        assert main(["sim", "typical-section", "--dynamic-pressure", "0.042", "--steps", "20",
                     *nonlinearity, "--record", str(tmp_path / "above.mcap")]) == 0
    (above,) = [r.getMessage() for r in caplog.records if "above the reference" in
                r.getMessage()]
    assert "(its linear flutter boundary): " + outcome in above
    assert ("diverges" in above) == (outcome.endswith("diverges"))


def test_a_free_free_model_that_diverges_says_its_rigid_body_modes_and_modes_keeps_the_rest(
        tmp_path, capsys):
    # BAH's first two modes have no stiffness (the free-free aircraft's plunge and pitch):
    # read off the model's own K, not off the command's output
    from flutterscope.files.cases import build_case

    model = build_case("bah")
    rigid = [index for index in range(len(model.modes))
             if abs(model.stiffness[index, index]) < 1e-6 * np.abs(np.diag(model.stiffness)).max()]
    assert rigid == [0, 1]
    path = tmp_path / "bah.mcap"
    assert main(["sim", "bah", "--dynamic-pressure", "200000", "--steps", "100000",
                 "--record", str(path), "--run-id", "free"]) == 1
    err = capsys.readouterr().err
    named = ", ".join(f"{index} ({model.modes[index]})" for index in rigid)
    assert f"the model has rigid-body modes {named}" in err
    assert "a rigid-body divergence, not flutter; --modes elastic keeps the elastic modes" in err
    kept = tmp_path / "elastic.mcap"
    assert main(["sim", "bah", "--modes", "elastic", "--dynamic-pressure", "50000", "--steps",
                 "10", "--record", str(kept), "--run-id", "elastic"]) == 0
    (info,) = [m.message for m in read_recording(kept) if m.channel == "info"]
    elastic = [index for index in range(len(model.modes)) if index not in rigid]
    assert info.model_name.endswith(f" [modes {', '.join(map(str, elastic))}]")
    assert len(info.modes) == len(elastic)


def test_sim_bah_reference_flutter_point_is_pk_on_the_table(tmp_path, caplog):
    # the free-free BAH wing: its simulated system (the default fit, flutter-matched in a
    # density sweep at the model's velocity) flutters where p-k does on the Nastran table
    from flutterscope.files.cases import build_case
    from flutterscope.model.sweep import flutter_analysis

    pk = flutter_analysis(build_case("bah"), sweep="density", points=41).flutter
    reference = reference_above(caplog, "bah", "96000", tmp_path / "bah.mcap")
    assert reference == pytest.approx(pk.dynamic_pressure, rel=0.01)


def test_a_published_run_nobody_took_says_so_at_its_end_and_in_its_recording(tmp_path,
                                                                            capsys):
    # a router of its own and no subscriber: every step went out to nobody (counted by the
    # publisher from zenoh's matching status, not guessed)
    path = tmp_path / "alone.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "50",
                 "--publish", "--wait-for-subscriber", "0", "--run-id", "alone", "--record",
                 str(path), "--zenoh-role", "router", "--zenoh-port", str(free_port())]) == 0
    said = "50 of 50 steps were not delivered (no subscriber from step 0 to 49)"
    assert f"sim: {said}\n" in capsys.readouterr().out
    assert main(["info", str(path)]) == 0
    assert f"  published   {said}\n" in capsys.readouterr().out


def test_a_section_that_diverges_first_is_named_a_divergence_by_sim_info_analyze_and_demo(
        tmp_path, capsys):
    # Hodges & Pierce's section at a = 0.2 diverges statically at the quasi-steady
    # q_D = K_theta / (2 pi 2b b (1/2 + a)) = 0.0273 Pa, before it flutters: the RunInfo's
    # reference is that divergence (frequency 0), and nothing compares it with a flutter point
    divergence = 0.24 / (2 * np.pi * 2 * 0.7)
    section = ["typical-section", "--set", "a=0.2", "--set", "e=0.1"]
    path = tmp_path / "divergent.mcap"
    assert main(["sim", *section, "--dynamic-pressure", f"{0.5 * divergence}", "--steps",
                 "1500", "--seed", "1", "--record", str(path)]) == 0
    info = next(iter(read_recording(path))).message
    assert info.reference_flutter_frequency == 0
    assert info.reference_flutter_dynamic_pressure == pytest.approx(divergence, rel=0.02)
    said = capsys.readouterr().out
    assert f"reference static divergence {info.reference_flutter_dynamic_pressure:.6g} Pa" in said
    assert main(["info", str(path)]) == 0
    assert "reference   static divergence at" in capsys.readouterr().out
    assert main(["analyze", str(path)]) == 0
    analysed = capsys.readouterr().out
    assert "exact first instability (from the run's RunInfo): static divergence at" in analysed
    assert "predicted +" not in analysed and "predicted -" not in analysed
    assert main(["demo", "--viewer", "none", "--runs-dir", str(tmp_path), "--case",
                 *section]) == 2
    refused = capsys.readouterr().err.strip().splitlines()[-1]
    assert refused.startswith("flutterscope demo: error: --set: expected a case that flutters "
                              "first; found one that diverges statically at 0.0273")
