"""Bounded nonlinear least squares for a few unknowns: scipy's Trust Region Reflective, lean.

:func:`least_squares_in_box` takes the steps of :func:`scipy.optimize.least_squares` with
``method="trf"`` on finite bounds (``x_scale=1``, no loss function, the exact trust-region
solver): Coleman and Li's scaling, Moré's trust-region step from one SVD per iteration
(of the Jacobian's QR triangle, :func:`qr_factors`, not of the tall Jacobian), the
reflected and the gradient steps at a bound, the same radius updates and termination
tests, in plain numpy with none of scipy's input checks, wrappers and generality (robust
losses, sparse and operator Jacobians, ``x_scale``, infinite bounds). For the lag roots'
1-4 unknowns (:mod:`flutterscope.ident.lags`) that overhead cost as much as the residuals
themselves. The iterates are trf's to round-off.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from math import copysign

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
        residual evaluation, and only after it lowered the cost (so a residual may keep
        what its Jacobian reuses).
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
    x = _strictly_feasible(np.asarray(start, dtype=float), lower, upper, 1e-10)
    f = residual(x)
    n_evaluations = 1
    m = f.size  # residuals (the full-rank test of the step counts them)
    cost = 0.5 * float(f @ f)
    triangle, rotated, gradient = _factored(jacobian(x), f)
    scaling, _ = _coleman_li(x, gradient, lower, upper)
    radius = _norm(x / scaling**0.5) or 1.0
    alpha = 0.0  # the Levenberg-Marquardt parameter of the last trust-region solve
    status = None
    while True:
        scaling, scaling_slope = _coleman_li(x, gradient, lower, upper)
        gradient_norm = max(abs(value) for value in (gradient * scaling).tolist())
        if gradient_norm < gtol:
            status = 1
        if status is not None or n_evaluations == max_evaluations:
            break
        # The "hat" variables of Coleman and Li: x = d x_hat, with the bounds' curvature.
        d = scaling**0.5
        diag_h = gradient * scaling_slope
        gradient_h = d * gradient
        # J d = Q (R d): trf's SVD of [J d; diag_h^1/2] is that of the small [R d; ...],
        # and U^T [f; 0] = U_R^T [Q^T f; 0] (the same to round-off, at 2n rows, not m + n).
        slope_h = triangle * d
        u, singular, v = _svd(np.concatenate([slope_h, np.diag(diag_h**0.5)]))
        uf = u[:rotated.size].T @ rotated
        theta = max(0.995, 1.0 - gradient_norm)
        reduction = -1.0
        while reduction <= 0 and n_evaluations < max_evaluations:
            p_h, alpha = _trust_region_step(m, uf, singular, v, radius, alpha)
            p = d * p_h
            step, step_h, predicted = _select_step(x, slope_h, diag_h, gradient_h, p, p_h, d,
                                                   radius, lower, upper, theta)
            trial = _strictly_feasible(x + step, lower, upper, 0.0)
            f_trial = residual(trial)
            n_evaluations += 1
            step_h_norm = _norm(step_h)
            if not np.isfinite(f_trial).all():
                radius = 0.25 * step_h_norm
                continue
            cost_trial = 0.5 * float(f_trial @ f_trial)
            reduction = cost - cost_trial
            new_radius, ratio = _updated_radius(radius, reduction, predicted, step_h_norm,
                                                step_h_norm > 0.95 * radius)
            status = _termination(reduction, cost, _norm(step), _norm(x), ratio, ftol, xtol)
            if status is not None:
                break
            alpha *= radius / new_radius
            radius = new_radius
        if reduction > 0:
            x, f, cost = trial, f_trial, cost_trial
            if status is not None:
                break  # trf's Jacobian at the last point would serve nothing here
            triangle, rotated, gradient = _factored(jacobian(x), f)
    status = 0 if status is None else status
    return BoxMinimum(x, status, _MESSAGES[status], n_evaluations)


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
    triangle[below_diagonal(size)] = 0.0  # the reflectors' part (np.triu, cheaper)
    return factored, tau, triangle


@functools.lru_cache
def below_diagonal(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.tril_indices(size, -1)``, kept: the part of a QR factor under its triangle."""
    return np.tril_indices(size, -1)


def _factored(slope, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``R``, ``Q^T f`` and the gradient ``J^T f = R^T Q^T f`` from what the Jacobian
    callback returned (a matrix, or the pair of :func:`qr_factors`)."""
    triangle, rotated = (slope if isinstance(slope, tuple)
                         else qr_factors(np.column_stack([slope, f])))
    return triangle, rotated, triangle.T @ rotated


def _svd(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``U, s, V`` of a tall ``matrix`` (m, n): numpy's reduced SVD by its own LAPACK call
    (dgesdd), without numpy's wrappers."""
    u, singular, vt, info = scipy.linalg.lapack.dgesdd(matrix, full_matrices=0)
    if info:
        u, singular, vt = np.linalg.svd(matrix, full_matrices=False)
    return u, singular, vt.T


def _norm(vector: np.ndarray) -> float:
    return float(vector @ vector) ** 0.5


def _coleman_li(x, gradient, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Coleman and Li's scaling ``v`` (distance to the bound the gradient heads for, 1 at a
    zero gradient) and ``dv/dx``, both (n,); the bounds are finite."""
    scaling = [high - value if slope < 0 else value - low if slope > 0 else 1.0
               for value, slope, low, high in zip(x.tolist(), gradient.tolist(), lower.tolist(),
                                                  upper.tolist(), strict=True)]
    return np.array(scaling), np.sign(gradient)


def _strictly_feasible(x, lower, upper, rstep: float) -> np.ndarray:
    """``x`` moved off any bound it is on (scipy's ``make_strictly_feasible``): by ``rstep``
    relative to the bound, or to the next float with ``rstep = 0``."""
    if rstep == 0 and all(low < value < high for value, low, high in zip(
            x.tolist(), lower.tolist(), upper.tolist(), strict=True)):
        return x  # the usual case: inside
    to_lower, to_upper = x - lower, upper - x
    moved = x.copy()
    if rstep == 0:
        at_upper = x >= upper
        at_lower = (x <= lower) & ~at_upper  # on both (a point box): the upper one, as scipy
        moved[at_lower] = np.nextafter(lower[at_lower], upper[at_lower])
        moved[at_upper] = np.nextafter(upper[at_upper], lower[at_upper])
    else:
        lower_threshold = rstep * np.maximum(1, np.abs(lower))
        upper_threshold = rstep * np.maximum(1, np.abs(upper))
        at_upper = to_upper <= np.minimum(to_lower, upper_threshold)
        at_lower = (to_lower <= np.minimum(to_upper, lower_threshold)) & ~at_upper
        moved[at_lower] = lower[at_lower] + lower_threshold[at_lower]
        moved[at_upper] = upper[at_upper] - upper_threshold[at_upper]
    tight = (moved < lower) | (moved > upper)
    moved[tight] = 0.5 * (lower[tight] + upper[tight])
    return moved


def _trust_region_step(m, uf, singular, v, radius, alpha) -> tuple[np.ndarray, float]:
    """Moré's step ``p`` with ``|p| <= radius`` from the SVD of the scaled Jacobian, and its
    Levenberg-Marquardt parameter (scipy's ``solve_lsq_trust_region``, rtol 0.01, 10
    iterations at most). The Newton iteration on ``alpha`` in Python floats: for a few
    unknowns a numpy call costs more than its arithmetic."""
    singular_values = singular.tolist()
    suf = [value * component for value, component in zip(singular_values, uf.tolist(),
                                                          strict=True)]

    def phi_and_derivative(value):
        denominators = [single * single + value for single in singular_values]
        p_norm = sum((top / bottom) ** 2 for top, bottom in zip(suf, denominators,
                                                                  strict=True)) ** 0.5
        slope = sum(top * top / bottom**3 for top, bottom in zip(suf, denominators,
                                                                   strict=True))
        return p_norm - radius, -slope / p_norm

    full_rank = (m >= len(singular_values)
                 and singular_values[-1] > _EPS * m * singular_values[0])
    if full_rank:
        p = -v @ (uf / singular)
        if _norm(p) <= radius:
            return p, 0.0
    alpha_upper = sum(top * top for top in suf) ** 0.5 / radius
    if full_rank:
        phi, phi_prime = phi_and_derivative(0.0)
        alpha_lower = -phi / phi_prime
    else:
        alpha_lower = 0.0
    if not full_rank and alpha == 0:
        alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
    for _ in range(10):
        if alpha < alpha_lower or alpha > alpha_upper:
            alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
        phi, phi_prime = phi_and_derivative(alpha)
        if phi < 0:
            alpha_upper = alpha
        ratio = phi / phi_prime
        alpha_lower = max(alpha_lower, alpha - ratio)
        alpha -= (phi + radius) * ratio / radius
        if abs(phi) < 0.01 * radius:
            break
    p = -v @ np.array([top / (single * single + alpha)
                       for top, single in zip(suf, singular_values, strict=True)])
    return p * (radius / _norm(p)), alpha


def _select_step(x, slope_h, diag_h, gradient_h, p, p_h, d, radius, lower, upper, theta):
    """The best of the trust-region step (stopped short of a bound it would cross), its
    reflection off that bound and the scaled gradient step, by the quadratic model
    (scipy's trf ``select_step``): the step, in hat variables, and its predicted reduction."""
    if all(low <= value <= high for value, low, high in zip(
            (x + p).tolist(), lower.tolist(), upper.tolist(), strict=True)):
        return p, p_h, -_quadratic(slope_h, gradient_h, p_h, diag_h)
    p_stride, hits = _to_bound(x, p, lower, upper)
    r_h = p_h.copy()
    r_h[hits.astype(bool)] *= -1
    r = d * r_h
    p, p_h = p * p_stride, p_h * p_stride
    _, to_radius = _intersect_radius(p_h, r_h, radius)
    to_bound, _ = _to_bound(x + p, r, lower, upper)
    r_stride = min(to_bound, to_radius)
    if r_stride > 0:
        r_stride_lower = (1 - theta) * p_stride / r_stride
        r_stride_upper = theta * to_bound if r_stride == to_bound else to_radius
    else:
        r_stride_lower, r_stride_upper = 0.0, -1.0
    if r_stride_lower <= r_stride_upper:
        a, b, c = _line_quadratic(slope_h, gradient_h, r_h, diag_h, p_h)
        r_stride, r_value = _minimize_on_interval(a, b, r_stride_lower, r_stride_upper, c)
        r_h = p_h + r_h * r_stride
        r = r_h * d
    else:
        r_value = np.inf
    p, p_h = p * theta, p_h * theta
    p_value = _quadratic(slope_h, gradient_h, p_h, diag_h)
    ag_h = -gradient_h
    ag = d * ag_h
    to_radius = radius / _norm(ag_h)
    to_bound, _ = _to_bound(x, ag, lower, upper)
    ag_stride = theta * to_bound if to_bound < to_radius else to_radius
    a, b, _ = _line_quadratic(slope_h, gradient_h, ag_h, diag_h, None)
    ag_stride, ag_value = _minimize_on_interval(a, b, 0.0, ag_stride, 0.0)
    ag_h, ag = ag_h * ag_stride, ag * ag_stride
    if p_value < r_value and p_value < ag_value:
        return p, p_h, -p_value
    if r_value < p_value and r_value < ag_value:
        return r, r_h, -r_value
    return ag, ag_h, -ag_value


def _quadratic(slope_h, gradient_h, s, diag_h) -> float:
    """``|J_h s|^2 / 2 + s . diag s / 2 + g_h . s``."""
    moved = slope_h @ s
    return 0.5 * (float(moved @ moved) + float((s * diag_h) @ s)) + float(s @ gradient_h)


def _line_quadratic(slope_h, gradient_h, s, diag_h, s0) -> tuple[float, float, float]:
    """``a, b, c`` of the model along ``s0 + t s`` (``s0`` None: from 0):
    ``a t^2 + b t + c``."""
    v = slope_h @ s
    a = 0.5 * (float(v @ v) + float((s * diag_h) @ s))
    b = float(gradient_h @ s)
    if s0 is None:
        return a, b, 0.0
    u = slope_h @ s0
    b += float(u @ v) + float((s0 * diag_h) @ s)
    c = 0.5 * float(u @ u) + float(gradient_h @ s0) + 0.5 * float((s0 * diag_h) @ s0)
    return a, b, c


def _minimize_on_interval(a, b, low, high, c) -> tuple[float, float]:
    """The smallest of ``a t^2 + b t + c`` over ``low <= t <= high``: ``t`` and its value."""
    candidates = [low, high]
    if a != 0:
        extremum = -0.5 * b / a
        if low < extremum < high:
            candidates.append(extremum)
    t = np.asarray(candidates)
    values = t * (a * t + b) + c
    best = int(np.argmin(values))
    return float(t[best]), float(values[best])


def _to_bound(x, s, lower, upper) -> tuple[float, np.ndarray]:
    """The stride along ``s`` to the first bound, and which bounds it reaches there (-1
    lower, 1 upper, 0 none), shape (n,)."""
    moving = s != 0
    strides = np.full(x.shape, np.inf)
    with np.errstate(over="ignore"):
        strides[moving] = np.maximum((lower - x)[moving] / s[moving],
                                     (upper - x)[moving] / s[moving])
    shortest = strides.min()
    return float(shortest), np.equal(strides, shortest) * np.sign(s).astype(int)


def _intersect_radius(x, s, radius) -> tuple[float, float]:
    """The two ``t`` with ``|x + t s| = radius``, smaller first (``|x| <= radius``)."""
    a, b, c = float(s @ s), float(x @ s), float(x @ x) - radius**2
    root = np.sqrt(b * b - a * c)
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
