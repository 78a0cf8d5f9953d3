"""Mode tracking across a sweep of flight conditions and the location of the flutter point.

Every flutter solver in flutterscope (p-k on the tabulated ``Q(ik)``, the rational state
space of docs/method.md §3.1, the identified closed loops of docs/method.md §7.2-7.3) reduces
to one *eigenproblem* closure::

    eigenproblem(velocity, density) -> (eigenvalues, shapes)
        eigenvalues : ndarray of complex, shape (n_roots,)           [1/s]
        shapes      : ndarray of complex, shape (n_modes, n_roots)   displacement part

which returns **all** roots of the system at that condition (aerodynamic lag roots and
conjugates included). :func:`trace_branches` follows the ``n_modes`` structural branches
through the sweep and finds the first crossing of the damping ratio from positive
(stable) to negative, by root bracketing on the tracked branch, never the nearest point.

Tracking (docs/method.md §3.3). From one condition to the next,
each branch ``b`` is compared with each candidate root ``c`` by::

    cost[b, c] = |lam_c - lam_pred_b| / scale_b  +  (1 - MAC(phi_b, psi_c))

where ``lam_pred`` extrapolates the branch linearly from its previous step, ``scale_b`` is
the branch's own magnitude (with a floor, so rigid-body roots near zero stay comparable)
and ``MAC = |phi^H psi|^2 / (|phi|^2 |psi|^2)``. The assignment is one linear sum
assignment (``scipy.optimize.linear_sum_assignment``) over all branches at once, so no
root is ever dropped or given to two branches (when each branch's cheapest candidate is
its own and strictly cheapest, that is the one optimum, taken without the solver). When
a branch's assigned root is not clearly better than its second-best candidate the step is
halved (recursively, a bounded number of times): fine steps make continuity unambiguous
except at exact coalescence.

An eigenproblem that can solve many conditions at once has a ``batch(velocity, density)``
method (:class:`StateSpaceEigenproblem`: one stacked ``np.linalg.eig``, each matrix's roots
those it gives alone; of 2 modes with Roger's lags ``batch_roots``, one stacked
``np.linalg.eigvals``, and ``displacement_shapes``, the characteristic matrices' null vectors
in closed form); the sweep's points are then solved together, and the steps through
them confirmed together: a guessed assignment of every step (each point's candidates
continued from the previous point's) gives every step's cost at once, and each step where
the guess is the one optimal assignment and clear is the step taken one by one; from the
first where it is not, that step is taken alone (the assignment solver, halving) and the
rest confirmed again. The flutter crossings are located by one Brent search each (or, with
``newton``, by Newton's method on the root's exact derivative), at the lowest grid
interval first: a branch that crosses above a located point's interval is not searched.

The first instability may also be static divergence, a real root crossing zero
(docs/method.md §3.4): a tracked branch's crossing whose root is real, or, of an
eigenproblem that gives all the roots (lag roots included), a real root on no tracked
branch that turns unstable below the tracked flutter point (:func:`trace_branches`,
``divergence``); the point's ``kind`` says which.

Candidates are the roots in the closed upper half plane (``Im lam >= 0``): one of each
conjugate pair and every real root. The branches start from ``start_eigenvalues``, the
structure's own roots at dynamic pressure 0 (:func:`structural_eigenvalues`); when the
first sweep point already has a positive dynamic pressure the branches are first tracked
from density 0 up to it, at the first velocity, so they are the *structural* branches.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from flutterscope.model.statespace import (
    RationalAerodynamics,
    aeroelastic_system_unchecked,
    closed_form_null_vectors,
    modal_properties,
    validate_aeroelastic_inputs,
    validate_structure,
)
from flutterscope.validation import validate_number

logger = logging.getLogger(__name__)

Eigenproblem = Callable[[float, float], tuple[np.ndarray, np.ndarray]]

#: Damping ratios below this on both sides of a sign change are round-off, not flutter
#: (the BAH wing's rigid-body and aerodynamically uncoupled modes sit at 1e-15 to 1e-9).
DAMPING_RATIO_NOISE = 1e-6
#: How many times a tracking step may be halved when the assignment is ambiguous.
MAX_STEP_HALVINGS = 6
#: Steps taken from density 0 to the first sweep point when that point has a load.
LEAD_IN_STEPS = 8
#: A root with ``|Im lam|`` (and, to be unstable, ``Re lam``) at most this fraction of the
#: largest structural ``|lam|`` is real (eig gives real roots of a real matrix Im 0
#: exactly; a pair about to meet on the real axis may keep a round-off Im): its crossing
#: is static divergence, not flutter.
REAL_ROOT_FREQUENCY = 1e-6
#: Where an undamped branch at no air, unstable at the sweep's next point, is looked at
#: (this fraction of that point's dynamic pressure): damped there, it crosses inside the
#: interval; not, it flutters at 0 Pa. Its damping ratio there is ~1e-3 of the next
#: point's, far above the round-off (:data:`ZERO_AIR_ROUNDOFF`) it is told from.
ZERO_AIR_PROBE = 1e-3
ZERO_AIR_ROUNDOFF = 1e-12
#: :func:`trace_branches`' ``divergence`` searches.
DIVERGENCE_SEARCHES = ("first", "apart", "off")

class WarnOnce:
    """Log each warning as a WARNING the first time its template is seen, then at DEBUG.

    A run's tracker repeats one analysis at every prediction (hundreds in a long run), so a
    per-call warning floods the terminal with near-copies; the first one says what happens
    and the later ones (their numbers differ) stay available at DEBUG. The key is the
    template with the logger's name, i.e. the call site. One object per owner of the
    repeated analyses (a run's :class:`~flutterscope.online.tracker.RunTracker`, one
    :func:`~flutterscope.model.sweep.flutter_analysis`), passed down to them: a run that
    joins a service neither re-arms nor silences the warnings of another.

    Attributes
    ----------
    warned_ : set of (str, str)
        ``(logger name, message template)`` of the warnings logged as WARNINGs.
    """

    def __init__(self) -> None:
        self.warned_: set[tuple[str, str]] = set()

    def __call__(self, log: logging.Logger, message: str, *args: object) -> None:
        """Log ``message % args`` on ``log``: a WARNING the first time, then at DEBUG.

        Parameters
        ----------
        log : logging.Logger
        message : str
            ``%``-style template; with the logger's name, the key of "seen".
        *args
            Its values.
        """
        key = (log.name, message)
        if key in self.warned_:
            log.debug(message, *args)
        else:
            self.warned_.add(key)
            log.warning(message + " (later ones are logged at DEBUG)", *args)


@dataclass(frozen=True)
class FlutterPoint:
    """The stability boundary of a sweep: the first root that goes unstable.

    Usually the first crossing of a tracked branch's damping ratio from positive to
    negative (``kind`` "flutter"); a real root that crosses zero (a branch that went real,
    or, of an eigenproblem with all its roots at once, any real root of the system) is
    static divergence (``kind`` "divergence", ``frequency`` 0): docs/method.md §3.4.

    Attributes
    ----------
    dynamic_pressure : float
        ``rho V^2 / 2`` at the crossing [Pa].
    velocity : float
        Flight speed at the crossing [m/s].
    density : float
        Air density at the crossing [kg/m^3].
    frequency : float
        ``|Im lam|`` of the branch at the crossing [rad/s].
    mode : int
        Index of the branch that goes unstable, in the order of ``start_eigenvalues``
        (structural mode order).
    eigenvalue : complex or None
        The branch's root at the crossing [1/s] (``None`` when not known).
    kind : {'flutter', 'divergence'}
        "divergence" when the root is real (``|Im lam|`` at most
        :data:`REAL_ROOT_FREQUENCY` of the largest structural ``|lam|``); of a real root on
        no tracked branch, ``mode`` is the tracked branch whose shape is nearest its own.
    """

    dynamic_pressure: float
    velocity: float
    density: float
    frequency: float
    mode: int
    eigenvalue: complex | None = None
    kind: str = "flutter"


@dataclass(frozen=True)
class FlutterDiagram:
    """Tracked structural branches over a sweep of flight conditions.

    Attributes
    ----------
    velocity : ndarray, shape (n_points,)
        Flight speed of each sweep point [m/s].
    density : ndarray, shape (n_points,)
        Air density of each sweep point [kg/m^3].
    dynamic_pressure : ndarray, shape (n_points,)
        ``rho V^2 / 2`` [Pa].
    eigenvalue : ndarray of complex, shape (n_points, n_modes)
        The root on each tracked branch [1/s]; column ``j`` starts at ``start_eigenvalues[j]``.
    frequency : ndarray, shape (n_points, n_modes)
        ``|Im lam|`` [rad/s].
    damping_ratio : ndarray, shape (n_points, n_modes)
        ``-Re lam / |lam|`` [-], positive when stable.
    flutter : FlutterPoint or None
        The lowest-dynamic-pressure crossing of ``damping_ratio`` from positive to negative
        among the branches not ignored, or a real root's zero crossing below it (static
        divergence, :func:`trace_branches`), located to the requested relative tolerance
        in dynamic pressure; ``None`` when there is none in the sweep.
    shapes : ndarray of complex, shape (n_points, n_dof, n_modes), or None
        The unit displacement shape of each tracked root (None when not kept).
    divergence : FlutterPoint or None
        A real root on no tracked branch that goes unstable below the tracked branches'
        flutter point (``kind`` "divergence"), when the search for one ran
        (:func:`trace_branches`, ``divergence`` "first" or "apart"); with "first" it is
        also :attr:`flutter`.
    """

    velocity: np.ndarray
    density: np.ndarray
    dynamic_pressure: np.ndarray
    eigenvalue: np.ndarray
    frequency: np.ndarray
    damping_ratio: np.ndarray
    flutter: FlutterPoint | None
    shapes: np.ndarray | None = None
    divergence: FlutterPoint | None = None

    @property
    def n_modes(self) -> int:
        return self.eigenvalue.shape[1]


class _BranchState(NamedTuple):
    """The tracked branches at one condition of the sweep (internal; a named tuple: a
    sweep makes one per step, and a frozen dataclass costs three times as much to make)."""

    velocity: float
    density: float
    eigenvalue: np.ndarray  # (n_modes,) complex [1/s]
    shapes: np.ndarray  # (n_dof, n_modes) complex, unit columns
    slope: np.ndarray  # (n_modes,) d lam / d s, s the step parameter; zeros when unknown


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
    :func:`trace_branches` uses for its grid.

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
        # 368 predictions and cost 2 % a prediction, so it was not kept (BENCHMARKS.md).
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
        root (:func:`trace_branches`).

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


def trace_branches(
    eigenproblem: Eigenproblem,
    velocity: np.ndarray,
    density: np.ndarray,
    start_eigenvalues: np.ndarray,
    *,
    relative_tolerance: float = 1e-4,
    ignore: Sequence[int] | None = None,
    warn_once: WarnOnce | None = None,
    newton: bool = False,
    keep_shapes: bool = False,
    divergence: str = "first",
) -> FlutterDiagram:
    """Track the structural branches through a sweep and locate the flutter point.

    Parameters
    ----------
    eigenproblem : callable ``(velocity, density) -> (eigenvalues, shapes)``
        All roots at one condition, shape ``(n_roots,)`` [1/s], and the displacement part
        of each eigenvector, shape ``(n_dof, n_roots)`` (see the module docstring).
    velocity : array_like, shape (n_points,)
        Flight speed of each sweep point [m/s], positive.
    density : array_like, shape (n_points,)
        Air density of each sweep point [kg/m^3], non-negative. One of ``velocity`` and
        ``density`` is usually constant; the dynamic pressure must increase strictly.
    start_eigenvalues : array_like of complex, shape (n_modes,)
        The roots the branches start from: the structure's own modes at dynamic pressure 0
        (:func:`structural_eigenvalues`).
    relative_tolerance : float
        Relative accuracy of the flutter dynamic pressure [-].
    ignore : sequence of int, optional
        Branches excluded from flutter detection (still tracked), e.g. rigid-body modes.
    warn_once : WarnOnce, optional
        Logs the warning of a sweep whose tracking stayed ambiguous: the caller's, when it
        repeats the analysis (a run's predictions); default a new one (it is a WARNING).
    newton : bool
        Locate the flutter point by Newton's method on the tracked root's exact derivative
        (one eigenproblem where Brent's method takes four to six) where the eigenproblem
        has one (:meth:`StateSpaceEigenproblem.with_pressure_derivative`) and the crossing's
        grid interval is at one velocity (a density sweep); Brent's method elsewhere. Both
        to ``relative_tolerance``; Newton's usually far closer.
    keep_shapes : bool
        Keep the tracked roots' shapes in :attr:`FlutterDiagram.shapes` (else None).
    divergence : {'first', 'apart', 'off'}
        Look at every root of every point (all the system's roots, lag roots included): a
        real root with ``Re > 0`` below the tracked flutter point (on no tracked branch,
        e.g. a lag root, or the half of a pair that met on the real axis that the branch
        did not keep) is static divergence, located by Brent's method on the largest real
        root and kept in :attr:`FlutterDiagram.divergence`; not searched when the structure
        has rigid-body modes (a start root at 0: the free body's static instability is
        flight mechanics). "first": it is also the
        reported :attr:`~FlutterDiagram.flutter` point, the first instability, with a
        warning (``warn_once``) when it displaces a tracked flutter point; "apart": the
        flutter point stays the tracked branches' (a prediction, whose intervals follow a
        tracked root); "off": no search. The tracked branches are the same either way.

    Returns
    -------
    FlutterDiagram
        Its ``flutter`` is the first instability: ``kind`` "divergence" when its root is
        real (:class:`FlutterPoint`).
    """
    velocity, density, start, ignored = _validate_sweep(
        velocity, density, start_eigenvalues, relative_tolerance, ignore
    )
    dynamic_pressure = 0.5 * density * velocity**2
    tracker = _Tracker(eigenproblem, len(start), ignored)
    # Every condition known in advance, solved at once when the eigenproblem can: the
    # structure at the first velocity, the lead-in from density 0, the sweep's points.
    lead_in = (np.linspace(0.0, density[0], LEAD_IN_STEPS + 1)[1:] if density[0] > 0
               else np.zeros(0))
    candidates = tracker.solve_all(
        np.concatenate([np.full(1 + len(lead_in), velocity[0]), velocity[1:]]),
        np.concatenate([[0.0], lead_in, density[1:]]),
    )
    states = [tracker.initial(velocity[0], lead_in, start,
                              None if candidates is None
                              else candidates.part(0, 1 + len(lead_in)))]
    states += tracker.advance_all(states[0], velocity[1:], density[1:],
                                  None if candidates is None
                                  else candidates.part(1 + len(lead_in), len(candidates)))
    eigenvalue = np.array([state.eigenvalue for state in states])
    frequency, damping_ratio = modal_properties(eigenvalue)
    flutter = _locate_flutter(tracker, states, damping_ratio, ignored, relative_tolerance,
                              newton)
    real_scale = REAL_ROOT_FREQUENCY * float(np.max(np.abs(start)))
    if flutter is not None and abs(flutter.frequency) <= real_scale:
        flutter = replace(flutter, kind="divergence")
    if divergence not in DIVERGENCE_SEARCHES:
        raise ValueError(f"divergence: expected one of {DIVERGENCE_SEARCHES}; found "
                         f"{divergence!r}")
    divergent = None
    # A structure with rigid-body modes (roots at 0 at q = 0) has the free body's real roots
    # too, whose static instability (a free wing's pitch) is flight mechanics, not the
    # aeroelastic divergence of a restrained structure: no search there.
    if divergence != "off" and not np.any(np.abs(start) <= real_scale):
        grid = (tracker.solved_roots(states) if candidates is None
                else candidates.part(len(lead_in), len(candidates)))
        divergent = _locate_divergence(tracker, states, eigenvalue, grid, flutter, ignored,
                                       relative_tolerance, real_scale)
        if divergent is not None and divergence == "first":
            if flutter is not None:
                (WarnOnce() if warn_once is None else warn_once)(
                    logger,
                    "a real root goes unstable (static divergence) at dynamic pressure "
                    "%.6g Pa (velocity %.6g m/s, density %.6g kg/m^3), before the tracked "
                    "branches' %s at %.6g Pa: divergence is the stability boundary reported",
                    divergent.dynamic_pressure, divergent.velocity, divergent.density,
                    flutter.kind, flutter.dynamic_pressure,
                )
            flutter = divergent
    if tracker.unresolved:
        # Two roots this close (near an exact coalescence) may be swapped between branches:
        # one line per sweep (each step is at DEBUG), once per owner of the analysis.
        (first_velocity, first_density), (last_velocity, last_density) = (
            tracker.unresolved[0], tracker.unresolved[-1])
        where = f"at velocity {first_velocity:.6g} m/s, density {first_density:.6g} kg/m^3"
        if len(tracker.unresolved) > 1:
            where = (f"the first {where}, the last at velocity {last_velocity:.6g} m/s, "
                     f"density {last_density:.6g} kg/m^3")
        (WarnOnce() if warn_once is None else warn_once)(
            logger,
            "mode tracking stayed ambiguous at %d step(s) of a %d-point sweep, each halved "
            "%d times (%s): branches may swap there",
            len(tracker.unresolved), len(velocity), MAX_STEP_HALVINGS, where,
        )
    return FlutterDiagram(
        velocity=velocity,
        density=density,
        dynamic_pressure=dynamic_pressure,
        eigenvalue=eigenvalue,
        frequency=frequency,
        damping_ratio=damping_ratio,
        flutter=flutter,
        shapes=np.array([state.shapes for state in states]) if keep_shapes else None,
        divergence=divergent,
    )


def _validate_sweep(velocity, density, start_eigenvalues, relative_tolerance, ignore):
    velocity = np.asarray(velocity, dtype=float).reshape(-1)
    density = np.asarray(density, dtype=float).reshape(-1)
    start = np.asarray(start_eigenvalues, dtype=complex).reshape(-1)
    if velocity.shape != density.shape or len(velocity) < 2:
        raise ValueError(
            "velocity, density: expected 1-D arrays of one length >= 2; found shapes "
            f"{velocity.shape} and {density.shape}"
        )
    for name, values in (("velocity", velocity), ("density", density), ("start_eigenvalues",
                                                                        start)):
        if not np.isfinite(values).all():
            raise ValueError(f"{name}: expected finite values; found {values}")
    if (velocity <= 0).any() or (density < 0).any():
        raise ValueError(
            "velocity, density: expected velocity > 0 and density >= 0; found velocity "
            f"{velocity.min()} .. {velocity.max()}, density {density.min()} .. {density.max()}"
        )
    if (np.diff(0.5 * density * velocity**2) <= 0).any():
        raise ValueError("the sweep's dynamic pressure rho V^2 / 2 must increase strictly")
    if len(start) == 0:
        raise ValueError("start_eigenvalues: expected at least one root; found none")
    if not 0 < relative_tolerance < 0.1:
        raise ValueError(
            f"relative_tolerance: expected a number in (0, 0.1); found {relative_tolerance}"
        )
    ignored = frozenset(int(mode) for mode in (ignore or ()))
    if any(mode < 0 or mode >= len(start) for mode in ignored):
        raise ValueError(
            f"ignore: expected branch indices in 0 .. {len(start) - 1}; found {sorted(ignored)}"
        )
    return velocity, density, start, ignored


@dataclass(frozen=True)
class _Candidates:
    """Candidate roots and unit shapes of a sequence of conditions (internal), each point's
    first and zeros after them, so that all fit one array."""

    eigenvalues: np.ndarray  # (n_points, width) complex [1/s]
    shapes: np.ndarray  # (n_points, n_dof, width) complex
    counts: np.ndarray  # (n_points,) candidates of each point

    def __len__(self) -> int:
        return len(self.counts)

    def point(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The candidates of one point, as :meth:`_Tracker.solve` gives them."""
        count = self.counts[index]
        return self.eigenvalues[index, :count], self.shapes[index, :, :count]

    def part(self, start: int, stop: int) -> _Candidates:
        """Points ``start .. stop - 1``."""
        return _Candidates(self.eigenvalues[start:stop], self.shapes[start:stop],
                           self.counts[start:stop])

    @staticmethod
    def masked(cost: np.ndarray, padding: np.ndarray) -> np.ndarray:
        """``cost`` of shape (n_points, n_branches, width) with the padding's columns
        (``padding`` shape (n_points, width)) at infinity: never a best or a runner-up."""
        return np.where(padding[:, None, :], np.inf, cost)


class _Tracker:
    """Continuation of the branches with one eigenproblem (internal).

    ``checked`` marks the branches whose assignment must be unambiguous; ignored branches
    (rigid-body pairs split by round-off) are tracked but never force a step halving.
    """

    def __init__(self, eigenproblem: Eigenproblem, n_modes: int, ignored: frozenset[int]):
        self.eigenproblem = eigenproblem
        self.n_modes = n_modes
        self.checked = np.array([mode not in ignored for mode in range(n_modes)])
        self.unresolved: list[tuple[float, float]] = []  # (velocity, density) of such steps
        # (velocity, density) -> candidate roots of each condition solved one at a time
        self.solved: dict[tuple[float, float], np.ndarray] = {}

    def solve(self, velocity: float, density: float) -> tuple[np.ndarray, np.ndarray]:
        """Candidate roots (closed upper half plane) and unit displacement shapes."""
        velocity, density = float(velocity), float(density)
        eigenvalues, shapes = self.eigenproblem(velocity, density)
        eigenvalues = np.asarray(eigenvalues, dtype=complex).reshape(-1)
        shapes = np.asarray(shapes, dtype=complex)
        if shapes.ndim != 2 or shapes.shape[1] != len(eigenvalues):
            raise ValueError(
                f"eigenproblem: expected shapes of shape (n_dof, {len(eigenvalues)}) for "
                f"{len(eigenvalues)} eigenvalues; found {shapes.shape}"
            )
        candidates, candidate_shapes, _ = self._candidates(eigenvalues, unit_columns(shapes),
                                                           velocity, density)
        self.solved[velocity, density] = candidates
        return candidates, candidate_shapes

    def solved_roots(self, states: Sequence[_BranchState]) -> _Candidates:
        """The candidate roots :meth:`solve` found at the conditions of ``states`` (all
        solved), as :meth:`solve_all` gives them (their shapes left empty)."""
        roots = [self.solved[float(state.velocity), float(state.density)] for state in states]
        counts = np.array([len(point) for point in roots])
        eigenvalues = np.zeros((len(roots), int(counts.max())), dtype=complex)
        for row, point in zip(eigenvalues, roots, strict=True):
            row[: len(point)] = point
        return _Candidates(eigenvalues, np.zeros((len(roots), 0, eigenvalues.shape[1])),
                           counts)

    def solve_all(self, velocity: np.ndarray, density: np.ndarray) -> _Candidates | None:
        """:meth:`solve` of each condition, shapes (n_points,), in one call of the
        eigenproblem's ``batch``; None when it has none (an eigenproblem with a state, like
        p-k's warm start: its conditions are solved one at a time, in the order tracked)."""
        batch = getattr(self.eigenproblem, "batch", None)
        if batch is None:
            return None
        # The roots alone where the eigenproblem can give the candidates' shapes after them
        roots = getattr(self.eigenproblem, "batch_roots", None)
        eigenvalues = None if roots is None else roots(velocity, density)
        shapes = None
        if eigenvalues is None:
            eigenvalues, shapes = batch(velocity, density)
        candidate = eigenvalues.imag >= 0
        counts = np.count_nonzero(candidate, axis=1)
        first = int(np.argmax(counts < self.n_modes))  # the first short one, if any
        self._check_count(int(counts[first]), velocity[first], density[first])
        # Each point's candidates first, in their order, then zeros (a stable sort).
        order = np.argsort(~candidate, axis=1, kind="stable")[:, : np.max(counts)]
        padding = np.arange(order.shape[1]) >= counts[:, None]
        eigenvalues = np.take_along_axis(eigenvalues, order, axis=1)
        eigenvalues[padding] = 0.0
        if shapes is None:
            shapes = self.eigenproblem.displacement_shapes(velocity, density, eigenvalues)
        else:
            shapes = unit_columns(np.take_along_axis(shapes, order[:, None, :], axis=2))
        if padding.any():
            shapes[np.broadcast_to(padding[:, None, :], shapes.shape)] = 0.0
        return _Candidates(eigenvalues, shapes, counts)

    def _candidates(self, eigenvalues: np.ndarray, unit_shapes: np.ndarray, velocity: float,
                    density: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates of one condition's roots, shape (n_roots,), and unit shapes,
        shape (n_dof, n_roots): their roots, shapes and indices among the roots, shape
        (n_candidates,)."""
        index = np.flatnonzero(eigenvalues.imag >= 0)
        self._check_count(len(index), velocity, density)
        return eigenvalues[index], unit_shapes[:, index], index

    def _check_count(self, count: int, velocity: float, density: float) -> None:
        """``ValueError`` naming the condition when its ``count`` roots with Im >= 0 (the
        candidates) are fewer than the branches."""
        if count < self.n_modes:
            raise ValueError(
                f"eigenproblem returned {count} roots with Im >= 0 at "
                f"velocity {velocity}, density {density}; expected at least {self.n_modes}"
            )

    def initial(self, velocity: float, lead_in: np.ndarray, start: np.ndarray,
                candidates: _Candidates | None) -> _BranchState:
        """Branches at the first sweep point, tracked from dynamic pressure 0 when needed.

        ``lead_in`` are the densities from 0 (excluded) to the first point's (included),
        empty when it has none; ``candidates`` the :meth:`solve` of density 0 and of each
        (None: solved here).
        """
        from scipy.optimize import linear_sum_assignment  # here: --help need not load it

        eigenvalues, shapes = (self.solve(velocity, 0.0) if candidates is None
                               else candidates.point(0))
        scale = branch_scales(start)
        distance = np.abs(eigenvalues[None, :] - start[:, None]) / scale[:, None]
        _, columns = linear_sum_assignment(distance)
        state = _BranchState(velocity, 0.0, eigenvalues[columns], shapes[:, columns],
                             np.zeros(self.n_modes, dtype=complex))
        tracked = self.advance_all(state, np.full(len(lead_in), velocity), lead_in,
                                   None if candidates is None
                                   else candidates.part(1, len(candidates)))
        return tracked[-1] if tracked else state

    def advance_all(self, state: _BranchState, velocity: np.ndarray, density: np.ndarray,
                    candidates: _Candidates | None) -> list[_BranchState]:
        """:meth:`advance` from ``state`` through each condition in turn, ``candidates``
        their :meth:`solve` (None: each solved when reached): the states, one per condition.

        The steps that :meth:`_verified_steps` confirms at once are taken together; the
        first one it does not (an ambiguous step, one the solver must assign, a wrong
        guess) by :meth:`advance`, and the rest again at once, as long as that confirms any.
        """
        states: list[_BranchState] = []
        if candidates is None:
            for v, rho in zip(velocity, density, strict=True):
                states.append(self.advance(states[-1] if states else state, v, rho))
            return states
        vectorized = True
        while len(states) < len(velocity):
            done = len(states)
            last = states[-1] if states else state
            if vectorized:
                confirmed = self._verified_steps(last, velocity[done:], density[done:],
                                                 candidates.part(done, len(candidates)))
                states += confirmed
                vectorized = bool(confirmed)
            if len(states) < len(velocity):
                done = len(states)
                states.append(self.advance(states[-1] if states else state, velocity[done],
                                           density[done],
                                           solution=candidates.point(done)))
        return states

    def _verified_steps(self, state: _BranchState, velocity: np.ndarray,
                        density: np.ndarray, candidates: _Candidates) -> list[_BranchState]:
        """The longest run of first steps from ``state`` that :meth:`advance` takes without
        the solver and without halving, all at once (empty when none).

        Each step's match depends on the two before it, so the steps are guessed first
        (each condition's candidates continued from the previous one's by the smallest
        :func:`match_cost`), then every step's cost is computed from the guessed states at
        once: where the assignment is the guess and clear, that step is :meth:`advance`'s,
        up to the first where it is not.
        """
        eigenvalues, shapes = candidates.eigenvalues, candidates.shapes
        padding = np.arange(eigenvalues.shape[1]) >= candidates.counts[:, None]
        first = np.argmin(candidates.masked(match_cost(
            state.eigenvalue + state.slope, state.shapes, eigenvalues[:1], shapes[:1],
            scale=branch_scales(state.eigenvalue)), padding[:1])[0], axis=1)
        continued = np.argmin(candidates.masked(match_cost(
            eigenvalues[:-1], shapes[:-1], eigenvalues[1:], shapes[1:],
            scale=branch_scales(eigenvalues[:-1])),
            padding[1:]), axis=-1)  # (n_steps - 1, width): next step's column of each
        guess = [first.tolist()]
        for step in continued.tolist():  # plain lists: a few branches, tens of steps
            guess.append([step[column] for column in guess[-1]])
        columns = np.array(guess)  # (n_steps, n_modes)
        branch = np.take_along_axis(eigenvalues, columns, axis=1)
        branch_shapes = np.take_along_axis(shapes, columns[:, None, :], axis=2)
        path = np.concatenate([state.eigenvalue[None], branch])
        change, before = path[1:] - path[:-1], path[:-1]
        slope = np.concatenate([state.slope[None], change[:-1]])
        cost = candidates.masked(match_cost(
            before + slope, np.concatenate([state.shapes[None], branch_shapes[:-1]]),
            eigenvalues, shapes, scale=branch_scales(before)), padding)
        assigned, solved, ambiguous = _fast_assignment(cost, self.checked)
        confirmed = solved & ~ambiguous & (assigned == columns).all(axis=1)
        count = len(confirmed) if confirmed.all() else int(np.argmin(confirmed))
        return [_BranchState(*fields) for fields in zip(
            velocity[:count].tolist(), density[:count].tolist(), branch[:count],
            branch_shapes[:count], change[:count], strict=True)]

    def advance(self, state: _BranchState, velocity: float, density: float,
                halvings: int = 0, solution: tuple[np.ndarray, np.ndarray] | None = None
                ) -> _BranchState:
        """Track from ``state`` to ``(velocity, density)``, halving the step if ambiguous;
        ``solution`` is that condition's :meth:`solve` when already known."""
        eigenvalues, shapes = self.solve(velocity, density) if solution is None else solution
        cost = match_cost(state.eigenvalue + state.slope, state.shapes, eigenvalues, shapes,
                          scale=branch_scales(state.eigenvalue))
        columns, ambiguous = _assign(cost, self.checked)
        if ambiguous and halvings < MAX_STEP_HALVINGS:
            # Halve the step: the slope predicted over a half step is half the last one.
            half_slope = state._replace(slope=0.5 * state.slope)
            middle = self.advance(half_slope, 0.5 * (state.velocity + velocity),
                                  0.5 * (state.density + density), halvings + 1)
            return self.advance(middle, velocity, density, halvings + 1,
                                solution=(eigenvalues, shapes))
        if ambiguous:
            logger.debug("mode tracking ambiguous after %d step halvings at velocity %.6g "
                         "m/s, density %.6g kg/m^3", halvings, velocity, density)
            self.unresolved.append((velocity, density))
        new_eigenvalue = eigenvalues[columns]
        return _BranchState(velocity, density, new_eigenvalue, shapes[:, columns],
                            new_eigenvalue - state.eigenvalue)


def match_cost(
    eigenvalue: np.ndarray,
    shapes: np.ndarray,
    candidate_eigenvalues: np.ndarray,
    candidate_shapes: np.ndarray,
    *,
    scale: np.ndarray,
) -> np.ndarray:
    """Cost of continuing each branch with each candidate root (module docstring).

    Parameters
    ----------
    eigenvalue : ndarray of complex, shape (..., n_branches)
        Expected root of each branch [1/s]; leading axes (e.g. the steps of a sweep) are
        broadcast with the candidates'.
    shapes : ndarray of complex, shape (..., n_dof, n_branches)
        Unit-norm displacement shape of each branch.
    candidate_eigenvalues : ndarray of complex, shape (..., n_candidates)
    candidate_shapes : ndarray of complex, shape (..., n_dof, n_candidates)
        Unit-norm (or zero) columns.
    scale : ndarray, shape (..., n_branches)
        Magnitude that makes each branch's eigenvalue distance relative [1/s], positive.

    Returns
    -------
    ndarray, shape (..., n_branches, n_candidates)
        ``|lam_c - lam_b| / scale_b + 1 - MAC(b, c)``; 0 is a perfect match.
    """
    distance = (np.abs(candidate_eigenvalues[..., None, :] - eigenvalue[..., :, None])
                / scale[..., :, None])
    mac = np.abs(np.swapaxes(shapes.conj(), -1, -2) @ candidate_shapes) ** 2
    return distance + (1.0 - mac)


def unit_columns(shapes: np.ndarray) -> np.ndarray:
    """``shapes`` with every column scaled to unit 2-norm (zero columns stay zero).

    Parameters
    ----------
    shapes : ndarray of complex, shape (..., n_dof, n_columns)

    Returns
    -------
    ndarray of complex, shape (..., n_dof, n_columns)
    """
    norms = np.linalg.norm(shapes, axis=-2, keepdims=True)
    return np.divide(shapes, norms, out=np.zeros_like(shapes), where=norms > 0)


def branch_scales(eigenvalue: np.ndarray) -> np.ndarray:
    """Per-branch magnitude for :func:`match_cost`: ``|lam|`` with a floor of 1e-3 max |lam|.

    Parameters
    ----------
    eigenvalue : ndarray of complex, shape (..., n_branches)
        The branches' current roots [1/s] (leading axes: one floor each).

    Returns
    -------
    ndarray, shape (..., n_branches)
        Positive scale [1/s].
    """
    # A floor keeps rigid-body branches (lam ~ 0) from turning every step into a jump.
    magnitude = np.abs(eigenvalue)
    floor = 1e-3 * np.maximum(np.max(magnitude, axis=-1, keepdims=True), 1e-12)
    return np.maximum(magnitude, floor)


def _assign(cost: np.ndarray, checked: np.ndarray) -> tuple[np.ndarray, bool]:
    """Columns of the linear sum assignment of ``cost`` (one per row) and whether a
    ``checked`` row's is ambiguous (:func:`_is_ambiguous`).

    When each row's minimum is strictly below the rest of its row and the minima are in
    distinct columns, those columns are the one optimal assignment, taken without the
    solver; its runner-ups are then the rows' second smallest costs.
    """
    columns, solved, ambiguous = _fast_assignment(cost[None], checked)
    if solved[0]:
        return columns[0], bool(ambiguous[0])
    from scipy.optimize import linear_sum_assignment  # here: --help need not load it

    _, columns = linear_sum_assignment(cost)
    return columns, _is_ambiguous(cost[checked], columns[checked])


def _fast_assignment(cost: np.ndarray, checked: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_assign` of each of a stack of costs where it needs no solver.

    Parameters
    ----------
    cost : ndarray, shape (n_steps, n_branches, n_candidates)
    checked : ndarray of bool, shape (n_branches,)

    Returns
    -------
    columns : ndarray of int, shape (n_steps, n_branches)
        Each row's smallest cost's column.
    solved : ndarray of bool, shape (n_steps,)
        Those columns are the assignment: distinct, each row's minimum strict.
    ambiguous : ndarray of bool, shape (n_steps,)
        Where solved, whether a checked row's is ambiguous (:func:`_is_ambiguous`).
    """
    columns = np.argmin(cost, axis=2)
    if cost.shape[2] < 2:
        return columns, np.zeros(len(cost), dtype=bool), np.zeros(len(cost), dtype=bool)
    smallest = np.partition(cost, 1, axis=2)
    ordered = np.sort(columns, axis=1)
    solved = ((smallest[:, :, 0] < smallest[:, :, 1]).all(axis=1)
              & (ordered[:, 1:] != ordered[:, :-1]).all(axis=1))
    assigned, runner_up = smallest[:, checked, 0], smallest[:, checked, 1]
    clear = (assigned <= 0.5 * runner_up) | (runner_up - assigned >= 0.5)
    return columns, solved, ~clear.all(axis=1)


def _is_ambiguous(cost: np.ndarray, columns: np.ndarray) -> bool:
    """True when some branch's root is not clearly better than its next-best candidate."""
    if cost.shape[0] == 0 or cost.shape[1] < 2:
        return False
    rows = np.arange(cost.shape[0])
    assigned = cost[rows, columns]
    others = cost.copy()
    others[rows, columns] = np.inf
    runner_up = others.min(axis=1)
    clear = (assigned <= 0.5 * runner_up) | (runner_up - assigned >= 0.5)
    return not bool(np.all(clear))


def _locate_flutter(tracker: _Tracker, states, damping_ratio, ignored, relative_tolerance,
                    newton: bool):
    """The lowest-dynamic-pressure + to - crossing, bracketed on the tracked branch."""
    best: FlutterPoint | None = None
    # (grid interval, branch, the interval's low end when it is not the grid point) of the
    # first crossings
    crossings: list[tuple[int, int, _BranchState | None]] = []
    probe = None  # the branches just above no air, tracked once when a branch needs them
    for mode in range(damping_ratio.shape[1]):
        if mode in ignored:
            continue
        zeta = damping_ratio[:, mode].tolist()  # plain floats: a loop of scalar tests
        if (states[0].density == 0.0 and abs(zeta[0]) < DAMPING_RATIO_NOISE
                and zeta[1] < -DAMPING_RATIO_NOISE):
            # An undamped branch unstable at the next point: it flutters at no air at all
            # when it loses damping at once (whichever sign round-off gave its zeta = 0),
            # else it gains some first and crosses inside the interval (docs/method.md
            # §3.4): the sign just above no air tells which.
            if probe is None:
                first_pressure = 0.5 * states[1].density * states[1].velocity**2
                probe = tracker.advance(states[0], *_condition_between(
                    states[0], states[1], ZERO_AIR_PROBE * first_pressure))
            root = probe.eigenvalue[mode]
            if -root.real / abs(root) > ZERO_AIR_ROUNDOFF:
                crossings.append((0, mode, probe))
                continue
            point = FlutterPoint(dynamic_pressure=0.0, velocity=float(states[0].velocity),
                                 density=0.0,
                                 frequency=float(abs(states[0].eigenvalue[mode].imag)),
                                 mode=mode, eigenvalue=complex(states[0].eigenvalue[mode]))
            if best is None or point.dynamic_pressure < best.dynamic_pressure:
                best = point
            continue
        for index in range(len(zeta) - 1):
            if not (zeta[index] > 0 >= zeta[index + 1]):
                continue
            if max(abs(zeta[index]), abs(zeta[index + 1])) < DAMPING_RATIO_NOISE:
                continue  # round-off on an aerodynamically inert branch, not flutter
            crossings.append((index, mode, None))
            break  # only the first crossing of each branch matters
    # By grid interval (and mode): a branch that crosses above a located flutter point's
    # interval crosses above the point itself (its damping is positive at its interval's
    # start), so it is not located at all.
    for index, mode, start in sorted(crossings, key=lambda crossing: crossing[:2]):
        low = states[index] if start is None else start
        if best is not None and 0.5 * low.density * low.velocity**2 >= best.dynamic_pressure:
            break
        # The damping of the grid points around the interval start the Newton search.
        around = slice(max(index - 1, 0), min(index + 3, len(states)))
        grid = (np.array([0.5 * state.density * state.velocity**2 for state in states[around]]),
                damping_ratio[around, mode])
        point = _bracket(tracker, low, states[index + 1], mode, relative_tolerance, grid,
                         newton)
        if best is None or point.dynamic_pressure < best.dynamic_pressure:
            best = point
    return best


def _bracket(tracker: _Tracker, low: _BranchState, high: _BranchState, mode: int,
             relative_tolerance: float, grid: tuple[np.ndarray, np.ndarray],
             newton: bool) -> FlutterPoint:
    """Root of the branch's damping ratio between two sweep points, in dynamic pressure.

    ``grid`` are the dynamic pressures [Pa] and the branch's damping ratios of up to four
    sweep points around the two (both included), for :func:`_newton`'s start, which
    ``newton`` asks for (:func:`trace_branches`).

    The condition moves on the straight line between the two points' (V, rho); brentq works
    on the dynamic pressure itself so its relative tolerance is the one asked for.
    """
    from scipy.optimize import brentq

    low_pressure = 0.5 * low.density * low.velocity**2
    high_pressure = 0.5 * high.density * high.velocity**2

    def condition(dynamic_pressure: float) -> tuple[float, float]:
        return _condition_between(low, high, dynamic_pressure)

    # Every evaluation continues the branch from the nearest condition already tracked
    # below it, so the search sees one continuous branch even where two roots pass close.
    tracked = {low_pressure: low, high_pressure: high}
    interval_change = high.eigenvalue - low.eigenvalue

    def state_at(dynamic_pressure: float, at: tuple[float, float] | None = None,
                 solution: tuple[np.ndarray, np.ndarray] | None = None) -> _BranchState:
        """The branches tracked to ``dynamic_pressure``; ``at`` its ``(velocity, density)``
        and ``solution`` its candidates when known."""
        if dynamic_pressure not in tracked:
            nearest = max(pressure for pressure in tracked if pressure < dynamic_pressure)
            origin = tracked[nearest]
            fraction = (dynamic_pressure - nearest) / (high_pressure - low_pressure)
            origin = origin._replace(slope=fraction * interval_change)
            tracked[dynamic_pressure] = tracker.advance(
                origin, *(condition(dynamic_pressure) if at is None else at),
                solution=solution)
        return tracked[dynamic_pressure]

    with_derivative = getattr(tracker.eigenproblem, "with_pressure_derivative", None)
    if newton and with_derivative is not None and low.velocity == high.velocity:
        root, eigenvalue = _newton(tracker, state_at, with_derivative, low, high, mode,
                                   relative_tolerance, grid)
        velocity, density = low.velocity, 2.0 * root / low.velocity**2
    else:
        def damping_ratio(dynamic_pressure: float) -> float:
            return _damping_ratio(complex(state_at(dynamic_pressure).eigenvalue[mode]))

        root = brentq(damping_ratio, low_pressure, high_pressure,
                      xtol=1e-12 * high_pressure, rtol=0.5 * relative_tolerance)
        eigenvalue = complex(state_at(root).eigenvalue[mode])
        velocity, density = condition(root)
    return FlutterPoint(
        dynamic_pressure=float(root),
        velocity=float(velocity),
        density=float(density),
        frequency=float(abs(eigenvalue.imag)),
        mode=mode,
        eigenvalue=eigenvalue,
    )


def _condition_between(low: _BranchState, high: _BranchState, dynamic_pressure: float
                       ) -> tuple[float, float]:
    """``(velocity, density)`` [m/s], [kg/m^3] at ``dynamic_pressure`` [Pa] on the straight
    line between two sweep points' conditions."""
    from scipy.optimize import brentq

    # Fraction s of the way from low to high with rho(s) V(s)^2 / 2 = dynamic_pressure;
    # it is monotone in s because the sweep's dynamic pressure increases.
    def residual(s: float) -> float:
        v = low.velocity + s * (high.velocity - low.velocity)
        rho = low.density + s * (high.density - low.density)
        return 0.5 * rho * v**2 - dynamic_pressure

    s = brentq(residual, 0.0, 1.0, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    return (low.velocity + s * (high.velocity - low.velocity),
            low.density + s * (high.density - low.density))


def _locate_divergence(tracker: _Tracker, states: list[_BranchState], eigenvalue: np.ndarray,
                       grid: _Candidates, flutter: FlutterPoint | None,
                       ignored: frozenset[int], relative_tolerance: float,
                       real_scale: float) -> FlutterPoint | None:
    """The first zero crossing of a real root of the whole system below ``flutter``.

    ``grid`` are the candidates of the sweep's points (``states``, tracked ``eigenvalue``
    shape (n_points, n_modes)); a real candidate (``|Im|`` and ``Re`` against
    ``real_scale`` [1/s]) with ``Re > real_scale`` that is not an ignored branch's root
    (a rigid-body root split by round-off) makes its point divergent. Between the last
    stable point and it, the crossing is Brent's root of the largest real root's
    ``Re - real_scale`` in dynamic pressure; None when there is none, or when it is not
    below ``flutter`` by more than ``relative_tolerance`` (then ``flutter`` is that
    crossing itself or the first instability).
    """
    from scipy.optimize import brentq

    roots = grid.eigenvalues
    unstable = ((np.arange(roots.shape[1]) < grid.counts[:, None])
                & (np.abs(roots.imag) <= real_scale) & (roots.real > real_scale))
    for mode in ignored:
        unstable &= roots != eigenvalue[:, mode, None]
    pressure = np.array([0.5 * state.density * state.velocity**2 for state in states])
    divergent = np.flatnonzero(unstable.any(axis=1))
    if len(divergent) == 0:
        return None
    index = int(divergent[0])
    limit = np.inf if flutter is None else flutter.dynamic_pressure * (1 - relative_tolerance)
    if pressure[max(index - 1, 0)] >= limit:
        return None
    if index == 0:  # divergent from the sweep's first point: no stable point below it
        crossing = pressure[0]
        at = (states[0].velocity, states[0].density)
    else:
        low, high = states[index - 1], states[index]

        def largest_real_root(dynamic_pressure: float) -> float:
            roots, _ = tracker.solve(*_condition_between(low, high, dynamic_pressure))
            real = roots[np.abs(roots.imag) <= real_scale].real
            # No real root at all (no lag states, every root oscillatory): stable, and a
            # bracketing search needs only the sign.
            return (float(real.max()) if len(real) else -1.0) - real_scale

        if largest_real_root(pressure[index - 1]) >= 0:
            return None  # an ignored branch's real root is unstable there: no bracket
        crossing = brentq(largest_real_root, pressure[index - 1], pressure[index],
                          xtol=1e-12 * pressure[index], rtol=0.5 * relative_tolerance)
        at = _condition_between(low, high, crossing)
    if crossing >= limit:
        return None
    roots, shapes = tracker.solve(*at)
    real = np.flatnonzero(np.abs(roots.imag) <= real_scale)
    root = real[np.argmax(roots[real].real)] if len(real) else int(np.argmax(roots.real))
    # The branch nearest in shape (by MAC) among those not ignored, at the point below.
    checked = np.flatnonzero(tracker.checked)
    mac = np.abs(states[max(index - 1, 0)].shapes[:, checked].conj().T @ shapes[:, root])
    return FlutterPoint(dynamic_pressure=float(crossing), velocity=float(at[0]),
                        density=float(at[1]), frequency=float(abs(roots[root].imag)),
                        mode=int(checked[np.argmax(mac)]) if len(checked) else 0,
                        eigenvalue=complex(roots[root]), kind="divergence")


def _newton(tracker: _Tracker, state_at, with_derivative, low: _BranchState,
            high: _BranchState, mode: int, relative_tolerance: float,
            grid: tuple[np.ndarray, np.ndarray]) -> tuple[float, complex]:
    """The branch's damping-ratio root in dynamic pressure along a density sweep by Newton's
    method on the root's exact derivative (docs/method.md §7.4), kept inside the bracket.

    ``state_at(qd, (velocity, density), solution)`` tracks the branches to ``qd`` with that
    condition's candidate roots and shapes (the ``tracker``'s); ``with_derivative`` is the
    eigenproblem's :meth:`StateSpaceEigenproblem.with_pressure_derivative`. The search
    starts at a root inside the bracket of the polynomial through the ``grid`` points'
    damping (cubic through four: 3e-8 relative on Jones' section on the tracker's grid), or
    at the bracket's secant point when none is found; each step
    is ``-zeta / zeta'``, and a step that leaves the bracket is replaced by bisection. The
    search stops at a step below ``relative_tolerance / 2`` of the dynamic pressure, or below
    what makes the step's own error (``zeta'' step^2 / (2 zeta')``, ten times over, the
    curvature from the last two slopes or at first the polynomial's) that small: the point
    returned is the last one plus its Newton step, the root's value extrapolated along its
    derivative (both correct to second order in that step): one eigenproblem on a smooth
    branch.

    Returns
    -------
    dynamic_pressure : float
        [Pa].
    eigenvalue : complex
        The branch's root there [1/s].
    """
    velocity = low.velocity
    below, above = (0.5 * state.density * velocity**2 for state in (low, high))
    zeta_below, zeta_above = (_damping_ratio(complex(state.eigenvalue[mode]))
                              for state in (low, high))
    pressure, curvature = _polynomial_start(below, above, *grid)
    if pressure is None:
        pressure = below + zeta_below * (above - below) / (zeta_below - zeta_above)
    previous: tuple[float, float] | None = None  # (dynamic pressure, zeta') of the last step
    while True:
        density = 2.0 * pressure / velocity**2
        eigenvalues, shapes, derivative_of = with_derivative(velocity, density)
        candidates, candidate_shapes, index = tracker._candidates(
            eigenvalues, unit_columns(shapes), velocity, density)
        state = state_at(pressure, (velocity, density), (candidates, candidate_shapes))
        eigenvalue = complex(state.eigenvalue[mode])
        derivative = derivative_of(int(index[np.argmin(np.abs(candidates - eigenvalue))]))
        zeta = _damping_ratio(eigenvalue)
        slope = _damping_ratio_change(eigenvalue, derivative)
        if zeta > 0:
            below = pressure
        else:
            above = pressure
        if zeta == 0 or above - below <= 0.5 * relative_tolerance * pressure:
            return pressure, eigenvalue
        step = -zeta / slope if slope < 0 else np.inf
        if previous is not None:
            curvature = (slope - previous[1]) / (pressure - previous[0])
        settled = abs(step) <= 0.5 * relative_tolerance * pressure
        if curvature is not None and not settled and abs(step) <= 1e-3 * pressure:
            settled = (10.0 * abs(curvature) * step**2 / (2.0 * abs(slope))
                       <= 0.5 * relative_tolerance * pressure)
        if settled and below <= pressure + step <= above:
            return pressure + step, eigenvalue + derivative * step
        previous = (pressure, slope)
        pressure = (pressure + step if below < pressure + step < above
                    else 0.5 * (below + above))


def _damping_ratio(eigenvalue: complex) -> float:
    """:func:`~flutterscope.model.statespace.modal_properties`' damping ratio of one root,
    in plain floats (a search's scalars: numpy's calls cost more than the arithmetic)."""
    magnitude = abs(eigenvalue)
    return -eigenvalue.real / magnitude if magnitude > 0 else 0.0


def _damping_ratio_change(eigenvalue: complex, change: complex) -> float:
    """:func:`~flutterscope.model.statespace.damping_ratio_derivative` of one root (to
    rounding), in plain floats."""
    x, y = eigenvalue.real, eigenvalue.imag
    cube = abs(eigenvalue) ** 3
    return (-(y * y) * change.real + x * y * change.imag) / cube if cube != 0 else 0.0


def _polynomial_start(below: float, above: float, pressures: np.ndarray, damping: np.ndarray
                      ) -> tuple[float | None, float | None]:
    """A root in ``(below, above)`` of the polynomial through ``(pressures, damping)`` [Pa]
    and its second derivative there [1/Pa^2] (None from two points); ``(None, None)`` when
    Newton's method on the polynomial from its secant point leaves the interval or does not
    settle (plain floats: numpy's polynomial roots cost more than the eigenproblem saved)."""
    width = above - below
    x = (pressures - below) / width  # the bracket is [0, 1]: a well-conditioned fit
    coefficients = np.linalg.solve(np.vander(x, increasing=True), damping).tolist()
    slopes = [k * c for k, c in enumerate(coefficients)][1:]
    curvatures = [k * c for k, c in enumerate(slopes)][1:]

    def value(of: list[float], at: float) -> float:
        total = 0.0
        for c in reversed(of):
            total = total * at + c
        return total

    start, end = value(coefficients, 0.0), value(coefficients, 1.0)
    root = start / (start - end) if start != end else 0.5
    for _ in range(20):
        step = value(coefficients, root) / value(slopes, root)
        root -= step
        if not 0.0 < root < 1.0:
            return None, None
        if abs(step) <= 1e-14:
            return (below + root * width,
                    value(curvatures, root) / width**2 if curvatures else None)
    return None, None
