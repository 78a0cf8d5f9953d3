"""Flutter diagrams as matplotlib figures (built object-oriented: no pyplot, no backend).

- :func:`flutter_diagram_figure`: damping ratio and frequency against the swept variable,
  one colour per branch, the flutter point marked;
- :func:`predicted_diagram_figure`: a run's predicted diagram (a tracker's prediction)
  against dynamic pressure, each damping ratio's interval shaded, the run and the exact
  flutter point (when the run knows it) marked.

Each returns the figure, drawn into a new one or into the two axes of a caller's figure;
:func:`flutterscope.figures.save.save_figure` writes it.
"""

from __future__ import annotations

import itertools
import textwrap
from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from flutterscope.model.flutter import FlutterDiagram
from matplotlib.axes import Axes
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from flutterscope.online.records import PredictionRecord, RunDescription

#: Axis label of each swept variable; the key is also the FlutterDiagram/FlutterPoint field.
SWEPT_AXIS = {"velocity": "velocity V [m/s]",
              "density": "density rho [kg/m^3]",
              "dynamic_pressure": "dynamic pressure [Pa]"}
#: The unit of each swept variable, for the values the legend quotes.
SWEPT_UNIT = {"velocity": "m/s", "density": "kg/m^3", "dynamic_pressure": "Pa"}

#: The damping measures a diagram shows: the damping ratio zeta (positive = stable), or the
#: structural damping g = -2 zeta of a V-g plot in Nastran's sign (positive = unstable).
DAMPING_MEASURES = ("zeta", "g")
#: The damping axis's label of each measure.
DAMPING_AXIS = {"zeta": "damping ratio zeta [-]\n(positive = stable)",
                "g": "structural damping g = -2 zeta [-]\n(Nastran's sign: positive = unstable)"}

#: Characters per title line (medium font over an 8 in wide figure).
TITLE_WIDTH = 95
#: Size [in] and resolution [dots per inch] of a new diagram's figure.
FIGURE_SIZE = (8, 7)
FIGURE_DPI = 110
#: A new figure's damping legend with more entries than this goes to the right of the
#: axes, the figure widened by LEGEND_WIDTH [in]: inside, it covers the branches.
INSIDE_LEGEND_ENTRIES = 5
LEGEND_WIDTH = 3.2


def in_damping_measure(damping_ratio: np.ndarray, damping: str) -> np.ndarray:
    """``damping_ratio`` [-] in the measure ``damping`` of :data:`DAMPING_MEASURES`: as is
    for ``'zeta'``, ``g = -2 zeta`` for ``'g'``."""
    if damping not in DAMPING_MEASURES:
        raise ValueError(f"damping: expected one of {', '.join(DAMPING_MEASURES)}; found "
                         f"{damping!r}")
    damping_ratio = np.asarray(damping_ratio, dtype=float)
    return damping_ratio if damping == "zeta" else -2.0 * damping_ratio


def flutter_diagram_figure(
    diagram: FlutterDiagram,
    *,
    sweep: str = "velocity",
    damping: str = "zeta",
    mode_names: Sequence[str] | None = None,
    title: str | None = None,
    marks: Sequence[tuple[float, str]] = (),
    damping_band: tuple[np.ndarray, np.ndarray] | None = None,
    muted: Sequence[int] = (),
    axes: tuple[Axes, Axes] | None = None,
    axis_label: str | None = None,
) -> Figure:
    """The flutter diagram of ``diagram``: damping ratio above, frequency below.

    Parameters
    ----------
    diagram : FlutterDiagram
    sweep : {'velocity', 'density', 'dynamic_pressure'}
        The variable on the horizontal axis.
    damping : {'zeta', 'g'}
        The damping axis: the damping ratio (positive = stable), or ``g = -2 zeta`` in
        Nastran's sign (positive = unstable), the V-g plot's.
    mode_names : sequence of str, optional
        Legend entries, one per branch.
    title : str, optional
    marks : sequence of (float, str)
        Further vertical lines at values of the swept variable, with their labels (for
        instance the run's own dynamic pressure and the exact flutter point); the legend
        quotes each value in the swept variable's unit.
    damping_band : (ndarray, ndarray), each shape (n_points, n_modes), optional
        Low and high edges of each damping ratio's interval [-], shaded around its branch.
    muted : sequence of int
        Branches drawn thin and dotted, outside the damping axis's scaling and marked
        "not checked for flutter" in the legend: the rigid-body modes, whose real roots
        (damping ratio +-1) would otherwise squeeze the elastic branches into a line.
    axes : (Axes, Axes), optional
        The damping and the frequency axes to draw into, of a caller's figure (best sharing
        their x axis); the caller lays that figure out. By default a new figure, 8 x 7 in.
    axis_label : str, optional
        The horizontal axis's label instead of the swept variable's (:data:`SWEPT_AXIS`),
        e.g. to say what else was held along the sweep.

    Returns
    -------
    Figure
        The figure drawn into: a new one, or that of ``axes``.
    """
    if sweep not in SWEPT_AXIS:
        raise ValueError(f"sweep: expected one of {sorted(SWEPT_AXIS)}; found {sweep!r}")
    label = SWEPT_AXIS[sweep] if axis_label is None else axis_label
    unit = SWEPT_UNIT[sweep]
    swept = getattr(diagram, sweep)
    shown_damping = in_damping_measure(diagram.damping_ratio, damping)
    if damping_band is not None:
        low, high = (in_damping_measure(edge, damping) for edge in damping_band)
        damping_band = (low, high) if damping == "zeta" else (high, low)  # g = -2 zeta: turned
    names = mode_names or [f"mode {index}" for index in range(diagram.n_modes)]
    if axes is None:
        figure = Figure(figsize=FIGURE_SIZE, dpi=FIGURE_DPI)
        damping_axes, frequency_axes = figure.subplots(2, 1, sharex=True)
    else:
        damping_axes, frequency_axes = axes
        figure = damping_axes.get_figure()
    colours = matplotlib.colormaps["tab10"]
    checked = [mode for mode in range(diagram.n_modes) if mode not in set(muted)]
    for mode in range(diagram.n_modes):
        colour = colours(mode % 10)
        style = dict(color=colour) if mode in checked else dict(
            color=colour, linestyle=":", linewidth=1.0, scalex=False, scaley=False)
        legend = names[mode] if mode in checked else f"{names[mode]} (not checked for flutter)"
        damping_axes.plot(swept, shown_damping[:, mode], label=legend, **style)
        if damping_band is not None:
            damping_axes.fill_between(swept, damping_band[0][:, mode], damping_band[1][:, mode],
                                      color=colour, alpha=0.2, linewidth=0)
        frequency_axes.plot(swept, diagram.frequency[:, mode], **style)
    if muted and checked:
        # the damping axis spans the checked branches (and zero), with a margin
        shown = shown_damping[:, checked]
        low, high = min(0.0, float(np.min(shown))), max(0.0, float(np.max(shown)))
        margin = 0.1 * (high - low) or 0.01
        damping_axes.set_ylim(low - margin, high + margin)
    damping_axes.axhline(0.0, color="black", linewidth=0.8)
    flutter = diagram.flutter
    if flutter is not None:
        at = getattr(flutter, sweep)
        for panel in (damping_axes, frequency_axes):
            panel.axvline(at, color="black", linestyle="--", linewidth=0.8)
        damping_axes.plot([at], [0.0], "kx", markersize=10, markeredgewidth=2)
        frequency_axes.plot([at], [flutter.frequency], "kx", markersize=10, markeredgewidth=2,
                            label=f"{flutter.kind}: {label.split(' [')[0]} = {at:.4g} {unit}, "
                                  f"omega = {flutter.frequency:.4g} rad/s, "
                                  f"branch {names[flutter.mode]}")
    for (at, text), style in zip(marks, itertools.cycle((":", "-.", (0, (1, 3))))):
        for panel in (damping_axes, frequency_axes):
            panel.axvline(at, color="grey", linestyle=style, linewidth=1.0)
        frequency_axes.plot([], [], color="grey", linestyle=style, label=f"{text}: {at:.4g} {unit}")
    if flutter is not None or marks:
        frequency_axes.legend(loc="best", fontsize="small")
    damping_axes.set_ylabel(DAMPING_AXIS[damping])
    frequency_axes.set_ylabel("frequency omega [rad/s]")
    frequency_axes.secondary_yaxis(
        "right", functions=(lambda omega: omega / (2 * np.pi), lambda hertz: 2 * np.pi * hertz)
    ).set_ylabel("frequency f [Hz]")
    frequency_axes.set_xlabel(label)
    outside = axes is None and _place_damping_legend(damping_axes)
    if axes is not None:
        damping_axes.legend(loc="best", fontsize="small", ncol=2)
    damping_axes.grid(True, alpha=0.3)
    frequency_axes.grid(True, alpha=0.3)
    if title:
        # Wrapped, never shortened: the title carries numbers the docs promise (the
        # widest band's half-width); tight_layout makes room for the extra lines.
        lines = [textwrap.fill(line, TITLE_WIDTH) for line in title.splitlines()]
        damping_axes.set_title("\n".join(lines), fontsize="medium")
    if axes is None:
        if outside:
            figure.set_size_inches(FIGURE_SIZE[0] + LEGEND_WIDTH, FIGURE_SIZE[1])
        figure.tight_layout()
    return figure


def _place_damping_legend(damping_axes: Axes) -> bool:
    """The damping legend of a new figure: inside ("best") when short, else to the right of
    the axes, outside the branches; whether it went outside."""
    entries = len(damping_axes.get_legend_handles_labels()[1])
    if entries <= INSIDE_LEGEND_ENTRIES:
        damping_axes.legend(loc="best", fontsize="small", ncol=2)
        return False
    damping_axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small",
                        borderaxespad=0.0)
    return True


def add_reference_points(figure: Figure, swept: np.ndarray, damping_ratio: np.ndarray,
                         frequency: np.ndarray, label: str, *, marker: str = "o",
                         damping: str = "zeta") -> Figure:
    """Another solver's points over a diagram of :func:`flutter_diagram_figure`.

    Parameters
    ----------
    figure : Figure
        A new figure of :func:`flutter_diagram_figure` (damping axes first, frequency second).
    swept : ndarray, shape (n,)
        The points' values of the swept variable.
    damping_ratio : ndarray, shape (n,)
        Their damping ratios [-], positive when stable; outside the damping axis's range
        they are clipped, as its muted branches are.
    frequency : ndarray, shape (n,)
        Their frequencies [rad/s].
    label : str
        The legend entry.
    marker : str
        matplotlib's marker of the points (another for each solver on one figure).
    damping : {'zeta', 'g'}
        The figure's damping measure (:func:`flutter_diagram_figure`'s).

    Returns
    -------
    Figure
        ``figure``.
    """
    damping_axes, frequency_axes = figure.axes[:2]
    limits = damping_axes.get_ylim(), frequency_axes.get_ylim()
    style = dict(marker=marker, s=9, facecolors="none", edgecolors="black", linewidths=0.6)
    damping_axes.scatter(swept, in_damping_measure(damping_ratio, damping), label=label, **style)
    frequency_axes.scatter(swept, frequency, **style)
    damping_axes.set_ylim(*limits[0])
    frequency_axes.set_ylim(min(limits[1][0], float(np.min(frequency, initial=np.inf))),
                            max(limits[1][1], float(np.max(frequency, initial=-np.inf))))
    if _place_damping_legend(damping_axes):
        figure.set_size_inches(FIGURE_SIZE[0] + LEGEND_WIDTH, FIGURE_SIZE[1])
        figure.tight_layout()
    return figure


def predicted_diagram_figure(record: PredictionRecord, run: RunDescription, *,
                             axes: tuple[Axes, Axes] | None = None) -> Figure:
    """The flutter diagram one run predicted (:func:`flutter_diagram_figure`).

    Parameters
    ----------
    record : PredictionRecord
        An identifiable prediction of :class:`~flutterscope.online.tracker.RunTracker`.
    run : RunDescription
        The run it came from (its velocity, mode names, dynamic pressure and, when known,
        exact flutter dynamic pressure).
    axes : (Axes, Axes), optional
        The damping and the frequency axes to draw into; by default a new figure.

    Returns
    -------
    Figure
    """
    diagram = record.diagram(run.condition)
    flutter = diagram.flutter
    marks = [(run.condition.dynamic_pressure, "the run")]
    exact = run.reference_flutter_dynamic_pressure
    answer = ("no flutter crossing in the prediction range" if flutter is None
              else f"predicted flutter {flutter.dynamic_pressure:.5g} Pa")
    if exact is not None and record.sweep == "density":  # the RunInfo's is the density's
        kind = "divergence" if run.reference_divergence else "flutter"
        marks.append((exact, f"exact {kind}"))
        answer = f"exact {kind} {exact:.5g} Pa, {answer}"
    # A well-identified run's band is thinner than the line: say how wide it is.
    widest = 0.5 * float(np.max(record.damping_ratio_high - record.damping_ratio_low))
    return flutter_diagram_figure(
        diagram, sweep="dynamic_pressure", mode_names=list(run.modes), marks=marks,
        damping_band=(record.damping_ratio_low, record.damping_ratio_high),
        axis_label=predicted_axis_label(record.sweep, run.condition),
        title=f"predicted from run {run.run_id} at {run.condition.dynamic_pressure:.4g} Pa "
              f"(step {record.step}, model {record.model_name})\n{answer}; shaded: 95 % "
              f"interval of each damping ratio (half-width up to {widest:.2g})",
        axes=axes,
    )


def predicted_axis_label(sweep: str, condition) -> str:
    """The dynamic-pressure axis of a prediction along ``sweep`` from the run's
    ``condition`` (:class:`~flutterscope.ident.data.RunCondition`): what was held and what
    varied."""
    if sweep == "density":
        return (f"dynamic pressure [Pa], at the run's V = {condition.velocity:.4g} m/s with the "
                "density varied (rho = 2 q / V^2)")
    return (f"dynamic pressure [Pa], at the run's rho = {condition.density:.4g} kg/m^3 with the "
            "velocity varied (V = sqrt(2 q / rho))")
