"""Accuracy of every force model on the Jones section, and the free-decay verdicts.

Exact simulation at 50 % of the flutter dynamic pressure, 40 samples per period of the
fastest mode, random white force on both modes; five excitation realizations (each with
its own noise), median and worst flutter error, and how many fits were identifiable. The
95 % interval coverage of the rational models is over the same realizations. Then the free
decay (no excitation) verdict of each model. The in-run baseline is the exact answer.
"""

from __future__ import annotations

import numpy as np
from flutterscope.ident.models import MimoModel, RationalModel
from flutterscope.ident.prediction import predict

from tests.ident_simulation import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    free_decay,
    samples_of,
    white_force_response,
)

N_REALIZATIONS = 5
MODELS = {
    "rational, default lags (0.05, 0.2, 0.6)": lambda: RationalModel(),
    "rational, Jones' lags (0.0455, 0.3)": lambda: RationalModel(lags=tuple(JONES_LAGS)),
    "rational, 4 lags (0.03, 0.1, 0.3, 0.8)": lambda: RationalModel(lags=(0.03, 0.1, 0.3, 0.8)),
    "rational, default lags, no q''": lambda: RationalModel(use_acceleration=False),
    "MIMO0 (N = 1)": lambda: MimoModel(order=1),
    "MIMO N = 2": lambda: MimoModel(order=2),
    "MIMO N = 4": lambda: MimoModel(order=4),
    "MIMO N = 8": lambda: MimoModel(order=8),
    "MIMO* N = 4, Na = 2": lambda: MimoModel(order=4, autoregressive=2),
}


def scenario(run, periods: float, noise: float):
    rng = np.random.default_rng(int(100 * periods + 1000 * noise))
    signals = white_force_response(run.section, run.run_pressure, run.dt, rng, N_REALIZATIONS,
                                   run.n_samples(periods))
    if noise:
        signals = add_noise(signals, noise, rng)
    return signals


def evaluate(make, signals, condition, dt, flutter):
    grid = np.linspace(0.0, 1.5 * flutter, 16)
    errors, covered, identifiable = [], [], 0
    for run in range(N_REALIZATIONS):
        model = make().fit(samples_of(signals, dt, run), condition)
        prediction = predict(model, condition, grid, uncertainty=isinstance(model, RationalModel))
        if not prediction.identifiable:
            continue
        identifiable += 1
        estimate = prediction.flutter_dynamic_pressure
        errors.append(np.inf if estimate is None else abs(estimate / flutter - 1))
        if prediction.flutter_low is not None:
            covered.append(prediction.flutter_low <= flutter <= prediction.flutter_high)
    return errors, covered, identifiable


def main() -> None:
    run = acceptance_run()
    section, flutter, condition, dt = run.section, run.flutter, run.condition, run.dt
    print("| model | data | identifiable | median error | worst error | 95 % coverage |")
    print("|---|---|---|---|---|---|")
    for periods, noise in ((3, 0.0), (3, 0.01), (10, 0.01)):
        signals = scenario(run, periods, noise)
        label = f"{periods} periods, {100 * noise:.0f} % noise"
        for name, make in MODELS.items():
            errors, covered, identifiable = evaluate(make, signals, condition, dt, flutter)
            median = f"{100 * np.median(errors):.2f} %" if errors else "-"
            worst = f"{100 * np.max(errors):.2f} %" if errors else "-"
            coverage = f"{np.mean(covered):.0%}" if covered else "-"
            print(f"| {name} | {label} | {identifiable}/{N_REALIZATIONS} | {median} | {worst} "
                  f"| {coverage} |")
    decay = free_decay(section, run.run_pressure, dt, run.n_samples(3))
    print()
    print("| model, free decay (no excitation), 3 periods | identifiable | reason |")
    print("|---|---|---|")
    for name, make in MODELS.items():
        model = make().fit(samples_of(decay, dt), condition)
        verdict = model.identifiability_
        print(f"| {name} | {verdict.identifiable} (rank {verdict.rank} of "
              f"{verdict.n_parameters}) | {verdict.reason.split(':')[0] or '-'} |")


if __name__ == "__main__":
    main()
