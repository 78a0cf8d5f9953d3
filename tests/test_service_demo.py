"""`flutterscope demo`, the main job, end to end on loopback (no viewer window: .rrd only)."""

import contextlib
import dataclasses
import io
import json
import math
import re

import numpy as np
import pytest
from flutterscope.cli import main
from flutterscope.files.recording import read_recording, read_settings
from flutterscope.wire import flutterscope_pb2 as pb
from rerun.chunk import RrdReader

MAX_STEPS = 60000


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    output, errors = io.StringIO(), io.StringIO()
    # A limit far beyond the stop (~2,500 steps): under load the service can fall seconds
    # behind the paced run, and the STOP must still come before the run's end (12,000 steps
    # at 1,500 steps/s ran out on a machine at load 15 before the service had converged).
    with contextlib.redirect_stdout(output), contextlib.redirect_stderr(errors):
        status = main(["demo", "--runs-dir", str(runs), "--viewer", "none", "--max-steps",
                       str(MAX_STEPS), "--pace", "1500"])
    (directory,) = runs.iterdir()
    return status, directory, output.getvalue(), errors.getvalue()


def test_demo_stops_early_within_one_percent_and_leaves_its_files(demo):
    status, directory, *_ = demo
    assert status == 0
    assert {path.name for path in directory.iterdir()} == {"recording.mcap", "view.rrd",
                                                            "flutter.png"}
    messages = list(read_recording(directory / "recording.mcap"))
    (info,) = [m.message for m in messages if m.channel == "info"]
    exact = info.reference_flutter_dynamic_pressure
    assert info.dynamic_pressure == pytest.approx(0.5 * exact)
    # an engineer's numbers: sea-level air, a 1.5 m chord, modes of a few Hz, flutter at
    # about 10.9 kPa (EAS 133 m/s)
    assert info.density == pytest.approx(1.225, rel=1e-3) and info.velocity == 94.25
    assert info.reference_length == 0.75
    assert 3 < min(info.reference_frequency) / (2 * math.pi) < max(
        info.reference_frequency) / (2 * math.pi) < 10
    assert exact == pytest.approx(10882, rel=1e-3)
    (control,) = [m.message for m in messages if m.channel == "control"]
    assert control.action == pb.Control.STOP
    samples = [m.message.step for m in messages if m.channel == "sample"]
    assert samples == list(range(len(samples))) and len(samples) < MAX_STEPS
    final = [m.message for m in messages if m.channel == "prediction"][-1]
    assert final.flutter_dynamic_pressure == pytest.approx(exact, rel=0.01)


def test_demo_view_holds_the_run_and_its_flutter_diagram(demo):
    _, directory, *_ = demo
    entities = {chunk.entity_path for chunk in RrdReader(directory / "view.rrd").stream()}
    run = f"/runs/{directory.name}"
    for entity in ("signals/q/plunge_h", "estimate/frequency/pitch_theta",
                   "diagram/damping/branches", "diagram/damping/flutter_point",
                   "flutter/estimate", "status/summary"):
        assert f"{run}/{entity}" in entities
    # one flutter estimate row per Prediction with a flutter point the service published,
    # the last one too (it was logged twice)
    estimates = [chunk.to_record_batch() for chunk in
                 RrdReader(directory / "view.rrd").stream().to_chunks()
                 if chunk.entity_path == f"{run}/flutter/estimate"]
    steps = [step for batch in estimates if "step" in batch.schema.names
             for step in batch.column(batch.schema.names.index("step")).to_pylist()]
    predictions = [m.message.step for m in read_recording(directory / "recording.mcap")
                   if m.channel == "prediction"
                   and m.message.HasField("flutter_dynamic_pressure")]
    assert steps == predictions
    # each prediction after the STOP says its own flutter point, not the STOP's text
    messages = list(read_recording(directory / "recording.mcap"))
    (control,) = [m.message for m in messages if m.channel == "control"]
    for prediction in (m.message for m in messages if m.channel == "prediction"):
        if prediction.step > control.step:
            assert prediction.reason.startswith(f"converged at step {control.step}; this "
                                                "prediction: ")


def test_demo_prints_predicted_against_exact_and_the_steps_used(demo):
    out, errors = demo[2:]
    # the answer the service stopped on, at the step it converged at
    stop = re.search(r"converged at step (\d+)", out).group(1)
    assert re.search(rf"predicted at the stop \(step {stop}\)\s+1\d{{4}}(\.\d+)?\s+[+-]0\.\d+%",
                     out)
    assert re.search(r"flutter frequency at the stop \[Hz\]\s+6\.\d+", out)
    assert re.search(r"flutter EAS at the stop \[m/s\]\s+133\.\d+", out)
    assert re.search(rf"steps used: \d+ of {MAX_STEPS} \(converged at step \d+, stopped early",
                     out)
    # the progress bar is drawn on a terminal only: none of its frames in a log
    assert "\r" not in out + errors and "identified" not in errors


def test_the_demo_view_renders_with_the_flutter_diagram_in_its_room(demo, tmp_path):
    # The native viewer itself renders the demo's view.rrd (headless, software Vulkan) and
    # writes its screenshot: the picture an aeroelastician following the run sees at its end.
    from flutterscope.live.screenshot import missing_tools, screenshot
    from flutterscope.live.viewer import FLUTTER_COLOUR, mode_colour
    from matplotlib.image import imread

    reason = missing_tools()
    if reason is not None:
        pytest.skip(reason)
    _, directory, *_ = demo
    image = imread(screenshot(directory / "view.rrd", tmp_path / "view.png"))[:, :, :3]
    height, width, _ = image.shape
    assert (width, height) == (1600, 900)
    # not blank: many colours, and a spread of brightness
    assert image.std() > 0.05
    assert len(np.unique((image[::2, ::2] * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 500

    def pixels(region, colour):
        distance = np.abs(region * 255 - np.asarray(colour, dtype=float)).max(axis=2)
        return int((distance < 12).sum())

    # The diagram's room is the left 3/5, damping above frequency: each half of it holds both
    # branches and the red flutter point with its line, below the title bars.
    left = image[int(0.05 * height):, : int(0.58 * width)]
    top, bottom = left[: left.shape[0] // 2], left[left.shape[0] // 2 :]
    for panel in (top, bottom):
        for mode in (0, 1):
            assert pixels(panel, mode_colour(mode)) > 500
        assert pixels(panel, FLUTTER_COLOUR) > 125
    # the status at the top of the right room has its text (an empty one reads "(empty)"
    # in grey, a few dozen pixels): light text on the dark panel, no notice over it
    status = image[int(0.1 * height):int(0.22 * height), int(0.61 * width):]
    assert int((status.max(axis=2) > 0.7).sum()) > 1250
    # the top right corner, where the viewer's notices appear, is the panel's own dark
    # (a notice there is a grey box over a tenth of the status at least)
    corner = image[int(0.045 * height):int(0.11 * height), int(0.80 * width):int(0.99 * width)]
    assert (corner.max(axis=2) > 0.1).mean() < 0.05
    # the right 2/5 holds no diagram: its red is the flutter estimate's thin line only
    right = image[int(0.05 * height):, int(0.62 * width):]
    assert pixels(right, FLUTTER_COLOUR) < pixels(top, FLUTTER_COLOUR)


def test_analyze_repeats_a_demo_with_fixed_roots_and_a_velocity_sweep_from_its_settings(
        tmp_path, capsys):
    # The demo records its identification settings as `watch --record` does, so `analyze`
    # with no option repeats it, fixed roots and sweep included (the defaults would estimate
    # the roots and vary the density).
    output = io.StringIO()
    with contextlib.redirect_stdout(output):
        assert main(["demo", "--runs-dir", str(tmp_path), "--viewer", "none", "--max-steps",
                     str(MAX_STEPS), "--pace", "3000", "--fixed-lags", "0.05,0.2,0.6",
                     "--sweep", "velocity"]) == 0
    (directory,) = tmp_path.iterdir()
    path = directory / "recording.mcap"
    settings = read_settings(path)
    assert tuple(settings.fixed_lags) == (0.05, 0.2, 0.6) and settings.sweep == "velocity"
    live = [m.message for m in read_recording(path) if m.channel == "prediction"][-1]
    assert live.sweep == "velocity"
    capsys.readouterr()
    assert main(["analyze", str(path), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    flutter = document["flutter"]
    assert document["sweep"] == "velocity"
    assert flutter["dynamic_pressure"] == live.flutter_dynamic_pressure
    # the demo's exit status says the stop came within 1 % of the simulated system's exact
    # flutter point along the velocity at the run's (sea-level) density; p-k on the Jones
    # table, another method, agrees with it, and it is not the density sweep's 10.9 kPa
    out = output.getvalue()
    exact = float(re.search(r"exact \(simulated system\)\s+(\S+)", out).group(1))
    pk = float(re.search(r"p-k on the Jones table\s+(\S+)", out).group(1))
    assert pk == pytest.approx(exact, rel=1e-4) and abs(exact / 10882 - 1) > 0.05
    assert flutter["density"] == pytest.approx(1.225, rel=1e-3)
    assert flutter["velocity"] == pytest.approx(math.sqrt(2 * exact / 1.225), rel=0.01)
    assert ("(the flutter points at the run's density 1.225 kg/m^3 with the velocity varied: "
            "V = ") in out


def test_a_simulation_that_dies_before_announcing_its_run_ends_the_wait_with_its_error(
        tmp_path):
    import argparse
    import threading

    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.cli import demo
    from flutterscope.cli.tracker_options import settings_from_arguments
    from flutterscope.files.cases import build_case
    from flutterscope.model.rfa import fit_roger

    model = build_case("typical-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=list(demo.JONES_LAGS)).aerodynamics
    simulation = SimulationRun(
        model, aerodynamics,
        SimulationSettings(dynamic_pressure=0.1 * model.dynamic_pressure, n_steps=100),
        run_id="dies",
    )
    simulation.info.dt = -1.0  # the publisher refuses this RunInfo before announcing the run
    args = argparse.Namespace(viewer="none", max_steps=100, pace=1000.0)
    outcome = {}
    waiting = threading.Thread(
        target=lambda: outcome.update(demo._run_system(
            simulation, tmp_path, args, settings_from_arguments(argparse.Namespace()))),
        daemon=True,
    )
    waiting.start()
    waiting.join(60)  # it waited for good before
    assert not waiting.is_alive()
    assert outcome["tracker"] is None and outcome["steps"] == 0
    assert "RunInfo.dt: expected a finite number > 0 [s]; found -1.0" in str(outcome["error"])


def test_the_progress_of_a_flutter_point_at_no_air_has_no_relative_width():
    # a force with the wrong sign on an undamped structure predicts flutter at 0 Pa
    from flutterscope.cli.demo import progress_text
    from flutterscope.online.records import PredictionRecord

    no_grid = np.zeros((0, 2))
    record = PredictionRecord(
        step=99, time=1.0, model_name="rational", dynamic_pressure=np.zeros(0),
        damping_ratio=no_grid, frequency=no_grid, damping_ratio_low=no_grid,
        damping_ratio_high=no_grid, frequency_low=no_grid, frequency_high=no_grid,
        flutter_dynamic_pressure=0.0, flutter_interval=(0.0, 0.0),
        flutter_frequency=1.0, flutter_mode=0, current_frequency=np.ones(2),
        current_damping_ratio=np.zeros(2), identifiable=True, converged=False, reason="")
    assert progress_text(record) == "flutter 0 Pa"
    assert progress_text(dataclasses.replace(record, flutter_dynamic_pressure=100.0,
                                             flutter_interval=(99.0, 101.0))) == (
        "flutter 100 Pa +-1 %")


def test_the_demo_refuses_bah_in_one_line_with_the_reason_before_any_run(tmp_path, capsys):
    # bah's rigid-body modes leave the regressor rank-deficient (the walkthrough's run: 58 of
    # 60 directions): the demo refuses it with why instead of running 20,000 steps for exit 1
    assert main(["demo", "--case", "bah", "--runs-dir", str(tmp_path), "--viewer", "none"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("flutterscope demo: error: --case: expected a case the demo "
                           "simulates (agard-445.6, typical-section, wing-section); found 'bah'")
    assert "rigid-body modes" in line
    assert list(tmp_path.iterdir()) == []
