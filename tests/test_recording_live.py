"""Acceptance over real processes: a published 100k-step run arrives complete and in order
at a subscriber in another process and in the recording; kill -9 of the recorder; replay."""

import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.files.modelfile import save_model
from flutterscope.files.recording import read_recording
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.section import typical_section
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import make_sample
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port, open_session

from tests.service_runs import wait_until

FLUTTERSCOPE = str(Path(sys.executable).parent / "flutterscope")


def four_mode_model(path):
    """Two uncoupled typical sections side by side: 4 modes, block-diagonal everything."""
    first, second = typical_section(), typical_section(sigma=0.3, omega_theta=1.5)

    values = np.zeros((len(first.gaf.reduced_frequencies), 4, 4), dtype=complex)
    values[:, :2, :2], values[:, 2:, 2:] = first.gaf.values, second.gaf.values
    matrices = {}
    for name in ("mass", "damping", "stiffness"):
        matrix = np.zeros((4, 4))
        matrix[:2, :2], matrix[2:, 2:] = getattr(first, name), getattr(second, name)
        matrices[name] = matrix
    model = AeroelasticModel(
        name="two typical sections",
        modes=("h1", "theta1", "h2", "theta2"),
        reference_length=first.reference_length,
        velocity=first.velocity,
        density=first.density,
        gaf=GafTable(first.gaf.reduced_frequencies, values),
        **matrices,
    )
    save_model(model, path)
    return path


class Recorder:
    """`flutterscope record` in a subprocess, started and ready."""

    def __init__(self, port, output, *extra):
        self.output = output
        self.process = subprocess.Popen(
            [
                FLUTTERSCOPE,
                "record",
                "-o",
                str(output),
                "--zenoh-role",
                "client",
                "--zenoh-port",
                str(port),
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.process.stderr.readline()
        assert "recording to" in line, line + self.process.stderr.read()

    def stop(self):
        self.process.send_signal(signal.SIGTERM)
        out, err = self.process.communicate(timeout=30)
        assert self.process.returncode == 0, err
        return out


@pytest.fixture
def router():
    port = free_port()
    with open_session(role="router", port=port) as session:
        yield session, port


def samples_of(path, run_id):
    return [m for m in read_recording(path) if m.channel == "sample" and m.run_id == run_id]


def wait_for_recorded(path, n_messages, timeout=120.0):
    """Until the recording at ``path`` holds ``n_messages`` flushed messages (the recorder
    flushes every 1000 messages or 1 s); counted in messages, the timeout only bounds a
    failure."""
    def recorded():
        return path.exists() and sum(1 for _ in read_recording(path)) >= n_messages

    assert wait_until(recorded, timeout, poll=0.2), \
        f"{path} never held {n_messages} messages"


def test_published_100k_steps_arrive_complete_in_order_and_in_the_recording(router, tmp_path):
    session, port = router
    model = four_mode_model(tmp_path / "four.json")
    recorder = Recorder(port, tmp_path / "recorded.mcap")
    subscriber = session.declare_subscriber(
        run_key("accept", "sample"), zenoh.handlers.FifoChannel(200_000)
    )
    try:
        sim = subprocess.Popen(
            [
                FLUTTERSCOPE,
                "sim",
                str(model),
                "--dynamic-pressure",
                "0.02",
                "--steps",
                "100000",
                "--publish",
                "--run-id",
                "accept",
                "--record",
                str(tmp_path / "direct.mcap"),
                "--zenoh-role",
                "client",
                "--zenoh-port",
                str(port),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        steps = np.empty(100_000, dtype=np.int64)
        deadline = time.monotonic() + 120
        for index in range(100_000):
            while (received := subscriber.try_recv()) is None:
                assert time.monotonic() < deadline, "timed out waiting for samples"
                time.sleep(0.0005)
            steps[index] = pb.Sample.FromString(received.payload.to_bytes()).step
        out, err = sim.communicate(timeout=60)
        assert sim.returncode == 0, err
    finally:
        subscriber.undeclare()
    np.testing.assert_array_equal(steps, np.arange(100_000))
    wait_for_recorded(tmp_path / "recorded.mcap", 100_001)
    summary = recorder.stop()
    assert "recorded 100001 messages of 1 run(s)" in summary
    recorded = samples_of(tmp_path / "recorded.mcap", "accept")
    direct = samples_of(tmp_path / "direct.mcap", "accept")
    assert [m.message.step for m in recorded] == list(range(100_000))
    # what arrived over zenoh is byte for byte what the simulation wrote directly
    assert [m.data for m in recorded] == [m.data for m in direct]


def publish_slowly(port, run_id, steps):
    info = pb.RunInfo(
        run_id=run_id, modes=["a"], dt=0.01, mass=[1.0], damping=[0.0], stiffness=[1.0]
    )
    return RunPublisher(info, role="client", port=port, wait_for_subscriber=10), [
        make_sample(step, 0.01 * step, [float(step)]) for step in steps
    ]


def test_kill_9_of_the_recorder_loses_at_most_the_last_flush_interval(router, tmp_path):
    _, port = router
    recorder = Recorder(
        port, tmp_path / "killed.mcap", "--flush-messages", "1000", "--flush-seconds", "1"
    )
    run, samples = publish_slowly(port, "killed", range(3200))
    with run:
        for sample in samples[:2500]:
            run.publish(sample)
        wait_for_recorded(tmp_path / "killed.mcap", 2501)  # all of the above is on disk
        for sample in samples[2500:]:
            run.publish(sample)
        os.kill(recorder.process.pid, signal.SIGKILL)
        recorder.process.wait(timeout=10)
    steps = [m.message.step for m in samples_of(tmp_path / "killed.mcap", "killed")]
    assert steps == list(range(len(steps)))  # a complete prefix
    assert len(steps) >= 2500


def test_replay_recorded_again_gives_the_same_samples(router, tmp_path):
    _, port = router
    original = tmp_path / "original.mcap"
    subprocess.run(
        [
            FLUTTERSCOPE,
            "sim",
            "typical-section",
            "--dynamic-pressure",
            "0.02",
            "--steps",
            "3000",
            "--record",
            str(original),
            "--run-id",
            "orig",
            "--noise",
            "0.01",
        ],
        check=True,
        capture_output=True,
    )
    recorder = Recorder(port, tmp_path / "again.mcap")
    result = subprocess.run(
        [
            FLUTTERSCOPE,
            "replay",
            str(original),
            "--fast",
            "--run-id",
            "again",
            "--zenoh-role",
            "client",
            "--zenoh-port",
            str(port),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    assert "replayed run again: 3000 samples" in result.stdout
    wait_for_recorded(tmp_path / "again.mcap", 3001)
    recorder.stop()
    replayed = samples_of(tmp_path / "again.mcap", "again")
    assert [m.data for m in replayed] == [m.data for m in samples_of(original, "orig")]
    (info,) = [m.message for m in read_recording(tmp_path / "again.mcap") if m.channel == "info"]
    assert info.run_id == "again"


def test_replay_keeps_the_recorded_pacing_scaled_by_speed(router, tmp_path):
    _, port = router
    original = tmp_path / "paced.mcap"
    subprocess.run(  # 201 samples at dt = 0.01 s: 2 s of simulated time
        [
            FLUTTERSCOPE,
            "sim",
            "typical-section",
            "--dynamic-pressure",
            "0.02",
            "--dt",
            "0.01",
            "--steps",
            "201",
            "--record",
            str(original),
        ],
        check=True,
        capture_output=True,
    )
    with open_session(role="client", port=port) as session:
        subscriber = session.declare_subscriber(
            "flutterscope/run/*/sample", zenoh.handlers.FifoChannel(1000)
        )
        replay = subprocess.Popen(
            [FLUTTERSCOPE, "replay", str(original), "--speed", "4"]
            + ["--zenoh-role", "client", "--zenoh-port", str(port)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        arrivals = []
        deadline = time.monotonic() + 30
        while len(arrivals) < 201 and time.monotonic() < deadline:
            if subscriber.try_recv() is not None:
                arrivals.append(time.monotonic())
            else:
                time.sleep(0.0005)
        replay.communicate(timeout=30)
        subscriber.undeclare()
    assert len(arrivals) == 201
    # 2 s of recorded time at speed 4: sample n is due n / 400 s after sample 0, and none
    # arrives before it is due (load only delays; 50 ms for sample 0's own delay), sample by
    # sample; a replay that catches up after a delay stays clear of speed 2 (1 s) in all.
    since_first = np.array(arrivals) - arrivals[0]
    early = since_first - np.arange(201) / 400 < -0.05
    assert not early.any(), f"samples {np.flatnonzero(early)[:5]} arrived before they were due"
    assert since_first[-1] < 1.0


def test_the_recorder_rejects_bad_input_with_counted_reasons_and_keeps_the_rest(router, tmp_path):
    session, port = router
    recorder = Recorder(port, tmp_path / "bad.mcap")
    info = pb.RunInfo(run_id="bad", modes=["a", "b"], dt=0.1, mass=[1, 0, 0, 1],
                      damping=[0] * 4, stiffness=[1, 0, 0, 1])
    nan_sample = make_sample(2, 0.2, [0.0, 0.0])
    nan_sample.q[1] = float("nan")
    puts = [
        (run_key("bad", "info"), info.SerializeToString()),
        (run_key("bad", "sample"), make_sample(0, 0.0, [1.0, 2.0]).SerializeToString()),
        (run_key("bad", "sample"), b"\xff\xfe\xfd"),
        (run_key("bad", "sample"), make_sample(0, 0.0, [1.0, 2.0]).SerializeToString()),
        (run_key("bad", "sample"), nan_sample.SerializeToString()),
        (run_key("bad", "sample"), make_sample(3, 0.3, [1.0]).SerializeToString()),
        (run_key("ghost", "sample"), make_sample(1, 0.1, [1.0, 2.0]).SerializeToString()),
        (run_key("bad", "sample"), make_sample(1, 0.1, [3.0, 4.0]).SerializeToString()),
    ]
    for key, payload in puts:
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    # the last put is the third accepted message: once it is on disk, every put before it
    # (one session, one link, in order) has been taken, accepted or rejected
    wait_for_recorded(tmp_path / "bad.mcap", 3)
    summary = recorder.stop()
    assert "recorded 3 messages of 1 run(s)" in summary
    for reason in ("malformed 1", "not_finite 1", "step_not_increasing 1", "unknown_run 1",
                   "wrong_length 1"):
        assert reason in summary
    assert [m.message.step for m in samples_of(tmp_path / "bad.mcap", "bad")] == [0, 1]


def test_a_replay_looks_live_and_the_same_id_can_be_replayed_again(router, tmp_path):
    session, port = router
    original = tmp_path / "short.mcap"
    subprocess.run(  # 101 samples at dt = 0.01 s: 1 s of simulated time
        [FLUTTERSCOPE, "sim", "typical-section", "--dynamic-pressure", "0.02", "--dt", "0.01",
         "--steps", "101", "--record", str(original), "--run-id", "again"],
        check=True, capture_output=True,
    )
    recorder = Recorder(port, tmp_path / "twice.mcap")
    for _ in range(2):
        replay = subprocess.Popen(
            [FLUTTERSCOPE, "replay", str(original), "--zenoh-role", "client",
             "--zenoh-port", str(port)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 20
        tokens = []
        while not tokens and time.monotonic() < deadline:
            tokens = list(session.liveliness().get("flutterscope/alive/run/*", timeout=1))
        replies = list(session.get(run_key("again", "info"), timeout=5))
        replay.communicate(timeout=30)
        assert [str(token.ok.key_expr) for token in tokens] == ["flutterscope/alive/run/again"]
        assert pb.RunInfo.FromString(replies[0].ok.payload.to_bytes()).run_id == "again"
        # the run's token has left the router, whose DELETE reaches the recorder before
        # anything of the next replay (one link, in order): the recorder forgets the run
        assert wait_until(lambda: not list(session.liveliness().get(
            "flutterscope/alive/run/*", timeout=1)), 30, poll=0.05)
    out = recorder.stop()
    assert "recorded 204 messages" in out  # two runs of info + 101 samples
    steps = [m.message.step for m in samples_of(tmp_path / "twice.mcap", "again")]
    assert steps == list(range(101)) * 2


def test_a_replay_reports_its_progress_message_by_message_to_the_end(router, tmp_path):
    from flutterscope.adapters.replay import replay
    from flutterscope.files.recording import RecordingWriter

    session, _ = router
    path = tmp_path / "short.mcap"
    info = pb.RunInfo(run_id="progress", modes=["a"], dt=0.01, mass=[1.0], damping=[0.0],
                      stiffness=[4.0], dynamic_pressure=1.0, velocity=1.0, density=2.0,
                      reference_length=1.0)
    with RecordingWriter(path) as writer:
        writer.write_message(run_key("progress", "info"), info)
        for step in range(40):
            writer.write_message(run_key("progress", "sample"), make_sample(
                step, 0.01 * step, np.array([0.1 * step]), np.array([0.1]),
                np.array([0.0]), np.array([0.0])))
    calls = []
    result = replay(path, session, speed=None, wait_for_subscriber=0,
                    on_progress=lambda done, total: calls.append((done, total)))
    assert result.n_samples == {"progress": 40}
    assert calls == [(done, 41) for done in range(1, 42)]  # the info, then every sample


def test_a_replay_of_two_runs_under_one_id_replays_the_first_as_analyze_reads_it(
        router, tmp_path, caplog):
    # the second run's samples went out under the first's publisher, its steps starting
    # again at 0: every one of them refused by the service (step_not_increasing)
    from flutterscope.adapters.replay import replay
    from flutterscope.files.recording import RecordingWriter

    session, _ = router
    path = tmp_path / "again.mcap"
    with RecordingWriter(path) as writer:
        for dt in (0.01, 0.02):
            info = pb.RunInfo(run_id="same", modes=["a"], dt=dt, mass=[1.0], damping=[0.0],
                              stiffness=[4.0])
            writer.write_message(run_key("same", "info"), info)
            for step in range(30):
                writer.write_message(run_key("same", "sample"),
                                     make_sample(step, dt * step, np.array([0.1 * step])))
                if step == 10:  # the same RunInfo again (a late joiner's answer): one run
                    writer.write_message(run_key("same", "info"), info)
    with caplog.at_level(logging.WARNING, logger="flutterscope.adapters.replay"):
        result = replay(path, session, speed=None, wait_for_subscriber=0)
    assert result.n_samples == {"same": 30}
    assert [r.getMessage() for r in caplog.records if r.name == "flutterscope.adapters.replay"
            ] == [f"{path}: run 'same': another RunInfo after 30 samples (a new run under the "
                  "same id): replaying the first run only"]
