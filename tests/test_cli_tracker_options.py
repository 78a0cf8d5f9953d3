"""The identification options of `watch` and `analyze` (and demo's `--fixed-lags`) are the
recorded fields of :class:`TrackerSettings` and the fields of the ``TrackerSettings``
message: every field is an option, recorded and read back unchanged, and its default is the
dataclass's, the one RunTracker runs with."""

from dataclasses import fields, replace

import pytest
from flutterscope.cli import UsageError, build_parser, main
from flutterscope.cli.analyze import typed_options
from flutterscope.cli.tracker_options import (
    prediction_cadence,
    settings_from_arguments,
    shown,
)
from flutterscope.online.settings import TrackerSettings, recorded_fields
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.convert import settings_message, tracker_settings

# A value other than the default for every option, as typed and as the tracker takes it.
TYPED = ["--model", "rational", "--fixed-lags", "0.1,0.4", "--predict-every", "300",
         "--estimate-every", "150", "--tolerance", "0.03", "--window", "4", "--prefilter", "3",
         "--instruments", "--window-fraction", "0.25", "--predict-growth", "0.2",
         "--sweep", "velocity", "--grid-max-ratio", "6", "--drift-terms", "2"]
EXPECTED = TrackerSettings(model="rational", fixed_lags=(0.1, 0.4), predict_every=300,
                           estimate_every=150, tolerance=0.03, window=4, prefilter=3.0,
                           instruments=True, window_fraction=0.25, predict_growth=0.2,
                           sweep="velocity", grid_max_ratio=6.0, drift_terms=2)


def test_the_options_are_the_settings_fields_in_the_message_order():
    # The one check that the schema and the option table agree (the CLI does not repeat it
    # at every start): a field without an option, or an option without a field, fails here.
    message_fields = [field.name for field in pb.TrackerSettings.DESCRIPTOR.fields]
    options = [action.dest for action in _subparser("watch")._actions
               if action.dest in set(message_fields) | {"grid_points", "grid_max_ratio"}]
    assert list(recorded_fields()) == message_fields == options
    # the field not recorded is the grid's size, which no command offers
    assert [item.name for item in fields(TrackerSettings)
            if item.name not in message_fields] == ["grid_points"]


def _subparser(command):
    (subparsers,) = [action for action in build_parser()._actions
                     if action.dest == "command"]
    return subparsers.choices[command]


def test_the_command_line_defaults_are_the_trackers_own():
    # One source of truth: a RunTracker built without settings runs as `watch` without options.
    options = settings_from_arguments(build_parser().parse_args(["watch"]))
    assert options == TrackerSettings()


def test_demo_offers_the_fixed_lags_sweep_and_model_and_runs_the_others_at_the_defaults():
    options = settings_from_arguments(
        build_parser().parse_args(["demo", "--fixed-lags", "0.1,0.4", "--sweep", "velocity"]))
    assert options == replace(settings_from_arguments(build_parser().parse_args(["watch"])),
                              fixed_lags=(0.1, 0.4), sweep="velocity")
    options = settings_from_arguments(build_parser().parse_args(["demo", "--model", "mimo-ar"]))
    assert options == replace(settings_from_arguments(build_parser().parse_args(["watch"])),
                              model="mimo-ar")
    demo_flags = {flag for action in _subparser("demo")._actions
                  for flag in action.option_strings}
    assert {"--fixed-lags", "--sweep", "--model"} <= demo_flags
    assert "--estimate-every" not in demo_flags


def test_watch_options_are_recorded_as_settings_and_read_back_unchanged():
    options = settings_from_arguments(build_parser().parse_args(["watch", *TYPED]))
    assert options == EXPECTED
    recorded = pb.TrackerSettings.FromString(settings_message(options).SerializeToString())
    # every field of the message carries an option (none left at the proto default)
    assert len(recorded.ListFields()) == len(pb.TrackerSettings.DESCRIPTOR.fields)
    assert tracker_settings(recorded) == EXPECTED


def test_watch_without_options_gives_the_documented_defaults():
    options = settings_from_arguments(build_parser().parse_args(["watch"]))
    assert options == TrackerSettings(
        model="rational", fixed_lags=None, predict_every=500, estimate_every=250,
        tolerance=0.01, window=5, prefilter=0.0, instruments=False, window_fraction=0.5,
        predict_growth=0.125, sweep="density", drift_terms=0)


def test_analyze_reports_only_the_options_typed_and_fills_in_the_defaults():
    defaults = settings_from_arguments(build_parser().parse_args(["watch"]))
    options, typed = typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--window", "2", "--fixed-lags", "estimated"]))
    assert typed == ["fixed_lags", "window"]  # in the message's order
    assert options == replace(defaults, window=2)
    options, typed = typed_options(build_parser().parse_args(["analyze", "x.mcap", *TYPED]))
    assert typed == list(recorded_fields()) and options == EXPECTED


def test_instruments_are_the_rational_models_only_and_analyze_can_switch_them_off():
    with pytest.raises(UsageError, match="expected the rational model .the instrumental-"
                                         "variable fit is its alone.; found model 'mimo'"):
        settings_from_arguments(
            build_parser().parse_args(["watch", "--model", "mimo", "--instruments"]))
    # a recording made with --instruments, analyzed with least squares
    options, typed = typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--no-instruments"]))
    assert typed == ["instruments"] and options.instruments is False
    assert shown(TrackerSettings(instruments=True, window=4), ["instruments", "window"]) == (
        "--instruments --window 4")
    assert shown(TrackerSettings(instruments=False), ["instruments"]) == "--no-instruments"


def test_options_typed_without_a_model_are_checked_against_the_default_model():
    # analyze before it reads the recording: --instruments and --prefilter are the rational
    # model's (RunTracker's default) to check, as demo's --fixed-lags are
    options, typed = typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--instruments", "--prefilter", "3", "--fixed-lags", "0.1"]))
    assert typed == ["fixed_lags", "prefilter", "instruments"]
    assert (options.model, options.fixed_lags, options.prefilter,
            options.instruments) == ("rational", (0.1,), 3.0, True)
    # a model that has neither is refused as typed
    with pytest.raises(UsageError, match="--prefilter: a prefilter applies to the force models"):
        typed_options(build_parser().parse_args(
            ["analyze", "x.mcap", "--model", "coupled", "--prefilter", "3"]))


@pytest.mark.parametrize("typed", ["1", "1.5", "-0.1", "nan"])
def test_a_window_fraction_outside_0_1_is_a_usage_error_naming_the_option(typed):
    with pytest.raises(UsageError, match=r"^--window-fraction: expected a finite number in "
                                         rf"\[0, 1\) \[-\]; found {typed}"):
        settings_from_arguments(build_parser().parse_args(["watch", "--window-fraction", typed]))


@pytest.mark.parametrize("typed", ["-0.1", "nan", "inf"])
def test_a_negative_or_infinite_predict_growth_is_a_usage_error_naming_the_option(typed):
    with pytest.raises(UsageError, match=r"^--predict-growth: expected a finite number >= 0 "
                                         rf"\[-\]; found {typed}"):
        settings_from_arguments(build_parser().parse_args(["watch", "--predict-growth", typed]))


@pytest.mark.parametrize("command", [["watch"], ["analyze", "x.mcap"]])
def test_a_grid_that_stops_below_the_run_is_a_usage_error_naming_the_option(command, capsys):
    # [0, 0.5 q_run]: the diagram short of the run's own condition, where the model is fitted
    assert main([*command, "--grid-max-ratio", "0.5"]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope {command[0]}: error: --grid-max-ratio: expected a finite number >= 1 "
        "[-] (times the run's dynamic pressure: the grid reaches the run's own at least); "
        "found 0.5\n")
    # the run's own condition at the grid's end is a grid
    options = settings_from_arguments(build_parser().parse_args(
        ["watch", "--grid-max-ratio", "1"]))
    assert options.grid_max_ratio == 1.0


def test_the_watch_start_line_names_the_growing_cadence_or_the_fixed_one():
    options = settings_from_arguments(build_parser().parse_args(["watch"]))
    assert prediction_cadence(options) == (
        "every 25 to 500 samples (0.125 x the samples taken so far)")
    fixed = settings_from_arguments(build_parser().parse_args(["watch", "--predict-growth", "0"]))
    assert prediction_cadence(fixed) == "every 500 samples"
    # at most 25 apart: the growth never shows
    assert prediction_cadence(replace(options, predict_every=20)) == "every 20 samples"


@pytest.mark.parametrize("model", ["mimo", "mimo0", "mimo-ar", "coupled"])
def test_a_velocity_sweep_is_the_rational_models_only(model):
    # the others' coefficients are tied to samples of physical time at the run's velocity
    with pytest.raises(UsageError, match=r"^--sweep: expected the rational model for a "
                                         rf"velocity sweep .*; found model '{model}'$"):
        settings_from_arguments(
            build_parser().parse_args(["watch", "--model", model, "--sweep", "velocity"]))
    with pytest.raises(ValueError, match=r"^sweep: expected one of \{density, velocity\}; "
                                         "found 'altitude'"):
        TrackerSettings(sweep="altitude")


def test_a_recording_made_before_the_sweep_field_reads_as_the_density_sweep():
    old = settings_message(TrackerSettings())
    old.ClearField("sweep")  # what a service before the field wrote
    assert old.sweep == "" and tracker_settings(old).sweep == "density"


def test_the_velocity_sweeps_caveat_is_in_the_help_and_said_once_when_used(capsys):
    from flutterscope.cli.tracker_options import sweep_caveat
    from flutterscope.online.settings import VELOCITY_SWEEP_CAVEAT

    (action,) = [action for action in _subparser("watch")._actions if action.dest == "sweep"]
    assert VELOCITY_SWEEP_CAVEAT in action.help and "Mach" in VELOCITY_SWEEP_CAVEAT
    assert sweep_caveat(TrackerSettings(), "watch") is None
    line = sweep_caveat(TrackerSettings(sweep="velocity"), "watch")
    assert line == f"watch: --sweep velocity: {VELOCITY_SWEEP_CAVEAT}" and "\n" not in line
