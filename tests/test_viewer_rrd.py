"""The live view written to an .rrd and read back with rerun's own reader."""

import re
from pathlib import Path

import numpy as np
import pytest
from flutterscope.live.viewer import (
    BAND_ALPHA,
    WIDTH,
    LiveView,
    _RunLayout,
    blueprint,
    nice_ticks,
    status_markdown,
    tick_labels,
)
from flutterscope.live.viewer_sinks import ViewerTarget, parse_viewer_target
from rerun.chunk import RrdReader

MODES = ("plunge", "pitch")
COMMANDS_PAGE = Path(__file__).resolve().parents[1] / "docs" / "commands.md"


def chunks_by_entity(path):
    table = {}
    for chunk in RrdReader(path).stream().to_chunks():
        table.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return table


def column(batches, name):
    values = []
    for batch in batches:
        if name in batch.schema.names:
            values += batch.column(batch.schema.names.index(name)).to_pylist()
    return values


@pytest.fixture
def written_view(tmp_path):
    path = tmp_path / "view.rrd"
    view = LiveView.open(ViewerTarget(kind="save", path=path), min_prediction_interval=0.0)
    view.add_run("r1", MODES, 0.5, reference_frequency=np.array([0.4, 0.9]),
                 reference_damping_ratio=np.array([0.02, 0.05]),
                 reference_flutter_dynamic_pressure=1.0)
    step = np.arange(200)
    time_s = 0.1 * step
    q = np.column_stack([np.sin(time_s), np.cos(time_s)])
    view.log_samples("r1", step, time_s, q, 2.0 * q)
    view.log_estimate("r1", 199, 19.9, np.array([0.41, 0.88]), np.array([0.021, 0.049]),
                      identifiable=True)
    grid = np.linspace(0.0, 2.0, 21)
    damping = np.column_stack([0.02 - 0.02 * grid, 0.05 + 0.0 * grid])
    frequency = np.column_stack([0.4 + 0.1 * grid, 0.9 - 0.1 * grid])
    band = (damping - 0.01 * grid[:, None], damping + 0.01 * grid[:, None])
    frequency_band = (frequency - 0.02 * grid[:, None], frequency + 0.02 * grid[:, None])
    view.log_prediction("r1", 199, 19.9, dynamic_pressure=grid, damping_ratio=damping,
                        damping_band=band, frequency_band=frequency_band,
                        frequency=frequency, flutter_dynamic_pressure=1.0,
                        flutter_interval=(0.98, 1.02), flutter_frequency=0.5,
                        identifiable=True, converged=True, reason="converged: test")
    view.close()
    return path, q


def test_samples_read_back_per_mode_with_step_and_time(written_view):
    path, q = written_view
    table = chunks_by_entity(path)
    plunge = table["/runs/r1/signals/q/plunge"]
    values = [row[0] for row in column(plunge, "Scalars:scalars")]
    np.testing.assert_allclose(values, q[:, 0])
    assert column(plunge, "step") == list(range(200))
    force = [row[0] for row in column(table["/runs/r1/signals/force/pitch"], "Scalars:scalars")]
    np.testing.assert_allclose(force, 2.0 * q[:, 1])


def test_estimate_is_logged_in_hertz_with_the_exact_reference_beside_it(written_view):
    table = chunks_by_entity(written_view[0])
    (frequency,), = column(table["/runs/r1/estimate/frequency/pitch"], "Scalars:scalars")
    assert frequency == pytest.approx(0.88 / (2 * np.pi))
    assert column(table["/runs/r1/estimate/damping_ratio/plunge_reference"],
                  "Scalars:scalars") == [[0.02]]


def last(table, entity, name):
    return column(table[entity], name)[-1]


@pytest.mark.parametrize("panel", ["damping", "frequency"])
def test_each_branch_is_drawn_with_its_band_in_both_panels(written_view, panel):
    table = chunks_by_entity(written_view[0])
    root = f"/runs/r1/diagram/{panel}"
    strips = last(table, f"{root}/branches", "LineStrips2D:strips")
    assert len(strips) == 2 and len(strips[0]) == 21
    branches = np.array(strips, dtype=float)  # (mode, point, xy) on the canvas
    # The band: vertical strokes in each branch's colour, translucent, that bracket it.
    strokes = np.array(last(table, f"{root}/band", "LineStrips2D:strips"), dtype=float)
    colours = np.array(last(table, f"{root}/band", "LineStrips2D:colors"), dtype=np.uint32)
    branch_colours = np.array(last(table, f"{root}/branches", "LineStrips2D:colors"),
                              dtype=np.uint32)
    assert strokes.shape[1:] == (2, 2) and len(strokes) > 100
    np.testing.assert_array_equal(strokes[:, 0, 0], strokes[:, 1, 0])  # vertical
    assert set(colours >> 8) == set(branch_colours >> 8)  # the branches' RGB ...
    assert set(colours & 0xFF) == {BAND_ALPHA}  # ... translucent
    for mode in range(2):
        mine = strokes[(colours >> 8) == (branch_colours[mode] >> 8)]
        centre = np.interp(mine[:, 0, 0], branches[mode, :, 0], branches[mode, :, 1])
        top, bottom = mine[:, :, 1].min(axis=1), mine[:, :, 1].max(axis=1)
        assert np.all((top <= centre + 1e-3) & (centre <= bottom + 1e-3))
        assert bottom[-1] - top[-1] > bottom[0] - top[0]  # it opens with q, as logged
    # below the axis: what the bands are and the widest half-width, 0.01 x 2 Pa in damping,
    # 0.02 x 2 Pa rad/s in frequency (shown in Hz)
    widest = {"damping": "0.02", "frequency": f"{0.04 / (2 * np.pi):.2g} Hz"}[panel]
    assert last(table, f"{root}/band_note", "Points2D:labels") == [
        f"bands: 95 % interval of each branch from the fit's noise, half-width up to {widest}"]


def test_prediction_marks_run_and_flutter(written_view):
    table = chunks_by_entity(written_view[0])
    damping = "/runs/r1/diagram/damping"
    # No velocity given: the x axis is dynamic pressure, 0 .. 2 Pa across the canvas; the
    # run's q = 0.5 Pa a quarter of the way, dashed, the flutter point at 1 Pa halfway.
    run_dashes = last(table, "/runs/r1/diagram/frequency/run_dynamic_pressure",
                      "LineStrips2D:strips")
    assert len(run_dashes) > 5
    np.testing.assert_allclose([point[0] for dash in run_dashes for point in dash],
                               0.25 * WIDTH)
    (flutter,) = last(table, f"{damping}/flutter_point", "Points2D:positions")
    assert flutter == pytest.approx([0.5 * WIDTH, last_zero_line(table)])
    assert last(table, f"{damping}/flutter_label", "Points2D:labels") == ["flutter 1 Pa"]
    assert last(table, "/runs/r1/diagram/frequency/flutter_label", "Points2D:labels") == [
        f"flutter 1 Pa, {0.5 / (2 * np.pi):.3g} Hz"]
    assert column(table["/runs/r1/flutter/high"], "Scalars:scalars") == [[1.02]]
    assert column(table["/runs/r1/status/converged"], "Scalars:scalars") == [[1.0]]
    summary = last(table, "/runs/r1/status/summary", "TextDocument:text")[0]
    first, second = summary.split("  \n")[:2]
    assert first.startswith("**flutter 1 Pa**")  # the answer first ...
    # ... its interval, and what it covers
    assert "95 % interval of q \u00b12 % (0.980 to 1.020 Pa)" in second
    assert "the fit's noise only" in second
    assert "converged since step 199" in summary


def last_zero_line(table):
    (zero,) = last(table, "/runs/r1/diagram/damping/zero", "LineStrips2D:strips")
    assert zero[0][1] == zero[1][1]  # horizontal
    return zero[0][1]


def test_labels_of_the_diagram_do_not_collide(written_view):
    table = chunks_by_entity(written_view[0])
    for panel in ("damping", "frequency"):
        root = f"/runs/r1/diagram/{panel}"
        names = np.array(last(table, f"{root}/branch_labels", "Points2D:positions"))
        assert np.all(names[:, 0] > WIDTH)  # right of the frame
        assert abs(names[0, 1] - names[1, 1]) >= 5.0  # one line apart at least
        (run,) = last(table, f"{root}/run_label", "Points2D:positions")
        (flutter,) = last(table, f"{root}/flutter_label", "Points2D:positions")
        assert run[1] < 0 and flutter[1] < 0 and abs(run[1] - flutter[1]) >= 5.0  # above
        ticks = last(table, f"{root}/ticks", "Points2D:labels")
        assert "0" in ticks and not [tick for tick in ticks if tick in ("-0", "-0.0")]


def test_a_run_with_a_velocity_is_drawn_against_equivalent_airspeed(tmp_path):
    path = tmp_path / "view.rrd"
    view = LiveView.open(ViewerTarget(kind="save", path=path), min_prediction_interval=0.0)
    # 5 kPa at sea level: EAS = sqrt(2 q / 1.225) = 90.35 m/s
    view.add_run("r", MODES, 5000.0, velocity=90.35, density=1.225,
                 reference_flutter_dynamic_pressure=10000.0)
    grid = np.linspace(0.0, 20000.0, 41)
    damping = np.column_stack([0.1 - grid / 1e5, 0.05 + 0.0 * grid])
    view.log_prediction("r", 10, 0.1, dynamic_pressure=grid, damping_ratio=damping,
                        frequency=np.full((41, 2), 30.0), flutter_dynamic_pressure=10000.0,
                        flutter_interval=(9900.0, 10100.0), flutter_frequency=30.0,
                        identifiable=True, converged=False, reason="test", flutter_mode=0)
    view.log_stop("r", 12, 0.12, "converged")
    view.close()
    table = chunks_by_entity(path)
    eas = np.sqrt(2 * np.array([5000.0, 10000.0, 20000.0]) / 1.225)
    run_dashes = last(table, "/runs/r/diagram/damping/run_dynamic_pressure",
                      "LineStrips2D:strips")
    assert run_dashes[0][0][0] == pytest.approx(eas[0] / eas[2] * WIDTH)
    label = last(table, "/runs/r/diagram/damping/flutter_label", "Points2D:labels")
    assert label == [f"flutter {eas[1]:.4g} m/s (q 10 kPa)"]
    ticks = last(table, "/runs/r/diagram/damping/ticks", "Points2D:labels")
    assert "equivalent airspeed EAS = \u221a(2 q / 1.225 kg/m\u00b3) [m/s]" in ticks
    assert "150" in ticks
    names = [view.name for view in blueprint(["r"], {"r": view._runs["r"]}).root_container
             .contents[0].contents[0].contents]
    assert names[0].endswith("vs EAS at the run's V = 90.35 m/s, density varied; band: 95 %")
    # a service predicting along the velocity says so on the axis
    view.add_run("v", MODES, 5000.0, velocity=90.35, density=1.225, sweep="velocity")
    names = [view.name for view in blueprint(["v"], {"v": view._runs["v"]}).root_container
             .contents[0].contents[0].contents]
    assert names[0].endswith("vs EAS at the run's \u03c1 = 1.225 kg/m\u00b3, velocity varied; "
                             "band: 95 %")
    (estimate,), = column(table["/runs/r/flutter/estimate"], "Scalars:scalars")
    assert estimate == pytest.approx(eas[1])
    summary = last(table, "/runs/r/status/summary", "TextDocument:text")[0]
    assert summary.startswith(f"**flutter {eas[1]:.4g} m/s** EAS, q 10 kPa, 4.77 Hz (plunge)")
    assert "stop sent at step 12" in summary
    assert "exact 127.8 m/s EAS, q 10 kPa: predicted q +0 %" in summary


def test_the_file_carries_a_blueprint_that_opens_at_the_end_with_the_diagram_first(
        written_view):
    reader = RrdReader(written_view[0])
    (blueprint_store,) = reader.blueprints()
    names, play_states, bounds = [], [], []
    for chunk in reader.stream(store=blueprint_store).to_chunks():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if not name.startswith(("ViewBlueprint", "Container", "TimePanel", "Visual")):
                continue
            values = [value[0] for value in batch.column(name).to_pylist() if value]
            if name.endswith("display_name"):
                names += values
            elif name == "TimePanelBlueprint:play_state":
                play_states += values
            elif name == "VisualBounds2D:range":
                bounds += values
    assert "r1" in names and "status" in names
    assert "predicted frequency [Hz] vs dynamic pressure; band: 95 %" in names
    assert play_states == [3]  # PlayState.Following: a file opens at its end
    # the 2-D views show the whole canvas with its margins, at any panel size
    assert len(bounds) == 2
    assert bounds[0]["x_range"][0] < -10 and bounds[0]["x_range"][1] > WIDTH + 20


def test_the_blueprint_gives_the_diagram_the_larger_left_room():
    (tab,) = blueprint(["r1"]).root_container.contents
    assert type(tab).__name__ == "Horizontal" and tab.name == "r1"
    left, right = tab.contents
    assert tab.column_shares[0] > tab.column_shares[1]  # the diagram's room is the larger
    assert [(type(view).__name__, view.origin) for view in left.contents] == [
        ("Spatial2DView", "/runs/r1/diagram/damping"),
        ("Spatial2DView", "/runs/r1/diagram/frequency"),
    ]
    assert right.contents[0].origin == "/runs/r1/status/summary"  # the status on top


def test_none_target_logs_nothing_and_accepts_every_call():
    view = LiveView.open(ViewerTarget(kind="none"))
    view.add_run("r", MODES, 1.0)
    view.log_samples("r", np.arange(3), np.arange(3.0), np.zeros((3, 2)), np.zeros((3, 2)))
    view.close()
    assert view.stream is None


def test_viewer_option_parses_every_mode_and_rejects_others(tmp_path):
    assert parse_viewer_target("save:out.rrd").path.name == "out.rrd"
    assert parse_viewer_target("serve", port=9).port == 9
    assert parse_viewer_target("none").kind == "none"
    assert parse_viewer_target("connect:rerun+http://viewer:9876/proxy").url == (
        "rerun+http://viewer:9876/proxy"
    )
    with pytest.raises(ValueError, match=r"one of \{spawn, serve, save:FILE.rrd, connect:URL, "
                                         r"none\}; found 'save:'"):
        parse_viewer_target("save:")
    # rerun opens an .rrd by its suffix: another one would write a file nothing opens as one
    with pytest.raises(ValueError, match=r"^--viewer save:FILE: expected a file name ending in "
                                         r"\.rrd; found '\.txt' in 'save:foo\.txt'"):
        parse_viewer_target("save:foo.txt")


def test_nice_ticks_are_round_and_inside_the_range():
    np.testing.assert_allclose(nice_ticks(0.0, 1.0), [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    # span 0.064 / 5 ticks = 0.0128 per tick, rounded up to the next 1-2-2.5-5 step: 0.02
    np.testing.assert_allclose(nice_ticks(-0.013, 0.051), [0.0, 0.02, 0.04], atol=1e-15)
    # 1.15 / 5 = 0.23: 0.25, not 0.5 (two ticks only)
    np.testing.assert_allclose(nice_ticks(-0.3, 0.85), [-0.25, 0.0, 0.25, 0.5, 0.75])


def test_tick_labels_read_zero_as_0_and_keep_only_the_digits_the_step_needs():
    assert [text for _, text in tick_labels(-0.013, 0.051)] == ["0", "0.02", "0.04"]
    assert [text for _, text in tick_labels(-0.3, 0.85)] == ["-0.25", "0", "0.25", "0.5",
                                                            "0.75"]
    assert [text for _, text in tick_labels(0.0, 190.0)] == ["0", "50", "100", "150"]


def one_run_view(path, min_prediction_interval):
    """A view saved to ``path`` with run r1, and a grid and damping ratios to draw on it."""
    view = LiveView.open(ViewerTarget(kind="save", path=path),
                         min_prediction_interval=min_prediction_interval)
    view.add_run("r1", MODES, 0.5)
    grid = np.linspace(0.0, 2.0, 5)
    return view, grid, np.column_stack([0.02 - 0.02 * grid, 0.05 + 0.0 * grid])


def test_a_prediction_without_a_band_clears_the_previous_band(tmp_path):
    path = tmp_path / "view.rrd"
    view, grid, damping = one_run_view(path, 0.0)
    for step, band in ((1, (damping - 0.01, damping + 0.01)), (2, None)):
        view.log_prediction("r1", step, 0.1 * step, dynamic_pressure=grid, damping_ratio=damping,
                            damping_band=band, frequency_band=band, frequency=damping,
                            flutter_dynamic_pressure=None,
                            flutter_interval=None, flutter_frequency=None, identifiable=True,
                            converged=False, reason="test")
    view.close()
    entities = chunks_by_entity(path)
    for panel in ("damping", "frequency"):
        for name, drawn_as in (("band", "LineStrips2D:strips"), ("band_note", "Points2D:labels")):
            batches = entities[f"/runs/r1/diagram/{panel}/{name}"]
            drawn = [batch for batch in batches if drawn_as in batch.schema.names]
            cleared = [batch for batch in batches if "Clear:is_recursive" in batch.schema.names]
            assert column(drawn, "step") == [1] and column(cleared, "step") == [2]


def test_a_run_s_last_prediction_drawn_again_logs_one_row_and_its_diagram_again(tmp_path):
    # the service draws a run's last prediction again when the run leaves (its diagram,
    # which the rate limit may have skipped): one row of it, two drawings of the diagram
    path = tmp_path / "view.rrd"
    view, grid, damping = one_run_view(path, 60.0)
    for step, force_draw in ((1, False), (2, False), (2, True)):
        view.log_prediction("r1", step, 0.1 * step, dynamic_pressure=grid, damping_ratio=damping,
                            frequency=damping, flutter_dynamic_pressure=1.0,
                            flutter_interval=(0.9, 1.1), flutter_frequency=0.5,
                            identifiable=True, converged=False, reason=f"prediction {step}",
                            force_draw=force_draw)
    view.close()
    entities = chunks_by_entity(path)
    assert column(entities["/runs/r1/flutter/estimate"], "step") == [1, 2]
    assert column(entities["/runs/r1/status/summary"], "step") == [1, 2]
    # step 2 was rate-limited (60 s), then drawn when forced
    branches = [batch for batch in entities["/runs/r1/diagram/damping/branches"]
                if "LineStrips2D:strips" in batch.schema.names]
    assert column(branches, "step") == [1, 2]


def test_a_flutter_point_at_no_air_against_an_exact_zero_is_shown_without_dividing_by_them():
    # a force with the wrong sign on an undamped structure: flutter at 0 Pa, zero width;
    # a RunInfo whose exact flutter point is 0 gives nothing to compare with
    run = _RunLayout(MODES, 5000.0, 90.35, 1.225, None, None, 0.0)
    text = status_markdown(run, step=10, flutter_q=0.0, interval=(0.0, 0.0),
                           flutter_frequency=30.0, flutter_mode=0, identifiable=True,
                           converged=False, reason="")
    assert text.startswith("**flutter 0 m/s** EAS, q 0 Pa")
    assert "\u00b1nan %" in text and "exact" not in text


def test_the_status_gives_its_percentages_in_dynamic_pressure_as_the_stop_does():
    # flutter predicted at 10.1 kPa, 95 % interval 10.0 to 10.2 kPa, exact 10 kPa: in q the
    # half-width is 100 Pa / 10.1 kPa = 0.990 % and the error +1 %; in EAS (the square root)
    # both would be about half (0.495 %, +0.499 %)
    run = _RunLayout(MODES, 5000.0, 90.35, 1.225, None, None, 10000.0)
    text = status_markdown(run, step=10, flutter_q=10100.0, interval=(10000.0, 10200.0),
                           flutter_frequency=30.0, flutter_mode=0, identifiable=True,
                           converged=False, reason="")
    eas_low, eas_high = np.sqrt(2 * np.array([10000.0, 10200.0]) / 1.225)
    assert (f"95 % interval of q \u00b10.99 % ({eas_low:.2f} to {eas_high:.2f} m/s EAS)"
            in text)
    assert f"exact {np.sqrt(2 * 10000.0 / 1.225):.4g} m/s EAS, q 10 kPa: predicted q +1 %" in text


def test_the_docs_read_a_saved_view_as_they_say(tmp_path, monkeypatch, capsys):
    # docs/commands.md, "Reading a saved view": its snippet prints each prediction's flutter
    # point in m/s EAS, and every entity its table names is in the file
    page = COMMANDS_PAGE.read_text()
    section = page[page.index("**Reading a saved view.**"):page.index("**Crashes.**")]
    (snippet,) = re.findall(r"^```python\n(.*?)^```", section, flags=re.DOTALL | re.MULTILINE)
    view = LiveView.open(ViewerTarget(kind="save", path=tmp_path / "view.rrd"),
                         min_prediction_interval=0.0)
    view.add_run("r", MODES, 5000.0, velocity=90.35, density=1.225,
                 reference_frequency=np.array([30.0, 60.0]),
                 reference_damping_ratio=np.array([0.02, 0.05]),
                 reference_flutter_dynamic_pressure=10000.0)
    view.log_samples("r", np.arange(3), 0.01 * np.arange(3), np.ones((3, 2)), np.ones((3, 2)))
    view.log_estimate("r", 2, 0.02, np.array([30.0, 60.0]), np.array([0.02, 0.05]),
                      identifiable=True)
    grid = np.linspace(0.0, 20000.0, 41)
    for step, flutter in ((10, 10000.0), (20, 12000.0)):
        view.log_prediction("r", step, 0.01 * step, dynamic_pressure=grid,
                            damping_ratio=np.column_stack([0.1 - grid / 1e5, 0.05 + 0 * grid]),
                            frequency=np.full((41, 2), 30.0), flutter_dynamic_pressure=flutter,
                            flutter_interval=(0.99 * flutter, 1.01 * flutter),
                            flutter_frequency=30.0, identifiable=True, converged=False,
                            reason="test", flutter_mode=0)
    view.close()
    monkeypatch.chdir(tmp_path)
    exec(compile(snippet, str(COMMANDS_PAGE), "exec"), {})
    # EAS = sqrt(2 q / 1.225 kg/m^3)
    assert capsys.readouterr().out.splitlines() == [
        f"/runs/r/flutter/estimate: step {step}, flutter {np.sqrt(2 * q / 1.225):.6g} m/s EAS"
        for step, q in ((10, 10000.0), (20, 12000.0))]
    entities = set(chunks_by_entity(tmp_path / "view.rrd"))
    table = [line for line in section.splitlines() if line.startswith("| `")]
    named = [name for line in table for name in re.findall(r"`([a-z_/<>.]+)`",
                                                             line.split(" | ")[0])]
    assert len(named) >= 10
    for name in named:
        for mode_name in (name.replace("<mode>", mode) for mode in MODES):
            path = f"/runs/r/{mode_name}".removesuffix("/...")
            assert any(entity == path or entity.startswith(path + "/") for entity in entities), \
                path
