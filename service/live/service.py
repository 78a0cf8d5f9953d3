"""The online service over zenoh: follow every run, identify, predict, decide when to stop.

::

    with open_session(...) as session, WatchService(session, view=view) as service:
        service.run(stop_event)

On start it subscribes to the ``info`` and ``sample`` channels of the runs its key selects
(every run by default) with FIFO handlers, never to the channels it publishes on (see
:func:`run_channel_keys`), and to the liveliness tokens of the runs with history, so runs that
were already going are joined too. A run that joins (token appears, or a sample arrives for
an unknown run) gets its ``info`` fetched from the run's queryable, without waiting: the
replies come back as events, and the run's samples that arrive meanwhile are held (up to
``INFO_BUFFER_SAMPLES``) and go to its tracker once the info is there, so a run whose
queryable is slow or silent never holds up the others. When a fetch ends without an info
the held samples stay held and the info is asked for again, at most once per
``RECONCILE_INTERVAL`` (a run's queryable can answer nothing before its declaration has
spread: seen with 8 runs starting at once on a loaded machine, where rejecting them lost a
run's first 911 samples), until the buffer is full or no sample of the run came for
``UNDECLARED_AFTER`` s: then they are offered to the validator, which rejects them
(counted). The late samples of a run that left, whose info the validator holds, are taken
at once (recorded, no tracker).
Every accepted sample goes to the run's :class:`~flutterscope.online.tracker.RunTracker`; its
Estimate and Prediction records are published on the run's ``estimate`` and ``prediction``
keys, logged to the view and recorded. When a run converges (``stop_when="converged"``)
the service publishes ``Control: STOP`` with the reason, once. A run whose token goes away
gets a last prediction and is forgotten, once ``LEAVE_QUIET`` s passed without a sample of
it (its last samples can arrive after the token's DELETE) and the sample intake has found
zenoh's FIFO empty since the DELETE (a copying thread starved on a loaded machine may not
have taken them out yet: ``SampleIntake.dry_polls``), and while the session is
connected to the router it had: when that router goes (an outage), every token learnt from
it goes at once, and the runs are kept until it is back; those whose tokens do not come back
within ``OUTAGE_GRACE`` s of it leave then.

A run whose tracker fails (its RunInfo's structure is singular, its samples change shape,
predict raises: ``ValueError``, ``numpy.linalg.LinAlgError``) is dropped with a warning
naming it and why, as if it had left; every other run goes on. From then on its samples
are still validated and recorded but go to no tracker, and no info is fetched for it, until
a different RunInfo starts its id afresh.

Every second the live tokens are also queried (reconciliation, also without waiting), to
catch a join or leave the liveliness subscriber missed. An empty or partial reply cannot
end a run the subscriber holds as declared (its token seen, no DELETE since): such a run
leaves on its DELETE, or only after its token has been missing from every reply for
``UNDECLARED_AFTER`` seconds with no sample in that time (a DELETE can be missed too), so a
run whose solver stalls keeps its tracker.

All zenoh callbacks only enqueue, and the sample intake's thread only copies the samples
out of zenoh as they come (:class:`~flutterscope.wire.session.SampleIntake`: a sample zenoh
holds pins its receive buffer, and a FIFO full of them was hundreds of
MB); one thread (the caller of :meth:`WatchService.run`) does the work, so the trackers
need no locks. Each poll first takes what the intake holds, undecoded, into one queue per
followed run (cheap: a microsecond a message, up to ``PENDING_LIMIT`` messages of all runs
together, so memory stays bounded and a service that falls behind blocks the publishers,
losslessly), then works on those queues: every run
whose stop may still be due first, each up to its next prediction (round robin), its
records (the STOP among them) published before it takes more; the other runs' queues only
when none of those has a sample waiting. So a run that has decided, or never will, cannot
hold up the decision of another behind its samples and predictions, and the STOP leaves
right after the sample it was decided on. A run's samples are decoded and validated when
its tracker takes them, in their order; the tracker splits every block at its prediction
steps itself, so neither the queues nor the cuts change a number.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Container
from dataclasses import dataclass, field

import numpy as np
from flutterscope.online.estimator_setup import import_numerics
from flutterscope.online.records import EstimateRecord, PredictionRecord, SampleBlock
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import RunTracker
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import StreamValidator, encode
from flutterscope.wire.convert import (
    estimate_message,
    prediction_message,
    run_description,
    sample_block,
)
from flutterscope.wire.keys import (
    ALL_ALIVE,
    ALL_RUNS,
    RUN_PREFIX,
    parse_alive_key,
    run_key,
    validate_run_id,
)
from flutterscope.wire.session import INTAKE_CAPACITY, SampleIntake, SampleMisses

logger = logging.getLogger(__name__)

STOP_WHEN = ("converged", "never")
# Messages taken from the subscriber per poll, and the most samples of a run whose stop is
# not due fed to its tracker in one call: large enough to amortize the per-call cost of the
# tracker, small enough that estimates follow the samples closely.
BATCH_MESSAGES = 2000
# Messages taken from the subscriber and not yet fed, all followed runs together: while as
# many wait, no more are taken (the FIFO fills, the publishers wait: lossless). About 150
# bytes each (the payload as bytes), so a few MB, whatever the run's length.
PENDING_LIMIT = 16384
# Sleep when the subscriber is empty [s]; bounds the added latency.
IDLE_SLEEP = 0.0002
INFO_QUERY_TIMEOUT = 5.0
# Samples of one run held while its info is being fetched; more are rejected (counted).
INFO_BUFFER_SAMPLES = INTAKE_CAPACITY
# Compare the followed runs with the live tokens this often [s]: a liveliness change can be
# missed when many runs declare their tokens at once (seen with 8 runs on zenoh 1.10.2), and
# a run must neither stay followed forever nor be missed. The query can also come back
# empty while a token is alive (seen from a client session following a run that streams),
# so a run only leaves by reconciliation when no sample of it arrived since the last one
# and, if the liveliness subscriber holds its token as declared, only after its token has
# been missing from the replies this long [s].
RECONCILE_INTERVAL = 1.0
RECONCILE_TIMEOUT = 1.0
UNDECLARED_AFTER = 10.0
# A run whose token went away leaves after this long without a sample of it [s].
LEAVE_QUIET = 0.5
# Once the service's router is back after an outage, the runs' tokens have this long to come
# back too before a run can leave [s]: each run's session reconnects on its own schedule.
OUTAGE_GRACE = 10.0
# The stop decisions kept to answer queries on runs' control keys (the most recent ones).
MAX_KEPT_STOPS = 10_000
# What one run's tracker can raise on that run's own numbers (a singular structure, samples
# that change shape, a failing eigenproblem): such a run is dropped, not the service.
RUN_ERRORS = (ValueError, np.linalg.LinAlgError)


def _run_id_of(key: str) -> str:
    """The run id a message key names (``flutterscope/run/<id>/<channel>``), "" for none;
    a quick split on the hot path (the validator checks the key itself)."""
    return key.split("/")[2] if key.count("/") == 3 else ""


def run_channel_keys(key: str, name: str = "key") -> tuple[str, str]:
    """The ``info`` and ``sample`` key expressions of the runs that ``key`` selects.

    The service subscribes to those two channels only, never to the channels it publishes
    on itself: a subscriber that also received the service's own puts could fill its FIFO
    while the one thread that drains it waits in that put (BLOCK), a deadlock.

    Parameters
    ----------
    key : str
        ``flutterscope/run/<runs>/<channel>``: ``<runs>`` a run id or a wildcard (``*``),
        ``<channel>`` ignored (``*`` in the default ``flutterscope/run/*/*``).
    name : str
        The field a refused ``key`` is named as (``ValueError``).
    """
    parts = key.split("/")
    if len(parts) != 4 or parts[:2] != RUN_PREFIX.split("/") or not parts[2]:
        raise ValueError(
            f"{name}: expected {RUN_PREFIX}/<run id or *>/<channel or *>; found {key!r}"
        )
    runs = f"{RUN_PREFIX}/{parts[2]}"
    return f"{runs}/info", f"{runs}/sample"


@dataclass
class _FollowedRun:
    """One followed run: its info, tracker and publishers, and what the service saw of its
    presence (reconciliation, leaving), so that none of it outlives the run. Times are
    ``time.monotonic()`` [s].
    """

    info: pb.RunInfo
    tracker: RunTracker
    stop_sent: bool = False
    # steps of the first and latest samples its tracker took (None: none yet)
    first_step: int | None = None
    last_step: int | None = None
    publishers: dict = field(default_factory=dict)
    # tracker.n_samples_ at the last reconciliation: more since then proves the run alive
    samples_at_reconcile: int = 0
    # since when its token has been missing from the reconciliation replies (no sample since)
    missing_since: float | None = None
    # its token went away: (when its sample count last changed, that count); None: staying
    leaving: tuple[float, int] | None = None
    # the intake's dry polls when its token went away: it leaves only after one more
    dry_polls_at_leave: int = 0


class _RunMembership:
    """The clock-based states of joining and leaving, all runs together: when each run's
    latest held sample came, when each run's info was last asked for, and when the router
    came back after an outage (``time.monotonic()`` [s]).

    Everything else the service decides on counts samples (when to predict, when to stop,
    what a poll takes); these three are about samples that do not come, or a network that
    is gone (an info that is not answered, a router that went), where no count moves and
    only the clock can say how long it has been:

    - a run's held samples (:meth:`WatchService._hold`) wait for its info until none came
      for ``UNDECLARED_AFTER`` s;
    - a run's info is asked for at most once per ``RECONCILE_INTERVAL``;
    - once the router is back after an outage, the runs' tokens have ``OUTAGE_GRACE`` s to
      come back too before a run can leave.

    Attributes
    ----------
    held_at : dict of str to float
        When the latest held sample of each run came.
    last_fetch : dict of str to float
        When each run's info was last asked for, while that still limits another fetch.
    had_router : bool
        The session had a router when the service started.
    outage : bool
        It has lost that router now (:meth:`follow_router`).
    router_back_at : float
        When the router came back last.
    """

    def __init__(self) -> None:
        self.held_at: dict[str, float] = {}
        self.last_fetch: dict[str, float] = {}
        self.had_router = False
        self.outage = False
        self.router_back_at = -np.inf

    def held(self, run_id: str) -> None:
        """A sample of ``run_id`` was held, now."""
        self.held_at[run_id] = time.monotonic()

    def keep_held(self, run_ids: Container[str]) -> None:
        """Keep the held-sample times of ``run_ids`` only (the runs that hold samples)."""
        self.held_at = {run_id: at for run_id, at in self.held_at.items() if run_id in run_ids}

    def held_recently(self, run_id: str) -> bool:
        """Whether the latest held sample of ``run_id`` came less than ``UNDECLARED_AFTER``
        s ago."""
        return time.monotonic() - self.held_at[run_id] < UNDECLARED_AFTER

    def try_fetch(self, run_id: str) -> bool:
        """Note a fetch of the info of ``run_id`` now, unless the last was less than
        ``RECONCILE_INTERVAL`` ago; return whether it was noted (the fetch may go)."""
        now = time.monotonic()
        if now - self.last_fetch.get(run_id, -np.inf) < RECONCILE_INTERVAL:
            return False
        self.last_fetch[run_id] = now
        return True

    def forget_old_fetches(self) -> None:
        """Forget the fetches that no longer limit another: the same behaviour, and the map
        no longer grows by every run id ever fetched."""
        now = time.monotonic()
        self.last_fetch = {run_id: at for run_id, at in self.last_fetch.items()
                           if now - at < RECONCILE_INTERVAL}

    def follow_router(self, has_router: bool) -> bool:
        """Whether the session has lost the router it had (an outage: every token it learnt
        from it goes at once, no run left), given whether it ``has_router`` now; its runs
        are kept until it is back, when their tokens come back too (or stay away: those
        runs did end)."""
        lost = self.had_router and not has_router
        if lost != self.outage:
            self.outage = lost
            if lost:
                logger.warning("the zenoh router is gone: the runs are kept until it is back")
            else:
                self.router_back_at = time.monotonic()
                logger.warning("the zenoh router is back: the runs' tokens have %g s to come "
                               "back too", OUTAGE_GRACE)
        return lost

    def in_outage_grace(self) -> bool:
        """Whether the router came back less than ``OUTAGE_GRACE`` s ago."""
        return time.monotonic() - self.router_back_at < OUTAGE_GRACE


class WatchService:
    """Follow every run on ``key``; see the module docstring.

    Parameters
    ----------
    session : zenoh.Session
        Open session (the caller closes it).
    key : str
        Which runs: ``flutterscope/run/<run id or *>/*`` (:func:`run_channel_keys`).
    settings : TrackerSettings, optional
        Every run's :class:`~flutterscope.online.tracker.RunTracker` settings (``model``,
        ``predict_every``, ``tolerance``, ...); default ``TrackerSettings()``.
    stop_when : {'converged', 'never'}
    view : LiveView or None
    recorder : RecordingWriter or None
        Gets every accepted message and everything the service publishes.
    on_record : callable(run_id, record) or None
        Called with every Estimate/Prediction record (progress display, benchmarks).
    on_samples : callable(run_id, last_step, n_samples) or None
        Called after each batch of samples went into a tracker (latency measurement).
    source : str
        ``Control.source`` of the stop messages.
    intake_capacity : int
        Messages the sample intake holds (:class:`~flutterscope.wire.session.SampleIntake`);
        when it and the service's own queues (``PENDING_LIMIT``) are full, the publishers
        wait (lossless).

    Attributes
    ----------
    runs : dict of str to _FollowedRun
        The runs followed now.
    finished : dict of str to RunTracker
        Runs that left, with their trackers (their last predictions).
    dropped : dict of str to str
        Runs whose tracker failed, with what failed and why (see the module docstring).
    validator : StreamValidator
        Its ``rejections`` count every rejected message by reason.
    held_samples : dict of str to int
        Samples held per run whose info is being fetched (read-only).
    sample_misses : SampleMisses
        Its ``counts``: samples lost per run (an outage longer than the run's cache holds;
        shorter ones are recovered: see
        :func:`flutterscope.wire.session.declare_sample_subscriber`).
    """

    def __init__(
        self,
        session,
        *,
        key: str = ALL_RUNS,
        settings: TrackerSettings | None = None,
        stop_when: str = "converged",
        view=None,
        recorder=None,
        on_record: Callable | None = None,
        on_samples: Callable | None = None,
        source: str = "flutterscope watch",
        intake_capacity: int = INTAKE_CAPACITY,
    ) -> None:
        if stop_when not in STOP_WHEN:
            raise ValueError(
                f"stop_when: expected one of {{{', '.join(STOP_WHEN)}}}; found {stop_when!r}"
            )
        self.session = session
        run_channel_keys(key)  # rejects a key that selects no run channels, now
        self.key = key
        self.settings = TrackerSettings() if settings is None else settings
        self.stop_when = stop_when
        self.view = view
        self.recorder = recorder
        self.on_record = on_record
        self.on_samples = on_samples
        self.source = source
        self.intake_capacity = intake_capacity
        self.runs: dict[str, _FollowedRun] = {}
        self.finished: dict[str, RunTracker] = {}
        self.dropped: dict[str, str] = {}
        self.validator = StreamValidator(identification=True)
        # Filled by zenoh callbacks, emptied by the service thread: (kind, run_id, *data).
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._declared: list = []
        self._tokens: set[str] = set()  # run tokens the liveliness subscriber holds declared
        self._pending_info: set[str] = set()  # runs whose info fetch is in flight
        self._held: dict[str, list[tuple[str, bytes]]] = {}  # their samples meanwhile
        # Sample payloads of each followed run taken from the subscriber, not yet fed (poll)
        self._pending: dict[str, list[bytes]] = {}
        self._n_pending = 0
        # when held samples came, info fetches went, the router came back (clock-based)
        self._membership = _RunMembership()
        self._intake: SampleIntake | None = None
        self.sample_misses = SampleMisses("flutterscope watch")
        self._last_reconcile = time.monotonic()
        self._reconciling = False  # a reconciliation query is in flight
        # The stop decisions, run id -> (its RunInfo's bytes, the encoded STOP): a state,
        # answered on the run's control key to any query (the run asks after an outage,
        # which can lose the STOP's put), and published again to a run that rejoins with the
        # same RunInfo; a different RunInfo for the id forgets it. Read by the queryable's
        # callback (zenoh's thread): a dict's item get and set are atomic.
        self._stops: dict[str, tuple[bytes, bytes]] = {}

    @property
    def held_samples(self) -> dict[str, int]:
        """Samples held per run whose info is being fetched (a copy; see the module
        docstring): a run missing here holds none."""
        return {run_id: len(held) for run_id, held in self._held.items()}

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> WatchService:
        import zenoh

        import_numerics()  # before any run: not with the first run's first samples

        info_key, sample_key = run_channel_keys(self.key)
        self._info_subscriber = self.session.declare_subscriber(
            info_key, zenoh.handlers.FifoChannel(1024)
        )
        # samples an outage cut off come back from their run's cache; those it no longer
        # held are counted per run in sample_misses (and logged)
        self._intake = SampleIntake(self.session, sample_key, self.sample_misses,
                                    capacity=self.intake_capacity)
        self._declared.append(self._info_subscriber)
        self._declared.append(
            self.session.liveliness().declare_subscriber(
                ALL_ALIVE, self._on_liveliness, history=True
            )
        )
        self._declared.append(self.session.declare_queryable(
            f"{info_key.rsplit('/', 1)[0]}/control", self._answer_control))
        # a client's (or a peer's) router: when it goes, its runs' tokens go, not the runs
        self._membership.had_router = bool(list(self.session.info.routers_zid()))
        return self

    def _answer_control(self, query) -> None:
        """Answer a query on a run's control key with the STOP sent to it, if any."""
        run_id = _run_id_of(str(query.key_expr))
        stop = self._stops.get(run_id)
        if stop is not None:
            query.reply(run_key(run_id, "control"), stop[1])

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything (the session stays open), finish the open runs."""
        for run_id in list(self.runs):
            self._leave(run_id, service_ends=True)
        if self._intake is not None:
            self._intake.close()
            self._intake = None
        while self._declared:
            try:
                self._declared.pop().undeclare()
            except Exception as error:  # one failing undeclare must not keep the rest open
                logger.warning("undeclare failed: %s", error)

    def run(self, stop: threading.Event, *, until: Callable[[], bool] | None = None) -> None:
        """Serve until ``stop`` is set (or ``until()`` is true)."""
        while not stop.is_set() and not (until is not None and until()):
            if not self.poll():
                time.sleep(IDLE_SLEEP)
                if self.recorder is not None:
                    self.recorder.flush_if_due()

    def poll(self) -> int:
        """Handle the pending join/leave events and one batch of messages; return how many
        messages it handled."""
        self._handle_events()
        # RunInfo first: a run's info reaches its FIFO before the run's first sample reaches
        # the other (one link, one receiving thread), so a sample taken below has its info.
        while (message := self._info_subscriber.try_recv()) is not None:
            self._accept(str(message.key_expr), message.payload.to_bytes())
        taken, dry = self._take()
        fed = self._work()
        if dry and not self._n_pending:  # every sample taken has gone into its tracker
            self._let_leave()
        if time.monotonic() - self._last_reconcile > RECONCILE_INTERVAL:
            self._reconcile()
        return taken + fed

    def _take(self) -> tuple[int, bool]:
        """Take up to ``BATCH_MESSAGES`` messages from the sample intake (fewer when
        ``PENDING_LIMIT`` would be passed): a followed run's go to its queue undecoded, any
        other's are held or rejected at once (:meth:`_handle_batch`). Return how many, and
        whether the intake ran dry."""
        room = min(BATCH_MESSAGES, PENDING_LIMIT - self._n_pending)
        messages = self._intake.take(room)
        pending, others = self._pending, []
        # each key's queue looked up once a take (the intake gives one str per key)
        queues: dict[str, list[bytes] | None] = {}
        for key, payload in messages:
            try:
                queue_of_run = queues[key]
            except KeyError:
                queue_of_run = queues[key] = pending.get(_run_id_of(key))
            if queue_of_run is not None:
                queue_of_run.append(payload)
            else:
                others.append((key, payload))
        self._n_pending += len(messages) - len(others)
        if others:
            self._handle_batch(others)
        return len(messages), len(messages) < room

    def _work(self) -> int:
        """Feed the queued samples: each run whose stop may still be due up to its next
        prediction (round robin, its records out before the next run's turn); only when none
        of those has a sample queued, every other run up to ``BATCH_MESSAGES``. Return how
        many samples went in."""
        waiting = [run_id for run_id, payloads in self._pending.items() if payloads]
        undecided = [run_id for run_id in waiting if self._stop_due(self.runs[run_id])]
        fed = 0
        for run_id in undecided or waiting:
            fed += self._feed_queued(run_id, self.runs[run_id].tracker.samples_to_next_prediction()
                                     if undecided else BATCH_MESSAGES)
        return fed

    def _feed_queued(self, run_id: str, count: int) -> int:
        """Decode, validate (and record) the first ``count`` queued samples of a followed
        run and feed its tracker with them; return how many were taken off its queue."""
        queued = self._pending[run_id]
        payloads = queued[:count]
        del queued[:count]
        self._n_pending -= len(payloads)
        accepted, arrays = self.validator.accept_samples(run_id, payloads)
        if self.recorder is not None:
            key = run_key(run_id, "sample")
            for payload in accepted:
                self.recorder.write(key, payload)
        if arrays is not None:
            self._feed(run_id, SampleBlock(**arrays))
        return len(payloads)

    def _let_leave(self) -> None:
        """The subscriber ran dry and every sample taken went into its tracker: a leaving
        run leaves once no sample of it came for ``LEAVE_QUIET`` s. Its token's DELETE can
        overtake its last samples (liveliness and data travel separately: seen losing the
        last 25 of 1200 samples with 8 runs), so an empty FIFO alone does not prove they
        have all been taken."""
        if not any(run.leaving is not None for run in self.runs.values()) \
                or self._router_lost() or self._membership.in_outage_grace():
            return
        now = time.monotonic()
        for run_id, run in list(self.runs.items()):
            if run.leaving is None:
                continue
            since, n_samples = run.leaving
            if run.tracker.n_samples_ != n_samples:
                run.leaving = (now, run.tracker.n_samples_)
            elif now - since >= LEAVE_QUIET and (
                    self._intake is None or self._intake.dry_polls > run.dry_polls_at_leave):
                # and the intake found zenoh's FIFO empty since its token went: its last
                # samples, delivered before the token's DELETE, are all taken (a copying
                # thread starved for LEAVE_QUIET on a loaded machine has not copied them)
                self._leave(run_id)

    def _router_lost(self) -> bool:
        """Whether the session has lost the router it had (:meth:`_RunMembership.follow_router`)."""
        return self._membership.follow_router(bool(list(self.session.info.routers_zid())))

    def _reconcile(self) -> None:
        """Ask which run tokens are alive (one query at a time); the query's end comes back as
        a ``reconciled`` event with the run ids of the replies, which
        :meth:`_apply_reconciliation` compares with the followed runs."""
        import zenoh

        self._last_reconcile = time.monotonic()
        self._membership.forget_old_fetches()
        self._retry_held()
        self._router_lost()  # follows the router's going and coming back
        if self._reconciling:
            return
        self._reconciling = True
        alive: set[str] = set()  # only the query's callbacks touch it until its end

        def on_reply(reply) -> None:
            if reply.ok is not None:
                try:
                    alive.add(parse_alive_key(str(reply.ok.key_expr)))
                except ValueError:
                    return

        self.session.liveliness().get(
            ALL_ALIVE,
            zenoh.handlers.Callback(on_reply, lambda: self._events.put(("reconciled", "", alive))),
            timeout=RECONCILE_TIMEOUT,
        )

    def _apply_reconciliation(self, alive: set[str]) -> None:
        """Join the live runs not followed; let a followed run whose token ``alive`` lacks
        leave when no sample of it arrived since the last reconciliation and the liveliness
        subscriber does not hold its token declared, or its token has been missing for
        ``UNDECLARED_AFTER`` s (see the module docstring)."""
        now = time.monotonic()
        for run_id in alive - set(self.runs) - set(self.dropped):
            self._events.put(("join", run_id))
        for run_id, run in self.runs.items():
            quiet = run.tracker.n_samples_ == run.samples_at_reconcile \
                and not self._pending.get(run_id)
            run.samples_at_reconcile = run.tracker.n_samples_
            if run_id in alive or not quiet:
                run.missing_since = None
                continue
            if run.missing_since is None:
                run.missing_since = now
            if run_id not in self._tokens or now - run.missing_since >= UNDECLARED_AFTER:
                self._events.put(("leave", run_id))

    # ------------------------------------------------------------------ joining and leaving

    def _on_liveliness(self, sample) -> None:
        import zenoh

        try:
            run_id = parse_alive_key(str(sample.key_expr))
        except ValueError as error:
            logger.warning("ignored a liveliness token: %s", error)
            return
        self._events.put(("join" if sample.kind == zenoh.SampleKind.PUT else "leave", run_id))

    def _handle_events(self) -> None:
        while True:
            try:
                kind, run_id, *data = self._events.get_nowait()
            except queue.Empty:
                return
            run = self.runs.get(run_id)
            if kind == "join":
                self._tokens.add(run_id)
                if run is not None:
                    run.leaving = None  # its token is back (e.g. its session reconnected)
                elif run_id not in self.dropped and self._selects(run_id):
                    self._fetch_info(run_id)
            elif kind == "leave":
                self._tokens.discard(run_id)
                if run is not None and run.leaving is None:
                    run.leaving = (time.monotonic(), run.tracker.n_samples_)
                    run.dry_polls_at_leave = (0 if self._intake is None
                                              else self._intake.dry_polls)
            elif kind == "info":
                self._accept(*data)  # a reply of _fetch_info: (key, payload)
            elif kind == "info_done":
                self._pending_info.discard(run_id)
                # Held samples of a run that got no info, offered again: held for a new fetch
                # (_hold) when this one was asked long enough ago, else rejected (counted).
                self._handle_batch(self._held.pop(run_id, []))
            elif kind == "reconciled":
                self._reconciling = False
                self._apply_reconciliation(*data)  # the run ids of the replies
            else:
                raise ValueError(
                    f"event kind: expected one of {{'join', 'leave', 'info', 'info_done', "
                    f"'reconciled'}}; found {kind!r}"
                )

    def _selects(self, run_id: str) -> bool:
        """Whether the service's key selects this run."""
        import zenoh

        return zenoh.KeyExpr(run_channel_keys(self.key)[0]).intersects(
            zenoh.KeyExpr(run_key(run_id, "info"))
        )

    def _fetch_info(self, run_id: str) -> bool:
        """Ask the run's queryable for its RunInfo (late join, or info missed), without
        waiting: replies and the query's end come back as ``info`` and ``info_done`` events.
        At most once per ``RECONCILE_INTERVAL`` per run; return whether a fetch is in flight.
        """
        import zenoh

        if run_id in self._pending_info:
            return True
        if not self._membership.try_fetch(run_id):
            return False
        self._pending_info.add(run_id)
        key = run_key(run_id, "info")

        def on_reply(reply) -> None:
            if reply.ok is not None:
                self._events.put(("info", run_id, key, reply.ok.payload.to_bytes()))

        self.session.get(
            key,
            zenoh.handlers.Callback(on_reply, lambda: self._events.put(("info_done", run_id))),
            timeout=INFO_QUERY_TIMEOUT,
        )
        return True

    def _join(self, info: pb.RunInfo) -> None:
        self.dropped.pop(info.run_id, None)  # a different RunInfo starts a dropped id afresh
        try:
            tracker = RunTracker(run_description(info), self.settings)
        except RUN_ERRORS as error:
            self._drop(info.run_id, "building its tracker", error)
            return
        run = _FollowedRun(info, tracker)
        self.runs[info.run_id] = run
        self._pending[info.run_id] = []
        stop = self._stops.get(info.run_id)
        if stop is not None and stop[0] != encode(info):
            del self._stops[info.run_id]  # another run under that id: its own decision
        elif stop is not None:
            # the run it stopped is back (an outage ended): it is told again, at once
            run.stop_sent = True
            self._publish(run, "control", pb.Control.FromString(stop[1]))
            logger.info("run %r: rejoined after its stop: stop sent again", info.run_id)
        description = run.tracker.run
        logger.debug("run %r: info received (%d modes)", info.run_id, description.n_modes)
        if self.view is not None:
            self.view.add_run(
                info.run_id, description.modes, description.condition.dynamic_pressure,
                velocity=description.condition.velocity,
                density=description.condition.density,
                reference_frequency=description.reference_frequency,
                reference_damping_ratio=description.reference_damping_ratio,
                # the view compares its flutter estimates with it: not with a divergence
                reference_flutter_dynamic_pressure=(
                    None if description.reference_divergence
                    else description.reference_flutter_dynamic_pressure),
                sweep=self.settings.sweep,
            )
        # the samples that came while the info was on its way, in the order they came
        self._handle_batch(self._held.pop(info.run_id, []))

    def _leave(self, run_id: str, *, service_ends: bool = False) -> None:
        """The run is followed no more: it ended, or (``service_ends``) the service does."""
        self._feed_queued(run_id, len(self._pending[run_id]))  # every sample it sent
        if run_id not in self.runs:  # dropped on them
            return
        run = self.runs[run_id]
        del self._pending[run_id]
        previous = run.tracker.latest_prediction_
        try:
            final = run.tracker.finish()
        except RUN_ERRORS as error:
            self._drop(run_id, "its last prediction", error)
            return
        del self.runs[run_id]
        if final is not None and final is not previous:
            # the prediction from every sample of the run: published and drawn once
            self._emit(run_id, run, [final], final=True)
        elif final is not None:
            # drawn already; its diagram again in case the view skipped it (rate limit)
            self._draw_prediction(run_id, final, final=True)
        _release(run)
        self.validator.forget(run_id)
        self.finished[run_id] = run.tracker
        # INFO, like joining and the stop: the events a person at ``watch`` follows
        if service_ends:  # not the run's end: a solver that goes on must not read as done
            logger.info("run %r: left at step %s after %d samples, the service ending (the "
                        "run may go on)", run_id, run.last_step, run.tracker.n_samples_)
        else:
            logger.info("run %r: ended at step %s after %d samples", run_id, run.last_step,
                        run.tracker.n_samples_)

    def _drop(self, run_id: str, what: str, error: Exception) -> None:
        """The run's tracker failed at ``what``: warn, and let the run go without a last
        prediction (its tracker cannot give one) and no more samples."""
        logger.warning("run %r dropped: %s failed: %s: %s", run_id, what,
                       type(error).__name__, error)
        run = self.runs.pop(run_id, None)
        if run is not None:
            _release(run)
        self._held.pop(run_id, None)
        self._n_pending -= len(self._pending.pop(run_id, ()))
        self.dropped[run_id] = f"{what} failed: {type(error).__name__}: {error}"

    # ------------------------------------------------------------------ messages

    def _accept(self, key: str, payload: bytes):
        if key.endswith("/info"):
            run_id = _run_id_of(key)
            known = self.runs.get(run_id)
            if known is not None and encode(known.info) == payload:
                return None  # the same RunInfo published and fetched: nothing new, no error
            if run_id in self.dropped and encode(self.validator.runs[run_id]) == payload:
                return None  # the RunInfo its tracker failed on, again
        accepted = self.validator.accept(key, payload)
        if accepted is None:
            return None
        if self.recorder is not None:
            self.recorder.write(key, payload)
        if accepted.channel == "info":
            if accepted.run_id in self.runs:
                self._leave(accepted.run_id)  # a new RunInfo starts the run afresh
            self._join(accepted.message)
        return accepted

    def _handle_batch(self, batch: list[tuple[str, bytes]]) -> None:
        """Messages ``(key, payload)``; the samples of a run whose info is being fetched are
        held (:meth:`_fetch_info`), those of known runs go to their trackers (cut at the next
        prediction while a stop may be due, round robin over the runs)."""
        samples: dict[str, list[pb.Sample]] = {}
        for key, payload in batch:
            run_id = _run_id_of(key)
            if run_id not in self.runs and run_id not in self.dropped \
                    and key.endswith("/sample") and self._hold(run_id, key, payload):
                continue
            accepted = self._accept(key, payload)
            # A sample of a dropped run, or a late one of a run that left with no info to be
            # had, is accepted (and recorded) but has no tracker to go to.
            if accepted is not None and accepted.channel == "sample" \
                    and accepted.run_id in self.runs:
                samples.setdefault(accepted.run_id, []).append(accepted.message)
        blocks = {run_id: (sample_block(messages, self.runs[run_id].tracker.run.n_modes), 0)
                  for run_id, messages in samples.items()}
        # Round robin over the runs; a run whose stop may still be due takes its samples up
        # to its next prediction only, and its records (the STOP among them) go out before it
        # takes more, so the STOP leaves with the sample it was decided on, not after the
        # rest of the batch. Cutting a block never changes a number (the tracker cuts there).
        while blocks:
            for run_id, (block, start) in list(blocks.items()):
                run = self.runs.get(run_id)
                end = len(block)
                if run is not None and self._stop_due(run):
                    end = min(end, start + run.tracker.samples_to_next_prediction())
                if run is not None:
                    self._feed(run_id, block.part(start, end))
                if run is None or end == len(block) or run_id not in self.runs:
                    del blocks[run_id]
                else:
                    blocks[run_id] = (block, end)

    def _stop_due(self, run: _FollowedRun) -> bool:
        """Whether a prediction of ``run`` can still decide its STOP."""
        return (self.stop_when == "converged" and not run.stop_sent
                and run.tracker.diverged_at_step_ is None)

    def _hold(self, run_id: str, key: str, payload: bytes) -> bool:
        """Hold a sample of an unknown run while its info is fetched (starting a fetch when
        none is in flight and the last is ``RECONCILE_INTERVAL`` old); False (not held) for
        a key that names no run, a full buffer, or a run that left (its info known, no
        fetch in flight)."""
        try:
            validate_run_id(run_id)
        except ValueError:
            return False
        held = self._held.get(run_id, ())
        if len(held) >= INFO_BUFFER_SAMPLES:
            return False
        if not self._fetch_info(run_id) and run_id in self.validator.runs:
            return False
        self._held.setdefault(run_id, []).append((key, payload))
        self._membership.held(run_id)
        return True

    def _retry_held(self) -> None:
        """Ask again for the info of the runs whose samples are held; offer a run's held
        samples to the validator (which rejects them, counted) once none came for
        ``UNDECLARED_AFTER`` s."""
        self._membership.keep_held(self._held)
        for run_id in list(self._held):
            if self._membership.held_recently(run_id):
                self._fetch_info(run_id)
            elif run_id not in self._pending_info:
                for key, payload in self._held.pop(run_id):
                    self._accept(key, payload)

    def _feed(self, run_id: str, block: SampleBlock) -> None:
        run = self.runs[run_id]
        if run.first_step is None:
            run.first_step = int(block.step[0])
            late = "late, " if run.first_step > 0 else ""
            logger.info("run %r: joined %sat step %d (%d modes)", run_id, late, run.first_step,
                        run.tracker.run.n_modes)
        try:
            records = run.tracker.add_block(block)
        except RUN_ERRORS as error:
            self._drop(run_id, f"taking its samples up to step {int(block.step[-1])}",
                       error)
            return
        run.last_step = int(block.step[-1])
        if self.on_samples is not None:
            self.on_samples(run_id, run.last_step, len(block))
        if self.view is not None:
            self.view.log_samples(run_id, block.step, block.time, block.q, block.force)
        self._emit(run_id, run, records)

    def _emit(self, run_id: str, run: _FollowedRun,
              records: list[EstimateRecord | PredictionRecord], *, final: bool = False) -> None:
        """Publish, draw and record ``records``; ``final``: they end the run (the last one's
        diagram is drawn whatever the view's rate limit)."""
        for record in records:
            if isinstance(record, PredictionRecord):
                n_modes = run.tracker.run.n_modes
                self._publish(run, "prediction", prediction_message(record, n_modes))
                self._draw_prediction(run_id, record, final=final)
                if record.converged and self.stop_when == "converged" and not run.stop_sent:
                    control = pb.Control(
                        action=pb.Control.STOP, reason=record.reason, step=record.step,
                        source=self.source,
                    )
                    self._publish(run, "control", control)
                    run.stop_sent = True
                    if self.view is not None:
                        self.view.log_stop(run_id, record.step, record.time, record.reason)
                    self._stops[run_id] = (encode(run.info), encode(control))
                    while len(self._stops) > MAX_KEPT_STOPS:
                        del self._stops[next(iter(self._stops))]
                    logger.info("run %r: stop sent at step %d: %s", run_id, record.step,
                                record.reason)
            else:
                self._publish(run, "estimate", estimate_message(record))
                if self.view is not None:
                    self.view.log_estimate(
                        run_id, record.step, record.time, record.frequency,
                        record.damping_ratio, identifiable=record.identifiable,
                    )
            if self.on_record is not None:
                self.on_record(run_id, record)

    def _draw_prediction(self, run_id: str, record: PredictionRecord, *, final: bool) -> None:
        """Log a prediction to the view, if any; a run's ``final`` one is drawn even when the
        view drew another less than its ``min_prediction_interval`` ago."""
        if self.view is None:
            return
        self.view.log_prediction(
            run_id, record.step, record.time,
            dynamic_pressure=record.dynamic_pressure, damping_ratio=record.damping_ratio,
            damping_band=(record.damping_ratio_low, record.damping_ratio_high),
            frequency_band=(record.frequency_low, record.frequency_high),
            frequency=record.frequency, flutter_dynamic_pressure=record.flutter_dynamic_pressure,
            flutter_interval=record.flutter_interval, flutter_frequency=record.flutter_frequency,
            identifiable=record.identifiable, converged=record.converged, reason=record.reason,
            flutter_mode=record.flutter_mode, force_draw=final,
        )

    def _publish(self, run: _FollowedRun, channel: str, message) -> None:
        import zenoh

        publisher = run.publishers.get(channel)
        if publisher is None:
            publisher = self.session.declare_publisher(
                run_key(run.info.run_id, channel),
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            run.publishers[channel] = publisher
        payload = encode(message)
        publisher.put(payload)
        if self.recorder is not None:
            self.recorder.write(run_key(run.info.run_id, channel), payload)


def _release(run) -> None:
    """Undeclare the publishers the service declared for ``run`` (its estimates, predictions
    and control), when it leaves or is dropped."""
    for publisher in run.publishers.values():
        publisher.undeclare()
