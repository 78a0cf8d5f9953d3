"""Is an identified model consistent with the response it came from? (docs/method.md §8.3)

A force published with the wrong sign, in the wrong units or with the applied excitation
added to it is still identified: the fit only sees a linear relation between ``q`` and
``f``, and a wrong one fits as well as a right one. What it then predicts can contradict
the run itself: the model closed with the structure at the run's *own* dynamic pressure
says the run is unstable, a mode growing like ``exp(sigma t)``, while the measured response
has not grown at all. That contradiction needs no reference answer, only the samples:

- the identified current modes have a negative damping ratio, and between an earlier window
  of the samples and the last one they predict a growth of at least
  :data:`PREDICTED_GROWTH`;
- the largest ``|q_i|`` of every coordinate in the last window is less than
  :data:`MEASURED_GROWTH` times its largest in that earlier window. A window is
  :data:`WINDOW_PERIODS` periods of the slowest current mode (at least
  :data:`WINDOW_BLOCKS` blocks), so that the largest value of a forced, stationary response
  is about the same in any two.

Then the likely culprit is named from the prediction itself: a flutter point on the run's
own dynamic pressure (within :data:`OWN_PRESSURE_FRACTION`) is the structure cancelled by
its own reaction, ``f = M q'' + D q' + K q``, which is what the excitation inside ``force``
identifies; otherwise the sign or the units of a force component, the components whose
force does net positive work on the measured velocity (correlation above
:data:`POSITIVE_WORK`) named first. A response held by a structural nonlinearity (a limit
cycle above flutter) contradicts a linear model the same way, and the text says so.

Pure: :class:`ResponseCheck` is fed the samples in blocks, as the tracker takes them, and the
verdict depends on the samples alone (any block sizes give the same one).
"""

from __future__ import annotations

import math

import numpy as np
from flutterscope.model.statespace import modal_eigenvalue

#: Samples per block over which the largest ``|q_i|`` is kept.
BLOCK_SAMPLES = 50
#: Shortest window, in blocks, and its length in periods of the slowest current mode.
WINDOW_BLOCKS = 4
WINDOW_PERIODS = 3.0
#: The identified current modes must predict at least this growth between two windows
#: before the measured response is compared with it.
PREDICTED_GROWTH = 10.0
#: A response that grew by less than this between those blocks has not grown.
MEASURED_GROWTH = 2.0
#: A flutter point within this fraction of the run's own dynamic pressure is "on" it.
OWN_PRESSURE_FRACTION = 0.01
#: A force component whose correlation with its velocity exceeds this does net positive
#: work on the response (healthy runs: -0.5 to +0.04 on the Jones and the dimensional
#: section; a flipped plunge force +0.15).
POSITIVE_WORK = 0.1


class ResponseCheck:
    """What the plausibility verdict needs from a run's samples, accumulated block by block.

    Parameters
    ----------
    dt : float
        Sampling step [s].
    modes : sequence of str
        Names of the generalized coordinates (for the text).
    """

    def __init__(self, dt: float, modes) -> None:
        self.dt = float(dt)
        self.modes = tuple(modes)
        n_modes = len(self.modes)
        self._block_maxima: list[np.ndarray] = []  # largest |q_i| of each whole block
        # q, q', f of the block being filled, shape (3, BLOCK_SAMPLES, n_modes): its
        # maximum and sums are taken once it is whole, each by one reduction over its own
        # rows of a C-ordered array, so that any split of the samples gives the same
        # numbers bit for bit
        self._filling = np.zeros((3, BLOCK_SAMPLES, n_modes))
        self._filled = 0
        # sum f_i q'_i, f_i^2, q'_i^2 over the whole blocks, shape (3, n_modes)
        self._sums = np.zeros((3, n_modes))

    def update(self, q: np.ndarray, qdot: np.ndarray, force: np.ndarray) -> None:
        """Take consecutive samples, each shape (n_samples, n_modes)."""
        n_samples, start = len(q), 0
        while start < n_samples:
            if self._filled == 0 and n_samples - start >= BLOCK_SAMPLES:
                end = start + (n_samples - start) // BLOCK_SAMPLES * BLOCK_SAMPLES
                self._take_blocks(*(np.ascontiguousarray(signal[start:end])
                                    for signal in (q, qdot, force)))
                start = end
                continue
            take = min(n_samples - start, BLOCK_SAMPLES - self._filled)
            rows = slice(self._filled, self._filled + take)
            self._filling[0, rows] = q[start : start + take]
            self._filling[1, rows] = qdot[start : start + take]
            self._filling[2, rows] = force[start : start + take]
            self._filled += take
            start += take
            if self._filled == BLOCK_SAMPLES:
                self._take_blocks(*self._filling)
                self._filled = 0

    def _take_blocks(self, q: np.ndarray, qdot: np.ndarray, force: np.ndarray) -> None:
        """Whole blocks of samples, each signal C-ordered, shape (n_blocks *
        BLOCK_SAMPLES, n_modes)."""
        starts = np.arange(0, len(q), BLOCK_SAMPLES)
        self._block_maxima.extend(np.maximum.reduceat(np.abs(q), starts, axis=0))
        # block after block, in order (a reduction over the first axis adds them in turn)
        self._sums = np.add.reduce(np.concatenate(
            [self._sums[None], _sums(qdot, force, starts)]), axis=0)

    def work_correlation(self) -> np.ndarray:
        """``sum f_i q'_i / sqrt(sum f_i^2 sum q'_i^2)`` per coordinate [-] (0 without data)."""
        sums = self._sums
        if self._filled:
            filled = self._filling[:, : self._filled]
            sums = sums + _sums(filled[1], filled[2], np.zeros(1, dtype=int))[0]
        work, force_square, rate_square = sums
        scale = np.sqrt(force_square * rate_square)
        return np.divide(work, scale, out=np.zeros_like(scale), where=scale > 0)

    def verdict(self, current_frequency: np.ndarray, current_damping_ratio: np.ndarray,
                flutter_dynamic_pressure: float | None, run_dynamic_pressure: float) -> str:
        """Why the identified model contradicts the measured response, or "" when it does
        not (or cannot be judged yet).

        Parameters
        ----------
        current_frequency, current_damping_ratio : ndarray, shape (n_modes,)
            The identified modes at the run's own dynamic pressure [rad/s], [-].
        flutter_dynamic_pressure : float or None
            The predicted flutter point [Pa].
        run_dynamic_pressure : float
            The run's own [Pa], > 0.
        """
        damping = np.asarray(current_damping_ratio, dtype=float)
        frequency = np.asarray(current_frequency, dtype=float)
        unstable = np.flatnonzero(np.isfinite(damping) & (damping < 0))
        if unstable.size == 0:
            return ""
        growth_rate = modal_eigenvalue(frequency[unstable], damping[unstable]).real  # [1/s]
        worst = int(unstable[np.argmax(growth_rate)])
        rate = float(np.max(growth_rate))
        if not rate > 0:
            return ""
        block_time = self.dt * BLOCK_SAMPLES
        slowest = float(np.min(frequency[frequency > 0])) if np.any(frequency > 0) else 0.0
        window = max(WINDOW_BLOCKS, 0 if slowest == 0 else math.ceil(
            WINDOW_PERIODS * 2.0 * math.pi / slowest / block_time))
        apart = math.ceil(math.log(PREDICTED_GROWTH) / (rate * block_time))
        if len(self._block_maxima) < apart + window:
            return ""  # too short yet to tell
        maxima = np.array(self._block_maxima[-(apart + window):])
        before, now = maxima[:window].max(axis=0), maxima[-window:].max(axis=0)
        moving = before > 0
        if not np.any(moving):
            return ""
        measured = float(np.max(now[moving] / before[moving]))
        if measured >= MEASURED_GROWTH:
            return ""  # it does grow: a run above flutter
        samples = apart * BLOCK_SAMPLES
        predicted = math.exp(min(rate * samples * self.dt, 700.0))
        said = (f"implausible input: the identified model has mode {worst} "
                f"({self.modes[worst]}) unstable at the run's own dynamic pressure (damping "
                f"ratio {damping[worst]:.3g}: the response would have grown {predicted:.3g}"
                f"-fold over the last {samples} samples), but the measured response changed "
                f"by x{measured:.2g}; ")
        return said + self._culprit(flutter_dynamic_pressure, run_dynamic_pressure)

    def _culprit(self, flutter: float | None, run_dynamic_pressure: float) -> str:
        if flutter is not None and abs(flutter - run_dynamic_pressure) <= (
                OWN_PRESSURE_FRACTION * run_dynamic_pressure):
            return (f"flutter is predicted at the run's own dynamic pressure ({flutter:.6g} Pa): "
                    "the force seems to include the applied excitation (the identified "
                    "'aerodynamics' cancel the structure there); publish the forcing in "
                    "'excitation', never inside 'force'")
        correlation = self.work_correlation()
        positive = [index for index in np.argsort(-correlation)
                    if correlation[index] > POSITIVE_WORK]
        named = "".join(
            f"; force[{index}] ({self.modes[index]}) does net positive work on its velocity "
            f"(correlation {correlation[index]:+.2f})" for index in positive)
        return ("likely the sign or the units of a force component (f must be work-conjugate "
                "to q: f . dq is the work done on the structure, so a lift positive up on a "
                f"plunge positive down is f = -L){named}; or the response is held by a "
                "nonlinearity (a limit cycle) that a linear model cannot describe")


def _sums(qdot: np.ndarray, force: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``sum f q', sum f^2, sum q'^2`` over the rows from each of ``starts`` to the next
    (the last to the end), shape (n_starts, 3, n_modes), of signals C-ordered, shape
    (n_samples, n_modes): one ``reduceat`` each, whose sum over a block's rows is the same
    wherever the block lies."""
    return np.stack([np.add.reduceat(force * qdot, starts, axis=0),
                     np.add.reduceat(force * force, starts, axis=0),
                     np.add.reduceat(qdot * qdot, starts, axis=0)], axis=1)
