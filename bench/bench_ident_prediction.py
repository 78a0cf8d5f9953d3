"""Cost of one prediction with its interval: exact root derivatives against finite differences.

:func:`~flutterscope.ident.prediction.predict` takes the gradient of every tracked root
with respect to the fitted coefficients (and lag roots) from the closed loop's
characteristic matrix (:mod:`flutterscope.ident.sensitivity`: one small SVD per root).
The reference, ``tests/finite_differences.py`` (shared with the test that checks the
intervals against it), is the method before (commit 45b53a6): a
central difference along every one-sigma direction of the parameter covariance, i.e. two
perturbed closed loops per parameter and lag root (198 eigenproblems per root for the
default model on the four BAH modes), each built through the model's public
``eigenproblem``, and the root nearest the nominal one taken from each. (Before this change
the copies skipped the public checks, which made the reference path 1.15-1.29x faster
than here; the table's ratios are against the public path.) Both must give the same
interval to the finite differences' truncation.

Cases: the default :class:`~flutterscope.ident.rational.RationalModel` (lag roots estimated)
fitted on the exact response to white force of the four elastic BAH modes (6 periods) and
of Jones' section (10 periods), and the default
:class:`~flutterscope.ident.mimo.MimoModel` (order 4) on the BAH run with 1 % noise on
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

import numpy as np
from flutterscope.ident import prediction
from flutterscope.ident.mimo import MimoModel
from flutterscope.ident.rational import RationalModel
from flutterscope.model.crossings import FlutterPoint
from flutterscope.model.statespace import modal_eigenvalue

from tests.finite_differences import FiniteDifferences, finite_differences
from tests.reference_systems import (
    acceptance_run,
    add_noise,
    bah_section,
    run_setting,
    samples_of,
    white_force_response,
)

REPEATS = 7
N_POINTS = 31
#: The reference's relative steps for the agreement columns: the method's own (timed), and
#: one 100x larger, less limited by round-off.
STEPS = (1e-6, 1e-4)


def fitted_case(run, periods: float, model, noise: float):
    """``model`` fitted on the run's white-force response with ``noise`` on every channel."""
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(0), 1, run.n_samples(periods))
    if noise:
        signals = add_noise(signals, noise, np.random.default_rng(1))
    model.fit(samples_of(signals, run.dt), run.condition)
    return model, run.condition, np.linspace(0.0, 1.5 * run.flutter, N_POINTS)


def largest_differences(model, condition, grid,
                        relative_steps: tuple[float, ...]) -> list[tuple[float, float]]:
    """For each of ``relative_steps``: the largest relative difference of the standard
    deviations (flutter point; damping ratios where above 1e-12) of the exact interval and
    of central differences with that step. The standard deviations are compared, not the
    interval edges: ``estimate +- t sigma`` resolves a sigma of 1e-8 relative only to a few
    digits. The nominal diagram and the exact deviations do not depend on the step: built
    once."""
    nominal = prediction.predict(model, condition, grid, uncertainty=False)
    eigenproblem = model.eigenproblem(condition=condition)
    flutter = FlutterPoint(
        dynamic_pressure=nominal.flutter_dynamic_pressure, velocity=condition.velocity,
        density=2 * nominal.flutter_dynamic_pressure / condition.velocity**2,
        frequency=nominal.flutter_frequency, mode=nominal.flutter_mode)
    roots = modal_eigenvalue(nominal.frequency, nominal.damping_ratio)
    density = 2 * grid / condition.velocity**2
    exact = prediction._Sensitivity(model, condition)
    exact_flutter_std = exact.flutter_std(eigenproblem, flutter)
    velocity = np.full_like(density, condition.velocity)
    exact_damping_std = exact.branch_std(roots, velocity, density)[0]
    differences = []
    for relative_step in relative_steps:
        reference = FiniteDifferences(model, condition, relative_step=relative_step)
        flutter_std = reference.flutter_std(eigenproblem, flutter)
        damping_std = reference.branch_std(roots, velocity, density)[0]
        above = damping_std > 1e-12
        differences.append((
            abs(exact_flutter_std / flutter_std - 1),
            float(np.max(np.abs(exact_damping_std[above] / damping_std[above] - 1)))))
    return differences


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
          "| ratio | with damping bands: reference | exact | ratio | "
          + " | ".join(f"sigma difference at step {step:g}: flutter / damping, largest"
                       for step in STEPS) + " |")
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(STEPS))
    for name, run, periods, unfitted, noise in cases:
        model, condition, grid = fitted_case(run, periods, unfitted, noise)
        copies = 2 * len(FiniteDifferences(model, condition).steps)
        cells = []
        for damping_intervals in (False, True):
            exact, reference = best_seconds(model, condition, grid, damping_intervals)
            cells.append(f"{1e3 * reference:.1f} ms | {1e3 * exact:.1f} ms | "
                         f"{reference / exact:.1f}x")
        agreement = largest_differences(model, condition, grid, STEPS)
        differences = " | ".join(f"{flutter:.1e} / {bands:.1e}" for flutter, bands in agreement)
        print(f"| {name} | {copies} | {' | '.join(cells)} | {differences} |")


if __name__ == "__main__":
    main()
