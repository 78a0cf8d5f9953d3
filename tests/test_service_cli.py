"""Bad input to `watch`, `analyze` and `demo`: one line naming what was expected, exit status 2."""

import pytest
from flutterscope.cli import main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["watch", "--viewer", "window"],
         "The viewer must be one of {spawn, serve, save:FILE.rrd, connect:URL, none}. "
         "Got 'window' instead."),
        (["watch", "--viewer", "none", "--exit-after-runs", "0"],
         "--exit-after-runs must be >= 1; got 0"),
        (["analyze", "missing.mcap"], "recording 'missing.mcap' does not exist"),
        (["watch", "--predict-every", "0"], "--predict-every: expected an integer >= 1; found 0"),
        (["analyze", "x.mcap", "--tolerance", "-1"],
         "--tolerance: expected a finite number > 0 [-]; found -1.0"),
        (["watch", "--tolerance", "inf"],
         "--tolerance: expected a finite number > 0 [-]; found inf"),
        (["watch", "--fixed-lags", "0.05,fast"],
         "--fixed-lags expects comma-separated distinct reduced frequencies > 0 with --model "
         "rational; got '0.05,fast' (could not convert string to float: 'fast')"),
        (["analyze", "x.mcap", "--model", "mimo", "--fixed-lags", "0.05"],
         "--fixed-lags expects comma-separated distinct reduced frequencies > 0 with --model "
         "rational; got '0.05' (fixed lag roots apply to the 'rational' model only (the one "
         "with lag roots); got them with model 'mimo')"),
        # demo has no --model option: the message does not send the user to one
        (["demo", "--fixed-lags", "0.5,0.5"],
         "--fixed-lags expects comma-separated distinct reduced frequencies > 0; got "
         "'0.5,0.5' (The 'fixed_lags' lag roots must be one or more distinct "
         "finite reduced frequencies > 0. Got [0.5, 0.5] instead.)"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(argv, message, capsys, tmp_path,
                                                 monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    error = capsys.readouterr().err
    assert error == f"flutterscope {argv[0]}: error: {message}\n"


def test_spawn_without_a_display_is_refused(capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["watch", "--viewer", "spawn"]) == 2
    assert "--viewer spawn needs a display" in capsys.readouterr().err
