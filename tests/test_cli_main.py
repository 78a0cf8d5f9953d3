"""What ``flutterscope``'s main does for every command: option values that start with a
minus sign, and input rejections, each said in one line with exit status 2."""

from __future__ import annotations

import argparse
import importlib
import logging
from pathlib import Path

import pytest
from flutterscope.cli import build_parser, main, run_command

ROOT = Path(__file__).resolve().parents[1]


def all_parsers(parser: argparse.ArgumentParser, name: str = "flutterscope"):
    """``parser`` and its sub-parsers, at any depth (``attach openfoam``), with their names."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for command, subparser in action.choices.items():
                yield from all_parsers(subparser, f"{name} {command}")


def one_value_options(parser: argparse.ArgumentParser):
    return [action.option_strings[-1] for action in parser._actions
            if action.option_strings and action.nargs is None
            and not isinstance(action, argparse._SubParsersAction)]


@pytest.mark.parametrize("value", ["-0.1,0.3", "-5,100", "-1e-3", "-.5"])
def test_every_option_takes_a_value_that_starts_with_a_minus_and_a_digit(value, capsys):
    # argparse 3.11 took "-0.1,0.3" for an option: "expected one argument" and the usage,
    # before the option's own check could say what is wrong with the value
    checked = 0
    for name, parser in all_parsers(build_parser()):
        for option in one_value_options(parser):
            try:
                namespace, _ = parser.parse_known_args([option, value])
            except SystemExit:  # a type, a choice or a missing positional argument
                assert "expected one argument" not in capsys.readouterr().err, (name, option)
            else:
                action = next(action for action in parser._actions
                              if option in action.option_strings)
                assert getattr(namespace, action.dest) is not None, (name, option)
            checked += 1
    assert checked > 100  # every command's options, not a few


@pytest.mark.parametrize("argv, message", [
    (["analyze", "run.mcap", "--dynamic-pressures", "-5,100"],
     "flutterscope analyze: error: --dynamic-pressures: expected dynamic pressures > 0 [Pa] "
     "separated by commas; found '-5,100'"),
    (["watch", "--fixed-lags", "-0.1,0.3"],
     "flutterscope watch: error: --fixed-lags: expected comma-separated distinct finite "
     "reduced frequencies > 0 with --model rational; found '-0.1,0.3'"),
    (["watch", "--tolerance", "-1e-3"],
     "flutterscope watch: error: --tolerance: expected a finite number > 0 [-]; found -0.001"),
])
def test_a_negative_list_reaches_the_option_s_own_check(argv, message, capsys, tmp_path,
                                                        monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert capsys.readouterr().err.splitlines() == [message]


def test_sim_lags_negative_is_refused_by_its_own_check(capsys, tmp_path):
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.03", "--lags", "-0.1,0.3",
                 "--record", str(tmp_path / "run.mcap")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flutterscope sim: error: --lags: expected distinct numbers > 0")
    assert not (tmp_path / "run.mcap").exists()


def test_a_message_the_codec_refuses_is_one_line_with_its_traceback_at_debug(capsys, caplog):
    from flutterscope.adapters.solver import run_info
    from flutterscope.wire.codec import RejectedMessage

    def command(args):  # what `attach openfoam CASE --reference-length -1` came to
        run_info(run_id="r", modes=("plunge",), dt=1e-3, mass=[[1.0]], damping=[[0.0]],
                 stiffness=[[1.0]], velocity=10.0, density=1.2, reference_length=-1.0)

    with caplog.at_level(logging.DEBUG, logger="flutterscope.cli"):
        assert run_command(argparse.Namespace(command="attach", func=command)) == 2
    assert capsys.readouterr().err == (
        "flutterscope attach: error: RunInfo: RunCondition.reference_length: expected a "
        "finite number > 0 [m]; found -1.0\n")
    (record,) = caplog.records
    assert record.levelno == logging.DEBUG and record.exc_info[0] is RejectedMessage


def test_a_value_error_that_is_no_input_rejection_is_not_hidden():
    with pytest.raises(ValueError, match="could not convert string to float"):
        run_command(argparse.Namespace(command="sim", func=lambda args: float("x")))


@pytest.mark.parametrize("module_name, class_name", [
    ("flutterscope.wire.codec", "RejectedMessage"),
    ("flutterscope.adapters.publisher", "RunIdInUse"),
    ("flutterscope.adapters.tailmap", "TailMapError"),
    ("flutterscope.adapters.foamdict", "FoamDictError"),
    ("flutterscope.files.modelfile", "ModelFileError"),
    ("flutterscope.files.nastran", "NastranError"),
])
def test_the_input_errors_of_the_readers_are_input_rejections(module_name, class_name):
    from flutterscope.validation import InputRejected

    rejection = getattr(importlib.import_module(module_name), class_name)
    assert issubclass(rejection, InputRejected) and issubclass(rejection, ValueError)


def test_the_help_says_what_v_and_vv_log(capsys):
    with pytest.raises(SystemExit) as exit_status:
        main(["--help"])
    assert exit_status.value.code == 0
    page = " ".join(capsys.readouterr().out.split())
    assert "-v, --verbose more log output: -v informational, -vv debug" in page


@pytest.mark.parametrize(("command", "shown"), [
    (["watch"], "--zenoh-port PORT"), (["attach", "tail"], "--zenoh-port PORT"),
    (["sim"], "--steps N"), (["flutter"], "--points N")])
def test_a_count_or_a_port_is_named_in_the_help_as_the_docs_name_it(command, shown, capsys):
    # not argparse's upper-cased field (ZENOH_PORT, STEPS, POINTS)
    with pytest.raises(SystemExit):
        main([*command, "--help"])
    assert shown in capsys.readouterr().out
    docs = "\n".join(page.read_text() for page in (ROOT / "docs").glob("*.md"))
    assert f"`{shown}" in docs
