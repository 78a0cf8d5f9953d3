"""The p-k method on the tabulated ``Q(ik)`` (docs/method.md §3.2, Nastran PK / NLR PK style).

For each mode, at a flight condition ``(V, rho)``, iterate on the reduced frequency::

    Q(k) by cubic spline of Re Q and Im Q in k
    [s^2 M + s (D - qd (b/V) Im Q(k) / k) + (K - qd Re Q(k))] u = 0      (docs/method.md (3.3))
    pick the root s of this mode, k_new = |Im s| b / V

until ``k_new = k``. The damping term is ``Im Q / k`` times ``s b / V``: on the imaginary
axis ``s b / V = i k``, so the matrix equals ``s^2 M + s D + K - qd Q(ik)`` exactly at the
converged root, which is why p-k and the exact answer coincide at the flutter point.

The root of "this mode" is the one closest to the mode's previous root in eigenvalue and
shape (:func:`flutterscope.model.tracking.match_cost`). The eigenproblem object remembers the
last converged root and shape of every mode and warm-starts from them, so along a sweep
(and inside the flutter bracketing) each mode continues from where it was. Below the
table's first reduced frequency ``Q`` and ``Im Q / k`` are frozen at their values there:
that is the quasi-steady limit a real (``k = 0``) root, e.g. a rigid-body mode, needs.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.crossings import FlutterPoint
from flutterscope.model.eigenproblems import quadratic_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import FlutterDiagram, WarnOnce, trace_branches
from flutterscope.model.statespace import validate_gaf_table, validate_structure
from flutterscope.model.tracking import branch_scales, match_cost, unit_columns
from flutterscope.validation import validate_count, validate_fraction, validate_number
from scipy.interpolate import CubicSpline

logger = logging.getLogger(__name__)

#: A candidate within 1e-3 relative and MAC > 0.99 of a root an earlier mode converged to
#: is that root (``match_cost`` below 1e-3 + 0.01).
CLAIMED_ROOT_COST = 1e-3 + 0.01
#: Plain substitution iterations before secant steps are tried.
SECANT_AFTER = 10
#: A root damped more than this is far from any flutter crossing: its p-k iteration need
#: not converge (p-k's k is a frequency-domain notion, meaningless for heavily damped
#: roots), so its non-convergence is logged as information, not as a warning.
HEAVILY_DAMPED = 0.3


class PkEigenproblem:
    """p-k roots of every mode at ``(velocity, density)``: an eigenproblem for tracing.

    Parameters
    ----------
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Generalized structural matrices [kg], [kg/s], [N/m].
    gaf : GafTable
        Tabulated ``Q(ik)`` of these ``n_modes`` at ``n_k >= 2`` reduced frequencies.
    reference_length : float
        ``b`` [m], > 0.
    tolerance : float
        Convergence of the reduced frequency: ``|k_new - k| <= tolerance * (1 + k)`` [-],
        > 0.
    max_iterations : int
        Iteration cap per mode and condition, >= 1; past it the last root is used and a
        warning gives the values (the first one of ``warn_once``; the later ones at DEBUG).
    relaxation : float
        Under-relaxation ``k <- k + relaxation (k_new - k)`` of the first step and of any
        step where the secant update is rejected, in (0, 1]. Plain substitution (1)
        converges for well-separated modes; it is halved automatically whenever the update
        changes sign and does not shrink (the iteration oscillates). From the second
        iterate on, a secant step on the residual ``k_new - k`` is taken when it is no
        larger than 4 plain steps, after ``SECANT_AFTER`` plain iterations.
    warn_once : WarnOnce, optional
        Logs the non-convergence warning; share one between the eigenproblems of one
        analysis (its sweeps). Default a new one: this eigenproblem's first is a WARNING.

    Attributes
    ----------
    eigenvalue_ : ndarray of complex, shape (n_modes,)
        Last converged root of each mode [1/s] (the warm start).
    shapes_ : ndarray of complex, shape (n_modes, n_modes)
        Their unit displacement shapes, one column per mode.
    n_unconverged_ : int
        How many mode solutions hit ``max_iterations`` so far.

    Raises
    ------
    ValueError
        A matrix or table of the wrong shape or with a non-finite value, a number out of
        its range (the shared checks of :mod:`flutterscope.model.statespace`); the message
        names the field, what was expected and what was found.
    """

    def __init__(
        self,
        mass: np.ndarray,
        damping: np.ndarray,
        stiffness: np.ndarray,
        gaf: GafTable,
        reference_length: float,
        *,
        tolerance: float = 1e-8,
        max_iterations: int = 60,
        relaxation: float = 1.0,
        warn_once: WarnOnce | None = None,
    ):
        self.mass, self.damping, self.stiffness = validate_structure(mass, damping, stiffness)
        validate_gaf_table(gaf, self.mass.shape[0])
        self.reference_length = validate_number(reference_length, "reference_length", "[m]")
        self.tolerance = validate_number(tolerance, "tolerance", "[-]")
        self.max_iterations = validate_count(max_iterations, "max_iterations")
        self.relaxation = validate_fraction(relaxation, "relaxation")
        self._warn_once = WarnOnce() if warn_once is None else warn_once
        # Cubic splines of Re Q and Im Q in k (the BAH reproduction: linear interpolation
        # moves the flutter speed by 0.2 %, a spline agrees with Nastran within 0.03 %).
        self._spline = CubicSpline(gaf.reduced_frequencies, gaf.values, axis=0)
        self._lowest_k = float(gaf.reduced_frequencies[0])
        if self._lowest_k <= 0:
            # Im Q / k needs k > 0; the spline still gives Q(0) through the next point.
            self._lowest_k = float(gaf.reduced_frequencies[1])
        self.eigenvalue_, self.shapes_ = self._structural_roots()
        # Solved conditions (velocity, density) -> roots and shapes: the warm start of a new
        # condition is the nearest solved one, so jumping back into a bracket after the
        # sweep went on does not start two modes from one far-away root.
        self._solved: list[tuple[float, float, np.ndarray, np.ndarray]] = []
        self.n_unconverged_ = 0

    def _structural_roots(self) -> tuple[np.ndarray, np.ndarray]:
        roots = structural_eigenvalues(self.mass, self.damping, self.stiffness)
        candidates, shapes = self._upper_roots(self.damping, self.stiffness)
        nearest = [int(np.argmin(np.abs(candidates - root))) for root in roots]
        return roots, shapes[:, nearest]

    def __call__(self, velocity: float, density: float) -> tuple[np.ndarray, np.ndarray]:
        """Converged p-k root and shape of every mode.

        Parameters
        ----------
        velocity : float
            ``V`` [m/s], finite and > 0.
        density : float
            ``rho`` [kg/m^3], finite and >= 0.

        Returns
        -------
        eigenvalues : ndarray of complex, shape (n_modes,)
            [1/s], ``Im >= 0``.
        shapes : ndarray of complex, shape (n_modes, n_modes)
            Unit displacement shape of each root, one column per root.
        """
        validate_number(velocity, "velocity", "[m/s]")
        validate_number(density, "density", "[kg/m^3]", allow_zero=True)
        dynamic_pressure = 0.5 * density * velocity**2
        start, start_shapes = self._warm_start(velocity, density)
        eigenvalues = np.empty_like(start)
        shapes = np.empty_like(start_shapes)
        scales = branch_scales(start)
        for mode in range(len(eigenvalues)):
            eigenvalues[mode], shapes[:, mode] = self._solve_mode(
                start[mode], start_shapes[:, mode], scales[mode : mode + 1],
                velocity, density, dynamic_pressure, eigenvalues[:mode], shapes[:, :mode],
            )
        self.eigenvalue_, self.shapes_ = eigenvalues, shapes
        self._solved.append((velocity, density, eigenvalues, shapes))
        return eigenvalues.copy(), shapes.copy()

    def _warm_start(self, velocity: float, density: float) -> tuple[np.ndarray, np.ndarray]:
        if not self._solved:
            return self.eigenvalue_, self.shapes_
        solved_velocity, solved_density = np.array([entry[:2] for entry in self._solved]).T
        distance = (np.abs(solved_velocity - velocity) / max(velocity, solved_velocity.max())
                    + np.abs(solved_density - density) / max(density, solved_density.max(),
                                                             1e-300))
        _, _, eigenvalues, shapes = self._solved[int(np.argmin(distance))]
        return eigenvalues, shapes

    def _solve_mode(self, root, shape, scale, velocity, density, dynamic_pressure,
                    claimed, claimed_shapes):
        """Iterate one mode from ``root`` (and ``shape``) to its p-k fixed point.

        ``claimed`` roots (and shapes) are the fixed points earlier modes converged to at this
        condition: a candidate that is one of them (within 1e-3 relative, MAC > 0.99) is not
        eligible, so two modes never share one root (e.g. a rigid-body pair near zero).
        """
        time_scale = self.reference_length / velocity  # b / V [s]
        start_root = root
        k = abs(root.imag) * time_scale
        relaxation, previous_k, previous_update = self.relaxation, k, 0.0
        for iteration in range(self.max_iterations):
            k_table = max(k, self._lowest_k)
            gaf = self._spline(k_table)
            # docs/method.md (3.3): damping (b/V) Im Q / k, stiffness Re Q, at the current k.
            damping = self.damping - dynamic_pressure * time_scale * gaf.imag / k_table
            stiffness = self.stiffness - dynamic_pressure * gaf.real
            roots, candidate_shapes = self._upper_roots(damping, stiffness)
            cost = match_cost(np.array([root]), shape[:, None], roots, candidate_shapes,
                              scale=scale)
            if len(claimed):
                taken = match_cost(claimed, claimed_shapes, roots, candidate_shapes,
                                   scale=branch_scales(claimed))
                cost[0, np.any(taken < CLAIMED_ROOT_COST, axis=0)] = np.inf
            best = int(np.argmin(cost[0]))
            root, shape = roots[best], candidate_shapes[:, best]
            update = abs(root.imag) * time_scale - k  # fixed-point residual k_new - k
            if abs(update) <= self.tolerance * (1 + k):
                return root, shape
            if update * previous_update < 0 and abs(update) > 0.5 * abs(previous_update):
                relaxation *= 0.5  # oscillating about the fixed point: damp the update
            step = relaxation * update
            # Secant on the residual once plain substitution has had SECANT_AFTER tries:
            # superlinear where substitution contracts slowly. Kept only when it is no
            # wilder than 4 plain steps (a root switch makes the residual jump).
            if iteration >= SECANT_AFTER and update != previous_update:
                secant = -update * (k - previous_k) / (update - previous_update)
                if abs(secant) <= 4 * abs(update):
                    step = secant
            previous_k, previous_update = k, update
            k = max(k + step, 0.0)
        self.n_unconverged_ += 1
        damping_ratio = -root.real / abs(root)
        if damping_ratio > HEAVILY_DAMPED:
            logger.info(
                "p-k: a heavily damped mode (damping ratio %.2f) did not converge at velocity "
                "%.6g m/s, density %.6g kg/m^3 (no flutter point there): root %.6g%+.6gj 1/s",
                damping_ratio, velocity, density, root.real, root.imag,
            )
            return root, shape
        # One warning line per owner (a sweep, or each sweep of one analysis, may hit this
        # many times); n_unconverged_ counts them all.
        self._warn_once(
            logger,
            "p-k: a mode did not converge in %d iterations at velocity %.6g m/s, density "
            "%.6g kg/m^3: k = %.6g, last update %.3g, root %.6g%+.6gj 1/s (started from "
            "%.6g%+.6gj)", self.max_iterations, velocity, density, k, previous_update,
            root.real, root.imag, start_root.real, start_root.imag,
        )
        return root, shape

    def _upper_roots(self, damping, stiffness) -> tuple[np.ndarray, np.ndarray]:
        roots, shapes = quadratic_eigenproblem(self.mass, damping, stiffness)
        upper = roots.imag >= 0
        return roots[upper], unit_columns(shapes[:, upper])


def rigid_body_modes(model: AeroelasticModel, relative_frequency: float = 1e-3) -> list[int]:
    """Modes whose structural frequency is below ``relative_frequency`` times the highest.

    Their p-k roots are real pairs split by round-off-level aerodynamics (BAH notes): they
    are tracked but excluded from flutter detection.

    Parameters
    ----------
    model : AeroelasticModel
    relative_frequency : float
        Threshold on ``|lam_j| / max |lam|`` of the structural roots [-].

    Returns
    -------
    list of int
        Mode indices, ascending.
    """
    magnitude = np.abs(structural_eigenvalues(model.mass, model.damping, model.stiffness))
    return [int(mode) for mode in np.flatnonzero(magnitude < relative_frequency * magnitude.max())]


def pk_flutter(
    model: AeroelasticModel,
    velocity: np.ndarray,
    density: np.ndarray,
    *,
    ignore: Sequence[int] | None = None,
    relative_tolerance: float = 1e-4,
) -> FlutterDiagram:
    """p-k flutter diagram of ``model`` over a sweep (see :func:`trace_branches`).

    Parameters
    ----------
    model : AeroelasticModel
    velocity, density : array_like, shape (n_points,)
        The sweep [m/s], [kg/m^3]; dynamic pressure strictly increasing.
    ignore : sequence of int, optional
        Branches excluded from flutter detection; default :func:`rigid_body_modes`.
    relative_tolerance : float
        Of the flutter dynamic pressure.
    """
    warn_once = WarnOnce()  # the sweep's p-k and tracking warnings, once each
    eigenproblem = PkEigenproblem(model.mass, model.damping, model.stiffness, model.gaf,
                                  model.reference_length, warn_once=warn_once)
    return trace_branches(
        eigenproblem, velocity, density, eigenproblem.eigenvalue_,
        relative_tolerance=relative_tolerance,
        ignore=rigid_body_modes(model) if ignore is None else ignore, warn_once=warn_once,
    )


def flutter_influence(model: AeroelasticModel, flutter: FlutterPoint) -> np.ndarray:
    """How far each element of ``Q`` moves the flutter root, per unit relative error of it.

    At the flutter point, with ``Q`` held at its reduced frequency ``k_F = omega_F b / V_F``
    (the table's cubic spline, as p-k takes it), the root ``s = i omega_F`` of
    ``T(s) u = (s^2 M + s D + K - qd Q(i k_F)) u = 0`` moves, when element ``(i, j)`` changes
    by ``dQ_ij``, by ``ds = qd psi_i phi_j dQ_ij / (psi^T T'(s) phi)`` (first-order
    perturbation of the eigenvalue; ``phi`` and ``psi`` the right and left null vectors of
    ``T(s)``, ``T'(s) = 2 s M + D - qd (b/V) Im Q / k_F`` the p-k matrix's derivative).
    The influence of the element is ``|ds| / omega_F`` for ``dQ_ij = Q_ij``: an error of
    ``e`` (relative) in it moves the root by at most ``e`` times that, in units of the
    flutter frequency (a damping-ratio change of the same order). This is the measure of
    which elements of a fit matter for the flutter it predicts (docs/accuracy.md, the
    rational fit): Karpel's physical weighting judges the fit by the same effect on the
    aeroelastic roots.

    Parameters
    ----------
    model : AeroelasticModel
    flutter : FlutterPoint
        Its velocity [m/s], density [kg/m^3] and frequency [rad/s] (e.g. p-k's).

    Returns
    -------
    ndarray, shape (n_modes, n_modes)
        Influence of each element [-], >= 0.
    """
    from flutterscope.model.rfa import table_at

    b, velocity = model.reference_length, flutter.velocity
    dynamic_pressure = 0.5 * flutter.density * velocity**2
    k_flutter = flutter.frequency * b / velocity
    table = table_at(model.gaf, k_flutter)
    damping = model.damping - dynamic_pressure * (b / velocity) * table.imag / k_flutter
    root = 1j * flutter.frequency
    matrix = root**2 * model.mass + root * damping + model.stiffness \
        - dynamic_pressure * table.real
    left, _, right = np.linalg.svd(matrix)
    phi, psi = right[-1].conj(), left[:, -1].conj()  # psi^T T = 0, T phi = 0
    derivative = psi @ (2 * root * model.mass + damping) @ phi
    return (dynamic_pressure * np.abs(np.outer(psi, phi) * table)
            / (abs(derivative) * flutter.frequency))
