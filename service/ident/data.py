"""The inputs of identification: sampled signals and the condition of the run.

Both are frozen dataclasses checked once at construction, so every estimator can trust
their shapes. Conventions of docs/method.md §1: ``f`` is the generalized
*aerodynamic* force only (never the applied excitation), SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from flutterscope.model.eigenproblems import structural_eigenvalues
from flutterscope.model.statespace import validate_structure
from flutterscope.validation import validate_number

#: The numbers of a :class:`RunCondition`, each finite and > 0, with its unit.
_CONDITION_UNITS = {
    "dynamic_pressure": "[Pa]",
    "velocity": "[m/s]",
    "density": "[kg/m^3]",
    "reference_length": "[m]",
    "dt": "[s]",
}
#: The flight condition of a run, the first four fields of :class:`RunCondition`. In a
#: RunInfo all four 0 (proto3's default: not set) is a run without one, which is recorded
#: but cannot be identified; a tail map's ``[run]`` table must give all four but
#: ``dynamic_pressure``, which ``run_info()`` derives when absent.
CONDITION_FIELDS = tuple(_CONDITION_UNITS)[:4]
#: How closely a run's ``dynamic_pressure`` must equal ``density * velocity**2 / 2``
#: (relative): the two describe one condition, and the prediction's grid is in both.
#: ``run_info()`` accepts 1e-6 and writes the derived value.
DYNAMIC_PRESSURE_AGREEMENT = 1e-9
#: What a prediction varies from the run's condition to reach another dynamic pressure
#: (docs/method.md §1.4, §7.4): the density at the run's velocity (any model; the default),
#: or the velocity at the run's density (the rational model only, whose lags are in reduced
#: frequency).
SWEEPS = ("density", "velocity")


def _finite(field: str, value: object) -> np.ndarray:
    """``value`` as a float array; ``field`` (e.g. ``Samples.q``) names it in the error."""
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{field}: expected finite values; found NaN or infinity")
    return array


def _as_signal(name: str, value: object, n_modes: int | None) -> np.ndarray:
    """``value`` as a float array of shape (n_samples, n_modes); 1-D is one sample.

    Finiteness is checked by the caller, once for every signal.
    """
    array = np.asarray(value, dtype=float)
    if array.ndim < 2:  # (np.atleast_2d without its function-call overhead)
        array = array.reshape(1, -1)
    if array.ndim != 2:
        raise ValueError(
            f"Samples.{name}: expected shape (n_samples, n_modes); found {array.ndim} dimensions"
        )
    if n_modes is not None and array.shape[1] != n_modes:
        raise ValueError(
            f"Samples.{name}: expected {n_modes} columns (one per mode, as q); "
            f"found shape {array.shape}"
        )
    return array


@dataclass(frozen=True)
class Samples:
    """Equally spaced samples of one run, rows in time order.

    Attributes
    ----------
    dt : float
        Sampling step [s].
    q : ndarray, shape (n_samples, n_modes)
        Generalized coordinates, each in its mode's own unit [m for a displacement, rad
        for a rotation].
    qdot : ndarray, shape (n_samples, n_modes)
        Their time derivatives [m/s or rad/s].
    force : ndarray, shape (n_samples, n_modes)
        Generalized aerodynamic force ``f``, work-conjugate to ``q`` [N or N m].
    qddot : ndarray, shape (n_samples, n_modes), or None
        Second derivatives [m/s^2 or rad/s^2]; needed only by models that regress on them.
    forced : bool or None
        Whether an input independent of the aerodynamic feedback drives the run these
        samples come from (a non-zero applied excitation, a prescribed motion), False when
        it is known that none does (the excitation channel absent or zero), None (default)
        when not known. Only the reason an estimator gives for a singular fit depends on it
        (:func:`~flutterscope.ident.identifiability.assess_information`).
    """

    dt: float
    q: np.ndarray
    qdot: np.ndarray
    force: np.ndarray
    qddot: np.ndarray | None = None
    forced: bool | None = None

    def __post_init__(self) -> None:
        dt = validate_number(self.dt, "Samples.dt", "[s]")
        q = _as_signal("q", self.q, None)
        signals = {"q": q}
        for name in ("qdot", "force", "qddot"):
            value = getattr(self, name)
            if value is None and name == "qddot":
                continue
            array = _as_signal(name, value, q.shape[1])
            if array.shape[0] != q.shape[0]:
                raise ValueError(
                    f"Samples.{name}: expected {q.shape[0]} rows like Samples.q; "
                    f"found {array.shape[0]}"
                )
            signals[name] = array
        # One finiteness check over all signals (an online service may build one Samples
        # per received sample; a reduction per signal cost more than the update), then one
        # per signal only to name the culprit.
        if not np.isfinite(np.concatenate(tuple(signals.values()))).all():
            for name, array in signals.items():
                _finite(f"Samples.{name}", array)
        object.__setattr__(self, "dt", dt)
        for name, array in signals.items():
            object.__setattr__(self, name, array)

    @property
    def n_samples(self) -> int:
        return self.q.shape[0]

    @property
    def n_modes(self) -> int:
        return self.q.shape[1]

    def __getitem__(self, index: slice) -> Samples:
        """The rows ``index`` (a slice) as a new ``Samples``."""
        if not isinstance(index, slice):
            raise TypeError(f"Samples can be sliced only by a slice; found {type(index).__name__}")
        # Rows of validated arrays are valid (a recording replayed sample by sample slices
        # once per sample).
        return Samples.checked(
            dt=self.dt, q=self.q[index], qdot=self.qdot[index], force=self.force[index],
            qddot=None if self.qddot is None else self.qddot[index], forced=self.forced)

    @classmethod
    def checked(cls, *, dt: float, q: np.ndarray, qdot: np.ndarray, force: np.ndarray,
                qddot: np.ndarray | None = None, forced: bool | None = None) -> Samples:
        """``Samples`` of arrays the caller has checked already as ``__post_init__`` would
        (float, finite, shape (n_samples, n_modes) alike; ``dt`` a float > 0), without
        checking them again: that costs more than one online update, and the tracker
        checks each block it takes once."""
        samples = object.__new__(cls)
        for name, value in (("dt", dt), ("q", q), ("qdot", qdot), ("force", force),
                            ("qddot", qddot), ("forced", forced)):
            object.__setattr__(samples, name, value)
        return samples


@dataclass(frozen=True)
class RunCondition:
    """Flight condition and structure of the run the samples come from.

    Attributes
    ----------
    dynamic_pressure : float
        ``q1 = rho V^2 / 2`` of the run [Pa]; must agree with ``density`` and ``velocity``.
    velocity : float
        Flight speed ``V`` [m/s].
    density : float
        Air density ``rho`` [kg/m^3].
    reference_length : float
        ``b`` in ``k = omega b / V`` [m].
    mass, damping, stiffness : ndarray, shape (n_modes, n_modes)
        Generalized structural matrices [SI].
    dt : float
        Sampling step [s].

    Raises
    ------
    ValueError
        A number not finite and > 0, a dynamic pressure that disagrees with
        ``density`` and ``velocity``, a matrix of the wrong shape or with a non-finite
        value (:func:`~flutterscope.model.statespace.validate_structure`); the message
        names the field, what was expected and what was found.
    """

    dynamic_pressure: float
    velocity: float
    density: float
    reference_length: float
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    dt: float

    def __post_init__(self) -> None:
        for name, unit in _CONDITION_UNITS.items():
            value = validate_number(getattr(self, name), f"RunCondition.{name}", unit)
            object.__setattr__(self, name, value)
        # a product, not velocity**2: a float power raises OverflowError (found by fuzzing)
        expected = 0.5 * self.density * self.velocity * self.velocity
        if not np.isfinite(expected) or \
                abs(self.dynamic_pressure - expected) > DYNAMIC_PRESSURE_AGREEMENT * expected:
            raise ValueError(
                "RunCondition.dynamic_pressure: expected density * velocity**2 / 2 = "
                f"{expected!r} [Pa] to {DYNAMIC_PRESSURE_AGREEMENT:g} relative; found "
                f"{self.dynamic_pressure!r}"
            )
        structure = validate_structure(self.mass, self.damping, self.stiffness,
                                       owner="RunCondition.")
        for name, matrix in zip(("mass", "damping", "stiffness"), structure, strict=True):
            object.__setattr__(self, name, matrix)

    @classmethod
    def from_density(cls, *, density: float, velocity: float, **fields) -> RunCondition:
        """The condition with ``dynamic_pressure`` computed as ``rho V^2 / 2``."""
        return cls(
            dynamic_pressure=0.5 * density * velocity**2,
            density=density,
            velocity=velocity,
            **fields,
        )

    @property
    def n_modes(self) -> int:
        return self.mass.shape[0]

    @property
    def time_scale(self) -> float:
        """``b / V`` [s]: reduced time ``p = s b / V``."""
        return self.reference_length / self.velocity

    @cached_property
    def structural_roots(self) -> np.ndarray:
        """The structure's own roots, where every prediction's branches start
        (:func:`~flutterscope.model.eigenproblems.structural_eigenvalues`) [1/s], shape (n_modes,),
        read only: computed once per condition, not at each of a run's predictions."""
        roots = structural_eigenvalues(self.mass, self.damping, self.stiffness)
        roots.flags.writeable = False
        return roots

    @property
    def slowest_period(self) -> float | None:
        """``2 pi / |lambda|`` of the slowest structural root that is not a rigid-body one
        [s] (what a run's length is measured in: its lag-root estimates, whether it is long
        enough to identify); None when every root is at 0."""
        magnitudes = np.abs(self.structural_roots)
        magnitudes = magnitudes[magnitudes > 0]
        return 2.0 * np.pi / float(magnitudes.min()) if magnitudes.size else None

    def check_samples(self, samples: Samples) -> None:
        """Raise ``ValueError`` unless ``samples`` fit this condition (modes, step)."""
        if samples.n_modes != self.n_modes:
            raise ValueError(
                f"Samples: expected {self.n_modes} modes like the RunCondition structure; "
                f"found {samples.n_modes}"
            )
        if abs(samples.dt - self.dt) > 1e-9 * self.dt:
            raise ValueError(
                f"Samples.dt: expected RunCondition.dt = {self.dt!r} [s]; found {samples.dt!r}"
            )


def sweep_conditions(condition: RunCondition, grid: np.ndarray, sweep: str = "density",
                     density: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(velocity, density)`` of each dynamic pressure of ``grid`` along ``sweep``.

    Parameters
    ----------
    condition : RunCondition
        The run's ``V`` and ``rho``.
    grid : ndarray, shape (n_points,)
        Strictly increasing dynamic pressures [Pa], >= 0.
    sweep : {'density', 'velocity'}
        The density varied at the run's velocity, or the velocity at its density
        (``V = sqrt(2 q2 / rho)``); a velocity sweep's point at ``q2 = 0`` is taken at the
        next point's velocity and no density (the structure alone either way).
    density : float, optional
        The velocity sweep's density [kg/m^3], default the run's (another: a flutter point
        matched to an atmosphere, at its density).

    Returns
    -------
    velocity, density : ndarray, shape (n_points,)
        [m/s], [kg/m^3].
    """
    if sweep == "density":
        return np.full_like(grid, condition.velocity), 2.0 * grid / condition.velocity**2
    held = condition.density if density is None else density
    velocity = np.sqrt(2.0 * grid / held)
    densities = np.full_like(grid, held)
    if grid.size > 1 and grid[0] == 0.0:
        velocity[0], densities[0] = velocity[1], 0.0
    return velocity, densities


def sweep_condition(condition: RunCondition, dynamic_pressure: float,
                    sweep: str = "density") -> tuple[float, float]:
    """``(velocity, density)`` [m/s], [kg/m^3] of one ``dynamic_pressure`` > 0 [Pa] along
    ``sweep`` from ``condition`` (:func:`sweep_conditions` of one point)."""
    if sweep == "density":
        return condition.velocity, 2.0 * dynamic_pressure / condition.velocity**2
    return float(np.sqrt(2.0 * dynamic_pressure / condition.density)), condition.density
