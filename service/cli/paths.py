"""Checks of the files a command writes, made before it computes or connects anything, so
that a bad path costs a one-line usage error instead of a traceback after minutes of work."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from flutterscope.cli import UsageError


def check_input_file(path: str | Path, name: str, expected: str) -> Path:
    """``path`` as a Path; UsageError naming ``name`` (the option or argument that gave it,
    e.g. ``'--map'`` or ``'recording'``) and what it is ``expected`` to be unless it is a
    file."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{name} {str(path)!r}: expected {expected}; found a folder")
    if not path.is_file():
        raise UsageError(f"{name} {str(path)!r}: expected {expected}; it does not exist")
    return path


def check_recording_path(path: str | Path) -> Path:
    """:func:`check_input_file` for a recording, which must also hold something (an empty
    file is no recording yet: its writer has flushed nothing)."""
    path = check_input_file(path, "recording", "an MCAP file")
    if path.stat().st_size == 0:
        raise UsageError(f"recording {str(path)!r}: expected an MCAP file; found an empty "
                         "file: nothing recorded (yet)")
    return path


#: In an output file's name, replaced by the UTC time the command started: a service that
#: restarts (docker compose's ``restart: unless-stopped``) writes a new recording each time
#: instead of replacing the one before.
TIME_FIELD = "{time}"


def check_output_path(path: str | Path, option: str) -> Path:
    """``path`` as a Path, :data:`TIME_FIELD` filled in; UsageError unless it names a file
    in a folder that exists.

    Parameters
    ----------
    path : str or Path
        The file the command will write (created or replaced).
    option : str
        The option that gave it, e.g. ``'--record'``, named in the message.
    """
    from flutterscope.adapters.publisher import utc_stamp  # protobuf: not at --help time

    path = Path(str(path).replace(TIME_FIELD, utc_stamp()))
    if path.is_dir():
        raise UsageError(f"{option} {str(path)!r}: expected a file name; found a folder")
    if not path.parent.is_dir():
        raise UsageError(f"{option} {str(path)!r}: folder {str(path.parent)!r} does not exist")
    return path


def check_recording_output(path: str | Path, option: str) -> Path:
    """:func:`check_output_path` for a recording, whose name must also end in ``.mcap``
    (the viewers and ``rerun`` open a recording by its suffix)."""
    path = check_output_path(path, option)
    if path.suffix.lower() != ".mcap":
        suffix = repr(path.suffix) if path.suffix else "no suffix"
        raise UsageError(f"{option} {str(path)!r}: expected a file name ending in .mcap; "
                         f"found {suffix}")
    return path


def check_plot_path(path: str | Path, option: str = "--plot") -> Path:
    """:func:`check_output_path` for a figure, whose suffix must also be one matplotlib
    writes (given none, matplotlib would add ``.png`` and the command report another name)."""
    from flutterscope.figures.save import figure_formats

    path = Path(path)
    formats = figure_formats()
    if path.suffix.lower().lstrip(".") not in formats:
        raise UsageError(f"{option} {str(path)!r}: expected a file name ending in one of "
                         f"{', '.join('.' + name for name in formats)}")
    return check_output_path(path, option)


@contextlib.contextmanager
def writing(path: str | Path, option: str) -> Iterator[None]:
    """Turn an OSError while writing ``path`` (no permission, disk full) into a UsageError."""
    try:
        yield
    except OSError as error:
        raise UsageError(f"{option} {str(path)!r}: cannot write it: "
                         f"{error.strerror or error}") from None
