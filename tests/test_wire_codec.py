"""Bad input is rejected with a counted reason and the stream goes on."""

import logging
import math
from collections import Counter

import numpy as np
import pytest
from flutterscope.wire import flutterscope_pb2 as pb
from flutterscope.wire.codec import (
    RejectedMessage,
    StreamValidator,
    encode,
    encode_samples,
    make_sample,
    matrix,
    validate_info,
    validate_prediction,
    validate_sample,
)
from flutterscope.wire.keys import run_key

N_MODES = 2


def run_info(run_id="run1"):
    mass = np.diag([1.0, 2.0])
    return pb.RunInfo(
        run_id=run_id,
        modes=["plunge", "pitch"],
        dt=0.01,
        mass=mass.ravel(),
        damping=np.zeros(4),
        stiffness=np.diag([100.0, 400.0]).ravel(),
    )


def good_sample(step):
    return make_sample(step, step * 0.01, [1.0, 2.0], [0.1, 0.2], force=[3.0, 4.0])


@pytest.fixture
def validator():
    validator = StreamValidator()
    assert validator.accept(run_key("run1", "info"), encode(run_info())) is not None
    return validator


def feed(validator, channel, message_or_bytes, run_id="run1"):
    payload = message_or_bytes if isinstance(message_or_bytes, bytes) else encode(message_or_bytes)
    return validator.accept(run_key(run_id, channel), payload)


def test_matrices_come_back_row_major():
    info = run_info()
    info.mass[:] = [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_array_equal(matrix(info, "mass"), [[1.0, 2.0], [3.0, 4.0]])


def assert_rejected_then_stream_continues(validator, reason, bad_channel, bad):
    assert feed(validator, "sample", good_sample(1)) is not None
    assert feed(validator, bad_channel, bad) is None
    assert validator.rejections == {reason: 1}
    accepted = feed(validator, "sample", good_sample(2))
    assert accepted is not None and accepted.message.step == 2
    assert validator.n_accepted == 3  # info and both good samples


def test_malformed_bytes_are_rejected(validator, caplog):
    with caplog.at_level(logging.WARNING, logger="flutterscope.wire.codec"):
        assert_rejected_then_stream_continues(validator, "malformed", "sample", b"\xff\xff\xff")
    assert "rejected malformed" in caplog.text


@pytest.mark.parametrize("field", ["q", "qdot", "force", "excitation"])
def test_a_vector_of_the_wrong_length_is_rejected(validator, field):
    sample = good_sample(5)
    getattr(sample, field)[:] = [1.0, 2.0, 3.0]
    assert_rejected_then_stream_continues(validator, "wrong_length", "sample", sample)


@pytest.mark.parametrize("field", ["q", "qdot", "force"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_nan_and_infinity_are_rejected(validator, value, field):
    sample = good_sample(5)
    getattr(sample, field)[1] = value
    assert_rejected_then_stream_continues(validator, "not_finite", "sample", sample)


@pytest.mark.parametrize("step", [0, 1])
def test_a_step_that_goes_backwards_or_repeats_is_rejected(validator, step):
    assert feed(validator, "sample", good_sample(1)) is not None
    assert feed(validator, "sample", good_sample(step)) is None
    assert validator.rejections == {"step_not_increasing": 1}
    assert feed(validator, "sample", good_sample(2)) is not None


def test_a_sample_for_an_unknown_run_is_rejected(validator):
    assert feed(validator, "sample", good_sample(1), run_id="ghost") is None
    assert validator.rejections == {"unknown_run": 1}
    assert feed(validator, "sample", good_sample(1)) is not None


def test_an_identical_info_is_a_duplicate_and_a_new_one_restarts_the_run(validator):
    assert feed(validator, "sample", good_sample(7)) is not None
    assert feed(validator, "info", run_info()) is None
    assert validator.rejections == {"duplicate_info": 1}
    changed = run_info()
    changed.dt = 0.02
    assert feed(validator, "info", changed) is not None
    assert feed(validator, "sample", good_sample(0)) is not None  # steps start afresh


def test_info_with_inconsistent_matrix_size_names_the_field():
    validator = StreamValidator()
    info = run_info()
    del info.stiffness[-1]
    assert validator.accept(run_key("run1", "info"), encode(info)) is None
    assert validator.rejections == {"invalid_info": 1}


def with_condition(dynamic_pressure=1000.0, velocity=50.0, density=0.8, reference_length=0.5,
                   dt=0.01):
    """run_info() at a flight condition (1000 Pa = 0.8 * 50**2 / 2)."""
    info = run_info()
    info.dynamic_pressure, info.velocity, info.density = dynamic_pressure, velocity, density
    info.reference_length, info.dt = reference_length, dt
    return info


def test_info_with_a_flight_condition_or_none_at_all_is_accepted():
    assert validate_info(with_condition()) is not None
    assert validate_info(run_info()) is not None  # all four 0: none given (recorded only)


@pytest.mark.parametrize(("fields", "message"), [
    (dict(dt=0.0), r"RunInfo.dt: expected a finite number > 0 \[s\]; found 0.0"),
    (dict(dt=-0.01), r"RunInfo.dt: expected a finite number > 0 \[s\]; found -0.01"),
    # what `sim --dynamic-pressure 0` publishes: the model's velocity, density 0
    (dict(dynamic_pressure=0.0, density=0.0),
     r"RunInfo: RunCondition.dynamic_pressure: expected a finite number > 0 \[Pa\]; found 0.0"),
    (dict(velocity=0.0),
     r"RunInfo: RunCondition.velocity: expected a finite number > 0 \[m/s\]; found 0.0"),
    (dict(density=-0.8),
     r"RunInfo: RunCondition.density: expected a finite number > 0 \[kg/m\^3\]; found -0.8"),
    (dict(reference_length=0.0),
     r"RunInfo: RunCondition.reference_length: expected a finite number > 0 \[m\]; found 0.0"),
    (dict(density=1.0), r"RunInfo: RunCondition.dynamic_pressure: expected density \* "
                        r"velocity\*\*2 / 2 = 1250.0 \[Pa\] to 1e-09 relative; found 1000.0"),
    # found by fuzzing: velocity**2 of a float raised OverflowError out of the validator
    (dict(velocity=1e308), r"RunInfo: RunCondition.dynamic_pressure: expected density \* "
                           r"velocity\*\*2 / 2 = inf \[Pa\] to 1e-09 relative; found 1000.0"),
])
def test_info_with_a_condition_the_tracker_refuses_is_rejected_naming_the_field(fields, message):
    info = with_condition(**fields)
    with pytest.raises(RejectedMessage, match=message) as rejection:
        validate_info(info)
    assert rejection.value.reason == "invalid_info"
    validator = StreamValidator()
    assert validator.accept(run_key("run1", "info"), encode(info)) is None
    assert validator.rejections == {"invalid_info": 1}


def test_info_on_another_runs_key_is_rejected():
    validator = StreamValidator()
    assert validator.accept(run_key("other", "info"), encode(run_info("run1"))) is None
    assert validator.rejections == {"invalid_info": 1}


def test_unknown_keys_and_control_actions_are_rejected(validator):
    assert validator.accept("flutterscope/run/run1/nonsense", b"") is None
    assert feed(validator, "control", pb.Control(action=pb.Control.ACTION_UNSPECIFIED)) is None
    assert feed(validator, "control", pb.Control(action=pb.Control.STOP)) is not None
    assert validator.rejections == {"unknown_key": 1, "invalid_control": 1}


def test_prediction_grid_must_be_points_times_modes(validator):
    prediction = pb.Prediction(
        step=3, n_modes=2, dynamic_pressure=[1.0, 2.0, 3.0], damping_ratio=[0.1] * 6
    )
    prediction.frequency.extend([1.0] * 5)
    assert feed(validator, "prediction", prediction) is None
    prediction.frequency.append(1.0)
    assert feed(validator, "prediction", prediction) is not None
    assert validator.rejections == {"wrong_length": 1}


def test_a_value_that_is_not_finite_is_named_with_what_was_found():
    # the few values of a Sample whole, the first 8 of a Prediction's grid with the count
    with pytest.raises(RejectedMessage, match=r"^not_finite: Sample.force contains NaN or "
                       r"infinity: found \[1, nan, -inf\]$"):
        validate_sample(make_sample(0, 0.0, q=[0.0] * 3, qdot=[0.0] * 3,
                                    force=[1.0, math.nan, -math.inf]), 3)
    grid = [0.1] * 40 + [math.nan, 0.1]
    prediction = pb.Prediction(step=1, n_modes=2, dynamic_pressure=[float(k) for k in range(21)],
                               damping_ratio=grid, frequency=[1.0] * 42)
    with pytest.raises(RejectedMessage, match=r"^not_finite: Prediction.damping_ratio contains "
                       r"NaN or infinity: found \[0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, ...\] "
                       r"\(42 values\)$"):
        validate_prediction(prediction)


@pytest.mark.parametrize("band", ["damping_ratio", "frequency"])
def test_a_band_is_points_times_modes_both_edges_or_none(validator, band):
    def prediction(step, low, high):
        return pb.Prediction(step=step, n_modes=2, dynamic_pressure=[1.0, 2.0],
                             damping_ratio=[0.1] * 4, frequency=[1.0] * 4,
                             **{f"{band}_low": low, f"{band}_high": high})

    assert feed(validator, "prediction", prediction(1, [], [])) is not None  # older runs
    assert feed(validator, "prediction", prediction(2, [0.0] * 4, [0.2] * 4)) is not None
    assert feed(validator, "prediction", prediction(3, [0.0] * 3, [0.2] * 3)) is None
    assert feed(validator, "prediction", prediction(4, [0.0] * 4, [])) is None
    assert feed(validator, "prediction", prediction(5, [0.0] * 4, [0.2, 0.2, 0.2, math.nan])) \
        is None
    assert validator.rejections == {"wrong_length": 2, "not_finite": 1}


def test_estimate_steps_may_repeat_but_not_go_back(validator):
    assert feed(validator, "estimate", pb.Estimate(step=5, frequency=[1, 2])) is not None
    assert feed(validator, "estimate", pb.Estimate(step=5)) is not None
    assert feed(validator, "estimate", pb.Estimate(step=4)) is None
    assert validator.rejections == {"step_not_increasing": 1}


@pytest.mark.parametrize("n_modes, first_step", [(1, 0), (2, 100), (20, 16_370), (4, 2**21 - 5)])
def test_block_encoding_equals_protobuf_serialization(n_modes, first_step):
    rng = np.random.default_rng(n_modes)
    n_rows = 40
    vectors = tuple(rng.standard_normal((n_rows, n_modes)) for _ in range(4)) + (
        np.zeros((n_rows, 0)),
    )
    time = 0.01 * np.arange(first_step, first_step + n_rows)
    encoded = encode_samples(first_step, time, vectors)
    for row, data in enumerate(encoded):
        expected = make_sample(first_step + row, time[row], *(v[row] for v in vectors[:4]))
        assert data == expected.SerializeToString(), f"row {row}"
    assert len(encoded) == n_rows


def test_a_run_that_left_still_accepts_late_samples_and_restarts_on_its_next_info(validator):
    assert feed(validator, "sample", good_sample(0)) is not None
    validator.forget("run1")  # the token's removal overtook the last sample
    assert feed(validator, "sample", good_sample(1)) is not None
    assert feed(validator, "info", run_info()) is not None  # identical, yet a new run
    assert feed(validator, "sample", good_sample(0)) is not None
    assert feed(validator, "info", run_info()) is None  # now a duplicate again
    assert validator.rejections == {"duplicate_info": 1}


def bad_samples():
    """(name, payload) of Samples each rule rejects, for the bulk path."""
    wrong_length, not_finite, bad_time = good_sample(3), good_sample(3), good_sample(3)
    wrong_length.excitation[:] = [1.0, 2.0, 3.0]
    not_finite.force[0] = math.nan
    bad_time.time = math.inf
    return [("wrong_length", encode(wrong_length)), ("not_finite", encode(not_finite)),
            ("not_finite", encode(bad_time)), ("malformed", b"\xff\xff\xff"),
            ("step_not_increasing", encode(good_sample(1)))]


@pytest.mark.parametrize("index", range(5))
def test_samples_in_bulk_are_accepted_and_rejected_as_one_by_one(index):
    reason, bad = bad_samples()[index]
    payloads = [encode(good_sample(1)), encode(good_sample(2)), bad, encode(good_sample(4))]
    one_by_one, bulk = StreamValidator(), StreamValidator()
    for validator in (one_by_one, bulk):
        validator.accept(run_key("run1", "info"), encode(run_info()))
    expected = [payload for payload in payloads if feed(one_by_one, "sample", payload)]
    accepted, arrays = bulk.accept_samples("run1", payloads)
    assert accepted == expected and list(arrays["step"]) == [1, 2, 4]
    assert bulk.rejections == one_by_one.rejections == {reason: 1}
    assert bulk.n_accepted == one_by_one.n_accepted == 4
    # all good, in bulk: the values as sent, the steps carried on
    accepted, arrays = bulk.accept_samples("run1", [encode(good_sample(5)), encode(good_sample(7))])
    assert len(accepted) == 2 and arrays["qddot"] is None
    np.testing.assert_array_equal(arrays["step"], [5, 7])
    np.testing.assert_array_equal(arrays["time"], [0.05, 0.07])
    np.testing.assert_array_equal(arrays["q"], [[1.0, 2.0], [1.0, 2.0]])
    np.testing.assert_array_equal(arrays["qdot"], [[0.1, 0.2], [0.1, 0.2]])
    np.testing.assert_array_equal(arrays["force"], [[3.0, 4.0], [3.0, 4.0]])
    assert bulk.accept_samples("run1", [encode(good_sample(7))]) == ([], None)
    assert bulk.accept_samples("ghost", [encode(good_sample(1))]) == ([], None)
    assert bulk.rejections == Counter({reason: 1}) + Counter(step_not_increasing=1,
                                                             unknown_run=1)


def test_a_block_of_samples_has_an_array_per_field_of_the_sample_message():
    """The arrays' names come from the schema's Sample; SampleBlock declares the same."""
    from dataclasses import fields

    from flutterscope.online.records import SampleBlock
    from flutterscope.wire.codec import SAMPLE_FIELDS

    # the schema's Sample (schemas/flutterscope.proto), in field-number order
    assert SAMPLE_FIELDS == ("step", "time", "q", "qdot", "qddot", "force", "excitation")
    assert [field.number for field in pb.Sample.DESCRIPTOR.fields] == list(range(1, 8))
    assert {field.name for field in fields(SampleBlock)} == set(SAMPLE_FIELDS)
