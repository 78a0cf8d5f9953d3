"""The frequency panel of the live view's diagram has no band: it logs no band entity,
neither drawn nor cleared, while the damping panel draws and clears its own."""

import numpy as np
from flutterscope.viewer import LiveView
from flutterscope.viewer_sinks import ViewerTarget
from rerun.chunk import RrdReader


def test_only_the_damping_panel_logs_a_band_entity(tmp_path):
    path = tmp_path / "view.rrd"
    view = LiveView.open(ViewerTarget(kind="save", path=path), min_prediction_interval=0.0)
    view.add_run("r1", ("plunge", "pitch"), 0.5)
    grid = np.linspace(0.0, 2.0, 5)
    damping = np.column_stack([0.02 - 0.02 * grid, 0.05 + 0.0 * grid])
    frequency = np.column_stack([0.4 + 0.1 * grid, 0.9 - 0.1 * grid])
    # a prediction with a damping band, then one without (which clears the damping band)
    for step, band in ((1, (damping - 0.01, damping + 0.01)), (2, None)):
        view.log_prediction("r1", step, 0.1 * step, dynamic_pressure=grid, damping_ratio=damping,
                            damping_band=band, frequency=frequency, flutter_dynamic_pressure=None,
                            flutter_interval=None, flutter_frequency=None, identifiable=True,
                            converged=False, reason="test")
    view.close()
    entities = {chunk.entity_path for chunk in RrdReader(path).stream().to_chunks()}
    assert "/runs/r1/diagram/frequency/branches" in entities  # the panel was drawn
    assert "/runs/r1/diagram/damping/band" in entities
    assert not [entity for entity in entities
                if entity.startswith("/runs/r1/diagram/frequency/band")]
