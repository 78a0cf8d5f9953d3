"""The paper's MIMO models (docs/method.md §5.4-5.5): the decoupled FIR force model
:class:`MimoModel` (MIMO, MIMO*, MIMO0), which predicts through the discrete-time closed
loop (§7.3), and the coupled :class:`CoupledMimo`, which gives the current modes only
(:class:`CurrentModes`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from flutterscope.ident.closedloop import fir_eigenproblem, structure_first_order_hold
from flutterscope.ident.data import RunCondition
from flutterscope.ident.estimator import ForceModel, RegressionEstimator
from flutterscope.ident.regressors import CoupledRegressor, FirRegressor
from flutterscope.ident.sensitivity import RootDerivatives, fir_root_derivatives
from flutterscope.model.eigenproblems import Eigenproblem
from flutterscope.model.statespace import modal_properties
from flutterscope.validation import validate_count


class MimoModel(ForceModel):
    """The paper's decoupled MIMO force model (eqs. 1-4), MIMO* and MIMO0.

    ``f_k = sum_{n<N} (a_n q'_{k-n} + b_n q_{k-n}) + sum_{n=1}^{Na} c_n f_{k-n}``. Predicts by
    closing the loop with the structure held first-order between samples (docs/method.md §7.3).
    Identifiable with an independent excitation on every mode; free decay spans only as many
    regressor directions as the system has states, so ``2 n_modes N + n_modes Na`` above
    that is singular, and for ``N >= 2`` the model can also express the structure's reaction.
    When the first rows obey the trapezoidal rule (Newmark's average acceleration), the
    ``q`` lags but ``q_k``, combinations of ``q_k`` and the ``q'`` lags there, are dropped
    (:meth:`_start_when_warm`); ``coefficients_`` is then in that reduced layout.

    Parameters
    ----------
    order : int, default 4
        ``N >= 1``; 1 is MIMO0, the static model.
    autoregressive : int, default 0
        ``Na >= 0``; positive is MIMO*.
    forgetting_factor, relative_prior, rank_tolerance, prefilter_cutoff : float
        As for :class:`~flutterscope.ident.rational.RationalModel`.
    """

    def __init__(
        self,
        *,
        order: int = 4,
        autoregressive: int = 0,
        forgetting_factor: float = 1.0,
        relative_prior: float = 1e-12,
        rank_tolerance: float = 1e-10,
        prefilter_cutoff: float | None = None,
    ) -> None:
        self.order = order
        self.autoregressive = autoregressive
        self.forgetting_factor = forgetting_factor
        self.relative_prior = relative_prior
        self.rank_tolerance = rank_tolerance
        self.prefilter_cutoff = prefilter_cutoff

    def _check_options(self) -> None:
        validate_count(self.order, "MimoModel.order")
        validate_count(self.autoregressive, "MimoModel.autoregressive", minimum=0)

    def _make_regressor(self, condition: RunCondition) -> FirRegressor:
        return FirRegressor(
            n_modes=condition.n_modes,
            order=self.order,
            autoregressive=self.autoregressive,
            dynamic_pressure=condition.dynamic_pressure,
        )

    def _trapezoidal_misfit(self, information: np.ndarray) -> float:
        """How far the rows behind ``information`` (full layout) are from obeying
        ``q_k - q_{k-1} = dt/2 (q'_k + q'_{k-1})`` [-]: ``sqrt(v^T I v / v^T D v)`` of the
        relation's direction ``v`` (``D = diag I``), the worst mode; 0 when they obey it
        (samples of a trapezoidal or Newmark average-acceleration integrator)."""
        n_modes, dt = self.condition_.n_modes, self.condition_.dt
        residuals = []
        for mode in range(n_modes):
            # FirRegressor's layout: q' lags (newest first), then q lags, by mode
            direction = np.zeros(len(information))
            direction[[mode, n_modes + mode]] = -0.5 * dt
            direction[self.order * n_modes + mode] = 1.0
            direction[(self.order + 1) * n_modes + mode] = -1.0
            weight = direction**2 @ np.diag(information)
            residuals.append(direction @ information @ direction / weight if weight else 1.0)
        return float(np.sqrt(max(max(residuals), 0.0)))

    def _start_when_warm(self) -> None:
        """As the base class; first, with ``N >= 2``, samples that obey the trapezoidal rule
        (Newmark's average acceleration, the built-in ``sim``) tie ``n_modes (N - 1)`` of
        the ``q`` lags to ``q_k`` and the ``q'`` lags whatever the excitation, so those lags
        are dropped (:meth:`FirRegressor.drop_displacement_lags`): the same forces, fitted
        by unique coefficients."""
        regressor = self.regressor_
        if (self.order >= 2 and not regressor.displacement_lags_dropped
                and len(self._warm_up) >= regressor.n_parameters):
            rows = np.array([row[0] for row in self._warm_up])
            if np.any(rows) and self._trapezoidal_misfit(rows.T @ rows) <= np.sqrt(
                    self.rank_tolerance):
                regressor.drop_displacement_lags()
                self._warm_up = [(row[regressor.kept], target) for row, target in self._warm_up]
        super()._start_when_warm()

    def eigenproblem(self, coefficients=None, condition=None) -> Eigenproblem:
        coefficients = self.coefficients_ if coefficients is None else coefficients
        return fir_eigenproblem(
            self.regressor_.full_coefficients(coefficients), self.order, self.autoregressive,
            condition or self.condition_,
        )

    def root_derivatives(self, condition=None) -> Callable[[float, np.ndarray, np.ndarray],
                                                           RootDerivatives]:
        condition = condition or self.condition_
        structure = structure_first_order_hold(condition)
        kept = self.regressor_.kept
        coefficients = self.regressor_.full_coefficients(self.coefficients_)

        def derivatives(velocity: float, density: np.ndarray, eigenvalues: np.ndarray,
                        shapes: np.ndarray | None = None):
            # The FIR loop's null vectors are of [s, f], not the shapes: its SVDs find them
            # (root_derivatives_use_shapes: never).
            weights, values, dynamic_pressure = fir_root_derivatives(
                coefficients, self.order, self.autoregressive, structure, condition.dt,
                0.5 * np.asarray(density) * velocity**2, eigenvalues,
            )
            no_lags = np.zeros((len(dynamic_pressure), 0), dtype=complex)
            return RootDerivatives(weights, values[..., kept], no_lags, dynamic_pressure)

        return derivatives


@dataclass(frozen=True)
class CurrentModes:
    """Modes of the coupled system at the run's own condition.

    Attributes
    ----------
    eigenvalue : ndarray of complex, shape (n_found,)
        ``lam`` [1/s], upper half plane, by frequency.
    frequency : ndarray, shape (n_found,)
        [rad/s].
    damping_ratio : ndarray, shape (n_found,)
        [-], positive when stable.
    """

    eigenvalue: np.ndarray
    frequency: np.ndarray
    damping_ratio: np.ndarray


class CoupledMimo(RegressionEstimator):
    """The paper's coupled MIMO (eqs. 5-16): current modes from displacements alone.

    Regresses ``D1_{k+L}`` on ``[x_k; D1_k]`` to get ``[A, I + B]`` (eq. 13); the eigenvalues
    ``z`` of ``[[I, I], [A, I + B]]`` give ``lam = ln(z) / (L dt)``. Exact for a system with
    ``2 n_modes`` states (no aerodynamic lags) in free decay or any response not driven during
    the fit window; an independent excitation or unmodelled lag states act as noise. It
    describes the run's condition only and cannot predict at other dynamic pressures.

    Parameters
    ----------
    lag : int, default 1
        ``L >= 1`` samples between the differences.
    forgetting_factor, relative_prior, rank_tolerance : float
        As for :class:`~flutterscope.ident.rational.RationalModel`.
    """

    def __init__(
        self,
        *,
        lag: int = 1,
        forgetting_factor: float = 1.0,
        relative_prior: float = 1e-12,
        rank_tolerance: float = 1e-10,
    ) -> None:
        self.lag = lag
        self.forgetting_factor = forgetting_factor
        self.relative_prior = relative_prior
        self.rank_tolerance = rank_tolerance

    def _check_options(self) -> None:
        validate_count(self.lag, "CoupledMimo.lag")

    def _make_regressor(self, condition: RunCondition) -> CoupledRegressor:
        return CoupledRegressor(n_modes=condition.n_modes, lag=self.lag)

    def current_modes(self) -> CurrentModes:
        """Eigenvalues of the identified ``2 n_modes`` transition (eqs. 14-16)."""
        if not self.identifiable_:
            raise ValueError(f"CoupledMimo is not identifiable: {self.reason_}")
        m = self.condition_.n_modes
        transition = np.zeros((2 * m, 2 * m))
        transition[:m, :m] = np.eye(m)
        transition[:m, m:] = np.eye(m)
        transition[m:] = self.coefficients_
        multipliers = np.linalg.eigvals(transition)
        eigenvalues = np.log(multipliers.astype(complex)) / (self.lag * self.condition_.dt)
        eigenvalues = eigenvalues[eigenvalues.imag >= 0]
        eigenvalues = eigenvalues[np.argsort(eigenvalues.imag)]
        frequency, damping_ratio = modal_properties(eigenvalues)
        return CurrentModes(eigenvalues, frequency, damping_ratio)
