"""What the lag-root estimates cost the online service, against a baseline revision.

- The Jones decisions (:func:`bench.bench_service.decision_cpu`, seeds 0-7): the CPU of
  the lag-root estimates with the rebuild after each (:func:`timed_estimates`) and of the
  whole decision, summed over the seeds, with the decision steps.
- Identification only with 8 runs, offline: the CPU of 8 trackers each fed the 7,500
  samples of :func:`bench.bench_service.four_mode_run` (the throughput table's 8-run row
  without zenoh), with estimated and with fixed roots, and the estimates' share.

Each tree (this one and a git worktree of the baseline: :class:`bench.baseline.Trees`) in a
process of its own, alternately round by round, one BLAS thread; the ratios take each
tree's best round. Then, in this tree alone, where the estimates' residual evaluations go:
by start (the first estimate, from the roots in use, from the configured roots) and by fit
(the start's own, the refit after a drop, the refit from a merged pair split), and what the
decisions, the early-stopping runs and the 8 trackers cost and give with one protection of
docs/method.md §5.3 left out (:data:`LEVERS`: levers measured, not taken).
"""

from __future__ import annotations

import os
import time
from collections import Counter
from contextlib import contextmanager

import numpy as np

#: Jones seeds of the decisions.
SEEDS = tuple(range(8))
#: Runs and samples a run of the offline identification-only row.
N_RUNS, N_SAMPLES = 8, 7_500
#: Samples handed to a tracker per call in that row (the service takes what has arrived).
BLOCK = 250
ROUNDS = 5

#: Each tree's :func:`figures` as JSON, run in the tree's package with this tree's bench.
_FIGURES = ("import json\nfrom bench.bench_ident_lagcost import figures\n"
            "print(json.dumps(figures()))\n")


@contextmanager
def timed_estimates():
    """Each lag-root estimate with the rebuild after it (``RationalModel.
    _estimate_and_rebuild``) timed while inside: yields the list of their CPU seconds."""
    import flutterscope.ident.rational as rational

    rebuild, spent = rational.RationalModel._estimate_and_rebuild, []

    def timed(model) -> None:
        started = time.process_time()
        rebuild(model)
        spent.append(time.process_time() - started)

    rational.RationalModel._estimate_and_rebuild = timed
    try:
        yield spent
    finally:
        rational.RationalModel._estimate_and_rebuild = rebuild


def identification_cpu(*, fixed: bool, arrays=None) -> tuple[float, float]:
    """(CPU seconds of :data:`N_RUNS` trackers fed :data:`N_SAMPLES` samples of the 4-mode
    run each in blocks of :data:`BLOCK`, identification only; the lag estimates' share of
    it, with their rebuilds: :func:`timed_estimates`), estimated roots or the default's
    starting roots kept ``fixed``."""
    from flutterscope.online.settings import TrackerSettings
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    from bench.bench_service import IDENTIFICATION_ONLY, LAG_SETTINGS, four_mode_run

    info, (q, qdot, qddot, force) = arrays or four_mode_run(N_SAMPLES)
    lag_options = dict(LAG_SETTINGS)["fixed 0.05,0.2,0.6"] if fixed else {}
    settings = TrackerSettings(**IDENTIFICATION_ONLY, **lag_options)
    total = 0.0
    with timed_estimates() as spent:
        for _ in range(N_RUNS):
            tracker = RunTracker(run_description(info), settings)
            started = time.process_time()
            for start in range(0, N_SAMPLES, BLOCK):
                step = np.arange(start, min(N_SAMPLES, start + BLOCK))
                tracker.add_samples(step, step * info.dt, q[step], qdot[step], force[step],
                                    qddot[step])
            total += time.process_time() - started
    return total, sum(spent)


def figures() -> dict:
    """This process's package: the decisions' and the identification row's figures."""
    from bench.bench_service import decision_cpu, four_mode_run

    with timed_estimates() as spent:
        decisions = [decision_cpu(seed) for seed in SEEDS]
    arrays = four_mode_run(N_SAMPLES)
    estimated, estimates = identification_cpu(fixed=False, arrays=arrays)
    fixed, _ = identification_cpu(fixed=True, arrays=arrays)
    return {"estimates": len(spent), "lag_cpu": sum(spent),
            "decision_cpu": sum(cpu for _, cpu in decisions),
            "steps": [step for step, _ in decisions],
            "identification_cpu": estimated, "identification_lag_cpu": estimates,
            "identification_fixed_cpu": fixed}


def comparison_table(revision: str) -> None:
    """:func:`figures` of a worktree of ``revision`` and of this tree, :data:`ROUNDS` rounds
    alternately."""
    from bench.baseline import Trees

    with Trees(revision) as trees:
        rounds = {name: [] for name in trees.names}
        for index in range(ROUNDS):
            load = os.getloadavg()[0]
            for name in trees.names:
                rounds[name].append(trees.run_json(name, _FIGURES, bench_tree="this tree"))
            print(f"round {index + 1}: load average {load:.1f} at its start", flush=True)
    before, after = rounds["baseline"], rounds["this tree"]
    for name, figures_of in (("baseline", before), ("this tree", after)):
        print(f"{name}: decision steps {figures_of[0]['steps']}, "
              f"{figures_of[0]['estimates']} estimates")
    print()
    print(f"| CPU [s], best of {ROUNDS} (all rounds) | {revision} | this tree | ratio |")
    print("|---|---|---|---|")
    for key, text in (("lag_cpu", "lag-root estimates and rebuilds of the decisions, seeds "
                       f"0-{SEEDS[-1]}"),
                      ("decision_cpu", "the decisions"),
                      ("identification_lag_cpu", f"lag-root estimates and rebuilds of {N_RUNS} "
                       f"trackers x {N_SAMPLES:,} samples"),
                      ("identification_cpu", f"{N_RUNS} trackers x {N_SAMPLES:,} samples, "
                       "estimated roots"),
                      ("identification_fixed_cpu", "the same, fixed roots")):
        old, new = ([each[key] for each in figures_of] for figures_of in (before, after))
        print(f"| {text} | {min(old):.3f} ({' / '.join(f'{v:.3f}' for v in old)}) | "
              f"{min(new):.3f} ({' / '.join(f'{v:.3f}' for v in new)}) | "
              f"{min(old) / min(new):.2f} |")


@contextmanager
def counted_evaluations():
    """Residual evaluations of every lag-root estimate while inside, counted by start and
    fit: yields a Counter of ``(start, fit)``, a start being ``"first estimate"``, ``"roots
    in use"`` or ``"configured roots"``, a fit ``"the start's fit"``, ``"refit after a
    drop"`` or ``"split pair's refit"`` (each its own evaluations, not its refits')."""
    import flutterscope.ident.lags as lags
    import flutterscope.ident.rational as rational

    counts: Counter = Counter()
    estimate, rebuild, inner = (rational.estimate_lags,
                                rational.RationalModel._estimate_and_rebuild, lags._estimate)
    starts: list[str] = []  # the starts of the estimate under way, in call order
    with_start: list[str] = []  # the start of the estimate_lags call under way
    nested: list[int] = []  # evaluations of the refits inside each fit under way

    def rebuilt(model):
        first = model.lag_estimate_ is None
        starts[:] = ["first estimate"] if first else ["roots in use", "configured roots"]
        rebuild(model)

    def started(*args, **options):
        start = starts.pop(0)
        counts[start, "estimates"] += 1
        with_start.append(start)
        try:
            return estimate(*args, **options)
        finally:
            with_start.pop()

    def fitted(problem, initial, bounds, max_evaluations, *, may_split=True,
               needs_every_root=False):
        fit = ("split pair's refit" if needs_every_root else
               "the start's fit" if may_split else "refit after a drop")
        before = problem.n_evaluations
        nested.append(0)
        found = inner(problem, initial, bounds, max_evaluations, may_split=may_split,
                      needs_every_root=needs_every_root)
        spent = problem.n_evaluations - before
        counts[with_start[-1], fit] += spent - nested.pop()
        if nested:
            nested[-1] += spent
        return found

    rational.estimate_lags, lags._estimate = started, fitted
    rational.RationalModel._estimate_and_rebuild = rebuilt
    try:
        yield counts
    finally:
        rational.estimate_lags, lags._estimate = estimate, inner
        rational.RationalModel._estimate_and_rebuild = rebuild


def breakdown_table() -> None:
    """Where the residual evaluations go (:func:`counted_evaluations`): the decisions of
    :data:`SEEDS` and one tracker of the identification row."""
    from bench.bench_service import decision_cpu, four_mode_run

    arrays = four_mode_run(N_SAMPLES)
    cases = {}
    with counted_evaluations() as counts:
        for seed in SEEDS:
            decision_cpu(seed)
        cases[f"Jones decisions, seeds 0-{SEEDS[-1]}"] = Counter(counts)
        counts.clear()
        _one_tracker(arrays)
        cases[f"one 4-mode tracker, {N_SAMPLES:,} samples"] = Counter(counts)
    fits = ("the start's fit", "refit after a drop", "split pair's refit")
    print("| run | start | estimates | " + " | ".join(f"evaluations: {fit}" for fit in fits)
          + " | share of all |")
    print("|---|---|---|" + "---|" * (len(fits) + 1))
    for case, counted in cases.items():
        total = sum(n for (_, fit), n in counted.items() if fit in fits)
        for start in ("first estimate", "roots in use", "configured roots"):
            mine = [counted[start, fit] for fit in fits]
            print(f"| {case} | {start} | {counted[start, 'estimates']} | "
                  + " | ".join(str(n) for n in mine) + f" | {sum(mine) / total:.0%} |")


def _one_tracker(arrays) -> None:
    from flutterscope.online.settings import TrackerSettings
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    from bench.bench_service import IDENTIFICATION_ONLY

    info, (q, qdot, qddot, force) = arrays
    tracker = RunTracker(run_description(info), TrackerSettings(**IDENTIFICATION_ONLY))
    for start in range(0, N_SAMPLES, BLOCK):
        step = np.arange(start, min(N_SAMPLES, start + BLOCK))
        tracker.add_samples(step, step * info.dt, q[step], qdot[step], force[step],
                            qddot[step])


@contextmanager
def lever(name: str):
    """This tree with one protection of the lag-root estimates left out (docs/method.md
    §5.3): ``"as is"``; ``"STARTS_AGREED 1"`` (the restart from the configured roots ends
    after one agreement, not two); ``"no restart"`` (never: every estimate after the first
    from the roots in use alone); ``"no split refit"`` (a merged pair is not split and
    fitted again); ``"first estimate at 2 periods"`` (``lag_estimation_periods=2``, the
    first estimate on twice the samples)."""
    import flutterscope.ident.lags as lags
    import flutterscope.ident.rational as rational

    agreed, split = rational.STARTS_AGREED, lags._split_start
    defaults = rational.RationalModel.__init__.__kwdefaults__
    periods = defaults["lag_estimation_periods"]
    if name == "STARTS_AGREED 1":
        rational.STARTS_AGREED = 1
    elif name == "no restart":
        rational.STARTS_AGREED = 0
    elif name == "no split refit":
        lags._split_start = lambda lags, bounds: None
    elif name == "first estimate at 2 periods":
        defaults["lag_estimation_periods"] = 2.0
    elif name != "as is":
        raise ValueError(f"lever: expected one of {LEVERS}; found {name!r}")
    try:
        yield
    finally:
        rational.STARTS_AGREED, lags._split_start = agreed, split
        defaults["lag_estimation_periods"] = periods


LEVERS = ("as is", "STARTS_AGREED 1", "no restart", "no split refit",
          "first estimate at 2 periods")


def levers_table() -> None:
    """:func:`figures` under each of :data:`LEVERS`, in this process, :data:`ROUNDS`
    rounds alternately (best of each), and the flutter errors of the early-stopping runs
    (:func:`bench.bench_service.early_stopping`, the default settings: Jones seeds 0-2 to
    20,000 steps) at their stop and at the limit."""
    from flutterscope.online.settings import TrackerSettings

    from bench.bench_service import early_stopping

    rounds = {name: [] for name in LEVERS}
    for _ in range(ROUNDS):
        for name in LEVERS:
            with lever(name):
                rounds[name].append(figures())
    print("| lever | decision steps, seeds 0-7 | lag-root estimates' and rebuilds' CPU [s] | "
          "decisions' CPU "
          f"[s] | {N_RUNS} trackers' CPU [s] (estimates') | early stopping, seeds 0-2: "
          "step, flutter error at the stop / at 20,000 steps |")
    print("|---|---|---|---|---|---|")
    for name, runs in rounds.items():
        best = {key: min(run[key] for run in runs) for key in runs[0] if key != "steps"}
        with lever(name):
            stops = early_stopping(TrackerSettings())
        early = "; ".join(f"{used}, {at_stop:+.3f} / {at_end:+.3f} %"
                          for _, used, _, at_stop, at_end in stops)
        print(f"| {name} | {', '.join(map(str, runs[0]['steps']))} | {best['lag_cpu']:.3f} | "
              f"{best['decision_cpu']:.3f} | {best['identification_cpu']:.3f} "
              f"({best['identification_lag_cpu']:.3f}) | {early} |", flush=True)


def main(baseline: str | None = None) -> None:
    from bench.baseline import baseline_revision

    comparison_table(baseline_revision(baseline))
    print()
    breakdown_table()
    print()
    levers_table()


if __name__ == "__main__":
    from bench.baseline import parse_baseline

    main(parse_baseline("python -m bench.bench_ident_lagcost", __doc__.split("\n\n")[0]))
