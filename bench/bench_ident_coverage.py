"""Honesty of the 95 % flutter interval over 50 noise seeds (rational model, Jones section).

Each seed has its own random force and its own 1 % noise on q, q', q'' and f (or on f
only); ten periods of the slowest mode at 50 % of the exact flutter dynamic pressure. For
each setting: the share of intervals that contain the exact value (the nominal is 95 %),
the mean and standard deviation of the standardized error (error over the interval's
sigma, half-width / Student quantile; 0 and 1 when the interval is right), and the 90th
percentile of the error. The baseline is the nominal 95 %. Fixed generic lags
(0.05, 0.2, 0.6), the lags estimated from the data (the default, three roots from
(0.05, 0.2, 0.6); two from (0.05, 0.5), the former default) and the section's own lags
(0.0455, 0.3); least squares (the default) or instrumental variables
(``regression="instrumental_variables"``, ``--instruments``).
"""

from __future__ import annotations

import numpy as np
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel

from tests.reference_systems import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    condition_prefilter_cutoff,
    samples_of,
    white_force_response,
)

N_SEEDS = 50
PERIODS = 10


def main() -> None:
    run = acceptance_run()
    rng = np.random.default_rng(21)
    clean = white_force_response(run.section, run.run_pressure, run.dt, rng, N_SEEDS,
                                 run.n_samples(PERIODS))
    noisy = add_noise(clean, 0.01, rng)
    force_only = dict(clean, force=noisy["force"])
    condition = run.condition
    cutoff = condition_prefilter_cutoff(condition, 2.0)  # --prefilter 2
    generic = {"lags": (0.05, 0.2, 0.6), "estimate_lags": False}
    jones = {"lags": tuple(JONES_LAGS), "estimate_lags": False}
    settings = [
        ("fixed generic lags", "every channel", noisy, generic),
        ("fixed generic lags, prefilter", "every channel", noisy,
         {**generic, "prefilter_cutoff": cutoff}),
        ("3 estimated lags from (0.05, 0.2, 0.6) (default)", "every channel", noisy, {}),
        ("3 estimated lags (default), prefilter", "every channel", noisy,
         {"prefilter_cutoff": cutoff}),
        ("2 estimated lags from (0.05, 0.5), prefilter", "every channel", noisy,
         {"lags": (0.05, 0.5), "prefilter_cutoff": cutoff}),
        ("fixed Jones' lags", "every channel", noisy, jones),
        ("fixed Jones' lags, prefilter", "every channel", noisy,
         {**jones, "prefilter_cutoff": cutoff}),
        ("3 estimated lags, instrumental variables", "every channel", noisy,
         {"regression": "instrumental_variables"}),
        ("fixed Jones' lags, instrumental variables", "every channel", noisy,
         {**jones, "regression": "instrumental_variables"}),
        ("fixed Jones' lags", "force only", force_only, jones),
        ("3 estimated lags (default)", "force only", force_only, {}),
    ]
    grid = np.linspace(0.0, 1.5 * run.flutter, 16)
    print("| rational model | 1 % noise on | coverage of 95 % interval | standardized error "
          "mean, std | 90th percentile error |")
    print("|---|---|---|---|---|")
    for name, channels, signals, options in settings:
        estimate, half_width, sigma = [], [], []
        for seed in range(N_SEEDS):
            model = RationalModel(**options).fit(samples_of(signals, run.dt, seed), run.condition)
            prediction = predict(model, run.condition, grid, damping_intervals=False)
            estimate.append(prediction.flutter_dynamic_pressure)
            half_width.append(0.5 * (prediction.flutter_high - prediction.flutter_low))
            sigma.append(half_width[-1] / prediction.quantile)
        estimate, half_width = np.array(estimate), np.array(half_width)
        covered = np.mean(np.abs(estimate - run.flutter) <= half_width)
        standardized = (estimate - run.flutter) / np.array(sigma)
        error = np.percentile(np.abs(estimate / run.flutter - 1), 90)
        print(f"| {name} | {channels} | {covered:.0%} | {np.mean(standardized):+.2f}, "
              f"{np.std(standardized):.2f} | {100 * error:.2f} % |")


if __name__ == "__main__":
    main()
