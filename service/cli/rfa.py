"""``flutterscope rfa MODEL|CASE``: rational fit of Q(ik) and its error per element."""

from __future__ import annotations

import logging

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
    from flutterscope.cli import UsageError, option_error
    from flutterscope.cli.flutter import fit_options, resolve_model
    from flutterscope.cli.paths import check_plot_path, writing
    from flutterscope.model.flutter import WarnOnce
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
        # The state space of each refit is swept over a range the user never asked for
        # (flutter's default, widened until flutter): what its mode tracking meets there
        # (bah: an ambiguous step at 1117 m/s) says nothing of the fit printed, so at INFO
        fit, _ = rational_fit(model, options, sweep="velocity", warn_once=WarnOnce(
            level=logging.INFO, context="the fit's flutter-matching sweep: "))
    except ValueError as error:
        raise option_error(error, FIT_FIELD_OPTIONS) from None
    roots = "" if not len(fit.roots) else (
        " roots " + ", ".join(f"{root:.4g}" for root in fit.roots) + ";")
    matched = ("" if fit.matched_frequency is None
               else f" exact at k = {fit.matched_frequency:.4g};")
    zero = fit.zero_elements
    k = fit.reduced_frequencies
    # the flutter range first: it is what the fit is for and what the 2 % warning measures
    print(f"{fit.method} fit, {fit.aerodynamics.n_states} aerodynamic states;{roots}{matched} "
          f"error per element for k <= {fit.flutter_range:g}, relative to max(element, 0.1 x "
          "its modes' diagonal scale) (rows: force on mode i, columns: mode j"
          + ("; -: no aerodynamics, zero in the table" if zero.any() else "") + "):")
    _print_table(fit.flutter_range_error, zero)
    print(f"relative error per element over the whole table, k {k.min():g} .. {k.max():g}"
          + (f" (the element weighting weights k > {fit.flutter_range:g} down by "
             f"({fit.flutter_range:g}/k)^16)"
             if k.max() > fit.flutter_range and args.weighting == "element"
             and args.method != "pade" else "") + ":")  # (Pade's fit is unweighted)
    _print_table(fit.relative_error, zero)
    if args.plot:
        from flutterscope.figures.rfa import rational_fit_figure
        from flutterscope.figures.save import save_figure

        figure = rational_fit_figure(fit, mode_names=model.modes)
        with writing(args.plot, "--plot"):
            save_figure(figure, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _print_table(errors, zero) -> None:
    """One error table (rows: force on mode i), ``-`` where the element has no
    aerodynamics, and its largest and median over the other elements."""
    import numpy as np

    shown = np.where(zero, np.nan, errors)
    with np.printoptions(linewidth=200, formatter={
            "float": lambda value: "        -" if np.isnan(value) else f"{value:9.2e}"}):
        print(shown)
    kept = errors[~zero] if (~zero).any() else errors.ravel()
    print(f"largest {kept.max():.3e}, median {np.median(kept):.3e}")
