"""The flutter diagram of a sweep of flight conditions (docs/method.md §3.3-3.4).

:func:`trace_branches` ties the parts together: it solves the sweep's eigenproblems
(:mod:`flutterscope.model.eigenproblems`), follows the ``n_modes`` structural branches
through the sweep (:mod:`flutterscope.model.tracking`), locates the first instability on
them, the first crossing of the damping ratio from positive (stable) to negative or static
divergence (:mod:`flutterscope.model.crossings`), and returns them as a
:class:`FlutterDiagram`. :class:`WarnOnce` logs each warning of an analysis that is repeated
(a run's predictions) as a WARNING once.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from flutterscope.model.crossings import FlutterPoint, locate_divergence, locate_flutter
from flutterscope.model.eigenproblems import Eigenproblem
from flutterscope.model.statespace import modal_properties
from flutterscope.model.tracking import MAX_STEP_HALVINGS, BranchTracker

logger = logging.getLogger(__name__)

#: Steps taken from density 0 to the first sweep point when that point has a load.
LEAD_IN_STEPS = 8
#: A root with ``|Im lam|`` (and, to be unstable, ``Re lam``) at most this fraction of the
#: largest structural ``|lam|`` is real (eig gives real roots of a real matrix Im 0
#: exactly; a pair about to meet on the real axis may keep a round-off Im): its crossing
#: is static divergence, not flutter.
REAL_ROOT_FREQUENCY = 1e-6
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

    Parameters
    ----------
    level : int
        The first time's logging level: WARNING, or lower for analyses whose owner says they
        are not the user's concern (``rfa``'s flutter-matching sweeps, at INFO).
    context : str
        Put before every message (what analysis it is from).

    Attributes
    ----------
    warned_ : set of (str, str)
        ``(logger name, message template)`` of the warnings logged at ``level``.
    """

    def __init__(self, level: int = logging.WARNING, context: str = "") -> None:
        self.level = level
        self.context = context
        self.warned_: set[tuple[str, str]] = set()

    def __call__(self, log: logging.Logger, message: str, *args: object) -> None:
        """Log ``message % args`` on ``log``: at ``level`` the first time, then at DEBUG.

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
            log.debug(self.context + message, *args)
        else:
            self.warned_.add(key)
            log.log(self.level, self.context + message + " (later ones are logged at DEBUG)",
                    *args)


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
        of each eigenvector, shape ``(n_dof, n_roots)``
        (:data:`~flutterscope.model.eigenproblems.Eigenproblem`).
    velocity : array_like, shape (n_points,)
        Flight speed of each sweep point [m/s], positive.
    density : array_like, shape (n_points,)
        Air density of each sweep point [kg/m^3], non-negative. One of ``velocity`` and
        ``density`` is usually constant; the dynamic pressure must increase strictly.
    start_eigenvalues : array_like of complex, shape (n_modes,)
        The roots the branches start from: the structure's own modes at dynamic pressure 0
        (:func:`~flutterscope.model.eigenproblems.structural_eigenvalues`).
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
        has one
        (:meth:`~flutterscope.model.eigenproblems.StateSpaceEigenproblem.with_pressure_derivative`)
        and the crossing's grid interval is at one velocity (a density sweep); Brent's
        method elsewhere. Both to ``relative_tolerance``; Newton's usually far closer.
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
        real (:class:`~flutterscope.model.crossings.FlutterPoint`).
    """
    velocity, density, start, ignored = _validate_sweep(
        velocity, density, start_eigenvalues, relative_tolerance, ignore
    )
    dynamic_pressure = 0.5 * density * velocity**2
    tracker = BranchTracker(eigenproblem, len(start), ignored)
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
    flutter = locate_flutter(tracker, states, damping_ratio, ignored, relative_tolerance,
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
        divergent = locate_divergence(tracker, states, eigenvalue, grid, flutter, ignored,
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
