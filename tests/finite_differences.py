"""The prediction interval by central differences: the independent reference of the exact
root derivatives (:mod:`flutterscope.ident.sensitivity`).

The method :mod:`flutterscope.ident.prediction` used before commit bd4cf8d: a central
difference of each tracked root's damping ratio along every one-sigma direction of the
fit's covariance (and of the lag roots' with their refit), two perturbed closed loops per
direction, each built through the model's public ``eigenproblem``, the root nearest the
nominal one taken from each. :func:`finite_differences` puts it in place of the exact
derivatives inside :func:`~flutterscope.ident.prediction.predict`, so that both give whole
predictions to compare (``tests/test_ident_sensitivity.py``) and to time
(``bench/bench_ident_prediction.py``).
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import partial

import numpy as np
from flutterscope.ident import prediction

#: The central-difference steps of the method before (relative to |Theta| / |l_i|; in
#: ln beta; in q). Round-off, not truncation, limits them: a step 100x larger agrees better
#: with the exact derivatives (MIMO bands 8e-7 instead of 2e-4).
RELATIVE_STEP, LAG_STEP, PRESSURE_STEP = 1e-6, 1e-5, 1e-5


def _nearest(eigenvalues: np.ndarray, target: complex) -> complex:
    return eigenvalues[np.argmin(np.abs(eigenvalues - target))]


def _damping(eigenvalue: complex) -> float:
    return float(-eigenvalue.real / abs(eigenvalue)) if eigenvalue != 0 else 0.0


def _real(eigenvalue: complex) -> float:
    return float(eigenvalue.real)


def _frequency(eigenvalue: complex) -> float:
    return float(abs(eigenvalue.imag))


class FiniteDifferences:
    """The reference: central differences of tracked roots along one-sigma directions."""

    def __init__(self, model, condition, relative_step: float = RELATIVE_STEP) -> None:
        def perturbed(coefficients, lags=None):
            if lags is None:
                return model.eigenproblem(coefficients, condition)
            return model.eigenproblem(coefficients, condition, lags=lags)

        coefficients = model.coefficients_
        factor = model.rls_.parameter_covariance_factor()
        norms = np.linalg.norm(factor, axis=0)
        keep = norms > 0
        self.velocity = condition.velocity
        steps = list(relative_step * np.linalg.norm(coefficients) / norms[keep])
        self.perturbed = [
            tuple(perturbed(coefficients + sign * step * direction.reshape(coefficients.shape))
                  for sign in (1.0, -1.0))
            for step, direction in zip(steps, factor[:, keep].T, strict=True)
        ]
        estimate = getattr(model, "lag_estimate_", None)
        if (estimate is not None and estimate.converged
                and np.array_equal(estimate.lags, model.regressor_.lags)):
            values, vectors = np.linalg.eigh(estimate.log_lag_covariance)
            for direction in (vectors * np.sqrt(np.clip(values, 0.0, None))).T:
                size = np.linalg.norm(direction)
                if size == 0:
                    continue
                step = LAG_STEP / size
                change = np.tensordot(direction, estimate.coefficient_gradient, axes=1)
                steps.append(step)
                self.perturbed.append(tuple(
                    perturbed(coefficients + sign * step * change,
                              lags=estimate.lags * np.exp(sign * step * direction))
                    for sign in (1.0, -1.0)))
        self.steps = np.array(steps)

    def gradient(self, eigenvalues: np.ndarray, density: float,
                 quantity=_damping) -> np.ndarray:
        rows = []
        for step, (plus, minus) in zip(self.steps, self.perturbed, strict=True):
            roots_plus, roots_minus = plus(self.velocity, density)[0], minus(self.velocity,
                                                                                density)[0]
            rows.append([(quantity(_nearest(roots_plus, root))
                          - quantity(_nearest(roots_minus, root))) / (2 * step)
                         for root in eigenvalues])
        return np.array(rows).reshape(len(self.steps), len(eigenvalues))

    def branch_std(self, eigenvalues: np.ndarray, velocity: np.ndarray, density: np.ndarray,
                   flutter=None, shapes=None) -> tuple[np.ndarray, np.ndarray, None]:
        # shapes (which spare the exact derivatives' SVDs) are of no use to the differences
        assert np.all(velocity == self.velocity), "the differences are along a density sweep"
        damping, frequency = (
            np.array([np.sqrt(np.sum(self.gradient(roots, rho, quantity) ** 2, axis=0))
                      for roots, rho in zip(eigenvalues, density, strict=True)])
            for quantity in (_damping, _frequency))
        return damping, frequency, None  # no exact derivatives for flutter_std to reuse

    def flutter_std(self, eigenproblem, flutter, sweep: str = "density",
                    derivatives=None) -> float:
        root = _nearest(eigenproblem(self.velocity, flutter.density)[0], 1j * flutter.frequency)
        return abs(self._point_std(eigenproblem, flutter, root, _damping, sweep))

    def divergence_std(self, eigenproblem, divergence, sweep: str = "density") -> float:
        std = self._point_std(eigenproblem, divergence, divergence.eigenvalue, _real, sweep)
        return std if std > 0 else float("inf")  # a root that does not grow through it

    def _point_std(self, eigenproblem, point, root: complex, quantity, sweep: str) -> float:
        """The implicit-function theorem on ``quantity`` of the root at the point: its
        differences along the covariance over its difference in dynamic pressure (signed:
        negative when the quantity falls through the point)."""
        assert sweep == "density", "the differences are along a density sweep"
        pressure = point.dynamic_pressure
        gradient = self.gradient(np.array([root]), point.density, quantity)[:, 0]
        delta = PRESSURE_STEP * pressure
        up = eigenproblem(self.velocity, 2 * (pressure + delta) / self.velocity**2)[0]
        down = eigenproblem(self.velocity, 2 * (pressure - delta) / self.velocity**2)[0]
        slope = (quantity(_nearest(up, root)) - quantity(_nearest(down, root))) / (2 * delta)
        return float(np.sqrt(np.sum(gradient**2)) / slope)


@contextmanager
def finite_differences(relative_step: float = RELATIVE_STEP):
    """While inside, :func:`~flutterscope.ident.prediction.predict` takes its interval from
    :class:`FiniteDifferences` with ``relative_step``."""
    exact = prediction._Sensitivity
    prediction._Sensitivity = partial(FiniteDifferences, relative_step=relative_step)
    try:
        yield
    finally:
        prediction._Sensitivity = exact
