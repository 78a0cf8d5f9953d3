"""Mode tracking: the structural branches continued from one condition to the next.

Tracking (docs/method.md §3.3). Candidates are the roots in the closed upper half plane
(``Im lam >= 0``): one of each conjugate pair and every real root. From one condition to the
next, each branch ``b`` is compared with each candidate root ``c`` by::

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

When the eigenproblem solves a sweep's points together (its ``batch``:
:mod:`flutterscope.model.eigenproblems`), the steps through them are confirmed together: a
guessed assignment of every step (each point's candidates continued from the previous
point's) gives every step's cost at once, and each step where the guess is the one optimal
assignment and clear is the step taken one by one; from the first where it is not, that
step is taken alone (the assignment solver, halving) and the rest confirmed again.

The branches start from ``start_eigenvalues``, the structure's own roots at dynamic
pressure 0 (:func:`~flutterscope.model.eigenproblems.structural_eigenvalues`); when the
first sweep point already has a positive dynamic pressure the branches are first tracked
from density 0 up to it, at the first velocity, so they are the *structural* branches
(:meth:`BranchTracker.initial`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from flutterscope.model.eigenproblems import Eigenproblem

logger = logging.getLogger(__name__)

#: How many times a tracking step may be halved when the assignment is ambiguous.
MAX_STEP_HALVINGS = 6


class BranchState(NamedTuple):
    """The tracked branches at one condition of the sweep.

    A named tuple: a sweep makes one per step, and a frozen dataclass costs three times as
    much to make.

    Attributes
    ----------
    velocity : float
        Flight speed of the condition [m/s].
    density : float
        Air density of the condition [kg/m^3].
    eigenvalue : ndarray of complex, shape (n_modes,)
        The root on each branch [1/s].
    shapes : ndarray of complex, shape (n_dof, n_modes)
        The unit displacement shape of each branch's root.
    slope : ndarray of complex, shape (n_modes,)
        ``d lam / d s`` of each branch [1/s], ``s`` the step parameter (the change over the
        last step); zeros when unknown.
    """

    velocity: float
    density: float
    eigenvalue: np.ndarray  # (n_modes,) complex [1/s]
    shapes: np.ndarray  # (n_dof, n_modes) complex, unit columns
    slope: np.ndarray  # (n_modes,) d lam / d s, s the step parameter; zeros when unknown


@dataclass(frozen=True)
class Candidates:
    """Candidate roots and unit shapes of a sequence of conditions, each point's first and
    zeros after them, so that all fit one array.

    Parameters
    ----------
    eigenvalues : ndarray of complex, shape (n_points, width)
        The candidate roots of each point [1/s], padded with zeros.
    shapes : ndarray of complex, shape (n_points, n_dof, width)
        Their unit displacement shapes (zero columns for the padding; ``n_dof`` 0 when not
        kept: :meth:`BranchTracker.solved_roots`).
    counts : ndarray of int, shape (n_points,)
        The number of candidates of each point.
    """

    eigenvalues: np.ndarray  # (n_points, width) complex [1/s]
    shapes: np.ndarray  # (n_points, n_dof, width) complex
    counts: np.ndarray  # (n_points,) candidates of each point

    def __len__(self) -> int:
        return len(self.counts)

    def point(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The candidates of one point, as :meth:`BranchTracker.solve` gives them."""
        count = self.counts[index]
        return self.eigenvalues[index, :count], self.shapes[index, :, :count]

    def part(self, start: int, stop: int) -> Candidates:
        """Points ``start .. stop - 1``."""
        return Candidates(self.eigenvalues[start:stop], self.shapes[start:stop],
                           self.counts[start:stop])

    @staticmethod
    def masked(cost: np.ndarray, padding: np.ndarray) -> np.ndarray:
        """``cost`` of shape (n_points, n_branches, width) with the padding's columns
        (``padding`` shape (n_points, width)) at infinity: never a best or a runner-up."""
        return np.where(padding[:, None, :], np.inf, cost)


class BranchTracker:
    """Continuation of the branches with one eigenproblem (module docstring).

    Parameters
    ----------
    eigenproblem : Eigenproblem
        All roots and displacement shapes at one condition
        (:data:`~flutterscope.model.eigenproblems.Eigenproblem`), optionally with ``batch``
        (and ``batch_roots``, ``displacement_shapes``) for many conditions at once.
    n_modes : int
        Number of branches.
    ignored : frozenset of int
        Branches tracked but never checked (rigid-body pairs split by round-off).

    Attributes
    ----------
    checked : ndarray of bool, shape (n_modes,)
        The branches whose assignment must be unambiguous; the ignored ones never force a
        step halving.
    unresolved : list of (float, float)
        ``(velocity, density)`` of the steps still ambiguous after
        :data:`MAX_STEP_HALVINGS` halvings.
    solved : dict
        ``(velocity, density)`` -> the candidate roots of each condition solved one at a
        time (:meth:`solve`).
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
        candidates, candidate_shapes, _ = self.candidates(eigenvalues, unit_columns(shapes),
                                                           velocity, density)
        self.solved[velocity, density] = candidates
        return candidates, candidate_shapes

    def solved_roots(self, states: Sequence[BranchState]) -> Candidates:
        """The candidate roots :meth:`solve` found at the conditions of ``states`` (all
        solved), as :meth:`solve_all` gives them (their shapes left empty)."""
        roots = [self.solved[float(state.velocity), float(state.density)] for state in states]
        counts = np.array([len(point) for point in roots])
        eigenvalues = np.zeros((len(roots), int(counts.max())), dtype=complex)
        for row, point in zip(eigenvalues, roots, strict=True):
            row[: len(point)] = point
        return Candidates(eigenvalues, np.zeros((len(roots), 0, eigenvalues.shape[1])),
                           counts)

    def solve_all(self, velocity: np.ndarray, density: np.ndarray) -> Candidates | None:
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
        return Candidates(eigenvalues, shapes, counts)

    def candidates(self, eigenvalues: np.ndarray, unit_shapes: np.ndarray, velocity: float,
                   density: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The candidates (``Im lam >= 0``) among one condition's roots.

        Parameters
        ----------
        eigenvalues : ndarray of complex, shape (n_roots,)
            All roots of the condition [1/s].
        unit_shapes : ndarray of complex, shape (n_dof, n_roots)
            Their unit displacement shapes.
        velocity, density : float
            The condition [m/s], [kg/m^3], named by the error.

        Returns
        -------
        eigenvalues : ndarray of complex, shape (n_candidates,)
        shapes : ndarray of complex, shape (n_dof, n_candidates)
        index : ndarray of int, shape (n_candidates,)
            Their indices among the roots.

        Raises
        ------
        ValueError
            When the candidates are fewer than the branches.
        """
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
                candidates: Candidates | None) -> BranchState:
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
        state = BranchState(velocity, 0.0, eigenvalues[columns], shapes[:, columns],
                             np.zeros(self.n_modes, dtype=complex))
        tracked = self.advance_all(state, np.full(len(lead_in), velocity), lead_in,
                                   None if candidates is None
                                   else candidates.part(1, len(candidates)))
        return tracked[-1] if tracked else state

    def advance_all(self, state: BranchState, velocity: np.ndarray, density: np.ndarray,
                    candidates: Candidates | None) -> list[BranchState]:
        """:meth:`advance` from ``state`` through each condition in turn, ``candidates``
        their :meth:`solve` (None: each solved when reached): the states, one per condition.

        The steps that :meth:`_verified_steps` confirms at once are taken together; the
        first one it does not (an ambiguous step, one the solver must assign, a wrong
        guess) by :meth:`advance`, and the rest again at once, as long as that confirms any.
        """
        states: list[BranchState] = []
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

    def _verified_steps(self, state: BranchState, velocity: np.ndarray,
                        density: np.ndarray, candidates: Candidates) -> list[BranchState]:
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
        return [BranchState(*fields) for fields in zip(
            velocity[:count].tolist(), density[:count].tolist(), branch[:count],
            branch_shapes[:count], change[:count], strict=True)]

    def advance(self, state: BranchState, velocity: float, density: float,
                halvings: int = 0, solution: tuple[np.ndarray, np.ndarray] | None = None
                ) -> BranchState:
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
        return BranchState(velocity, density, new_eigenvalue, shapes[:, columns],
                            new_eigenvalue - state.eigenvalue)


def matched_roots(roots: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The oscillatory roots (``Im lam > 0``) of ``roots`` matched one to one to
    ``previous``: one linear sum assignment on their distance relative to ``|previous|``,
    so no root is taken twice (a run's current modes from one estimate to the next,
    without a sweep to track them along).

    Parameters
    ----------
    roots : ndarray of complex, shape (n_roots,)
        Every root of the system at one condition [1/s].
    previous : ndarray of complex, shape (n_modes,)
        The roots to match [1/s].

    Returns
    -------
    ndarray of complex, shape (n_modes,)
        [1/s]; NaN where fewer oscillatory roots than ``previous`` were found.
    """
    from scipy.optimize import linear_sum_assignment  # here: --help need not load it

    candidates = roots[roots.imag > 0]
    result = np.full(previous.shape, np.nan + 0j)
    if candidates.size:
        scale = np.maximum(np.abs(previous), 1e-12)[:, None]
        rows, columns = linear_sum_assignment(np.abs(previous[:, None] - candidates) / scale)
        result[rows] = candidates[columns]
    return result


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
