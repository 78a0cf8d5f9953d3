"""The checks every layer applies to the numbers it is given: one message style throughout.

A failed check raises ``ValueError`` whose message names the field, says what was expected
and what was found: ``dt: expected a finite number > 0 [s]; found -1.0``.
"""

from __future__ import annotations

import math

import numpy as np


class InputRejected(ValueError):
    """An input flutterscope refuses (a message, a model or map file, a run id), its message
    one line that says why: the command line says that line, not a traceback. The modules
    that read such inputs derive their errors from it; a plain ``ValueError`` stays a
    traceback (a bug, or a check without words yet)."""


def validate_number(value: float, name: str, unit: str, *, allow_zero: bool = False,
                    below: float | None = None) -> float:
    """``value`` as a float when it is finite and > 0 (>= 0 with ``allow_zero``), and
    < ``below`` when given.

    Parameters
    ----------
    value : float
    name : str
        The field named in the message.
    unit : str
        Its unit, e.g. ``[m/s]``.
    allow_zero : bool
        Whether 0 is allowed.
    below : float, optional
        Exclusive upper bound.
    """
    number = _as_float(value)
    # math, not numpy: a ufunc on one float costs more than the rest of the check, and
    # Samples runs it once per received sample.
    if not (math.isfinite(number) and (number >= 0 if allow_zero else number > 0)
            and (below is None or number < below)):
        bound = ">= 0" if allow_zero else "> 0"
        if below is not None:
            bound = f"in [0, {below:g})" if allow_zero else f"in (0, {below:g})"
        raise ValueError(f"{name}: expected a finite number {bound} {unit}; found {value!r}")
    return number


def validate_fraction(value: float, name: str, *, allow_zero: bool = False) -> float:
    """``value`` as a float when it is in (0, 1] (a relaxation or forgetting factor), or in
    [0, 1] with ``allow_zero`` (a share that may be none).

    Parameters
    ----------
    value : float
        [-].
    name : str
        The field named in the message.
    allow_zero : bool
        Accept 0.
    """
    number = _as_float(value)
    low = 0 <= number if allow_zero else 0 < number
    if not (low and number <= 1):  # NaN fails too
        bounds = "[0, 1]" if allow_zero else "(0, 1]"
        raise ValueError(f"{name}: expected a finite number in {bounds} [-]; found {value!r}")
    return number


def validate_count(value: int, name: str, *, minimum: int = 1) -> int:
    """``value`` as an int when it is an integer (not a bool) >= ``minimum``.

    Parameters
    ----------
    value : int
        An iteration cap, a number of samples, ...
    name : str
        The field named in the message.
    minimum : int
        The smallest value allowed.
    """
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}; found {value!r}")
    return int(value)


def _as_float(value: object) -> float:
    """``float(value)`` for a real number (Python's or numpy's), NaN for anything else, so
    the caller's range check rejects it.

    Not a number here: a bool, a string (``float("1")`` would pass the check and fail later,
    where the value is used; the command line parses its options before), a Decimal, an
    array."""
    if type(value) is float:  # the common case first: Samples checks its dt once a block
        return value
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        return float("nan")
    return float(value)
