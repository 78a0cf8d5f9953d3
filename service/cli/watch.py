"""flutterscope watch: the online service. Follows every run on the key expression,
identifies each one while it runs, publishes Estimate and Prediction messages, tells a run
to stop when its flutter prediction has converged, and shows it all live in rerun."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from flutterscope.cli import UsageError
from flutterscope.cli.paths import check_recording_output, writing
from flutterscope.cli.tracker_options import (
    add_tracker_arguments,
    prediction_cadence,
    settings_from_arguments,
    sweep_caveat,
)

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
        help="converged (default): publish Control STOP to a run once its flutter prediction "
        "has converged; never: only predict, let every run go to its own end",
    )
    parser.add_argument("--record", type=Path, metavar="FILE.mcap",
                        help="record every run message seen and published (replaced if it "
                        "exists; {time} in the name: the UTC start time, a new file at every "
                        "start of a service that restarts)")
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
    from flutterscope.cli.session_options import add_session_arguments

    add_session_arguments(parser)
    parser.set_defaults(func=run)


def open_view(text: str | None, port: int | None, *, save_path: Path | None = None):
    """The LiveView the ``--viewer`` option names (UsageError when it or ``--viewer-port``
    is malformed)."""
    from flutterscope.live.viewer import LiveView
    from flutterscope.live.viewer_sinks import (
        ViewerStartError,
        display_available,
        parse_viewer_target,
    )
    from flutterscope.wire.session import validate_port

    if port is not None:
        try:
            validate_port(port)
        except ValueError:
            raise UsageError(
                f"--viewer-port: expected an integer in 1..65535; found {port}") from None
    if text is None:
        text = "spawn" if display_available() else "none"
    try:
        target = parse_viewer_target(text, port=port)
    except ValueError as error:
        raise UsageError(str(error)) from None
    if target.kind == "spawn" and not display_available():
        raise UsageError("--viewer spawn needs a display (DISPLAY or WAYLAND_DISPLAY); "
                         "use serve, save:FILE.rrd or none")
    try:
        return LiveView.open(target, save_path=save_path)
    except ViewerStartError as error:  # start_viewer_process left nothing running
        raise UsageError(f"--viewer {target.kind}: {error}") from None


def prediction_line(record) -> str:
    """What a :class:`~flutterscope.online.records.PredictionRecord` says, for the terminal: the
    flutter point with its interval, or why there is none."""
    if not record.identifiable:
        return f"not identifiable ({record.reason})"
    flutter = record.flutter_dynamic_pressure
    if flutter is None:
        return (f"no flutter crossing up to {record.dynamic_pressure[-1]:.6g} Pa "
                f"(the grid's end)")
    line = f"flutter {flutter:.6g} Pa"
    if record.flutter_interval is not None:
        low, high = record.flutter_interval
        line += f" [{low:.6g}, {high:.6g}]"
    if record.sweep != "density":  # the default sweep goes unsaid, as in the help
        line += f" ({record.sweep} varied)"
    return line + (", converged" if record.converged else "")


def run(args: argparse.Namespace) -> int:
    import contextlib

    from flutterscope.cli.session_options import session_from_arguments
    from flutterscope.files.recording import RecordingWriter
    from flutterscope.live.service import WatchService
    from flutterscope.live.signals import stop_on_signals, unless_interrupted
    from flutterscope.online.records import PredictionRecord
    from flutterscope.wire.convert import settings_message

    settings = settings_from_arguments(args)
    caveat = sweep_caveat(settings, "watch")
    if caveat:
        print(caveat, file=sys.stderr)
    if args.exit_after_runs is not None and args.exit_after_runs < 1:
        raise UsageError(f"--exit-after-runs: expected an integer >= 1; found "
                         f"{args.exit_after_runs}")
    if args.record is not None:
        args.record = check_recording_output(args.record, "--record")
    # A run joining, the STOP sent to it and its end are shown at the default verbosity:
    # the service's INFO lines (its only ones), on stderr beside the warnings.
    service_logger = logging.getLogger("flutterscope.live.service")
    service_logger.setLevel(min(logging.INFO, service_logger.getEffectiveLevel()))
    def report(run_id, record) -> None:
        if not isinstance(record, PredictionRecord):
            return  # an estimate of the current modes
        print(f"{run_id} step {record.step}: {prediction_line(record)}", flush=True)


    with contextlib.ExitStack() as stack:
        # Ctrl-C and SIGTERM end the service cleanly: the recording gets its summary and index
        interruption = stack.enter_context(stop_on_signals())
        stop = interruption.event
        view = open_view(args.viewer, args.viewer_port)
        # closed however the rest fails: a served viewer would outlive us, holding its port
        stack.callback(view.close)
        session = stack.enter_context(
            unless_interrupted(lambda: session_from_arguments(args), interruption))
        recorder = None
        if args.record is not None:
            with writing(args.record, "--record"):
                recorder = stack.enter_context(RecordingWriter(args.record))
            # first in the file, so that ``analyze`` repeats this service's predictions
            recorder.write_settings(settings_message(settings))
        try:
            service = stack.enter_context(
                WatchService(session, key=args.key, settings=settings,
                             stop_when=args.stop_when, view=view, recorder=recorder,
                             on_record=report)
            )
        except ValueError as error:
            raise UsageError(str(error)) from None
        stopping = ("a run stopped once its prediction has converged"
                    if args.stop_when == "converged" else "no run stopped (--stop-when never)")
        print(f"flutterscope watch: following {args.key}, predicting "
              f"{prediction_cadence(settings)}, {stopping}; Ctrl-C ends",
              file=sys.stderr, flush=True)
        if view.serving_url is not None:
            print(f"flutterscope watch: viewer served; look with: rerun {view.serving_url}",
                  file=sys.stderr, flush=True)
        limit = args.exit_after_runs
        service.run(stop, until=None if limit is None else lambda: len(service.finished) >= limit)
    rejected = sum(service.validator.rejections.values())
    if rejected:
        logger.warning("rejected %d messages: %s", rejected, dict(service.validator.rejections))
    return 0
