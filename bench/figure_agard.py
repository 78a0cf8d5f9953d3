"""The seed's Figures 5-6 for the AGARD 445.6 wing: p-k's damping and frequency lines against
dynamic pressure, and the modes identified from ``sim`` runs below flutter.

The built-in case ``agard-445.6`` at ``MACH`` is simulated (``flutterscope sim``, random
forcing on every mode, no noise, the default step and fit) at ``FRACTIONS`` of p-k's flutter
dynamic pressure (a density sweep at the case's velocity, the direction ``sim`` predicts
along) for ``STEPS`` samples; each recording is analysed (``flutterscope analyze --json``)
with each model of ``MODELS``, and the modes it identified at the run's own dynamic pressure
are drawn over p-k's lines on the same table. Prints the points against p-k's branches.
Run with ``python -m bench.figure_agard -o agard_vg.png``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
from flutterscope.figures.diagram import add_reference_points, flutter_diagram_figure
from flutterscope.figures.save import save_figure
from flutterscope.files.cases import build_case
from flutterscope.model.sweep import flutter_analysis

from bench.bench_agard import _run

MACH = "0.901"
FRACTIONS = (0.2, 0.4, 0.6, 0.8)
STEPS = 20_000
#: Model name of ``analyze --model`` -> (legend, marker).
MODELS = {"mimo-ar": ("MIMO* (sim runs)", "o"), "rational": ("rational (sim runs)", "s")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=Path("agard_vg.png"))
    args = parser.parse_args()
    model = build_case("agard-445.6", {"mach": MACH})
    flutter = flutter_analysis(model, sweep="density").flutter
    diagram = flutter_analysis(model, sweep="density", start=0.05 * flutter.density,
                               stop=1.1 * flutter.density, points=80)
    figure = flutter_diagram_figure(
        diagram, sweep="dynamic_pressure", mode_names=list(model.modes),
        title=f"AGARD 445.6 weakened wing, Mach {MACH}, {model.velocity:.1f} m/s: p-k on the "
              f"doublet-lattice table (lines) and the modes identified from sim runs at "
              f"{', '.join(f'{f:.0%}' for f in FRACTIONS)} of its flutter point ({STEPS} steps "
              "each)")
    print(f"p-k flutter {flutter.dynamic_pressure:.1f} Pa at {model.velocity:.3f} m/s, "
          f"{flutter.frequency:.2f} rad/s\n")
    print("| run at [Pa] | model | mode | identified zeta | p-k zeta | identified omega "
          "[rad/s] | p-k omega [rad/s] |")
    print("|---|---|---|---|---|---|---|")
    found = {name: [] for name in MODELS}
    with tempfile.TemporaryDirectory() as folder:
        for fraction in FRACTIONS:
            pressure = fraction * flutter.dynamic_pressure
            path = Path(folder) / f"run-{fraction}.mcap"
            _run(["sim", "agard-445.6", "--set", f"mach={MACH}", "--dynamic-pressure",
                  f"{pressure:.1f}", "--steps", str(STEPS), "--record", str(path)])
            for name in MODELS:
                report = json.loads(_run(["analyze", str(path), "--json", "--model", name]))
                for mode, current in enumerate(report["current"] or []):
                    found[name].append((pressure, current["damping_ratio"],
                                        current["frequency"]))
                    pk_zeta = np.interp(pressure, diagram.dynamic_pressure,
                                        diagram.damping_ratio[:, mode])
                    pk_omega = np.interp(pressure, diagram.dynamic_pressure,
                                         diagram.frequency[:, mode])
                    print(f"| {pressure:.0f} | {name} | {model.modes[mode]} "
                          f"| {current['damping_ratio']:.4f} | {pk_zeta:.4f} "
                          f"| {current['frequency']:.2f} | {pk_omega:.2f} |", flush=True)
    for name, (label, marker) in MODELS.items():
        points = np.array(found[name]).reshape(-1, 3)
        add_reference_points(figure, points[:, 0], points[:, 1], points[:, 2], label,
                             marker=marker)
    # The flutter label in the empty band between the second bending's and the second
    # torsion's frequencies: matplotlib's "best" put it on the first bending's points.
    figure.axes[1].legend(loc="center", bbox_to_anchor=(0.5, 0.75), fontsize="small")
    save_figure(figure, args.output)
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
