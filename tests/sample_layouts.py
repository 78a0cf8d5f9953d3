"""Sample bytes in a layout other than the one protobuf writes, for the codec's tests and
``bench/bench_wire.py``: what ``StreamValidator.accept_samples`` reads with protobuf
instead of from the bytes."""

from __future__ import annotations

from flutterscope.wire import flutterscope_pb2 as pb


def time_first(sample: pb.Sample) -> bytes:
    """A Sample's bytes with its time before its step: valid protobuf in another field
    order than protobuf writes, so that ``accept_samples`` parses it with protobuf."""
    rest = pb.Sample()
    rest.CopyFrom(sample)
    rest.ClearField("time")
    return pb.Sample(time=sample.time).SerializeToString() + rest.SerializeToString()
