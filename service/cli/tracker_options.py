"""The identification options that ``watch``, ``analyze`` and ``demo`` share: the recorded
fields of :class:`~flutterscope.online.settings.TrackerSettings` on the command line.

One option per recorded field, in the field's order (that of the ``TrackerSettings``
message), named after it (``predict_every`` is ``--predict-every``), with its default, its
type and its check from the dataclass: the command line and the library cannot disagree.
This module adds only how each option is typed and explained (tests/test_cli_tracker_options.py
pins the options to the fields).

Not a command: it is not in ``COMMAND_MODULES``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

from flutterscope.cli import UsageError

if TYPE_CHECKING:
    from flutterscope.online.settings import TrackerSettings


def option_flag(name: str) -> str:
    """The command-line spelling of a tracker option: ``predict_every`` -> ``--predict-every``."""
    return "--" + name.replace("_", "-")


def shown(settings: TrackerSettings, names: Iterable[str] | None = None) -> str:
    """``--name value`` for each of ``names`` (default: every option) of ``settings``, as
    typed on a command line."""
    from flutterscope.online.settings import recorded_fields

    def text(value) -> str:
        if value is None:  # the fixed lag roots of a service that estimated them
            return "estimated"
        if isinstance(value, tuple):
            return ",".join(f"{root:g}" for root in value)
        return f"{value:g}" if isinstance(value, float) else str(value)

    def typed(name: str) -> str:
        value = getattr(settings, name)
        if isinstance(value, bool):  # a switch: --instruments / --no-instruments
            return option_flag(name) if value else option_flag("no_" + name)
        return f"{option_flag(name)} {text(value)}"

    return " ".join(typed(name) for name in (recorded_fields() if names is None else names))


def prediction_cadence(settings: TrackerSettings) -> str:
    """When a tracker with ``settings`` predicts, in words: "every 500 samples" or "every 25
    to 500 samples (0.125 x the samples taken so far)"."""
    from flutterscope.online.schedule import MIN_PREDICTION_SPACING

    most, growth = settings.predict_every, settings.predict_growth
    if growth == 0 or most <= MIN_PREDICTION_SPACING:
        return f"every {most} samples"
    return (f"every {MIN_PREDICTION_SPACING} to {most} samples ({growth:g} x the samples taken "
            f"so far)")


@dataclass(frozen=True)
class _TrackerOption:
    """How one recorded field of TrackerSettings is typed on the command line.

    ``help`` names the default as ``{default}``, filled from the field's default, so the two
    cannot drift apart; a bool field is a switch, ``--name`` and ``--no-name`` (its
    ``{default}`` reads "on" or "off"). ``parse(flag, value, values)``: the field's value
    from the text typed, before the field's own check (None: the text converted to the
    default's type by argparse); ``values`` holds every option the command offers
    (``--fixed-lags`` needs ``--model``).
    """

    help: str
    metavar: str | None = None
    choices: tuple[str, ...] | None = None
    parse: Callable[[str, object, dict], object] | None = None


def _option_table() -> dict[str, _TrackerOption]:
    """One :class:`_TrackerOption` per recorded field of ``TrackerSettings``, in its order."""
    from flutterscope.ident.data import SWEEPS
    from flutterscope.online.schedule import MIN_PREDICTION_SPACING
    from flutterscope.online.settings import MODEL_NAMES, VELOCITY_SWEEP_CAVEAT, recorded_fields

    options = {
        "model": _TrackerOption(
            "identified model: rational (predicts best), mimo (order 4), mimo0 (static), "
            "mimo-ar (order 4 with 2 autoregressive terms), coupled (the current modes only, "
            "from free decay: forcing and lag states bias its damping; docs/accuracy.md) "
            "(default {default})", choices=MODEL_NAMES),
        "fixed_lags": _TrackerOption(
            "keep the rational model's lag roots fixed at these reduced frequencies "
            "(e.g. 0.05,0.2,0.6): a constant per-sample cost for many concurrent runs or a hard "
            "latency bound; default (or 'estimated'): estimated from the data, more accurate "
            "but each estimate stalls the service",
            metavar="BETA,BETA,...|estimated", parse=_fixed_lags),
        "predict_every": _TrackerOption(
            "the most samples between two predictions, and between two that trace the "
            "whole flutter diagram: the denser ones of --predict-growth in between find the "
            "flutter point alone again (default {default}; with --predict-growth 0, the "
            "samples between every two, each a diagram)", metavar="N"),
        "estimate_every": _TrackerOption(
            "samples between estimates of the current modes (default {default})", metavar="N"),
        "tolerance": _TrackerOption(
            "converged when the flutter interval half-width is within this fraction of "
            "the estimate (default {default}) ...", metavar="REL"),
        "window": _TrackerOption(
            "... for N predictions in a row, each estimate inside the current interval "
            "(default {default})", metavar="N"),
        "prefilter": _TrackerOption(
            "low-pass every signal at this multiple of the run's highest structural "
            "frequency before the fit, e.g. 3, when q, q', q'' carry noise (measured data): "
            "less errors-in-variables bias; default {default}: none (a flow solver's own "
            "structural state is noise-free)", metavar="MULTIPLE"),
        "instruments": _TrackerOption(
            "fit the rational model by instrumental variables (each regression row "
            "instrumented by the one before, q'' by itself) instead of least squares, when "
            "q, q' carry noise (measured data): the coefficients' errors-in-variables bias "
            "from noise on q goes, half of it from q', not the lag roots', at a larger "
            "variance; default {default}: least squares, right for a flow solver's "
            "noise-free structural state"),
        "window_fraction": _TrackerOption(
            "the stop window of --window also holds every prediction of this last fraction "
            "of the samples since the identification started, in [0, 1) (default "
            "{default}: the estimate must have held since the run was half as long; 0: the "
            "--window predictions alone)", metavar="FRACTION"),
        "predict_growth": _TrackerOption(
            "the samples between predictions are this fraction of the samples taken since "
            f"the identification started, at least {MIN_PREDICTION_SPACING} and at most "
            "--predict-every: predictions come early, when a flow solver's run can stop, and "
            "once they are --predict-every apart (at 4,000 samples with the defaults) a run "
            "costs what --predict-every alone does (default {default}; 0: every "
            "--predict-every samples)", metavar="RATIO"),
        "sweep": _TrackerOption(
            "what the predictions vary to reach other dynamic pressures: 'density' at the "
            "run's velocity (the flutter point at the run's Mach number, any model), or "
            "'velocity' at the run's density (the V-g sweep; --model rational only, whose lags "
            f"are in reduced frequency: {VELOCITY_SWEEP_CAVEAT}) (default {{default}})",
            choices=SWEEPS),
        "grid_max_ratio": _TrackerOption(
            "the predictions reach this multiple of the run's dynamic pressure, >= 1 (default "
            "{default}): raise it for a run far below flutter, whose flutter point lies "
            "beyond", metavar="RATIO"),
        "drift_terms": _TrackerOption(
            "fit the rational model's force with a drift no motion explains, left out of "
            "the prediction: 1 a constant per mode, 2 a constant and a linear term in time, "
            "...; for a flow solver's force, whose mean drifts as the flow relaxes from its "
            "start (default {default}: none)", metavar="N"),
    }
    # in the fields' order; a field without its explanation here is a KeyError at start
    return {name: options[name] for name in recorded_fields()}


def add_tracker_arguments(parser: argparse.ArgumentParser, names: Iterable[str] | None = None,
                          *, from_recording: bool = False) -> None:
    """Add the identification options ``names`` (default: all of them, in the fields' order;
    ``demo`` offers ``fixed_lags``, ``sweep`` and ``model``). With ``from_recording`` every option
    defaults to None: the value the recording holds (None is never a value typed)."""
    from flutterscope.online.settings import TrackerSettings

    table = _option_table()
    names = list(table) if names is None else list(names)
    unknown = sorted(set(names) - set(table))
    if unknown:
        raise ValueError(f"names: expected tracker options among {{{', '.join(table)}}}; "
                         f"found {unknown}")
    defaults = {item.name: item.default for item in fields(TrackerSettings)}
    for name in names:
        option, default = table[name], defaults[name]
        switch = isinstance(default, bool)
        text = ("on" if default else "off") if switch else default
        # analyze: the recorded value first, the field's default for a recording without
        if from_recording:
            default, text = None, f"as recorded, else {text}"
        if switch:
            parser.add_argument(option_flag(name), dest=name, default=default,
                                action=argparse.BooleanOptionalAction,
                                help=option.help.format(default=text))
        else:
            # the text as typed for a parsed option, else the default's type (int, float)
            kind = str if option.parse is not None or defaults[name] is None \
                else type(defaults[name])
            parser.add_argument(option_flag(name), dest=name, type=kind,
                                choices=option.choices, metavar=option.metavar,
                                default=default, help=option.help.format(default=text))


def _checked(name: str, value, values: dict):
    """The option ``name``'s ``value`` parsed and checked as its field is, against the model
    of ``values`` (:func:`_model`); UsageError naming the option."""
    from flutterscope.online.settings import check_setting

    flag = option_flag(name)
    parse = _option_table()[name].parse
    if parse is not None:
        return parse(flag, value, values)
    try:
        return check_setting(name, value, _model(values), flag)
    except ValueError as error:
        raise UsageError(str(error)) from None


def refused_options(values: dict) -> list[str]:
    """The options of ``values`` (one value per option) whose check refuses them with the
    others (the rational model's lag roots under another ``model``, a prefilter for the
    coupled one); the model, which the others are checked against, is never refused."""
    refused = []
    for name in _option_table():
        if name == "model":
            continue
        try:
            _checked(name, values[name], values)
        except UsageError:
            refused.append(name)
    return refused


def settings_from_arguments(args: argparse.Namespace) -> TrackerSettings:
    """The TrackerSettings of the command line, checked now rather than when a run joins.

    An option the command does not offer (``demo`` offers ``--fixed-lags``, ``--sweep``
    and ``--model``) takes its field's default.
    """
    from flutterscope.online.settings import TrackerSettings

    offered = {name: getattr(args, name) for name in _option_table() if hasattr(args, name)}
    return TrackerSettings(**{name: _checked(name, value, offered)
                              for name, value in offered.items()})


def sweep_caveat(settings: TrackerSettings, command: str) -> str | None:
    """The one line ``command`` says on stderr before it predicts along a velocity sweep
    (what that sweep assumes); None for the density sweep, which assumes nothing."""
    from flutterscope.online.settings import VELOCITY_SWEEP_CAVEAT

    if settings.sweep != "velocity":
        return None
    return f"{command}: --sweep velocity: {VELOCITY_SWEEP_CAVEAT}"


def _model(values: dict) -> str:
    """The model the other options of ``values`` are checked against: its ``model``, else
    the default one, the model of a command without ``--model`` (demo) and the one
    ``analyze`` checks a typed option against before it knows the recording's (the merged
    options are checked again: :func:`refused_options`, TrackerSettings)."""
    from flutterscope.online.settings import TrackerSettings

    model = values.get("model")
    return TrackerSettings.model if model is None else model


def _fixed_lags(flag: str, text, values: dict) -> tuple[float, ...] | None:
    """The ``--fixed-lags`` roots, checked as the tracker will (UsageError when malformed).

    ``text`` as typed (``"0.05,0.2"``, ``"estimated"``) or already parsed (recorded roots),
    checked against :func:`_model` of ``values``; the message sends the user to
    ``--model rational`` only when ``values`` gives a model (demo has no such option;
    analyze gives it when typed).
    """
    from flutterscope.online.settings import check_fixed_lags

    if text is None or text == "estimated":
        return None
    model = _model(values)
    if model != "rational":  # check_fixed_lags's first refusal, in the options' words
        raise UsageError(f"{flag}: expected --model rational (the model with lag roots); "
                         f"found --model {model}")
    try:
        roots = [float(part) for part in text.split(",")] if isinstance(text, str) else text
        return check_fixed_lags(roots, model)
    except ValueError:  # not numbers, or not distinct, finite, > 0: the line says which
        with_model = "" if values.get("model") is None else " with --model rational"
        raise UsageError(f"{flag}: expected comma-separated distinct finite reduced "
                         f"frequencies > 0{with_model}; found {text!r}") from None
