"""The ISA troposphere and the flutter point matched to a flight at one of its altitudes."""

import json

import numpy as np
import pytest
from flutterscope.cli import main
from flutterscope.files.recording import analyze_recording
from flutterscope.model.atmosphere import isa_density
from flutterscope.online.settings import TrackerSettings

from tests.reference_systems import exact_velocity_sweep_flutter
from tests.service_runs import dimensional_section, section_run, write_run


@pytest.mark.parametrize(("altitude", "density"), [
    # ICAO Doc 7488/3 (ISO 2533) table, geopotential altitude: sea level, 1, 5 and 11 km
    (0.0, 1.2250), (1000.0, 1.1117), (5000.0, 0.73612), (11000.0, 0.36392)])
def test_the_isa_density_is_the_standards_table(altitude, density):
    assert isa_density(altitude) == pytest.approx(density, abs=6e-5)


@pytest.mark.parametrize("altitude", [-1.0, 11000.5, float("nan")])
def test_an_altitude_outside_the_troposphere_is_refused(altitude):
    with pytest.raises(ValueError, match=r"^altitude: expected "):
        isa_density(altitude)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The dimensional section's forced run at sea level, 78.6 m/s, recorded."""
    path = tmp_path_factory.mktemp("atmosphere") / "section.mcap"
    run = section_run()
    write_run(path, run)
    return run, path


def test_the_flutter_point_matched_to_an_altitude_is_the_exact_one_at_its_density(recording,
                                                                                 capsys):
    # Flown at 3 km, the section (incompressible: Jones' aerodynamics) flutters where the
    # velocity sweep at that altitude's density crosses, not at the run's sea-level density
    # nor along the run's velocity.
    run, path = recording
    density = isa_density(3000.0)
    exact = exact_velocity_sweep_flutter(dimensional_section(), density,
                                         10 * run.exact_flutter_dynamic_pressure)
    assert abs(exact / run.exact_flutter_dynamic_pressure - 1) > 0.01
    result = analyze_recording(path, settings=TrackerSettings(), altitude=3000.0)
    matched = result.matched
    assert matched.altitude == 3000.0 and matched.density == density
    assert matched.dynamic_pressure == pytest.approx(exact, rel=0.01)
    assert matched.velocity == pytest.approx(np.sqrt(2 * matched.dynamic_pressure / density),
                                             rel=1e-12)
    low, high = matched.interval
    assert low < matched.dynamic_pressure < high
    # analyze says it, and --json holds it
    assert main(["analyze", str(path), "--atmosphere", "altitude=3000"]) == 0
    captured = capsys.readouterr()
    assert (f"  flutter at ISA altitude 3000 m (rho = {density:.4g} kg/m^3, the velocity "
            f"varied): V = {matched.velocity:.4g} m/s, q = {matched.dynamic_pressure:.6g} Pa"
            in captured.out)
    assert "analyze: --atmosphere: the velocity sweep assumes the aerodynamics do not " \
           "change with Mach number" in captured.err
    assert main(["analyze", str(path), "--atmosphere", "altitude=3000", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["matched"]["dynamic_pressure"] == matched.dynamic_pressure
    assert set(document["matched"]) == {"altitude", "density", "velocity", "dynamic_pressure",
                                        "interval", "frequency", "mode"}


def test_an_atmosphere_needs_the_rational_model_and_an_altitude_of_the_troposphere(recording,
                                                                                   capsys):
    _, path = recording
    assert main(["analyze", str(path), "--atmosphere", "altitude=3000", "--model",
                 "mimo"]) == 2
    assert capsys.readouterr().err.splitlines()[-1].endswith(
        "--atmosphere: expected the rational model (a flight at another density needs lags "
        "in reduced frequency); found model 'mimo'")
    assert main(["analyze", str(path), "--atmosphere", "altitude=12000"]) == 2
    assert capsys.readouterr().err == (
        "flutterscope analyze: error: --atmosphere: expected altitude=ALT_M, a geopotential "
        "altitude in [0, 11000] m (the ISA troposphere); found 'altitude=12000'\n")
