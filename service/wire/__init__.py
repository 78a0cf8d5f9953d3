"""The wire contract: protobuf messages generated from ``schemas/``, keys, session config."""
