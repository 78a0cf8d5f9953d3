"""Flutter analysis of a model: the sweep, the solver, and the report (what the CLI runs).

``flutter_analysis`` picks the sweep (``velocity`` at the model's density, or ``density``
at the model's velocity), the solver (``pk`` on the table, or ``statespace`` on a rational
fit of it) and the branches to ignore (rigid-body modes), and returns the
:class:`~flutterscope.model.flutter.FlutterDiagram`. Without explicit bounds the sweep
starts from a default range and widens it (``DEFAULT_WIDENINGS`` times, by
``WIDENING_FACTOR`` in the swept variable) until a flutter point is found.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from flutterscope.model.aeroelastic import AeroelasticModel
from flutterscope.model.crossings import FlutterPoint
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import FlutterDiagram, WarnOnce, trace_branches
from flutterscope.model.pk import PkEigenproblem, rigid_body_modes
from flutterscope.model.rfa import (
    DEFAULT_FLUTTER_RANGE,
    HIGH_K_POWER,
    RationalFit,
    fit_minimum_state,
    fit_pade,
    fit_roger,
)
from flutterscope.model.statespace import RationalAerodynamics

METHODS = ("pk", "statespace")
SWEEPS = ("velocity", "density")
FITS = {"roger": fit_roger, "minimum-state": fit_minimum_state, "pade": fit_pade}
#: The flutter-matched fit: at most this many refits, until the flutter reduced frequency
#: changes by less than MATCH_TOLERANCE (relative).
MATCH_ITERATIONS = 4
MATCH_TOLERANCE = 1e-3
#: Points of the sweeps that find the flutter frequency to match (its root is then found to
#: 1e-4 by Brent's method whatever the number of points).
MATCH_POINTS = 41
#: Default sweeps, as multiples of the model's own velocity or density.
DEFAULT_VELOCITY_RANGE = (0.05, 3.0)
DEFAULT_DENSITY_RANGE = (0.0, 4.0)
WIDENING_FACTOR = 3.0
DEFAULT_WIDENINGS = 2
#: A rational fit worse than this (flutter-range error of some element) is reported.
FIT_WARNING_ERROR = 0.02

logger = logging.getLogger(__name__)

Progress = Callable[[float, float], None]


@dataclass(frozen=True)
class FitOptions:
    """Which rational fit of ``Q(ik)`` the state space and the simulation use (docs/method.md §2.5).

    Attributes
    ----------
    fit : {'roger', 'minimum-state', 'pade'}
    lags : tuple of float, optional
        Roger's lag roots (kept as given) or the minimum-state roots [-]; default: Roger's
        optimized from a spread over the flutter range, the minimum-state ones spread.
    n_lags : int, optional
        Roger: number of optimized lag roots (default 4); minimum-state: number of states
        (default ``max(4, n_modes)``).
    weighting : {'element', 'none'}
        :func:`flutterscope.model.rfa.fit_weights`.
    flutter_range : float
        Largest reduced frequency where flutter is sought [-].
    high_k_power : float
        The weights' fall above the flutter range (:func:`flutterscope.model.rfa.fit_weights`).
    match : 'flutter', float or None
        ``'flutter'``: exact at the flutter reduced frequency of the fit's own state space,
        found by refitting (:func:`rational_fit`); a number: exact at that ``k``; None: no
        match. Pade fits take no match.
    pade_order : int
        Pade denominator order ``n``.
    pade_numerator_order : int, optional
        Pade numerator order ``m`` (default ``n + 2``).
    """

    fit: str = "roger"
    lags: tuple[float, ...] | None = None
    n_lags: int | None = None
    weighting: str = "element"
    flutter_range: float = DEFAULT_FLUTTER_RANGE
    high_k_power: float = HIGH_K_POWER
    match: str | float | None = "flutter"
    pade_order: int = 2
    pade_numerator_order: int | None = None


#: The fit every command uses unless told otherwise.
DEFAULT_FIT = FitOptions()


def fit_table(model: AeroelasticModel, options: FitOptions = DEFAULT_FIT,
              match_frequency: float | None = None) -> RationalFit:
    """One fit of ``model.gaf`` with ``options``, matched at ``match_frequency`` when given
    (``options.match`` is not looked at).

    Parameters
    ----------
    model : AeroelasticModel
    options : FitOptions
    match_frequency : float, optional
        [-].
    """
    if options.fit not in FITS:
        raise ValueError(f"fit: expected one of {sorted(FITS)}; found {options.fit!r}")
    if options.fit == "pade":
        return fit_pade(model.gaf, denominator_order=options.pade_order,
                        numerator_order=options.pade_numerator_order)
    common = dict(weighting=options.weighting, flutter_range=options.flutter_range,
                  high_k_power=options.high_k_power, match_frequency=match_frequency)
    lags = None if options.lags is None else list(options.lags)
    if options.fit == "roger":
        extra = {} if options.n_lags is None else {"n_lags": options.n_lags}
        return fit_roger(model.gaf, lags=lags, **extra, **common)
    return fit_minimum_state(model.gaf, roots=lags, n_states=options.n_lags, **common)


def rational_fit(
    model: AeroelasticModel,
    options: FitOptions = DEFAULT_FIT,
    *,
    sweep: str = "density",
    points: int = MATCH_POINTS,
    warn_once: WarnOnce | None = None,
) -> tuple[RationalFit, FlutterDiagram | None]:
    """The rational fit of ``options``, flutter-matched when ``options.match == 'flutter'``.

    Flutter matching: fit without a match, find the flutter point of the fit's state space
    (a ``sweep`` with the default widening range), refit exact at its reduced frequency
    ``k_F = omega_F b / V_F``, and repeat until ``k_F`` moves by less than
    ``MATCH_TOLERANCE`` (at most ``MATCH_ITERATIONS`` refits). The fit then equals the table
    (its cubic spline, as p-k interpolates it) where the state space crosses zero damping,
    so its flutter point is p-k's on the same table (docs/method.md §3.2: both solve the same
    equation there). Without a flutter point, or with ``k_F`` outside the table, the
    unmatched fit is returned.

    Parameters
    ----------
    model : AeroelasticModel
    options : FitOptions
    sweep : {'velocity', 'density'}
        The sweep whose flutter point is matched (the one the caller computes).
    points : int
        Its number of points.
    warn_once : WarnOnce, optional
        Logs the warnings of all the matching sweeps, each once (a fit refitted four times
        tracks the same branches five times); default a new one for this fit.

    Returns
    -------
    fit : RationalFit
    diagram : FlutterDiagram or None
        The state-space diagram of the returned fit in that sweep (None unless matched by
        flutter, or without flutter).
    """
    if options.match != "flutter" or options.fit == "pade":
        match = None if options.match is None or isinstance(options.match, str) \
            or options.fit == "pade" else float(options.match)
        return fit_table(model, options, match), None
    warn_once = WarnOnce() if warn_once is None else warn_once
    result = fit_table(model, options)
    diagram = _statespace_diagram(model, result.aerodynamics, sweep, points, warn_once)
    k = model.gaf.reduced_frequencies
    for _ in range(MATCH_ITERATIONS):
        flutter = diagram.flutter
        if flutter is None:
            logger.info("no state-space flutter in the %s sweep: the fit is not matched", sweep)
            break
        target = reduced_frequency(flutter, model.reference_length)
        if not k[0] <= target <= k[-1]:
            logger.info("flutter reduced frequency %.4g outside the table: the fit is not "
                        "matched", target)
            break
        if result.matched_frequency is not None and \
                abs(target - result.matched_frequency) <= MATCH_TOLERANCE * target:
            break
        result = fit_table(model, options, target)
        diagram = _statespace_diagram(model, result.aerodynamics, sweep, points, warn_once)
    return result, diagram


def reduced_frequency(flutter: FlutterPoint, reference_length: float) -> float:
    """``k = omega b / V`` of a flutter point [-].

    Parameters
    ----------
    flutter : FlutterPoint
        Its frequency [rad/s] and velocity [m/s].
    reference_length : float
        ``b`` [m].
    """
    return flutter.frequency * reference_length / flutter.velocity


def _statespace_diagram(model: AeroelasticModel, aerodynamics: RationalAerodynamics,
                        sweep: str, points: int, warn_once: WarnOnce) -> FlutterDiagram:
    factory = lambda: statespace_eigenproblem(  # noqa: E731
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length)
    return _widening_sweep(model, factory, sweep, None, None, points, None, warn_once)


def sweep_conditions(
    model: AeroelasticModel, sweep: str, start: float, stop: float, points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and density arrays of a sweep.

    Parameters
    ----------
    model : AeroelasticModel
        Supplies the constant density (velocity sweep) or velocity (density sweep).
    sweep : {'velocity', 'density'}
    start, stop : float
        Bounds of the swept variable [m/s] or [kg/m^3].
    points : int
        Number of points, >= 2.

    Returns
    -------
    velocity, density : ndarray, shape (points,)
        [m/s], [kg/m^3].
    """
    if points < 2:
        raise ValueError(f"points: expected an integer >= 2; found {points}")
    if not stop > start:
        raise ValueError(f"stop: expected a sweep end above its start {start}; found {stop}")
    swept = np.linspace(start, stop, points)
    if sweep == "velocity":
        if start <= 0:
            raise ValueError(f"start: expected a velocity > 0 [m/s]; found {start}")
        return swept, np.full(points, model.density)
    elif sweep == "density":
        if start < 0:
            raise ValueError(f"start: expected a density >= 0 [kg/m^3]; found {start}")
        return np.full(points, model.velocity), swept
    else:
        raise ValueError(f"sweep: expected one of {SWEEPS}; found {sweep!r}")


def flutter_analysis(
    model: AeroelasticModel,
    *,
    method: str = "pk",
    sweep: str = "velocity",
    start: float | None = None,
    stop: float | None = None,
    points: int = 100,
    fit: str | FitOptions = "roger",
    progress: Progress | None = None,
) -> FlutterDiagram:
    """Flutter diagram of ``model`` over a velocity or density sweep.

    Parameters
    ----------
    model : AeroelasticModel
    method : {'pk', 'statespace'}
        p-k on the tabulated ``Q(ik)``, or the exact eigenvalues of the aeroelastic state
        space of a rational fit of it (docs/method.md §3.1).
    sweep : {'velocity', 'density'}
        Velocity at the model's density [m/s], or density at the model's velocity [kg/m^3].
    start, stop : float, optional
        Bounds of the swept variable; both or neither. Without them the default range is
        widened until flutter is found (module docstring).
    points : int
        Number of sweep points.
    fit : str or FitOptions
        The rational fit used by ``statespace``: a :data:`FITS` name (with the default
        options: weighted, flutter-matched in this sweep) or the options.
    progress : callable ``(velocity, density) -> None``, optional
        Called after every eigenproblem solve of the returned diagram.
    """
    if (start is None) != (stop is None):
        raise ValueError("give both bounds of the sweep or neither")
    warn_once = WarnOnce()  # the analysis's warnings, once each over all its sweeps
    if method not in METHODS:
        raise ValueError(
            f"method: expected one of {METHODS}; found {method!r}"
        )
    if method == "pk":
        factory = lambda: PkEigenproblem(  # noqa: E731
            model.mass, model.damping, model.stiffness, model.gaf, model.reference_length,
            warn_once=warn_once)
        return _widening_sweep(model, factory, sweep, start, stop, points, progress, warn_once)
    options = fit if isinstance(fit, FitOptions) else replace(DEFAULT_FIT, fit=fit)
    if options.fit not in FITS:
        raise ValueError(
            f"fit: expected one of {sorted(FITS)}; found {options.fit!r}"
        )
    result, _ = rational_fit(model, options, sweep=sweep, points=min(points, MATCH_POINTS),
                             warn_once=warn_once)
    warn_if_fit_is_off(result, "state-space flutter results follow the fit, compare with "
                               "--method pk")
    aerodynamics = result.aerodynamics
    factory = lambda: statespace_eigenproblem(  # noqa: E731
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length)
    return _widening_sweep(model, factory, sweep, start, stop, points, progress, warn_once)


def _widening_sweep(model, eigenproblem_factory, sweep, start, stop, points, progress,
                    warn_once: WarnOnce):
    """The sweep of :func:`flutter_analysis` with one eigenproblem (module docstring)."""
    if start is None:
        scale = model.velocity if sweep == "velocity" else model.density
        low, high = DEFAULT_VELOCITY_RANGE if sweep == "velocity" else DEFAULT_DENSITY_RANGE
        bounds = [(low * scale, high * scale * WIDENING_FACTOR**n)
                  for n in range(DEFAULT_WIDENINGS + 1)]
    else:
        bounds = [(start, stop)]
    # The structure's roots and its rigid-body modes do not depend on the sweep's bounds.
    start_eigenvalues = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    ignore = rigid_body_modes(model)
    for sweep_start, sweep_stop in bounds:
        velocity, density = sweep_conditions(model, sweep, sweep_start, sweep_stop, points)
        eigenproblem = eigenproblem_factory()
        if progress is not None:
            eigenproblem = _reporting(eigenproblem, progress)
        diagram = trace_branches(eigenproblem, velocity, density, start_eigenvalues,
                                 ignore=ignore, warn_once=warn_once)
        if diagram.flutter is not None:
            break
    return diagram


def warn_if_fit_is_off(result: RationalFit, consequence: str) -> None:
    """Warn, naming the worst element, when a rational fit misses its table by more than
    :data:`FIT_WARNING_ERROR` in the flutter range (``RationalFit.flutter_range_error``):
    what is built on it (a state space, a simulation) is exact for the fit, not for the
    table.

    Parameters
    ----------
    result : RationalFit
        The fit and its error per element.
    consequence : str
        What follows from the misfit, appended to the warning.
    """
    error = result.flutter_range_error
    worst = np.unravel_index(np.argmax(error), error.shape)
    if error[worst] > FIT_WARNING_ERROR:
        matched = ("" if result.matched_frequency is None
                   else f", matched exactly at k = {result.matched_frequency:.4g}")
        logger.warning("%s fit of Q(ik) is off by up to %.1f %% for k <= %g (element %s%s); "
                       "%s", result.method, 100 * error[worst], result.flutter_range,
                       tuple(int(i) for i in worst), matched, consequence)


def _reporting(eigenproblem, progress: Progress):
    def reporting(velocity: float, density: float):
        result = eigenproblem(velocity, density)
        progress(velocity, density)
        return result

    return reporting


def diagram_report(diagram: FlutterDiagram, *, method: str, sweep: str) -> dict[str, Any]:
    """The ``flutterscope flutter --json`` document of a diagram (docs/commands.md, flutter).

    ``{"method", "sweep", "flutter": {"velocity", "density", "dynamic_pressure",
    "frequency", "mode", "kind"} or None, "points": [{"velocity", "density",
    "dynamic_pressure", "modes": [{"frequency", "damping_ratio"}]}]}``; frequencies in
    rad/s, damping ratio positive when stable; ``kind`` "flutter" or "divergence" (a real
    root, frequency 0: :class:`~flutterscope.model.crossings.FlutterPoint`).

    Parameters
    ----------
    diagram : FlutterDiagram
    method, sweep : str
        Copied into the document as given (the solver and the swept variable).
    """
    flutter = diagram.flutter
    return {
        "method": method,
        "sweep": sweep,
        "flutter": None if flutter is None else {
            "velocity": flutter.velocity,
            "density": flutter.density,
            "dynamic_pressure": flutter.dynamic_pressure,
            "frequency": flutter.frequency,
            "mode": flutter.mode,
            "kind": flutter.kind,
        },
        "points": diagram_points(diagram),
    }


def diagram_points(diagram: FlutterDiagram,
                   damping_interval: tuple[np.ndarray, np.ndarray] | None = None,
                   frequency_interval: tuple[np.ndarray, np.ndarray] | None = None,
                   ) -> list[dict[str, Any]]:
    """The ``points`` of a ``--json`` document (``flutter``, and ``analyze`` with the
    intervals): ``[{"velocity", "density", "dynamic_pressure", "modes": [{"frequency",
    "damping_ratio"[, "damping_ratio_interval": [low, high]][, "frequency_interval": [low,
    high]]}]}]``.

    Parameters
    ----------
    diagram : FlutterDiagram
        Its velocity, density and dynamic pressure [m/s], [kg/m^3], [Pa], shape (n_points,),
        frequency and damping ratio [rad/s], [-], shape (n_points, n_modes).
    damping_interval : (ndarray, ndarray), optional
        ``(low, high)`` of each damping ratio, each shape (n_points, n_modes) [-].
    frequency_interval : (ndarray, ndarray), optional
        ``(low, high)`` of each frequency, each shape (n_points, n_modes) [rad/s].
    """
    points = []
    for index in range(len(diagram.velocity)):
        modes = [{"frequency": float(f), "damping_ratio": float(g)}
                 for f, g in zip(diagram.frequency[index], diagram.damping_ratio[index],
                                 strict=True)]
        for key, interval in (("damping_ratio_interval", damping_interval),
                              ("frequency_interval", frequency_interval)):
            if interval is None:
                continue
            for mode, low, high in zip(modes, *(edge[index] for edge in interval),
                                       strict=True):
                mode[key] = [float(low), float(high)]
        points.append({
            "velocity": float(diagram.velocity[index]),
            "density": float(diagram.density[index]),
            "dynamic_pressure": float(diagram.dynamic_pressure[index]),
            "modes": modes,
        })
    return points
