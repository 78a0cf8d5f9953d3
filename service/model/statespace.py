"""Rational aerodynamics in state-space form and the coupled aeroelastic system.

Every rational function approximation of ``Q(ik)`` (Roger's shared lags, the paper's
per-element Pade fits, the identified rational regression) is brought to one form in the
reduced Laplace variable ``p = s b / V`` (docs/method.md §2.4, the paper's eqs. 20-21)::

    Q(p) = Q0 + Q1 p + Q2 p^2 + C (p I - A)^-1 B

In physical time, with aerodynamic states ``x_a``, this reads::

    f = dynamic_pressure * (Q0 q + Q1 (b/V) q' + Q2 (b/V)^2 q'' + C x_a)
    (b/V) x_a' = A x_a + B q

Coupled to ``M q'' + D q' + K q = f`` it gives the first-order system ``X' = S X`` with
``X = [q, q', x_a]`` (the paper's appendix A, eqs. 22-26: ``Q2`` adds to the mass,
``Q1`` to the damping, ``Q0`` to the stiffness)::

        | 0            I            0          |
    S = | -Me^-1 Ke   -Me^-1 De    Me^-1 qd C  |     Me = M - qd (b/V)^2 Q2
        | (V/b) B      0            (V/b) A    |     De = D - qd (b/V) Q1
                                                     Ke = K - qd Q0

Its eigenvalues are the exact damping and frequency of that linear system (docs/method.md §3.1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from flutterscope.validation import validate_number

if TYPE_CHECKING:
    from flutterscope.model.aeroelastic import GafTable


@dataclass(frozen=True)
class RationalAerodynamics:
    """``Q(p) = Q0 + Q1 p + Q2 p^2 + C (p I - A)^-1 B`` in the reduced variable ``p = s b / V``.

    Attributes
    ----------
    q0, q1, q2 : ndarray, shape (n_modes, n_modes)
        Polynomial part [-].
    state_matrix : ndarray, shape (n_states, n_states)
        ``A`` of the aerodynamic states, in reduced time; stable when all its eigenvalues
        have negative real parts.
    input_matrix : ndarray, shape (n_states, n_modes)
        ``B``: the states are driven by the generalized coordinates ``q``.
    output_matrix : ndarray, shape (n_modes, n_states)
        ``C``.
    """

    q0: np.ndarray
    q1: np.ndarray
    q2: np.ndarray
    state_matrix: np.ndarray
    input_matrix: np.ndarray
    output_matrix: np.ndarray

    @property
    def n_modes(self) -> int:
        return self.q0.shape[0]

    @property
    def n_states(self) -> int:
        return self.state_matrix.shape[0]

    @classmethod
    def from_roger(cls, coefficients: np.ndarray, lags: np.ndarray) -> RationalAerodynamics:
        """Roger's form ``Q(p) = A0 + A1 p + A2 p^2 + sum_j A_{j+2} p / (p + beta_j)``.

        Each lag term is rewritten as ``A (1 - beta / (p + beta))``, so one block of
        ``n_modes`` states per lag, driven by ``q``: ``p x_j = -beta_j x_j + q``.

        Parameters
        ----------
        coefficients : ndarray, shape (3 + n_lags, n_modes, n_modes)
            ``A0, A1, A2, A3, ...`` [-].
        lags : ndarray, shape (n_lags,)
            Lag roots ``beta_j > 0`` in reduced frequency [-].
        """
        coefficients = np.asarray(coefficients, dtype=float)
        lags = np.asarray(lags, dtype=float).reshape(-1)
        n_modes = coefficients.shape[1]
        identity = np.eye(n_modes)
        lag_matrices = coefficients[3:]
        return cls(
            q0=coefficients[0] + lag_matrices.sum(axis=0),
            q1=coefficients[1],
            q2=coefficients[2],
            state_matrix=np.diag(np.repeat(-lags, n_modes)),  # kron(diag(-lags), I)
            input_matrix=np.tile(identity, (len(lags), 1)),
            output_matrix=np.hstack([-beta * a for beta, a in zip(lags, lag_matrices, strict=True)])
            if len(lags)
            else np.zeros((n_modes, 0)),
        )

    def evaluate(self, p: np.ndarray) -> np.ndarray:
        """``Q(p)`` at reduced Laplace variables ``p`` (``p = i k`` on the frequency axis).

        Parameters
        ----------
        p : array_like of complex, shape (n_p,)

        Returns
        -------
        ndarray of complex, shape (n_p, n_modes, n_modes)
        """
        p = np.atleast_1d(np.asarray(p, dtype=complex))
        values = self.q0 + p[:, None, None] * self.q1 + (p**2)[:, None, None] * self.q2
        if self.n_states:
            identity = np.eye(self.n_states)
            resolvent_b = np.linalg.solve(
                p[:, None, None] * identity - self.state_matrix, self.input_matrix
            )
            values = values + self.output_matrix @ resolvent_b
        return values


def effective_structure(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    aerodynamics: RationalAerodynamics,
    reference_length: float,
    velocity: float,
    dynamic_pressure: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Me, De, Ke``: the structure with the polynomial part of ``Q`` moved to the left.

    Appendix A (eqs. 22-26): ``Q2`` adds to the mass, ``Q1`` to the damping, ``Q0`` to the
    stiffness, with ``p = s b/V``. Arguments as in :func:`aeroelastic_system`.

    Returns
    -------
    effective_mass, effective_damping, effective_stiffness : ndarray, shape (n_modes, n_modes)
        ``M - qd (b/V)^2 Q2``, ``D - qd (b/V) Q1``, ``K - qd Q0`` [SI].
    """
    time_scale = reference_length / velocity  # b/V [s]: p = s b/V
    return (
        mass - dynamic_pressure * time_scale**2 * aerodynamics.q2,
        damping - dynamic_pressure * time_scale * aerodynamics.q1,
        stiffness - dynamic_pressure * aerodynamics.q0,
    )


def validate_structure(
    mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray, *, owner: str = ""
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``mass, damping, stiffness`` as float arrays, or ``ValueError`` naming the matrix.

    Parameters
    ----------
    mass, damping, stiffness : array_like, shape (n_modes, n_modes)
        Generalized structural matrices [kg], [kg/s], [N/m]; finite, ``n_modes >= 1``.
    owner : str, default ""
        Prefix of the matrices' names in the message, e.g. ``"RunCondition."``.

    Returns
    -------
    mass, damping, stiffness : ndarray of float, shape (n_modes, n_modes)
    """
    mass = np.asarray(mass, dtype=float)
    if mass.ndim != 2 or mass.shape[0] != mass.shape[1] or mass.shape[0] == 0:
        raise ValueError(
            f"{owner}mass: expected a square matrix of shape (n_modes, n_modes), n_modes >= 1; "
            f"found shape {mass.shape}"
        )
    like_mass = "(n_modes, n_modes) like mass"
    damping = _shaped(damping, f"{owner}damping", mass.shape, like_mass)
    stiffness = _shaped(stiffness, f"{owner}stiffness", mass.shape, like_mass)
    for name, matrix in (("mass", mass), ("damping", damping), ("stiffness", stiffness)):
        _finite(matrix, f"{owner}{name}")
    return mass, damping, stiffness


def validate_aeroelastic_inputs(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    aerodynamics: RationalAerodynamics,
    reference_length: float,
    *,
    velocity: float | None = None,
    dynamic_pressure: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The checks of :func:`aeroelastic_system`: ``ValueError`` naming the field, what was
    expected and what was found.

    Parameters
    ----------
    mass, damping, stiffness : array_like, shape (n_modes, n_modes)
        See :func:`validate_structure`.
    aerodynamics : RationalAerodynamics
        ``q0, q1, q2`` of shape (n_modes, n_modes), ``state_matrix`` (n_states, n_states),
        ``input_matrix`` (n_states, n_modes), ``output_matrix`` (n_modes, n_states); finite.
    reference_length : float
        ``b`` [m], finite and > 0.
    velocity : float, optional
        ``V`` [m/s], finite and > 0 (checked when given).
    dynamic_pressure : float, optional
        [Pa], finite and >= 0 (checked when given).

    Returns
    -------
    mass, damping, stiffness : ndarray of float, shape (n_modes, n_modes)
    """
    mass, damping, stiffness = validate_structure(mass, damping, stiffness)
    n_modes = mass.shape[0]
    state_shape = np.shape(aerodynamics.state_matrix)
    n_states = state_shape[0] if state_shape else 0
    like_mass = "(n_modes, n_modes) like mass"
    expected = {
        "q0": ((n_modes, n_modes), like_mass),
        "q1": ((n_modes, n_modes), like_mass),
        "q2": ((n_modes, n_modes), like_mass),
        "state_matrix": ((n_states, n_states), "(n_states, n_states)"),
        "input_matrix": ((n_states, n_modes), "(n_states, n_modes)"),
        "output_matrix": ((n_modes, n_states), "(n_modes, n_states)"),
    }
    for name, (shape, meaning) in expected.items():
        field = f"aerodynamics.{name}"
        _finite(_shaped(getattr(aerodynamics, name), field, shape, meaning), field)
    validate_number(reference_length, "reference_length", "[m]")
    if velocity is not None:
        validate_number(velocity, "velocity", "[m/s]")
    if dynamic_pressure is not None:
        validate_number(dynamic_pressure, "dynamic_pressure", "[Pa]", allow_zero=True)
    return mass, damping, stiffness


def validate_gaf_table(gaf: GafTable, n_modes: int) -> None:
    """``ValueError`` naming the field unless ``gaf`` tabulates ``n_modes`` modes.

    Parameters
    ----------
    gaf : GafTable
        ``reduced_frequencies`` of shape (n_k,), ``n_k >= 2`` (a spline through them),
        finite and strictly increasing [-]; ``values`` of shape (n_k, n_modes, n_modes),
        finite [-].
    n_modes : int
        Of the structure the table belongs to.
    """
    reduced_frequencies = np.asarray(gaf.reduced_frequencies, dtype=float)
    if reduced_frequencies.ndim != 1 or len(reduced_frequencies) < 2:
        raise ValueError(
            f"gaf.reduced_frequencies: expected shape (n_k,), n_k >= 2; "
            f"found shape {reduced_frequencies.shape}"
        )
    _finite(reduced_frequencies, "gaf.reduced_frequencies")
    not_increasing = np.flatnonzero(np.diff(reduced_frequencies) <= 0)
    if len(not_increasing):
        index = int(not_increasing[0]) + 1
        found, before = (float(reduced_frequencies[i]) for i in (index, index - 1))
        raise ValueError(
            f"gaf.reduced_frequencies: expected strictly increasing values; found {found!r} "
            f"after {before!r} at index {index}"
        )
    shape = (len(reduced_frequencies), n_modes, n_modes)
    meaning = "(n_k, n_modes, n_modes): n_k like gaf.reduced_frequencies, n_modes like mass"
    _finite(_shaped(gaf.values, "gaf.values", shape, meaning, dtype=complex), "gaf.values")


def _shaped(
    matrix, field: str, shape: tuple[int, ...], meaning: str, *, dtype: type = float
) -> np.ndarray:
    matrix = np.asarray(matrix, dtype=dtype)
    if matrix.shape != shape:
        raise ValueError(f"{field}: expected shape {shape} {meaning}; found shape {matrix.shape}")
    return matrix


def _finite(matrix: np.ndarray, field: str) -> None:
    if np.isfinite(matrix).all():  # the common case, without argwhere's cost
        return
    index = tuple(int(i) for i in np.argwhere(~np.isfinite(matrix))[0])
    raise ValueError(
        f"{field}: expected finite values; found {matrix[index]} at index {list(index)}"
    )


def aeroelastic_system(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    aerodynamics: RationalAerodynamics,
    reference_length: float,
    velocity: float,
    dynamic_pressure: float,
) -> np.ndarray:
    """First-order system matrix ``S`` of structure plus aerodynamic states (appendix A).

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Generalized structural matrices [SI].
    aerodynamics : RationalAerodynamics
        Rational approximation of ``Q`` with ``n_states`` aerodynamic states.
    reference_length : float
        ``b`` [m], > 0.
    velocity : float
        ``V`` [m/s], > 0; it turns reduced time into physical time.
    dynamic_pressure : float
        [Pa], finite and >= 0.

    Returns
    -------
    ndarray, shape (2 n_modes + n_states, 2 n_modes + n_states)
        ``S`` in ``X' = S X``, ``X = [q, q', x_a]`` [1/s].

    Raises
    ------
    ValueError
        A matrix of the wrong shape or with a non-finite value, ``b`` or ``V`` not > 0, a
        negative dynamic pressure (:func:`validate_aeroelastic_inputs`); the message names
        the field.
    """
    mass, damping, stiffness = validate_aeroelastic_inputs(
        mass,
        damping,
        stiffness,
        aerodynamics,
        reference_length,
        velocity=velocity,
        dynamic_pressure=dynamic_pressure,
    )
    return aeroelastic_system_unchecked(
        (mass, damping, stiffness), aerodynamics, reference_length, velocity, dynamic_pressure
    )


def aeroelastic_system_unchecked(
    structure: tuple[np.ndarray, np.ndarray, np.ndarray],
    aerodynamics: RationalAerodynamics,
    reference_length: float,
    velocity: float | np.ndarray,
    dynamic_pressure: float | np.ndarray,
) -> np.ndarray:
    """:func:`aeroelastic_system` without its checks, for a caller that validated the
    structure and aerodynamics once (:func:`validate_aeroelastic_inputs`) and builds the
    system at many flight conditions, one at a time or all at once.

    Parameters
    ----------
    structure : tuple of 3 ndarrays, shape (n_modes, n_modes)
        ``mass, damping, stiffness`` as :func:`validate_aeroelastic_inputs` returns them.
    aerodynamics, reference_length
        As in :func:`aeroelastic_system`.
    velocity, dynamic_pressure : float or ndarray, shape (n_points,)
        One condition, or one per point of a sweep [m/s], [Pa].

    Returns
    -------
    ndarray, shape (2 n_modes + n_states, 2 n_modes + n_states), or (n_points, same)
        ``S`` of each condition [1/s]; the matrices of a sweep are those each condition
        gives alone (the same elementwise operations, one ``solve`` per matrix).
    """
    mass, damping, stiffness = structure
    n_modes = mass.shape[0]
    n_states = aerodynamics.n_states
    # Trailing axes (1, 1) broadcast each condition's scalars over its matrices.
    velocity = np.asarray(velocity, dtype=float)[..., None, None]
    dynamic_pressure = np.asarray(dynamic_pressure, dtype=float)[..., None, None]
    time_scale = reference_length / velocity  # b/V [s]: p = s b/V
    stacked, size = velocity.shape[:-2], 2 * n_modes + n_states
    effective_mass, effective_damping, effective_stiffness = effective_structure(
        mass, damping, stiffness, aerodynamics, reference_length, velocity, dynamic_pressure)
    # Me^-1 [-Ke, -De, qd C], the right-hand side written in place (a sweep's are small:
    # the calls, not the arithmetic, are the cost)
    loads = np.empty(stacked + (n_modes, size))
    np.negative(effective_stiffness, out=loads[..., :n_modes])
    np.negative(effective_damping, out=loads[..., n_modes : 2 * n_modes])
    np.multiply(dynamic_pressure, aerodynamics.output_matrix, out=loads[..., 2 * n_modes :])
    system = np.zeros(stacked + (size, size))
    system[..., :n_modes, n_modes : 2 * n_modes] = np.eye(n_modes)
    system[..., n_modes : 2 * n_modes, :] = np.linalg.solve(effective_mass, loads)
    system[..., 2 * n_modes :, :n_modes] = aerodynamics.input_matrix / time_scale
    system[..., 2 * n_modes :, 2 * n_modes :] = aerodynamics.state_matrix / time_scale
    return system


def closed_form_null_vectors(matrices: np.ndarray, *, left: bool = True
                             ) -> tuple[np.ndarray | None, np.ndarray]:
    """Left and right null vectors of (numerically) singular 2 x 2 matrices in closed form.

    Of ``[[a, b], [c, d]]`` from its larger row and column: ``(b, -a)`` or ``(d, -c)`` on
    the right, the conjugates of ``(c, -a)`` or ``(d, -b)`` on the left (the SVD's smallest
    singular pair to rounding, up to a phase, without the SVD's cost).

    Parameters
    ----------
    matrices : ndarray, shape (..., 2, 2)
    left : bool
        Also the left ones (else None in their place).

    Returns
    -------
    left, right : ndarray of complex, shape (..., 2)
        Unit vectors with ``left^H matrix ~ 0`` and ``matrix right ~ 0``; of the zero matrix
        (which every vector annihilates) ``(0, 1)``, as the SVD gives it.
    """
    a, b, c, d = (matrices[..., i, j] for i in (0, 1) for j in (0, 1))
    right = _orthogonal_to_larger_row(a, b, c, d)
    if not left:
        return None, right
    # xl^H T = 0 is T^H xl = 0, T^H = [[a*, c*], [b*, d*]]
    return _orthogonal_to_larger_row(a.conj(), c.conj(), b.conj(), d.conj()), right


def _orthogonal_to_larger_row(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
                              ) -> np.ndarray:
    """The unit vector ``(b, -a)`` or ``(d, -c)``, of the row of ``[[a, b], [c, d]]`` with the
    larger norm (``(0, 1)`` when both are zero), shape (..., 2)."""
    first_norm = np.abs(a) ** 2 + np.abs(b) ** 2
    second_norm = np.abs(c) ** 2 + np.abs(d) ** 2
    first = first_norm >= second_norm
    norm = np.sqrt(np.where(first, first_norm, second_norm))
    vector = np.stack([np.where(first, b, d), np.where(first, -a, -c)], axis=-1)
    unit = np.zeros(vector.shape, dtype=complex)
    unit[..., 1] = 1.0  # the zero matrix's, left where the norm is 0
    return np.divide(vector, norm[..., None], out=unit, where=norm[..., None] > 0)


def modal_properties(eigenvalues: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frequency and damping ratio of continuous-time eigenvalues (docs/method.md §1.3).

    Parameters
    ----------
    eigenvalues : array_like of complex, any shape
        ``lam`` [1/s].

    Returns
    -------
    frequency : ndarray, same shape
        ``|Im lam|`` [rad/s].
    damping_ratio : ndarray, same shape
        ``-Re lam / |lam|`` [-], positive when stable; 0 where ``lam = 0`` (a rigid-body
        mode at rest is neither damped nor unstable).
    """
    eigenvalues = np.asarray(eigenvalues, dtype=complex)
    magnitude = np.abs(eigenvalues)
    damping_ratio = np.divide(
        -eigenvalues.real, magnitude, out=np.zeros_like(magnitude), where=magnitude > 0
    )
    return np.abs(eigenvalues.imag), damping_ratio


def damping_ratio_derivative(eigenvalues: np.ndarray, derivatives: np.ndarray) -> np.ndarray:
    """``d zeta`` of ``zeta = -Re(lambda) / |lambda|`` (:func:`modal_properties`) for
    ``d lambda = derivatives`` (real parameters: ``d lambda`` complex, ``d zeta`` real);
    ``eigenvalues`` shape (n_roots,), ``derivatives`` shape (n_roots, ...).

    ``d zeta = a Re(d lambda) + b Im(d lambda)`` with ``a = -Im^2 / |lambda|^3`` and
    ``b = Re Im / |lambda|^3``, the weights taken per root (a root's derivatives along many
    parameters are then two products each).
    """
    weights = damping_ratio_weights(eigenvalues).reshape((-1,) + (1,) * (derivatives.ndim - 1))
    # a Re + b Im in two real products (numpy's complex product Re(w d) rounds otherwise)
    return weights.real * derivatives.real - weights.imag * derivatives.imag


def damping_ratio_weights(eigenvalues: np.ndarray) -> np.ndarray:
    """``w = a - i b`` of each root, ``d zeta = Re(w d lambda)`` (the weights of
    :func:`damping_ratio_derivative`); ``eigenvalues`` and the result shape (n_roots,),
    ``w = 0`` where ``lambda = 0`` (``zeta(0)`` is taken as 0, and so is its derivative).
    """
    x, y = eigenvalues.real, eigenvalues.imag
    cube = np.abs(eigenvalues) ** 3
    weights = np.zeros(cube.shape, dtype=complex)
    nonzero = cube != 0
    np.divide(-(y * y), cube, out=weights.real, where=nonzero)
    np.divide(-(x * y), cube, out=weights.imag, where=nonzero)
    return weights


def modal_eigenvalue(frequency: np.ndarray, damping_ratio: np.ndarray) -> np.ndarray:
    """The upper-half-plane eigenvalue of a frequency and damping ratio.

    The inverse of :func:`modal_properties` for oscillatory roots.

    Parameters
    ----------
    frequency : array_like, any shape
        ``|Im lam|`` [rad/s].
    damping_ratio : array_like, same shape
        ``-Re lam / |lam|`` [-], below 1 in magnitude.

    Returns
    -------
    ndarray of complex, same shape
        ``lam`` [1/s] with ``Im lam >= 0``.
    """
    frequency = np.asarray(frequency, dtype=float)
    damping_ratio = np.asarray(damping_ratio, dtype=float)
    magnitude = frequency / np.sqrt(np.maximum(1.0 - damping_ratio**2, 1e-300))
    return -damping_ratio * magnitude + 1j * frequency
