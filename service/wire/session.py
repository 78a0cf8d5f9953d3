"""zenoh session configuration: loopback-only, lossless defaults, or the user's own file.

The default topology needs no separate ``zenohd``: the first flutterscope process on a
machine opens its session in ``router`` mode listening on ``tcp/127.0.0.1:7447`` and every
later one connects to it as a ``client`` (``role="auto"``). Nothing scouts (no UDP
multicast, no gossip) and nothing listens on another interface (the default
``zenoh.Config()`` does both). ``--zenoh-config FILE`` (JSON5) replaces all of this for a
real deployment (remote routers, TLS, access control).

Lossless delivery on top of that needs, besides this config, BLOCK congestion control and
RELIABLE publishers (:mod:`flutterscope.adapters.publisher`), a FIFO handler on subscribers
and waiting for a match before the first put.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING

from flutterscope.wire.keys import parse_run_key

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)

DEFAULT_PORT = 7447
ROLES = ("auto", "router", "client", "peer")
# A consumer stalled longer than this (zenoh's default: 5 s) closes the link and loses data
# silently; -1 panics in zenoh 1.10.2, so a large finite value [microseconds]: 10 minutes.
WAIT_BEFORE_CLOSE_US = 600_000_000
# How long a client keeps trying to reach the router at open [ms].
CONNECT_TIMEOUT_MS = 10_000
# A client whose router went away tries again after 250 ms, then every 500 ms (zenoh's
# defaults, 1 s doubling to 4 s, left a 3.1 s router outage a 7.0 s gap in the data; these,
# 3.3 s).
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 500, "period_increase_factor": 2}


def loopback_config(role: str, port: int = DEFAULT_PORT) -> zenoh.Config:
    """zenoh config for one role on ``tcp/127.0.0.1:port``, no scouting, lossless queues.

    Parameters
    ----------
    role : {'router', 'client', 'peer'}
        ``router`` listens on the port; ``client`` and ``peer`` connect to it (a peer also
        listens on an ephemeral loopback port, so a router can reach it back).
    port : int
        TCP port of the router on 127.0.0.1.
    """
    import zenoh

    endpoint = f"tcp/127.0.0.1:{validate_port(port)}"
    settings: dict = {
        "mode": role,
        "scouting": {"delay": 0, "multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tx": {
                    "queue": {
                        "congestion_control": {"block": {"wait_before_close": WAIT_BEFORE_CLOSE_US}}
                    }
                }
            }
        },
    }
    if role == "router":
        settings["listen"] = {"endpoints": [endpoint]}
        settings["connect"] = {"endpoints": []}
    elif role == "client":
        settings["listen"] = {"endpoints": []}
        settings["connect"] = {"endpoints": [endpoint], "timeout_ms": CONNECT_TIMEOUT_MS,
                               "retry": CONNECT_RETRY}
    elif role == "peer":
        settings["listen"] = {"endpoints": ["tcp/127.0.0.1:0"]}
        settings["connect"] = {"endpoints": [endpoint], "timeout_ms": CONNECT_TIMEOUT_MS,
                               "retry": CONNECT_RETRY}
    else:
        raise ValueError(f"role: expected one of {{'router', 'client', 'peer'}}; found {role!r}")
    return zenoh.Config.from_json5(json.dumps(settings))


def open_session(
    config_file: str | Path | None = None, *, role: str = "auto", port: int = DEFAULT_PORT
) -> zenoh.Session:
    """Open a zenoh session; the caller closes it (``with open_session(...) as session``).

    Parameters
    ----------
    config_file : path or None
        A zenoh JSON5 config file. When given it is used as is and ``role``/``port`` are
        ignored.
    role : {'auto', 'router', 'client', 'peer'}
        ``auto``: become the router on ``port`` when nobody holds it, else a client of the
        router that does.
    port : int
        Router port on 127.0.0.1.
    """
    import zenoh

    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise FileNotFoundError(f"zenoh config file {str(path)!r} does not exist")
        logger.info("zenoh session from %s", path)
        return zenoh.open(zenoh.Config.from_file(str(path)))
    if role not in ROLES:
        raise ValueError(f"role: expected one of {set(ROLES)}; found {role!r}")
    if role != "auto":
        logger.info("zenoh %s session on tcp/127.0.0.1:%d", role, port)
        return zenoh.open(loopback_config(role, port))
    try:
        session = zenoh.open(loopback_config("router", port))
    except zenoh.ZError as error:
        # The port is taken, most likely by another flutterscope router: join it.
        logger.info("port %d busy (%s): joining as a client", port, error)
        return zenoh.open(loopback_config("client", port))
    logger.info("zenoh router on tcp/127.0.0.1:%d", port)
    return session


def validate_port(port: int) -> int:
    if isinstance(port, bool) or not isinstance(port, int) or not 0 < port < 65536:
        raise ValueError(f"port: expected an integer in 1..65535; found {port!r}")
    return port


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and benchmarks)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


# ---------------------------------------------------------------- samples that survive outages
#
# A run's samples go through zenoh's advanced publisher and subscriber (zenoh.ext, 1.10):
# the publisher numbers its samples and keeps the last ``cache_samples`` of them; a
# subscriber that sees a number skipped (after a router outage, or a heartbeat naming a later
# one than it has) asks the publisher's cache for the missing ones and delivers them in
# order before the rest. Those the cache no longer holds are reported to its miss listener:
# only those are lost. A plain subscriber still gets every sample as put (same key, same
# bytes): the numbering travels in zenoh's source info, not in the payload.
#
# A subscriber that joins a run late starts at the run's latest sample, asked of the caches
# of the runs live when it subscribes: a subscriber that has no number yet of a publisher
# takes the first heartbeat it gets as samples missed since the run's start, so whether it
# got the whole cache or none of it depended on which came first, that heartbeat or the
# run's next sample (a paused run: always the heartbeat; a service joining a running one on
# a loaded machine: sometimes). Only then, not also whenever a publisher's token comes back
# (zenoh's ``detect_late_publishers``): after an outage, that query's one sample could be
# flushed before the outage's samples were asked for, and they would count as missed
# (zenoh-ext 1.10 flushes at the end of any query, a gap or not).

#: Samples a run's publisher keeps for recovery: 10 s at 1,000 steps/s (about 2 MB for a
#: sample of 200 bytes). An outage whose steps exceed it loses the older ones, counted.
SAMPLE_CACHE = 10_000
#: The publisher's heartbeat period [s]: how soon a subscriber learns of samples it missed
#: when no later one comes (the last steps before a router's death).
HEARTBEAT_PERIOD = 0.5
#: Samples of a run's cache a subscriber that joins the run late starts with: the latest,
#: whose number says where it starts (see above).
LATE_JOIN_HISTORY = 1


def declare_sample_publisher(session: zenoh.Session, key: str, cache_samples: int = SAMPLE_CACHE):
    """The advanced publisher of a run's samples on ``key``: BLOCK, RELIABLE, a cache of
    ``cache_samples`` samples, miss detection with a heartbeat and publisher detection (its
    token names the run's key, so subscribers say which run missed what)."""
    import zenoh
    from zenoh import ext

    if not (isinstance(cache_samples, int) and cache_samples >= 1):
        raise ValueError(f"cache_samples: expected an integer >= 1; found {cache_samples!r}")
    return ext.declare_advanced_publisher(
        session, key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        cache=ext.CacheConfig(cache_samples, replies_config=ext.RepliesConfig(
            congestion_control=zenoh.CongestionControl.BLOCK)),
        sample_miss_detection=ext.MissDetectionConfig(heartbeat=HEARTBEAT_PERIOD,
                                                      sporadic_heartbeat=None),
        publisher_detection=True,
    )


class SampleMisses:
    """Samples a subscriber's recovery could not get back (its publisher's cache no longer
    held them), per run: logged as they are found and counted in ``counts``.

    Attributes
    ----------
    counts : dict of str to int
        Samples missed per run id (a run whose publisher was not detected yet: ``"?"``).
    """

    def __init__(self, who: str):
        self.who = who
        self.counts: dict[str, int] = {}
        self._runs: dict[tuple[str, int], str] = {}  # (zid, eid) of a publisher -> run id

    def on_publisher(self, token) -> None:
        # the token: <run's sample key>/@adv/pub/<zid>/<eid>/...
        key = str(token.key_expr)
        head, _, tail = key.partition("/@adv/pub/")
        parts = tail.split("/")
        try:
            run_id, _ = parse_run_key(head)
        except ValueError:
            return  # not a run's sample publisher
        if len(parts) >= 2 and parts[1].isdigit():
            self._runs[(parts[0], int(parts[1]))] = run_id

    def on_miss(self, miss) -> None:
        run_id = self._runs.get((str(miss.source.zid), miss.source.eid), "?")
        self.counts[run_id] = self.counts.get(run_id, 0) + miss.nb
        logger.warning("%s: run %r: %d sample(s) lost: no longer in the run's cache "
                       "(%d missed in all)", self.who, run_id, miss.nb, self.counts[run_id])


def declare_sample_subscriber(session: zenoh.Session, key: str, handler, misses: SampleMisses):
    """An advanced subscriber on ``key`` (a run's samples, or wider: other publishers' messages
    come through as to a plain subscriber) that recovers missed samples from their
    publisher's cache (:func:`declare_sample_publisher`) and tells ``misses`` of those it
    could not, a run live when it subscribes from its latest sample (:data:`LATE_JOIN_HISTORY`);
    the entities to undeclare, the subscriber first (it has ``try_recv``)."""
    from zenoh import ext

    subscriber = ext.declare_advanced_subscriber(
        session, key, handler, recovery=ext.RecoveryConfig(periodic_queries=None, heartbeat=True),
        history=ext.HistoryConfig(detect_late_publishers=False, max_samples=LATE_JOIN_HISTORY))
    publishers = subscriber.detect_publishers(misses.on_publisher, history=True)
    return [subscriber, subscriber.sample_miss_listener(misses.on_miss), publishers]


#: Depth of zenoh's own FIFO under a :class:`SampleIntake`. A sample zenoh holds pins the
#: receive buffer of the batch it came in (zero-copy decoding): measured here 0.4 kB a
#: sample when batches are full and 8 kB when each holds one sample, so 65,536 of them
#: held 27-520 MB. The intake's thread empties it, so it only bridges that thread's waits
#: for the interpreter (up to its 5 ms switch interval) and its longest sleep (5 ms).
INTAKE_FIFO = 4096
#: Messages a :class:`SampleIntake` holds copied out of zenoh (bytes, about 0.2 kB each)
#: before it stops taking and its publishers wait. Its depth is what a burst lands in: a
#: publisher that closes right after its last put loses what is still on the way (8 runs of
#: 7,500 samples published at once lost most of a run's samples with 4,096 here).
INTAKE_CAPACITY = 65536
# How long the intake's thread waits for room before it looks again [s] (it is woken when
# messages are taken; this only bounds a missed wake-up).
ROOM_WAIT = 0.05
# The intake's thread sleeps this long when zenoh's FIFO is empty, doubling while it stays
# so up to the longest [s]: at most 5 ms late to a message (about what waiting for the
# interpreter costs anyway), and an idle service wakes 200 times a second, not 5,000. While
# the consumer is busy (it took nothing since the last wait and what was copied is still
# queued), the longest at once, unless zenoh's FIFO filled to half its depth meanwhile:
# each wake-up takes the interpreter from the consumer, and with 8 runs at 1,000 steps/s
# waking every 0.2 ms made the trackers' own work 1.3-1.4x as costly (cache and switches).
IDLE_WAIT_MIN = 0.0002
IDLE_WAIT_MAX = 0.005


class SampleIntake:
    """The messages of :func:`declare_sample_subscriber` on ``key``, copied out of zenoh as
    they arrive by a thread of its own into a queue of at most ``capacity`` ``(key,
    payload)`` pairs; a full queue stops the copying, zenoh's FIFO fills and the publishers
    wait (lossless).

    zenoh's FIFO alone would hold the same messages as zenoh samples, each pinning the
    receive buffer of its batch (:data:`INTAKE_FIFO`): memory that depended on how the
    publishers' puts fell into batches, up to hundreds of MB. Copied out, a message costs
    its bytes.

    The one subscription to runs' samples of the service and the recorder. Use as ``with
    SampleIntake(...) as intake: ... intake.take(n) ...``; :meth:`close` undeclares the
    subscription and returns what was received and not taken.

    ``dry_polls`` counts the thread's polls that found zenoh's FIFO empty: once it has
    moved since a moment, every message zenoh delivered before that moment is in the
    queue (a thread starved by a loaded machine may not have copied them yet).

    Parameters
    ----------
    session : zenoh.Session
    key : str
        Key expression of the subscription (see :func:`declare_sample_subscriber`).
    misses : SampleMisses
        Told of the samples recovery could not get back.
    capacity : int
        Messages queued at most (:data:`INTAKE_CAPACITY`).
    fifo : int
        Depth of zenoh's FIFO behind the queue (:data:`INTAKE_FIFO`).
    """

    def __init__(self, session: zenoh.Session, key: str, misses: SampleMisses, *,
                 capacity: int = INTAKE_CAPACITY, fifo: int = INTAKE_FIFO):
        import zenoh

        for name, value in (("capacity", capacity), ("fifo", fifo)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1; found {value!r}")
        self.capacity = capacity
        self.fifo = fifo
        self._queue: deque[tuple[str, bytes]] = deque()
        self._room = threading.Condition()
        self._takes = 0  # takes that got messages (the copying thread watches the consumer)
        self.dry_polls = 0
        self._closing = False
        self._entities = declare_sample_subscriber(
            session, key, zenoh.handlers.FifoChannel(fifo), misses)
        self._thread = threading.Thread(target=self._copy, name="flutterscope sample intake",
                                        daemon=True)
        self._thread.start()

    def __len__(self) -> int:
        """Messages queued now."""
        return len(self._queue)

    def take(self, limit: int) -> list[tuple[str, bytes]]:
        """Up to ``limit`` queued messages ``(key, payload)``, oldest first (fewer when fewer
        are queued)."""
        queued = self._queue
        taken = [queued.popleft() for _ in range(min(limit, len(queued)))]
        if taken:
            self._takes += 1
            with self._room:
                self._room.notify()
        return taken

    def _copy(self) -> None:
        """The thread: copy every message out of zenoh's FIFO, waiting while the queue is
        full, until :meth:`close`. It polls (``try_recv``, sleeping longer the longer
        nothing comes, up to ``IDLE_WAIT_MAX``; that long at once while the consumer is
        busy: it took nothing since the last wait and what was copied is still queued,
        unless zenoh's FIFO filled to half its depth meanwhile): a thread blocked in
        ``recv`` keeps the subscriber borrowed, and undeclaring it from another thread then
        fails."""
        subscriber = self._entities[0]
        queued = self._queue
        keys: dict[str, str] = {}  # one str per key, not one per message
        idle = IDLE_WAIT_MIN
        copied, takes = 0, 0  # since the FIFO last ran dry
        while not self._closing:
            message = subscriber.try_recv()
            if message is None:
                self.dry_polls += 1
                consumer_busy = queued and takes == self._takes and copied < self.fifo // 2
                time.sleep(IDLE_WAIT_MAX if consumer_busy else idle)
                idle = min(2 * idle, IDLE_WAIT_MAX)
                copied, takes = 0, self._takes
                continue
            idle = IDLE_WAIT_MIN
            copied += 1
            while len(queued) >= self.capacity and not self._closing:
                with self._room:
                    self._room.wait(ROOM_WAIT)
            key = str(message.key_expr)
            if len(keys) > 4096:  # runs come and go: the cache must not grow with them
                keys.clear()
            queued.append((keys.setdefault(key, key), message.payload.to_bytes()))

    def __enter__(self) -> SampleIntake:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> list[tuple[str, bytes]]:
        """End the thread, undeclare the subscription (the samples still coming meanwhile
        are discarded) and return the messages received and not taken: those queued, then
        up to ``fifo`` left in zenoh's FIFO (bounded: publishers still putting could keep it
        from ever running dry); none on a second call."""
        if self._closing:
            return []
        self._closing = True
        with self._room:
            self._room.notify()
        self._thread.join()
        rest = list(self._queue)
        self._queue.clear()
        subscriber = self._entities[0]
        for _ in range(self.fifo):
            message = subscriber.try_recv()
            if message is None:
                break
            rest.append((str(message.key_expr), message.payload.to_bytes()))
        undeclare_sample_subscription(self._entities)
        return rest


def undeclare_sample_subscription(entities: list) -> None:
    """Undeclare what :func:`declare_sample_subscriber` returned, taking (and discarding)
    the samples still coming meanwhile: an advanced subscriber's undeclares (its miss
    listener's too) wait for a delivery blocked on its full FIFO handler, a deadlock if
    nobody takes from it."""
    import zenoh

    subscriber = entities[0]
    done = threading.Event()

    def drain() -> None:
        while not done.wait(0.01):
            try:
                while subscriber.try_recv() is not None:
                    pass
            except RuntimeError:
                # "Already mutably borrowed": the subscriber's own undeclare (the last) is
                # under way on the other thread; look again until it has returned (seen
                # as an exception left unhandled in this thread, under load)
                continue
            except zenoh.ZError:  # the subscriber itself is undeclared (the last): done
                return

    drainer = threading.Thread(target=drain, daemon=True)
    drainer.start()
    try:
        for entity in reversed(entities):
            entity.undeclare()
    finally:
        done.set()
        drainer.join()
