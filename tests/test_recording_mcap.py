"""MCAP recordings: schema embedded, typed decode by other readers, truncation tolerance."""

import shutil

import numpy as np
import pytest
from flutterscope.files.recording import (
    RecordingWriter,
    read_recording,
    read_settings,
    summarize_recording,
)
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import make_sample
from flutterscope.wire.keys import run_key

INFO = pb.RunInfo(
    run_id="rec",
    modes=["a", "b"],
    dt=0.01,
    mass=[1, 0, 0, 1],
    damping=[0] * 4,
    stiffness=[1, 0, 0, 4],
    model_name="test",
)


def write_run(path, n_samples, steps=None, **writer_options):
    with RecordingWriter(path, **writer_options) as writer:
        writer.write_message(run_key("rec", "info"), INFO, log_time=10**18)
        for step in steps if steps is not None else range(n_samples):
            sample = make_sample(step, 0.01 * step, [step, -step], [1.0, 2.0], force=[0.5, 0.25])
            writer.write_message(run_key("rec", "sample"), sample, log_time=10**18 + step)


def test_messages_read_back_identical(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, 300)
    messages = list(read_recording(path))
    assert messages[0].message == INFO and messages[0].topic == "flutterscope/run/rec/info"
    assert [m.message.step for m in messages[1:]] == list(range(300))
    assert list(messages[7].message.q) == [6.0, -6.0]


def test_the_standard_mcap_protobuf_decoder_reads_the_embedded_schema(tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    path = tmp_path / "run.mcap"
    write_run(path, 10)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [
            (channel.topic, message) for _, channel, _, message in reader.iter_decoded_messages()
        ]
    # the decoder builds its classes from the file's FileDescriptorSet, not from our module
    assert decoded[0][1].model_name == "test"
    assert [message.step for _, message in decoded[1:]] == list(range(10))


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_rerun_mcap_reader_decodes_typed_fields(tmp_path, compression):
    from rerun.chunk import McapReader

    path = tmp_path / "run.mcap"
    write_run(path, 50, compression=compression)
    steps, forces = [], []
    for chunk in McapReader(path, decoders=["protobuf"]).stream().to_chunks():
        if chunk.entity_path != "/flutterscope/run/rec/sample":
            continue
        column = chunk.to_record_batch().column("flutterscope.Sample:message").to_pylist()
        for row in column:
            steps.append(row[0]["step"])
            forces.append(row[0]["force"])
    assert steps == list(range(50))
    assert forces[3] == [0.5, 0.25]


def test_a_file_cut_anywhere_returns_every_message_before_the_last_flush(tmp_path):
    path = tmp_path / "run.mcap"
    write_run(path, 1000, flush_messages=100)
    data = path.read_bytes()
    complete = len(list(read_recording(path)))
    assert complete == 1001
    previous = 0
    for fraction in np.linspace(0.05, 0.999, 25):
        cut = tmp_path / "cut.mcap"
        cut.write_bytes(data[: int(fraction * len(data))])
        messages = list(read_recording(cut))
        steps = [m.message.step for m in messages if m.channel == "sample"]
        assert steps == list(range(len(steps)))  # a prefix, nothing out of order
        assert len(messages) >= previous  # more file, never fewer messages
        previous = len(messages)
    assert previous >= complete - 100


def test_a_writer_that_never_closed_loses_at_most_the_last_flush_interval(tmp_path):
    path = tmp_path / "open.mcap"
    writer = RecordingWriter(path, flush_messages=100)
    writer.write_message(run_key("rec", "info"), INFO)
    for step in range(1234):
        writer.write_message(run_key("rec", "sample"), make_sample(step, 0.0, [0.0, 0.0]))
    crashed = tmp_path / "crashed.mcap"
    shutil.copy(path, crashed)  # what a kill -9 leaves behind: the flushed bytes
    writer.close()
    assert len(list(read_recording(crashed))) == 1200  # 1235 written, 12 flushes of 100


class SetClock:
    """A wall clock [ns since the epoch] the test sets, as an operator or NTP sets one."""

    def __init__(self, now: int):
        self.now = now

    def __call__(self) -> int:
        return self.now


#: A wall-clock reading the tests start from [ns since the epoch].
START = 1_700_000_000 * 10**9


def test_time_based_flush_hands_idle_messages_to_the_file(tmp_path):
    path = tmp_path / "idle.mcap"
    clock = SetClock(START)
    writer = RecordingWriter(path, flush_messages=10**6, flush_seconds=0.01, clock=clock)
    writer.write_message(run_key("rec", "info"), INFO)
    clock.now = START + 5 * 10**6  # 5 ms: younger than flush_seconds
    writer.flush_if_due()
    assert list(read_recording(path)) == []
    clock.now = START + 20 * 10**6
    writer.flush_if_due()
    assert len(list(read_recording(path))) == 1
    writer.close()


def test_a_writer_never_idle_still_flushes_by_time_on_its_writes(tmp_path):
    # a slow source (a solver's step every few seconds) whose caller never calls
    # flush_if_due: the write itself hands what is older than flush_seconds to the file
    path = tmp_path / "busy.mcap"
    clock = SetClock(START)
    writer = RecordingWriter(path, flush_messages=10**6, flush_seconds=0.01, clock=clock)
    writer.write_message(run_key("rec", "info"), INFO)
    assert len(list(read_recording(path))) == 0
    clock.now = START + 20 * 10**6
    writer.write_message(run_key("rec", "sample"), make_sample(0, 0.0, [0.0, 0.0]))
    assert len(list(read_recording(path))) == 2
    writer.close()


@pytest.mark.parametrize("due_on", ["flush_if_due", "write"])
def test_a_wall_clock_set_back_flushes_what_was_written_before(tmp_path, due_on):
    # the age of what is unflushed is unknown once the clock went back past its first
    # write: the writer flushes then rather than keep it until the clock catches up
    path = tmp_path / "set-back.mcap"
    clock = SetClock(START)
    writer = RecordingWriter(path, flush_messages=10**6, flush_seconds=60.0, clock=clock)
    writer.write_message(run_key("rec", "info"), INFO)
    clock.now = START + 59 * 10**9  # younger than flush_seconds: not due
    writer.write_message(run_key("rec", "sample"), make_sample(0, 0.0, [0.0, 0.0]))
    clock.now = START + 30 * 10**9  # set back, but not past the first unflushed write
    writer.flush_if_due()
    assert list(read_recording(path)) == []
    clock.now = START - 10**9  # set back 1 s past it
    if due_on == "write":
        writer.write_message(run_key("rec", "sample"), make_sample(1, 0.01, [0.0, 0.0]))
    else:
        writer.flush_if_due()
    on_disk = [m.message.step if m.channel == "sample" else m.channel
               for m in read_recording(path)]
    assert on_disk == (["info", 0, 1] if due_on == "write" else ["info", 0])
    writer.close()


def test_summary_reports_counts_duration_and_gaps(tmp_path):
    path = tmp_path / "gaps.mcap"
    write_run(path, 0, steps=[0, 1, 2, 5, 6, 10])
    (summary,) = summarize_recording(path)
    assert summary.run_id == "rec" and summary.n_modes == 2 and summary.model_name == "test"
    assert summary.counts == {"info": 1, "sample": 6}
    assert summary.gaps == ((2, 5), (6, 10))
    assert summary.n_missing == 5
    assert summary.duration == pytest.approx(0.1)


def test_bad_writer_options_are_refused(tmp_path):
    with pytest.raises(ValueError, match="compression: expected one of"):
        RecordingWriter(tmp_path / "x.mcap", compression="lz5")


def test_rerun_recovers_the_typed_samples_of_a_crashed_recording(tmp_path):
    from rerun.chunk import McapReader

    path = tmp_path / "open.mcap"
    writer = RecordingWriter(path, flush_messages=100)
    writer.write_message(run_key("rec", "info"), INFO)
    for step in range(450):
        writer.write_message(run_key("rec", "sample"), make_sample(step, 0.0, [step, 0.0]))
    crashed = tmp_path / "crashed.mcap"
    shutil.copy(path, crashed)  # no summary, no footer: what a kill -9 leaves
    writer.close()
    steps = []
    for chunk in McapReader(crashed, decoders=["protobuf"], recover=True).stream().to_chunks():
        if chunk.entity_path == "/flutterscope/run/rec/sample":
            column = chunk.to_record_batch().column("flutterscope.Sample:message").to_pylist()
            steps += [row[0]["step"] for row in column]
    assert steps == list(range(399))  # 4 flushes of 100 messages, the first with the info


SETTINGS = pb.TrackerSettings(model="rational", fixed_lags=[0.05, 0.5], predict_every=300,
                              estimate_every=150, tolerance=0.02, window=4)


def test_settings_are_found_wherever_they_are_in_the_file_complete_or_crashed(tmp_path):
    path = tmp_path / "late.mcap"
    writer = RecordingWriter(path, flush_messages=100)
    writer.write_message(run_key("rec", "info"), INFO)
    for step in range(150):  # the settings come after a flushed chunk of run messages
        writer.write_message(run_key("rec", "sample"), make_sample(step, 0.0, [0.0, 0.0]))
    writer.write_settings(SETTINGS)
    unflushed = tmp_path / "unflushed.mcap"
    shutil.copy(path, unflushed)  # a kill -9 now: the settings' chunk was never flushed
    for step in range(150, 450):
        writer.write_message(run_key("rec", "sample"), make_sample(step, 0.0, [0.0, 0.0]))
    crashed = tmp_path / "crashed.mcap"
    shutil.copy(path, crashed)  # no summary: read linearly up to the last flush (400)
    writer.close()
    assert read_settings(path) == SETTINGS  # through the summary's chunk index
    assert read_settings(crashed) == SETTINGS
    assert read_settings(unflushed) is None
    # the run messages around them read as before, the settings passed over
    messages = list(read_recording(path))
    assert [m.channel for m in messages] == ["info"] + ["sample"] * 450
    assert [m.message.step for m in messages[1:]] == list(range(450))


def test_a_recording_without_settings_has_none_complete_or_crashed(tmp_path):
    path = tmp_path / "plain.mcap"
    write_run(path, 500, flush_messages=100)
    crashed = tmp_path / "crashed.mcap"
    crashed.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert read_settings(path) is None and read_settings(crashed) is None


def test_recorded_run_ids_are_the_runs_with_a_run_info_in_order_of_appearance(tmp_path):
    from flutterscope.online.analysis import recorded_run_ids

    path = tmp_path / "runs.mcap"
    with RecordingWriter(path) as writer:
        for run_id in ("second", "first"):
            info = pb.RunInfo(run_id=run_id, modes=["a"], dt=0.5, mass=[1.0], damping=[0.0],
                              stiffness=[1.0])
            writer.write_message(run_key(run_id, "info"), info)
            writer.write_message(run_key(run_id, "sample"), make_sample(0, 0.0, [0.0]))
        # a run whose RunInfo was never recorded is not one to analyse or replay
        writer.write_message(run_key("orphan", "sample"), make_sample(0, 0.0, [0.0]))
        writer.write_message(run_key("first", "info"), info)  # repeated: listed once
    assert recorded_run_ids(read_recording(path)) == ["second", "first"]


@pytest.mark.parametrize(("options", "message"), [
    ({"flush_messages": 0}, "flush_messages: expected an integer >= 1; found 0"),
    ({"flush_seconds": float("inf")}, r"flush_seconds: expected a finite number > 0 \[s\]"),
])
def test_the_writer_refuses_a_flush_schedule_that_never_flushes(tmp_path, options, message):
    # the same check as record's --flush-messages / --flush-seconds, in the writer's names
    with pytest.raises(ValueError, match=message):
        RecordingWriter(tmp_path / "never.mcap", **options)
    assert not (tmp_path / "never.mcap").exists()
