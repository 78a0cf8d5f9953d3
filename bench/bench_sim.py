"""Built-in simulation speed: Newmark writing MCAP directly against ``solve_ivp``.

For the 2-mode typical section and the random 10-mode model of ``bench_flutter`` at half
their reference flutter dynamic pressure (not the BAH wing: its free-free rigid-body modes
make the linear system statically unstable at any dynamic pressure, so a long linear run
diverges), two runs of ``ACCURACY_STEPS`` samples at the default step (40 samples per period
of the fastest mode):

- **forced**, the simulation's actual use (``--excitation random``): from rest, a random
  force on every mode sampled at each step and linear between samples; the exact response
  is the first-order-hold propagator of the augmented system (``expm`` of
  ``[[S, B], [0, 0]]`` with the ramp, as in ``tests/reference_systems.py``), and
  ``solve_ivp``'s right-hand side interpolates the same force, so RK45 has to resolve the
  kinks of the forcing at every sample;
- **free decay** (``--excitation none``) from the static deflection, exact
  ``X_k = expm(S dt)^k X_0``: the damped decay lets RK45 take steps of several samples.

Newmark's relative error on ``q`` at the samples against the exact response is the
target; ``solve_ivp`` (RK45, and the implicit BDF with the exact Jacobian) is run at the
same sample times with the loosest ``rtol`` of the half decades 1e-1 .. 1e-10 that reaches it
(``atol = rtol`` times each state's largest exact magnitude, a scale it is given for free),
and timed; it writes nothing, a baseline in its favour. Newmark's throughput is timed over
``THROUGHPUT_STEPS`` samples with random excitation (the same cost per step as a free decay:
one product), integrating only, and integrating plus the protobuf encoding and the MCAP
writing, as ``flutterscope sim --record`` does. Every time is the best of ``REPEATS`` (the
shared machine only ever adds time).

A second table says where a recorded step's time goes (:func:`recording_floor`): the
integration, the encoding and the MCAP writing of the same samples timed apart, the writer
with each compression and the ``mcap`` package's own writer on the pre-encoded samples, and
the floor: the same bytes written to a plain file.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from flutterscope.adapters.simulation_run import (
    SimulationRun,
    SimulationSettings,
    encoded_samples,
    stream_run,
)
from flutterscope.files.cases import build_case
from flutterscope.files.mcap_writer import COMPRESSIONS
from flutterscope.files.recording import FLUSH_MESSAGES, RecordingWriter
from flutterscope.model.rfa import fit_roger
from flutterscope.model.statespace import aeroelastic_system, effective_structure
from mcap.writer import CompressionType, Writer
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from bench.bench_flutter import random_model

ACCURACY_STEPS = 4000
THROUGHPUT_STEPS = 100_000
RTOLS = 10.0 ** -np.arange(1, 10.5, 0.5)  # half decades
REPEATS = 3
IVP_METHODS = ("RK45", "BDF")
RUNS = {"forced (random)": "random", "free decay": "none"}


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


def first_order_system(run: SimulationRun) -> tuple[np.ndarray, np.ndarray]:
    """``S`` and ``B`` of ``X' = S X + B f_excitation``, ``X = [q, q', x_a]``.

    Returns
    -------
    system : ndarray, shape (n_state, n_state) [1/s]
    inputs : ndarray, shape (n_state, n_modes): the force enters through ``Me^-1``.
    """
    model, aero = run.model, run.aerodynamics
    dynamic_pressure = run.settings.dynamic_pressure
    system = aeroelastic_system(
        model.mass,
        model.damping,
        model.stiffness,
        aero,
        model.reference_length,
        model.velocity,
        dynamic_pressure,
    )
    effective_mass, _, _ = effective_structure(
        model.mass, model.damping, model.stiffness, aero, model.reference_length,
        model.velocity, dynamic_pressure,
    )
    inputs = np.zeros((system.shape[0], model.n_modes))
    inputs[model.n_modes : 2 * model.n_modes] = np.linalg.inv(effective_mass)
    return system, inputs


def exact_response(system, inputs, dt, start, excitation) -> np.ndarray:
    """Exact states at the samples for a force linear between them (first-order hold).

    ``d/dt [X, u, u'] = [[S, B, 0], [0, 0, I], [0, 0, 0]]`` over one step, with ``u' dt`` the
    step's increment, gives ``X_{k+1} = Phi X_k + (H - R) u_k + R u_{k+1}``.

    Parameters
    ----------
    start : ndarray, shape (n_state,)
    excitation : ndarray, shape (n_samples, n_modes) [N]

    Returns
    -------
    ndarray, shape (n_samples, n_state)
    """
    n_state, n_modes = inputs.shape
    augmented = np.zeros((n_state + 2 * n_modes, n_state + 2 * n_modes))
    augmented[:n_state, :n_state] = system * dt
    augmented[:n_state, n_state : n_state + n_modes] = inputs * dt
    augmented[n_state : n_state + n_modes, n_state + n_modes :] = np.eye(n_modes)
    propagator = expm(augmented)[:n_state]
    transition = propagator[:, :n_state]
    hold, ramp = propagator[:, n_state : n_state + n_modes], propagator[:, n_state + n_modes :]
    driven = excitation[:-1] @ (hold - ramp).T + excitation[1:] @ ramp.T
    states = np.empty((excitation.shape[0], n_state))
    states[0] = start
    for index in range(1, excitation.shape[0]):
        states[index] = transition @ states[index - 1] + driven[index - 1]
    return states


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


def right_hand_side(system, inputs, dt, excitation):
    """``f(t, X) = S X + B u(t)``, ``u`` linear between the samples of ``excitation``."""
    if not np.any(excitation):
        return lambda t, x: system @ x
    driven = excitation @ inputs.T  # B u_k at every sample
    last = excitation.shape[0] - 2

    def derivative(t, x):
        position = t / dt
        index = min(max(int(position), 0), last)
        fraction = position - index
        return system @ x + driven[index] + fraction * (driven[index + 1] - driven[index])

    return derivative


def solve_ivp_to(error_target, system, inputs, dt, exact, excitation, method) -> dict:
    """The loosest rtol whose ``q`` meets ``error_target``: rtol, error, whether it met the
    target (else the tightest rtol's figures), seconds, right-hand-side evaluations."""
    n_modes = inputs.shape[1]
    times = dt * np.arange(exact.shape[0])
    function = right_hand_side(system, inputs, dt, excitation)
    options = {"jac": system} if method == "BDF" else {}
    scale = np.abs(exact).max(axis=0)
    for rtol in RTOLS:

        def solve(rtol=rtol):
            return solve_ivp(
                function,
                (0, times[-1]),
                exact[0],
                method=method,
                t_eval=times,
                rtol=rtol,
                atol=rtol * scale,
                **options,
            )

        solution = solve()
        error = relative_error(solution.y.T[:, :n_modes], exact[:, :n_modes])
        if error <= error_target:
            break
    return dict(
        rtol=rtol,
        error=error,
        met=error <= error_target,
        seconds=best_time(solve),
        evaluations=solution.nfev,
    )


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


def recording_floor(run: SimulationRun) -> dict[str, float]:
    """Seconds per step of each stage of ``stream_run`` into a recording, measured apart on
    the same ``THROUGHPUT_STEPS`` samples, and the floor a writer of those bytes has.

    - ``integrate``: ``run.chunks()`` (Newmark, excitation);
    - ``encode``: :func:`encoded_samples` of the integrated chunks (one pass per chunk);
    - ``write <compression>``: :class:`RecordingWriter` writing the pre-encoded samples, block
      by block as ``stream_run`` does; ``write mcap package``: the ``mcap`` package's
      ``Writer`` (what ``RecordingWriter`` used before), one ``add_message`` per sample with
      the same flushes, zstd, as a baseline;
    - ``plain file``: the same bytes, each chunk joined and written to a plain file: what
      writing costs without MCAP's framing, index and CRCs.

    Also ``bytes``: encoded bytes per sample.
    """
    chunks = list(run.chunks())
    blocks = [encoded_samples(first, run.dt, chunk) for first, chunk in chunks]
    times = [list(range(first, first + len(block)))
             for (first, _), block in zip(chunks, blocks, strict=True)]
    topic = "flutterscope/run/bench/sample"
    figures = {
        "integrate": best_time(lambda: list(run.chunks())),
        "encode": best_time(lambda: [encoded_samples(first, run.dt, chunk)
                                     for first, chunk in chunks]),
    }
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mcap"
        for compression in COMPRESSIONS:

            def write(compression=compression):
                with RecordingWriter(path, compression=compression) as writer:
                    for block, block_times in zip(blocks, times, strict=True):
                        writer.write_many(topic, block, block_times)

            figures[f"write {compression}"] = best_time(write)

        def write_with_mcap_package():
            with open(path, "wb") as stream:
                writer = Writer(stream, chunk_size=64 * 2**20, compression=CompressionType.ZSTD)
                writer.start()
                schema = writer.register_schema("flutterscope.Sample", "protobuf", b"")
                channel = writer.register_channel(topic, "protobuf", schema)
                sequence = 0
                for block, block_times in zip(blocks, times, strict=True):
                    for data, log_time in zip(block, block_times, strict=True):
                        writer.add_message(channel, log_time, data, 0, sequence)
                        sequence += 1
                        if sequence % FLUSH_MESSAGES == 0:
                            writer.flush()
                writer.finish()

        figures["write mcap package"] = best_time(write_with_mcap_package)

        def write_plain():
            with open(path, "wb") as stream:
                for block in blocks:
                    stream.write(b"".join(block))

        figures["plain file"] = best_time(write_plain)
    figures = {stage: seconds / THROUGHPUT_STEPS for stage, seconds in figures.items()}
    figures["bytes"] = sum(len(data) for block in blocks for data in block) / THROUGHPUT_STEPS
    return figures


def accuracy_run(model, excitation: str) -> tuple[float, dict]:
    """Newmark's error on ``q`` and each ``solve_ivp`` method's figures at that error."""
    run = prepared(model, dict(n_steps=ACCURACY_STEPS, excitation=excitation))
    ((_, trajectory),) = list(run.chunks())
    system, inputs = first_order_system(run)
    n_modes = model.n_modes
    start = np.zeros(system.shape[0])
    start[: 2 * n_modes] = np.concatenate([trajectory.q[0], trajectory.qdot[0]])
    exact = exact_response(system, inputs, run.dt, start, trajectory.excitation)
    error = relative_error(trajectory.q, exact[:, :n_modes])
    ivp = {
        method: solve_ivp_to(error, system, inputs, run.dt, exact, trajectory.excitation, method)
        for method in IVP_METHODS
    }
    return error, ivp


def ivp_cell(figures: dict) -> str:
    rate = ACCURACY_STEPS / figures["seconds"]
    reached = "" if figures["met"] else f", not reached: {figures['error']:.1e}"
    return f"{rate:,.0f} ({figures['rtol']:.0e}{reached})"


def main() -> None:
    models = {
        "typical section": build_case("typical-section"),
        "random 10-mode (bench_flutter)": random_model(),
    }
    print(
        "| case | modes | run | Newmark error on q | Newmark + MCAP [steps/s] | "
        "integration only [steps/s] | RK45 [samples/s] (rtol) | RK45 f-evals / sample | "
        "BDF [samples/s] (rtol) | Newmark+MCAP / RK45 | integration only / RK45 |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    floors = {}
    for case, model in models.items():
        throughput_run = prepared(model, dict(n_steps=THROUGHPUT_STEPS, excitation="random"))
        integrate_only, with_writing = newmark_throughput(throughput_run)
        floors[case] = recording_floor(throughput_run)
        for label, excitation in RUNS.items():
            error, ivp = accuracy_run(model, excitation)
            rk_rate = ACCURACY_STEPS / ivp["RK45"]["seconds"]
            print(
                f"| {case} | {model.n_modes} | {label} | {error:.2e} | {with_writing:,.0f} | "
                f"{integrate_only:,.0f} | {ivp_cell(ivp['RK45'])} | "
                f"{ivp['RK45']['evaluations'] / ACCURACY_STEPS:.1f} | {ivp_cell(ivp['BDF'])} | "
                f"{with_writing / rk_rate:.1f}x | {integrate_only / rk_rate:.1f}x |"
            )
            if excitation == "random":
                floors[case]["RK45"] = 1 / rk_rate
                floors[case]["recorded"] = 1 / with_writing
    print()
    stages = ["integrate", "encode", *(f"write {name}" for name in COMPRESSIONS),
              "write mcap package", "plain file"]
    print("| case | bytes / sample | " + " | ".join(f"{stage} [us]" for stage in stages)
          + " | recorded (stream_run) [us] | RK45 forced [us] | ahead of RK45: recorded | "
          "with the mcap package's writer | with a plain file write | "
          "MCAP zstd / plain file [MB/s] |")
    print("|---" * (len(stages) + 8) + "|")
    for case, floor in floors.items():
        # the other writers in place of RecordingWriter's: the step's stages added up
        integrate_and_encode = floor["integrate"] + floor["encode"]
        ahead = [floor["RK45"] / seconds for seconds in (
            floor["recorded"], integrate_and_encode + floor["write mcap package"],
            integrate_and_encode + floor["plain file"])]
        rates = [floor["bytes"] / floor[stage] / 1e6 for stage in ("write zstd", "plain file")]
        print(f"| {case} | {floor['bytes']:.0f} | "
              + " | ".join(f"{floor[stage] * 1e6:.2f}" for stage in stages)
              + f" | {floor['recorded'] * 1e6:.2f} | {floor['RK45'] * 1e6:.1f} | "
              + " | ".join(f"{ratio:.1f}x" for ratio in ahead)
              + f" | {rates[0]:,.0f} / {rates[1]:,.0f} |")


if __name__ == "__main__":
    main()
