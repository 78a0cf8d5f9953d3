"""The block MCAP writer writes, byte for byte, the file the ``mcap`` package's writer writes
for the same calls: every record, index, statistic and CRC, through chunks closed by size
and by flushes, several channels, blocks and single messages, metadata between messages,
each compression."""

import io

import pytest
from flutterscope.files.mcap_writer import MCAP_ZSTD_LEVEL, BlockWriter
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

COMPRESSION_TYPES = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                     "none": CompressionType.NONE}


def messages(n_messages: int, channel_id: int) -> tuple[list[bytes], list[int]]:
    """Messages of varying length and log times not in order (the statistics keep the
    earliest and latest, not the first and last)."""
    datas = [bytes([channel_id, index % 251]) * (1 + index % 37) for index in range(n_messages)]
    log_times = [10**18 + 1000 * index + (-1) ** index * 7 * channel_id
                 for index in range(n_messages)]
    return datas, log_times


#: ``(channel id, datas, log times)`` of the blocks written, in order.
BLOCKS = [(1, *messages(300, 1)), (2, *messages(5, 2)), (1, *messages(1200, 1))]


def calls():
    """``(mcap's Writer calls, BlockWriter calls)``: the same file, said to each."""
    sequence = 0
    mcap_calls = [("start", dict(profile="", library="flutterscope"))]
    block_calls = list(mcap_calls)
    for name in ("first.Type", "second.Type"):
        arguments = dict(name=name, encoding="protobuf", data=name.encode() * 40)
        mcap_calls.append(("register_schema", arguments))
        block_calls.append(("register_schema", arguments))
    for topic, schema_id in (("a/sample", 1), ("a/info", 2)):
        arguments = dict(topic=topic, message_encoding="protobuf", schema_id=schema_id)
        mcap_calls.append(("register_channel", arguments))
        block_calls.append(("register_channel", arguments))
    for number, (channel_id, datas, log_times) in enumerate(BLOCKS):
        mcap_calls += [("add_message", dict(channel_id=channel_id, log_time=log_time, data=data,
                                            publish_time=5, sequence=sequence + index))
                       for index, (data, log_time) in enumerate(zip(datas, log_times, strict=True))]
        if number == 1:  # one message at a time
            block_calls += [("add_message", dict(channel_id=channel_id, log_time=log_time,
                                                 data=data, publish_time=5,
                                                 sequence=sequence + index))
                            for index, (data, log_time) in enumerate(zip(datas, log_times,
                                                                         strict=True))]
        else:
            block_calls.append(("add_messages", dict(channel_id=channel_id, datas=datas,
                                                     log_times=log_times, publish_time=5,
                                                     first_sequence=sequence)))
        sequence += len(datas)
        metadata = ("add_metadata", dict(name=f"meta{number}", data={"key": str(number)}))
        flush = ("flush", {})
        mcap_calls += [metadata, flush] if number == 0 else [metadata]
        block_calls += [metadata, flush] if number == 0 else [metadata]
    return mcap_calls, block_calls


def written(writer, writer_calls) -> None:
    for method, arguments in writer_calls:
        getattr(writer, method)(**arguments)
    writer.finish()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("chunk_size", [4096, 2**20])
def test_the_file_is_the_mcap_writers_byte_for_byte(compression, chunk_size):
    mcap_calls, block_calls = calls()
    expected, actual = io.BytesIO(), io.BytesIO()
    written(Writer(expected, chunk_size=chunk_size, compression=COMPRESSION_TYPES[compression]),
            mcap_calls)
    written(BlockWriter(actual, chunk_size=chunk_size, compression=compression,
                        zstd_level=MCAP_ZSTD_LEVEL), block_calls)
    assert actual.getvalue() == expected.getvalue()
    summary = make_reader(io.BytesIO(actual.getvalue())).get_summary()
    # the flush closed one chunk and finish the other; the small size closed more, inside
    # the blocks
    n_chunks = len(summary.chunk_indexes)
    assert n_chunks > 2 if chunk_size == 4096 else n_chunks == 2
    assert summary.statistics.message_count == 1505


def test_another_zstd_level_is_read_back_by_the_mcap_reader():
    _, block_calls = calls()
    stream = io.BytesIO()
    written(BlockWriter(stream, compression="zstd", zstd_level=1), block_calls)
    stream.seek(0)
    read = [(channel.id, message.data, message.log_time)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)]
    expected = [(channel_id, data, log_time) for channel_id, datas, log_times in BLOCKS
                for data, log_time in zip(datas, log_times, strict=True)]
    assert read == expected


def test_an_unknown_compression_is_refused():
    with pytest.raises(ValueError, match="compression: expected one of"):
        BlockWriter(io.BytesIO(), compression="lz5")
