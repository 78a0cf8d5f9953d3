"""Streaming regressor builders: samples in, ``(regressor, target)`` rows out.

The online estimator pushes each block of samples as it arrives (``push_many``; ``push``
for one sample); the batch path (:func:`build_regressors`) pushes the whole batch. Each
builder holds the only state the regression needs (histories, lag filters) and carries
it exactly from block to block, so any split of the samples gives the same rows bit for bit.

Models (docs/method.md §5, the paper's eqs. 1-16):

- :class:`RationalRegressor`: the continuous-time Roger-form regression::

      f / q1 = A0 q + A1 (b/V) q' + A2 (b/V)^2 q'' + sum_j A_{j+2} y_j,
      y_j' = q' - (V/b) beta_j y_j          (y_j = p / (p + beta_j) q, p = s b / V)

  integrated exactly for ``q'`` cubic between samples (Hermite, slopes ``q''``) when
  ``q''`` is regressed, else linear between samples (first-order hold); optionally with a
  drift, a polynomial in time per output that no motion explains (:func:`drift_columns`).
- :class:`FirRegressor`: decoupled MIMO, eqs. 1-4, ``f_k = sum_n a_n q'_{k-n} + b_n q_{k-n}``,
  with ``autoregressive`` terms ``c_n f_{k-n}`` (MIMO*), ``order=1`` is MIMO0.
- :class:`CoupledRegressor`: coupled MIMO, eqs. 5-16, from displacements alone.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal

Row = tuple[np.ndarray, np.ndarray]

#: Chunks of at least this many samples run the lag recursions through one lfilter call
#: per lag; shorter ones by a numpy loop over the samples, cheaper below 16-32 samples (4
#: modes, 3 lags: 17.7 against 33.6 us a sample at 8, 5.2 against 2.6 at 64, loaded).
#: Both do the same two roundings per sample, so the rows do not depend on it.
_LFILTER_FROM = 24


class _RowBuilder:
    """``push`` of one sample through a builder's ``push_many`` (internal base)."""

    n_modes: int

    def push_many(self, q, qdot, qddot, force) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def push(self, q, qdot, qddot, force) -> Row | None:
        """One sample's ``(regressor, target)``, None while it only fills a history."""
        regressors, targets = self.push_many(*(None if signal is None else np.reshape(
            signal, (1, self.n_modes)) for signal in (q, qdot, qddot, force)))
        return (regressors[0], targets[0]) if len(regressors) else None


def first_order_hold_weights(rate: float, dt: float) -> tuple[float, float, float]:
    """Exact step of ``y' = -rate y + u`` for ``u`` linear between samples.

    ``y_{k+1} = decay y_k + weight_now u_k + weight_next u_{k+1}``, from the matrix
    exponential of the system augmented with the hold (exact for any ``rate * dt``,
    no cancellation at small steps).

    Parameters
    ----------
    rate : float
        Pole ``rate > 0`` [1/s].
    dt : float
        Step [s].

    Returns
    -------
    decay, weight_now, weight_next : float
        [-], [s], [s].
    """
    # d/dt [y, u, du] = [[-rate, 1, 0], [0, 0, 1/dt], [0, 0, 0]] [y, u, du], du = u_{k+1} - u_k
    augmented = np.array([[-rate * dt, dt, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    decay, hold, ramp = scipy.linalg.expm(augmented)[0]
    return float(decay), float(hold - ramp), float(ramp)


def cubic_hold_weights(rate: float, dt: float) -> tuple[float, float, float, float, float]:
    """Exact step of ``y' = -rate y + u`` for ``u`` cubic (Hermite) between samples.

    ``u`` is the cubic through ``u_k, u_{k+1}`` with slopes ``u'_k, u'_{k+1}``;
    ``y_{k+1} = decay y_k + w_now u_k + w_next u_{k+1} + v_now u'_k + v_next u'_{k+1}``.
    Its error is ``O(dt^4)`` in ``u`` against ``O(dt^2)`` for the first-order hold.
    ``rate`` [1/s] and ``dt`` [s] as for :func:`first_order_hold_weights`; returns
    ``decay, weight_now, weight_next, slope_weight_now, slope_weight_next`` in
    [-], [s], [s], [s^2], [s^2].
    """
    # g_n = int_0^dt e^{-rate (dt - t)} (t/dt)^n dt, n = 0..3, from one matrix exponential:
    # d/dt [y, p_0, .., p_3] with p_n = (t/dt)^n, p_n' = n p_(n-1) / dt, y' = -rate y + p_n.
    # The y rows are four copies (one per n), each driven by one p_n.
    augmented = np.zeros((8, 8))
    for n in range(4):
        augmented[n, n] = -rate * dt
        augmented[n, 4 + n] = dt
    for n in range(1, 4):
        augmented[4 + n, 4 + n - 1] = float(n)
    propagator = scipy.linalg.expm(augmented)
    decay = propagator[0, 0]
    g0, g1, g2, g3 = (propagator[n, 4] for n in range(4))  # p starts at (1, 0, 0, 0)
    # Hermite basis in tau = t/dt: h00 = 1 - 3 tau^2 + 2 tau^3, h01 = 3 tau^2 - 2 tau^3,
    # h10 = dt (tau - 2 tau^2 + tau^3), h11 = dt (tau^3 - tau^2).
    return (
        float(decay),
        float(g0 - 3 * g2 + 2 * g3),
        float(3 * g2 - 2 * g3),
        float(dt * (g1 - 2 * g2 + g3)),
        float(dt * (g3 - g2)),
    )


def drift_columns(n_samples: int, dt: float, time_scale: float, n_terms: int) -> np.ndarray:
    """The drift regressors ``(t / (b/V))^m``, ``m = 0 .. n_terms - 1``, of ``n_samples``
    samples (``t = k dt``, zero at the first sample of the fit), docs/method.md §5.2.

    A constant and a low-order polynomial in time per output: the part of a flow solver's
    force that the motion does not explain (the slow drift of its mean force as the flow
    relaxes from its start). Its coefficients are fitted with the others and left out of the
    prediction (it is no aerodynamic feedback). Time in units of ``b/V``, the unit of the
    rest of the row. The columns are not prefiltered: behind a low-pass the force's drift
    differs from them only while the filter starts from rest (its delay on a linear drift is
    a constant, which the constant column takes).

    Returns
    -------
    ndarray, shape (n_samples, n_terms)
    """
    time = np.arange(n_samples) * (dt / time_scale)
    return time[:, None] ** np.arange(n_terms)


class RationalRegressor(_RowBuilder):
    """Regressor ``[q, (b/V) q', (b/V)^2 q'', y_1 .. y_n, drift]`` and target ``f / q1``.

    The lag states start at zero with the first sample, i.e. the run is assumed to start
    from rest; otherwise their initial error decays with time constant ``b / (V beta_min)``.

    Parameters
    ----------
    n_modes : int
    lags : ndarray, shape (n_lags,)
        Roger lag roots ``beta_j > 0`` in reduced frequency [-].
    use_acceleration : bool
        Include the ``(b/V)^2 q''`` block (apparent mass); then samples need ``qddot``.
    time_scale : float
        ``b / V`` [s].
    dynamic_pressure : float
        ``q1`` of the run [Pa].
    dt : float
        Sampling step [s].
    drift_terms : int, default 0
        Drift columns at the end of the row (:func:`drift_columns`): 0 none, 1 a constant,
        2 a constant and a linear term in time, ...; one each, shared by the outputs.
    """

    def __init__(
        self,
        *,
        n_modes: int,
        lags: np.ndarray,
        use_acceleration: bool,
        time_scale: float,
        dynamic_pressure: float,
        dt: float,
        drift_terms: int = 0,
    ) -> None:
        self.n_modes = n_modes
        self.drift_terms = drift_terms
        # drift_columns' time step and powers, for the rows of a block
        self._drift_time_step = dt / time_scale
        self._drift_powers = np.arange(drift_terms)
        self.lags = np.asarray(lags, dtype=float)
        self.use_acceleration = use_acceleration
        self.time_scale = time_scale
        self.inverse_dynamic_pressure = 1.0 / dynamic_pressure
        # With q'' sampled, q' is held cubic between samples (Hermite): the first-order
        # hold's O(dt^2) error in the lag states biased the flutter estimate by +0.06 %
        # at 40 samples per period (noise-free Jones section), a sixth of the standard
        # deviation with 1 % noise on every channel; the cubic hold's error is O(dt^4).
        hold, now, following = (
            (cubic_hold_weights, [1, 3], [2, 4]) if use_acceleration
            else (first_order_hold_weights, [1], [2])
        )
        weights = np.array([hold(beta / time_scale, dt) for beta in self.lags]).reshape(
            len(self.lags), 1 + 2 * len(now)
        )
        # y_(j,k) = decay_j y_(j,k-1) + sum over the held signals h (q', and q'' with the
        # cubic hold) of now_j h_(k-1) + next_j h_k: a first-order recursion per lag, run
        # over a whole block by one lfilter call with its state carried from block to block.
        self._decay = weights[:, 0]
        # per held signal, one weight per lag
        self._weights_now = [weights[:, column].tolist() for column in now]
        self._weights_next = [weights[:, column].tolist() for column in following]
        self._scales = time_scale ** np.arange(1.0, len(now) + 1)  # b/V, (b/V)^2
        self.n_motion_parameters = (1 + len(now) + len(self.lags)) * n_modes
        self.n_parameters = self.n_motion_parameters + drift_terms
        self.reset()

    @property
    def names(self) -> list[str]:
        blocks = ["q", "(b/V) qdot"] + (["(b/V)^2 qddot"] if self.use_acceleration else [])
        blocks += [f"y(beta={beta:g})" for beta in self.lags]
        names = [f"{block}[{mode}]" for block in blocks for mode in range(self.n_modes)]
        return names + [f"drift (t V/b)^{power}" for power in range(self.drift_terms)]

    def reset(self) -> None:
        self._n_pushed = 0  # samples since reset: the drift's time
        self._previous_held: tuple[np.ndarray, ...] | None = None  # q' (q'') of the last sample
        # Each lag recursion's state as lfilter keeps it, decay_j y_(j,k-1), shape (n_lags,
        # n_modes): zero at rest.
        self._lag_filter_state = np.zeros((len(self.lags), self.n_modes))

    def push_many(self, q, qdot, qddot, force) -> tuple[np.ndarray, np.ndarray]:
        """The rows of samples in time order, each signal shape (n_samples, n_modes)
        (``qddot`` unused without the acceleration block).

        Returns
        -------
        regressors : ndarray, shape (n_samples, n_parameters)
        targets : ndarray, shape (n_samples, n_modes)

        Feeding the samples in any chunks gives the same rows bit for bit: the lag
        recursions carry their exact state across chunks, and the short chunks' loop does
        lfilter's two roundings per sample (``y = z + drive``, ``z = decay y``).
        """
        n_samples = len(q)
        held = (qdot, qddot) if self.use_acceleration else (qdot,)
        regressors = np.empty((n_samples, self.n_parameters))
        # (a view: splitting the row's motion part into blocks of n_modes needs no copy)
        blocks = regressors[:, : self.n_motion_parameters].reshape(n_samples, -1, self.n_modes)
        if self.drift_terms:
            time = (self._n_pushed + np.arange(n_samples)) * self._drift_time_step
            regressors[:, self.n_motion_parameters :] = time[:, None] ** self._drift_powers
        self._n_pushed += n_samples
        blocks[:, 0] = q
        for h, signal in enumerate(held):
            blocks[:, 1 + h] = self._scales[h] * signal
        if n_samples == 0:
            return regressors, force * self.inverse_dynamic_pressure
        # drive[j, k] = sum_h now_(j,h) h_(k-1) + next_(j,h) h_k, shape (n_lags, n_samples,
        # n_modes), by elementwise products and sums in a fixed order (a function of each
        # sample alone, whatever the chunk's length); lag by lag, each over a contiguous
        # (n_samples, n_modes), where numpy's loops are long
        first = self._previous_held is None
        previous = tuple(signal[:1] for signal in held) if first else self._previous_held
        befores = [previous[h] if n_samples == 1 else np.concatenate([previous[h], signal[:-1]])
                   for h, signal in enumerate(held)]
        drives = np.empty((len(self.lags), n_samples, self.n_modes))
        for j, drive in enumerate(drives):
            for h, signal in enumerate(held):
                if h == 0:  # (0 + x is x: the same sums as starting from zero)
                    np.multiply(befores[h], self._weights_now[h][j], out=drive)
                else:
                    drive += self._weights_now[h][j] * befores[h]
                drive += self._weights_next[h][j] * signal
        if first:
            drives[:, 0] = 0.0  # the first sample starts the lag states at rest
        state = self._lag_filter_state
        lag_blocks = blocks[:, 1 + len(held) :]
        if n_samples < _LFILTER_FROM:
            by_sample = drives.transpose(1, 0, 2)  # (n_samples, n_lags, n_modes)
            decay = self._decay[:, None]
            for lag_states in by_sample:
                lag_states += state
                np.multiply(decay, lag_states, out=state)
            lag_blocks[...] = by_sample
        else:
            for j, decay in enumerate(self._decay):
                lag_blocks[:, j], zf = scipy.signal.lfilter([1.0], [1.0, -decay], drives[j],
                                                            axis=0, zi=state[j : j + 1])
                state[j] = zf[0]
        self._previous_held = tuple(signal[-1:].copy() for signal in held)
        return regressors, force * self.inverse_dynamic_pressure

    def roger_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        """``Theta`` (n_modes, n_parameters) as Roger's ``A0, A1, A2, A3, ...``.

        Returns
        -------
        ndarray, shape (3 + n_lags, n_modes, n_modes)
            ``A2`` is zero when the acceleration block is off; the drift's coefficients
            are left out (no aerodynamic feedback).
        """
        m = self.n_modes
        motion = coefficients[:, : self.n_motion_parameters]
        blocks = motion.reshape(m, -1, m).transpose(1, 0, 2)
        if not self.use_acceleration:
            blocks = np.concatenate([blocks[:2], np.zeros((1, m, m)), blocks[2:]])
        return blocks

    def coefficient_row_from_roger(self, rows: np.ndarray) -> np.ndarray:
        """One output row of Roger's ``A0, A1, A2, A3, ...`` (shape (..., 3 + n_lags,
        n_modes)) as that row of ``Theta`` (shape (..., n_parameters)): the inverse of
        :meth:`roger_coefficients` row by row, ``A2`` dropped when the acceleration block is
        off.

        A selection, so it also takes derivatives with respect to a row of Roger's matrices
        to derivatives with respect to that row of ``Theta`` (zero for the drift's
        coefficients, which the prediction leaves out): the regressor values of a rank-one
        root derivative.
        """
        if not self.use_acceleration:
            rows = np.delete(rows, 2, axis=-2)
        motion = rows.reshape(*rows.shape[:-2], -1)
        drift = np.zeros((*motion.shape[:-1], self.drift_terms), dtype=motion.dtype)
        return np.concatenate([motion, drift], axis=-1)


class FirRegressor(_RowBuilder):
    """Decoupled MIMO regressor (eqs. 1-4) with optional autoregression on ``f`` (MIMO*).

    Row ``[q'_k .. q'_{k-N+1}, q_k .. q_{k-N+1}, f_{k-1}/q1 .. f_{k-Na}/q1]``, target
    ``f_k / q1``. The first ``max(N, Na + 1) - 1`` samples only fill the history.
    :meth:`drop_displacement_lags` keeps ``q_k`` alone of the ``q`` lags (samples that obey
    the trapezoidal rule, where the others are combinations of ``q_k`` and the ``q'`` lags).

    Parameters
    ----------
    n_modes : int
    order : int
        ``N >= 1``; 1 is MIMO0 (static).
    autoregressive : int
        ``Na >= 0``.
    dynamic_pressure : float
        ``q1`` [Pa].
    """

    def __init__(
        self, *, n_modes: int, order: int, autoregressive: int, dynamic_pressure: float
    ) -> None:
        self.n_modes = n_modes
        self.order = order
        self.autoregressive = autoregressive
        self.inverse_dynamic_pressure = 1.0 / dynamic_pressure
        self.n_full_parameters = (2 * order + autoregressive) * n_modes
        #: Indices of the full row's entries regressed on (all of them until
        #: :meth:`drop_displacement_lags`).
        self.kept = np.arange(self.n_full_parameters)
        self.reset()

    @property
    def n_parameters(self) -> int:
        return self.kept.size

    @property
    def displacement_lags_dropped(self) -> bool:
        return self.kept.size < self.n_full_parameters

    @property
    def names(self) -> list[str]:
        blocks = [f"qdot[k-{n}]" for n in range(self.order)]
        blocks += [f"q[k-{n}]" for n in range(self.order)]
        blocks += [f"f[k-{n}]" for n in range(1, self.autoregressive + 1)]
        names = [f"{block}[{mode}]" for block in blocks for mode in range(self.n_modes)]
        return [names[index] for index in self.kept]

    def displacement_lag_columns(self) -> np.ndarray:
        """Indices in the full row of ``q_{k-1} .. q_{k-N+1}``, shape (n_modes (N - 1),)."""
        start = (self.order + 1) * self.n_modes
        return np.arange(start, 2 * self.order * self.n_modes)

    def drop_displacement_lags(self) -> None:
        """Regress on ``q_k`` alone of the ``q`` lags from now on. Where samples obey
        ``q_j - q_{j-1} = dt/2 (q'_j + q'_{j-1})``, ``q_{k-n}`` is ``q_k`` less ``dt/2``
        times sums of the ``q'`` lags up to ``q'_{k-n}``: the reduced row spans the same
        space, so it fits the same forces with coefficients that are unique."""
        self.kept = np.setdiff1d(np.arange(self.n_full_parameters),
                                 self.displacement_lag_columns())

    def full_coefficients(self, coefficients: np.ndarray) -> np.ndarray:
        """Coefficients in the regressed layout -> the full layout of the class docstring
        (zero on the dropped lags), shape (n_modes, n_full_parameters)."""
        full = np.zeros((coefficients.shape[0], self.n_full_parameters),
                        dtype=coefficients.dtype)
        full[:, self.kept] = coefficients
        return full

    def reset(self) -> None:
        # The last N - 1 samples' [q', q] and the last Na targets f / q1, oldest first (zero
        # before the run: those rows are not returned).
        self._motion = np.zeros((self.order - 1, 2, self.n_modes))
        self._forces = np.zeros((self.autoregressive, self.n_modes))
        self._filled = 0

    def push_many(self, q, qdot, qddot, force) -> tuple[np.ndarray, np.ndarray]:
        """The rows of samples in time order, each signal shape (n_samples, n_modes)
        (``qddot`` unused): regressors (n_rows, n_parameters) and targets (n_rows, n_modes),
        without the first ``max(N, Na + 1) - 1`` samples of the run, which only fill the
        history. Slices of the samples: any chunks give the same rows bit for bit."""
        n_samples = len(q)
        targets = force * self.inverse_dynamic_pressure
        motion = np.concatenate([self._motion, np.stack([qdot, q], axis=1)])
        forces = np.concatenate([self._forces, targets])
        order, autoregressive = self.order, self.autoregressive
        # sample k's [q'_(k-n), q_(k-n)] for n = 0 .. N-1, then f_(k-n) / q1, n = 1 .. Na
        lagged = [motion[order - 1 - n : order - 1 - n + n_samples] for n in range(order)]
        columns = [part[:, 0] for part in lagged] + [part[:, 1] for part in lagged] + [
            forces[autoregressive - n : autoregressive - n + n_samples]
            for n in range(1, autoregressive + 1)]
        regressors = np.concatenate(columns, axis=1)[:, self.kept]
        first = max(0, max(order, autoregressive + 1) - 1 - self._filled)
        self._filled += n_samples
        self._motion = motion[len(motion) - (order - 1):].copy()
        self._forces = forces[len(forces) - autoregressive:].copy()
        return regressors[first:], targets[first:]


class CoupledRegressor(_RowBuilder):
    """Coupled MIMO regressor (eqs. 5-16): ``D1_{k+L}`` on ``[x_k; D1_k]``.

    With ``D1_k = x_{k+L} - x_k`` and ``D2 = A D0 + B D1``, the pushed sample ``x`` plays
    ``x_{k+2L}``; row ``[x_k, x_{k+L} - x_k]``, target ``x_{k+2L} - x_{k+L}``, whose
    coefficients are ``[A, I + B]`` (eq. 13).

    Parameters
    ----------
    n_modes : int
    lag : int
        ``L >= 1`` samples.
    """

    def __init__(self, *, n_modes: int, lag: int) -> None:
        self.n_modes = n_modes
        self.lag = lag
        self.n_parameters = 2 * n_modes
        self.reset()

    @property
    def names(self) -> list[str]:
        return [f"{block}[{mode}]" for block in ("x", "D1") for mode in range(self.n_modes)]

    def reset(self) -> None:
        self._history = np.zeros((2 * self.lag, self.n_modes))  # the last 2L x, oldest first
        self._filled = 0

    def push_many(self, q, qdot, qddot, force) -> tuple[np.ndarray, np.ndarray]:
        """The rows of samples ``q`` (n_samples, n_modes) in time order (the others unused):
        regressors (n_rows, 2 n_modes), targets (n_rows, n_modes), without the run's first
        ``2 L`` samples, which only fill the history. Any chunks give the same rows."""
        n_samples, lag = len(q), self.lag
        history = np.concatenate([self._history, q])
        newest, middle, oldest = (history[2 * lag - back : 2 * lag - back + n_samples]
                                  for back in (0, lag, 2 * lag))
        first = max(0, 2 * lag - self._filled)
        self._filled += n_samples
        self._history = history[n_samples:].copy()
        return (np.concatenate([oldest, middle - oldest], axis=1)[first:],
                (newest - middle)[first:])


def build_regressors(builder, samples) -> tuple[np.ndarray, np.ndarray]:
    """All rows of ``samples`` through ``builder.push`` (after ``reset``), stacked.

    Returns
    -------
    regressors : ndarray, shape (n_rows, n_parameters)
    targets : ndarray, shape (n_rows, n_modes)
    """
    builder.reset()
    return builder.push_many(samples.q, samples.qdot, samples.qddot, samples.force)
