"""``flutterscope analyze``: follow a recorded run offline with exactly the code of the online
service, and print its flutter prediction (``--json`` for the machine-readable summary)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flutterscope.cli import UsageError


def register(subparsers) -> None:
    from flutterscope.cli.watch import add_tracker_arguments

    parser = subparsers.add_parser(
        "analyze",
        help="identify and predict from a recording (MCAP), as the service would have live",
        description=__doc__,
    )
    parser.add_argument("recording", type=Path, metavar="FILE.mcap")
    parser.add_argument("--run", metavar="RUN", help="run id (needed when the file has several)")
    add_tracker_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.analysis import analyze_recording
    from flutterscope.cli.watch import tracker_options

    options = tracker_options(args)
    if not args.recording.is_file():
        raise UsageError(f"recording {str(args.recording)!r} does not exist")
    try:
        result = analyze_recording(args.recording, run_id=args.run, tracker_options=options)
    except ValueError as error:
        raise UsageError(str(error)) from None
    summary = result.to_json()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"run {summary['run_id']}: {summary['samples']} samples, model {summary['model']}, "
          f"dynamic pressure {summary['dynamic_pressure']:.6g} Pa, "
          f"identifiable: {'yes' if summary['identifiable'] else 'no'}")
    for index, mode in enumerate(summary["current"]):
        print(f"  mode {index}: {mode['frequency']:.6g} rad/s, damping ratio "
              f"{mode['damping_ratio']:.4g}")
    flutter = summary["flutter"]
    if flutter is None:
        reason = result.final.reason if result.final is not None else "no samples"
        print(f"  no flutter predicted ({reason})")
    else:
        interval = flutter["interval"]
        print(f"  flutter at {flutter['dynamic_pressure']:.6g} Pa"
              + (f" [{interval[0]:.6g}, {interval[1]:.6g}]" if interval else "")
              + f", {flutter['frequency']:.6g} rad/s, mode {flutter['mode']}")
    converged = summary["converged_at_step"]
    print(f"  converged at step {converged}" if converged is not None else "  not converged")
    if result.n_gaps:
        print(f"  {result.n_gaps} gaps in the steps (identification restarted at each)")
    return 0
