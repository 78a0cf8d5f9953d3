"""Record every message of every run from zenoh into an MCAP file.

::

    with open_session(...) as session, RecordingWriter(path) as writer:
        stats = record(session, writer, stop=threading.Event())

Each incoming message passes :class:`~flutterscope.wire.codec.StreamValidator` (bad input
is counted and logged, never written); what is accepted is written as received, so the
recording holds the exact bytes the run published. At start the recorder asks the ``info``
queryables of runs already live, so it can record runs it joined late; when a run's
liveliness token goes away its id may start afresh (a replay of the same run), while its last
samples, which the token's removal can overtake, are still recorded.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

from flutterscope.files.recording import RecordingWriter
from flutterscope.wire.codec import StreamValidator
from flutterscope.wire.keys import ALL_ALIVE, ALL_INFO, ALL_RUNS, parse_alive_key, run_keys
from flutterscope.wire.session import SampleIntake, SampleMisses

logger = logging.getLogger(__name__)

# Messages taken from the intake at a time (its queue holds up to INTAKE_CAPACITY; when
# it is full the publishers wait, losslessly).
TAKE_MESSAGES = 1000
# Sleep when there is nothing to read [s]; short, so that latency stays low.
IDLE_SLEEP = 0.0005
# How long to wait for the info of runs already live [s].
INFO_QUERY_TIMEOUT = 2.0
# After the run ended, how long a run's recorder keeps listening for the service's last
# prediction for it [s].
RECORD_LINGER = 3.0


@dataclass
class RecorderStats:
    """What a recording session did.

    Attributes
    ----------
    n_written : int
        Messages written.
    rejections : dict of str to int
        Rejected messages per reason.
    runs : list of str
        Run ids seen.
    missed : dict of str to int
        Samples lost per run: not received, and no longer in the run's cache when asked for.
    """

    n_written: int = 0
    rejections: dict[str, int] = field(default_factory=dict)
    runs: list[str] = field(default_factory=list)
    missed: dict[str, int] = field(default_factory=dict)


def record(
    session,
    writer: RecordingWriter,
    *,
    key: str = ALL_RUNS,
    stop: threading.Event,
    duration: float | None = None,
    on_ready: threading.Event | None = None,
) -> RecorderStats:
    """Record from ``session`` into ``writer`` until ``stop`` is set or ``duration`` passes.

    Parameters
    ----------
    key : str
        Key expression to subscribe to (default: every channel of every run).
    stop : threading.Event
        Set it (from a signal handler or another thread) to end the recording.
    duration : float, optional
        Stop after this many seconds [s].
    on_ready : threading.Event, optional
        Set once the subscriptions are declared (for callers that start runs afterwards).
    """
    import zenoh

    validator = StreamValidator()
    stats = RecorderStats()
    deadline = None if duration is None else time.monotonic() + duration
    # the samples an outage cut off come back from their run's cache (the other channels come
    # as to a plain subscriber); those it no longer held are counted in stats.missed
    misses = SampleMisses("flutterscope record")
    stats.missed = misses.counts
    # copied out of zenoh as they come: a message zenoh holds pins its receive batch, and a
    # recorder whose writes fall behind held thousands of them (SampleIntake)
    intake = SampleIntake(session, key, misses)
    alive = None
    try:  # from here on the intake's thread is closed however this ends
        alive = session.liveliness().declare_subscriber(ALL_ALIVE,
                                                        zenoh.handlers.FifoChannel(1024))
        wanted = zenoh.KeyExpr(key)
        for reply in session.get(ALL_INFO, timeout=INFO_QUERY_TIMEOUT):
            if reply.ok is not None and wanted.intersects(reply.ok.key_expr):
                _write(validator, writer, stats, str(reply.ok.key_expr),
                       reply.ok.payload.to_bytes())
        if on_ready is not None:
            on_ready.set()
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            taken = intake.take(TAKE_MESSAGES)
            if taken:
                for topic, data in taken:
                    _write(validator, writer, stats, topic, data)
                continue
            token = alive.try_recv()
            if token is not None and token.kind == zenoh.SampleKind.DELETE:
                # the id may start afresh; samples still on their way are accepted (codec)
                run_id = parse_alive_key(str(token.key_expr))
                logger.info("run %r left", run_id)
                validator.forget(run_id)
                continue
            writer.flush_if_due()
            time.sleep(IDLE_SLEEP)
    finally:
        if alive is not None:
            alive.undeclare()
        # the one close, on every way out; what it returns was received and not yet taken
        rest = intake.close()
    for topic, data in rest:  # recorded as the loop would have (not when an error ended it)
        _write(validator, writer, stats, topic, data)
    stats.rejections = dict(validator.rejections)
    return stats


class RunRecorder:
    """Record one run's channels (its source's and the service's) from ``session`` into the
    MCAP file ``path``, on a thread, while the caller publishes the run on the same session.

    A context manager: on entry the subscriptions are declared (up to 30 s); on exit it
    listens :data:`RECORD_LINGER` seconds more for the service's last messages, then closes
    the file.

    Its thread is not a daemon thread, for the process's exit: zenoh runs each Python
    callback (here the sample subscription's miss listener and publisher detection) on a
    ``threading.Thread`` of its own, started by the declaring thread and so a daemon thread
    when that one is. Undeclared, such a thread takes the interpreter back once to end. The
    interpreter waits for threads that are not daemons before it finalizes; a daemon one
    that takes it after finalization began is force-unwound (``pthread_exit``) through the
    Rust frame it waits in, and glibc aborts the process ("FATAL: exception not rethrown",
    SIGABRT; the recording is complete by then).
    """

    def __init__(self, session, path: str, run_id: str):
        self.session = session
        self.path = path
        self.run_id = run_id

    def __enter__(self) -> RunRecorder:
        self.writer = RecordingWriter(self.path)
        self.stop_event = threading.Event()
        ready = threading.Event()
        self.thread = threading.Thread(
            target=record,
            args=(self.session, self.writer),
            kwargs={"key": run_keys(self.run_id), "stop": self.stop_event, "on_ready": ready},
            name="flutterscope run recorder",
            daemon=False,  # see the class's docstring
        )
        self.thread.start()
        try:
            ready.wait(timeout=30.0)
        except BaseException:  # Ctrl-C: no __exit__ will stop the thread the process waits for
            self._stop()
            raise
        return self

    def __exit__(self, *exc_info) -> None:
        try:
            time.sleep(RECORD_LINGER)
        finally:  # however the linger ends (a second Ctrl-C)
            self._stop()

    def _stop(self) -> None:
        self.stop_event.set()
        self.thread.join()
        self.writer.close()


def _write(
    validator: StreamValidator, writer: RecordingWriter, stats: RecorderStats, key: str,
    data: bytes
) -> None:
    accepted = validator.accept(key, data)
    if accepted is None:
        return
    writer.write(key, data)
    stats.n_written += 1
    if accepted.channel == "info" and accepted.run_id not in stats.runs:
        stats.runs.append(accepted.run_id)
