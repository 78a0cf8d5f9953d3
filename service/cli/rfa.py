"""``flutterscope rfa MODEL|CASE``: rational fit of Q(ik) and its error per element."""

from __future__ import annotations

#: The option of each fit field the library's messages name ('denominator_order: ...').
FIT_FIELD_OPTIONS = {"denominator_order": "--denominator-order",
                     "numerator_order": "--numerator-order", "lags": "--lags",
                     "weighting": "--weighting", "match_frequency": "--match"}
DEFAULT_DENOMINATOR_ORDER = 2


def register(subparsers) -> None:
    from flutterscope.cli.flutter import FIT_CHOICES, add_fit_arguments, add_model_arguments

    parser = subparsers.add_parser(
        "rfa", help="rational function fit of Q(ik), error table and plot",
        description="Fit the model's Q(ik) with Roger's shared lags, Karpel's minimum-state "
                    "form or the paper's per-element Pade form, print each element's "
                    "relative error, optionally plot tabulated against fitted values (the "
                    "paper's figure 4).",
    )
    add_model_arguments(parser)
    parser.add_argument("--method", choices=FIT_CHOICES, default="roger",
                        help="fit form (default roger)")
    add_fit_arguments(parser)
    parser.add_argument("--denominator-order", type=int, metavar="N",
                        help="Pade denominator order n, 1..3 (default 2; --method pade only)")
    parser.add_argument("--numerator-order", type=int, metavar="M",
                        help="Pade numerator order m <= n + 2 (default n + 2; --method pade "
                        "only)")
    parser.add_argument("--plot", metavar="FILE.png", help="write tabulated vs fitted Q")
    parser.set_defaults(func=run)


def run(args) -> int:
    import numpy as np
    from flutterscope.cli import UsageError, option_error
    from flutterscope.cli.flutter import fit_options, resolve_model
    from flutterscope.cli.paths import check_plot_path, writing
    from flutterscope.model.sweep import rational_fit

    for name in ("denominator_order", "numerator_order"):
        if getattr(args, name) is not None and args.method != "pade":  # else ignored
            raise UsageError(f"{FIT_FIELD_OPTIONS[name]}: expected only with --method pade; "
                             f"found --method {args.method}")
    if args.denominator_order is None:
        args.denominator_order = DEFAULT_DENOMINATOR_ORDER
    model = resolve_model(args.model, args.overrides, args.modes)
    if args.plot:
        check_plot_path(args.plot)  # before the fit
    options = fit_options(args, args.method)
    try:
        fit, _ = rational_fit(model, options, sweep="velocity")
    except ValueError as error:
        raise option_error(error, FIT_FIELD_OPTIONS) from None
    roots = "" if not len(fit.roots) else (
        " roots " + ", ".join(f"{root:.4g}" for root in fit.roots) + ";")
    matched = ("" if fit.matched_frequency is None
               else f" exact at k = {fit.matched_frequency:.4g};")
    print(f"{fit.method} fit, {fit.aerodynamics.n_states} aerodynamic states;{roots}{matched} "
          "relative error per element over the table (rows: force on mode i, columns: "
          "mode j):")
    with np.printoptions(precision=2, linewidth=200, formatter={"float": "{:9.2e}".format}):
        print(fit.relative_error)
    print(f"largest {fit.relative_error.max():.3e}, median {np.median(fit.relative_error):.3e}")
    print(f"error per element for k <= {fit.flutter_range:g}, relative to max(element, "
          f"0.1 x its modes' diagonal scale):")
    with np.printoptions(precision=2, linewidth=200, formatter={"float": "{:9.2e}".format}):
        print(fit.flutter_range_error)
    print(f"largest {fit.flutter_range_error.max():.3e}, median "
          f"{np.median(fit.flutter_range_error):.3e}")
    if args.plot:
        from flutterscope.figures.rfa import rational_fit_figure
        from flutterscope.figures.save import save_figure

        figure = rational_fit_figure(fit, mode_names=model.modes)
        with writing(args.plot, "--plot"):
            save_figure(figure, args.plot)
        print(f"wrote {args.plot}")
    return 0
