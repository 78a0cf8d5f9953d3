"""Preparing and reading wingMotion cases: the dictionary reader on the installed tutorial,
the edits ``prepare`` makes, what ``read_case`` refuses, and the stop request on a real run."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from flutterscope.adapters.foamdict import FoamDictError, parse_foam_dict, read_foam_dict
from flutterscope.adapters.motion import multisine, signal_3211
from flutterscope.adapters.openfoam import STATE_FILE, read_case
from flutterscope.adapters.openfoam_setup import (
    TRANSIENT_CASE,
    OpenFoamError,
    find_tutorial,
    prepare_case,
    request_stop,
    start_solver,
)

from tests.openfoam_marks import requires_openfoam


def test_foam_dict_reader_resolves_references_and_nested_lists():
    entries = parse_foam_dict(
        """
        FoamFile { version 2.0; }  // header
        mass 22.9;
        orientation ( 1 0 0  0 1 0  0 0 1 );
        /* a block
           comment */
        #include "elsewhere"
        restraints { spring { stiffness 4000; reference $orientation; } }
        patches (wing);
        """
    )
    assert entries["mass"] == 22.9
    assert entries["restraints"]["spring"]["reference"] == [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    assert entries["patches"] == ["wing"]


def test_foam_dict_reader_names_an_undefined_reference():
    with pytest.raises(FoamDictError, match=r"reference \$missing names no entry"):
        parse_foam_dict("a $missing;")


@requires_openfoam
def test_tutorial_dynamic_mesh_dict_holds_the_documented_structure():
    motion = read_foam_dict(find_tutorial() / TRANSIENT_CASE / "constant/dynamicMeshDict")
    assert motion["mass"] == 22.9
    assert motion["restraints"]["verticalSpring"]["stiffness"] == 4000.0
    assert motion["restraints"]["axialSpring"]["referenceOrientation"] == motion["orientation"]


@requires_openfoam
def test_prepare_scales_the_springs_sets_the_density_and_a_fixed_step(tmp_path):
    case_dir = prepare_case(
        tmp_path / "case", stiffness_scale=30.0, rho_inf=0.5, end_time=0.1, mesh=False
    )
    case = read_case(case_dir)
    # tutorial: 4000 N/m and 700 N m/rad; the pitch stiffness adds the weight's pendulum
    # term m g . r = 22.9 * 9.81 * (0.0167 + 0.007) N m/rad
    pendulum = 22.9 * 9.81 * (0.01671895744 + 0.007)
    np.testing.assert_allclose(np.diag(case.stiffness), [120000.0, 21000.0 + pendulum])
    # the pitch inertia is carried to the centre of rotation (parallel axes)
    arm = np.array([0.4974612746 - 0.25, -0.01671895744 - 0.007])
    assert case.mass[1, 1] == pytest.approx(2.057121362 + 22.9 * arm @ arm)
    assert case.density == 0.5 and case.dynamic_pressure == pytest.approx(0.25 * 100.0**2)
    assert case.time_step == 1e-4
    assert case.reference_pitch == pytest.approx(-math.asin(0.09611129781))
    # the wing of the tutorial has a chord of about 1 m
    assert case.reference_length == pytest.approx(0.5, rel=0.02)


@requires_openfoam
def test_read_case_refuses_an_adjustable_time_step(tmp_path):
    case_dir = prepare_case(tmp_path / "case", mesh=False)
    controls = case_dir / "system/controlDict"
    controls.write_text(controls.read_text().replace("adjustTimeStep  no;", "adjustTimeStep  yes;"))
    with pytest.raises(OpenFoamError, match="adjustTimeStep is on; flutterscope needs a fixed"):
        read_case(case_dir)



@requires_openfoam
def test_read_case_refuses_a_plunge_spring_off_the_centre_and_names_its_anchor(tmp_path):
    case_dir = prepare_case(tmp_path / "case", mesh=False)
    motion = case_dir / "constant/dynamicMeshDict"
    text = motion.read_text()
    assert text.count("anchor          (0.25 0.007 0.125);") == 1
    motion.write_text(text.replace("anchor          (0.25 0.007 0.125);",
                                   "anchor          (0.25 0.5 0.125);"))
    with pytest.raises(FoamDictError, match=r"found anchor \[0\.25, 0\.5, 0\.125\], "):
        read_case(case_dir)

@requires_openfoam
def test_prepare_refuses_an_existing_folder_and_a_bad_scale(tmp_path):
    with pytest.raises(FileExistsError, match="exists; give a new folder"):
        prepare_case(tmp_path, mesh=False)
    with pytest.raises(ValueError, match="stiffness_scale: expected a finite number > 0; found -1"):
        prepare_case(tmp_path / "case", stiffness_scale=-1, mesh=False)


@requires_openfoam
def test_a_case_prepared_by_relative_path_runs_and_stops_on_request(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # as `flutterscope openfoam prepare wing` is used
    case_dir = prepare_case("wing", stiffness_scale=30.0, end_time=1.0)
    solver = start_solver(case_dir)
    try:
        state = case_dir / STATE_FILE
        deadline = time.monotonic() + 120
        while (not state.exists() or len(state.read_text().splitlines()) < 60) and (
            time.monotonic() < deadline
        ):
            time.sleep(0.2)
        request_stop(case_dir)
        assert solver.wait(timeout=120) == 0
    finally:
        if solver.poll() is None:
            solver.kill()
    written = [line for line in state.read_text().splitlines() if not line.startswith("#")]
    # stopped within moments of the request: far fewer than the 10000 steps to t = 1 s
    assert 50 < len(written) < 2000


@requires_openfoam
def test_prepare_moves_the_centre_of_rotation_and_scales_the_mass(tmp_path):
    case_dir = prepare_case(tmp_path / "case", rotation_centre=0.45, mass_scale=0.5,
                            stiffness=(60000.0, 7130.0), mesh=False)
    case = read_case(case_dir)
    np.testing.assert_allclose(case.centre_of_rotation, [0.45, 0.007, 0.125])
    # the centre of mass stays where the tutorial has it: parallel axes to the new centre
    arm = np.array([0.4974612746 - 0.45, -0.01671895744 - 0.007])
    np.testing.assert_allclose(np.diag(case.mass), [11.45, 0.5 * 2.057121362 + 11.45 * arm @ arm])
    pendulum = 11.45 * 9.81 * (0.01671895744 + 0.007)
    np.testing.assert_allclose(np.diag(case.stiffness), [60000.0, 7130.0 + pendulum])
    # the spring is still anchored at the centre (read_case refuses it otherwise), and the
    # initial pitch rate is the tutorial's: angular momentum over the pitch inertia
    motion = read_foam_dict(case_dir / "constant/dynamicMeshDict")
    tutorial = read_case(prepare_case(tmp_path / "tutorial", mesh=False))
    rate = motion["angularMomentum"][2] / case.mass[1, 1]
    assert rate == pytest.approx(-2.0 / tutorial.mass[1, 1], rel=1e-9)


@requires_openfoam
def test_a_forced_case_keeps_the_coupled_structure_and_moves_the_wing_along_its_table(tmp_path):
    coupled = read_case(prepare_case(tmp_path / "coupled", stiffness_scale=30.0, mesh=False))
    case_dir = prepare_case(tmp_path / "forced", stiffness_scale=30.0, motion="multisine",
                            end_time=0.05, mesh=False)
    case = read_case(case_dir)
    assert case.forced_motion and not coupled.forced_motion
    for name in ("mass", "damping", "stiffness", "centre_of_rotation"):
        np.testing.assert_array_equal(getattr(case, name), getattr(coupled, name))
    mesh_dict = read_foam_dict(case_dir / "constant/dynamicMeshDict")
    assert mesh_dict["motionSolver"] == "displacementLaplacian"
    wing = read_foam_dict(case_dir / "0.orig/pointDisplacement")["boundaryField"]["wing"]
    assert wing["type"] == "solidBodyMotionDisplacement"
    np.testing.assert_allclose(wing["CofG"], coupled.centre_of_rotation)
    controls = read_foam_dict(case_dir / "system/controlDict")["functions"]
    assert "sixDoFRigidBodyState" not in controls  # it would stop the solver after one step
    # the table OpenFOAM reads holds the motion flutterscope publishes, every step, in
    # degrees for the pitch, at rest until the motion starts
    lines = (case_dir / "constant/wingMotion.dat").read_text().splitlines()
    table = np.array([line.replace("(", " ").replace(")", " ").split()
                      for line in lines if "((" in line], dtype=float)
    np.testing.assert_allclose(np.diff(table[:, 0]), 1e-4, rtol=1e-9)
    assert table[-1, 0] >= 0.05
    q = case.motion.evaluate(table[:, 0])[0]
    np.testing.assert_allclose(table[:, 2], q[:, 0], rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(np.radians(table[:, 6]), q[:, 1], rtol=1e-10, atol=1e-15)
    assert np.all(q[table[:, 0] < case.motion.start_time] == 0.0)
    # the default amplitudes, the peaks over the run: 0.2 % of the chord and 0.3 deg
    run = case.motion.evaluate(np.arange(0.0, 0.05, 1e-6))[0]
    np.testing.assert_allclose(np.abs(run).max(axis=0),
                               [0.002 * 2 * case.reference_length, np.radians(0.3)], rtol=2e-3)


def test_multisine_lines_are_flat_interleaved_and_its_rates_are_exact():
    motion = multisine([1e-3, 5e-3], (20.0, 200.0), 0.3, start_time=0.01)
    plunge, pitch = motion.channels
    lines = np.sort(np.concatenate([plunge.frequencies, pitch.frequencies]))
    np.testing.assert_allclose(np.diff(lines), np.diff(lines)[0])  # evenly spaced over the band
    assert lines[0] == 20.0 and lines[-1] == 200.0
    assert not set(plunge.frequencies) & set(pitch.frequencies)
    assert np.ptp(plunge.amplitudes) == 0.0  # a flat spectrum
    time = np.arange(0.0, 0.3, 1e-6)
    q, qdot, qddot = motion.evaluate(time)
    # against central differences of q itself (O(h^2): 1e-6 s steps)
    np.testing.assert_allclose(qdot[1:-1], (q[2:] - q[:-2]) / 2e-6,
                               atol=1e-6 * np.abs(qdot).max())
    np.testing.assert_allclose(qddot[1:-1], (qdot[2:] - qdot[:-2]) / 2e-6,
                               atol=1e-5 * np.abs(qddot).max())
    np.testing.assert_allclose(np.abs(q).max(axis=0), [1e-3, 5e-3], rtol=1e-3)


def test_a_3211_moves_plunge_then_pitch_and_comes_back_to_rest():
    motion = signal_3211([1e-3, 5e-3], 80.0)
    time = np.arange(0.0, motion.end_time + 0.01, 1e-5)
    q, qdot, _ = motion.evaluate(time)
    unit = np.pi / 80.0
    plunge_moving = np.flatnonzero(np.abs(qdot[:, 0]) > 0)
    pitch_moving = np.flatnonzero(np.abs(qdot[:, 1]) > 0)
    assert time[plunge_moving[-1]] < time[pitch_moving[0]]  # one after the other
    assert time[plunge_moving[-1]] - time[plunge_moving[0]] == pytest.approx(7.25 * unit, rel=1e-3)
    # the plateaus: +a for 3 units, -a for 2, +a, -a for one each
    for level, at in ((1.0, 2.5), (-1.0, 5.0), (1.0, 6.5), (-1.0, 7.5)):
        assert q[np.searchsorted(time, at * unit), 0] == pytest.approx(level * 1e-3)
    np.testing.assert_array_equal(q[-1], 0.0)


@requires_openfoam
def test_attach_run_without_pimplefoam_on_the_path_is_one_line(tmp_path, capsys, monkeypatch):
    from flutterscope.cli import main

    case_dir = prepare_case(tmp_path / "case", mesh=False)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))  # no pimpleFoam there
    assert main(["attach", "openfoam", str(case_dir), "--run"]) == 2
    assert capsys.readouterr().err == ("flutterscope attach: error: pimpleFoam is not on "
                                       "PATH: is OpenFOAM installed?\n")


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--reference-length", "-1",
     "--reference-length: expected a finite number > 0 [m]; found -1.0"),
    ("--reference-length", "0", "--reference-length: expected a finite number > 0 [m]; found 0.0"),
    ("--reference-length", "nan",
     "--reference-length: expected a finite number > 0 [m]; found nan"),
    ("--idle-timeout", "0", "--idle-timeout: expected a finite number > 0 [s]; found 0.0"),
    ("--poll-interval", "inf", "--poll-interval: expected a finite number > 0 [s]; found inf"),
    ("--wait-for-subscriber", "-2",
     "--wait-for-subscriber: expected a finite number >= 0 [s]; found -2.0"),
])
def test_attach_openfoam_numeric_options_out_of_range_are_one_line_naming_the_option(
        tmp_path, capsys, option, value, message):
    # checked before the case is read or a solver started: DIR need not even exist
    from flutterscope.cli import main

    assert main(["attach", "openfoam", str(tmp_path / "no-case"), "--run", option, value]) == 2
    assert capsys.readouterr().err == f"flutterscope attach: error: {message}\n"


@requires_openfoam
@pytest.mark.parametrize(("options", "message"), [
    (["--rotation-centre", "5"], "--rotation-centre: expected a chordwise x on the wing, "
     "-7.607e-05 to 1.005 m (chord 1.005 m); found 5.0"),
    (["--end-time", "1e-5"], "--end-time: expected at least one --time-step (0.0001 s); found "
     "1e-05"),
    (["--motion", "multisine", "--motion-band", "100:10"],
     "--motion-band: expected LOW < HIGH [rad/s]; found 100:10"),
    (["--excitation", "ropes", "--excitation-band", "30:30"],
     "--excitation-band: expected LOW < HIGH [rad/s]; found 30:30"),
    (["--end-time", "inf"], "--end-time: expected a finite number > 0; found inf"),
    (["--motion", "3211", "--motion-band", "10:inf"],
     "--motion-band: expected two finite numbers > 0; found (10.0, inf)"),
])
def test_prepare_questions_a_centre_off_the_wing_a_run_under_one_step_and_a_reversed_band(
        tmp_path, capsys, options, message):
    # the tutorial's wing surface spans x = -7.6066e-05 .. 1.00488 m (its .obj's vertices)
    from flutterscope.cli import main

    case_dir = tmp_path / "case"
    assert main(["openfoam", "prepare", str(case_dir), "--no-mesh", *options]) == 2
    assert capsys.readouterr().err == f"flutterscope openfoam: error: {message}\n"
    assert not case_dir.exists()  # nothing left behind to refuse the next try


@requires_openfoam
@pytest.mark.parametrize("options", [{"motion": "multisine"}, {"excitation": "ropes"}])
def test_prepare_warns_when_a_multisine_run_is_shorter_than_its_lowest_lines_period(
        tmp_path, caplog, options):
    # band 30:200 rad/s: the lowest line's period is 2 pi / 30 = 0.2094 s; a run of 0.03 s
    # (0.02 s of it after a forced motion's 0.01 s rest) is warned about, one of 0.5 s not
    band = {"motion_band" if "motion" in options else "excitation_band": (30.0, 200.0)}
    prepare_case(tmp_path / "short", end_time=0.03, mesh=False, **options, **band)
    short = [record.getMessage() for record in caplog.records if record.levelname == "WARNING"
             and "lowest line" in record.getMessage()]
    assert len(short) == 1 and "(30 rad/s: 0.2094 s)" in short[0], short
    caplog.clear()
    prepare_case(tmp_path / "long", end_time=0.5, mesh=False, **options, **band)
    assert not [record for record in caplog.records if "lowest line" in record.getMessage()]


@requires_openfoam
def test_the_prepare_summary_gives_the_designed_frequencies_steps_and_motion(tmp_path):
    from flutterscope.cli.openfoam import case_summary

    case_dir = prepare_case(tmp_path / "case", rotation_centre=0.45, mass_scale=0.5,
                            stiffness=(60000.0, 7130.0), motion="multisine",
                            motion_band=(20.0, 250.0), motion_amplitude=(0.002, 0.3),
                            end_time=0.3, mesh=False)
    case = read_case(case_dir)
    lines = case_summary(case, 0.3)
    plunge = math.sqrt(60000.0 / case.mass[0, 0])  # the springs asked for, the case's mass
    assert f"uncoupled plunge {plunge:.4g} rad/s" in lines[0]
    assert "dt 0.0001 s to 0.3 s, 3000 steps" in lines[1]
    assert "peaks plunge 0.002 m, pitch 0.3 deg, lines 20-250 rad/s" in lines[2]


def symplectic_state_rows(acceleration: np.ndarray, dt: float, initial_pitch: float,
                          initial_rate: np.ndarray) -> list[str]:
    """Rows of sixDoFRigidBodyState.dat for a body moved by OpenFOAM's symplectic step
    (``sixDoFSolvers/symplectic/symplectic.C``: v* = v + dt/2 a_{k-1}, x += dt v*, a_k,
    v = v* + dt/2 a_k) under the given plunge and pitch ``acceleration`` (n_steps, 2),
    from rest at the origin (the pitch at ``initial_pitch``) with ``initial_rate``."""
    x, v, a = np.array([0.0, initial_pitch]), np.array(initial_rate, float), np.zeros(2)
    rows = []
    for k, a_k in enumerate(acceleration, start=1):
        v_star = v + 0.5 * dt * a
        x = x + dt * v_star
        a = a_k
        v = v_star + 0.5 * dt * a
        rows.append(f"{k * dt:.12g} (0 {x[0]:.12g} 0) (0 0 0) (0 0 {x[1]:.12g}) "
                    f"(0 {v[0]:.12g} 0) (0 0 {v[1]:.12g})")
    return rows


def test_a_symplectic_coupled_case_publishes_the_solvers_own_acceleration(tmp_path):
    # The acceleration the scheme applied comes back from q and q' alone (to the file's 12
    # digits), from the dictionary's initial pitch; a missing step drops the row after it
    # (its q'' would span two steps) and the next ones have q'' again.
    from flutterscope.adapters.openfoam import STATE_FILE, WingMotionCase, WingMotionSampler

    dt, pitch0 = 1e-4, -0.0962
    time = dt * np.arange(1, 41)
    acceleration = np.column_stack([3.0 * np.sin(70 * time), -20.0 * np.cos(80 * time)])
    rows = symplectic_state_rows(acceleration, dt, pitch0, [0.0, -0.1])
    del rows[20]  # step 21 lost
    state = tmp_path / STATE_FILE
    state.parent.mkdir(parents=True)
    state.write_text("# Time centreOfRotation centreOfMass rotation velocity omega\n"
                     + "\n".join(rows) + "\n")
    forces = tmp_path / "postProcessing/forces/0"
    forces.mkdir(parents=True)
    for name in ("force", "moment"):
        (forces / f"{name}.dat").write_text("".join(
            f"{t:.12g} (1 2 0) (0 0 0) (0 0 0)\n" for k, t in enumerate(time) if k != 20))
    case = WingMotionCase(
        modes=("plunge", "pitch"), mass=np.eye(2), damping=np.zeros((2, 2)),
        stiffness=np.eye(2), centre_of_rotation=np.zeros(3),
        plunge_direction=np.array([0.0, 1.0, 0.0]), reference_pitch=pitch0,
        moment_point=np.zeros(3), density=1.0, velocity=1.0, reference_length=1.0,
        time_step=dt, angle_unit="radians", forces_name="forces", steady_force=np.zeros(2),
        initial_q=np.zeros(2),
    )
    published = WingMotionSampler(tmp_path, case).poll()
    kept = [k for k in range(40) if k not in (20, 21)]  # step 22 follows the gap
    np.testing.assert_allclose([row.time for row in published], time[kept], rtol=1e-12)
    np.testing.assert_allclose([row.qddot for row in published], acceleration[kept],
                               rtol=0, atol=1e-6 * np.abs(acceleration).max())
    # without initial_q (another solver, or damping or relaxation of the acceleration): none
    rows = WingMotionSampler(tmp_path, replace(case, initial_q=None)).poll()
    assert len(rows) == 39 and all(row.qddot is None for row in rows)


@requires_openfoam
def test_read_case_derives_qddot_only_for_the_plain_symplectic_solver(tmp_path):
    case_dir = prepare_case(tmp_path / "case", mesh=False)
    np.testing.assert_array_equal(read_case(case_dir).initial_q, [0.0, 0.0])
    path = case_dir / "constant/dynamicMeshDict"
    text = path.read_text()
    path.write_text(text.replace("report          on;",
                                 "report          on;\naccelerationRelaxation 0.9;"))
    assert read_case(case_dir).initial_q is None
    path.write_text(text.replace("type symplectic;", "type Newmark;"))
    assert read_case(case_dir).initial_q is None
    forced_dir = prepare_case(tmp_path / "forced", motion="multisine", mesh=False)
    assert read_case(forced_dir).initial_q is None  # its q'' is the table's
