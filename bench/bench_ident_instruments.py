"""Instrumental variables against least squares on noisy structural signals.

``RationalModel(regression="instrumental_variables")`` against the default least-squares
fit on the same samples: 1 % Gaussian noise on every channel (q, q', q'', f), white force on
every mode, a run at 50 % of the exact flutter dynamic pressure, lag roots estimated (the
default), 30 seeds per row (each its own force and noise). For each truth system and run
length: the flutter dynamic pressure's error against the exact value (the truth system's
eigenvalues; mean, standard deviation, median of its magnitude), the median half-width of
the 95 % interval and how many intervals contain the exact value (nominal 95 %). The BAH
rows also run both fits behind ``--prefilter 3``. The in-run baseline is least squares on
the same samples.
"""

from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from tqdm import tqdm

from tests.reference_systems import (
    acceptance_run,
    add_noise,
    bah_section,
    condition_prefilter_cutoff,
    run_setting,
    samples_of,
    white_force_response,
)

N_SEEDS = 30
NOISE = 0.01
REGRESSIONS = ("least_squares", "instrumental_variables")
#: (truth, periods of the slowest mode, --prefilter multiple or 0)
ROWS = (
    ("jones", 3, 0), ("jones", 10, 0),
    ("bah", 10, 0), ("bah", 30, 0), ("bah", 60, 0), ("bah", 30, 3),
)


@functools.cache
def truth(name: str):
    """The truth system's run setting, built once per worker process."""
    return acceptance_run() if name == "jones" else run_setting(bah_section(), upper=1e6)


def outcome(name: str, periods: float, prefilter: float, seed: int) -> dict[str, tuple]:
    """``(relative error, relative half-width, covered)`` of each regression on one seed."""
    run = truth(name)
    condition = run.condition
    signals = white_force_response(run.section, run.run_pressure, run.dt,
                                   np.random.default_rng(seed), 1, run.n_samples(periods))
    noisy = samples_of(add_noise(signals, NOISE, np.random.default_rng(100 + seed)), run.dt)
    cutoff = condition_prefilter_cutoff(condition, prefilter)
    grid = np.linspace(0.0, 1.5 * run.flutter, 31)
    found = {}
    for regression in REGRESSIONS:
        model = RationalModel(regression=regression, prefilter_cutoff=cutoff).fit(noisy,
                                                                                 condition)
        prediction = predict(model, condition, grid, damping_intervals=False)
        if prediction.flutter_dynamic_pressure is None:
            found[regression] = (np.nan, np.nan, False)
            continue
        low, high = prediction.flutter_low, prediction.flutter_high
        found[regression] = (prediction.flutter_dynamic_pressure / run.flutter - 1,
                             0.5 * (high - low) / run.flutter, bool(low <= run.flutter <= high))
    return found


def main() -> None:
    jobs = [(row, seed) for row in ROWS for seed in range(N_SEEDS)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(tqdm(pool.map(outcome, *zip(*[(*row, seed) for row, seed in jobs],
                                                   strict=True)),
                            total=len(jobs), desc="seeds", leave=False))
    print("| truth, periods, prefilter | fit | error mean | error std | median abs error | "
          "median 95 % half-width | intervals containing the exact value |")
    print("|---|---|---|---|---|---|---|")
    for index, (name, periods, prefilter) in enumerate(ROWS):
        seeds = results[index * N_SEEDS : (index + 1) * N_SEEDS]
        for regression in REGRESSIONS:
            error, half_width, covered = (np.array(values, dtype=float)
                                          for values in zip(*(s[regression] for s in seeds),
                                                            strict=True))
            print(f"| {name}, {periods}, {f'--prefilter {prefilter}' if prefilter else 'none'} "
                  f"| {regression.replace('_', ' ')} | {100 * np.nanmean(error):+.2f} % "
                  f"| {100 * np.nanstd(error):.2f} % | {100 * np.nanmedian(np.abs(error)):.2f} % "
                  f"| {100 * np.nanmedian(half_width):.2f} % "
                  f"| {int(np.nansum(covered))} of {len(seeds)} |")


if __name__ == "__main__":
    main()
