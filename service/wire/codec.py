"""Encode run messages and validate incoming ones, with counted and logged rejections.

Everything that arrives over the wire passes :class:`StreamValidator` before anyone uses or
records it. A bad message is dropped with one of the :data:`REJECTION_REASONS`, counted,
and logged (the first few of each reason, then every 1000th); the stream goes on.

Rules, per run (docs/method.md §1 conventions, ``schemas/flutterscope.proto``):

- ``info`` first: a run's other messages are rejected (``unknown_run``) until its RunInfo
  was accepted. Its ``dt`` is > 0 and its flight condition is either absent (all of
  :data:`CONDITION_FIELDS` 0) or one :class:`~flutterscope.ident.data.RunCondition`
  accepts (each > 0, ``dynamic_pressure = density * velocity**2 / 2``). A RunInfo
  identical to the known one is a ``duplicate_info`` (late-join query answers,
  re-publication); a different one for the same run id starts a new run.
- ``sample``: ``q`` has ``n_modes`` values; ``qdot``, ``qddot``, ``force``, ``excitation``
  have ``n_modes`` or none (``qdot`` and ``force`` ``n_modes`` for a validator that feeds
  an identification: it cannot use a sample without them); all finite; ``step`` strictly
  increasing and below 2**63 (what an int64 array holds).
- ``estimate``: per-mode vectors of ``n_modes`` values or none; ``step`` never decreasing.
- ``prediction``: ``damping_ratio`` and ``frequency`` of ``n_points x n_modes``; ``step``
  never decreasing.
- ``control``: a known ``action``.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import operator
from collections import Counter
from dataclasses import dataclass

import numpy as np
from flutterscope.ident.data import CONDITION_FIELDS, RunCondition
from flutterscope.validation import InputRejected, validate_number
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.keys import MESSAGE_TYPES, RUN_PREFIX, parse_run_key, validate_run_id
from google.protobuf.message import DecodeError, Message

logger = logging.getLogger(__name__)

REJECTION_REASONS = (
    "unknown_key",  # not flutterscope/run/<run_id>/<channel>
    "malformed",  # payload is not the channel's protobuf message
    "invalid_info",  # RunInfo inconsistent (sizes, dt, run_id, flight condition)
    "duplicate_info",  # RunInfo identical to the known one
    "unknown_run",  # message for a run whose RunInfo was not seen
    "wrong_length",  # vector length does not match n_modes
    "not_finite",  # NaN or infinity
    "step_not_increasing",  # step repeats or goes backwards
    "step_too_large",  # step of 2**63 or more: beyond the int64 the arrays hold
    "invalid_control",  # unknown Control action
)
# Log the first few rejections of each reason in full, then only every n-th, so that a
# misbehaving source cannot flood the log.
_LOG_FIRST = 5
_LOG_EVERY = 1000


class RejectedMessage(InputRejected):
    """A message that fails validation; ``reason`` is one of :data:`REJECTION_REASONS`."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class Accepted:
    """A validated message and where it came from."""

    run_id: str
    channel: str
    message: Message


def encode(message: Message) -> bytes:
    """Protobuf wire bytes of any run message."""
    return message.SerializeToString()


def decode(channel: str, payload: bytes) -> Message:
    """Parse ``payload`` as the message type of ``channel``; ``RejectedMessage`` if it is not."""
    if channel not in MESSAGE_TYPES:
        raise RejectedMessage(
            "unknown_key", f"channel {channel!r} is not one of {set(MESSAGE_TYPES)}"
        )
    message = MESSAGE_TYPES[channel]()
    try:
        message.ParseFromString(bytes(payload))
    except DecodeError as error:
        raise RejectedMessage(
            "malformed", f"{len(payload)} bytes are not a {message.DESCRIPTOR.name}: {error}"
        ) from None
    return message


def matrix(info: pb.RunInfo, field: str) -> np.ndarray:
    """A row-major matrix field of RunInfo (``mass``, ``damping``, ``stiffness``) as
    ``ndarray, shape (n_modes, n_modes)``."""
    n_modes = len(info.modes)
    return np.asarray(getattr(info, field), dtype=float).reshape(n_modes, n_modes)


#: The Sample's fields in field-number order, the order protobuf writes them in, from the
#: generated descriptor (``schemas/flutterscope.proto``): ``step``, ``time``, then its
#: vectors (packed). The names of the arrays of a block of Samples too
#: (:func:`stack_samples`, the fields of :class:`~flutterscope.online.records.SampleBlock`).
SAMPLE_FIELDS = tuple(field.name for field in pb.Sample.DESCRIPTOR.fields)
_VECTOR_FIELDS = tuple(field.name for field in pb.Sample.DESCRIPTOR.fields if field.is_packed)
#: The vectors an identification cannot do without (the others it takes when every sample
#: of a block carries them: :func:`stack_samples`).
_IDENTIFICATION_VECTORS = ("q", "qdot", "force")


def make_sample(
    step: int,
    time: float,
    q: np.ndarray,
    qdot: np.ndarray | None = None,
    qddot: np.ndarray | None = None,
    force: np.ndarray | None = None,
    excitation: np.ndarray | None = None,
) -> pb.Sample:
    """A Sample from arrays of shape (n_modes,) (``None`` leaves a channel empty)."""
    sample = pb.Sample(step=int(step), time=float(time))
    for field, values in zip(_VECTOR_FIELDS, (q, qdot, qddot, force, excitation), strict=True):
        if values is not None:
            getattr(sample, field).extend(np.asarray(values, dtype=float).tolist())
    return sample


def _wire_tag(field_name: str) -> int:
    """The one-byte wire-format tag of a Sample field, from the generated descriptor
    (``schemas/flutterscope.proto``): field number << 3 | wire type."""
    field = pb.Sample.DESCRIPTOR.fields_by_name[field_name]
    if field.is_packed:
        wire_type = 2  # length-delimited
    else:
        wire_type = {field.TYPE_UINT64: 0, field.TYPE_DOUBLE: 1}[field.type]  # varint, fixed64
    tag = field.number << 3 | wire_type
    assert tag < 0x80, f"Sample.{field_name}: expected a one-byte tag; found {tag}"
    return tag


_STEP_TAG, _TIME_TAG = _wire_tag("step"), _wire_tag("time")
_VECTOR_TAGS = {name: _wire_tag(name) for name in _VECTOR_FIELDS}


@dataclass(frozen=True)
class _SampleLayout:
    """Where everything is in a Sample as protobuf writes it when its step and time are not
    zero (proto3 leaves zero scalars out): the step's tag and varint, the time's tag and its
    8 bytes, then the vectors present, in field-number order, each its tag, one length
    varint and its values. :func:`encode_samples` writes by it, :func:`_canonical_arrays`
    reads by it.

    Attributes
    ----------
    length : int
        Bytes of the Sample.
    vectors : tuple of str
        The vectors present (:data:`_VECTOR_FIELDS`), in that order.
    headers : tuple of (int, ndarray of uint8)
        Offset and bytes of each tag with the length varint after it: every byte but the
        step's and the values'.
    step : slice
        The step varint's bytes, least significant group first.
    time : slice
        The time's 8 bytes.
    values : tuple of slice
        The ``8 * n_modes`` bytes of each vector present, in the order of ``vectors``.
    checked, mask, expected : ndarray, shape (n_checked,)
        Byte offsets that hold no value (``headers`` and the step varint's continuation
        bits) and what ``byte & mask`` must be there: the test that bytes are in this
        layout.
    double_bytes : ndarray, shape (8 * (1 + len(vectors) * n_modes),)
        Offsets of the time's bytes, then those of each vector present in turn.
    """

    length: int
    vectors: tuple[str, ...]
    headers: tuple[tuple[int, np.ndarray], ...]
    step: slice
    time: slice
    values: tuple[slice, ...]
    checked: np.ndarray
    mask: np.ndarray
    expected: np.ndarray
    double_bytes: np.ndarray


@functools.lru_cache(maxsize=256)
def _sample_layout(step_width: int, vectors: tuple[str, ...], n_modes: int) -> _SampleLayout:
    """The layout of a Sample whose step varint takes ``step_width`` bytes, with
    ``vectors`` (field-number order) of ``n_modes`` values each."""
    step, time = slice(1, 1 + step_width), slice(2 + step_width, 10 + step_width)
    headers = [(0, bytes([_STEP_TAG])), (step.stop, bytes([_TIME_TAG]))]
    values = []
    position = time.stop
    for name in vectors:
        headers.append((position, bytes([_VECTOR_TAGS[name]]) + _varint(8 * n_modes)))
        position += len(headers[-1][1])
        values.append(slice(position, position + 8 * n_modes))
        position = values[-1].stop
    # (offset, mask, expected byte & mask): the headers' bytes, and the step varint's
    # continuation bits (set on every byte but the last)
    checked = [(offset + i, 0xFF, byte) for offset, header in headers
               for i, byte in enumerate(header)]
    checked += [(step.start + i, 0x80, 0x80 if i < step_width - 1 else 0)
                for i in range(step_width)]
    offsets, masks, expected = (np.array(column) for column in zip(*checked, strict=True))
    return _SampleLayout(
        length=position, vectors=vectors,
        headers=tuple((offset, np.frombuffer(header, dtype=np.uint8))
                      for offset, header in headers),
        step=step, time=time, values=tuple(values), checked=offsets,
        mask=masks.astype(np.uint8), expected=expected.astype(np.uint8),
        double_bytes=np.concatenate([np.arange(part.start, part.stop)
                                     for part in (time, *values)]))


def encode_samples(
    first_step: int, time: np.ndarray, vectors: tuple[np.ndarray, ...]
) -> list[bytes]:
    """Protobuf encodings of consecutive Samples, built for a whole block at once.

    Byte for byte what ``Sample(...).SerializeToString()`` gives (a test pins this), at a
    fraction of the cost: every Sample of a run has the same layout apart from the varint
    of its step (:func:`_sample_layout`), so the block is one ``uint8`` array per
    step-varint width.

    Parameters
    ----------
    first_step : int
        Step of the first row; the rows have steps ``first_step, first_step + 1, ...``.
    time : ndarray, shape (n_rows,)
        [s].
    vectors : tuple of 5 ndarrays, shape (n_rows, n_modes) or (n_rows, 0)
        ``q, qdot, qddot, force, excitation`` (width 0: the field is left empty).
    """
    n_rows = len(time)
    steps = np.arange(first_step, first_step + n_rows, dtype=np.uint64)
    present = {name: np.ascontiguousarray(values, dtype="<f8").reshape(n_rows, -1)
               for name, values in zip(_VECTOR_FIELDS, vectors, strict=True)}
    present = {name: values for name, values in present.items() if values.shape[1]}
    widths = {values.shape[1] for values in present.values()}
    if len(widths) > 1:
        raise ValueError(f"encode_samples: expected vectors of one width or 0; found {widths}")
    n_modes = widths.pop() if widths else 0
    time_bytes = np.ascontiguousarray(time, dtype="<f8").reshape(n_rows, 1).view(np.uint8)
    encoded: list[bytes] = []
    start = 0
    while start < n_rows:
        width = _varint_width(int(steps[start]))
        # rows whose step varint has this width: up to the next power of 128
        stop = start + min(n_rows - start, int(128**width) - int(steps[start]))
        if steps[start] == 0 or time[start] == 0.0:
            # proto3 leaves zero scalars out: let protobuf encode this one row
            row = [values[start] for values in vectors]
            encoded.append(make_sample(int(steps[start]), time[start], *row).SerializeToString())
            start += 1
            continue
        rows = slice(start, stop)
        layout = _sample_layout(width, tuple(present), n_modes)
        block = np.empty((stop - start, layout.length), dtype=np.uint8)
        for offset, header in layout.headers:
            block[:, offset:offset + header.size] = header
        remaining = steps[rows].copy()
        for column in range(layout.step.start, layout.step.stop):
            block[:, column] = (remaining & np.uint64(0x7F)) | (
                np.uint64(0x80) if column < layout.step.stop - 1 else np.uint64(0))
            remaining >>= np.uint64(7)
        block[:, layout.time] = time_bytes[rows]
        for part, values in zip(layout.values, present.values(), strict=True):
            block[:, part] = values[rows].view(np.uint8)
        flat = block.tobytes()
        encoded.extend(flat[i : i + layout.length] for i in range(0, len(flat), layout.length))
        start = stop
    return encoded


def _varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _varint_width(value: int) -> int:
    return max(1, (value.bit_length() + 6) // 7)


def validate_info(info: pb.RunInfo) -> pb.RunInfo:
    """Check a RunInfo's sizes and values; return it or raise ``RejectedMessage``."""
    try:
        validate_run_id(info.run_id, "RunInfo.run_id")
    except ValueError as error:
        raise RejectedMessage("invalid_info", str(error)) from None
    n_modes = len(info.modes)
    if n_modes == 0:
        raise RejectedMessage(
            "invalid_info", "RunInfo.modes: expected at least one mode; found none"
        )
    try:
        validate_number(info.dt, "RunInfo.dt", "[s]")
    except ValueError as error:
        raise RejectedMessage("invalid_info", str(error)) from None
    for field in ("mass", "damping", "stiffness"):
        _check_vector(info, field, (n_modes * n_modes,), "RunInfo", reason="invalid_info")
    for field in ("reference_frequency", "reference_damping_ratio"):
        _check_vector(info, field, (n_modes, 0), "RunInfo", reason="invalid_info")
    for field in CONDITION_FIELDS:
        if not math.isfinite(getattr(info, field)):
            raise RejectedMessage("not_finite", f"RunInfo.{field} is {getattr(info, field)}")
    if any(getattr(info, field) for field in CONDITION_FIELDS):
        # what the service will build of it: a condition it refuses stops here, not there
        try:
            run_condition(info)
        except ValueError as error:
            raise RejectedMessage("invalid_info", f"RunInfo: {error}") from None
    return info


def _shown(values, most: int = 8) -> str:
    """The first ``most`` of a repeated field's ``values`` as a list, for a rejection's
    "found" (a Prediction's grid has hundreds)."""
    shown = ", ".join(f"{value:g}" for value in list(values)[:most])
    return f"[{shown}]" if len(values) <= most else f"[{shown}, ...] ({len(values)} values)"


def starts_run(known: pb.RunInfo, info: pb.RunInfo) -> bool:
    """Whether ``info`` starts another run of the id whose current run ``known`` describes:
    unless it is identical to ``known`` (a late joiner's query answered, a re-publication),
    a RunInfo is a new run (a run started again with the same id: a tail map's
    ``run_id``). The rule :class:`StreamValidator` and the summary, replay and analysis of
    a recording (:func:`~flutterscope.online.analysis.recorded_runs`) share; the validator
    also takes an identical RunInfo as a new run once the id's run has left (liveliness),
    which a recording does not show."""
    return info != known


def run_condition(info: pb.RunInfo) -> RunCondition:
    """The :class:`~flutterscope.ident.data.RunCondition` of a RunInfo with a flight
    condition; ``ValueError`` (naming the field) for one it refuses."""
    return RunCondition(
        dynamic_pressure=info.dynamic_pressure,
        velocity=info.velocity,
        density=info.density,
        reference_length=info.reference_length,
        mass=matrix(info, "mass"),
        damping=matrix(info, "damping"),
        stiffness=matrix(info, "stiffness"),
        dt=info.dt,
    )


#: Largest step a Sample may have: the arrays of steps are int64.
MAX_STEP = 2**63 - 1


@dataclass(frozen=True)
class SampleRules:
    """What makes a Sample of a run valid (module docstring): the numbers of values each
    vector may have, every value finite, ``step`` at most :data:`MAX_STEP`.

    The one rule table of both paths: :meth:`check` applies it to one message and says why
    not (:meth:`StreamValidator.accept`); :meth:`StreamValidator.accept_samples` applies it
    to a block as a whole, which passes exactly when each of its messages would. Each rule
    of :meth:`check` has its block form in :meth:`check_block` (a block protobuf parsed);
    a block read from its bytes takes only the layouts the table allows
    (:func:`_canonical_layouts`), with every double finite and steps below
    :data:`MAX_STEP`. Built by :func:`sample_rules`.

    Attributes
    ----------
    n_modes : int
        Modes of the run: the values of a vector that has any.
    lengths : tuple of (str, tuple of int)
        Each vector of :data:`_VECTOR_FIELDS`, in that order, and the numbers of values it
        may have (``n_modes``, or ``n_modes`` or 0).
    """

    n_modes: int
    lengths: tuple[tuple[str, tuple[int, ...]], ...]

    def check(self, sample: pb.Sample) -> None:
        """Raise ``RejectedMessage`` (its first broken rule: a vector's length or values, in
        field order, then the step, then the time) unless ``sample`` is valid."""
        for field, allowed in self.lengths:
            _check_vector(sample, field, allowed, "Sample")
        if sample.step > MAX_STEP:
            raise RejectedMessage("step_too_large",
                                  f"Sample.step: expected at most 2**63 - 1; found {sample.step}")
        if not math.isfinite(sample.time):
            raise RejectedMessage("not_finite", f"Sample.time is {sample.time}")

    def check_block(self, messages: list[pb.Sample]) -> dict[str, np.ndarray | None] | None:
        """:func:`stack_samples` of ``messages`` (at least one) when each passes
        :meth:`check`; None otherwise (:meth:`check` of each then says which and why).

        The rules of :meth:`check` over the block as a whole: the largest step at most
        :data:`MAX_STEP`; each vector's set of lengths among those it allows; every value
        finite, checked on the stacked time and vectors at once, and for a vector that only
        some of the messages carry (``stack_samples`` leaves it out of the block) where its
        values are, in the messages.
        """
        # before the stacking: its steps are int64
        if max(map(operator.attrgetter("step"), messages)) > MAX_STEP:
            return None
        vectors = _vectors(messages)
        carried = []
        for field, allowed in self.lengths:
            lengths = set(map(len, vectors[field]))
            if not lengths.issubset(allowed):
                return None
            if lengths == {self.n_modes}:
                carried.append(field)
            elif len(lengths) > 1 and not all(
                    map(math.isfinite, itertools.chain.from_iterable(vectors[field]))):
                return None
        arrays, doubles = _stacked(messages, self.n_modes, vectors, carried)
        return arrays if np.isfinite(doubles).all() else None



@functools.lru_cache(maxsize=64)
def sample_rules(n_modes: int, identification: bool = False) -> SampleRules:
    """The :class:`SampleRules` of a run of ``n_modes`` modes: ``q`` of ``n_modes`` values,
    and ``qdot`` and ``force`` too for an ``identification`` (which cannot use a sample
    without them; elsewhere, a recording say, they may be empty like the others)."""
    required = _IDENTIFICATION_VECTORS if identification else ("q",)
    return SampleRules(n_modes, tuple(
        (field, (n_modes,) if field in required else (n_modes, 0)) for field in _VECTOR_FIELDS))


def validate_sample(sample: pb.Sample, n_modes: int, *,
                    identification: bool = False) -> pb.Sample:
    """Check a Sample's vector lengths (``n_modes``) and values (:func:`sample_rules`);
    raise ``RejectedMessage``."""
    sample_rules(n_modes, identification=identification).check(sample)
    return sample


def validate_estimate(estimate: pb.Estimate, n_modes: int) -> pb.Estimate:
    """Check an Estimate's per-mode vectors; raise ``RejectedMessage``."""
    for field in ("frequency", "damping_ratio"):
        _check_vector(estimate, field, (n_modes, 0), "Estimate")
    if not math.isfinite(estimate.residual_rms):
        raise RejectedMessage("not_finite", f"Estimate.residual_rms is {estimate.residual_rms}")
    return estimate


def validate_prediction(prediction: pb.Prediction) -> pb.Prediction:
    """Check that the grids (and the damping and frequency bands, when present) are
    ``n_points x n_modes`` and finite; raise ``RejectedMessage``."""
    n_points, n_modes = len(prediction.dynamic_pressure), prediction.n_modes
    _check_vector(prediction, "dynamic_pressure", (n_points,), "Prediction")
    for field in ("damping_ratio", "frequency"):
        _check_vector(prediction, field, (n_points * n_modes,), "Prediction")
    for band in ("damping_ratio", "frequency"):  # absent before they existed
        low, high = f"{band}_low", f"{band}_high"
        for field in (low, high):
            _check_vector(prediction, field, (n_points * n_modes, 0), "Prediction")
        if len(getattr(prediction, low)) != len(getattr(prediction, high)):
            raise RejectedMessage("wrong_length", f"Prediction.{low} and _high: one "
                                  "without the other")
    for field in ("current_frequency", "current_damping_ratio"):
        _check_vector(prediction, field, (n_modes, 0), "Prediction")
    for field in (
        "flutter_dynamic_pressure",
        "flutter_dynamic_pressure_low",
        "flutter_dynamic_pressure_high",
        "flutter_frequency",
    ):
        if prediction.HasField(field) and not math.isfinite(getattr(prediction, field)):
            raise RejectedMessage(
                "not_finite", f"Prediction.{field} is {getattr(prediction, field)}"
            )
    return prediction


def validate_control(control: pb.Control) -> pb.Control:
    """Check that a Control carries STOP or CONTINUE; raise ``RejectedMessage``."""
    if control.action not in (pb.Control.STOP, pb.Control.CONTINUE):
        raise RejectedMessage(
            "invalid_control",
            f"Control.action: expected STOP or CONTINUE; found {control.action}",
        )
    return control


class StreamValidator:
    """Validate the messages of many runs as they arrive, remembering each run's state.

    Attributes
    ----------
    runs : dict of str to RunInfo
        Accepted RunInfo per run id.
    rejections : collections.Counter
        Number of rejected messages per reason (:data:`REJECTION_REASONS`).
    n_accepted : int
        Number of accepted messages.

    Parameters
    ----------
    identification : bool
        The samples feed an identification (the service, ``analyze``): a Sample without
        ``qdot`` or ``force`` is rejected (``wrong_length``) instead of accepted, as a
        recorder accepts it.
    """

    def __init__(self, *, identification: bool = False) -> None:
        self.identification = identification
        self.runs: dict[str, pb.RunInfo] = {}
        self.rejections: Counter[str] = Counter()
        self.n_accepted = 0
        self._last_step: dict[tuple[str, str], int] = {}
        self._left: set[str] = set()

    def accept(self, key: str, payload: bytes) -> Accepted | None:
        """Validate one message; return it, or ``None`` after counting and logging why not."""
        try:
            accepted = self._validate(str(key), payload)
        except RejectedMessage as rejection:
            self._reject(str(key), rejection)
            return None
        self.n_accepted += 1
        return accepted

    def accept_samples(
        self, run_id: str, payloads: list[bytes]
    ) -> tuple[list[bytes], dict[str, np.ndarray | None] | None]:
        """:meth:`accept` of each payload as a Sample of ``run_id``, in order; return the
        accepted payloads and their values stacked (:func:`stack_samples`; None when none
        was accepted).

        In bulk when every one passes (:func:`_valid_block`): the payloads in the layout
        protobuf writes a run's Samples in read as one byte array, any others parsed by
        protobuf, then one finiteness check over the stacked values and one comparison of
        their steps. Else one by one with :meth:`accept`, so that each rejection is counted
        and logged as it would be alone. The rules and the result are :meth:`accept`'s
        either way.
        """
        info = self.runs.get(run_id)
        arrays = None if info is None or not payloads else _valid_block(
            payloads, len(info.modes), self._last_step.get((run_id, "sample")))
        if arrays is not None:
            self._last_step[(run_id, "sample")] = int(arrays["step"][-1])
            self.n_accepted += len(payloads)
            return payloads, arrays
        key = f"{RUN_PREFIX}/{run_id}/sample"
        accepted = [(payload, checked.message) for payload in payloads
                    if (checked := self.accept(key, payload)) is not None]
        if not accepted:
            return [], None
        return ([payload for payload, _ in accepted],
                stack_samples([message for _, message in accepted], len(info.modes)))

    def forget(self, run_id: str) -> None:
        """The run left (its liveliness token went away): its id may start afresh.

        Its state is kept until a RunInfo for the id arrives, which then starts a new run
        even when identical: the token's removal is a declaration and can overtake the run's
        last samples on the way, which must still be accepted.
        """
        if run_id in self.runs:
            self._left.add(run_id)

    def _validate(self, key: str, payload: bytes) -> Accepted:
        try:
            run_id, channel = parse_run_key(key)
        except ValueError as error:
            raise RejectedMessage("unknown_key", str(error)) from None
        message = decode(channel, payload)
        if channel == "info":
            self._accept_info(run_id, validate_info(message))
            return Accepted(run_id, channel, message)
        info = self.runs.get(run_id)
        if info is None:
            raise RejectedMessage("unknown_run", f"{channel} for run {run_id!r} before its RunInfo")
        n_modes = len(info.modes)
        if channel == "sample":
            self._check_step(
                run_id, channel,
                validate_sample(message, n_modes, identification=self.identification).step,
                strict=True)
        elif channel == "estimate":
            self._check_step(
                run_id, channel, validate_estimate(message, n_modes).step, strict=False
            )
        elif channel == "prediction":
            self._check_step(run_id, channel, validate_prediction(message).step, strict=False)
        elif channel == "control":
            validate_control(message)
        else:
            raise RejectedMessage("unknown_key", f"channel {channel!r} has no validation rule")
        return Accepted(run_id, channel, message)

    def _accept_info(self, run_id: str, info: pb.RunInfo) -> None:
        if info.run_id != run_id:
            raise RejectedMessage(
                "invalid_info", f"RunInfo.run_id {info.run_id!r} on the key of run {run_id!r}"
            )
        known = self.runs.get(run_id)
        if known is not None and run_id not in self._left:
            if not starts_run(known, info):
                raise RejectedMessage("duplicate_info", f"RunInfo of run {run_id!r} seen before")
            logger.warning("run %r: a different RunInfo starts the run afresh", run_id)
        self._left.discard(run_id)
        for channel in MESSAGE_TYPES:
            self._last_step.pop((run_id, channel), None)
        self.runs[run_id] = info

    def _check_step(self, run_id: str, channel: str, step: int, *, strict: bool) -> None:
        previous = self._last_step.get((run_id, channel))
        if previous is not None and (step <= previous if strict else step < previous):
            raise RejectedMessage(
                "step_not_increasing",
                f"{channel} of run {run_id!r}: step {step} after step {previous}",
            )
        self._last_step[(run_id, channel)] = step

    def _reject(self, key: str, rejection: RejectedMessage) -> None:
        self.rejections[rejection.reason] += 1
        count = self.rejections[rejection.reason]
        # a repeated RunInfo is routine (the info queryable answers late joiners): not a warning
        level = logging.INFO if rejection.reason == "duplicate_info" else logging.WARNING
        if count <= _LOG_FIRST or count % _LOG_EVERY == 0:
            logger.log(
                level,
                "rejected %s on %s (%d so far): %s",
                rejection.reason,
                key,
                count,
                rejection.detail,
            )


def _decoded_samples(payloads: list[bytes]) -> list[pb.Sample] | None:
    """Every payload parsed as a Sample; None when one is not (the per-message path says
    which)."""
    try:
        return [pb.Sample.FromString(payload) for payload in payloads]
    except DecodeError:
        return None


def stack_samples(messages: list[pb.Sample], n_modes: int) -> dict[str, np.ndarray | None]:
    """The values of validated Samples as arrays: ``step`` (int), ``time`` of shape (n,),
    ``q, qdot, force`` of shape (n, n_modes), ``qddot`` and ``excitation`` too when every
    sample carries them, else None (the fields of
    :class:`~flutterscope.online.records.SampleBlock`; ``time`` and the vectors are
    contiguous views of one array)."""
    vectors = _vectors(messages)
    carried = [field for field in _VECTOR_FIELDS
               if all(len(values) == n_modes for values in vectors[field])]
    return _stacked(messages, n_modes, vectors, carried)[0]


def _vectors(messages: list[pb.Sample]) -> dict[str, list]:
    """Each vector field (:data:`_VECTOR_FIELDS`) of every message, in order: the repeated
    fields themselves, not copies."""
    return {field: list(map(operator.attrgetter(field), messages)) for field in _VECTOR_FIELDS}


def _stacked(messages: list[pb.Sample], n_modes: int, vectors: dict[str, list],
             carried: list[str]) -> tuple[dict[str, np.ndarray | None], np.ndarray]:
    """:func:`stack_samples` of Samples (their vectors: :func:`_vectors`) of which every
    one carries ``n_modes`` values of each ``carried`` vector (in :data:`_VECTOR_FIELDS`
    order; the others are None), and the one float array that its ``time`` and vectors are
    views of (times, then each vector stacked in turn): read in one pass and checked in
    one."""
    count = len(messages)
    doubles = np.fromiter(
        itertools.chain(map(operator.attrgetter("time"), messages),
                        *(itertools.chain.from_iterable(vectors[field]) for field in carried)),
        dtype=float, count=count * (1 + len(carried) * n_modes))
    arrays: dict[str, np.ndarray | None] = dict.fromkeys(SAMPLE_FIELDS)
    arrays["step"] = np.fromiter(map(operator.attrgetter("step"), messages), dtype=np.int64,
                                 count=count)
    arrays["time"] = doubles[:count]
    for index, field in enumerate(carried):  # each a contiguous part of doubles
        start = count * (1 + index * n_modes)
        arrays[field] = doubles[start:start + count * n_modes].reshape(count, n_modes)
    return arrays, doubles


def _valid_block(payloads: list[bytes], n_modes: int,
                 previous_step: int | None) -> dict[str, np.ndarray | None] | None:
    """:func:`stack_samples` of ``payloads`` parsed as Samples when every one passes the
    rules of a block (:func:`_block_rules`: :func:`validate_sample`'s with ``q', f``
    present) and the steps increase strictly from ``previous_step``; None otherwise (the
    per-message path then says which and why).

    The payloads go in stretches of equal length (a run's Samples differ in length only by
    the varint of their step): a stretch of at least :data:`_MIN_FROM_BYTES` payloads all in
    one canonical layout is read from its bytes (:func:`_canonical_arrays`, a fraction of a
    us a sample), any other through protobuf (:func:`_protobuf_arrays`, the reference).
    """
    lengths = [len(payload) for payload in payloads]
    bounds = [0, *(i for i in range(1, len(lengths)) if lengths[i] != lengths[i - 1]),
              len(lengths)]
    parts = []
    for start, stop in itertools.pairwise(bounds):
        stretch = payloads[start:stop]
        part = _canonical_arrays(stretch, n_modes) if len(stretch) >= _MIN_FROM_BYTES else None
        if part is None:
            part = _protobuf_arrays(stretch, n_modes)
        if part is None:
            return None
        parts.append(part)
    # a vector in some stretches only is absent from the block, as stack_samples has it
    arrays = parts[0] if len(parts) == 1 else {
        name: None if any(part[name] is None for part in parts)
        else np.concatenate([part[name] for part in parts]) for name in parts[0]}
    steps = arrays["step"]
    if (previous_step is not None and steps[0] <= previous_step) or (
            len(steps) > 1 and not (steps[1:] > steps[:-1]).all()):
        return None
    return arrays


def _protobuf_arrays(payloads: list[bytes], n_modes: int) -> dict[str, np.ndarray | None] | None:
    """:func:`stack_samples` of ``payloads`` parsed by protobuf when each is a Sample the
    rules of a block (:func:`_block_rules`, :meth:`SampleRules.check_block`) take; None
    otherwise."""
    messages = _decoded_samples(payloads)
    return None if messages is None else _block_rules(n_modes).check_block(messages)


def _block_rules(n_modes: int) -> SampleRules:
    """The rules of a block read in bulk: an identification's (the arrays of a
    :class:`~flutterscope.online.records.SampleBlock` hold ``q, qdot, force``)."""
    return sample_rules(n_modes, identification=True)


#: Fewest payloads of equal length read from their bytes: for one alone, protobuf's parse
#: costs about as much as the array operations' fixed cost.
_MIN_FROM_BYTES = 2
#: Widest step varint read from the bytes: steps below 2**56 (an int64 with room to
#: spare, below MAX_STEP: the step rule holds for every step read so); wider ones go
#: through protobuf.
_MAX_STEP_WIDTH = 8
assert 128**_MAX_STEP_WIDTH - 1 <= MAX_STEP


@functools.lru_cache(maxsize=64)
def _canonical_layouts(length: int, n_modes: int) -> tuple[_SampleLayout, ...]:
    """The canonical layouts (:func:`_sample_layout`) of a Sample of ``length`` bytes with
    non-zero step and time and the vectors of a block's rules (:func:`_block_rules`): one
    for each combination of lengths they allow (``q, qdot, force``, and ``qddot`` and the
    excitation each present or not). Up to two fit one length (``qddot`` alone and the
    excitation alone take as many bytes), none when it fits none."""
    rules = _block_rules(n_modes)
    layouts = []
    for counts in itertools.product(*(allowed for _, allowed in rules.lengths)):
        present = tuple(field for (field, _), count in zip(rules.lengths, counts, strict=True)
                        if count)
        step_width = length - (_sample_layout(1, present, n_modes).length - 1)
        if 1 <= step_width <= _MAX_STEP_WIDTH:
            layouts.append(_sample_layout(step_width, present, n_modes))
    return tuple(layouts)


def _canonical_arrays(payloads: list[bytes], n_modes: int) -> dict[str, np.ndarray | None] | None:
    """The values of Samples of equal length as :func:`stack_samples` gives them, read
    from their bytes when every one is in the same canonical layout
    (:func:`_canonical_layouts`, the lengths the rules allow; such bytes are that Sample
    and no other, so protobuf reads the same values) and every value is finite
    (``np.isfinite``); None otherwise (another layout,
    another field order, unknown fields: protobuf's to read)."""
    length = len(payloads[0])
    layouts = _canonical_layouts(length, n_modes)
    if not layouts:
        return None
    rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), length)
    layout = next((layout for layout in layouts
                   if ((rows[:, layout.checked] & layout.mask) == layout.expected).all()), None)
    if layout is None:
        return None
    # one gather of every double (take: a C-contiguous copy, whose rows view as '<f8')
    doubles = rows.take(layout.double_bytes, axis=1).view("<f8").astype(float, copy=False)
    if not np.isfinite(doubles).all():
        return None
    weights = 128 ** np.arange(layout.step.stop - layout.step.start, dtype=np.int64)
    arrays: dict[str, np.ndarray | None] = {
        "step": (rows[:, layout.step] & 0x7F) @ weights,
        "time": doubles[:, 0].copy(),
    }
    for index, name in enumerate(layout.vectors):  # each its own contiguous array
        arrays[name] = doubles[:, 1 + index * n_modes:1 + (index + 1) * n_modes].copy()
    return {name: arrays.get(name) for name in SAMPLE_FIELDS}


def _check_vector(
    message: Message,
    field: str,
    allowed_lengths: tuple[int, ...],
    message_name: str,
    *,
    reason: str = "wrong_length",
) -> None:
    values = getattr(message, field)
    if len(values) not in allowed_lengths:
        expected = " or ".join(str(length) for length in allowed_lengths)
        raise RejectedMessage(
            reason, f"{message_name}.{field}: expected {expected} values; found {len(values)}"
        )
    # math.isfinite over the repeated field: converting it to an array first cost ~4 us a
    # field, most of a sample's validation.
    if not all(map(math.isfinite, values)):
        raise RejectedMessage("not_finite", f"{message_name}.{field} contains NaN or infinity: "
                                            f"found {_shown(values)}")
