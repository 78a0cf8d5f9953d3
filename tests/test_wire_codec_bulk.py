"""A run's Samples decoded and validated in blocks (``StreamValidator.accept_samples``, which
reads the canonical layout from the bytes) against the reference: each payload through
``StreamValidator.accept`` (protobuf's parser and the per-message rules), the accepted ones
stacked by ``stack_samples``. Identical accepted payloads, arrays (bit for bit), counters
and rejections, for random blocks, canonical and not; the encodings that are not canonical
are built by hand here from protobuf's encoding of each field alone."""

import math
import struct

import numpy as np
import pytest
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import (
    StreamValidator,
    _canonical_arrays,
    encode_samples,
    make_sample,
    stack_samples,
)
from flutterscope.wire.keys import run_key

from tests.sample_layouts import time_first

VECTORS = ("q", "qdot", "qddot", "force", "excitation")
#: First steps of the random blocks: step 0 (left out by proto3), and blocks that cross
#: from a 1- to a 2-byte, a 2- to a 3-byte, a 3- to a 4-byte and an 8- to a 9-byte varint.
FIRST_STEPS = (0, 1, 100, 16_360, 2_097_130, 2**56 - 20)
MUTATIONS = ("shuffle", "split", "unpacked", "duplicate", "truncate", "extend",
             "overlong_step", "overlong_length", "not_finite", "step_back", "wrong_length",
             "drop_optional", "zero_time", "zero_step", "corrupt")


def run_info(n_modes):
    identity = np.eye(n_modes).ravel()
    return pb.RunInfo(run_id="run1", modes=[f"mode{i}" for i in range(n_modes)], dt=0.01,
                      mass=identity, damping=0 * identity, stiffness=identity)


def field_bytes(name, value):
    """Protobuf's own encoding of one Sample field alone (nothing for a proto3 zero)."""
    return pb.Sample(**{name: value}).SerializeToString()


def field_number(name):
    return pb.Sample.DESCRIPTOR.fields_by_name[name].number


def overlong_varint(value, extra):
    """``value`` as a varint padded with ``extra`` zero groups (valid, not canonical)."""
    groups = []
    while True:
        groups.append(value & 0x7F)
        value >>= 7
        if not value:
            break
    groups += [0] * extra
    return bytes([group | 0x80 for group in groups[:-1]] + [groups[-1]])


def sample_payload(rng, step, time, n_modes, present, mutation):
    """A Sample's bytes: canonical, or with ``mutation`` (one of :data:`MUTATIONS`)."""
    values = {name: rng.standard_normal(n_modes) for name in present}
    if mutation == "not_finite":
        name = rng.choice(["time", *present])
        if name == "time":
            time = float(rng.choice([math.nan, math.inf, -math.inf]))
        else:
            values[name][rng.integers(n_modes)] = rng.choice([math.nan, math.inf])
    elif mutation == "wrong_length":
        name = rng.choice(present)
        values[name] = rng.standard_normal(n_modes + rng.choice([-1, 1]))
    elif mutation == "drop_optional":
        values.pop("qddot" if "qddot" in values else "excitation", None)
    elif mutation == "zero_time":
        time = 0.0
    elif mutation == "zero_step":
        step = 0
    fields = [field_bytes("step", step), field_bytes("time", time)]
    fields += [field_bytes(name, values[name]) for name in VECTORS if name in values]
    names = ["step", "time", *(name for name in VECTORS if name in values)]
    if mutation == "shuffle":
        fields = [fields[i] for i in rng.permutation(len(fields))]
    elif mutation in ("split", "unpacked", "overlong_length"):
        index = int(rng.integers(2, len(fields)))
        name, vector = names[index], values[names[index]]
        if mutation == "split":  # one repeated field in two packed pieces
            cut = int(rng.integers(0, len(vector) + 1))
            fields[index] = field_bytes(name, vector[:cut]) + field_bytes(name, vector[cut:])
        elif mutation == "unpacked":  # each value with its own tag (wire type 1)
            fields[index] = b"".join(bytes([field_number(name) << 3 | 1]) + struct.pack("<d", x)
                                     for x in vector)
        else:
            fields[index] = (bytes([field_number(name) << 3 | 2])
                             + overlong_varint(8 * len(vector), 1) + vector.astype("<f8").tobytes())
    elif mutation == "overlong_step" and step:
        fields[0] = bytes([field_number("step") << 3]) + overlong_varint(step, 1)
    elif mutation == "duplicate":  # a field again: the last scalar wins, vectors concatenate
        index = int(rng.integers(len(fields)))
        again = (field_bytes("step", step + 1) if index == 0 else
                 field_bytes("time", 2.5) if index == 1 else fields[index])
        fields.append(again)
    payload = b"".join(fields)
    if mutation == "corrupt":  # one byte anything, the length kept
        corrupted = bytearray(payload)
        corrupted[rng.integers(len(payload))] = rng.integers(256)
        payload = bytes(corrupted)
    elif mutation == "truncate":
        payload = payload[:int(rng.integers(1, len(payload)))]
    elif mutation == "extend":
        extensions = [bytes([15 << 3, 1]), bytes([0xFF]), b"\x00",  # unknown, bad, bad
                      bytes([field_number("q") << 3 | 2, 200])]  # a length beyond the end
        payload += extensions[rng.integers(len(extensions))]
    return payload


def random_block(rng, first_step, n_modes, n_rows):
    present = ["q", "qdot", "force"] + [name for name in ("qddot", "excitation")
                                        if rng.random() < 0.5]
    mutation_rate = rng.choice([0.0, 0.0, 0.05, 0.3])
    payloads, step = [], first_step
    for _ in range(n_rows):
        mutation = rng.choice(MUTATIONS) if rng.random() < mutation_rate else None
        if mutation == "step_back":
            step -= int(rng.integers(1, 3))
        payload = sample_payload(rng, max(step, 0), 0.001 * (step + 1), n_modes, present,
                                 mutation)
        payloads.append(payload)
        step += 1
    return payloads, step


def one_by_one(validator, payloads, n_modes):
    """The reference: every payload through :meth:`StreamValidator.accept`."""
    key = run_key("run1", "sample")
    accepted = [(payload, checked.message) for payload in payloads
                if (checked := validator.accept(key, payload)) is not None]
    if not accepted:
        return [], None
    return ([payload for payload, _ in accepted],
            stack_samples([message for _, message in accepted], n_modes))


def assert_same_arrays(found, expected):
    if expected is None:
        assert found is None
        return
    assert found.keys() == expected.keys()
    for name, array in expected.items():
        if array is None:
            assert found[name] is None, name
        else:  # bit for bit, dtype and shape too
            assert (found[name].dtype, found[name].shape) == (array.dtype, array.shape), name
            assert found[name].tobytes() == array.tobytes(), name


@pytest.mark.parametrize("n_modes", [1, 2, 4, 17])  # 17: a 2-byte length varint
def test_random_blocks_in_bulk_equal_one_by_one(n_modes):
    rng = np.random.default_rng(n_modes)
    n_fast = 0
    for _ in range(50):
        bulk, reference = StreamValidator(identification=True), StreamValidator(identification=True)
        for validator in (bulk, reference):
            assert validator.accept(run_key("run1", "info"), run_info(n_modes).SerializeToString())
        step = int(rng.choice(FIRST_STEPS))
        for _ in range(3):  # one after the other: the last step carries over
            step -= int(rng.choice([0, 0, 1, 2]))  # the next, or the last again, or before it
            payloads, step = random_block(rng, max(step, 0), n_modes, int(rng.integers(1, 40)))
            accepted, arrays = bulk.accept_samples("run1", payloads)
            expected_accepted, expected_arrays = one_by_one(reference, payloads, n_modes)
            assert accepted == expected_accepted
            assert_same_arrays(arrays, expected_arrays)
            assert bulk.rejections == reference.rejections
            assert bulk.n_accepted == reference.n_accepted
            n_fast += _canonical_arrays(payloads[-1:], n_modes) is not None
    assert n_fast > 50  # most blocks end with a canonical Sample: the fast path was taken


def test_equal_length_payloads_read_from_bytes_only_as_protobuf_reads_them():
    """Whatever the bytes, the canonical reading is None or exactly protobuf's values."""
    rng = np.random.default_rng(7)
    n_read = 0
    for _ in range(2000):
        n_modes = int(rng.choice([1, 2, 3]))
        present = ["q", "qdot", "force"] + [name for name in ("qddot", "excitation")
                                            if rng.random() < 0.5]
        step = int(rng.choice(FIRST_STEPS)) + int(rng.integers(0, 30))
        draw = rng.random()  # a byte corrupted half the time, then any mutation, or none
        mutation = "corrupt" if draw < 0.5 else rng.choice(MUTATIONS) if draw < 0.8 else None
        payload = sample_payload(rng, step, 0.5, n_modes, present, mutation)
        read = _canonical_arrays([payload], n_modes)
        if read is None:
            continue
        n_read += 1
        message = pb.Sample.FromString(payload)  # raises if the bytes were not a Sample
        lengths = {name: len(getattr(message, name)) for name in VECTORS}
        assert all(lengths[name] == n_modes for name in ("q", "qdot", "force"))
        assert all(lengths[name] in (0, n_modes) for name in ("qddot", "excitation"))
        assert_same_arrays(read, stack_samples([message], n_modes))
    assert n_read > 700


@pytest.mark.parametrize("n_modes, first_step", [(1, 1), (4, 120), (4, 16_380), (17, 2**21 - 3)])
def test_a_run_as_published_is_read_from_its_bytes(n_modes, first_step):
    """What :func:`encode_samples` sends, across step-varint widths: read from the bytes
    (equal lengths together), bit for bit protobuf's values."""
    rng = np.random.default_rng(n_modes)
    n_rows = 30
    vectors = tuple(rng.standard_normal((n_rows, n_modes)) for _ in range(4)) + (
        np.zeros((n_rows, 0)),)
    payloads = encode_samples(first_step, 0.01 * np.arange(1, n_rows + 1), vectors)
    widths = sorted({len(payload) for payload in payloads})
    crosses = first_step + n_rows - 1 >= 128 ** len(overlong_varint(first_step, 0))
    assert len(widths) == (2 if crosses else 1)
    for length in widths:
        group = [payload for payload in payloads if len(payload) == length]
        read = _canonical_arrays(group, n_modes)
        assert read is not None
        assert_same_arrays(read, stack_samples([pb.Sample.FromString(p) for p in group],
                                               n_modes))
    validator = StreamValidator(identification=True)
    validator.accept(run_key("run1", "info"), run_info(n_modes).SerializeToString())
    accepted, arrays = validator.accept_samples("run1", payloads)
    assert accepted == payloads and not validator.rejections
    np.testing.assert_array_equal(arrays["step"], np.arange(first_step, first_step + n_rows))
    np.testing.assert_array_equal(arrays["qddot"], vectors[2])
    assert arrays["excitation"] is None


def test_a_sample_of_step_zero_and_time_zero_goes_through_protobuf():
    payload = make_sample(0, 0.0, [1.0], [2.0], force=[3.0]).SerializeToString()
    assert _canonical_arrays([payload], 1) is None  # proto3 left step and time out
    validator = StreamValidator(identification=True)
    validator.accept(run_key("run1", "info"), run_info(1).SerializeToString())
    accepted, arrays = validator.accept_samples("run1", [payload])
    assert accepted == [payload] and arrays["step"].tolist() == [0]
    assert arrays["time"].tolist() == [0.0] and arrays["force"].tolist() == [[3.0]]


def test_samples_an_identification_cannot_use_are_rejected_not_raised():
    """A Sample without q' or f (a truncated one, say) and one whose step is beyond int64
    are valid protobuf; a validator for an identification rejects them, counted, and takes
    the good samples around them (before, the stacking raised and stopped the service)."""
    from flutterscope.wire.codec import MAX_STEP

    validator = StreamValidator(identification=True)
    validator.accept(run_key("run1", "info"), run_info(2).SerializeToString())
    good = [make_sample(step, 0.1 * step, [1.0, 2.0], [0.1, 0.2], force=[3.0, 4.0])
            .SerializeToString() for step in (1, 2, 5)]
    no_force = make_sample(3, 0.3, [1.0, 2.0], [0.1, 0.2]).SerializeToString()
    too_far = make_sample(MAX_STEP + 1, 0.4, [1.0, 2.0], [0.1, 0.2], force=[3.0, 4.0]) \
        .SerializeToString()
    accepted, arrays = validator.accept_samples("run1", [good[0], good[1], no_force, too_far,
                                                         good[2]])
    assert accepted == good
    assert arrays["step"].tolist() == [1, 2, 5]
    assert validator.rejections == {"wrong_length": 1, "step_too_large": 1}
    # a recorder's validator takes the sample without force (it records what it gets)
    recorder = StreamValidator()
    recorder.accept(run_key("run1", "info"), run_info(2).SerializeToString())
    assert recorder.accept(run_key("run1", "sample"), no_force) is not None


def test_a_non_finite_vector_only_some_samples_carry_is_rejected_as_one_by_one():
    """Two samples of one length in two layouts (q'' in one, the excitation in the other):
    protobuf reads them, ``stack_samples`` keeps neither optional vector, and the NaN in the
    first sample's q'' must still reject it, as ``accept`` does."""
    payloads = [
        make_sample(1, 0.1, [1.0, 2.0], [0.1, 0.2], [math.nan, 0.0], [3.0, 4.0])
        .SerializeToString(),
        make_sample(2, 0.2, [1.0, 2.0], [0.1, 0.2], force=[3.0, 4.0], excitation=[1.0, 1.0])
        .SerializeToString(),
    ]
    assert len(payloads[0]) == len(payloads[1])
    (accepted, arrays), (expected, _), in_bulk, reference = bulk_and_one_by_one(payloads, 2)
    assert expected == payloads[1:]  # accept rejects the NaN
    assert accepted == expected
    assert arrays["step"].tolist() == [2]
    assert in_bulk.rejections == reference.rejections == {"not_finite": 1}


def independent_arrays(messages, n_modes):
    """What ``stack_samples`` must give, built plainly: one ``np.array`` per field, a vector
    kept when every message carries its ``n_modes`` values (q, q', f always)."""
    arrays = {"step": np.array([m.step for m in messages], dtype=np.int64),
              "time": np.array([m.time for m in messages], dtype=float)}
    for name in VECTORS:
        kept = name in ("q", "qdot", "force") or all(
            len(getattr(m, name)) == n_modes for m in messages)
        arrays[name] = (np.array([list(getattr(m, name)) for m in messages], dtype=float)
                        .reshape(len(messages), n_modes) if kept else None)
    return arrays


def four_mode_block(rng, n_rows):
    """Samples 1, 2, ... of 4 modes with q, q', q'' and f, as a tracker's source sends them."""
    return [make_sample(step, 0.01 * step, *rng.standard_normal((4, 4)))
            for step in range(1, n_rows + 1)]


def bulk_and_one_by_one(payloads, n_modes=4):
    """``accept_samples`` of ``payloads`` and the reference (:func:`one_by_one`), each on a
    validator of its own; the two validators too."""
    bulk, reference = StreamValidator(identification=True), StreamValidator(identification=True)
    for validator in (bulk, reference):
        validator.accept(run_key("run1", "info"), run_info(n_modes).SerializeToString())
    return bulk.accept_samples("run1", payloads), one_by_one(reference, payloads, n_modes), \
        bulk, reference


def test_stack_samples_equals_arrays_built_plainly():
    """Bit for bit, dtype and shape, each array C-contiguous (the views SampleBlock.part
    takes); a vector some samples lack is None, one all lack too."""
    rng = np.random.default_rng(3)
    messages = four_mode_block(rng, 7)
    messages[4].ClearField("qddot")
    messages[2].excitation.extend([0.5, -1e300, 2.0, 3.0])  # one sample only
    arrays = stack_samples(messages, 4)
    assert_same_arrays(arrays, independent_arrays(messages, 4))
    assert arrays["qddot"] is None and arrays["excitation"] is None
    assert all(arrays[name].flags.c_contiguous for name in ("step", "time", "q", "qdot", "force"))
    full = four_mode_block(rng, 3)
    assert_same_arrays(stack_samples(full, 4), independent_arrays(full, 4))
    assert stack_samples(full, 4)["qddot"].shape == (3, 4)


@pytest.mark.parametrize("n_rows", [1, 2, 100])
def test_a_block_protobuf_reads_with_a_nan_in_one_force_is_rejected_as_accept_rejects_it(n_rows):
    """Samples with their time first (not the canonical layout: protobuf reads them), the
    block clean and with a NaN in the force of one: ``accept_samples`` takes what
    ``accept`` takes one by one, its arrays bit for bit ``stack_samples``' of those and
    the plainly built ones."""
    rng = np.random.default_rng(n_rows)
    messages = four_mode_block(rng, n_rows)
    payloads = [time_first(message) for message in messages]
    assert _canonical_arrays(payloads, 4) is None
    (accepted, arrays), (expected, expected_arrays), bulk, reference = bulk_and_one_by_one(
        payloads)
    assert accepted == expected == payloads and not bulk.rejections
    assert_same_arrays(arrays, expected_arrays)
    assert_same_arrays(arrays, independent_arrays(messages, 4))

    bad = n_rows // 2
    messages[bad].force[1] = math.nan
    payloads = [time_first(message) for message in messages]
    (accepted, arrays), (expected, expected_arrays), bulk, reference = bulk_and_one_by_one(
        payloads)
    assert accepted == expected == payloads[:bad] + payloads[bad + 1:]
    assert bulk.rejections == reference.rejections == {"not_finite": 1}
    assert bulk.n_accepted == reference.n_accepted == n_rows  # the RunInfo and the others
    assert_same_arrays(arrays, expected_arrays)
    if n_rows > 1:
        kept = messages[:bad] + messages[bad + 1:]
        assert_same_arrays(arrays, independent_arrays(kept, 4))


@pytest.mark.parametrize("field", ["time", "q", "qdot", "qddot", "force"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_every_value_of_a_block_protobuf_reads_is_checked(field, value):
    """Each field of a 100-sample block with its time first (protobuf's path), a value not
    finite at the last sample: rejected as by ``accept``."""
    messages = four_mode_block(np.random.default_rng(0), 100)
    if field == "time":
        messages[-1].time = value
    else:
        getattr(messages[-1], field)[3] = value
    payloads = [time_first(message) for message in messages]
    (accepted, _), (expected, _), bulk, reference = bulk_and_one_by_one(payloads)
    assert accepted == expected == payloads[:-1]
    assert bulk.rejections == reference.rejections == {"not_finite": 1}


@pytest.mark.parametrize(("swap", "nan_in"), [
    (True, None), (True, "qddot"), (True, "excitation"),
    (False, None), (False, "qddot"),  # (no excitation then for a NaN to be in)
])
def test_a_block_protobuf_reads_where_one_sample_lacks_qddot(swap, nan_in):
    """One sample of a 50-sample block (time first: protobuf's path) without q'': the
    block has none. With ``swap``, the samples of its length (q'' in place of the
    excitation: the same bytes) are read together, ``stack_samples`` drops both vectors,
    and a NaN in either is still rejected as by ``accept``; with the excitation left out
    instead, that sample has a length of its own."""
    rng = np.random.default_rng(5)
    messages = four_mode_block(rng, 50)
    messages[20].ClearField("qddot")
    if swap:
        messages[20].excitation.extend(rng.standard_normal(4))
    if nan_in == "qddot":
        messages[30].qddot[0] = math.nan
    elif nan_in == "excitation":
        messages[20].excitation[2] = math.nan
    payloads = [time_first(message) for message in messages]
    assert (len(set(map(len, payloads))) == 1) == swap
    (accepted, arrays), (expected, expected_arrays), bulk, reference = \
        bulk_and_one_by_one(payloads)
    assert accepted == expected
    assert bulk.rejections == reference.rejections
    assert_same_arrays(arrays, expected_arrays)
    rejected = {None: None, "qddot": 30, "excitation": 20}[nan_in]
    # q'' kept only when the sample without it was rejected
    assert (arrays["qddot"] is None) == (rejected != 20) and arrays["excitation"] is None
    assert len(accepted) == 50 - (rejected is not None)
    assert_same_arrays(arrays, independent_arrays(
        [m for index, m in enumerate(messages) if index != rejected], 4))


def test_a_step_beyond_int64_in_a_block_protobuf_reads_is_rejected_not_raised():
    """A sample, then two of one length with steps above 2**63 - 1 (valid uint64s, their
    time first): those two are rejected (``step_too_large``), the first taken."""
    from flutterscope.wire.codec import MAX_STEP

    messages = [make_sample(step, 0.1, *np.ones((4, 4)))
                for step in (5, MAX_STEP + 1, MAX_STEP + 2)]
    payloads = [time_first(message) for message in messages]
    assert len(payloads[1]) == len(payloads[2])
    (accepted, arrays), (expected, _), bulk, reference = bulk_and_one_by_one(payloads)
    assert accepted == expected == payloads[:1]
    assert arrays["step"].tolist() == [5]
    assert bulk.rejections == reference.rejections == {"step_too_large": 2}
