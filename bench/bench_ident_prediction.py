"""Cost of one prediction with its interval: perturbed copies checked once against each time.

:func:`~flutterscope.ident.prediction.predict` closes the loop of two perturbed copies of
the fit per one-sigma direction (one per parameter and lag root: 198 copies for the
default model on the four BAH modes). A rational model's copies go through
:class:`~flutterscope.ident.closedloop.RationalEigenproblems`, which checks the structure
and aerodynamics once and shares the nominal's lag states; a MIMO model's through
:class:`~flutterscope.ident.closedloop.FirEigenproblems`, which holds the structure once.
The reference, :func:`reference_copies`, is the path before (commit 8e4bd00): every
copy through the model's public ``eigenproblem``, which checks the same structure, builds
Roger's state space anew and checks velocity and density at every call (rational), or
computes the held structure's matrix exponential again (MIMO). Both must give the same
prediction to the bit.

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
from functools import partial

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
FIELDS = ("dynamic_pressure", "frequency", "damping_ratio", "damping_ratio_low",
          "damping_ratio_high", "flutter_dynamic_pressure", "flutter_low", "flutter_high",
          "flutter_frequency", "flutter_mode", "current_frequency", "current_damping_ratio",
          "quantile")


@contextmanager
def reference_copies(model):
    """While inside, ``model``'s interval copies are made as before: each through its public
    ``eigenproblem``, with all its checks (an instance attribute over the method)."""
    model.perturbed_eigenproblems = lambda condition=None: partial(model.eigenproblem,
                                                                    condition=condition)
    try:
        yield
    finally:
        del model.perturbed_eigenproblems


def fitted_case(run, periods: float, model, noise: float):
    """``model`` fitted on the run's white-force response with ``noise`` on every channel."""
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(0), 1, run.n_samples(periods))
    if noise:
        signals = add_noise(signals, noise, np.random.default_rng(1))
    model.fit(samples_of(signals, run.dt), run.condition)
    return model, run.condition, np.linspace(0.0, 1.5 * run.flutter, N_POINTS)


def identical(first: prediction.Prediction, second: prediction.Prediction) -> bool:
    """Every field equal to the bit (``None`` alike)."""
    for name in FIELDS:
        a, b = getattr(first, name), getattr(second, name)
        if (a is None) != (b is None):
            return False
        if a is not None and np.asarray(a).tobytes() != np.asarray(b).tobytes():
            return False
    return True


def best_seconds(model, condition, grid, damping_intervals: bool) -> tuple[float, float]:
    """Best CPU times [s] of ``predict`` with the copies checked once, then as before."""
    def run():
        prediction.predict(model, condition, grid, damping_intervals=damping_intervals)

    def reference():
        with reference_copies(model):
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
    print("| case | copies | flutter interval: before | after | ratio "
          "| with damping bands: before | after | ratio | identical |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, run, periods, unfitted, noise in cases:
        model, condition, grid = fitted_case(run, periods, unfitted, noise)
        copies = 2 * len(prediction._Sensitivity(model, condition).steps)
        cells = []
        for damping_intervals in (False, True):
            after, before = best_seconds(model, condition, grid, damping_intervals)
            cells.append(f"{1e3 * before:.1f} ms | {1e3 * after:.1f} ms | {before / after:.2f}x")
        result = prediction.predict(model, condition, grid)
        with reference_copies(model):
            expected = prediction.predict(model, condition, grid)
        print(f"| {name} | {copies} | {' | '.join(cells)} | "
              f"{'yes' if identical(result, expected) else 'NO'} |")


if __name__ == "__main__":
    main()
