"""MCAP recordings of runs: protobuf with the schema embedded, flushed on a schedule, and
a tolerant reader that returns every flushed message of a truncated file.

Topics are the zenoh keys (``flutterscope/run/<run_id>/<channel>``); each channel's schema is
the ``FileDescriptorSet`` of its message type, so Foxglove and rerun decode the fields.
``log_time`` is when the message happened: the reception time for the recorder, the
simulated time (offset by the start of the run) for a simulation that writes directly.
Replay paces by it. The online service writes its identification settings first, on
:data:`SETTINGS_TOPIC` (a ``TrackerSettings``); :func:`read_settings` finds them anywhere in
the file and :func:`read_recording`, which yields the run messages, passes over them.

A writer killed mid-run leaves a file the normal MCAP reader rejects. Each flush closes the
chunk in progress and hands it to the operating system, so :func:`read_recording`
(``NonSeekingReader``, linear) recovers every message up to the last flush: a kill loses at
most ``flush_messages`` messages or ``flush_seconds`` of them. A whole record that is damaged
(a chunk that fails its CRC or does not decompress) is no such tail: the readers raise
:class:`CorruptRecording` instead of stopping there.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import NamedTuple

from flutterscope.files.mcap_writer import COMPRESSIONS, BlockWriter
from flutterscope.online.analysis import (
    AnalysisResult,
    analyze_messages,
    recorded_runs,
    recorded_sample_counts,
)
from flutterscope.online.settings import TrackerSettings
from flutterscope.validation import InputRejected
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import RejectedMessage, decode
from flutterscope.wire.convert import is_reference_divergence, per_mode
from flutterscope.wire.keys import MESSAGE_TYPES, parse_run_key, run_key
from google.protobuf.message import DecodeError, Message
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel
from mcap.records import Message as McapMessage
from mcap.stream_reader import CRCValidationError
from mcap.summary import Summary
from mcap.writer import MCAP0_MAGIC
from mcap_protobuf.schema import build_file_descriptor_set
from zstandard import ZstdError

logger = logging.getLogger(__name__)

FLUSH_MESSAGES = 1000
FLUSH_SECONDS = 1.0
#: zstd level of the chunks. A run's messages are mostly doubles, which barely compress:
#: level 1 makes chunks as small as the mcap package's level 3 (9% smaller than none for
#: 10-mode samples, ``bench/bench_sim.py``) at a third of its cost.
ZSTD_LEVEL = 1
#: MCAP topic of the service's TrackerSettings; not a zenoh key (nothing publishes it).
SETTINGS_TOPIC = "flutterscope/service/settings"
# What the MCAP reader raises at a record that is whole but damaged: a chunk whose data
# fail its CRC or do not decompress. lz4.frame has no exception of its own: its C code
# raises a bare RuntimeError that names the LZ4F_ call ("LZ4F_getFrameInfo failed with
# code: ERROR_frameType_unknown", "Frame incomplete. LZ4F_decompress returned: 3"), so only
# such a RuntimeError is the damage (_is_damage) and any other, a reader's bug, stays a
# traceback. A crashed writer's incomplete last record ends the file before it can be
# checked, so these are never its tail; they are caught before TRUNCATED, which holds
# ValueError (the CRC's base).
CORRUPT = (CRCValidationError, ZstdError, RuntimeError)
_LZ4_ERROR_MARK = "LZ4F_"
# What the MCAP reader raises at the incomplete tail of a crashed writer's file.
TRUNCATED = (McapError, EOFError, ValueError, OSError, struct.error)


class CorruptRecording(InputRejected):
    """A recording with a damaged record inside it (a disk or copy error, not a crashed
    writer): refused, never read as if it ended there."""


@dataclass(frozen=True)
class RecordedMessage:
    """One message read back from a recording.

    Attributes
    ----------
    run_id, channel : str
        From the topic ``flutterscope/run/<run_id>/<channel>``.
    log_time : int
        [ns] since the Unix epoch.
    message : protobuf Message
        RunInfo, Sample, Estimate, Prediction or Control.
    data : bytes
        The encoded message as recorded.
    """

    run_id: str
    channel: str
    log_time: int
    message: Message
    data: bytes

    @property
    def topic(self) -> str:
        return run_key(self.run_id, self.channel)


def check_flush_schedule(flush_messages: int, flush_seconds: float, *,
                         names: tuple[str, str] = ("flush_messages", "flush_seconds"),
                         ) -> tuple[int, float]:
    """``(flush_messages, flush_seconds)`` of a :class:`RecordingWriter` when valid: an
    integer >= 1 [messages] and a finite number > 0 [s]; ValueError naming ``names``
    (the command line passes its option names) otherwise."""
    from flutterscope.validation import validate_count, validate_number

    return (validate_count(flush_messages, names[0]),
            validate_number(flush_seconds, names[1], "[s]"))


class RecordingWriter:
    """Write run messages to an MCAP file, flushing every ``flush_messages`` or ``flush_seconds``.

    Use as a context manager; :meth:`close` finishes the file (summary and index).

    Parameters
    ----------
    path : path
        Output file (overwritten).
    flush_messages : int
        Close the chunk after this many messages.
    flush_seconds : float
        ... or when the oldest unflushed message is this old [s] (checked on every write,
        by the clock reading the write takes for the record's time anyway, and by
        :meth:`flush_if_due`, which an idle caller calls periodically).
    compression : {'zstd', 'lz4', 'none'}
        Of each chunk (zstd at ``ZSTD_LEVEL``); the mcap and rerun readers read all three.
    clock : callable () -> int
        The wall clock [ns since the epoch] (default ``time.time_ns``): the records'
        ``publish_time``, the ``log_time`` of a write that gives none, and the ages of the
        flush schedule.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        flush_messages: int = FLUSH_MESSAGES,
        flush_seconds: float = FLUSH_SECONDS,
        compression: str = "zstd",
        clock: Callable[[], int] = time.time_ns,
    ):
        if compression not in COMPRESSIONS:  # before the file is opened (overwritten)
            raise ValueError(f"compression: expected one of {', '.join(COMPRESSIONS)}; found "
                             f"{compression!r}")
        self.flush_messages, self.flush_seconds = check_flush_schedule(flush_messages,
                                                                       flush_seconds)
        self.path = Path(path)
        self.n_messages = 0
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        # chunk_size larger than any flush interval: the schedule, not the size, closes chunks
        self._writer = BlockWriter(self._file, chunk_size=64 * 2**20, compression=compression,
                                   zstd_level=ZSTD_LEVEL)
        self._writer.start(profile="", library="flutterscope")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._clock = clock
        self._flush_ns = round(self.flush_seconds * 1e9)
        self._unflushed = 0
        self._oldest_unflushed = 0  # clock() of the first unflushed write
        self._closed = False

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def write(self, topic: str, data: bytes, log_time: int | None = None) -> None:
        """Append one encoded message on ``topic`` (a run key).

        Parameters
        ----------
        topic : str
            ``flutterscope/run/<run_id>/<channel>``.
        data : bytes
            The protobuf encoding of the channel's message type.
        log_time : int, optional
            [ns] since the epoch; now when omitted.
        """
        now = self._clock()
        channel_id = self._channel_id(topic)
        self._note_unflushed(now)
        self._writer.add_message(channel_id, now if log_time is None else int(log_time), data,
                                 now, self.n_messages)
        self._count_written(1)
        self._flush_if_due(now)

    def write_many(self, topic: str, datas: list[bytes], log_times: list[int]) -> None:
        """:meth:`write` for a block of encoded messages on one topic (a simulation chunk).

        The flush schedule holds as for single writes: the block is split at every
        ``flush_messages`` boundary.
        """
        if len(datas) != len(log_times):
            raise ValueError(
                f"log_times: expected one per message ({len(datas)}); found "
                f"{len(log_times)}"
            )
        channel_id = self._channel_id(topic)
        now = self._clock()
        start = 0
        while start < len(datas):
            self._note_unflushed(now)
            stop = min(len(datas), start + self.flush_messages - self._unflushed)
            self._writer.add_messages(channel_id, datas[start:stop], log_times[start:stop],
                                      now, self.n_messages)
            self._count_written(stop - start)
            start = stop
        self._flush_if_due(now)

    def write_message(self, topic: str, message: Message, log_time: int | None = None) -> None:
        """:meth:`write` for a protobuf message object."""
        self.write(topic, message.SerializeToString(), log_time)

    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record ``name`` (e.g. ``flutterscope/undelivered``): what a
        writer says of the whole recording; :func:`read_metadata` reads it back."""
        self._writer.add_metadata(name, {key: str(value) for key, value in data.items()})

    def write_settings(self, settings: pb.TrackerSettings) -> None:
        """Record the service's identification settings (once; the service writes them before
        any run message, :func:`read_settings` finds them anywhere)."""
        if SETTINGS_TOPIC in self._channels:
            raise ValueError(f"{self.path} already holds the service's settings")
        self._channels[SETTINGS_TOPIC] = self._register_channel(SETTINGS_TOPIC,
                                                                pb.TrackerSettings)
        self.write(SETTINGS_TOPIC, settings.SerializeToString())

    def flush_if_due(self) -> None:
        """Flush when the oldest unflushed message is older than ``flush_seconds``."""
        self._flush_if_due(self._clock())

    def _flush_if_due(self, now: int) -> None:
        """:meth:`flush_if_due` at ``now`` (``clock()``); also when the clock went
        back past the oldest unflushed write (set back: its age is unknown)."""
        if self._unflushed and not 0 <= now - self._oldest_unflushed < self._flush_ns:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the operating system."""
        if self._unflushed:
            self._writer.flush()
            self._unflushed = 0

    def close(self) -> None:
        """Finish the file: last chunk, summary, index."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()

    def _channel_id(self, topic: str) -> int:
        channel_id = self._channels.get(topic)
        return self._register(topic) if channel_id is None else channel_id

    def _note_unflushed(self, now: int) -> None:
        """Before a write at ``now`` (``clock()``): the time of the oldest unflushed
        message, if it is the first."""
        if self._unflushed == 0:
            self._oldest_unflushed = now

    def _count_written(self, n_written: int) -> None:
        """After a write: count the messages, and flush every ``flush_messages``."""
        self.n_messages += n_written
        self._unflushed += n_written
        if self._unflushed >= self.flush_messages:
            self.flush()

    def _register(self, topic: str) -> int:
        _, channel = parse_run_key(topic)
        channel_id = self._register_channel(topic, MESSAGE_TYPES[channel])
        self._channels[topic] = channel_id
        return channel_id

    def _register_channel(self, topic: str, message_type) -> int:
        name = message_type.DESCRIPTOR.full_name
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name,
                encoding="protobuf",
                data=build_file_descriptor_set(message_type).SerializeToString(),
            )
        return self._writer.register_channel(
            topic=topic, message_encoding="protobuf", schema_id=self._schemas[name]
        )


def read_recording(path: str | Path) -> Iterator[RecordedMessage]:
    """Every message of a recording in file order, also from a truncated (crashed) file.

    Reading stops quietly at the first incomplete record, so a file whose writer was killed
    yields everything up to its last flush. Messages on topics that are not run keys, or
    that do not decode as their channel's type, are skipped with a warning.

    Raises
    ------
    ValueError
        ``path`` is not an MCAP file (it lacks the magic at its start).
    CorruptRecording
        A whole record inside it is damaged (a chunk fails its CRC or does not decompress).
    """
    with open(path, "rb") as stream:
        for channel_record, record in _linear_records(stream, path):
            if channel_record.topic == SETTINGS_TOPIC:
                continue
            try:
                run_id, channel = parse_run_key(channel_record.topic)
                message = decode(channel, record.data)
            except (ValueError, RejectedMessage) as error:
                logger.warning("%s: skipped a message on %r: %s", path, channel_record.topic,
                               error)
                continue
            yield RecordedMessage(run_id, channel, record.log_time, message, record.data)


def read_settings(path: str | Path) -> pb.TrackerSettings | None:
    """The service's settings recorded in ``path``, or None when it holds none.

    Found wherever they are in the file (``watch --record`` writes them first, another
    writer need not). A complete file's summary says whether it has them and which chunk
    holds them, so only that chunk is read; a truncated (crashed) file has no summary and is
    read linearly up to its last flush.
    """
    with open(path, "rb") as stream:
        reader, summary = _seeking_summary(stream)
        if summary is None:
            stream.seek(0)
            records = _linear_records(stream, path, topics=[SETTINGS_TOPIC])
        elif any(channel.topic == SETTINGS_TOPIC for channel in summary.channels.values()):
            records = ((channel, record) for _, channel, record in
                       reader.iter_messages(topics=[SETTINGS_TOPIC], log_time_order=False))
        else:
            return None
        try:
            _, record = next(records, (None, None))
        except CORRUPT as error:
            if not _is_damage(error):
                raise
            raise _corrupt(path, stream, error) from None
    if record is None:
        return None
    try:
        return pb.TrackerSettings.FromString(record.data)
    except DecodeError as error:
        raise ValueError(f"{path}: the recorded service settings do not decode as "
                         f"TrackerSettings ({error})") from None


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The MCAP metadata records of ``path`` by name (:meth:`RecordingWriter.write_metadata`):
    a complete file's through its summary's index, a truncated one's read linearly up to
    the first incomplete record."""
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    found: dict[str, dict[str, str]] = {}
    with open(path, "rb") as stream:
        if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            return found
        reader, summary = _seeking_summary(stream)
        stream.seek(0)
        records = (reader.iter_metadata() if summary is not None
                   else StreamReader(stream, validate_crcs=True).records)
        try:
            for record in records:
                if isinstance(record, Metadata):
                    found[record.name] = dict(record.metadata)
        except TRUNCATED:
            pass
    return found


def _seeking_summary(stream) -> tuple[SeekingReader | None, Summary | None]:
    """A seeking reader of the open recording ``stream`` (from its start) and its summary;
    the summary None when the file has none (no footer: its writer was killed, or is still
    writing), the reader too when the file does not even begin as an MCAP file."""
    stream.seek(0)
    try:
        reader = SeekingReader(stream, validate_crcs=True)  # reads the magic
    except TRUNCATED:
        return None, None
    try:
        return reader, reader.get_summary()
    except TRUNCATED:  # no footer, or a footer that points at nothing
        return reader, None


@dataclass(frozen=True)
class RecordingState:
    """Whether a recording was finished, and what a reader recovers of it (``info``).

    Attributes
    ----------
    complete : bool
        The file ends in its summary and footer (its writer closed it); False for a file
        whose writer was killed (kill -9, a crash, a full disk) or is still writing.
    n_messages : int
        Messages read from it, every topic: for a truncated file, those up to its last flush.
    """

    complete: bool
    n_messages: int


#: What a recording without its summary and footer is, in the words of ``info`` and
#: ``analyze``.
TRUNCATED_TEXT = ("truncated: no summary or footer (its writer was killed, crashed or is "
                  "still writing)")


def recording_state(path: str | Path) -> RecordingState:
    """:class:`RecordingState` of ``path``: a complete file's count from its summary's
    statistics, a truncated one's by reading it; ValueError when it is not an MCAP file."""
    with open(path, "rb") as stream:
        _, summary = _seeking_summary(stream)
        if summary is not None and summary.statistics is not None:
            return RecordingState(complete=True, n_messages=summary.statistics.message_count)
        stream.seek(0)
        n_messages = sum(1 for _ in _linear_records(stream, path))
    return RecordingState(complete=summary is not None, n_messages=n_messages)


def is_complete(path: str | Path) -> bool:
    """Whether the recording at ``path`` ends in its summary and footer (its writer closed
    it), read from its end only."""
    with open(path, "rb") as stream:
        return _seeking_summary(stream)[1] is not None


def _linear_records(stream, path: str | Path,
                    topics: list[str] | None = None) -> Iterator[tuple[Channel, McapMessage]]:
    """``(channel, message record)`` of the messages on ``topics`` (None: all) of the open
    ``stream`` of ``path``, in file order, up to the first incomplete record (the truncated
    tail of a crashed writer's file).

    A file that is empty or holds only the start of the magic is a recording whose writer
    has flushed nothing yet (or was killed before): no messages.

    Raises
    ------
    ValueError
        The file does not begin with the MCAP magic: not a recording at all, which must
        not pass for one truncated before its first message.
    CorruptRecording
        A whole record is damaged: not a truncated file either, which must not pass for
        one that ends there.
    """
    start = stream.read(len(MCAP0_MAGIC))
    if MCAP0_MAGIC.startswith(start) and start != MCAP0_MAGIC:
        logger.info("%s holds nothing flushed yet (%d bytes)", path, len(start))
        return
    if start != MCAP0_MAGIC:
        raise ValueError(f"{path} is not an MCAP file: expected the MCAP magic "
                         f"{MCAP0_MAGIC!r} at its start; it begins with {start!r}")
    stream.seek(0)
    messages = NonSeekingReader(stream, validate_crcs=True).iter_messages(
        topics=topics, log_time_order=False)
    while True:
        try:
            _, channel_record, record = next(messages)
        except StopIteration:
            return
        except CORRUPT as error:
            if not _is_damage(error):
                raise
            raise _corrupt(path, stream, error) from None
        except TRUNCATED as error:
            # everything before the incomplete record was returned
            logger.info("%s ends in an incomplete record (%s): stopping there", path, error)
            return
        yield channel_record, record


def _is_damage(error: Exception) -> bool:
    """Whether ``error``, one of :data:`CORRUPT`, is the reader's at a damaged record: a CRC
    mismatch, zstd's error, or the RuntimeError of lz4's decompression, not any other."""
    return not isinstance(error, RuntimeError) or _LZ4_ERROR_MARK in str(error)


def _corrupt(path: str | Path, stream, error: Exception) -> CorruptRecording:
    """The error for the damaged record that the reader of ``stream`` (the open ``path``)
    has just read."""
    return CorruptRecording(
        f"{path}: corrupt: a damaged record before byte {stream.tell()} of "
        f"{Path(path).stat().st_size} ({error}): a disk or copy error, not the incomplete "
        "end a killed writer leaves")


@dataclass(frozen=True)
class RunSummary:
    """What a recording holds of one run (``flutterscope info``).

    Attributes
    ----------
    run_id, model_name, source : str
    n_modes : int
        0 when the recording has no RunInfo of the run.
    dt : float
        [s].
    dynamic_pressure : float
        [Pa].
    counts : dict of str to int
        Messages per channel.
    first_step, last_step : int or None
        Of the samples.
    gaps : tuple of (int, int)
        ``(step, next_step)`` where samples are missing between two recorded ones.
    n_missing : int
        Samples missing inside ``first_step..last_step``.
    duration : float
        Simulated time from the first to the last sample [s].
    recorded_seconds : float
        ``log_time`` span of the run's messages [s]: wall-clock time for a recorder's file,
        simulated time for a simulation that wrote directly.
    reference_flutter_dynamic_pressure : float or None
        The RunInfo's, for a simulation that knows its answer [Pa].
    reference_divergence : bool
        That reference is a static divergence, not flutter (its frequency is 0).
    velocity : float
        The RunInfo's [m/s]: the reference is found along the density at it.
    reference_frequency, reference_damping_ratio : tuple of float, length n_modes, or None
        The RunInfo's exact current modes [rad/s], [-], when it gives them.
    stops : tuple of (int, str)
        ``(step, reason)`` of every Control STOP sent to the run.
    repeat : int
        0 for the first run of its id in the recording, 1 for the run a different RunInfo
        of that id started after it, and so on.
    """

    run_id: str
    model_name: str
    source: str
    n_modes: int
    dt: float
    dynamic_pressure: float
    counts: dict[str, int]
    first_step: int | None
    last_step: int | None
    gaps: tuple[tuple[int, int], ...]
    n_missing: int
    duration: float
    recorded_seconds: float
    reference_flutter_dynamic_pressure: float | None = None
    reference_divergence: bool = False
    velocity: float = 0.0
    reference_frequency: tuple[float, ...] | None = None
    reference_damping_ratio: tuple[float, ...] | None = None
    stops: tuple[tuple[int, str], ...] = ()
    repeat: int = 0


def summarize_recording(path: str | Path) -> list[RunSummary]:
    """One :class:`RunSummary` per run of the recording, in order of first appearance.

    A RunInfo that differs from the one its run id had starts another run under that id
    (a run started again with the same id: a tail map's ``run_id``), as the service,
    ``replay`` and ``analyze`` take it
    (:func:`~flutterscope.online.analysis.recorded_runs`); an identical one (a late
    joiner's query answered) does not.
    """
    runs: dict[tuple[str, int], dict] = {}
    for repeat, recorded in recorded_runs(read_recording(path)):
        run = runs.setdefault(
            (recorded.run_id, repeat),
            {"info": None, "counts": {}, "steps": [], "times": [], "log": [], "stops": []},
        )
        run["log"].append(recorded.log_time)
        run["counts"][recorded.channel] = run["counts"].get(recorded.channel, 0) + 1
        if recorded.channel == "info" and run["info"] is None:
            run["info"] = recorded.message
        elif recorded.channel == "sample":
            run["steps"].append(recorded.message.step)
            run["times"].append(recorded.message.time)
        elif recorded.channel == "control" and recorded.message.action == pb.Control.STOP:
            run["stops"].append((int(recorded.message.step), recorded.message.reason))
    summaries = []
    for (run_id, repeat), run in runs.items():
        info, steps, times = run["info"], run["steps"], run["times"]
        gaps = tuple((a, b) for a, b in pairwise(steps) if b != a + 1)
        summaries.append(
            RunSummary(
                run_id=run_id,
                model_name=info.model_name if info else "",
                source=info.source if info else "",
                n_modes=len(info.modes) if info else 0,
                dt=info.dt if info else 0.0,
                dynamic_pressure=info.dynamic_pressure if info else 0.0,
                counts=dict(run["counts"]),
                first_step=steps[0] if steps else None,
                last_step=steps[-1] if steps else None,
                gaps=gaps,
                n_missing=sum(max(b - a - 1, 0) for a, b in gaps),
                duration=times[-1] - times[0] if times else 0.0,
                recorded_seconds=(max(run["log"]) - min(run["log"])) * 1e-9,
                reference_flutter_dynamic_pressure=(
                    info.reference_flutter_dynamic_pressure
                    if info and info.HasField("reference_flutter_dynamic_pressure") else None),
                reference_divergence=bool(info) and is_reference_divergence(info),
                velocity=info.velocity if info else 0.0,
                reference_frequency=per_mode(info, "reference_frequency") if info else None,
                reference_damping_ratio=(per_mode(info, "reference_damping_ratio")
                                         if info else None),
                stops=tuple(run["stops"]),
                repeat=repeat,
            )
        )
    return summaries


def analyze_recording(path: str | Path, *, run_id: str | None = None,
                      settings: TrackerSettings | None = None,
                      on_progress: Callable[[int, int], None] | None = None,
                      keep_predictions: bool = True,
                      dynamic_pressures=None,
                      altitude: float | None = None) -> AnalysisResult:
    """:func:`~flutterscope.online.analysis.analyze_messages` over an MCAP recording (also a
    crashed, truncated one), streamed: one pass counts the runs' samples
    (:func:`recording_sample_counts`), a second feeds the tracker, and no message is kept,
    so the memory does not grow with the recording (``keep_predictions=False`` also keeps
    only the decisive predictions)."""
    return analyze_messages(read_recording(path), run_id=run_id, settings=settings,
                            on_progress=on_progress, sample_counts=recording_sample_counts(path),
                            keep_predictions=keep_predictions,
                            dynamic_pressures=dynamic_pressures, altitude=altitude)


def recording_sample_counts(path: str | Path) -> dict[str, int]:
    """:func:`~flutterscope.online.analysis.recorded_sample_counts` of the recording at
    ``path`` in one pass that decodes its RunInfos only (a RunInfo that does not decode
    is skipped, as :func:`read_recording` skips it)."""
    return recorded_sample_counts(_counted_topics(path))


class _Topic(NamedTuple):
    """The run and channel of one recorded message, all that counting needs."""

    run_id: str
    channel: str


def _counted_topics(path: str | Path) -> Iterator[_Topic]:
    """The topics of the samples and of the RunInfos that decode, in file order."""
    with open(path, "rb") as stream:
        for channel_record, record in _linear_records(stream, path):
            try:
                topic = _Topic(*parse_run_key(channel_record.topic))
            except ValueError:
                continue  # the settings, or a topic read_recording warns about
            if topic.channel == "info":
                try:
                    decode(topic.channel, record.data)
                except (ValueError, RejectedMessage):
                    continue
            if topic.channel in ("info", "sample"):
                yield topic
