"""``flutterscope demo`` (interim): p-k flutter analysis of the built-in typical section."""

from __future__ import annotations

DEFAULT_OUTPUT = "runs/demo/flutter.png"


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo", help="flutter analysis of the built-in typical section",
        description="p-k velocity sweep of the typical section (Hodges & Pierce defaults, "
                    "exact Theodorsen): prints the flutter point, writes the flutter diagram.",
    )
    parser.add_argument("-o", "--output", default=DEFAULT_OUTPUT, metavar="FILE.png",
                        help=f"flutter diagram to write (default {DEFAULT_OUTPUT})")
    parser.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from flutterscope.cli.flutter import describe
    from flutterscope.model.analysis import flutter_analysis
    from flutterscope.model.cases import build_case
    from flutterscope.plots import plot_flutter_diagram

    model = build_case("typical-section")
    diagram = flutter_analysis(model, method="pk", sweep="velocity", points=120)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    plot_flutter_diagram(diagram, args.output, sweep="velocity", mode_names=model.modes,
                         title=f"{model.name}\np-k, velocity sweep")
    print(model.name)
    print(describe(diagram.flutter, "velocity"))
    if diagram.flutter is not None:
        print(f"U/(b omega_theta) = {diagram.flutter.velocity:.4f} (Hodges & Pierce: 2.184), "
              f"omega/omega_theta = {diagram.flutter.frequency:.4f} (0.649)")
    print(f"wrote {args.output}")
    return 0
