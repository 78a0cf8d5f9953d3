"""Regenerate ``flutterscope_pb2.py`` (and its ``.pyi`` stub) from ``schemas/flutterscope.proto``.

The ``.proto`` is the single source of truth; the generated module is committed so that a
plain install needs no compiler. Run ``python -m flutterscope.wire.generate`` after editing the
schema; ``tests/test_wire_schema.py`` fails when the committed code and the schema drift.

grpcio-tools bundles its own ``protoc``, so the output depends only on the pinned
``grpcio-tools`` version, not on whatever compiler the machine has.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

logger = logging.getLogger(__name__)

PROTO_NAME = "flutterscope.proto"
GENERATED_NAMES = ("flutterscope_pb2.py", "flutterscope_pb2.pyi")


def schema_directory() -> Path:
    """Directory that holds ``flutterscope.proto`` (the ``flutterscope.schemas`` package)."""
    from flutterscope import schemas

    return Path(schemas.__file__).resolve().parent


def wire_directory() -> Path:
    """Directory of the committed generated module (this package)."""
    return Path(__file__).resolve().parent


def generate(output_directory: Path) -> list[Path]:
    """Compile the schema into ``output_directory``; return the generated files.

    Raises
    ------
    RuntimeError
        When ``protoc`` reports an error in the schema.
    """
    from grpc_tools import protoc

    output_directory = Path(output_directory)
    output_directory.mkdir(parents=True, exist_ok=True)
    # protoc names the descriptor after the path relative to --proto_path, so compiling
    # from the schema directory gives the stable descriptor name "flutterscope.proto".
    status = protoc.main(
        [
            "grpc_tools.protoc",
            f"--proto_path={schema_directory()}",
            f"--python_out={output_directory}",
            f"--pyi_out={output_directory}",
            PROTO_NAME,
        ]
    )
    if status != 0:
        raise RuntimeError(f"protoc failed on {schema_directory() / PROTO_NAME} (status {status})")
    return [output_directory / name for name in GENERATED_NAMES]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--output", type=Path, default=wire_directory(), help="target directory (default: here)"
    )
    args = parser.parse_args(argv)
    for path in generate(args.output):
        logger.info("wrote %s", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
