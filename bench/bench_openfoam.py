"""The OpenFOAM wingMotion case at two free-stream densities: prediction against the CFD.

Run 1 (density 1) is identified by the service's tracker; its prediction at the dynamic
pressure of run 2 (density ``DENSITY_RATIO`` times higher, the same flow) is compared with
what run 2 itself shows: the tracker's current modes identified from run 2 and, as an
estimator that shares nothing with the service, a matrix pencil fit of run 2's plunge rate.
The two solver runs go in parallel (one core each); about four minutes.

    python -m bench.bench_openfoam
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from flutterscope.adapters.openfoam import WingMotionSampler, read_case
from flutterscope.adapters.openfoam_setup import prepare_case, start_solver
from flutterscope.ident.data import RunCondition
from flutterscope.ident.siso import matrix_pencil
from flutterscope.tracker import RunDescription, RunTracker

DENSITY = 1.0
DENSITY_RATIO = 2.5
STIFFNESS_SCALE = 30.0
END_TIME = 0.3
TRANSIENT = 0.02  # [s] of impulsive start left out of the matrix pencil fit
DECIMATION = 5


def run_case(root: Path, density: float) -> dict:
    case_dir = prepare_case(
        root / f"rho-{density:g}", stiffness_scale=STIFFNESS_SCALE, rho_inf=density,
        end_time=END_TIME,
    )  # fmt: skip
    return {"case_dir": case_dir, "process": start_solver(case_dir), "start": time.monotonic()}


def analyse(run: dict) -> dict:
    case_dir = run["case_dir"]
    case = read_case(case_dir)
    rows = WingMotionSampler(case_dir, case).poll()
    time_ = np.array([row.time for row in rows])
    q = np.array([row.q for row in rows])
    qdot = np.array([row.qdot for row in rows])
    force = np.array([row.force for row in rows])
    condition = RunCondition(
        dynamic_pressure=case.dynamic_pressure, velocity=case.velocity, density=case.density,
        reference_length=case.reference_length, mass=case.mass, damping=case.damping,
        stiffness=case.stiffness, dt=case.time_step,
    )  # fmt: skip
    tracker = RunTracker(
        RunDescription(run_id=case_dir.name, modes=case.modes, condition=condition),
        grid_points=81,
        grid_max_ratio=2.0 * DENSITY_RATIO,
    )
    tracker.add_samples(np.arange(len(rows)), time_, q, qdot, force)
    tracker.finish()
    pencil = matrix_pencil(
        qdot[time_ > TRANSIENT, 0][::DECIMATION], DECIMATION * case.time_step, 2
    )
    return {
        "dynamic_pressure": case.dynamic_pressure,
        "n_steps": len(rows),
        "wall_time": run["wall_time"],
        "prediction": tracker.latest_prediction_,
        "pencil": pencil,
    }


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="flutterscope-bench-") as folder:
        root = Path(folder)
        runs = [run_case(root, DENSITY), run_case(root, DENSITY * DENSITY_RATIO)]
        for run in runs:
            status = run["process"].wait()
            run["wall_time"] = time.monotonic() - run["start"]
            if status != 0:
                raise RuntimeError(f"pimpleFoam failed ({status}) in {run['case_dir']}")
        first, second = (analyse(run) for run in runs)
    prediction = first["prediction"]
    if prediction is None or not prediction.identifiable:
        print(f"run 1 not identifiable: {None if prediction is None else prediction.reason}")
        return
    predicted = np.array(
        [np.interp(second["dynamic_pressure"], prediction.dynamic_pressure, column)
         for column in prediction.damping_ratio.T]
    )  # fmt: skip
    predicted_frequency = np.array(
        [np.interp(second["dynamic_pressure"], prediction.dynamic_pressure, column)
         for column in prediction.frequency.T]
    )  # fmt: skip
    measured = second["prediction"]
    print(f"wingMotion, springs x{STIFFNESS_SCALE:g}, dt 1e-4 s, {END_TIME:g} s per run; "
          f"run 1 q = {first['dynamic_pressure']:.0f} Pa ({first['n_steps']} steps, "
          f"{first['wall_time']:.0f} s), run 2 q = {second['dynamic_pressure']:.0f} Pa "
          f"({second['n_steps']} steps, {second['wall_time']:.0f} s)\n")
    print("| mode | zeta predicted from run 1 | zeta run 2 (service) | zeta run 2 (matrix pencil) "
          "| ratio predicted / pencil | omega predicted [rad/s] | omega run 2 pencil [rad/s] |")
    print("|---|---|---|---|---|---|---|")
    order = np.argsort(predicted_frequency)
    current_by_frequency = (
        measured.current_damping_ratio[np.argsort(measured.current_frequency)]
        if measured.identifiable else [float("nan")] * 2
    )  # fmt: skip
    for rank, mode in enumerate(order):
        pencil_zeta = second["pencil"].damping_ratio[rank]
        print(f"| {rank + 1} | {predicted[mode]:.4f} | {current_by_frequency[rank]:.4f} | "
              f"{pencil_zeta:.4f} | {predicted[mode] / pencil_zeta:.2f} | "
              f"{predicted_frequency[mode]:.2f} | {second['pencil'].frequency[rank]:.2f} |")
    flutter = prediction.flutter_dynamic_pressure
    print(f"\nflutter dynamic pressure predicted from run 1: "
          f"{'none on the grid' if flutter is None else f'{flutter:.0f} Pa'}")


if __name__ == "__main__":
    main()
