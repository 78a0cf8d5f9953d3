"""Figures read back as images."""

import matplotlib.colors
import matplotlib.image
import numpy as np
from flutterscope.model.flutter import FlutterDiagram
from flutterscope.model.statespace import modal_eigenvalue
from flutterscope.plots import figure_formats, plot_flutter_diagram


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
    plot_flutter_diagram(flutter, plain, sweep="dynamic_pressure")
    plot_flutter_diagram(flutter, shaded, sweep="dynamic_pressure",
                         damping_band=(flutter.damping_ratio - width,
                                       flutter.damping_ratio + width))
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
