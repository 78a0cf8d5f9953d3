"""``flutterscope watch``: the online service. Follows every run on the key expression,
identifies each one while it runs, publishes Estimate and Prediction messages, tells a run
to stop when its flutter prediction has converged, and shows it all live in rerun."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from flutterscope.cli import UsageError

logger = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "watch",
        help="the online service: identify live runs, predict flutter, stop them when converged",
        description=__doc__,
    )
    add_tracker_arguments(parser)
    parser.add_argument(
        "--key",
        default="flutterscope/run/*/*",
        metavar="EXPR",
        help="key expression of the runs to follow (default: every run)",
    )
    parser.add_argument(
        "--stop-when",
        choices=("converged", "never"),
        default="converged",
        help="publish Control STOP when a run's flutter prediction has converged (default)",
    )
    parser.add_argument("--record", type=Path, metavar="FILE.mcap",
                        help="record every run message seen and published")
    parser.add_argument(
        "--viewer",
        default=None,
        metavar="spawn|serve|save:FILE.rrd|connect:URL|none",
        help="live view: spawn the rerun viewer, serve it on 127.0.0.1 (--viewer-port), save "
        "an .rrd, stream to a viewer's URL, or nothing (default: spawn when a display is "
        "available, else none)",
    )
    parser.add_argument("--viewer-port", type=int, metavar="P",
                        help="port of the viewer on 127.0.0.1 (default: a free one)")
    parser.add_argument(
        "--exit-after-runs",
        type=int,
        metavar="N",
        help="exit when N runs have ended (default: serve until interrupted)",
    )
    from flutterscope.wire.session import add_session_arguments

    add_session_arguments(parser)
    parser.set_defaults(func=run)


def tracker_option_names() -> tuple[str, ...]:
    """The identification options: the fields of the ``TrackerSettings`` message, in its
    order. Each is a :class:`RunTracker` keyword and the destination of one option
    (``predict_every`` is ``--predict-every``), so the recorded settings name the options."""
    from flutterscope.wire import flutterscope_pb2 as pb

    return tuple(field.name for field in pb.TrackerSettings.DESCRIPTOR.fields)


def option_flag(name: str) -> str:
    """The command-line spelling of a tracker option: ``predict_every`` -> ``--predict-every``."""
    return "--" + name.replace("_", "-")


def shown(options: dict, names) -> str:
    """``--name value`` for each of ``names`` of the RunTracker ``options``, as typed on a
    command line."""
    def text(value) -> str:
        if value is None:  # the fixed lag roots of a service that estimated them
            return "estimated"
        if isinstance(value, tuple):
            return ",".join(f"{root:g}" for root in value)
        return f"{value:g}" if isinstance(value, float) else str(value)

    return " ".join(f"{option_flag(name)} {text(options[name])}" for name in names)


@dataclass(frozen=True)
class _TrackerOption:
    """How one ``TrackerSettings`` field is typed on the command line and checked.

    ``check(flag, value, values)`` returns the RunTracker keyword's value or raises
    UsageError naming ``flag``; ``values`` holds every option (``--fixed-lags`` needs
    ``--model``). None: taken as parsed (argparse already checked it). ``help`` names the
    default as ``{default}``, filled from ``default``, so the two cannot drift apart.
    """

    default: object
    help: str
    type: Callable[[str], object] = str
    metavar: str | None = None
    choices: tuple[str, ...] | None = None
    check: Callable[[str, object, dict], object] | None = None


def _at_least_one(flag: str, value: int, values: dict) -> int:
    if value < 1:
        raise UsageError(f"{flag} must be an integer >= 1; got {value}")
    return value


def _positive(flag: str, value: float, values: dict) -> float:
    if not value > 0:
        raise UsageError(f"{flag} must be > 0; got {value}")
    return value


def _prefilter(flag: str, value: float, values: dict) -> float:
    from flutterscope.tracker import check_prefilter

    try:
        return check_prefilter(value, values["model"], flag)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _tracker_arguments() -> dict[str, _TrackerOption]:
    """One :class:`_TrackerOption` per field of ``TrackerSettings``, in the message's order."""
    from flutterscope.tracker import MODEL_NAMES

    table = {
        "model": _TrackerOption(
            "rational", "identified model (default {default}: predicts best)",
            choices=MODEL_NAMES),
        "fixed_lags": _TrackerOption(
            None, "keep the rational model's lag roots fixed at these reduced frequencies "
            "(e.g. 0.05,0.2,0.6): a constant per-sample cost for many concurrent runs or a hard "
            "latency bound; default (or 'estimated'): estimated from the data, more accurate "
            "but each estimate stalls the service",
            metavar="BETA,BETA,...|estimated",
            check=lambda flag, text, values: fixed_lags(text, values["model"])),
        "predict_every": _TrackerOption(
            500, "samples between predictions (default {default})", type=int, metavar="N",
            check=_at_least_one),
        "estimate_every": _TrackerOption(
            250, "samples between estimates of the current modes (default {default})", type=int,
            metavar="N", check=_at_least_one),
        "tolerance": _TrackerOption(
            0.01, "converged when the flutter interval half-width is within this fraction of "
            "the estimate (default {default}) ...", type=float, metavar="REL", check=_positive),
        "window": _TrackerOption(
            5, "... for N predictions in a row, each estimate inside the current interval "
            "(default {default})", type=int, metavar="N", check=_at_least_one),
        "prefilter": _TrackerOption(
            0.0, "low-pass every signal at this multiple of the run's highest structural "
            "frequency before the fit, e.g. 3, when q, q', q'' carry noise (measured data): "
            "less errors-in-variables bias; default {default}: none (a flow solver's own "
            "structural state is noise-free)", type=float, metavar="MULTIPLE",
            check=_prefilter),
    }
    names = tracker_option_names()
    if set(table) != set(names):
        raise ValueError(f"TrackerSettings has the fields {sorted(names)}; the command line "
                         f"has the tracker options {sorted(table)}: the schema and the options "
                         f"disagree")
    return {name: table[name] for name in names}


def add_tracker_arguments(parser: argparse.ArgumentParser, *,
                          from_recording: bool = False) -> None:
    """Options of the identification that ``watch`` and ``analyze`` share, one per field of
    ``TrackerSettings`` (:func:`tracker_option_names`). With ``from_recording`` every option
    defaults to None: the value the recording holds (None is never a value typed)."""
    for name, option in _tracker_arguments().items():
        parser.add_argument(option_flag(name), dest=name, type=option.type,
                            choices=option.choices, metavar=option.metavar,
                            default=None if from_recording else option.default,
                            help=option.help.format(default=option.default))


def refused_options(values: dict) -> list[str]:
    """The options of ``values`` whose check refuses them with the others (the rational
    model's lag roots under another ``model``, a prefilter for the coupled one)."""
    refused = []
    for name, option in _tracker_arguments().items():
        if option.check is None:
            continue
        try:
            option.check(option_flag(name), values[name], values)
        except UsageError:
            refused.append(name)
    return refused


def tracker_defaults() -> argparse.Namespace:
    """The identification options as the command line gives them when none is typed."""
    return argparse.Namespace(**{name: option.default
                                 for name, option in _tracker_arguments().items()})


def tracker_options(args: argparse.Namespace) -> dict:
    """The RunTracker options of the command line, checked now rather than when a run joins."""
    table = _tracker_arguments()
    values = {name: getattr(args, name) for name in table}
    checked = dict(values)
    for name, option in table.items():
        if option.check is not None:
            checked[name] = option.check(option_flag(name), values[name], values)
    return checked


def fixed_lags(text, model: str | None) -> tuple[float, ...] | None:
    """The ``--fixed-lags`` roots, checked as the tracker will (UsageError when malformed).

    ``text`` as typed (``"0.05,0.2"``, ``"estimated"``) or already parsed (recorded roots).

    ``model`` is the command's ``--model``; None for a command without that option
    (``demo``), whose model is the rational one: its message does not mention ``--model``.
    """
    from flutterscope.tracker import check_fixed_lags

    if text is None or text == "estimated":
        return None
    try:
        roots = [float(part) for part in text.split(",")] if isinstance(text, str) else text
        return check_fixed_lags(roots, model or "rational")
    except ValueError as error:
        with_model = "" if model is None else " with --model rational"
        raise UsageError(f"--fixed-lags expects comma-separated distinct reduced frequencies "
                         f"> 0{with_model}; got {text!r} ({error})") from None


def settings_message(options: dict):
    """The ``TrackerSettings`` message of :func:`tracker_options` (the field of each is the
    option's name)."""
    from flutterscope.wire import flutterscope_pb2 as pb

    return pb.TrackerSettings(**{**options, "fixed_lags": options["fixed_lags"] or ()})


def settings_options(settings) -> dict:
    """The RunTracker options of a recorded ``TrackerSettings`` (inverse of
    :func:`settings_message`)."""
    options = {field.name: getattr(settings, field.name)
               for field in settings.DESCRIPTOR.fields}
    options["fixed_lags"] = tuple(options["fixed_lags"]) or None
    return options


def open_view(text: str | None, port: int | None, *, save_path: Path | None = None):
    """The LiveView the ``--viewer`` option names (UsageError when it is malformed)."""
    from flutterscope.viewer import LiveView
    from flutterscope.viewer_sinks import display_available, parse_viewer_target

    if text is None:
        text = "spawn" if display_available() else "none"
    try:
        target = parse_viewer_target(text, port=port)
    except ValueError as error:
        raise UsageError(str(error)) from None
    if target.kind == "spawn" and not display_available():
        raise UsageError("--viewer spawn needs a display (DISPLAY or WAYLAND_DISPLAY); "
                         "use serve, save:FILE.rrd or none")
    return LiveView.open(target, save_path=save_path)


def run(args: argparse.Namespace) -> int:
    import contextlib

    from flutterscope.recording import RecordingWriter
    from flutterscope.watch import WatchService
    from flutterscope.wire.session import session_from_arguments

    options = tracker_options(args)
    if args.exit_after_runs is not None and args.exit_after_runs < 1:
        raise UsageError(f"--exit-after-runs must be >= 1; got {args.exit_after_runs}")
    view = open_view(args.viewer, args.viewer_port)
    stop = threading.Event()
    for signal_number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signal_number, lambda *_: stop.set())

    def report(run_id, record) -> None:
        if getattr(record, "dynamic_pressure", None) is None:
            return
        flutter = record.flutter_dynamic_pressure
        print(f"{run_id} step {record.step}: flutter "
              + (f"{flutter:.6g} Pa" if flutter is not None else "-")
              + (" converged" if record.converged else ""), flush=True)

    with contextlib.ExitStack() as stack:
        session = stack.enter_context(session_from_arguments(args))
        recorder = (
            stack.enter_context(RecordingWriter(args.record)) if args.record is not None else None
        )
        if recorder is not None:
            # first in the file, so that ``analyze`` repeats this service's predictions
            recorder.write_settings(settings_message(options))
        stack.callback(view.close)
        try:
            service = stack.enter_context(
                WatchService(session, key=args.key, tracker_options=options,
                             stop_when=args.stop_when, view=view, recorder=recorder,
                             on_record=report)
            )
        except ValueError as error:
            raise UsageError(str(error)) from None
        limit = args.exit_after_runs
        service.run(stop, until=None if limit is None else lambda: len(service.finished) >= limit)
    rejected = sum(service.validator.rejections.values())
    if rejected:
        logger.warning("rejected %d messages: %s", rejected, dict(service.validator.rejections))
    return 0
