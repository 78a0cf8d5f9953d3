"""Exponentially weighted instrumental variables over one shared regressor.

Noise on the regressors (``q, q'`` measured with noise) biases least squares: the
information ``Phi^T Phi`` carries the noise's own variance and shrinks the coefficients
(errors in variables; ``bench_ident_noise_channels``: 1 % noise on ``q`` moves the BAH
wing's flutter dynamic pressure by -1.8 to -4.4 %). Instrumental variables replace the
left factor of the normal equations by instruments ``z_k``, correlated with the regressor's
signal but not with its noise or the output's::

    Theta  such that  sum_k w_k (y_k - Theta phi_k) z_k^T = 0
    Theta^T = A^-1 B,   A = sum_k w_k z_k phi_k^T + D,   B = sum_k w_k z_k y_k^T

(Söderström & Stoica, *System Identification*, 1989, ch. 8; ``w_k = lambda^(n-k)``,
``D = lambda^n diag(delta)`` the prior ridge). The instrument of a row is the regression row
one step earlier: white noise at the earlier sample is independent of the current one's.
Columns listed in ``own_instruments`` instrument themselves (the rational model's ``q''``
columns: under white forcing ``q''`` is nearly uncorrelated with its own past, a weak
instrument, while noise on ``q''`` hardly biases least squares, ``bench_ident_noise_channels``).
The first row only primes the instrument.

What this removes, and what not (the rational model, ``bench_ident_noise_channels``): the
bias from white noise on ``q`` (BAH, the truth's lag roots: -3.4 to -4.4 % by least
squares, +0.0 to +0.6 % by IV); not that from noise on ``q'`` (on BAH +0.0 to +0.5 % either
way), because the lag states are filtered ``q'``: their noise is correlated from row to
row, so the previous row's lag states are not independent of the current row's.

The estimator runs the least-squares fit of the same rows alongside
(:class:`~flutterscope.ident.rls.RecursiveLeastSquares`) and keeps the weighted sums
``sum w z [z; phi; y]^T`` (one rank-1 update per sample, fixed memory); ``Theta`` is solved
when read. The least-squares fit supplies what IV leaves unchanged or needs precisely:
the regressors' information (identifiability is the same question) and the residual cost,
without cancellation: for any ``Theta``, with ``H = Phi^T W Phi + D``::

    sum_k w_k e_k e_k^T = J_LS + (Theta - Theta_LS) H (Theta - Theta_LS)^T - Theta D Theta^T

(``J_LS`` the RLS's cost, its ridge term included). Forming the cost from the sums instead
loses all precision on noise-free data, where the residual is many orders below the target.
The covariance is the IV sandwich::

    cov(Theta_i^T) = sigma_i^2 A^-1 (Z^T W Z + D) A^-T

with ``sigma_i^2`` the residual variance of output ``i``: the RLS's Kronecker structure and,
when the instruments are the regressors themselves, exactly its ``P``. With forgetting the
weights are used once, as in the RLS's ``P``.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np
from flutterscope.ident.rls import RecursiveLeastSquares, SharedRegressorFit
from scipy.linalg import cho_factor, lu_factor, lu_solve
from scipy.linalg.blas import dger as _dger


class RecursiveInstrumentalVariables(SharedRegressorFit):
    """Shared-regressor instrumental variables, instruments the previous row.

    The interface of :class:`~flutterscope.ident.rls.RecursiveLeastSquares` (``update``,
    ``coefficients_``, covariance and residual attributes), so a model can use either.

    Parameters
    ----------
    n_parameters, n_outputs, forgetting_factor, prior_information
        As for :class:`~flutterscope.ident.rls.RecursiveLeastSquares`; the prior
        ``delta`` is the ridge ``D`` on ``A`` and on the instruments' information.
    own_instruments : sequence of int, default ()
        Regressor columns that instrument themselves (current value, not the previous
        row's).

    Attributes
    ----------
    coefficients_ : ndarray, shape (n_outputs, n_parameters)
        ``Theta``.
    least_squares_ : RecursiveLeastSquares
        The least-squares fit of the same rows (its information and cost serve the IV fit).
    n_samples_seen_ : int
        Rows in the fit (every update but the first).
    effective_samples_ : float
        ``sum_k lambda^(n-k)`` over those rows.
    """

    def __init__(
        self,
        *,
        n_parameters: int,
        n_outputs: int,
        forgetting_factor: float = 1.0,
        prior_information: float = 1e-8,
        own_instruments: tuple[int, ...] = (),
    ) -> None:
        super().__init__(n_parameters=n_parameters, n_outputs=n_outputs,
                         forgetting_factor=forgetting_factor,
                         prior_information=prior_information)
        own = np.asarray(own_instruments, dtype=int).reshape(-1)
        if np.any((own < 0) | (own >= self.n_parameters)):
            raise ValueError(
                f"RecursiveInstrumentalVariables.own_instruments: expected regressor columns "
                f"in [0, {self.n_parameters}); found {own_instruments!r}"
            )
        self.own_instruments = own

    def reset(self) -> RecursiveInstrumentalVariables:
        """Forget every sample: back to the prior."""
        n, m = self.n_parameters, self.n_outputs
        self.least_squares_ = RecursiveLeastSquares(
            n_parameters=n, n_outputs=m, forgetting_factor=self.forgetting_factor,
            prior_information=self.prior_information,
        )
        # sum w z [z; phi; y]^T, Fortran order for dger in place.
        self._sums = np.zeros((n, 2 * n + m), order="F")
        self._row = np.zeros(2 * n + m)  # [z; phi; y] of the current sample
        self._previous: np.ndarray | None = None
        self._forget_solution()
        return self

    def update(self, regressor: np.ndarray, target: np.ndarray) -> RecursiveInstrumentalVariables:
        """One sample: ``regressor`` shape (n_parameters,), ``target`` shape (n_outputs,)."""
        self._check_row(regressor, target)
        n = self.n_parameters
        if self._previous is None:
            self._previous = np.array(regressor, dtype=float)
            return self
        row = self._row
        row[:n] = self._previous
        row[self.own_instruments] = regressor[self.own_instruments]
        row[n : 2 * n] = regressor
        row[2 * n :] = target
        self._previous[:] = regressor
        if self.forgetting_factor != 1.0:
            self._sums *= self.forgetting_factor
        # (dger alpha, x, y, incx, incy, a, overwrite_x, overwrite_y, overwrite_a: in place)
        _dger(1.0, row[:n], row, 1, 1, self._sums, 0, 0, 1)
        self.least_squares_.update(regressor, target)
        self._forget_solution()
        return self

    def _forget_solution(self) -> None:
        for name in ("_factored", "coefficients_", "sqrt_covariance_", "residual_cost_"):
            self.__dict__.pop(name, None)

    @property
    def n_samples_seen_(self) -> int:
        """Rows in the fit (every update but the first)."""
        return self.least_squares_.n_samples_seen_

    @property
    def effective_samples_(self) -> float:
        """``sum_k lambda^(n-k)`` over those rows."""
        return self.least_squares_.effective_samples_

    @cached_property
    def _factored(self):
        """LU factors of ``A = Z^T W Phi + D`` (not symmetric: no Cholesky)."""
        n = self.n_parameters
        return lu_factor(self._sums[:, n : 2 * n] + np.diag(self.prior_weight_))

    @cached_property
    def coefficients_(self) -> np.ndarray:
        """``Theta = (A^-1 B)^T``, shape (n_outputs, n_parameters) (read-only)."""
        theta = lu_solve(self._factored, self._sums[:, 2 * self.n_parameters :]).T
        theta.flags.writeable = False
        return theta

    @cached_property
    def sqrt_covariance_(self) -> np.ndarray:
        """``S = A^-1 L`` with ``L L^T = Z^T W Z + D``: ``S S^T`` is the IV sandwich ``P``,
        shape (n_parameters, n_parameters) (read-only)."""
        n = self.n_parameters
        root, _ = cho_factor(self._sums[:, :n] + np.diag(self.prior_weight_), lower=True)
        factor = lu_solve(self._factored, np.tril(root))
        factor.flags.writeable = False
        return factor

    @property
    def instrument_reciprocal_condition_(self) -> float:
        """Smallest over largest singular value of ``A = Z^T W Phi``, rows and columns scaled
        by the instruments' and the regressors' RMS [-]: near 0 when some regressor
        direction has no instrument correlated with it (weak instruments), where the IV
        coefficients are undetermined however well least squares would do."""
        n = self.n_parameters
        scale_z = 1.0 / np.sqrt(np.maximum(np.diag(self._sums[:, :n]), np.finfo(float).tiny))
        scale_phi = 1.0 / np.sqrt(np.maximum(self.information_diagonal_, np.finfo(float).tiny))
        values = np.linalg.svd(scale_z[:, None] * self._sums[:, n : 2 * n] * scale_phi,
                               compute_uv=False)
        return float(values[-1] / values[0]) if values[0] > 0 else 0.0

    def weakness(self, tolerance: float) -> tuple[str, float] | None:
        """Weak instruments: ``instrument_reciprocal_condition_`` below ``tolerance``."""
        strength = self.instrument_reciprocal_condition_
        if strength >= tolerance:
            return None
        return (f"instruments too weak: the previous rows do not correlate with every "
                f"regressor direction (reciprocal condition {strength:.1e} < {tolerance:.0e}); "
                "least squares may still be identifiable", strength)

    @property
    def information_(self) -> np.ndarray:
        """The regressors' information ``Phi^T W Phi + D`` (the least-squares fit's), shape
        (n_parameters, n_parameters): identifiability is judged on it, as without IV."""
        return self.least_squares_.information_

    @property
    def information_diagonal_(self) -> np.ndarray:
        """``diag(Phi^T W Phi)``, shape (n_parameters,): excitation per regressor."""
        return self.least_squares_.information_diagonal_

    @cached_property
    def residual_cost_(self) -> np.ndarray:
        """Weighted sum of residual outer products at ``Theta``, shape (n_outputs, n_outputs),
        from the least-squares cost (module docstring)."""
        least_squares = self.least_squares_
        theta = self.coefficients_
        change = theta - least_squares.coefficients_
        prior = theta * self.prior_weight_
        cost = (least_squares.residual_cost_ + change @ least_squares.information_ @ change.T
                - prior @ theta.T)
        return 0.5 * (cost + cost.T)


def batch_instrumental_variables(
    regressors: np.ndarray,
    targets: np.ndarray,
    *,
    own_instruments: Sequence[int] = (),
    forgetting_factor: float = 1.0,
) -> np.ndarray:
    """The batch form of :class:`RecursiveInstrumentalVariables` without its prior:
    ``Theta`` with ``sum_k lambda^(n-k) (y_k - Theta phi_k) z_k^T = 0`` over rows
    ``k >= 1``, each instrumented by row ``k - 1``, the ``own_instruments`` columns by
    themselves.

    Parameters
    ----------
    regressors : ndarray, shape (n_samples, n_parameters)
    targets : ndarray, shape (n_samples, n_outputs)
    own_instruments : sequence of int
        Columns that instrument themselves.
    forgetting_factor : float, default 1.0
        ``lambda`` in (0, 1], the weight ``lambda^(n-k)`` of row ``k``.

    Returns
    -------
    ndarray, shape (n_outputs, n_parameters)
    """
    regressors = np.asarray(regressors, dtype=float)
    targets = np.asarray(targets, dtype=float)
    if regressors.ndim != 2 or targets.ndim != 2 or len(regressors) != len(targets) \
            or len(regressors) <= regressors.shape[1]:
        raise ValueError(
            "batch_instrumental_variables: expected regressors (n, n_parameters) and targets "
            "(n, n_outputs) with n > n_parameters rows; found shapes "
            f"{regressors.shape} and {targets.shape}"
        )
    own = list(own_instruments)
    weights = forgetting_factor ** np.arange(len(regressors) - 2, -1, -1.0)[:, None]
    instruments = regressors[:-1].copy()
    instruments[:, own] = regressors[1:, own]
    instruments *= weights
    return np.linalg.solve(instruments.T @ regressors[1:], instruments.T @ targets[1:]).T
