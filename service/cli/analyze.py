"""flutterscope analyze: follow a recorded run offline with exactly the code of the online
service, and print its flutter prediction ('--json' for the machine-readable summary,
'--plot' for the last prediction's flutter diagram with each damping ratio's interval).

The identification options default to the settings the service recorded ('watch --record');
an option typed here overrides its recorded value. A recording without them ('record', also
of a run a service followed with other options) is analysed with the defaults: type the
service's options to match its answer. Either is reported in one line on stderr."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from flutterscope.cli import UsageError
from flutterscope.cli.paths import check_plot_path, check_recording_path, writing
from flutterscope.cli.tracker_options import (
    add_tracker_arguments,
    refused_options,
    settings_from_arguments,
    shown,
    sweep_caveat,
)

if TYPE_CHECKING:
    from flutterscope.online.analysis import AnalysisResult
    from flutterscope.online.settings import TrackerSettings
    from flutterscope.wire import flutterscope_pb2 as pb


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "analyze",
        help="identify and predict from a recording (MCAP), as the service would have live",
        description=__doc__,
    )
    parser.add_argument("recording", type=Path, metavar="FILE.mcap",
                        help="the recording to analyse (watch --record, record, sim --record)")
    parser.add_argument("--run", metavar="RUN", help="run id (needed when the file has several)")
    add_tracker_arguments(parser, from_recording=True)
    # --dynamic-pressures and --atmosphere are parsed in run(): one line when bad (an
    # argparse type's error prints the whole usage first)
    parser.add_argument("--dynamic-pressures", metavar="Q1,Q2,...",
                        help="also predict the modes at these dynamic pressures [Pa] (from "
                        "every sample, and from the model the run converged on)")
    parser.add_argument("--atmosphere", metavar="altitude=ALT_M",
                        help="also report the flutter point of a flight at this geopotential "
                        "altitude of the ISA troposphere, 0 to 11000 m (the velocity varied at "
                        "its density; --model rational only, and it assumes the aerodynamics "
                        "do not change with Mach number)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--plot", type=Path, metavar="FILE.png",
                        help="also write the last prediction's flutter diagram, each damping "
                        "ratio's 95 %% interval shaded (format by suffix: png, pdf, svg)")
    parser.set_defaults(func=run)


def typed_options(args: argparse.Namespace) -> tuple[TrackerSettings, list[str]]:
    """The tracker settings typed on the command line (the parser's default None: not
    typed) checked with the defaults for the others, and the names of those typed."""
    from flutterscope.online.settings import recorded_fields

    typed = [name for name in recorded_fields() if getattr(args, name) is not None]
    # settings_from_arguments gives the options not in the namespace their defaults
    typed_values = {name: getattr(args, name) for name in typed}
    return settings_from_arguments(argparse.Namespace(**typed_values)), typed


def analysis_options(options: TrackerSettings, typed: list[str],
                     message: pb.TrackerSettings | None,
                     recording: str = "the recording") -> tuple[TrackerSettings, str]:
    """The settings a recording's ``message`` records (None: the defaults in ``options``)
    overridden by the ``typed`` ones of ``options``, and the line that says which were
    used (``recording``: how it names the file)."""
    from dataclasses import asdict

    from flutterscope.online.settings import TrackerSettings
    from flutterscope.wire.convert import tracker_settings

    if message is None:
        # a `record` of a service's run: its answer is the live one only with its options
        return options, (f"analyze: no tracker settings in {recording} (only watch --record "
                         "writes them): analysed with the defaults"
                         + ("" if not typed else " except " + shown(options, typed))
                         + "; pass the service's options to match its answer")
    recorded = tracker_settings(message)
    merged = {**asdict(recorded), **{name: getattr(options, name) for name in typed}}
    # Recorded options a typed one refuses (another --model than the recording's: its lag
    # roots, its prefilter) go back to their defaults; typed ones are checked as typed.
    for name in set(refused_options(merged)) - set(typed):
        merged[name] = getattr(options, name)
    settings = TrackerSettings(**merged)
    if not typed:
        return settings, "analyze: the service's recorded settings: " + shown(settings)
    return settings, ("analyze: the service's recorded settings, except "
                      + shown(settings, typed) + " typed here (recorded "
                      + shown(recorded, typed) + ")")


def run(args: argparse.Namespace) -> int:
    from flutterscope.files.recording import (
        TRUNCATED_TEXT,
        analyze_recording,
        is_complete,
        read_settings,
    )
    from tqdm import tqdm

    options, typed = typed_options(args)
    pressures = None if args.dynamic_pressures is None else _pressures(args.dynamic_pressures)
    altitude = None if args.atmosphere is None else _atmosphere(args.atmosphere)
    check_recording_path(args.recording)
    if args.plot is not None:
        check_plot_path(args.plot)  # before the analysis, which may take minutes
    try:
        options, line = analysis_options(options, typed, read_settings(args.recording),
                                           str(args.recording))
        print(line, file=sys.stderr)
        if not is_complete(args.recording):  # as info says it: the samples may end early
            print(f"analyze: {args.recording}: {TRUNCATED_TEXT}; analysed up to its last "
                  "flush", file=sys.stderr)
        caveat = sweep_caveat(options, "analyze")
        if caveat:
            print(caveat, file=sys.stderr)
        if altitude is not None:
            _check_atmosphere(options, caveat)
        with tqdm(unit="sample", desc="analysed", leave=False, disable=None) as progress:

            def advance(done: int, total: int) -> None:
                progress.total = total
                progress.update(done - progress.n)

            # the result needs the final prediction and the one at the stop only
            result = analyze_recording(args.recording, run_id=args.run, settings=options,
                                       on_progress=advance, keep_predictions=False,
                                       dynamic_pressures=pressures, altitude=altitude)
    except ValueError as error:
        raise UsageError(str(error)) from None
    summary = result.to_json()
    plotted = _plot(result, args.plot) if args.plot is not None else True
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0 if plotted else 1
    print(f"run {summary['run_id']}: {summary['samples']} samples, model {summary['model']}, "
          f"dynamic pressure {summary['dynamic_pressure']:.6g} Pa, "
          f"identifiable: {_identifiable_text(summary)}")
    names = result.run.modes
    exact_frequency = result.run.reference_frequency
    exact_damping = result.run.reference_damping_ratio
    for index, mode in enumerate(summary["current"]):
        exact = "" if exact_frequency is None or exact_damping is None else (
            f" (exact, from the run's RunInfo: {exact_frequency[index]:.6g} rad/s, "
            f"{exact_damping[index]:.4g})")
        print(f"  mode {index} ({names[index]}): {mode['frequency']:.6g} rad/s, damping ratio "
              f"{mode['damping_ratio']:.4g}{exact}")
    flutter = summary["flutter"]
    if flutter is None:
        reason = result.final.reason if result.final is not None else "no samples"
        print(f"  no flutter predicted ({reason})")
    else:
        print(f"  flutter at {_flutter_text(flutter, names, result.sweep)}")
    exact = result.run.reference_flutter_dynamic_pressure
    if exact:  # a simulation that knows its answer (a zero would be no answer to compare)
        print(f"  {_reference_text(exact, flutter, result)}")
    converged = summary["converged_at_step"]
    if converged is None:
        print("  not converged")
    elif summary["flutter_at_convergence"] not in (None, flutter):
        # the answer a service would have stopped the run on, when the last one differs
        print(f"  converged at step {converged}, on flutter at "
              f"{_flutter_text(summary['flutter_at_convergence'], names, result.sweep)}")
    else:
        print(f"  converged at step {converged}")
    if result.n_gaps:
        print(f"  {result.n_gaps} gaps in the steps (identification restarted at each)")
    if result.divergence_reason:
        print(f"  {result.divergence_reason}")
    if result.altitude is not None:
        _print_matched(result, names)
    for key, label in (("predicted", "from every sample"),
                       ("predicted_at_convergence", "from the model it converged on")):
        if summary.get(key) is not None:
            _print_points(summary[key], names, label)
    return 0 if plotted else 1


def _reference_text(exact: float, flutter: dict | None, result: AnalysisResult) -> str:
    """The run's exact flutter point (RunInfo's, found along the density at the run's
    velocity) and the prediction's error against it, which only a density sweep's
    prediction has: a velocity sweep's flutter point is another condition."""
    if result.run.reference_divergence:
        return (f"exact first instability (from the run's RunInfo): static divergence at "
                f"{exact:.6g} Pa, which the flutter point above (the oscillating branches') "
                "is not")
    text = f"exact flutter (from the run's RunInfo) at {exact:.6g} Pa"
    if result.sweep != "density":
        return (f"{text}, along the density sweep at V = {result.run.condition.velocity:.4g} "
                f"m/s: not comparable with this {result.sweep} sweep's flutter point")
    if flutter is None:
        return text
    return f"{text}, predicted {100 * (flutter['dynamic_pressure'] / exact - 1):+.3g} %"


def _pressures(text: str) -> list[float]:
    """``Q1,Q2,...`` as dynamic pressures > 0 [Pa] (UsageError naming the option)."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if not values or not all(value > 0 for value in values):
        raise UsageError(f"--dynamic-pressures: expected dynamic pressures > 0 [Pa] "
                         f"separated by commas; found {text!r}")
    return values


def _atmosphere(text: str) -> float:
    """``altitude=ALT_M`` as a geopotential altitude of the ISA troposphere [m] (UsageError
    naming the option)."""
    from flutterscope.model.atmosphere import isa_density

    name, _, value = text.partition("=")
    try:
        altitude = float(value) if name == "altitude" else None
        if altitude is not None:
            isa_density(altitude)
    except ValueError:
        altitude = None
    if altitude is None:
        raise UsageError(
            f"--atmosphere: expected altitude=ALT_M, a geopotential altitude in [0, 11000] m "
            f"(the ISA troposphere); found {text!r}")
    return altitude


def _check_atmosphere(options: TrackerSettings, caveat: str | None) -> None:
    """UsageError unless ``options`` identify the rational model; the velocity sweep's
    caveat on stderr when not said already (``caveat``)."""
    from flutterscope.online.settings import VELOCITY_SWEEP_CAVEAT

    if options.model != "rational":
        raise UsageError(f"--atmosphere: expected the rational model (a flight at another "
                         f"density needs lags in reduced frequency); found model "
                         f"{options.model!r}")
    if caveat is None:
        print(f"analyze: --atmosphere: {VELOCITY_SWEEP_CAVEAT}", file=sys.stderr)


def _print_matched(result: AnalysisResult, names) -> None:
    """The atmosphere-matched flutter point in words, and the converged model's when that
    differs."""
    from flutterscope.model.atmosphere import isa_density

    def text(point) -> str:
        interval = "" if point.interval is None else (
            f" [{point.interval[0]:.6g}, {point.interval[1]:.6g}]")
        return (f"V = {point.velocity:.4g} m/s, q = {point.dynamic_pressure:.6g} Pa{interval}, "
                f"{point.frequency:.6g} rad/s, mode {point.mode} ({names[point.mode]})")

    where = (f"at ISA altitude {result.altitude:g} m (rho = {isa_density(result.altitude):.4g} "
             "kg/m^3, the velocity varied)")
    if result.matched is None:
        top = result.settings.grid_max_ratio * result.dynamic_pressure
        identified = result.final is not None and result.final.identifiable
        print(f"  no flutter {where} " + (f"up to {top:.6g} Pa" if identified
                                           else "(the model is not identifiable)"))
        return
    print(f"  flutter {where}: {text(result.matched)}")
    at_convergence = result.matched_at_convergence
    if at_convergence is not None and at_convergence != result.matched:
        print(f"  ... from the model it converged on: {text(at_convergence)}")


def _print_points(points: list[dict], names, label: str) -> None:
    """The ``predicted`` table of ``--dynamic-pressures`` in words."""
    if not points:
        print(f"  predicted {label}: nothing (the model is not identifiable)")
        return
    print(f"  predicted {label}:")
    for point in points:
        modes = "; ".join(
            f"mode {index} ({names[index]}) {mode['frequency']:.6g} rad/s "
            f"[{mode['frequency_interval'][0]:.6g}, {mode['frequency_interval'][1]:.6g}], "
            f"damping ratio {mode['damping_ratio']:.4g} "
            f"[{mode['damping_ratio_interval'][0]:.4g}, "
            f"{mode['damping_ratio_interval'][1]:.4g}]"
            for index, mode in enumerate(point["modes"]))
        print(f"    {point['dynamic_pressure']:.6g} Pa: {modes}")


def _flutter_text(flutter: dict, names, sweep: str) -> str:
    """A ``--json`` flutter point in words: along which ``sweep`` (docs/method.md §1.4: the
    density varied at the run's velocity, or the velocity at its density), the varied
    quantity, pressure, interval, frequency, mode."""
    interval = flutter["interval"]
    along = (f"V = {flutter['velocity']:.4g} m/s, density varied: rho = "
             f"{flutter['density']:.4g} kg/m^3" if sweep == "density" else
             f"rho = {flutter['density']:.4g} kg/m^3, velocity varied: V = "
             f"{flutter['velocity']:.4g} m/s")
    return (f"{along}, q = {flutter['dynamic_pressure']:.6g} Pa"
            + (f" [{interval[0]:.6g}, {interval[1]:.6g}]" if interval else "")
            + f", {flutter['frequency']:.6g} rad/s, mode {flutter['mode']} "
            f"({names[flutter['mode']]})")


def _identifiable_text(summary: dict) -> str:
    """yes, no, or "current modes only" for a model that predicts nothing else (coupled)."""
    if summary["identifiable"]:
        return "yes"
    return "current modes only" if summary["current"] else "no"


def _plot(result: AnalysisResult, path: Path) -> bool:
    """Write the final prediction's diagram to ``path``; False (said on stderr) when there
    is none to draw."""
    final = result.final
    if final is None or not final.identifiable:
        reason = "no samples" if final is None else final.reason
        print(f"analyze: no diagram to plot ({reason}); {path} not written", file=sys.stderr)
        return False
    from flutterscope.figures.diagram import predicted_diagram_figure
    from flutterscope.figures.save import save_figure

    figure = predicted_diagram_figure(final, result.run)
    with writing(path, "--plot"):  # e.g. no permission to write there
        save_figure(figure, path)
    print(f"analyze: wrote {path}", file=sys.stderr)
    return True
