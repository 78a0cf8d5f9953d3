"""Errors-in-variables bias by channel: which noisy signal biases the flutter prediction.

The four elastic BAH modes with their 3-lag Roger truth (``tests.reference_systems.bah_section``)
at half the exact flutter dynamic pressure, random force on every mode, 60 periods of the
slowest mode, simulated exactly; 1 % Gaussian noise (of each channel's RMS) on one channel
at a time, then on all four; the default ``RationalModel`` fitted on the whole batch
(``fit``). The in-run baseline is the noise-free fit of the same realization. Least
squares is unbiased for noise on its target (the force) and biased for noise on its
regressors (q, q', q''), the more the larger that regressor's share of the force.

Each noisy set is fitted four ways: least squares (the default) and instrumental variables
(``regression="instrumental_variables"``, ``--instruments``), each with the lag roots
estimated from the noisy data (the default) and with the truth's own roots
(``Section.lags``), which separates the coefficients' bias from the roots'.
"""

from __future__ import annotations

import numpy as np
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel

from tests.reference_systems import (
    add_noise,
    bah_section,
    run_setting,
    samples_of,
    white_force_response,
)

N_REALIZATIONS = 3
PERIODS = 60
NOISE = 0.01
CHANNELS = ((), ("force",), ("q",), ("qdot",), ("qddot",), ("q", "qdot", "qddot", "force"))


FITS = (
    ("least squares, estimated roots", "least_squares", False),
    ("IV, estimated roots", "instrumental_variables", False),
    ("least squares, the truth's roots", "least_squares", True),
    ("IV, the truth's roots", "instrumental_variables", True),
)


def main() -> None:
    run = run_setting(bah_section(), upper=1e6)
    grid = np.linspace(0.0, 1.5 * run.flutter, 16)
    errors = {(channels, fit): [] for channels in CHANNELS for fit, _, _ in FITS}
    for seed in range(N_REALIZATIONS):
        signals = white_force_response(run.section, run.run_pressure, run.dt,
                                       np.random.default_rng(seed), 1, run.n_samples(PERIODS))
        for channels in CHANNELS:
            noisy = add_noise({name: signals[name] for name in channels}, NOISE,
                              np.random.default_rng(100 + seed))
            samples = samples_of({**signals, **noisy}, run.dt)
            for fit, regression, fixed in FITS:
                roots = {"lags": tuple(run.section.lags), "estimate_lags": False} if fixed else {}
                model = RationalModel(regression=regression, **roots).fit(samples, run.condition)
                flutter = predict(model, run.condition, grid, uncertainty=False)
                errors[channels, fit].append(flutter.flutter_dynamic_pressure / run.flutter - 1)
    print(f"| 1 % noise on | {' | '.join(fit for fit, _, _ in FITS)} |")
    print("|---|" + "---|" * len(FITS))
    for channels in CHANNELS:
        label = ", ".join(channels) if channels else "none (baseline)"
        cells = [", ".join(f"{100 * e:+.2f} %" for e in errors[channels, fit])
                 for fit, _, _ in FITS]
        print(f"| {label} | {' | '.join(cells)} |")


if __name__ == "__main__":
    main()
