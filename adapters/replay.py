"""Publish a recording over zenoh as if its runs were live.

Each run of the file gets its own :class:`~flutterscope.adapters.publisher.RunPublisher`
(RunInfo on entry, liveliness token, ``info`` queryable, ``control`` listener), opened when
its RunInfo comes up in the file; its samples follow with the recorded pacing (``log_time``)
divided by ``speed`` (those due within :data:`~flutterscope.adapters.publisher.PACE_SLACK`
together, as a paced simulation sends them), or as fast as the subscribers take them
(``speed=None``). Only the runs' own channels (info, sample) are replayed: estimates,
predictions and controls came from the service listening to the run, which recomputes them
from the replay. A run told to STOP publishes no more samples. A run id whose RunInfo comes
again, different (a run started again under the same id), is replayed up to there: its
first run, the one ``analyze`` analyses. The recording is read into
memory first (about 100 bytes per sample of a few modes).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from flutterscope.adapters.publisher import RunPublisher, pace_wait
from flutterscope.files.recording import read_recording
from flutterscope.online.analysis import recorded_run_ids, recorded_runs

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReplayResult:
    """Samples published per run id (the published id), and the runs told to stop."""

    n_samples: dict[str, int]
    stopped: tuple[str, ...]
    #: ``[first, last]`` step ranges put while no subscriber matched, per run that had any
    undelivered: dict[str, list[list[int]]] = field(default_factory=dict)


def replay(
    path: str | Path,
    session,
    *,
    speed: float | None = 1.0,
    run_id: str | None = None,
    wait_for_subscriber: float = 5.0,
    on_progress: Callable[[int, int], None] | None = None,
    on_disconnect: str = "wait",
) -> ReplayResult:
    """Publish the runs of the recording at ``path`` on ``session``.

    Parameters
    ----------
    speed : float or None
        Pacing factor (2 = twice as fast as recorded); ``None``: no pacing. No message goes
        out more than :data:`~flutterscope.adapters.publisher.PACE_SLACK` early
        (:func:`~flutterscope.adapters.publisher.pace_wait`).
    run_id : str, optional
        Publish the recording's (single) run under this id instead.
    wait_for_subscriber : float
        Passed to each RunPublisher [s].
    on_progress : callable, optional
        ``on_progress(done, total)`` after each info or sample message (a progress bar).

    Raises
    ------
    ValueError
        ``speed`` not positive, no run in the file, or ``run_id`` given for a file of
        several runs.
    """
    if speed is not None and not speed > 0:
        raise ValueError(f"speed: expected a number > 0 (or None for no pacing); found {speed!r}")
    messages = [m for m in read_recording(path) if m.channel in ("info", "sample")]
    runs = recorded_run_ids(messages)
    if not runs:
        raise ValueError(f"{path} holds no RunInfo: nothing to replay")
    if run_id is not None and len(runs) != 1:
        raise ValueError(f"run_id: expected a recording of one run to rename; {path} holds "
                         f"{len(runs)}: {runs}")
    rename = {runs[0]: run_id} if run_id is not None else {}
    publishers: dict[str, RunPublisher] = {}
    # runs whose id came again with another RunInfo (a run started again under its id): the
    # first run only is replayed, as analyze analyses it; the rest would join the first
    # (a service refuses their steps as not increasing)
    ended: set[str] = set()
    counts: dict[str, int] = {}
    start_wall, start_log = time.monotonic(), messages[0].log_time
    with contextlib.ExitStack() as stack:
        for done, (repeat, recorded) in enumerate(recorded_runs(messages)):
            if on_progress is not None and done:  # the messages before this one are out
                on_progress(done, len(messages))
            published_id = rename.get(recorded.run_id, recorded.run_id)
            if repeat:
                if recorded.run_id not in ended:
                    logger.warning("%s: run %r: another RunInfo after %d samples (a new run "
                                   "under the same id): replaying the first run only", path,
                                   recorded.run_id, counts[published_id])
                    ended.add(recorded.run_id)
                continue
            if speed is not None:
                wait = pace_wait((recorded.log_time - start_log) * 1e-9 / speed,
                                 time.monotonic() - start_wall)
                if wait:
                    time.sleep(wait)
            if recorded.channel == "info":
                if recorded.run_id not in publishers:
                    info = type(recorded.message)()
                    info.CopyFrom(recorded.message)
                    info.run_id = published_id
                    opening = time.monotonic()
                    publishers[recorded.run_id] = stack.enter_context(
                        RunPublisher(info, session=session, wait_for_subscriber=wait_for_subscriber,
                                     on_disconnect=on_disconnect)
                    )
                    # waiting for a subscriber must not make the samples after it burst
                    start_wall += time.monotonic() - opening
                    counts[published_id] = 0
                continue
            publisher = publishers.get(recorded.run_id)
            if publisher is None:
                logger.warning(
                    "%s: sample of run %r before its RunInfo: skipped", path, recorded.run_id
                )
            elif not publisher.stop_requested:
                publisher.publish_encoded(recorded.data, recorded.message.step)  # unchanged
                counts[published_id] += 1
        if on_progress is not None:
            on_progress(len(messages), len(messages))
        stopped = tuple(rename.get(r, r) for r, p in publishers.items() if p.stop_requested)
        undelivered = {rename.get(r, r): p.undelivered for r, p in publishers.items()
                       if p.undelivered}
    return ReplayResult(n_samples=counts, stopped=stopped, undelivered=undelivered)
