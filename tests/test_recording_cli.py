"""`flutterscope info` and the usage errors of `replay`."""

import re
import time

import pytest
from flutterscope.cli import main
from flutterscope.files.recording import RecordingWriter, read_recording, summarize_recording
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import make_sample
from flutterscope.wire.keys import run_key
from flutterscope.wire.session import free_port


def write_runs(path, steps_by_run, flush_messages=1000, settings=None, compression="zstd"):
    """Runs of one mode; with ``settings``, the service's TrackerSettings after them."""
    with RecordingWriter(path, flush_messages=flush_messages,
                         compression=compression) as writer:
        for run_id, steps in steps_by_run.items():
            info = pb.RunInfo(run_id=run_id, modes=["a"], dt=0.5, mass=[1.0], damping=[0.0],
                              stiffness=[1.0], model_name=f"model of {run_id}", source="test")
            writer.write_message(run_key(run_id, "info"), info)
            for step in steps:
                sample = make_sample(step, 0.5 * step, [0.0])
                writer.write_message(run_key(run_id, "sample"), sample)
        if settings is not None:
            writer.write_settings(settings)


def test_info_lists_runs_counts_duration_and_gaps(tmp_path, capsys):
    path = tmp_path / "two.mcap"
    write_runs(path, {"first": [0, 1, 2, 7, 8], "second": range(10)})
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 run(s)" in out
    assert "model of first" in out and "model of second" in out
    assert "sample      5 message(s)" in out and "sample      10 message(s)" in out
    assert "gaps        1 (4 missing step(s)): 2->7" in out
    assert "0 .. 9, 4.5 s simulated" in out
    assert "settings" not in out  # `record` or `sim` wrote it: no service settings


def test_info_json_gives_what_the_text_says_for_a_script(tmp_path, capsys):
    import json

    path = tmp_path / "two.mcap"
    settings = pb.TrackerSettings(model="mimo", predict_every=250, estimate_every=125,
                                  tolerance=0.02, window=3)
    started = time.monotonic()
    write_runs(path, {"first": [0, 1, 2, 7, 8], "second": range(10)}, settings=settings)
    writing = time.monotonic() - started
    assert main(["info", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["complete"], summary["messages"]) == (True, 2 + 15 + 1)
    assert summary["settings"]["model"] == "mimo" and summary["settings"]["window"] == 3
    first, second = summary["runs"]
    # the span of the log times the writer stamped: within the time the writing took
    assert 0 <= first["log_seconds"] <= writing + 1e-3
    assert first == {
        "run_id": "first", "repeat": 0, "model": "model of first", "source": "test", "modes": 1,
        "dt": 0.5, "dynamic_pressure": 0.0,
        "reference": {"dynamic_pressure": None, "kind": None, "velocity": 0.0, "current": []},
        "stops": [],
        "messages": {"info": 1, "sample": 5}, "log_seconds": first["log_seconds"],
        "first_step": 0, "last_step": 8, "simulated_seconds": 4.0, "gaps": [[2, 7]],
        "missing_steps": 4, "undelivered": None}
    assert (second["last_step"], second["gaps"], second["simulated_seconds"]) == (9, [], 4.5)
    # a truncated file: what was recovered, and that it is not complete
    write_runs(path, {"cut": range(2000)}, flush_messages=500)
    path.write_bytes(path.read_bytes()[: int(0.8 * path.stat().st_size)])
    assert main(["info", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["complete"] is False and summary["settings"] is None
    (cut,) = summary["runs"]
    assert summary["messages"] == cut["messages"]["sample"] + 1  # and the RunInfo
    assert cut["last_step"] == cut["messages"]["sample"] - 1 and cut["gaps"] == []


def test_info_tells_apart_two_runs_under_one_id_as_analyze_does(tmp_path, capsys):
    # a run started again with the same id (a tail map's run_id) and another RunInfo: two
    # runs, not one whose steps jump back (it said 'gaps 1 (0 missing step(s)): 4->0');
    # the same RunInfo again (a late joiner's query answered) is the same run
    import json

    path = tmp_path / "again.mcap"
    with RecordingWriter(path) as writer:
        for dt in (0.5, 0.25):
            info = pb.RunInfo(run_id="same", modes=["a"], dt=dt, mass=[1.0], damping=[0.0],
                              stiffness=[1.0], model_name=f"dt {dt}", source="test")
            writer.write_message(run_key("same", "info"), info)
            for step in range(5):
                writer.write_message(run_key("same", "sample"), make_sample(step, dt * step, [0.0]))
                if step == 2:
                    writer.write_message(run_key("same", "info"), info)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{path}: 2 run(s)\nrun same\n  model       dt 0.5\n")
    assert ("run same (again, its RunInfo number 2: a new run under the same id; analyze "
            "reads the first)\n  model       dt 0.25\n") in out
    assert out.count("gaps        0 (0 missing step(s))") == 2
    assert main(["info", str(path), "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [(run["repeat"], run["dt"], run["messages"], run["last_step"]) for run in runs] == [
        (0, 0.5, {"info": 2, "sample": 5}, 4), (1, 0.25, {"info": 2, "sample": 5}, 4)]


def test_info_says_the_undelivered_steps_of_the_publishers_run_alone(tmp_path, capsys):
    # a publisher's own recording (sim --record) holds every step and, in its metadata, the
    # line of the steps that reached nobody: said under that run only
    import json

    path = tmp_path / "published.mcap"
    said = "2 of 5 steps were not delivered (no subscriber from step 1 to 2)"
    with RecordingWriter(path) as writer:
        for run_id, n_steps in (("other", 3), ("own", 5)):
            writer.write_message(run_key(run_id, "info"), pb.RunInfo(
                run_id=run_id, modes=["a"], dt=0.5, mass=[1.0], damping=[0.0], stiffness=[1.0]))
            for step in range(n_steps):
                writer.write_message(run_key(run_id, "sample"), make_sample(step, 0.5 * step,
                                                                            [0.0]))
        writer.write_metadata("flutterscope/undelivered",
                              {"run_id": "own", "text": said, "steps": "1-2"})
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.count("  published   ") == 1
    assert f"run own\n  published   {said}\n" in out
    assert main(["info", str(path), "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [(run["run_id"], run["undelivered"]) for run in runs] == [("other", None),
                                                                      ("own", said)]


def test_info_shows_the_service_settings_as_the_watch_options_that_give_them(tmp_path, capsys):
    path = tmp_path / "watched.mcap"
    settings = pb.TrackerSettings(model="rational", predict_every=250, estimate_every=125,
                                  tolerance=0.02, window=3)  # no fixed lag roots: estimated
    write_runs(path, {"watched": range(5)}, settings=settings)
    assert main(["info", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:3] == [
        f"{path}: 1 run(s)",
        "service settings (watch --record): --model rational --fixed-lags estimated "
        "--predict-every 250 --estimate-every 125 --tolerance 0.02 --window 3 --prefilter 0 "
        "--no-instruments --window-fraction 0 --predict-growth 0 --sweep density "
        "--grid-max-ratio 4 --drift-terms 0",
        # fields 9 to 13 unset: the count-only window, every --predict-every samples, the
        # density sweep, the grid to 4 x the run's dynamic pressure, no drift terms
        "run watched",
    ]


def test_info_reads_a_truncated_recording_up_to_its_last_flush(tmp_path, capsys):
    path = tmp_path / "whole.mcap"
    write_runs(path, {"cut": range(2000)}, flush_messages=500)
    truncated = tmp_path / "truncated.mcap"
    data = path.read_bytes()
    truncated.write_bytes(data[: int(0.8 * len(data))])
    assert main(["info", str(truncated)]) == 0
    out = capsys.readouterr().out
    assert "gaps        0" in out
    n_samples = int(re.search(r"sample +(\d+) message", out).group(1))
    # whole flushes of 500 messages (the first holds the RunInfo too), most of the file
    assert (n_samples + 1) % 500 == 0 and n_samples >= 999
    # said first, with what was recovered (the RunInfo and the samples)
    assert out.splitlines()[0] == (
        f"{truncated}: truncated: no summary or footer (its writer was killed, crashed or is "
        f"still writing); {n_samples + 1} message(s) recovered, up to its last flush")
    # the whole file says none of it
    assert main(["info", str(path)]) == 0
    assert "truncated:" not in capsys.readouterr().out.replace(str(tmp_path), "")


def test_analyze_of_a_truncated_recording_says_so_as_info_does(tmp_path, capsys):
    # a crashed run's, or one still being written: its samples end early, and the answer
    # is the one of the samples up to the last flush
    path = tmp_path / "whole.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.02", "--steps", "3000",
                 "--record", str(path)]) == 0
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(path.read_bytes()[: int(0.8 * path.stat().st_size)])
    capsys.readouterr()
    for recording, said in ((path, False), (truncated, True)):
        assert main(["analyze", str(recording), "--json"]) == 0
        err = capsys.readouterr().err.splitlines()
        line = (f"analyze: {recording}: truncated: no summary or footer (its writer was "
                "killed, crashed or is still writing); analysed up to its last flush")
        assert (line in err) is said, err


def test_replay_usage_errors_are_one_line(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err
    path = tmp_path / "two.mcap"
    write_runs(path, {"a": [0], "b": [0]})
    assert main(["replay", str(path), "--fast", "--run-id", "x", "--zenoh-role", "router",
                 "--zenoh-port", str(free_port())]) == 2
    assert capsys.readouterr().err.endswith(  # the option, not the library's field
        f"flutterscope replay: error: --run-id: expected a recording of one run to rename; "
        f"{path} holds 2: ['a', 'b']\n")


def test_info_into_a_closed_pipe_stops_quietly(tmp_path):
    # `flutterscope info FILE | head`: the reader has gone when info writes; no traceback.
    import subprocess
    import sys

    path = tmp_path / "closed.mcap"
    write_runs(path, {"piped": range(5)})
    command = "import sys; from flutterscope.cli import main; sys.exit(main(sys.argv[1:]))"
    process = subprocess.Popen([sys.executable, "-c", command, "info", str(path)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()  # before the interpreter has even started
    _, error = process.communicate(timeout=60)
    assert b"Traceback" not in error and b"BrokenPipe" not in error
    assert process.returncode == 141


def test_a_record_whose_session_cannot_open_leaves_an_existing_file_untouched(tmp_path):
    from flutterscope.wire.session import open_session

    path = tmp_path / "runs.mcap"
    write_runs(path, {"kept": range(20)})
    before = path.read_bytes()
    port = free_port()
    # a router already holds the port, so a second router cannot listen on it
    with open_session(role="router", port=port):
        assert main(["record", "-o", str(path), "--zenoh-role", "router",
                     "--zenoh-port", str(port)]) == 2
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    ("options", "message"),
    [(["--key", "foo/**"], "--key: expected flutterscope/run/<run id or *>/<channel or "
                           "*>; found 'foo/**'"),
     (["--key", "flutterscope/run/*/samples"],
      "--key 'flutterscope/run/*/samples': expected a channel of * or one of info, sample, "
      "estimate, prediction, control; found 'samples'"),
     (["--duration", "-1"], "--duration: expected a number > 0 [s]; found -1.0"),
     (["--duration", "0"], "--duration: expected a number > 0 [s]; found 0.0"),
     (["--flush-messages", "0"], "--flush-messages: expected an integer >= 1; found 0"),
     (["--flush-seconds", "-1"], "--flush-seconds: expected a finite number > 0 [s]; found -1.0"),
     (["--flush-seconds", "nan"], "--flush-seconds: expected a finite number > 0 [s]; found nan"),
     (["--flush-seconds", "inf"], "--flush-seconds: expected a finite number > 0 [s]; found inf")],
    ids=["not-a-run-key", "no-such-channel", "negative-duration", "zero-duration",
         "zero-flush-messages", "negative-flush-seconds", "nan-flush-seconds",
         "infinite-flush-seconds"],
)
def test_a_record_with_a_bad_option_is_a_usage_error_before_any_session_or_file(
    options, message, tmp_path, capsys
):
    output = tmp_path / "r.mcap"
    # port 0 would be refused too: these are checked first, before any session
    assert main(["record", "-o", str(output), *options, "--zenoh-port", "0"]) == 2
    assert capsys.readouterr().err == f"flutterscope record: error: {message}\n"
    assert not output.exists()


@pytest.mark.parametrize("command", ["info", "analyze", "replay"])
@pytest.mark.parametrize("content", [b"", b"not a recording at all\n"], ids=["empty", "text"])
def test_a_file_that_is_not_mcap_is_a_usage_error_saying_so(command, content, tmp_path,
                                                             capsys):
    path = tmp_path / "notes.mcap"
    path.write_bytes(content)
    if content:
        expected = (f"{path} is not an MCAP file: expected the MCAP magic "
                    f"b'\\x89MCAP0\\r\\n' at its start; it begins with b'not a re'")
    else:
        expected = (f"recording {str(path)!r}: expected an MCAP file; found an empty file: "
                    "nothing recorded (yet)")
    # replay reads the file with its session open: a router of its own
    session = ["--zenoh-role", "router", "--zenoh-port", str(free_port())]
    assert main([command, str(path), *(session if command == "replay" else [])]) == 2
    assert capsys.readouterr().err == f"flutterscope {command}: error: {expected}\n"


def damaged_chunk(path, damage: str) -> None:
    """Damage the second chunk of the finished recording at ``path`` in place: one bit of its
    CRC of the uncompressed records (``crc``), zeros over the middle of its compressed data
    (``data``: the decompressor or the CRC then finds it), or over the first bytes of its
    compressed data, the frame's magic number (``header``: the decompressor finds it)."""
    from mcap.reader import SeekingReader

    with open(path, "rb") as stream:
        chunk = SeekingReader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    # a chunk record: opcode (1), length (8), start and end time, uncompressed size (8
    # each), the CRC (4), the compression (4 + its name), the records' length (8), records
    crc = chunk.chunk_start_offset + 1 + 8 + 3 * 8
    records = crc + 4 + 4 + len(chunk.compression) + 8
    if damage == "crc":
        data[crc] ^= 1
    elif damage == "header":
        data[records : records + 4] = bytes(4)
    else:
        middle = (records + chunk.chunk_start_offset + chunk.chunk_length) // 2
        data[middle - 16 : middle + 16] = bytes(32)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("command", ["info", "analyze", "replay"])
@pytest.mark.parametrize("damage", ["crc", "data", "header"])
@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_recording_with_a_damaged_chunk_inside_is_refused_in_one_line(
        command, damage, compression, tmp_path, capsys):
    # not read as if it ended there (a CRC mismatch passed for a killed writer's tail:
    # 'info' said nothing and counted the samples before it), nor a decompressor's traceback
    path = tmp_path / "damaged.mcap"
    write_runs(path, {"run": range(2000)}, flush_messages=500, compression=compression)
    damaged_chunk(path, damage)
    session = ["--zenoh-role", "router", "--zenoh-port", str(free_port())]
    assert main([command, str(path), *(session if command == "replay" else [])]) == 2
    err = capsys.readouterr().err.splitlines()
    assert re.fullmatch(
        rf"flutterscope {command}: error: {re.escape(str(path))}: corrupt: a damaged record "
        rf"before byte \d+ of {path.stat().st_size} \(.+\): a disk or copy error, not the "
        r"incomplete end a killed writer leaves", err[-1]), err


def test_a_runtime_error_of_the_reader_itself_is_not_called_a_corrupt_file(tmp_path,
                                                                           monkeypatch):
    # lz4 raises a bare RuntimeError; one that is not lz4's (a reader's bug) must stay a
    # traceback, not send the user after a disk error
    import mcap.stream_reader

    path = tmp_path / "sound.mcap"
    write_runs(path, {"run": range(20)})

    def broken(chunk, validate_crc=False):
        raise RuntimeError("a bug in the reader")

    monkeypatch.setattr(mcap.stream_reader, "get_chunk_data_stream", broken)
    with pytest.raises(RuntimeError, match="^a bug in the reader$"):
        summarize_recording(path)


@pytest.mark.parametrize("content", [b"", b"\x89MCA"], ids=["empty", "half the magic"])
def test_a_recording_its_writer_has_not_flushed_yet_reads_as_no_messages(content, tmp_path):
    # what a reader of a live recording sees in its first second (watch --record just began)
    path = tmp_path / "live.mcap"
    path.write_bytes(content)
    assert list(read_recording(path)) == []


def test_a_valid_recording_without_runs_says_so(tmp_path, capsys):
    path = tmp_path / "empty.mcap"
    write_runs(path, {})
    assert main(["info", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: an MCAP file without any run message\n"
    assert main(["analyze", str(path)]) == 2
    assert capsys.readouterr().err.endswith(
        "flutterscope analyze: error: the recording holds no run: no RunInfo in it\n")


def test_a_time_field_in_the_output_name_gives_a_new_file_at_every_start(tmp_path, capsys):
    # a service restarted by its supervisor (docker compose) must not replace the
    # recording of the run before: {time} is the UTC start time
    import signal
    import time

    handlers = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    for start in range(2):
        if start:
            time.sleep(1.1)  # the field has a resolution of one second
        assert main(["record", "-o", str(tmp_path / "all-{time}.mcap"), "--duration", "0.2",
                     "--zenoh-role", "router", "--zenoh-port", str(free_port())]) == 0
        # record took Ctrl-C and SIGTERM while it ran, and gave them back
        assert {number: signal.getsignal(number) for number in handlers} == handlers
    names = sorted(path.name for path in tmp_path.iterdir())
    assert len(names) == 2
    assert all(re.fullmatch(r"all-\d{8}T\d{6}Z\.mcap", name) for name in names)
    assert f"to {tmp_path / names[-1]}" in capsys.readouterr().out


def test_info_shows_the_runs_reference_flutter_point_and_the_stop_it_was_sent(tmp_path, capsys):
    path = tmp_path / "stopped.mcap"
    with RecordingWriter(path) as writer:
        info = pb.RunInfo(run_id="stopped", modes=["a"], dt=0.5, mass=[1.0], damping=[0.0],
                          stiffness=[1.0], velocity=3.5,
                          reference_flutter_dynamic_pressure=0.0386611)
        writer.write_message(run_key("stopped", "info"), info)
        for step in range(5):
            writer.write_message(run_key("stopped", "sample"), make_sample(step, 0.5 * step, [0.0]))
        writer.write_message(run_key("stopped", "control"), pb.Control(
            action=pb.Control.STOP, step=3, reason="converged: test", source="test"))
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "  reference   flutter at 0.0386611 Pa (the RunInfo's" in out
    assert "first instability, density sweep at 3.5 m/s)" in out  # the sweep it is along
    assert "  stop        sent at step 3: converged: test" in out


@pytest.mark.parametrize("command", ["info", "analyze", "replay"])
def test_a_folder_given_as_a_recording_is_called_a_folder(command, tmp_path, capsys):
    assert main([command, str(tmp_path)]) == 2
    assert f"recording {str(tmp_path)!r}: expected an MCAP file; found a folder" in (
        capsys.readouterr().err)


@pytest.mark.parametrize("argv", [
    ["record", "-o", "{path}"],
    ["watch", "--record", "{path}", "--viewer", "none"],
    ["sim", "typical-section", "--dynamic-pressure", "0.02", "--record", "{path}"],
    ["attach", "tail", "solver.dat", "--map", "map.toml", "--record", "{path}"],
])
def test_every_command_that_records_wants_a_name_ending_in_mcap(argv, tmp_path, capsys):
    path = tmp_path / "out.txt"
    assert main([str(path) if part == "{path}" else part for part in argv]) == 2
    option = argv[argv.index("{path}") - 1]
    assert (f"{option} {str(path)!r}: expected a file name ending in .mcap; found '.txt'"
            in capsys.readouterr().err)
    assert not path.exists()  # refused before anything was written


def test_info_says_which_steps_a_publisher_could_not_deliver(tmp_path, capsys):
    # what sim --publish --record writes when a router outage left its steps with nobody
    path = tmp_path / "sim.mcap"
    with RecordingWriter(path) as writer:
        info = pb.RunInfo(run_id="cut", modes=["a"], dt=0.5, mass=[1.0], damping=[0.0],
                          stiffness=[1.0])
        writer.write_message(run_key("cut", "info"), info)
        for step in range(10):
            writer.write_message(run_key("cut", "sample"), make_sample(step, 0.5 * step, [0.0]))
        writer.write_metadata("flutterscope/undelivered", {
            "run_id": "cut", "steps": "4-6",
            "text": "3 of 10 steps were not delivered (no subscriber from step 4 to 6)"})
    assert main(["info", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:3] == ["run cut", "  published   3 of 10 steps were not delivered (no "
                          "subscriber from step 4 to 6)"]
