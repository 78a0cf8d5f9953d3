"""Cost of one prediction of a run's tracker (the STOP decision's main cost), against a
baseline revision.

:func:`~flutterscope.ident.prediction.predict` as the tracker calls it (its grid of 41
points to 4 times the run's dynamic pressure, the intervals with the damping bands), on
the estimator the tracker holds:

- Jones' section (``bench_service``'s run, seed 0) at the tracker's stop decision;
- the 4-mode bench case (``bench_service.four_mode_run``: two Jones sections side by side)
  after 3,000 samples.

Baseline: the same measurement in a ``git worktree`` of ``--baseline REV`` (default: where
this branch left main, :func:`bench.baseline.baseline_revision`; ``e1ab245`` is main before
the batched sweep), in its own process, alternating with this tree's, each figure the best
of :data:`REPEATS` timings of the process's CPU time (one BLAS thread: the machine is
shared). Both trees' predictions are compared (largest relative difference of
the flutter point, the damping ratios and frequencies of the grid, the modes at the run),
and ``bench_service.decision_cpu`` (the tracker's CPU time up to its decision: the
predictions, the lag-root estimates, the identification) is given for seeds 0, 1, 2 from
both, the best of 3 in each process.
"""

from __future__ import annotations

import inspect
import os

import numpy as np

from bench.baseline import Trees, baseline_revision, parse_baseline

REPEATS = 7
ROUNDS = 2


def _measure() -> None:
    """In a subprocess of either tree: print the figures as JSON."""
    import json
    import os
    import time

    import numpy as np
    from flutterscope.ident.prediction import predict
    from flutterscope.online.estimator_setup import import_numerics
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    from bench.bench_service import _jones_simulation, decision_cpu, four_mode_run

    import_numerics()

    def fed(tracker, blocks, stop_at_decision):
        for step, q, qdot, force, qddot, dt in blocks:
            tracker.add_samples(step, step * dt, q, qdot, force, qddot)
            if stop_at_decision and tracker.monitor_.converged_:
                break
        return tracker

    def jones_blocks():
        simulation = _jones_simulation("cpu", 0)
        for first, chunk in simulation.chunks():
            for start in range(0, chunk.n_steps, 25):
                end = min(chunk.n_steps, start + 25)
                yield (np.arange(first + start, first + end), chunk.q[start:end],
                       chunk.qdot[start:end], chunk.force[start:end], chunk.qddot[start:end],
                       simulation.dt)

    def four_blocks(info, arrays):
        q, qdot, qddot, force = arrays
        for start in range(0, len(q), 25):
            step = np.arange(start, start + 25)
            yield step, q[step], qdot[step], force[step], qddot[step], info.dt

    simulation = _jones_simulation("cpu", 0)
    jones = fed(RunTracker(run_description(simulation.info)), jones_blocks(), True)
    info, arrays = four_mode_run(3000)
    four = fed(RunTracker(run_description(info)), four_blocks(info, arrays), False)
    figures = {}
    for name, tracker, calls in (("jones", jones, 10), ("four", four, 4)):
        arguments = (tracker._estimator, tracker.run.condition, tracker.grid)
        prediction = predict(*arguments)
        best = float("inf")
        for _ in range(int(os.environ["REPEATS"])):
            started = time.process_time()
            for _ in range(calls):
                predict(*arguments)
            best = min(best, (time.process_time() - started) / calls)
        figures[name] = dict(
            seconds=best, flutter=prediction.flutter_dynamic_pressure,
            damping=prediction.damping_ratio.tolist(),
            frequency=prediction.frequency.tolist(),
            current=(prediction.current_damping_ratio.tolist()
                     + prediction.current_frequency.tolist()))
    figures["decision"] = [min((decision_cpu(seed) for _ in range(3)), key=lambda r: r[1])
                           for seed in (0, 1, 2)]
    print(json.dumps(figures))


def _largest_difference(new: dict, old: dict) -> float:
    """Largest relative difference of the flutter point, the grid's and the run's modes."""
    worst = 0.0
    for key in ("flutter", "damping", "frequency", "current"):
        a, b = np.asarray(new[key], dtype=float), np.asarray(old[key], dtype=float)
        scale = np.maximum(np.abs(b), 1e-12)
        worst = max(worst, float(np.max(np.abs(a - b) / scale)))
    return worst


def main(baseline: str | None = None) -> None:
    """The tables, against ``baseline`` (a git revision; None: :func:`baseline_revision`'s
    default)."""
    revision = baseline_revision(baseline)
    code = inspect.getsource(_measure) + "\n_measure()\n"
    with Trees(revision) as trees:
        print(f"load average at start {os.getloadavg()[0]:.1f}, one BLAS thread, best of "
              f"{REPEATS} per round, {ROUNDS} rounds alternating")
        rounds = {"new": [], "old": []}
        for _ in range(ROUNDS):
            for name, tree in (("old", "baseline"), ("new", "this tree")):
                rounds[name].append(trees.run_json(tree, code, {"REPEATS": str(REPEATS)}))
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    print()
    print(f"| case | predict, {revision} [ms] | predict, this tree [ms] | ratio | "
          "largest relative difference |")
    print("|---|---|---|---|---|")
    for case, label in (("jones", "Jones section at its decision"),
                        ("four", "4-mode bench case, 3,000 samples")):
        old = min(r[case]["seconds"] for r in rounds["old"])
        new = min(r[case]["seconds"] for r in rounds["new"])
        difference = _largest_difference(rounds["new"][0][case], rounds["old"][0][case])
        print(f"| {label} | {1e3 * old:.2f} | {1e3 * new:.2f} | {old / new:.2f} | "
              f"{difference:.1e} |")
    print()
    print(f"| seed | decision step | decision_cpu, {revision} [s] | this tree [s] | ratio |")
    print("|---|---|---|---|---|")
    for seed in range(3):
        old = min(r["decision"][seed][1] for r in rounds["old"])
        new = min(r["decision"][seed][1] for r in rounds["new"])
        steps = {r["decision"][seed][0] for r in rounds["old"] + rounds["new"]}
        print(f"| {seed} | {', '.join(map(str, sorted(steps)))} | {old:.3f} | {new:.3f} | "
              f"{old / new:.2f} |")


if __name__ == "__main__":
    main(parse_baseline("python -m bench.bench_prediction", __doc__.split("\n\n")[0]))
