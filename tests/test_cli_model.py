"""The model-core commands end to end, in process: files written and read back."""

import json
import logging
import re

import numpy as np
import pytest
from flutterscope.cli import main
from flutterscope.files.cases import build_case
from flutterscope.files.modelfile import load_model

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_cases_lists_every_built_in_case_with_its_parameters(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    assert "typical-section:" in out and "bah:" in out
    assert "    mu = 20.0" in out and "    theodorsen = exact" in out


def test_case_writes_a_model_file_with_the_overrides(tmp_path, capsys):
    path = tmp_path / "section.json"
    assert main(["case", "typical-section", "--set", "mu=40", "--set", "b=2", "-o",
                 str(path)]) == 0
    model = load_model(path)
    assert model.reference_length == 2.0
    assert model.density == pytest.approx(1.0 / (3.141592653589793 * 40 * 4))


def test_case_with_a_bad_parameter_is_a_one_line_usage_error(tmp_path, capsys):
    assert main(["case", "typical-section", "--set", "mu=abc", "-o",
                 str(tmp_path / "x.json")]) == 2
    error = capsys.readouterr().err
    assert error == (
        "flutterscope case: error: parameter 'mu' of case 'typical-section': expected a "
        "number; found 'abc'\n"
    )


def test_flutter_json_has_the_issue_format_and_the_textbook_answer(capsys):
    assert main(["flutter", "typical-section", "--json", "--points", "40"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"method", "sweep", "damping", "modes", "flutter", "points"}
    assert (report["method"], report["sweep"], report["damping"]) == ("pk", "velocity", "zeta")
    assert report["modes"] == [{"name": "plunge_h", "rigid_body": False},
                               {"name": "pitch_theta", "rigid_body": False}]
    assert set(report["flutter"]) == {"velocity", "density", "dynamic_pressure", "frequency",
                                      "mode", "kind"}
    assert report["flutter"]["kind"] == "flutter"
    assert report["flutter"]["velocity"] == pytest.approx(2.184, rel=2e-3)
    assert len(report["points"]) == 40
    point = report["points"][-1]
    assert set(point) == {"velocity", "density", "dynamic_pressure", "modes"}
    assert set(point["modes"][0]) == {"frequency", "damping_ratio"}
    # Past flutter the pitch branch is unstable: negative damping ratio.
    assert point["modes"][report["flutter"]["mode"]]["damping_ratio"] < 0


def test_flutter_damping_g_is_minus_twice_the_damping_ratio_in_json_and_plot(tmp_path, capsys):
    from flutterscope.figures.diagram import flutter_diagram_figure
    from flutterscope.model.sweep import flutter_analysis

    options = ["flutter", "typical-section", "--json", "--points", "20"]
    assert main(options) == 0
    zeta = json.loads(capsys.readouterr().out)
    assert main([*options, "--damping", "g", "--plot", str(tmp_path / "vg.png")]) == 0
    g = json.loads(capsys.readouterr().out)
    assert g["damping"] == "g" and g["flutter"] == zeta["flutter"]
    for ours, theirs in zip(zeta["points"], g["points"], strict=True):
        for mode_zeta, mode_g in zip(ours["modes"], theirs["modes"], strict=True):
            assert set(mode_g) == {"frequency", "g"}
            assert mode_g["g"] == -2 * mode_zeta["damping_ratio"]
    # past flutter the flutter mode's g is positive: Nastran's sign, unstable
    assert g["points"][-1]["modes"][g["flutter"]["mode"]]["g"] > 0
    diagram = flutter_analysis(build_case("typical-section"), points=20)
    damping_axes = flutter_diagram_figure(diagram, damping="g").axes[0]
    for mode, line in enumerate(damping_axes.get_lines()[:2]):
        np.testing.assert_array_equal(line.get_ydata(), -2 * diagram.damping_ratio[:, mode])
    assert damping_axes.get_ylabel().startswith("structural damping g = -2 zeta")
    assert (tmp_path / "vg.png").read_bytes().startswith(PNG_SIGNATURE)


def test_flutter_density_sweep_in_state_space_finds_the_same_dynamic_pressure(capsys):
    assert main(["flutter", "typical-section", "--json"]) == 0
    pk = json.loads(capsys.readouterr().out)["flutter"]
    assert main(["flutter", "typical-section", "--json", "--method", "statespace",
                 "--sweep", "density", "--from", "0", "--to", "0.05", "--points", "30"]) == 0
    statespace = json.loads(capsys.readouterr().out)["flutter"]
    # Another velocity, so another reduced frequency: only roughly the same pressure.
    assert statespace["dynamic_pressure"] == pytest.approx(pk["dynamic_pressure"], rel=0.1)
    assert statespace["velocity"] == 2.0  # the model's own velocity


def test_flutter_without_a_crossing_in_range_reports_null(capsys):
    assert main(["flutter", "typical-section", "--json", "--from", "0.5", "--to", "1.5",
                 "--points", "10"]) == 0
    assert json.loads(capsys.readouterr().out)["flutter"] is None


def test_flutter_plot_is_written(tmp_path, capsys):
    path = tmp_path / "diagram.png"
    assert main(["flutter", "typical-section", "--points", "30", "--plot", str(path)]) == 0
    assert path.read_bytes().startswith(PNG_SIGNATURE)
    out = capsys.readouterr().out
    assert "flutter: velocity 2.18" in out
    # the flutter mode by index and name: the section's pitch mode (omega/omega_theta 0.649)
    assert re.search(r"\(0\.103\d+ Hz\), mode 1 \(pitch_theta\)$", out.splitlines()[0])


def test_bad_model_file_is_a_one_line_error_naming_the_field(tmp_path, capsys):
    path = tmp_path / "bad.json"
    assert main(["case", "typical-section", "-o", str(path)]) == 0
    document = json.loads(path.read_text())
    document["gaf"]["real"][3] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    path.write_text(json.dumps(document))
    capsys.readouterr()
    assert main(["flutter", str(path)]) == 2
    assert capsys.readouterr().err == (
        "flutterscope flutter: error: gaf.real[3]: expected a 2x2 matrix; found 2x3\n"
    )


def test_unknown_model_and_half_bounds_are_usage_errors(capsys):
    assert main(["flutter", "no-such-thing"]) == 2
    assert "neither a model file nor a built-in case" in capsys.readouterr().err
    assert main(["flutter", "typical-section", "--from", "1"]) == 2
    assert "--from and --to go together" in capsys.readouterr().err
    assert main(["flutter", "typical-section", "--from", "3", "--to", "1"]) == 2
    assert capsys.readouterr().err.endswith(
        "error: --to: expected a sweep end above its start 3.0; found 1.0\n")


def test_rfa_prints_the_error_table_and_plots_every_element(tmp_path, capsys):
    path = tmp_path / "fit.png"
    assert main(["rfa", "typical-section", "--method", "pade", "--plot", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("pade fit, 8 aerodynamic states")
    assert "largest" in out
    assert path.read_bytes().startswith(PNG_SIGNATURE)



def test_rfa_of_bah_shows_the_flutter_range_first_and_the_elements_without_aerodynamics_apart(
        capsys, caplog):
    from flutterscope.figures.rfa import rational_fit_figure
    from flutterscope.model.aeroelastic import select_modes
    from flutterscope.model.sweep import FitOptions, rational_fit

    with caplog.at_level(logging.WARNING):
        assert main(["rfa", "bah"]) == 0
    # the fit's internal flutter-matching sweeps (to 3x the velocity) are no user's warning
    assert not caplog.records
    lines = capsys.readouterr().out.splitlines()
    assert "error per element for k <= 1" in lines[0]
    assert "-: no aerodynamics" in lines[0]
    # bah's modes 4 and 9 have none: their rows and columns are "-", the others numbers
    rows = [line.replace("[", " ").replace("]", " ").split() for line in lines[1:11]]
    blank = {(i, j) for i, row in enumerate(rows) for j, item in enumerate(row) if item == "-"}
    assert blank == {(i, j) for i in range(10) for j in range(10) if 4 in (i, j) or 9 in (i, j)}
    values = [float(item) for row in rows for item in row if item != "-"]
    largest, median = (float(part.split()[1]) for part in lines[11].split(", "))
    # over the elements with aerodynamics (of the table's 3-digit values: to 3 digits)
    assert (largest, median) == pytest.approx((max(values), np.median(values)), rel=5e-3)
    assert max(values) < 0.02  # the whole table's 965 % is not the headline
    assert lines[12].startswith("relative error per element over the whole table, k 0.001 .. 10")
    # the figure (of modes 2-4: a 100-panel one takes long to lay out): panels of the k <= 1
    # error, none drawn for mode 4's elements, which have no aerodynamics
    model = select_modes(build_case("bah"), [2, 3, 4])
    fit, _ = rational_fit(model, FitOptions(lags=(0.2, 0.6), match=None))
    panels = np.array(rational_fit_figure(fit).axes).reshape(3, 3)
    assert not panels[2, 0].get_lines() and panels[2, 0].get_title() == "Q[2, 0]"
    assert panels[0, 0].get_title() == f"Q[0, 0]  err {fit.flutter_range_error[0, 0]:.1e}"
    # the y axis spans the values up to k = 2, not the k = 10 point's
    low, high = panels[0, 0].get_ylim()
    assert high - low < np.ptp(fit.tabulated[:, 0, 0].real)


def test_rfa_takes_lag_roots_typed_as_sim_and_watch_type_lists(capsys):
    # two roots on the typical section's two modes: 2 x 2 aerodynamic states
    assert main(["rfa", "typical-section", "--lags", "0.0455,0.3"]) == 0
    assert capsys.readouterr().out.startswith("roger fit, 4 aerodynamic states")
    assert main(["rfa", "typical-section", "--lags", "0.1,fast"]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "--lags: expected comma-separated numbers (Roger lag roots [-]); found '0.1,fast'")


def test_rfa_set_on_a_case_fits_the_model_file_written_with_the_same_set(tmp_path, capsys):
    path = tmp_path / "forward.json"
    assert main(["case", "typical-section", "--set", "a=-0.4", "-o", str(path)]) == 0
    capsys.readouterr()
    assert main(["rfa", str(path)]) == 0
    from_file = capsys.readouterr().out
    assert main(["rfa", "typical-section", "--set", "a=-0.4"]) == 0
    assert capsys.readouterr().out == from_file
    assert main(["rfa", "typical-section"]) == 0
    assert capsys.readouterr().out != from_file  # the elastic axis moves Q(ik)
    assert main(["rfa", str(path), "--set", "a=-0.4"]) == 2
    assert "--set applies to built-in cases" in capsys.readouterr().err


def test_flutter_set_on_a_case_gives_the_model_file_written_with_the_same_set(tmp_path, capsys):
    path = tmp_path / "heavy.json"
    assert main(["case", "typical-section", "--set", "mu=40", "-o", str(path)]) == 0
    capsys.readouterr()
    assert main(["flutter", str(path), "--json", "--points", "30"]) == 0
    from_file = json.loads(capsys.readouterr().out)["flutter"]
    assert main(["flutter", "typical-section", "--set", "mu=40", "--json", "--points", "30"]) == 0
    from_case = json.loads(capsys.readouterr().out)["flutter"]
    assert main(["flutter", "typical-section", "--json", "--points", "30"]) == 0
    default = json.loads(capsys.readouterr().out)["flutter"]
    assert from_case == from_file
    assert from_case["velocity"] != pytest.approx(default["velocity"], rel=1e-3)


@pytest.mark.parametrize("command", [["flutter"], ["sim", "--dynamic-pressure", "1",
                                                   "--record", "x.mcap"]])
def test_set_is_checked_alike_by_every_command_that_takes_a_model(command, tmp_path, capsys):
    path = tmp_path / "section.json"
    assert main(["case", "typical-section", "-o", str(path)]) == 0
    capsys.readouterr()
    name, *options = command
    assert main([name, str(path), "--set", "mu=40", *options]) == 2
    assert "--set applies to built-in cases, not to model files" in capsys.readouterr().err
    assert main([name, "typical-section", "--set", "mu", *options]) == 2
    assert "--set: expected KEY=VALUE; found 'mu'" in capsys.readouterr().err
    assert main([name, "typical-section", "--set", "nu=1", *options]) == 2
    assert "case 'typical-section' has no parameter 'nu'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("command", "failing_computation"),
    [(["flutter", "typical-section"], ["--from", "-1", "--to", "1"]),
     (["rfa", "typical-section", "--method", "pade"], ["--denominator-order", "9"])],
    ids=["flutter", "rfa"],
)
@pytest.mark.parametrize(
    ("plot", "message"),
    [("missing/diagram.png", "folder 'missing' does not exist"),
     ("diagram", "expected a file name ending in one of "),
     ("diagram.xyz", "expected a file name ending in one of "),
     (".", "expected a file name ending in one of ")],
    ids=["no-folder", "no-suffix", "unknown-suffix", "a-folder"],
)
def test_a_bad_plot_path_is_a_usage_error_before_anything_is_computed(
        command, failing_computation, plot, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # the computation would fail with its own message: the path is checked before it
    assert main([*command, *failing_computation, "--plot", plot]) == 2
    error = capsys.readouterr().err
    assert error.startswith(f"flutterscope {command[0]}: error: --plot {plot!r}: {message}")
    assert error.count("\n") == 1
    assert list(tmp_path.iterdir()) == []  # matplotlib wrote no diagram.png either


@pytest.mark.parametrize(("options", "message"), [
    (["--denominator-order", "3"], "--denominator-order: expected only with --method pade; "
     "found --method roger"),
    (["--method", "pade", "--denominator-order", "5"],
     "--denominator-order: expected an integer in [1, 3]; found 5"),
    (["--method", "pade", "--numerator-order", "9"],
     "--numerator-order: expected an integer in [0, --denominator-order + 2 = 4]; found 9")],
    ids=["not-pade", "denominator", "numerator"])
def test_a_bad_fit_order_names_its_option(options, message, capsys):
    assert main(["rfa", "typical-section", *options]) == 2
    assert capsys.readouterr().err == f"flutterscope rfa: error: {message}\n"


def test_case_refuses_to_write_json_into_a_file_named_otherwise(tmp_path, capsys):
    path = tmp_path / "x.yaml"
    assert main(["case", "typical-section", "-o", str(path)]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope case: error: -o {str(path)!r}: expected a file name ending in .json (a "
        "model file is JSON); found '.yaml'\n")
    assert not path.exists()


def test_case_to_a_folder_that_does_not_exist_is_a_one_line_usage_error(tmp_path, capsys):
    path = tmp_path / "missing" / "model.json"
    assert main(["case", "typical-section", "-o", str(path)]) == 2
    assert capsys.readouterr().err == (
        f"flutterscope case: error: -o {str(path)!r}: folder {str(path.parent)!r} does not "
        "exist\n"
    )


def test_modes_option_keeps_the_elastic_modes_and_refuses_unknown_ones(capsys):
    assert main(["rfa", "bah", "--modes", "elastic", "--match", "none"]) == 0
    out = capsys.readouterr().out
    assert "40 aerodynamic states" not in out and "32 aerodynamic states" in out  # 8 x 4
    assert main(["rfa", "bah", "--modes", "2,11"]) == 2
    assert "--modes: expected distinct modes of the 10 of the model (0..9); found '2,11'" in (
        capsys.readouterr().err)
    assert main(["rfa", "bah", "--match", "soon"]) == 2
    assert "--match: expected flutter, none or a reduced frequency [-]; found 'soon'" in (
        capsys.readouterr().err)


def test_flutter_says_divergence_for_a_static_instability(capsys):
    # Elastic axis 0.7 b behind the quarter chord: quasi-steady divergence at
    # K_theta / (2 pi 2b b 0.7) = 0.02728 Pa, V = sqrt(2 q_D / rho) = 1.852 m/s, before flutter.
    assert main(["flutter", "typical-section", "--set", "a=0.2", "--set", "e=0.1",
                 "--points", "40"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("divergence: velocity ")
    velocity = float(re.search(r"velocity (\S+) m/s", line).group(1))
    textbook = np.sqrt(2 * 0.24 / (2 * np.pi * 2 * 0.7) / (1 / (20 * np.pi)))
    assert velocity == pytest.approx(textbook, rel=2e-3)
    assert main(["flutter", "typical-section", "--set", "a=0.2", "--set", "e=0.1",
                 "--points", "40", "--json"]) == 0
    flutter = json.loads(capsys.readouterr().out)["flutter"]
    assert (flutter["kind"], flutter["frequency"]) == ("divergence", 0.0)
    assert flutter["velocity"] == pytest.approx(textbook, rel=2e-3)
    assert flutter["velocity"] == pytest.approx(velocity, rel=1e-5)  # the line has 6 digits


def test_a_sections_name_says_which_aerodynamics_in_words(tmp_path, capsys):
    # the name is what `info` prints of a run's model
    for value, words in (("jones", "Jones' approximation of Theodorsen's function"),
                         ("exact", "Theodorsen's function")):
        path = tmp_path / f"{value}.json"
        assert main(["case", "wing-section", "--set", f"theodorsen={value}", "-o",
                     str(path)]) == 0
        assert load_model(path).name.endswith(f"at 94.25 m/s, {words}")
    capsys.readouterr()


@pytest.mark.parametrize("option", [["--lags", "0.1,0.3"], ["--n-lags", "3"],
                                    ["--fit", "minimum-state"], ["--match", "none"]])
def test_a_fit_option_with_p_k_is_refused_not_ignored(option, capsys):
    # p-k solves on the table itself: a fit's option would change nothing it computes
    assert main(["flutter", "typical-section", *option]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (f"flutterscope flutter: error: {option[0]}: expected only with --method "
                    "statespace (p-k solves on the table, no rational fit); found it with "
                    "--method pk")
    assert main(["flutter", "typical-section", "--method", "statespace", *option]) == 0
