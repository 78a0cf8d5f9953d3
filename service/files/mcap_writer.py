"""A chunked MCAP writer that adds a block of messages in one pass.

The ``mcap`` package's ``Writer`` runs a dozen Python calls per message (a record object,
six buffer writes, an index tuple), several microseconds; a simulation records 10^5 samples a
second. :class:`BlockWriter` writes the same file, byte for byte, for the same calls
(``tests/test_mcap_writer.py`` compares them) but packs a block's message records with one
``struct`` pack mapped over the block (C loops: no Python step per message) and the chunk's
message index with numpy. Everything but the messages (schemas, channels, metadata, chunk
and summary records) is written with ``mcap.records``.

The layout is the ``mcap`` writer's with its defaults: schema and channel records inside the
chunk they precede, a message index per channel after each chunk, no data-section CRC, and a
summary repeating the schemas and channels with statistics, chunk and metadata indexes and
summary offsets.
"""

from __future__ import annotations

import struct
import zlib
from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate, repeat
from typing import BinaryIO

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

#: Opcode, record length, channel id, sequence, log time, publish time of a Message record.
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
#: Record length of a Message without its data: channel id .. publish time [bytes].
_MESSAGE_FIELDS = _MESSAGE_HEADER.size - 9
#: The compressions the writer knows, and the MCAP chunk's name of each.
COMPRESSIONS = {"zstd": "zstd", "lz4": "lz4", "none": ""}
#: zstd level of the ``mcap`` writer (``zstandard.compress``'s default).
MCAP_ZSTD_LEVEL = 3


def _compressor(compression: str, zstd_level: int):
    """The function compressing a chunk's records [bytes -> bytes]."""
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=zstd_level).compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "none":
        return lambda records: records
    raise ValueError(f"compression: expected one of {', '.join(COMPRESSIONS)}; found "
                     f"{compression!r}")


class BlockWriter:
    """Write an MCAP file to an open binary stream, adding messages by the block.

    The calls are the ``mcap`` writer's (:meth:`start`, :meth:`register_schema`,
    :meth:`register_channel`, :meth:`add_metadata`, :meth:`flush`, :meth:`finish`), with
    :meth:`add_messages` for a block on one channel in place of ``add_message``.

    Parameters
    ----------
    stream : binary file
        Open for writing; :meth:`finish` does not close it.
    chunk_size : int
        Close the chunk once its records exceed this many bytes (the ``mcap`` writer's rule).
    compression : {'zstd', 'lz4', 'none'}
    zstd_level : int
        ``MCAP_ZSTD_LEVEL`` compresses as the ``mcap`` writer does.
    """

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 2**20,
                 compression: str = "zstd", zstd_level: int = MCAP_ZSTD_LEVEL):
        self._compress = _compressor(compression, zstd_level)
        self._compression = COMPRESSIONS[compression]
        self._stream = stream
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._statistics = Statistics(
            attachment_count=0, channel_count=0, channel_message_counts={}, chunk_count=0,
            message_count=0, metadata_count=0, message_start_time=0, message_end_time=0,
            schema_count=0,
        )
        # the chunk in progress: its records, their size, and per channel (in order of
        # first message) the log times and offsets of its messages
        self._chunk_parts: list[bytes] = []
        self._chunk_bytes = 0
        self._chunk_messages: dict[int, tuple[list[int], list[int]]] = {}
        self._chunk_start_time = self._chunk_end_time = 0

    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the Header record."""
        self._stream.write(MCAP0_MAGIC)
        self._stream.write(_record_bytes(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record (in the chunk in progress); returns its id, from 1."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._statistics.schema_count += 1
        self._add_to_chunk(_record_bytes(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """Add a Channel record (in the chunk in progress); returns its id, from 1."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._statistics.channel_count += 1
        self._add_to_chunk(_record_bytes(channel))
        return channel.id

    def add_messages(self, channel_id: int, datas: Sequence[bytes], log_times: Sequence[int],
                     publish_time: int, first_sequence: int) -> None:
        """Add consecutive messages on one channel to the chunk in progress.

        Parameters
        ----------
        channel_id : int
        datas : sequence of bytes
            The encoded messages.
        log_times : sequence of int
            [ns], one per message.
        publish_time : int
            [ns], the same for the whole block.
        first_sequence : int
            Sequence number of the first message; the others count up from it.
        """
        start = 0
        while start < len(datas):
            stop = self._pack_messages(channel_id, datas, log_times, publish_time,
                                       first_sequence, start)
            if self._chunk_bytes > self._chunk_size:
                self._finalize_chunk()
            first_sequence += stop - start
            start = stop

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """One message (the recorder's): :meth:`add_messages` without the set-up of a
        block, which would cost twice the packing."""
        offset = self._chunk_bytes
        self._chunk_parts += (_MESSAGE_HEADER.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data),
                                                   channel_id, sequence, log_time,
                                                   publish_time), data)
        self._account(channel_id, [log_time], [offset], log_time, log_time,
                      offset + _MESSAGE_HEADER.size + len(data))
        if self._chunk_bytes > self._chunk_size:
            self._finalize_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, written at once (before the chunk in progress) and indexed."""
        record = _record_bytes(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(
            MetadataIndex(offset=self._stream.tell(), length=len(record), name=name))
        self._statistics.metadata_count += 1
        self._stream.write(record)

    def flush(self) -> None:
        """Write the chunk in progress (if it holds a message) and flush the stream."""
        self._finalize_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Last chunk, DataEnd, the summary, the Footer and the closing magic."""
        self._finalize_chunk()
        self._stream.write(_record_bytes(DataEnd(0)))
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets = []
        groups = (
            (Opcode.SCHEMA, self._schemas),
            (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [self._statistics]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        )
        for opcode, records in groups:
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        summary_data = summary.end()
        # the summary CRC covers the summary and the Footer up to its own CRC field
        footer_start = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                   summary_offset_start)
        summary_crc = zlib.crc32(footer_start, zlib.crc32(summary_data))
        self._stream.write(summary_data)
        self._stream.write(_record_bytes(Footer(summary_start=summary_start,
                                                summary_offset_start=summary_offset_start,
                                                summary_crc=summary_crc)))
        self._stream.write(MCAP0_MAGIC)

    def _add_to_chunk(self, record: bytes) -> None:
        self._chunk_parts.append(record)
        self._chunk_bytes += len(record)
        if self._chunk_bytes > self._chunk_size:
            self._finalize_chunk()

    def _pack_messages(self, channel_id, datas, log_times, publish_time, first_sequence,
                       start) -> int:
        """Message records of ``datas[start:]`` into the chunk, up to the message that
        takes it past ``chunk_size``; returns the index after the last one added.

        Every per-message step is a C loop (``map``, ``accumulate``, slice assignment): the
        interpreter runs per block, not per message; no numpy call either, each of which
        costs about what packing a message does.
        """
        # offsets of the records in the chunk: [start of the first, end of each]
        bounds = list(accumulate(map(_MESSAGE_HEADER.size.__add__, map(len, datas[start:])),
                                 initial=self._chunk_bytes))
        # the mcap writer closes the chunk after the message that takes it past chunk_size
        n_added = min(bisect_right(bounds, self._chunk_size, 1), len(bounds) - 1)
        stop = start + n_added
        block, block_times = datas[start:stop], log_times[start:stop]
        parts: list = [None] * (2 * n_added)
        parts[0::2] = map(_MESSAGE_HEADER.pack, repeat(int(Opcode.MESSAGE)),
                          map(_MESSAGE_FIELDS.__add__, map(len, block)), repeat(channel_id),
                          range(first_sequence, first_sequence + n_added), block_times,
                          repeat(publish_time))
        parts[1::2] = block
        self._chunk_parts += parts
        self._account(channel_id, block_times, bounds[:n_added], min(block_times),
                      max(block_times), bounds[n_added])
        return stop

    def _account(self, channel_id: int, log_times: list[int], offsets: list[int],
                 earliest: int, latest: int, end: int) -> None:
        """The index entries and statistics of messages just packed into the chunk, whose
        records now end at ``end`` [bytes]."""
        if self._chunk_messages:
            self._chunk_start_time = min(self._chunk_start_time, earliest)
            self._chunk_end_time = max(self._chunk_end_time, latest)
        else:
            self._chunk_start_time, self._chunk_end_time = earliest, latest
        times, chunk_offsets = self._chunk_messages.setdefault(channel_id, ([], []))
        times += log_times
        chunk_offsets += offsets
        self._chunk_bytes = end
        statistics = self._statistics
        if statistics.message_count == 0:
            statistics.message_start_time = earliest
        statistics.message_start_time = min(statistics.message_start_time, earliest)
        statistics.message_end_time = max(statistics.message_end_time, latest)
        counts = statistics.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + len(offsets)
        statistics.message_count += len(offsets)

    def _finalize_chunk(self) -> None:
        """Write the chunk in progress and its message indexes; a chunk without messages
        waits (its schema and channel records go into the next one)."""
        if not self._chunk_messages:
            return
        records = b"".join(self._chunk_parts)
        compressed = self._compress(records)
        chunk = Chunk(
            compression=self._compression, data=compressed,
            message_start_time=self._chunk_start_time, message_end_time=self._chunk_end_time,
            uncompressed_crc=zlib.crc32(records), uncompressed_size=len(records),
        )
        chunk_start = self._stream.tell()
        chunk_record = _record_bytes(chunk)
        self._stream.write(chunk_record)
        index_start = chunk_start + len(chunk_record)
        index_offsets, index_records = {}, []
        for channel_id, (times, offsets) in self._chunk_messages.items():
            index_offsets[channel_id] = index_start + sum(map(len, index_records))
            index_records.append(_message_index(channel_id, times, offsets))
        self._stream.write(b"".join(index_records))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time,
            chunk_start_offset=chunk_start, chunk_length=len(chunk_record),
            message_index_offsets=index_offsets,
            message_index_length=sum(map(len, index_records)),
            compression=chunk.compression, compressed_size=len(compressed),
            uncompressed_size=chunk.uncompressed_size,
        ))
        self._statistics.chunk_count += 1
        self._chunk_parts, self._chunk_bytes, self._chunk_messages = [], 0, {}
        self._chunk_start_time = self._chunk_end_time = 0


def _record_bytes(record) -> bytes:
    """One ``mcap.records`` record, encoded."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _message_index(channel_id: int, times: list[int], offsets: list[int]) -> bytes:
    """A MessageIndex record: ``(log_time, offset in the chunk's records)`` per message."""
    pairs = np.empty((len(times), 2), dtype="<u8")
    pairs[:, 0], pairs[:, 1] = times, offsets
    return (struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + pairs.nbytes, channel_id,
                        pairs.nbytes) + pairs.tobytes())
