"""Accuracy of every force model on the Jones section, and the free-decay verdicts.

Exact simulation at 50 % of the flutter dynamic pressure, 40 samples per period of the
fastest mode, random white force on both modes; five excitation realizations (each with
its own noise), median and worst flutter error, and how many fits were identifiable. The
95 % interval coverage of the rational models is over the same realizations. Then the free
decay (no excitation) verdict of each model. The rational models again on the typical
section with exact Theodorsen aerodynamics (an 8-lag Roger fit of it as the simulated
truth: no root set of two or three is exact). The in-run baseline is the exact answer.
Last, the amortized cost per sample of the online model with estimated lags against fixed
ones (the doubling schedule's estimates and rebuilds included).
"""

from __future__ import annotations

import time

import numpy as np
from flutterscope.ident.mimo import MimoModel
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel

from tests.reference_systems import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    free_decay,
    run_setting,
    samples_of,
    theodorsen_section,
    white_force_response,
)

N_REALIZATIONS = 5
GENERIC_LAGS = (0.05, 0.2, 0.6)
RATIONAL_MODELS = {
    "rational, fixed generic lags (0.05, 0.2, 0.6)":
        lambda: RationalModel(lags=GENERIC_LAGS, estimate_lags=False),
    "rational, fixed Jones' lags (0.0455, 0.3)":
        lambda: RationalModel(lags=tuple(JONES_LAGS), estimate_lags=False),
    "rational, 4 fixed lags (0.03, 0.1, 0.3, 0.8)":
        lambda: RationalModel(lags=(0.03, 0.1, 0.3, 0.8), estimate_lags=False),
    "rational, 3 estimated lags from (0.05, 0.2, 0.6) (default)": lambda: RationalModel(),
    "rational, 2 estimated lags from (0.05, 0.5)": lambda: RationalModel(lags=(0.05, 0.5)),
    "rational, fixed generic lags, no q''":
        lambda: RationalModel(lags=GENERIC_LAGS, estimate_lags=False, use_acceleration=False),
    "rational, 3 estimated lags (default), no q''": lambda: RationalModel(use_acceleration=False),
}
MODELS = {
    **RATIONAL_MODELS,
    "MIMO0 (N = 1)": lambda: MimoModel(order=1),
    "MIMO N = 2": lambda: MimoModel(order=2),
    "MIMO N = 4": lambda: MimoModel(order=4),
    "MIMO N = 8": lambda: MimoModel(order=8),
    "MIMO* N = 4, Na = 2": lambda: MimoModel(order=4, autoregressive=2),
}


def scenario(run, n_samples: int, noise: float, seed: int):
    rng = np.random.default_rng(seed)
    signals = white_force_response(run.section, run.run_pressure, run.dt, rng, N_REALIZATIONS,
                                   n_samples)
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


def accuracy_rows(models, run, case):
    for periods, noise in ((3, 0.0), (3, 0.01), (10, 0.01)):
        signals = scenario(run, run.n_samples(periods), noise, int(100 * periods + 1000 * noise))
        label = f"{case}, {periods} periods, {100 * noise:.0f} % noise"
        for name, make in models.items():
            errors, covered, identifiable = evaluate(make, signals, run.condition, run.dt,
                                                     run.flutter)
            median = f"{100 * np.median(errors):.2f} %" if errors else "-"
            worst = f"{100 * np.max(errors):.2f} %" if errors else "-"
            coverage = f"{np.mean(covered):.0%}" if covered else "-"
            print(f"| {name} | {label} | {identifiable}/{N_REALIZATIONS} | {median} | {worst} "
                  f"| {coverage} |")


def online_cost(run) -> None:
    """Amortized cost per sample fed one by one: estimated lags against fixed ones."""
    signals = scenario(run, 4096, 0.01, 7)
    samples = samples_of(signals, run.dt)
    rows = [samples[index : index + 1] for index in range(samples.n_samples)]
    print()
    print("| online rational model, 4096 samples one by one, 1 % noise | us per sample | ratio "
          "| last estimate on |")
    print("|---|---|---|---|")
    baseline = None
    for name, options in (("fixed lags (0.05, 0.2, 0.6) (baseline)", {"estimate_lags": False}),
                          ("3 estimated lags from (0.05, 0.2, 0.6) (default)", {}),
                          ("2 estimated lags from (0.05, 0.5)", {"lags": (0.05, 0.5)}),
                          ("3 estimated lags, never settling (lag_tolerance=0)",
                           {"lag_tolerance": 0.0})):
        best = np.inf
        for _ in range(3):
            model = RationalModel(**options).reset(run.condition)
            start = time.perf_counter()
            for row in rows:
                model.update(row)
            best = min(best, time.perf_counter() - start)
        baseline = baseline or best
        last = model.lag_estimate_
        print(f"| {name} | {1e6 * best / len(rows):.1f} | {best / baseline:.2f} | "
              f"{'-' if last is None else f'{last.n_rows} samples'} |")


def main() -> None:
    run = acceptance_run()
    section, condition, dt = run.section, run.condition, run.dt
    print("| model | data | identifiable | median error | worst error | 95 % coverage |")
    print("|---|---|---|---|---|---|")
    accuracy_rows(MODELS, run, "Jones")
    accuracy_rows(RATIONAL_MODELS, run_setting(theodorsen_section()), "Theodorsen (8-lag truth)")
    decay = free_decay(section, run.run_pressure, dt, run.n_samples(3))
    print()
    print("| model, free decay (no excitation), 3 periods | identifiable | reason |")
    print("|---|---|---|")
    for name, make in MODELS.items():
        model = make().fit(samples_of(decay, dt), condition)
        verdict = model.identifiability_
        print(f"| {name} | {verdict.identifiable} (rank {verdict.rank} of "
              f"{verdict.n_parameters}) | {verdict.reason.split(':')[0] or '-'} |")
    online_cost(run)


if __name__ == "__main__":
    main()
