"""The service's settings travel with its recording: ``flutterscope analyze FILE`` with no
option repeats what ``flutterscope watch --record FILE`` published, bit for bit; an option
typed on the command line overrides its recorded value and says so."""

import json
import signal
import threading

import numpy as np
import pytest
from flutterscope.cli import main
from flutterscope.files.recording import (
    RecordingWriter,
    analyze_recording,
    read_recording,
    read_settings,
)
from flutterscope.online.settings import TrackerSettings
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.convert import tracker_settings
from flutterscope.wire.session import free_port

from tests.service_runs import PublishedRun, growing_schedule, jones_run, write_run

# Not the defaults (500, 250, estimated lag roots, 0.01, 5, least squares, 0.5, 0.125).
WATCH_OPTIONS = ["--predict-every", "250", "--estimate-every", "125", "--fixed-lags",
                 "0.05,0.2,0.6", "--window", "3", "--tolerance", "0.02", "--instruments",
                 "--window-fraction", "0.25", "--predict-growth", "0.25"]
N_STEPS = 1100


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """``flutterscope watch --record`` of one live run: (path, the predictions it published)."""
    path = tmp_path_factory.mktemp("watch") / "watched.mcap"
    port = free_port()
    publisher = PublishedRun(jones_run(run_id="watched", n_steps=N_STEPS), port, pace=1e9,
                             wait_for_subscriber=20.0)
    # The service opens the router; the run joins it as a client a moment later.
    starter = threading.Timer(1.0, publisher.start)
    handlers = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    starter.start()
    status = main(["watch", "--record", str(path), "--viewer", "none", "--stop-when", "never",
                   "--exit-after-runs", "1", "--zenoh-role", "router", "--zenoh-port",
                   str(port), *WATCH_OPTIONS])
    publisher.join(30)
    assert status == 0 and publisher.error is None
    # watch took Ctrl-C and SIGTERM while it ran, and gave them back
    assert {number: signal.getsignal(number) for number in handlers} == handlers
    published = [m.message for m in read_recording(path) if m.channel == "prediction"]
    return path, published


def analyze_json(capsys, *arguments):
    """``analyze --json`` of ``arguments``: (document, the stderr line)."""
    assert main(["analyze", "--json", *arguments]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err.strip()


def test_the_recording_holds_the_settings_the_service_ran_with(watched):
    path, _ = watched
    settings = read_settings(path)
    assert settings.model == "rational" and list(settings.fixed_lags) == [0.05, 0.2, 0.6]
    assert (settings.predict_every, settings.estimate_every, settings.window) == (250, 125, 3)
    assert settings.tolerance == 0.02 and settings.instruments
    assert settings.window_fraction == 0.25 and settings.predict_growth == 0.25


def test_a_recording_from_before_the_window_fraction_keeps_its_count_only_window():
    # TrackerSettings written before fields 9 and 10 existed read back with window_fraction
    # and predict_growth 0, the proto3 default, which is what those services ran: the last
    # `window` alone, every `predict_every` samples.
    older = pb.TrackerSettings(model="rational", predict_every=500, estimate_every=250,
                               tolerance=0.01, window=5)
    from flutterscope.cli import build_parser
    from flutterscope.cli.analyze import analysis_options, typed_options

    read_back = pb.TrackerSettings.FromString(older.SerializeToString())
    assert tracker_settings(read_back).window_fraction == 0.0
    merged, _ = analysis_options(*typed_options(build_parser().parse_args(["analyze", "x.mcap"])),
                                 read_back)
    assert merged.window_fraction == 0.0  # not RunTracker's default 0.5
    assert tracker_settings(read_back).predict_growth == 0.0
    assert merged.predict_growth == 0.0  # not RunTracker's default 0.125


def test_analyze_repeats_an_older_services_fixed_cadence_and_count_only_window(tmp_path,
                                                                               capsys):
    # A recording whose TrackerSettings predate fields 9 and 10: analyze predicts every
    # predict_every samples and stops on the last `window` alone, as that service did.
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    run, path = jones_run(run_id="older"), tmp_path / "older.mcap"
    write_run(path, run, settings=pb.TrackerSettings(
        model="rational", predict_every=500, estimate_every=250, tolerance=0.01, window=5))
    document, line = analyze_json(capsys, str(path))
    assert "--window-fraction 0 --predict-growth 0" in line
    older = RunTracker(run_description(run.info),
                       TrackerSettings(predict_growth=0.0, window_fraction=0.0))
    older.add_samples(*run.arrays())
    assert document["converged_at_step"] == older.monitor_.converged_at_step_
    assert document["converged_at_step"] % 500 == 499  # at a prediction every 500


def test_analyze_without_options_repeats_the_published_predictions_bit_for_bit(watched,
                                                                                capsys):
    path, published = watched
    # --predict-growth 0.25: a quarter of the samples taken, 25 to 250 apart, then the
    # last sample's prediction
    steps = growing_schedule(N_STEPS, most=250, growth=0.25)
    assert steps[:6] == [24, 49, 74, 99, 124, 156] and steps[-1] == 946
    assert [p.step for p in published] == [*steps, N_STEPS - 1]
    document, line = analyze_json(capsys, str(path))
    assert line.startswith("analyze: the service's recorded settings: ")
    assert "--predict-every 250" in line and "--fixed-lags 0.05,0.2,0.6" in line
    assert document["flutter"]["dynamic_pressure"] == published[-1].flutter_dynamic_pressure
    assert document["flutter"]["interval"] == [published[-1].flutter_dynamic_pressure_low,
                                               published[-1].flutter_dynamic_pressure_high]
    # the diagram of the last prediction, point by point and mode by mode, as published
    points = document["points"]
    assert [point["dynamic_pressure"] for point in points] == list(
        published[-1].dynamic_pressure)
    n_modes = len(points[0]["modes"])
    for name in ("frequency", "damping_ratio"):
        assert [mode[name] for point in points for mode in point["modes"]] == list(
            getattr(published[-1], name))
    for name, band in (("damping_ratio_interval", "damping_ratio"),
                       ("frequency_interval", "frequency")):
        assert [mode[name] for point in points for mode in point["modes"]] == [
            list(pair) for pair in zip(getattr(published[-1], f"{band}_low"),
                                       getattr(published[-1], f"{band}_high"), strict=True)]
    assert len(published[-1].frequency_low) == len(published[-1].frequency)
    velocity = document["points"][0]["velocity"]
    assert n_modes == 2 and all(
        point["density"] == pytest.approx(2 * point["dynamic_pressure"] / velocity**2)
        for point in points)
    # every prediction, not only the last: the library path with the recorded settings
    offline = analyze_recording(path, settings=tracker_settings(read_settings(path)))
    assert [p.step for p in offline.predictions] == [p.step for p in published]
    for mine, theirs in zip(offline.predictions, published, strict=True):
        np.testing.assert_array_equal(mine.damping_ratio.ravel(), theirs.damping_ratio)
        np.testing.assert_array_equal(mine.frequency.ravel(), theirs.frequency)
        assert mine.converged == theirs.converged


def test_a_typed_option_overrides_the_recorded_one_and_is_reported(watched, capsys):
    path, published = watched
    document, line = analyze_json(capsys, str(path), "--fixed-lags", "estimated")
    assert line == ("analyze: the service's recorded settings, except --fixed-lags estimated "
                    "typed here (recorded --fixed-lags 0.05,0.2,0.6)")
    assert document["flutter"]["dynamic_pressure"] != published[-1].flutter_dynamic_pressure


def test_least_squares_typed_over_a_recording_made_with_instruments(watched, capsys):
    path, published = watched
    document, line = analyze_json(capsys, str(path), "--no-instruments")
    assert line == ("analyze: the service's recorded settings, except --no-instruments typed "
                    "here (recorded --instruments)")
    assert document["flutter"]["dynamic_pressure"] != published[-1].flutter_dynamic_pressure


def test_another_model_typed_leaves_the_recorded_lag_roots_of_the_rational_one(watched,
                                                                               capsys):
    path, _ = watched
    document, line = analyze_json(capsys, str(path), "--model", "coupled")
    assert line.endswith("except --model coupled typed here (recorded --model rational)")
    assert document["model"] == "coupled"


def test_a_recording_without_settings_is_analysed_with_the_defaults_and_says_so(tmp_path,
                                                                                 capsys):
    run = jones_run(run_id="plain", n_steps=1200)
    path = tmp_path / "plain.mcap"
    with RecordingWriter(path) as writer:  # as `flutterscope record` writes: no settings
        writer.write_message("flutterscope/run/plain/info", run.info)
        for step, time, q, qdot, force, qddot in zip(*run.arrays(), strict=True):
            writer.write_message("flutterscope/run/plain/sample", pb.Sample(
                step=step, time=time, q=q, qdot=qdot, force=force, qddot=qddot))
    assert read_settings(path) is None
    document, line = analyze_json(capsys, str(path))
    assert line == (f"analyze: no tracker settings in {path} (only watch --record writes "
                    "them): analysed with the defaults; pass the service's options to match "
                    "its answer")
    defaults = analyze_recording(path, settings=TrackerSettings())
    assert document["flutter"]["dynamic_pressure"] == defaults.final.flutter_dynamic_pressure
    assert document["samples"] == 1200
    _, line = analyze_json(capsys, str(path), "--window", "2")
    assert line.endswith("the defaults except --window 2; pass the service's options to "
                         "match its answer")


def test_info_shows_the_options_the_service_was_started_with(watched, capsys):
    path, _ = watched
    assert main(["info", str(path)]) == 0
    line = capsys.readouterr().out.splitlines()[1]
    assert line == ("service settings (watch --record): --model rational --fixed-lags "
                    "0.05,0.2,0.6 --predict-every 250 --estimate-every 125 --tolerance 0.02 "
                    "--window 3 --prefilter 0 --instruments --window-fraction 0.25 "
                    "--predict-growth 0.25 --sweep density --grid-max-ratio 4 --drift-terms 0")


def test_recorded_options_the_typed_model_refuses_go_back_to_their_defaults():
    # A rational service with fixed roots and a prefilter, analysed with --model coupled:
    # neither recorded option applies to the coupled model (each would be refused).
    from flutterscope.cli import build_parser
    from flutterscope.cli.analyze import analysis_options, typed_options
    from flutterscope.wire import flutterscope_pb2 as pb

    settings = pb.TrackerSettings(model="rational", fixed_lags=[0.05, 0.2, 0.6],
                                  predict_every=250, estimate_every=125, tolerance=0.02,
                                  window=3, prefilter=3.0, instruments=True)
    options, typed = typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--model", "coupled"]))
    merged, _ = analysis_options(options, typed, settings)
    assert merged.model == "coupled"
    assert merged.fixed_lags is None and merged.prefilter == 0.0
    assert merged.instruments is False
    assert (merged.predict_every, merged.window) == (250, 3)  # the others as recorded
    kept, _ = analysis_options(*typed_options(build_parser().parse_args(
        ["analyze", "x.mcap", "--model", "mimo"])), settings)
    assert kept.fixed_lags is None and kept.prefilter == 3.0  # mimo takes a prefilter
    assert kept.instruments is False  # ... but not instruments


def test_analysis_reports_its_progress_up_to_every_sample_of_the_run(tmp_path):
    from flutterscope.online.analysis import BLOCK_SAMPLES

    # more samples than one block, so that progress comes in steps
    run = jones_run(run_id="progress", n_steps=2 * BLOCK_SAMPLES + 100)
    path = tmp_path / "progress.mcap"
    write_run(path, run)
    seen = []
    analyze_recording(path, settings=TrackerSettings(predict_growth=0.0),
                      on_progress=lambda done, total: seen.append((done, total)))
    assert {total for _, total in seen} == {run.n_steps}
    done = [count for count, _ in seen]
    assert done == [BLOCK_SAMPLES, 2 * BLOCK_SAMPLES, run.n_steps]


def test_dynamic_pressures_predict_the_exact_modes_of_the_simulated_section(tmp_path, capsys):
    # the Jones section's own eigenvalues at 0.3 x and 0.9 x its flutter dynamic pressure
    # (the run is at 0.5 x) are the reference; the predicted points are exact evaluations,
    # not read off the diagram's grid
    from tests.reference_systems import typical_section

    run = jones_run(run_id="points", n_steps=3000)
    path = tmp_path / "points.mcap"
    write_run(path, run)
    flutter = run.exact_flutter_dynamic_pressure
    pressures = [0.3 * flutter, 0.9 * flutter]
    document, _ = analyze_json(capsys, str(path), "--dynamic-pressures",
                               ",".join(f"{value!r}" for value in pressures))
    assert [point["dynamic_pressure"] for point in document["predicted"]] == pressures
    section = typical_section()
    for point in document["predicted"]:
        exact = section.structural_eigenvalues(point["dynamic_pressure"])
        order = np.argsort([mode["frequency"] for mode in point["modes"]])
        frequency = np.array([mode["frequency"] for mode in point["modes"]])[order]
        damping = np.array([mode["damping_ratio"] for mode in point["modes"]])[order]
        np.testing.assert_allclose(frequency, np.abs(exact.imag), rtol=2e-3)
        np.testing.assert_allclose(damping, -exact.real / np.abs(exact), atol=2e-3)
        for mode in point["modes"]:
            low, high = mode["damping_ratio_interval"]
            assert low <= mode["damping_ratio"] <= high
            low, high = mode["frequency_interval"]
            assert low < mode["frequency"] < high
    # the same model at convergence, when the run converged
    if document["converged_at_step"] is None:
        assert document["predicted_at_convergence"] is None
    else:
        assert len(document["predicted_at_convergence"]) == len(pressures)
    # the text output has the same table
    assert main(["analyze", str(path), "--dynamic-pressures", f"{pressures[1]!r}"]) == 0
    text = capsys.readouterr().out
    first = document["predicted"][1]["modes"][0]
    assert f"{pressures[1]:.6g} Pa: mode 0" in text
    assert f"{first['frequency']:.6g} rad/s" in text


@pytest.mark.parametrize(("option", "message"), [
    (["--dynamic-pressures", "1000,-5"],
     "--dynamic-pressures: expected dynamic pressures > 0 [Pa] separated by commas; found "
     "'1000,-5'"),
    (["--atmosphere", "1000"],
     "--atmosphere: expected altitude=ALT_M, a geopotential altitude in [0, 11000] m (the ISA "
     "troposphere); found '1000'")], ids=["dynamic-pressures", "atmosphere"])
def test_dynamic_pressures_and_atmosphere_are_checked_in_one_line(option, message, tmp_path,
                                                                  capsys):
    # before the file is looked at (none.mcap does not exist), and without the usage
    assert main(["analyze", str(tmp_path / "none.mcap"), *option]) == 2
    assert capsys.readouterr().err == f"flutterscope analyze: error: {message}\n"
