"""Prediction at other dynamic pressures from one identified force model (docs/method.md §7).

The identified model of ``f / q1`` is scaled to ``q2``, closed with the known structure
(:mod:`flutterscope.ident.closedloop`), and its structural branches are tracked from
``q2 = 0`` by :func:`flutterscope.model.flutter.trace_branches` (a density sweep at the run's
velocity), which locates the flutter point on the identified model by Newton's method
between the grid points around the crossing (Brent's along a velocity sweep), to
:data:`FLUTTER_TOLERANCE` (docs/method.md §3.4, §7.4): the same point on any grid.

Uncertainty (linearized sensitivity). The fit's parameter covariance is
``C = Sigma_e (x) P`` (residual covariance times inverse information, row-major
``vec(Theta)``), factored as ``C = L L^T`` with ``L = chol(Sigma_e) (x) S``. The gradient
``g`` of a tracked root's damping ratio with respect to ``vec(Theta)`` is exact
(:mod:`flutterscope.ident.sensitivity`: the implicit-function theorem on the closed loop's
characteristic matrix, its null vectors per root in closed form for 2 modes, else by one
small SVD, or a bordered solve on the tracked shape where the model uses the shapes, instead
of two perturbed eigenproblems per parameter), and ``var(zeta) = |L^T g|^2``,
computed as ``|R^T G S|^2`` for ``L = R (x) S`` and ``g = vec(G)``; the frequency
``omega = |Im lambda|`` of the same root takes the same derivatives
(``d omega = sign(Im lambda) Im d lambda``), so each branch's frequency interval comes with
its damping interval at no extra eigenproblem.
At the flutter point ``zeta(q_F, Theta) = 0``, so
``d q_F = -(d zeta / d Theta) / (d zeta / d q)`` and ``var(q_F) = var(zeta) / zeta_q^2``.
The interval is ``estimate +- t sigma`` with ``t`` the Student quantile of the confidence
for the residual variance's ``n_eff - n_parameters`` degrees of freedom (``sigma`` uses an
estimated residual variance, not a known one; e.g. 1.99 instead of 1.96 for 80 rows and
10 regressors).
With estimated lag roots (:mod:`flutterscope.ident.lags`) the covariance ``C_u`` of
``u = ln beta`` adds ``g_u^T C_u g_u``, with ``g_u`` the total derivative along the roots:
their own (``d zeta / d ln beta``) plus that of the least-squares refit that goes with them
(``d zeta / d Theta`` times ``d Theta / d ln beta``); at fixed roots the fit's ``Theta`` is
uncorrelated with them (variable projection), so the variances add. Online, the roots'
covariance is that of their latest estimate: while the roots are estimated, on at least
half the samples the coefficients have seen (the doubling schedule), conservative by at
most about sqrt(2) in that term; once the estimates have stopped (settled roots, or
``max_lag_samples``) it stays that of the last estimate however long the run goes on.
With estimated roots, residuals serially correlated beyond chance (a deterministic
misfit) inflate the standard deviations by the AR(1) factor ``sqrt((1 + rho) / (1 - rho))``
(:func:`serial_correlation_inflation`).
This is first order: it is honest while the interval is small against the distance to
other roots and the estimate is unbiased; the tests check its coverage against independent
noise seeds.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from flutterscope.ident.data import SWEEPS, RunCondition, sweep_conditions
from flutterscope.ident.estimator import ForceModel
from flutterscope.ident.lags import LARGEST_AUTOCORRELATION
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.sensitivity import RootDerivatives
from flutterscope.model.crossings import FlutterPoint, follow_flutter, unstable_real
from flutterscope.model.flutter import REAL_ROOT_FREQUENCY, WarnOnce, trace_branches
from flutterscope.model.statespace import (
    damping_ratio_derivative,
    damping_ratio_weights,
    modal_properties,
)
from flutterscope.model.tracking import matched_roots
from flutterscope.validation import validate_number
from scipy.special import stdtrit

logger = logging.getLogger(__name__)

#: Relative accuracy to which the flutter point is located on the identified model, between
#: the two grid points around the crossing (docs/method.md §3.4, §7.4): far
#: below any interval the data give (1e-8 relative on a noise-free run), so the digits
#: printed are the model's and not the grid's.
FLUTTER_TOLERANCE = 1e-10
#: Relative step of the central difference of the damping ratio along a velocity sweep at
#: the flutter point (its interval's slope).
_SLOPE_STEP = 1e-6
#: Residual autocorrelation above this many ``1 / sqrt(n_rows)`` is not chance.
SERIAL_SIGNIFICANCE = 3.0


@dataclass(frozen=True)
class Prediction:
    """Flutter diagram predicted from one run, with intervals.

    When ``identifiable`` is false every numeric field is ``None``: an unidentifiable model
    never publishes numbers.

    Attributes
    ----------
    identifiable : bool
    reason : str
        Why not identifiable (empty otherwise).
    confidence : float
        Probability content of the intervals (e.g. 0.95).
    dynamic_pressure : ndarray, shape (n_points,)
        The grid [Pa].
    frequency : ndarray, shape (n_points, n_modes)
        Of each structural branch, columns in structural mode order [rad/s].
    damping_ratio : ndarray, shape (n_points, n_modes)
        [-], positive when stable.
    damping_ratio_low, damping_ratio_high : ndarray, shape (n_points, n_modes), or None
        Interval bounds (``None`` without uncertainty or ``damping_intervals``); zero width
        at ``q2 = 0`` and at a real root (``zeta = +-1`` is flat there to first order).
    frequency_low, frequency_high : ndarray, shape (n_points, n_modes), or None
        Interval bounds of each frequency [rad/s], like the damping ratio's (zero width at
        ``q2 = 0``; at a real root, whose frequency is 0, too).
    flutter_dynamic_pressure : float or None
        First crossing of a damping ratio from positive to negative [Pa]; ``None`` when
        there is none on the grid.
    flutter_low, flutter_high : float or None
        Its interval [Pa].
    flutter_frequency : float or None
        [rad/s].
    flutter_mode : int or None
        Branch that goes unstable.
    current_frequency, current_damping_ratio : ndarray, shape (n_modes,)
        The branches at the run's own dynamic pressure [rad/s], [-].
    sweep : str
        One of :data:`~flutterscope.ident.data.SWEEPS`: the density varied at the run's
        velocity, or the velocity at its density.
    velocity, density : ndarray, shape (n_points,), or None
        The condition of each grid point [m/s], [kg/m^3]; the point at ``q2 = 0`` of a
        velocity sweep is at the next point's velocity and no density.
    flutter_velocity, flutter_density : float or None
        The flutter point's condition [m/s], [kg/m^3].
    quantile : float or None
        The Student quantile ``t`` of the intervals (half-width = ``t`` sigma), None
        without uncertainty.
    divergence_dynamic_pressure : float or None
        Where a real root of the model on no tracked branch goes unstable below the flutter
        point (static divergence, docs/method.md §3.4) [Pa]; None when none does, or when
        that root is unstable at the run's own condition already (the fit's, not the
        structure's: the run did not diverge).
    divergence_low, divergence_high : float or None
        Its interval [Pa] (from ``Re lambda`` of that root, as the flutter point's from the
        damping ratio), with ``uncertainty``; infinite when the root does not grow through
        the crossing.
    """

    identifiable: bool
    reason: str
    confidence: float
    dynamic_pressure: np.ndarray | None = None
    frequency: np.ndarray | None = None
    damping_ratio: np.ndarray | None = None
    damping_ratio_low: np.ndarray | None = None
    damping_ratio_high: np.ndarray | None = None
    frequency_low: np.ndarray | None = None
    frequency_high: np.ndarray | None = None
    flutter_dynamic_pressure: float | None = None
    flutter_low: float | None = None
    flutter_high: float | None = None
    flutter_frequency: float | None = None
    flutter_mode: int | None = None
    current_frequency: np.ndarray | None = None
    current_damping_ratio: np.ndarray | None = None
    quantile: float | None = None
    sweep: str = "density"
    velocity: np.ndarray | None = None
    density: np.ndarray | None = None
    flutter_velocity: float | None = None
    flutter_density: float | None = None
    divergence_dynamic_pressure: float | None = None
    divergence_low: float | None = None
    divergence_high: float | None = None


def divergence_text(prediction: Prediction) -> str:
    """What ``prediction`` says of a static divergence of its model below its flutter point
    (docs/method.md §3.4), with its interval when it has one, or "" when there is none: a
    prediction's reason, and the tracker's warning once a run's answer says it."""
    if prediction.divergence_dynamic_pressure is None:
        return ""
    interval = ""
    low, high = prediction.divergence_low, prediction.divergence_high
    if low is not None and np.isfinite(low + high):
        interval = f" ({prediction.confidence:.0%} interval [{low:.6g}, {high:.6g}] Pa)"
    return (f"the identified model diverges statically at "
            f"{prediction.divergence_dynamic_pressure:.6g} Pa{interval}, below its flutter "
            "point: that is its stability boundary")


def _check_inputs(model, condition, dynamic_pressures, confidence, sweep) -> np.ndarray:
    _check_model(model, condition, confidence)
    grid = np.asarray(dynamic_pressures, dtype=float).reshape(-1)
    if len(grid) < 2 or not np.all(np.isfinite(grid)) or grid[0] < 0 or np.any(np.diff(grid) <= 0):
        raise ValueError(
            "dynamic_pressures: expected at least 2 finite, non-negative, strictly increasing "
            f"values [Pa]; found {grid}"
        )
    if sweep not in SWEEPS:
        raise ValueError(f"sweep: expected one of {SWEEPS}; found {sweep!r}")
    if sweep == "velocity" and not isinstance(model, RationalModel):
        raise ValueError(
            f"sweep: expected 'density' for a {type(model).__name__} (its coefficients are "
            "tied to samples of physical time at the run's velocity; only the rational "
            "model's lags are in reduced frequency); found 'velocity'"
        )
    return grid


def _check_model(model, condition, confidence) -> None:
    """A force model fitted on ``condition``'s run, and a confidence in (0, 1)."""
    if not isinstance(model, ForceModel):
        raise TypeError(
            "model: expected a force model (RationalModel or MimoModel); found "
            f"{type(model).__name__} (CoupledMimo describes the current condition only: "
            "use its current_modes())"
        )
    if not isinstance(condition, RunCondition):
        raise TypeError(f"condition: expected a RunCondition; found {type(condition).__name__}")
    fitted = model.condition_
    for name in ("dynamic_pressure", "velocity", "reference_length", "dt"):
        expected, found = getattr(fitted, name), getattr(condition, name)
        if abs(expected - found) > 1e-9 * abs(expected):
            raise ValueError(
                f"condition.{name}: expected the fitted run's {expected!r}; found {found!r} "
                "(the identified coefficients are normalized with it)"
            )
    if fitted.n_modes != condition.n_modes:
        raise ValueError(
            f"condition: expected {fitted.n_modes} modes like the fitted run; found "
            f"{condition.n_modes}"
        )
    if not 0 < confidence < 1:
        raise ValueError(f"confidence: expected a number in (0, 1); found {confidence!r}")


def predict(
    model: ForceModel,
    condition: RunCondition,
    dynamic_pressures: np.ndarray,
    *,
    confidence: float = 0.95,
    uncertainty: bool = True,
    damping_intervals: bool = True,
    warn_once: WarnOnce | None = None,
    sweep: str = "density",
    sweep_density: float | None = None,
) -> Prediction:
    """Damping and frequency of every structural branch over ``dynamic_pressures``.

    By default along the run's velocity with the density varied (docs/method.md §1.4): the
    identified force scales exactly with the dynamic pressure there, for any model and any
    flow, and the flutter point is at the run's Mach number. ``sweep="velocity"`` keeps the
    density and varies the velocity (the textbook V-g sweep), for the rational model only:
    its lags are in reduced frequency, so it carries to another speed as long as the
    aerodynamics do not change with the Mach number (true for incompressible flow, not for a
    compressible CFD run at another speed).

    Parameters
    ----------
    model : RationalModel or MimoModel
        Fitted on the run.
    condition : RunCondition
        The run's ``q1, V, b, dt`` (must match the fit) and the structure ``M, D, K`` to
        close the loop with.
    dynamic_pressures : array_like, shape (n_points,)
        Strictly increasing grid ``q2`` [Pa].
    confidence : float
        Probability content of the intervals.
    uncertainty : bool
        Compute the intervals.
    damping_intervals : bool
        With ``uncertainty``, also the damping-ratio and frequency bands at every grid point
        (one small solve per root and point, shared by both); without, only the flutter
        interval, which is all the stop decision needs.
    warn_once : WarnOnce, optional
        Logs the mode tracking's warnings: a run's tracker passes its own, so that its
        repeated predictions warn once; default a new one for this prediction.
    sweep : {'density', 'velocity'}
        What varies along the grid (:data:`~flutterscope.ident.data.SWEEPS`,
        :func:`~flutterscope.ident.data.sweep_conditions`).
    sweep_density : float, optional
        The velocity sweep's density [kg/m^3] instead of the run's (the flutter point
        matched to an atmosphere at a fixed altitude); only with ``sweep="velocity"``.

    Returns
    -------
    Prediction
    """
    grid = _check_inputs(model, condition, dynamic_pressures, confidence, sweep)
    if sweep_density is not None:
        if sweep != "velocity":
            raise ValueError("sweep_density: expected only with sweep='velocity' (a density "
                             f"sweep varies the density); found sweep {sweep!r}")
        validate_number(sweep_density, "sweep_density", "[kg/m^3]")
    if not model.identifiable_:
        return Prediction(identifiable=False, reason=model.reason_, confidence=confidence,
                          sweep=sweep)
    velocities, density = sweep_conditions(condition, grid, sweep, sweep_density)
    start = condition.structural_roots
    eigenproblem = model.eigenproblem(condition=condition)
    warn_once = WarnOnce() if warn_once is None else warn_once
    # The tracked shapes only where the bands' derivatives use them (else they would go
    # unused, at ~1 % of a prediction)
    # A real root on no tracked branch that goes unstable first (divergence) is said, not
    # made the flutter point: the flutter point's bands follow its tracked root
    # (_Sensitivity), which such a root is not.
    diagram = trace_branches(eigenproblem, velocities, density, start,
                             relative_tolerance=FLUTTER_TOLERANCE,
                             warn_once=warn_once, newton=True, divergence="apart",
                             keep_shapes=uncertainty and damping_intervals
                             and model.root_derivatives_use_shapes(condition.n_modes))
    divergence = diagram.divergence
    if divergence is not None and _diverged_at_run(eigenproblem, condition, start):
        # The run's samples are of a response that did not diverge (the tracker stops
        # identifying one that does): a real root already unstable at the run's own
        # condition is the fit's (an early model's lag root), and its crossing no stability
        # boundary of the structure.
        logger.debug("a real root of the identified model crosses zero at %.6g Pa, but is "
                     "unstable at the run's own condition already: not said to diverge",
                     divergence.dynamic_pressure)
        divergence = None
    current_frequency, current_damping = modal_properties(
        _at_run(diagram, condition, eigenproblem, start, warn_once))
    flutter = diagram.flutter
    fields = dict(
        identifiable=True,
        reason="",
        confidence=confidence,
        dynamic_pressure=grid,
        frequency=diagram.frequency,
        damping_ratio=diagram.damping_ratio,
        current_frequency=current_frequency,
        current_damping_ratio=current_damping,
        sweep=sweep,
        velocity=velocities,
        density=density,
        divergence_dynamic_pressure=None if divergence is None else divergence.dynamic_pressure,
    )
    if flutter is not None:
        fields.update(
            flutter_dynamic_pressure=flutter.dynamic_pressure,
            flutter_frequency=flutter.frequency,
            flutter_mode=flutter.mode,
            flutter_velocity=flutter.velocity,
            flutter_density=flutter.density,
        )
    if uncertainty:
        # Student's t quantile: scipy.stats.t.ppf is this function behind ~0.2 ms of checks.
        quantile = float(stdtrit(model.rls_.degrees_of_freedom_, 0.5 + 0.5 * confidence))
        inflation = serial_correlation_inflation(model)
        fields.update(quantile=quantile)
        if damping_intervals or flutter is not None or divergence is not None:
            sensitivity = _Sensitivity(model, condition)
        at_flutter = None
        if damping_intervals:
            damping_std, frequency_std, at_flutter = sensitivity.branch_std(
                diagram.eigenvalue, velocities, density, flutter, diagram.shapes)
            damping_std, frequency_std = inflation * damping_std, inflation * frequency_std
            fields.update(
                damping_ratio_low=diagram.damping_ratio - quantile * damping_std,
                damping_ratio_high=diagram.damping_ratio + quantile * damping_std,
                frequency_low=diagram.frequency - quantile * frequency_std,
                frequency_high=diagram.frequency + quantile * frequency_std,
            )
        if flutter is not None:
            flutter_std = inflation * sensitivity.flutter_std(eigenproblem, flutter, sweep,
                                                              at_flutter)
            fields.update(
                flutter_low=flutter.dynamic_pressure - quantile * flutter_std,
                flutter_high=flutter.dynamic_pressure + quantile * flutter_std,
            )
        if divergence is not None:
            divergence_half_width = quantile * inflation * sensitivity.divergence_std(
                eigenproblem, divergence, sweep)
            high = divergence.dynamic_pressure + divergence_half_width
            # Said only when the data put it first: an interval that reaches the flutter
            # point's is a real root the samples do not pin (an early lag root, or the
            # converged model's of a section that does not diverge, 0.0371 [0.0244, 0.0499]
            # Pa under its flutter point at 0.0387 Pa on the bench's Jones run, seed 5).
            flutter_low = fields.get("flutter_low", np.inf)
            if high < flutter_low:
                fields.update(divergence_low=divergence.dynamic_pressure
                              - divergence_half_width, divergence_high=high)
            else:
                logger.debug("a real root of the identified model crosses zero at %.6g Pa, "
                             "its interval up to %.6g Pa, not below the flutter point's: "
                             "not said to diverge first", divergence.dynamic_pressure, high)
                fields.update(divergence_dynamic_pressure=None)
    return Prediction(**fields)


def predict_flutter_point(model: ForceModel, condition: RunCondition, near: FlutterPoint,
                          reference_roots: np.ndarray, *, confidence: float = 0.95
                          ) -> Prediction | None:
    """The flutter point alone and its interval, found again near an earlier one.

    What a run's tracker predicts between two whole diagrams (docs/method.md §8.1): the
    model changes little from one prediction to the next, so Newton's method on the
    crossing branch from the earlier point (:func:`~flutterscope.model.crossings.follow_flutter`)
    finds the new one in a few eigenproblems, where :func:`predict` traces every branch
    over the grid. The interval is :func:`predict`'s, from the same sensitivities. Along a
    density sweep at the run's velocity only (Newton's derivative is that of the density).

    Parameters
    ----------
    model : RationalModel or MimoModel
        Fitted on the run, identifiable.
    condition : RunCondition
        The run's, as for :func:`predict`.
    near : FlutterPoint
        The earlier flutter point, at the run's velocity [Pa, rad/s].
    reference_roots : ndarray of complex, shape (n_modes,)
        The earlier prediction's roots at the run's condition [1/s], which the current
        modes are matched to (:func:`~flutterscope.model.tracking.matched_roots`).
    confidence : float
        Probability content of the interval.

    Returns
    -------
    Prediction or None
        ``dynamic_pressure`` and the branch arrays empty (no grid); None when the point
        cannot be followed
        there (the search's reasons), or the model is not identifiable: then
        :func:`predict` is the answer.
    """
    _check_model(model, condition, confidence)
    if not model.identifiable_:
        return None
    eigenproblem = model.eigenproblem(condition=condition)
    with_derivative = getattr(eigenproblem, "with_pressure_derivative", None)
    if with_derivative is None:
        return None
    flutter = follow_flutter(with_derivative, condition.velocity, near, FLUTTER_TOLERANCE)
    if flutter is None:
        return None
    quantile = float(stdtrit(model.rls_.degrees_of_freedom_, 0.5 + 0.5 * confidence))
    flutter_std = serial_correlation_inflation(model) * _Sensitivity(
        model, condition).flutter_std(eigenproblem, flutter)
    current_frequency, current_damping = modal_properties(matched_roots(
        eigenproblem(condition.velocity, condition.density)[0], reference_roots))
    no_grid = np.zeros((0, condition.n_modes))
    return Prediction(
        identifiable=True, reason="", confidence=confidence, dynamic_pressure=np.zeros(0),
        frequency=no_grid, damping_ratio=no_grid, velocity=np.zeros(0), density=np.zeros(0),
        flutter_dynamic_pressure=flutter.dynamic_pressure,
        flutter_low=flutter.dynamic_pressure - quantile * flutter_std,
        flutter_high=flutter.dynamic_pressure + quantile * flutter_std,
        flutter_frequency=flutter.frequency, flutter_mode=flutter.mode,
        flutter_velocity=flutter.velocity, flutter_density=flutter.density,
        current_frequency=current_frequency, current_damping_ratio=current_damping,
        quantile=quantile,
    )


def _diverged_at_run(eigenproblem, condition: RunCondition, start: np.ndarray) -> bool:
    """Whether the model has a real root unstable at the run's own condition: ``Re lam``
    and ``|Im lam|`` against :data:`~flutterscope.model.flutter.REAL_ROOT_FREQUENCY` of the
    largest structural root ``start`` [1/s], as the divergence search tells them."""
    roots, _ = eigenproblem(condition.velocity, condition.density)
    return bool(np.any(unstable_real(roots, REAL_ROOT_FREQUENCY * float(np.max(np.abs(start))))))


def _at_run(diagram, condition: RunCondition, eigenproblem, start: np.ndarray,
            warn_once: WarnOnce) -> np.ndarray:
    """The tracked branches' roots at the run's own condition [1/s], shape (n_modes,): the
    diagram's where that condition is one of its points (to 1e-12, as on the tracker's
    default grid), else tracked from ``q2 = 0`` to it."""
    here = np.flatnonzero(
        (np.abs(diagram.velocity - condition.velocity) <= 1e-12 * condition.velocity)
        & (np.abs(diagram.density - condition.density) <= 1e-12 * condition.density))
    if len(here):
        return diagram.eigenvalue[here[0]]
    return trace_branches(
        eigenproblem,
        np.full(2, condition.velocity),
        np.array([0.5, 1.0]) * condition.density,
        start,
        warn_once=warn_once,
    ).eigenvalue[-1]


def serial_correlation_inflation(model: ForceModel) -> float:
    """Factor on the standard deviations for serially correlated residuals (AR(1)).

    The covariance ``Sigma_e (x) P`` assumes white residuals. With estimated lag roots the
    estimate records the lag-1 autocorrelation ``rho`` of its residuals; when the largest
    over the outputs exceeds chance (``rho > SERIAL_SIGNIFICANCE / sqrt(n_rows)``), the
    misfit is deterministic (e.g. a simulator's integration error in noise-free data) and
    the variance of a least-squares estimate on slowly varying regressors grows by about
    ``(1 + rho) / (1 - rho)`` (an AR(1) residual's long-run variance ratio). White
    residuals (measurement noise, prefiltered and decimated rows) give 1. Fixed lags: 1.
    """
    estimate = model.lag_estimate_
    if estimate is None:
        return 1.0
    rho = float(np.max(estimate.residual_autocorrelation))
    if rho <= SERIAL_SIGNIFICANCE / np.sqrt(estimate.n_rows):
        return 1.0
    rho = min(rho, LARGEST_AUTOCORRELATION)
    return float(np.sqrt((1.0 + rho) / (1.0 - rho)))


def _nearest(eigenvalues: np.ndarray, target: complex) -> complex:
    return eigenvalues[np.argmin(np.abs(eigenvalues - target))]


class _Sensitivity:
    """Standard deviations of tracked roots' damping ratios and frequencies and of the
    flutter point."""

    def __init__(self, model: ForceModel, condition: RunCondition) -> None:
        self.derivatives = model.root_derivatives(condition)
        self.output_factor, self.parameter_factor = model.rls_.parameter_covariance_factors()
        estimate = model.lag_estimate_
        # Only the estimate the coefficients were fitted with, and one that converged.
        self.lag_estimate = estimate if (
            estimate is not None and estimate.converged
            and np.array_equal(estimate.lags, model.regressor_.lags)
        ) else None

    def _variances(self, eigenvalues: np.ndarray, derivatives: RootDerivatives,
                   weights: np.ndarray | None = None) -> np.ndarray:
        """``var(zeta)`` and ``var(omega)`` of each root, shape (2, n_roots), from its
        derivatives (module docstring); with ``weights`` (n_quantities, n_roots), of the
        quantities ``Re(w d lambda)`` they give instead (``w = 1``: ``Re lambda``).

        ``d zeta = a Re + b Im`` of ``d lambda`` (:func:`damping_ratio_derivative`) is
        ``Re(w d lambda)`` with ``w = a - i b``, and ``d omega = sign(Im lambda) Im`` (``omega
        = |Im lambda|``; 0 at a real root, whose frequency stays 0 to first order while it
        stays real) is ``Re(w d lambda)`` with ``w = -i sign(Im lambda)``. Of the rank-one
        ``d lambda / d Theta = u psi^T`` (:class:`RootDerivatives`) the projection on the
        covariance factor ``kron(R, S)`` is then ``R^T Re(w u psi^T) S = Re(alpha beta^T)``
        with ``alpha = R^T (w u)`` and ``beta = S^T psi``: two small products per root, not
        the full ``G S``.
        """
        n_roots = len(eigenvalues)
        if weights is None:  # w of d zeta, then of d omega, per root: (2, n_roots)
            weights = np.stack([damping_ratio_weights(eigenvalues),
                                -1j * np.sign(eigenvalues.imag)])
        n_quantities = len(weights)
        outputs = weights[:, :, None] * derivatives.output_weights  # w u: (2, n_roots, n_outputs)
        values = derivatives.regressor_values
        # Real and imaginary parts in one real product each: R^T (w u), S^T psi
        alpha = (np.stack([outputs.real, outputs.imag]) @ self.output_factor)[..., None]
        beta = (np.stack([values.real, values.imag]) @ self.parameter_factor)[:, :, None, :]
        projected = alpha[0] * beta[0] - alpha[1] * beta[1]  # Re(alpha beta^T) of each
        variance = np.sum(projected.reshape(n_quantities, n_roots, -1) ** 2, axis=2)
        estimate = self.lag_estimate
        if estimate is not None:
            gradient = estimate.coefficient_gradient  # (n_lags, n_outputs, n_parameters)
            n_lags, n_outputs = gradient.shape[:2]
            # d lambda / d ln beta along the roots with the refit: u^T (d Theta / d ln beta) psi
            refit = (values @ gradient.reshape(n_lags * n_outputs, -1).T).reshape(
                n_roots, n_lags, n_outputs)
            total = derivatives.log_lags + (refit @ derivatives.output_weights[:, :, None])[..., 0]
            along_lags = (weights[:, :, None] * total).real  # (2, n_roots, n_lags)
            variance += np.sum((along_lags @ estimate.log_lag_covariance) * along_lags, axis=2)
        return variance

    def branch_std(self, eigenvalues: np.ndarray, velocity: np.ndarray, density: np.ndarray,
                   flutter: FlutterPoint | None = None, shapes: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray, _FlutterRoot | None]:
        """Standard deviations of each tracked damping ratio [-] and frequency [rad/s], each
        shape (n_points, n_modes), at the points' ``velocity`` and ``density``, shape
        (n_points,): one set of root derivatives and one projection for both, and for the
        ``flutter`` point's root (for :meth:`flutter_std`) when it is at one of the points'
        speeds (a density sweep's), else None. ``shapes`` (n_points, n_modes, n_modes), the
        roots' tracked displacement shapes, spare the derivatives' SVDs where the model can
        use them."""
        damping, frequency = np.zeros(eigenvalues.shape), np.zeros(eigenvalues.shape)
        at_flutter = None
        for speed in np.unique(velocity):  # one speed along a density sweep: one call
            points = velocity == speed
            roots = eigenvalues[points].reshape(-1)
            at = np.repeat(density[points], eigenvalues.shape[1])
            # (n_points, n_dof, n_modes) -> one row per root, in the roots' order
            known = None if shapes is None else np.swapaxes(shapes[points], 1, 2).reshape(
                len(roots), -1)
            with_flutter = (flutter is not None and flutter.velocity == speed
                            and flutter.eigenvalue is not None)
            if with_flutter:
                roots = np.append(roots, flutter.eigenvalue)
                at = np.append(at, flutter.density)
                if known is not None:  # its shape is not known: its null vectors by SVD
                    known = np.vstack([known, np.zeros((1, known.shape[1]))])
            derivatives = self.derivatives(speed, at, roots, known)
            found_damping, found_frequency = self._variances(roots, derivatives)
            if with_flutter:
                at_flutter = _FlutterRoot(derivatives.dynamic_pressure[-1:],
                                          float(found_damping[-1]))
                found_damping, found_frequency = found_damping[:-1], found_frequency[:-1]
            damping[points] = found_damping.reshape(-1, eigenvalues.shape[1])
            frequency[points] = found_frequency.reshape(-1, eigenvalues.shape[1])
        return np.sqrt(damping), np.sqrt(frequency), at_flutter

    def flutter_std(self, eigenproblem, flutter, sweep: str = "density",
                    at_flutter: _FlutterRoot | None = None) -> float:
        """Standard deviation of the flutter dynamic pressure (implicit-function theorem);
        ``at_flutter`` its root's when known (:meth:`branch_std`)."""
        root = np.array([_flutter_root(eigenproblem, flutter)])
        if at_flutter is None:
            derivatives = self.derivatives(flutter.velocity, flutter.density, root)
            at_flutter = _FlutterRoot(derivatives.dynamic_pressure,
                                      float(self._variances(root, derivatives)[0][0]))
        if sweep == "density":
            slope = float(damping_ratio_derivative(root, at_flutter.pressure_derivative)[0])
        else:
            slope = _velocity_sweep_slope(eigenproblem, flutter, root[0])
        if slope >= 0:
            # Of this prediction only (a later one may have an interval): the branch is no
            # stable-to-unstable crossing there, to first order, so the implicit-function
            # theorem gives the point no spread
            logger.warning(
                "a prediction's %s point at %.6g Pa (mode %d, %.6g rad/s): its damping "
                "ratio does not decrease through it (slope %.3g 1/Pa), so that prediction's "
                "%s point has no interval (none is reported for it and the run cannot "
                "converge on it)", flutter.kind, flutter.dynamic_pressure, flutter.mode,
                flutter.frequency, slope, flutter.kind,
            )
            return float("inf")
        return float(np.sqrt(at_flutter.damping_variance) / -slope)

    def divergence_std(self, eigenproblem, divergence: FlutterPoint,
                       sweep: str = "density") -> float:
        """Standard deviation of the static divergence dynamic pressure [Pa]: of its real
        root crossing zero, ``sd(Re lambda) / (d Re lambda / d q2)`` (the implicit-function
        theorem, as :meth:`flutter_std`, on ``Re lambda``: a real root's damping ratio jumps
        from 1 to -1 there); inf when the root does not grow through the crossing."""
        root = np.array([divergence.eigenvalue])
        derivatives = self.derivatives(divergence.velocity, divergence.density, root)
        (variance,), = self._variances(root, derivatives, weights=np.ones((1, 1)))
        if sweep == "density":
            slope = float(derivatives.dynamic_pressure[0].real)
        else:
            slope = _velocity_sweep_slope(eigenproblem, divergence, root[0],
                                          measure=lambda nearest: nearest.real)
        return float(np.sqrt(variance) / slope) if slope > 0 else float("inf")


class _FlutterRoot(NamedTuple):
    """What :meth:`_Sensitivity.flutter_std` needs of the flutter point's root."""

    pressure_derivative: np.ndarray  # (1,) complex: d lambda / d q2 [1/(s Pa)]
    damping_variance: float  # var(zeta) [-]


def _flutter_root(eigenproblem, flutter) -> complex:
    """The root of the flutter branch at the crossing: on the axis, at its frequency (the
    tracked one, when the flutter point has it)."""
    if flutter.eigenvalue is not None:
        return flutter.eigenvalue
    roots = eigenproblem(flutter.velocity, flutter.density)[0]
    return _nearest(roots, 1j * flutter.frequency)


def _velocity_sweep_slope(eigenproblem, flutter, root: complex,
                          measure: Callable[[complex], float] | None = None) -> float:
    """``d zeta / d q2`` of the flutter branch along a velocity sweep at the flutter point's
    density [1/Pa], by a central difference of relative step :data:`_SLOPE_STEP`; of
    ``measure(root)`` [1/(s Pa)] instead when given (the nearest root to ``root`` there)."""
    if measure is None:
        def measure(nearest: complex) -> float:
            return float(modal_properties(nearest)[1])
    values = []
    for factor in (1.0 - _SLOPE_STEP, 1.0 + _SLOPE_STEP):
        roots = eigenproblem(flutter.velocity * np.sqrt(factor), flutter.density)[0]
        values.append(measure(_nearest(roots, root)))
    return (values[1] - values[0]) / (2.0 * _SLOPE_STEP * flutter.dynamic_pressure)
