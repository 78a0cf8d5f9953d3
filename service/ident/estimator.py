"""The estimators' common interface and base (docs/method.md §5.1, §5.6, §6).

Scikit-learn style: the keyword-only ``__init__`` only stores options; ``reset(condition)``
starts from the prior; ``update(samples)`` feeds samples in time order (one row or many,
through the same per-sample code); ``fit(samples, condition)`` is ``reset`` then
``update``. Every state lives in the estimator, so feeding a run sample by sample online
and replaying its recording offline give the same numbers bit for bit. (The rational
model with estimated lag roots, the default, re-estimates them at fixed sample counts;
its ``fit`` estimates them once on the whole batch.)

- :class:`RegressionEstimator`: the run's regressor, its recursive fit, the optional
  common prefilter and the identifiability verdict, shared by every estimator.
- :class:`ForceModel`: an estimator of the aerodynamic force, which predicts at other
  dynamic pressures: :class:`~flutterscope.ident.rational.RationalModel` (continuous-time
  Roger form, the default) and :class:`~flutterscope.ident.mimo.MimoModel` (the paper's
  decoupled MIMO, MIMO* and MIMO0).
- :class:`~flutterscope.ident.mimo.CoupledMimo`, the paper's coupled MIMO, is a
  :class:`RegressionEstimator` only: the current modes.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property

import numpy as np
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.identifiability import Identifiability, assess_information
from flutterscope.ident.lags import LagEstimate
from flutterscope.ident.prefilter import StreamingLowPass
from flutterscope.ident.rls import BlockRecursiveLeastSquares, SharedRegressorFit
from flutterscope.ident.sensitivity import RootDerivatives
from flutterscope.model.eigenproblems import Eigenproblem
from flutterscope.validation import validate_fraction, validate_number

#: Butterworth order of the optional common prefilter.
PREFILTER_ORDER = 4


class NotFittedError(RuntimeError):
    """The estimator was used before ``reset``/``fit``."""


class RegressionEstimator:
    """The base of every estimator: the run's regressor, its recursive fit and the
    identifiability verdict.

    A subclass stores its options in ``__init__`` and builds its regressor in
    ``_make_regressor(condition)``; it may check its options (``_check_options``), start
    the fit otherwise (``_start_when_warm``, ``_new_fit``) and say what else makes a fit
    singular (``_singular_cause``).

    Attributes
    ----------
    condition_ : RunCondition
        The run's, set by :meth:`reset`.
    regressor_ : regressor or None
        The run's regressor (:mod:`flutterscope.ident.regressors`); None before ``reset``.
    rls_ : SharedRegressorFit or None
        The recursive fit; None until ``n_parameters`` rows with motion exist.
    forced_ : bool or None
        Whether the samples fed said they were forced (``Samples.forced``).
    coefficients_ : ndarray, shape (n_modes, n_parameters)
    identifiable_ : bool
    reason_ : str
    """

    #: Smallest acceptable reciprocal condition of the scaled information matrix.
    rank_tolerance: float
    #: The common low-pass's cutoff [rad/s] (the force models' option); None: none, and
    #: always for the coupled MIMO, which has no such option.
    prefilter_cutoff: float | None = None
    #: Whether the regression takes ``q''`` (the rational model's option); the FIR and
    #: coupled regressions never do.
    use_acceleration: bool = False
    #: The run's regressor, built by ``reset``; None before (not fitted).
    regressor_ = None
    #: Whether the samples fed since ``reset`` said they were forced (``Samples.forced``):
    #: True once one did, False while every one that said said not, None while none said.
    forced_: bool | None = None

    def _make_regressor(self, condition: RunCondition):
        raise NotImplementedError

    def _check_options(self) -> None:
        """Validate the stored options (at ``reset``, scikit-learn style)."""

    def reset(self, condition: RunCondition) -> RegressionEstimator:
        """Start over for a run with ``condition``."""
        if not isinstance(condition, RunCondition):
            raise TypeError(f"condition: expected a RunCondition; found {type(condition).__name__}")
        self._check_options()
        validate_number(self.relative_prior, f"{type(self).__name__}.relative_prior", "[-]",
                        below=1e-3)
        # Here, not only when the fit starts after the warm-up rows (and the lag estimate
        # uses it before that).
        validate_fraction(self.forgetting_factor, f"{type(self).__name__}.forgetting_factor")
        self.condition_ = condition
        self.regressor_ = self._make_regressor(condition)
        if self.prefilter_cutoff is None:
            self._prefilter, self._decimation = None, 1
        else:
            self._prefilter = self._new_prefilter()
            self._decimation = max(1, int(np.pi / condition.dt / float(self.prefilter_cutoff)))
        self._rows_built = 0
        self.rls_: SharedRegressorFit | None = None
        self._warm_up: list[tuple[np.ndarray, np.ndarray]] = []
        self.forced_: bool | None = None
        self.__dict__.pop("identifiability_", None)
        return self

    def update(self, samples: Samples) -> RegressionEstimator:
        """Feed ``samples`` (one row or many, in time order) after :meth:`reset`.

        ``forced_`` becomes True once samples say they are forced (``Samples.forced``),
        False while every sample that says says not; it stays None while none says.
        """
        if samples.forced is not None:
            self.forced_ = bool(self.forced_) or samples.forced
        regressors, targets = self._rows(samples)
        built, self._rows_built = self._rows_built, self._rows_built + len(regressors)
        if self._decimation > 1:  # prefiltered rows: every D-th keeps the residuals near white
            kept = (built + np.arange(len(regressors))) % self._decimation == 0
            regressors, targets = regressors[kept], targets[kept]
        taken = 0
        while self.rls_ is None and taken < len(regressors):
            self._warm_up.append((regressors[taken], targets[taken]))
            taken += 1
            self._start_when_warm()
        if taken < len(regressors):
            if regressors.shape[1] != self.regressor_.n_parameters:
                # the start dropped columns (MimoModel's displacement lags): the rows built
                # before it are in the full layout, of which the kept columns are the rows
                regressors = regressors[:, self.regressor_.kept]
            self.rls_.update_many(regressors[taken:], targets[taken:])
        self.__dict__.pop("identifiability_", None)
        return self

    def settle(self, samples: Samples) -> RegressionEstimator:
        """Run ``samples`` through the signal filters only (prefilter, lag states), not the fit.

        After a late join or a gap the filters start from rest, not from the run's state;
        settling them on the first samples keeps that start-up error out of the fit.
        """
        self._rows(samples)
        return self

    def _check_samples(self, samples: Samples) -> None:
        """Raise unless the estimator was reset and ``samples`` fit its run and regressor."""
        if self.regressor_ is None:
            raise NotFittedError(f"{type(self).__name__}.update called before reset or fit")
        self.condition_.check_samples(samples)
        if self.use_acceleration and samples.qddot is None:
            raise ValueError(
                f"Samples.qddot: expected an array ({type(self).__name__} with "
                "use_acceleration=True regresses on q''); found None"
            )

    def _rows(self, samples: Samples) -> tuple[np.ndarray, np.ndarray]:
        """The regression rows of ``samples``, once filtered: regressors (n_rows,
        n_parameters) and outputs (n_rows, n_modes)."""
        self._check_samples(samples)
        if self._prefilter is not None:
            signals = low_passed(samples, self._prefilter)
        else:
            qddot = samples.qddot if samples.qddot is not None else samples.q  # unused if absent
            signals = (samples.q, samples.qdot, qddot, samples.force)
        return self.regressor_.push_many(*signals)

    def _new_prefilter(self) -> StreamingLowPass:
        """The common low-pass of every channel, from rest, for this run's step."""
        return StreamingLowPass(order=PREFILTER_ORDER, cutoff=float(self.prefilter_cutoff),
                                dt=self.condition_.dt, n_channels=4 * self.condition_.n_modes)

    def _start_when_warm(self) -> None:
        """Start the RLS once ``n_parameters`` rows exist, with a prior scaled to them.

        The prior of regressor ``i`` is ``relative_prior`` times its information in those
        rows (floored at 1e-6 of the largest), so it is equally negligible whatever the
        regressor's units; then the buffered rows are replayed through the RLS.
        """
        n_parameters = self.regressor_.n_parameters
        if len(self._warm_up) < n_parameters:
            return
        regressors = np.array([row[0] for row in self._warm_up])
        energy = np.sum(regressors**2, axis=0)
        if energy.max() == 0.0:
            return  # still at rest: nothing sets a scale yet
        self.rls_ = self._new_fit(self.relative_prior * np.maximum(energy, 1e-6 * energy.max()))
        self.rls_.update_many(regressors, np.array([row[1] for row in self._warm_up]))
        self._warm_up = []

    def _new_fit(self, prior_information: np.ndarray) -> SharedRegressorFit:
        """The recursive fit of the rows, from ``prior_information`` (n_parameters,): least
        squares by blocks of rows (one QR each), fixed by the row count since the start."""
        return BlockRecursiveLeastSquares(
            n_parameters=self.regressor_.n_parameters,
            n_outputs=self.regressor_.n_modes,
            forgetting_factor=self.forgetting_factor,
            prior_information=prior_information,
        )

    def fit(self, samples: Samples, condition: RunCondition) -> RegressionEstimator:
        """``reset(condition)`` then ``update(samples)``."""
        return self.reset(condition).update(samples)

    def _fitted(self) -> SharedRegressorFit:
        if self.regressor_ is None:
            raise NotFittedError(f"{type(self).__name__} is not fitted: call fit or reset first")
        if self.rls_ is None:
            raise NotFittedError(
                f"{type(self).__name__} has seen {len(self._warm_up)} regression rows; it starts "
                f"estimating after {self.regressor_.n_parameters} (one per regressor)"
            )
        return self.rls_

    @property
    def coefficients_(self) -> np.ndarray:
        """``Theta``, shape (n_modes, n_parameters), in the regressor's layout."""
        return self._fitted().coefficients_

    @property
    def n_samples_seen_(self) -> int:
        """Regression rows so far (samples that only filled a history do not count)."""
        return self._fitted().n_samples_seen_

    @cached_property
    def identifiability_(self) -> Identifiability:
        """Rank and conditioning verdict; recomputed after every update."""
        if self.regressor_ is not None and self.rls_ is None:
            n_parameters = self.regressor_.n_parameters
            return Identifiability(
                False,
                f"{len(self._warm_up)} regression rows for {n_parameters} regressors: need "
                "more rows than regressors, and motion",
                0.0,
                0,
                n_parameters,
            )
        rls = self._fitted()
        try:
            information, information_diagonal = rls.information_, rls.information_diagonal_
        except np.linalg.LinAlgError:  # a factor that underflowed to singular: no verdict
            n_parameters = self.regressor_.n_parameters
            return Identifiability(False, "information matrix numerically singular: its "
                                   "square-root factor does not invert", 0.0, 0, n_parameters)
        verdict = assess_information(
            information,
            information_diagonal,
            rls.effective_samples_,
            self.regressor_.names,
            prior_weight=rls.prior_weight_,
            tolerance=self.rank_tolerance,
            singular_cause=self._singular_cause,
            forced=self.forced_,
            dt=self.condition_.dt,
            slowest_period=self.condition_.slowest_period,
        )
        weakness = rls.weakness(self.rank_tolerance) if verdict.identifiable else None
        if weakness is not None:
            reason, reciprocal_condition = weakness
            return Identifiability(False, reason, reciprocal_condition, verdict.rank,
                                   verdict.n_parameters)
        return verdict

    def _singular_cause(self, information: np.ndarray) -> str:
        """What else than the excitation makes the data's ``information`` (the prior taken
        out) singular, for the reason; '' when nothing is known."""
        return ""

    @property
    def identifiable_(self) -> bool:
        return self.identifiability_.identifiable

    @property
    def reason_(self) -> str:
        return self.identifiability_.reason


class ForceModel(RegressionEstimator):
    """A model of the aerodynamic force: can predict at other dynamic pressures."""

    #: The latest estimate of the lag roots, whose covariance the prediction interval takes
    #: in; None without one (a model without lag roots, fixed roots, none yet).
    lag_estimate_: LagEstimate | None = None

    def eigenproblem(
        self, coefficients: np.ndarray | None = None, condition: RunCondition | None = None
    ) -> Eigenproblem:
        """The closed loop with the structure, for ``coefficients`` (default: the fitted ones).

        ``condition`` supplies the structure (default: the run's own).
        """
        raise NotImplementedError

    def root_derivatives(
        self, condition: RunCondition | None = None
    ) -> Callable[[float, np.ndarray, np.ndarray], RootDerivatives]:
        """``(velocity, density, eigenvalues, shapes=None) -> RootDerivatives`` of roots of
        :meth:`eigenproblem` with respect to the fitted coefficients (and lag roots), exact
        to first order (:mod:`flutterscope.ident.sensitivity`): what the prediction
        interval needs. ``eigenvalues`` shape (n_roots,) [1/s], each at its ``density``
        (shape (n_roots,) or scalar) [kg/m^3] and the one ``velocity`` [m/s]; ``shapes``,
        shape (n_roots, n_modes), their displacement shapes where known (zero rows where
        not), used where :meth:`root_derivatives_use_shapes` says.

        ``condition`` supplies the structure (default: the run's own), checked by
        :meth:`eigenproblem`, not here.
        """
        raise NotImplementedError

    def root_derivatives_use_shapes(self, n_modes: int) -> bool:
        """Whether :meth:`root_derivatives` of ``n_modes`` modes uses the roots' known
        displacement shapes (a prediction keeps its tracked ones only then); here never."""
        return False


def low_passed(samples: Samples, low_pass: StreamingLowPass) -> tuple[np.ndarray, ...]:
    """The signals of ``samples`` through ``low_pass`` (its state carried on), every channel
    alike.

    Arrays, not a new ``Samples``: this runs on every received block, where building and
    checking one more ``Samples`` cost ~13 %.

    Parameters
    ----------
    samples : Samples
        ``n_samples`` samples of ``n_modes`` modes.
    low_pass : StreamingLowPass
        Of ``4 n_modes`` channels: ``q, q', q'', f`` side by side.

    Returns
    -------
    tuple of 4 ndarray, each shape (n_samples, n_modes)
        ``q`` [-], ``q'`` [1/s], ``q''`` [1/s^2] (the filtered ``q`` when the samples have
        no ``q''``: unused then) and ``f`` [N, generalized], filtered.
    """
    qddot = samples.qddot if samples.qddot is not None else samples.q
    stacked = np.hstack([samples.q, samples.qdot, qddot, samples.force])
    filtered = np.array([low_pass.push(row) for row in stacked])
    return tuple(np.hsplit(filtered, 4))
