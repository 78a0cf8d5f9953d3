"""The eigenproblems every flutter solver reduces to (docs/method.md §3.1, §3.3).

Every flutter solver in flutterscope (p-k on the tabulated ``Q(ik)``, the rational state
space of docs/method.md §3.1, the identified closed loops of docs/method.md §7.2-7.3) reduces
to one *eigenproblem* closure, an :data:`Eigenproblem`::

    eigenproblem(velocity, density) -> (eigenvalues, shapes)
        eigenvalues : ndarray of complex, shape (n_roots,)           [1/s]
        shapes      : ndarray of complex, shape (n_modes, n_roots)   displacement part

which returns **all** roots of the system at that condition (aerodynamic lag roots and
conjugates included); :func:`~flutterscope.model.flutter.trace_branches` follows the
``n_modes`` structural branches through a sweep of them.

An eigenproblem that can solve many conditions at once has a ``batch(velocity, density)``
method (:class:`StateSpaceEigenproblem`: one stacked ``np.linalg.eig``, each matrix's roots
those it gives alone; of 2 modes with Roger's lags ``batch_roots``, one stacked
``np.linalg.eigvals``, and ``displacement_shapes``, the characteristic matrices' null vectors
in closed form); the sweep's points are then solved together
(:mod:`flutterscope.model.tracking`).

The branches start from the structure's own roots at dynamic pressure 0
(:func:`structural_eigenvalues`, of :func:`quadratic_eigenproblem`): one root per mode, the
upper-half-plane one of an oscillatory pair, the slower real root otherwise.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from flutterscope.model.statespace import (
    RationalAerodynamics,
    aeroelastic_system_unchecked,
    closed_form_null_vectors,
    validate_aeroelastic_inputs,
    validate_structure,
)
from flutterscope.validation import validate_number

Eigenproblem = Callable[[float, float], tuple[np.ndarray, np.ndarray]]


def structural_eigenvalues(
    mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray
) -> np.ndarray:
    """One root per structural mode of ``M q'' + D q' + K q = 0``, ``Im >= 0``, by frequency.

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Generalized structural matrices [kg], [kg/s], [N/m].

    Returns
    -------
    ndarray of complex, shape (n_modes,)
        ``lam`` [1/s], ordered by ``|Im lam|`` then ``|lam|``. An oscillatory mode gives its
        upper-half-plane root; a mode with two real roots (rigid body, overdamped) gives
        the one of smaller magnitude, the slow one.
    """
    mass, damping, stiffness = validate_structure(mass, damping, stiffness)
    n_modes = mass.shape[0]
    roots, _ = quadratic_eigenproblem(mass, damping, stiffness)
    oscillatory = roots[roots.imag > 0]
    real = roots[roots.imag == 0]
    # Each real-root mode contributes two real roots; keep the slower half.
    n_real_modes = n_modes - len(oscillatory)
    real = real[np.argsort(np.abs(real))][:n_real_modes]
    chosen = np.concatenate([oscillatory, real])
    return chosen[np.lexsort((np.abs(chosen), np.abs(chosen.imag)))]


def quadratic_eigenproblem(
    mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """All roots of ``det(s^2 M + s D + K) = 0`` and their displacement shapes.

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Real matrices [SI].

    Returns
    -------
    eigenvalues : ndarray of complex, shape (2 n_modes,)
        [1/s]; complex roots in conjugate pairs.
    shapes : ndarray of complex, shape (n_modes, 2 n_modes)
        The ``q`` part of each eigenvector of the companion form ``[q, q']``.
    """
    n_modes = mass.shape[0]
    companion = np.zeros((2 * n_modes, 2 * n_modes))
    companion[:n_modes, n_modes:] = np.eye(n_modes)
    companion[n_modes:, :n_modes] = -np.linalg.solve(mass, stiffness)
    companion[n_modes:, n_modes:] = -np.linalg.solve(mass, damping)
    eigenvalues, eigenvectors = np.linalg.eig(companion)
    return eigenvalues, eigenvectors[:n_modes]


class StateSpaceEigenproblem:
    """Eigenproblem of the rational aeroelastic state space (docs/method.md §3.1).

    Called with one condition it is an :data:`Eigenproblem`; :meth:`batch` solves a whole
    sweep's conditions in one stacked ``np.linalg.eig`` (numpy runs LAPACK's ``geev`` on
    each matrix in turn, so every condition's roots are those it gives alone), which
    :func:`~flutterscope.model.flutter.trace_branches` uses for its grid.

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Generalized structural matrices [SI].
    aerodynamics : RationalAerodynamics
        Rational approximation of ``Q(p)``.
    reference_length : float
        ``b`` [m], > 0.

    Raises
    ------
    ValueError
        From :func:`~flutterscope.model.statespace.validate_aeroelastic_inputs`, now (and
        from a call for a bad velocity or density); the message names the field.
    """

    def __init__(self, mass: np.ndarray, damping: np.ndarray, stiffness: np.ndarray,
                 aerodynamics: RationalAerodynamics, reference_length: float) -> None:
        # Checked once here; the eigenproblem is solved thousands of times in a sweep.
        self.structure = validate_aeroelastic_inputs(
            mass, damping, stiffness, aerodynamics, reference_length
        )
        self.aerodynamics = aerodynamics
        self.reference_length = reference_length
        self.n_modes = self.structure[0].shape[0]
        # With a diagonal A (Roger's lags) and 2 modes, T(s) of displacement_shapes is one
        # product and its null vectors closed forms: a sweep's roots need no eigenvectors
        # (batch_roots), a third of their cost. (With more modes the null vectors' small
        # solves cost more than the eigenvectors: measured on the 4-mode bench case.)
        state = np.asarray(aerodynamics.state_matrix, dtype=float)
        poles = np.diag(state).copy()
        self._poles = poles if (np.array_equal(state, np.diag(poles))
                                and self.n_modes <= 2) else None
        if self._poles is not None:
            # T(s) = [s^2, s, 1, -qd, -qd p, -qd p^2, -qd / (p - a_i)] @ these, flattened:
            # M, D, K, Q0, Q1, Q2 and the lag terms C_i B_i (C diag(1/(p - a)) B)
            lag_terms = (aerodynamics.output_matrix.T[:, :, None]
                         * aerodynamics.input_matrix[:, None, :])
            self._characteristic_terms = np.concatenate([
                np.stack([*self.structure, aerodynamics.q0, aerodynamics.q1,
                          aerodynamics.q2]), lag_terms]).reshape(len(poles) + 6, -1)

    def __call__(self, velocity: float, density: float) -> tuple[np.ndarray, np.ndarray]:
        """All ``2 n_modes + n_states`` roots at one condition [1/s], shape (n_roots,), and
        the ``q`` part of each eigenvector, shape ``(n_modes, n_roots)``; ``velocity`` [m/s]
        finite and > 0, ``density`` [kg/m^3] finite and >= 0."""
        validate_number(velocity, "velocity", "[m/s]")
        validate_number(density, "density", "[kg/m^3]", allow_zero=True)
        return self._solve(velocity, density)

    def batch(self, velocity: np.ndarray, density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The roots of every condition at once.

        Parameters
        ----------
        velocity, density : ndarray, shape (n_points,)
            [m/s] finite and > 0, [kg/m^3] finite and >= 0.

        Returns
        -------
        eigenvalues : ndarray of complex, shape (n_points, n_roots)
            [1/s].
        shapes : ndarray of complex, shape (n_points, n_modes, n_roots)
            The ``q`` part of each eigenvector.
        """
        return self._solve(*_sweep_arrays(velocity, density))

    def batch_roots(self, velocity: np.ndarray, density: np.ndarray) -> np.ndarray | None:
        """The roots of every condition at once without their eigenvectors, shape
        (n_points, n_roots) [1/s] (:meth:`batch`'s to rounding), for
        :meth:`displacement_shapes`; None when that cannot give the shapes (a state matrix
        that is not diagonal, more than 2 modes): :meth:`batch` then."""
        if self._poles is None:
            return None
        return np.linalg.eigvals(self._system(*_sweep_arrays(velocity, density)))

    def displacement_shapes(self, velocity: np.ndarray, density: np.ndarray,
                            eigenvalues: np.ndarray) -> np.ndarray:
        """The unit ``q`` parts of the eigenvectors of roots found by :meth:`batch_roots`.

        The ``q`` part of a simple root's eigenvector is the right null vector of the
        characteristic matrix ``T(s) = M s^2 + D s + K - qd Q(s b / V)``, of 2 modes in
        closed form (:func:`~flutterscope.model.statespace.closed_form_null_vectors`)
        instead of the eigenvectors of the whole state space.

        Parameters
        ----------
        velocity, density : ndarray, shape (n_points,)
            [m/s], [kg/m^3], as validated by :meth:`batch_roots`.
        eigenvalues : ndarray of complex, shape (n_points, k)
            Roots of each condition [1/s].

        Returns
        -------
        ndarray of complex, shape (n_points, n_modes, k)
            Unit columns, each up to a phase (of a root that is not one of its condition's,
            e.g. padding, some unit vector); zero for a root on a pole (see the code).
        """
        s = np.asarray(eigenvalues, dtype=complex)
        time_scale = (self.reference_length / velocity)[:, None]  # b/V as the system has it
        p = s * time_scale
        distance = p[..., None] - self._poles
        # A root at a pole of Q (a lag state, or a combination of a lag's states, that the
        # coefficients leave uncoupled: every lag state at qd = 0, a rank-deficient lag
        # matrix's null space at any qd) moves no coordinate: its q part is zero (eig's is,
        # to rounding). Where eig puts it on the system's a V/b, exactly or to a rounding
        # (p = s b/V is then within 2 eps of a, its weight huge or infinite), its shape is
        # zero here too. eig puts it there only to its backward error (on Jones' section a
        # median 12.5 and up to ~1e5 eps |a| off the pole): those further off get the closed
        # form's null vector of a T(s) that the pole's term dominates, a unit vector of no
        # meaning, as eig's round-off q part scaled to unit length is on the eig path. They are real
        # roots; zeroing every one of them (a count per pole) moved no tracked branch in
        # 368 predictions and cost 2 % a prediction, so it was not kept (bench/HISTORY.md,
        # the `polemend` branch).
        at_pole = (np.abs(distance)
                   <= 2.0 * np.finfo(float).eps * np.abs(self._poles)).any(axis=-1)
        if self.n_modes == 2:
            load = -0.5 * density * velocity**2
            weights = np.empty(s.shape + (len(self._poles) + 6,), dtype=complex)
            weights[..., 0], weights[..., 1], weights[..., 2] = s * s, s, 1.0
            weights[..., 3] = load[:, None]
            weights[..., 4] = load[:, None] * p
            weights[..., 5] = weights[..., 4] * p
            with np.errstate(divide="ignore", invalid="ignore"):  # a root on a pole: above
                weights[..., 6:] = load[:, None, None] / distance
            weights[at_pole] = 0.0  # any finite T(s)
            characteristic = (weights @ self._characteristic_terms).reshape(-1, 2, 2)
            shapes = closed_form_null_vectors(characteristic, left=False)[1]
        else:  # one mode: its shape is its coordinate
            shapes = np.ones((s.size, 1), dtype=complex)
        shapes[at_pole.reshape(-1)] = 0.0
        return np.swapaxes(shapes.reshape(*s.shape, self.n_modes), 1, 2)

    def with_pressure_derivative(self, velocity: float, density: float
                                 ) -> tuple[np.ndarray, np.ndarray, Callable[[int], complex]]:
        """As a call, with the exact derivative ``d lam / d qd`` at this velocity (the
        density varied) [1/(s Pa)] of any one root, ``derivative(index)`` of the root
        ``eigenvalues[index]``: what the flutter point's Newton search needs of its tracked
        root (:func:`~flutterscope.model.flutter.trace_branches`).

        The system ``S = [[0, I, 0], [Me^-1 G], [B V/b, 0, A V/b]]`` with
        ``G = [-Ke, -De, qd C]`` changes with ``qd`` only in its middle block rows, by
        ``Me^-1 (G' - Me' Me^-1 G)`` (``Me, De, Ke`` affine in ``qd``:
        :func:`~flutterscope.model.statespace.effective_structure`), and a simple root moves
        by ``u^H S' v / (u^H v)``, ``u^H`` its row of the inverse eigenvector matrix: of one
        root, one solve with the eigenvectors and ``S' v`` as the product of its parts with
        ``v``, never ``S'`` or the inverse whole.
        """
        validate_number(velocity, "velocity", "[m/s]")
        validate_number(density, "density", "[kg/m^3]", allow_zero=True)
        system = self._system(velocity, density)
        eigenvalues, eigenvectors = np.linalg.eig(system)
        n_modes, aerodynamics = self.n_modes, self.aerodynamics
        time_scale = self.reference_length / velocity
        mass = self.structure[0] - (0.5 * density * velocity**2) * time_scale**2 * aerodynamics.q2

        def derivative(index: int) -> complex:
            vector = eigenvectors[:, index]
            # G' v - Me' (Me^-1 G v): [Q0, (b/V) Q1, C] v + (b/V)^2 Q2 (S v)_middle
            change = (aerodynamics.q0 @ vector[:n_modes]
                      + time_scale * (aerodynamics.q1 @ vector[n_modes : 2 * n_modes])
                      + aerodynamics.output_matrix @ vector[2 * n_modes :]
                      + time_scale**2 * (aerodynamics.q2
                                         @ (system[n_modes : 2 * n_modes] @ vector)))
            unit = np.zeros(len(eigenvalues))
            unit[index] = 1.0
            left = np.linalg.solve(eigenvectors.T, unit)  # row `index` of the inverse
            return complex(left[n_modes : 2 * n_modes] @ np.linalg.solve(mass, change))

        return eigenvalues, eigenvectors[:n_modes], derivative

    def _system(self, velocity, density) -> np.ndarray:
        return aeroelastic_system_unchecked(
            self.structure, self.aerodynamics, self.reference_length, velocity,
            0.5 * density * velocity**2,
        )

    def _solve(self, velocity, density) -> tuple[np.ndarray, np.ndarray]:
        eigenvalues, eigenvectors = np.linalg.eig(self._system(velocity, density))
        return eigenvalues, eigenvectors[..., : self.n_modes, :]


def _sweep_arrays(velocity: np.ndarray, density: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``velocity, density`` of a batch as 1-D float arrays, or ``ValueError``."""
    velocity = np.asarray(velocity, dtype=float).reshape(-1)
    density = np.asarray(density, dtype=float).reshape(-1)
    if not (velocity.shape == density.shape and np.isfinite(velocity).all()
            and np.isfinite(density).all() and (velocity > 0).all()
            and (density >= 0).all()):
        raise ValueError(
            "velocity, density: expected 1-D arrays of one length, finite, velocity > 0 "
            f"and density >= 0; found velocity {velocity}, density {density}"
        )
    return velocity, density


def statespace_eigenproblem(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    aerodynamics: RationalAerodynamics,
    reference_length: float,
) -> StateSpaceEigenproblem:
    """The :class:`StateSpaceEigenproblem` of these inputs (and its errors).

    Parameters
    ----------
    mass, damping, stiffness, aerodynamics, reference_length
        As the class takes them.

    Returns
    -------
    StateSpaceEigenproblem
    """
    return StateSpaceEigenproblem(mass, damping, stiffness, aerodynamics, reference_length)
