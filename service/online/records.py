"""What a run's tracker takes and gives, as frozen records (docs/method.md §8.1).

- :class:`RunDescription`: what a tracker knows of its run (the RunInfo message, as arrays).
- :class:`SampleBlock`: samples of one run in step order (a block of Sample messages).
- :class:`EstimateRecord`: the current modes identified after a sample.
- :class:`PredictionRecord`: a prediction at other dynamic pressures after a sample
  (the flutter diagram and point with their intervals, docs/method.md §7.4-7.5), and the
  stop decision on it (§8.2).

Data only, besides views of it (a part of a block, a prediction's flutter condition and
diagram): the wire conversion, the figures and the command line use them without a tracker.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from flutterscope.ident.data import RunCondition, sweep_condition, sweep_conditions
from flutterscope.model.crossings import FlutterPoint
from flutterscope.model.flutter import FlutterDiagram
from flutterscope.model.statespace import modal_eigenvalue


@dataclass(frozen=True)
class RunDescription:
    """What the tracker needs to know about a run (the RunInfo message, as arrays).

    Attributes
    ----------
    run_id : str
    modes : tuple of str, length n_modes
    condition : RunCondition
        Flight condition, structure and sampling step.
    reference_frequency, reference_damping_ratio : ndarray, shape (n_modes,), or None
        Exact values at the run's dynamic pressure, when the run knows them [rad/s], [-].
    reference_flutter_dynamic_pressure : float or None
        Exact first instability's dynamic pressure [Pa], when known: flutter, or a static
        divergence when ``reference_divergence``.
    reference_divergence : bool
        That reference is a static divergence (the RunInfo's reference frequency is 0).
    forced_motion : bool
        The motion was prescribed (a forced-motion run): the force model is identified
        open loop, and ``condition``'s structure, never in the loop, only closes it for the
        prediction; the current modes are that prediction at the run's own dynamic pressure.
    """

    run_id: str
    modes: tuple[str, ...]
    condition: RunCondition
    reference_frequency: np.ndarray | None = None
    reference_damping_ratio: np.ndarray | None = None
    reference_flutter_dynamic_pressure: float | None = None
    reference_divergence: bool = False
    forced_motion: bool = False

    @property
    def n_modes(self) -> int:
        return len(self.modes)


@dataclass(frozen=True)
class SampleBlock:
    """Samples of one run in step order, as arrays (a block of Sample messages:
    :func:`~flutterscope.wire.convert.sample_block`, one array per field of the message);
    :meth:`~flutterscope.online.tracker.RunTracker.add_block` takes it, and a tracker holds
    the samples it has not identified yet in one.

    Attributes
    ----------
    step : ndarray of int, shape (n_samples,)
    time : ndarray, shape (n_samples,)
        [s].
    q, qdot, force : ndarray, shape (n_samples, n_modes)
        As in :class:`~flutterscope.ident.data.Samples`: generalized coordinates [-], their
        time derivatives [1/s], the generalized aerodynamic force [N, generalized].
    qddot : ndarray, shape (n_samples, n_modes), or None
        Second derivatives [1/s^2], when every sample carries them.
    excitation : ndarray, shape (n_samples, n_modes), or None
        The applied generalized force [N, generalized], when every sample carries it.
    """

    step: np.ndarray
    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    force: np.ndarray
    qddot: np.ndarray | None
    excitation: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.step)

    def part(self, start: int, end: int) -> SampleBlock:
        """The samples ``start:end`` of the block (views, not copies)."""
        arrays = {field.name: getattr(self, field.name) for field in fields(self)}
        return SampleBlock(**{name: None if values is None else values[start:end]
                              for name, values in arrays.items()})


@dataclass(frozen=True)
class EstimateRecord:
    """The estimator's view of the run's own condition after sample ``step``.

    Attributes
    ----------
    step : int
        Step of the last sample taken.
    time : float
        Its time [s].
    frequency, damping_ratio : ndarray, shape (n_modes,)
        Current modes [rad/s], [-]; empty when not identifiable.
    residual_rms : float
        RMS of the regression residual over all outputs [target units].
    identifiable : bool
        Whether the samples so far determine the model (the estimator's
        ``identifiable_``: its regression's information matrix is well conditioned).
    model_name : str
        The estimator's ``--model`` name, one of
        :data:`~flutterscope.online.settings.MODEL_NAMES`.
    """

    step: int
    time: float
    frequency: np.ndarray
    damping_ratio: np.ndarray
    residual_rms: float
    identifiable: bool
    model_name: str


@dataclass(frozen=True)
class PredictionRecord:
    """A prediction at other dynamic pressures after sample ``step``.

    Attributes
    ----------
    step : int
        Step of the last sample taken.
    time : float
        Its time [s].
    model_name : str
        The estimator's ``--model`` name, one of
        :data:`~flutterscope.online.settings.MODEL_NAMES`.
    dynamic_pressure : ndarray, shape (n_points,)
        Grid [Pa]; empty when the model is not identifiable, and with
        ``flutter_point_only``.
    damping_ratio, frequency : ndarray, shape (n_points, n_modes)
        Tracked structural branches [-], [rad/s].
    damping_ratio_low, damping_ratio_high : ndarray, shape (n_points, n_modes)
        95 % band of each damping ratio [-].
    frequency_low, frequency_high : ndarray, shape (n_points, n_modes)
        95 % band of each frequency [rad/s].
    flutter_dynamic_pressure : float or None
        [Pa]; None when no branch crosses zero damping on the grid.
    flutter_interval : (float, float) or None
        95 % interval of it [Pa].
    flutter_frequency : float or None
        [rad/s].
    flutter_mode : int or None
        Index of the branch that goes unstable.
    current_frequency, current_damping_ratio : ndarray, shape (n_modes,)
        At the run's own dynamic pressure [rad/s], [-]; empty when not identifiable.
    identifiable : bool
        Whether the model was identified and could predict; when not, the grids are empty
        and ``reason`` says why.
    converged : bool
        The stop decision after this prediction (latched).
    reason : str
        Why (not) identifiable or (not) converged.
    sweep : str, default "density"
        What the grid varies from the run's condition
        (:data:`~flutterscope.ident.data.SWEEPS`): the density at the run's velocity, or
        the velocity at its density (``TrackerSettings.sweep``).
    flutter_point_only : bool, default False
        The flutter point, its interval and the current modes alone, found again near the
        last prediction's (between two whole diagrams, docs/method.md §8.1): the grid and
        the branch arrays are empty though ``identifiable``.
    """

    step: int
    time: float
    model_name: str
    dynamic_pressure: np.ndarray
    damping_ratio: np.ndarray
    frequency: np.ndarray
    damping_ratio_low: np.ndarray
    damping_ratio_high: np.ndarray
    frequency_low: np.ndarray
    frequency_high: np.ndarray
    flutter_dynamic_pressure: float | None
    flutter_interval: tuple[float, float] | None
    flutter_frequency: float | None
    flutter_mode: int | None
    current_frequency: np.ndarray
    current_damping_ratio: np.ndarray
    identifiable: bool
    converged: bool
    reason: str
    sweep: str = "density"
    flutter_point_only: bool = False

    def flutter_condition(self, condition: RunCondition) -> tuple[float, float] | None:
        """``(velocity, density)`` of the flutter point along :attr:`sweep` from the run's
        ``condition`` [m/s], [kg/m^3]; None without a flutter point."""
        if self.flutter_dynamic_pressure is None:
            return None
        return sweep_condition(condition, self.flutter_dynamic_pressure, self.sweep)

    def diagram(self, condition: RunCondition) -> FlutterDiagram:
        """The predicted flutter diagram on its grid, along :attr:`sweep` from the run's
        ``condition`` (what :func:`~flutterscope.ident.prediction.predict` closed)."""
        velocity, density = sweep_conditions(condition, self.dynamic_pressure, self.sweep)
        at_flutter = self.flutter_condition(condition)
        flutter = None if at_flutter is None else FlutterPoint(
            dynamic_pressure=self.flutter_dynamic_pressure, velocity=at_flutter[0],
            density=at_flutter[1], frequency=self.flutter_frequency, mode=self.flutter_mode,
        )
        return FlutterDiagram(
            velocity=velocity, density=density,
            dynamic_pressure=self.dynamic_pressure,
            eigenvalue=modal_eigenvalue(self.frequency, self.damping_ratio),
            frequency=self.frequency, damping_ratio=self.damping_ratio, flutter=flutter,
        )

