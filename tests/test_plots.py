"""Figures read back as images (PNG pixels, SVG text)."""

import re
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from dataclasses import replace

import matplotlib
import matplotlib.colors
import matplotlib.figure
import matplotlib.image
import numpy as np
import pytest
from flutterscope.figures.diagram import flutter_diagram_figure, predicted_diagram_figure
from flutterscope.figures.save import figure_formats, save_figure
from flutterscope.ident.data import RunCondition
from flutterscope.model.flutter import FlutterDiagram
from flutterscope.model.statespace import modal_eigenvalue
from flutterscope.online.records import PredictionRecord, RunDescription


def diagram():
    pressure = np.linspace(0.0, 2.0, 21)
    damping = np.column_stack([0.05 + 0.02 * pressure, 0.04 - 0.03 * pressure])
    frequency = np.column_stack([1.0 + 0.1 * pressure, 2.0 - 0.2 * pressure])
    return FlutterDiagram(
        velocity=np.ones_like(pressure), density=2 * pressure, dynamic_pressure=pressure,
        eigenvalue=modal_eigenvalue(frequency, damping), frequency=frequency,
        damping_ratio=damping, flutter=None,
    )


def test_the_damping_band_is_shaded_in_the_damping_panel_only(tmp_path):
    plain, shaded = tmp_path / "plain.png", tmp_path / "shaded.png"
    flutter = diagram()
    width = 0.01 * flutter.dynamic_pressure[:, None] * np.ones((1, 2))
    save_figure(flutter_diagram_figure(flutter, sweep="dynamic_pressure"), plain)
    save_figure(flutter_diagram_figure(flutter, sweep="dynamic_pressure",
                                       damping_band=(flutter.damping_ratio - width,
                                                     flutter.damping_ratio + width)), shaded)
    # The first branch's colour (tab:blue) at alpha 0.2 over the white axes.
    tint = 0.8 + 0.2 * np.array(matplotlib.colors.to_rgb("tab:blue"))

    def tinted(path):
        image = matplotlib.image.imread(path)[:, :, :3]
        rows = np.nonzero(np.all(np.abs(image - tint) < 0.02, axis=2))[0]
        return rows, image.shape[0]

    (plain_rows, height), (rows, _) = tinted(plain), tinted(shaded)
    upper = height // 2  # the damping panel; the frequency panel below has no band
    # (a few tinted pixels are the antialiased edges of the blue lines)
    assert np.sum(plain_rows < upper) < 300 < 10_000 < np.sum(rows < upper)
    assert abs(np.sum(rows >= upper) - np.sum(plain_rows >= upper)) < 50


def test_the_figure_formats_include_the_usual_ones():
    assert {"png", "pdf", "svg"} <= set(figure_formats())


def svg_text(path):
    """All text of an SVG written with svg.fonttype 'none', one space between elements."""
    texts = ElementTree.parse(path).getroot().iter("{http://www.w3.org/2000/svg}text")
    return re.sub(r"\s+", " ", " ".join("".join(text.itertext()) for text in texts))


def test_a_long_title_is_wrapped_whole_not_shortened(tmp_path):
    path = tmp_path / "long.svg"
    words = " ".join(f"word{index}" for index in range(60))  # about 400 characters
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text as text, not as paths
        save_figure(flutter_diagram_figure(diagram(), sweep="dynamic_pressure",
                                           title=f"first line\n{words} the end"), path)
    text = svg_text(path)
    assert f"first line {words} the end" in text
    assert "[...]" not in text


def test_the_predicted_diagram_title_gives_the_widest_half_width(tmp_path):
    flutter = diagram()
    half_width = np.column_stack([0.001 * flutter.dynamic_pressure, np.full(21, 0.0125)])
    condition = RunCondition(dynamic_pressure=0.5, velocity=1.0, density=1.0,
                             reference_length=1.0, mass=np.eye(2), damping=np.zeros((2, 2)),
                             stiffness=np.diag([1.0, 4.0]), dt=0.05)
    run = RunDescription(run_id="run-with-a-rather-long-identifier-0123456789",
                         modes=("plunge", "pitch"), condition=condition,
                         reference_flutter_dynamic_pressure=1.6)
    record = PredictionRecord(
        step=4000, time=200.0, model_name="rational", dynamic_pressure=flutter.dynamic_pressure,
        damping_ratio=flutter.damping_ratio, frequency=flutter.frequency,
        damping_ratio_low=flutter.damping_ratio - half_width,
        damping_ratio_high=flutter.damping_ratio + half_width,
        frequency_low=flutter.frequency, frequency_high=flutter.frequency,
        flutter_dynamic_pressure=1.3333, flutter_interval=(1.33, 1.34), flutter_frequency=1.7,
        flutter_mode=1, current_frequency=flutter.frequency[5],
        current_damping_ratio=flutter.damping_ratio[5], identifiable=True, converged=True,
        reason="converged",
    )
    path = tmp_path / "predicted.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(predicted_diagram_figure(record, run), path)
    text = svg_text(path)
    # The widest band is the pitch branch's constant 0.0125 (plunge reaches 0.002).
    assert "(half-width up to 0.013)" in text
    assert "exact flutter 1.6 Pa, predicted flutter 1.3333 Pa" in text
    assert run.run_id in text
    # the axis says what the dynamic pressure is along: a density sweep at the run's speed
    assert ("dynamic pressure [Pa], at the run's V = 1 m/s with the density varied (rho = 2 q "
            "/ V^2)") in text
    # a velocity sweep's: at the run's density (its RunInfo's), the velocity varied
    path = tmp_path / "velocity.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(predicted_diagram_figure(replace(record, sweep="velocity"), run), path)
    velocity_text = svg_text(path)
    assert (f"dynamic pressure [Pa], at the run's rho = {run.condition.density:.4g} kg/m^3 with "
            "the velocity varied (V = sqrt(2 q / rho))") in velocity_text
    # the RunInfo's exact flutter point is the density sweep's: not marked on this one
    assert "exact flutter" not in velocity_text


def test_the_frequency_panel_also_reads_in_hertz(tmp_path):
    path = tmp_path / "hertz.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(flutter_diagram_figure(diagram(), sweep="dynamic_pressure"), path)
    assert "frequency f [Hz]" in svg_text(path)


def test_a_table_over_decades_of_k_is_drawn_on_a_log_k_axis():
    from flutterscope.figures.rfa import LOG_K_SPAN, rational_fit_figure
    from flutterscope.files.cases import build_case
    from flutterscope.model.aeroelastic import GafTable
    from flutterscope.model.rfa import fit_roger

    wing = build_case("bah").gaf  # Nastran's QHH from k = 0.001 to 10: four decades
    assert wing.reduced_frequencies.max() / wing.reduced_frequencies.min() > LOG_K_SPAN
    # two of its elastic modes (a 10 x 10 grid of panels takes seconds to lay out)
    two_modes = GafTable(reduced_frequencies=wing.reduced_frequencies,
                         values=wing.values[:, 2:4, 2:4])
    figure = rational_fit_figure(fit_roger(two_modes), mode_names=["m3_elastic_2.454Hz",
                                                                    "m4_elastic_3.754Hz"])
    assert {axes.get_xscale() for axes in figure.axes} == {"log"}
    # names on the left and bottom edges, indices in the panel titles
    assert [axes.get_ylabel() for axes in figure.axes[::2]] == ["0: m3_elastic_2.454Hz",
                                                                "1: m4_elastic_3.754Hz"]
    assert figure.axes[3].get_xlabel() == "k [-]\n1: m4_elastic_3.754Hz"
    assert figure.axes[1].get_title().startswith("Q[0, 1]  err ")
    # the lines are drawn at geometrically spaced k, down to the table's first point
    line = figure.axes[0].get_lines()[2]
    assert line.get_xdata()[0] == pytest.approx(0.001)
    assert np.diff(np.log(line.get_xdata())) == pytest.approx(np.log(1e4) / 399)
    section = build_case("typical-section").gaf
    rows = (section.reduced_frequencies >= 0.1) & (section.reduced_frequencies <= 2.0)
    narrow = GafTable(reduced_frequencies=section.reduced_frequencies[rows],
                      values=section.values[rows])
    assert {axes.get_xscale() for axes in rational_fit_figure(fit_roger(narrow)).axes} == {
        "linear"}


def test_rigid_body_branches_are_named_unchecked_and_left_out_of_the_damping_scale(tmp_path):
    # branch 0 a rigid-body mode whose real roots sit at damping ratio -1 .. 1; branch 1 an
    # elastic one between -0.02 and 0.05
    flutter = diagram()
    pressure = flutter.dynamic_pressure
    damping = np.column_stack([np.linspace(-1.0, 1.0, len(pressure)),
                               np.linspace(0.05, -0.02, len(pressure))])
    flutter = FlutterDiagram(**{**flutter.__dict__, "damping_ratio": damping})
    path = tmp_path / "rigid.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(flutter_diagram_figure(flutter, sweep="dynamic_pressure",
                                           mode_names=["rigid", "wing"], muted=[0]), path)
    text = svg_text(path)
    assert "rigid (not checked for flutter)" in text and "wing (not" not in text
    # the damping axis's ticks (its text comes first) span the elastic branch with a
    # margin, not -1 .. 1
    ticks = [float(tick.replace("\u2212", "-"))
             for tick in text.split("damping ratio zeta")[0].split()]
    assert ticks and min(ticks) >= -0.03 and max(ticks) <= 0.06


def test_a_diagram_draws_into_the_axes_of_a_callers_figure(tmp_path):
    # a caller's figure with the diagram in its left column and its own plot on the right
    figure = matplotlib.figure.Figure(figsize=(12, 7))
    (damping, own), (frequency, spare) = figure.subplots(2, 2)
    own.plot([0.0, 1.0], [1.0, 0.0], label="the caller's own")
    returned = flutter_diagram_figure(diagram(), sweep="dynamic_pressure",
                                      mode_names=["plunge", "pitch"], axes=(damping, frequency))
    assert returned is figure and figure.axes == [damping, own, frequency, spare]  # none added
    assert [line.get_label() for line in damping.get_lines()[:2]] == ["plunge", "pitch"]
    assert np.array_equal(frequency.get_lines()[1].get_ydata(), diagram().frequency[:, 1])
    assert [line.get_label() for line in own.get_lines()] == ["the caller's own"]
    path = tmp_path / "composed.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(figure, path)
    assert "damping ratio zeta" in svg_text(path)


def test_importing_the_figures_leaves_the_backend_and_pyplot_alone():
    # a process that imports the figures keeps the backend it chose (the old module switched
    # every importer to Agg) and does not load pyplot
    script = ("import sys, matplotlib\n"
              "import flutterscope.figures.diagram, flutterscope.figures.rfa, "
              "flutterscope.figures.save\n"
              "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)")
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            check=True, env={"MPLBACKEND": "svg", "PATH": ""}).stdout
    assert output.split() == ["svg", "False"]


@pytest.mark.parametrize("sweep, unit", [("dynamic_pressure", "Pa"), ("velocity", "m/s"),
                                         ("density", "kg/m^3")])
def test_the_legend_quotes_the_flutter_point_and_the_marks_in_the_swept_unit(
        sweep, unit, tmp_path):
    from flutterscope.model.crossings import FlutterPoint

    # branch 1's damping 0.04 - 0.03 q crosses zero at q = 4/3 (V = 1 m/s, rho = 2 q)
    point = FlutterPoint(dynamic_pressure=4 / 3, velocity=1.0, density=8 / 3, frequency=1.73,
                         mode=1)
    path = tmp_path / "legend.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        save_figure(flutter_diagram_figure(replace(diagram(), flutter=point), sweep=sweep,
                                           mode_names=["plunge", "pitch"],
                                           marks=[(0.5, "the run")]), path)
    text = svg_text(path)
    at = f"{getattr(point, sweep):.4g}"
    assert f"= {at} {unit}, omega = 1.73 rad/s" in text
    assert f"the run: 0.5 {unit}" in text


def test_a_long_damping_legend_goes_beside_the_branches_not_over_them():
    from flutterscope.figures.diagram import add_reference_points

    two = diagram()
    many = FlutterDiagram(**{**two.__dict__, **{
        name: np.tile(getattr(two, name), (1, 5))
        for name in ("eigenvalue", "frequency", "damping_ratio")}})
    for flutter, outside in ((two, False), (many, True)):
        figure = flutter_diagram_figure(flutter, sweep="dynamic_pressure")
        if outside:
            add_reference_points(figure, flutter.dynamic_pressure, flutter.damping_ratio[:, 0],
                                 flutter.frequency[:, 0], "reference")
        damping_axes = figure.axes[0]
        figure.canvas.draw()
        legend = damping_axes.get_legend().get_window_extent()
        panel = damping_axes.get_window_extent()
        # ten branches: the legend starts right of the damping panel and the figure widens
        assert (legend.x0 >= panel.x1) == outside
        assert figure.get_figwidth() == (11.2 if outside else 8)
        assert len(damping_axes.get_legend().get_texts()) == (11 if outside else 2)
