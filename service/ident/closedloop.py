"""Identified force models closed with the known structure: eigenproblem closures.

Each closure has the signature of :data:`flutterscope.model.eigenproblems.Eigenproblem`:
``eigenproblem(velocity, density) -> (eigenvalues [1/s], q-part of eigenvectors)``, so
:func:`flutterscope.model.flutter.trace_branches` tracks its structural branches.
docs/method.md §7.1: a force model identified at ``q1`` predicts ``(q2 / q1)`` times
itself at ``q2``; the identified coefficients are those of ``f / q1``, so they are simply
multiplied by ``q2``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from flutterscope.ident.data import RunCondition
from flutterscope.model.eigenproblems import Eigenproblem, statespace_eigenproblem
from flutterscope.model.statespace import RationalAerodynamics

#: Smallest |z| used in ``ln(z) / dt``: history states of an FIR loop sit at z = 0.
_SMALLEST_MULTIPLIER = 1e-300


def rational_eigenproblem(
    roger_coefficients: np.ndarray, lags: np.ndarray, condition: RunCondition
) -> Eigenproblem:
    """The appendix-A state space of the structure with identified Roger aerodynamics.

    Parameters
    ----------
    roger_coefficients : ndarray, shape (3 + n_lags, n_modes, n_modes)
        ``A0, A1, A2, A3, ...`` of ``f / q1`` [-].
    lags : ndarray, shape (n_lags,)
        ``beta_j`` [-].
    condition : RunCondition
        Structure and ``b``.
    """
    aerodynamics = RationalAerodynamics.from_roger(roger_coefficients, lags)
    return statespace_eigenproblem(
        condition.mass,
        condition.damping,
        condition.stiffness,
        aerodynamics,
        condition.reference_length,
    )


def structure_first_order_hold(condition: RunCondition) -> tuple[np.ndarray, ...]:
    """Exact step of ``M q'' + D q' + K q = f`` for ``f`` linear between samples.

    ``s_{k+1} = transition s_k + hold_now f_k + hold_next f_{k+1}`` with ``s = [q, q']``.

    Returns
    -------
    transition : ndarray, shape (2 n_modes, 2 n_modes)
    hold_now, hold_next : ndarray, shape (2 n_modes, n_modes)
    """
    n = condition.n_modes
    dt = condition.dt
    augmented = np.zeros((4 * n, 4 * n))
    augmented[:n, n : 2 * n] = np.eye(n) * dt
    augmented[n : 2 * n, :n] = -np.linalg.solve(condition.mass, condition.stiffness) * dt
    augmented[n : 2 * n, n : 2 * n] = -np.linalg.solve(condition.mass, condition.damping) * dt
    augmented[n : 2 * n, 2 * n : 3 * n] = np.linalg.inv(condition.mass) * dt
    augmented[2 * n : 3 * n, 3 * n :] = np.eye(n)  # the force's ramp over the step
    propagator = scipy.linalg.expm(augmented)[: 2 * n]
    ramp = propagator[:, 3 * n :]
    return propagator[:, : 2 * n], propagator[:, 2 * n : 3 * n] - ramp, ramp


def fir_transition(
    coefficients: np.ndarray,
    order: int,
    autoregressive: int,
    dynamic_pressure: float,
    structure: tuple[np.ndarray, ...],
) -> np.ndarray:
    """Closed-loop transition matrix of an FIR/ARX force model and the held structure.

    With ``g = f / q1 = sum_n (a_n q'_{k-n} + b_n q_{k-n}) + sum_n c_n g_{k-n}`` (eqs. 1-4)
    and ``f = q2 g``, the state ``z_k = [s_k .. s_{k-N+1}, f_{k-1} .. f_{k-Na}]`` obeys::

        f_k     = F z_k
        f_{k+1} = G0 s_{k+1} + R z_k                     (R includes c_1 f_k = c_1 F z_k)
        (I - hold_next G0) s_{k+1} = (transition E0 + hold_now F + hold_next R) z_k

    Parameters
    ----------
    coefficients : ndarray, shape (n_modes, (2 order + autoregressive) n_modes)
        Identified ``Theta`` in the :class:`~flutterscope.ident.regressors.FirRegressor`
        layout.
    order, autoregressive : int
    dynamic_pressure : float
        ``q2`` [Pa].
    structure : tuple
        :func:`structure_first_order_hold` of the run.

    Returns
    -------
    ndarray, shape (2 n_modes order + n_modes autoregressive, same)
    """
    transition, hold_now, hold_next = structure
    m = coefficients.shape[0]
    blocks = coefficients.reshape(m, 2 * order + autoregressive, m).transpose(1, 0, 2)
    rate, displacement, recursion = (
        blocks[:order],
        blocks[order : 2 * order],
        blocks[2 * order :],
    )
    n_motion = 2 * m * order
    size = n_motion + m * autoregressive
    # g_k as a row block over z_k: [b_n, a_n] acts on s_{k-n} = [q, q'], c_n on f_{k-n}.
    motion_gain = dynamic_pressure * np.concatenate([displacement, rate], axis=2)  # (N, m, 2m)
    force_now = np.zeros((m, size))
    force_now[:, :n_motion] = motion_gain.transpose(1, 0, 2).reshape(m, n_motion)
    for n in range(1, autoregressive + 1):
        force_now[:, n_motion + (n - 1) * m : n_motion + n * m] = recursion[n - 1]
    # f_{k+1} = G0 s_{k+1} + rest; rest over z_k: the s-blocks move one place, f_k = F z_k.
    rest = np.zeros((m, size))
    for n in range(1, order):
        rest[:, 2 * m * (n - 1) : 2 * m * n] = motion_gain[n]
    if autoregressive:
        rest += recursion[0] @ force_now
        for n in range(2, autoregressive + 1):
            rest[:, n_motion + (n - 2) * m : n_motion + (n - 1) * m] += recursion[n - 1]
    select_current = np.zeros((2 * m, size))
    select_current[:, : 2 * m] = np.eye(2 * m)
    next_state = np.linalg.solve(
        np.eye(2 * m) - hold_next @ motion_gain[0],
        transition @ select_current + hold_now @ force_now + hold_next @ rest,
    )
    matrix = np.zeros((size, size))
    matrix[: 2 * m] = next_state
    matrix[2 * m : n_motion, : n_motion - 2 * m] = np.eye(n_motion - 2 * m)
    if autoregressive:
        matrix[n_motion : n_motion + m] = force_now
        matrix[n_motion + m :, n_motion : size - m] = np.eye(m * (autoregressive - 1))
    return matrix


def fir_eigenproblem(
    coefficients: np.ndarray, order: int, autoregressive: int, condition: RunCondition
) -> Eigenproblem:
    """Eigenvalues ``ln(z) / dt`` of :func:`fir_transition` at ``q2 = rho V^2 / 2``.

    The ``q`` part of each eigenvector is the first ``n_modes`` entries of ``z_k``.
    """
    structure = structure_first_order_hold(condition)
    n_modes, dt = condition.n_modes, condition.dt

    def eigenproblem(velocity: float, density: float) -> tuple[np.ndarray, np.ndarray]:
        matrix = fir_transition(
            coefficients, order, autoregressive, 0.5 * density * velocity**2, structure
        )
        multipliers, vectors = np.linalg.eig(matrix)
        magnitude = np.maximum(np.abs(multipliers), _SMALLEST_MULTIPLIER)
        return (np.log(magnitude) + 1j * np.angle(multipliers)) / dt, vectors[:n_modes]

    return eigenproblem
