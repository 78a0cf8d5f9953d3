"""Bounded nonlinear least squares for a few unknowns: scipy's Trust Region Reflective, lean.

:func:`least_squares_in_box` takes the steps of :func:`scipy.optimize.least_squares` with
``method="trf"`` on finite bounds (``x_scale=1``, no loss function, the exact trust-region
solver): Coleman and Li's scaling, Moré's trust-region step from one SVD per iteration
(of the Jacobian's QR triangle, :func:`qr_factors`, not of the tall Jacobian), the
reflected and the gradient steps at a bound, the same radius updates and termination
tests, with none of scipy's input checks, wrappers and generality (robust losses, sparse
and operator Jacobians, ``x_scale``, infinite bounds). For the lag roots' 1-4 unknowns
(:mod:`flutterscope.ident.lags`) that overhead cost as much as the residuals themselves.
The iteration's vectors and small matrices are Python floats and lists: at 1-4 unknowns a
numpy call costs more than its arithmetic; numpy and LAPACK serve only the tall residual,
its Jacobian's QR and the small SVD. The iterates are trf's to round-off.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from math import copysign
from operator import add, le, lt, mul, truediv
from typing import NamedTuple

import numpy as np
import scipy.linalg.lapack

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class BoxMinimum:
    """Where :func:`least_squares_in_box` stopped.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The last accepted point, strictly inside the box.
    status : int
        trf's: 0 the evaluation cap, 1 ``gtol``, 2 ``ftol``, 3 ``xtol``, 4 both of these
        (where trf reports 1 after a step that met ``ftol`` or ``xtol``, from the gradient
        at the new point, this one reports 2-4: it asks no Jacobian there).
    message : str
        What ``status`` means.
    n_evaluations : int
        Residual evaluations, the start's included.
    """

    x: np.ndarray
    status: int
    message: str
    n_evaluations: int


_MESSAGES = {
    0: "the maximum number of residual evaluations is exceeded",
    1: "the gtol termination condition is satisfied",
    2: "the ftol termination condition is satisfied",
    3: "the xtol termination condition is satisfied",
    4: "both the ftol and xtol termination conditions are satisfied",
}


def least_squares_in_box(residual, jacobian, start: np.ndarray, lower: np.ndarray,
                         upper: np.ndarray, *, ftol: float = 1e-8, xtol: float = 1e-8,
                         gtol: float = 1e-8, max_evaluations: int = 100) -> BoxMinimum:
    """Minimize ``|r(x)|^2 / 2`` over ``lower <= x <= upper`` (Trust Region Reflective).

    Parameters
    ----------
    residual : callable
        ``r(x)``, shape (m,), for ``x`` of shape (n,).
    jacobian : callable
        ``dr/dx`` (m, n), or its QR factors with the residual ``r`` there as the pair
        ``(R, Q^T r)`` ((n, n) and (n,), ``dr/dx = Q R``: :func:`qr_factors`, without a
        copy of a Fortran-ordered ``[dr/dx, r]``); asked only at the point of the last
        residual evaluation (the same array), and only after it lowered the cost (so a
        residual may keep what its Jacobian reuses).
    start : ndarray, shape (n,)
        Inside the box.
    lower, upper : ndarray, shape (n,)
        Finite bounds, ``lower < upper``.
    ftol, xtol, gtol : float
        The tolerances of :func:`scipy.optimize.least_squares`, with its meaning.
    max_evaluations : int
        Cap on the residual evaluations, the start's included (trf's ``max_nfev``).

    Returns
    -------
    BoxMinimum
    """
    # Every vector of n is a list of Python floats and every n x n matrix a list of rows:
    # for a few unknowns a numpy call costs more than its arithmetic.
    box = _Box(np.asarray(lower, dtype=float).tolist(), np.asarray(upper, dtype=float).tolist())
    x = box.strictly_feasible(np.asarray(start, dtype=float).tolist(), 1e-10)
    point = np.array(x)
    f = residual(point)
    n_evaluations = 1
    m = f.size  # residuals (the full-rank test of the step counts them)
    cost = 0.5 * float(f @ f)
    triangle, rotated, gradient = _factored(jacobian(point), f)
    scaling, _ = box.coleman_li(x, gradient)
    radius = _norm(list(map(truediv, x, map(math.sqrt, scaling)))) or 1.0
    alpha = 0.0  # the Levenberg-Marquardt parameter of the last trust-region solve
    status = None
    while True:
        scaling, scaling_slope = box.coleman_li(x, gradient)
        gradient_norm = max(map(abs, map(mul, gradient, scaling)))
        if gradient_norm < gtol:
            status = 1
        if status is not None or n_evaluations == max_evaluations:
            break
        # The "hat" variables of Coleman and Li: x = d x_hat, with the bounds' curvature.
        d = list(map(math.sqrt, scaling))
        model = _Model(
            [list(map(mul, row, d)) for row in triangle],
            list(map(mul, gradient, scaling_slope)), list(map(mul, d, gradient)))
        # J d = Q (R d): trf's SVD of [J d; diag_h^1/2] is that of the small [R d; ...],
        # and U^T [f; 0] = U_R^T [Q^T f; 0] (the same to round-off, at 2n rows, not m + n).
        u, singular, vt = _svd(model.slope_h + [
            [math.sqrt(curvature) if row == column else 0.0 for column in range(len(d))]
            for row, curvature in enumerate(model.diag_h)])
        uf = [_dot(column, rotated) for column in zip(*u[:len(rotated)], strict=True)]
        theta = max(0.995, 1.0 - gradient_norm)
        reduction = -1.0
        while reduction <= 0 and n_evaluations < max_evaluations:
            p_h, alpha = _trust_region_step(m, uf, singular, vt, radius, alpha)
            p = list(map(mul, d, p_h))
            step, step_h, predicted = _select_step(x, model, p, p_h, d, radius, box, theta)
            trial = box.strictly_feasible(list(map(add, x, step)), 0.0)
            trial_point = np.array(trial)
            f_trial = residual(trial_point)
            n_evaluations += 1
            step_h_norm = _norm(step_h)
            cost_trial = 0.5 * float(f_trial @ f_trial)
            # A finite cost means finite residuals; one that overflows from them is a failed step.
            if not math.isfinite(cost_trial) and not np.isfinite(f_trial).all():
                radius = 0.25 * step_h_norm
                continue
            reduction = cost - cost_trial
            new_radius, ratio = _updated_radius(radius, reduction, predicted, step_h_norm,
                                                step_h_norm > 0.95 * radius)
            status = _termination(reduction, cost, _norm(step), _norm(x), ratio, ftol, xtol)
            if status is not None:
                break
            alpha *= radius / new_radius
            radius = new_radius
        if reduction > 0:
            x, point, f, cost = trial, trial_point, f_trial, cost_trial
            if status is not None:
                break  # trf's Jacobian at the last point would serve nothing here
            triangle, rotated, gradient = _factored(jacobian(point), f)
    status = 0 if status is None else status
    return BoxMinimum(point, status, _MESSAGES[status], n_evaluations)


def qr_factors(augmented: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R`` (n, n) and ``Q^T f`` (n,) of the QR factors ``J = Q R`` of a tall Jacobian
    from ``augmented = [J, f]`` (m, n + 1) with the residual ``f``: one Householder QR,
    whose last column's top comes out as ``Q^T f``; ``J`` and ``f`` themselves when
    ``m <= n``. A Fortran-ordered ``augmented`` is factored in place, without a copy.

    The trust-region step and the quadratic model see the Jacobian only through ``|J s|``,
    ``J^T f`` and the SVD of ``J d`` with ``U^T f``, which ``R`` and ``Q^T f`` give.
    """
    m, n = augmented.shape[0], augmented.shape[1] - 1
    if m <= n:
        return augmented[:, :n], augmented[:, n]
    factored, _, triangle = householder(augmented, n)
    return triangle, factored[:n, n]


def householder(matrix: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LAPACK's Householder QR (dgeqrf) of a tall ``matrix`` (m, k), in place when it is
    Fortran-ordered: the factored matrix and the reflectors' scales (for dorgqr), and
    ``R`` of its first ``size`` columns, (size, size), zero below its diagonal.

    Raises
    ------
    numpy.linalg.LinAlgError
        dgeqrf reports an error.
    """
    factored, tau, _, info = scipy.linalg.lapack.dgeqrf(matrix, overwrite_a=1)
    if info:
        raise np.linalg.LinAlgError(f"dgeqrf: expected info 0; found {info}")
    triangle = factored[:size, :size].copy()
    triangle[_below_diagonal(size)] = 0.0  # the reflectors' part (np.triu, cheaper)
    return factored, tau, triangle


@functools.lru_cache
def _below_diagonal(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.tril_indices(size, -1)``, cached: the part of a QR factor under its triangle."""
    return np.tril_indices(size, -1)


class _Box(NamedTuple):
    """Finite bounds ``lower < upper`` (lists of n floats) and what the steps ask of them."""

    lower: list[float]
    upper: list[float]

    def coleman_li(self, x: list[float], gradient: list[float]) -> tuple[list[float], list[float]]:
        """Coleman and Li's scaling ``v`` (distance to the bound the gradient heads for, 1 at
        a zero gradient) and ``dv/dx`` (the gradient's sign)."""
        scaling, slopes = [], []
        for value, slope, low, high in zip(x, gradient, self.lower, self.upper, strict=True):
            if slope < 0:
                scaling.append(high - value)
                slopes.append(-1.0)
            elif slope > 0:
                scaling.append(value - low)
                slopes.append(1.0)
            else:
                scaling.append(1.0)
                slopes.append(0.0)
        return scaling, slopes

    def contains(self, x: list[float]) -> bool:
        return all(map(le, self.lower, x)) and all(map(le, x, self.upper))

    def strictly_feasible(self, x: list[float], rstep: float) -> list[float]:
        """``x`` moved off any bound it is on (scipy's ``make_strictly_feasible``): by
        ``rstep`` relative to the bound, or to the next float with ``rstep = 0``."""
        if rstep == 0 and all(map(lt, self.lower, x)) and all(map(lt, x, self.upper)):
            return x  # the usual case: inside
        moved = []
        for value, low, high in zip(x, self.lower, self.upper, strict=True):
            if rstep == 0:
                if value >= high:  # on both (a point box): the upper one, as scipy
                    value = math.nextafter(high, low)
                elif value <= low:
                    value = math.nextafter(low, high)
            else:
                low_threshold, high_threshold = rstep * max(1, abs(low)), rstep * max(1, abs(high))
                to_low, to_high = value - low, high - value
                if to_high <= min(to_low, high_threshold):
                    value = high - high_threshold
                elif to_low <= min(to_high, low_threshold):
                    value = low + low_threshold
            moved.append(0.5 * (low + high) if value < low or value > high else value)
        return moved


class _Model(NamedTuple):
    """The quadratic model of trf in hat variables: ``J_h = J d`` as its QR triangle's rows
    ``R d`` (n lists of n), the bounds' curvature ``diag_h`` and the gradient ``g_h``."""

    slope_h: list[list[float]]
    diag_h: list[float]
    gradient_h: list[float]

    def value(self, s: list[float]) -> float:
        """``|J_h s|^2 / 2 + s . diag s / 2 + g_h . s``."""
        a, b, _ = self.along(s, None)
        return a + b

    def along(self, s: list[float], s0: list[float] | None) -> tuple[float, float, float]:
        """``a, b, c`` of the model along ``s0 + t s`` (``s0`` None: from 0):
        ``a t^2 + b t + c``."""
        v = [_dot(row, s) for row in self.slope_h]
        a = 0.5 * (_dot(v, v) + _dot(map(mul, s, self.diag_h), s))
        b = _dot(self.gradient_h, s)
        if s0 is None:
            return a, b, 0.0
        u = [_dot(row, s0) for row in self.slope_h]
        b += _dot(u, v) + _dot(map(mul, s0, self.diag_h), s)
        c = (0.5 * _dot(u, u) + _dot(self.gradient_h, s0)
             + 0.5 * _dot(map(mul, s0, self.diag_h), s0))
        return a, b, c


def _scaled(a: list[float], factor: float) -> list[float]:
    return [value * factor for value in a]


def _dot(a: Iterable[float], b: Iterable[float]) -> float:
    """``a . b`` of two vectors of Python floats (or iterables of them), in order."""
    return sum(map(mul, a, b))


def _norm(vector: list[float]) -> float:
    return math.sqrt(_dot(vector, vector))


def _factored(slope, f: np.ndarray) -> tuple[list[list[float]], list[float], list[float]]:
    """``R`` (rows), ``Q^T f`` and the gradient ``J^T f = R^T Q^T f`` from what the Jacobian
    callback returned (a matrix, or the pair of :func:`qr_factors`)."""
    triangle, rotated = (slope if isinstance(slope, tuple)
                         else qr_factors(np.column_stack([slope, f])))
    rows, rotated = triangle.tolist(), rotated.tolist()
    return rows, rotated, [_dot(column, rotated) for column in zip(*rows, strict=True)]


def _svd(rows: list[list[float]]) -> tuple[list[list[float]], list[float], list[list[float]]]:
    """``U`` (rows), ``s`` and ``V^T`` (rows: the right singular vectors) of a tall matrix
    (m, n) given by its rows: numpy's reduced SVD by its own LAPACK call (dgesdd), without
    numpy's wrappers."""
    matrix = np.array(rows)
    u, singular, vt, info = scipy.linalg.lapack.dgesdd(matrix, full_matrices=0)
    if info:
        u, singular, vt = np.linalg.svd(matrix, full_matrices=False)
    return u.tolist(), singular.tolist(), vt.tolist()


def _trust_region_step(m, uf, singular, vt, radius, alpha) -> tuple[list[float], float]:
    """Moré's step ``p`` with ``|p| <= radius`` from the SVD of the scaled Jacobian, and its
    Levenberg-Marquardt parameter (scipy's ``solve_lsq_trust_region``, rtol 0.01, 10
    iterations at most)."""
    suf = list(map(mul, singular, uf))

    def phi_and_derivative(value):
        denominators = [single * single + value for single in singular]
        p_norm = _norm(list(map(truediv, suf, denominators)))
        slope = sum(top * top / bottom**3 for top, bottom in zip(suf, denominators, strict=True))
        return p_norm - radius, -slope / p_norm

    def combined(coefficients):  # -V c
        return [-_dot(column, coefficients) for column in zip(*vt, strict=True)]

    full_rank = m >= len(singular) and singular[-1] > _EPS * m * singular[0]
    if full_rank:
        p = combined(list(map(truediv, uf, singular)))
        if _norm(p) <= radius:
            return p, 0.0
    alpha_upper = _norm(suf) / radius
    if full_rank:
        phi, phi_prime = phi_and_derivative(0.0)
        alpha_lower = -phi / phi_prime
    else:
        alpha_lower = 0.0
    if not full_rank and alpha == 0:
        alpha = max(0.001 * alpha_upper, math.sqrt(alpha_lower * alpha_upper))
    for _ in range(10):
        if alpha < alpha_lower or alpha > alpha_upper:
            alpha = max(0.001 * alpha_upper, math.sqrt(alpha_lower * alpha_upper))
        phi, phi_prime = phi_and_derivative(alpha)
        if phi < 0:
            alpha_upper = alpha
        ratio = phi / phi_prime
        alpha_lower = max(alpha_lower, alpha - ratio)
        alpha -= (phi + radius) * ratio / radius
        if abs(phi) < 0.01 * radius:
            break
    p = combined([top / (single * single + alpha)
                  for top, single in zip(suf, singular, strict=True)])
    return _scaled(p, radius / _norm(p)), alpha


def _select_step(x, model: _Model, p, p_h, d, radius, box: _Box, theta):
    """The best of the trust-region step (stopped short of a bound it would cross), its
    reflection off that bound and the scaled gradient step, by the quadratic model
    (scipy's trf ``select_step``): the step, in hat variables, and its predicted reduction."""
    if box.contains(list(map(add, x, p))):
        return p, p_h, -model.value(p_h)
    p_stride, hits = _to_bound(x, p, box)
    r_h = [-value if hit else value for value, hit in zip(p_h, hits, strict=True)]
    r = list(map(mul, d, r_h))
    p, p_h = _scaled(p, p_stride), _scaled(p_h, p_stride)
    _, to_radius = _intersect_radius(p_h, r_h, radius)
    to_bound, _ = _to_bound(list(map(add, x, p)), r, box)
    r_stride = min(to_bound, to_radius)
    if r_stride > 0:
        r_stride_lower = (1 - theta) * p_stride / r_stride
        r_stride_upper = theta * to_bound if r_stride == to_bound else to_radius
    else:
        r_stride_lower, r_stride_upper = 0.0, -1.0
    if r_stride_lower <= r_stride_upper:
        a, b, c = model.along(r_h, p_h)
        r_stride, r_value = _minimize_on_interval(a, b, r_stride_lower, r_stride_upper, c)
        r_h = list(map(add, p_h, _scaled(r_h, r_stride)))
        r = list(map(mul, r_h, d))
    else:
        r_value = math.inf
    p, p_h = _scaled(p, theta), _scaled(p_h, theta)
    p_value = model.value(p_h)
    ag_h = [-value for value in model.gradient_h]
    ag = list(map(mul, d, ag_h))
    to_radius = radius / _norm(ag_h)
    to_bound, _ = _to_bound(x, ag, box)
    ag_stride = theta * to_bound if to_bound < to_radius else to_radius
    a, b, _ = model.along(ag_h, None)
    ag_stride, ag_value = _minimize_on_interval(a, b, 0.0, ag_stride, 0.0)
    ag_h, ag = _scaled(ag_h, ag_stride), _scaled(ag, ag_stride)
    if p_value < r_value and p_value < ag_value:
        return p, p_h, -p_value
    if r_value < p_value and r_value < ag_value:
        return r, r_h, -r_value
    return ag, ag_h, -ag_value


def _minimize_on_interval(a, b, low, high, c) -> tuple[float, float]:
    """The smallest of ``a t^2 + b t + c`` over ``low <= t <= high``: ``t`` and its value
    (the first of equals, a NaN before all, as ``numpy.argmin``)."""
    candidates = [low, high]
    if a != 0:
        extremum = -0.5 * b / a
        if low < extremum < high:
            candidates.append(extremum)
    best = None
    for t in candidates:
        value = t * (a * t + b) + c
        if value != value:  # NaN
            return t, value
        if best is None or value < best[1]:
            best = (t, value)
    return best


def _to_bound(x, s, box: _Box) -> tuple[float, list[bool]]:
    """The stride along ``s`` to the first bound, and which unknowns reach a bound there."""
    strides = [max((low - value) / move, (high - value) / move) if move != 0 else math.inf
               for value, move, low, high in zip(x, s, box.lower, box.upper, strict=True)]
    shortest = min(strides)
    return shortest, [stride == shortest and move != 0
                      for stride, move in zip(strides, s, strict=True)]


def _intersect_radius(x, s, radius) -> tuple[float, float]:
    """The two ``t`` with ``|x + t s| = radius``, smaller first (``|x| <= radius``)."""
    a, b, c = _dot(s, s), _dot(x, s), _dot(x, x) - radius**2
    discriminant = b * b - a * c
    root = math.sqrt(discriminant) if discriminant >= 0 else math.nan
    q = -(b + copysign(root, b))
    return (q / a, c / q) if q / a < c / q else (c / q, q / a)


def _updated_radius(radius, reduction, predicted, step_norm, bound_hit) -> tuple[float, float]:
    """trf's radius after a step, and the ratio of the actual to the predicted reduction."""
    if predicted > 0:
        ratio = reduction / predicted
    elif predicted == reduction == 0:
        ratio = 1.0
    else:
        ratio = 0.0
    if ratio < 0.25:
        radius = 0.25 * step_norm
    elif ratio > 0.75 and bound_hit:
        radius *= 2.0
    return radius, ratio


def _termination(reduction, cost, step_norm, x_norm, ratio, ftol, xtol) -> int | None:
    """trf's status after a step: 2 ``ftol``, 3 ``xtol``, 4 both, None to go on."""
    ftol_met = reduction < ftol * cost and ratio > 0.25
    xtol_met = step_norm < xtol * (xtol + x_norm)
    if ftol_met and xtol_met:
        return 4
    if ftol_met:
        return 2
    if xtol_met:
        return 3
    return None
