"""Bad input to `watch`, `analyze` and `demo`: one line naming what was expected, exit status 2."""

import pytest
from flutterscope.cli import main
from flutterscope.online.settings import TrackerSettings


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["watch", "--viewer", "window"],
         "viewer: expected one of {spawn, serve, save:FILE.rrd, connect:URL, none}; "
         "found 'window'"),
        (["watch", "--viewer", "serve", "--viewer-port", "99999"],
         "--viewer-port: expected an integer in 1..65535; found 99999"),
        # 0 was taken as 'any free port' before
        (["watch", "--viewer", "serve", "--viewer-port", "0", "--zenoh-port", "0"],
         "--viewer-port: expected an integer in 1..65535; found 0"),
        (["watch", "--viewer", "none", "--exit-after-runs", "0"],
         "--exit-after-runs: expected an integer >= 1; found 0"),
        (["analyze", "missing.mcap"],
         "recording 'missing.mcap': expected an MCAP file; it does not exist"),
        (["watch", "--predict-every", "0"], "--predict-every: expected an integer >= 1; found 0"),
        (["analyze", "x.mcap", "--tolerance", "-1"],
         "--tolerance: expected a finite number > 0 [-]; found -1.0"),
        (["watch", "--tolerance", "inf"],
         "--tolerance: expected a finite number > 0 [-]; found inf"),
        (["watch", "--fixed-lags", "0.05,fast"],
         "--fixed-lags: expected comma-separated distinct finite reduced frequencies > 0 with "
         "--model rational; found '0.05,fast'"),
        (["analyze", "x.mcap", "--model", "mimo", "--fixed-lags", "0.05"],
         "--fixed-lags: expected --model rational (the model with lag roots); found --model "
         "mimo"),
        # demo has --model too: the message names the model the roots belong to; said once
        (["demo", "--fixed-lags", "0.5,0.5"],
         "--fixed-lags: expected comma-separated distinct finite reduced frequencies > 0 with "
         "--model rational; found '0.5,0.5'"),
        (["demo", "--fixed-lags", "-1"],
         "--fixed-lags: expected comma-separated distinct finite reduced frequencies > 0 with "
         "--model rational; found '-1'"),
        (["attach", "tail", "history.csv", "--map", "missing.toml"],
         "--map 'missing.toml': expected a TOML map file; it does not exist"),
        (["attach", "openfoam", "nodir"],
         "nodir: expected an OpenFOAM case folder; it does not exist"),
        (["sim", "typical-section", "--dynamic-pressure", "0.01", "--record", "x.mcap",
          "--cache-samples", "0"], "--cache-samples: expected an integer >= 1; found '0'"),
        (["openfoam", "prepare", "case", "--stiffness", "1"],
         "--stiffness: expected H,THETA (two numbers); found '1'"),
        (["openfoam", "prepare", "case", "--stiffness-scale", "0"],
         "--stiffness-scale: expected a finite number > 0; found 0.0"),
        (["openfoam", "prepare", "case", "--motion-band", "1:2"],
         "--motion-amplitude and --motion-band need a motion ('multisine', '3211')"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(argv, message, capsys, tmp_path,
                                                 monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error == f"flutterscope {argv[0]}: error: {message}\n"


def test_attach_to_a_folder_that_is_no_openfoam_case_names_the_files_it_lacks(capsys, tmp_path):
    case_dir = tmp_path / "adir"
    (case_dir / "system").mkdir(parents=True)
    (case_dir / "system/controlDict").write_text("FoamFile {}\n")
    assert main(["attach", "openfoam", str(case_dir)]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope attach: error: {case_dir}: expected a wingMotion-type OpenFOAM case "
        "(flutterscope openfoam prepare makes one); found no constant/dynamicMeshDict, "
        "0/include/initialConditions\n")


def test_openfoam_prepare_into_an_existing_folder_names_its_argument(capsys, tmp_path):
    assert main(["openfoam", "prepare", str(tmp_path)]) == 2
    assert capsys.readouterr().err == (f"flutterscope openfoam: error: DIR {str(tmp_path)!r} "
                                       "exists; give a new folder\n")


def test_the_verbose_option_after_the_command_says_where_it_goes(capsys, tmp_path):
    assert main(["info", str(tmp_path / "x.mcap"), "-vv"]) == 2
    assert capsys.readouterr().err == ("flutterscope info: error: -vv: expected before the "
                                       "command (flutterscope -vv info ...)\n")
    with pytest.raises(SystemExit) as exited:  # another unknown argument: argparse's usage
        main(["info", str(tmp_path / "x.mcap"), "--bogus"])
    assert exited.value.code == 2
    assert capsys.readouterr().err.endswith("error: unrecognized arguments: --bogus\n")


def test_what_a_command_leaves_over_is_said_with_the_command_s_usage(capsys):
    # two recordings to analyze: its usage says it takes one, flutterscope's would not
    with pytest.raises(SystemExit) as exited:
        main(["analyze", "a.mcap", "b.mcap"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: flutterscope analyze [-h]")
    assert err.endswith("\nflutterscope analyze: error: unrecognized arguments: b.mcap\n")


def test_spawn_without_a_display_is_refused(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["watch", "--viewer", "spawn"]) == 2
    assert "--viewer spawn needs a display" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [["watch", "--viewer", "none", "--record"],
     ["record", "-o"],
     ["sim", "typical-section", "--dynamic-pressure", "0.01", "--steps", "10", "--record"],
     ["attach", "tail", "columns.dat", "--map", "map.toml", "--record"]],
    ids=lambda argv: argv[0],
)
def test_a_recording_into_a_folder_that_does_not_exist_is_one_line_before_anything_starts(
        argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # port 0 would be refused too: the path is checked first, before any session
    assert main([*argv, "missing/x.mcap", "--zenoh-port", "0"]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope {argv[0]}: error: {argv[-1]} 'missing/x.mcap': folder 'missing' does "
        "not exist\n"
    )


def test_a_recording_onto_a_folder_is_a_usage_error(capsys, tmp_path):
    assert main(["record", "-o", str(tmp_path)]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope record: error: -o {str(tmp_path)!r}: expected a file name; found a "
        "folder\n"
    )


def _processes_serving_on(port: int) -> list[str]:
    """Command lines of this machine's processes that serve rerun on ``port``."""
    from pathlib import Path

    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            arguments = cmdline.read_bytes().split(b"\0")
        except OSError:  # the process ended meanwhile
            continue
        if b"--serve-grpc" in arguments and str(port).encode() in arguments:
            found.append(b" ".join(arguments).decode(errors="replace"))
    return found


def test_a_watch_that_fails_after_serving_its_viewer_stops_the_server(capsys):
    from flutterscope.wire.session import free_port

    viewer_port = free_port()
    assert main(["watch", "--viewer", "serve", "--viewer-port", str(viewer_port),
                 "--zenoh-port", "0"]) == 2
    assert "--zenoh-port: expected an integer in 1..65535; found 0" in capsys.readouterr().err
    assert _processes_serving_on(viewer_port) == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["demo", "--max-steps", "999"], "--max-steps: expected an integer >= 1000; found 999"),
     (["demo", "--pace", "0"], "--pace: expected a number > 0 [steps/s]; found 0.0"),
     (["demo", "--pace", "nan"], "--pace: expected a number > 0 [steps/s]; found nan"),
     (["flutter", "typical-section", "--points", "1"],
      "--points: expected an integer >= 2; found 1"),
     (["replay", __file__, "--speed", "-2", "--zenoh-port", "0"],
      "--speed: expected a number > 0 (or --fast for no pacing); found -2.0")],
    ids=["max-steps", "pace", "pace-nan", "points", "speed"],
)
def test_a_bad_number_is_a_usage_error_naming_its_option_and_value(argv, message, capsys,
                                                                   tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert capsys.readouterr().err == f"flutterscope {argv[0]}: error: {message}\n"
    assert list(tmp_path.iterdir()) == []  # demo made no runs/ folder


def test_the_terminal_line_of_a_prediction_gives_its_interval_or_why_there_is_none():
    import dataclasses

    from flutterscope.cli.watch import prediction_line
    from flutterscope.online.records import PredictionRecord
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    from tests.service_runs import jones_run

    run = jones_run()
    follower = RunTracker(run_description(run.info),
                          TrackerSettings(predict_every=500, predict_growth=0.0))
    last = [r for r in follower.add_samples(*run.arrays())
            if isinstance(r, PredictionRecord)][-1]
    low, high = last.flutter_interval
    assert prediction_line(last) == (f"flutter {last.flutter_dynamic_pressure:.6g} Pa "
                                     f"[{low:.6g}, {high:.6g}], converged")
    silent = dataclasses.replace(last, identifiable=False, reason="the data span 3 of 16")
    assert prediction_line(silent) == "not identifiable (the data span 3 of 16)"
    stable = dataclasses.replace(last, flutter_dynamic_pressure=None, flutter_interval=None)
    assert prediction_line(stable) == (f"no flutter crossing up to "
                                       f"{last.dynamic_pressure[-1]:.6g} Pa (the grid's end)")
    # a velocity sweep's says so (the density sweep, the default, goes unsaid)
    along_velocity = dataclasses.replace(last, sweep="velocity")
    assert prediction_line(along_velocity) == (
        f"flutter {last.flutter_dynamic_pressure:.6g} Pa [{low:.6g}, {high:.6g}] "
        "(velocity varied), converged")


@pytest.mark.parametrize("seconds", ["-1", "nan"])
@pytest.mark.parametrize(
    "argv",
    [["sim", "typical-section", "--dynamic-pressure", "0.01", "--steps", "10", "--publish"],
     ["replay", "run.mcap"],
     ["attach", "tail", "columns.dat", "--map", "map.toml", "--idle-timeout", "0.3",
      "--publish"]],
    ids=lambda argv: argv[0],
)
def test_a_negative_wait_for_subscriber_is_one_line_before_anything_is_published(
        argv, seconds, capsys, tmp_path, monkeypatch):
    from flutterscope.wire.session import free_port

    from tests.test_tail_follow import map_file, su2_history

    monkeypatch.chdir(tmp_path)
    # a finished SU2 history and its map (the tail adapter's tests' own)
    su2_history(tmp_path / "columns.dat", lambda step: (0.002 * step, 0.0), (0.5, 0.1), 5)
    map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    # a real recording to replay: the file is checked before the session
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.01", "--steps", "10",
                 "--record", "run.mcap"]) == 0
    capsys.readouterr()
    status = main([*argv, "--wait-for-subscriber", seconds,
                   "--zenoh-role", "router", "--zenoh-port", str(free_port())])
    assert status == 2
    assert capsys.readouterr().err.splitlines()[-1] == (
        f"flutterscope {argv[0]}: error: --wait-for-subscriber: expected a finite number "
        f">= 0 [s]; found {float(seconds)!r}")


def test_a_viewer_port_someone_listens_on_is_one_line_naming_the_viewer_and_port(capsys):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        # --zenoh-port 0 would be refused next: the viewer is started (and fails) first
        assert main(["watch", "--viewer", "serve", "--viewer-port", str(port),
                     "--zenoh-port", "0"]) == 2
        assert capsys.readouterr().err == (
            f"flutterscope watch: error: --viewer serve: the rerun viewer cannot listen on "
            f"127.0.0.1:{port}: Address already in use\n")
        assert _processes_serving_on(port) == []
