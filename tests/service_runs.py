"""Runs of the Jones typical section for the service tests: the built-in Newmark simulation
at half the exact flutter dynamic pressure with random forcing on both modes.

The exact flutter dynamic pressure comes from the eigenvalues of the exact state space
(``ident_simulation.Section.flutter_dynamic_pressure``), independent of any identifier.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from flutterscope.adapters.simulation import NewmarkSimulation, default_time_step
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import make_sample
from ident_simulation import typical_section

MODES = ("plunge", "pitch")


@dataclass(frozen=True)
class SimulatedRun:
    info: pb.RunInfo
    exact_flutter_dynamic_pressure: float
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    force: np.ndarray
    excitation: np.ndarray

    @property
    def n_steps(self) -> int:
        return self.q.shape[0]

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.n_steps) * self.info.dt

    def sample(self, step: int) -> pb.Sample:
        return make_sample(
            step, step * self.info.dt, self.q[step], self.qdot[step], self.qddot[step],
            self.force[step], self.excitation[step],
        )

    def arrays(self, steps: slice = slice(None)):
        """(step, time, q, qdot, force, qddot) of the tracker's ``add_samples``."""
        step = np.arange(self.n_steps)[steps]
        return step, step * self.info.dt, self.q[steps], self.qdot[steps], self.force[steps], \
            self.qddot[steps]


@lru_cache(maxsize=8)
def jones_run(run_id: str = "jones", n_steps: int = 3000, seed: int = 1) -> SimulatedRun:
    section = typical_section()
    flutter = section.flutter_dynamic_pressure()
    dynamic_pressure = 0.5 * flutter
    dt = default_time_step(section.eigenvalues(dynamic_pressure))
    simulation = NewmarkSimulation(
        section.mass, section.damping, section.stiffness, section.aerodynamics,
        reference_length=section.reference_length, velocity=section.velocity,
        dynamic_pressure=dynamic_pressure, dt=dt,
    )
    excitation = 0.1 * np.random.default_rng(seed).standard_normal((n_steps, 2))
    state = simulation.initial_state(np.zeros(2), np.zeros(2), excitation[0])
    trajectory, _ = simulation.run(state, excitation)
    exact = section.structural_eigenvalues(dynamic_pressure)
    info = pb.RunInfo(
        run_id=run_id, modes=MODES, dt=dt, dynamic_pressure=dynamic_pressure,
        velocity=section.velocity, density=2 * dynamic_pressure / section.velocity**2,
        reference_length=section.reference_length, mass=section.mass.ravel(),
        damping=section.damping.ravel(), stiffness=section.stiffness.ravel(),
        source="tests", reference_frequency=np.abs(exact.imag),
        reference_damping_ratio=-exact.real / np.abs(exact),
        reference_flutter_dynamic_pressure=flutter, model_name="jones typical section",
    )
    return SimulatedRun(info, flutter, trajectory.q, trajectory.qdot, trajectory.qddot,
                        trajectory.force, excitation)
