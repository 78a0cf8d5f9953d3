"""Import a Nastran SOL 145 (flutter) analysis as an aeroelastic model.

What the model needs and where a Nastran run keeps it:

- ``Q(ik)``: the generalized aerodynamic matrices ``QHH`` that ``OUTPUT4 QHH`` writes to a
  formatted (ASCII) OP4 file, one ``n x n`` complex matrix per Mach number and reduced
  frequency, in the order of the deck's ``MKAERO1``/``MKAERO2`` cards (each ``MKAERO1``:
  Mach outer, ``k`` inner). Nastran's ``QHH`` multiplies the dynamic pressure, as ``Q`` of
  the model file does: it is taken as is.
- mass and stiffness: ``MHH`` and ``KHH`` (and ``BHH``) from the OP4 when it holds them,
  else the f06's real eigenvalue table (the generalized mass and stiffness of each mode,
  the table of the modes used in the dynamic analysis when printed); no damping then.
- ``b = REFC / 2`` from the ``AERO`` card (or ``AEROS``), the density ``RHOREF`` times the
  density ratio and the velocities of the ``FLUTTER`` card of the Mach number, with its
  ``FLFACT`` lists.

The readers are small and cover what SOL 145 writes: bulk data in free, small or large
field format with ``INCLUDE``; formatted OP4 of real or complex, dense or sparse (non-BIGMAT)
matrices; the f06's ``R E A L   E I G E N V A L U E S`` and ``FLUTTER  SUMMARY`` tables.
Every defect raises :class:`NastranError`, whose message names the card, matrix or table.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.validation import InputRejected

#: Two Mach numbers or reduced frequencies closer than this (relative) are the same.
SAME = 1e-9
#: The FLUTTER methods whose third FLFACT list holds velocities.
PK_METHODS = {"PK", "PKNL", "PKS", "PKNLS"}
#: The SOL names and numbers of the flutter solution; SOL 200 (optimization) may run one too.
FLUTTER_SOLUTIONS = {"145", "SEFLUTTR"}
OPTIMIZATION_SOLUTIONS = {"200", "DESOPT"}
#: Text of an f06 (Nastran's printed output) that no bulk data deck holds.
F06_MARKERS = ("N A S T R A N", "FLUTTER  SUMMARY", "E I G E N V A L U E S")

logger = logging.getLogger(__name__)


class NastranError(InputRejected):
    """A Nastran file that lacks what the import needs; the message names the card."""


# --------------------------------------------------------------------------- bulk data


@dataclass
class BulkData:
    """The cards of a deck.

    Attributes
    ----------
    cards : dict of str to list of list of str
        Card name -> its cards in the deck's order, each the list of its data fields
        (continuations appended; the name and continuation markers left out).
    case_control : list of str
        The executive and case control lines before ``BEGIN BULK``, upper case.
    """

    cards: dict[str, list[list[str]]] = field(default_factory=dict)
    case_control: list[str] = field(default_factory=list)

    def all(self, name: str) -> list[list[str]]:
        return self.cards.get(name, [])


def _split_line(line: str) -> tuple[str, list[str], bool]:
    """``(first field, data fields, large)`` of one physical line of bulk data."""
    if "," in line:
        fields = [item.strip() for item in line.split(",")]
        return fields[0], (fields[1:9] + [""] * 8)[:8], False
    line = line.expandtabs(8).ljust(80)
    first = line[:8].strip()
    if first.endswith("*") or first.startswith("*"):
        return first, [line[8 + 16 * i: 24 + 16 * i].strip() for i in range(4)], True
    return first, [line[8 + 8 * i: 16 + 8 * i].strip() for i in range(8)], False


def parse_bulk(text: str, read_include=None, include_base: Path | None = None) -> BulkData:
    """The cards of a Nastran deck.

    Parameters
    ----------
    text : str
        The deck: executive and case control (kept as lines) up to ``BEGIN BULK``, then bulk
        data; a text without ``BEGIN BULK`` is all bulk data (an included file).
    read_include : callable, optional
        ``read_include(path) -> str`` for ``INCLUDE 'path'`` lines; without it they fail.
    include_base : Path, optional
        The folder relative include paths start from.

    Returns
    -------
    BulkData
    """
    bulk = BulkData()
    lines = text.splitlines()
    in_bulk = not any(line.strip().upper().startswith("BEGIN BULK") for line in lines)
    current: list[str] | None = None
    for raw in _expand_includes(lines, read_include, include_base):
        line = raw.split("$", 1)[0].rstrip()
        upper = line.strip().upper()
        if not in_bulk:
            if upper.startswith("BEGIN BULK"):
                in_bulk = True
            elif upper:
                bulk.case_control.append(upper)
            continue
        if not upper:
            continue
        if upper.startswith("ENDDATA"):
            break
        first, data, _ = _split_line(line)
        if first == "" or first.startswith(("+", "*")):
            if current is None:
                raise NastranError(f"bulk data: expected a card before the continuation "
                                   f"line; found {raw.strip()!r}")
            current.extend(data)
            continue
        name = first.upper().rstrip("*")
        current = list(data)
        bulk.cards.setdefault(name, []).append(current)
    return bulk


def _expand_includes(lines, read_include, base):
    for line in lines:
        stripped = line.strip()
        if stripped.upper().startswith("INCLUDE"):
            match = re.match(r"INCLUDE\s*'([^']+)'", stripped, flags=re.IGNORECASE)
            if match is None or read_include is None:
                raise NastranError(f"INCLUDE: expected INCLUDE 'file'; found {stripped!r}")
            path = Path(match.group(1))
            if base is not None and not path.is_absolute():
                path = base / path
            included = read_include(path).splitlines()
            yield from _expand_includes(included, read_include, path.parent)
        else:
            yield line


def nastran_number(text: str, what: str) -> float:
    """A Nastran real: ``1.5``, ``.2``, ``10.``, ``1.E5``, ``1.-3`` (implicit exponent).

    Parameters
    ----------
    text : str
        The field (``D`` exponents read as ``E``).
    what : str
        The card and field, named in the error.
    """
    value = text.strip().upper().replace("D", "E")
    value = re.sub(r"(?<=[0-9.])([+-])(\d+)$", r"E\1\2", value)
    try:
        return float(value)
    except ValueError:
        raise NastranError(f"{what}: expected a number; found {text.strip()!r}") from None


def _integer(text: str, what: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise NastranError(f"{what}: expected an integer; found {text.strip()!r}") from None


def mkaero_points(bulk: BulkData) -> list[tuple[float, float]]:
    """``(Mach, k)`` of every aerodynamic matrix, in the order Nastran computes them.

    Each ``MKAERO1`` gives its Mach numbers (outer) times its reduced frequencies (inner);
    each ``MKAERO2`` its pairs; the cards in the deck's order, ``MKAERO1`` first.

    Parameters
    ----------
    bulk : BulkData
    """
    points = []
    for number, card in enumerate(bulk.all("MKAERO1"), start=1):
        machs = [nastran_number(item, f"MKAERO1 {number}: Mach") for item in card[:8] if item]
        ks = [nastran_number(item, f"MKAERO1 {number}: k") for item in card[8:16] if item]
        if not machs or not ks:
            raise NastranError(f"MKAERO1 {number}: expected Mach numbers and reduced "
                               f"frequencies on a continuation; found {len(machs)} and "
                               f"{len(ks)}")
        points.extend((mach, k) for mach in machs for k in ks)
    for number, card in enumerate(bulk.all("MKAERO2"), start=1):
        values = [nastran_number(item, f"MKAERO2 {number}") for item in card if item]
        points.extend(zip(values[0::2], values[1::2], strict=False))
    if not points:
        raise NastranError("MKAERO1: expected the Mach numbers and reduced frequencies of "
                           "QHH (MKAERO1 or MKAERO2); found none")
    return points


def flfact(bulk: BulkData, sid: int) -> list[float]:
    """The values of ``FLFACT sid``, its ``F1 THRU FNF NF [FMID]`` form expanded.

    Parameters
    ----------
    bulk : BulkData
    sid : int
        The card's set number.
    """
    for card in bulk.all("FLFACT"):
        if card and card[0] and _integer(card[0], "FLFACT") == sid:
            items = [item for item in card[1:] if item]
            what = f"FLFACT {sid}"
            if len(items) >= 4 and items[1].upper() == "THRU":
                first, last = (nastran_number(items[i], what) for i in (0, 2))
                count = _integer(items[3], what)
                middle = nastran_number(items[4], what) if len(items) > 4 else None
                if count < 2:
                    return [first]
                if middle is None:
                    return list(np.linspace(first, last, count))
                i = np.arange(1, count + 1)
                weight_first = (last - middle) * (count - i)
                weight_last = (middle - first) * (i - 1)
                return list((first * weight_first + last * weight_last)
                            / (weight_first + weight_last))
            return [nastran_number(item, what) for item in items]
    raise NastranError(f"FLFACT {sid}: expected the card (a FLUTTER card names it); found none")


@dataclass(frozen=True)
class FlightData:
    """What the deck says of the flight.

    Attributes
    ----------
    reference_length : float
        ``b = REFC / 2`` [m].
    density : float
        ``RHOREF`` times the FLUTTER card's first density ratio [kg/m^3].
    velocities : tuple of float
        The FLUTTER card's velocities [m/s], sorted, signs dropped.
    method : str
        The FLUTTER card's method (PK, K, ...).
    """

    reference_length: float
    density: float
    velocities: tuple[float, ...]
    method: str


def flight_data(bulk: BulkData, mach: float) -> FlightData:
    """``b = REFC/2``, ``RHOREF`` times the density ratio and the velocities of the first
    ``FLUTTER`` card whose Mach list holds ``mach``.

    Parameters
    ----------
    bulk : BulkData
    mach : float

    Returns
    -------
    FlightData
    """
    aero = bulk.all("AERO")
    aeros = bulk.all("AEROS")
    if aero:
        refc = aero[0][2]
        rhoref = nastran_number(aero[0][3], "AERO: RHOREF") if aero[0][3] else 1.0
        velocity = nastran_number(aero[0][1], "AERO: VELOCITY") if aero[0][1] else 0.0
        card = "AERO"
    elif aeros:
        refc, rhoref, velocity, card = aeros[0][2], 1.0, 0.0, "AEROS"
    else:
        raise NastranError("AERO: expected an AERO (or AEROS) card with the reference chord "
                           "REFC; found none")
    if not refc:
        raise NastranError(f"{card}: expected the reference chord REFC; found none")
    reference_length = nastran_number(refc, f"{card}: REFC") / 2.0
    if not reference_length > 0:
        raise NastranError(f"{card}: expected a positive REFC; found {2 * reference_length}")
    found = []
    for card_fields in bulk.all("FLUTTER"):
        sid = card_fields[0]
        method = card_fields[1].upper() or "L"
        dens, machs, rfreq = (_integer(card_fields[i], f"FLUTTER {sid}") for i in (2, 3, 4))
        mach_values = flfact(bulk, machs)
        found.extend(mach_values)
        if not any(abs(value - mach) <= SAME * max(1.0, abs(mach)) for value in mach_values):
            continue
        ratio = flfact(bulk, dens)[0]
        if method in PK_METHODS:
            velocities = tuple(sorted({abs(value) for value in flfact(bulk, rfreq)}))
        elif velocity > 0:
            velocities = (velocity,)
        else:
            raise NastranError(f"FLUTTER {sid}: expected method PK (velocities in FLFACT "
                               f"{rfreq}) or AERO's VELOCITY; found method {method} and none")
        return FlightData(reference_length, rhoref * ratio, velocities, method)
    raise NastranError(f"FLUTTER: expected a card at Mach {mach:g}; found "
                       + (f"Mach {', '.join(f'{m:g}' for m in found)}" if found else "none"))


# --------------------------------------------------------------------------- OP4


def parse_op4(text: str) -> list[tuple[str, np.ndarray]]:
    """The matrices of a formatted (ASCII) OP4 file, in the file's order.

    Parameters
    ----------
    text : str

    Returns
    -------
    list of (str, ndarray)
        ``(name, matrix)``, complex for types 3 and 4, shape ``(n_rows, n_columns)``.
    """
    lines = text.splitlines()
    matrices = []
    position = 0
    while position < len(lines):
        header = lines[position]
        if not header.strip():
            position += 1
            continue
        position += 1
        try:
            n_columns, n_rows, _form, kind = (int(header[8 * i: 8 * i + 8]) for i in range(4))
        except ValueError:
            raise NastranError(f"OP4: expected a formatted (ASCII) matrix header at line "
                               f"{position}; found {header[:40].strip()!r}") from None
        name = header[32:40].strip()
        match = re.search(r"(\d+)[EeDd](\d+)\.\d+", header[40:])
        per_line, width = (int(match.group(1)), int(match.group(2))) if match else (5, 16)
        if n_rows < 0:
            raise NastranError(f"{name}: expected a dense or sparse OP4 matrix; found the "
                               f"BIGMAT form (write it without BIGMAT)")
        if kind not in (1, 2, 3, 4):
            raise NastranError(f"{name}: expected OP4 type 1-4; found {kind}")
        is_complex = kind in (3, 4)
        matrix = np.zeros((n_rows, n_columns), dtype=complex if is_complex else float)
        while True:
            if position >= len(lines):
                raise NastranError(f"{name}: expected the OP4 matrix's end record; found the "
                                   f"end of the file")
            record = lines[position].split()
            position += 1
            column, row, n_words = (int(item) for item in record[:3])
            n_lines = -(-n_words // per_line)
            numbers = []
            for line in lines[position: position + n_lines]:
                numbers.extend(float(line[i: i + width].replace("D", "E"))
                               for i in range(0, len(line.rstrip()), width))
            position += n_lines
            if column > n_columns:
                break
            values = np.asarray(numbers[:n_words])
            if is_complex:
                values = values[0::2] + 1j * values[1::2]
            matrix[row - 1: row - 1 + len(values), column - 1] = values
        matrices.append((name, matrix))
    return matrices


# --------------------------------------------------------------------------- f06


def parse_real_eigenvalues(text: str) -> tuple[np.ndarray, np.ndarray]:
    """Generalized mass and stiffness of each mode from the f06's real eigenvalue table.

    The table of the modes used in the dynamic analysis when the f06 prints one, else the
    last one printed.

    Parameters
    ----------
    text : str
        The f06.

    Returns
    -------
    (ndarray, ndarray)
        Generalized mass and generalized stiffness, one per mode.
    """
    lines = text.splitlines()
    starts = [i for i, line in enumerate(lines) if "R E A L   E I G E N V A L U E S" in line]
    if not starts:
        raise NastranError("f06: expected a REAL EIGENVALUES table (the generalized mass "
                           "and stiffness); found none")
    actual = [i for i in starts if "ACTUAL MODES USED" in lines[i + 1]]
    start = actual[0] if actual else starts[-1]
    rows = []
    for line in lines[start + 1:]:
        items = line.split()
        if len(items) == 7 and items[0].isdigit():
            rows.append([float(item) for item in items[2:]])
        elif rows:
            break
    if not rows:
        raise NastranError("f06: expected rows in the REAL EIGENVALUES table; found none")
    table = np.asarray(rows)
    return table[:, 3], table[:, 4]


@dataclass(frozen=True)
class FlutterSummary:
    """One ``FLUTTER  SUMMARY`` block of an f06: one root (``POINT``) at one Mach number.

    Attributes
    ----------
    point : int
        Nastran's root number.
    mach, density_ratio : float
    velocity, damping, frequency_hz, kfreq : ndarray, shape (n,)
        Each row's velocity, ``g = 2 Re p / Im p`` (positive unstable), frequency [Hz] and
        reduced frequency.
    """

    point: int
    mach: float
    density_ratio: float
    velocity: np.ndarray
    damping: np.ndarray
    frequency_hz: np.ndarray
    kfreq: np.ndarray


def parse_flutter_summaries(text: str) -> list[FlutterSummary]:
    """Every ``FLUTTER  SUMMARY`` block of an f06.

    Parameters
    ----------
    text : str
        The f06.

    Returns
    -------
    list of FlutterSummary
    """
    lines = text.splitlines()
    summaries = []
    header = re.compile(r"POINT\s*=\s*(\d+)\s+MACH NUMBER\s*=\s*(\S+)\s+DENSITY RATIO\s*=\s*(\S+)")
    for i, line in enumerate(lines):
        match = header.search(line)
        if match is None or "FLUTTER  SUMMARY" not in "".join(lines[max(0, i - 3): i]):
            continue
        rows = []
        for row in lines[i + 1:]:
            items = row.split()
            if len(items) == 7:
                try:
                    rows.append([float(item) for item in items])
                    continue
                except ValueError:
                    pass
            if rows:
                break
        if rows:
            table = np.asarray(rows)
            summaries.append(FlutterSummary(int(match.group(1)), float(match.group(2)),
                                            float(match.group(3)), table[:, 2], table[:, 3],
                                            table[:, 4], table[:, 0]))
    return summaries


def summary_flutter_point(summaries: list[FlutterSummary], mach: float,
                          threshold: float = 1e-3) -> dict | None:
    """The lowest velocity where one of Nastran's oscillatory roots' g crosses zero upward.

    Roots at zero frequency (real roots, e.g. rigid-body pairs) and roots whose g never
    exceeds ``threshold`` in size (round-off of an aerodynamically uncoupled mode) are not
    flutter. The crossing is interpolated linearly between the table's two velocities.

    Parameters
    ----------
    summaries : list of FlutterSummary
    mach : float
        The Mach number of the summaries to search.
    threshold : float
        The smallest ``|g|`` on either side of a crossing that counts.

    Returns
    -------
    dict or None
        ``{"velocity", "frequency_hz", "point"}``, or None without a crossing.
    """
    best = None
    for summary in summaries:
        if abs(summary.mach - mach) > SAME * max(1.0, mach):
            continue
        g, v, f = summary.damping, summary.velocity, summary.frequency_hz
        for j in range(len(v) - 1):
            if not (g[j] < 0 <= g[j + 1] and f[j] > 0 and f[j + 1] > 0):
                continue
            if max(abs(g[j]), abs(g[j + 1])) < threshold:
                continue
            t = -g[j] / (g[j + 1] - g[j])
            velocity = v[j] + t * (v[j + 1] - v[j])
            if best is None or velocity < best["velocity"]:
                best = {"velocity": float(velocity),
                        "frequency_hz": float(f[j] + t * (f[j + 1] - f[j])),
                        "point": summary.point}
            break
    return best


# --------------------------------------------------------------------------- the model


def build_model(bulk: BulkData, qhh: list[np.ndarray], mass: np.ndarray, stiffness: np.ndarray,
                damping: np.ndarray | None = None, *, mach: float | None = None,
                name: str = "Nastran") -> AeroelasticModel:
    """The aeroelastic model of a deck at one Mach number.

    Parameters
    ----------
    bulk : BulkData
        The deck (``MKAERO1``, ``AERO``, ``FLUTTER``, ``FLFACT``).
    qhh : list of ndarray, each (n, n) complex
        The OP4's ``QHH`` matrices in the file's order (one per ``MKAERO`` point).
    mass, stiffness : ndarray, shape (n,) or (n, n)
        Generalized mass and stiffness (a vector: the diagonal).
    damping : ndarray, shape (n, n), optional
        Generalized damping; zero without it.
    mach : float, optional
        The Mach number; may be left out when the deck has one.
    name : str
        The start of the model's name.

    Returns
    -------
    AeroelasticModel
        ``velocity``: the highest of the flutter velocities; the table sorted by ``k``.
    """
    points = mkaero_points(bulk)
    machs = sorted({round(m, 12) for m, _ in points})
    listed = ", ".join(f"{m:g}" for m in machs)
    if mach is None:
        if len(machs) > 1:
            raise NastranError(f"--mach: expected one of the deck's Mach numbers {listed} "
                               f"(MKAERO1); found none")
        mach = machs[0]
    if not any(abs(m - mach) <= SAME * max(1.0, mach) for m in machs):
        raise NastranError(f"--mach: expected one of the deck's Mach numbers {listed} "
                           f"(MKAERO1); found {mach:g}")
    if len(qhh) != len(points):
        raise NastranError(f"QHH: expected {len(points)} matrices (one per MKAERO1 Mach "
                           f"number and reduced frequency); found {len(qhh)}")
    mass = np.diag(mass) if np.ndim(mass) == 1 else np.asarray(mass, dtype=float)
    stiffness = (np.diag(stiffness) if np.ndim(stiffness) == 1
                 else np.asarray(stiffness, dtype=float))
    n = mass.shape[0]
    for index, matrix in enumerate(qhh):
        if matrix.shape != (n, n):
            raise NastranError(f"QHH: expected {n} x {n} matrices (the {n} modes of the "
                               f"mass); found {matrix.shape[0]} x {matrix.shape[1]} at "
                               f"matrix {index}")
    if stiffness.shape != (n, n):
        raise NastranError(f"stiffness: expected {n} x {n} (the mass's); found "
                           f"{stiffness.shape[0]} x {stiffness.shape[1]}")
    damping = np.zeros((n, n)) if damping is None else np.asarray(damping, dtype=float)
    if damping.shape != (n, n):
        raise NastranError(f"BHH: expected {n} x {n} (the mass's); found "
                           f"{damping.shape[0]} x {damping.shape[1]}")
    selected = sorted((k, matrix) for (m, k), matrix in zip(points, qhh, strict=True)
                      if abs(m - mach) <= SAME * max(1.0, mach))
    ks = np.array([k for k, _ in selected])
    if np.any(np.diff(ks) <= SAME * ks[1:]):
        raise NastranError(f"MKAERO1: expected each reduced frequency once at Mach {mach:g}; "
                           f"found {', '.join(f'{k:g}' for k in ks)}")
    flight = flight_data(bulk, mach)
    frequencies = np.sqrt(np.clip(np.diag(stiffness) / np.diag(mass), 0, None)) / (2 * math.pi)
    modes = tuple(f"m{i + 1}_{hz:.4g}Hz" for i, hz in enumerate(frequencies))
    return AeroelasticModel(
        name=f"{name}: Nastran QHH at Mach {mach:g}, {n} modes",
        modes=modes, mass=mass, damping=damping, stiffness=stiffness,
        reference_length=flight.reference_length, velocity=max(flight.velocities),
        density=flight.density,
        gaf=GafTable(ks, np.array([matrix for _, matrix in selected])), mach=float(mach),
    )


def check_solution(bulk: BulkData) -> None:
    """Refuse a deck whose executive control asks for a solution other than flutter, and warn
    of structural damping the case control selects, which the import leaves out.

    Parameters
    ----------
    bulk : BulkData

    Raises
    ------
    NastranError
        ``SOL`` is neither 145 (``SEFLUTTR``) nor 200 (a design optimization, which may run
        a flutter analysis: warned).
    """
    for line in bulk.case_control:
        match = re.match(r"SOL\s+(\w+)", line)
        if match is None:
            continue
        solution = match.group(1)
        if solution in OPTIMIZATION_SOLUTIONS:
            logger.warning("SOL %s: a design optimization; read as the flutter analysis it runs "
                           "(its QHH, FLUTTER and FLFACT)", solution)
        elif solution not in FLUTTER_SOLUTIONS:
            raise NastranError(f"SOL: expected 145 (SEFLUTTR, the flutter solution); found "
                               f"{solution}")
    for line in bulk.case_control:
        match = re.match(r"SDAMP\s*(?:\([^)]*\))?\s*=\s*(\w+)", line)
        if match is not None:
            logger.warning("SDAMP = %s: structural damping (TABDMP1 %s) is not imported: the "
                           "model has none but BHH's (when the OP4 holds it), so its damping "
                           "is lower than Nastran's", match.group(1), match.group(1))
            return


def _read(path: Path, what: str) -> str:
    try:
        return Path(path).read_text(errors="replace")
    except OSError as error:
        raise NastranError(f"{what}: cannot read {path} ({error.strerror})") from None


def read_deck(path: str | Path) -> BulkData:
    """The bulk data of the deck at ``path``, its ``INCLUDE`` files read beside it.

    Parameters
    ----------
    path : str or Path
    """
    path = Path(path)
    text = _read(path, "deck")
    content = "\n".join(line.split("$", 1)[0] for line in text.splitlines())
    if any(marker in content for marker in F06_MARKERS):
        raise NastranError(f"deck: expected a bulk data deck (BEGIN BULK and its cards); found "
                           f"Nastran's printed output in {path} (an f06: give it with --f06)")
    return parse_bulk(text, lambda p: _read(p, "INCLUDE"), path.parent)


def import_nastran(deck: str | Path, *, op4: str | Path | None = None,
                   f06: str | Path | None = None, mach: float | None = None
                   ) -> AeroelasticModel:
    """Read a Nastran SOL 145 run (deck, OP4 of ``QHH``, f06) as an aeroelastic model.

    Parameters
    ----------
    deck : str or Path
        The bulk data file (``.bdf``/``.dat``), with its includes beside it.
    op4 : str or Path, optional
        The formatted OP4 of ``QHH`` (``OUTPUT4 QHH``); default: the deck's name with
        ``.op4``. ``MHH``, ``KHH`` and ``BHH`` in it are used when there.
    f06 : str or Path, optional
        The f06 with the real eigenvalue table; default: the deck's name with ``.f06``
        (read only when the OP4 lacks ``MHH`` or ``KHH``).
    mach : float, optional
        The Mach number of the table; needed when the deck has several.

    Raises
    ------
    NastranError
        One line naming the card, matrix or table that is missing or wrong.
    """
    deck = Path(deck)
    bulk = read_deck(deck)
    check_solution(bulk)
    op4 = Path(op4) if op4 is not None else deck.with_suffix(".op4")
    if not op4.is_file():
        raise NastranError(f"QHH: expected the OP4 file that OUTPUT4 QHH writes ({op4}); "
                           f"found none (give it with --op4)")
    matrices = parse_op4(_read(op4, "OP4"))
    qhh = [matrix for name, matrix in matrices if name.upper() == "QHH"]
    if not qhh:
        names = sorted({name for name, _ in matrices})
        raise NastranError(f"QHH: expected the matrix in {op4}; found "
                           + (", ".join(names) if names else "no matrix"))
    named = {name.upper(): matrix.real for name, matrix in matrices}
    if "MHH" in named and "KHH" in named:
        mass, stiffness, damping = named["MHH"], named["KHH"], named.get("BHH")
    else:
        f06 = Path(f06) if f06 is not None else deck.with_suffix(".f06")
        mass, stiffness = parse_real_eigenvalues(_read(f06, "f06"))
        damping = None
        n = qhh[0].shape[0]
        if len(mass) != n:
            raise NastranError(f"f06: expected {n} modes in the REAL EIGENVALUES table (QHH "
                               f"is {n} x {n}); found {len(mass)}")
    return build_model(bulk, qhh, mass, stiffness, damping, mach=mach, name=deck.name)
