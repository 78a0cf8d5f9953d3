"""Per-run state of the online service: one estimator fed sample by sample.

A :class:`RunTracker` is pure (no zenoh, no files, no clock): it takes samples in step
order and returns what the service should publish. The zenoh shell
(:mod:`flutterscope.live.service`) and the offline analysis of a recording
(:mod:`flutterscope.online.analysis`) drive the very same object, so live, replayed and
offline analyses of the same samples give identical numbers (docs/method.md §8.1). It
takes and gives the records of :mod:`~flutterscope.online.records`, runs the estimator of
:mod:`~flutterscope.online.estimator_setup` on the schedule of
:mod:`~flutterscope.online.schedule`, and reads its modes and predictions as records with
:mod:`~flutterscope.online.predictions`.

Per run::

    samples ──> estimator.update ──(every `estimate_every`)──> EstimateRecord
                       │
                       └──(prediction_spacing)──> predict ──> PredictionRecord
                                                           └──> ConvergenceMonitor

A prediction traces the whole diagram at least every ``predict_every`` samples, at the one
the stop is decided on and at the run's end; the growing schedule's in between follow the
flutter point alone (:func:`~flutterscope.online.predictions.followed_record`,
docs/method.md §8.1).

A gap in the step numbers (a lost or skipped sample) is counted and the estimator restarts
from its prior after it: its regressors hold a history of the signal (lag filters, FIR
taps) that cannot be carried across missing samples, and bridging it would bias every
later row. Samples are taken in blocks (the estimator's batch path runs the same per-sample
code), split at prediction steps and gaps, so the block size never changes a number; a
call after which nothing is due holds its samples, checked and counted, for the next that
reaches a record (:data:`PENDING_SAMPLES` at most), so a call on one sample costs its
checks rather than a pass through the estimator.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import replace

import numpy as np
from flutterscope.ident.data import Samples
from flutterscope.ident.kinematics import KinematicCheck, noisy_misfit_limit
from flutterscope.model.flutter import WarnOnce
from flutterscope.model.statespace import modal_eigenvalue, modal_properties
from flutterscope.online.estimator_setup import make_estimator, prefilter_cutoff
from flutterscope.online.monitor import NO_CROSSING, ConvergenceMonitor
from flutterscope.online.plausibility import ResponseCheck
from flutterscope.online.predictions import (
    current_modes,
    followed_record,
    predicted_record,
    sweep_text,
)
from flutterscope.online.records import (
    EstimateRecord,
    PredictionRecord,
    RunDescription,
    SampleBlock,
)
from flutterscope.online.schedule import prediction_spacing, warmup_samples
from flutterscope.online.settings import MODEL_NAMES, TrackerSettings

logger = logging.getLogger(__name__)

#: Consecutive samples over which a run's q and q' are checked against each other.
KINEMATIC_CHECK_SAMPLES = 200

#: A run's response is taken as diverged, and not identified from there on, once its
#: largest ``|q|`` exceeds ``DIVERGENCE_GROWTH`` times the largest over its first
#: ``DIVERGENCE_REFERENCE_SAMPLES`` samples with motion. Least squares squares the data's
#: range: a mode grown a millionfold leaves the early excitation 1e-12 of the information,
#: at the edge of what float64 resolves. Beyond it, whether the factor inverts depends on
#: the floating-point kernel; this comparison of the samples themselves does not.
DIVERGENCE_GROWTH = 1e6
DIVERGENCE_REFERENCE_SAMPLES = 200

#: Most samples a tracker holds unidentified while nothing is due
#: (:meth:`RunTracker.add_samples`): enough that a pass through the estimator costs little
#: more per sample than in blocks of thousands (4 modes, fixed lag roots: ~2.6 us a sample
#: in passes of 128, ~1.1 in passes of 20,000; ``bench/HISTORY.md``), few enough to be no
#: memory (45 kB at 4 modes). The default schedule's estimates, every 250 samples, come
#: sooner anyway.
PENDING_SAMPLES = 256


class RunTracker:
    """Identification of one run, fed in step order; pure and deterministic.

    Parameters
    ----------
    run : RunDescription
    settings : TrackerSettings, optional
        The model, the schedule of estimates and predictions, the prediction grid and the
        stop decision's parameters; default ``TrackerSettings()``.

    Attributes
    ----------
    n_samples_ : int
        Samples taken (all of them, across restarts).
    n_gaps_ : int
        Gaps in the step numbers seen.
    n_missing_ : int
        Steps missing in those gaps.
    diverged_at_step_ : int or None
        The first step whose largest ``|q|`` exceeds :data:`DIVERGENCE_GROWTH` times the
        run's early amplitude (:data:`DIVERGENCE_REFERENCE_SAMPLES`); that sample and every
        later one are not identified (nor counted in ``n_samples_``). None while the response
        stays within it.
    kinematic_misfit_ : ndarray, shape (n_modes,), or None
        How far ``q`` and ``q'`` disagree with the trapezoidal rule over the run's first
        :data:`KINEMATIC_CHECK_SAMPLES` consecutive samples, relative to the change in ``q``
        [-] (:class:`~flutterscope.ident.kinematics.KinematicCheck`); above
        :func:`~flutterscope.ident.kinematics.noisy_misfit_limit` it warns once. None
        before.
    last_step_ : int or None
    latest_prediction_ : PredictionRecord or None
    monitor_ : ConvergenceMonitor
    settings : TrackerSettings
    grid : ndarray, shape (settings.grid_points,)
        The dynamic pressures of every prediction [Pa].
    warn_once_ : WarnOnce
        The repeated warnings of this run's predictions (ambiguous mode tracking): each a
        WARNING once per run, whatever other runs the process follows.
    converged_estimator_ : estimator or None
        A copy of the estimator as it was when the monitor declared convergence (the model
        the service stopped the run on), for predictions at other points afterwards
        (:func:`~flutterscope.online.points.predict_points`); None before.
    """

    def __init__(self, run: RunDescription, settings: TrackerSettings | None = None) -> None:
        settings = TrackerSettings() if settings is None else settings
        if run.forced_motion and settings.model == "coupled":
            raise ValueError(
                f"run {run.run_id!r} is a forced-motion run: its q are prescribed, so the "
                "coupled model (the dynamics of q alone) would identify the table; use a force "
                f"model ({', '.join(name for name in MODEL_NAMES if name != 'coupled')})"
            )
        condition = run.condition
        self._prefilter_cutoff = prefilter_cutoff(condition.structural_roots, settings.prefilter)
        self.run = run
        self.settings = settings
        self.grid = np.linspace(0.0, settings.grid_max_ratio * condition.dynamic_pressure,
                                settings.grid_points)
        self.monitor_ = ConvergenceMonitor(
            tolerance=settings.tolerance, window=settings.window,
            window_fraction=settings.window_fraction).reset()
        # this run's: its predictions repeat one analysis, whose warnings it logs once
        self.warn_once_ = WarnOnce()
        self.n_samples_ = 0
        self.n_gaps_ = 0
        self.n_missing_ = 0
        self.diverged_at_step_: int | None = None
        self._early_amplitudes: list[float] = []
        # DIVERGENCE_GROWTH times their largest, once they are all in
        self._divergence_limit: float | None = None
        self.last_step_: int | None = None
        self.latest_prediction_: PredictionRecord | None = None
        # What the latest prediction says of itself (predicted_record's reason): a static
        # divergence below its flutter point, or ""
        self._divergence = ""
        self.converged_estimator_ = None
        self._estimator = None
        # Samples checked and counted but not identified yet (add_samples), consecutive:
        # the first _pending_count rows of a block of PENDING_SAMPLES rows; None while none
        # is held.
        self._pending: SampleBlock | None = None
        self._pending_count = 0
        self._fed_step: int | None = None  # the last step identified (or settled on)
        self._since_start = 0
        self._diagram_at: int | None = None
        self._next_prediction = 0
        self._kinematic_misfit: np.ndarray | None = None
        self._kinematics: KinematicCheck | None = None
        self._warmup_left = 0
        self._last_time = 0.0
        self._response: ResponseCheck | None = None
        #: The first implausible-input verdict of the run (logged once), '' while none.
        self.implausible_reason_ = ""

    @property
    def estimator_(self):
        """The current estimator (restarted after every gap), every sample taken identified;
        None before the first sample."""
        self._flush()
        return self._estimator

    @property
    def kinematic_misfit_(self) -> np.ndarray | None:
        """See the class docstring (every sample taken identified)."""
        self._flush()
        return self._kinematic_misfit

    def add_samples(
        self,
        step: np.ndarray,
        time: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
        force: np.ndarray,
        qddot: np.ndarray | None = None,
        excitation: np.ndarray | None = None,
    ) -> list[EstimateRecord | PredictionRecord]:
        """Take a block of samples in step order; return what to publish, in order.

        Samples after which nothing can be published (no estimate or prediction due, no
        gap, fewer than :data:`PENDING_SAMPLES` held) are checked and counted at once but
        identified with the next samples that reach an estimate, a prediction or that
        count (or when ``estimator_``, ``kinematic_misfit_`` or :meth:`finish` is read):
        a call on a few samples then costs their checks, not a pass through the
        estimator. The records and numbers are those of identifying every block at once.

        Parameters
        ----------
        step : ndarray of int, shape (n_samples,)
            Strictly increasing step numbers.
        time : ndarray, shape (n_samples,)
            [s].
        q, qdot, force : ndarray, shape (n_samples, n_modes)
        qddot : ndarray, shape (n_samples, n_modes), or None
        excitation : ndarray, shape (n_samples, n_modes), or None
            The applied force, when the samples carry it. Only what the tracker says of a
            singular fit depends on it: a run with a non-zero excitation (or a prescribed
            motion, ``run.forced_motion``) is forced, one without (None, or all zero) a
            free decay (``Samples.forced``).
        """
        step = self._checked_steps(step)
        n_samples = step.size
        if n_samples == 0:
            return []
        previous = self.last_step_
        if self.diverged_at_step_ is not None:
            return []
        block = self._checked_block(step, time, q, qdot, force, qddot, excitation)
        end = self._divergence_index(block.q)
        if end < n_samples:
            self.diverged_at_step_ = int(step[end])
            logger.warning("run %r: %s", self.run.run_id, self.divergence_reason_)
        # The samples held give no record when identified alone: they are held only while
        # fewer than those up to the next estimate or prediction (the test at the end), and
        # nothing is identified meanwhile. So flushing them before this block's returns [];
        # only the last flush, of the held samples with this block's, can give records.
        pending = self._pending
        if pending is not None and ((pending.qddot is None) != (block.qddot is None)
                                    or (pending.excitation is None) != (block.excitation is None)):
            self._flush()  # (another layout: no row of a block is missing)
        if end == 0:
            self._flush()
            return []
        continues = previous is not None and step[0] == previous + 1 \
            and step[end - 1] - step[0] == end - 1
        self.n_samples_ += end
        self.last_step_ = int(step[end - 1])
        self._last_time = float(block.time[end - 1])
        if end < n_samples:
            block = block.part(0, end)
        if self._pending_count + end > PENDING_SAMPLES:  # no room: the held ones first
            self._flush()
            if end > PENDING_SAMPLES:
                return self._identify(block)
        self._hold(block)
        if (continues and end == n_samples and self._estimator is not None
                and self._pending_count < self._samples_to_output()):
            return []  # nothing due: identified with the samples that reach it
        return self._flush()

    def add_block(self, block: SampleBlock) -> list[EstimateRecord | PredictionRecord]:
        """:meth:`add_samples` of the arrays of ``block``."""
        return self.add_samples(block.step, block.time, block.q, block.qdot, block.force,
                                block.qddot, block.excitation)

    def samples_to_next_prediction(self) -> int:
        """Samples, from the next one taken, up to and including the one after which this
        tracker predicts next (its warm-up counted), >= 1. Before the first sample (a late
        one warms up first) and across a gap the prediction can come later: a place to cut
        a block at, not a promise.

        The service feeds an unconverged run up to there and publishes before taking more,
        so its stop goes out as soon as it is decided (cutting a block never changes a
        number: :meth:`add_samples` cuts at the same steps itself).
        """
        if self._estimator is None:
            return self._spacing(0)
        return (self._warmup_left + self._next_prediction - self._since_start
                - self._pending_count)

    def finish(self) -> PredictionRecord | None:
        """A last prediction from every sample taken (at the end of a run or recording),
        with its whole diagram: the latest one's again at the same step when it was a
        followed flutter point."""
        self._flush()
        if self._estimator is None or self.last_step_ is None:
            return None
        latest = self.latest_prediction_
        if latest is None or latest.step != self.last_step_:
            latest = self._predict(self.last_step_, self._last_time, trace=True)
        elif latest.flutter_point_only:  # its diagram, the verdict unchanged
            latest = self._judged(self._traced(latest.step, latest.time))
            self.latest_prediction_ = latest
        self._say_divergence()
        return latest

    @property
    def divergence_reason_(self) -> str:
        """Why identification ended early, in words; '' while the response has not diverged."""
        if self.diverged_at_step_ is None:
            return ""
        return (f"the response diverged at step {self.diverged_at_step_} (|q| beyond "
                f"{DIVERGENCE_GROWTH:g} x its largest over the first "
                f"{DIVERGENCE_REFERENCE_SAMPLES} samples with motion, "
                f"{max(self._early_amplitudes):.3g}): identified from the samples before it only")

    # ------------------------------------------------------------------ internals

    def _checked_steps(self, step) -> np.ndarray:
        """``step`` as int64 of shape (n_samples,), raising unless the steps increase
        strictly from the last one taken."""
        step = np.asarray(step, dtype=np.int64).reshape(-1)
        previous = self.last_step_
        if (step.size > 1 and not (step[1:] > step[:-1]).all()) or (
                step.size and previous is not None and step[0] <= previous):
            raise ValueError(
                f"RunTracker.add_samples: expected steps increasing strictly; found "
                f"{step[:3]}... after step {previous}"
            )
        return step

    def _checked_block(self, step: np.ndarray, time, q, qdot, force, qddot,
                       excitation) -> SampleBlock:
        """The samples as a block of float arrays (``step`` as it is, checked by
        :meth:`_checked_steps`; ``time`` of shape (n_samples,)), raising unless each signal
        but the excitation is finite of shape (n_samples, n_modes): checked once per call,
        as a ``Samples`` would (whose checks name the culprit when one fails)."""
        time = np.asarray(time, dtype=float).reshape(-1)
        q, qdot, force = (np.asarray(q, dtype=float), np.asarray(qdot, dtype=float),
                          np.asarray(force, dtype=float))
        checked = (q, qdot, force)
        if qddot is not None:
            qddot = np.asarray(qddot, dtype=float)
            checked += (qddot,)
        shape = (len(step), self.run.n_modes)
        # (one finiteness check over all of them: a reduction per signal costs more than
        # the rest of a call that only holds its samples)
        if any([array.shape != shape for array in checked]) or not np.isfinite(
                np.concatenate(checked)).all():
            self.run.condition.check_samples(Samples(
                dt=self.run.condition.dt, q=q, qdot=qdot, force=force, qddot=qddot))
            raise ValueError(f"RunTracker.add_samples: expected signals of shape {shape}; "
                             f"found {[array.shape for array in checked]}")
        return SampleBlock(step=step, time=time, q=q, qdot=qdot, force=force, qddot=qddot,
                           excitation=None if excitation is None else np.asarray(
                               excitation, dtype=float))

    def _samples_to_output(self) -> int:
        """Samples, from the next one identified, up to and including the first after
        which an estimate or a prediction is due (its warm-up counted)."""
        every = self.settings.estimate_every
        return self._warmup_left + min(every - self._since_start % every,
                                       self._next_prediction - self._since_start)

    def _hold(self, block: SampleBlock) -> None:
        """Copy the checked ``block`` below the samples held, at most
        :data:`PENDING_SAMPLES` in all."""
        if self._pending is None:  # new arrays each time: the estimator may keep views
            shape = (PENDING_SAMPLES, self.run.n_modes)
            self._pending = SampleBlock(
                step=np.empty(PENDING_SAMPLES, dtype=np.int64), time=np.empty(PENDING_SAMPLES),
                q=np.empty(shape), qdot=np.empty(shape), force=np.empty(shape),
                qddot=None if block.qddot is None else np.empty(shape),
                excitation=None if block.excitation is None else np.empty(shape))
        held, rows = self._pending, slice(self._pending_count, self._pending_count + len(block))
        # field by field: a loop over fields() (as SampleBlock.part) costs about twice as
        # much a call, 3.3 against 1.8 us on 4 modes (this runs on every add_samples)
        held.step[rows], held.time[rows] = block.step, block.time
        held.q[rows], held.qdot[rows], held.force[rows] = block.q, block.qdot, block.force
        if held.qddot is not None:  # (add_samples flushes the held ones of another layout)
            held.qddot[rows] = block.qddot
        if held.excitation is not None:
            held.excitation[rows] = block.excitation
        self._pending_count = rows.stop

    def _flush(self) -> list[EstimateRecord | PredictionRecord]:
        """Identify the samples held (:meth:`add_samples`); what they give, in order."""
        if self._pending is None:
            return []
        count, pending = self._pending_count, self._pending
        self._pending, self._pending_count = None, 0
        return self._identify(pending.part(0, count))

    def _identify(self, block: SampleBlock) -> list[EstimateRecord | PredictionRecord]:
        """Feed the checked samples of ``block``, counted already, to the estimator; the
        records due."""
        outputs: list[EstimateRecord | PredictionRecord] = []
        step, time, qddot, excitation = block.step, block.time, block.qddot, block.excitation
        q, qdot, force = block.q, block.qdot, block.force
        n_samples, start = len(block), 0
        settings = self.settings
        while start < n_samples:
            if self._estimator is None or step[start] != self._fed_step + 1:
                self._restart(step[start], qddot is not None)
            # The block runs up to the next gap, prediction step or estimate step.
            end = n_samples
            if step[-1] - step[start] != n_samples - 1 - start:  # a gap (steps increase)
                end = start + int(np.flatnonzero(np.diff(step[start:]) != 1)[0]) + 1
            if self._warmup_left:
                end = min(end, start + self._warmup_left)
            else:
                end = min(end, start + self._samples_to_output())
            part = slice(start, end)
            self._fed_step = int(step[end - 1])
            samples = Samples.checked(  # (checked by add_samples)
                dt=self.run.condition.dt,
                q=q[part],
                qdot=qdot[part],
                force=force[part],
                qddot=None if qddot is None else qddot[part],
                forced=self.run.forced_motion or (
                    excitation is not None and bool(np.any(excitation[part] != 0))),
            )
            self._check_kinematics(samples)
            self._response.update(samples.q, samples.qdot, samples.force)
            if self._warmup_left:
                # The lag filters settle on the signal; their start-up error stays out of the fit.
                self._estimator.settle(samples)
                self._warmup_left -= end - start
                start = end
                continue
            self._estimator.update(samples)
            self._since_start += end - start
            # no estimate before the fit has more rows than parameters (its residual's RMS is
            # undefined until then; a decimating prefilter gives few rows)
            fit = self._estimator.rls_
            if (self._since_start % settings.estimate_every == 0 and fit is not None
                    and fit.degrees_of_freedom_ > 0):
                outputs.append(self._estimate(self._fed_step, float(time[end - 1])))
            if self._since_start == self._next_prediction:
                outputs.append(self._predict(self._fed_step, float(time[end - 1])))
                self._next_prediction += self._spacing(self._since_start)
            start = end
        return outputs

    def _divergence_index(self, q: np.ndarray) -> int:
        """Index of the block's first sample beyond :data:`DIVERGENCE_GROWTH` times the
        run's early amplitude, ``len(q)`` when none; the early amplitude is gathered from
        the run's first :data:`DIVERGENCE_REFERENCE_SAMPLES` samples with motion, which are
        not checked themselves."""
        limit = self._divergence_limit
        if limit is not None and not np.abs(q).max() > limit:  # (one reduction a block)
            return len(q)
        amplitude = np.max(np.abs(q), axis=1) if q.size else np.zeros(len(q))
        checked_from = 0
        missing = DIVERGENCE_REFERENCE_SAMPLES - len(self._early_amplitudes)
        if missing > 0:
            moving = np.flatnonzero(amplitude > 0)[:missing]
            self._early_amplitudes.extend(amplitude[moving].tolist())
            if len(self._early_amplitudes) < DIVERGENCE_REFERENCE_SAMPLES:
                return len(q)
            checked_from = int(moving[-1]) + 1
            self._divergence_limit = DIVERGENCE_GROWTH * max(self._early_amplitudes)
        beyond = np.flatnonzero(amplitude[checked_from:] > self._divergence_limit)
        return checked_from + int(beyond[0]) if beyond.size else len(q)

    def _restart(self, first_step: int, has_acceleration: bool) -> None:
        if self._fed_step is not None:
            self.n_gaps_ += 1
            self.n_missing_ += int(first_step - self._fed_step - 1)
            logger.warning(
                "run %r: gap of %d steps after step %d; the identification restarts",
                self.run.run_id, first_step - self._fed_step - 1, self._fed_step,
            )
            self.monitor_.restart()  # a convergence declared before the gap stands
        if not has_acceleration and self.settings.model == "rational" and self._fed_step is None:
            logger.warning(
                "run %r: the samples carry no q''; the rational model is fitted without its "
                "apparent-mass term A2 (biased when the aerodynamics has one: publish q'' if "
                "the solver has it)", self.run.run_id,
            )
        self._estimator = make_estimator(self.settings.model, has_acceleration=has_acceleration,
                                         fixed_lags=self.settings.fixed_lags,
                                         prefilter_cutoff=self._prefilter_cutoff,
                                         instruments=self.settings.instruments,
                                         drift_terms=self.settings.drift_terms)
        self._estimator.reset(self.run.condition)
        self._since_start = 0
        self._diagram_at = None  # samples since the start at the last diagram traced
        self._next_prediction = self._spacing(0)
        self._response = ResponseCheck(self.run.condition.dt, self.run.modes)
        if self._kinematic_misfit is None:  # measured over consecutive samples: start again
            self._kinematics = KinematicCheck(KINEMATIC_CHECK_SAMPLES)
        # A run followed from its first step starts from rest, as the regressors assume;
        # one joined late or after a gap does not.
        self._warmup_left = 0 if first_step == 0 else warmup_samples(
            self._estimator, self.run.condition
        )
        if self._warmup_left:
            logger.info("run %r: %d warm-up samples from step %d before identifying",
                        self.run.run_id, self._warmup_left, first_step)
        # Estimates pick their roots nearest these: the structure's own modes until a
        # prediction has tracked the branches up to the run's dynamic pressure.
        self._reference_roots = self.run.condition.structural_roots

    def _check_kinematics(self, samples: Samples) -> None:
        """Once per run, when enough samples are in: say so if q and q' disagree like noisy
        measurements (:mod:`flutterscope.ident.kinematics`)."""
        check = self._kinematics
        if check is None or check.update(samples.q, samples.qdot, samples.dt).misfit_ is None:
            return
        self._kinematic_misfit, self._kinematics = check.misfit_, None
        worst = float(np.max(check.misfit_))
        highest_frequency = float(np.max(np.abs(self.run.condition.structural_roots)))
        if worst > noisy_misfit_limit(highest_frequency, samples.dt):
            logger.warning(
                "run %r: q and q' disagree by %.1f %% of the change in q per step (the "
                "trapezoidal rule over the first %d samples; a solver's own state agrees "
                "within 0.4 %%): noisy structural signals. Their errors-in-variables bias is "
                "not in the interval, so the stop can come early on an answer off by more "
                "than --tolerance: --predict-growth 0 stops later and safer, --instruments or "
                "--prefilter 3 lower the bias", self.run.run_id, 100 * worst,
                check.n_samples,
            )

    def _spacing(self, samples: int) -> int:
        return prediction_spacing(samples, self.settings.predict_every,
                                  self.settings.predict_growth)

    def _estimate(self, step: int, time: float) -> EstimateRecord:
        identifiable = bool(self._estimator.identifiable_)
        frequency = damping_ratio = np.zeros(0)
        if identifiable:
            roots = current_modes(self._estimator, self._reference_roots)
            frequency, damping_ratio = modal_properties(roots)
        return EstimateRecord(
            step=step,
            time=time,
            frequency=frequency,
            damping_ratio=damping_ratio,
            residual_rms=float(np.sqrt(np.mean(self._estimator.rls_.residual_variance_))),
            identifiable=identifiable,
            model_name=self.settings.model,
        )

    def _predict(self, step: int, time: float, *, trace: bool = False) -> PredictionRecord:
        """The prediction after sample ``step``, fed to the stop decision: the flutter point
        followed from the last prediction's while a diagram is not due
        (:meth:`_diagram_due`), else, and whenever the decision would converge on it or
        ``trace`` asks, the whole diagram traced (docs/method.md §8.1)."""
        predicted = None
        if not trace and not self._diagram_due():
            predicted = followed_record(self._estimator, self.run.condition,
                                        self.latest_prediction_, self._reference_roots,
                                        step=step, time=time, model_name=self.settings.model)
        implausible = None if predicted is None else self._implausible(predicted)
        if predicted is not None and self._would_converge(step, predicted, implausible):
            predicted = None  # a stop is decided on a traced diagram, every branch seen
        if predicted is None:
            predicted = self._traced(step, time)
            implausible = self._implausible(predicted)
        if implausible and not self.implausible_reason_:  # said once per run
            self.implausible_reason_ = implausible
            logger.warning("run %r: %s", self.run.run_id, implausible)
        self.monitor_.update(
            step,
            predicted.flutter_dynamic_pressure,
            predicted.flutter_interval,
            identifiable=predicted.identifiable,
            samples=self._since_start,
            implausible=implausible,
        )
        if self.monitor_.converged_ and self.converged_estimator_ is None:
            self.converged_estimator_ = copy.deepcopy(self._estimator)
        if predicted.identifiable:
            self._reference_roots = modal_eigenvalue(
                predicted.current_frequency, predicted.current_damping_ratio
            )
        record = self._judged(predicted)
        self.latest_prediction_ = record
        return record

    def _diagram_due(self) -> bool:
        """Whether the next prediction traces the whole diagram: the first since the
        estimator (re)started, one after a prediction without a flutter point to follow,
        and one at least every ``predict_every`` samples; the growing schedule's denser
        predictions in between follow the flutter point alone."""
        latest = self.latest_prediction_
        return (self._diagram_at is None or latest is None or not latest.identifiable
                or latest.flutter_dynamic_pressure is None
                or self._since_start - self._diagram_at >= self.settings.predict_every)

    def _traced(self, step: int, time: float) -> PredictionRecord:
        """The whole diagram after sample ``step``, before the stop decision."""
        predicted = predicted_record(self._estimator, self.run.condition, self.grid,
                                     self._reference_roots, step=step, time=time,
                                     model_name=self.settings.model,
                                     warn_once=self.warn_once_, sweep=self.settings.sweep)
        self._diagram_at = self._since_start
        # What it says of itself (a static divergence below its flutter point), or "": a
        # followed flutter point looks for none, so the last diagram's stands.
        self._divergence = predicted.reason if predicted.identifiable else ""
        return predicted

    def _implausible(self, predicted: PredictionRecord) -> str:
        """Why ``predicted`` contradicts the run's response, '' when it does not
        (:class:`~flutterscope.online.plausibility.ResponseCheck`)."""
        if not predicted.identifiable:
            return ""
        return self._response.verdict(
            predicted.current_frequency, predicted.current_damping_ratio,
            predicted.flutter_dynamic_pressure, self.run.condition.dynamic_pressure)

    def _would_converge(self, step: int, predicted: PredictionRecord, implausible: str) -> bool:
        """Whether the stop decision would converge on ``predicted`` (tried on a copy of
        the monitor)."""
        if self.monitor_.converged_:
            return False
        trial = copy.deepcopy(self.monitor_)
        trial.update(step, predicted.flutter_dynamic_pressure, predicted.flutter_interval,
                     identifiable=predicted.identifiable, samples=self._since_start,
                     implausible=implausible)
        return trial.converged_

    def _judged(self, predicted: PredictionRecord) -> PredictionRecord:
        """``predicted`` with the stop decision's verdict and reason as they stand."""
        reason = predicted.reason if not predicted.identifiable else self.monitor_.reason_
        if reason == NO_CROSSING:  # say where the crossing was looked for
            reason += (f", 0 .. {self.grid[-1]:.4g} Pa "
                       f"({self.grid[-1] / self.run.condition.dynamic_pressure:.3g} x the run's "
                       f"dynamic pressure)")
        if self.monitor_.converged_:  # the STOP's reason: say what the pressure is along
            reason += f" ({sweep_text(self.run.condition, predicted)})"
        if predicted.identifiable and predicted.reason:  # what it says of itself
            reason = f"{reason}; {predicted.reason}" if reason else predicted.reason
        if self.monitor_.converged_:
            self._say_divergence()
        return replace(predicted, converged=self.monitor_.converged_, reason=reason)

    def _say_divergence(self) -> None:
        """Warn, once per run, that the latest prediction's model diverges statically below
        its flutter point: only of a run's answer (the model it converged on, or the last one
        at its end), not of an early model, whose lag root may cross zero below the flutter
        point until more samples move it (the demo's section, which does not diverge, at
        its 100th sample)."""
        if self._divergence:
            self.warn_once_(logger, "run %r: %s (the predictions' flutter point, and a stop "
                            "on it, are the oscillating branches')", self.run.run_id,
                            self._divergence)
