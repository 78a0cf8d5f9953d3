"""Exact first derivatives of a closed-loop root with respect to the identified model.

Every force model closes the loop as a matrix eigenproblem (:mod:`flutterscope.ident.closedloop`),
but each root ``lambda`` is also a root of a small nonlinear eigenproblem in which the
identified coefficients appear linearly::

    T(lambda, Theta, q2) x = 0

Differentiating it at a simple root and multiplying by the left null vector ``xl``
(``xl^H T = 0``) gives the implicit-function theorem for eigenvalues::

    d lambda = - xl^H (dT) x / (xl^H T_lambda x)          (T_lambda = dT / d lambda)

so the derivative along *every* coefficient at once costs one small SVD of ``T`` (its
smallest singular pair is ``xl, x``), not a perturbed eigenproblem per coefficient; the
functions here take many roots at once (every branch at every grid point of a diagram),
their SVDs stacked. Less still where ``x`` is known (the displacement part of the root's
eigenvector, which a tracked sweep has: one bordered solve for ``xl``,
:func:`left_null_vectors`) or ``T`` is 2 x 2 (both in closed form, :func:`null_vectors`).
Written per model:

- rational (Roger form, :class:`~flutterscope.ident.rational.RationalModel`), on the
  structural coordinates ``u``: ``T(s) = M s^2 + D s + K - q2 Q(p)``, ``p = s b / V``,
  ``Q(p) = A0 + A1 p + A2 p^2 + sum_j A_{j+2} p / (p + beta_j)`` (the paper's eq. 20);
- FIR/ARX (:class:`~flutterscope.ident.mimo.MimoModel`, eqs. 1-4) in the multiplier
  ``z = exp(s dt)``, on ``[s, f]`` (held structural state ``s = [q, q']`` and force ``f``)::

      | z I - Phi                         -(Gamma0 + z Gamma1)        |
      | -q2 sum_n z^-n [b_n  a_n]         I - sum_n c_n z^-n          |

  from the closed loop of :func:`~flutterscope.ident.closedloop.fir_transition`, and
  ``d lambda = d z / (z dt)``.

In both the derivative with respect to the coefficient of regressor column ``c`` in output
row ``r`` is ``conj(xl_f[r]) psi_c / (xl^H T_lambda x)``: ``xl_f`` the force rows of the left
vector, ``psi`` the regressor row of the mode itself (e.g. ``q2 p u_m`` for the
``(b/V) q'`` column of mode ``m``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from flutterscope.ident.data import RunCondition
from flutterscope.model.statespace import closed_form_null_vectors


@dataclass(frozen=True)
class RootDerivatives:
    """First derivatives of ``n_roots`` closed-loop roots ``lambda`` [1/s].

    ``d lambda / d Theta`` of a root is the outer product of a weight per output row and the
    regressor row of the mode itself (module docstring), kept as those two factors: the
    variances project them on the covariance's factors one each, never the full array.

    Attributes
    ----------
    output_weights : ndarray of complex, shape (n_roots, n_modes)
        ``conj(xl_f[r]) / (xl^H T_lambda x)`` of each output row ``r``.
    regressor_values : ndarray of complex, shape (n_roots, n_parameters)
        ``psi_c``, the regressor columns' values on the root's mode (zero on the drift's);
        only the product of the two factors has units (``d lambda / d Theta`` [1/s]) and
        a model may keep a common scalar (e.g. ``q2``) in either.
    log_lags : ndarray of complex, shape (n_roots, n_lags)
        ``d lambda / d ln beta_j`` at fixed ``Theta`` [1/s]; no columns for a model without
        lag roots.
    dynamic_pressure : ndarray of complex, shape (n_roots,)
        ``d lambda / d q2`` at fixed model [1/(s Pa)].
    """

    output_weights: np.ndarray
    regressor_values: np.ndarray
    log_lags: np.ndarray
    dynamic_pressure: np.ndarray

    @property
    def coefficients(self) -> np.ndarray:
        """``d lambda / d Theta`` in the regressor's layout of ``Theta`` [1/s], shape
        (n_roots, n_modes, n_parameters): the outer product of the two factors, for checks
        (the prediction's bands project the factors themselves and never build it)."""
        return self.output_weights[:, :, None] * self.regressor_values[:, None, :]


def null_vectors(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right null vectors of (numerically) singular square matrices.

    Parameters
    ----------
    matrices : ndarray, shape (..., n, n)

    Returns
    -------
    left, right : ndarray of complex, shape (..., n)
        Unit vectors with ``left^H matrix ~ 0`` and ``matrix right ~ 0``: the singular pair
        of each matrix's smallest singular value; of a 2 x 2 matrix in closed form
        (:func:`~flutterscope.model.statespace.closed_form_null_vectors`: the SVD's vectors
        to rounding up to a phase, which the root derivatives do not depend on, without the
        SVD's cost).
    """
    if matrices.shape[-1] == 2:
        return closed_form_null_vectors(matrices)
    left, _, right_h = np.linalg.svd(matrices)
    return left[..., :, -1], right_h[..., -1, :].conj()


def shapes_spare_svds(n_modes: int) -> bool:
    """Whether known displacement shapes spare :func:`rational_root_derivatives` the SVDs
    of its null vectors: of more than 2 modes (of 2, :func:`null_vectors` gives both in
    closed form, cheaper than the bordered solve, and the shapes are not used)."""
    return n_modes > 2


def left_null_vectors(matrices: np.ndarray, right: np.ndarray, slopes: np.ndarray
                      ) -> np.ndarray | None:
    """Left null vectors of singular square matrices whose right ones are known.

    The bordered system ``[[T^H, x], [(T' x)^H, 0]] [xl; mu] = [0; 1]`` is regular at a
    simple root (``xl^H T' x != 0``, ``T'`` the slope ``dT / d lambda``) and gives ``mu = 0``
    and ``xl^H T = 0``: one small solve instead of an SVD, when the eigenproblem gave ``x``.

    Parameters
    ----------
    matrices, slopes : ndarray, shape (k, n, n)
        ``T`` and ``T'`` of each root.
    right : ndarray of complex, shape (k, n)
        ``x`` with ``T x ~ 0``.

    Returns
    -------
    ndarray of complex, shape (k, n), or None
        ``xl`` (``xl^H T' x = 1``); None when a bordered system is singular or its solution
        not finite (a defective root: :func:`null_vectors` then).
    """
    k, n = right.shape
    bordered = np.zeros((k, n + 1, n + 1), dtype=complex)
    bordered[:, :n, :n] = np.swapaxes(matrices, 1, 2).conj()
    bordered[:, :n, n] = right
    bordered[:, n, :n] = np.sum(slopes * right[:, None, :], axis=2).conj()
    unit = np.zeros((k, n + 1, 1), dtype=complex)
    unit[:, n] = 1.0
    try:
        solution = np.linalg.solve(bordered, unit)[:, :n, 0]
    except np.linalg.LinAlgError:
        return None
    return solution if np.isfinite(solution).all() else None


def _null_vectors(matrices: np.ndarray, slopes: np.ndarray, shapes: np.ndarray | None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``left, right`` null vectors of ``matrices`` (shape (k, n, n)): from the known right
    ones (``shapes``, zero rows unknown) by :func:`left_null_vectors`, the rest by
    :func:`null_vectors`."""
    if shapes is None or not shapes_spare_svds(matrices.shape[-1]):
        return null_vectors(matrices)
    right = np.array(shapes, dtype=complex)
    known = (right != 0).any(axis=1)
    left = np.zeros_like(right)
    if known.any():
        found = left_null_vectors(matrices[known], right[known], slopes[known])
        if found is None:
            return null_vectors(matrices)
        left[known] = found
    if not known.all():
        left[~known], right[~known] = null_vectors(matrices[~known])
    return left, right


def _quadratic(left: np.ndarray, matrices: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``left_k^H matrices_k right_k`` for each ``k``: shapes (k, n), (k, n, n), (k, n)."""
    return (left.conj()[:, None, :] @ matrices @ right[:, :, None])[:, 0, 0]


def _loaded_inverse(dynamic_pressure: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """``1 / (xl^H T_lambda x)``, and 0 where ``q2 = 0``: there a structural root does not
    depend on the identified model at all (also at the defective double root ``lambda = 0``
    of a rigid-body mode, where the denominator vanishes)."""
    return np.divide(1.0, denominator, out=np.zeros_like(denominator),
                     where=dynamic_pressure != 0)


def _ratio(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """``numerator / denominator``, NaN where the root is defective (denominator 0) and the
    derivative does not exist."""
    return np.divide(numerator, denominator, out=np.full_like(denominator, np.nan),
                     where=denominator != 0)


def rational_root_derivatives(
    roger_coefficients: np.ndarray,
    lags: np.ndarray,
    condition: RunCondition,
    velocity: float,
    density: np.ndarray,
    eigenvalues: np.ndarray,
    shapes: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of roots of the Roger-form closed loop (module docstring).

    Parameters
    ----------
    roger_coefficients, lags, condition
        The identified ``A0, A1, A2, A3, ...`` of ``f / q1``, their ``beta_j`` and the run's
        structure and ``b``, as :func:`~flutterscope.ident.closedloop.rational_eigenproblem`
        takes them.
    velocity : float
        [m/s].
    density : array_like, shape (n_roots,) or scalar
        Of each root's condition [kg/m^3]; ``q2 = density velocity^2 / 2``.
    eigenvalues : ndarray of complex, shape (n_roots,)
        Simple roots of the closed loop at those conditions [1/s].
    shapes : ndarray of complex, shape (n_roots, n_modes), optional
        Each root's displacement shape (the ``q`` part of its eigenvector: the right null
        vector of ``T``) when the eigenproblem gave it, a zero row where not: the left null
        vectors then come from one bordered solve (:func:`left_null_vectors`) instead of
        the SVDs (their direction to rounding, scaled as the derivative needs: what the
        root derivatives come out of is the same).

    Returns
    -------
    output_weights : ndarray of complex, shape (n_roots, n_modes)
    roger_values : ndarray of complex, shape (n_roots, 3 + n_lags, n_modes)
        ``d lambda / d A_c[r, m] = output_weights[r] roger_values[c, m]`` [1/s]: the rank-one
        factors (:class:`RootDerivatives`) in Roger's layout.
    log_lags : ndarray of complex, shape (n_roots, n_lags)
        ``d lambda / d ln beta_j`` [1/s].
    dynamic_pressure : ndarray of complex, shape (n_roots,)
        ``d lambda / d q2`` [1/(s Pa)].
    """
    lags = np.asarray(lags, dtype=float).reshape(-1)
    eigenvalues = np.asarray(eigenvalues, dtype=complex).reshape(-1)
    dynamic_pressure = 0.5 * np.asarray(density) * velocity**2
    if dynamic_pressure.shape != eigenvalues.shape:  # one density for all
        dynamic_pressure = np.broadcast_to(dynamic_pressure, eigenvalues.shape)
    time_scale = condition.reference_length / velocity
    n_roots, n_modes = len(eigenvalues), condition.mass.shape[0]
    p = eigenvalues * time_scale
    lag_denominator = p[:, None] + lags
    gains = np.empty((n_roots, 3 + len(lags)), dtype=complex)  # dQ / dA_c
    gains[:, 0], gains[:, 1], gains[:, 2] = 1.0, p, p * p
    gains[:, 3:] = p[:, None] / lag_denominator
    gain_slopes = np.empty_like(gains)  # d gains / dp
    gain_slopes[:, 0], gain_slopes[:, 1], gain_slopes[:, 2] = 0.0, 1.0, 2.0 * p
    lag_square = lag_denominator**2
    gain_slopes[:, 3:] = lags / lag_square
    # Matrix products over the flattened A_c (einsum's loops cost ten times more here).
    flat = roger_coefficients.reshape(len(roger_coefficients), -1)
    aerodynamics = (gains @ flat).reshape(n_roots, n_modes, n_modes)  # Q(p)
    lam = eigenvalues[:, None, None]
    load = dynamic_pressure[:, None, None]
    characteristic = (condition.mass * lam**2 + condition.damping * lam + condition.stiffness
                      - load * aerodynamics)
    slope = (2.0 * lam * condition.mass + condition.damping
             - load * time_scale * (gain_slopes @ flat).reshape(n_roots, n_modes, n_modes))
    left, right = _null_vectors(characteristic, slope, shapes)
    left_h = left.conj()  # rows of xl^H
    outer = left_h[:, :, None] * right[:, None, :]  # xl^H M x = sum(outer * M)
    denominator = np.sum(outer * slope, axis=(1, 2))
    scale = dynamic_pressure * _loaded_inverse(dynamic_pressure, denominator)
    # dT / dA_c[r, m] = -q2 gains[c] e_r e_m^T
    output_weights = scale[:, None] * left_h
    roger_values = gains[:, :, None] * right[:, None, :]
    # dT / d ln beta_j = q2 beta_j p / (p + beta_j)^2 A_{j+2}
    lag_terms = outer.reshape(n_roots, -1) @ flat[3:].T
    log_lags = -scale[:, None] * lags * p[:, None] / lag_square * lag_terms
    # dT / d q2 = -Q(p)
    return (output_weights, roger_values, log_lags,
            _ratio(np.sum(outer * aerodynamics, axis=(1, 2)), denominator))


def fir_root_derivatives(
    coefficients: np.ndarray,
    order: int,
    autoregressive: int,
    structure: tuple[np.ndarray, ...],
    dt: float,
    dynamic_pressure: np.ndarray,
    eigenvalues: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of roots ``ln(z) / dt`` of the FIR/ARX closed loop (module docstring).

    Parameters
    ----------
    coefficients : ndarray, shape (n_modes, (2 order + autoregressive) n_modes)
        ``Theta`` in the :class:`~flutterscope.ident.regressors.FirRegressor` layout
        ``[a_0 .. a_{N-1}, b_0 .. b_{N-1}, c_1 .. c_Na]`` (on ``q'``, ``q``, ``f / q1``).
    order, autoregressive : int
        ``N`` (FIR taps on ``q`` and ``q'``) and ``Na`` (on ``f``), as the model's.
    structure : tuple
        :func:`~flutterscope.ident.closedloop.structure_first_order_hold` of the run.
    dt : float
        [s].
    dynamic_pressure : array_like, shape (n_roots,) or scalar
        ``q2`` of each root's condition [Pa].
    eigenvalues : ndarray of complex, shape (n_roots,)
        Simple roots ``ln(z) / dt`` of the closed loop at those conditions [1/s].

    Returns
    -------
    output_weights : ndarray of complex, shape (n_roots, n_modes)
    regressor_values : ndarray of complex, shape (n_roots, n_parameters)
        ``d lambda / d Theta[r, c] = output_weights[r] regressor_values[c]`` [1/s]
        (:class:`RootDerivatives`).
    dynamic_pressure : ndarray of complex, shape (n_roots,)
        ``d lambda / d q2`` [1/(s Pa)].
    """
    transition, hold_now, hold_next = structure
    m = coefficients.shape[0]
    blocks = coefficients.reshape(m, 2 * order + autoregressive, m).transpose(1, 0, 2)
    motion = np.concatenate([blocks[order : 2 * order], blocks[:order]], axis=2)  # [b_n a_n]
    recursion = blocks[2 * order :]
    eigenvalues = np.asarray(eigenvalues, dtype=complex).reshape(-1)
    load = np.broadcast_to(np.asarray(dynamic_pressure, dtype=float), eigenvalues.shape)
    z = np.exp(eigenvalues * dt)[:, None]
    delays = z ** -np.arange(order)  # (k, N): z^-n, n = 0 .. N-1
    recursion_delays = z ** -np.arange(1.0, autoregressive + 1)  # (k, Na): n = 1 .. Na
    motion_gain = np.einsum("kn,nij->kij", delays, motion)
    n_roots, motion_rows = len(eigenvalues), slice(0, 2 * m)
    force_rows = slice(2 * m, 3 * m)
    characteristic = np.zeros((n_roots, 3 * m, 3 * m), dtype=complex)
    characteristic[:, motion_rows, motion_rows] = z[:, :, None] * np.eye(2 * m) - transition
    characteristic[:, motion_rows, force_rows] = -(hold_now + z[:, :, None] * hold_next)
    characteristic[:, force_rows, motion_rows] = -load[:, None, None] * motion_gain
    characteristic[:, force_rows, force_rows] = np.eye(m) - np.einsum(
        "kn,nij->kij", recursion_delays, recursion)
    slope = np.zeros_like(characteristic)  # d / dz
    slope[:, motion_rows, motion_rows] = np.eye(2 * m)
    slope[:, motion_rows, force_rows] = -hold_next
    slope[:, force_rows, motion_rows] = load[:, None, None] * np.einsum(
        "kn,nij->kij", np.arange(order) * delays / z, motion)
    slope[:, force_rows, force_rows] = np.einsum(
        "kn,nij->kij", np.arange(1.0, autoregressive + 1) * recursion_delays / z, recursion)
    left, right = null_vectors(characteristic)
    force_left = left[:, force_rows].conj()
    q, qdot, force = right[:, :m], right[:, m : 2 * m], right[:, force_rows]
    # The mode's own regressor row: [q2 z^-n q'], [q2 z^-n q], [z^-n f] (f = q2 g).
    mode_row = np.hstack([
        load[:, None] * (delays[:, :, None] * qdot[:, None, :]).reshape(n_roots, -1),
        load[:, None] * (delays[:, :, None] * q[:, None, :]).reshape(n_roots, -1),
        (recursion_delays[:, :, None] * force[:, None, :]).reshape(n_roots, -1),
    ])
    denominator = _quadratic(left, slope, right) * z[:, 0] * dt  # d lambda = d z / (z dt)
    pressure = np.einsum("ki,kij,kj->k", force_left, motion_gain, right[:, motion_rows])
    return (force_left * _loaded_inverse(load, denominator)[:, None], mode_row,
            _ratio(pressure, denominator))
