"""Cost of one prediction with its interval: exact root derivatives against finite differences.

:func:`~flutterscope.ident.prediction.predict` takes the gradient of every tracked root
with respect to the fitted coefficients (and lag roots) from the closed loop's
characteristic matrix (:mod:`flutterscope.ident.sensitivity`: one small SVD per root).
The reference, :class:`FiniteDifferences`, is the method before (commit 45b53a6): a
central difference along every one-sigma direction of the parameter covariance, i.e. two
perturbed closed loops per parameter and lag root (198 eigenproblems per root for the
default model on the four BAH modes), each built through the model's public
``eigenproblem``, and the root nearest the nominal one taken from each. (Before this change
the copies skipped the public checks, which made the reference path 1.15-1.29x faster
than here; the table's ratios are against the public path.) Both must give the same
interval to the finite differences' truncation.

Cases: the default :class:`~flutterscope.ident.models.RationalModel` (lag roots estimated)
fitted on the exact response to white force of the four elastic BAH modes (6 periods) and
of Jones' section (10 periods), and the default
:class:`~flutterscope.ident.models.MimoModel` (order 4) on the BAH run with 1 % noise on
every channel; a 31-point grid to 1.5 times the exact flutter pressure.
Timed: ``damping_intervals=False`` (the flutter interval alone: the tracker's call) and
the full prediction (the damping band at every grid point too). The machine is shared:
each figure is the best of ``REPEATS`` timings of the process's CPU time (one BLAS thread;
wall time under other sessions' load is mostly waiting), the two paths alternating.
"""

from __future__ import annotations

import os
import time
import timeit
from contextlib import contextmanager

import numpy as np
from flutterscope.ident import prediction
from flutterscope.ident.models import MimoModel, RationalModel

from tests.ident_simulation import (
    acceptance_run,
    add_noise,
    bah_section,
    run_setting,
    samples_of,
    white_force_response,
)

REPEATS = 7
N_POINTS = 31
#: The reference's central-difference steps (relative to |Theta| / |l_i|; in ln beta; in q).
RELATIVE_STEP, LAG_STEP, PRESSURE_STEP = 1e-6, 1e-5, 1e-5


def _nearest(eigenvalues: np.ndarray, target: complex) -> complex:
    return eigenvalues[np.argmin(np.abs(eigenvalues - target))]


def _damping(eigenvalue: complex) -> float:
    return float(-eigenvalue.real / abs(eigenvalue)) if eigenvalue != 0 else 0.0


class FiniteDifferences:
    """The reference: central differences of tracked roots along one-sigma directions."""

    def __init__(self, model, condition) -> None:
        def perturbed(coefficients, lags=None):
            if lags is None:
                return model.eigenproblem(coefficients, condition)
            return model.eigenproblem(coefficients, condition, lags=lags)

        coefficients = model.coefficients_
        factor = model.rls_.parameter_covariance_factor()
        norms = np.linalg.norm(factor, axis=0)
        keep = norms > 0
        self.velocity = condition.velocity
        steps = list(RELATIVE_STEP * np.linalg.norm(coefficients) / norms[keep])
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

    def gradient(self, eigenvalues: np.ndarray, density: float) -> np.ndarray:
        rows = []
        for step, (plus, minus) in zip(self.steps, self.perturbed, strict=True):
            roots_plus, roots_minus = plus(self.velocity, density)[0], minus(self.velocity,
                                                                                density)[0]
            rows.append([(_damping(_nearest(roots_plus, root))
                          - _damping(_nearest(roots_minus, root))) / (2 * step)
                         for root in eigenvalues])
        return np.array(rows).reshape(len(self.steps), len(eigenvalues))

    def damping_std(self, eigenvalues: np.ndarray, density: np.ndarray) -> np.ndarray:
        return np.array([np.sqrt(np.sum(self.gradient(roots, rho) ** 2, axis=0))
                         for roots, rho in zip(eigenvalues, density, strict=True)])

    def flutter_std(self, eigenproblem, flutter) -> float:
        pressure = flutter.dynamic_pressure
        root = _nearest(eigenproblem(self.velocity, flutter.density)[0], 1j * flutter.frequency)
        gradient = self.gradient(np.array([root]), flutter.density)[:, 0]
        delta = PRESSURE_STEP * pressure
        up = eigenproblem(self.velocity, 2 * (pressure + delta) / self.velocity**2)[0]
        down = eigenproblem(self.velocity, 2 * (pressure - delta) / self.velocity**2)[0]
        slope = (_damping(_nearest(up, root)) - _damping(_nearest(down, root))) / (2 * delta)
        return float(np.sqrt(np.sum((gradient / slope) ** 2)))


@contextmanager
def finite_differences():
    """While inside, :func:`~flutterscope.ident.prediction.predict` takes its interval from
    :class:`FiniteDifferences`."""
    exact = prediction._Sensitivity
    prediction._Sensitivity = FiniteDifferences
    try:
        yield
    finally:
        prediction._Sensitivity = exact


def fitted_case(run, periods: float, model, noise: float):
    """``model`` fitted on the run's white-force response with ``noise`` on every channel."""
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(0), 1, run.n_samples(periods))
    if noise:
        signals = add_noise(signals, noise, np.random.default_rng(1))
    model.fit(samples_of(signals, run.dt), run.condition)
    return model, run.condition, np.linspace(0.0, 1.5 * run.flutter, N_POINTS)


def largest_difference(exact: prediction.Prediction, reference: prediction.Prediction):
    """Largest relative difference of the flutter half-width and of the damping bands'
    half-widths (where a band is wider than 1e-9), and whether the nominal diagram is the
    same to the bit."""
    def half_width(p):
        return 0.5 * (p.flutter_high - p.flutter_low)

    band, band_reference = (p.damping_ratio_high - p.damping_ratio for p in (exact, reference))
    wide = band_reference > 1e-9
    nominal = all(np.array_equal(getattr(exact, name), getattr(reference, name))
                  for name in ("frequency", "damping_ratio", "flutter_dynamic_pressure"))
    return (abs(half_width(exact) / half_width(reference) - 1),
            float(np.max(np.abs(band[wide] / band_reference[wide] - 1))), nominal)


def best_seconds(model, condition, grid, damping_intervals: bool) -> tuple[float, float]:
    """Best CPU times [s] of ``predict`` with exact derivatives, then finite differences."""
    def run():
        prediction.predict(model, condition, grid, damping_intervals=damping_intervals)

    def reference():
        with finite_differences():
            run()

    times = {run: [], reference: []}
    for _ in range(REPEATS):
        for action in times:
            times[action].append(timeit.Timer(action, timer=time.process_time).timeit(1))
    return min(times[run]), min(times[reference])


def main() -> None:
    bah = run_setting(bah_section(), upper=1e6)
    cases = (("BAH, 4 modes", bah, 6, RationalModel(), 0.0),
             ("Jones, 2 modes", acceptance_run(), 10, RationalModel(), 0.0),
             ("BAH, MIMO order 4, 1 % noise", bah, 6, MimoModel(), 0.01))
    print(f"CPU time per prediction, best of {REPEATS}; load average at start: "
          f"{os.getloadavg()[0]:.2f}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print()
    print("| case | eigenproblems per root (reference) | flutter interval: reference | exact "
          "| ratio | with damping bands: reference | exact | ratio | flutter half-width, "
          "relative difference | damping bands, largest | nominal identical |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, run, periods, unfitted, noise in cases:
        model, condition, grid = fitted_case(run, periods, unfitted, noise)
        copies = 2 * len(FiniteDifferences(model, condition).steps)
        cells = []
        for damping_intervals in (False, True):
            exact, reference = best_seconds(model, condition, grid, damping_intervals)
            cells.append(f"{1e3 * reference:.1f} ms | {1e3 * exact:.1f} ms | "
                         f"{reference / exact:.1f}x")
        result = prediction.predict(model, condition, grid)
        with finite_differences():
            expected = prediction.predict(model, condition, grid)
        flutter, bands, nominal = largest_difference(result, expected)
        print(f"| {name} | {copies} | {' | '.join(cells)} | {flutter:.1e} | {bands:.1e} | "
              f"{'yes' if nominal else 'NO'} |")


if __name__ == "__main__":
    main()
