"""Lag roots of the rational model estimated from the data (variable projection).

For fixed lag roots ``beta`` the force of the rational model (docs/method.md §5.2-5.3)::

    f / q1 = A0 q + A1 (b/V) q' + A2 (b/V)^2 q'' + sum_j A_{j+2} y_j(beta_j)

is linear in ``Theta = [A0, A1, A2, A3, ...]``: least squares gives ``Theta(beta)`` and the
residual ``r(beta) = Y - Phi(beta) Theta(beta)^T``, the data projected off the regressors.
Variable projection (Golub & Pereyra 1973) minimizes ``|r(beta)|^2`` over the few lag
roots only, here in ``u = ln beta`` (positive roots, relative steps) with the steps of
scipy's Trust Region Reflective method, without scipy's per-call overhead
(:func:`~flutterscope.ident.trust_region.least_squares_in_box`). Each output column is
divided by its target RMS so that forces of different units weigh alike.

The lag columns ``y_j`` are the same exact-hold filters of ``q'`` (and ``q''``) as
:class:`~flutterscope.ident.regressors.RationalRegressor` (same hold, the weights in
closed form, every root's in one product), run in closed form as one cumulative sum over
every root and mode instead of a Python loop per sample; the root-independent columns
are factored once, so a residual costs one small least-squares solve and an estimate on
a few thousand samples tens of milliseconds. The optimizer's
Jacobian is Kaufman's approximation of the projected one (each ``y_j`` differentiated in
its own root by the differentiated recursion, one filter run on the states of the solve
at the same point, and projected, no least-squares solve): on the test and bench cases
half to a third of the residual evaluations of a difference Jacobian (a Jacobian costs
about one residual's work, which the count leaves out). The last solve is kept, so the
optimizer's start, its Jacobians and the optimum's residual and term shares cost no
second solve.

Ordered, distinct roots: the optimizer works on ``x = [ln beta_1, ln(beta_2 / beta_1),
...]`` with every increment bounded below by ``ln(1 + MIN_SEPARATION)``. Roots the data
do not pin (a model with more roots than the flow has lag states) are dropped and the
others fitted again: a root whose lag term carries no force, a root at the edge of the
band, one of two roots that merge. The smaller set is kept unless its residual cost is
significantly above both the fuller optimum's and the start's (:func:`reduction_test`, an
F-test on the costs with the counts of unknowns and the residuals' serial correlation). A
root at the edge is pinned by no data, but its term there is not the ``A0 q`` (low edge)
or ``A1 (b/V) q'`` (high edge) of the limit: at the low edge it is ``q`` less a slow
integral of ``q``, which can fit a slow force drift the motion does not explain (a CFD
flow still relaxing from its start); two merging roots act as a root and its derivative,
a term the data may need. When the test rejects the smaller set against both, the data
need as many terms as the start has but pin no such roots: the estimate keeps the start
(``converged=False``, ``held_at_start``; after an earlier drop, the roots it kept). Two
roots that merge may also be a local minimum the start ran into (the BAH wing's three
roots from the default start): the estimate is fitted once more from the pair split (its
upper root halfway, in ``ln beta``, to the next one up) and that fit kept when it keeps
every root and the smaller set fits significantly worse than it (the same F-test). With
no root left, an optimizer failure or a singular Jacobian the estimate also falls back to
the initial roots with ``converged=False`` and the reason.

Uncertainty (Gauss-Newton). With ``J = dr/du`` (the exact projected Jacobian of Golub &
Pereyra at the optimum, which already contains the refit of ``Theta``) and the weighted
residual covariance ``Sigma`` of the outputs, ``cov(u) = H^-1 J^T (Sigma (x) I) J H^-1``
with ``H = J^T J`` (the sandwich form: the outputs are weighted by their RMS, not by
``Sigma^-1``). Because ``dr/du`` is
orthogonal to the regressors, ``u`` and ``Theta`` at fixed ``u`` are uncorrelated: the
full covariance of ``[u, Theta]`` is this block plus the linear fit's own, coupled only
through ``dTheta/du`` (returned as ``coefficient_gradient``), which is how
:mod:`flutterscope.ident.prediction` carries it into the flutter interval.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg.lapack
import scipy.special
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.regressors import drift_columns
from flutterscope.ident.trust_region import householder, least_squares_in_box, qr_factors
from scipy.special import factorial

logger = logging.getLogger(__name__)

#: Default band of admissible lag roots, reduced frequency [-].
LAG_BAND = (1e-3, 10.0)
#: Smallest relative gap ``beta_{j+1} / beta_j - 1`` between neighbouring roots (a bound).
MIN_SEPARATION = 0.05
#: Roots closer than this relative gap after the fit count as merged.
MERGE_SEPARATION = 0.1
#: A root closer than this (in ``ln beta``) to a bound of the band counts as at the bound.
_AT_BOUND = 1e-3
#: A lag term with less RMS force than this fraction of ``f / q1``'s is not determined.
_SILENT_TERM = 1e-6
#: The optimizer's ``xtol``: it stops after a step that moved ``x = [ln beta_1, ln(beta_2 /
#: beta_1), ...]`` by less than this fraction of ``|x|`` (a few 1e-4 in ``ln beta``: a
#: fraction of ``lag_tolerance``'s 1e-2 and of the roots' standard deviation). The 1e-6
#: before spent 4-12 % more evaluations on digits no estimate used (BENCHMARKS.md, the
#: online service); 3e-4 changed outcomes (a root stopped short of the band's edge, where
#: it is dropped).
_STEP_TOLERANCE = 1e-4
#: Smallest acceptable reciprocal condition of the Jacobian ``H``.
_CONDITION_TOLERANCE = 1e-12
#: Probability that :func:`reduction_test` rejects a smaller root set that fits as well.
REDUCTION_SIGNIFICANCE = 0.01
#: Cap on the residuals' lag-1 autocorrelation in the AR(1) factors of :func:`reduction_test`
#: and the prediction's interval (1 would count no residual as independent; the factor on a
#: standard deviation is then at most ~45).
LARGEST_AUTOCORRELATION = 0.999


@dataclass(frozen=True)
class LagEstimate:
    """Lag roots fitted by variable projection, with what the interval needs.

    Attributes
    ----------
    lags : ndarray, shape (n_lags,)
        ``beta_j`` [-], increasing; the initial roots when not ``converged``.
    initial : ndarray, shape (n_initial,)
        Where the search started [-].
    converged : bool
        The optimizer converged to an interior, well-determined minimum.
    reason : str
        Why not (empty when converged).
    residual_cost : float
        ``|r|^2`` of the RMS-weighted residual at ``lags`` [-].
    initial_cost : float
        The same at ``initial`` [-].
    n_evaluations : int
        Residual evaluations spent by the optimizer (its Jacobians, each about one
        residual's work, and the covariance's exact derivatives are not counted).
    n_rows : int
        Regression rows used.
    residual_autocorrelation : ndarray, shape (n_modes,)
        Lag-1 autocorrelation of each output's residual over the rows used, at ``lags``
        [-]: near 0 for measurement noise, near 1 for a deterministic misfit (e.g. a
        simulator's integration error in noise-free data).
    held_at_start : bool
        Not ``converged`` because the data need as many roots as the start has (fewer fit
        significantly worse) but pin none such: ``lags`` is the start, which a fit with
        fixed roots can use.
    dropped : ndarray, shape (n_dropped,)
        Roots left out because the data did not pin them; ``lags`` then has
        ``n_lags = len(initial) - n_dropped`` roots.
    log_lag_covariance : ndarray, shape (n_lags, n_lags), or None
        Covariance of ``ln beta`` (None when not converged).
    coefficient_gradient : ndarray, shape (n_lags, n_modes, n_parameters), or None
        ``d Theta / d ln beta_j`` of the least-squares fit, in the regressor's layout.
    """

    lags: np.ndarray
    initial: np.ndarray
    converged: bool
    reason: str
    residual_cost: float
    initial_cost: float
    n_evaluations: int
    n_rows: int
    residual_autocorrelation: np.ndarray
    held_at_start: bool = False
    dropped: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    log_lag_covariance: np.ndarray | None = None
    coefficient_gradient: np.ndarray | None = None


#: ``n! / (n + k + 1)!`` for the powers ``k < 30`` (rows) and ``n < 5`` (columns).
_SERIES_POWERS = np.arange(30)
_SERIES_RATIOS = factorial(np.arange(5)) / factorial(np.arange(5) + _SERIES_POWERS[:, None] + 1)
#: The powers ``k <= 30`` of the hold's series and of its slope (one power more).
_SERIES_STEPS = np.arange(_SERIES_POWERS.size + 1)
#: Below this ``x = rate dt`` the hold's moments are summed as their series (30 powers: a
#: relative error ~1e-15 there), from it on by the recursion (which cancels below).
_SERIES_LIMIT = 2.0


def _moments(rate_steps: np.ndarray, n_moments: int) -> np.ndarray:
    """``I_n = int_0^1 exp(-x (1 - tau)) tau^n d tau`` for ``n < n_moments <= 5`` at every
    ``x = rate dt`` of ``rate_steps`` (n_rates,), shape (n_rates, n_moments).

    The series ``I_n = sum_k (-x)^k n! / (n + k + 1)!`` below ``x = _SERIES_LIMIT`` (the
    recursion cancels there), the recursion ``I_n = (1 - n I_(n-1)) / x`` from
    ``I_0 = (1 - e^-x) / x`` above. Relative error ~1e-15 either way.
    """
    x = np.asarray(rate_steps, dtype=float)
    small = x < _SERIES_LIMIT
    moments = np.empty((x.size, n_moments))
    moments[small] = np.power.outer(-x[small], _SERIES_POWERS) @ _SERIES_RATIOS[:, :n_moments]
    large = x[~small]
    recursion = np.empty((large.size, n_moments))
    recursion[:, 0] = -np.expm1(-large) / large
    for order in range(1, n_moments):
        recursion[:, order] = (1.0 - order * recursion[:, order - 1]) / large
    moments[~small] = recursion
    return moments


def _moment_map(dt: float, *, cubic: bool) -> np.ndarray:
    """The hold's tap weights and their slopes from the moments ``I_0 .. I_4``, shape
    (5, 2 n_taps): ``[I_n] @ map = [w, w' / (-x)]`` (:func:`_hold_steps`).

    Taps ``q'_(k-1), q'_k`` and, ``cubic``, ``q''_(k-1), q''_k``: with ``g_n = dt I_n``,
    ``w = (g0 - g1, g1)`` for the first-order hold, ``(g0 - 3 g2 + 2 g3, 3 g2 - 2 g3,
    dt (g1 - 2 g2 + g3), dt (g3 - g2))`` for the cubic one (Hermite basis in ``t / dt``).
    ``d g_n / d ln rate = x dt dI_n/dx = -x dt (I_n - I_(n+1))``.
    """
    if cubic:
        weights = dt * np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, dt, 0.0],
                                 [-3.0, 3.0, -2 * dt, -dt], [2.0, -2.0, dt, dt]])
    else:
        weights = dt * np.array([[1.0, 0.0], [-1.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    zeros = np.zeros((1, weights.shape[1]))
    values = np.vstack([weights, zeros])
    return np.hstack([values, values - np.vstack([zeros, weights])])


def _series_map(moment_map: np.ndarray) -> np.ndarray:
    """The series of :func:`_moments` mapped by ``moment_map`` (5, 2 n_taps) of
    :func:`_moment_map`, shape (31, 2 n_taps): ``[(-x)^k, k = 0 .. 30] @ map = [w, w']``
    below ``x = _SERIES_LIMIT`` (:func:`_hold_steps`), ``w' = -x (w' / (-x))`` as the next
    power (one product, no product by ``-x``)."""
    n_taps = moment_map.shape[1] // 2
    mapped = _SERIES_RATIOS @ moment_map  # (30, 2 n_taps)
    series_map = np.zeros((mapped.shape[0] + 1, 2 * n_taps))
    series_map[:-1, :n_taps] = mapped[:, :n_taps]
    series_map[1:, n_taps:] = mapped[:, n_taps:]
    return series_map


def _hold_steps(x: np.ndarray, largest: float, moment_map: np.ndarray,
                series_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tap weights ``w`` (n_rates, n_taps) of the exact hold at every ``x = rate dt`` of
    ``x`` (n_rates,), the largest ``largest``, and their slopes ``d w / d ln rate`` (n_rates,
    n_taps), from the maps of :func:`_moment_map` and :func:`_series_map` for ``dt``: the
    series when every ``x`` is below ``_SERIES_LIMIT`` (the usual case: one product), else
    :func:`_moments`."""
    n_taps = moment_map.shape[1] // 2
    if largest < _SERIES_LIMIT:
        combined = np.power.outer(-x, _SERIES_STEPS).dot(series_map)
    else:
        combined = _moments(x, 5).dot(moment_map)
        combined[:, n_taps:] *= -x[:, None]
    return combined[:, :n_taps], combined[:, n_taps:]


#: Largest exponent ``x k`` of the powers ``e^(x k)`` that scale a block of
#: :meth:`_LagFilter._run` (``e^400 ~ 1e174``: room for any force or motion below it).
_BLOCK_EXPONENT = 400.0


class _Hold(NamedTuple):
    """The exact hold at a set of roots (:meth:`_LagFilter.hold`): what the states and their
    slopes at those roots share, the powers of the decays computed once for both."""

    weights: np.ndarray  # (n_lags, n_taps): w of the taps
    weight_slopes: np.ndarray  # (n_lags, n_taps): d w / d ln rate
    decay_slopes: np.ndarray  # (n_lags, 1, 1): d e^-x / d ln rate = -x e^-x
    decays: np.ndarray  # (n_lags, 1, length + 1): e^(-x i), i = 0 .. length (a block)
    growths: np.ndarray  # (n_lags, 1, length): 1 / e^(-x i), i < length


class _LagFilter:
    """The lag states of one set of samples, for any roots (the hold's taps built once).

    ``y_k = d y_(k-1) + w . taps_k`` with ``y_0 = 0``, the recursion of
    :class:`~flutterscope.ident.regressors.RationalRegressor` (``taps_k`` the held signal at
    ``k - 1`` and ``k``), in closed form for every root and mode at once (:meth:`_run`).
    """

    def __init__(self, samples: Samples, time_scale: float, *, use_acceleration: bool):
        held = [samples.qdot, samples.qddot] if use_acceleration else [samples.qdot]
        # (n_taps, n_modes (n_samples - 1)): q'_(k-1), q'_k [, q''_(k-1), q''_k] of step k.
        self.taps = np.stack([tap for signal in held for tap in (signal[:-1].T, signal[1:].T)]
                             ).reshape(2 * len(held), -1)
        self.shape = (samples.n_modes, samples.n_samples - 1)
        self.dt, self.time_scale = samples.dt, time_scale
        self.moment_map = _moment_map(samples.dt, cubic=use_acceleration)
        self.series_map = _series_map(self.moment_map)
        self._steps = np.arange(float(samples.n_samples))  # 0, 1, ..: the powers of a decay

    def hold(self, lags: np.ndarray) -> _Hold:
        """The hold at the roots ``lags`` (n_lags,) [-]: :func:`_hold_steps`'s weights."""
        x = lags / self.time_scale * self.dt
        largest = max(x.tolist(), default=0.0)
        weights, weight_slopes = _hold_steps(x, largest, self.moment_map, self.series_map)
        # Blocks of steps keep e^(x i) below e^_BLOCK_EXPONENT (:meth:`_run`).
        length = min(self.shape[1], int(_BLOCK_EXPONENT / largest) + 1) if x.size else 0
        decays = _decays(x, self._steps[:length + 1])[:, None, :]
        return _Hold(weights, weight_slopes,
                     -x[:, None, None] * decays[..., 1:2], decays, 1.0 / decays[..., :-1])

    def states(self, hold: _Hold) -> np.ndarray:
        """``y_j`` at every sample, shape (n_lags, n_modes, n_samples), for :meth:`hold`."""
        return self._run(hold, hold.weights.dot(self.taps))

    def slopes(self, hold: _Hold, states: np.ndarray) -> np.ndarray:
        """``d y_j / d ln beta_j`` (the shape of :meth:`states`) from the states of ``hold``:
        the recursion differentiated, ``z_k = d z_(k-1) + d' y_(k-1) + w' . taps_k``, one
        filter run where central differences need two."""
        drive = hold.weight_slopes.dot(self.taps).reshape(states.shape[0], *self.shape)
        drive += hold.decay_slopes * states[:, :, :-1]
        return self._run(hold, drive)

    def _run(self, hold: _Hold, drive: np.ndarray) -> np.ndarray:
        """``y_k = e^(-x_j) y_(k-1) + u_k`` from ``y_0 = 0`` for every root ``j`` of
        ``hold``; ``u`` the ``drive`` of the steps ``k >= 1``, shape (n_lags, n_modes
        (n_samples - 1)) or (n_lags, n_modes, n_samples - 1), its values overwritten.

        In closed form, ``y_k = e^(-x (k - 1)) sum_(i <= k) e^(x (i - 1)) u_i``: one
        cumulative sum over every root and mode, where a recursion runs a filter per root.
        Its round-off is the recursion's (a partial sum's is ``eps`` of the state it
        scales to); ``e^(x k)`` stays below ``e^_BLOCK_EXPONENT`` by blocks of steps, each
        summed from rest, with the state at a block's end carried into the next.
        """
        n_modes, n_steps = self.shape
        n_lags = hold.decays.shape[0]
        states = np.empty((n_lags, n_modes, n_steps + 1))
        states[:, :, 0] = 0.0
        if not (n_steps and n_lags):
            states[:] = 0.0
            return states
        down, up = hold.decays, hold.growths
        length = up.shape[-1]
        drive = drive.reshape(n_lags, n_modes, n_steps)
        if length == n_steps:  # the usual case: one block
            np.multiply(drive, up, out=drive)
            summed = drive.cumsum(axis=-1, out=states[:, :, 1:])
            summed *= down[..., :-1]
            return states
        n_blocks = -(-n_steps // length)
        padded = np.zeros((n_lags, n_modes, n_blocks * length))
        padded[..., :n_steps] = drive
        blocks = np.cumsum(padded.reshape(n_lags, n_modes, n_blocks, length) * up[:, :, None],
                           axis=-1)
        blocks *= down[:, :, None, :-1]
        for block in range(1, n_blocks):  # y at step i of a block gains e^(-x i) y at its start
            blocks[:, :, block] += down[..., 1:] * blocks[:, :, block - 1, -1:]
        states[:, :, 1:] = blocks.reshape(n_lags, n_modes, -1)[..., :n_steps]
        return states


def _decays(rate_steps: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``e^(-x k)`` at every ``x`` of ``rate_steps`` (n_rates,) and ``k = 0, 1, ..`` of
    ``steps`` (n_steps,), shape (n_rates, n_steps). Beyond a few hundred steps as
    ``e^(-x s a) e^(-x b)`` with ``k = s a + b``, ``s ~ sqrt(n_steps)``: ``2 sqrt(n_steps)``
    exponentials per rate instead of ``n_steps`` (each product within ``1.5 eps``)."""
    count = steps.size
    if count <= _DIRECT_DECAYS:
        return np.exp(np.multiply.outer(-rate_steps, steps))
    stride = int(np.sqrt(count)) + 1
    coarse = np.exp(np.multiply.outer(-stride * rate_steps, steps[:(count - 1) // stride + 1]))
    fine = np.exp(np.multiply.outer(-rate_steps, steps[:stride]))
    return (coarse[:, :, None] * fine[:, None, :]).reshape(rate_steps.size, -1)[:, :count]


#: Up to this many powers :func:`_decays` takes each one's exponential (fewer calls).
_DIRECT_DECAYS = 256


def lag_states(samples: Samples, lags: np.ndarray, time_scale: float, *,
               use_acceleration: bool) -> np.ndarray:
    """The lag states ``y_j`` at every sample, from rest at the first one.

    The recursion of :class:`~flutterscope.ident.regressors.RationalRegressor`,
    ``y_{k+1} = d y_k + w0 q'_k + w1 q'_{k+1} [+ v0 q''_k + v1 q''_{k+1}]``, ``y_0 = 0``,
    in closed form for every root at once (:meth:`_LagFilter._run`).

    Parameters
    ----------
    samples : Samples
        ``qdot`` (and ``qddot`` with ``use_acceleration``), shape (n_samples, n_modes).
    lags : ndarray, shape (n_lags,)
        ``beta_j > 0`` [-].
    time_scale : float
        ``b / V`` [s].
    use_acceleration : bool
        Cubic (Hermite) hold of ``q'`` with slopes ``q''``; else first-order hold.

    Returns
    -------
    ndarray, shape (n_samples, n_lags, n_modes)
    """
    lag_filter = _LagFilter(samples, time_scale, use_acceleration=use_acceleration)
    return lag_filter.states(lag_filter.hold(np.asarray(lags, dtype=float))).transpose(2, 0, 1)


def rational_design(samples: Samples, lags: np.ndarray, condition: RunCondition, *,
                    use_acceleration: bool,
                    drift_terms: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Every row of the rational regression: ``RationalRegressor``'s rows, vectorized
    (``drift_terms`` as its option: the drift columns last, time zero at the first sample).

    Returns
    -------
    regressors : ndarray, shape (n_samples, n_parameters)
        ``[q, (b/V) q', (b/V)^2 q'', y_1 .. y_n, drift]`` per row (blocks of n_modes, then
        ``drift_terms`` columns).
    targets : ndarray, shape (n_samples, n_modes)
        ``f / q1``.
    """
    time_scale = condition.time_scale
    fixed, n_leading = _fixed_columns(samples, time_scale, use_acceleration=use_acceleration,
                                      drift_terms=drift_terms)
    states = lag_states(samples, lags, time_scale, use_acceleration=use_acceleration)
    regressors = np.hstack([fixed[:n_leading].T, states.reshape(samples.n_samples, -1),
                            fixed[n_leading:].T])
    return regressors, samples.force / condition.dynamic_pressure


def _fixed_columns(samples: Samples, time_scale: float, *, use_acceleration: bool,
                   drift_terms: int,
                   rows: slice | np.ndarray = slice(None)) -> tuple[np.ndarray, int]:
    """The regressor's root-independent columns at ``rows`` (default all), transposed
    (n_fixed, n_rows): ``q, (b/V) q' [, (b/V)^2 q'']`` (blocks of n_modes), then the
    ``drift_terms`` drift columns; and the count of the motion columns, which precede the
    lag columns in the regressor's layout (the drift follows them)."""
    motion = [samples.q, time_scale * samples.qdot]
    if use_acceleration:
        motion.append(time_scale**2 * samples.qddot)
    drift = drift_columns(samples.n_samples, samples.dt, time_scale, drift_terms)
    fixed = np.concatenate([part[rows].T for part in [*motion, drift]])
    return fixed, samples.n_modes * len(motion)


#: A QR triangle with a diagonal ratio below this is solved in the least-squares sense.
_TRIANGLE_RATIO = 1e-10


def _triangular_solve(triangle: np.ndarray, right: np.ndarray, *, lower: bool = False,
                      regular: bool | None = None) -> np.ndarray:
    """``triangle^-1 right`` for a QR factor (n, n) (``lower``: its transpose) and ``right``
    (n, k); the minimum-norm least-squares solution when the factor is (nearly) singular, as
    of merging roots, or not square (fewer rows than regressors: a decimating prefilter's
    first rows). ``regular``: :func:`_regular` of ``triangle``, when known."""
    if regular is None:
        regular = _regular(triangle)
    if regular:
        # back substitution by LAPACK itself: less overhead than lstsq's SVD or numpy's LU
        solution, info = scipy.linalg.lapack.dtrtrs(triangle, right, lower=int(lower))
        if not info:
            return solution
    return np.linalg.lstsq(triangle, right, rcond=None)[0]


def _regular(triangle: np.ndarray) -> bool:
    """A square QR factor (n, n), n > 0, whose diagonal ratio is above ``_TRIANGLE_RATIO``:
    :func:`_triangular_solve` solves it by back substitution."""
    if triangle.shape[0] != triangle.shape[1] or not triangle.size:
        return False
    diagonal = list(map(abs, triangle.diagonal().tolist()))  # a few: Python floats
    return math.isfinite(sum(diagonal)) and min(diagonal) > _TRIANGLE_RATIO * max(diagonal)


def _economic_qr(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.qr(matrix)`` of a tall ``matrix`` (m, k): the same LAPACK calls (dgeqrf,
    dorgqr) without numpy's wrappers, which cost more than the factorization at the sizes
    of a residual evaluation. A Fortran-ordered ``matrix`` (the transpose of a C array) is
    factored in place, its basis overwriting it."""
    n_rows, n_columns = matrix.shape
    if n_rows < n_columns or not n_columns:
        return np.linalg.qr(matrix)
    factored, tau, triangle = householder(matrix, n_columns)
    basis, _, info = scipy.linalg.lapack.dorgqr(factored, tau, overwrite_a=1)
    if info:
        raise np.linalg.LinAlgError(f"dorgqr: expected info 0; found {info}")
    return basis, triangle


class _Solve(NamedTuple):
    """One variable-projection solve: what the Jacobian and the term shares reuse."""

    lags: list[float]  # (n_lags,) [-]: the roots it was at
    hold: _Hold  # _LagFilter.hold(lags)
    states: np.ndarray  # (n_lags, n_modes, n_samples), every sample
    lag_basis: np.ndarray  # (n_rows, n_lags n_modes), of the projected weighted lag columns
    lag_triangle: np.ndarray  # (n_lags n_modes, n_lags n_modes), its QR triangle
    lag_solution: np.ndarray  # (n_lags n_modes, n_outputs), scaled outputs
    residual: np.ndarray  # (n_rows, n_outputs), weighted, scaled; its transpose C-ordered


def _as_slice(rows: np.ndarray) -> slice | np.ndarray:
    """``rows`` (n_rows,) as the slice they are when evenly spaced and increasing (all of
    them, or every D-th: a view where an index array copies), else ``rows`` itself."""
    steps = np.diff(rows)
    if rows.size and (steps.size == 0 or (steps[0] > 0 and np.all(steps == steps[0]))):
        step = int(steps[0]) if steps.size else 1
        return slice(int(rows[0]), int(rows[-1]) + 1, step)
    return rows


class _Projection:
    """The variable-projection residual on a fixed set of rows (counts evaluations).

    The columns ``q, (b/V) q', (b/V)^2 q''`` and the drift do not depend on the roots: they are
    factored once (``F = Q R``), and each trial projects the lag columns ``L`` and the
    targets off them, so a trial solves only the small ``(I - Q Q^T) L`` problem. One
    projection serves every root set on its rows (also the refit after a drop). The last
    solve is kept: the optimizer asks for the Jacobian at the point it has just
    evaluated, and the estimate for the residual and term shares at its optimum.

    Row-long arrays are held transposed, a row of samples per column (the lag states'
    own layout, LAPACK's Fortran order): no evaluation copies one to another layout. The
    optimizer's residual vector is ordered output by output (a permutation of the rows
    changes neither its cost nor the QR factors of its Jacobian).
    """

    def __init__(self, samples, condition, rows, weights, use_acceleration, drift_terms=0):
        self.samples, self.condition, self.rows = samples, condition, rows
        self._row_index = _as_slice(rows)
        # None: every row weighs 1 (no forgetting), and the products by 1 are left out.
        self._row_weights = None if np.all(weights == 1.0) else weights
        self.use_acceleration = use_acceleration
        self.drift_terms = drift_terms
        targets = samples.force[rows] / condition.dynamic_pressure
        self.target_rms = np.sqrt(np.mean(targets**2))
        scale = np.sqrt(np.mean(targets**2, axis=0))
        self.output_scale = np.where(scale > 0, scale, 1.0)
        self.targets = weights[:, None] * targets / self.output_scale
        # (n_fixed, n_rows): the weighted root-independent columns of the rows, transposed
        # (their QR in place, in LAPACK's layout); the lag columns' place is left out, and
        # the fixed columns' solution rows that precede the lag blocks in Theta's layout
        # are the first _n_leading.
        fixed, self._n_leading = _fixed_columns(
            samples, condition.time_scale, use_acceleration=use_acceleration,
            drift_terms=drift_terms, rows=self._row_index)
        self.basis, self.triangle = _economic_qr(self._weighted(fixed).T)
        # (n_outputs, n_rows): the targets off the fixed columns, transposed.
        self._projected_targets = np.ascontiguousarray(
            (self.targets - self.basis @ (self.basis.T @ self.targets)).T)
        self.lag_filter = _LagFilter(samples, condition.time_scale,
                                     use_acceleration=use_acceleration)
        self.n_evaluations = 0
        self._last: _Solve | None = None

    def solved(self, lags: np.ndarray) -> _Solve:
        """The solve at ``lags`` (n_lags,) [-]: the last one when it was at ``lags``."""
        key = lags.tolist()
        if self._last is not None and self._last.lags == key:
            return self._last
        self.n_evaluations += 1
        hold = self.lag_filter.hold(lags)
        states = self.lag_filter.states(hold)
        columns = self._weighted(self._lag_rows(states))  # (n_lags n_modes, n_rows)
        projected = columns - columns.dot(self.basis).dot(self.basis.T)
        lag_basis, lag_triangle = _economic_qr(projected.T)  # in place
        targets = self._projected_targets
        rotated = targets.dot(lag_basis)  # (Q_L^T t)^T, (n_outputs, n_lags n_modes)
        regular = _regular(lag_triangle)
        lag_solution = _triangular_solve(lag_triangle, rotated.T, regular=regular)
        if regular:  # R R^-1 Q_L^T t = Q_L^T t: no product by R
            residual = targets - rotated.dot(lag_basis.T)
        else:  # only the part of Q_L^T t in R's range is fitted
            residual = targets - (lag_triangle @ lag_solution).T @ lag_basis.T
        self._last = _Solve(key, hold, states, lag_basis, lag_triangle, lag_solution,
                            residual.T)
        return self._last

    def _lag_rows(self, states: np.ndarray) -> np.ndarray:
        """The unweighted lag columns of the rows, transposed (n_lags n_modes, n_rows), from
        ``states`` (n_lags, n_modes, n_samples): a view of them when the rows are a slice."""
        n_lags, n_modes, _ = states.shape
        return states[:, :, self._row_index].reshape(n_lags * n_modes, self.rows.size)

    def _weighted(self, transposed: np.ndarray) -> np.ndarray:
        """``transposed`` (..., n_rows) times the rows' forgetting weights."""
        return transposed if self._row_weights is None else transposed * self._row_weights

    def solve(self, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Theta`` (n_modes, n_parameters) and the weighted residual (n_rows, n_modes)."""
        solved = self.solved(lags)
        lag_columns = self._weighted(self._lag_rows(solved.states)).T
        fixed_solution = _triangular_solve(
            self.triangle, self.basis.T @ (self.targets - lag_columns @ solved.lag_solution))
        leading = self._n_leading  # [q, q', q''; lags; drift], the regressor's layout
        solution = np.vstack([fixed_solution[:leading], solved.lag_solution,
                              fixed_solution[leading:]])
        return (solution * self.output_scale).T, solved.residual

    def residual(self, log_lags: np.ndarray) -> np.ndarray:
        """The weighted residual at ``u = ln beta`` (n_outputs n_rows,), output by output."""
        return self.solved(np.exp(log_lags)).residual.T.ravel()

    def jacobian_with_residual(self, log_lags: np.ndarray) -> np.ndarray:
        """Kaufman's approximation of ``dr/du`` (n_outputs n_rows, n_lags), ``u = ln beta``,
        with the residual ``r`` as a last column: ``[dr/du, r]``, Fortran-ordered for
        :func:`~flutterscope.ident.trust_region.qr_factors` to factor in place.

        ``dr/du_j ~ -(I - P) (dL_j/du_j) Theta_j`` with ``P`` the projection onto every
        regressor column (Kaufman 1975: the term with the residual dropped, exact at a
        zero residual; the gradient ``J^T r`` is exact anyway, the dropped term being
        orthogonal to ``r``). Each ``y_j`` depends on its own root only: its derivative is
        one filter run on the states of the solve at ``u`` (:meth:`_LagFilter.slopes`),
        projected, with no least-squares solve. ``P = Q_F Q_F^T + Q_L Q_L^T`` (the two
        bases are orthogonal), applied to every root's block at once.
        """
        solved = self.solved(np.exp(log_lags))
        _, moved = self._moved(solved)  # (n_lags, n_outputs, n_rows)
        n_lags, n_outputs, n_rows = moved.shape
        augmented = np.empty((n_lags + 1, n_outputs, n_rows))
        flat, columns = moved.reshape(-1, n_rows), augmented[:n_lags].reshape(-1, n_rows)
        np.dot(flat.dot(self.basis), self.basis.T, out=columns)
        columns += flat.dot(solved.lag_basis).dot(solved.lag_basis.T)
        columns -= flat
        augmented[n_lags] = solved.residual.T
        return augmented.reshape(n_lags + 1, -1).T

    def _moved(self, solved: _Solve) -> tuple[np.ndarray, np.ndarray]:
        """The weighted lag columns differentiated in their own roots, ``dL_j/du_j``
        transposed (n_lags, n_modes, n_rows), and ``((dL_j/du_j) Theta_j)^T`` (n_lags,
        n_outputs, n_rows), at the solve ``solved``."""
        slopes = self.lag_filter.slopes(solved.hold, solved.states)[:, :, self._row_index]
        slopes = self._weighted(slopes)
        n_lags, n_modes, _ = slopes.shape
        blocks = solved.lag_solution.reshape(n_lags, n_modes, -1)
        return slopes, np.matmul(blocks.transpose(0, 2, 1), slopes)

    def derivatives(self, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact ``dr/du`` (n_rows, n_outputs, n_lags) and ``d Theta / du`` (n_lags,
        n_modes, n_parameters) at ``lags`` (n_lags,) [-], ``u = ln beta``.

        Golub & Pereyra's derivative of the projection: with ``A = [F, L] = Q R`` (``F``
        the fixed columns, ``Q = [Q_F, Q_L]``), ``dA_j = dL_j/du_j`` in root ``j``'s
        block and ``z_j = dA_j^T r``, ``dr/du_j = -(I - Q Q^T) dA_j Theta - Q_L R_L^-T z_j``
        (Kaufman's term and the one with the residual) and ``dTheta/du_j = R^-1 (-Q^T dA_j
        Theta + R^-T z_j)``: one filter run per root on the solve's states and small
        triangular solves, where central differences need two solves per root; every
        root's right-hand sides solved together.
        """
        solved = self.solved(lags)
        n_lags, n_modes = lags.size, self.samples.n_modes
        slopes, moved = self._moved(solved)
        n_outputs, n_rows = moved.shape[1:]
        lag_columns = self._weighted(self._lag_rows(solved.states)).T
        coupling = self.basis.T.dot(lag_columns)  # R's block between the fixed and lag columns
        # Every root's right-hand sides side by side, root j's n_outputs columns j-th.
        pulled = np.zeros((n_lags * n_modes, n_lags * n_outputs))  # z_j in root j's block only
        pulls = slopes.reshape(n_lags * n_modes, n_rows).dot(solved.residual)
        for j in range(n_lags):
            block = slice(j * n_modes, (j + 1) * n_modes)
            pulled[block, j * n_outputs:(j + 1) * n_outputs] = pulls[block]
        pulled = _triangular_solve(solved.lag_triangle.T, pulled, lower=True)
        root_moved = moved.reshape(n_lags * n_outputs, n_rows).T  # (n_rows, n_lags n_outputs)
        fixed_part, lag_part = self.basis.T.dot(root_moved), solved.lag_basis.T.dot(root_moved)
        kaufman = root_moved - self.basis.dot(fixed_part) - solved.lag_basis.dot(lag_part)
        jacobian = -kaufman - solved.lag_basis.dot(pulled)
        lag_change = _triangular_solve(solved.lag_triangle, pulled - lag_part)
        fixed_change = _triangular_solve(self.triangle, -fixed_part - coupling.dot(lag_change))
        leading = self._n_leading  # [q, q', q''; lags; drift], the regressor's layout
        change = np.vstack([fixed_change[:leading], lag_change, fixed_change[leading:]])
        gradient = change.reshape(-1, n_lags, n_outputs) * self.output_scale
        jacobian = jacobian.reshape(n_rows, n_lags, n_outputs).transpose(0, 2, 1)
        return np.ascontiguousarray(jacobian), np.ascontiguousarray(gradient.transpose(1, 2, 0))

    def lag_term_shares(self, lags: np.ndarray) -> np.ndarray:
        """RMS of each lag term ``A_{j+2} y_j`` over the RMS of ``f / q1``, shape (n_lags,).

        Over the rows, unweighted (the forgetting weights only order the fit), from the
        solve at ``lags``: its lag rows and coefficients.
        """
        solved = self.solved(lags)
        if not self.target_rms > 0:
            return np.zeros(len(lags))
        coefficients = solved.lag_solution * self.output_scale  # (n_lags n_modes, n_outputs)
        n_modes = self.samples.n_modes
        blocks = [slice(j * n_modes, (j + 1) * n_modes) for j in range(len(lags))]
        lag_rows = self._lag_rows(solved.states).T
        terms = [np.sqrt(np.mean((lag_rows[:, block] @ coefficients[block]) ** 2))
                 for block in blocks]
        return np.array(terms) / self.target_rms


def _superfluous_roots(shares, log_lags, increments, band) -> tuple[np.ndarray, str]:
    """Roots the data do not pin, and why.

    A root whose term carries no force; a root at the edge of the band (its term mimics
    ``A0 q`` at the low edge, ``A1 (b/V) q'`` at the high one); of two roots that merge
    (within ``MERGE_SEPARATION``: their terms act as one root and its derivative, with
    large cancelling coefficients), the one with the smaller term.
    """
    low, high = band
    reasons = {}
    for j in np.flatnonzero(shares < _SILENT_TERM):
        reasons[j] = f"term below {_SILENT_TERM:g} of the force"
    for j in np.flatnonzero((log_lags < low + _AT_BOUND) | (log_lags > high - _AT_BOUND)):
        reasons[j] = "at the band's edge"
    for j in np.flatnonzero(increments < np.log1p(MERGE_SEPARATION)):
        pair = np.array([j, j + 1])
        reasons.setdefault(int(pair[np.argmin(shares[pair])]), "merges with a neighbour")
    found = np.array(sorted(reasons), dtype=int)
    return found, "; ".join(f"{np.exp(log_lags[j]):.4g} {reasons[j]}" for j in found)


def n_coefficients(n_modes: int, n_lags: int, *, use_acceleration: bool,
                   drift_terms: int = 0) -> int:
    """Unknowns of the rational fit: every output's coefficients and the roots [-]."""
    return n_modes * (n_modes * (2 + int(use_acceleration) + n_lags) + drift_terms) + n_lags


@dataclass(frozen=True)
class ReductionTest:
    """Whether a smaller root set fits significantly worse than a fuller one (F-test).

    Attributes
    ----------
    statistic : float
        ``F = (C_small - C_full) / (P_full - P_small) / (C_full / (N - P_full))`` times
        ``(1 - rho) / (1 + rho)`` [-]: ``C`` residual costs, ``P`` unknowns (roots and
        coefficients), ``N`` residuals, ``rho`` the fuller fit's largest lag-1 residual
        autocorrelation.
    critical : float
        The ``1 - REDUCTION_SIGNIFICANCE`` point of ``F(P_full - P_small, N - P_full)`` [-].
    rejected : bool
        ``statistic > critical``: the smaller set leaves out terms the data need.
    """

    statistic: float
    critical: float
    rejected: bool


def reduction_test(full_cost: float, small_cost: float, n_residuals: int, full_unknowns: int,
                   small_unknowns: int, autocorrelation: np.ndarray) -> ReductionTest:
    """F-test of a smaller root set against a fuller one fitted on the same rows.

    White residuals make ``F`` Fisher-distributed when the smaller model is true. A
    serially correlated residual (a deterministic misfit, as a CFD force's) lowers the
    count of independent residuals by about ``(1 - rho) / (1 + rho)`` (an AR(1) residual's
    variance ratio, as in the prediction's interval), and a cost difference by as much
    less is evidence; ``rho`` is capped at 0.999 and counted only when positive.

    Parameters
    ----------
    full_cost, small_cost : float
        Residual costs ``|r|^2`` of the fuller and the smaller fit [-].
    n_residuals : int
        Residuals of either fit (rows times outputs).
    full_unknowns, small_unknowns : int
        Their roots and coefficients (:func:`n_coefficients`).
    autocorrelation : ndarray, shape (n_outputs,)
        Lag-1 autocorrelation of the fuller fit's residual per output [-].
    """
    extra, remaining = full_unknowns - small_unknowns, n_residuals - full_unknowns
    rho = float(np.clip(np.max(autocorrelation), 0.0, LARGEST_AUTOCORRELATION))
    independent = (1.0 - rho) / (1.0 + rho)
    spread = max(full_cost, np.finfo(float).tiny) / remaining
    statistic = (small_cost - full_cost) / extra / spread * independent
    critical = float(scipy.special.fdtri(extra, remaining, 1.0 - REDUCTION_SIGNIFICANCE))
    return ReductionTest(float(statistic), critical, bool(statistic > critical))


def _split_start(lags: np.ndarray, bounds: tuple[float, float]) -> np.ndarray | None:
    """``lags`` (n_lags,) with their lowest merging pair split, or None (no such pair, or no
    room for a split at least ``MIN_SEPARATION`` apart inside ``bounds``).

    The pair's upper root moves to the geometric middle between the pair and the next root
    up (to the band's upper edge when there is none), where a root pressed down onto its
    neighbour was headed from.
    """
    merging = np.flatnonzero(lags[1:] / lags[:-1] - 1 < MERGE_SEPARATION)
    if merging.size == 0:
        return None
    upper = merging[0] + 1
    above = lags[upper + 1] if upper + 1 < lags.size else bounds[1]
    start = lags.copy()
    start[upper] = np.sqrt(lags[upper] * above)
    gaps = start[1:] / start[:-1] - 1
    if np.any(gaps < MIN_SEPARATION) or not (bounds[0] < start[0] and start[-1] < bounds[1]):
        return None
    return start


def _autocorrelation(residual: np.ndarray) -> np.ndarray:
    """Lag-1 autocorrelation of each column of ``residual`` (n_rows, n_outputs) [-]."""
    energy = np.sum(residual**2, axis=0)
    lagged = np.sum(residual[1:] * residual[:-1], axis=0)
    return np.divide(lagged, energy, out=np.zeros_like(energy), where=energy > 0)


def _text(lags: np.ndarray) -> str:
    """``lags`` as ``(0.05, 0.2, 0.6)``: four digits each."""
    return "(" + ", ".join(f"{beta:.4g}" for beta in lags) + ")"


def _to_lags(x: np.ndarray) -> np.ndarray:
    return np.exp(np.cumsum(x))


def _to_x(lags: np.ndarray) -> np.ndarray:
    logs = np.log(lags)
    return np.concatenate([logs[:1], np.diff(logs)])


def _check(samples, condition, initial, bounds, rows) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(samples, Samples):
        raise TypeError(f"samples: expected Samples; found {type(samples).__name__}")
    if not isinstance(condition, RunCondition):
        raise TypeError(f"condition: expected a RunCondition; found {type(condition).__name__}")
    condition.check_samples(samples)
    initial = np.sort(np.asarray(initial, dtype=float).reshape(-1))
    low, high = (float(v) for v in bounds)
    if not 0 < low < high:
        raise ValueError(f"bounds: expected reduced frequencies 0 < low < high; found {bounds!r}")
    if initial.size == 0 or np.any(initial <= low) or np.any(initial >= high) or np.any(
        initial[1:] / initial[:-1] - 1 < MIN_SEPARATION
    ):
        raise ValueError(
            f"initial lags: expected at least one root inside bounds {bounds!r}, each "
            f"{MIN_SEPARATION:.0%} above the previous; found {initial}"
        )
    rows = np.arange(samples.n_samples) if rows is None else np.asarray(rows, dtype=int)
    if rows.ndim != 1 or rows.size and (rows.min() < 0 or rows.max() >= samples.n_samples):
        raise ValueError(
            f"rows: expected indices into the {samples.n_samples} samples; found {rows.size} "
            "rows out of range"
        )
    return initial, rows


def estimate_lags(
    samples: Samples,
    condition: RunCondition,
    *,
    initial: np.ndarray,
    use_acceleration: bool,
    rows: np.ndarray | None = None,
    forgetting_factor: float = 1.0,
    bounds: tuple[float, float] = LAG_BAND,
    max_evaluations: int = 100,
    drift_terms: int = 0,
) -> LagEstimate:
    """Least-squares lag roots of the rational model for ``samples`` (variable projection).

    Parameters
    ----------
    samples : Samples
        What the regressor sees (already prefiltered when a prefilter is on), from rest at
        the first sample (the lag states start at zero there).
    condition : RunCondition
        ``q1, b/V, dt`` of the run.
    initial : array_like, shape (n_lags,)
        Starting roots ``beta_j`` [-], distinct, inside ``bounds``.
    use_acceleration : bool
        Regress on ``(b/V)^2 q''`` (then ``samples.qddot`` is needed).
    rows : ndarray of int, shape (n_rows,), optional
        The rows that enter the fit (the others only run the lag filters): e.g. leave out
        a late join's settling samples, or keep every D-th prefiltered row. Default all.
    forgetting_factor : float
        Rows weighted ``lambda^(n_rows - 1 - i)`` like the recursive fit.
    bounds : (float, float)
        Band of admissible roots [-].
    max_evaluations : int
        Cap on residual evaluations of the optimizer.
    drift_terms : int
        Drift columns fitted with the coefficients (``RationalRegressor``'s option), so that
        no root has to fit a force drift the motion does not explain.

    Returns
    -------
    LagEstimate
    """
    initial, rows = _check(samples, condition, initial, bounds, rows)
    weights = np.sqrt(forgetting_factor ** np.arange(rows.size - 1, -1, -1.0))
    problem = _Projection(samples, condition, rows, weights, use_acceleration, drift_terms)
    return _estimate(problem, initial, bounds, max_evaluations)


def _estimate(problem: _Projection, initial: np.ndarray, bounds: tuple[float, float],
              max_evaluations: int, *, may_split: bool = True,
              needs_every_root: bool = False) -> LagEstimate:
    """:func:`estimate_lags` from checked, sorted ``initial`` roots on ``problem``'s rows.

    After a drop the kept roots are fitted again on the same ``problem`` (its factored
    root-independent columns); its evaluation count runs on, so ``n_evaluations`` is every
    evaluation since ``problem`` was made. With ``may_split``, an optimum with a pair
    pressed together (a merge) is also fitted once more from the pair split
    (:func:`_split_start`), and that fit kept when it keeps every root and the fewer roots
    fit significantly worse than it (:func:`reduction_test`): a start from which two roots
    run together into one is a local minimum, not a sign that the flow has fewer lag
    states (the BAH wing's three roots from the default start). At most one such refit
    per estimate: none inside the refits. With ``needs_every_root`` (that refit) an optimum
    that would drop roots ends the estimate unconverged, without the refit of the others:
    the caller refuses it either way.
    """
    samples, rows = problem.samples, problem.rows
    n_lags = initial.size
    n_unknowns = n_coefficients(samples.n_modes, n_lags,
                                use_acceleration=problem.use_acceleration,
                                drift_terms=problem.drift_terms)
    n_parameters = (n_unknowns - n_lags) // samples.n_modes  # coefficients per output
    degrees_of_freedom = rows.size * samples.n_modes - n_unknowns
    start = _to_x(initial)
    # At the optimizer's own first point (``initial`` to round-off), which it then reuses.
    initial_residual = problem.solved(_to_lags(start)).residual
    initial_cost = float(np.sum(initial_residual**2))

    def fall_back(reason: str, *, held: bool = False) -> LagEstimate:
        logger.info("lag estimation falls back to %s: %s", _text(initial), reason)
        return LagEstimate(initial, initial, False, reason, initial_cost, initial_cost,
                           problem.n_evaluations, rows.size, _autocorrelation(initial_residual),
                           held_at_start=held)

    if degrees_of_freedom <= n_lags:
        return fall_back(f"{rows.size} rows are too few for {n_parameters} coefficients per "
                         f"output and {n_lags} lags")
    low, high = np.log(bounds[0]), np.log(bounds[1])
    separation = np.log1p(MIN_SEPARATION)
    lower = np.concatenate([[low], np.full(n_lags - 1, separation)])
    upper = np.concatenate([[high], np.full(n_lags - 1, high - low)])
    ones_below = np.tri(n_lags)

    def jacobian_factors(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # d u / d x is lower triangular ones (u = cumsum x): column k sums dr/du_i, i >= k;
        # J_u = Q R gives J_x = Q (R T).
        triangle, rotated = qr_factors(problem.jacobian_with_residual(x.cumsum()))
        return triangle.dot(ones_below), rotated

    result = least_squares_in_box(
        lambda x: problem.residual(x.cumsum()), jacobian_factors,
        start, lower, upper, xtol=_STEP_TOLERANCE, ftol=1e-8, gtol=1e-8,
        max_evaluations=max_evaluations,
    )
    lags = _to_lags(result.x)
    log_lags = np.log(lags)
    if result.status <= 0:
        return fall_back(f"the optimizer stopped: {result.message}")
    residual = problem.solved(lags).residual
    superfluous, why = _superfluous_roots(
        problem.lag_term_shares(lags), log_lags, result.x[1:], (low, high))
    if superfluous.size == n_lags:
        return fall_back(f"no root is pinned by the data ({lags}: {why})")
    if superfluous.size and needs_every_root:
        return fall_back(f"not every root is pinned by the data ({why})")
    if superfluous.size:
        # Fewer roots describe the data: drop the superfluous ones and fit the others again.
        logger.info("lag roots %s dropped (%s): estimating without them", lags[superfluous], why)
        kept = _estimate(problem, np.delete(lags, superfluous), bounds, max_evaluations,
                         may_split=False)
        if kept.held_at_start:  # the kept roots are needed but not pinned: hold them
            return dataclasses.replace(
                kept, initial=initial, initial_cost=initial_cost,
                reason=f"after dropping {_text(lags[superfluous])} ({why}): {kept.reason}",
                dropped=np.concatenate([lags[superfluous], kept.dropped]))
        if not kept.converged:
            return fall_back(f"after dropping {lags[superfluous]} ({why}): {kept.reason}")
        # Fewer roots must fit about as well as the fuller optimum; when they do not, the
        # start (as many terms, roots held) stands in for that optimum unless it fits
        # no better than the fewer roots either.
        kept_unknowns = n_coefficients(samples.n_modes, kept.lags.size,
                                       use_acceleration=problem.use_acceleration,
                                       drift_terms=problem.drift_terms)
        n_residuals = rows.size * samples.n_modes
        full_cost = float(np.sum(residual**2))
        split = _split_start(lags, bounds) if may_split else None
        if split is not None:
            other = _estimate(problem, split, bounds, max_evaluations, may_split=False,
                              needs_every_root=True)
            if (other.converged and other.lags.size == n_lags
                    and other.residual_cost < full_cost
                    and reduction_test(other.residual_cost, kept.residual_cost, n_residuals,
                                       n_unknowns, kept_unknowns,
                                       other.residual_autocorrelation).rejected):
                logger.info("lag roots %s merged; from %s they do not: %s", _text(lags),
                            _text(split), _text(other.lags))
                return dataclasses.replace(other, initial=initial, initial_cost=initial_cost)
        against_optimum = reduction_test(full_cost, kept.residual_cost, n_residuals, n_unknowns,
                                         kept_unknowns, _autocorrelation(residual))
        against_start = reduction_test(initial_cost, kept.residual_cost, n_residuals,
                                       n_unknowns, kept_unknowns,
                                       _autocorrelation(initial_residual))
        if against_optimum.rejected and against_start.rejected:
            return fall_back(
                f"dropping {_text(lags[superfluous])} ({why}) leaves {_text(kept.lags)} with "
                f"the residual cost {kept.residual_cost:.4g} against {full_cost:.4g} at "
                f"{_text(lags)} and "
                f"{initial_cost:.4g} at the start (F = {against_optimum.statistic:.3g} and "
                f"{against_start.statistic:.3g}, above the "
                f"{1 - REDUCTION_SIGNIFICANCE:.0%} points {against_optimum.critical:.3g} and "
                f"{against_start.critical:.3g}): the data need {n_lags} roots and pin none",
                held=True)
        return dataclasses.replace(
            kept, initial=initial, initial_cost=initial_cost,
            dropped=np.concatenate([lags[superfluous], kept.dropped]),
            n_evaluations=problem.n_evaluations,  # the split's refit too, when it ran
        )
    jacobian, gradient = problem.derivatives(lags)
    flat = jacobian.reshape(-1, n_lags)
    hessian = flat.T @ flat
    if 1.0 / np.linalg.cond(hessian) < _CONDITION_TOLERANCE:
        return fall_back("the Jacobian of the residual in the lags is singular")
    # Sandwich: J^T (Sigma (x) I_rows) J with Sigma the outputs' weighted residual covariance.
    output_covariance = residual.T @ residual / (degrees_of_freedom / samples.n_modes)
    # sum over rows r and outputs a, b of J_rak Sigma_ab J_rbl: Sigma applied row by row, then
    # one product (a three-operand einsum loops over all five indices at once)
    middle = flat.T.dot(np.matmul(output_covariance, jacobian).reshape(-1, n_lags))
    inverse = np.linalg.inv(hessian)
    covariance = inverse @ middle @ inverse
    return LagEstimate(
        lags=lags,
        initial=initial,
        converged=True,
        reason="",
        residual_cost=float(np.sum(residual**2)),
        initial_cost=initial_cost,
        n_evaluations=problem.n_evaluations,
        n_rows=rows.size,
        residual_autocorrelation=_autocorrelation(residual),
        log_lag_covariance=0.5 * (covariance + covariance.T),
        coefficient_gradient=gradient,
    )
