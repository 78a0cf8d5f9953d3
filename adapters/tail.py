"""Follow the column files a solver appends to, and turn their rows into samples.

Four layers, each usable alone:

- :class:`LineFollower` returns the complete new lines of one file on every ``poll()``. A
  line is complete when its newline has been written, so a row the solver is still writing
  is never read half. It notices a file that was truncated, replaced (another inode) or
  rewritten in place (its first bytes changed), and starts again from the top.
- :class:`ColumnFile` splits those lines into numeric rows (whitespace or CSV, optional
  header line naming the columns, OpenFOAM's parenthesised vectors flattened).
- :class:`TailSampler` joins one or more column files row by row on their time column and
  maps the columns onto ``time, q, qdot, qddot, force`` with offsets, scales and signs
  (:class:`flutterscope.adapters.tailmap.TailMap`). Time must increase strictly: rows at or
  before the last emitted time (a solver restarted from a checkpoint rewrites them) are
  skipped, so every time step is emitted once and in order.
- :class:`StepNumbers` numbers the rows by the time steps they are apart, so a row the
  files lost (a malformed line, a row one file lacks) leaves a gap in the step numbers.
"""

from __future__ import annotations

import csv
import logging
import os
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flutterscope.adapters.tailmap import ColumnRef, FileSpec, TailMap, TailMapError
from flutterscope.validation import validate_number

logger = logging.getLogger(__name__)

# Bytes at the top of a file remembered to notice an in-place rewrite of the same size.
_FINGERPRINT_BYTES = 256
# Gaps in the step numbers logged one by one; after them only counted (a dt that is a
# fraction of the files' spacing would make every row one).
_GAPS_LOGGED = 5


class LineFollower:
    """The complete lines appended to one file since the last poll.

    Parameters
    ----------
    path : path
        File to follow; it may not exist yet. A poll that finds it gone after one that read
        it logs so at INFO, once until it is back.
    announce_missing : bool
        Log a file missing from the start at INFO (once); False logs it at DEBUG only, for
        an owner that says itself which files it waits for (``attach tail`` does).

    Attributes
    ----------
    n_restarts : int
        How often the file was found truncated, replaced or rewritten.
    """

    def __init__(self, path: str | Path, *, announce_missing: bool = True):
        self.path = Path(path)
        self.n_restarts = 0
        self._missing_level = logging.INFO if announce_missing else logging.DEBUG
        self._identity: tuple[int, int] | None = None
        self._offset = 0
        self._missing = False  # the file was missing at the last poll (said once)
        self._partial = b""
        self._fingerprint = b""

    def poll(self) -> tuple[list[str], bool]:
        """Read what was appended.

        Returns
        -------
        lines : list of str
            Complete new lines, without their newline characters.
        restarted : bool
            True when the file started over since the last poll: ``lines`` then come from
            the top of the new contents.
        """
        try:
            handle = open(self.path, "rb")  # noqa: SIM115 - closed below, also on error
        except FileNotFoundError:
            if not self._missing:
                if self._identity is None:
                    logger.log(self._missing_level,
                               "%s does not exist yet: waiting for it to appear", self.path)
                else:
                    logger.info("%s disappeared: waiting for it to appear again", self.path)
            self._missing = True
            return [], False
        self._missing = False
        with handle:
            status = os.fstat(handle.fileno())
            identity = (status.st_dev, status.st_ino)
            restarted = self._identity is not None and (
                identity != self._identity
                or status.st_size < self._offset
                or handle.read(len(self._fingerprint)) != self._fingerprint
            )
            if restarted:
                logger.info("%s was truncated or rewritten: reading it again", self.path)
                self.n_restarts += 1
                self._offset, self._partial, self._fingerprint = 0, b"", b""
            self._identity = identity
            handle.seek(self._offset)
            data = handle.read()
            if len(self._fingerprint) < _FINGERPRINT_BYTES:
                handle.seek(0)
                self._fingerprint = handle.read(_FINGERPRINT_BYTES)
        self._offset += len(data)
        pieces = (self._partial + data).split(b"\n")
        self._partial = pieces.pop()  # no newline yet: the solver is still writing it
        return [piece.rstrip(b"\r").decode("utf-8", "replace") for piece in pieces], restarted


class ColumnFile:
    """Numeric rows of one column file (see :class:`FileSpec` for the format options).

    Attributes
    ----------
    names : list of str or None
        Column names from the header line, when the spec says the file has one.
    n_skipped : int
        Lines that were not comments, not the header and did not parse as numbers.
    """

    def __init__(self, path: str | Path, spec: FileSpec, *, announce_missing: bool = True):
        self.spec = spec
        self.follower = LineFollower(path, announce_missing=announce_missing)
        self.names: list[str] | None = None
        self.n_skipped = 0
        self._width: int | None = None

    def poll(self) -> tuple[list[np.ndarray], bool]:
        """New rows, each ``ndarray, shape (n_columns,)``, and whether the file restarted."""
        lines, restarted = self.follower.poll()
        if restarted:
            self.names, self._width = None, None
        rows = []
        for line in lines:
            fields = self._split(line)
            if fields is None:
                continue
            if self.spec.header and self.names is None:
                self.names = fields
                continue
            try:
                row = np.array([float(field) for field in fields])
            except ValueError:
                self._skip(line, "a field is not a number")
                continue
            if self._width is None:
                self._width = row.size
            if row.size != self._width:
                self._skip(line, f"{row.size} columns where the file has {self._width}")
                continue
            rows.append(row)
        return rows, restarted

    def column_index(self, column: int | str) -> int:
        """Index of a column given by number (0-based) or by header name."""
        if isinstance(column, int):
            if self._width is not None and not 0 <= column < self._width:
                raise TailMapError(
                    f"column {column} of {self.follower.path}: expected 0 .. "
                    f"{self._width - 1}; the file has {self._width} columns"
                )
            return column
        if self.names is None:
            raise TailMapError(
                f"column {column!r} of {self.follower.path} is a name, but the file has no "
                "header line yet (set header = true, or give the column as a number)"
            )
        if column not in self.names:
            raise TailMapError(
                f"column {column!r} is not in the header of {self.follower.path}: {self.names}"
            )
        return self.names.index(column)

    def _split(self, line: str) -> list[str] | None:
        stripped = line.strip()
        if not stripped or (self.spec.comment and stripped.startswith(self.spec.comment)):
            return None
        for character in self.spec.strip:
            stripped = stripped.replace(character, " ")
        if self.spec.format == "csv":
            return [field.strip() for field in next(csv.reader([stripped])) if field.strip()]
        if self.spec.format == "whitespace":
            return stripped.split()
        raise ValueError(
            f"format: expected one of {{'csv', 'whitespace'}}; found {self.spec.format!r}"
        )

    def _skip(self, line: str, why: str) -> None:
        self.n_skipped += 1
        logger.warning("%s: skipped a row (%s): %.80s", self.follower.path, why, line)


class StepOrder:
    """Accepts each time once, in increasing order.

    A solver restarted from a checkpoint rewrites its files from an earlier time; the rows
    up to the last accepted time were emitted already and are refused.

    Attributes
    ----------
    last_time : float or None
        The last accepted time [s].
    n_refused : int
        Rows refused because their time was not after ``last_time``.
    """

    def __init__(self, tolerance: float):
        self.tolerance = tolerance
        self.last_time: float | None = None
        self.n_refused = 0

    def accept(self, time: float) -> bool:
        if self.last_time is not None and time <= self.last_time + self.tolerance:
            self.n_refused += 1
            return False
        self.last_time = time
        return True


class RowJoiner:
    """Rows of several column files that belong to the same time step, joined.

    Rows of different files belong together when their times agree within ``tolerance``; a
    file that is behind (it lost a row, or another file was rewritten) drops rows until it
    catches up, and a file that is ahead waits for the others.

    Parameters
    ----------
    files : dict of str to ColumnFile
    time_of : callable (file name, row) -> float
        Time [s] of a row of the named file.
    tolerance : float
        Times closer than this are the same step [s].
    """

    def __init__(self, files: dict[str, ColumnFile], time_of, tolerance: float):
        self.files = files
        self._time_of = time_of
        self._tolerance = tolerance
        self._queues: dict[str, deque[np.ndarray]] = {name: deque() for name in files}

    def poll(self) -> list[dict[str, np.ndarray]]:
        """Read every file once; the newly complete steps as ``{file name: row}``, in order."""
        queues = self._queues
        for name, column_file in self.files.items():
            rows, restarted = column_file.poll()
            if restarted:
                queues[name].clear()
            queues[name].extend(rows)
        joined = []
        while all(queues.values()):
            times = {name: self._time_of(name, queue[0]) for name, queue in queues.items()}
            latest = max(times.values())
            behind = [name for name, time in times.items() if time < latest - self._tolerance]
            for name in behind:
                queues[name].popleft()
            if not behind:
                joined.append({name: queue.popleft() for name, queue in queues.items()})
        return joined


#: Rows whose spacing StepNumbers checks for a file written every k-th step.
STRIDE_ROWS = 8


class StepNumbers:
    """Step numbers from solver times, so that a time step with no row leaves a gap.

    A row ``n`` time steps after the previous one (``n = round(elapsed / dt)``, at least 1)
    is numbered ``n`` after it: the numbers count the solver's time steps, not the rows
    read, and a row the files lost (skipped as malformed, dropped by the join) shows as a
    gap that the service counts and never bridges. The increment is rounded rather than
    ``time / dt``, so a ``dt`` off in its last digits does not drift over a long run.

    Parameters
    ----------
    dt : float
        Time step of the run [s].

    Attributes
    ----------
    n_missing : int
        Time steps without a row so far (inside the numbered range).
    n_gaps : int
        Places where one or more time steps have no row.
    """

    def __init__(self, dt: float):
        self.dt = validate_number(dt, "dt", "[s]")
        self.n_missing = 0
        self.n_gaps = 0
        self._last: tuple[int, float] | None = None
        self._warned_off_grid = False
        self._first_increments: list[int] = []

    def number(self, time: float) -> int:
        """The step number of the row at ``time`` [s] (0 for the first row)."""
        if self._last is None:
            step = 0
        else:
            last_step, last_time = self._last
            ratio = (time - last_time) / self.dt
            increment = max(1, round(ratio))
            if abs(ratio - increment) > 0.25 and not self._warned_off_grid:
                self._warned_off_grid = True
                logger.warning(
                    "t = %g s is %.3g time steps of %g s after the previous row, not a whole "
                    "number: is dt right?", time, ratio, self.dt
                )
            self._check_stride(increment)
            if increment > 1:
                self.n_gaps += 1
                self.n_missing += increment - 1
                if self.n_gaps <= _GAPS_LOGGED:
                    logger.warning(
                        "no row for %d time step(s) between t = %g s and t = %g s: a gap in "
                        "the step numbers%s", increment - 1, last_time, time,
                        "; further gaps are counted, not logged"
                        if self.n_gaps == _GAPS_LOGGED else "",
                    )
            step = last_step + increment
        self._last = (step, time)
        return step

    def _check_stride(self, increment: int) -> None:
        """TailMapError when the first rows are all the same k > 1 steps apart: a file
        written every k-th time step with the solver's dt in the map. Every sample would be
        a gap and the service, which restarts across each, would never predict."""
        if len(self._first_increments) >= STRIDE_ROWS:
            return
        self._first_increments.append(increment)
        stride = self._first_increments[0]
        if len(self._first_increments) == STRIDE_ROWS and stride > 1 and all(
                k == stride for k in self._first_increments):
            raise TailMapError(
                f"the first {STRIDE_ROWS + 1} rows are {stride} time steps of {self.dt:g} s "
                f"apart: the solver writes every {stride}th step; give run.dt = "
                f"{stride * self.dt:g} (the rows' interval) in the map, or write every step"
            )


@dataclass(frozen=True)
class TailRow:
    """One time step read from the solver's files.

    Attributes
    ----------
    time : float
        Solver time [s].
    q, qdot, force : ndarray, shape (n_modes,)
        Generalized coordinates, their rates and the generalized aerodynamic force, after
        offsets, scales and signs.
    qddot : ndarray, shape (n_modes,) or None
        Generalized accelerations, when the map names them.
    excitation : ndarray, shape (n_modes,) or None
        The applied generalized force, when the source knows it.
    """

    time: float
    q: np.ndarray
    qdot: np.ndarray
    force: np.ndarray
    qddot: np.ndarray | None = None
    excitation: np.ndarray | None = None


class TailSampler:
    """Rows of the files a :class:`TailMap` describes, as :class:`TailRow` in time order.

    Parameters
    ----------
    tail_map : TailMap
        Files, columns, offsets, scales and signs.
    paths : mapping of str to path
        Path of each file the map names (``tail_map.files`` keys).
    announce_missing : bool
        Whether a file missing from the start is logged at INFO (:class:`LineFollower`).

    Attributes
    ----------
    n_emitted : int
        Rows emitted so far.
    n_rate_start : int
        Rows read but not emitted because they only start the derived ``q'`` (the map has
        no ``qdot`` column): the first two steps of the file.
    """

    def __init__(self, tail_map: TailMap, paths: dict[str, str | Path], *,
                 announce_missing: bool = True):
        missing = set(tail_map.files) - set(paths)
        if missing:
            raise ValueError(f"paths: expected one for each file of the map, missing {missing}")
        self.tail_map = tail_map
        self.files = {
            name: ColumnFile(paths[name], spec, announce_missing=announce_missing)
            for name, spec in tail_map.files.items()
        }
        self.n_emitted = 0
        self.n_rate_start = 0
        self._order = StepOrder(tail_map.time_tolerance)
        self._joiner = RowJoiner(self.files, self._time_of, tail_map.time_tolerance)
        self._held: TailRow | None = None
        self._recent: deque[TailRow] = deque(maxlen=2)

    def poll(self) -> list[TailRow]:
        """Read every file once; return the time steps that became complete, in order."""
        emitted = []
        for rows in self._joiner.poll():
            emitted.extend(self._accept(rows))
        return emitted

    def flush(self) -> list[TailRow]:
        """At the end of the run: the step held back by ``rows_per_step = 'last'``."""
        held, self._held = self._held, None
        return [] if held is None else self._emit(held)

    def _time_of(self, file_name: str, row: np.ndarray) -> float:
        reference = ColumnRef(file_name, self.tail_map.files[file_name].time_column)
        return float(row[self._index(reference)]) * self.tail_map.time_scale

    def _accept(self, rows: dict[str, np.ndarray]) -> list[TailRow]:
        tail_map = self.tail_map
        time = self._time_of(tail_map.time_column.file, rows[tail_map.time_column.file])
        values = {
            channel: self._channel(rows, channel)
            for channel in ("q", "qdot", "qddot", "force")
            if channel in tail_map.columns
        }
        row = TailRow(
            time=time,
            q=values["q"],
            qdot=values.get("qdot"),
            force=values["force"],
            qddot=values.get("qddot"),
        )
        if tail_map.rows_per_step == "one":
            return self._emit(row)
        if tail_map.rows_per_step == "last":
            # Inner iterations repeat the time; the step is complete when the next one begins.
            held, self._held = self._held, row
            if held is None or abs(held.time - row.time) <= tail_map.time_tolerance:
                return []
            return self._emit(held)
        raise ValueError(
            f"rows_per_step: expected one of {{'one', 'last'}}; found {tail_map.rows_per_step!r}"
        )

    def _emit(self, row: TailRow) -> list[TailRow]:
        if not self._order.accept(row.time):
            return []
        if row.qdot is None:
            row = self._with_derived_rate(row)
            if row is None:
                return []
        self.n_emitted += 1
        return [row]

    def _with_derived_rate(self, row: TailRow) -> TailRow | None:
        # No rate column: the causal second-order backward difference on the last three
        # times, with h1 = t_k - t_{k-1} and h2 = t_{k-1} - t_{k-2},
        #   qdot_k = (2 h1 + h2) / (h1 (h1 + h2)) q_k - (h1 + h2) / (h1 h2) q_{k-1}
        #            + h1 / (h2 (h1 + h2)) q_{k-2},
        # which is (3 q_k - 4 q_{k-1} + q_{k-2}) / (2 dt) for even steps and stays exact for
        # quadratics in t across a row the files lost (h1 = 2 dt). It needs two earlier
        # steps, so the first two steps of the file are read but not emitted.
        recent = self._recent
        if len(recent) < 2:
            recent.append(row)
            self.n_rate_start += 1
            return None
        earlier, previous = recent
        h1, h2 = row.time - previous.time, previous.time - earlier.time
        qdot = (
            (2.0 * h1 + h2) / (h1 * (h1 + h2)) * row.q
            - (h1 + h2) / (h1 * h2) * previous.q
            + h1 / (h2 * (h1 + h2)) * earlier.q
        )
        recent.append(row)
        return TailRow(time=row.time, q=row.q, qdot=qdot, force=row.force, qddot=row.qddot)

    def _channel(self, rows: dict[str, np.ndarray], channel: str) -> np.ndarray:
        references = self.tail_map.columns[channel]
        raw = np.array([rows[ref.file][self._index(ref)] for ref in references])
        mapping = self.tail_map
        return mapping.signs[channel] * mapping.scales[channel] * (raw - mapping.offsets[channel])

    def _index(self, reference: ColumnRef) -> int:
        return self.files[reference.file].column_index(reference.column)
