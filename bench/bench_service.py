"""The online service end to end on loopback: samples per second without loss, latency from
sample published to estimate updated, with 1 and 8 runs at once; and the steps early
stopping saves at equal final accuracy.

Setup: a 4-mode system (two Jones typical sections side by side, exact Roger aerodynamics)
simulated with the built-in Newmark scheme at half its flutter dynamic pressure, random
forcing on every mode. Publishers run in separate processes (spawn) with RunPublisher
(lossless: RELIABLE, BLOCK); the service (:class:`~flutterscope.live.service.WatchService`) runs
in this process on the router session.

- Throughput: every sample of the run as fast as the publisher can put it; the rate is the
  samples the service took (all of them, checked: no gap, none missing) over the time from
  its first to its last sample. Baseline in the same run: a bare zenoh FIFO subscriber that
  only counts the same messages from the same publisher.
- Latency: samples paced at a modest rate (no queue builds up); ``perf_counter`` when the
  publisher put the sample minus ``perf_counter`` when the batch holding it had gone through
  the recursive estimator (one monotonic clock on one machine). Baseline: arrival at the bare
  subscriber.
- Predictions cost far more than a sample (a tracked sweep with sensitivities), so the
  throughput figures are given with identification only (``predict_every`` and
  ``estimate_every`` beyond the run), with the service's default schedule (predictions 25
  to 500 samples apart, dense in a run's first 4,000 samples) and with a prediction every
  500 (``--predict-growth 0``). Each over a whole run (60,000 samples a run, 1 and 8 runs:
  the rate the service keeps up) and over a run's start (60,000 samples shared by 8 runs;
  5,000 with predictions), where the lag-root estimates and the dense predictions fall.
- Early stopping: the Jones section run offline by the service's tracker to a limit of
  20,000 steps, at the default prediction schedule and at a fixed 500; steps to
  convergence and the flutter error there and at the limit.
- Every figure for each lag setting of the rational model (:data:`LAG_SETTINGS`: lag roots
  estimated, the default, or kept fixed with ``--fixed-lags``), in the same run, with the
  ratio to the estimated default.
"""

from __future__ import annotations

import multiprocessing
import threading
import time
from dataclasses import replace

import numpy as np
import scipy.linalg
from flutterscope.online.settings import TrackerSettings

RATE_BURST = 1e9  # publish as fast as possible
N_BURST = 60_000
#: A run's start with predictions: the growing schedule's densest part (to 4,000 samples).
N_DEFAULT_CADENCE = 5_000
N_PACED = 3_000
PACE = 2_000.0  # samples per second for the latency runs, per run
N_RUNS = 8
EARLY_STOP_LIMIT = 20_000
EARLY_STOP_SEEDS = (0, 1, 2)
#: The service's throughput goals as fractions of bare zenoh's in the same run:
#: identification only, and with a schedule that predicts.
GOAL_IDENTIFICATION = 0.3
GOAL_PREDICTING = 0.1
#: Samples handed to the tracker per call in the cost breakdown: all at once, and as the
#: service hands them over when it falls behind (up to a prediction: 25 to 500) or keeps
#: up with a paced run (a few a poll). The estimated lags' rows: all at once only.
ARRIVAL_BLOCKS = (10**9, 200, 25, 1)
#: Prediction schedules of the early-stopping table: the default and the fixed 500.
SCHEDULES = (("default (growing)", {}), ("every 500 (--predict-growth 0)", {"predict_growth": 0.0}))
#: No prediction and no estimate within a run: a fixed cadence beyond it (a growing
#: schedule would predict from 25 samples on).
IDENTIFICATION_ONLY = dict(predict_every=10**9, predict_growth=0.0, estimate_every=10**9)

#: (name, TrackerSettings fields): the estimated default first, the baseline of the ratios.
#: The default's starting roots kept fixed (also the earlier fixed default): the same
#: start and parameter count, so its ratio is the pure cost of estimating; not the
#: simulated sections' own roots (0.0455, 0.3).
LAG_SETTINGS = (
    ("estimated (default)", {}),
    ("fixed 0.05,0.2,0.6", {"fixed_lags": (0.05, 0.2, 0.6)}),
)


def four_mode_run(n_steps: int, seed: int = 0):
    """(info, arrays) of two Jones typical sections side by side at half flutter."""
    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.newmark import NewmarkSimulation, default_time_step
    from flutterscope.model.rfa import fit_roger
    from flutterscope.model.statespace import RationalAerodynamics, aeroelastic_system
    from flutterscope.wire import flutterscope_pb2 as pb

    models = [build_case("typical-section", {"theodorsen": "jones", "sigma": str(sigma)})
              for sigma in (0.4, 0.55)]
    lags = np.array([0.0455, 0.3])
    fits = [fit_roger(model.gaf, lags=lags) for model in models]
    coefficients = np.zeros((5, 4, 4))
    for index, fit in enumerate(fits):
        roger = _roger_coefficients(fit.aerodynamics, lags)
        coefficients[:, 2 * index: 2 * index + 2, 2 * index: 2 * index + 2] = roger
    aerodynamics = RationalAerodynamics.from_roger(coefficients, lags)
    mass, damping, stiffness = (
        scipy.linalg.block_diag(*(getattr(m, name) for m in models))
        for name in ("mass", "damping", "stiffness")
    )
    model = models[0]
    flutter = min(
        SimulationRun(m, f.aerodynamics, SimulationSettings(dynamic_pressure=m.dynamic_pressure,
                                                            n_steps=1), run_id="probe")
        .info.reference_flutter_dynamic_pressure for m, f in zip(models, fits, strict=True)
    )
    dynamic_pressure = 0.5 * flutter
    system = aeroelastic_system(mass, damping, stiffness, aerodynamics, model.reference_length,
                                model.velocity, dynamic_pressure)
    dt = default_time_step(np.linalg.eigvals(system))
    simulation = NewmarkSimulation(mass, damping, stiffness, aerodynamics,
                                   reference_length=model.reference_length,
                                   velocity=model.velocity, dynamic_pressure=dynamic_pressure,
                                   dt=dt)
    excitation = 0.01 * np.diag(stiffness) * np.random.default_rng(seed).standard_normal(
        (n_steps, 4))
    state = simulation.initial_state(np.zeros(4), np.zeros(4), excitation[0])
    trajectory, _ = simulation.run(state, excitation)
    info = pb.RunInfo(
        run_id="bench", modes=["h1", "theta1", "h2", "theta2"], dt=dt,
        dynamic_pressure=dynamic_pressure, velocity=model.velocity,
        density=2 * dynamic_pressure / model.velocity**2,
        reference_length=model.reference_length, mass=mass.ravel(), damping=damping.ravel(),
        stiffness=stiffness.ravel(), reference_flutter_dynamic_pressure=flutter,
    )
    return info, (trajectory.q, trajectory.qdot, trajectory.qddot, trajectory.force)


def four_mode_payloads(info, arrays) -> list[bytes]:
    """The encoded Samples of a :func:`four_mode_run` (its ``info, arrays``: ``q, qdot,
    qddot, force``, no excitation), step ``k`` at ``k * info.dt``."""
    from flutterscope.wire.codec import encode_samples

    n_steps = len(arrays[0])
    return encode_samples(0, np.arange(n_steps) * info.dt, (*arrays, np.zeros((n_steps, 0))))


def _roger_coefficients(aerodynamics, lags: np.ndarray) -> np.ndarray:
    """Back from ``from_roger``'s state-space form to ``A0, A1, A2, A3, ...``."""
    n = aerodynamics.n_modes
    lag_matrices = [-aerodynamics.output_matrix[:, j * n:(j + 1) * n] / beta
                    for j, beta in enumerate(lags)]
    a0 = aerodynamics.q0 - sum(lag_matrices)
    return np.array([a0, aerodynamics.q1, aerodynamics.q2, *lag_matrices])


def _publish(port: int, info_bytes: bytes, arrays, rate: float, results, ready, go) -> None:
    """A publisher process: once every publisher is matched (``go``), put every sample at
    ``rate``; send back the put times."""
    from flutterscope.adapters.publisher import RunPublisher
    from flutterscope.wire import flutterscope_pb2 as pb
    from flutterscope.wire.codec import make_sample

    info = pb.RunInfo.FromString(info_bytes)
    q, qdot, qddot, force = arrays
    samples = [make_sample(k, k * info.dt, q[k], qdot[k], qddot[k], force[k])
               for k in range(q.shape[0])]
    put_times = np.empty(len(samples))
    with RunPublisher(info, role="client", port=port, wait_for_subscriber=20.0) as publisher:
        ready.put(info.run_id)
        go.wait(60)  # all publishers start together: no start-up of one in another's figures
        started = time.perf_counter()
        for step, sample in enumerate(samples):
            ahead = step / rate - (time.perf_counter() - started)
            if ahead > 0:
                time.sleep(ahead)
            put_times[step] = time.perf_counter()
            publisher.publish(sample)
        time.sleep(0.5)  # the token goes after the samples
    results.put((info.run_id, put_times))


def _start_publishers(port, infos, arrays, rate):
    context = multiprocessing.get_context("spawn")
    results, ready, go = context.Queue(), context.Queue(), context.Event()
    processes = [context.Process(target=_publish, args=(port, info.SerializeToString(),
                                                        arrays, rate, results, ready, go))
                 for info in infos]
    for process in processes:
        process.start()
    _release_together(ready, go, len(infos))
    return processes, results


def _release_together(ready, go, count: int) -> None:
    """Set ``go`` once ``count`` publishers said ``ready`` (in a thread): they all start
    together, none's start-up in another's figures."""

    def release() -> None:
        for _ in range(count):
            ready.get(timeout=120)
        go.set()

    threading.Thread(target=release, daemon=True).start()


def _runs(info, n_runs: int):
    infos = []
    for index in range(n_runs):
        copy = type(info)()
        copy.CopyFrom(info)
        copy.run_id = f"bench{index}"
        infos.append(copy)
    return infos


def measure_service(info, arrays, *, n_runs: int, rate: float,
                    settings: TrackerSettings) -> dict:
    """Samples/s and latency of the service for ``n_runs`` publishers at ``rate`` each."""
    from flutterscope.live.service import WatchService
    from flutterscope.wire.session import free_port, open_session

    infos = _runs(info, n_runs)
    port = free_port()
    taken: dict[str, list] = {i.run_id: [] for i in infos}

    def on_samples(run_id, last_step, n_samples) -> None:
        taken[run_id].append((last_step, n_samples, time.perf_counter()))

    with open_session(role="router", port=port) as session, \
            WatchService(session, stop_when="never", settings=settings,
                         on_samples=on_samples) as service:
        processes, results = _start_publishers(port, infos, arrays, rate)
        service.run(threading.Event(), until=lambda: len(service.finished) == n_runs)
        put_times = dict(results.get(timeout=60) for _ in infos)
        for process in processes:
            process.join(30)
    n_steps = arrays[0].shape[0]
    for run_id in taken:
        tracker = service.finished[run_id]
        if (tracker.n_samples_, tracker.n_gaps_) != (n_steps, 0):
            raise RuntimeError(f"{run_id}: {tracker.n_samples_} samples, {tracker.n_gaps_} gaps")
    return _figures(taken, put_times)


def measure_bare(info, arrays, *, n_runs: int, rate: float) -> dict:
    """The baseline: a zenoh FIFO subscriber that only notes arrivals."""
    import zenoh
    from flutterscope.wire.keys import ALL_ALIVE
    from flutterscope.wire.session import free_port, open_session

    infos = _runs(info, n_runs)
    port = free_port()
    taken: dict[str, list] = {i.run_id: [] for i in infos}
    n_steps = arrays[0].shape[0]
    with open_session(role="router", port=port) as session:
        subscriber = session.declare_subscriber("flutterscope/run/*/sample",
                                                zenoh.handlers.FifoChannel(65536))
        token_watch = session.liveliness().declare_subscriber(ALL_ALIVE, lambda sample: None)
        processes, results = _start_publishers(port, infos, arrays, rate)
        counts = dict.fromkeys(taken, 0)
        while sum(counts.values()) < n_runs * n_steps:
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.0002)
                continue
            run_id = str(sample.key_expr).split("/")[2]
            taken[run_id].append((counts[run_id], 1, time.perf_counter()))
            counts[run_id] += 1
        put_times = dict(results.get(timeout=60) for _ in infos)
        for process in processes:
            process.join(30)
        token_watch.undeclare()
        subscriber.undeclare()
    return _figures(taken, put_times)


def _figures(taken: dict, put_times: dict) -> dict:
    latencies, first, last, total = [], np.inf, -np.inf, 0
    for run_id, batches in taken.items():
        for last_step, n_samples, when in batches:
            steps = np.arange(last_step - n_samples + 1, last_step + 1)
            latencies.append(when - put_times[run_id][steps])
            total += n_samples
        first = min(first, put_times[run_id][0])
        last = max(last, batches[-1][2])
    latencies = np.concatenate(latencies)
    return {
        "rate": total / (last - first),
        "median_ms": 1e3 * float(np.median(latencies)),
        "p99_ms": 1e3 * float(np.percentile(latencies, 99)),
    }


def cost_breakdown(info, arrays) -> dict[str, float]:
    """Per-sample cost [us] of the service's stages, offline in this process."""
    from flutterscope.live.service import BATCH_MESSAGES
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.codec import StreamValidator
    from flutterscope.wire.convert import run_description, sample_block
    from flutterscope.wire.keys import run_key

    payloads = four_mode_payloads(info, arrays)
    n = len(payloads)
    validator, in_blocks = StreamValidator(), StreamValidator()
    for each in (validator, in_blocks):
        each.accept(run_key(info.run_id, "info"), info.SerializeToString())
    key = run_key(info.run_id, "sample")
    started = time.perf_counter()
    messages = [validator.accept(key, payload).message for payload in payloads]
    validated = time.perf_counter()
    block = sample_block(messages, len(info.modes))
    converted = time.perf_counter()
    # what the service runs: its queued payloads in blocks of up to BATCH_MESSAGES
    for start in range(0, n, BATCH_MESSAGES):
        in_blocks.accept_samples(info.run_id, payloads[start:start + BATCH_MESSAGES])
    stacked = time.perf_counter()
    assert in_blocks.n_accepted == 1 + n and not in_blocks.rejections  # the RunInfo and all
    costs = {
        f"decode, validate and stack in blocks of {BATCH_MESSAGES:,} "
        "(StreamValidator.accept_samples, the service's path)": (stacked - converted) / n * 1e6,
        "decode and validate one by one (StreamValidator.accept)":
            (validated - started) / n * 1e6,
        "to arrays after it (convert.sample_block)": (converted - validated) / n * 1e6,
    }
    for name, options in LAG_SETTINGS:
        for size in ARRIVAL_BLOCKS if "fixed_lags" in options else ARRIVAL_BLOCKS[:1]:
            tracker = RunTracker(run_description(info),
                                 TrackerSettings(**IDENTIFICATION_ONLY, **options))
            started = time.perf_counter()
            for start in range(0, n, size):
                tracker.add_block(block.part(start, min(n, start + size)))
            costs[f"recursive identification (tracker, RationalModel, lags {name}; blocks "
                  f"of {min(n, size):,})"] = (time.perf_counter() - started) / n * 1e6
    return costs


def early_stopping(settings: TrackerSettings) -> list[tuple]:
    """Steps to convergence and errors there and at the limit, per seed (Jones section)."""
    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.rfa import fit_roger
    from flutterscope.online.records import PredictionRecord
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    model = build_case("typical-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=np.array([0.0455, 0.3])).aerodynamics
    probe = SimulationRun(model, aerodynamics, SimulationSettings(
        dynamic_pressure=model.dynamic_pressure, n_steps=1), run_id="probe")
    exact = probe.info.reference_flutter_dynamic_pressure  # the same for every seed
    rows = []
    for seed in EARLY_STOP_SEEDS:
        simulation = SimulationRun(model, aerodynamics, SimulationSettings(
            dynamic_pressure=0.5 * exact, n_steps=EARLY_STOP_LIMIT, seed=seed), run_id="early")
        tracker = RunTracker(run_description(simulation.info), settings)
        records = []
        for first_step, chunk in simulation.chunks():
            step = np.arange(first_step, first_step + chunk.n_steps)
            records += tracker.add_samples(step, step * simulation.dt, chunk.q, chunk.qdot,
                                           chunk.force, chunk.qddot)
        predictions = [r for r in records if isinstance(r, PredictionRecord)]
        # Not converged within the limit (None): the run would have gone on to its end.
        converged_at = tracker.monitor_.converged_at_step_
        at_end = predictions[-1]
        at_stop = at_end if converged_at is None else next(
            p for p in predictions if p.step == converged_at)
        rows.append((seed, None if converged_at is None else converged_at + 1,
                     EARLY_STOP_LIMIT, 100 * (at_stop.flutter_dynamic_pressure / exact - 1),
                     100 * (at_end.flutter_dynamic_pressure / exact - 1)))
    return rows


#: Paces of the STOP-lag table [steps/s per run], and its runs at once.
STOP_PACES = (1_000.0, 2_000.0, 5_000.0)
STOP_RUNS = (1, N_RUNS)
STOP_LIMIT = 20_000


def _simulate_jones(port: int, run_id: str, seed: int, pace: float, results, ready, go) -> None:
    """A publisher process: the Jones typical section at half flutter, random forcing (the
    demo's run until the demo moved to the SI wing section), paced by ``stream_run`` and
    obeying the STOP, as ``flutterscope sim --publish`` does; sends back the samples it
    published."""
    from flutterscope.adapters.publisher import RunPublisher
    from flutterscope.adapters.simulation_run import stream_run

    simulation = _jones_simulation(run_id, seed)
    with RunPublisher(simulation.info, role="client", port=port,
                      wait_for_subscriber=20.0) as publisher:
        ready.put(run_id)
        go.wait(60)
        n_samples, stopped = stream_run(simulation, publisher=publisher, pace=pace)
    results.put((run_id, n_samples, stopped))


def _jones_simulation(run_id: str, seed: int, n_steps: int = STOP_LIMIT):
    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.files.cases import build_case
    from flutterscope.model.rfa import fit_roger

    model = build_case("typical-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=np.array([0.0455, 0.3])).aerodynamics
    probe = SimulationRun(model, aerodynamics, SimulationSettings(
        dynamic_pressure=model.dynamic_pressure, n_steps=1), run_id="probe")
    exact = probe.info.reference_flutter_dynamic_pressure
    return SimulationRun(model, aerodynamics, SimulationSettings(
        dynamic_pressure=0.5 * exact, n_steps=n_steps, excitation="random", seed=seed),
        run_id=run_id)


def _paced_source(port: int, source: str, pace: float, n_samples: int, results) -> None:
    """A paced source process: the Jones simulation of :func:`_simulate_jones`
    (``stream_run``) or a replay of its recording (``replay``, at the speed that gives
    ``pace``); its CPU seconds and voluntary context switches while it publishes
    ``n_samples`` at ``pace``."""
    import resource
    import tempfile
    from pathlib import Path

    from flutterscope.adapters.publisher import RunPublisher
    from flutterscope.adapters.replay import replay
    from flutterscope.adapters.simulation_run import stream_run
    from flutterscope.files.recording import RecordingWriter
    from flutterscope.wire.session import open_session

    simulation = _jones_simulation("paced", 0, n_steps=n_samples)

    def measured(publish) -> None:
        before, cpu = resource.getrusage(resource.RUSAGE_SELF), time.process_time()
        published = publish()
        after = resource.getrusage(resource.RUSAGE_SELF)
        results.put((published, time.process_time() - cpu, after.ru_nvcsw - before.ru_nvcsw))

    if source == "simulation":
        with RunPublisher(simulation.info, role="client", port=port,
                          wait_for_subscriber=20.0) as publisher:
            measured(lambda: stream_run(simulation, publisher=publisher, pace=pace)[0])
        return
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "paced.mcap"
        with RecordingWriter(path) as writer:
            stream_run(simulation, writer=writer)
        with open_session(role="client", port=port) as session:
            measured(lambda: sum(replay(path, session, speed=pace * simulation.dt,
                                        wait_for_subscriber=20.0).n_samples.values()))


#: The paced sources of :func:`paced_publisher_cpu`: ``sim --pace`` and ``replay --speed``.
PACED_SOURCES = ("simulation", "replay")


def paced_publisher_cpu(pace: float = 1_000.0, n_samples: int = 5_000,
                        source: str = "simulation") -> dict[str, float]:
    """CPU [us] and voluntary context switches per sample of one paced Jones source of
    :data:`PACED_SOURCES` (the STOP-lag benches' publisher, :func:`_simulate_jones`, or a
    replay of its recording), to a bare subscriber (no STOP)."""
    import zenoh
    from flutterscope.wire.session import free_port, open_session

    port = free_port()
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    with open_session(role="router", port=port) as session:
        subscriber = session.declare_subscriber("flutterscope/run/*/sample",
                                                zenoh.handlers.FifoChannel(2 * n_samples))
        process = context.Process(target=_paced_source,
                                  args=(port, source, pace, n_samples, results))
        process.start()
        published, cpu, switches = results.get(timeout=60 + 2 * n_samples / pace)
        process.join(30)
        subscriber.undeclare()
    return {"cpu_us": 1e6 * cpu / published, "switches": switches / published}


def live_decision_cpu(n_runs: int = N_RUNS, pace: float = 1_000.0) -> dict[str, float]:
    """The tracker's CPU seconds inside the service (``time.thread_time`` of
    ``RunTracker.add_block``) up to the last decision of :func:`stop_lag`'s runs, the
    samples fed by then, and the service thread's CPU by then: what the live service spends
    on the decisions, against :func:`decision_cpu` offline."""
    from flutterscope.online.tracker import RunTracker

    add_block = RunTracker.add_block
    spent = {"tracker": 0.0, "samples": 0}  # and "first": the thread's CPU at the first block
    decided: dict[str, dict] = {}  # by run, in the order decided

    def timed(tracker, block):
        started = time.thread_time()  # the service's thread: this one (stop_lag runs it)
        spent.setdefault("first", started)
        try:
            return add_block(tracker, block)
        finally:
            spent["tracker"] += time.thread_time() - started
            spent["samples"] += len(block)
            if tracker.monitor_.converged_ and tracker.run.run_id not in decided:
                decided[tracker.run.run_id] = {
                    "tracker_cpu": spent["tracker"], "samples": spent["samples"],
                    "service_thread_cpu": time.thread_time() - spent["first"]}

    RunTracker.add_block = timed
    try:
        stop_lag(n_runs=n_runs, pace=pace)
    finally:
        RunTracker.add_block = add_block
    return list(decided.values())[-1]  # the last decision's


def _stop_lag_process(n_runs: int, pace: float, settings, results) -> None:
    results.put(stop_lag(n_runs=n_runs, pace=pace, settings=settings))


def fresh_stop_lag(*, n_runs: int, pace: float,
                   settings: TrackerSettings | None = None) -> list[tuple[int, int]]:
    """:func:`stop_lag` in a fresh process (cold imports, as a service starts)."""
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    process = context.Process(target=_stop_lag_process,
                              args=(n_runs, pace, settings, results))
    process.start()
    rows = results.get(timeout=900)
    process.join(60)
    return rows


def stop_lag(*, n_runs: int, pace: float,
             settings: TrackerSettings | None = None) -> list[tuple[int, int]]:
    """(decision step, samples the run published) per run: the service's ``settings``
    (None: its defaults), the Jones section's run (:func:`_simulate_jones`, seed = the
    run's index) at ``pace`` steps/s each, publishers in their own processes."""
    from flutterscope.live.service import WatchService
    from flutterscope.wire.session import free_port, open_session

    port = free_port()
    context = multiprocessing.get_context("spawn")
    results, ready, go = context.Queue(), context.Queue(), context.Event()
    run_ids = [f"stop{index}" for index in range(n_runs)]
    with open_session(role="router", port=port) as session, \
            WatchService(session, settings=settings) as service:
        processes = [context.Process(target=_simulate_jones,
                                     args=(port, run_id, index, pace, results, ready, go))
                     for index, run_id in enumerate(run_ids)]
        for process in processes:
            process.start()
        _release_together(ready, go, n_runs)
        service.run(threading.Event(), until=lambda: len(service.finished) == n_runs)
        published = {run_id: n for run_id, n, _ in (results.get(timeout=60) for _ in run_ids)}
        for process in processes:
            process.join(30)
    return [(service.finished[run_id].monitor_.converged_at_step_, published[run_id])
            for run_id in run_ids]


def decision_cpu(seed: int = 0) -> tuple[int, float]:
    """(decision step, CPU seconds the tracker spends up to it) for the Jones run offline,
    in blocks of 25 samples as a service that keeps up takes them: the work the service
    must do before it can send the STOP, whatever the pace."""
    from flutterscope.online.estimator_setup import import_numerics
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    import_numerics()
    simulation = _jones_simulation("cpu", seed)
    chunks = list(simulation.chunks())
    tracker = RunTracker(run_description(simulation.info))
    started = time.process_time()
    for first_step, chunk in chunks:
        for start in range(0, chunk.n_steps, 25):
            end = min(chunk.n_steps, start + 25)
            step = np.arange(first_step + start, first_step + end)
            tracker.add_samples(step, step * simulation.dt, chunk.q[start:end],
                                chunk.qdot[start:end], chunk.force[start:end],
                                chunk.qddot[start:end])
            if tracker.monitor_.converged_:
                return tracker.monitor_.converged_at_step_, time.process_time() - started
    raise RuntimeError("the demo's run did not converge")


def least_decision_cpu(seed: int = 0, rounds: int = 3) -> tuple[int, float]:
    """:func:`decision_cpu` the least of ``rounds`` times in this process: the first pays
    for first calls, and on a shared machine the least is the work itself."""
    return min((decision_cpu(seed) for _ in range(rounds)), key=lambda row: row[1])


def lag_estimate_cpu(seed: int = 0) -> tuple[int, float, float]:
    """(lag-root estimates, their CPU seconds, the whole decision's CPU seconds) in
    :func:`decision_cpu`'s run: the share of the decision's work the lag roots take."""
    import flutterscope.ident.rational as rational

    estimate, spent = rational.estimate_lags, []

    def timed(*args, **kwargs):
        started = time.process_time()
        try:
            return estimate(*args, **kwargs)
        finally:
            spent.append(time.process_time() - started)

    rational.estimate_lags = timed
    try:
        _, cpu = decision_cpu(seed)
    finally:
        rational.estimate_lags = estimate
    return len(spent), sum(spent), cpu


def prediction_cost(seed: int = 0, calls: int = 200) -> dict[str, float]:
    """CPU [ms] of one prediction of the Jones run's estimator at its decision (step 321 of
    seed 0), alternately a followed flutter point
    (:func:`~flutterscope.online.predictions.followed_record`) and a traced diagram
    (:func:`~flutterscope.online.predictions.predicted_record`), ``calls`` each."""
    from flutterscope.online.predictions import followed_record, predicted_record
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    simulation = _jones_simulation("cost", seed)
    ((first_step, chunk), *_) = list(simulation.chunks())
    tracker = RunTracker(run_description(simulation.info))
    step = decision_cpu(seed)[0] + 1
    steps = np.arange(first_step, first_step + step)
    tracker.add_samples(steps, steps * simulation.dt, chunk.q[:step], chunk.qdot[:step],
                        chunk.force[:step], chunk.qddot[:step])
    estimator, condition, latest = tracker.estimator_, tracker.run.condition, \
        tracker.latest_prediction_
    roots = condition.structural_roots
    calls_of = {
        "followed": lambda: followed_record(estimator, condition, latest, roots, step=step,
                                            time=0.0, model_name="rational"),
        "traced": lambda: predicted_record(estimator, condition, tracker.grid, roots,
                                           step=step, time=0.0, model_name="rational"),
    }
    spent = dict.fromkeys(calls_of, 0.0)
    for _ in range(calls):
        for name, call in calls_of.items():
            started = time.process_time()
            call()
            spent[name] += time.process_time() - started
    return {name: 1e3 * total / calls for name, total in spent.items()}


def decision_table(baseline: str | None = None, seeds: range = range(8)) -> None:
    """:func:`least_decision_cpu` of each seed in a worktree of ``baseline``
    (:func:`stop_table`'s) and in this tree, alternately, each in a process of its own,
    with :func:`prediction_cost` in this tree."""
    from bench.baseline import Trees, baseline_revision

    revision = baseline_revision(baseline)
    code = ("import json\nfrom bench.bench_service import least_decision_cpu\n"
            "print(json.dumps(least_decision_cpu({seed})))\n")
    print(f"| seed | decision step, {revision} | this tree | tracker CPU to it, {revision} "
          f"[s] | this tree [s] | ratio |")
    print("|---|---|---|---|---|---|")
    totals = {name: 0.0 for name in Trees.names}
    with Trees(revision) as trees:
        for seed in seeds:
            (before_step, before), (step, now) = (
                trees.run_json(name, code.format(seed=seed), bench_tree="this tree")
                for name in trees.names)
            totals["baseline"] += before
            totals["this tree"] += now
            print(f"| {seed} | {before_step} | {step} | {before:.3f} | {now:.3f} | "
                  f"{now / before:.2f} |", flush=True)
    print(f"| all | | | {totals['baseline']:.3f} | {totals['this tree']:.3f} | "
          f"{totals['this tree'] / totals['baseline']:.2f} |")
    code = ("import json\nfrom bench.bench_service import schedule_cpu\n"
            "print(json.dumps(schedule_cpu()))\n")
    with Trees(revision) as trees:
        (before, count), (now, _) = (trees.run_json(name, code, bench_tree="this tree")
                                     for name in trees.names)
    print()
    print(f"The default schedule, 4 modes, {N_DEFAULT_CADENCE:,} samples offline ({count} "
          f"predictions): {before:.1f} us a sample at {revision}, {now:.1f} in this tree "
          f"(ratio {now / before:.2f})")
    cost = prediction_cost()
    print()
    print(f"One prediction at the decision (seed 0), this tree: a followed flutter point "
          f"{cost['followed']:.2f} ms, a traced diagram {cost['traced']:.2f} ms "
          f"(ratio {cost['followed'] / cost['traced']:.2f})")


def schedule_cpu(n_samples: int = N_DEFAULT_CADENCE) -> tuple[float, int]:
    """(CPU [us] a sample, predictions) of a tracker with the default schedule over the
    first ``n_samples`` of the 4-mode run (:func:`four_mode_run`), in blocks of 25: the
    work behind the throughput table's default-schedule row, offline."""
    from flutterscope.online.estimator_setup import import_numerics
    from flutterscope.online.records import PredictionRecord
    from flutterscope.online.tracker import RunTracker
    from flutterscope.wire.convert import run_description

    import_numerics()
    info, (q, qdot, qddot, force) = four_mode_run(n_samples)
    step = np.arange(n_samples)
    tracker = RunTracker(run_description(info))
    predictions = 0
    started = time.process_time()
    for start in range(0, n_samples, 25):
        part = slice(start, start + 25)
        records = tracker.add_samples(step[part], step[part] * info.dt, q[part], qdot[part],
                                      force[part], qddot[part])
        predictions += sum(isinstance(record, PredictionRecord) for record in records)
    return 1e6 * (time.process_time() - started) / n_samples, predictions


#: Each tree's :func:`fresh_stop_lag` as JSON, run in the tree (:class:`bench.baseline.Trees`).
_FRESH_STOP_LAG = ("import json\nfrom bench.bench_service import fresh_stop_lag\n"
                   "print(json.dumps(fresh_stop_lag(n_runs={n_runs}, pace={pace})))\n")


def stop_table(baseline: str | None = None) -> float:
    """The STOP's lag in steps at each pace, 1 and 8 runs: :func:`fresh_stop_lag` of a git
    worktree of ``baseline`` (a revision that has it, 8816a89 or later; None: where this
    branch left main, :func:`bench.baseline.baseline_revision`) and of this tree,
    alternately row by row, each in a process of its own; with the floor the tracker's own
    work before the decision sets (on a core of its own). Returns that work
    (:func:`decision_cpu`'s seconds) the floor was taken from."""
    import os

    from bench.baseline import Trees, baseline_revision

    revision = baseline_revision(baseline)
    step, cpu = least_decision_cpu()
    print(f"The tracker's CPU time up to its decision at step {step}: {cpu:.3f} s "
          f"(load average {os.getloadavg()[0]:.1f})")
    print()
    print(f"| runs | pace [steps/s per run] | STOP lag [steps], this tree, largest over "
          f"the runs | {revision} [steps] | ratio | goal | floor on an idle core [steps] | "
          f"load |")
    print("|---|---|---|---|---|---|---|---|")

    with Trees(revision) as trees:
        for n_runs in STOP_RUNS:
            for pace in STOP_PACES:
                load = os.getloadavg()[0]
                code = _FRESH_STOP_LAG.format(n_runs=n_runs, pace=pace)
                before, lag = (_largest_lag(trees.run_json(name, code)) for name in trees.names)
                verdict = _stop_verdict(pace, lag)
                floor = max(0.0, n_runs * cpu * pace - step)
                print(f"| {n_runs} | {pace:,.0f} | {lag:,} | {before:,} | "
                      f"{lag / max(before, 1):.2f} | {verdict} | {floor:,.0f} | {load:.1f} |",
                      flush=True)
    return cpu


def _stop_verdict(pace: float, lag: int) -> str:
    """The issue's STOP-lag goal at ``pace`` [steps/s] against ``lag`` [steps]: within 100
    steps at 1,000 steps/s, 500 at 5,000; "-" at a pace without a goal."""
    goal = 100 if pace <= 1_000 else 500 if pace >= 5_000 else None
    return "-" if goal is None else f"{goal}: {'met' if lag <= goal else 'not met'}"


def _largest_lag(rows: list[tuple[int, int]]) -> int:
    """The largest STOP lag [steps] of :func:`stop_lag`'s rows: a run whose STOP never came
    ran to its limit, and its lag is the rest of the run."""
    return max(published - (decided + 1) for decided, published in rows)


def lag_setting_stop_table(rounds: int = 3) -> None:
    """The STOP's lag in steps at each pace, 1 and 8 runs, with each lag setting
    (:data:`LAG_SETTINGS`) in this tree, alternately, ``rounds`` times, each in a process of
    its own: what ``--fixed-lags`` buys a service that follows many fast runs."""
    import os

    print("| runs | pace [steps/s per run] | lags | STOP lag [steps], largest over the runs, "
          "each round | median | goal | decision steps (first round) | load |")
    print("|---|---|---|---|---|---|---|---|")
    for n_runs in STOP_RUNS:
        for pace in STOP_PACES:
            lags: dict[str, list[int]] = {name: [] for name, _ in LAG_SETTINGS}
            decisions: dict[str, list[int]] = {}
            load = os.getloadavg()[0]
            for _ in range(rounds):
                for name, options in LAG_SETTINGS:
                    rows = fresh_stop_lag(n_runs=n_runs, pace=pace,
                                          settings=TrackerSettings(**options))
                    lags[name].append(_largest_lag(rows))
                    decisions.setdefault(name, [decided for decided, _ in rows])
            for name, _ in LAG_SETTINGS:
                median = int(np.median(lags[name]))
                verdict = _stop_verdict(pace, median)
                print(f"| {n_runs} | {pace:,.0f} | {name} | "
                      f"{' / '.join(f'{lag:,}' for lag in lags[name])} | {median:,} | "
                      f"{verdict} | {', '.join(map(str, decisions[name]))} | {load:.1f} |",
                      flush=True)


def throughput_table(info, arrays) -> None:
    """Samples/s of the service against bare zenoh (:func:`measure_bare`, measured before,
    between and after the service's rows of a case, its best the baseline), the 4-mode
    case's ``arrays`` published as fast as taken.

    Each cadence twice: over a whole run (:data:`N_BURST` samples a run, 1 and 8 runs), the
    rate the service keeps up, and over a run's start (:data:`N_BURST` shared by the 8 runs;
    :data:`N_DEFAULT_CADENCE` samples with predictions), where the lag-root estimates and the
    growing schedule's dense predictions all fall (:data:`RUN_START`).
    """
    print(_THROUGHPUT_HEADER)
    for row in _throughput_cases():
        print(_throughput_row(info, arrays, *row), flush=True)


#: A run's first samples: those of the lag-root estimates before the roots settle and of the
#: growing prediction schedule's densest part (25 to 500 samples apart up to 4,000).
RUN_START = "start"
#: A run's whole length in the throughput table.
WHOLE_RUN = "whole run"


#: The throughput table's header.
_THROUGHPUT_HEADER = (
    "| runs | samples a run | part of the run | cadence | lags | samples/s (service) | "
    "vs estimated | samples/s (bare zenoh, best of 3: all 3) | vs bare | goal |\n"
    "|---|---|---|---|---|---|---|---|---|---|")


def _throughput_cases() -> list[tuple]:
    """(runs, samples a run, part, cadence, its TrackerSettings fields, goal) of each row."""
    from flutterscope.cli.tracker_options import prediction_cadence

    defaults = TrackerSettings()  # RunTracker's: the rows below say what they ran
    fixed_cadence = {"predict_growth": 0.0}
    default = (f"default (predictions {prediction_cadence(defaults)}; estimates every "
               f"{defaults.estimate_every})")
    growth_0 = (f"--predict-growth 0 (predictions "
                f"{prediction_cadence(replace(defaults, **fixed_cadence))})")
    identification = ("identification only", IDENTIFICATION_ONLY, GOAL_IDENTIFICATION)
    predicting = (default, {}, GOAL_PREDICTING)
    return [
        (1, N_BURST, WHOLE_RUN, *identification),
        (N_RUNS, N_BURST, WHOLE_RUN, *identification),
        (N_RUNS, N_BURST // N_RUNS, RUN_START, *identification),
        (1, N_BURST, WHOLE_RUN, *predicting),
        (N_RUNS, N_BURST, WHOLE_RUN, *predicting),
        (1, N_DEFAULT_CADENCE, RUN_START, *predicting),
        (1, N_DEFAULT_CADENCE, RUN_START, growth_0, fixed_cadence, GOAL_PREDICTING),
    ]


def _throughput_row(info, arrays, n_runs: int, n_steps: int, part: str, cadence: str,
                   cadence_options: dict, goal: float) -> str:
    """The table's rows of one case, a row per lag setting (:data:`LAG_SETTINGS`)."""
    burst = tuple(array[:n_steps] for array in arrays)
    # Bare zenoh before, between and after the service's rows, its best the baseline: its
    # own rate (a Python publisher and subscriber) moves by up to 2x from one run to the
    # next on this machine, more than the differences the ratio is for.
    bares = [measure_bare(info, burst, n_runs=n_runs, rate=RATE_BURST)["rate"]]
    rates = []
    for _, lag_options in LAG_SETTINGS:
        settings = TrackerSettings(**cadence_options, **lag_options)
        rates.append(measure_service(info, burst, n_runs=n_runs, rate=RATE_BURST,
                                     settings=settings)["rate"])
        bares.append(measure_bare(info, burst, n_runs=n_runs, rate=RATE_BURST)["rate"])
    bare = max(bares)
    spread = " / ".join(f"{each:,.0f}" for each in bares)
    rows = []
    for (lags, _), rate in zip(LAG_SETTINGS, rates, strict=True):
        verdict = "met" if rate >= goal * bare else "not met"
        rows.append(f"| {n_runs} | {n_steps:,} | {part} | {cadence} | {lags} | {rate:,.0f} | "
                    f"{rate / rates[0]:.2f} | {bare:,.0f}: {spread} | {rate / bare:.2f} | "
                    f"{goal:g}: {verdict} |")
    return "\n".join(rows)


def publisher_table(baseline: str | None = None, rounds: int = 2) -> None:
    """:func:`paced_publisher_cpu` of each of :data:`PACED_SOURCES` at 1,000 and 5,000
    steps/s, this tree's bench with the package of a worktree of ``baseline``
    (:func:`stop_table`'s) and of this tree, alternately, each in a process of its own."""
    from bench.baseline import Trees, baseline_revision

    revision = baseline_revision(baseline)
    print(f"| source | pace [steps/s] | round | CPU per sample, {revision} [us] | this tree [us] "
          f"| voluntary switches per sample, {revision} | this tree |")
    print("|---|---|---|---|---|---|---|")
    with Trees(revision) as trees:
        for source in PACED_SOURCES:
            for pace in (1_000.0, 5_000.0):
                code = ("import json\nfrom bench.bench_service import paced_publisher_cpu\n"
                        f"print(json.dumps(paced_publisher_cpu({pace}, source={source!r})))\n")
                for index in range(rounds):
                    before, now = (trees.run_json(name, code, bench_tree="this tree")
                                   for name in trees.names)
                    print(f"| {source} | {pace:,.0f} | {index + 1} | {before['cpu_us']:.0f} | "
                          f"{now['cpu_us']:.0f} | {before['switches']:.2f} | "
                          f"{now['switches']:.2f} |", flush=True)


def main(baseline: str | None = None) -> None:
    """Every table; the STOP lag's and the paced publisher's against ``baseline``
    (:func:`stop_table`, :func:`publisher_table`)."""
    info, arrays = four_mode_run(N_BURST)
    paced = tuple(array[:N_PACED] for array in arrays)
    decision_table(baseline)
    print()
    offline_cpu = stop_table(baseline)
    print()
    lag_setting_stop_table()
    print()
    publisher_table(baseline)
    print()
    live = live_decision_cpu()
    print(f"Live, {N_RUNS} runs at 1,000 steps/s: the tracker's CPU to the last decision "
          f"{live['tracker_cpu']:.3f} s over {live['samples']:,} samples (the service "
          f"thread's {live['service_thread_cpu']:.3f} s); offline (decision_cpu) "
          f"{offline_cpu:.3f} s a run")
    print()
    throughput_table(info, arrays)
    print()
    print("| stage, 4 modes, offline | cost per sample [us] |")
    print("|---|---|")
    for stage, cost in cost_breakdown(info, tuple(a[:20_000] for a in arrays)).items():
        print(f"| {stage} | {cost:.1f} |")
    print()
    print("| runs | rate per run [samples/s] | lags | latency median [ms] | p99 [ms] | "
          "p99 vs estimated | bare zenoh median [ms] | p99 [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    for n_runs in (1, N_RUNS):
        rate = PACE / n_runs
        bare = measure_bare(info, paced, n_runs=n_runs, rate=rate)
        baseline = None
        for lags, lag_options in LAG_SETTINGS:
            settings = TrackerSettings(**IDENTIFICATION_ONLY, **lag_options)
            service = measure_service(info, paced, n_runs=n_runs, rate=rate, settings=settings)
            baseline = baseline or service["p99_ms"]
            print(f"| {n_runs} | {rate:,.0f} | {lags} | {service['median_ms']:.2f} | "
                  f"{service['p99_ms']:.2f} | {service['p99_ms'] / baseline:.2f} | "
                  f"{bare['median_ms']:.2f} | {bare['p99_ms']:.2f} |", flush=True)
    print()
    print("| seed | predictions | lags | steps to convergence | run limit | saved | "
          "flutter error at stop | at the limit |")
    print("|---|---|---|---|---|---|---|---|")
    for schedule, schedule_options in SCHEDULES:
        for lags, lag_options in LAG_SETTINGS:
            rows = early_stopping(TrackerSettings(**schedule_options, **lag_options))
            for seed, used, limit, error_stop, error_end in rows:
                steps, saved = ("never", "-") if used is None else (
                    f"{used:,}", f"{100 * (1 - used / limit):.0f} %")
                print(f"| {seed} | {schedule} | {lags} | {steps} | {limit:,} | {saved} | "
                      f"{error_stop:+.3f} % | {error_end:+.3f} % |", flush=True)


if __name__ == "__main__":
    from bench.baseline import parse_baseline

    main(parse_baseline("python -m bench.bench_service", __doc__.split("\n\n")[0]))
