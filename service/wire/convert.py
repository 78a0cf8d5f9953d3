"""Every conversion between the wire's messages and the core's types, in one place.

The zenoh service, the offline analysis and the recorder all turn a ``RunInfo`` into the
tracker's :class:`~flutterscope.online.records.RunDescription`, a block of ``Sample``
messages into arrays, and the tracker's records into ``Estimate`` and ``Prediction``
messages with these functions, so live and offline read the same numbers; the tracker's
:class:`~flutterscope.online.settings.TrackerSettings` travel as the ``TrackerSettings``
message (``watch --record``, read back by ``analyze`` and ``info``).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
from flutterscope.online.records import (
    EstimateRecord,
    PredictionRecord,
    RunDescription,
    SampleBlock,
)
from flutterscope.online.settings import TrackerSettings, recorded_fields
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import run_condition, stack_samples


def is_reference_divergence(info: pb.RunInfo) -> bool:
    """Whether the RunInfo's reference first instability is a static divergence: a reference
    point with frequency 0 (schemas/flutterscope.proto)."""
    return (info.HasField("reference_flutter_dynamic_pressure")
            and info.HasField("reference_flutter_frequency")
            and info.reference_flutter_frequency == 0)


def per_mode(info: pb.RunInfo, field: str) -> tuple[float, ...] | None:
    """A RunInfo's per-mode ``field`` (``reference_frequency``, ``reference_damping_ratio``):
    its values when it holds one for every mode, None when it does not (absent)."""
    values = getattr(info, field)
    return tuple(values) if len(values) == len(info.modes) else None


def run_description(info: pb.RunInfo) -> RunDescription:
    """A tracker's :class:`RunDescription` from a validated RunInfo; ``ValueError`` for one
    without a flight condition (:data:`~flutterscope.wire.codec.CONDITION_FIELDS` all 0)."""
    frequency, damping = (per_mode(info, field)
                          for field in ("reference_frequency", "reference_damping_ratio"))
    return RunDescription(
        run_id=info.run_id,
        modes=tuple(info.modes),
        condition=run_condition(info),
        reference_frequency=None if frequency is None else np.array(frequency, dtype=float),
        reference_damping_ratio=None if damping is None else np.array(damping, dtype=float),
        reference_flutter_dynamic_pressure=info.reference_flutter_dynamic_pressure
        if info.HasField("reference_flutter_dynamic_pressure")
        else None,
        reference_divergence=is_reference_divergence(info),
        forced_motion=info.forced_motion,
    )


def sample_block(messages: list[pb.Sample], n_modes: int) -> SampleBlock:
    """Validated Samples as the arrays of :meth:`RunTracker.add_block`, ``qddot`` and
    ``excitation`` when every sample carries them
    (:func:`~flutterscope.wire.codec.stack_samples`)."""
    return SampleBlock(**stack_samples(messages, n_modes))


def estimate_message(record: EstimateRecord) -> pb.Estimate:
    """The Estimate message of a tracker's EstimateRecord."""
    message = pb.Estimate(
        step=record.step, time=record.time, residual_rms=record.residual_rms,
        identifiable=record.identifiable, model_name=record.model_name,
    )
    message.frequency.extend(record.frequency.tolist())
    message.damping_ratio.extend(record.damping_ratio.tolist())
    return message


def prediction_message(record: PredictionRecord, n_modes: int) -> pb.Prediction:
    """The Prediction message of a tracker's PredictionRecord (grids flattened row-major)."""
    message = pb.Prediction(
        step=record.step, time=record.time, model_name=record.model_name, n_modes=n_modes,
        identifiable=record.identifiable, converged=record.converged, reason=record.reason,
        sweep=record.sweep, flutter_point_only=record.flutter_point_only,
    )
    message.dynamic_pressure.extend(record.dynamic_pressure.tolist())
    message.damping_ratio.extend(record.damping_ratio.ravel().tolist())
    message.frequency.extend(record.frequency.ravel().tolist())
    message.damping_ratio_low.extend(record.damping_ratio_low.ravel().tolist())
    message.damping_ratio_high.extend(record.damping_ratio_high.ravel().tolist())
    message.frequency_low.extend(record.frequency_low.ravel().tolist())
    message.frequency_high.extend(record.frequency_high.ravel().tolist())
    message.current_frequency.extend(record.current_frequency.tolist())
    message.current_damping_ratio.extend(record.current_damping_ratio.tolist())
    if record.flutter_dynamic_pressure is not None:
        message.flutter_dynamic_pressure = record.flutter_dynamic_pressure
        message.flutter_frequency = record.flutter_frequency
    if record.flutter_interval is not None:
        message.flutter_dynamic_pressure_low, message.flutter_dynamic_pressure_high = (
            record.flutter_interval
        )
    return message


def settings_message(settings: TrackerSettings) -> pb.TrackerSettings:
    """The ``TrackerSettings`` message of ``settings`` (each recorded field under its name;
    ``fixed_lags`` None as no roots); ValueError for a grid other than the default, which
    the message does not hold (``analyze`` would predict on another grid)."""
    unrecorded = [item.name for item in fields(settings) if item.name not in recorded_fields()
                  and getattr(settings, item.name) != item.default]
    if unrecorded:
        raise ValueError(f"the TrackerSettings message does not record {unrecorded}: only "
                         "their defaults can be recorded")
    values = {name: getattr(settings, name) for name in recorded_fields()}
    return pb.TrackerSettings(**{**values, "fixed_lags": settings.fixed_lags or ()})


def tracker_settings(message: pb.TrackerSettings) -> TrackerSettings:
    """The settings a ``TrackerSettings`` message records (inverse of
    :func:`settings_message`); one written before ``window_fraction`` and ``predict_growth``
    existed reads them as 0, what the service then did, one before ``sweep`` as the
    density sweep and one before ``grid_max_ratio`` as 4, their only values then.
    ValueError when a value is out of range."""
    values = {name: getattr(message, name) for name in recorded_fields()}
    return TrackerSettings(**{**values, "fixed_lags": tuple(message.fixed_lags) or None,
                              "sweep": message.sweep or TrackerSettings.sweep,
                              "grid_max_ratio": message.grid_max_ratio
                              or TrackerSettings.grid_max_ratio})
