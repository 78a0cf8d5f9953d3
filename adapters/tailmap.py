"""The TOML map that tells the tail adapter what a solver's column files contain.

A map names the files, where time, q, qdot (optional), qddot (optional) and the generalized
aerodynamic force are, the offsets, scales and signs that turn them into flutterscope's
conventions (SI, ``M qddot + D qdot + K q = f``), and the run description (structure and
flight condition) published as RunInfo. ``preset = "NAME"`` starts from
``flutterscope/adapters/presets/NAME.toml``; the map's own tables are merged over it::

    preset = "su2"

    [columns]                       # "file:column", or "column" for the first file;
    q = ["plunge(airfoil)", "pitch(airfoil)"]   # a column is a header name or a 0-based number
    force = ["CL", "CMz"]

    [scales]                        # value = sign * scale * (raw - offset)
    q = [0.5, 1.0]
    force = [-2500.0, -1250.0]

    [run]
    run_id = "naca64a010"
    modes = ["plunge", "pitch"]
    dynamic_pressure = 2500.0
    velocity = 100.0
    density = 0.5
    reference_length = 0.5

    [structure]
    mass = [[1.0, 0.25], [0.25, 0.5]]
    stiffness = [[100.0, 0.0], [0.0, 200.0]]
    damping = [[0.0, 0.0], [0.0, 0.0]]
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
from flutterscope.ident.data import CONDITION_FIELDS
from flutterscope.validation import InputRejected

CHANNELS = ("q", "qdot", "qddot", "force")
REQUIRED_CHANNELS = ("q", "force")
FORMATS = ("whitespace", "csv")
ROWS_PER_STEP = ("one", "last")
RUN_NUMBERS = (*CONDITION_FIELDS, "dt", "mach")
RUN_TEXTS = ("run_id", "source", "model_name", "description")
RUN_KEYS = ("modes", *RUN_NUMBERS, *RUN_TEXTS)
# Fields of [run] that the command line or the files may supply instead of the map: the
# check at load puts any valid value in their place, and they are checked once known.
_LATER_FIELDS = {"run_id": "map-check", "dt": 1.0}
STRUCTURE_MATRICES = ("mass", "damping", "stiffness")


class TailMapError(InputRejected):
    """A map file that does not say what the tail adapter needs; the message names the key."""


@dataclass(frozen=True)
class ColumnRef:
    """A column of one file: ``file`` is a key of ``TailMap.files``, ``column`` a 0-based
    number or a header name."""

    file: str
    column: int | str


@dataclass(frozen=True)
class FileSpec:
    """Format of one column file.

    Attributes
    ----------
    format : {'whitespace', 'csv'}
    header : bool
        The first line that is not a comment names the columns.
    comment : str
        Lines starting with it are skipped ("" for none).
    strip : str
        Characters replaced by blanks before splitting (OpenFOAM vectors: ``"()"``).
    time_column : int or str
        This file's time column, used to join its rows with the other files' rows.
    path : str
        Path relative to the first file's folder ("" for the first file itself).
    """

    format: str = "whitespace"
    header: bool = False
    comment: str = "#"
    strip: str = ""
    time_column: int | str = 0
    path: str = ""


@dataclass(frozen=True)
class TailMap:
    """What the files hold and how to turn it into samples and a run description.

    Attributes
    ----------
    files : dict of str to FileSpec
        In map order; the first is the file given on the command line.
    columns : dict of str to tuple of ColumnRef
        ``q`` and ``force`` (required), ``qdot`` and ``qddot`` (optional), n_modes each.
    offsets, scales, signs : dict of str to ndarray, shape (n_modes,)
        Per channel; ``value = sign * scale * (raw - offset)``.
    time_scale : float
        Multiplies the time column to give seconds.
    rows_per_step : {'one', 'last'}
        ``last``: rows repeat the time (inner iterations) and the last one of each time counts.
    time_tolerance : float
        Times closer than this are the same step [s].
    run : dict
        RunInfo fields (``run_id``, ``modes``, ``dt`` optional, flight condition, ``source``).
    structure : dict of str to ndarray, shape (n_modes, n_modes)
        ``mass`` [kg], ``damping`` [kg/s], ``stiffness`` [N/m], generalized.
    """

    files: dict[str, FileSpec]
    columns: dict[str, tuple[ColumnRef, ...]]
    offsets: dict[str, np.ndarray]
    scales: dict[str, np.ndarray]
    signs: dict[str, np.ndarray]
    time_scale: float = 1.0
    rows_per_step: str = "one"
    time_tolerance: float = 1e-12
    run: dict = field(default_factory=dict)
    structure: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def time_column(self) -> ColumnRef:
        first = next(iter(self.files))
        return ColumnRef(first, self.files[first].time_column)

    @property
    def n_modes(self) -> int:
        return len(self.columns["q"])


def preset_names() -> list[str]:
    """Names of the bundled presets."""
    folder = resources.files("flutterscope.adapters").joinpath("presets")
    return sorted(
        entry.name[: -len(".toml")] for entry in folder.iterdir() if entry.name.endswith(".toml")
    )


def load_tail_map(path: str | Path) -> TailMap:
    """Read and validate a map file (with its preset, if it names one)."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise TailMapError(f"{path}: not valid TOML: {error}") from None
    try:
        return tail_map_from_dict(document)
    except TailMapError as error:
        raise TailMapError(f"{path}: {error}") from None


def tail_map_from_dict(document: dict) -> TailMap:
    """A :class:`TailMap` from the parsed TOML ``document`` (its preset merged under it)."""
    if "preset" in document:
        document = _merged(_preset(document["preset"]), document)
    files = _files(document.get("files"))
    columns = {
        channel: tuple(_column_ref(entry, files, f"columns.{channel}") for entry in entries)
        for channel, entries in _table(document, "columns").items()
    }
    unknown = set(columns) - set(CHANNELS)
    if unknown:
        raise TailMapError(f"columns: expected keys among {CHANNELS}; found {sorted(unknown)}")
    for channel in REQUIRED_CHANNELS:
        if channel not in columns:
            raise TailMapError(f"columns.{channel}: required, but the map does not name it")
    n_modes = len(columns["q"])
    for channel, references in columns.items():
        if len(references) != n_modes:
            raise TailMapError(
                f"columns.{channel}: expected {n_modes} columns (as many as columns.q), "
                f"found {len(references)}"
            )
    scales_table = _table(document, "scales")
    offsets = {c: _vector(document, "offsets", c, n_modes, 0.0) for c in columns}
    scales = {c: _vector(document, "scales", c, n_modes, 1.0) for c in columns}
    signs = {c: _vector(document, "signs", c, n_modes, 1.0) for c in columns}
    for channel, sign in signs.items():
        if not np.all(np.abs(sign) == 1.0):
            raise TailMapError(f"signs.{channel}: expected +1 or -1 each; found {sign.tolist()}")
    rows_per_step = document.get("rows_per_step", "one")
    if rows_per_step not in ROWS_PER_STEP:
        raise TailMapError(
            f"rows_per_step: expected one of {ROWS_PER_STEP}; found {rows_per_step!r}"
        )
    tail_map = TailMap(
        files=files,
        columns=columns,
        offsets=offsets,
        scales=scales,
        signs=signs,
        time_scale=_positive(scales_table.get("time", 1.0), "scales.time"),
        rows_per_step=rows_per_step,
        time_tolerance=_positive(document.get("time_tolerance", 1e-12), "time_tolerance"),
        run=_run(document, n_modes),
        structure=_structure(document, n_modes),
    )
    # the flight condition and structure now, not when the first sample is published
    tail_run_info(tail_map, **{key: value for key, value in _LATER_FIELDS.items()
                               if key not in tail_map.run})
    return tail_map


def tail_run_info(tail_map: TailMap, **fields):
    """The RunInfo of the map's ``[run]`` and ``[structure]``, checked as the service checks
    every RunInfo (:func:`flutterscope.wire.codec.validate_info`).

    Parameters
    ----------
    tail_map : TailMap
    **fields
        RunInfo fields over the map's (``run_id``, ``dt`` [s], ``source``, ``model_name``).

    Raises
    ------
    TailMapError
        A value the codec refuses (a flight condition with ``dynamic_pressure`` other than
        ``density * velocity**2 / 2``, a number not > 0, not finite); the message names the
        map's key (``run.dynamic_pressure``, ``structure.mass``).
    """
    from flutterscope.adapters.solver import run_info
    from flutterscope.wire.codec import RejectedMessage, validate_info

    try:
        return validate_info(run_info(**{**tail_map.run, **fields}, **tail_map.structure))
    except RejectedMessage as rejection:
        raise TailMapError(_in_map_terms(rejection.detail)) from None


def _in_map_terms(detail: str) -> str:
    # "RunInfo: RunCondition.velocity: ..." or "RunInfo.dt: ...": the map's key instead
    def key(match: re.Match) -> str:
        name = match.group(1)
        return f"{'structure' if name in STRUCTURE_MATRICES else 'run'}.{name}"

    return re.sub(r"(?:RunInfo: )?(?:RunInfo|RunCondition)\.(\w+)", key, detail)


def _preset(name) -> dict:
    names = preset_names()
    if name not in names:
        raise TailMapError(f"preset: expected one of {names}; found {name!r}")
    text = resources.files("flutterscope.adapters").joinpath("presets", f"{name}.toml").read_text()
    return tomllib.loads(text)


def _merged(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merged(merged[key], value)
        else:
            merged[key] = value
    merged.pop("preset", None)
    return merged


def _table(document: dict, name: str) -> dict:
    table = document.get(name, {})
    if not isinstance(table, dict):
        raise TailMapError(f"{name}: expected a table; found {type(table).__name__}")
    return table


def _files(table) -> dict[str, FileSpec]:
    if not isinstance(table, dict) or not table:
        raise TailMapError("files: expected at least one table [files.NAME]; found none")
    files = {}
    allowed = {"format", "header", "comment", "strip", "time", "path"}
    for position, (name, entry) in enumerate(table.items()):
        if not isinstance(entry, dict):
            raise TailMapError(f"files.{name}: expected a table; found {type(entry).__name__}")
        unknown = set(entry) - allowed
        if unknown:
            raise TailMapError(
                f"files.{name}: unknown keys {sorted(unknown)}; allowed {sorted(allowed)}"
            )
        spec = FileSpec(
            format=entry.get("format", "whitespace"),
            header=bool(entry.get("header", False)),
            comment=str(entry.get("comment", "#")),
            strip=str(entry.get("strip", "")),
            time_column=entry.get("time", 0),
            path=str(entry.get("path", "")),
        )
        if spec.format not in FORMATS:
            raise TailMapError(
                f"files.{name}.format: expected one of {FORMATS}; found {spec.format!r}"
            )
        if position > 0 and not spec.path:
            raise TailMapError(f"files.{name}.path: required for every file but the first")
        _check_column(spec.time_column, f"files.{name}.time")
        files[name] = spec
    return files


def _column_ref(entry, files: dict[str, FileSpec], where: str) -> ColumnRef:
    first = next(iter(files))
    if isinstance(entry, str) and ":" in entry and entry.split(":", 1)[0] in files:
        file_name, column = entry.split(":", 1)
        column = int(column) if column.isdigit() else column
        return ColumnRef(file_name, _check_column(column, where))
    return ColumnRef(first, _check_column(entry, where))


def _check_column(column, where: str) -> int | str:
    if isinstance(column, bool) or not isinstance(column, int | str):
        raise TailMapError(f"{where}: expected a column number or name; found {column!r}")
    if isinstance(column, int) and column < 0:
        raise TailMapError(f"{where}: expected a column number >= 0; found {column}")
    return column


def _vector(document: dict, table: str, channel: str, n_modes: int, default: float) -> np.ndarray:
    value = _table(document, table).get(channel, default)
    vector = (
        np.broadcast_to(np.asarray(value, dtype=float), (n_modes,))
        if np.ndim(value) == 0
        else np.asarray(value, dtype=float)
    )
    if vector.shape != (n_modes,) or not np.all(np.isfinite(vector)):
        raise TailMapError(
            f"{table}.{channel}: expected a number or {n_modes} finite numbers; found {value!r}"
        )
    return np.array(vector)


def _positive(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise TailMapError(f"{where}: expected a number > 0; found {value!r}")
    return float(value)


def _run(document: dict, n_modes: int) -> dict:
    run = dict(_table(document, "run"))
    modes = run.setdefault("modes", [f"mode{index}" for index in range(n_modes)])
    if len(modes) != n_modes:
        raise TailMapError(f"run.modes: expected {n_modes} names (one per q column); found {modes}")
    unknown = set(run) - set(RUN_KEYS)
    if unknown:
        raise TailMapError(f"run: unknown keys {sorted(unknown)}; allowed {sorted(RUN_KEYS)}")
    for name in CONDITION_FIELDS:
        if name not in run and name != "dynamic_pressure":  # derived when absent
            raise TailMapError(f"run.{name}: required, but the map does not give it")
    for name in RUN_NUMBERS:
        value = run.get(name, 0.0)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TailMapError(f"run.{name}: expected a number; found {value!r}")
    for name in RUN_TEXTS:
        if not isinstance(run.get(name, ""), str):
            raise TailMapError(f"run.{name}: expected a string; found {run[name]!r}")
    return run


def _structure(document: dict, n_modes: int) -> dict[str, np.ndarray]:
    table = _table(document, "structure")
    structure = {}
    for name in STRUCTURE_MATRICES:
        if name not in table:
            raise TailMapError(f"structure.{name}: required ({n_modes} x {n_modes}), missing")
        matrix = np.asarray(table[name], dtype=float)
        if matrix.shape != (n_modes, n_modes) or not np.all(np.isfinite(matrix)):
            raise TailMapError(
                f"structure.{name}: expected a finite {n_modes} x {n_modes} matrix, "
                f"found shape {matrix.shape}"
            )
        structure[name] = matrix
    return structure
