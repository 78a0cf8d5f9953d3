"""Live, replayed and offline analyses of the same samples give identical predictions, and
``flutterscope analyze --json`` prints the document of docs/commands.md (analyze)."""

import json
import threading
from dataclasses import replace

import numpy as np
import pytest
from flutterscope.adapters.replay import replay
from flutterscope.cli import build_parser, main
from flutterscope.cli.tracker_options import settings_from_arguments
from flutterscope.files.recording import RecordingWriter, analyze_recording, read_recording
from flutterscope.live.service import WatchService
from flutterscope.online.records import PredictionRecord
from flutterscope.online.settings import TrackerSettings
from flutterscope.wire.convert import settings_message
from flutterscope.wire.session import free_port, open_session

from tests.reference_systems import exact_velocity_sweep_flutter, typical_section
from tests.service_runs import PublishedRun, growing_schedule, jones_run, serve_until, write_run

# The default growing prediction schedule (25 to 500 samples apart), estimates every 500.
TRACKING = TrackerSettings(predict_every=500, predict_growth=0.125, estimate_every=500,
                           window=3)
CADENCE_ARGUMENTS = ["--predict-every", "500", "--predict-growth", "0.125", "--estimate-every",
                     "500", "--window", "3"]
# Generic roots, not the simulated section's own (0.0455, 0.3).
FIXED_LAGS = "0.05,0.2,0.6"


def follow(port, start_source, run_id, recorder=None, options=TRACKING):
    """Serve on a router at ``port`` until ``run_id`` has left; return its predictions."""
    predictions = []

    def collect(name, record):
        if name == run_id and isinstance(record, PredictionRecord):
            predictions.append(record)

    with open_session(role="router", port=port) as session, \
            WatchService(session, stop_when="never", settings=options,
                         recorder=recorder, on_record=collect) as service:
        source = start_source()
        serve_until(service, lambda: run_id in service.finished)
        source.join(30)
    return predictions


def record_live(directory, options, *, record_settings=False):
    """A live run followed by the service with ``options``, recorded (with the settings first,
    as ``watch --record`` writes them, when ``record_settings``): (run, path, predictions)."""
    run = jones_run(run_id="same", n_steps=2200)
    path = directory / "live.mcap"
    port = free_port()

    def start():
        publisher = PublishedRun(run, port, pace=1e9)
        publisher.start()
        return publisher

    with RecordingWriter(path) as writer:
        if record_settings:
            writer.write_settings(settings_message(options))
        predictions = follow(port, start, "same", recorder=writer, options=options)
    return run, path, predictions


@pytest.fixture(scope="module")
def live_recording(tmp_path_factory):
    return record_live(tmp_path_factory.mktemp("live"), TRACKING)


@pytest.fixture(scope="module")
def fixed_lag_recording(tmp_path_factory):
    """The service started as ``flutterscope watch --fixed-lags ...`` would be."""
    args = build_parser().parse_args(["watch", "--fixed-lags", FIXED_LAGS, *CADENCE_ARGUMENTS])
    return record_live(tmp_path_factory.mktemp("fixed"), settings_from_arguments(args))


@pytest.fixture(scope="module")
def velocity_recording(tmp_path_factory):
    """The service started as ``flutterscope watch --sweep velocity ...`` would be."""
    args = build_parser().parse_args(["watch", "--sweep", "velocity", *CADENCE_ARGUMENTS])
    return record_live(tmp_path_factory.mktemp("velocity"), settings_from_arguments(args),
                       record_settings=True)


def assert_identical(these, those):
    assert [p.step for p in these] == [p.step for p in those]
    for one, other in zip(these, those, strict=True):
        assert one.flutter_dynamic_pressure == other.flutter_dynamic_pressure
        assert one.flutter_interval == other.flutter_interval
        np.testing.assert_array_equal(one.damping_ratio, other.damping_ratio)
        np.testing.assert_array_equal(one.damping_ratio_low, other.damping_ratio_low)
        np.testing.assert_array_equal(one.damping_ratio_high, other.damping_ratio_high)
        np.testing.assert_array_equal(one.frequency, other.frequency)
        assert one.converged == other.converged
        assert one.sweep == other.sweep


def test_offline_analysis_of_the_recording_repeats_the_live_predictions(live_recording):
    run, path, live = live_recording
    # the schedule, then the last sample's
    assert [p.step for p in live] == [*growing_schedule(run.n_steps), run.n_steps - 1]
    offline = analyze_recording(path, settings=TRACKING)
    assert_identical(offline.predictions, live)
    assert offline.samples == run.n_steps and offline.n_gaps == 0


def test_a_replay_of_the_recording_gets_the_same_predictions_from_the_service(live_recording):
    _, path, live = live_recording
    port = free_port()

    def start():
        def publish():
            with open_session(role="client", port=port) as session:
                replay(path, session, speed=None)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        return thread

    replayed = follow(port, start, "same")
    assert_identical(replayed, live)


def test_the_recording_holds_the_service_outputs_beside_the_run(live_recording):
    _, path, live = live_recording
    channels = [message.channel for message in read_recording(path)]
    assert channels.count("sample") == 2200
    assert channels.count("prediction") == len(live)
    assert channels.count("info") == 1


def test_the_recorded_predictions_carry_the_live_bands_point_by_mode(live_recording):
    # The wire layout of fields 17-20: n_points x n_modes row-major, like damping_ratio.
    _, path, live = live_recording
    recorded = [m.message for m in read_recording(path) if m.channel == "prediction"]
    assert [m.step for m in recorded] == [p.step for p in live]
    assert [m.flutter_point_only for m in recorded] == [p.flutter_point_only for p in live]
    assert any(p.flutter_point_only for p in live) and not live[-1].flutter_point_only
    for message, record in zip(recorded, live, strict=True):
        shape = record.damping_ratio.shape
        for field in ("damping_ratio", "damping_ratio_low", "damping_ratio_high",
                      "frequency", "frequency_low", "frequency_high"):
            np.testing.assert_array_equal(
                np.reshape(getattr(message, field), shape), getattr(record, field))
        if record.flutter_point_only:  # between two diagrams: no grid
            assert shape[0] == 0 and message.HasField("flutter_dynamic_pressure_low")
            continue
        assert message.damping_ratio_low[-1] < message.damping_ratio[-1] \
            < message.damping_ratio_high[-1]
        assert message.frequency_low[-1] < message.frequency[-1] < message.frequency_high[-1]


def test_analyze_json_prints_the_issue_document(live_recording, capsys):
    run, path, live = live_recording
    assert main(["analyze", str(path), "--json", *CADENCE_ARGUMENTS]) == 0
    document = json.loads(capsys.readouterr().out)
    assert list(document) == ["run_id", "samples", "model", "dynamic_pressure", "identifiable",
                              "current", "sweep", "flutter", "converged_at_step",
                              "diverged_at_step", "flutter_at_convergence", "points",
                              "reason", "reference"]
    assert document["sweep"] == "density"
    assert document["run_id"] == "same" and document["samples"] == 2200
    assert document["model"] == "rational" and document["identifiable"] is True
    assert document["dynamic_pressure"] == run.info.dynamic_pressure
    assert [set(mode) for mode in document["current"]] == [{"frequency", "damping_ratio"}] * 2
    flutter = document["flutter"]
    assert set(flutter) == {"dynamic_pressure", "velocity", "density", "frequency", "mode",
                            "interval"}
    # along the run's velocity, the density varied
    assert flutter["velocity"] == run.info.velocity
    assert flutter["density"] == pytest.approx(
        2 * flutter["dynamic_pressure"] / run.info.velocity**2, rel=1e-12)
    assert flutter["dynamic_pressure"] == live[-1].flutter_dynamic_pressure
    assert flutter["dynamic_pressure"] == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                        rel=0.01)
    low, high = flutter["interval"]
    assert low < flutter["dynamic_pressure"] < high
    assert document["converged_at_step"] in [p.step for p in live if p.converged][:1]
    assert document["reason"] == live[-1].reason
    # what the simulation knew: its exact flutter point and current modes (reference_systems)
    reference = document["reference"]
    assert list(reference) == ["dynamic_pressure", "kind", "velocity", "current"]
    assert reference["kind"] == "flutter" and reference["velocity"] == run.info.velocity
    assert reference["dynamic_pressure"] == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                          rel=1e-9)
    assert [mode["frequency"] for mode in reference["current"]] == pytest.approx(
        [mode["frequency"] for mode in document["current"]], rel=0.01)
    # info --json gives the run the same block
    assert main(["info", str(path), "--json"]) == 0
    (summary,) = json.loads(capsys.readouterr().out)["runs"]
    assert summary["reference"] == reference
    # the diagram: the flutter branch's damping changes sign across the flutter point
    pressures = np.array([point["dynamic_pressure"] for point in document["points"]])
    damping = np.array([point["modes"][flutter["mode"]]["damping_ratio"]
                        for point in document["points"]])
    above = np.searchsorted(pressures, flutter["dynamic_pressure"])
    assert damping[above - 1] > 0 > damping[above]


def test_analyze_prints_the_runs_exact_flutter_point_and_the_error_against_it(live_recording,
                                                                              capsys):
    run, path, live = live_recording
    assert main(["analyze", str(path), *CADENCE_ARGUMENTS]) == 0
    lines = capsys.readouterr().out.splitlines()
    exact = run.exact_flutter_dynamic_pressure
    error = 100 * (live[-1].flutter_dynamic_pressure / exact - 1)
    assert f"  exact flutter (from the run's RunInfo) at {exact:.6g} Pa, predicted " \
           f"{error:+.3g} %" in lines


def test_analyze_plots_the_last_prediction_with_its_damping_bands(live_recording, tmp_path,
                                                                   capsys):
    import matplotlib.image

    _, path, _ = live_recording
    figure = tmp_path / "diagram.png"
    assert main(["analyze", str(path), "--plot", str(figure), *CADENCE_ARGUMENTS]) == 0
    assert f"analyze: wrote {figure}" in capsys.readouterr().err
    height, width, _ = matplotlib.image.imread(figure).shape
    assert height > 400 and width > 400
    for wrong, message in ((tmp_path / "no such folder" / "diagram.png", "does not exist"),
                           (tmp_path / "diagram", "expected a file name ending in one of"),
                           (tmp_path / "diagram.xyz", "expected a file name ending in one of"),
                           (tmp_path, "expected a file name ending in one of")):
        assert main(["analyze", str(path), "--plot", str(wrong), *CADENCE_ARGUMENTS]) == 2
        error = capsys.readouterr().err
        assert message in error and "analyze: the service's" not in error  # before analysing
    assert sorted(tmp_path.iterdir()) == [figure]  # nothing else written


def test_analyze_says_why_it_draws_no_diagram_for_an_unidentified_run(tmp_path, capsys):
    path = tmp_path / "short.mcap"
    write_run(path, jones_run(run_id="short", n_steps=20))
    figure = tmp_path / "diagram.png"
    assert main(["analyze", str(path), "--plot", str(figure)]) == 1
    assert "no diagram to plot" in capsys.readouterr().err
    assert not figure.exists()


def test_analyze_says_where_a_response_grown_beyond_the_fit_diverged(tmp_path, capsys):
    # A response that grows past ~1e154 would overflow the least-squares information matrix
    # (a run far above its flutter point), and well before that the factor's inverse depends
    # on the floating-point kernel: identification ends where the response has grown a
    # millionfold, said as a result, whatever the CPU.
    from flutterscope.online.tracker import DIVERGENCE_GROWTH, DIVERGENCE_REFERENCE_SAMPLES

    path = tmp_path / "diverged.mcap"
    run = jones_run(run_id="diverged", n_steps=1200)
    def growth(step):
        return 10.0 ** (0.4 * np.maximum(step - 600, 0))  # 1e200 at step 1100

    write_run(path, run, scale=growth)
    with np.errstate(all="ignore"):
        assert main(["analyze", str(path), "--predict-every", "100", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    steps, _, q, *_ = run.arrays()
    amplitude = np.max(np.abs(q) * growth(steps)[:, None], axis=1)
    early = amplitude[np.flatnonzero(amplitude > 0)[:DIVERGENCE_REFERENCE_SAMPLES]].max()
    expected = int(np.flatnonzero(amplitude > DIVERGENCE_GROWTH * early)[0])
    assert 600 < expected < 620 and document["diverged_at_step"] == expected
    assert document["samples"] == expected  # identified up to the step before
    assert main(["analyze", str(path), "--predict-every", "100"]) == 0
    assert f"the response diverged at step {expected} (" in capsys.readouterr().out


def test_analyze_names_the_runs_when_the_file_has_several_and_none_was_chosen(tmp_path, capsys):
    path = tmp_path / "two.mcap"
    with RecordingWriter(path) as writer:
        for run_id in ("first", "second"):
            run = jones_run(run_id=run_id, n_steps=20)
            writer.write_message(f"flutterscope/run/{run_id}/info", run.info)
    assert main(["analyze", str(path)]) == 2
    assert "holds 2 runs ['first', 'second']: choose one with --run" in capsys.readouterr().err


def test_analyze_with_the_services_fixed_lags_repeats_its_live_answer(fixed_lag_recording,
                                                                      capsys):
    run, path, live = fixed_lag_recording
    assert main(["analyze", str(path), "--json", "--fixed-lags", FIXED_LAGS,
                 *CADENCE_ARGUMENTS]) == 0
    flutter = json.loads(capsys.readouterr().out)["flutter"]
    assert flutter["dynamic_pressure"] == live[-1].flutter_dynamic_pressure
    assert flutter["interval"] == list(live[-1].flutter_interval)
    assert flutter["dynamic_pressure"] == pytest.approx(run.exact_flutter_dynamic_pressure,
                                                        rel=0.01)
    offline = analyze_recording(path, settings=replace(TRACKING, fixed_lags=(0.05, 0.2, 0.6)))
    assert_identical(offline.predictions, live)


def test_the_fixed_lag_option_changes_the_answer_so_analyze_must_use_the_same(
        fixed_lag_recording, live_recording):
    _, fixed_path, fixed_live = fixed_lag_recording
    _, _, estimated_live = live_recording
    # The same samples (same seed, same run) give another answer with estimated roots.
    assert fixed_live[-1].flutter_dynamic_pressure != estimated_live[-1].flutter_dynamic_pressure
    estimated_offline = analyze_recording(fixed_path, settings=TRACKING)
    assert estimated_offline.final.flutter_dynamic_pressure == \
        estimated_live[-1].flutter_dynamic_pressure


def test_analyze_with_the_coupled_model_reports_the_current_modes_it_identified(tmp_path,
                                                                              capsys):
    # The coupled model predicts no other condition, but its current modes are an answer:
    # analyze gives them (text and --json) beside the exact ones of the run's RunInfo.
    path = tmp_path / "impulse.mcap"
    assert main(["sim", "typical-section", "--set", "theodorsen=jones", "--lags", "0.0455,0.3",
                 "--dynamic-pressure", "0.03", "--excitation", "impulse", "--steps", "3000",
                 "--record", str(path), "--run-id", "impulse"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(path), "--model", "coupled", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert not document["identifiable"] and document["flutter"] is None
    (info,) = [m.message for m in read_recording(path) if m.channel == "info"]
    assert len(document["current"]) == 2
    # the pitch mode (the lightly damped one) to 0.1 %; the plunge mode, damped 28 % at a
    # lag-state-coupled condition, is what this model resolves worst (docs/accuracy.md)
    assert document["current"][1]["frequency"] == pytest.approx(info.reference_frequency[1],
                                                                rel=1e-3)
    assert main(["analyze", str(path), "--model", "coupled"]) == 0
    out = capsys.readouterr().out
    assert "identifiable: current modes only" in out
    assert f"(exact, from the run's RunInfo: {info.reference_frequency[1]:.6g} rad/s" in out


def test_analyze_reports_the_answer_at_convergence_when_the_last_one_differs(tmp_path,
                                                                             capsys):
    # Above flutter (reference 0.0391 Pa) the growing mode swamps the forcing and the last
    # prediction is unidentifiable; the one the run converged on came before that.
    path = tmp_path / "above.mcap"
    assert main(["sim", "typical-section", "--dynamic-pressure", "0.042", "--steps", "3000",
                 "--record", str(path), "--run-id", "above"]) == 0
    capsys.readouterr()
    assert main(["analyze", str(path), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    (info,) = [m.message for m in read_recording(path) if m.channel == "info"]
    assert document["flutter"] is None and document["converged_at_step"] is not None
    at_convergence = document["flutter_at_convergence"]["dynamic_pressure"]
    assert at_convergence == pytest.approx(info.reference_flutter_dynamic_pressure, rel=0.01)
    assert main(["analyze", str(path)]) == 0
    density = 2 * at_convergence / info.velocity**2
    assert (f"converged at step {document['converged_at_step']}, on flutter at V = "
            f"{info.velocity:.4g} m/s, density varied: rho = {density:.4g} kg/m^3, q = "
            f"{at_convergence:.6g} Pa") in capsys.readouterr().out


def test_a_velocity_sweep_live_is_repeated_offline_and_finds_the_fixed_density_flutter_point(
        velocity_recording, live_recording, capsys):
    run, path, live = velocity_recording
    offline = analyze_recording(path, settings=replace(TRACKING, sweep="velocity"))
    assert_identical(offline.predictions, live)
    assert {p.sweep for p in live} == {"velocity"}
    recorded = [m.message for m in read_recording(path) if m.channel == "prediction"]
    assert {m.sweep for m in recorded} == {"velocity"}
    # Jones' incompressible section: at the run's density, velocity varied, the exact
    # flutter point is elsewhere than along its velocity, and the prediction finds it
    density = run.info.density
    exact = exact_velocity_sweep_flutter(typical_section(), density,
                                         20 * run.exact_flutter_dynamic_pressure)
    assert abs(exact / run.exact_flutter_dynamic_pressure - 1) > 0.05
    assert live[-1].flutter_dynamic_pressure == pytest.approx(exact, rel=0.01)
    # the stop's reason says along what its flutter point is
    stop = next(p for p in live if p.converged)
    assert stop.reason.endswith(
        f"(at the run's density {density:.4g} kg/m^3 with the velocity varied: V = "
        f"{np.sqrt(2 * stop.flutter_dynamic_pressure / density):.4g} m/s)")
    # the same samples along the density: another answer (the density sweep's)
    assert live_recording[2][-1].flutter_dynamic_pressure != live[-1].flutter_dynamic_pressure
    # analyze takes the sweep from the recording and says it
    assert main(["analyze", str(path), "--json", *CADENCE_ARGUMENTS]) == 0
    document = json.loads(capsys.readouterr().out)
    flutter = document["flutter"]
    assert document["sweep"] == "velocity" and flutter["density"] == density
    assert flutter["dynamic_pressure"] == live[-1].flutter_dynamic_pressure
    assert flutter["velocity"] == pytest.approx(np.sqrt(2 * exact / density), rel=0.01)
    assert main(["analyze", str(path), *CADENCE_ARGUMENTS]) == 0
    captured = capsys.readouterr()
    assert (f"  flutter at rho = {density:.4g} kg/m^3, velocity varied: V = "
            f"{flutter['velocity']:.4g} m/s, q = {flutter['dynamic_pressure']:.6g} Pa"
            in captured.out)
    assert "--sweep velocity: the velocity sweep assumes the aerodynamics do not change " \
           "with Mach number" in captured.err
    # the RunInfo's exact answer is along the density: no error against another sweep's
    reference = run.info.reference_flutter_dynamic_pressure
    assert reference == pytest.approx(run.exact_flutter_dynamic_pressure, rel=1e-9)
    assert (f"  exact flutter (from the run's RunInfo) at {reference:.6g} Pa, along the "
            f"density sweep at V = {run.info.velocity:.4g} m/s: not comparable with this "
            "velocity sweep's flutter point") in captured.out.splitlines()


def test_analyze_json_says_why_a_free_decay_is_not_identifiable(tmp_path, capsys):
    # A script over many recordings tells a free decay from too few samples by the reason
    # (the text output's "no flutter predicted (...)"), which the document carries.
    path = tmp_path / "decay.mcap"
    assert main(["sim", "wing-section", "--dynamic-pressure", "3000", "--excitation",
                 "impulse", "--steps", "3000", "--record", str(path)]) == 0
    capsys.readouterr()
    assert main(["analyze", str(path), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert main(["analyze", str(path)]) == 0
    text = capsys.readouterr().out
    assert document["identifiable"] is False and document["flutter"] is None
    assert "free decay" in document["reason"]
    assert f"no flutter predicted ({document['reason']})" in text
    # the RunInfo's answer, as the text gives it: the section flutters
    assert document["reference"]["kind"] == "flutter"
    assert f"exact flutter (from the run's RunInfo) at " \
           f"{document['reference']['dynamic_pressure']:.6g} Pa" in text


def test_analyze_reads_the_first_of_two_runs_under_one_id_as_info_and_replay_do(
        tmp_path, caplog):
    # a run started again with the same id and another RunInfo: the first run alone, the
    # same RunInfo again (a late joiner's query answered) within it not a new run
    import logging

    from flutterscope.files.recording import summarize_recording
    from flutterscope.wire.codec import make_sample

    first, again = jones_run(run_id="same", n_steps=600), jones_run(run_id="same", n_steps=600,
                                                                     seed=2)
    again.info.model_name = "started again"
    alone, both = tmp_path / "alone.mcap", tmp_path / "both.mcap"
    write_run(alone, first)
    with RecordingWriter(both) as writer:
        for run in (first, again):
            writer.write_message("flutterscope/run/same/info", run.info)
            for step, sample_time, q, qdot, force, qddot in zip(*run.arrays(), strict=True):
                writer.write_message("flutterscope/run/same/sample",
                                     make_sample(int(step), float(sample_time), q, qdot, qddot,
                                                 force))
                if step == 300:
                    writer.write_message("flutterscope/run/same/info", run.info)
    assert [(summary.repeat, summary.counts) for summary in summarize_recording(both)] == [
        (0, {"info": 2, "sample": 600}), (1, {"info": 2, "sample": 600})]
    options = TrackerSettings(predict_every=200, estimate_every=200)
    with caplog.at_level(logging.WARNING, logger="flutterscope.online.analysis"):
        result = analyze_recording(both, settings=options)
    assert [r.getMessage() for r in caplog.records if r.name == "flutterscope.online.analysis"
            ] == ["run 'same': a second RunInfo in the recording; analysing the first "
                  "stretch only"]
    reference = analyze_recording(alone, settings=options)
    assert result.samples == reference.samples == 600
    assert result.rejections == {"duplicate_info": 1}  # the RunInfo at step 300
    assert result.to_json() == reference.to_json()
