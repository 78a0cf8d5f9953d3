"""A built-in simulation run: the model at one dynamic pressure, its RunInfo with the exact
reference answer, its samples chunk by chunk, and :func:`stream_run`, which records and/or
publishes them (the ``sim`` command).

The reference fields come from the linear system the simulation integrates: the tracked
structural branches of :func:`flutterscope.model.statespace.aeroelastic_system` at the run's
dynamic pressure (frequency, damping ratio per mode) and the flutter point of a density sweep
at the model's velocity (docs/method.md §1.4: other dynamic pressures are other densities).
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from flutterscope.adapters.publisher import pace_wait
from flutterscope.live.signals import stop_on_signals
from flutterscope.model.aeroelastic import AeroelasticModel
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import WarnOnce, trace_branches
from flutterscope.model.newmark import (
    DivergedResponse,
    Excitation,
    NewmarkSimulation,
    Nonlinearity,
    Trajectory,
    add_measurement_noise,
    channel_rms,
    default_time_step,
    validate_time_step,
)
from flutterscope.model.statespace import RationalAerodynamics, aeroelastic_system, modal_properties
from flutterscope.validation import validate_count, validate_number
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import encode_samples
from flutterscope.wire.keys import run_key

logger = logging.getLogger(__name__)

# Reference flutter search: density sweep from 0 to this multiple of the larger of the
# run's and the model's own dynamic pressure, in this many points.
FLUTTER_SEARCH_FACTOR = 4.0
FLUTTER_SEARCH_POINTS = 41
# Default excitation amplitude: the force that deflects each mode statically by this [-].
DEFAULT_STATIC_DEFLECTION = 0.01


@dataclass(frozen=True)
class SimulationSettings:
    """What ``flutterscope sim`` was asked to do.

    Attributes
    ----------
    dynamic_pressure : float
        [Pa].
    n_steps : int or None
        Samples to produce, including the initial one at t = 0.
    duration : float or None
        ... or the simulated time they cover [s] (``n_steps = round(duration / dt) + 1``);
        exactly one of the two.
    dt : float or None
        [s], at least 4 samples per period of the fastest mode (``validate_time_step``);
        ``None``: 40.
    excitation : str
        See :class:`~flutterscope.model.newmark.Excitation`.
    amplitude : float or None
        [N] (> 0) on every mode; ``None``: per mode the force that deflects it statically by
        ``DEFAULT_STATIC_DEFLECTION``.
    noise : float
        Measurement noise, relative to each channel's RMS [-].
    seed : int
        >= 0.
    nonlinearities : tuple of Nonlinearity
    chunk_steps : int
        Samples integrated per chunk (memory bound; the noise RMS is taken on the first).
    """

    dynamic_pressure: float
    n_steps: int | None = None
    duration: float | None = None
    dt: float | None = None
    excitation: str = "random"
    amplitude: float | None = None
    noise: float = 0.0
    seed: int = 0
    nonlinearities: tuple[Nonlinearity, ...] = ()
    chunk_steps: int = 16384


class SimulationRun:
    """The model, its rational aerodynamics and the settings, ready to produce samples.

    ``warn_once`` (a :class:`~flutterscope.model.flutter.WarnOnce`, optional) logs the
    warnings of the reference sweeps that fill :attr:`info`, each once: pass one to several
    runs of one model (the demo's probe and its run) to hear each warning once.

    Attributes
    ----------
    simulation : NewmarkSimulation
    info : RunInfo
        With the reference fields filled in.
    """

    def __init__(
        self,
        model: AeroelasticModel,
        aerodynamics: RationalAerodynamics,
        settings: SimulationSettings,
        *,
        run_id: str,
        source: str = "flutterscope sim (Newmark average acceleration)",
        warn_once: WarnOnce | None = None,
    ):
        if (settings.n_steps is None) == (settings.duration is None):
            raise ValueError(
                f"n_steps, duration: expected exactly one of them; found {settings.n_steps!r} "
                f"and {settings.duration!r}"
            )
        validate_number(settings.noise, "noise", "[-]", allow_zero=True)
        if settings.amplitude is not None:
            validate_number(settings.amplitude, "amplitude", "[N] (impulse: [N s])")
        validate_count(settings.seed, "seed", minimum=0)
        self.model, self.aerodynamics, self.settings = model, aerodynamics, settings
        dynamic_pressure = settings.dynamic_pressure
        # the eigenvalues at the run's condition set the default step and bound a given one
        eigenvalues = np.linalg.eigvals(aeroelastic_system(
            model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length,
            model.velocity, dynamic_pressure,
        ))
        dt = (default_time_step(eigenvalues) if settings.dt is None
              else validate_time_step(settings.dt, eigenvalues))
        self.simulation = NewmarkSimulation(
            model.mass,
            model.damping,
            model.stiffness,
            aerodynamics,
            reference_length=model.reference_length,
            velocity=model.velocity,
            dynamic_pressure=dynamic_pressure,
            dt=dt,
            nonlinearities=settings.nonlinearities,
        )
        self.n_steps = (
            settings.n_steps
            if settings.n_steps is not None
            else int(round(settings.duration / self.simulation.dt)) + 1
        )
        if not self.n_steps >= 1:
            raise ValueError(f"n_steps: expected an integer >= 1; found {self.n_steps!r}")
        # the reference sweeps' warnings, once each (a caller building several runs of one
        # model passes one for all of them)
        self.info = self._run_info(run_id, source, WarnOnce() if warn_once is None else warn_once)

    @property
    def dt(self) -> float:
        return self.simulation.dt

    def chunks(self) -> Iterator[tuple[int, Trajectory]]:
        """``(first_step, trajectory)`` chunks covering steps ``0 .. n_steps - 1``.

        Raises
        ------
        DivergedResponse
            After the chunk that ends where the response diverged (the system is unstable
            at the run's dynamic pressure); its ``step`` is the run's step.
        """
        n_steps = self.n_steps
        model, settings = self.model, self.settings
        rng = np.random.default_rng(settings.seed)
        excitation = Excitation(
            settings.excitation, self._amplitude(), self.dt, self._frequency_band(), rng
        )
        noise_rng = np.random.default_rng([settings.seed, 1])
        q0, qdot0 = excitation.initial_conditions(model.mass, model.stiffness)
        first_force = excitation.next(1)
        state = self.simulation.initial_state(q0, qdot0, first_force[0])
        # the first chunk starts with the initial sample at t = 0, the others continue
        chunk = self.simulation.trajectory_of(state, first_force)
        rms, step, diverged = None, 0, None
        while step < n_steps:
            n_new = min(settings.chunk_steps, n_steps - step) - (
                chunk.n_steps if chunk is not None else 0
            )
            if n_new > 0:
                try:
                    trajectory, state = self.simulation.run(state, excitation.next(n_new))
                except DivergedResponse as error:  # yield the samples before it, then raise
                    trajectory, diverged = error.trajectory, error
                chunk = trajectory if chunk is None else _concatenate(chunk, trajectory)
            if chunk.n_steps > 0:
                rms = channel_rms(chunk) if rms is None else rms
                yield step, add_measurement_noise(chunk, settings.noise, rms, noise_rng)
            if diverged is not None:
                raise DivergedResponse(step + chunk.n_steps, chunk)
            step += chunk.n_steps
            chunk = None

    def _amplitude(self) -> np.ndarray:
        if self.settings.amplitude is not None:
            return np.full(self.model.n_modes, float(self.settings.amplitude))
        diagonal = np.diag(self.model.stiffness).copy()
        # rigid-body modes have no stiffness: scale them like the stiffest mode instead
        diagonal[diagonal <= 0] = diagonal.max() if diagonal.max() > 0 else 1.0
        return DEFAULT_STATIC_DEFLECTION * diagonal

    def _frequency_band(self) -> tuple[float, float]:
        frequencies = np.abs(
            structural_eigenvalues(self.model.mass, self.model.damping, self.model.stiffness).imag
        )
        frequencies = frequencies[frequencies > 0]
        if frequencies.size == 0:
            return (0.1, 1.0)
        return (0.5 * frequencies.min(), 1.5 * frequencies.max())

    def _run_info(self, run_id: str, source: str, warn_once: WarnOnce) -> pb.RunInfo:
        model, dynamic_pressure = self.model, self.settings.dynamic_pressure
        density = 2 * dynamic_pressure / model.velocity**2
        info = pb.RunInfo(
            run_id=run_id,
            modes=list(model.modes),
            dt=self.dt,
            dynamic_pressure=dynamic_pressure,
            velocity=model.velocity,
            density=density,
            reference_length=model.reference_length,
            mass=model.mass.ravel(),
            damping=model.damping.ravel(),
            stiffness=model.stiffness.ravel(),
            source=source,
            model_name=model.name,
            description=_describe(self.settings),
        )
        if model.mach is not None:
            info.mach = model.mach
        eigenproblem = statespace_eigenproblem(
            model.mass, model.damping, model.stiffness, self.aerodynamics, model.reference_length
        )
        start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
        velocity = np.full(FLUTTER_SEARCH_POINTS, model.velocity)
        if density > 0:
            # the run's own condition: track the structural branches from density 0 to it
            at_run = trace_branches(
                eigenproblem, velocity[:8], np.linspace(0, density, 9)[1:], start,
                warn_once=warn_once,
            )
            frequency, damping_ratio = at_run.frequency[-1], at_run.damping_ratio[-1]
        else:
            frequency, damping_ratio = modal_properties(start)
        info.reference_frequency.extend(frequency)
        info.reference_damping_ratio.extend(damping_ratio)
        top = FLUTTER_SEARCH_FACTOR * max(dynamic_pressure, model.dynamic_pressure)
        densities = np.linspace(0, 2 * top / model.velocity**2, FLUTTER_SEARCH_POINTS + 1)[1:]
        sweep = trace_branches(eigenproblem, velocity, densities, start, warn_once=warn_once)
        if sweep.flutter is not None:
            info.reference_flutter_dynamic_pressure = sweep.flutter.dynamic_pressure
            info.reference_flutter_frequency = sweep.flutter.frequency
        else:
            logger.info("no flutter up to %.4g Pa in the reference sweep", top)
        return info


def _concatenate(first: Trajectory, second: Trajectory) -> Trajectory:
    return Trajectory(
        *(
            np.vstack([getattr(first, name), getattr(second, name)])
            for name in ("q", "qdot", "qddot", "force", "excitation")
        )
    )


def _describe(settings: SimulationSettings) -> str:
    nonlinear = ", ".join(f"{n.kind} mode {n.mode} {n.value:g}" for n in settings.nonlinearities)
    return (
        f"excitation={settings.excitation} amplitude={settings.amplitude} "
        f"noise={settings.noise:g} seed={settings.seed}"
        + (f" nonlinear: {nonlinear}" if nonlinear else "")
    )


class StreamInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) or SIGTERM ended :func:`stream_run`; the samples that went out were
    recorded.

    Attributes
    ----------
    n_samples : int
        Samples produced, steps ``0 .. n_samples - 1``: in the recording when there is one
        (every published sample included), else published.
    signal_number : int
        The signal that ended it (SIGINT also when the stream's owner set its ``stop``): a
        command exits with ``128 + signal_number``, as the signal's default would.
    """

    def __init__(self, n_samples: int, signal_number: int = signal.SIGINT):
        super().__init__(n_samples)
        self.n_samples = n_samples
        self.signal_number = signal_number


def encoded_samples(first_step: int, dt: float, trajectory: Trajectory) -> list[bytes]:
    """Encoded Samples of a chunk, steps from ``first_step``, ``time = step dt``."""
    time = dt * np.arange(first_step, first_step + trajectory.n_steps)
    vectors = (
        trajectory.q,
        trajectory.qdot,
        trajectory.qddot,
        trajectory.force,
        trajectory.excitation,
    )
    return encode_samples(first_step, time, vectors)


def stream_run(
    run: SimulationRun, *, writer=None, publisher=None, pace: float | None = None,
    stop: threading.Event | None = None,
) -> tuple[int, bool]:
    """Produce the whole run into a recording and/or over zenoh, chunk by chunk.

    Parameters
    ----------
    run : SimulationRun
        Or anything with its ``info`` and ``chunks()``.
    writer : RecordingWriter, optional
        Gets the RunInfo and every sample, ``log_time`` = start + simulated time (so that a
        replay paces by the simulation): a chunk at once, or with ``publisher`` the
        published samples as they go out, every ``flush_messages`` of them or
        ``flush_seconds``, so that a killed stream's file holds all but the last flushes'.
    publisher : RunPublisher, optional
        Open; gets every sample until a Control STOP arrives (the recording then ends at
        the same sample).
    pace : float, optional
        Publish at most this many samples per second of wall-clock time [1/s], as a solver
        of that speed would (sample ``n`` goes out no earlier than ``n / pace`` s after
        sample 0, less :data:`~flutterscope.adapters.publisher.PACE_SLACK`:
        :func:`~flutterscope.adapters.publisher.pace_wait`); a run that falls behind
        catches up without sleeping. Steps per second, not a real-time factor, because a
        solver's speed is counted in steps. Needs ``publisher``; ``None`` (default): as fast
        as the subscribers take them.
    stop : threading.Event, optional
        Set (by another thread) to end the stream between two samples as Ctrl-C does: a
        stream in a thread of its own, which no signal reaches.

    Returns
    -------
    n_samples : int
        Samples produced.
    stopped : bool
        Whether a Control STOP ended the run early.

    Raises
    ------
    StreamInterrupted
        On Ctrl-C or SIGTERM (or ``stop``), once every published sample is recorded too.
    """
    if pace is not None:
        if publisher is None:
            raise ValueError("pace needs a publisher: a recording alone is written at once")
        validate_number(pace, "pace", "[samples/s]")
    info = run.info
    start_ns = time.time_ns()
    sample_topic = run_key(info.run_id, "sample")
    if writer is not None:
        writer.write_message(run_key(info.run_id, "info"), info, log_time=start_ns)
    before_samples = writer.n_messages if writer is not None else 0
    n_samples = 0
    first_step, datas = 0, []  # the chunk in progress: its samples from step first_step
    first_published = None  # the pace counts from the first sample, not from set-up
    # Ctrl-C and SIGTERM set the event, and the stream raises KeyboardInterrupt itself
    # between two samples, never between a sample's put and its count (the sample would have
    # gone out uncounted, so unrecorded)
    with stop_on_signals(stop) as interruption:
        interrupted = interruption.event
        try:
            if publisher is not None:
                publisher.interrupt = interrupted  # Ctrl-C ends a wait for a subscriber too
            for first_step, chunk in run.chunks():
                datas = encoded_samples(first_step, info.dt, chunk)
                recorded = 0  # of the chunk's samples, in the recording already
                if publisher is not None:
                    last_recorded = time.monotonic()
                    for index, data in enumerate(datas, start=n_samples):
                        if pace is not None:
                            now = time.perf_counter()
                            first_published = (now if first_published is None
                                               else first_published)
                            wait = pace_wait(index / pace, now - first_published)
                            if wait:
                                time.sleep(wait)
                        if interrupted.is_set():
                            raise KeyboardInterrupt
                        if publisher.stop_requested:  # after the wait: a STOP may come in it
                            break
                        publisher.publish_encoded(data, index)
                        if writer is not None:  # as they go out: a kill loses a flush's worth
                            now, published = time.monotonic(), index + 1 - n_samples
                            if (published - recorded >= writer.flush_messages
                                    or now - last_recorded >= writer.flush_seconds):
                                _record(writer, sample_topic, start_ns, info.dt,
                                        first_step + recorded, datas[recorded:published])
                                recorded, last_recorded = published, now
                    datas = datas[: publisher.n_published - n_samples]
                if writer is not None:
                    _record(writer, sample_topic, start_ns, info.dt, first_step + recorded,
                            datas[recorded:])
                n_samples += len(datas)
                if publisher is not None and publisher.stop_requested:
                    return n_samples, True
                if interrupted.is_set():
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            if writer is None:
                n_produced = n_samples if publisher is None else publisher.n_published
                raise StreamInterrupted(n_produced, interruption.signal_number) from None
            # Ctrl-C or SIGTERM: the published samples of the chunk in progress go into the
            # recording too (its owner finishes the file): it holds every sample that went out.
            n_recorded = writer.n_messages - before_samples
            if publisher is not None:
                missing = datas[n_recorded - first_step : publisher.n_published - first_step]
                _record(writer, sample_topic, start_ns, info.dt, n_recorded, missing)
            raise StreamInterrupted(writer.n_messages - before_samples,
                                    interruption.signal_number) from None
    return n_samples, False


def _record(writer, topic: str, start_ns: int, dt: float, first_step: int,
            datas: list[bytes]) -> None:
    """Write encoded samples from ``first_step`` on, ``log_time`` = start + step dt."""
    steps = np.arange(first_step, first_step + len(datas))
    log_times = start_ns + np.round(steps * dt * 1e9).astype(np.int64)
    writer.write_many(topic, datas, log_times.tolist())
