"""The model file: round trip, the shared BAH file, one test per class of defect."""

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from flutterscope.files.cases import build_case
from flutterscope.files.modelfile import (
    ModelFileError,
    load_model,
    model_from_dict,
    model_to_dict,
    model_validator,
    save_model,
)

#: The BAH wing as bundled with the case registry (pyNastran's bah_plane QHH at Mach 0.2).
BAH_FILE = Path(__file__).resolve().parents[1] / "service" / "files" / "data" / "bah_m02.json"


@pytest.fixture
def document():
    return model_to_dict(build_case("typical-section"))


def test_save_then_load_gives_the_same_model(tmp_path):
    model = build_case("typical-section")
    save_model(model, tmp_path / "model.json")
    loaded = load_model(tmp_path / "model.json")
    np.testing.assert_array_equal(loaded.gaf.values, model.gaf.values)
    np.testing.assert_array_equal(loaded.mass, model.mass)
    assert (loaded.name, loaded.modes, loaded.density) == (model.name, model.modes, model.density)


def test_bundled_bah_file_loads_with_its_mach_number():
    model = load_model(BAH_FILE)
    assert model.n_modes == 10 and model.mach == 0.2
    assert model.gaf.values.shape == (15, 10, 10)


def test_extra_keys_are_allowed(document):
    document["source"] = "a note"
    assert model_from_dict(document).n_modes == 2


def defect(document, edit):
    broken = copy.deepcopy(document)
    edit(broken)
    with pytest.raises(ModelFileError) as error:
        model_from_dict(broken)
    return str(error.value)


def test_missing_key_is_named(document):
    assert defect(document, lambda d: d.pop("stiffness")) == (
        "stiffness: expected a value (a required key); found none"
    )
    assert defect(document, lambda d: d["gaf"].pop("imag")) == (
        "gaf.imag: expected a value (a required key); found none"
    )


def test_wrong_type_is_named_with_its_path(document):
    message = defect(document, lambda d: d["gaf"]["real"][3][1].__setitem__(0, "x"))
    assert message == 'gaf.real[3][1][0]: expected a number; found "x" (a string)'
    assert defect(document, lambda d: d.__setitem__("density", "1.2")) == (
        'density: expected a number; found "1.2" (a string)'
    )
    with pytest.raises(ModelFileError) as error:
        model_from_dict([1, 2])
    assert str(error.value) == "model: expected an object; found [1, 2] (an array)"


@pytest.mark.parametrize(("key", "value", "message"), [
    ("density", -1.0, "density: expected a number > 0; found -1.0"),
    ("reference_length", 0, "reference_length: expected a number > 0; found 0"),
    ("mach", -0.1, "mach: expected a number >= 0; found -0.1"),
])
def test_a_number_out_of_range_says_the_bound(document, key, value, message):
    assert defect(document, lambda d: d.__setitem__(key, value)) == message


def test_too_few_reduced_frequencies_are_counted(document):
    def keep_three(d):
        for part in ("reduced_frequencies", "real", "imag"):
            d["gaf"][part] = d["gaf"][part][:3]

    assert defect(document, keep_three) == (
        "gaf.reduced_frequencies: expected at least 4 items; found 3"
    )


def test_a_mode_name_given_twice_is_refused(document):
    # `--modes a` would be ambiguous
    assert defect(document, lambda d: d.__setitem__("modes", ["a", "a"])) == (
        'modes: expected each item once; found "a" more than once'
    )


def test_wrong_matrix_shape_says_expected_and_found(document):
    message = defect(document, lambda d: [row.append(0.0) for row in d["gaf"]["real"][3]])
    assert message == "gaf.real[3]: expected a 2x2 matrix; found 2x3"
    assert defect(document, lambda d: d["mass"].pop()) == (
        "mass: expected a 2x2 matrix; found 1x2"
    )
    # ragged rows are listed in row order, so the short one can be found
    assert defect(document, lambda d: d["mass"][1].pop()) == (
        "mass: expected a 2x2 matrix; found 2 rows of lengths [2, 1]"
    )


def test_non_finite_number_is_located(document):
    message = defect(document, lambda d: d["damping"][1].__setitem__(0, math.nan))
    assert message == "damping[1][0]: expected a finite number; found nan"


def test_asymmetric_mass_is_rejected(document):
    message = defect(document, lambda d: d["mass"][0].__setitem__(1, 0.5))
    assert message.startswith("mass: expected a symmetric matrix")


def test_indefinite_mass_is_rejected(document):
    def make_indefinite(d):
        d["mass"] = [[1.0, 2.0], [2.0, 1.0]]

    assert defect(document, make_indefinite) == (
        "mass: expected a positive-definite matrix; found smallest eigenvalue -1"
    )


def test_negative_stiffness_is_rejected(document):
    message = defect(document, lambda d: d["stiffness"][0].__setitem__(0, -1.0))
    assert message == "stiffness: expected non-negative eigenvalues; found -1"


def test_reduced_frequencies_must_increase_strictly(document):
    before = document["gaf"]["reduced_frequencies"][4]
    message = defect(document, lambda d: d["gaf"]["reduced_frequencies"].__setitem__(5, 0.0))
    assert message == (
        f"gaf.reduced_frequencies: expected strictly increasing values; found 0.0 after "
        f"{before!r} at index 5"
    )


def test_a_non_finite_reduced_frequency_is_located_with_its_value(document):
    # the schema lets a NaN through (json.loads reads one); the table's rule refuses it
    message = defect(document, lambda d: d["gaf"]["reduced_frequencies"].__setitem__(2, math.nan))
    assert message == "gaf.reduced_frequencies: expected finite values; found nan at index [2]"


def test_the_file_and_the_solvers_refuse_a_table_with_the_same_message(document):
    from flutterscope.model.aeroelastic import GafTable
    from flutterscope.model.statespace import validate_gaf_table

    def swap(d):
        k = d["gaf"]["reduced_frequencies"]
        k[3], k[4] = k[4], k[3]

    message = defect(document, swap)
    model = model_from_dict(document)
    reduced_frequencies = model.gaf.reduced_frequencies.copy()
    reduced_frequencies[[3, 4]] = reduced_frequencies[[4, 3]]
    with pytest.raises(ValueError) as error:
        validate_gaf_table(GafTable(reduced_frequencies, model.gaf.values), model.n_modes)
    assert str(error.value) == message


def test_at_least_four_reduced_frequencies(document):
    def truncate(d):
        for key in ("reduced_frequencies", "real", "imag"):
            d["gaf"][key] = d["gaf"][key][:3]

    assert defect(document, truncate).startswith("gaf.reduced_frequencies: ")


def test_one_gaf_matrix_per_reduced_frequency(document):
    assert defect(document, lambda d: d["gaf"]["imag"].pop()) == (
        "gaf.imag: expected 72 matrices (one per reduced frequency); found 71"
    )


def test_unreadable_or_invalid_json_files_give_one_line(tmp_path):
    with pytest.raises(ModelFileError, match="cannot read the model file"):
        load_model(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text('{"name": ')
    with pytest.raises(ModelFileError, match=r"bad.json: not valid JSON at line 1 column 10"):
        load_model(tmp_path / "bad.json")


def test_saved_file_is_valid_json_with_the_issue_layout(tmp_path):
    save_model(build_case("typical-section"), tmp_path / "m.json")
    document = json.loads((tmp_path / "m.json").read_text())
    assert set(document["gaf"]) == {"reduced_frequencies", "real", "imag"}


def test_the_schema_validator_is_built_once_for_every_load(document):
    model_validator.cache_clear()
    for _ in range(3):
        model_from_dict(document)
    assert model_validator.cache_info().misses == 1
    assert model_validator.cache_info().hits == 2


def test_a_binary_file_is_refused_as_not_utf8_naming_the_byte(tmp_path):
    # found by fuzzing: it raised UnicodeDecodeError, not ModelFileError
    path = tmp_path / "binary.json"
    path.write_bytes(b'{"name": "\xf6"}')
    with pytest.raises(ModelFileError) as raised:
        load_model(path)
    assert str(raised.value) == (f"{path}: expected JSON text (UTF-8); found byte 0xf6 at "
                                 "offset 10, which is not UTF-8")
