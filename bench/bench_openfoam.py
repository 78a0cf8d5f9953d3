"""The OpenFOAM wingMotion case that flutters: the classical answer against one-run answers.

The case (``flutterscope openfoam prepare`` with :data:`STRUCTURE`): the tutorial's wing
with its centre of rotation (the elastic axis, where both springs attach) moved from the
quarter chord, where it cannot flutter, to 45 % of the chord, half the mass and moment of
inertia, springs of 60000 N/m and 7130 N m/rad (uncoupled 72.4 and 82 rad/s); wing
refinement 4 (9.5k cells), dt 1e-4 s, 3000 steps per run.

- The classical answer: coupled free-decay runs at :data:`DENSITIES` times run 1's
  (rhoInf 1, 5000 Pa), each mode's frequency and damping by a matrix pencil of the plunge
  and pitch rates together (shared poles; each rate scaled to unit RMS; after
  :data:`TRANSIENT`; every :data:`DECIMATION`-th step; :data:`ORDER` exponentials, which
  absorb the aerodynamic lag states), and the flutter dynamic pressure where the pitch
  branch's damping crosses zero, interpolated linearly between the two runs around it.
- The one-run answer: a forced-motion run at run 1's condition (``--motion multisine``,
  the defaults), identified by the service's tracker (rational model) with the lag roots
  estimated (the service's default) and with them fixed at the estimate's start
  (:data:`FIXED_LAGS`, ``--fixed-lags``) and with the drift term (:data:`DRIFT_TERMS`,
  ``--drift-terms``), predicting every classical run's modes and the
  flutter dynamic pressure, with the flutter interval's half-width against the service's
  convergence tolerance (whether a live service would have stopped the run).
- The other one-run answer, (1) excitation ropes: a coupled run at run 1's condition with
  the ropes' known multisine force on both modes (``--excitation ropes``, the defaults),
  identified the same way from the aerodynamic force.

Runs go one after the other (one solver at a time; about 30 minutes on an idle core). The
cases stay in ``runs/bench_openfoam``; ``--reuse`` analyses the finished cases there again
(``coupled-rho-<ratio>``, ``forced-rho-1``, ``ropes-rho-1``) without running them,
``--resume`` runs only those that did not finish, ``--only NAME`` runs that case alone (no
analysis): several started at once, each in its own session (``setsid``), share a loaded
machine's scheduler (one group per session) as the other sessions do.

    python -m bench.bench_openfoam [--reuse | --resume | --only NAME]
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

import numpy as np
from flutterscope.adapters.openfoam import WingMotionSampler, read_case, sampler
from flutterscope.adapters.openfoam_setup import prepare_case, start_solver
from flutterscope.ident.data import RunCondition
from flutterscope.ident.siso import matrix_pencil
from flutterscope.online.points import predict_points
from flutterscope.online.records import PredictionRecord, RunDescription
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import RunTracker

STRUCTURE = {"rotation_centre": 0.45, "mass_scale": 0.5, "stiffness": (60000.0, 7130.0)}
DENSITIES = (1.0, 2.5, 3.5, 4.0, 6.0)
END_TIME = 0.3
TRANSIENT = 0.02  # [s] of impulsive start left out of the matrix pencil
DECIMATION = 5
ORDER = 8
FOLDER = Path("runs/bench_openfoam")
#: ``--fixed-lags`` of the forced run's first answer (the estimated roots' start).
FIXED_LAGS = (0.05, 0.2, 0.6)
#: ``--drift-terms`` of the third answer (lag roots estimated): a constant force per mode.
DRIFT_TERMS = 1


def finished(case_dir: Path) -> bool:
    """Whether pimpleFoam ran the case to its end (its log's last word)."""
    log = case_dir / "log.pimpleFoam"
    return log.is_file() and log.read_text().rstrip().endswith("End")


def solve(name: str, reuse: bool, **options) -> tuple[Path, float]:
    """A prepared case run to its end, and the solver's wall time [s] (nan when reused)."""
    case_dir = FOLDER / name
    if reuse:
        return case_dir, float("nan")
    shutil.rmtree(case_dir, ignore_errors=True)
    prepare_case(case_dir, end_time=END_TIME, **STRUCTURE, **options)
    started = time.monotonic()
    process = start_solver(case_dir)
    if process.wait() != 0:
        raise RuntimeError(f"pimpleFoam failed in {case_dir} (see its log.pimpleFoam)")
    return case_dir, time.monotonic() - started


def pencil(case_dir: Path):
    """Matrix pencil of the plunge and pitch rates of a coupled run (module docstring)."""
    case = read_case(case_dir)
    rows = WingMotionSampler(case_dir, case).poll()
    kept = [row.qdot for row in rows if row.time > TRANSIENT][::DECIMATION]
    rates = np.array(kept)
    return matrix_pencil(rates / rates.std(axis=0), DECIMATION * case.time_step, 2, order=ORDER)


def track(case_dir: Path, **options):
    """The service's tracker (``options``) fed the whole run: it, its records, the steps."""
    case = read_case(case_dir)
    rows = sampler(case_dir, case).poll()
    condition = RunCondition(
        dynamic_pressure=case.dynamic_pressure, velocity=case.velocity, density=case.density,
        reference_length=case.reference_length, mass=case.mass, damping=case.damping,
        stiffness=case.stiffness, dt=case.time_step,
    )  # fmt: skip
    tracker = RunTracker(
        RunDescription(run_id=case_dir.name, modes=case.modes, condition=condition,
                       forced_motion=case.forced_motion),
        TrackerSettings(grid_max_ratio=1.25 * max(DENSITIES), **options),
    )
    steps = np.arange(len(rows))
    qddot = None if rows[0].qddot is None else np.array([row.qddot for row in rows])
    records = tracker.add_samples(
        steps, np.array([row.time for row in rows]), np.array([row.q for row in rows]),
        np.array([row.qdot for row in rows]), np.array([row.force for row in rows]), qddot,
    )  # fmt: skip
    return tracker, records, len(rows)


def flutter_by_interpolation(dynamic_pressure: np.ndarray, damping: np.ndarray) -> float | None:
    """Where the least damped branch crosses zero, linear between the bracketing runs [Pa]."""
    least = damping.min(axis=1)
    for index in range(1, least.size):
        if least[index - 1] > 0 >= least[index]:
            low, high = least[index - 1], least[index]
            share = low / (low - high)
            return float(dynamic_pressure[index - 1]
                         + share * (dynamic_pressure[index] - dynamic_pressure[index - 1]))
    return None


def predicted_rows(tracker, estimator, pressures: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frequency and damping predicted at ``pressures``, shape (n_points, 2), by frequency."""
    points = predict_points(estimator, tracker.run.condition, tracker.grid, pressures)
    frequency = np.array([point.frequency for point in points])
    damping = np.array([point.damping_ratio for point in points])
    order = np.argsort(frequency, axis=1)
    return (np.take_along_axis(frequency, order, axis=1),
            np.take_along_axis(damping, order, axis=1))


#: Every run of the bench: its case name and ``prepare_case`` options.
RUNS = {**{f"coupled-rho-{ratio:g}": {"rho_inf": ratio} for ratio in DENSITIES},
        "forced-rho-1": {"motion": "multisine"}, "ropes-rho-1": {"excitation": "ropes"}}


def one_run_answers(case_dir: Path, label: str) -> list:
    """The tracker's answers from one run at run 1's condition, with the lag roots estimated,
    fixed (:data:`FIXED_LAGS`) and estimated with the drift term (:data:`DRIFT_TERMS`), over
    all steps and at convergence: ``(label, tracker,
    estimator, steps, flutter dynamic pressure)`` each; the flutter interval printed."""
    answers = []
    for kind, options in (("estimated lags (default)", {}),
                          ("fixed lags", {"fixed_lags": FIXED_LAGS}),
                          (f"drift term ({DRIFT_TERMS})", {"drift_terms": DRIFT_TERMS})):
        tracker, records, n_rows = track(case_dir, **options)
        final = tracker.finish()
        converged = tracker.monitor_.converged_at_step_
        answers.append((f"{label}, {kind}, all steps", tracker, tracker.estimator_, n_rows,
                        final.flutter_dynamic_pressure))
        if final.flutter_interval is not None:
            low, high = final.flutter_interval
            half_width = 0.5 * (high - low) / final.flutter_dynamic_pressure
            print(f"{label}, {kind}: flutter interval [{low:.0f}, {high:.0f}] Pa, half-width "
                  f"{100 * half_width:.2f} % (tolerance {100 * tracker.settings.tolerance:g} "
                  f"%); converged at step {converged}; lag roots in use "
                  f"{np.round(tracker.estimator_.lags_, 4).tolist()}")
        if converged is not None:  # the answer the service stopped the run on
            at = next(record for record in records
                      if isinstance(record, PredictionRecord) and record.step == converged)
            answers.append((f"{label}, {kind}, at convergence", tracker,
                            tracker.converged_estimator_, converged + 1,
                            at.flutter_dynamic_pressure))
    return answers


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--reuse", action="store_true", help="analyse the finished cases again")
    group.add_argument("--resume", action="store_true",
                       help="run only the cases that did not finish, then analyse them all")
    group.add_argument("--only", choices=sorted(RUNS), help="run this case alone, no analysis")
    args = parser.parse_args()
    FOLDER.mkdir(parents=True, exist_ok=True)
    if args.only:
        print(f"{args.only}: {solve(args.only, False, **RUNS[args.only])[1]:.0f} s of solver time")
        return
    solved = {name: solve(name, args.reuse or args.resume and finished(FOLDER / name), **options)
              for name, options in RUNS.items()}
    classical = [pencil(solved[f"coupled-rho-{ratio:g}"][0]) for ratio in DENSITIES]
    wall = sum(solved[f"coupled-rho-{ratio:g}"][1] for ratio in DENSITIES)
    base = read_case(FOLDER / "coupled-rho-1").dynamic_pressure
    pressures = base * np.array(DENSITIES)
    cfd_frequency = np.array([estimate.frequency for estimate in classical])
    cfd_damping = np.array([estimate.damping_ratio for estimate in classical])
    cfd_flutter = flutter_by_interpolation(pressures, cfd_damping)
    steps = round(END_TIME / 1e-4)
    print(f"classical: {len(DENSITIES)} coupled runs of {steps} steps ({len(DENSITIES) * steps} "
          f"steps, {wall:.0f} s of solver time); flutter at {cfd_flutter:.0f} Pa "
          f"({cfd_flutter / base:.3f} x run 1)")
    forced_dir, forced_wall = solved["forced-rho-1"]
    answers = one_run_answers(forced_dir, "forced")
    print(f"forced: {answers[0][3]} steps, {forced_wall:.0f} s of solver time")
    # (1) excitation ropes: a coupled run with the ropes' known multisine force on both
    # modes, identified from the aerodynamic force as the service does
    ropes_dir, ropes_wall = solved["ropes-rho-1"]
    answers += one_run_answers(ropes_dir, "(1) excitation ropes")
    print(f"(1) excitation ropes: {answers[-1][3]} steps, {ropes_wall:.0f} s of solver time")
    print("\n| answer | CFD steps | density x run 1 | omega [rad/s] | zeta | "
          "flutter dynamic pressure |")
    print("|---|---|---|---|---|---|")
    for index, ratio in enumerate(DENSITIES):
        print(f"| classical (matrix pencil) | {steps} | {ratio:g} "
              f"| {_pair(cfd_frequency[index], 2)} | {_pair(cfd_damping[index], 4)} "
              f"| {'' if index else f'{cfd_flutter:.0f} Pa ({cfd_flutter / base:.3f} x)'} |")
    for label, tracker, estimator, n_steps, flutter in answers:
        frequency, damping = predicted_rows(tracker, estimator, pressures)
        for index, ratio in enumerate(DENSITIES):
            error = (f"{flutter:.0f} Pa ({flutter / base:.3f} x, "
                     f"{100 * (flutter / cfd_flutter - 1):+.1f} %)") if flutter else "none"
            print(f"| {label} | {n_steps} | {ratio:g} | {_pair(frequency[index], 2)} "
                  f"| {_pair(damping[index], 4)} | {'' if index else error} |")


def _pair(values: np.ndarray, digits: int) -> str:
    return " / ".join(f"{value:.{digits}f}" for value in values)


if __name__ == "__main__":
    main()
