"""Built-in simulation speed: Newmark writing MCAP directly against ``solve_ivp``.

For the 2-mode typical section and the random 10-mode model of ``bench_flutter`` at half
their reference flutter dynamic pressure (not the BAH wing: its free-free rigid-body modes
make the linear system statically unstable at any dynamic pressure, so a long linear run
diverges):

- accuracy: a free decay (``--excitation none``) over ``ACCURACY_STEPS`` samples at the
  default step (40 samples per period of the fastest mode), compared with the exact solution
  ``X_k = expm(S dt)^k X_0`` of the same linear system; its relative error is the target;
- ``solve_ivp`` (RK45, and the implicit BDF) is run on ``X' = S X`` at the same sample times
  with the loosest ``rtol`` (decades 1e-1 .. 1e-10, ``atol = rtol * max|X_0|``) that reaches
  that error, and timed (it writes nothing: a baseline in its favour);
- every time is the best of ``REPEATS`` (the shared machine only ever adds time);
- Newmark's throughput is timed over ``THROUGHPUT_STEPS`` samples with random excitation,
  including the protobuf encoding and the MCAP writing, as ``flutterscope sim --record`` does.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings, stream_run
from flutterscope.model.cases import build_case
from flutterscope.model.rfa import fit_roger
from flutterscope.model.statespace import aeroelastic_system
from flutterscope.recording import RecordingWriter
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from bench.bench_flutter import random_model

ACCURACY_STEPS = 4000
THROUGHPUT_STEPS = 100_000
RTOLS = 10.0 ** -np.arange(1, 10.5, 0.5)  # half decades
REPEATS = 3


def prepared(model, settings: dict) -> SimulationRun:
    aerodynamics = fit_roger(model.gaf).aerodynamics
    probe = SimulationRun(
        model,
        aerodynamics,
        SimulationSettings(dynamic_pressure=model.dynamic_pressure, n_steps=1),
        run_id="probe",
    )
    flutter = probe.info.reference_flutter_dynamic_pressure or 2 * model.dynamic_pressure
    return SimulationRun(
        model,
        aerodynamics,
        SimulationSettings(dynamic_pressure=0.5 * flutter, **settings),
        run_id="bench",
    )


def exact_free_decay(run: SimulationRun, start_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """System matrix ``S`` and the exact states ``X_k = expm(S dt)^k X_0`` at every sample."""
    model = run.model
    system = aeroelastic_system(
        model.mass,
        model.damping,
        model.stiffness,
        run.aerodynamics,
        model.reference_length,
        model.velocity,
        run.settings.dynamic_pressure,
    )
    exact = np.zeros((ACCURACY_STEPS, system.shape[0]))
    exact[0, : model.n_modes] = start_q
    step_map = expm(system * run.dt)
    for index in range(1, ACCURACY_STEPS):
        exact[index] = step_map @ exact[index - 1]
    return system, exact


def relative_error(q: np.ndarray, exact_q: np.ndarray) -> float:
    return float(np.abs(q - exact_q).max() / np.abs(exact_q).max())


def best_time(function, repeats: int = REPEATS) -> float:
    """Shortest of ``repeats`` wall-clock times of ``function()`` [s]: the shared machine's
    noise only ever adds time."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def solve_ivp_to(error_target, system, exact, n_modes, dt, method) -> tuple[float, float, float]:
    """(rtol, error, seconds) of the loosest rtol whose ``q`` meets ``error_target``."""
    times = dt * np.arange(ACCURACY_STEPS)
    options = {"jac": system} if method == "BDF" else {}
    for rtol in RTOLS:

        def solve(rtol=rtol):
            return solve_ivp(
                lambda t, x: system @ x,
                (0, times[-1]),
                exact[0],
                method=method,
                t_eval=times,
                rtol=rtol,
                atol=rtol * np.abs(exact[0]).max(),
                **options,
            )

        error = relative_error(solve().y.T[:, :n_modes], exact[:, :n_modes])
        if error <= error_target:
            break
    return rtol, error, best_time(solve)


def newmark_throughput(run: SimulationRun) -> tuple[float, float]:
    """(steps/s integrating only, steps/s integrating + encoding + writing MCAP)."""

    def integrate():
        for _ in run.chunks():
            pass

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"

        def integrate_and_write():
            with RecordingWriter(path) as writer:
                stream_run(run, writer=writer)

        with_writing = THROUGHPUT_STEPS / best_time(integrate_and_write)
    return THROUGHPUT_STEPS / best_time(integrate), with_writing


def main() -> None:
    print(
        "| case | modes | Newmark error | Newmark + MCAP [steps/s] | integration only "
        "[steps/s] | solve_ivp RK45 [samples/s] (rtol) | BDF [samples/s] (rtol) | "
        "Newmark+MCAP / RK45 | integration only / RK45 |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    models = {
        "typical section": build_case("typical-section"),
        "random 10-mode (bench_flutter)": random_model(),
    }
    for case, model in models.items():
        decay = prepared(model, dict(n_steps=ACCURACY_STEPS, excitation="none"))
        ((_, trajectory),) = list(decay.chunks())
        system, exact = exact_free_decay(decay, trajectory.q[0])
        n_modes = model.n_modes
        error = relative_error(trajectory.q, exact[:, :n_modes])
        ivp = {
            method: solve_ivp_to(error, system, exact, n_modes, decay.dt, method)
            for method in ("RK45", "BDF")
        }
        forced = prepared(model, dict(n_steps=THROUGHPUT_STEPS, excitation="random"))
        integrate_only, with_writing = newmark_throughput(forced)
        rk_rate = ACCURACY_STEPS / ivp["RK45"][2]
        bdf_rate = ACCURACY_STEPS / ivp["BDF"][2]
        print(
            f"| {case} | {decay.model.n_modes} | {error:.2e} | {with_writing:,.0f} | "
            f"{integrate_only:,.0f} | {rk_rate:,.0f} ({ivp['RK45'][0]:.0e}) | "
            f"{bdf_rate:,.0f} ({ivp['BDF'][0]:.0e}) | {with_writing / rk_rate:.1f}x | "
            f"{integrate_only / rk_rate:.1f}x |"
        )


if __name__ == "__main__":
    main()
