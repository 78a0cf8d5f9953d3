"""Acceptance: a real OpenFOAM wingMotion run, attached live, identified by the service.

One module fixture prepares a small case (stiffer springs: ~12 Hz modes), starts the
service (``WatchService``) on a loopback router, and runs ``flutterscope attach openfoam
DIR --run --publish --record`` as a separate process, which starts pimpleFoam itself and
follows its files while it writes them. About three minutes on one core. A second one does
the same with a short forced-motion run of the same wing (``prepare --motion multisine``):
its force model, identified open loop, must predict the coupled run's modes. About one
more minute. A third, a short coupled run with the ropes' excitation (``prepare
--excitation ropes``), must publish the force the ropes applied, as OpenFOAM's own log
reports it, and close the solver's equation of motion with it. About one more minute.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from flutterscope.adapters.foamdict import read_foam_dict
from flutterscope.adapters.openfoam import STATE_FILE, WingMotionSampler, read_case
from flutterscope.adapters.openfoam_setup import prepare_case
from flutterscope.adapters.tail import TailSampler
from flutterscope.adapters.tailmap import tail_map_from_dict
from flutterscope.files.recording import read_recording
from flutterscope.ident.siso import matrix_pencil
from flutterscope.live.service import WatchService
from flutterscope.wire.session import free_port, open_session

from tests.openfoam_marks import requires_openfoam

pytestmark = requires_openfoam

END_TIME = 0.25  # > 2 periods of the slower mode (72 rad/s: 0.087 s)
STIFFNESS_SCALE = 30.0
TRANSIENT = 0.02  # the impulsive start of the mesh motion [s]
FORCED_END_TIME = 0.1  # 0.01 s of rest, then 0.09 s of motion: ~1 period of the modes
FORCED_BAND = (40.0, 240.0)  # [rad/s]
ROPES_END_TIME = 0.1  # ~1 period of the modes' beat: the excitation makes it informative


def read_openfoam_rows(path: Path) -> np.ndarray:
    """The file's numbers, parsed here independently of the adapter."""
    lines = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return np.array([line.replace("(", " ").replace(")", " ").split() for line in lines], float)


def run_attach(command: list[str], timeout: float = 900.0) -> subprocess.CompletedProcess:
    """``command`` run to its end; past ``timeout`` [s] (a guard, not a measurement) it gets
    SIGTERM, on which attach stops its solver (a SIGKILL, subprocess.run's way, would leave
    pimpleFoam running on after the test)."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        stdout, stderr = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.terminate()
        stdout, stderr = process.communicate(timeout=60)
        pytest.fail(f"attach did not end within {timeout:g} s: {stderr[-2000:]}")
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr)


def attached(case_dir: Path, run_id: str) -> SimpleNamespace:
    """``flutterscope attach openfoam DIR --run --publish --record`` with a live service on
    a loopback router: the recorded samples, predictions and infos."""
    recording = case_dir.parent / f"{run_id}.mcap"
    port = free_port()
    command = [
        str(Path(sys.executable).with_name("flutterscope")),
        "attach", "openfoam", str(case_dir), "--run", "--publish", "--record", str(recording),
        "--run-id", run_id, "--zenoh-role", "client", "--zenoh-port", str(port),
    ]  # fmt: skip
    with open_session(role="router", port=port) as session:
        with WatchService(session, stop_when="never") as service:
            stop = threading.Event()
            thread = threading.Thread(target=service.run, args=(stop,), daemon=True)
            thread.start()
            try:
                completed = run_attach(command)
            finally:
                stop.set()
                thread.join(timeout=60)
    assert completed.returncode == 0, completed.stderr[-2000:]
    messages = list(read_recording(recording))
    return SimpleNamespace(
        case_dir=case_dir,
        stderr=completed.stderr,
        samples=[m.message for m in messages if m.channel == "sample"],
        predictions=[m.message for m in messages if m.channel == "prediction"],
        infos=[m.message for m in messages if m.channel == "info"],
    )


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("wingmotion")
    case_dir = prepare_case(root / "case", stiffness_scale=STIFFNESS_SCALE, end_time=END_TIME)
    return attached(case_dir, "wing")


@pytest.fixture(scope="module")
def forced_run(tmp_path_factory):
    """A short forced-motion run of the same wing and structure (a multisine above the
    default band's low end: the run is only a few periods of the modes long)."""
    root = tmp_path_factory.mktemp("wingforced")
    case_dir = prepare_case(root / "case", stiffness_scale=STIFFNESS_SCALE,
                            end_time=FORCED_END_TIME, motion="multisine",
                            motion_band=FORCED_BAND)
    return attached(case_dir, "wing-forced")


@pytest.fixture(scope="module")
def ropes_run(tmp_path_factory):
    """A short coupled run of the same wing and structure with the ropes' excitation."""
    root = tmp_path_factory.mktemp("wingropes")
    case_dir = prepare_case(root / "case", stiffness_scale=STIFFNESS_SCALE,
                            end_time=ROPES_END_TIME, excitation="ropes",
                            excitation_band=FORCED_BAND)
    return attached(case_dir, "wing-ropes")


def coupled_pencil(live_run):
    """Matrix pencil of the coupled run's plunge rate: both modes, no equilibrium offset.

    Its rate, not the plunge: the motion is about an equilibrium offset (weight, steady
    lift) that differentiation removes exactly, and the poles stay the same. Every 5th
    step: 0.5 ms, still 160 samples per period."""
    time = np.array([sample.time for sample in live_run.samples])
    plunge_rate = np.array([sample.qdot[0] for sample in live_run.samples])
    return matrix_pencil(plunge_rate[time > TRANSIENT][::5], 5e-4, 2)


def test_every_time_step_the_solver_wrote_is_published_once_and_in_order(live_run):
    written = read_openfoam_rows(live_run.case_dir / STATE_FILE)[:, 0]
    assert written.size == round(END_TIME / 1e-4)
    steps = [sample.step for sample in live_run.samples]
    assert steps == list(range(written.size))
    np.testing.assert_allclose([sample.time for sample in live_run.samples], written, rtol=1e-12)


def test_run_info_carries_the_structure_and_free_stream_of_the_case(live_run):
    (info,) = live_run.infos
    assert list(info.modes) == ["plunge", "pitch"]
    assert info.dt == pytest.approx(1e-4)
    # the tutorial: 100 m/s, rhoInf 1; springs 4000 N/m and 700 N m/rad, scaled
    assert info.dynamic_pressure == pytest.approx(0.5 * 1.0 * 100.0**2)
    assert info.stiffness[0] == pytest.approx(4000.0 * STIFFNESS_SCALE)
    assert info.mass[0] == pytest.approx(22.9)


def test_current_frequencies_match_a_matrix_pencil_fit_of_the_recorded_motion(live_run):
    reference = coupled_pencil(live_run).frequency
    identified = [p for p in live_run.predictions if p.identifiable]
    assert identified, [p.reason for p in live_run.predictions]
    current = np.sort(np.asarray(identified[-1].current_frequency))
    np.testing.assert_allclose(current, reference, rtol=0.03)
    # the two modes are distinct (plunge ~72, pitch ~78 rad/s): both were excited
    assert reference[1] / reference[0] > 1.03


def test_a_prediction_at_other_dynamic_pressures_is_published(live_run):
    prediction = [p for p in live_run.predictions if p.identifiable][-1]
    n_points = len(prediction.dynamic_pressure)
    assert n_points > 2 and prediction.n_modes == 2
    assert len(prediction.damping_ratio) == n_points * 2
    assert np.all(np.isfinite(prediction.damping_ratio))


def test_structure_from_dynamic_mesh_dict_reproduces_the_solvers_motion(live_run):
    # The solver integrates M qddot + D qdot + K q = f_{k-1} + weight (explicit coupling);
    # with the structure read from the case the residual is constant to 2e-3 of f's spread.
    case = read_case(live_run.case_dir)
    rows = WingMotionSampler(live_run.case_dir, case).poll()
    q = np.array([row.q for row in rows])
    qdot = np.array([row.qdot for row in rows])
    force = np.array([row.force for row in rows]) + case.steady_force
    qddot = np.gradient(qdot, case.time_step, axis=0)
    residual = qddot @ case.mass.T + qdot @ case.damping.T + q @ case.stiffness.T
    residual[1:] -= force[:-1]
    spread = force[100:].std(axis=0)
    assert np.all(residual[100:-2].std(axis=0) < 2e-3 * spread)
    # a diagonal-free (coupled) mass matrix would not: the check can fail
    coupled = case.mass.copy()
    coupled[0, 1] = coupled[1, 0] = 22.9 * 0.2475
    residual_coupled = qddot @ coupled.T + qdot @ case.damping.T + q @ case.stiffness.T
    residual_coupled[1:] -= force[:-1]
    assert residual_coupled[100:-2, 0].std() > 10 * spread[0]


def test_openfoam_tail_preset_reads_the_same_steps_as_the_openfoam_adapter(live_run):
    case = read_case(live_run.case_dir)
    state_path = live_run.case_dir / STATE_FILE
    document = {
        "preset": "openfoam",
        "offsets": {
            "q": [case.centre_of_rotation[1], case.reference_pitch],
            "force": case.steady_force.tolist(),
        },
        "run": {"dynamic_pressure": 5000.0, "velocity": 100.0, "density": 1.0,
                "reference_length": 0.5},
        "structure": {name: getattr(case, name).tolist()
                      for name in ("mass", "damping", "stiffness")},
    }  # fmt: skip
    tail_map = tail_map_from_dict(document)
    paths = {
        name: state_path.parent / spec.path if spec.path else state_path
        for name, spec in tail_map.files.items()
    }
    tail_rows = TailSampler(tail_map, paths).poll()
    adapter_rows = WingMotionSampler(live_run.case_dir, case).poll()
    assert len(tail_rows) == len(adapter_rows) == round(END_TIME / 1e-4)
    for name in ("q", "qdot"):
        np.testing.assert_allclose(
            [getattr(row, name) for row in tail_rows],
            [getattr(row, name) for row in adapter_rows],
            rtol=1e-9,
            atol=1e-12,
        )
    tail_force = np.array([row.force for row in tail_rows])
    adapter_force = np.array([row.force for row in adapter_rows])
    np.testing.assert_allclose(tail_force[:, 0], adapter_force[:, 0], rtol=1e-12)
    # the preset's moment is about the fixed CofR; the adapter's about the moving centre
    # of rotation: they differ by plunge * F_x, well under 1 % of the moment's spread
    difference = np.abs(tail_force[:, 1] - adapter_force[:, 1])
    assert 0 < difference[100:].max() < 0.01 * adapter_force[100:, 1].std()


def test_a_finished_case_recorded_afterwards_holds_the_same_samples(live_run, tmp_path):
    # Without --publish the adapter writes the MCAP itself; no session, no service.
    recording = tmp_path / "again.mcap"
    command = [
        str(Path(sys.executable).with_name("flutterscope")), "attach", "openfoam",
        str(live_run.case_dir), "--run-id", "wing", "--record", str(recording),
        "--idle-timeout", "0.5",
    ]  # fmt: skip
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    again = [m.message for m in read_recording(recording) if m.channel == "sample"]
    assert [sample.SerializeToString() for sample in again] == [
        sample.SerializeToString() for sample in live_run.samples
    ]


def test_a_forced_run_carries_the_coupled_structure_and_says_it_is_forced(forced_run, live_run):
    (info,) = forced_run.infos
    (coupled,) = live_run.infos
    assert info.forced_motion and not coupled.forced_motion
    for name in ("mass", "damping", "stiffness"):
        assert list(getattr(info, name)) == list(getattr(coupled, name))
    assert "prescribed motion" in info.source


def test_every_step_of_the_forced_run_is_published_with_the_tables_motion(forced_run):
    written = read_openfoam_rows(forced_run.case_dir / "postProcessing/forces/0/force.dat")
    assert [sample.step for sample in forced_run.samples] == list(range(len(written)))
    # the motion OpenFOAM read: the table, parsed here (rows "(t ((0 h 0) (0 0 deg)))")
    lines = (forced_run.case_dir / "constant/wingMotion.dat").read_text().splitlines()
    table = np.array([line.replace("(", " ").replace(")", " ").split()
                      for line in lines if "((" in line], dtype=float)
    plunge = np.interp(written[:, 0], table[:, 0], table[:, 2])
    pitch = np.radians(np.interp(written[:, 0], table[:, 0], table[:, 6]))
    published = np.array([sample.q for sample in forced_run.samples])
    np.testing.assert_allclose(published[:, 0], plunge, atol=1e-9 * np.abs(plunge).max())
    np.testing.assert_allclose(published[:, 1], pitch, atol=1e-9 * np.abs(pitch).max())
    assert all(len(sample.qddot) == 2 for sample in forced_run.samples)


def test_the_wings_mesh_followed_the_table(forced_run):
    # the wing's area-averaged displacement (a function object) is plunge + lever * pitch
    displacement = read_openfoam_rows(
        forced_run.case_dir / "postProcessing/wingDisplacement/0/surfaceFieldValue.dat")
    q = np.array([sample.q for sample in forced_run.samples])
    (gain, lever), *_ = np.linalg.lstsq(q, displacement[:, 2], rcond=None)
    residual = displacement[:, 2] - q @ [gain, lever]
    assert gain == pytest.approx(1.0, abs=1e-3)
    assert 0.0 < lever < 1.0  # the wing's centroid is aft of the centre of rotation [m]
    assert np.abs(residual).max() < 1e-3 * np.abs(displacement[:, 2]).max()


def test_a_short_forced_run_predicts_the_coupled_runs_modes_within_3_percent(forced_run,
                                                                            live_run):
    identified = [p for p in forced_run.predictions if p.identifiable]
    assert identified, [p.reason for p in forced_run.predictions]
    latest = identified[-1]
    assert len(latest.dynamic_pressure) > 2 and np.all(np.isfinite(latest.damping_ratio))
    # the forced run never saw the structure: its current modes are the prediction at its
    # own dynamic pressure, against a matrix pencil of the coupled CFD run
    reference = coupled_pencil(live_run).frequency
    np.testing.assert_allclose(np.sort(latest.current_frequency), reference, rtol=0.03)


def logged_rope_forces(case_dir: Path) -> dict[str, np.ndarray]:
    """Each rope's force as OpenFOAM's log reports it (``report on``: a line ``Restraint
    NAME: t Fx Fy Fz stretch`` per rope and step), ``name -> shape (n_steps, 4)``."""
    rows: dict[str, list] = {}
    for line in (case_dir / "log.pimpleFoam").read_text().splitlines():
        if line.startswith("Restraint rope"):
            name, values = line[len("Restraint "):].split(":")
            rows.setdefault(name, []).append([float(value) for value in values.split()[:4]])
    return {name: np.array(values) for name, values in rows.items()}


def test_the_ropes_run_publishes_the_force_openfoam_says_the_ropes_applied(ropes_run):
    samples = ropes_run.samples
    assert [sample.step for sample in samples] == list(range(round(ROPES_END_TIME / 1e-4)))
    assert all(len(sample.excitation) == 2 for sample in samples)
    logged = logged_rope_forces(ropes_run.case_dir)
    assert len(logged) == 4
    # the ropes' geometry and stiffness, from the dictionary (k = m wn^2, numberOfChains 1)
    motion = read_foam_dict(ropes_run.case_dir / "constant/dynamicMeshDict")
    centre = np.array(motion["constraints"]["yLine"]["centreOfRotation"])
    q = np.array([sample.q for sample in samples])
    time = np.array([sample.time for sample in samples])
    applied = np.zeros((len(samples), 2))
    added = np.zeros((2, 2))
    for name, rows in logged.items():
        entry = motion["restraints"][name]
        np.testing.assert_allclose(rows[:, 0], time, atol=1e-9)  # one line per step
        arm = np.array(entry["refAttachmentPt"]) - centre
        assert arm[1] == 0.0  # on the chord line through the centre: no pre-tension moment
        rope_stiffness = motion["mass"] * entry["wn"] ** 2
        added += rope_stiffness * np.array([[1.0, arm[0]], [arm[0], arm[0] ** 2]])
        # generalized: the lift, and the moment of the force at the turned arm
        arm_now = arm[0] * np.column_stack([np.cos(q[:, 1]), np.sin(q[:, 1])])
        applied[:, 0] += rows[:, 2]
        applied[:, 1] += arm_now[:, 0] * rows[:, 2] - arm_now[:, 1] * rows[:, 1]
    excitation = np.array([sample.excitation for sample in samples])
    # e = f_ropes + K_ropes q; the log's 12 digits of each rope's ~1e3 N tension
    np.testing.assert_allclose(excitation, applied + q @ added.T,
                               atol=1e-6 * np.abs(excitation).max())
    assert np.all(np.abs(excitation[10:]).max(axis=0) > 0.3 * np.abs(excitation).max(axis=0))
    (info,) = ropes_run.infos  # the ropes' stiffness is in the structure, the springs' too
    assert info.stiffness[0] == pytest.approx(4000.0 * STIFFNESS_SCALE)


def test_the_ropes_force_closes_the_solvers_equation_of_motion(ropes_run):
    # The symplectic solver: q_k = q_{k-1} + dt v*_k, v_k = v*_k + dt/2 qddot_k with
    # M qddot_k = f_{k-1} + e_k - K q_k - D v*_k + weight, K the springs' and the ropes'.
    # The adapter publishes that qddot_k (from q_0 = 0, the dictionary's state): the
    # equation, with OpenFOAM's own structure and logged rope forces, checks it.
    case = read_case(ropes_run.case_dir)
    sampler = WingMotionSampler(ropes_run.case_dir, case)
    rows = sampler.poll()
    q, qdot, qddot, force, excitation = (
        np.array([getattr(row, name) for row in rows])
        for name in ("q", "qdot", "qddot", "force", "excitation"))
    np.testing.assert_array_equal(qddot, [sample.qddot for sample in ropes_run.samples])
    force = force + case.steady_force + sampler.rest_force_
    half_step = np.diff(q, axis=0, prepend=np.zeros((1, 2))) / case.time_step  # from q_0 = 0
    residual = qddot @ case.mass.T + half_step @ case.damping.T + q @ case.stiffness.T
    residual[1:] -= force[:-1]
    # the weight's moment about the centre of rotation beyond its linear part (K holds
    # that): second order in the pitch, 1e-3 of the moment's spread at the kick's swing
    motion = read_foam_dict(ropes_run.case_dir / "constant/dynamicMeshDict")
    arm = np.array(motion["centreOfMass"]) - case.centre_of_rotation
    weight = motion["mass"] * np.array(motion["g"])
    turned = q[:, 1] + case.reference_pitch - case.ropes.initial_pitch
    arm_now = np.column_stack([np.cos(turned) * arm[0] - np.sin(turned) * arm[1],
                               np.sin(turned) * arm[0] + np.cos(turned) * arm[1]])
    moment = arm_now[:, 0] * weight[1] - arm_now[:, 1] * weight[0]
    linear = (arm[0] * weight[1] - arm[1] * weight[0]
              - (arm[0] * weight[0] + arm[1] * weight[1]) * turned)
    residual[:, 1] -= moment - linear
    spread = force[100:].std(axis=0)
    assert np.all((residual - excitation)[1:].std(axis=0) < 1e-3 * spread)
    # without the excitation the equation does not close: the check can fail
    assert np.all(residual[1:].std(axis=0) > 0.1 * spread)
    # no rest by default: the force is less the steady start's, and the wing starts with
    # the tutorial's pitch kick (its angular momentum over the pitch inertia about the
    # centre of rotation)
    assert case.rest_time == 0.0 and not sampler.rest_force_.any()
    kick = motion["angularMomentum"][2] / case.mass[1, 1]
    assert abs(qdot[0, 1]) == pytest.approx(abs(kick), rel=0.05)
