"""Predictions at given points and the flutter point matched to an atmosphere: what
``analyze --dynamic-pressures`` and ``--atmosphere altitude=ALT_M`` ask of a run's
estimator, beside the tracker's own grid (:mod:`flutterscope.online.tracker`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from flutterscope.ident.data import RunCondition


@dataclass(frozen=True)
class PointPrediction:
    """The predicted modes at one dynamic pressure (:func:`predict_points`).

    Attributes
    ----------
    dynamic_pressure : float
        [Pa].
    frequency, damping_ratio : ndarray, shape (n_modes,)
        Of each structural branch, in structural mode order [rad/s], [-].
    damping_ratio_low, damping_ratio_high : ndarray, shape (n_modes,)
        95 % interval of each damping ratio [-].
    frequency_low, frequency_high : ndarray, shape (n_modes,)
        95 % interval of each frequency [rad/s].
    """

    dynamic_pressure: float
    frequency: np.ndarray
    damping_ratio: np.ndarray
    damping_ratio_low: np.ndarray
    damping_ratio_high: np.ndarray
    frequency_low: np.ndarray
    frequency_high: np.ndarray


def predict_points(estimator, condition: RunCondition, grid: np.ndarray,
                   dynamic_pressures, sweep: str = "density") -> tuple[PointPrediction, ...]:
    """The modes ``estimator`` predicts at ``dynamic_pressures``, exactly (no interpolation).

    The branches are tracked over ``grid`` with the points merged in, from ``q2 = 0``
    (where they are the structure's own modes), so mode ``j`` is the branch the tracker's
    flutter diagram calls ``j``.

    Parameters
    ----------
    estimator : fitted force model (``RunTracker.estimator_`` or ``converged_estimator_``)
    condition : RunCondition
        The run's.
    grid : ndarray, shape (n_points,)
        The tracker's grid [Pa], increasing from 0.
    dynamic_pressures : array_like, shape (n_requested,)
        [Pa], each > 0.
    sweep : {'density', 'velocity'}
        Along what (the tracker's ``settings.sweep``).

    Returns
    -------
    tuple of PointPrediction
        In the order asked; empty when the model is not identifiable (or predicts nothing
        else than its current condition, as the coupled model).
    """
    from flutterscope.ident.prediction import predict

    requested = np.asarray(dynamic_pressures, dtype=float).reshape(-1)
    if not np.all(np.isfinite(requested) & (requested > 0)):
        raise ValueError(f"dynamic_pressures: expected values > 0 [Pa]; found {requested}")
    if not hasattr(estimator, "eigenproblem") or not estimator.identifiable_:
        return ()
    merged = np.union1d(grid, requested)
    prediction = predict(estimator, condition, merged, sweep=sweep)
    if not prediction.identifiable:
        return ()
    index = np.searchsorted(merged, requested)
    return tuple(
        PointPrediction(
            dynamic_pressure=float(merged[i]),
            frequency=prediction.frequency[i],
            damping_ratio=prediction.damping_ratio[i],
            damping_ratio_low=prediction.damping_ratio_low[i],
            damping_ratio_high=prediction.damping_ratio_high[i],
            frequency_low=prediction.frequency_low[i],
            frequency_high=prediction.frequency_high[i],
        )
        for i in index
    )


@dataclass(frozen=True)
class MatchedFlutterPoint:
    """The flutter point of a flight at one altitude of the ISA troposphere
    (:func:`matched_flutter_point`): the velocity sweep at that altitude's density.

    Attributes
    ----------
    altitude : float
        Geopotential [m].
    density : float
        The ISA density there [kg/m^3].
    velocity, dynamic_pressure : float
        Where the flutter branch's damping ratio crosses zero [m/s], [Pa].
    interval : (float, float) or None
        95 % interval of the dynamic pressure [Pa]; None when not finite.
    frequency : float
        [rad/s].
    mode : int
        The branch that goes unstable.
    """

    altitude: float
    density: float
    velocity: float
    dynamic_pressure: float
    interval: tuple[float, float] | None
    frequency: float
    mode: int


def matched_flutter_point(estimator, condition: RunCondition, grid: np.ndarray,
                          altitude: float) -> MatchedFlutterPoint | None:
    """Where ``estimator`` predicts flutter for a flight at ``altitude`` [m] of the ISA
    troposphere (:func:`~flutterscope.model.atmosphere.isa_density`): along the velocity at
    that density, the atmosphere-matched point of a fixed altitude.

    Valid for the rational model only (its lags are in reduced frequency) and as far as the
    aerodynamics do not change with the Mach number
    (:data:`~flutterscope.online.settings.VELOCITY_SWEEP_CAVEAT`).

    Parameters
    ----------
    estimator : fitted RationalModel (``RunTracker.estimator_`` or ``converged_estimator_``)
    condition : RunCondition
        The run's.
    grid : ndarray, shape (n_points,)
        Dynamic pressures to look for the crossing on [Pa], increasing from 0 (the
        tracker's); the point itself is located by root finding between two of them.
    altitude : float
        Geopotential altitude [m], in ``[0, 11000]``.

    Returns
    -------
    MatchedFlutterPoint or None
        None when the model is not identifiable or no branch crosses on ``grid``.
    """
    from flutterscope.ident.prediction import predict
    from flutterscope.ident.rational import RationalModel
    from flutterscope.model.atmosphere import isa_density

    if not isinstance(estimator, RationalModel):
        raise ValueError(f"estimator: expected the rational model for a flight at another "
                         f"density (only its lags are in reduced frequency); found "
                         f"{type(estimator).__name__}")
    density = isa_density(altitude)
    if not estimator.identifiable_:
        return None
    prediction = predict(estimator, condition, grid, sweep="velocity", sweep_density=density,
                         damping_intervals=False)
    if not prediction.identifiable or prediction.flutter_dynamic_pressure is None:
        return None
    low, high = prediction.flutter_low, prediction.flutter_high
    return MatchedFlutterPoint(
        altitude=float(altitude), density=density, velocity=float(prediction.flutter_velocity),
        dynamic_pressure=float(prediction.flutter_dynamic_pressure),
        interval=(float(low), float(high)) if np.isfinite(low + high) else None,
        frequency=float(prediction.flutter_frequency), mode=int(prediction.flutter_mode),
    )
