"""Locating the first instability of a tracked sweep: the flutter point or divergence.

The flutter point (docs/method.md §3.4) is the first crossing of a tracked branch's damping
ratio from positive (stable) to negative, found by root bracketing on the tracked branch
(:mod:`flutterscope.model.tracking`), never the nearest point: by one Brent search each
(or, with ``newton``, by Newton's method on the root's exact derivative), at the lowest grid
interval first: a branch that crosses above a located point's interval is not searched
(:func:`locate_flutter`).

The first instability may also be static divergence, a real root crossing zero
(docs/method.md §3.4): a tracked branch's crossing whose root is real, or, of an
eigenproblem that gives all the roots (lag roots included), a real root on no tracked
branch that turns unstable below the tracked flutter point (:func:`locate_divergence`);
the :class:`FlutterPoint`'s ``kind`` says which.

Between two predictions of a run the flutter point moves little: :func:`follow_flutter`
finds it again on the crossing branch alone, by Newton's method from the earlier one
(docs/method.md §8.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from flutterscope.model.tracking import BranchState, BranchTracker, Candidates, unit_columns

#: Damping ratios below this on both sides of a sign change are round-off, not flutter
#: (the BAH wing's rigid-body and aerodynamically uncoupled modes sit at 1e-15 to 1e-9).
DAMPING_RATIO_NOISE = 1e-6
#: Where an undamped branch at no air, unstable at the sweep's next point, is looked at
#: (this fraction of that point's dynamic pressure): damped there, it crosses inside the
#: interval; not, it flutters at 0 Pa. Its damping ratio there is ~1e-3 of the next
#: point's, far above the round-off (:data:`ZERO_AIR_ROUNDOFF`) it is told from.
ZERO_AIR_PROBE = 1e-3
ZERO_AIR_ROUNDOFF = 1e-12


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
        :data:`~flutterscope.model.flutter.REAL_ROOT_FREQUENCY` of the largest structural
        ``|lam|``); of a real root on no tracked branch, ``mode`` is the tracked branch
        whose shape is nearest its own.
    """

    dynamic_pressure: float
    velocity: float
    density: float
    frequency: float
    mode: int
    eigenvalue: complex | None = None
    kind: str = "flutter"


def locate_flutter(tracker: BranchTracker, states: list[BranchState],
                   damping_ratio: np.ndarray, ignored: frozenset[int],
                   relative_tolerance: float, newton: bool) -> FlutterPoint | None:
    """The lowest-dynamic-pressure + to - crossing, bracketed on the tracked branch.

    Parameters
    ----------
    tracker : BranchTracker
        The tracker of the sweep, which continues the branches into each search's points.
    states : list of BranchState, length n_points
        The tracked branches at the sweep's points.
    damping_ratio : ndarray, shape (n_points, n_modes)
        Their damping ratios [-].
    ignored : frozenset of int
        Branches not searched (rigid-body modes).
    relative_tolerance : float
        Relative accuracy of the crossing's dynamic pressure [-].
    newton : bool
        Newton's method on the root's exact derivative where the eigenproblem has it and
        the interval is at one velocity; Brent's method elsewhere
        (:func:`~flutterscope.model.flutter.trace_branches`).

    Returns
    -------
    FlutterPoint or None
        ``kind`` "flutter"; None when no branch crosses.
    """
    best: FlutterPoint | None = None
    # (grid interval, branch, the interval's low end when it is not the grid point) of the
    # first crossings
    crossings: list[tuple[int, int, BranchState | None]] = []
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


def _bracket(tracker: BranchTracker, low: BranchState, high: BranchState, mode: int,
             relative_tolerance: float, grid: tuple[np.ndarray, np.ndarray],
             newton: bool) -> FlutterPoint:
    """Root of the branch's damping ratio between two sweep points, in dynamic pressure.

    ``grid`` are the dynamic pressures [Pa] and the branch's damping ratios of up to four
    sweep points around the two (both included), for :func:`_newton`'s start, which
    ``newton`` asks for (:func:`~flutterscope.model.flutter.trace_branches`).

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
                 solution: tuple[np.ndarray, np.ndarray] | None = None) -> BranchState:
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


def _condition_between(low: BranchState, high: BranchState, dynamic_pressure: float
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


def unstable_real(roots: np.ndarray, real_scale: float) -> np.ndarray:
    """Which roots are real and unstable (the divergence search's test).

    Parameters
    ----------
    roots : ndarray of complex
        Roots [1/s], any shape.
    real_scale : float
        ``|Im lam|`` at most and ``Re lam`` above it [1/s] (``REAL_ROOT_FREQUENCY`` of the
        largest structural root).

    Returns
    -------
    ndarray of bool, the shape of ``roots``
    """
    return (np.abs(roots.imag) <= real_scale) & (roots.real > real_scale)


def locate_divergence(tracker: BranchTracker, states: list[BranchState],
                      eigenvalue: np.ndarray, grid: Candidates, flutter: FlutterPoint | None,
                      ignored: frozenset[int], relative_tolerance: float,
                      real_scale: float) -> FlutterPoint | None:
    """The first zero crossing of a real root of the whole system below ``flutter``.

    A real candidate (``|Im|`` and ``Re`` against ``real_scale``) with ``Re > real_scale``
    that is not an ignored branch's root (a rigid-body root split by round-off) makes its
    point divergent. Between the last stable point and it, the crossing is Brent's root of
    the largest real root's ``Re - real_scale`` in dynamic pressure.

    Parameters
    ----------
    tracker : BranchTracker
        The tracker of the sweep, which solves the search's conditions.
    states : list of BranchState, length n_points
        The tracked branches at the sweep's points.
    eigenvalue : ndarray of complex, shape (n_points, n_modes)
        Their roots [1/s].
    grid : Candidates
        The candidates of the sweep's points.
    flutter : FlutterPoint or None
        The tracked branches' flutter point.
    ignored : frozenset of int
        Branches whose real roots are not divergence (rigid-body modes).
    relative_tolerance : float
        Relative accuracy of the crossing's dynamic pressure [-].
    real_scale : float
        ``|Im lam|`` of a real root at most, and ``Re lam`` of an unstable one above it
        [1/s].

    Returns
    -------
    FlutterPoint or None
        ``kind`` "divergence"; None when there is none, or when it is not below
        ``flutter`` by more than ``relative_tolerance`` (then ``flutter`` is that crossing
        itself or the first instability).
    """
    from scipy.optimize import brentq

    roots = grid.eigenvalues
    unstable = ((np.arange(roots.shape[1]) < grid.counts[:, None])
                & unstable_real(roots, real_scale))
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


def _newton(tracker: BranchTracker, state_at, with_derivative, low: BranchState,
            high: BranchState, mode: int, relative_tolerance: float,
            grid: tuple[np.ndarray, np.ndarray]) -> tuple[float, complex]:
    """The branch's damping-ratio root in dynamic pressure along a density sweep by Newton's
    method on the root's exact derivative (docs/method.md §7.4), kept inside the bracket.

    ``state_at(qd, (velocity, density), solution)`` tracks the branches to ``qd`` with that
    condition's candidate roots and shapes (the ``tracker``'s); ``with_derivative`` is the
    eigenproblem's
    :meth:`~flutterscope.model.eigenproblems.StateSpaceEigenproblem.with_pressure_derivative`.
    The search starts at a root inside the bracket of the polynomial through the ``grid`` points'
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
        candidates, candidate_shapes, index = tracker.candidates(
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
        if _settled(step, slope, pressure, curvature, relative_tolerance) \
                and below <= pressure + step <= above:
            return pressure + step, eigenvalue + derivative * step
        previous = (pressure, slope)
        pressure = (pressure + step if below < pressure + step < above
                    else 0.5 * (below + above))


#: Most Newton steps :func:`follow_flutter` takes from the earlier flutter point: from a
#: start within a few per cent it settles in three or four.
FOLLOW_STEPS = 8
#: :func:`follow_flutter` gives up where the root nearest the predicted one is not nearer
#: than this fraction of the distance to the next: two roots close enough to be confused.
FOLLOW_SEPARATION = 0.5
#: ... and where a Newton step would move the dynamic pressure by more than this fraction:
#: a start that far off is no longer the same crossing's neighbourhood.
FOLLOW_LARGEST_STEP = 0.25


def follow_flutter(with_derivative, velocity: float, start: FlutterPoint,
                   relative_tolerance: float) -> FlutterPoint | None:
    """The flutter point of a changed eigenproblem near an earlier one, by Newton's method
    on the crossing branch alone, along a density sweep at ``velocity``.

    Between two predictions of a run the identified model changes a little, and so does
    its flutter point: Newton's method from the earlier point (its root ``i omega``)
    finds it again in a few eigenproblems, against a whole sweep of them, tracked. Each
    step continues the branch from the last: the root taken is the one nearest the root
    the last step's derivative predicted (``lam + lam' step``). Only that branch is looked
    at: a crossing of another branch below it, or a new one of this branch below, goes
    unseen, which is why a tracker traces the whole diagram before it stops a run
    (docs/method.md §8.1).

    Parameters
    ----------
    with_derivative : callable
        The eigenproblem's
        :meth:`~flutterscope.model.eigenproblems.StateSpaceEigenproblem.with_pressure_derivative`.
    velocity : float
        The sweep's velocity [m/s].
    start : FlutterPoint
        The earlier flutter point (``kind`` "flutter", at ``velocity``).
    relative_tolerance : float
        Relative accuracy of the crossing's dynamic pressure [-], as
        :func:`locate_flutter`'s.

    Returns
    -------
    FlutterPoint or None
        With ``start``'s mode; None when the search does not settle within
        :data:`FOLLOW_STEPS`, when the predicted root is not told apart from another
        (:data:`FOLLOW_SEPARATION`), when the branch does not lose damping through the
        crossing, or when a step would move the dynamic pressure by more than
        :data:`FOLLOW_LARGEST_STEP` of it: then the caller traces the diagram.
    """
    pressure = start.dynamic_pressure
    predicted = start.eigenvalue if start.eigenvalue is not None else 1j * start.frequency
    previous: tuple[float, float] | None = None  # (dynamic pressure, zeta') of the last step
    for _ in range(FOLLOW_STEPS):
        eigenvalues, _, derivative_of = with_derivative(velocity, 2.0 * pressure / velocity**2)
        distance = np.abs(eigenvalues - predicted)
        nearest, runner_up = np.argpartition(distance, 1)[:2]
        if not distance[nearest] < FOLLOW_SEPARATION * distance[runner_up]:
            return None
        eigenvalue = complex(eigenvalues[nearest])
        derivative = derivative_of(int(nearest))
        slope = _damping_ratio_change(eigenvalue, derivative)
        if not slope < 0:
            return None
        step = -_damping_ratio(eigenvalue) / slope
        if not abs(step) <= FOLLOW_LARGEST_STEP * pressure:
            return None
        curvature = None if previous is None else (
            (slope - previous[1]) / (pressure - previous[0]))
        settled = _settled(step, slope, pressure, curvature, relative_tolerance)
        previous = (pressure, slope)
        predicted = eigenvalue + derivative * step
        pressure += step
        if settled:  # the last point plus its Newton step, correct to second order in it
            return FlutterPoint(dynamic_pressure=float(pressure), velocity=float(velocity),
                                density=float(2.0 * pressure / velocity**2),
                                frequency=float(abs(predicted.imag)), mode=start.mode,
                                eigenvalue=predicted)
    return None


def _settled(step: float, slope: float, pressure: float, curvature: float | None,
             relative_tolerance: float) -> bool:
    """Whether a Newton step ``step`` [Pa] from ``pressure`` [Pa] ends a search: the step is
    below ``relative_tolerance / 2`` of the dynamic pressure, or its own error
    (``zeta'' step^2 / (2 zeta')``, ten times over, with ``curvature`` [1/Pa^2] the
    estimate of ``zeta''``; ``slope`` is ``zeta'`` [1/Pa]) is that small for a step of at
    most 1e-3 of it (:func:`_newton`, :func:`follow_flutter`)."""
    if abs(step) <= 0.5 * relative_tolerance * pressure:
        return True
    return (curvature is not None and abs(step) <= 1e-3 * pressure
            and 10.0 * abs(curvature) * step**2 / (2.0 * abs(slope))
            <= 0.5 * relative_tolerance * pressure)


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
