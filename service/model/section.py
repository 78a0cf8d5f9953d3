"""The typical section: the pitch-plunge section of Hodges & Pierce (chapter 5) with exact
Theodorsen aerodynamics (or R.T. Jones' approximation), :mod:`flutterscope.model.theodorsen`:
in the textbook's nondimensional numbers (:func:`typical_section`) and in an engineer's
(:func:`wing_section`: metres, hertz, air at a real density).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.theodorsen import jones_function, theodorsen_function, typical_section_gaf
from flutterscope.validation import validate_number

#: The typical section's default table: dense at low k, where C(k) changes fastest.
TYPICAL_SECTION_REDUCED_FREQUENCIES = np.concatenate(
    [np.geomspace(1e-3, 0.05, 12, endpoint=False), np.linspace(0.05, 3.0, 60)]
)


LIFT_DEFICIENCY = {"exact": theodorsen_function, "jones": jones_function}
#: How a model's name says each (``info`` prints the name).
AERODYNAMICS_NAMES = {"exact": "Theodorsen's function",
                      "jones": "Jones' approximation of Theodorsen's function"}


def typical_section(
    *,
    a: float = -0.2,
    e: float = -0.1,
    mu: float = 20.0,
    r2: float = 0.24,
    sigma: float = 0.4,
    b: float = 1.0,
    omega_theta: float = 1.0,
    mass: float = 1.0,
    velocity: float = 2.0,
    theodorsen: str = "exact",
) -> AeroelasticModel:
    """Pitch-plunge typical section (Hodges & Pierce ch. 5), ``q = [h (down) [m], theta [rad]]``.

    Parameters
    ----------
    a : float
        Elastic axis aft of midchord [semichords].
    e : float
        Mass centre aft of midchord [semichords]; ``x_theta = e - a``.
    mu : float
        Mass ratio ``m / (pi rho b^2)`` [-]; it sets the density.
    r2 : float
        Squared radius of gyration about the elastic axis, ``I_theta / (m b^2)`` [-].
    sigma : float
        Frequency ratio ``omega_h / omega_theta`` [-].
    b : float
        Semichord [m], the reference length.
    omega_theta : float
        Uncoupled pitch frequency [rad/s].
    mass : float
        Mass per span ``m`` [kg/m].
    velocity : float
        Flight speed of the model's nominal condition [m/s].
    theodorsen : {'exact', 'jones'}
        Theodorsen's function from Hankel functions, or R.T. Jones' approximation.

    Returns
    -------
    AeroelasticModel
        ``M = m [[1, b x_theta], [b x_theta, b^2 r2]]``, ``K = m diag(omega_h^2,
        b^2 r2 omega_theta^2)``, no structural damping, ``Q(ik)`` of
        :func:`~flutterscope.model.theodorsen.typical_section_gaf` on
        ``TYPICAL_SECTION_REDUCED_FREQUENCIES``.
    """
    if theodorsen not in LIFT_DEFICIENCY:
        raise ValueError(
            f"parameter 'theodorsen' of typical-section: expected one of "
            f"{sorted(LIFT_DEFICIENCY)}; found {theodorsen!r}"
        )
    for name, value in (("mu", mu), ("r2", r2), ("b", b), ("omega_theta", omega_theta),
                        ("mass", mass), ("velocity", velocity), ("sigma", sigma)):
        if not value > 0:
            raise ValueError(f"parameter {name!r} of typical-section: expected a number > 0; "
                             f"found {value}")
    x_theta = e - a
    if r2 <= x_theta**2:
        raise ValueError(
            f"parameter 'r2' of typical-section: expected r2 > (e - a)^2 = {x_theta**2} (a "
            f"positive-definite mass); found {r2}"
        )
    k = TYPICAL_SECTION_REDUCED_FREQUENCIES
    omega_h = sigma * omega_theta
    return AeroelasticModel(
        name=(
            f"typical section (Hodges & Pierce): a={a:g}, e={e:g}, mu={mu:g}, r2={r2:g}, "
            f"sigma={sigma:g}, b={b:g} m, omega_theta={omega_theta:g} rad/s, "
            f"{AERODYNAMICS_NAMES[theodorsen]}"
        ),
        modes=("plunge_h", "pitch_theta"),
        mass=mass * np.array([[1.0, b * x_theta], [b * x_theta, b**2 * r2]]),
        damping=np.zeros((2, 2)),
        stiffness=mass * np.diag([omega_h**2, b**2 * r2 * omega_theta**2]),
        reference_length=b,
        velocity=velocity,
        density=mass / (np.pi * mu * b**2),  # mu = m / (pi rho b^2)
        gaf=GafTable(reduced_frequencies=k,
                     values=typical_section_gaf(k, a, b, LIFT_DEFICIENCY[theodorsen])),
    )


def wing_section(
    *,
    a: float = -0.2,
    e: float = -0.1,
    r2: float = 0.24,
    semichord: float = 0.75,
    plunge_frequency: float = 4.0,
    pitch_frequency: float = 10.0,
    mass: float = 71.3,
    density: float = 1.225,
    velocity: float = 94.25,
    theodorsen: str = "exact",
) -> AeroelasticModel:
    """The typical section in physical numbers: a wing section of 1.5 m chord, plunge at
    4 Hz and pitch at 10 Hz (uncoupled), 71.3 kg per metre of span, in sea-level air at
    94.25 m/s.

    It is Hodges & Pierce's section (``a, e, r2`` and ``sigma = 0.4`` as
    :func:`typical_section`) at the same reduced velocity ``V / (b omega_theta) = 2``, with
    the mass ratio ``mu = m / (pi rho b^2)`` at which this condition is half the flutter
    dynamic pressure of a density sweep at this velocity (flutter at 11.0 kPa, EAS 134 m/s;
    10.9 kPa, EAS 133 m/s with Jones' aerodynamics, the demo's): the textbook demo's run,
    dynamically similar, in metres and seconds.

    Parameters
    ----------
    a, e, r2 : float
        As :func:`typical_section` [semichords], [semichords], [-].
    semichord : float
        ``b`` [m], the reference length.
    plunge_frequency, pitch_frequency : float
        Uncoupled natural frequencies [Hz].
    mass : float
        Mass per span [kg/m].
    density : float
        Air density of the nominal condition [kg/m^3].
    velocity : float
        True airspeed of the nominal condition [m/s].
    theodorsen : {'exact', 'jones'}
        As :func:`typical_section`.

    Returns
    -------
    AeroelasticModel
        :func:`typical_section` with ``b = semichord``, ``omega_theta = 2 pi
        pitch_frequency``, ``sigma = plunge_frequency / pitch_frequency`` and ``mu`` from
        ``mass`` and ``density``.
    """
    for name, value, unit in (("semichord", semichord, "[m]"),
                              ("plunge_frequency", plunge_frequency, "[Hz]"),
                              ("pitch_frequency", pitch_frequency, "[Hz]"),
                              ("density", density, "[kg/m^3]"), ("mass", mass, "[kg/m]")):
        validate_number(value, f"wing-section {name}", unit)
    model = typical_section(
        a=a, e=e, r2=r2, mu=mass / (np.pi * density * semichord**2),
        sigma=plunge_frequency / pitch_frequency, b=semichord,
        omega_theta=2.0 * np.pi * pitch_frequency, mass=mass, velocity=velocity,
        theodorsen=theodorsen,
    )
    return dataclasses.replace(model, name=(
        f"wing section (Hodges & Pierce's typical section in SI): chord {2 * semichord:g} m, "
        f"plunge {plunge_frequency:g} Hz, pitch {pitch_frequency:g} Hz, {mass:g} kg/m, "
        f"air {density:g} kg/m^3 at {velocity:g} m/s, {AERODYNAMICS_NAMES[theodorsen]}"
    ))
