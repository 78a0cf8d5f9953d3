"""The identification options of `watch` and `analyze` are the fields of the
``TrackerSettings`` message: every field is an option, recorded and read back unchanged."""

from flutterscope.cli import build_parser
from flutterscope.cli.analyze import typed_options
from flutterscope.cli.watch import settings_message, settings_options, tracker_options
from flutterscope.wire import flutterscope_pb2 as pb

# A value other than the default for every option, as typed and as the tracker takes it.
TYPED = ["--model", "rational", "--fixed-lags", "0.1,0.4", "--predict-every", "300",
         "--estimate-every", "150", "--tolerance", "0.03", "--window", "4", "--prefilter", "3"]
EXPECTED = {"model": "rational", "fixed_lags": (0.1, 0.4), "predict_every": 300,
            "estimate_every": 150, "tolerance": 0.03, "window": 4, "prefilter": 3.0}


def test_watch_options_are_recorded_as_settings_and_read_back_unchanged():
    options = tracker_options(build_parser().parse_args(["watch", *TYPED]))
    assert options == EXPECTED
    recorded = pb.TrackerSettings.FromString(settings_message(options).SerializeToString())
    # every field of the message carries an option (none left at the proto default)
    assert len(recorded.ListFields()) == len(pb.TrackerSettings.DESCRIPTOR.fields)
    assert settings_options(recorded) == EXPECTED


def test_watch_without_options_gives_the_documented_defaults():
    options = tracker_options(build_parser().parse_args(["watch"]))
    assert options == {"model": "rational", "fixed_lags": None, "predict_every": 500,
                       "estimate_every": 250, "tolerance": 0.01, "window": 5, "prefilter": 0.0}


def test_analyze_reports_only_the_options_typed_and_fills_in_the_defaults():
    defaults = tracker_options(build_parser().parse_args(["watch"]))
    options, typed = typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--window", "2", "--fixed-lags", "estimated"]))
    assert typed == ["fixed_lags", "window"]  # in the message's order
    assert options == {**defaults, "window": 2}
    options, typed = typed_options(build_parser().parse_args(["analyze", "x.mcap", *TYPED]))
    assert typed == list(EXPECTED) and options == EXPECTED
