"""Reading and writing the JSON model file (``schemas/model.schema.json``).

The JSON Schema checks the structure (keys, types, at least 4 reduced frequencies, unique
mode names), its failures said in the house form (``density: expected a number > 0; found
-1.0``); this module checks what a schema cannot: that every matrix is
``n_modes x n_modes`` with ``n_modes = len(modes)``, one ``Q`` matrix per reduced
frequency, all numbers finite, the mass symmetric positive-definite, the stiffness
non-negative (eigenvalues of its symmetric part ``>= -tol``) and the reduced frequencies
strictly increasing. Every defect raises one :class:`ModelFileError` whose message names
the field, e.g.
``gaf.real[3]: expected a 2x2 matrix; found 2x3``.
"""

from __future__ import annotations

import json
import math
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.statespace import validate_gaf_table
from flutterscope.validation import InputRejected

#: Relative tolerance of the symmetry and non-negativity checks.
MATRIX_TOLERANCE = 1e-9


class ModelFileError(InputRejected):
    """A model file that cannot be read or breaks the format; the message names the field."""


@cache
def model_schema() -> dict[str, Any]:
    """The JSON Schema of the model file, from the ``flutterscope.schemas`` package data."""
    text = resources.files("flutterscope.schemas").joinpath("model.schema.json").read_text()
    return json.loads(text)


@cache
def model_validator() -> jsonschema.Draft202012Validator:
    """The validator of :func:`model_schema`, built once: building it (checking the schema,
    compiling its keywords) costs more than validating a small model."""
    return jsonschema.Draft202012Validator(model_schema())


def load_model(path: str | Path) -> AeroelasticModel:
    """Read and validate a model file.

    Parameters
    ----------
    path : str or Path
        JSON model file (``schemas/model.schema.json``).

    Raises
    ------
    ModelFileError
        The file is missing, not JSON, or breaks the format (message names the field).
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text())
    except OSError as error:
        raise ModelFileError(f"{path}: cannot read the model file ({error.strerror})") from None
    except UnicodeDecodeError as error:  # found by fuzzing: a binary file is no model file
        raise ModelFileError(
            f"{path}: expected JSON text (UTF-8); found byte {error.object[error.start]:#04x} "
            f"at offset {error.start}, which is not UTF-8"
        ) from None
    except json.JSONDecodeError as error:
        raise ModelFileError(
            f"{path}: not valid JSON at line {error.lineno} column {error.colno}: {error.msg}"
        ) from None
    return model_from_dict(document)


def save_model(model: AeroelasticModel, path: str | Path) -> None:
    """Write ``model`` as a model file (indented JSON) at ``path``.

    Parameters
    ----------
    model : AeroelasticModel
    path : str or Path
    """
    Path(path).write_text(json.dumps(model_to_dict(model), indent=1) + "\n")


def model_to_dict(model: AeroelasticModel) -> dict[str, Any]:
    """The JSON document of ``model`` (plain lists and floats).

    Parameters
    ----------
    model : AeroelasticModel

    Returns
    -------
    dict
        The layout of ``schemas/model.schema.json``.
    """
    document: dict[str, Any] = {
        "name": model.name,
        "modes": list(model.modes),
        "mass": model.mass.tolist(),
        "damping": model.damping.tolist(),
        "stiffness": model.stiffness.tolist(),
        "reference_length": float(model.reference_length),
        "velocity": float(model.velocity),
        "density": float(model.density),
    }
    if model.mach is not None:
        document["mach"] = float(model.mach)
    document["gaf"] = {
        "reduced_frequencies": model.gaf.reduced_frequencies.tolist(),
        "real": model.gaf.values.real.tolist(),
        "imag": model.gaf.values.imag.tolist(),
    }
    return document


def model_from_dict(document: Any) -> AeroelasticModel:
    """Validate a parsed model document and build the model.

    Parameters
    ----------
    document : object
        The parsed JSON (``schemas/model.schema.json``).

    Returns
    -------
    AeroelasticModel

    Raises
    ------
    ModelFileError
        On the first defect found, naming the field.
    """
    error = jsonschema.exceptions.best_match(model_validator().iter_errors(document))
    if error is not None:
        raise ModelFileError(_schema_failure(error))
    modes = tuple(document["modes"])
    n_modes = len(modes)
    mass = _matrix(document["mass"], "mass", n_modes)
    damping = _matrix(document["damping"], "damping", n_modes)
    stiffness = _matrix(document["stiffness"], "stiffness", n_modes)
    _check_mass(mass)
    _check_stiffness(stiffness)
    for name in ("reference_length", "velocity", "density", "mach"):
        if name in document and not math.isfinite(document[name]):
            raise ModelFileError(f"{name}: expected a finite number; found {document[name]}")
    gaf = document["gaf"]
    reduced_frequencies = np.asarray(gaf["reduced_frequencies"], dtype=float)
    parts = []
    for part in ("real", "imag"):
        matrices = gaf[part]
        if len(matrices) != len(reduced_frequencies):
            raise ModelFileError(
                f"gaf.{part}: expected {len(reduced_frequencies)} matrices (one per reduced "
                f"frequency); found {len(matrices)}"
            )
        parts.append(np.array([
            _matrix(matrix, f"gaf.{part}[{index}]", n_modes)
            for index, matrix in enumerate(matrices)
        ]))
    gaf_table = GafTable(reduced_frequencies=reduced_frequencies, values=parts[0] + 1j * parts[1])
    try:
        # The rule of every GAF table (finite, strictly increasing reduced frequencies), in
        # one place; its fields are named as in the file (gaf.reduced_frequencies).
        validate_gaf_table(gaf_table, n_modes)
    except ValueError as error:
        raise ModelFileError(str(error)) from None
    return AeroelasticModel(
        name=document["name"],
        modes=modes,
        mass=mass,
        damping=damping,
        stiffness=stiffness,
        reference_length=float(document["reference_length"]),
        velocity=float(document["velocity"]),
        density=float(document["density"]),
        gaf=gaf_table,
        mach=float(document["mach"]) if "mach" in document else None,
    )


#: JSON Schema's type names as the messages say them.
_TYPE_NAMES = {"number": "a number", "integer": "an integer", "string": "a string",
               "array": "an array", "object": "an object", "boolean": "true or false",
               "null": "null"}


def _json_kind(value: Any) -> str:
    """What a parsed JSON value is, in the words of :data:`_TYPE_NAMES`."""
    if isinstance(value, bool):
        return _TYPE_NAMES["boolean"]
    if isinstance(value, (int, float)):
        return _TYPE_NAMES["number"]
    return {str: "a string", list: "an array", dict: "an object"}.get(type(value), "null")


def _shown(value: Any) -> str:
    """``value`` as JSON, cut short: a whole matrix in a message helps nobody."""
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _schema_failure(error: jsonschema.ValidationError) -> str:
    """One JSON Schema failure as ``field: expected ...; found ...``; a kind of failure not
    translated keeps jsonschema's own words after the field."""
    field, rule, value = _field_name(error.absolute_path), error.validator, error.validator_value
    found = error.instance
    if rule == "required":
        missing = next(key for key in value if key not in found)
        where = f"{field}.{missing}" if field != "model" else missing
        return f"{where}: expected a value (a required key); found none"
    if rule == "type":
        names = [value] if isinstance(value, str) else value
        expected = " or ".join(_TYPE_NAMES.get(name, name) for name in names)
        return f"{field}: expected {expected}; found {_shown(found)} ({_json_kind(found)})"
    if rule in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        sign = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=",
                "exclusiveMaximum": "<"}[rule]
        return f"{field}: expected a number {sign} {value:g}; found {found!r}"
    if rule == "enum":
        return (f"{field}: expected one of {', '.join(_shown(item) for item in value)}; found "
                f"{_shown(found)}")
    if rule == "minItems":
        return (f"{field}: expected at least {value} item{'s' if value != 1 else ''}; found "
                f"{len(found)}")
    if rule == "uniqueItems":
        repeated = [item for index, item in enumerate(found) if item in found[:index]]
        if repeated:  # (jsonschema's equality is not Python's for every value)
            return f"{field}: expected each item once; found {_shown(repeated[0])} more than once"
    return f"{field}: {error.message}"


def _field_name(path) -> str:
    name = ""
    for element in path:
        name += f"[{element}]" if isinstance(element, int) else f".{element}"
    return name.lstrip(".") or "model"


def _matrix(rows: list, field: str, n_modes: int) -> np.ndarray:
    lengths = [len(row) for row in rows]
    if len(rows) != n_modes or set(lengths) != {n_modes}:
        found = f"{len(rows)}x{lengths[0]}" if len(set(lengths)) == 1 else (
            f"{len(rows)} rows of lengths {lengths}"  # in row order: the bad row is findable
        )
        raise ModelFileError(f"{field}: expected a {n_modes}x{n_modes} matrix; found {found}")
    matrix = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(matrix))
    if len(bad):
        row, column = bad[0]
        raise ModelFileError(
            f"{field}[{row}][{column}]: expected a finite number; found {matrix[row, column]}"
        )
    return matrix


def _check_mass(mass: np.ndarray) -> None:
    asymmetry = np.max(np.abs(mass - mass.T))
    if asymmetry > MATRIX_TOLERANCE * np.max(np.abs(mass)):
        raise ModelFileError(f"mass: expected a symmetric matrix; found |M - M^T| = {asymmetry:g}")
    try:
        np.linalg.cholesky(mass)
    except np.linalg.LinAlgError:
        smallest = np.linalg.eigvalsh(mass).min()
        raise ModelFileError(
            f"mass: expected a positive-definite matrix; found smallest eigenvalue {smallest:g}"
        ) from None


def _check_stiffness(stiffness: np.ndarray) -> None:
    eigenvalues = np.linalg.eigvalsh(0.5 * (stiffness + stiffness.T))
    tolerance = MATRIX_TOLERANCE * max(np.max(np.abs(eigenvalues)), 1.0)
    if eigenvalues.min() < -tolerance:
        raise ModelFileError(
            f"stiffness: expected non-negative eigenvalues; found {eigenvalues.min():g}"
        )
