"""Runs of the Jones typical section for the service tests: the built-in Newmark simulation
at half the exact flutter dynamic pressure with random forcing on both modes.

The exact flutter dynamic pressure comes from the eigenvalues of the exact state space
(``reference_systems.Section.flutter_dynamic_pressure``), independent of any identifier.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from flutterscope.adapters.publisher import RunPublisher
from flutterscope.adapters.simulation_run import stream_run
from flutterscope.files.recording import RecordingWriter
from flutterscope.model.newmark import NewmarkSimulation, Trajectory, default_time_step
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import decode, make_sample
from flutterscope.wire.keys import alive_key
from flutterscope.wire.session import free_port, open_session

from tests.reference_systems import typical_section

if TYPE_CHECKING:
    import zenoh

MODES = ("plunge", "pitch")
#: ``python -c`` code that runs the command line with the arguments after it (a subprocess
#: that can be killed with -9 or sent SIGINT, unlike an in-process ``main``).
CLI_CODE = "import sys; from flutterscope.cli import main; sys.exit(main())"


@dataclass(frozen=True)
class SimulatedRun:
    info: pb.RunInfo
    exact_flutter_dynamic_pressure: float
    trajectory: Trajectory

    @property
    def n_steps(self) -> int:
        return self.trajectory.n_steps

    def chunks(self):
        """The whole run as one chunk, as :meth:`SimulationRun.chunks` yields them."""
        yield 0, self.trajectory

    def arrays(self, steps: slice = slice(None)):
        """(step, time, q, qdot, force, qddot) of the tracker's ``add_samples``."""
        t = self.trajectory
        step = np.arange(self.n_steps)[steps]
        return step, step * self.info.dt, t.q[steps], t.qdot[steps], t.force[steps], \
            t.qddot[steps]


@lru_cache(maxsize=8)
def jones_run(run_id: str = "jones", n_steps: int = 3000, seed: int = 1) -> SimulatedRun:
    section = typical_section()
    flutter = section.flutter_dynamic_pressure()
    dynamic_pressure = 0.5 * flutter
    excitation = 0.1 * np.random.default_rng(seed).standard_normal((n_steps, 2))
    return _newmark_run(section, flutter, dynamic_pressure,
                        2 * dynamic_pressure / section.velocity**2, excitation,
                        run_id=run_id, model_name="jones typical section")


def drifting_jones_run(n_steps: int = 3000, seed: int = 1) -> SimulatedRun:
    """:func:`jones_run` with a force the motion does not explain, as a flow solver's mean
    force drifts: a constant plus a linear drift per mode (0.05 and 0.05 more by the end,
    times the forcing's standard deviation), felt by the structure and published in the force.
    The RunInfo's exact answer is the section's: the disturbance changes no eigenvalue."""
    section = typical_section()
    flutter = section.flutter_dynamic_pressure()
    dynamic_pressure = 0.5 * flutter
    excitation = 0.1 * np.random.default_rng(seed).standard_normal((n_steps, 2))
    drift = 0.1 * (0.5 + 0.5 * np.arange(n_steps) / (n_steps - 1))[:, None] * np.ones(2)
    return _newmark_run(section, flutter, dynamic_pressure,
                        2 * dynamic_pressure / section.velocity**2, excitation + drift,
                        run_id="drifting", model_name="jones typical section",
                        published=lambda trajectory: trajectory.force + drift)


#: The dimensional section of a first-time user's own solver: b = 0.5 m, 5 and 10 Hz, Jones'
#: two lags, mu = 54 at sea level, flown at 78.6 m/s and sea-level density (3784 Pa, 61 %
#: of its exact flutter dynamic pressure along that velocity, 6233 Pa).
SECTION_VELOCITY = 78.6
SECTION_DENSITY = 1.225


def dimensional_section():
    """The dimensional section of :func:`section_run` (a ``tests.reference_systems.Section``
    flown at :data:`SECTION_VELOCITY`)."""
    return typical_section(mu=54.0, reference_length=0.5, pitch_frequency=2 * np.pi * 10,
                           sigma=0.5, reference_density=SECTION_DENSITY,
                           velocity=SECTION_VELOCITY)


@lru_cache(maxsize=8)
def section_run(run_id: str = "section", n_steps: int = 3000, seed: int = 2, *,
                plunge_force_sign: float = 1.0,
                excitation_in_force: bool = False) -> SimulatedRun:
    """The dimensional section's Newmark run with random forcing on both modes, published as
    a user's solver would: ``plunge_force_sign = -1`` flips the plunge force (lift published
    for a plunge positive down), ``excitation_in_force`` adds the forcing to the published
    force. The RunInfo carries the exact answer of the section itself either way."""
    section = dimensional_section()
    scale = 1e-3 * np.diag(section.stiffness)  # about a millimetre and a milliradian
    excitation = scale * np.random.default_rng(seed).standard_normal((n_steps, 2))

    def published(trajectory: Trajectory) -> np.ndarray:
        force = trajectory.force * np.array([plunge_force_sign, 1.0])
        return force + trajectory.excitation if excitation_in_force else force

    return _newmark_run(section, section.flutter_dynamic_pressure(upper=1e5),
                        0.5 * SECTION_DENSITY * SECTION_VELOCITY**2, SECTION_DENSITY, excitation,
                        run_id=run_id, model_name="dimensional section", published=published)


def _newmark_run(section, flutter: float, dynamic_pressure: float, density: float,
                 excitation: np.ndarray, *, run_id: str, model_name: str,
                 published=None) -> SimulatedRun:
    """The section's Newmark run at ``dynamic_pressure`` under ``excitation`` from rest, 40
    samples per fastest period, with its exact answer in the RunInfo; ``published(trajectory)``
    is the force the run publishes (default: the aerodynamic force)."""
    dt = default_time_step(section.eigenvalues(dynamic_pressure))
    simulation = NewmarkSimulation(
        section.mass, section.damping, section.stiffness, section.aerodynamics,
        reference_length=section.reference_length, velocity=section.velocity,
        dynamic_pressure=dynamic_pressure, dt=dt,
    )
    state = simulation.initial_state(np.zeros(2), np.zeros(2), excitation[0])
    trajectory, _ = simulation.run(state, excitation)
    if published is not None:
        trajectory = dataclasses.replace(trajectory, force=published(trajectory))
    exact = section.structural_eigenvalues(dynamic_pressure)
    info = pb.RunInfo(
        run_id=run_id, modes=MODES, dt=dt, dynamic_pressure=dynamic_pressure,
        velocity=section.velocity, density=density,
        reference_length=section.reference_length, mass=section.mass.ravel(),
        damping=section.damping.ravel(), stiffness=section.stiffness.ravel(),
        source="tests", reference_frequency=np.abs(exact.imag),
        reference_damping_ratio=-exact.real / np.abs(exact),
        reference_flutter_dynamic_pressure=flutter, model_name=model_name,
    )
    return SimulatedRun(info, flutter, trajectory)


class HeldPublisher(RunPublisher):
    """A :class:`RunPublisher` whose sample ``n`` (counted from 0) waits until
    ``may_publish(n)``: a run held back by a count its test follows (how far a service got),
    not by the clock. A STOP that comes while it waits ends the wait: that sample is not put
    (as :meth:`RunPublisher.publish_encoded` does when it waits for a subscriber)."""

    def __init__(self, info, may_publish: Callable[[int], bool], **options):
        super().__init__(info, **options)
        self.may_publish = may_publish

    def publish_encoded(self, data: bytes, step: int | None = None) -> None:
        while not self.may_publish(self.n_published):
            if self.stop_requested:
                return
            time.sleep(0.001)
        super().publish_encoded(data, step)


class Leash:
    """Paced runs held to a service by counts, not raced against it: a run's sample ``n``
    waits while it is ``lead`` samples or more past the last step of that run the service's
    tracker took, so that a service slowed by the machine's load decides before the run
    reaches its end, however slow; while the service keeps up, the run keeps its pace.

    :meth:`may_publish` goes to :class:`PublishedRun`, :meth:`on_samples` to the
    :class:`~flutterscope.live.service.WatchService`; :meth:`release` lets every run go
    (the service is gone)."""

    def __init__(self, lead: int = 2000):
        self.lead = lead
        self.fed_to: dict[str, int] = {}  # run id -> the last step its tracker took
        self.released = False

    def on_samples(self, run_id: str, last_step: int, n_samples: int) -> None:
        self.fed_to[run_id] = last_step

    def may_publish(self, run_id: str) -> Callable[[int], bool]:
        return lambda n_published: (self.released
                                    or n_published < self.fed_to.get(run_id, 0) + self.lead)

    def release(self) -> None:
        self.released = True


class PublishedRun(threading.Thread):
    """Publish a simulated run over zenoh, paced, obeying Control STOP: the sim's own
    :func:`~flutterscope.adapters.simulation_run.stream_run`, in a thread.

    ``pace`` [samples/s], ``None``: as fast as the subscribers take them; ``may_publish``:
    sample ``n`` also waits until ``may_publish(n)`` (:class:`HeldPublisher`, :class:`Leash`).
    ``wait_for_subscriber`` [s] only bounds the wait for the match of a service that
    subscribed before the run started (a run that gave up would put samples nobody gets).
    ``n_published`` counts the samples put so far, ``stopped_at`` is the count when a STOP
    ended the run.
    """

    def __init__(self, run, port, *, pace=1000.0, wait_for_subscriber=30.0,
                 may_publish: Callable[[int], bool] | None = None):
        super().__init__(daemon=True)
        self.run_data, self.port, self.pace = run, port, pace
        self.wait_for_subscriber = wait_for_subscriber
        self.may_publish = may_publish
        self.publisher = None
        self.stopped_at = None
        self.error = None

    @property
    def n_published(self) -> int:
        return 0 if self.publisher is None else self.publisher.n_published

    def run(self):
        try:
            options = dict(role="client", port=self.port,
                           wait_for_subscriber=self.wait_for_subscriber)
            publisher = (RunPublisher(self.run_data.info, **options) if self.may_publish is None
                         else HeldPublisher(self.run_data.info, self.may_publish, **options))
            with publisher:
                self.publisher = publisher
                n_samples, stopped = stream_run(self.run_data, publisher=publisher,
                                                pace=self.pace)
                if stopped:
                    self.stopped_at = n_samples
        except Exception as error:  # reported by the test
            self.error = error


class Observer:
    """Another session that listens to what the service publishes."""

    def __init__(self, session):
        self.messages = {"prediction": [], "control": [], "estimate": []}
        #: the same messages by run id: ``by_run[run_id][channel]``
        self.by_run: dict[str, dict[str, list]] = {}
        self.subscriber = session.declare_subscriber("flutterscope/run/*/*", self._on_message)

    def _on_message(self, sample):
        _, _, run_id, channel = str(sample.key_expr).split("/")
        if channel in self.messages:
            message = decode(channel, sample.payload.to_bytes())
            self.messages[channel].append(message)
            self.by_run.setdefault(run_id, {}).setdefault(channel, []).append(message)

    def close(self):
        self.subscriber.undeclare()


def wait_until(condition, timeout: float = 10.0, poll: float = 0.005) -> bool:
    """Poll ``condition`` until it holds (True) or ``timeout`` [s] passes (False)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True


def serve_until(service, done, timeout=90.0):
    deadline = time.monotonic() + timeout
    service.run(threading.Event(), until=lambda: done() or time.monotonic() > deadline)
    assert done(), "the service did not finish in time"


def one_mode_run_info(run_id: str) -> pb.RunInfo:
    """The smallest valid RunInfo: one mode, no aerodynamics."""
    return pb.RunInfo(run_id=run_id, modes=["a"], dt=0.1, mass=[1.0], damping=[0.0],
                      stiffness=[4.0])


def wait_for_token(session, run_id: str, timeout: float = 10.0) -> None:
    """Until the router ``session`` holds the run's liveliness token (a client's declarations
    reach it a moment after the publisher opens)."""
    assert wait_until(lambda: list(session.liveliness().get(alive_key(run_id), timeout=2)),
                      timeout, poll=0.01), f"the token of run {run_id!r} never reached the router"


@contextmanager
def live_run_id(run_id: str) -> Iterator[tuple[zenoh.Session, int]]:
    """A router on a free loopback port and a client RunPublisher of ``run_id`` whose token
    the router already holds: ``(router session, port)``. Another run under ``run_id`` that
    connects to the port is refused (:func:`run_id_in_use`)."""
    port = free_port()
    with open_session(role="router", port=port) as session, \
            RunPublisher(one_mode_run_info(run_id), role="client", port=port,
                         wait_for_subscriber=0):
        wait_for_token(session, run_id)
        yield session, port


def run_id_in_use(run_id: str) -> str:
    """What a run is told when ``run_id`` is live (RunIdInUse), written out here, not
    taken from the publisher."""
    return (f"run id {run_id!r} is already live on the network (its liveliness token "
            f"flutterscope/alive/run/{run_id} exists): another run is publishing under it; "
            "give this run another id (--run-id), or retry in a few seconds if that run has "
            "just ended")


def growing_schedule(n_samples: int, most: int = 500, growth: float = 0.125,
                     fewest: int = 25) -> list[int]:
    """Steps (from 0) of a growing prediction schedule's predictions within ``n_samples``,
    read off its definition: each spacing is ``growth`` times the samples taken, at least
    ``fewest`` and at most ``most`` samples (RunTracker's defaults)."""
    taken, steps = 0, []
    while True:
        taken += min(most, max(fewest, int(np.ceil(growth * taken))))
        if taken > n_samples:
            return steps
        steps.append(taken - 1)


def write_run(path, run: SimulatedRun, scale=lambda step: 1.0,
              settings: pb.TrackerSettings | None = None) -> None:
    """``run`` written as a recording of its info and samples, each sample's signals times
    ``scale(step)``; with ``settings``, a service's TrackerSettings after them."""
    run_id = run.info.run_id
    with RecordingWriter(path) as writer:
        writer.write_message(f"flutterscope/run/{run_id}/info", run.info)
        for step, sample_time, *signals in zip(*run.arrays(), strict=True):
            q, qdot, force, qddot = (scale(step) * signal for signal in signals)
            writer.write_message(f"flutterscope/run/{run_id}/sample",
                                 make_sample(int(step), float(sample_time), q, qdot, qddot, force))
        if settings is not None:
            writer.write_settings(settings)
