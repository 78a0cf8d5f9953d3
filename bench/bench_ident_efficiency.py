"""Data efficiency: simulated steps to the flutter dynamic pressure within 1 %.

Two truth systems, simulated exactly, 40 samples per period of the fastest mode at the
run's dynamic pressure, with 1 % Gaussian noise on every channel and without noise (as a
flow solver's own output), ``N_REALIZATIONS`` (10) realizations (median reported). Errors
are absolute relative errors of the flutter dynamic pressure where the approach stopped;
where it never got within 1 % ("never"), at the end of the run (20 or 60 slowest periods) or
of the failed search.

- ``jones``: the Jones typical section (2 modes, exact Roger aerodynamics, 2 lags).
- ``bah``: four elastic modes of the BAH wing (2.45-14.5 Hz) with a Roger fit of its Nastran
  QHH as exact aerodynamics (flutterscope's default fit with 3 roots, flutter-matched;
  ``tests.reference_systems.bah_section`` says which modes were dropped and why). Its
  flutter branch is a hump mode: damping rises from 1.6 % at half the flutter dynamic
  pressure to 1.7 % at 0.6-0.7 of it and falls to zero only in the last 30 %.

(a) This method: one run at 50 % of the exact flutter dynamic pressure with random force
    on every mode, the DEFAULT rational model updated per sample.
    - oracle: predicting every 25 samples, the first step after which every later prediction
      (up to 20 slowest periods) stays within 1 %;
    - no oracle: the service's own stop decision (``RunTracker`` with its
      ``ConvergenceMonitor``, tolerance 1 %, window 5 and the last half of the samples), at
      the service's default prediction schedule (25 to 500 samples apart, growing by 1/8 of
      the samples taken) and, with ``--predict-growth 0``, every 500 (the default before
      the schedule grew), 100 and 25 (a flow solver's: a prediction costs less than one of
      its steps); steps at the stop and the error there (a stop outside 1 % is counted).
    - not the default, for comparison: the oracle with ``--prefilter``, with two starting
      roots and with ``--instruments``; the stop decision with ``--instruments``, and every
      25 with ``--window-fraction 0`` (the last 5 predictions alone, the rule before the
      window spanned the last half).
(b) The classical approach, as an engineer who does not know the answer runs it: free-decay
    runs (released from rest at a displacement of every mode), one sensor signal (Jones:
    pitch; BAH: the sum of the modal displacements), every mode's damping fitted per run by
    the matrix pencil of order ``2 n_modes + 4`` (a margin for the lag states, not their
    number), branches tracked from run to run by nearest frequency. The search starts where
    (a) runs (50 %), steps the dynamic pressure up by 20 % per run until a branch's damping is
    negative, then refines by regula falsi (Illinois) on that branch until two successive
    zero estimates agree to 1 %. The number of runs comes from that search. Per-run length:
    - oracle: one length L for every run of a search, the shortest of a sqrt(2) grid for which
      the whole search lands within 1 % at L and at 2L; counted as runs x L;
    - no oracle, fixed: 4 periods of the slowest structural mode (at zero dynamic pressure);
    - no oracle, adaptive: each run grows by one slowest period (from 2, up to 16) until the
      least-damped mode's damping ratio fitted on the first half and on the whole record
      agree within 0.001.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from flutterscope.cli.tracker_options import prediction_cadence
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.siso import matrix_pencil
from flutterscope.model.statespace import modal_properties
from flutterscope.online.records import PredictionRecord, RunDescription
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import RunTracker
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from tests.reference_systems import (
    AcceptanceRun,
    acceptance_run,
    add_noise,
    bah_section,
    condition_prefilter_cutoff,
    modal_roots,
    released_decay,
    run_setting,
    samples_of,
    white_force_response,
)

N_REALIZATIONS = 10
#: Realizations run side by side (each single-threaded: set OPENBLAS_NUM_THREADS=1).
WORKERS = min(4, os.cpu_count() or 1)
#: 1 % on every channel (the acceptance setting); none, as a flow solver's own output.
NOISE_LEVELS = (0.01, 0.0)
TOLERANCE = 0.01
CHECK_EVERY = 25
#: Length of the single run [slowest periods]: the oracle looks this far for "stays within";
#: the service's stop decision may use up to MONITOR_PERIODS (its window needs 5 predictions).
ONLINE_PERIODS = 20
MONITOR_PERIODS = 60
#: The model option that lowers the errors-in-variables bias, in an extra row (not the
#: default): `--prefilter`'s multiple of the structure's highest frequency (M, D, K).
PREFILTER_RATIO = 3.0
#: Another extra row: the lag estimate started from two roots (the default starts from
#: three, (0.05, 0.2, 0.6); two was the default start before commit f61f785).
TWO_LAG_START = (0.05, 0.5)
#: Prediction schedules of the service's stop decision, (predict_every, predict_growth):
#: its default, and fixed cadences: the default before the schedule grew, a finer one and a
#: flow solver's (a 4-mode prediction, ~0.01 s, costs less than one CFD step).
DEFAULT_SCHEDULE = "default"
_DEFAULTS = TrackerSettings()  # RunTracker's own
MONITOR_SCHEDULES = {DEFAULT_SCHEDULE: (_DEFAULTS.predict_every, _DEFAULTS.predict_growth),
                     "500": (500, 0.0), "100": (100, 0.0), "25": (25, 0.0)}
START_FRACTION = 0.5
#: The classical search's step: each run at 1.2 times the previous dynamic pressure.
INCREMENT = 0.2
MAX_RUNS = 25
PENCIL_MARGIN = 4
LENGTH_GRID = np.unique(np.round(50 * 2 ** (np.arange(15) / 2)).astype(int))  # 50 ... 6400
FIXED_PERIODS = 4
ADAPTIVE_PERIODS = (2, 16)
DAMPING_AGREEMENT = 0.001


@dataclass(frozen=True)
class Case:
    """A truth system, its run setting and how the classical search observes it."""

    name: str
    run: AcceptanceRun
    noise: float  # Gaussian noise, relative to each channel's RMS [-]
    release: np.ndarray  # initial displacement of the free-decay runs, shape (n_modes,)
    sensor: np.ndarray  # weights of the modal displacements in the signal, shape (n_modes,)

    @property
    def n_modes(self) -> int:
        return len(self.release)

    @property
    def slowest_structural_period(self) -> float:
        """[s] at zero dynamic pressure: known to the engineer before any run."""
        return 2 * np.pi / modal_roots(self.run.section, 0.0).imag.min()


def cases() -> list[Case]:
    jones, bah = acceptance_run(), run_setting(bah_section(), upper=1e6)
    return [
        Case(name, run, noise, release, sensor)
        for noise in NOISE_LEVELS
        for name, run, release, sensor in (
            ("jones", jones, np.array([0.1, 0.05]), np.array([0.0, 1.0])),
            ("bah", bah, np.full(4, 0.01), np.ones(4)),
        )
    ]


@dataclass(frozen=True)
class Outcome:
    """Steps used and the relative error of the flutter dynamic pressure they gave."""

    steps: float
    error: float
    runs: int = 1


# ---------------------------------------------------------------- (a) the single run

def converged_step(steps: np.ndarray, errors: np.ndarray) -> float:
    """First step from which every later error is within 1 % (inf if never)."""
    outside = np.flatnonzero(~(np.abs(errors) < TOLERANCE))
    if len(outside) == 0:
        return float(steps[0])
    if outside[-1] == len(errors) - 1:
        return float("inf")
    return float(steps[outside[-1] + 1])


def single_run_samples(case: Case, seed: int):
    run = case.run
    rng = np.random.default_rng(seed)
    n_samples = run.n_samples(MONITOR_PERIODS)
    signals = white_force_response(run.section, run.run_pressure, run.dt, rng, 1, n_samples)
    return samples_of(add_noise(signals, case.noise, rng), run.dt)


def single_run_oracle(case: Case, samples, model: RationalModel) -> Outcome:
    run = case.run
    grid = np.linspace(0.0, 1.5 * run.flutter, 16)
    model.reset(run.condition)
    steps, errors = [], []
    for stop in range(CHECK_EVERY, run.n_samples(ONLINE_PERIODS) + 1, CHECK_EVERY):
        model.update(samples[stop - CHECK_EVERY : stop])
        if not model.identifiable_:
            continue
        prediction = predict(model, run.condition, grid, uncertainty=False)
        flutter = prediction.flutter_dynamic_pressure
        steps.append(stop)
        errors.append(np.inf if flutter is None else flutter / run.flutter - 1)
    step = converged_step(np.array(steps), np.array(errors))
    error = errors[steps.index(step)] if np.isfinite(step) else errors[-1]
    return Outcome(step, error)


def single_run_monitor(case: Case, samples, schedule: str, *,
                       instruments: bool = False, window_fraction: float = 0.5) -> Outcome:
    """The service's stop decision with one of :data:`MONITOR_SCHEDULES`; not converged:
    inf steps and the error at the end."""
    run = case.run
    description = RunDescription(
        run_id=case.name, modes=tuple(f"m{i}" for i in range(case.n_modes)),
        condition=run.condition,
    )
    predict_every, predict_growth = MONITOR_SCHEDULES[schedule]
    tracker = RunTracker(description, TrackerSettings(
        predict_every=predict_every, predict_growth=predict_growth, estimate_every=10**9,
        instruments=instruments, window_fraction=window_fraction))
    predictions = []
    # Fed the fewest samples between predictions at a time: the run stops when the service
    # says so.
    for start in range(0, samples.n_samples, CHECK_EVERY):
        block = slice(start, min(start + CHECK_EVERY, samples.n_samples))
        step = np.arange(block.start, block.stop)
        records = tracker.add_samples(step, step * run.dt, samples.q[block], samples.qdot[block],
                                      samples.force[block], samples.qddot[block])
        predictions += [r for r in records if isinstance(r, PredictionRecord)]
        if tracker.monitor_.converged_:
            break
    stop = tracker.monitor_.converged_at_step_
    final = next(p for p in predictions if p.step == stop) if stop is not None else predictions[-1]
    flutter = final.flutter_dynamic_pressure
    error = np.inf if flutter is None else flutter / run.flutter - 1
    return Outcome(float("inf") if stop is None else stop + 1.0, error)


# ---------------------------------------------------------------- (b) the classical search

def damping_ratio(roots: np.ndarray) -> np.ndarray:
    return modal_properties(roots)[1]


class Observer:
    """Free-decay runs of one realization: noisy sensor signal, matrix-pencil modes."""

    def __init__(self, case: Case, seed: int) -> None:
        self.case = case
        self.seed = seed
        self.order = 2 * case.n_modes + PENCIL_MARGIN

    def record(self, pressure: float, n_samples: int) -> np.ndarray:
        """The noise-free sensor signal of a run at ``pressure``, shape (n_samples,)."""
        run = self.case.run
        q = released_decay(run.section, pressure, run.dt, n_samples, self.case.release)["q"][0]
        return q @ self.case.sensor

    def noisy(self, signal: np.ndarray, index: int) -> np.ndarray:
        # One noise sequence per run: a shorter record sees a prefix of the same noise.
        unit = np.random.default_rng([self.seed, index]).standard_normal(len(signal))
        return signal + self.case.noise * np.sqrt(np.mean(signal**2)) * unit

    def modes(self, signal: np.ndarray, index: int) -> np.ndarray | None:
        """Oscillatory roots fitted to the noisy prefix ``signal`` [1/s]; None if too short."""
        try:
            estimate = matrix_pencil(self.noisy(signal, index), self.case.run.dt,
                                     self.case.n_modes, order=self.order)
        except ValueError:  # too short to show every mode
            return None
        return estimate.eigenvalue


def fixed_length(length: int):
    """Per-run rule: every run ``length`` samples."""
    def measure(observer: Observer, pressure: float, index: int):
        roots = observer.modes(observer.record(pressure, length), index)
        return roots, length
    return measure


def adaptive_length(observer: Observer, pressure: float, index: int):
    """Per-run rule: grow by one slowest period until half and whole agree on the damping."""
    period = int(round(observer.case.slowest_structural_period / observer.case.run.dt))
    low, high = ADAPTIVE_PERIODS
    signal = observer.record(pressure, high * period)
    roots = None
    for periods in range(low, high + 1):
        length = periods * period
        whole = observer.modes(signal[:length], index)
        half = observer.modes(signal[: length // 2], index)
        if whole is None or half is None:
            continue
        roots = whole
        least = np.argmin(damping_ratio(whole))
        nearest = np.argmin(np.abs(half.imag - whole[least].imag))
        if abs(damping_ratio(half)[nearest] - damping_ratio(whole)[least]) <= DAMPING_AGREEMENT:
            return whole, length
    return roots, high * period


def periods_length(observer: Observer, pressure: float, index: int):
    period = observer.case.slowest_structural_period / observer.case.run.dt
    return fixed_length(int(round(FIXED_PERIODS * period)))(observer, pressure, index)


def match(previous: np.ndarray, roots: np.ndarray) -> np.ndarray:
    """``roots`` reordered to follow ``previous`` branch by branch (nearest frequency)."""
    rows, columns = linear_sum_assignment(
        np.abs(previous.imag[:, None] - roots.imag[None, :]) / previous.imag[:, None]
    )
    return roots[columns[np.argsort(rows)]]


def zero_crossing(low: tuple[float, float], high: tuple[float, float]) -> float:
    """Linear zero between ``(pressure, damping)`` points of opposite sign."""
    (p0, z0), (p1, z1) = low, high
    return p0 - z0 * (p1 - p0) / (z1 - z0)


def classical_search(observer: Observer, measure) -> Outcome:
    """Step up by ``INCREMENT`` until a branch goes unstable, then regula falsi to 1 %."""
    flutter = observer.case.run.flutter
    steps, index = 0, 0
    pressure = START_FRACTION * flutter
    history: list[tuple[float, np.ndarray]] = []
    failed = lambda: Outcome(steps, np.inf, index)  # noqa: E731
    # Bracketing sweep.
    while True:
        if index == MAX_RUNS:
            return failed()
        roots, used = measure(observer, pressure, index)
        steps, index = steps + used, index + 1
        if roots is None:
            return failed()
        if history:
            roots = match(history[-1][1], roots)
        history.append((pressure, roots))
        damping = damping_ratio(roots)
        if np.any(damping < 0):
            break
        pressure *= 1 + INCREMENT
    if len(history) == 1:
        return failed()  # unstable at the first guess: this search never steps down
    branch = int(np.argmin(damping))
    (p_low, roots_low), (p_high, roots_high) = history[-2], history[-1]
    low = [p_low, damping_ratio(roots_low)[branch], roots_low[branch]]
    high = [p_high, damping_ratio(roots_high)[branch], roots_high[branch]]
    estimate = zero_crossing(low[:2], high[:2])
    kept = None  # which end was kept last (Illinois: halve its damping when kept twice)
    while index < MAX_RUNS:
        roots, used = measure(observer, estimate, index)
        steps, index = steps + used, index + 1
        if roots is None:
            return failed()
        nearer = low if abs(estimate - low[0]) < abs(estimate - high[0]) else high
        root = roots[np.argmin(np.abs(roots.imag - nearer[2].imag))]
        point = [estimate, damping_ratio(root), root]
        if point[1] > 0:
            low = point
            if kept == "high":
                high[1] /= 2
            kept = "high"
        else:
            high = point
            if kept == "low":
                low[1] /= 2
            kept = "low"
        new = zero_crossing(low[:2], high[:2])
        if abs(new - estimate) <= TOLERANCE * abs(new):
            return Outcome(steps, new / flutter - 1, index)
        estimate = new
    return failed()


def classical_oracle(observer: Observer) -> Outcome:
    """Shortest L of the grid whose search lands within 1 % at L and at 2L: runs x L."""
    results: dict[int, Outcome] = {}

    def at(position: int) -> Outcome:
        if position not in results:
            results[position] = classical_search(observer, fixed_length(LENGTH_GRID[position]))
        return results[position]

    for position in range(len(LENGTH_GRID) - 2):
        if abs(at(position).error) < TOLERANCE and abs(at(position + 2).error) < TOLERANCE:
            return at(position)
    return Outcome(np.inf, np.inf, 0)


# ---------------------------------------------------------------- report

def median(values) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


def steps_text(value: float) -> str:
    return "never" if not np.isfinite(value) else f"{value:,.0f}"


def error_text(outcomes: list[Outcome]) -> str:
    errors = np.array([o.error for o in outcomes])
    if not np.all(np.isfinite(errors)):
        finite = errors[np.isfinite(errors)]
        worst = f"{100 * np.max(np.abs(finite)):.2f} %" if finite.size else "-"
        return f"{np.sum(~np.isfinite(errors))} failed; worst other {worst}"
    return f"{100 * np.median(np.abs(errors)):.2f} % / {100 * np.max(np.abs(errors)):.2f} %"


def steps_median(outcomes: list[Outcome]) -> float:
    return median([o.steps for o in outcomes])


def ratio_text(numerator: float, denominator: float) -> str:
    if not np.isfinite(denominator):
        return "- ((a) never)"
    if not np.isfinite(numerator):
        return "- ((b) never)"
    return f"{numerator / denominator:.1f} x"


def false_stops(outcomes: list[Outcome]) -> str:
    """`` (k of n stopped outside 1 %)`` when the stop decision fired on a wrong answer."""
    wrong = sum(np.isfinite(o.steps) and not abs(o.error) <= TOLERANCE for o in outcomes)
    return f" ({wrong} of {len(outcomes)} stopped outside 1 %)" if wrong else ""


def labels() -> dict[str, str]:
    return {
        "a_oracle": "(a) oracle: within 1 % and staying, predicting every 25",
        "a_prefilter": f"(a) oracle, NOT the default: --prefilter {PREFILTER_RATIO:g} (x the "
                       "highest structural frequency)",
        "a_two_lags": "(a) oracle, NOT the default: two starting roots "
                      f"{TWO_LAG_START}",
        "a_instruments": "(a) oracle, NOT the default: --instruments",
        **{f"a_monitor_{schedule}": (
            f"(a) service stop decision, the defaults: predictions {prediction_cadence(_DEFAULTS)}"
            if schedule == DEFAULT_SCHEDULE else
            f"(a) service stop decision, NOT the default: --predict-growth 0, predicting "
            f"every {schedule}") for schedule in MONITOR_SCHEDULES},
        "a_monitor_instruments": "(a) service stop decision, NOT the default: --instruments",
        "a_monitor_count": "(a) service stop decision, NOT the default: --window-fraction 0 "
                           "(the last 5 predictions alone), --predict-growth 0, predicting "
                           "every 25",
        "b_oracle": "(b) oracle: search, one L per search, runs x L",
        "b_periods": f"(b) search, {FIXED_PERIODS} slowest periods per run",
        "b_adaptive": "(b) search, each run grown until half and whole agree",
    }


def print_case(name: str, entries: list[tuple[Case, dict[str, list[Outcome]]]]) -> None:
    """One table for a truth system: steps and errors per approach at each noise level."""
    run = entries[0][0].run
    print(f"\n**{name}** ({entries[0][0].n_modes} modes, exact flutter q {run.flutter:.6g} Pa, "
          f"dt {run.dt:.4g} s, {run.slowest_period / run.dt:.0f} samples per slowest period "
          f"at the run; median of {N_REALIZATIONS}, (runs) of (b) per realization)\n")
    header = " | ".join(f"{100 * case.noise:g} % noise: steps | error median / worst"
                        for case, _ in entries)
    print(f"| approach | {header} |")
    print("|---|" + "---|---|" * len(entries))
    for key, label in labels().items():
        if not any(key in table for _, table in entries):
            continue
        cells = []
        for _, table in entries:
            if key not in table:
                cells += ["", ""]
                continue
            outcomes = table[key]
            runs = f" ({', '.join(str(o.runs) for o in outcomes)})" if key[0] == "b" else ""
            cells += [steps_text(steps_median(outcomes)) + runs, error_text(outcomes)]
        print(f"| {label} | {' | '.join(cells)} |")
    print()
    for case, table in entries:
        steps = {key: steps_median(outcomes) for key, outcomes in table.items()}
        stops = "; ".join(
            f"{'the defaults' if schedule == DEFAULT_SCHEDULE else f'every {schedule}'}: "
            f"{FIXED_PERIODS} periods "
            f"{ratio_text(steps['b_periods'], steps[f'a_monitor_{schedule}'])}, grown runs "
            f"{ratio_text(steps['b_adaptive'], steps[f'a_monitor_{schedule}'])}"
            for schedule in MONITOR_SCHEDULES
        )
        print(f"- {100 * case.noise:g} % noise, ratio (b) / (a): oracles "
              f"{ratio_text(steps['b_oracle'], steps['a_oracle'])}; no oracle, against the "
              f"service's stop predicting {stops}")
        wrong = "; ".join(f"{key}{false_stops(table[key]) or ' none'}" for key in table
                          if key.startswith("a_monitor"))
        print(f"- {100 * case.noise:g} % noise, stops outside 1 %: {wrong}")
    print("\nper realization (steps):\n")
    for case, table in entries:
        for key, outcomes in table.items():
            print(f"- {100 * case.noise:g} % noise, {key}: "
                  f"{', '.join(steps_text(o.steps) for o in outcomes)}")


def realization(case: Case, seed: int) -> dict[str, Outcome]:
    """Every approach on one noise realization of one case."""
    samples = single_run_samples(case, seed)
    observer = Observer(case, seed)
    condition = case.run.condition
    cutoff = condition_prefilter_cutoff(condition, PREFILTER_RATIO)
    found = {
        "a_oracle": single_run_oracle(case, samples, RationalModel()),
        "a_prefilter": single_run_oracle(case, samples, RationalModel(prefilter_cutoff=cutoff)),
        "a_two_lags": single_run_oracle(case, samples, RationalModel(lags=TWO_LAG_START)),
        "a_instruments": single_run_oracle(
            case, samples, RationalModel(regression="instrumental_variables")),
        **{f"a_monitor_{schedule}": single_run_monitor(case, samples, schedule)
           for schedule in MONITOR_SCHEDULES},
        "a_monitor_instruments": single_run_monitor(case, samples, DEFAULT_SCHEDULE,
                                                    instruments=True),
        "a_monitor_count": single_run_monitor(case, samples, "25", window_fraction=0.0),
        "b_oracle": classical_oracle(observer),
        "b_periods": classical_search(observer, periods_length),
        "b_adaptive": classical_search(observer, adaptive_length),
    }
    return found


def main() -> None:
    all_cases = cases()
    jobs = {(index, seed): None for index in range(len(all_cases))
            for seed in range(N_REALIZATIONS)}
    with ProcessPoolExecutor(max_workers=WORKERS) as pool:
        futures = {pool.submit(realization, all_cases[index], seed): (index, seed)
                   for index, seed in jobs}
        for future in tqdm(as_completed(futures), total=len(futures), desc="realizations",
                           leave=False):
            jobs[futures[future]] = future.result()
    results = [
        {key: [jobs[index, seed][key] for seed in range(N_REALIZATIONS)]
         for key in jobs[index, 0]}
        for index in range(len(all_cases))
    ]
    for name in dict.fromkeys(case.name for case in all_cases):
        print_case(name, [(case, table) for case, table in zip(all_cases, results, strict=True)
                          if case.name == name])


if __name__ == "__main__":
    main()
