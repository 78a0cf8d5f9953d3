"""Exact first derivatives of a closed-loop root with respect to the identified model.

Every force model closes the loop as a matrix eigenproblem (:mod:`flutterscope.ident.closedloop`),
but each root ``lambda`` is also a root of a small nonlinear eigenproblem in which the
identified coefficients appear linearly::

    T(lambda, Theta, q2) x = 0

Differentiating it at a simple root and multiplying by the left null vector ``xl``
(``xl^H T = 0``) gives the implicit-function theorem for eigenvalues::

    d lambda = - xl^H (dT) x / (xl^H T_lambda x)          (T_lambda = dT / d lambda)

so the derivative along *every* coefficient at once costs one small SVD of ``T`` (its
smallest singular pair is ``xl, x``), not a perturbed eigenproblem per coefficient.
Written per model:

- rational (Roger form, :class:`~flutterscope.ident.models.RationalModel`), on the
  structural coordinates ``u``: ``T(s) = M s^2 + D s + K - q2 Q(p)``, ``p = s b / V``,
  ``Q(p) = A0 + A1 p + A2 p^2 + sum_j A_{j+2} p / (p + beta_j)`` (the paper's eq. 20);
- FIR/ARX (:class:`~flutterscope.ident.models.MimoModel`, eqs. 1-4) in the multiplier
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


@dataclass(frozen=True)
class RootDerivatives:
    """First derivatives of one closed-loop root ``lambda`` [1/s].

    Attributes
    ----------
    coefficients : ndarray of complex, shape (n_modes, n_parameters)
        ``d lambda / d Theta`` in the regressor's layout of ``Theta`` [1/s].
    log_lags : ndarray of complex, shape (n_lags,)
        ``d lambda / d ln beta_j`` at fixed ``Theta`` [1/s]; empty for a model without lag
        roots.
    dynamic_pressure : complex
        ``d lambda / d q2`` at fixed model [1/(s Pa)].
    """

    coefficients: np.ndarray
    log_lags: np.ndarray
    dynamic_pressure: complex


def null_vectors(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right null vectors of a (numerically) singular square matrix.

    Returns
    -------
    left, right : ndarray of complex, shape (n,)
        Unit vectors with ``left^H matrix ~ 0`` and ``matrix right ~ 0``: the singular pair
        of the smallest singular value.
    """
    left, _, right_h = np.linalg.svd(matrix)
    return left[:, -1], right_h[-1].conj()


def rational_root_derivatives(
    roger_coefficients: np.ndarray,
    lags: np.ndarray,
    condition: RunCondition,
    velocity: float,
    density: float,
    eigenvalue: complex,
) -> tuple[np.ndarray, np.ndarray, complex]:
    """Derivatives of a root of the Roger-form closed loop (module docstring).

    Parameters
    ----------
    roger_coefficients : ndarray, shape (3 + n_lags, n_modes, n_modes)
        ``A0, A1, A2, A3, ...`` of ``f / q1`` [-].
    lags : ndarray, shape (n_lags,)
        ``beta_j`` [-].
    condition : RunCondition
        Structure ``M, D, K`` and ``b``.
    velocity : float
        [m/s].
    density : float
        [kg/m^3]; ``q2 = density velocity^2 / 2``.
    eigenvalue : complex
        A simple root of the closed loop at this condition [1/s].

    Returns
    -------
    roger : ndarray of complex, shape (3 + n_lags, n_modes, n_modes)
        ``d lambda / d A_c[r, m]`` [1/s].
    log_lags : ndarray of complex, shape (n_lags,)
        ``d lambda / d ln beta_j`` [1/s].
    dynamic_pressure : complex
        ``d lambda / d q2`` [1/(s Pa)].
    """
    lags = np.asarray(lags, dtype=float).reshape(-1)
    dynamic_pressure = 0.5 * density * velocity**2
    time_scale = condition.reference_length / velocity
    p = eigenvalue * time_scale
    lag_gains = p / (p + lags)
    gains = np.concatenate([[1.0, p, p * p], lag_gains])  # d Q / d A_c
    gain_slopes = np.concatenate([[0.0, 1.0, 2.0 * p], lags / (p + lags) ** 2])  # d/dp
    aerodynamics = np.tensordot(gains, roger_coefficients, axes=1)
    characteristic = (
        condition.mass * eigenvalue**2 + condition.damping * eigenvalue + condition.stiffness
        - dynamic_pressure * aerodynamics
    )
    left, right = null_vectors(characteristic)
    slope = (
        2.0 * eigenvalue * condition.mass + condition.damping
        - dynamic_pressure * time_scale * np.tensordot(gain_slopes, roger_coefficients, axes=1)
    )
    denominator = left.conj() @ slope @ right
    # dT / dA_c[r, m] = -q2 gains[c] e_r e_m^T
    roger = dynamic_pressure * gains[:, None, None] * np.outer(left.conj(), right) / denominator
    # dT / d ln beta_j = q2 beta_j p / (p + beta_j)^2 A_{j+2}
    lag_terms = np.array([left.conj() @ a @ right for a in roger_coefficients[3:]])
    log_lags = -dynamic_pressure * lags * p / (p + lags) ** 2 * lag_terms / denominator
    # dT / d q2 = -Q(p)
    return roger, log_lags, complex(left.conj() @ aerodynamics @ right / denominator)


def fir_root_derivatives(
    coefficients: np.ndarray,
    order: int,
    autoregressive: int,
    structure: tuple[np.ndarray, ...],
    dt: float,
    dynamic_pressure: float,
    eigenvalue: complex,
) -> tuple[np.ndarray, complex]:
    """Derivatives of a root ``ln(z) / dt`` of the FIR/ARX closed loop (module docstring).

    Parameters
    ----------
    coefficients : ndarray, shape (n_modes, (2 order + autoregressive) n_modes)
        ``Theta`` in the :class:`~flutterscope.ident.regressors.FirRegressor` layout
        ``[a_0 .. a_{N-1}, b_0 .. b_{N-1}, c_1 .. c_Na]`` (on ``q'``, ``q``, ``f / q1``).
    order, autoregressive : int
    structure : tuple
        :func:`~flutterscope.ident.closedloop.structure_first_order_hold` of the run.
    dt : float
        [s].
    dynamic_pressure : float
        ``q2`` [Pa].
    eigenvalue : complex
        A simple root ``ln(z) / dt`` of the closed loop at ``q2`` [1/s].

    Returns
    -------
    coefficients : ndarray of complex, shape like ``coefficients``
        ``d lambda / d Theta`` [1/s].
    dynamic_pressure : complex
        ``d lambda / d q2`` [1/(s Pa)].
    """
    transition, hold_now, hold_next = structure
    m = coefficients.shape[0]
    blocks = coefficients.reshape(m, 2 * order + autoregressive, m).transpose(1, 0, 2)
    motion = np.concatenate([blocks[order : 2 * order], blocks[:order]], axis=2)  # [b_n a_n]
    recursion = blocks[2 * order :]
    z = np.exp(eigenvalue * dt)
    delays = z ** -np.arange(order)  # z^-n, n = 0 .. N-1
    recursion_delays = z ** -np.arange(1.0, autoregressive + 1)  # z^-n, n = 1 .. Na
    motion_gain = np.tensordot(delays, motion, axes=1)
    identity = np.eye(2 * m)
    characteristic = np.block([
        [z * identity - transition, -(hold_now + z * hold_next)],
        [-dynamic_pressure * motion_gain,
         np.eye(m) - np.tensordot(recursion_delays, recursion, axes=1)],
    ])
    slope = np.block([
        [identity, -hold_next],
        [dynamic_pressure * np.tensordot(np.arange(order) * delays / z, motion, axes=1),
         np.tensordot(np.arange(1.0, autoregressive + 1) * recursion_delays / z, recursion,
                      axes=1)],
    ])
    left, right = null_vectors(characteristic)
    force_left = left[2 * m :].conj()
    q, qdot, force = right[:m], right[m : 2 * m], right[2 * m :]
    # The mode's own regressor row: [q2 z^-n q'], [q2 z^-n q], [z^-n f] (f = q2 g).
    mode_row = np.concatenate([
        dynamic_pressure * np.outer(delays, qdot).ravel(),
        dynamic_pressure * np.outer(delays, q).ravel(),
        np.outer(recursion_delays, force).ravel(),
    ])
    to_eigenvalue = 1.0 / ((left.conj() @ slope @ right) * z * dt)
    gradient = np.outer(force_left, mode_row) * to_eigenvalue
    return gradient, complex(force_left @ motion_gain @ right[: 2 * m] * to_eigenvalue)
