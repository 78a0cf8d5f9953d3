"""flutterscope replay: publish a recording over zenoh with its original pacing (scaled
by '--speed', or as fast as subscribers take it with '--fast'), like a live run."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    from flutterscope.cli.session_options import add_publisher_arguments

    parser = subparsers.add_parser(
        "replay", help="publish a recorded run over zenoh as if it were live", description=__doc__
    )
    parser.add_argument("recording", type=Path, metavar="FILE.mcap",
                        help="the recording to publish again")
    pacing = parser.add_mutually_exclusive_group()
    pacing.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="X times the recorded pace (default 1; the messages due within 5 ms go out "
             "together)",
    )
    pacing.add_argument("--fast", action="store_true", help="no pacing")
    parser.add_argument("--run-id", metavar="NEW", help="publish the (single) run as NEW")
    add_publisher_arguments(parser, on_disconnect=("wait", "a recording can pause"))
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.adapters.replay import replay
    from flutterscope.cli import UsageError, option_error
    from flutterscope.cli.paths import check_recording_path
    from flutterscope.cli.session_options import session_from_arguments

    check_recording_path(args.recording)
    if not args.fast and not args.speed > 0:  # replay()'s own check, in the options' words
        raise UsageError(f"--speed: expected a number > 0 (or --fast for no pacing); "
                         f"found {args.speed}")
    from tqdm import tqdm

    with session_from_arguments(args) as session, \
            tqdm(unit="msg", desc="replayed", leave=False, disable=None) as progress:

        def advance(done: int, total: int) -> None:
            progress.total = total
            progress.update(done - progress.n)

        try:
            result = replay(
                args.recording,
                session,
                speed=None if args.fast else args.speed,
                run_id=args.run_id,
                wait_for_subscriber=args.wait_for_subscriber,
                on_progress=advance,
                on_disconnect=args.on_disconnect,
            )
        except ValueError as error:  # replay's own fields in the options' words
            raise option_error(error, {"run_id": "--run-id"}) from None
    for run_id, count in result.n_samples.items():
        stopped = " (stopped by control)" if run_id in result.stopped else ""
        print(f"replayed run {run_id}: {count} samples{stopped}")
        if run_id in result.undelivered:
            from flutterscope.adapters.publisher import describe_undelivered

            ranges = result.undelivered[run_id]
            print(f"replay: run {run_id}: " + describe_undelivered(
                sum(b - a + 1 for a, b in ranges), count, ranges))
    return 0
