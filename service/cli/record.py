"""``flutterscope record``: write every message of every run (or those matching ``--key``)
from zenoh into an MCAP file, until interrupted (Ctrl-C, SIGTERM) or ``--duration``."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path


def register(subparsers) -> None:
    from flutterscope.wire.session import add_session_arguments

    parser = subparsers.add_parser(
        "record", help="record runs from zenoh into an MCAP file", description=__doc__
    )
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.mcap")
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
    from flutterscope.cli.paths import check_output_path
    from flutterscope.recorder import record
    from flutterscope.recording import FLUSH_MESSAGES, FLUSH_SECONDS, RecordingWriter
    from flutterscope.wire.keys import ALL_RUNS
    from flutterscope.wire.session import session_from_arguments

    stop = threading.Event()
    # SIGTERM and Ctrl-C end the recording cleanly: the file gets its summary and index.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    ready = threading.Event()
    check_output_path(args.output, "-o")
    # The session first: opening the writer truncates the file, and a session that cannot
    # open must leave an earlier recording of the same name as it was.
    with session_from_arguments(args) as session:
        try:
            writer = RecordingWriter(
                args.output,
                flush_messages=(
                    FLUSH_MESSAGES if args.flush_messages is None else args.flush_messages
                ),
                flush_seconds=FLUSH_SECONDS if args.flush_seconds is None else args.flush_seconds,
            )
        except (ValueError, OSError) as error:
            raise UsageError(str(error)) from None
        with writer:
            threading.Thread(target=_announce, args=(ready, args.output), daemon=True).start()
            stats = record(
                session, writer, key=args.key or ALL_RUNS, stop=stop, duration=args.duration,
                on_ready=ready,
            )
    rejected = ", ".join(f"{reason} {count}" for reason, count in sorted(stats.rejections.items()))
    print(
        f"recorded {stats.n_written} messages of {len(stats.runs)} run(s) to {args.output}"
        + (f"; rejected: {rejected}" if rejected else "")
    )
    return 0


def _announce(ready: threading.Event, output: Path) -> None:
    if ready.wait(timeout=30):
        # a line on stderr that scripts and tests wait for before they start runs
        print(f"recording to {output}", file=sys.stderr, flush=True)
