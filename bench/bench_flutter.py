"""p-k against state-space flutter sweeps.

- A 10-mode "physical" random model (symmetric positive-definite mass and stiffness, light
  proportional damping, a GAF table from a random stable Roger form with aerodynamic
  damping): a 200-point p-k sweep on the table against a 200-point state-space sweep on a
  Roger fit of it. The ratio p-k / state space is the figure; the two flutter speeds are
  printed beside it as a check that both did the same job.
- The typical section: a 200-point state-space sweep (the target: well under a second), with the
  Roger fit's own time as the in-run baseline.
"""

from __future__ import annotations

import time

import numpy as np
from flutterscope.files.cases import build_case
from flutterscope.model.aeroelastic import AeroelasticModel, GafTable
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import trace_branches
from flutterscope.model.pk import pk_flutter, rigid_body_modes
from flutterscope.model.rfa import fit_roger
from flutterscope.model.statespace import RationalAerodynamics

N_POINTS = 200
#: Size of the random aerodynamics against the structure: flutter within the sweep.
AERO_SCALE = 0.01
RANDOM_LAGS = (0.1, 0.4)


def random_model(n_modes: int = 10, seed: int = 7) -> AeroelasticModel:
    """Random structure plus a table of a random stable Roger form, sized to flutter."""
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.normal(size=(n_modes, n_modes)))[0]
    mass = basis @ np.diag(rng.uniform(0.5, 2.0, n_modes)) @ basis.T
    frequency = np.sort(rng.uniform(5.0, 60.0, n_modes))  # [rad/s]
    # Stiffness with those modal frequencies for that mass: K = M Phi diag(w^2) Phi^-1.
    shapes = np.linalg.qr(rng.normal(size=(n_modes, n_modes)))[0]
    modal_mass = shapes.T @ mass @ shapes
    stiffness = np.linalg.inv(shapes.T) @ (np.diag(frequency**2) * np.diag(modal_mass)) @ (
        np.linalg.inv(shapes)
    )
    stiffness = 0.5 * (stiffness + stiffness.T)
    damping = 0.002 * stiffness / frequency.mean()
    lags = np.array(RANDOM_LAGS)
    coupling = rng.normal(size=(n_modes, n_modes))
    aero_damping = coupling @ coupling.T / n_modes
    coefficients = AERO_SCALE * np.stack([
        -0.3 * np.eye(n_modes) + 0.6 * rng.normal(size=(n_modes, n_modes)),  # circulatory
        -aero_damping,  # aerodynamic damping
        -0.05 * np.eye(n_modes),  # apparent mass
        0.2 * rng.normal(size=(n_modes, n_modes)),
        0.2 * rng.normal(size=(n_modes, n_modes)),
    ])
    aerodynamics = RationalAerodynamics.from_roger(coefficients, lags)
    k = np.linspace(0.0, 2.0, 25)[1:]
    return AeroelasticModel(
        name="random 10-mode model", modes=tuple(f"m{index}" for index in range(n_modes)),
        mass=mass, damping=damping, stiffness=stiffness, reference_length=1.0,
        velocity=50.0, density=1.0,
        gaf=GafTable(reduced_frequencies=k, values=aerodynamics.evaluate(1j * k)),
    )


def statespace_sweep(model: AeroelasticModel, velocity: np.ndarray, lags=None):
    aerodynamics = fit_roger(model.gaf, lags=lags).aerodynamics
    eigenproblem = statespace_eigenproblem(model.mass, model.damping, model.stiffness,
                                           aerodynamics, model.reference_length)
    start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    return trace_branches(eigenproblem, velocity, np.full(len(velocity), model.density), start,
                          ignore=rigid_body_modes(model))


def timed(function, *args):
    begin = time.perf_counter()
    result = function(*args)
    return time.perf_counter() - begin, result


def main() -> None:
    model = random_model()
    velocity = np.linspace(2.0, 150.0, N_POINTS)
    pk_time, pk = timed(lambda: pk_flutter(model, velocity, np.full(N_POINTS, model.density)))
    ss_time, ss = timed(statespace_sweep, model, velocity, RANDOM_LAGS)
    section = build_case("typical-section")
    section_velocity = np.linspace(0.1, 4.0, N_POINTS)
    fit_time, _ = timed(fit_roger, section.gaf)
    section_time, section_diagram = timed(statespace_sweep, section, section_velocity)

    def speed(diagram):
        return "none" if diagram.flutter is None else f"{diagram.flutter.velocity:.5g} m/s"

    print("| sweep (200 points) | time [s] | ratio | flutter |")
    print("|---|---|---|---|")
    print(f"| 10-mode random, p-k | {pk_time:.3f} | {pk_time / ss_time:.2f} x state space "
          f"| {speed(pk)} |")
    print(f"| 10-mode random, state space (Roger) | {ss_time:.3f} | 1 | {speed(ss)} |")
    print(f"| typical section, state space (Roger) | {section_time:.3f} | "
          f"{section_time / fit_time:.1f} x its Roger fit | {speed(section_diagram)} |")


if __name__ == "__main__":
    main()
