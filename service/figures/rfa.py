"""The rational fit of an aerodynamic table as a matplotlib figure (no pyplot, no backend):
tabulated against fitted ``Q(ik)`` per element (the paper's figure 4), real and imaginary
parts."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from flutterscope.model.rfa import RationalFit
from matplotlib.figure import Figure

#: A table whose reduced frequencies span more than this ratio is drawn on a log k axis.
LOG_K_SPAN = 100.0
#: On a log k axis the y axes span the values up to this many times the flutter range.
Y_RANGE_FACTOR = 2.0
#: Resolution of the figure [dots per inch]; its size grows with the number of modes.
FIGURE_DPI = 90


def rational_fit_figure(fit: RationalFit, *, mode_names: Sequence[str] | None = None) -> Figure:
    """Tabulated (markers) against fitted (lines) ``Q(ik)`` per element.

    One panel per element ``(i, j)`` (force on mode ``i``, row; motion of mode ``j``,
    column; the modes named on the left and bottom edges): real part in blue, imaginary
    part in orange, against ``k``; the panel title gives the element's error over the
    flutter range (``flutter_range_error``, what the fit is for); an element without
    aerodynamics (zero in the table) is an empty panel saying so. A table spanning more
    than :data:`LOG_K_SPAN` in ``k`` (a Nastran QHH from 0.001 to 10) is drawn on a log
    ``k`` axis, so that the low reduced frequencies where flutter usually lies are not one
    crowded corner, and each y axis spans the values up to :data:`Y_RANGE_FACTOR` times the
    flutter range (``Q`` grows as ``k^2``: the top of the table would flatten the rest).

    Parameters
    ----------
    fit : RationalFit
    mode_names : sequence of str, optional
        One per mode (default: their indices).

    Returns
    -------
    Figure
    """
    n_modes = fit.tabulated.shape[1]
    names = mode_names or [str(index) for index in range(n_modes)]
    k = fit.reduced_frequencies
    logarithmic = k.min() > 0 and k.max() / k.min() > LOG_K_SPAN
    dense = (np.geomspace if logarithmic else np.linspace)(k.min(), k.max(), 400)
    fitted = fit.aerodynamics.evaluate(1j * dense)
    zero = fit.zero_elements
    shown_k = k <= Y_RANGE_FACTOR * fit.flutter_range if logarithmic else np.ones_like(k, bool)
    shown_dense = (dense <= Y_RANGE_FACTOR * fit.flutter_range if logarithmic
                   else np.ones_like(dense, bool))
    size = max(2.2, 12.0 / n_modes)
    figure = Figure(figsize=(size * n_modes, size * n_modes), dpi=FIGURE_DPI)
    axes = figure.subplots(n_modes, n_modes, squeeze=False)
    for i in range(n_modes):
        for j in range(n_modes):
            panel = axes[i, j]
            panel.tick_params(labelsize="xx-small")
            if zero[i, j]:
                panel.set_title(f"Q[{i}, {j}]", fontsize="x-small")
                panel.text(0.5, 0.5, "no aerodynamics\n(zero in the table)", ha="center",
                           va="center", fontsize="xx-small", transform=panel.transAxes)
                panel.set_xticks([])
                panel.set_yticks([])
                continue
            panel.plot(k, fit.tabulated[:, i, j].real, "o", color="C0", markersize=3)
            panel.plot(k, fit.tabulated[:, i, j].imag, "s", color="C1", markersize=3)
            panel.plot(dense, fitted[:, i, j].real, "-", color="C0", linewidth=1)
            panel.plot(dense, fitted[:, i, j].imag, "-", color="C1", linewidth=1)
            # Indices in the title, names on the edges: a model's mode names (the BAH
            # wing's "m5_elastic_8.703Hz_noaero") are wider than a panel.
            panel.set_title(f"Q[{i}, {j}]  err {fit.flutter_range_error[i, j]:.1e}",
                            fontsize="x-small")
            if logarithmic:
                panel.set_xscale("log")
                values = np.concatenate([fit.tabulated[shown_k, i, j], fitted[shown_dense, i, j]])
                low = min(values.real.min(), values.imag.min())
                high = max(values.real.max(), values.imag.max())
                margin = 0.08 * (high - low) or 0.08 * max(abs(high), 1e-300)
                panel.set_ylim(low - margin, high + margin)
    for index, name in enumerate(names):
        axes[index, 0].set_ylabel(f"{index}: {name}", fontsize="xx-small")
        axes[-1, index].set_xlabel(f"k [-]\n{index}: {name}", fontsize="xx-small")
    window = (f"; y axes span k <= {Y_RANGE_FACTOR * fit.flutter_range:g}" if logarithmic
              else "")
    figure.suptitle(
        f"{fit.method} fit of Q(ik): markers tabulated, lines fitted; blue Re Q, orange Im Q; "
        f"err: error for k <= {fit.flutter_range:g} (rfa's first table){window}",
        fontsize="small",
    )
    # room for the suptitle, which tight_layout does not count (about a third of an inch)
    figure.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.35 / figure.get_figheight()))
    return figure
