"""flutterscope record: write every message of every run (or those matching '--key')
from zenoh into an MCAP file, until interrupted (Ctrl-C, SIGTERM) or '--duration'."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path


def register(subparsers) -> None:
    from flutterscope.cli.session_options import add_session_arguments

    parser = subparsers.add_parser(
        "record", help="record runs from zenoh into an MCAP file", description=__doc__
    )
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.mcap",
                        help="the MCAP file to write (replaced if it exists; {time} in the name: "
                        "the UTC start time, a new file at every start)")
    parser.add_argument(
        "--key", metavar="EXPR", help="key expression to record (default flutterscope/run/*/*)"
    )
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--flush-messages", type=int, metavar="N", help="flush after N messages (default 1000)"
    )
    parser.add_argument(
        "--flush-seconds", type=float, metavar="S", help="... or after S seconds (default 1)"
    )
    add_session_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.cli import UsageError
    from flutterscope.cli.paths import check_recording_output
    from flutterscope.cli.session_options import session_from_arguments
    from flutterscope.files.recording import (
        FLUSH_MESSAGES,
        FLUSH_SECONDS,
        RecordingWriter,
        check_flush_schedule,
    )
    from flutterscope.live.recorder import record
    from flutterscope.live.signals import stop_on_signals, unless_interrupted
    from flutterscope.wire.keys import ALL_RUNS

    args.output = check_recording_output(args.output, "-o")
    key = _checked_key(args.key or ALL_RUNS)
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration: expected a number > 0 [s]; found {args.duration}")
    # The writer's own checks, here with the option names and before the session opens.
    try:
        flush_messages, flush_seconds = check_flush_schedule(
            FLUSH_MESSAGES if args.flush_messages is None else args.flush_messages,
            FLUSH_SECONDS if args.flush_seconds is None else args.flush_seconds,
            names=("--flush-messages", "--flush-seconds"),
        )
    except ValueError as error:
        raise UsageError(str(error)) from None
    ready = threading.Event()
    # SIGTERM and Ctrl-C end the recording cleanly: the file gets its summary and index.
    # The session first: opening the writer truncates the file, and a session that cannot
    # open must leave an earlier recording of the same name as it was.
    with stop_on_signals() as interruption, \
            unless_interrupted(lambda: session_from_arguments(args), interruption) as session:
        stop = interruption.event
        try:
            writer = RecordingWriter(
                args.output, flush_messages=flush_messages, flush_seconds=flush_seconds
            )
        except OSError as error:
            raise UsageError(str(error)) from None
        with writer:
            threading.Thread(target=_announce, args=(ready, args.output), daemon=True).start()
            stats = record(
                session, writer, key=key, stop=stop, duration=args.duration,
                on_ready=ready,
            )
    rejected = ", ".join(f"{reason} {count}" for reason, count in sorted(stats.rejections.items()))
    print(
        f"recorded {stats.n_written} messages of {len(stats.runs)} run(s) to {args.output}"
        + (f"; rejected: {rejected}" if rejected else "")
    )
    for run_id, n_missed in sorted(stats.missed.items()):
        print(f"run {run_id!r}: {n_missed} sample(s) lost (not received, no longer in the "
              "run's cache)")
    return 0


def _checked_key(key: str) -> str:
    """``key`` if it selects run channels as ``watch --key`` does (UsageError otherwise):
    any other expression would record nothing, silently."""
    from flutterscope.cli import UsageError
    from flutterscope.live.service import run_channel_keys
    from flutterscope.wire.keys import CHANNELS

    try:
        run_channel_keys(key, "--key")
    except ValueError as error:
        raise UsageError(str(error)) from None
    channel = key.split("/")[3]
    if channel != "*" and channel not in CHANNELS:
        raise UsageError(f"--key {key!r}: expected a channel of * or one of "
                         f"{', '.join(CHANNELS)}; found {channel!r}")
    return key


def _announce(ready: threading.Event, output: Path) -> None:
    if ready.wait(timeout=30):
        # a line on stderr that scripts and tests wait for before they start runs
        print(f"recording to {output}", file=sys.stderr, flush=True)
