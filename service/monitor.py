"""The stop decision: has the predicted flutter dynamic pressure converged?

A run has converged when, for the last ``window`` predictions j (issue 5, "Deciding when
to stop")::

    half_width_j = (high_j - low_j) / 2 <= tolerance * estimate_j                (1)
    min(low, estimate - floor) <= estimate_j <= max(high, estimate + floor)       (2)

with ``estimate, low, high`` the current prediction and its interval and
``floor = settle_fraction * tolerance * estimate``. (1) says the answer is precise enough,
and has been for a while; (2) says it has stopped moving: the recent estimates all lie
inside today's interval, so the interval is not just narrow but also in the right place (a
narrow interval that still drifts with every prediction is not an answer). The floor on the
band of (2) is for noise-free data (a CFD run): there the interval shrinks to ~1e-8
relative, narrower than the estimates' own drift from the solver's integration error, and
an answer that moves by less than a tenth of the admissible error has stopped moving for the
purpose of stopping. A prediction that is not precise, has no flutter point or comes from
an unidentifiable model empties the window.
Convergence latches: once declared, the run is told to stop and the decision stands.

The check is a pure function (:func:`window_converged`); :class:`ConvergenceMonitor` only
keeps the last ``window`` estimates so that it can be fed one prediction at a time, live or
offline, with the same result.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from flutterscope.model.statespace import validate_count, validate_number


def window_converged(
    estimates: np.ndarray,
    low: float,
    high: float,
    *,
    tolerance: float,
    settle_fraction: float = 0.1,
) -> bool:
    """Criteria (1) and (2) on the last predictions.

    Parameters
    ----------
    estimates : ndarray, shape (window,)
        Flutter dynamic pressures of the last ``window`` predictions, oldest first, the
        current one last [Pa].
    low, high : float
        Interval of the current prediction [Pa].
    tolerance : float
        Admissible half-width relative to the current estimate [-].
    settle_fraction : float, default 0.1
        Smallest band of criterion (2), as a fraction of ``tolerance`` [-].

    Returns
    -------
    bool
    """
    estimates = np.asarray(estimates, dtype=float)
    if estimates.size == 0 or not np.all(np.isfinite(estimates)):
        return False
    current = estimates[-1]
    half_width = 0.5 * (high - low)
    precise = half_width <= tolerance * abs(current)
    floor = settle_fraction * tolerance * abs(current)
    settled = bool(
        np.all((estimates >= min(low, current - floor)) & (estimates <= max(high, current + floor)))
    )
    return bool(precise and settled)


class ConvergenceMonitor:
    """Feed predictions one at a time; latches ``converged_`` when the window holds.

    Parameters
    ----------
    tolerance : float, default 0.01
        Admissible interval half-width relative to the flutter dynamic pressure [-].
    window : int, default 5
        Number of consecutive predictions whose estimates must lie inside the current
        interval.
    settle_fraction : float, default 0.1
        Smallest band of criterion (2), as a fraction of ``tolerance``: estimates within
        ``settle_fraction * tolerance`` of the current one count as settled even when the
        interval is narrower (noise-free runs).

    Attributes
    ----------
    converged_ : bool
    converged_at_step_ : int or None
        Step of the prediction at which convergence was declared.
    reason_ : str
        Why the run has or has not converged yet, for people.
    n_predictions_ : int
        Predictions seen since the last reset.
    """

    def __init__(
        self, *, tolerance: float = 0.01, window: int = 5, settle_fraction: float = 0.1
    ) -> None:
        self.tolerance = tolerance
        self.window = window
        self.settle_fraction = settle_fraction

    def reset(self) -> ConvergenceMonitor:
        """Forget every prediction (e.g. when the identifier restarted across a gap)."""
        _validate_parameters(self.tolerance, self.window, self.settle_fraction)
        self._recent: deque[float] = deque(maxlen=self.window)
        self.converged_ = False
        self.converged_at_step_: int | None = None
        self.reason_ = "no prediction yet"
        self.n_predictions_ = 0
        return self

    def update(
        self,
        step: int,
        flutter_dynamic_pressure: float | None,
        interval: tuple[float, float] | None,
        *,
        identifiable: bool,
    ) -> ConvergenceMonitor:
        """Take one prediction into account.

        Parameters
        ----------
        step : int
            Last sample step the prediction used.
        flutter_dynamic_pressure : float or None
            Predicted flutter dynamic pressure [Pa]; None when no crossing was found.
        interval : (float, float) or None
            ``(low, high)`` of its interval [Pa].
        identifiable : bool
            Whether the model the prediction came from was identifiable.
        """
        if not hasattr(self, "_recent"):
            self.reset()
        self.n_predictions_ += 1
        if self.converged_:
            return self
        if not identifiable:
            self._recent.clear()
            self.reason_ = "model not identifiable"
            return self
        if flutter_dynamic_pressure is None or interval is None:
            self._recent.clear()
            self.reason_ = "no flutter crossing in the prediction range"
            return self
        low, high = interval
        relative_half_width = 0.5 * (high - low) / abs(flutter_dynamic_pressure)
        if relative_half_width > self.tolerance:
            self._recent.clear()  # criterion (1) must hold for every prediction in the window
        else:
            self._recent.append(float(flutter_dynamic_pressure))
        if len(self._recent) == self.window and window_converged(
            np.fromiter(self._recent, dtype=float),
            low,
            high,
            tolerance=self.tolerance,
            settle_fraction=self.settle_fraction,
        ):
            self.converged_ = True
            self.converged_at_step_ = int(step)
            self.reason_ = (
                f"converged: flutter dynamic pressure {flutter_dynamic_pressure:.6g} Pa, "
                f"interval half-width {100 * relative_half_width:.3g} % <= "
                f"{100 * self.tolerance:.3g} %, last {self.window} estimates settled inside it"
            )
        else:
            self.reason_ = (
                f"not converged: interval half-width {100 * relative_half_width:.3g} % "
                f"(tolerance {100 * self.tolerance:.3g} %), "
                f"{len(self._recent)} of {self.window} predictions in the window"
            )
        return self


def _validate_parameters(tolerance: float, window: int, settle_fraction: float) -> None:
    validate_number(tolerance, "ConvergenceMonitor.tolerance", "[-]")
    validate_count(window, "ConvergenceMonitor.window")
    # [0, 1] with 0 (no floor) allowed, which validate_fraction's (0, 1] would refuse: the
    # shared number check for >= 0, the upper bound here in its wording
    name = "ConvergenceMonitor.settle_fraction"
    if validate_number(settle_fraction, name, "[-]", allow_zero=True) > 1:
        raise ValueError(f"{name}: expected a finite number in [0, 1] [-]; "
                         f"found {settle_fraction!r}")
