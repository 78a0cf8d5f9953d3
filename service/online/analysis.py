"""Offline analysis of a recording with exactly the code of the online service.

The recorded messages of one run pass the same :class:`~flutterscope.wire.codec.StreamValidator`
and feed the same :class:`~flutterscope.online.tracker.RunTracker` as they would live, so the
predictions are identical to those the service published for the same samples (the test
checks it bit for bit). The summary is the ``flutterscope analyze --json`` document::

    {"run_id", "samples", "model", "dynamic_pressure", "identifiable",
     "current": [{"frequency", "damping_ratio"}],
     "sweep": "density" or "velocity",
     "flutter": {"dynamic_pressure", "velocity", "density", "frequency", "mode",
                 "interval": [low, high]} or null,
     "converged_at_step": int or null, "diverged_at_step": int or null,
     "flutter_at_convergence": {...} or null,
     "points": [{"velocity", "density", "dynamic_pressure",
                 "modes": [{"frequency", "damping_ratio", "damping_ratio_interval": [low, high],
                            "frequency_interval": [low, high]}]}],
     "reason": str,
     "reference": {"dynamic_pressure": float or null, "kind": "flutter" or "divergence"
                   or null, "velocity", "current": [{"frequency", "damping_ratio"}]}}

and, when asked, ``predicted`` and ``predicted_at_convergence`` (``--dynamic-pressures``),
``matched`` and ``matched_at_convergence`` (``--atmosphere``).

``sweep`` is what the predictions vary from the run's condition: the density at its
velocity (the default), or the velocity at its density (``--sweep velocity``); the flutter
point's ``velocity`` and ``density`` are along it. ``points`` is the last prediction's
flutter diagram, in the layout of ``flutterscope flutter --json`` (empty when the model is
not identifiable), so one script reads both. ``reason`` is the last prediction's: why the
model is not identifiable, or where the stop decision stands. ``reference`` is what the
run's RunInfo knows of its answer (a simulation's): its first instability along the
density at ``velocity`` (the run's), a flutter point or a static divergence (null, null when
it gives none), and its exact current modes (empty when it gives none):
:func:`reference_document`, which also builds each run's ``reference`` of ``info --json``.

SI units, frequencies in rad/s, damping ratio positive when stable.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from flutterscope.model.sweep import diagram_points
from flutterscope.online.points import (
    MatchedFlutterPoint,
    PointPrediction,
    matched_flutter_point,
    predict_points,
)
from flutterscope.online.records import PredictionRecord, RunDescription, SampleBlock
from flutterscope.online.settings import TrackerSettings
from flutterscope.online.tracker import RunTracker
from flutterscope.wire.codec import StreamValidator, starts_run
from flutterscope.wire.keys import run_key

logger = logging.getLogger(__name__)

# Samples handed to the tracker per call; the tracker splits blocks at its own cadence,
# so this only trades memory for call overhead.
BLOCK_SAMPLES = 4096


@dataclass(frozen=True)
class AnalysisResult:
    """The outcome of following one recorded run to its end.

    Attributes
    ----------
    run : RunDescription
        The run as its RunInfo describes it.
    samples : int
        Samples the tracker took.
    model : str
    settings : TrackerSettings
        The tracker's (the model, the sweep, ...).
    final : PredictionRecord or None
        The prediction from every sample (None when the run had no sample).
    predictions : tuple of PredictionRecord
        Every prediction at the service's cadence, in order.
    converged_at_step : int or None
    n_gaps : int
        Gaps in the step numbers (each restarted the identification).
    rejections : dict of str to int
        Messages the validator rejected, by reason.
    diverged_at_step : int or None
        Where the response diverged and identification ended
        (:attr:`~flutterscope.online.tracker.RunTracker.diverged_at_step_`).
    divergence_reason : str
        That in words; '' when it did not diverge.
    predicted : tuple of PointPrediction or None
        The modes predicted at the requested dynamic pressures from every sample (None when
        none were requested; empty when the model is not identifiable).
    predicted_at_convergence : tuple of PointPrediction or None
        The same from the model the run converged on; None when it did not converge or
        none were requested.
    altitude : float or None
        The ISA altitude the flutter point was matched to [m] (None: none asked).
    matched, matched_at_convergence : MatchedFlutterPoint or None
        The flutter point of a flight at ``altitude`` from every sample and from the model
        the run converged on (:func:`~flutterscope.online.points.matched_flutter_point`);
        None when none was asked, none was found or the run did not converge.
    """

    run: RunDescription
    samples: int
    model: str
    settings: TrackerSettings
    final: PredictionRecord | None
    predictions: tuple[PredictionRecord, ...]
    converged_at_step: int | None
    n_gaps: int
    rejections: dict[str, int]
    diverged_at_step: int | None = None
    divergence_reason: str = ""
    predicted: tuple[PointPrediction, ...] | None = None
    predicted_at_convergence: tuple[PointPrediction, ...] | None = None
    altitude: float | None = None
    matched: MatchedFlutterPoint | None = None
    matched_at_convergence: MatchedFlutterPoint | None = None

    @property
    def run_id(self) -> str:
        return self.run.run_id

    @property
    def dynamic_pressure(self) -> float:
        """The run's own [Pa]."""
        return self.run.condition.dynamic_pressure

    @property
    def sweep(self) -> str:
        """What the predictions vary from the run's condition
        (:data:`~flutterscope.ident.data.SWEEPS`)."""
        return self.settings.sweep

    @property
    def at_convergence(self) -> PredictionRecord | None:
        """The prediction the service stopped the run on (at :attr:`converged_at_step`), or
        None when the run did not converge."""
        return next((p for p in self.predictions if p.step == self.converged_at_step), None)

    def to_json(self) -> dict:
        """The ``--json`` document (the module docstring; docs/commands.md, analyze);
        ``flutter_at_convergence`` is the flutter point of :attr:`at_convergence` (null when
        not converged or none there)."""
        final = self.final
        identifiable = final is not None and final.identifiable
        # the current modes also of a model that predicts nothing else (coupled)
        current = [] if final is None else [
            {"frequency": float(frequency), "damping_ratio": float(damping)}
            for frequency, damping in zip(
                final.current_frequency, final.current_damping_ratio, strict=True
            )
        ]
        document = {
            "run_id": self.run_id,
            "samples": self.samples,
            "model": self.model,
            "dynamic_pressure": self.dynamic_pressure,
            "identifiable": identifiable,
            "current": current,
            "sweep": self.sweep,
            "flutter": _flutter_document(final, self.run.condition),
            "converged_at_step": self.converged_at_step,
            "diverged_at_step": self.diverged_at_step,
            "flutter_at_convergence": _flutter_document(self.at_convergence,
                                                        self.run.condition),
            "points": self._diagram_points() if identifiable else [],
            "reason": "" if final is None else final.reason,
            "reference": self._reference(),
        }
        if self.altitude is not None:  # --atmosphere
            document["matched"] = _matched_document(self.matched)
            document["matched_at_convergence"] = _matched_document(self.matched_at_convergence)
        if self.predicted is not None:  # --dynamic-pressures
            document["predicted"] = _points_document(self.predicted)
            document["predicted_at_convergence"] = (
                None if self.predicted_at_convergence is None
                else _points_document(self.predicted_at_convergence))
        return document

    def _reference(self) -> dict:
        """What the run's RunInfo knows of its answer, in the ``--json`` layout."""
        run = self.run
        return reference_document(
            flutter_dynamic_pressure=run.reference_flutter_dynamic_pressure,
            divergence=run.reference_divergence, velocity=run.condition.velocity,
            frequency=run.reference_frequency, damping_ratio=run.reference_damping_ratio)

    def _diagram_points(self) -> list[dict]:
        """The final prediction's diagram, one entry per dynamic pressure of its grid."""
        final = self.final
        diagram = final.diagram(self.run.condition)
        return diagram_points(diagram, (final.damping_ratio_low, final.damping_ratio_high),
                              (final.frequency_low, final.frequency_high))


def reference_document(*, flutter_dynamic_pressure: float | None, divergence: bool,
                       velocity: float, frequency, damping_ratio) -> dict:
    """What a run's RunInfo knows of its answer, as ``analyze --json`` and each run of
    ``info --json`` give it (docs/commands.md)::

        {"dynamic_pressure": float or null, "kind": "flutter" or "divergence" or null,
         "velocity": float, "current": [{"frequency", "damping_ratio"}]}

    Parameters
    ----------
    flutter_dynamic_pressure : float or None
        The exact first instability along the density at ``velocity`` [Pa]; None (or 0)
        when the RunInfo gives none.
    divergence : bool
        That instability is a static divergence, not flutter.
    velocity : float
        The run's [m/s]: the instability is found along the density at it.
    frequency, damping_ratio : array_like, shape (n_modes,), or None
        The exact current modes [rad/s], [-]; None when the RunInfo gives none.
    """
    flutter = flutter_dynamic_pressure or None  # 0: none given
    current = [] if frequency is None or damping_ratio is None else [
        {"frequency": float(mode_frequency), "damping_ratio": float(mode_damping)}
        for mode_frequency, mode_damping in zip(frequency, damping_ratio, strict=True)]
    return {"dynamic_pressure": flutter,
            "kind": None if flutter is None else "divergence" if divergence else "flutter",
            "velocity": float(velocity), "current": current}


def _points_document(points: tuple[PointPrediction, ...]) -> list[dict]:
    """Predictions at requested dynamic pressures in the layout of ``points``."""
    return [
        {"dynamic_pressure": point.dynamic_pressure,
         "modes": [{"frequency": float(frequency), "damping_ratio": float(damping),
                    "damping_ratio_interval": [float(low), float(high)],
                    "frequency_interval": [float(slow), float(fast)]}
                   for frequency, damping, low, high, slow, fast in zip(
                       point.frequency, point.damping_ratio, point.damping_ratio_low,
                       point.damping_ratio_high, point.frequency_low, point.frequency_high,
                       strict=True)]}
        for point in points
    ]


def _matched_document(point: MatchedFlutterPoint | None) -> dict | None:
    """An atmosphere-matched flutter point in the ``--json`` layout, or None."""
    if point is None:
        return None
    return {"altitude": point.altitude, "density": point.density, "velocity": point.velocity,
            "dynamic_pressure": point.dynamic_pressure,
            "interval": None if point.interval is None else list(point.interval),
            "frequency": point.frequency, "mode": point.mode}


def _flutter_document(record: PredictionRecord | None, condition) -> dict | None:
    """The flutter point of a prediction in the ``--json`` layout, or None; its velocity and
    density along the prediction's sweep from the run's ``condition``."""
    if record is None or not record.identifiable or record.flutter_dynamic_pressure is None:
        return None
    velocity, density = record.flutter_condition(condition)
    return {
        "dynamic_pressure": float(record.flutter_dynamic_pressure),
        "velocity": float(velocity),
        "density": float(density),
        "frequency": float(record.flutter_frequency),
        "mode": int(record.flutter_mode),
        "interval": None if record.flutter_interval is None
        else [float(value) for value in record.flutter_interval],
    }


def analyze_messages(messages: Iterable, *, run_id: str | None = None,
                     settings: TrackerSettings | None = None,
                     on_progress: Callable[[int, int], None] | None = None,
                     sample_counts: dict[str, int] | None = None,
                     keep_predictions: bool = True,
                     dynamic_pressures=None,
                     altitude: float | None = None) -> AnalysisResult:
    """Follow one run of recorded messages (:class:`~flutterscope.files.recording.RecordedMessage`).

    Parameters
    ----------
    messages : iterable of RecordedMessage
        In recorded order. Without ``sample_counts`` they are gathered into a list and read
        twice; with it they are read once and none is kept, so an iterator that streams a
        file (:func:`~flutterscope.files.recording.analyze_recording`) needs memory that
        does not grow with the recording.
    run_id : str, optional
        Which run; may be omitted when the messages hold exactly one.
    settings : TrackerSettings, optional
        The tracker's; default ``TrackerSettings()``.
    on_progress : callable, optional
        ``on_progress(done, total)``: the run's sample messages taken so far and in all,
        after every block the tracker takes (a progress bar).
    sample_counts : dict of str to int, optional
        What :func:`recorded_sample_counts` gives of the same messages, when known
        beforehand.
    keep_predictions : bool, default True
        Every prediction in the result's ``predictions``; False: only the one the run
        converged on (if any) and the last, so that a long run's result stays small.
    dynamic_pressures : array_like, shape (n_requested,), optional
        Where to predict the modes exactly [Pa], from every sample and from the model the
        run converged on (:func:`~flutterscope.online.points.predict_points`).
    altitude : float, optional
        Also match the flutter point to a flight at this geopotential altitude of the ISA
        troposphere [m], from every sample and from the model the run converged on
        (:func:`~flutterscope.online.points.matched_flutter_point`; the rational model
        only).

    Raises
    ------
    ValueError
        No run, an unknown ``run_id``, or several runs and no ``run_id``.
    """
    from flutterscope.wire.convert import run_description

    if sample_counts is None:
        messages = list(messages)
        sample_counts = recorded_sample_counts(messages)
    runs = list(sample_counts)
    if not runs:
        raise ValueError("the recording holds no run: no RunInfo in it")
    if run_id is None:
        if len(runs) != 1:
            raise ValueError(
                f"the recording holds {len(runs)} runs {runs}: choose one with --run"
            )
        run_id = runs[0]
    elif run_id not in runs:
        raise ValueError(f"run {run_id!r} is not in the recording; it holds {runs}")
    total = sample_counts[run_id]
    done = 0
    validator = StreamValidator(identification=True)
    tracker: RunTracker | None = None
    predictions: list[PredictionRecord] = []
    pending: list = []

    def feed() -> None:
        """Validate the pending recorded samples in one block, as the service does live
        (``accept_samples``), and give the accepted ones to the tracker."""
        nonlocal done
        if not pending:
            return
        _, arrays = validator.accept_samples(run_id, pending)
        done += len(pending)
        pending.clear()
        if arrays is not None:
            block = SampleBlock(**arrays)
            try:
                records = tracker.add_block(block)
            except ValueError as error:  # e.g. a diverged response the fit overflows on
                steps, largest = block.step, float(np.max(np.abs(block.q)))
                raise ValueError(f"run {run_id!r}: the identification failed on steps "
                                 f"{steps[0]}..{steps[-1]} (largest |q| there {largest:.3g}): "
                                 f"{error}") from error
            predictions.extend(
                r for r in records if isinstance(r, PredictionRecord)
                and (keep_predictions or r.step == tracker.monitor_.converged_at_step_))
        if on_progress is not None:
            on_progress(done, total)

    for repeat, recorded in recorded_runs(messages):
        if recorded.run_id != run_id or recorded.channel not in ("info", "sample"):
            continue
        if repeat:
            logger.warning("run %r: a second RunInfo in the recording; analysing the "
                           "first stretch only", run_id)
            break
        # the recorded bytes, as the service validated them live (not the decoded message
        # encoded again)
        if recorded.channel == "sample" and tracker is not None:
            pending.append(recorded.data)
            if len(pending) >= BLOCK_SAMPLES:
                feed()
            continue
        feed()  # the samples before this message, validated in the state they came in
        accepted = validator.accept(run_key(run_id, recorded.channel), recorded.data)
        if accepted is None or accepted.channel != "info":
            continue  # a sample before the RunInfo: rejected (unknown_run)
        tracker = RunTracker(run_description(accepted.message), settings)
    if tracker is None:
        raise ValueError(f"run {run_id!r} has no valid RunInfo in the recording")
    feed()
    final = tracker.finish()
    if final is not None and (not predictions or predictions[-1] is not final):
        predictions.append(final)
    return AnalysisResult(
        run=tracker.run,
        samples=tracker.n_samples_,
        model=tracker.settings.model,
        settings=tracker.settings,
        final=final,
        predictions=tuple(predictions),
        converged_at_step=tracker.monitor_.converged_at_step_,
        n_gaps=tracker.n_gaps_,
        rejections=dict(validator.rejections),
        diverged_at_step=tracker.diverged_at_step_,
        divergence_reason=tracker.divergence_reason_,
        **_requested_points(tracker, dynamic_pressures),
        **_matched_points(tracker, altitude),
    )


def recorded_sample_counts(messages: Iterable) -> dict[str, int]:
    """The sample messages of each run with a RunInfo among recorded ``messages``
    (:class:`~flutterscope.files.recording.RecordedMessage`), the runs in order of
    appearance of their RunInfo (:func:`recorded_run_ids`)."""
    runs: dict[str, None] = {}
    samples: Counter[str] = Counter()
    for message in messages:
        if message.channel == "info":
            runs.setdefault(message.run_id)
        elif message.channel == "sample":
            samples[message.run_id] += 1
    return {run_id: samples[run_id] for run_id in runs}


def _requested_points(tracker: RunTracker, dynamic_pressures) -> dict:
    """``predicted`` and ``predicted_at_convergence`` of an AnalysisResult."""
    if dynamic_pressures is None:
        return {}
    condition = tracker.run.condition
    converged = tracker.converged_estimator_
    return {
        "predicted": () if tracker.estimator_ is None else predict_points(
            tracker.estimator_, condition, tracker.grid, dynamic_pressures,
            tracker.settings.sweep),
        "predicted_at_convergence": None if converged is None else predict_points(
            converged, condition, tracker.grid, dynamic_pressures, tracker.settings.sweep),
    }


def _matched_points(tracker: RunTracker, altitude: float | None) -> dict:
    """``altitude``, ``matched`` and ``matched_at_convergence`` of an AnalysisResult."""
    if altitude is None:
        return {}
    condition, converged = tracker.run.condition, tracker.converged_estimator_
    return {
        "altitude": float(altitude),
        "matched": None if tracker.estimator_ is None else matched_flutter_point(
            tracker.estimator_, condition, tracker.grid, altitude),
        "matched_at_convergence": None if converged is None else matched_flutter_point(
            converged, condition, tracker.grid, altitude),
    }


def recorded_runs(messages: Iterable) -> Iterator[tuple[int, object]]:
    """``(repeat, message)`` for each of recorded ``messages``
    (:class:`~flutterscope.files.recording.RecordedMessage`), in order: ``repeat`` is 0 for
    the first run of the message's id, 1 for the run a RunInfo that starts a new one
    (:func:`~flutterscope.wire.codec.starts_run`: a different one) began after it, and so
    on; a message before its id's first RunInfo is of run 0. What ``info`` summarizes,
    ``replay`` publishes (run 0) and ``analyze`` analyses (run 0)."""
    current: dict[str, object] = {}  # run id -> the RunInfo of its latest run
    repeats: dict[str, int] = {}
    for recorded in messages:
        repeat = repeats.setdefault(recorded.run_id, 0)
        if recorded.channel == "info":
            known = current.get(recorded.run_id)
            if known is not None and starts_run(known, recorded.message):
                repeat = repeats[recorded.run_id] = repeat + 1
            current[recorded.run_id] = recorded.message
        yield repeat, recorded


def recorded_run_ids(messages: Iterable) -> list[str]:
    """Run ids with a RunInfo among recorded ``messages``
    (:class:`~flutterscope.files.recording.RecordedMessage`), in order of appearance."""
    return list(dict.fromkeys(m.run_id for m in messages if m.channel == "info"))
