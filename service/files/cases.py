"""Built-in aeroelastic cases: a registry of named model builders with typed parameters.

- ``typical-section``: the pitch-plunge section of Hodges & Pierce (chapter 5),
  :func:`flutterscope.model.section.typical_section`, in the textbook's nondimensional
  numbers.
- ``wing-section``: the same section in metres, hertz and sea-level air (the demo's, which
  sets ``theodorsen=jones``), :func:`flutterscope.model.section.wing_section`.
- ``bah``: the BAH wing at Mach 0.2 (MSC Nastran SOL 145 QHH, pyNastran's BSD-licensed
  ``models/aero/bah_plane``), bundled in ``files/data/bah_m02.json``.
- ``agard-445.6``: the AGARD 445.6 weakened wing, four plate modes and doublet-lattice
  forces (:mod:`flutterscope.model.wing445`), its table cached in the user cache
  (:mod:`flutterscope.files.cache`).
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources

import numpy as np
from flutterscope.files.cache import cached_arrays
from flutterscope.files.modelfile import model_from_dict
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.section import typical_section, wing_section
from flutterscope.validation import validate_number

#: Bumped whenever the AGARD build changes in a way its cache key does not show.
AGARD_BUILD_VERSION = 2


@dataclass(frozen=True)
class Case:
    """A named built-in model.

    Attributes
    ----------
    name : str
    description : str
        One line for ``flutterscope cases``.
    build : callable ``(**parameters) -> AeroelasticModel``
        Keyword-only parameters with defaults; the type of each default is the parameter's.
    """

    name: str
    description: str
    build: Callable[..., AeroelasticModel]

    @property
    def defaults(self) -> dict[str, float | str]:
        """Parameter names and default values, read from ``build``'s signature."""
        return {
            name: parameter.default
            for name, parameter in inspect.signature(self.build).parameters.items()
        }


def bah_wing() -> AeroelasticModel:
    """The BAH wing at Mach 0.2 from the package data (Nastran SOL 145 QHH, SI units)."""
    text = resources.files("flutterscope.files").joinpath("data/bah_m02.json").read_text()
    return model_from_dict(json.loads(text))


def agard_445_6(*, mach: float = 0.901, density: float = 0.0) -> AeroelasticModel:
    """The AGARD 445.6 weakened wing at a Mach number (:mod:`flutterscope.model.wing445`).

    Parameters
    ----------
    mach : float
        Mach number of the doublet-lattice table, in [0, 1).
    density : float
        Air density [kg/m^3]; 0 takes the experiment's at this Mach number (one of
        :data:`flutterscope.model.wing445.EXPERIMENT`'s), and another Mach number needs one.

    Returns
    -------
    AeroelasticModel
        Four modes; the velocity is Mach times the tunnel's speed of sound (the measured
        flutter speed at the experiment's Mach numbers).
    """
    from flutterscope.model import wing445

    validate_number(mach, "mach", "[-]", allow_zero=True, below=1.0)
    measurement = wing445.measurement_at(mach)
    if density == 0.0:
        if measurement is None:
            raise ValueError(
                f"density: expected a value [kg/m^3] for Mach {mach:g}, which is not one of "
                f"the experiment's ({', '.join(f'{m.mach:g}' for m in wing445.EXPERIMENT)}); "
                f"found none")
        density = measurement.density
    validate_number(density, "density", "[kg/m^3]")
    key = {"version": AGARD_BUILD_VERSION, "mach": mach, "grid": wing445.GRID,
           "k": wing445.REDUCED_FREQUENCIES.tolist(), "b": wing445.ROOT_SEMICHORD,
           "planform": repr(wing445.PLANFORM), "material": repr(wing445.MATERIAL),
           "section": wing445.NACA_65A004.tolist()}

    def build() -> dict:
        modes = wing445.wing_modes()
        gaf = wing445.wing_gaf(modes, mach)
        return {"frequencies": modes.frequencies, "generalized_mass": modes.generalized_mass,
                "coefficients": modes.coefficients, "mass": np.array(modes.mass),
                "gaf": gaf.values}

    arrays = cached_arrays("agard-445.6", key, build)
    modes = wing445.PlateModes(planform=wing445.PLANFORM, frequencies=arrays["frequencies"],
                               generalized_mass=arrays["generalized_mass"],
                               coefficients=arrays["coefficients"],
                               mass=float(arrays["mass"]))
    gaf = GafTable(reduced_frequencies=wing445.REDUCED_FREQUENCIES.copy(), values=arrays["gaf"])
    velocity = mach * wing445.speed_of_sound(mach)
    return wing445.wing_model(modes, gaf, mach, density, velocity)


CASES: dict[str, Case] = {
    case.name: case
    for case in (
        Case(
            "typical-section",
            "pitch-plunge section, Theodorsen aerodynamics (Hodges & Pierce ch. 5)",
            typical_section,
        ),
        Case(
            "wing-section",
            "the typical section in SI: 1.5 m chord, 4 / 10 Hz, sea-level air at 94 m/s "
            "(p-k flutter 10.09 kPa, 128.3 m/s; the demo's, with Jones' aerodynamics, "
            "10.88 kPa along 94 m/s, EAS 133 m/s)",
            wing_section,
        ),
        Case(
            "bah",
            "BAH wing, 10 modes, Nastran QHH at Mach 0.2 (p-k flutter 394.15 m/s, 3.178 Hz; "
            "Nastran's SOL 145 PK 394.03 m/s)",
            bah_wing,
        ),
        Case(
            "agard-445.6",
            "AGARD 445.6 weakened wing, 4 plate modes, doublet lattice (panelaero); "
            "density 0: the experiment's",
            agard_445_6,
        ),
    )
}


def build_case(name: str, overrides: Mapping[str, str] | None = None) -> AeroelasticModel:
    """Build a registered case, with parameters given as text (``--set key=value``).

    Parameters
    ----------
    name : str
        A key of ``CASES``.
    overrides : mapping of str to str, optional
        Parameter values as text, parsed with the type of the parameter's default.

    Raises
    ------
    ValueError
        Unknown case or parameter, or a value that does not parse as the parameter's type.
    """
    if name not in CASES:
        raise ValueError(f"unknown case {name!r}; the built-in cases are {sorted(CASES)}")
    case = CASES[name]
    defaults = case.defaults
    parameters: dict[str, float | str] = {}
    for key, text in (overrides or {}).items():
        if key not in defaults:
            raise ValueError(
                f"case {name!r} has no parameter {key!r}; its parameters are "
                f"{sorted(defaults) or 'none'}"
            )
        if isinstance(defaults[key], str):
            parameters[key] = str(text)
        else:
            try:
                parameters[key] = float(text)
            except ValueError:
                raise ValueError(
                    f"parameter {key!r} of case {name!r}: expected a number; found {text!r}"
                ) from None
    return case.build(**parameters)
