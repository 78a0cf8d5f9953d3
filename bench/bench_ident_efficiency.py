"""Data efficiency: simulated steps to the flutter dynamic pressure within 1 %.

Jones typical section, exact simulation, 40 samples per period of the fastest mode, 1 %
Gaussian noise on every channel, five realizations (median reported).

(a) This method: one run at 50 % of the flutter dynamic pressure with random force
    excitation on both modes; the rational model (default lags) is updated per sample and
    predicts every 25 samples; the count is the first step after which every later
    prediction (up to 20 slowest periods) stays within 1 %.
(b) The classical approach: free-decay runs stepping up by 10 % of the flutter dynamic
    pressure from 55 % until the damping turns negative (55, 65, ..., 105 %: six runs), the
    flutter mode's damping fitted per run by the matrix pencil (order 8, the section's
    state count, which removes the aerodynamic lags' bias), the zero of the quadratic
    through the last three. The count is six times the shortest run length (doubling grid)
    that is within 1 % at it and at twice it (a laxer rule than (a)'s); a second line counts
    only the three runs the quadratic uses. (With exact dampings that quadratic errs 0.16 %.)
"""

from __future__ import annotations

import numpy as np
from flutterscope.ident.models import RationalModel
from flutterscope.ident.prediction import predict
from flutterscope.ident.siso import matrix_pencil

from tests.ident_simulation import (
    acceptance_run,
    add_noise,
    free_decay,
    samples_of,
    white_force_response,
)

N_REALIZATIONS = 5
NOISE = 0.01
CHECK_EVERY = 25
CLASSICAL_FRACTIONS = np.array([0.55, 0.65, 0.75, 0.85, 0.95, 1.05])
CLASSICAL_LENGTHS = (50, 100, 200, 400, 800, 1600, 3200, 6400)
#: Matrix-pencil order: the section's 8 states, so the lag roots do not bias the modes.
CLASSICAL_ORDER = 8


def converged_step(steps: np.ndarray, errors: np.ndarray) -> float:
    """First step from which every later error is within 1 % (inf if never)."""
    outside = np.flatnonzero(np.abs(errors) >= 0.01)
    if len(outside) == 0:
        return float(steps[0])
    if outside[-1] == len(errors) - 1:
        return float("inf")
    return float(steps[outside[-1] + 1])


def single_run(run, seed: int) -> float:
    section, flutter, dt, condition = run.section, run.flutter, run.dt, run.condition
    n_samples = run.n_samples(20)
    rng = np.random.default_rng(seed)
    signals = white_force_response(section, run.run_pressure, dt, rng, 1, n_samples)
    samples = samples_of(add_noise(signals, NOISE, rng), dt)
    grid = np.linspace(0.0, 1.5 * flutter, 16)
    model = RationalModel().reset(condition)
    steps, errors = [], []
    for stop in range(CHECK_EVERY, n_samples + 1, CHECK_EVERY):
        model.update(samples[stop - CHECK_EVERY : stop])
        if not model.identifiable_:
            continue
        prediction = predict(model, condition, grid, uncertainty=False)
        if prediction.flutter_dynamic_pressure is None:
            error = np.inf
        else:
            error = prediction.flutter_dynamic_pressure / flutter - 1
        steps.append(stop)
        errors.append(error)
    return converged_step(np.array(steps), np.array(errors))


def flutter_branch(section, pressure: float) -> int:
    """Index (by frequency) of the least-damped oscillatory root at ``pressure``."""
    roots = section.structural_eigenvalues(pressure)
    return int(np.argmin(-roots.real / np.abs(roots)))


def classical(section, flutter, seed: int) -> float:
    pressures = CLASSICAL_FRACTIONS * flutter
    branch = flutter_branch(section, pressures[-1])
    rng = np.random.default_rng(seed)
    dt = 2 * np.pi / section.structural_eigenvalues(pressures[0]).imag.max() / 40
    longest = max(CLASSICAL_LENGTHS)
    pitch = [free_decay(section, pressure, dt, longest)["q"][0, :, 1] for pressure in pressures]
    errors = []
    for length in CLASSICAL_LENGTHS:
        damping = []
        for signal in pitch:
            record = signal[:length]
            noisy = record + NOISE * np.sqrt(np.mean(record**2)) * rng.standard_normal(length)
            try:
                estimate = matrix_pencil(noisy, dt, 2, order=CLASSICAL_ORDER)
                damping.append(estimate.damping_ratio[branch])
            except ValueError:  # too short to show two oscillatory modes
                damping.append(np.nan)
        if np.any(np.isnan(damping)):
            errors.append(np.inf)
            continue
        # Quadratic through the last three dampings; its zero between the last two runs.
        roots = np.roots(np.polyfit(CLASSICAL_FRACTIONS[-3:], damping[-3:], 2))
        real = roots[np.isreal(roots)].real
        candidates = real[(real > CLASSICAL_FRACTIONS[-2]) & (real < CLASSICAL_FRACTIONS[-1])]
        errors.append(candidates.min() - 1 if len(candidates) else np.inf)
    # Shortest length within 1 % at it and at twice it: long records of decayed (or grown)
    # responses are mostly noise (or far from linear), so "every longer length" is too strict.
    within = np.abs(np.array(errors)) < 0.01
    for index in range(len(CLASSICAL_LENGTHS) - 1):
        if within[index] and within[index + 1]:
            return float(CLASSICAL_LENGTHS[index])
    return float("inf")


def main() -> None:
    run = acceptance_run()
    single = [single_run(run, seed) for seed in range(N_REALIZATIONS)]
    per_run = [classical(run.section, run.flutter, seed) for seed in range(N_REALIZATIONS)]
    n_runs = len(CLASSICAL_FRACTIONS)
    single_median = np.median(single)
    print("| approach | steps to 1 % (median of 5) | all realizations |")
    print("|---|---|---|")
    print(f"| (a) one run, rational model, online | {single_median:,.0f} | "
          f"{', '.join(f'{s:,.0f}' for s in single)} |")
    print(f"| (b) {n_runs} runs, matrix pencil + quadratic | {n_runs * np.median(per_run):,.0f} "
          f"| {', '.join(f'{n_runs * s:,.0f}' for s in per_run)} |")
    print(f"| (b) counting only the 3 runs it fits | {3 * np.median(per_run):,.0f} | |")
    ratio_all = n_runs * np.median(per_run) / single_median
    ratio_used = 3 * np.median(per_run) / single_median
    print(f"| ratio (b) / (a), 6 runs / 3 runs | {ratio_all:.1f} x / {ratio_used:.1f} x | |")


if __name__ == "__main__":
    main()
