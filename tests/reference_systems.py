"""Exact reference systems and simulations for the identification tests and benchmarks.

The Jones typical section is exactly a Roger model: R.T. Jones' approximation
``C(p) = 1 - 0.165 p/(p + 0.0455) - 0.335 p/(p + 0.3)`` is rational, so Theodorsen's forces
with it are ``A0 + A1 p + A2 p^2 + sum_j A_{j+2} p/(p + beta_j)`` with ``beta = 0.0455, 0.3``.
Simulations step its state space exactly (matrix exponential with the excitation linear
between samples), so the only errors the identifier sees are its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.statespace import RationalAerodynamics, aeroelastic_system
from flutterscope.online.estimator_setup import prefilter_cutoff

JONES_LAGS = np.array([0.0455, 0.3])
JONES_WEIGHTS = np.array([0.165, 0.335])


@dataclass(frozen=True)
class Section:
    """A structure with exact rational aerodynamics at a fixed flight speed."""

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    aerodynamics: RationalAerodynamics
    reference_length: float
    velocity: float

    @property
    def lags(self) -> np.ndarray:
        """The truth's own lag roots [-], increasing: its Roger state matrix is
        ``diag(-beta_j)`` for every mode."""
        return np.unique(-np.diag(self.aerodynamics.state_matrix))

    def system(self, dynamic_pressure: float) -> np.ndarray:
        return aeroelastic_system(
            self.mass,
            self.damping,
            self.stiffness,
            self.aerodynamics,
            self.reference_length,
            self.velocity,
            dynamic_pressure,
        )

    def eigenvalues(self, dynamic_pressure: float) -> np.ndarray:
        return np.linalg.eigvals(self.system(dynamic_pressure))

    def condition(self, dynamic_pressure: float, dt: float) -> RunCondition:
        return RunCondition.from_density(
            density=2 * dynamic_pressure / self.velocity**2,
            velocity=self.velocity,
            reference_length=self.reference_length,
            mass=self.mass,
            damping=self.damping,
            stiffness=self.stiffness,
            dt=dt,
        )

    def flutter_dynamic_pressure(self, upper: float = 1e3) -> float:
        """First zero of the largest real part over all exact eigenvalues (Brent, 1e-13)."""
        growth = lambda qd: np.max(self.eigenvalues(qd).real)  # noqa: E731
        grid = np.geomspace(1e-6 * upper, upper, 3000)  # at rest an undamped structure: Re = 0
        values = np.array([growth(qd) for qd in grid])
        first = int(np.argmax(values > 0))
        if first == 0:
            raise ValueError("no flutter below the upper dynamic pressure")
        return scipy.optimize.brentq(growth, grid[first - 1], grid[first], xtol=1e-13, rtol=1e-14)

    def structural_eigenvalues(self, dynamic_pressure: float) -> np.ndarray:
        """The oscillatory exact eigenvalues (positive imaginary part), by frequency."""
        values = self.eigenvalues(dynamic_pressure)
        values = values[values.imag > 1e-9]
        return values[np.argsort(values.imag)]


def typical_section(
    *,
    jones: bool = True,
    a: float = -0.2,
    e: float = -0.1,
    mu: float = 20.0,
    r2: float = 6 / 25,
    sigma: float = 0.4,
    reference_length: float = 1.0,
    pitch_frequency: float = 1.0,
    reference_density: float = 1.0,
    velocity: float = 2.17,
    structural_damping_ratio: float = 0.0,
) -> Section:
    """Hodges & Pierce pitch-plunge section, ``q = [h, theta]`` (h down [m], theta nose up).

    Theodorsen's lift and moment about the elastic axis (Bisplinghoff, Ashley & Halfman),
    divided by ``rho V^2 / 2``, in ``p = s b / V``; ``jones=False`` gives quasi-steady
    aerodynamics (``C = 1``, no lag states). ``mu`` fixes the mass at ``reference_density``.
    """
    b = reference_length
    mass_per_span = mu * np.pi * reference_density * b**2
    x_theta = e - a
    mass = mass_per_span * np.array([[1.0, b * x_theta], [b * x_theta, b**2 * r2]])
    stiffness = np.diag(
        [mass_per_span * (sigma * pitch_frequency) ** 2, mass[1, 1] * pitch_frequency**2]
    )
    modal_frequency = np.sqrt(np.diag(stiffness) / np.diag(mass))
    damping = np.diag(2 * structural_damping_ratio * modal_frequency * np.diag(mass))
    pi = np.pi
    # Non-circulatory part: f = [-L, M] / q_dyn = N0 + N1 p + N2 p^2 acting on [h, theta].
    noncirculatory_1 = 2 * pi * np.array([[0.0, -b], [0.0, -(b**2) * (0.5 - a)]])
    noncirculatory_2 = 2 * pi * np.array([[-1.0, b * a], [b * a, -(b**2) * (1 / 8 + a**2)]])
    # Circulatory part: C(p) (W0 + W1 p), W from 4 pi C (p h + b theta + b (1/2 - a) p theta).
    lever = np.array([-1.0, b * (a + 0.5)])[:, None]
    w0 = 4 * pi * lever * np.array([[0.0, b]])
    w1 = 4 * pi * lever * np.array([[1.0, b * (0.5 - a)]])
    lags = JONES_LAGS if jones else np.zeros(0)
    weights = JONES_WEIGHTS if jones else np.zeros(0)
    # C W = W0 + (1 - sum c) W1 p + sum_j (-c_j)(W0 - beta_j W1) p/(p + beta_j)
    coefficients = [w0, noncirculatory_1 + (1 - weights.sum()) * w1, noncirculatory_2]
    coefficients += [-c * (w0 - beta * w1) for c, beta in zip(weights, lags, strict=True)]
    return Section(
        mass=mass,
        damping=damping,
        stiffness=stiffness,
        aerodynamics=RationalAerodynamics.from_roger(np.array(coefficients), lags),
        reference_length=b,
        velocity=velocity,
    )


def excitation_input_matrix(section: Section, dynamic_pressure: float) -> np.ndarray:
    """``B_e`` in ``X' = S X + B_e f_excitation``: the force enters through ``Me``."""
    n_modes = section.mass.shape[0]
    time_scale = section.reference_length / section.velocity
    effective_mass = section.mass - dynamic_pressure * time_scale**2 * section.aerodynamics.q2
    n_states = 2 * n_modes + section.aerodynamics.n_states
    matrix = np.zeros((n_states, n_modes))
    matrix[n_modes : 2 * n_modes] = np.linalg.inv(effective_mass)
    return matrix


def simulate(
    section: Section,
    dynamic_pressure: float,
    dt: float,
    excitation: np.ndarray,
    initial_state: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Exact response to ``excitation`` linear between samples (first-order hold).

    Parameters
    ----------
    excitation : ndarray, shape (n_runs, n_samples, n_modes)
        Applied generalized force at the sample times [N].
    initial_state : ndarray, shape (n_states,), optional
        ``[q, q', x_a]`` at the first sample; rest by default.

    Returns
    -------
    dict of ndarray, each shape (n_runs, n_samples, n_modes)
        ``q, qdot, qddot, force`` (the aerodynamic force only).
    """
    system = section.system(dynamic_pressure)
    inputs = excitation_input_matrix(section, dynamic_pressure)
    n_runs, n_samples, n_modes = excitation.shape
    n_states = system.shape[0]
    # d/dt [X, u, du] = [[S, B, 0], [0, 0, I/dt], [0, 0, 0]]: exact for u linear in a step.
    augmented = np.zeros((n_states + 2 * n_modes, n_states + 2 * n_modes))
    augmented[:n_states, :n_states] = system * dt
    augmented[:n_states, n_states : n_states + n_modes] = inputs * dt
    augmented[n_states : n_states + n_modes, n_states + n_modes :] = np.eye(n_modes)
    propagator = scipy.linalg.expm(augmented)[:n_states]
    transition = propagator[:, :n_states]
    hold = propagator[:, n_states : n_states + n_modes]
    ramp = propagator[:, n_states + n_modes :]
    states = np.zeros((n_runs, n_samples, n_states))
    if initial_state is not None:
        states[:, 0] = initial_state
    for k in range(n_samples - 1):
        states[:, k + 1] = (
            states[:, k] @ transition.T
            + excitation[:, k] @ (hold - ramp).T
            + excitation[:, k + 1] @ ramp.T
        )
    derivatives = states @ system.T + excitation @ inputs.T
    q = states[..., :n_modes]
    qdot = states[..., n_modes : 2 * n_modes]
    qddot = derivatives[..., n_modes : 2 * n_modes]
    aero = section.aerodynamics
    time_scale = section.reference_length / section.velocity
    force = dynamic_pressure * (
        q @ aero.q0.T
        + time_scale * qdot @ aero.q1.T
        + time_scale**2 * qddot @ aero.q2.T
        + states[..., 2 * n_modes :] @ aero.output_matrix.T
    )
    return {"q": q, "qdot": qdot, "qddot": qddot, "force": force}


def add_noise(signals: dict[str, np.ndarray], level: float, rng) -> dict[str, np.ndarray]:
    """Gaussian noise of ``level`` times each channel's RMS (per run, per mode)."""
    noisy = {}
    for name, value in signals.items():
        rms = np.sqrt(np.mean(value**2, axis=-2, keepdims=True))
        noisy[name] = value + level * rms * rng.standard_normal(value.shape)
    return noisy


def samples_of(signals: dict[str, np.ndarray], dt: float, run: int = 0) -> Samples:
    return Samples(
        dt=dt,
        q=signals["q"][run],
        qdot=signals["qdot"][run],
        qddot=signals["qddot"][run],
        force=signals["force"][run],
    )


def condition_prefilter_cutoff(condition: RunCondition, prefilter: float) -> float | None:
    """The cutoff [rad/s] of ``--prefilter prefilter`` on a run of ``condition``, as
    RunTracker sets it: the multiple times the highest frequency of the structure's own
    modes (``M, D, K``); None for ``prefilter`` 0 (no prefilter)."""
    return prefilter_cutoff(
        structural_eigenvalues(condition.mass, condition.damping, condition.stiffness),
        prefilter)


def correlated_regression(n_samples: int, n_parameters: int, n_outputs: int,
                          seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Smooth, correlated regressors of very different scales, like sampled motion, and
    targets linear in them with a little noise: shapes ``(n_samples, n_parameters)`` and
    ``(n_samples, n_outputs)``."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.standard_normal(n_samples + n_parameters), axis=0)
    regressors = np.stack([walk[i : i + n_samples] for i in range(n_parameters)], axis=1)
    regressors *= np.logspace(-3, 1, n_parameters)
    coefficients = rng.standard_normal((n_outputs, n_parameters))
    targets = regressors @ coefficients.T + 0.01 * rng.standard_normal((n_samples, n_outputs))
    return regressors, targets


def relative_error(found: np.ndarray, expected: np.ndarray) -> float:
    """Largest absolute difference relative to the largest entry of ``expected``."""
    return np.max(np.abs(found - expected)) / np.max(np.abs(expected))


def random_excitation(rng, n_runs: int, n_samples: int, n_modes: int, scale) -> np.ndarray:
    """White Gaussian force at the sample times, ``scale`` per mode [N]."""
    return rng.standard_normal((n_runs, n_samples, n_modes)) * np.asarray(scale)


def white_force_response(
    section: Section, dynamic_pressure: float, dt: float, rng, n_runs: int, n_samples: int
) -> dict[str, np.ndarray]:
    """Exact response to white force at 1 % of each modal stiffness [N] (``simulate``)."""
    n_modes = section.mass.shape[0]
    force = random_excitation(rng, n_runs, n_samples, n_modes, 0.01 * np.diag(section.stiffness))
    return simulate(section, dynamic_pressure, dt, force)


def free_decay(
    section: Section, dynamic_pressure: float, dt: float, n_samples: int
) -> dict[str, np.ndarray]:
    """Exact unexcited response (one run) of a two-mode section released at rest from
    ``q = [0.1, 0.05]`` (:func:`released_decay`)."""
    return released_decay(section, dynamic_pressure, dt, n_samples, np.array([0.1, 0.05]))


def band_limited_excitation(
    rng, n_runs: int, n_samples: int, n_modes: int, scale, dt: float, cutoff: float
) -> np.ndarray:
    """Gaussian force low-passed (4th-order Butterworth, zero phase) at ``cutoff`` [rad/s].

    Keeps the excitation's power in the band of the modes, where it informs the fit, instead
    of spreading it to the Nyquist frequency where it only feeds ``q''`` noise-like content.
    """
    import scipy.signal

    white = rng.standard_normal((n_runs, n_samples + 200, n_modes))
    sos = scipy.signal.butter(4, cutoff * dt / np.pi, output="sos")
    filtered = scipy.signal.sosfiltfilt(sos, white, axis=1)[:, 100:-100]
    return filtered / filtered.std(axis=1, keepdims=True) * np.asarray(scale)


@dataclass(frozen=True)
class AcceptanceRun:
    """The acceptance setting: Jones section at 50 % of its exact flutter pressure,
    40 samples per period of the fastest mode there."""

    section: Section
    flutter: float
    run_pressure: float
    dt: float
    slowest_period: float

    def n_samples(self, periods: float) -> int:
        """Samples in ``periods`` periods of the slowest mode."""
        return int(periods * self.slowest_period / self.dt) + 1

    @property
    def condition(self) -> RunCondition:
        return self.section.condition(self.run_pressure, self.dt)


def acceptance_run() -> AcceptanceRun:
    return run_setting(typical_section())


#: Two damped sinusoids for the SISO checks: poles [1/s], amplitudes, phases [rad], step [s].
SINUSOID_POLES = np.array([-0.05 + 2.0j, -0.2 + 5.0j])
SINUSOID_AMPLITUDES = np.array([1.0, 0.7])
SINUSOID_PHASES = np.array([0.3, -1.0])
SINUSOID_DT = 0.05


def two_damped_sinusoids(n_samples: int = 400) -> np.ndarray:
    """``sum_i A_i e^{sigma_i t} cos(w_i t + phi_i)`` at ``SINUSOID_DT``, shape (n_samples,)."""
    time = SINUSOID_DT * np.arange(n_samples)
    return sum(
        amplitude * np.exp(pole.real * time) * np.cos(pole.imag * time + phase)
        for pole, amplitude, phase in zip(
            SINUSOID_POLES, SINUSOID_AMPLITUDES, SINUSOID_PHASES, strict=True
        )
    )


#: The BAH wing's elastic modes with aerodynamics (0-based indices into the 10-mode case):
#: 2.45, 3.75, 9.00 and 14.5 Hz. Left out: the two rigid-body modes (their double zero root,
#: split by round-off-level aerodynamics, is no flutter and only makes the system
#: degenerate), mode 5 (8.70 Hz) and mode 10 (a residual vector), which have no aerodynamic
#: coupling at all, and the 22.2 Hz mode and the 41 Hz residual vector, which would set the
#: sampling step without taking part in the flutter.
BAH_MODES = (2, 3, 5, 6)
#: Speed of Nastran's flutter point [m/s]; the truth system is swept in dynamic pressure at it.
BAH_VELOCITY = 394.03


def bah_section(n_lags: int = 3) -> Section:
    """Four elastic BAH modes with a Roger fit of the Nastran QHH as exact aerodynamics.

    The fit is flutterscope's default (:func:`flutterscope.model.sweep.rational_fit`: the
    element-weighted Roger fit with ``n_lags`` optimized roots, exact at k = 0 and at the
    flutter frequency of its own density sweep at ``BAH_VELOCITY``), so the truth system's
    flutter point is p-k's on the four-mode table (64.35 kPa), and as a truth system it is
    exactly what is simulated.
    """
    import dataclasses

    from flutterscope.files.cases import build_case
    from flutterscope.model.aeroelastic import GafTable
    from flutterscope.model.sweep import FitOptions, rational_fit

    wing = build_case("bah")
    keep = np.array(BAH_MODES)
    model = dataclasses.replace(
        wing,
        modes=tuple(wing.modes[i] for i in keep),
        mass=wing.mass[np.ix_(keep, keep)],
        damping=wing.damping[np.ix_(keep, keep)],
        stiffness=wing.stiffness[np.ix_(keep, keep)],
        gaf=GafTable(reduced_frequencies=wing.gaf.reduced_frequencies,
                     values=wing.gaf.values[:, keep][:, :, keep]),
        velocity=BAH_VELOCITY,
    )
    fit, _ = rational_fit(model, FitOptions(n_lags=n_lags), sweep="density")
    return Section(
        mass=model.mass,
        damping=model.damping,
        stiffness=model.stiffness,
        aerodynamics=fit.aerodynamics,
        reference_length=wing.reference_length,
        velocity=BAH_VELOCITY,
    )


#: Exact oscillatory roots damped more than this are the aerodynamic lag states', not modes.
MODAL_DAMPING_LIMIT = 0.5


def modal_roots(section: Section, dynamic_pressure: float) -> np.ndarray:
    """The structural branches among the exact roots (``Im > 0``, damping ratio below
    ``MODAL_DAMPING_LIMIT``), by frequency [1/s]."""
    roots = section.structural_eigenvalues(dynamic_pressure)
    return roots[-roots.real / np.abs(roots) < MODAL_DAMPING_LIMIT]


def run_setting(
    section: Section, fraction: float = 0.5, samples_per_period: int = 40, upper: float = 1e3
) -> AcceptanceRun:
    """The acceptance setting for any section: a run at ``fraction`` of its exact flutter
    dynamic pressure (searched below ``upper`` [Pa]), sampled ``samples_per_period`` times
    per period of its fastest mode there."""
    flutter = section.flutter_dynamic_pressure(upper)
    roots = modal_roots(section, fraction * flutter)
    return AcceptanceRun(
        section=section,
        flutter=flutter,
        run_pressure=fraction * flutter,
        dt=2 * np.pi / roots.imag.max() / samples_per_period,
        slowest_period=2 * np.pi / roots.imag.min(),
    )


def released_decay(
    section: Section, dynamic_pressure: float, dt: float, n_samples: int,
    displacement: np.ndarray,
) -> dict[str, np.ndarray]:
    """Exact unexcited response (one run) released at rest from ``q = displacement``.

    Parameters
    ----------
    displacement : ndarray, shape (n_modes,)
        Initial generalized displacement [m]; velocity and lag states start at zero.
    """
    n_modes = section.mass.shape[0]
    start = np.zeros(2 * n_modes + section.aerodynamics.n_states)
    start[:n_modes] = displacement
    silent = np.zeros((1, n_samples, n_modes))
    return simulate(section, dynamic_pressure, dt, silent, initial_state=start)


def theodorsen_section(n_lags: int = 8) -> Section:
    """The typical section of :func:`typical_section` with exact Theodorsen aerodynamics.

    Theodorsen's function is not rational: a Roger fit with ``n_lags`` roots
    (:func:`flutterscope.model.rfa.fit_roger`, roots ``k_max / 50 .. k_max / 2``,
    unweighted, the classical fit) of the
    exact-Theodorsen table of :func:`flutterscope.files.cases.typical_section` stands in
    for it, so the truth is simulated exactly while a model with two or three lags meets
    a structure error like that of a real flow.
    """
    from flutterscope.model.rfa import default_lags, fit_roger
    from flutterscope.model.section import typical_section as case_section

    jones = typical_section()
    case = case_section(theodorsen="exact", mass=20 * np.pi, velocity=jones.velocity)
    lags = default_lags(case.gaf.reduced_frequencies, n_lags)
    return Section(
        mass=jones.mass,
        damping=jones.damping,
        stiffness=jones.stiffness,
        aerodynamics=fit_roger(case.gaf, lags=lags, weighting="none",
                               static=False).aerodynamics,
        reference_length=jones.reference_length,
        velocity=jones.velocity,
    )


def exact_velocity_sweep_flutter(section, density: float, top: float) -> float:
    """The exact section's flutter dynamic pressure at fixed ``density``, velocity varied:
    the first zero of the largest real part of its state space's roots (Brent, 1e-13)."""
    eigenproblem = statespace_eigenproblem(section.mass, section.damping, section.stiffness,
                                           section.aerodynamics, section.reference_length)

    def growth(pressure: float) -> float:
        return float(np.max(eigenproblem(np.sqrt(2 * pressure / density), density)[0].real))

    grid = np.geomspace(1e-6 * top, top, 2000)
    first = int(np.argmax([growth(pressure) > 0 for pressure in grid]))
    assert first > 0, "no flutter below the top of the sweep"
    return scipy.optimize.brentq(growth, grid[first - 1], grid[first], xtol=1e-13, rtol=1e-14)
