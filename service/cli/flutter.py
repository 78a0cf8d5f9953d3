"""``flutterscope flutter MODEL|CASE``: flutter diagram and flutter point of a model."""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from pathlib import Path


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "flutter", help="flutter diagram and flutter point (p-k or state space)",
        description="Track the structural modes over a velocity or density sweep and locate "
                    "the flutter point (first zero crossing of a damping ratio, positive = "
                    "stable) to 1e-4 relative. Frequencies in rad/s.",
    )
    add_model_arguments(parser)
    parser.add_argument("--method", choices=("pk", "statespace"), default="pk",
                        help="p-k on the table, or the state space of a rational fit "
                             "(default pk)")
    parser.add_argument("--fit", choices=FIT_CHOICES, default="roger",
                        help="rational fit for --method statespace (default roger)")
    add_fit_arguments(parser)
    parser.add_argument("--sweep", choices=("velocity", "density"), default="velocity",
                        help="velocity at the model's density, or density at its velocity "
                             "(default velocity)")
    parser.add_argument("--from", dest="start", type=float, metavar="X",
                        help="start of the swept variable [m/s or kg/m^3]")
    parser.add_argument("--to", dest="stop", type=float, metavar="Y",
                        help="end of the swept variable")
    parser.add_argument("--points", type=int, default=100, metavar="N",
                        help="sweep points (default 100)")
    parser.add_argument("--damping", choices=("zeta", "g"), default="zeta",
                        help="the damping of --plot and --json: the damping ratio zeta "
                             "(positive = stable), or the structural damping g = -2 zeta of "
                             "a V-g plot, in Nastran's sign (positive = unstable) (default "
                             "zeta)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--plot", metavar="FILE.png", help="write the flutter diagram")
    parser.add_argument("--compare-f06", metavar="FILE.f06",
                        help="Nastran's flutter summary at the model's Mach number: print its "
                             "flutter point and the difference, draw its V-g and V-f points "
                             "on --plot (velocity sweeps)")
    parser.set_defaults(func=run)


FIT_CHOICES = ("roger", "minimum-state", "pade")


def add_fit_arguments(parser) -> None:
    """The options of the rational fit (``FitOptions``) besides its form."""
    parser.add_argument("--lags", metavar="BETA,BETA,...",
                        help="roots of the fit [-]: Roger's lag roots, kept as given, or the "
                             "minimum-state roots (default: Roger's 4 optimized, the "
                             "minimum-state ones spread over the flutter range)")
    parser.add_argument("--n-lags", type=int, metavar="N",
                        help="number of optimized Roger lag roots (default 4) or of "
                             "minimum-state states (default max(4, modes))")
    parser.add_argument("--weighting", choices=("element", "none"), default="element",
                        help="element: each element relative to its own size over the "
                             "flutter range, high k weighted down; none: unweighted "
                             "(default element)")
    parser.add_argument("--flutter-range", type=float, default=1.0, metavar="K",
                        help="largest reduced frequency where flutter is sought [-] "
                             "(default 1)")
    parser.add_argument("--match", default="flutter", metavar="flutter|none|K",
                        help="exact fit at the flutter frequency of the fit's own state "
                             "space (found by refitting), at reduced frequency K, or nowhere "
                             "(default flutter; Pade fits take none)")


def fit_options(args, form: str):
    """The ``FitOptions`` of :func:`add_fit_arguments`' options; UsageError if bad."""
    from flutterscope.cli import UsageError
    from flutterscope.model.sweep import FitOptions

    match = args.match
    if match not in ("flutter", "none"):
        try:
            match = float(match)
        except ValueError:
            raise UsageError(f"--match: expected flutter, none or a reduced frequency [-]; "
                             f"found {args.match!r}") from None
    if not args.flutter_range > 0:
        raise UsageError(f"--flutter-range: expected a number > 0 [-]; "
                         f"found {args.flutter_range}")
    if args.n_lags is not None and args.n_lags < 1:
        raise UsageError(f"--n-lags: expected an integer >= 1; found {args.n_lags}")
    return FitOptions(
        fit=form,
        lags=parse_lag_roots(args.lags) if args.lags else None,
        n_lags=args.n_lags,
        weighting=args.weighting,
        flutter_range=args.flutter_range,
        match=None if match == "none" else match,
        pade_order=getattr(args, "denominator_order", 2),
        pade_numerator_order=getattr(args, "numerator_order", None),
    )


def add_model_arguments(parser) -> None:
    """The ``MODEL|CASE`` argument and its ``--set KEY=VALUE`` (:func:`resolve_model`)."""
    parser.add_argument("model", metavar="MODEL|CASE", help="model file (JSON) or built-in case")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="parameter of a built-in case (repeatable)")
    parser.add_argument("--modes", metavar="I,J,...|elastic",
                        help="keep only these modes (0-based indices or names, ranges I-J), "
                             "or 'elastic': all but the rigid-body modes (structural "
                             "frequency below 1e-3 of the highest); the others held at zero")


def parse_lag_roots(text: str, option: str = "--lags") -> tuple[float, ...]:
    """Roger lag roots typed as ``B1,B2,...`` (reduced frequencies [-]), as every command
    types lists; UsageError naming ``option`` otherwise (the fit checks their values)."""
    from flutterscope.cli import UsageError

    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise UsageError(f"{option}: expected comma-separated numbers (Roger lag roots [-]); "
                         f"found {text!r}") from None


def parse_modes(text: str, model):
    """The indices of ``--modes``: ``elastic``, or comma-separated indices, names and
    ``I-J`` ranges of ``model``'s modes; UsageError otherwise."""
    from flutterscope.cli import UsageError
    from flutterscope.model.pk import rigid_body_modes

    if text == "elastic":
        rigid = set(rigid_body_modes(model))
        return [index for index in range(model.n_modes) if index not in rigid]
    indices = []
    for part in text.split(","):
        part = part.strip()
        first, dash, last = part.partition("-")
        if part in model.modes:
            indices.append(model.modes.index(part))
        elif part.isdigit():
            indices.append(int(part))
        elif dash and first.isdigit() and last.isdigit() and int(first) <= int(last):
            indices.extend(range(int(first), int(last) + 1))
        else:
            raise UsageError(f"--modes: expected 'elastic' or indices 0..{model.n_modes - 1}, "
                             f"names or ranges I-J separated by commas; found {part!r} in "
                             f"{text!r}")
    if len(set(indices)) != len(indices) or max(indices) >= model.n_modes:
        raise UsageError(f"--modes: expected distinct modes of the {model.n_modes} of the "
                         f"model (0..{model.n_modes - 1}); found {text!r}")
    return indices


def resolve_model(text: str, overrides: Sequence[str] = (), modes: str | None = None):
    """A model file path or a built-in case name -> AeroelasticModel (UsageError if bad).

    Parameters
    ----------
    text : str
        A model file (JSON) or the name of a built-in case.
    overrides : sequence of str
        ``KEY=VALUE`` parameters of the built-in case (``--set``); a model file takes none.
    modes : str, optional
        ``--modes``: the subset of modes to keep (:func:`parse_modes`).
    """
    model = _resolve_model(text, overrides)
    if modes is None:
        return model
    from flutterscope.model.aeroelastic import select_modes

    return select_modes(model, parse_modes(modes, model))


def _resolve_model(text: str, overrides: Sequence[str]):
    from flutterscope.cli import UsageError
    from flutterscope.cli.case import parse_overrides
    from flutterscope.files.cases import CASES, build_case
    from flutterscope.files.modelfile import ModelFileError, load_model

    if Path(text).exists():
        if overrides:
            raise UsageError("--set applies to built-in cases, not to model files")
        try:
            return load_model(text)
        except ModelFileError as error:
            raise UsageError(str(error)) from None
    if text in CASES:
        try:
            return build_case(text, parse_overrides(list(overrides)))
        except ValueError as error:
            raise UsageError(str(error)) from None
    raise UsageError(
        f"{text!r} is neither a model file nor a built-in case ({', '.join(sorted(CASES))})"
    )


def describe(flutter, sweep: str, mode_names) -> str:
    """One line for a FlutterPoint (or its absence): "flutter: ..." or, of a real root
    (``kind`` "divergence", frequency 0), "divergence: ..."; its mode by index (0-based, as
    in ``--json``) and name."""
    if flutter is None:
        return f"no flutter in the {sweep} sweep"
    mode = f"mode {flutter.mode} ({mode_names[flutter.mode]})"
    where = (f"velocity {flutter.velocity:.6g} m/s, density {flutter.density:.6g} kg/m^3, "
             f"dynamic pressure {flutter.dynamic_pressure:.6g} Pa")
    if flutter.kind == "divergence":
        return f"divergence: {where} (static: a real root crosses zero), {mode}"
    return (f"flutter: {where}, frequency {flutter.frequency:.6g} rad/s "
            f"({flutter.frequency / math.tau:.6g} Hz), {mode}")


def read_comparison(path: str, model, sweep: str):
    """Nastran's flutter summaries of ``path`` at ``model``'s Mach number and its flutter
    point (None without a crossing); UsageError naming ``--compare-f06`` if bad."""
    from flutterscope.cli import UsageError
    from flutterscope.files.nastran import parse_flutter_summaries, summary_flutter_point

    if sweep != "velocity":
        raise UsageError(f"--compare-f06: expected a velocity sweep (Nastran's summary is in "
                         f"velocity); found --sweep {sweep}")
    if model.mach is None:
        raise UsageError("--compare-f06: expected a model with a Mach number (mach); found "
                         "none")
    try:
        text = Path(path).read_text(errors="replace")
    except OSError as error:
        raise UsageError(f"--compare-f06: cannot read {path} ({error.strerror})") from None
    summaries = parse_flutter_summaries(text)
    at_mach = [s for s in summaries if abs(s.mach - model.mach) <= 1e-9 * max(1, model.mach)]
    if not at_mach:
        found = sorted({f"{s.mach:g}" for s in summaries})
        raise UsageError(f"--compare-f06: expected a FLUTTER SUMMARY at Mach {model.mach:g} "
                         f"(the model's) in {path}; found "
                         + (f"Mach {', '.join(found)}" if found else "no summary"))
    return at_mach, summary_flutter_point(at_mach, model.mach)


def compare_line(nastran, flutter) -> str:
    """Nastran's flutter point and ours, with the difference, in one line; its root named
    as ours are, by the 0-based index of the mode it starts from (Nastran's POINT - 1)."""
    if nastran is None:
        return "nastran: no flutter crossing in its summary"
    text = (f"nastran: velocity {nastran['velocity']:.6g} m/s, frequency "
            f"{math.tau * nastran['frequency_hz']:.6g} rad/s ({nastran['frequency_hz']:.6g} "
            f"Hz), mode {nastran['point'] - 1} (its POINT {nastran['point']})")
    if flutter is not None:
        hertz = flutter.frequency / math.tau
        text += (f"; difference: velocity {flutter.velocity - nastran['velocity']:+.4g} m/s "
                 f"({100 * (flutter.velocity / nastran['velocity'] - 1):+.3f} %), frequency "
                 f"{100 * (hertz / nastran['frequency_hz'] - 1):+.3f} %")
    return text


def beyond_the_table(model, diagram, sweep: str) -> str:
    """A line saying a velocity sweep went beyond the velocity of a table with a Mach number
    (a compressible one, a Nastran QHH), where that Mach number is no longer the flight's;
    "" otherwise."""
    top = float(max(diagram.velocity))
    if model.mach is None or sweep != "velocity" or top <= model.velocity * (1 + 1e-9):
        return ""
    return (f"note: the sweep reaches {top:.4g} m/s, {top / model.velocity:.3g} times the "
            f"velocity of the table's condition ({model.velocity:.4g} m/s); the Mach "
            f"{model.mach:g} table stands for every velocity (an unmatched analysis)")


def nastran_report(nastran) -> dict | None:
    """The ``nastran`` object of ``--json`` in the document's own rule (frequencies in rad/s,
    modes by 0-based index): ``{"velocity", "frequency", "mode", "point"}``, ``point``
    Nastran's own 1-based root number."""
    if nastran is None:
        return None
    return {"velocity": nastran["velocity"], "frequency": math.tau * nastran["frequency_hz"],
            "mode": nastran["point"] - 1, "point": nastran["point"]}


def json_report(diagram, model, args, nastran) -> dict:
    """The ``--json`` document: :func:`~flutterscope.model.sweep.diagram_report`'s, with
    the modes' names and rigid-body flags, the damping measure (``g = -2 zeta`` in the
    points instead of ``damping_ratio`` with ``--damping g``) and Nastran's point."""
    from flutterscope.model.pk import rigid_body_modes
    from flutterscope.model.sweep import diagram_report

    report = diagram_report(diagram, method=args.method, sweep=args.sweep)
    rigid = set(rigid_body_modes(model))
    report["damping"] = args.damping
    report["modes"] = [{"name": name, "rigid_body": index in rigid}
                       for index, name in enumerate(model.modes)]
    if args.damping == "g":
        for point in report["points"]:
            for mode in point["modes"]:
                mode["g"] = -2.0 * mode.pop("damping_ratio")
    if args.compare_f06:
        report["nastran"] = nastran_report(nastran)
    return report


def run(args) -> int:
    import json

    import numpy as np
    from flutterscope.cli import UsageError
    from flutterscope.cli.paths import check_plot_path, writing
    from flutterscope.model.sweep import flutter_analysis
    from tqdm import tqdm

    model = resolve_model(args.model, args.overrides, args.modes)
    if args.plot:
        check_plot_path(args.plot)  # before the sweep, which may take minutes
    if args.points < 2:  # flutter_analysis's own check, in the option's words
        raise UsageError(f"--points: expected an integer >= 2; found {args.points}")
    if (args.start is None) != (args.stop is None):
        raise UsageError("--from and --to go together: give both or neither")
    if args.method == "pk":  # p-k solves on the table itself: a fit's options would go unused
        given = [option for option, value, default in (
            ("--fit", args.fit, "roger"), ("--lags", args.lags, None),
            ("--n-lags", args.n_lags, None), ("--weighting", args.weighting, "element"),
            ("--flutter-range", args.flutter_range, 1.0), ("--match", args.match, "flutter"),
        ) if value != default]
        if given:
            raise UsageError(f"{given[0]}: expected only with --method statespace (p-k "
                             f"solves on the table, no rational fit); found it with --method "
                             "pk")
    comparison = (read_comparison(args.compare_f06, model, args.sweep)
                  if args.compare_f06 else None)
    if comparison is not None and args.start is None:
        # the summary's own velocities: the same range as Nastran's, not 3x beyond the table
        velocities = np.concatenate([summary.velocity for summary in comparison[0]])
        args.start, args.stop = float(velocities.min()), float(velocities.max())
    index = 0 if args.sweep == "velocity" else 1
    with tqdm(total=None, unit="solve", leave=False, disable=args.json or None,
              file=sys.stderr) as bar:
        def progress(velocity: float, density: float) -> None:
            bar.update(1)
            bar.set_postfix_str(f"{args.sweep} {(velocity, density)[index]:.4g}", refresh=False)

        try:
            diagram = flutter_analysis(
                model, method=args.method, sweep=args.sweep, start=args.start,
                stop=args.stop, points=args.points, fit=fit_options(args, args.fit),
                progress=progress,
            )
        except ValueError as error:
            from flutterscope.cli import option_error
            from flutterscope.cli.rfa import FIT_FIELD_OPTIONS

            raise option_error(error, {"start": "--from", "stop": "--to", "points": "--points",
                                       **FIT_FIELD_OPTIONS}) from None
    if args.plot:
        from flutterscope.figures.diagram import flutter_diagram_figure
        from flutterscope.figures.save import save_figure
        from flutterscope.model.pk import rigid_body_modes

        figure = flutter_diagram_figure(
            diagram, sweep=args.sweep, damping=args.damping, mode_names=model.modes,
            title=f"{model.name}\n{args.method}, {args.sweep} sweep",
            muted=rigid_body_modes(model),
        )
        if comparison is not None:
            from flutterscope.figures.diagram import add_reference_points

            # Nastran's root p = omega (g/2 + i), g positive unstable: zeta = -Re p / |p|;
            # its real roots (frequency 0) are left out
            rows = [np.column_stack([s.velocity, s.damping, s.frequency_hz])
                    for s in comparison[0]]
            table = np.vstack(rows)
            table = table[table[:, 2] > 0]
            half_g = table[:, 1] / 2
            add_reference_points(figure, table[:, 0], -half_g / np.sqrt(1 + half_g**2),
                                 math.tau * table[:, 2],
                                 f"Nastran ({Path(args.compare_f06).name})",
                                 damping=args.damping)
        with writing(args.plot, "--plot"):
            save_figure(figure, args.plot)
    if args.json:
        print(json.dumps(json_report(diagram, model, args,
                                     None if comparison is None else comparison[1])))
    else:
        print(describe(diagram.flutter, args.sweep, model.modes))
        beyond = beyond_the_table(model, diagram, args.sweep)
        if beyond:
            print(beyond)
        if comparison is not None:
            print(compare_line(comparison[1], diagram.flutter))
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
