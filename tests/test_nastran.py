"""``case nastran``: a Nastran SOL 145 run (deck, OP4 of QHH, f06) imported as a model file,
checked against the hand-converted BAH case and Nastran's own flutter point."""

import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from flutterscope.cli import main
from flutterscope.files.cases import bah_wing
from flutterscope.files.modelfile import load_model
from flutterscope.files.nastran import (
    NastranError,
    flfact,
    nastran_number,
    parse_bulk,
    parse_flutter_summaries,
    parse_op4,
    summary_flutter_point,
)

DATA = Path(__file__).resolve().parent / "data" / "bah_nastran"
DECK = DATA / "bah_plane_qhh.bdf"
#: Nastran's PK flutter point at Mach 0.2 (its f06's flutter summary, root 4).
NASTRAN_VELOCITY, NASTRAN_FREQUENCY_HZ = 394.03, 3.178


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    path = tmp_path_factory.mktemp("nastran") / "bah.json"
    assert main(["case", "nastran", str(DECK), "--mach", "0.2", "-o", str(path)]) == 0
    return load_model(path)


def test_the_import_equals_the_hand_converted_case_in_every_matrix(imported):
    reference = bah_wing()
    for name in ("mass", "damping", "stiffness"):
        mine, theirs = getattr(imported, name), getattr(reference, name)
        assert np.abs(mine - theirs).max() <= 1e-6 * np.abs(theirs).max(), name
    np.testing.assert_allclose(imported.gaf.reduced_frequencies,
                               reference.gaf.reduced_frequencies, rtol=1e-12)
    scale = np.abs(reference.gaf.values).max(axis=0)
    assert (np.abs(imported.gaf.values - reference.gaf.values) <= 1e-6 * scale).all()
    assert imported.reference_length == 2.0 and imported.density == 1.225
    assert imported.mach == 0.2
    # the velocity is the highest of the FLUTTER card's FLFACT (30 THRU 450)
    assert imported.velocity == pytest.approx(450.0)


def test_flutter_on_the_import_gives_nastrans_flutter_point(imported, tmp_path, capsys):
    path = tmp_path / "bah.json"
    from flutterscope.files.modelfile import save_model

    save_model(imported, path)
    capsys.readouterr()
    assert main(["flutter", str(path), "--json"]) == 0
    point = json.loads(capsys.readouterr().out)["flutter"]
    assert point["velocity"] == pytest.approx(NASTRAN_VELOCITY, rel=3e-3)
    assert point["frequency"] / (2 * np.pi) == pytest.approx(NASTRAN_FREQUENCY_HZ, rel=3e-3)


def test_a_sweep_beyond_the_tables_velocity_says_so(imported, tmp_path, capsys):
    from flutterscope.files.modelfile import save_model

    path = tmp_path / "bah.json"
    save_model(imported, path)
    capsys.readouterr()
    assert main(["flutter", str(path), "--from", "300", "--to", "500", "--points", "8"]) == 0
    assert capsys.readouterr().out.splitlines()[1] == (
        "note: the sweep reaches 500 m/s, 1.11 times the velocity of the table's condition "
        "(450 m/s); the Mach 0.2 table stands for every velocity (an unmatched analysis)")
    assert main(["flutter", str(path), "--from", "300", "--to", "450", "--points", "8"]) == 0
    assert "note:" not in capsys.readouterr().out


def test_the_f06_flutter_summary_gives_nastrans_crossing():
    summaries = parse_flutter_summaries((DATA / "bah_plane_qhh.f06").read_text())
    assert len(summaries) == 20 and {s.mach for s in summaries} == {0.0, 0.2}
    point = summary_flutter_point(summaries, 0.2)
    assert point["velocity"] == pytest.approx(NASTRAN_VELOCITY, rel=1e-4)
    assert point["frequency_hz"] == pytest.approx(NASTRAN_FREQUENCY_HZ, rel=1e-3)


def test_bulk_data_formats_and_numbers():
    bulk = parse_bulk(
        "FLFACT,6,30., THRU, 450., 30\n"
        "FLFACT  7       1.      2.\t3." + " " * 38 + "+A\n"
        "+A      4.\n"
        "FLFACT* 8               1.-3            2.5D1\n"
        "*       3.\n")
    assert flfact(bulk, 6)[25] == pytest.approx(30 + 420 * 25 / 29)
    assert flfact(bulk, 7) == [1.0, 2.0, 3.0, 4.0]
    assert flfact(bulk, 8) == [1e-3, 25.0, 3.0]
    assert nastran_number(".2", "x") == 0.2 and nastran_number("1.+2", "x") == 100.0
    with pytest.raises(NastranError, match="^FLFACT 9: expected the card"):
        flfact(bulk, 9)


def test_a_sparse_op4_column_fills_only_its_rows():
    text = ("       2       3       2       2M       1P,5E16.9\n"
            "       1       2       2\n"
            " 1.000000000E+00 2.000000000E+00\n"
            "       3       1       1\n"
            " 1.000000000E+00\n")
    ((name, matrix),) = parse_op4(text)
    assert name == "M" and matrix.tolist() == [[0, 0], [1, 0], [2, 0]]


def staged(tmp_path, drop=(), op4=None):
    """A copy of the BAH run in ``tmp_path``, without the files in ``drop``."""
    for path in DATA.iterdir():
        if path.name not in drop:
            shutil.copy(path, tmp_path / path.name)
    if op4 is not None:
        (tmp_path / "bah_plane_qhh.op4").write_text(op4)
    return tmp_path / DECK.name


@pytest.mark.parametrize(("case", "options", "message"), [
    ("no op4", ["--mach", "0.2"], "QHH: expected the OP4 file that OUTPUT4 QHH writes"),
    ("other matrix", ["--mach", "0.2"], "QHH: expected the matrix in"),
    ("no mach", [], "--mach: expected one of the deck's Mach numbers 0, 0.2 (MKAERO1); "
                    "found none"),
    ("bad mach", ["--mach", "0.3"], "--mach: expected one of the deck's Mach numbers 0, 0.2 "
                                    "(MKAERO1); found 0.3"),
    ("few matrices", ["--mach", "0.2"], "QHH: expected 30 matrices"),
    ("small matrices", ["--mach", "0.2"], "f06: expected 2 modes in the REAL EIGENVALUES"),
])
def test_bad_input_is_one_line_naming_the_card_or_matrix(tmp_path, capsys, case, options,
                                                         message):
    text = (DATA / "bah_plane_qhh.op4").read_text()
    headers = [i for i, line in enumerate(text.splitlines()) if "QHH" in line]
    lines = text.splitlines(keepends=True)
    op4 = {"other matrix": text.replace("QHH", "QKH"),
           "few matrices": "".join(lines[:headers[-1]]),
           "small matrices": ("       2       2       1       4QHH     1P,5E16.9\n"
                              "       3       1       1\n 1.000000000E+00\n")}.get(case)
    deck = staged(tmp_path, drop={"bah_plane_qhh.op4"} if case == "no op4" else (), op4=op4)
    assert main(["case", "nastran", str(deck), *options, "-o", str(tmp_path / "m.json")]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"flutterscope case: error: {message}") and error.count("\n") == 1
    assert not (tmp_path / "m.json").exists()


def test_a_deck_without_aero_names_the_card(tmp_path, capsys):
    deck = staged(tmp_path)
    (tmp_path / "aero_bah.inc").write_text(
        (DATA / "aero_bah.inc").read_text().replace("AERO,2,", "$AERO,2,"))
    assert main(["case", "nastran", str(deck), "--mach", "0.2", "-o",
                 str(tmp_path / "m.json")]) == 2
    assert capsys.readouterr().err == ("flutterscope case: error: AERO: expected an AERO (or "
                                       "AEROS) card with the reference chord REFC; found none\n")


def test_structural_damping_the_deck_asks_for_is_warned_of_and_other_solutions_refused(
        tmp_path, capsys, caplog):
    deck = staged(tmp_path)
    text = deck.read_text()
    output = tmp_path / "m.json"
    # the validation deck has TABDMP1 2001 but selects it nowhere: no warning
    with caplog.at_level(logging.WARNING):
        assert main(["case", "nastran", str(deck), "--mach", "0.2", "-o", str(output)]) == 0
    assert not caplog.records
    caplog.clear()
    deck.write_text(text.replace("SPC = 101", "SPC = 101\nSDAMP = 2001"))
    with caplog.at_level(logging.WARNING):
        assert main(["case", "nastran", str(deck), "--mach", "0.2", "-o", str(output)]) == 0
    (warning,) = [record.getMessage() for record in caplog.records]
    assert warning.startswith("SDAMP = 2001: structural damping (TABDMP1 2001) is not imported")
    caplog.clear()
    deck.write_text(text.replace("SOL 145", "SOL 200"))  # an optimization may run SOL 145's
    with caplog.at_level(logging.WARNING):
        assert main(["case", "nastran", str(deck), "--mach", "0.2", "-o", str(output)]) == 0
    assert [record.getMessage().split(";")[0] for record in caplog.records] == [
        "SOL 200: a design optimization"]
    deck.write_text(text.replace("SOL 145", "SOL 103"))
    capsys.readouterr()
    output.unlink()
    assert main(["case", "nastran", str(deck), "--mach", "0.2", "-o", str(output)]) == 2
    assert capsys.readouterr().err == ("flutterscope case: error: SOL: expected 145 (SEFLUTTR, "
                                       "the flutter solution); found 103\n")
    assert not output.exists()


def test_an_f06_given_as_the_deck_is_said_to_be_one(tmp_path, capsys):
    f06 = DATA / "bah_plane_qhh.f06"
    assert main(["case", "nastran", str(f06), "--mach", "0.2", "-o",
                 str(tmp_path / "m.json")]) == 2
    assert capsys.readouterr().err == (
        "flutterscope case: error: deck: expected a bulk data deck (BEGIN BULK and its "
        f"cards); found Nastran's printed output in {f06} (an f06: give it with --f06)\n")


def test_nastran_options_belong_to_case_nastran_only(tmp_path, capsys):
    assert main(["case", "bah", "--mach", "0.2", "-o", str(tmp_path / "m.json")]) == 2
    assert "--mach: expected only with `case nastran`" in capsys.readouterr().err
    assert main(["case", "nastran", "-o", str(tmp_path / "m.json")]) == 2
    assert "DECK: expected the Nastran bulk data file" in capsys.readouterr().err


def test_compare_f06_prints_both_flutter_points_and_draws_nastrans(imported, tmp_path, capsys):
    from flutterscope.files.modelfile import save_model

    path, plot = tmp_path / "bah.json", tmp_path / "compare.png"
    save_model(imported, path)
    f06 = str(DATA / "bah_plane_qhh.f06")
    assert main(["flutter", str(path), "--from", "30", "--to", "450", "--points", "30",
                 "--compare-f06", f06, "--plot", str(plot)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # Nastran's root named by the index of our mode it starts from, as our flutter mode is
    assert lines[0].endswith("mode 3 (m4_3.754Hz)")
    assert lines[1].startswith("nastran: velocity 394.026 m/s, frequency 19.9705 rad/s (3.1784 "
                               "Hz), mode 3 (its POINT 4); difference: velocity +0.")
    assert plot.read_bytes().startswith(b"\x89PNG")
    assert main(["flutter", str(path), "--json", "--compare-f06", f06]) == 0
    report = json.loads(capsys.readouterr().out)
    nastran = report["nastran"]
    assert nastran["velocity"] == pytest.approx(NASTRAN_VELOCITY, rel=1e-4)
    # rad/s and 0-based, as the rest of the document
    assert nastran["frequency"] == pytest.approx(2 * np.pi * NASTRAN_FREQUENCY_HZ, rel=1e-3)
    assert (nastran["mode"], nastran["point"]) == (report["flutter"]["mode"], 4)
    assert [mode["rigid_body"] for mode in report["modes"]] == [True, True] + [False] * 8
    # without --from/--to the sweep is Nastran's own: its FLFACT's 30 .. 450 m/s
    velocities = [point["velocity"] for point in report["points"]]
    assert (min(velocities), max(velocities)) == (30.0, 450.0)
    # a model without a Mach number, and a summary without the model's
    assert main(["flutter", "typical-section", "--compare-f06", f06]) == 2
    assert capsys.readouterr().err == ("flutterscope flutter: error: --compare-f06: expected "
                                       "a model with a Mach number (mach); found none\n")
    document = json.loads(path.read_text())
    document["mach"] = 0.5
    path.write_text(json.dumps(document))
    assert main(["flutter", str(path), "--compare-f06", f06]) == 2
    assert capsys.readouterr().err.endswith("found Mach 0, 0.2\n")
