"""Rational function approximation of a tabulated ``Q(ik)`` (docs/method.md §2.2-2.5).

Three fits, all returned as :class:`~flutterscope.model.statespace.RationalAerodynamics`
(``Q(p) = Q0 + Q1 p + Q2 p^2 + C (p I - A)^-1 B`` in ``p = s b / V``) with a report of the
relative error of every element:

- :func:`fit_roger`: Roger's form (Roger 1977) with lag roots ``beta_j`` shared by all
  elements::

      Q(p) = A0 + A1 p + A2 p^2 + sum_j A_{j+2} p / (p + beta_j)

  weighted linear least squares on real and imaginary parts at ``p = i k`` (at ``p = ik``
  the lag term is ``(k^2 + i k beta) / (k^2 + beta^2)``), with equality constraints, and
  the roots optimized by nonlinear least squares over the linear solution (variable
  projection, as Tiffany & Adams, NASA TP-2776, optimize them) unless they are given.
- :func:`fit_minimum_state`: Karpel's minimum-state form (Karpel 1982)::

      Q(p) = A0 + A1 p + A2 p^2 + D (p I - R)^-1 E p,     R = diag(-gamma_m)

  ``n_states`` aerodynamic states in all (Roger needs ``n_modes`` per lag), ``D`` and
  ``E`` found by alternating weighted least squares, each step with the constraints.
- :func:`fit_pade`: the paper's per-element Pade form (its section "Time-simulation with
  linear aerodynamics")::

      F_ij(p) = (a0 + a1 p + ... + am p^m) / (1 + b1 p + ... + bn p^n),  n <= 3, m <= n + 2

  complex least squares linearized by multiplying through by the denominator (Levy),
  iterated with Sanathanan-Koerner weights ``1 / |D_previous(ik)|``; unstable denominator
  roots are reflected into the left half plane and the numerator refitted with the
  denominator fixed. Partial fractions split off ``a0 + a1 p + a2 p^2`` when ``m >= n`` and
  the proper remainder becomes a controllable-canonical state space per element (the paper's
  eqs. 20-21, written there for n = 3).

Weights and constraints of the Roger and minimum-state fits (docs/method.md §2.5):

- ``weighting='element'`` (default): each element's residual divided by its own RMS over
  the flutter range ``k <= flutter_range``, floored at ``SIGNIFICANT`` times the geometric
  mean of its two diagonal elements' RMS (so an element that is small beside its modes'
  own aerodynamics is not fitted to a relative accuracy it does not need), and the points
  above the flutter range weighted by ``(flutter_range / k)^HIGH_K_POWER``: the large
  apparent-mass terms at high ``k`` no longer dominate. ``'none'``: all points and elements
  alike (the classical unweighted fit).
- ``static=True`` (default): the fit's real part equals the table's at its lowest ``k``
  exactly (``Q(0)``, the static aerodynamics, when the table starts at or near 0).
- ``match_frequency=k``: the fit equals the table (its cubic spline in ``k``, as p-k
  interpolates it) at that reduced frequency exactly; at the flutter frequency this makes
  the state-space flutter point the p-k one (:func:`flutterscope.model.sweep.rational_fit`).

The relative error of element ``(i, j)`` is ``||fit_ij - Q_ij||_2 / ||Q_ij||_2`` over the
table; an element whose table is zero (below 1e-12 of the largest element norm, e.g. a mode
with no aerodynamic coupling) is measured against the largest element norm instead and is
fitted as exactly zero. The flutter-range error measures the same over ``k <= flutter_range``
against ``max(||Q_ij||, SIGNIFICANT sqrt(||Q_ii|| ||Q_jj||))``: relative for the elements
significant by size (:attr:`RationalFit.significant`), relative to their modes' scale
otherwise. Which elements matter for flutter is a property of the aeroelastic system, not of
the table: their influence on the flutter root (:func:`flutterscope.model.pk.flutter_influence`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from flutterscope.model.aeroelastic import GafTable
from flutterscope.model.statespace import RationalAerodynamics
from flutterscope.validation import validate_count, validate_number

#: Elements whose table norm is below this fraction of the largest are treated as zero.
ZERO_ELEMENT = 1e-12
MAX_DENOMINATOR_ORDER = 3
WEIGHTINGS = ("element", "none")
#: The reduced frequencies where flutter is sought by default: ``k <= 1``.
DEFAULT_FLUTTER_RANGE = 1.0
#: Above the flutter range a point's weight falls as ``(flutter_range / k)^HIGH_K_POWER``:
#: 0.05 at 1.2 times the range, 1e-5 at twice it. With 4 (the power before) the BAH points
#: at k = 1.2-2 still held the flutter range's elements off by up to 8.7 % (4 roots); with
#: 16 the same 4 roots reach 1.5 % on every element (BENCHMARKS.md, rational fits). Not a
#: cutoff: the tail keeps the fit bounded just above the range, where the stiffest modes of
#: a simulation sit.
HIGH_K_POWER = 16.0
#: An element is significant when its RMS over the flutter range is at least this fraction of the
#: geometric mean of its two diagonal elements' RMS.
SIGNIFICANT = 0.1
#: Roger's optimized lag roots stay at least this ratio apart (coincident roots make the
#: basis singular and the coefficients cancel each other).
LAG_SEPARATION = 1.5
DEFAULT_N_LAGS = 4
#: Roger's optimized roots stay at or below this multiple of the table's largest ``k`` (and at
#: or above a tenth of its smallest nonzero one). A root above the table is pinned by none of
#: its points: the optimizer pushed one to 7000 ``k_max`` on the AGARD 445.6 table (a state so
#: stiff it set the simulation's step to a microsecond), and, held at 10 ``k_max``, three
#: roots that gave ``Q2`` the sign that makes ``M - qd (b/V)^2 Q2`` singular at 0.6 of the
#: flutter dynamic pressure (a real root of the state space through infinity).
LAG_BAND_TOP = 1.0


@dataclass(frozen=True)
class RationalFit:
    """A rational approximation of a GAF table and how well it matches.

    Attributes
    ----------
    method : str
        ``'roger'``, ``'minimum-state'`` or ``'pade'``.
    aerodynamics : RationalAerodynamics
        The fit in state-space form.
    reduced_frequencies : ndarray, shape (n_k,)
        The table's ``k`` [-].
    tabulated : ndarray of complex, shape (n_k, n_modes, n_modes)
        ``Q(ik)`` of the table.
    fitted : ndarray of complex, shape (n_k, n_modes, n_modes)
        The fit at ``p = ik``.
    relative_error : ndarray, shape (n_modes, n_modes)
        Relative 2-norm error of each element over the table (module docstring) [-].
    flutter_range : float
        Upper end of the reduced frequencies the flutter-range error covers [-].
    flutter_range_error : ndarray, shape (n_modes, n_modes)
        2-norm error of each element over ``k <= flutter_range``, relative to
        ``max(||Q_ij||, SIGNIFICANT sqrt(||Q_ii|| ||Q_jj||))`` there [-].
    significant : ndarray of bool, shape (n_modes, n_modes)
        The elements significant by size: RMS over the flutter range at least ``SIGNIFICANT`` times
        the geometric mean of the two diagonal elements' RMS.
    roots : ndarray, shape (n_roots,)
        Roger's lag roots ``beta_j`` or the minimum-state roots ``gamma_m`` [-]; empty for
        Pade.
    matched_frequency : float or None
        The reduced frequency of the exact-match constraint, if any [-].
    """

    method: str
    aerodynamics: RationalAerodynamics
    reduced_frequencies: np.ndarray
    tabulated: np.ndarray
    fitted: np.ndarray
    relative_error: np.ndarray
    flutter_range: float = DEFAULT_FLUTTER_RANGE
    flutter_range_error: np.ndarray | None = None
    significant: np.ndarray | None = None
    roots: np.ndarray | None = None
    matched_frequency: float | None = None

    @property
    def zero_elements(self) -> np.ndarray:
        """Elements whose table is zero (norm below ``ZERO_ELEMENT`` of the largest): no
        aerodynamics, fitted as zero; bool, shape (n_modes, n_modes)."""
        return _zero_elements(np.asarray(self.tabulated))


def default_lags(reduced_frequencies: np.ndarray, n_lags: int = 4) -> np.ndarray:
    """Lag roots spread geometrically over the table: ``k_max / 50 .. k_max / 2`` [-].

    The classical choice, kept as the baseline the benchmarks and tests compare with;
    :func:`fit_roger` starts from :func:`flutter_range_lags`, which spreads them over the
    flutter range instead, whatever the weighting.

    Parameters
    ----------
    reduced_frequencies : ndarray, shape (n_k,)
        The table's ``k`` [-].
    n_lags : int
        Number of lag roots.

    Returns
    -------
    ndarray, shape (n_lags,)
    """
    validate_count(n_lags, "n_lags")
    k_max = float(np.max(reduced_frequencies))
    return np.geomspace(k_max / 50, k_max / 2, n_lags)


def flutter_range_lags(flutter_range: float, n_lags: int = DEFAULT_N_LAGS) -> np.ndarray:
    """Roots spread geometrically over the flutter range: ``flutter_range / 20 ..
    flutter_range`` [-] (the starting point of the optimized roots).

    Parameters
    ----------
    flutter_range : float
        Largest reduced frequency where flutter is sought [-].
    n_lags : int

    Returns
    -------
    ndarray, shape (n_lags,)
    """
    validate_count(n_lags, "n_lags")
    if n_lags == 1:
        return np.array([flutter_range / 4])
    return np.geomspace(flutter_range / 20, flutter_range, n_lags)


def fit_weights(gaf: GafTable, *, weighting: str = "element",
                flutter_range: float = DEFAULT_FLUTTER_RANGE,
                high_k_power: float = HIGH_K_POWER) -> np.ndarray:
    """Weight of every point of the table in the Roger and minimum-state fits.

    Parameters
    ----------
    gaf : GafTable
    weighting : {'element', 'none'}
        Module docstring.
    flutter_range : float
        Largest reduced frequency where flutter is sought [-], > 0.
    high_k_power : float
        Above the flutter range a point's weight is ``(flutter_range / k)^high_k_power``
        [-], >= 0 (:data:`HIGH_K_POWER`).

    Returns
    -------
    ndarray, shape (n_k, n_modes, n_modes)
        Real weights >= 0; 0 for the elements whose table is zero.
    """
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting: expected one of {list(WEIGHTINGS)}; found {weighting!r}")
    validate_number(flutter_range, "flutter_range", "[-]")
    validate_number(high_k_power, "high_k_power", "[-]", allow_zero=True)
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    values = np.asarray(gaf.values)
    alive = ~_zero_elements(values)
    if weighting == "none":
        return np.broadcast_to(alive.astype(float), values.shape).copy()
    scale = _element_scale(values, k, flutter_range)
    element = np.divide(1.0, scale, out=np.zeros_like(scale), where=alive & (scale > 0))
    frequency = np.where(k <= flutter_range, 1.0,
                         (flutter_range / np.maximum(k, flutter_range)) ** high_k_power)
    return frequency[:, None, None] * element[None]


def _zero_elements(values: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(values, axis=0)
    return norms <= ZERO_ELEMENT * norms.max()


def _in_range(k: np.ndarray, flutter_range: float) -> np.ndarray:
    """The table's points in the flutter range; at least its lowest two."""
    inside = k <= flutter_range
    if inside.sum() < 2:
        inside = np.zeros_like(inside)
        inside[:2] = True
    return inside


def _element_scale(values: np.ndarray, k: np.ndarray, flutter_range: float) -> np.ndarray:
    """``max(rms_ij, SIGNIFICANT sqrt(rms_ii rms_jj))`` over the flutter range, (n, n)."""
    inside = _in_range(k, flutter_range)
    rms = np.sqrt(np.mean(np.abs(values[inside]) ** 2, axis=0))
    diagonal = np.sqrt(np.diag(rms))
    return np.maximum(rms, SIGNIFICANT * np.outer(diagonal, diagonal))


def table_at(gaf: GafTable, reduced_frequency: float) -> np.ndarray:
    """``Q(ik)`` between the table's points: its cubic spline in ``k`` (as p-k takes it).

    Parameters
    ----------
    gaf : GafTable
    reduced_frequency : float
        Within the table's range [-].

    Returns
    -------
    ndarray of complex, shape (n_modes, n_modes)
    """
    from scipy.interpolate import CubicSpline

    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    value = float(reduced_frequency)
    if not k[0] <= value <= k[-1]:
        raise ValueError(f"match_frequency: expected a reduced frequency in the table's range "
                         f"[{k[0]:g}, {k[-1]:g}]; found {reduced_frequency!r}")
    return CubicSpline(k, gaf.values, axis=0)(value)


def _constraint_rows(gaf: GafTable, static: bool, match_frequency: float | None):
    """``(p, part, target)`` of each equality constraint: the fit's ``part`` ('real' or
    'imag') at ``p`` equals ``target`` (n, n)."""
    rows = []
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    if static:
        rows.append((1j * k[0], "real", np.asarray(gaf.values[0]).real))
    if match_frequency is not None:
        target = table_at(gaf, match_frequency)
        p = 1j * float(match_frequency)
        rows += [(p, "real", target.real), (p, "imag", target.imag)]
    return rows


def _constrained_lstsq(design: np.ndarray, rhs: np.ndarray, constraint: np.ndarray,
                       target: np.ndarray) -> np.ndarray:
    """``min ||design x - rhs||`` subject to ``constraint x = target`` (null-space method).

    ``design`` (m, n) or (E, m, n) with ``rhs`` (m,) or (E, m); ``constraint`` (c, n) shared,
    ``target`` (c,) or (E, c). Returns x, (n,) or (E, n).
    """
    if constraint.shape[0] == 0:
        particular = np.zeros(design.shape[:-2] + design.shape[-1:])
        null = np.eye(design.shape[-1])
    else:
        _, singular, vt = np.linalg.svd(constraint)
        rank = int(np.sum(singular > 1e-12 * singular[0]))
        null = vt[rank:].T
        particular = np.linalg.lstsq(constraint, np.atleast_2d(target).T, rcond=None)[0].T
        particular = particular.reshape(target.shape[:-1] + (design.shape[-1],))
    reduced = design @ null
    residual = rhs - np.einsum("...mn,...n->...m", design, particular)
    if design.ndim == 2:
        z = np.linalg.lstsq(reduced, residual, rcond=None)[0]
    else:
        z = np.stack([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(reduced, residual,
                                                                            strict=True)])
    return particular + np.einsum("nf,...f->...n", null, z)


def _real_rows(p: complex, part: str, row: np.ndarray) -> np.ndarray:
    return row.real if part == "real" else row.imag


def _batched_lstsq(design: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``x`` minimizing each ``||design[e] x - rhs[e]||``: (E, m, n), (E, m) -> (E, n)."""
    q, r = np.linalg.qr(design)
    try:
        return np.linalg.solve(r, np.einsum("emn,em->en", q, rhs)[..., None])[..., 0]
    except np.linalg.LinAlgError:  # a rank-deficient element: the minimum-norm solution
        return np.stack([np.linalg.lstsq(a, b, rcond=None)[0]
                         for a, b in zip(design, rhs, strict=True)])


def _roger_basis(p: np.ndarray, lags: np.ndarray) -> np.ndarray:
    p = np.atleast_1d(p)
    return np.column_stack([np.ones_like(p), p, p**2] + [p / (p + beta) for beta in lags])


def _roger_solve(gaf: GafTable, lags: np.ndarray, weights: np.ndarray, constraints):
    """Roger coefficients (3 + n_lags, n, n) for fixed roots and the weighted residuals."""
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    n = gaf.n_modes
    basis = _roger_basis(1j * k, lags)
    stacked = np.vstack([basis.real, basis.imag])  # (2 n_k, n_b)
    values = np.asarray(gaf.values).reshape(len(k), n * n)
    data = np.vstack([values.real, values.imag])  # (2 n_k, E)
    weight = np.vstack([weights.reshape(len(k), n * n)] * 2)  # (2 n_k, E)
    alive = weight.max(axis=0) > 0
    coefficients = np.zeros((basis.shape[1], n * n))
    if constraints:
        constraint = np.array([_real_rows(p, part, _roger_basis(np.array([p]), lags)[0])
                               for p, part, _ in constraints])
        target = np.array([t.reshape(n * n) for *_, t in constraints])  # (c, E)
        _, singular, vt = np.linalg.svd(constraint)
        rank = int(np.sum(singular > 1e-12 * singular[0]))
        null = vt[rank:].T
        particular = np.linalg.lstsq(constraint, target, rcond=None)[0]  # (n_b, E)
    else:
        null = np.eye(basis.shape[1])
        particular = np.zeros_like(coefficients)
    design = (weight.T[alive][:, :, None] * (stacked @ null)[None])  # (E', 2 n_k, f)
    rhs = ((data - stacked @ particular) * weight).T[alive]  # (E', 2 n_k)
    z = _batched_lstsq(design, rhs)
    coefficients[:, alive] = particular[:, alive] + null @ z.T
    residual = np.einsum("emf,ef->em", design, z) - rhs
    return coefficients.reshape(basis.shape[1], n, n), residual.ravel()


def fit_roger(
    gaf: GafTable,
    *,
    lags: np.ndarray | None = None,
    n_lags: int = DEFAULT_N_LAGS,
    optimize: bool | None = None,
    weighting: str = "element",
    flutter_range: float = DEFAULT_FLUTTER_RANGE,
    high_k_power: float = HIGH_K_POWER,
    static: bool = True,
    match_frequency: float | None = None,
) -> RationalFit:
    """Roger's shared-lag fit: weighted, constrained linear least squares, lag roots
    optimized by nonlinear least squares (module docstring).

    Parameters
    ----------
    gaf : GafTable
        ``Q(ik)`` at ``n_k`` reduced frequencies; ``n_k >= 3 + n_lags``.
    lags : array_like, shape (n_lags,), optional
        Positive, distinct lag roots ``beta_j`` [-]: kept as given unless ``optimize``.
        Default: ``n_lags`` roots optimized from :func:`flutter_range_lags`.
    n_lags : int
        Number of roots when ``lags`` is not given.
    optimize : bool, optional
        Optimize the roots (default: when ``lags`` is not given), from ``lags`` when given.
        Variable projection: for given roots the coefficients are linear; the roots
        (``log beta``, each at least ``LAG_SEPARATION`` times the one below, all in the table's
        band ``k_min / 10 .. LAG_BAND_TOP k_max``) minimize the weighted residual of that
        linear solution (``scipy.optimize.least_squares``).
    weighting : {'element', 'none'}
        :func:`fit_weights`.
    flutter_range : float
        Largest reduced frequency where flutter is sought [-] (weights, starting roots and
        the flutter-range error).
    high_k_power : float
        The weights' fall above the flutter range (:func:`fit_weights`).
    static : bool
        Match the real part at the table's lowest ``k`` exactly.
    match_frequency : float, optional
        Match the table (its cubic spline) exactly at this reduced frequency [-].

    Returns
    -------
    RationalFit
    """
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    weights = fit_weights(gaf, weighting=weighting, flutter_range=flutter_range,
                          high_k_power=high_k_power)
    if lags is None:
        start = flutter_range_lags(flutter_range, n_lags)
        optimize = True if optimize is None else optimize
    else:
        start = np.sort(np.asarray(lags, dtype=float).reshape(-1))
        if np.any(start <= 0) or len(np.unique(start)) != len(start):
            raise ValueError(f"lags: expected distinct numbers > 0 [-]; found "
                             f"{np.asarray(lags, dtype=float).reshape(-1).tolist()}")
        optimize = bool(optimize)
    constraints = _constraint_rows(gaf, static, match_frequency)
    if len(k) < 3 + len(start):
        raise ValueError(
            f"gaf.reduced_frequencies: expected at least {3 + len(start)} for a Roger fit "
            f"with {len(start)} lags; found {len(k)}"
        )
    roots = _optimized_lags(gaf, start, weights, constraints) if optimize else start
    coefficients, _ = _roger_solve(gaf, roots, weights, constraints)
    return _report("roger", RationalAerodynamics.from_roger(coefficients, roots), gaf,
                   flutter_range=flutter_range, roots=roots, matched_frequency=match_frequency)


def _optimized_lags(gaf, start, weights, constraints) -> np.ndarray:
    """Roots minimizing the weighted residual of :func:`_roger_solve` (variable projection)."""
    from scipy.optimize import least_squares

    separation = np.log(LAG_SEPARATION)
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    low, high = np.log(max(k[k > 0].min(), 1e-6) / 10), np.log(LAG_BAND_TOP * k.max())

    # Root i of n is held at most (n - 1 - i) separations below the band's top, so every
    # root stays in the band and the separation holds (the increments alone bound only the
    # lowest root; a root far above the table is pinned by no point of it and becomes a
    # stiff state that couples with the structure).
    ceiling = high - separation * np.arange(len(start) - 1, -1, -1)

    def roots(u: np.ndarray) -> np.ndarray:
        return np.exp(np.minimum(u[0] + np.concatenate([[0.0], np.cumsum(u[1:])]), ceiling))

    u0 = np.concatenate([[np.log(start[0])],
                         np.maximum(np.diff(np.log(start)), separation * 1.01)])
    u0[0] = np.clip(u0[0], low, high)
    lower = np.concatenate([[low], np.full(len(start) - 1, separation)])
    upper = np.concatenate([[high], np.full(len(start) - 1, high - low)])
    solution = least_squares(lambda u: _roger_solve(gaf, roots(u), weights, constraints)[1],
                             np.clip(u0, lower, upper), bounds=(lower, upper), x_scale=1.0,
                             xtol=1e-6, ftol=1e-8)
    return roots(solution.x)


def fit_minimum_state(
    gaf: GafTable,
    *,
    n_states: int | None = None,
    roots: np.ndarray | None = None,
    weighting: str = "element",
    flutter_range: float = DEFAULT_FLUTTER_RANGE,
    high_k_power: float = HIGH_K_POWER,
    static: bool = True,
    match_frequency: float | None = None,
    iterations: int = 60,
    tolerance: float = 1e-6,
) -> RationalFit:
    """Karpel's minimum-state fit by alternating weighted least squares (module docstring).

    ``Q(p) = A0 + A1 p + A2 p^2 + D (p I - R)^-1 E p`` with ``R = diag(-gamma)``: for a
    fixed ``D`` every column of ``Q`` is linear in its ``A0, A1, A2`` entries and its column
    of ``E``; for a fixed ``E`` every row is linear in its entries and its row of ``D``.
    The two steps alternate (each with the constraints, per column or row) until the
    weighted cost changes by less than ``tolerance`` (relative) or ``iterations`` are done.
    ``D`` starts from the leading left singular vectors of the weighted table.

    Parameters
    ----------
    gaf : GafTable
        ``n_k >= 3`` reduced frequencies.
    n_states : int, optional
        Number of aerodynamic states (roots); default ``max(4, n_modes)``, or ``len(roots)``.
    roots : array_like, shape (n_states,), optional
        ``gamma_m > 0`` [-]; default spread over the flutter range (:func:`flutter_range_lags`).
    weighting, flutter_range, high_k_power, static, match_frequency
        As in :func:`fit_roger`.
    iterations : int
        Most alternations (each one ``E`` step and one ``D`` step).
    tolerance : float
        Relative change of the weighted cost that ends the alternation [-].

    Returns
    -------
    RationalFit
        Its aerodynamics: ``Q0 = A0 + D E``, ``A = R``, ``B = E``, ``C = D R``
        (``p (p I - R)^-1 = I + R (p I - R)^-1``).
    """
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    n = gaf.n_modes
    if roots is None:
        count = max(4, n) if n_states is None else validate_count(n_states, "n_states")
        roots = flutter_range_lags(flutter_range, count)
    else:
        roots = np.sort(np.asarray(roots, dtype=float).reshape(-1))
        if np.any(roots <= 0) or len(np.unique(roots)) != len(roots):
            raise ValueError(f"roots: expected distinct numbers > 0 [-]; found "
                             f"{roots.tolist()}")
        if n_states is not None and n_states != len(roots):
            raise ValueError(f"n_states: expected len(roots) = {len(roots)}; found {n_states}")
    validate_count(iterations, "iterations")
    if len(k) < 3:
        raise ValueError(f"gaf.reduced_frequencies: expected at least 3 for a minimum-state "
                         f"fit; found {len(k)}")
    weights = fit_weights(gaf, weighting=weighting, flutter_range=flutter_range,
                          high_k_power=high_k_power)
    constraints = _constraint_rows(gaf, static, match_frequency)
    values = np.asarray(gaf.values)
    p = 1j * k
    polynomial = np.column_stack([np.ones_like(p), p, p**2])  # (n_k, 3)
    lag = p[:, None] / (p[:, None] + roots[None])  # (n_k, n_states)
    n_roots = len(roots)
    # D from the weighted table's leading left singular vectors (cycled past n_modes).
    weighted = (values * weights).transpose(1, 0, 2).reshape(n, -1)
    left = np.linalg.svd(np.hstack([weighted.real, weighted.imag]), full_matrices=False)[0]
    d = left[:, np.arange(n_roots) % n] * (1.0 + 0.1 * (np.arange(n_roots) // n))[None]
    # A mode with no aerodynamics (its row and column of weights zero) keeps D, E zero there.
    inert = (weights.max(axis=(0, 2)) == 0) & (weights.max(axis=(0, 1)) == 0)
    d[inert] = 0.0
    e = np.zeros((n_roots, n))
    a = np.zeros((3, n, n))
    previous = np.inf
    for _ in range(iterations):
        for step in ("E", "D"):
            for index in range(n):
                # The E step solves column `index` of Q (rows i), the D step row `index`.
                if step == "E":
                    coupling, target = d, values[:, :, index]
                    weight = weights[:, :, index]
                else:
                    coupling, target = e.T, values[:, index, :]
                    weight = weights[:, index, :]
                solution = _minimum_state_line(polynomial, lag, roots, coupling, target,
                                               weight, constraints, index, step, n)
                if solution is None:
                    continue
                poly_part, state_part = solution
                if inert[index]:
                    continue
                if step == "E":
                    a[:, :, index], e[:, index] = poly_part, state_part
                else:
                    a[:, index, :], d[index, :] = poly_part, state_part
        fitted = (np.einsum("ls,sij->lij", polynomial, a)
                  + np.einsum("im,lm,mj->lij", d, lag, e))
        cost = float(np.sum(np.abs((fitted - values) * weights) ** 2))
        if abs(previous - cost) <= tolerance * cost:
            break
        previous = cost
    # Balance D and E (the product is what counts) for a well-scaled state space.
    balance = np.sqrt(np.linalg.norm(e, axis=1) / np.maximum(np.linalg.norm(d, axis=0), 1e-300))
    balance = np.where(balance > 0, balance, 1.0)
    d, e = d * balance[None], e / balance[:, None]
    state = np.diag(-roots)
    aerodynamics = RationalAerodynamics(q0=a[0] + d @ e, q1=a[1], q2=a[2], state_matrix=state,
                                        input_matrix=e, output_matrix=d @ state)
    return _report("minimum-state", aerodynamics, gaf, flutter_range=flutter_range,
                   roots=roots, matched_frequency=match_frequency)


def _minimum_state_line(polynomial, lag, roots, coupling, target, weight, constraints, index,
                        step, n):
    """One column (E step) or row (D step) of the minimum-state fit.

    ``target`` and ``weight`` (n_k, n) are the line's table and weights, ``coupling``
    (n, n_states) the fixed factor's rows along it. Unknowns: the line's 3 n polynomial
    entries, then its n_states state entries. Returns ``(poly (3, n), states (n_states,))``,
    or None for a line with no weight (a mode with no aerodynamics).
    """
    alive = weight.max(axis=0) > 0
    if not alive.any():
        return None
    n_k, n_roots = lag.shape
    rows = np.flatnonzero(alive)
    unknowns = 3 * len(rows) + n_roots
    design = np.zeros((n_k, len(rows), unknowns), dtype=complex)
    for position, other in enumerate(rows):
        design[:, position, 3 * position : 3 * position + 3] = polynomial
        design[:, position, 3 * len(rows):] = lag * coupling[other][None]
    w = weight[:, rows]
    stacked = (design * w[..., None]).reshape(n_k * len(rows), unknowns)
    rhs = (target[:, rows] * w).reshape(-1)
    constraint, goal = [], []
    for p, part, value in constraints:
        line = value[:, index] if step == "E" else value[index, :]
        poly_row = np.array([1.0, p, p**2])
        lag_row = p / (p + roots)
        for position, other in enumerate(rows):
            row = np.zeros(unknowns, dtype=complex)
            row[3 * position : 3 * position + 3] = poly_row
            row[3 * len(rows):] = lag_row * coupling[other]
            constraint.append(_real_rows(p, part, row))
            goal.append(line[other])
    x = _constrained_lstsq(np.vstack([stacked.real, stacked.imag]),
                           np.concatenate([rhs.real, rhs.imag]),
                           np.array(constraint).reshape(len(constraint), unknowns),
                           np.array(goal))
    poly_part = np.zeros((3, n))
    poly_part[:, rows] = x[: 3 * len(rows)].reshape(len(rows), 3).T
    return poly_part, x[3 * len(rows):]


def fit_pade(
    gaf: GafTable,
    *,
    denominator_order: int = 2,
    numerator_order: int | None = None,
    iterations: int = 20,
) -> RationalFit:
    """The paper's per-element Pade fit with Sanathanan-Koerner iteration.

    Parameters
    ----------
    gaf : GafTable
    denominator_order : int
        ``n``, 1 to 3.
    numerator_order : int, optional
        ``m``, 0 to ``n + 2``; default ``n + 2`` (a quadratic polynomial part, as the
        apparent-mass terms of ``Q`` need).
    iterations : int
        Sanathanan-Koerner iterations after the first (Levy) solution.
    """
    n = validate_count(denominator_order, "denominator_order")
    if n > MAX_DENOMINATOR_ORDER:
        raise ValueError(
            f"denominator_order: expected an integer in [1, {MAX_DENOMINATOR_ORDER}]; found {n}"
        )
    m = n + 2 if numerator_order is None else validate_count(
        numerator_order, "numerator_order", minimum=0
    )
    if m > n + 2:
        raise ValueError(
            f"numerator_order: expected an integer in [0, denominator_order + 2 = {n + 2}]; "
            f"found {m}"
        )
    k = gaf.reduced_frequencies
    if 2 * len(k) < m + n + 1:
        raise ValueError(
            f"gaf.reduced_frequencies: expected at least {(m + n + 2) // 2} for a Pade fit "
            f"with m = {m}, n = {n}; found {len(k)}"
        )
    # Fit in p / k_scale: powers of p up to 5 stay well conditioned.
    k_scale = float(np.max(k))
    p = 1j * k / k_scale
    norms = np.linalg.norm(gaf.values, axis=0)
    elements = []
    for i in range(gaf.n_modes):
        for j in range(gaf.n_modes):
            if norms[i, j] <= ZERO_ELEMENT * norms.max():
                elements.append((i, j, None))
                continue
            numerator, denominator = _pade_element(p, gaf.values[:, i, j], m, n, iterations)
            elements.append((i, j, (numerator, denominator)))
    return _report("pade", _assemble(elements, gaf.n_modes, k_scale), gaf)


def _pade_element(p, values, m, n, iterations):
    """Real coefficients (ascending powers) of N and D = 1 + b1 p + ..., D Hurwitz."""
    numerator_basis = np.column_stack([p**r for r in range(m + 1)])
    denominator = np.array([1.0])
    for _ in range(iterations + 1):
        # Levy: N(p) - Q (D(p) - 1) = Q, weighted by 1 / |D_previous| (Sanathanan-Koerner).
        weight = 1.0 / np.abs(np.polyval(denominator[::-1], p))
        design = np.column_stack(
            [numerator_basis] + [-values * p**s for s in range(1, n + 1)]
        ) * weight[:, None]
        solution, *_ = np.linalg.lstsq(
            np.vstack([design.real, design.imag]),
            np.concatenate([(values * weight).real, (values * weight).imag]),
            rcond=None,
        )
        updated = _stable_denominator(np.concatenate([[1.0], solution[m + 1 :]]))
        converged = len(updated) == len(denominator) and np.allclose(
            updated, denominator, rtol=1e-10, atol=1e-12
        )
        denominator = updated
        if converged:
            break
    # Numerator refit with the (stable) denominator fixed: N(p) / D(p) = Q.
    design = numerator_basis / np.polyval(denominator[::-1], p)[:, None]
    numerator, *_ = np.linalg.lstsq(
        np.vstack([design.real, design.imag]), np.concatenate([values.real, values.imag]),
        rcond=None,
    )
    return numerator, denominator


def _stable_denominator(coefficients: np.ndarray) -> np.ndarray:
    """``1 + b1 p + ...`` with right-half-plane roots reflected (Re -> -Re), trimmed."""
    coefficients = np.trim_zeros(coefficients, "b")
    if len(coefficients) == 1:
        return coefficients
    roots = np.roots(coefficients[::-1])
    roots = np.where(roots.real > 0, -roots.conj(), roots)
    roots = np.where(roots.real == 0, roots - 1e-9, roots)  # no marginal poles
    monic = np.real(np.poly(roots))[::-1]  # ascending, leading 1 at the top power
    return monic / monic[0]


def _assemble(elements, n_modes: int, k_scale: float) -> RationalAerodynamics:
    """Partial fractions per element and the block state space (paper eqs. 20-21)."""
    polynomial = np.zeros((3, n_modes, n_modes))
    blocks = []  # (i, j, A, B, C) of each element's proper remainder
    for i, j, fit in elements:
        if fit is None:
            continue
        numerator, denominator = fit
        # Descending powers for numpy's polydiv: N = P D + R.
        quotient, remainder = np.polydiv(numerator[::-1], denominator[::-1])
        quotient = quotient[::-1]
        polynomial[: len(quotient), i, j] = quotient
        order = len(denominator) - 1
        if order == 0:
            continue
        remainder = np.concatenate([remainder[::-1], np.zeros(order)])[:order]
        leading = denominator[order]
        # Controllable canonical form of R(p) / D(p) with D monic: companion A, B = e_n.
        companion = np.zeros((order, order))
        companion[:-1, 1:] = np.eye(order - 1)
        companion[-1, :] = -denominator[:order] / leading
        input_column = np.zeros((order, 1))
        input_column[-1, 0] = 1.0
        blocks.append((i, j, companion, input_column, remainder[None, :] / leading))
    # The fit was in p' = p / k_scale: Q1, Q2 scale by 1/k_scale, 1/k_scale^2, and
    # C (p' - A)^-1 B = C (p - k_scale A)^-1 (k_scale B).
    n_states = sum(block[2].shape[0] for block in blocks)
    state_matrix = np.zeros((n_states, n_states))
    input_matrix = np.zeros((n_states, n_modes))
    output_matrix = np.zeros((n_modes, n_states))
    offset = 0
    for i, j, companion, input_column, output_row in blocks:
        size = companion.shape[0]
        state_matrix[offset : offset + size, offset : offset + size] = k_scale * companion
        input_matrix[offset : offset + size, j] = k_scale * input_column[:, 0]
        output_matrix[i, offset : offset + size] = output_row[0]
        offset += size
    return RationalAerodynamics(
        q0=polynomial[0],
        q1=polynomial[1] / k_scale,
        q2=polynomial[2] / k_scale**2,
        state_matrix=state_matrix,
        input_matrix=input_matrix,
        output_matrix=output_matrix,
    )


def _report(method: str, aerodynamics: RationalAerodynamics, gaf: GafTable, *,
            flutter_range: float = DEFAULT_FLUTTER_RANGE, roots: np.ndarray | None = None,
            matched_frequency: float | None = None) -> RationalFit:
    k = np.asarray(gaf.reduced_frequencies, dtype=float)
    fitted = aerodynamics.evaluate(1j * k)
    error = fitted - gaf.values
    norms = np.linalg.norm(gaf.values, axis=0)
    reference = np.where(norms > ZERO_ELEMENT * norms.max(), norms, norms.max())
    inside = _in_range(k, flutter_range)
    scale = _element_scale(np.asarray(gaf.values), k, flutter_range)
    rms = np.sqrt(np.mean(np.abs(gaf.values[inside]) ** 2, axis=0))
    zero = _zero_elements(np.asarray(gaf.values))
    in_range = np.linalg.norm(error[inside], axis=0) / np.sqrt(inside.sum())
    flutter_range_error = np.divide(in_range, scale, out=np.zeros_like(in_range),
                                    where=scale > 0)
    flutter_range_error = np.where(zero, np.linalg.norm(error[inside], axis=0)
                                   / max(norms.max(), 1e-300), flutter_range_error)
    return RationalFit(
        method=method,
        aerodynamics=aerodynamics,
        reduced_frequencies=gaf.reduced_frequencies,
        tabulated=gaf.values,
        fitted=fitted,
        relative_error=np.linalg.norm(error, axis=0) / reference,
        flutter_range=float(flutter_range),
        flutter_range_error=flutter_range_error,
        significant=(~zero) & (rms >= scale * (1 - 1e-12)),
        roots=np.array([]) if roots is None else np.asarray(roots, dtype=float),
        matched_frequency=None if matched_frequency is None else float(matched_frequency),
    )
