"""flutterscope info: what a recording holds: the online service's settings ('watch
--record'), runs, channels, message counts, duration and missing steps. Reads truncated
(crashed) recordings up to their last flush. '--json' for the machine-readable summary."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

# Gaps listed in full up to this many; beyond, only their number.
MAX_LISTED_GAPS = 10


def register(subparsers) -> None:
    parser = subparsers.add_parser("info", help="summarize an MCAP recording", description=__doc__)
    parser.add_argument("recording", type=Path, metavar="FILE.mcap",
                        help="the recording to describe")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.cli import UsageError
    from flutterscope.cli.paths import check_recording_path
    from flutterscope.cli.tracker_options import shown
    from flutterscope.files.recording import (
        TRUNCATED_TEXT,
        read_metadata,
        read_settings,
        recording_state,
        summarize_recording,
    )
    from flutterscope.wire.convert import tracker_settings

    check_recording_path(args.recording)
    try:
        message = read_settings(args.recording)
        settings = None if message is None else tracker_settings(message)
        summaries = summarize_recording(args.recording)
        state = recording_state(args.recording)
    except ValueError as error:  # not an MCAP file; settings that do not decode
        raise UsageError(str(error)) from None
    undelivered = read_metadata(args.recording).get("flutterscope/undelivered")
    if args.json:
        print(json.dumps(_summary_json(state, settings, summaries, undelivered), indent=2))
        return 0
    if not state.complete:
        print(f"{args.recording}: {TRUNCATED_TEXT}; {state.n_messages} message(s) "
              "recovered, up to its last flush")
    if summaries:
        print(f"{args.recording}: {len(summaries)} run(s)")
    else:
        print(f"{args.recording}: an MCAP file without any run message")
    if settings is not None:
        print(f"service settings (watch --record): {shown(settings)}")
    for summary in summaries:
        again = (f" (again, its RunInfo number {summary.repeat + 1}: a new run under the same "
                 "id; analyze reads the first)" if summary.repeat else "")
        print(f"run {summary.run_id}{again}")
        published = _undelivered_text(undelivered, summary.run_id)
        if published is not None:
            # a publisher's own recording holds every step; this says which reached nobody
            print(f"  published   {published}")
        if summary.n_modes:
            print(f"  model       {summary.model_name}")
            print(f"  source      {summary.source}")
            print(
                f"  modes       {summary.n_modes}, dt {summary.dt:.6g} s, dynamic pressure "
                f"{summary.dynamic_pressure:.6g} Pa"
            )
            if summary.reference_flutter_dynamic_pressure is not None:
                kind = "static divergence" if summary.reference_divergence else "flutter"
                print(f"  reference   {kind} at "
                      f"{summary.reference_flutter_dynamic_pressure:.6g} Pa (the RunInfo's: the "
                      f"simulated system's exact first instability, density sweep at "
                      f"{summary.velocity:.6g} m/s)")
        else:
            print("  (no RunInfo recorded)")
        for step, reason in summary.stops:
            print(f"  stop        sent at step {step}: {reason}")
        for channel, count in summary.counts.items():
            print(f"  {channel:<11} {count} message(s)")
        print(f"  log time    {summary.recorded_seconds:.6g} s from first to last message")
        if summary.first_step is not None:
            print(
                f"  steps       {summary.first_step} .. {summary.last_step}, "
                f"{summary.duration:.6g} s simulated"
            )
            listed = ", ".join(f"{a}->{b}" for a, b in summary.gaps[:MAX_LISTED_GAPS])
            more = (
                f" (+{len(summary.gaps) - MAX_LISTED_GAPS} more)"
                if len(summary.gaps) > MAX_LISTED_GAPS
                else ""
            )
            print(
                f"  gaps        {len(summary.gaps)} ({summary.n_missing} missing step(s))"
                + (f": {listed}{more}" if listed else "")
            )
    return 0


def _summary_json(state, settings, summaries, undelivered: dict | None) -> dict:
    """What the text says, as ``info --json`` prints it (docs/commands.md, info): SI units,
    steps as recorded; a run without a RunInfo has null for what only its RunInfo gives."""
    from flutterscope.online.analysis import reference_document

    runs = []
    for summary in summaries:
        described = bool(summary.n_modes)
        reference = None if not described else reference_document(
            flutter_dynamic_pressure=summary.reference_flutter_dynamic_pressure,
            divergence=summary.reference_divergence, velocity=summary.velocity,
            frequency=summary.reference_frequency,
            damping_ratio=summary.reference_damping_ratio)
        steps = summary.first_step is not None
        runs.append({
            "run_id": summary.run_id,
            "repeat": summary.repeat,
            "model": summary.model_name if described else None,
            "source": summary.source if described else None,
            "modes": summary.n_modes if described else None,
            "dt": summary.dt if described else None,
            "dynamic_pressure": summary.dynamic_pressure if described else None,
            "reference": reference,
            "stops": [{"step": step, "reason": reason} for step, reason in summary.stops],
            "messages": dict(summary.counts),
            "log_seconds": summary.recorded_seconds,
            "first_step": summary.first_step,
            "last_step": summary.last_step,
            "simulated_seconds": summary.duration if steps else None,
            "gaps": [list(gap) for gap in summary.gaps],
            "missing_steps": summary.n_missing,
            "undelivered": _undelivered_text(undelivered, summary.run_id),
        })
    return {"complete": state.complete, "messages": state.n_messages,
            "settings": None if settings is None else asdict(settings), "runs": runs}


def _undelivered_text(undelivered: dict | None, run_id: str) -> str | None:
    """The publisher's line of the steps of run ``run_id`` that reached nobody, from the
    recording's ``flutterscope/undelivered`` metadata (``sim --record`` writes it for its
    run); None for any other run, or without it."""
    if undelivered is None or undelivered.get("run_id") != run_id:
        return None
    return undelivered.get("text", "")
