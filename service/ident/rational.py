"""The rational model: the continuous-time Roger form of the aerodynamic force
(docs/method.md §5.2), its lag roots estimated from the data by variable projection on a
schedule of sample counts (§5.3), its coefficients by recursive least squares or, for noisy
structural signals, instrumental variables (§5.7, :mod:`flutterscope.ident.iv`); it predicts
at other dynamic pressures through the appendix-A state space (§7.2).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable

import numpy as np
from flutterscope.ident.closedloop import rational_eigenproblem
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.estimator import ForceModel, low_passed
from flutterscope.ident.iv import RecursiveInstrumentalVariables, batch_instrumental_variables
from flutterscope.ident.lags import (
    LAG_BAND,
    MIN_SEPARATION,
    LagEstimate,
    estimate_lags,
    lag_states,
    n_coefficients,
    rational_design,
)
from flutterscope.ident.regressors import RationalRegressor
from flutterscope.ident.rls import SharedRegressorFit
from flutterscope.ident.sensitivity import (
    RootDerivatives,
    rational_root_derivatives,
    shapes_spare_svds,
)
from flutterscope.model.eigenproblems import Eigenproblem
from flutterscope.validation import validate_count, validate_number

#: How the rational model's coefficients are fitted (its ``regression`` option).
REGRESSIONS = ("least_squares", "instrumental_variables")

#: Estimates in a row at which the start from the configured lag roots found the roots
#: the start from the roots in use found (as many, within ``lag_tolerance``), after which
#: the run's later estimates start from the roots in use alone. The configured start is
#: there to add back a root the early rows could not pin, or to leave a local minimum;
#: once it has found the same roots on n and on 2n samples, another try on 4n rarely finds
#: others, and it costs 35-38 evaluations on average where the start from the roots in use
#: takes 10-16 (BENCHMARKS.md, the online service: "Where the evaluations go"). Two, not one:
#: on a Jones run with 1 % noise the configured start agreed at 696 samples and found a
#: third root at 1,392 (which the BIC then rejected).
STARTS_AGREED = 2

#: Central-difference step in ``ln beta`` for the IV coefficients' gradient in the roots
#: (1e-5 left round-off of 4e-5 relative in it; 1e-4, 3e-6).
_INSTRUMENTAL_LAG_STEP = 1e-4


class RationalModel(ForceModel):
    """Continuous-time Roger-form regression of ``f / q1`` (recommended default).

    ``f / q1 = A0 q + A1 (b/V) q' + A2 (b/V)^2 q'' + sum_j A_{j+2} y_j`` with lag states
    ``y_j' = q' - (V/b) beta_j y_j`` filtered from the samples (docs/method.md §5.2).
    Identifiable with an excitation independent of the aerodynamic feedback that reaches every
    mode (random or multisine forcing, impulses during the run); free decay makes its
    information singular when ``use_acceleration`` is on (``f`` then equals the structure's
    own ``M q'' + D q' + K q``, which the model can express).

    Lag roots estimated from the data (``estimate_lags=True``): ``lags`` is then only the
    start. The roots are fitted by variable projection (:mod:`flutterscope.ident.lags`) on
    every sample seen so far, first once ``lag_estimation_periods`` periods of the
    structure's slowest mode have been fed, then each time the count of samples doubles
    (a deterministic schedule: feeding the same samples in any blocks gives the same
    numbers); after each estimate the regressor and the RLS are rebuilt from the stored
    samples with the new roots; every estimate after the first also starts again from
    ``lags`` (unless the roots in use are those) and keeps the better fit by BIC (the
    first, on few rows, may drop roots that more data pin, or stop in a local minimum that
    a start from the roots in use never leaves), until that start has found the roots in
    use :data:`STARTS_AGREED` estimates in a row. :meth:`fit` estimates once on the whole
    batch. The
    estimates stop, and the stored samples are dropped, once the roots have settled (an
    estimate moved none by more than ``lag_tolerance``) or the
    next would exceed ``max_lag_samples`` samples. Roots the data do not
    pin (a term without force, a root at the band's edge, one of two merging roots) are
    dropped, so the number of roots (and of regressors) can shrink, unless the fewer roots
    fit significantly worse (an F-test): then the start is held (``held_at_start``), and it
    competes in the BIC like an estimate; an estimate that pins none, or fails, keeps the
    roots in use (``lag_estimate_.reason`` says why). The roots'
    covariance enters the prediction interval (:mod:`flutterscope.ident.prediction`).
    Each estimate and rebuild blocks ``update`` for a time that grows with the samples
    seen (``BENCHMARKS.md`` gives the cost); ``estimate_lags=False`` keeps ``lags`` fixed.

    Parameters
    ----------
    lags : tuple of float, default (0.05, 0.2, 0.6)
        Lag roots ``beta_j > 0`` in reduced frequency [-]; with ``estimate_lags`` the start
        of the search (spread over typical modal reduced frequencies; roots the data do
        not pin are dropped, so three serve a two-lag flow such as Jones' and a three-lag
        Roger fit such as the BAH wing's alike). ``()`` is quasi-steady (fixed only).
    estimate_lags : bool, default True
        Fit the lag roots to the data (variable projection) instead of keeping ``lags``.
    use_acceleration : bool, default True
        Regress on ``(b/V)^2 q''`` (apparent mass); samples then need ``qddot``, and the
        lag filters hold ``q'`` cubic between samples (slopes ``q''``) instead of linear.
    forgetting_factor : float, default 1.0
        RLS ``lambda`` in (0, 1].
    relative_prior : float, default 1e-12
        RLS prior information of each regressor as a fraction of its information in the
        first ``n_parameters`` rows (see :class:`~flutterscope.ident.rls.RecursiveLeastSquares`).
    rank_tolerance : float, default 1e-10
        Smallest acceptable reciprocal condition of the scaled information matrix.
    prefilter_cutoff : float or None, default None
        When set, every channel is low-passed (4th-order Butterworth) at this frequency
        [rad/s] before the regression and every ``D = floor(Nyquist / cutoff)``-th row is
        used (:mod:`flutterscope.ident.prefilter`): less errors-in-variables bias from
        noise on ``q, q', q''``. A few times the highest modal frequency is a good choice.
    lag_estimation_periods : float, default 1.0
        Periods of the structure's slowest mode (``M, K`` of the condition) fed before the
        first lag estimate. One suffices noise-free (the first estimate often pins every
        root; one that drops a root is mended at a later doubling) and gives the exact
        answer sooner: noise-free BAH within 1 % after 225 steps (``BENCHMARKS.md``, data
        efficiency), and from two the service's stop on BAH seeds 0 and 1 moves from 409
        steps to 833, on Jones from 200 to 322 (``BENCHMARKS.md``, the online service: the
        lag-root estimates' levers); on the bench's noisy Jones runs one and two periods
        give the same outcomes.
    max_lag_samples : int, default 131072
        Samples stored for the lag estimates; no estimate after the count would exceed it.
    lag_tolerance : float, default 0.01
        The estimates stop (and storing ends) once one moves every root by less than this
        relative change from the roots in use: the flutter prediction is insensitive to
        such moves (its coefficients refit absorbs them). Noisy data, whose roots jitter
        by about their standard deviation, usually go on to ``max_lag_samples``.
    regression : {"least_squares", "instrumental_variables"}, default "least_squares"
        How the coefficients are fitted. Instrumental variables
        (:mod:`flutterscope.ident.iv`; instruments the previous row, ``q''`` its own) remove
        most of the coefficients' errors-in-variables bias from noise on ``q``, at a larger
        variance; for measured or noisy structural signals. Noise-free signals (a coupled
        CFD run integrates its own ``q``) need least squares. The lag roots are still
        estimated by least squares (variable projection), and noise moves them too: with 1 %
        noise on every channel of the BAH wing the flutter point is +1.5 to +1.6 % off
        (least squares +7.0 to +8.4 %; docs/accuracy.md).
    drift_terms : int, default 0
        A drift fitted with the coefficients and left out of the prediction: 0 none, 1 a
        constant per output, 2 a constant and a linear term in time, ... (docs/method.md
        §5.2, :func:`~flutterscope.ident.regressors.drift_columns`). For a flow solver's
        force, whose mean drifts as the flow relaxes from its start; the lag roots are
        estimated with it, so that no root has to fit that drift.

    Attributes
    ----------
    lags_ : ndarray, shape (n_lags,)
        The roots in use [-].
    lag_estimate_ : LagEstimate or None
        The latest estimate (None before the first, or without ``estimate_lags``).
    coefficients_ : ndarray, shape (n_modes, n_modes (2 + use_acceleration + n_lags) + drift_terms)
    roger_coefficients_ : ndarray, shape (3 + n_lags, n_modes, n_modes)
        ``A0, A1, A2, A3, ...`` [-].
    rls_ : BlockRecursiveLeastSquares or RecursiveInstrumentalVariables
        The recursive fit of the coefficients (``regression``).
    identifiable_ : bool
    reason_ : str
    forced_ : bool or None
        Whether the samples fed said they were forced (``Samples.forced``): it decides
        whether a singular fit is put down to too few samples or to free decay.
    """

    #: Samples fed (to ``update``) at which the next lag estimate comes; None: no more to
    #: come (fixed roots, settled, at the cap) or not reset yet.
    _next_lag_estimate: int | None = None

    def __init__(
        self,
        *,
        lags: tuple[float, ...] = (0.05, 0.2, 0.6),
        estimate_lags: bool = True,
        use_acceleration: bool = True,
        forgetting_factor: float = 1.0,
        relative_prior: float = 1e-12,
        rank_tolerance: float = 1e-10,
        prefilter_cutoff: float | None = None,
        lag_estimation_periods: float = 1.0,
        max_lag_samples: int = 2**17,
        lag_tolerance: float = 0.01,
        regression: str = "least_squares",
        drift_terms: int = 0,
    ) -> None:
        self.lags = lags
        self.estimate_lags = estimate_lags
        self.use_acceleration = use_acceleration
        self.forgetting_factor = forgetting_factor
        self.relative_prior = relative_prior
        self.rank_tolerance = rank_tolerance
        self.prefilter_cutoff = prefilter_cutoff
        self.lag_estimation_periods = lag_estimation_periods
        self.max_lag_samples = max_lag_samples
        self.lag_tolerance = lag_tolerance
        self.regression = regression
        self.drift_terms = drift_terms

    def _check_options(self) -> None:
        validate_count(self.drift_terms, "RationalModel.drift_terms", minimum=0)
        lags = np.asarray(self.lags, dtype=float).reshape(-1)
        if not np.all(np.isfinite(lags) & (lags > 0)) or len(set(lags)) != len(lags):
            raise ValueError(
                "RationalModel.lags: expected distinct positive reduced frequencies; found "
                f"{self.lags!r}"
            )
        for name in ("use_acceleration", "estimate_lags"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(
                    f"RationalModel.{name}: expected one of {{True, False}}; found "
                    f"{getattr(self, name)!r}"
                )
        ordered = np.sort(lags)
        low, high = LAG_BAND
        if self.estimate_lags and (
            lags.size == 0 or ordered[0] <= low or ordered[-1] >= high
            or np.any(ordered[1:] / ordered[:-1] - 1 < MIN_SEPARATION)
        ):
            raise ValueError(
                "RationalModel.lags: expected at least one starting root in "
                f"({low:g}, {high:g}), each {MIN_SEPARATION:.0%} above the previous, when "
                f"estimate_lags=True; found {self.lags!r}"
            )
        validate_number(self.lag_estimation_periods, "RationalModel.lag_estimation_periods", "[-]")
        validate_count(self.max_lag_samples, "RationalModel.max_lag_samples")
        validate_number(self.lag_tolerance, "RationalModel.lag_tolerance", "[-]", allow_zero=True)
        if self.regression not in REGRESSIONS:
            raise ValueError(
                f"RationalModel.regression: expected one of {REGRESSIONS}; found "
                f"{self.regression!r}"
            )

    def reset(self, condition: RunCondition) -> RationalModel:
        self.lags_ = np.sort(np.asarray(self.lags, dtype=float).reshape(-1))
        self.lag_estimate_: LagEstimate | None = None
        super().reset(condition)
        self._stored: list[tuple[Samples, bool]] = []  # (chunk, fitted) in time order
        self._n_fitted = 0  # samples fed to update (not settle) while storing
        self._next_lag_estimate = (
            self._first_lag_estimate(condition) if self.estimate_lags else None
        )
        # Estimates in a row whose start from ``lags`` found the roots the start from the
        # roots in use found (_estimate_and_rebuild).
        self._starts_agreed = 0
        return self

    def _first_lag_estimate(self, condition: RunCondition) -> int | None:
        period = condition.slowest_period
        if period is None:
            raise ValueError(
                "RationalModel with estimate_lags=True needs a structure with an oscillating "
                "mode (its slowest period sets the first estimate); RunCondition.stiffness "
                "has none"
            )
        first = int(np.ceil(self.lag_estimation_periods * period / condition.dt))
        return first if first <= self.max_lag_samples else None

    def update(self, samples: Samples) -> RationalModel:
        if self._next_lag_estimate is not None:
            self._check_samples(samples)  # before storing (the fixed-lag path checks below)
        start, n_samples = 0, samples.n_samples
        while self._next_lag_estimate is not None and start < n_samples:
            stop = min(n_samples, start + self._next_lag_estimate - self._n_fitted)
            chunk = samples if (start, stop) == (0, n_samples) else samples[start:stop]
            self._store(chunk, fitted=True)
            if self._n_fitted == self._next_lag_estimate:
                self._estimate_and_rebuild()  # replays the stored samples, this chunk too
            else:
                super().update(chunk)
            start = stop
        if start < n_samples:
            super().update(samples[start:] if start else samples)
        return self

    def settle(self, samples: Samples) -> RationalModel:
        if self._next_lag_estimate is not None:
            self._check_samples(samples)
            self._store(samples, fitted=False)
        super().settle(samples)
        return self

    def fit(self, samples: Samples, condition: RunCondition) -> RationalModel:
        """``reset(condition)`` and the fit of ``samples``; with ``estimate_lags``, the lag
        roots are estimated once on all of them (when they span the first estimate's
        periods), then the coefficients fitted with those roots."""
        self.reset(condition)
        if self._next_lag_estimate is not None and samples.n_samples >= self._next_lag_estimate:
            self._check_samples(samples)
            self._store(samples, fitted=True)
            self._estimate_and_rebuild()
            return self
        return self.update(samples)

    def _store(self, samples: Samples, *, fitted: bool) -> None:
        self._stored.append((samples, fitted))
        self._n_fitted += samples.n_samples if fitted else 0

    def _estimate_and_rebuild(self) -> None:
        """Estimate the roots on every stored sample, then refit from the stored samples."""
        stored = self._regressor_inputs()
        fitted = np.concatenate([np.full(chunk.n_samples, flag) for chunk, flag in self._stored])
        rows = np.flatnonzero(fitted)[:: self._decimation]
        starts = [self.lags_]
        initial = np.asarray(self.lags, dtype=float).reshape(-1)
        if self._starts_agreed < STARTS_AGREED and not np.array_equal(np.sort(initial),
                                                                         self.lags_):
            # An early estimate on few rows may have dropped roots that more data pin, or
            # stopped in a local minimum it cannot leave: also start again from the
            # configured roots, and keep the better fit by BIC.
            starts.append(initial)
        candidates = [
            estimate_lags(
                stored,
                self.condition_,
                initial=start,
                use_acceleration=self.use_acceleration,
                rows=rows,
                forgetting_factor=self.forgetting_factor,
                drift_terms=self.drift_terms,
            )
            for start in starts
        ]
        # A start held because the data need all its roots is a fit as usable as a
        # converged one (its cost is that of its roots).
        estimate = min(candidates, key=lambda e: (not (e.converged or e.held_at_start),
                                                  self._criterion(e)))
        if len(candidates) == 2:
            self._starts_agreed = (self._starts_agreed + 1
                                   if _same_roots(*candidates, self.lag_tolerance) else 0)
        if self.regression == "instrumental_variables" and estimate.converged:
            estimate = dataclasses.replace(estimate, coefficient_gradient=(
                self._instrumental_gradient(stored, rows, estimate.lags)))
        self.lag_estimate_ = estimate
        settled = _roots_settled(self.lags_, estimate, self.lag_tolerance)
        if estimate.converged or estimate.held_at_start:
            self.lags_ = estimate.lags  # (a degenerate estimate keeps the roots in use)
        # One chunk per run of settled or fitted samples: fewer, larger replays from now on.
        chunks = [
            (_concatenate([chunk for chunk, _ in group]), flag)
            for flag, group in itertools.groupby(self._stored, key=lambda item: item[1])
        ]
        super().reset(self.condition_)  # new regressor with lags_, prefilter and RLS from rest
        for chunk, flag in chunks:
            (super().update if flag else super().settle)(chunk)
        self._stored = chunks
        doubled = 2 * self._n_fitted
        if doubled <= self.max_lag_samples and not settled:
            self._next_lag_estimate = doubled
        else:
            self._next_lag_estimate, self._stored = None, []

    def _instrumental_gradient(self, stored: Samples, rows: np.ndarray,
                               lags: np.ndarray) -> np.ndarray:
        """``d Theta / d ln beta_j`` of the instrumental-variable fit, shape (n_lags, n_modes,
        n_parameters), by central differences of its batch form on the rows the recursive fit
        uses (each instrumented by the one before).

        The variable projection's gradient is that of the least-squares refit; moving the IV
        coefficients along it widened the interval by a term that is not uncertainty (1.6-5x
        on three noisy BAH runs).
        """
        condition, n_modes = self.condition_, self.condition_.n_modes
        regressors, targets = rational_design(stored, lags, condition,
                                              use_acceleration=self.use_acceleration,
                                              drift_terms=self.drift_terms)
        own = self._own_instruments(regressors.shape[1])
        regressors, targets = regressors[rows], targets[rows]
        first_lag_column = (2 + int(self.use_acceleration)) * n_modes

        def coefficients(j: int, sign: float) -> np.ndarray:
            # Only root j's lag block moves; the other columns are the design's own.
            moved = regressors.copy()
            root = np.array([lags[j] * np.exp(sign * _INSTRUMENTAL_LAG_STEP)])
            block = slice(first_lag_column + j * n_modes, first_lag_column + (j + 1) * n_modes)
            moved[:, block] = lag_states(stored, root, condition.time_scale,
                                         use_acceleration=self.use_acceleration)[rows, 0]
            return batch_instrumental_variables(moved, targets, own_instruments=own,
                                                forgetting_factor=self.forgetting_factor)

        return np.array([(coefficients(j, 1.0) - coefficients(j, -1.0))
                         / (2 * _INSTRUMENTAL_LAG_STEP) for j in range(lags.size)])

    def _criterion(self, estimate: LagEstimate) -> float:
        """Schwarz's criterion (BIC) of an estimate's fit, to choose between starts that
        ended with different numbers of roots: ``n ln(cost / n) + k ln n`` with ``n``
        residuals and ``k`` parameters (roots and coefficients). Lowest residual alone
        would always prefer more roots, also a third that only fits the noise. It assumes
        white residuals: noise-free data, whose misfit is deterministic, can still keep a
        weak third root (the prediction does not notice it)."""
        n_modes, n_lags = self.condition_.n_modes, estimate.lags.size
        n_residuals = estimate.n_rows * n_modes
        n_parameters = n_coefficients(n_modes, n_lags, use_acceleration=self.use_acceleration,
                                      drift_terms=self.drift_terms)
        cost = max(estimate.residual_cost, np.finfo(float).tiny)
        return n_residuals * np.log(cost / n_residuals) + n_parameters * np.log(n_residuals)

    def _regressor_inputs(self) -> Samples:
        """The stored samples as one ``Samples``, prefiltered like the regression's rows."""
        stored = _concatenate([chunk for chunk, _ in self._stored])
        if self.prefilter_cutoff is None:
            return stored
        q, qdot, qddot, force = low_passed(stored, self._new_prefilter())
        return Samples(dt=stored.dt, q=q, qdot=qdot, force=force,
                       qddot=qddot if stored.qddot is not None else None)

    def _new_fit(self, prior_information: np.ndarray) -> SharedRegressorFit:
        if self.regression == "least_squares":
            return super()._new_fit(prior_information)
        return RecursiveInstrumentalVariables(
            n_parameters=self.regressor_.n_parameters,
            n_outputs=self.regressor_.n_modes,
            forgetting_factor=self.forgetting_factor,
            prior_information=prior_information,
            own_instruments=self._own_instruments(self.regressor_.n_parameters),
        )

    def _own_instruments(self, n_parameters: int) -> tuple[int, ...]:
        """The columns of a row of ``n_parameters`` that instrument themselves: the ``q''``
        block (module docstring of :mod:`flutterscope.ident.iv`) and the drift (noise-free
        functions of time), the last ``drift_terms``."""
        n_modes = self.condition_.n_modes
        acceleration = range(2 * n_modes, 3 * n_modes) if self.use_acceleration else ()
        return (*acceleration, *range(n_parameters - self.drift_terms, n_parameters))

    def _make_regressor(self, condition: RunCondition) -> RationalRegressor:
        return RationalRegressor(
            n_modes=condition.n_modes,
            lags=self.lags_,
            use_acceleration=self.use_acceleration,
            time_scale=condition.time_scale,
            dynamic_pressure=condition.dynamic_pressure,
            dt=condition.dt,
            drift_terms=self.drift_terms,
        )

    @property
    def roger_coefficients_(self) -> np.ndarray:
        return self.regressor_.roger_coefficients(self.coefficients_)

    def root_derivatives(self, condition=None) -> Callable[[float, np.ndarray, np.ndarray],
                                                           RootDerivatives]:
        regressor, condition = self.regressor_, condition or self.condition_
        roger = self.roger_coefficients_

        def derivatives(velocity: float, density: np.ndarray, eigenvalues: np.ndarray,
                        shapes: np.ndarray | None = None):
            weights, roger_values, log_lags, dynamic_pressure = rational_root_derivatives(
                roger, regressor.lags, condition, velocity, density, eigenvalues, shapes
            )
            return RootDerivatives(weights, regressor.coefficient_row_from_roger(roger_values),
                                   log_lags, dynamic_pressure)

        return derivatives

    def root_derivatives_use_shapes(self, n_modes: int) -> bool:
        """As :meth:`~flutterscope.ident.estimator.ForceModel.root_derivatives_use_shapes`:
        of more than 2 modes, where they spare the SVDs
        (:func:`~flutterscope.ident.sensitivity.shapes_spare_svds`)."""
        return shapes_spare_svds(n_modes)

    def eigenproblem(self, coefficients=None, condition=None, *, lags=None) -> Eigenproblem:
        """As :meth:`~flutterscope.ident.estimator.ForceModel.eigenproblem`; ``lags``
        (default the roots in use) pairs with ``coefficients`` (e.g. other roots with their
        refit)."""
        coefficients = self.coefficients_ if coefficients is None else coefficients
        return rational_eigenproblem(
            self.regressor_.roger_coefficients(coefficients),
            self.regressor_.lags if lags is None else lags,
            condition or self.condition_,
        )


def _same_roots(first: LagEstimate, second: LagEstimate, tolerance: float) -> bool:
    """Whether two converged estimates found the same roots: ``second`` settled on
    ``first``'s (:func:`_roots_settled`)."""
    return first.converged and _roots_settled(first.lags, second, tolerance)


def _roots_settled(previous: np.ndarray, estimate: LagEstimate, tolerance: float) -> bool:
    """Whether ``estimate`` moved no root by more than ``tolerance`` in ``ln beta``.

    Compared with the roots in use before it; an estimate that did not converge or changed
    the number of roots has not settled. A move within the root's standard deviation does
    not count as settled: a poorly determined root always moves that little, and its
    covariance, frozen once the estimates stop, would keep the flutter interval as wide as
    the few rows it came from.
    """
    if not estimate.converged or estimate.lags.shape != previous.shape:
        return False
    return bool(np.all(np.abs(np.log(estimate.lags / previous)) <= tolerance))

def _concatenate(chunks: list[Samples]) -> Samples:
    """Consecutive ``Samples`` of one run as one."""
    if len(chunks) == 1:
        return chunks[0]
    qddot = None if chunks[0].qddot is None else np.concatenate([c.qddot for c in chunks])
    said = [chunk.forced for chunk in chunks if chunk.forced is not None]
    return Samples(
        dt=chunks[0].dt,
        q=np.concatenate([chunk.q for chunk in chunks]),
        qdot=np.concatenate([chunk.qdot for chunk in chunks]),
        force=np.concatenate([chunk.force for chunk in chunks]),
        qddot=qddot,
        forced=any(said) if said else None,
    )
