"""Whether a run's ``q`` and ``q'`` are a solver's own state or noisy measurements.

A structural integrator's displacements and velocities agree with each other: the Newmark
average-acceleration scheme (the built-in simulation) satisfies the trapezoidal rule

    q_k - q_{k-1} = dt/2 (q'_k + q'_{k-1})

exactly, and other schemes to O((omega dt)^2): OpenFOAM's symplectic sixDoF solver on the
wingMotion case misses it by 1e-4 of the change in q, a velocity differenced from q by
(omega dt)^2 / 4. Noise on either signal breaks that agreement by its own size relative
to the change per step: 1 % noise leaves 16-24 % on the Jones test run. Noisy structural
signals bias the fit (errors in variables) by more than its interval says, so the service
says so once per run.
"""

from __future__ import annotations

import numpy as np
from flutterscope.validation import validate_count

#: Misfit of the trapezoidal rule above which a run's q and q' are called noisy [-]: far
#: above a solver's own state (<= 0.4 % even for a first-order rule), far below what 1 %
#: noise leaves (16-24 % on the Jones test run, 79 samples per slowest period; 0.1 % noise
#: leaves 1.6-2.5 %, which is not called noisy).
NOISY_MISFIT = 0.05


def noisy_misfit_limit(highest_frequency: float, dt: float) -> float:
    """The misfit above which ``q, q'`` are called noisy at this sampling [-].

    A scheme's own disagreement grows like ``(omega dt)^2``: a velocity derived from ``q``
    by the second-order backward difference (the tail adapter's, for solvers that write no
    velocity) misses the rule by ``(omega dt)^2 / 4``. So the limit is
    :data:`NOISY_MISFIT` or four times that, whichever is larger.

    Parameters
    ----------
    highest_frequency : float
        The structure's highest natural frequency [rad/s].
    dt : float
        Time step [s].
    """
    return max(NOISY_MISFIT, (highest_frequency * dt) ** 2)


class KinematicCheck:
    """The trapezoidal rule's misfit between ``q`` and ``q'`` over a run's first samples.

    Parameters
    ----------
    n_samples : int
        Consecutive samples to measure over (at least 2).

    Attributes
    ----------
    misfit_ : ndarray, shape (n_modes,), or None
        ``sqrt(sum r_k^2 / sum (q_k - q_{k-1})^2)`` per mode with ``r_k`` the trapezoidal
        rule's residual [-]; None until ``n_samples`` samples were taken.
    """

    def __init__(self, n_samples: int = 200) -> None:
        self.n_samples = validate_count(n_samples, "n_samples", minimum=2)
        self.misfit_: np.ndarray | None = None
        # The first n_samples q and q' themselves (small), the sums taken once over all of
        # them: any split into blocks gives the same misfit bit for bit.
        self._held: list[tuple[np.ndarray, np.ndarray]] = []
        self._taken = 0

    def update(self, q: np.ndarray, qdot: np.ndarray, dt: float) -> KinematicCheck:
        """Take consecutive samples (after the ones before, without a gap).

        Parameters
        ----------
        q, qdot : ndarray, shape (n_samples, n_modes)
            [m or rad], [m/s or rad/s].
        dt : float
            Time step [s].
        """
        if self.misfit_ is not None:
            return self
        take = min(len(q), self.n_samples - self._taken)
        if take <= 0:
            return self
        self._held.append((np.array(q[:take], dtype=float), np.array(qdot[:take], dtype=float)))
        self._taken += take
        if self._taken == self.n_samples:
            q, qdot = (np.concatenate(parts) for parts in zip(*self._held, strict=True))
            self._held = []
            change = np.diff(q, axis=0)
            residual = change - 0.5 * dt * (qdot[1:] + qdot[:-1])
            residual_squares = np.sum(residual**2, axis=0)
            change_squares = np.sum(change**2, axis=0)
            # A mode that never moved has no change to compare with: no misfit to report.
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.sqrt(residual_squares / change_squares)
            self.misfit_ = np.where(change_squares > 0, ratio, 0.0)
        return self
