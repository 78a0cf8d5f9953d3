"""A tracker's estimator read as records (docs/method.md §8.1): its current modes at the
run's own condition, matched to the last ones (:func:`current_modes`), its prediction on the
tracker's grid before the stop decision (:func:`predicted_record`; the prediction itself is
:func:`~flutterscope.ident.prediction.predict`, §7.4-7.5), and along what that prediction
varies the run's condition, in words (:func:`sweep_text`, §3.5).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from flutterscope.ident.data import RunCondition
from flutterscope.model.flutter import WarnOnce
from flutterscope.model.statespace import modal_properties
from flutterscope.model.tracking import matched_roots
from flutterscope.online.records import PredictionRecord


def current_modes(estimator, previous: np.ndarray) -> np.ndarray:
    """Eigenvalues of the identified system at the run's own condition, one per mode.

    Cheaper than a tracked prediction (one eigenproblem): the oscillatory roots are matched
    to ``previous`` (:func:`~flutterscope.model.tracking.matched_roots`). The tracker
    passes the current modes of its last identifiable prediction since
    the estimator (re)started, or the structure's own modes before one.

    Parameters
    ----------
    estimator : fitted, identifiable estimator
    previous : ndarray of complex, shape (n_modes,)
        The roots to match [1/s].

    Returns
    -------
    ndarray of complex, shape (n_modes,)
        [1/s]; NaN where fewer oscillatory roots than modes were found.
    """
    from flutterscope.ident.mimo import CoupledMimo

    if isinstance(estimator, CoupledMimo):  # the current condition only
        return matched_roots(estimator.current_modes().eigenvalue, previous)
    condition = estimator.condition_
    return matched_roots(estimator.eigenproblem()(condition.velocity, condition.density)[0],
                         previous)


def sweep_text(condition: RunCondition, record: PredictionRecord) -> str:
    """Along what ``record`` predicts from the run's ``condition``, in words: "at the run's
    velocity 78.6 m/s with the density varied" or "at the run's density 1.225 kg/m^3 with
    the velocity varied", and the flutter point's varied quantity when it has one."""
    at_flutter = record.flutter_condition(condition)
    if record.sweep == "density":
        text = f"at the run's velocity {condition.velocity:.4g} m/s with the density varied"
        return text if at_flutter is None else text + f": rho = {at_flutter[1]:.4g} kg/m^3"
    text = f"at the run's density {condition.density:.4g} kg/m^3 with the velocity varied"
    return text if at_flutter is None else text + f": V = {at_flutter[0]:.4g} m/s"


def predicted_record(estimator, condition: RunCondition, grid: np.ndarray,
                     previous: np.ndarray, *, step: int, time: float, model_name: str,
                     warn_once: WarnOnce | None = None,
                     sweep: str = "density") -> PredictionRecord:
    """The prediction of ``estimator`` on ``grid`` after sample ``step`` at ``time`` [s], before
    the stop decision: ``converged`` False and ``reason`` the identification's; when it
    predicted, what the prediction says of itself (a static divergence below its flutter
    point, :func:`~flutterscope.ident.prediction.divergence_text`), else empty. For a model
    that predicts nothing else (coupled), its current modes, matched to ``previous`` as
    :func:`current_modes` does.
    ``warn_once`` logs the prediction's warnings and ``sweep`` says what the grid varies
    (:func:`~flutterscope.ident.prediction.predict`)."""
    n_modes = condition.n_modes
    no_grid = np.zeros((0, n_modes))
    unidentified = PredictionRecord(
        step=step, time=time, model_name=model_name, dynamic_pressure=np.zeros(0),
        damping_ratio=no_grid, frequency=no_grid, damping_ratio_low=no_grid,
        damping_ratio_high=no_grid, frequency_low=no_grid, frequency_high=no_grid,
        flutter_dynamic_pressure=None, flutter_interval=None,
        flutter_frequency=None, flutter_mode=None, current_frequency=np.zeros(0),
        current_damping_ratio=np.zeros(0), identifiable=False, converged=False,
        reason=estimator.reason_, sweep=sweep,
    )
    from flutterscope.ident.estimator import ForceModel
    from flutterscope.ident.prediction import divergence_text, predict

    if not isinstance(estimator, ForceModel):  # the coupled MIMO
        unidentified = replace(unidentified,
                               reason="this model describes the current condition only")
        if estimator.identifiable_:  # no prediction, but its current modes are known
            frequency, damping_ratio = modal_properties(current_modes(estimator, previous))
            unidentified = replace(unidentified, current_frequency=frequency,
                                   current_damping_ratio=damping_ratio)
        return unidentified
    if not estimator.identifiable_:
        return unidentified
    prediction = predict(estimator, condition, grid, warn_once=warn_once, sweep=sweep)
    if not prediction.identifiable:
        return replace(unidentified, reason=prediction.reason)
    return _record(prediction, step=step, time=time, model_name=model_name,
                   reason=divergence_text(prediction))


def followed_record(estimator, condition: RunCondition, previous: PredictionRecord,
                    reference_roots: np.ndarray, *, step: int, time: float,
                    model_name: str) -> PredictionRecord | None:
    """The flutter point of ``estimator`` after sample ``step`` at ``time`` [s], found again
    near ``previous``'s (:func:`~flutterscope.ident.prediction.predict_flutter_point`), as
    a record with ``flutter_point_only`` and no grid, before the stop decision; its current
    modes matched to ``reference_roots``, as :func:`current_modes` does. None where the
    point is not followed (no earlier one, a velocity sweep, a coupled or unidentifiable
    model, or the search's own reasons): the tracker traces the diagram then
    (:func:`predicted_record`)."""
    from flutterscope.ident.estimator import ForceModel
    from flutterscope.ident.prediction import predict_flutter_point
    from flutterscope.model.crossings import FlutterPoint

    if (previous.flutter_dynamic_pressure is None or previous.sweep != "density"
            or not isinstance(estimator, ForceModel) or not estimator.identifiable_):
        return None
    velocity, density = previous.flutter_condition(condition)
    near = FlutterPoint(dynamic_pressure=previous.flutter_dynamic_pressure, velocity=velocity,
                        density=density, frequency=previous.flutter_frequency,
                        mode=previous.flutter_mode)
    prediction = predict_flutter_point(estimator, condition, near, reference_roots)
    if prediction is None:
        return None
    return _record(prediction, step=step, time=time, model_name=model_name, reason="",
                   flutter_point_only=True)


def _record(prediction, *, step: int, time: float, model_name: str, reason: str,
            flutter_point_only: bool = False) -> PredictionRecord:
    """The PredictionRecord of an identifiable ``prediction``, before the stop decision."""
    interval = None
    low, high = prediction.flutter_low, prediction.flutter_high
    if low is not None and np.isfinite(low + high):
        interval = (float(low), float(high))
    n_modes = len(prediction.current_frequency)
    no_grid = np.zeros((len(prediction.dynamic_pressure), n_modes))
    band = {name: no_grid if getattr(prediction, name) is None else getattr(prediction, name)
            for name in ("damping_ratio_low", "damping_ratio_high", "frequency_low",
                         "frequency_high")}
    return PredictionRecord(
        step=step, time=time, model_name=model_name,
        dynamic_pressure=prediction.dynamic_pressure,
        damping_ratio=prediction.damping_ratio,
        frequency=prediction.frequency,
        **band,
        flutter_dynamic_pressure=prediction.flutter_dynamic_pressure,
        flutter_interval=interval,
        flutter_frequency=prediction.flutter_frequency,
        flutter_mode=prediction.flutter_mode,
        current_frequency=prediction.current_frequency,
        current_damping_ratio=prediction.current_damping_ratio,
        identifiable=True, converged=False, reason=reason, sweep=prediction.sweep,
        flutter_point_only=flutter_point_only,
    )
