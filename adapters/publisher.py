"""Publish one run over zenoh: the shared shell of every run source (simulation, replay,
external solver adapters).

::

    with RunPublisher(info, wait_for_subscriber=5.0) as run:
        for sample in samples:
            if run.stop_requested:
                break
            run.publish(sample)

On entry it opens a session (or uses the one given), declares the liveliness token
``flutterscope/alive/run/<run_id>``, a queryable answering ``.../info`` for late joiners,
lossless publishers (RELIABLE, congestion control BLOCK) and a subscriber on the run's
``control`` key; it waits for a subscriber to match, then publishes the RunInfo. On exit it
undeclares everything in reverse order and closes the session it opened.

A run id names one live run: before declaring its token the publisher asks the network
(a liveliness query) whether that token exists already, and refuses to start when it does
(:class:`RunIdInUse`); two runs under one id would be mixed into one by every subscriber.
:func:`default_run_id` gives the ids no two processes share.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from flutterscope.validation import InputRejected
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import RejectedMessage, decode, encode, validate_control, validate_info
from flutterscope.wire.keys import alive_key, run_key, validate_run_id
from flutterscope.wire.session import (
    DEFAULT_PORT,
    SAMPLE_CACHE,
    declare_sample_publisher,
    open_session,
)

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)

# Timeout of the liveliness query for the run's own token [s]; a router answers it in well
# under a millisecond on loopback.
_ALIVE_QUERY_TIMEOUT = 2.0
#: How often a publishing run asks its control key for a stop decision [s]: a STOP put
#: while the run was cut off (a router outage) is lost, the service's answer is not, so a
#: run learns it within this long of reconnecting.
CONTROL_QUERY_INTERVAL = 0.5
#: The longest a closing run waits for its samples to be taken [s] (:meth:`RunPublisher.close`).
CLOSE_FLUSH_TIMEOUT = 10.0


#: What a publishing run does with a step while no subscriber matches its samples (a
#: router outage, no service or recorder yet): ``wait`` holds the step until one is back
#: (a simulation or a replay can pause), ``drop`` counts it as not delivered and goes on
#: (an external solver cannot wait).
ON_DISCONNECT = ("wait", "drop")
#: How early a paced sample may go out [s]: the samples due within this go out at once, so
#: that a fast pace sleeps once per this long, not once per sample. A sleep and its wake-up
#: cost ~50 us of CPU, more than half of what a paced publisher spent per sample at 1,000
#: steps/s (bench/HISTORY.md, "The online service": ``paced_publisher_cpu``).
PACE_SLACK = 0.005


def pace_wait(due: float, elapsed: float) -> float:
    """Seconds to wait before a sample that is due ``due`` [s] after the first goes out,
    ``elapsed`` [s] after the first: none while it is due within :data:`PACE_SLACK`, else
    until it is due, so that no sample goes out more than the slack early and a source that
    fell behind catches up without waiting (the simulation's ``--pace``, the replay's
    ``--speed``)."""
    ahead = due - elapsed
    return ahead if ahead > PACE_SLACK else 0.0


class RunIdInUse(InputRejected):
    """The liveliness token of the run id is already on the network: another run is live
    under that id."""


def refuse_a_live_run_id(session, run_id: str) -> None:
    """:class:`RunIdInUse` when the run's liveliness token is on the network (checked by
    every RunPublisher before it declares anything; call it first where a run's outputs,
    e.g. a recording, would be opened before the publisher). A client asks its router,
    which holds every token; a peer session answers from what it has learnt since it opened
    (a few ms on loopback), so two peers started together can both pass: the default ids
    (:func:`default_run_id`) do not rely on this check."""
    key = alive_key(run_id)
    replies = session.liveliness().get(key, timeout=_ALIVE_QUERY_TIMEOUT)
    if any(reply.ok is not None for reply in replies):
        raise RunIdInUse(
            f"run id {run_id!r} is already live on the network (its liveliness token {key} "
            "exists): another run is publishing under it; give this run another id "
            "(--run-id), or retry in a few seconds if that run has just ended"
        )


def utc_stamp() -> str:
    """The UTC time now to the second, e.g. ``20261214T084909Z`` (ISO 8601 basic format):
    the time in run ids and in recordings' ``{time}`` names; in this form its text order
    is its time order."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def default_run_id(prefix: str) -> str:
    """``<prefix>-<UTC time>-<6 hex digits>``, e.g. ``sim-20261214T084909Z-3fa9c1``.

    The time orders a listing of runs; the 24 random bits keep apart runs started in the
    same second by different processes (or hosts), which a time alone would give one id.

    Raises
    ------
    ValueError
        ``prefix`` would make an id that is not one key chunk
        (:func:`flutterscope.wire.keys.validate_run_id`).
    """
    return validate_run_id(f"{prefix}-{utc_stamp()}-{secrets.token_hex(3)}")


def describe_stop(control: pb.Control) -> str:
    """``STOP from 'flutterscope watch' at step 321: converged: ...``: who sent a Control
    STOP, at which step of the run and why, as every command that obeys one says it."""
    source = repr(control.source) if control.source else "an unnamed source"
    reason = control.reason or "no reason given"
    return f"STOP from {source} at step {control.step}: {reason}"


def describe_undelivered(n_undelivered: int, n_steps: int,
                         ranges: list[list[int]]) -> str:
    """``7018 of 20000 steps were not delivered (no subscriber from step 4677 to 11694)``:
    what a run that published ``n_steps`` says of the steps that reached nobody."""
    listed = ", ".join(f"from step {first} to {last}" if last > first else f"at step {first}"
                       for first, last in ranges[:5])
    more = f" and {len(ranges) - 5} more" if len(ranges) > 5 else ""
    return (f"{n_undelivered} of {n_steps} steps were not delivered (no subscriber "
            f"{listed}{more})")


class RunPublisher:
    """Context manager that publishes the messages of one run.

    Parameters
    ----------
    info : RunInfo
        Description of the run; validated, published on entry and served by the queryable.
    session : zenoh.Session or None
        An open session to use (not closed on exit). ``None``: open one from
        ``config_file`` or the loopback defaults (``role``, ``port``) and close it on exit.
    config_file, role, port
        See :func:`flutterscope.wire.session.open_session`.
    wait_for_subscriber : float
        How long to wait for a subscriber of the run's samples before the first put [s]
        (puts before a match reach nobody). After the timeout it publishes anyway, with a
        warning. 0 does not wait.
    on_disconnect : {'drop', 'wait'}
        When no subscriber matches the samples after the first put (:data:`ON_DISCONNECT`):
        ``drop`` puts the step anyway and counts it in ``undelivered``; ``wait`` holds it
        until a subscriber matches again (or a STOP comes, or ``interrupt`` is set: then it
        is not put). A run that no subscriber matched at its start (``matched`` False)
        does not wait: it counts.
    cache_samples : int
        The last samples the publisher keeps (default
        :data:`flutterscope.wire.session.SAMPLE_CACHE`): a subscriber cut off by an outage
        recovers those it missed from them once it is back (zenoh's advanced publisher and
        subscriber); only older ones are lost, and its miss listener counts them.

    Raises
    ------
    RunIdInUse
        On entry, when another run is live under ``info.run_id``.

    Attributes
    ----------
    control : Control or None
        The last valid Control message received on the run's ``control`` key.
    matched : bool
        Whether a subscriber matched before the first put.
    n_published : int
        Samples published so far.
    undelivered : list of [int, int]
        ``[first, last]`` step ranges put while no subscriber matched (zenoh's matching
        status): those steps reached nobody when put (a subscriber back later recovers the
        ones still in the cache). :func:`describe_undelivered` says it.
    interrupt : threading.Event
        Set it to end a ``wait`` for a subscriber (Ctrl-C).
    """

    def __init__(
        self,
        info: pb.RunInfo,
        *,
        session: zenoh.Session | None = None,
        config_file: str | Path | None = None,
        role: str = "auto",
        port: int = DEFAULT_PORT,
        wait_for_subscriber: float = 5.0,
        on_disconnect: str = "drop",
        cache_samples: int = SAMPLE_CACHE,
    ):
        try:
            self.info = validate_info(info)
        except RejectedMessage as rejection:
            raise ValueError(f"cannot publish this RunInfo: {rejection}") from None
        if not wait_for_subscriber >= 0:
            raise ValueError(f"wait_for_subscriber: expected a number >= 0 [s]; found "
                             f"{wait_for_subscriber!r}")
        if on_disconnect not in ON_DISCONNECT:
            raise ValueError(f"on_disconnect: expected one of {set(ON_DISCONNECT)}; found "
                             f"{on_disconnect!r}")
        if not (isinstance(cache_samples, int) and cache_samples >= 1):
            raise ValueError(f"cache_samples: expected an integer >= 1; found "
                             f"{cache_samples!r}")
        self.run_id = info.run_id
        self.control: pb.Control | None = None
        self.matched = False
        self.n_published = 0
        self.undelivered: list[list[int]] = []
        self.interrupt = threading.Event()
        self._on_disconnect = on_disconnect
        self._cache_samples = cache_samples
        self._matching = threading.Event()  # set while a subscriber matches the samples
        self._session = session
        self._owns_session = session is None
        self._session_options = (config_file, role, port)
        self._wait_for_subscriber = wait_for_subscriber
        self._info_bytes = encode(info)
        self._stop = threading.Event()
        self._last_control_query: float | None = None
        self._declared: list = []
        self._publishers: dict[str, zenoh.Publisher] = {}

    @property
    def stop_requested(self) -> bool:
        """True once a Control STOP arrived for this run."""
        return self._stop.is_set()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("RunPublisher is not open: use it in a `with` block")
        return self._session

    def __enter__(self) -> RunPublisher:
        import zenoh

        if self._owns_session:
            config_file, role, port = self._session_options
            self._session = open_session(config_file, role=role, port=port)
        try:
            self._declare(zenoh)
            self.matched = self._wait_for_match()
            self._publishers["info"].put(self._info_bytes)
        except BaseException:
            self.close()
            raise
        logger.info("run %r published (subscriber matched: %s)", self.run_id, self.matched)
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def publish(self, sample: pb.Sample) -> None:
        """Put one Sample on ``flutterscope/run/<run_id>/sample`` (blocks when congested)."""
        self.publish_encoded(sample.SerializeToString(), sample.step)

    @property
    def subscribed(self) -> bool:
        """Whether a subscriber matches the samples now, as this publisher counts it (zenoh's
        matching listener; what ``publish`` goes by, which a poll of the publisher's own
        matching status can be ahead of)."""
        return self._matching.is_set()

    @property
    def n_undelivered(self) -> int:
        """Steps put while no subscriber matched (see ``undelivered``)."""
        return sum(last - first + 1 for first, last in self.undelivered)

    def publish_encoded(self, data: bytes, step: int | None = None) -> None:
        """:meth:`publish` for a Sample already encoded (``codec.encode_samples``); ``step``
        (default: the number of samples published before it) names it in ``undelivered``."""
        if not self._matching.is_set() and self._on_disconnect == "wait" and self.matched:
            self._wait_for_subscriber_back()
            if not self._matching.is_set():
                return  # a STOP came, or an interrupt: the step is not put
        step = self.n_published if step is None else int(step)
        continues = bool(self.undelivered) and self.undelivered[-1][1] == step - 1
        if not self._matching.is_set():
            if continues:
                self.undelivered[-1][1] = step
            else:
                if self.matched:  # the subscribers it had went away (a router outage)
                    logger.warning("run %r: no subscriber of its samples from step %d: they "
                                   "reach nobody, counted as not delivered", self.run_id, step)
                self.undelivered.append([step, step])
        elif continues and self.matched:
            first, last = self.undelivered[-1]
            logger.warning("run %r: a subscriber is back at step %d (steps %d..%d reached "
                           "nobody)", self.run_id, step, first, last)
        self._publishers["sample"].put(data)
        self.n_published += 1
        now = time.monotonic()
        if self._last_control_query is None:  # the first query one interval after the first put
            self._last_control_query = now
        elif now - self._last_control_query >= CONTROL_QUERY_INTERVAL:
            self.ask_for_control()
            self._last_control_query = now

    def _wait_for_subscriber_back(self) -> None:
        """Hold the next step until a subscriber matches again, a STOP comes (asked for
        meanwhile: a STOP put during an outage is lost) or ``interrupt`` is set."""
        logger.warning("run %r: no subscriber of its samples at step %d: waiting for one",
                       self.run_id, self.n_published)
        while not (self._matching.wait(CONTROL_QUERY_INTERVAL) or self.interrupt.is_set()
                   or self._stop.is_set()):
            self.ask_for_control()
        if self._matching.is_set():
            logger.warning("run %r: a subscriber is back: going on at step %d", self.run_id,
                           self.n_published)

    def ask_for_control(self, *, wait: bool = False) -> None:
        """Ask the run's control key for a stop decision (the service answers with the STOP
        it sent, if any); a reply is taken as a Control put would be.

        Parameters
        ----------
        wait : bool
            False: return at once, the replies taken as they come (on zenoh's thread);
            :meth:`publish_encoded` asks so every ``CONTROL_QUERY_INTERVAL`` s. True: return
            once every queryable has answered (at most ``CLOSE_FLUSH_TIMEOUT`` s), the
            barrier of :meth:`close`: the answer travels behind the samples put (same link,
            same priority), so once the service's queryable has answered, they have
            reached it.
        """
        import zenoh

        def on_reply(reply) -> None:
            if reply.ok is not None:
                self._on_control(reply.ok)

        key = run_key(self.run_id, "control")
        if wait:
            # The replies read on this thread, which the iteration ends with the query: a
            # callback would run on a thread of zenoh's (daemon when the caller is one) still
            # alive as the session closes, or the process exits (docs/architecture.md).
            for reply in self.session.get(key, timeout=CLOSE_FLUSH_TIMEOUT):
                on_reply(reply)
            return
        self.session.get(key, zenoh.handlers.Callback(on_reply), timeout=_ALIVE_QUERY_TIMEOUT)

    def close(self) -> None:
        """Let the samples put be taken (:meth:`ask_for_control` waiting for the answer: a
        session that closes while its last batches still wait for a subscriber that falls
        behind loses them, zenoh giving a closing session's queue one keep-alive interval a
        batch), undeclare in reverse order, close the session if this object opened it."""
        if self._session is not None and self.n_published and self._matching.is_set():
            self.ask_for_control(wait=True)
        while self._declared:
            entity = self._declared.pop()
            try:
                entity.undeclare()
            except Exception as error:  # one failing undeclare must not keep the rest open
                logger.warning("undeclare failed on run %r: %s", self.run_id, error)
        self._publishers.clear()
        if self._owns_session and self._session is not None:
            self._session.close()
            self._session = None

    def _declare(self, zenoh) -> None:
        # before anything of the run: its queryable would answer for the other run's info
        refuse_a_live_run_id(self.session, self.run_id)
        session = self.session
        self._publishers["info"] = session.declare_publisher(
            run_key(self.run_id, "info"),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        # The samples through an advanced publisher (a cache subscribers recover an outage's
        # samples from); it has no matching status, so a plain publisher on the same key that
        # never puts tells whether a subscriber matches.
        self._publishers["sample"] = declare_sample_publisher(
            session, run_key(self.run_id, "sample"), self._cache_samples)
        matching = session.declare_publisher(run_key(self.run_id, "sample"))
        self._declared += [self._publishers["info"], self._publishers["sample"], matching]
        self._declared.append(matching.declare_matching_listener(self._on_matching))
        if matching.matching_status.matching:
            self._matching.set()
        self._declared.append(
            session.declare_queryable(run_key(self.run_id, "info"), self._answer_info)
        )
        self._declared.append(
            session.declare_subscriber(run_key(self.run_id, "control"), self._on_control)
        )
        self._declared.append(session.liveliness().declare_token(alive_key(self.run_id)))

    def _wait_for_match(self) -> bool:
        # The matching listener's word, not a poll of zenoh's matching status: that can say
        # True long before the listener does (seen: 912 steps counted as not delivered,
        # under load, by a run that had waited for the poll), and the listener is what
        # publish() counts by.
        if self._matching.wait(self._wait_for_subscriber):
            return True
        if self._wait_for_subscriber > 0:
            logger.warning("run %r: no subscriber after %.1f s; publishing anyway",
                           self.run_id, self._wait_for_subscriber)
        return False

    def _on_matching(self, status) -> None:
        if status.matching:
            self._matching.set()
        else:
            self._matching.clear()

    def _answer_info(self, query) -> None:
        query.reply(run_key(self.run_id, "info"), self._info_bytes)

    def _on_control(self, zenoh_sample) -> None:
        try:
            control = validate_control(decode("control", zenoh_sample.payload.to_bytes()))
        except RejectedMessage as rejection:
            logger.warning("run %r: ignored a control message: %s", self.run_id, rejection)
            return
        if control == self.control:
            return  # the same decision again (its put and the answer to a query): said once
        self.control = control
        if control.action == pb.Control.STOP:
            # who and why, whoever obeys it (anyone who may put on the control key can send one)
            logger.warning("run %r: %s", self.run_id, describe_stop(control))
            self._stop.set()
        else:
            logger.warning("run %r: CONTINUE from %s", self.run_id,
                           repr(control.source) if control.source else "an unnamed source")
            self._stop.clear()
