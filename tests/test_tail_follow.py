"""The tail adapter on files written the way solvers write them: row by row, in pieces,
truncated, replaced and rewritten; SU2's history format; the TOML map's validation."""

from __future__ import annotations

import logging
import os
import textwrap

import numpy as np
import pytest
from flutterscope.adapters.openfoam import STATE_FILE, WingMotionCase, WingMotionSampler
from flutterscope.adapters.tail import ColumnFile, LineFollower, StepNumbers, TailSampler
from flutterscope.adapters.tailmap import FileSpec, TailMapError, tail_map_from_dict
from flutterscope.cli import build_parser, main
from flutterscope.files.recording import read_recording, summarize_recording
from flutterscope.wire.session import free_port

from tests.service_runs import live_run_id, run_id_in_use

STRUCTURE = {
    "mass": [[2.0, 0.0], [0.0, 0.5]],
    "damping": [[0.0, 0.0], [0.0, 0.0]],
    "stiffness": [[800.0, 0.0], [0.0, 300.0]],
}
RUN = {
    "run_id": "su2-test",
    "dynamic_pressure": 1000.0,
    "velocity": 50.0,
    "density": 0.8,
    "reference_length": 0.5,
}
SU2_HEADER = (
    '"Time_Iter","Outer_Iter","Inner_Iter","Cur_Time","CL","CMz",'
    '"plunge(airfoil)","pitch(airfoil)"\n'
)


def su2_map(**extra) -> dict:
    return {"preset": "su2", "run": RUN, "structure": STRUCTURE, **extra}


def su2_row(step: int, inner: int, time: float, q, force) -> str:
    values = [step, 0, inner, f"{time:.10e}", force[0], force[1], q[0], q[1]]
    return ",".join(f"{value:>14}" for value in values) + "\n"


def su2_history(path, q, force, n_steps: int, times=None):
    """An SU2 history file of ``n_steps`` converged rows, ``q(step)`` at ``times[step]``
    (default t = 0.01 (step + 1))."""
    with open(path, "w") as stream:
        stream.write(SU2_HEADER)
        for step in range(n_steps):
            time = 0.01 * (step + 1) if times is None else times[step]
            stream.write(su2_row(step, 0, time, q(step), force))
    return path


def map_file(path, head: str, **run):
    """A TOML map: ``head`` (preset, columns, scales ...) and the RUN (with ``run``'s keys
    replaced) and STRUCTURE tables."""
    tables = "".join(f"[{name}]\n" + "".join(f"{key} = {value!r}\n" for key, value in table.items())
                     for name, table in (("run", {**RUN, **run}), ("structure", STRUCTURE)))
    path.write_text(textwrap.dedent(head) + tables.replace("'", '"'))
    return path


def test_a_row_without_its_newline_is_not_read_until_completed(tmp_path):
    path = tmp_path / "out.dat"
    follower = LineFollower(path)
    assert follower.poll() == ([], False)  # the file does not exist yet
    with open(path, "w") as stream:
        stream.write("0.1 1 2\n0.2 3")
        stream.flush()
        assert follower.poll() == (["0.1 1 2"], False)
        stream.write(" 4\n")
        stream.flush()
        assert follower.poll() == (["0.2 3 4"], False)


def test_truncation_replacement_and_in_place_rewrite_start_again_from_the_top(tmp_path):
    path = tmp_path / "out.dat"
    follower = LineFollower(path)
    path.write_text("1 10\n2 20\n3 30\n")
    assert follower.poll()[0] == ["1 10", "2 20", "3 30"]
    path.write_text("1 11\n")  # truncated: shorter than what was read
    assert follower.poll() == (["1 11"], True)
    replacement = tmp_path / "new.dat"
    replacement.write_text("5 50\n")
    os.replace(replacement, path)  # another inode, as `mv` of a new file
    assert follower.poll() == (["5 50"], True)
    with open(path, "r+") as stream:  # same size, same inode, new contents
        stream.write("6 60\n")
    assert follower.poll() == (["6 60"], True)
    assert follower.n_restarts == 3


def test_a_file_that_disappears_is_said_once_at_info_and_read_from_the_top_when_back(
        tmp_path, caplog):
    path = tmp_path / "out.dat"
    follower = LineFollower(path, announce_missing=False)  # as attach tail's followers
    caplog.set_level(logging.DEBUG, logger="flutterscope.adapters.tail")
    assert follower.poll() == ([], False)
    path.write_text("1 10\n")
    assert follower.poll() == (["1 10"], False)
    path.unlink()
    assert follower.poll() == follower.poll() == ([], False)
    path.write_text("2 20\n")
    assert follower.poll() == (["2 20"], True)
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ("DEBUG", f"{path} does not exist yet: waiting for it to appear"),
        ("INFO", f"{path} disappeared: waiting for it to appear again"),
        ("INFO", f"{path} was truncated or rewritten: reading it again"),
    ]


def test_the_openfoam_samplers_say_at_info_once_which_file_they_wait_for(tmp_path, caplog):
    # attach openfoam prints no waiting line of its own: its followers say it under -v
    case = WingMotionCase(
        modes=("plunge", "pitch"), mass=np.eye(2), damping=np.zeros((2, 2)),
        stiffness=np.eye(2), centre_of_rotation=np.zeros(3),
        plunge_direction=np.array([0.0, 1.0, 0.0]), reference_pitch=0.0,
        moment_point=np.zeros(3), density=1.0, velocity=1.0, reference_length=1.0,
        time_step=1e-3, angle_unit="degrees", forces_name="forces", steady_force=np.zeros(2),
    )
    sampler = WingMotionSampler(tmp_path, case)
    force_file = tmp_path / "postProcessing/forces/0/force.dat"
    caplog.set_level(logging.INFO, logger="flutterscope.adapters.tail")
    assert sampler.poll() == []
    assert sampler.poll() == []
    force_file.parent.mkdir(parents=True)
    force_file.write_text("# Time forces\n")  # it appears late, its first row still to come
    assert sampler.poll() == []
    waiting = [r.getMessage() for r in caplog.records if r.levelno == logging.INFO]
    assert sorted(waiting) == sorted(
        f"{path} does not exist yet: waiting for it to appear"
        for path in (tmp_path / STATE_FILE, force_file, force_file.with_name("moment.dat"))
    )


def test_openfoam_vectors_and_comments_become_flat_numeric_rows(tmp_path):
    path = tmp_path / "force.dat"
    path.write_text(
        "# Force\n# Time (total_x total_y total_z)\n"
        "0.001\t(1.5e+01 -2.0e+00 0)\t(1 2 3)\n0.002\t(1.6e+01 -2.5e+00 0)\t(4 5 6)\n"
    )
    rows, _ = ColumnFile(path, FileSpec(strip="()")).poll()
    np.testing.assert_array_equal(rows[1], [0.002, 16.0, -2.5, 0.0, 4.0, 5.0, 6.0])


def test_su2_preset_keeps_the_last_inner_iteration_and_derives_exact_rates(tmp_path):
    # q(t) = (a t^2 + b t, c t^2): the backward difference is exact for quadratics.
    path = tmp_path / "history.csv"
    times = 0.01 * np.arange(1, 8)
    plunge, pitch = 3.0 * times**2 + 0.5 * times, -2.0 * times**2
    with open(path, "w") as stream:
        stream.write(SU2_HEADER)
        for step, time in enumerate(times):
            # two unconverged inner iterations with wrong values, then the converged row
            stream.write(su2_row(step, 0, time, (99.0, 99.0), (99.0, 99.0)))
            stream.write(su2_row(step, 1, time, (plunge[step], pitch[step]), (0.3, 0.02)))
    sampler = TailSampler(tail_map_from_dict(su2_map()), {"history": path})
    rows = sampler.poll() + sampler.flush()
    # the first two steps only start the difference; the rest come once each, in order
    assert [row.time for row in rows] == pytest.approx(times[2:])
    expected_rate = np.column_stack([6.0 * times + 0.5, -4.0 * times])[2:]
    np.testing.assert_allclose([row.qdot for row in rows], expected_rate, rtol=1e-9)
    # the preset's signs: work-conjugate forces are -CL and -CMz
    np.testing.assert_allclose(rows[0].force, [-0.3, -0.02])


def test_rows_rewritten_after_a_restart_are_not_emitted_twice(tmp_path):
    path = tmp_path / "history.csv"
    times = 0.01 * np.arange(1, 9)

    def write(upto: int, mode: str) -> None:
        with open(path, mode) as stream:
            if mode == "w":
                stream.write(SU2_HEADER)
            for step in range(upto[0], upto[1]):
                stream.write(su2_row(step, 0, times[step], (times[step], 0.0), (0.0, 0.0)))

    sampler = TailSampler(tail_map_from_dict(su2_map(rows_per_step="one")), {"history": path})
    write((0, 5), "w")
    first = sampler.poll()
    write((3, 8), "w")  # restarted from a checkpoint at step 3: the file is written anew
    second = sampler.poll()
    emitted = [row.time for row in first + second]
    assert emitted == pytest.approx(times[2:])
    assert np.all(np.diff(emitted) > 0)


def test_a_growing_file_read_in_arbitrary_pieces_gives_every_row_once(tmp_path):
    path = tmp_path / "history.csv"
    lines = [SU2_HEADER] + [
        su2_row(step, 0, 0.01 * (step + 1), (0.001 * step, 0.0), (1.0, 2.0)) for step in range(40)
    ]
    text = "".join(lines)
    sampler = TailSampler(tail_map_from_dict(su2_map(rows_per_step="one")), {"history": path})
    rng = np.random.default_rng(7)
    cuts = np.sort(rng.choice(len(text), size=30, replace=False))
    emitted = []
    with open(path, "w") as stream:
        for start, end in zip([0, *cuts], [*cuts, len(text)], strict=True):
            stream.write(text[start:end])
            stream.flush()
            emitted += sampler.poll()
    assert len(emitted) == 38  # 40 rows, the first two only start the rate
    assert [row.time for row in emitted] == pytest.approx(0.01 * np.arange(3, 41))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"columns": {"q": ["plunge(airfoil)"], "force": ["CL", "CMz"]}},
            r"columns.force: expected 1",
        ),
        ({"signs": {"force": [1, 2]}}, r"signs.force: expected \+1 or -1"),
        ({"rows_per_step": "first"}, r"rows_per_step: expected one of \('one', 'last'\)"),
        ({"structure": {"mass": [[1.0]]}}, r"structure.mass: expected a finite 2 x 2"),
        ({"run": {"velocity": 1.0}}, r"run.density: required"),
        ({"preset": "nastran"}, r"preset: expected one of \['openfoam', 'su2'\]"),
        # the codec's own RunInfo check, at load, in the map's terms
        ({"run": {**RUN, "dynamic_pressure": 1200.0}},
         r"^run.dynamic_pressure: expected density \* velocity\*\*2 / 2 = 1000.0 \[Pa\] "
         r"to 1e-06 relative \(or none: derived\); found 1200.0$"),
        ({"run": {**RUN, "velocity": -50.0}},
         r"^run.velocity: expected a finite number > 0 \[m/s\]; found -50.0$"),
        ({"run": {**RUN, "dt": 0.0}}, r"^run.dt: expected a finite number > 0 \[s\]; found 0.0$"),
        ({"run": {**RUN, "run_id": "a b"}}, r"^run.run_id: expected a non-empty string"),
        ({"run": {**RUN, "density": "0.8"}}, r"^run.density: expected a number; found '0.8'$"),
        ({"run": {**RUN, "speed": 50.0}}, r"^run: unknown keys \['speed'\]; allowed \["),
    ],
)
def test_map_errors_name_the_key_and_say_what_was_expected(change, message):
    document = su2_map()
    for key, value in change.items():
        document[key] = value
    with pytest.raises(TailMapError, match=message):
        tail_map_from_dict(document)


def printed_samples(tmp_path, capsys, tables: str) -> list[str]:
    """The CSV lines ``attach tail`` prints (neither --publish nor --record) for a finished
    six-row SU2 history, plunge 0.002 per step, CL 0.5, CMz 0.1, under the su2 preset with
    the map's further ``tables``."""
    path = su2_history(tmp_path / "history.csv", lambda step: (0.002 * step, 0.0), (0.5, 0.1), 6)
    map_path = map_file(tmp_path / "map.toml", """
        preset = "su2"
        rows_per_step = "one"
        """ + tables)
    status = main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout", "0.2"])
    assert status == 0
    return capsys.readouterr().out.splitlines()


def test_attach_tail_prints_the_samples_of_a_finished_file(tmp_path, capsys):
    lines = printed_samples(tmp_path, capsys, """
        [scales]
        force = [100.0, 10.0]
        """)
    assert lines[0].startswith("step,time,q[plunge],q[pitch],qdot[plunge]")
    first = [float(value) for value in lines[1].split(",")]
    # step 0 is the file's third row: t = 0.03 s, plunge rate 0.2 m/s, force -(50, 1)
    assert first[:3] == pytest.approx([0.0, 0.03, 0.004])
    assert first[4] == pytest.approx(0.2)
    assert first[6:] == pytest.approx([-50.0, -1.0])
    assert len(lines) == 1 + 4


def test_a_column_number_beyond_the_file_is_named_with_the_files_width(tmp_path):
    path = su2_history(tmp_path / "history.csv", lambda step: (0.0, 0.0), (0.5, 0.1), 4)
    mapping = tail_map_from_dict(su2_map(columns={"q": [6, 7], "force": [4, 9]}))
    sampler = TailSampler(mapping, {"history": path})
    with pytest.raises(TailMapError, match=r"column 9 of .*history.csv: expected 0 \.\. 7; "
                                         r"the file has 8 columns"):
        sampler.poll()


def test_attach_tail_with_a_column_beyond_the_file_is_a_usage_error(tmp_path, capsys):
    path = su2_history(tmp_path / "history.csv", lambda step: (0.0, 0.0), (0.5, 0.1), 4)
    map_path = map_file(tmp_path / "map.toml", """
        preset = "su2"
        [columns]
        q = [6, 7]
        force = [4, 9]
        """)
    status = main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout", "0.2"])
    assert status == 2
    assert "column 9 of" in capsys.readouterr().err


def with_a_malformed_row(path, row: int):
    """The history file with data row ``row`` (0-based) made unreadable, as a solver's
    interrupted write leaves it."""
    lines = path.read_text().splitlines(keepends=True)
    lines[1 + row] = lines[1 + row].replace("e-", "e-x", 1)
    path.write_text("".join(lines))
    return path


@pytest.mark.parametrize(
    "outputs", [["--record"], ["--publish", "--wait-for-subscriber", "0", "--record"]],
    ids=["record", "publish"],
)
def test_a_malformed_row_leaves_a_gap_of_one_step_in_the_recording(tmp_path, capsys, outputs):
    # plunge = t^2 at t = 0.01 (row + 1): 30 rows, row 15 (t = 0.16 s) unreadable
    path = with_a_malformed_row(su2_history(
        tmp_path / "history.csv", lambda row: ((0.01 * (row + 1)) ** 2, 0.0), (0.5, 0.1), 30
    ), 15)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    recording = tmp_path / "run.mcap"
    argv = ["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout", "0.3",
            *outputs, str(recording), "--zenoh-role", "router", "--zenoh-port", str(free_port())]
    assert main(argv) == 0
    assert ("27 time steps (1 missing in 1 gap(s)); the first 2 row(s) before them only "
            "started the derived q' (the map has no qdot column: a second-order backward "
            "difference)\n") in capsys.readouterr().err
    samples = [m.message for m in read_recording(recording) if m.channel == "sample"]
    # step 0 is row 2 (the first two rows start the rate): row 15 would have been step 13
    assert [sample.step for sample in samples] == [*range(13), *range(14, 28)]
    assert [sample.time for sample in samples] == pytest.approx(0.01 * np.r_[3:16, 17:31])
    # the derived rate stays exact for t^2 across the lost row: 2 t
    np.testing.assert_allclose([s.qdot[0] for s in samples], [2 * s.time for s in samples],
                               rtol=1e-9)
    (summary,) = summarize_recording(recording)
    assert summary.gaps == ((12, 14),)
    assert summary.n_missing == 1


def test_rows_a_diverged_solver_writes_with_nan_are_left_out_as_a_gap_and_counted(
        tmp_path, capsys, caplog):
    # they went out (or into the recording) and every subscriber refused them as not_finite
    path = su2_history(tmp_path / "history.csv",
                       lambda row: (float("nan") if row == 15 else 0.01 * row, 0.0),
                       (0.5, 0.1), 30)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    recording = tmp_path / "run.mcap"
    with caplog.at_level(logging.WARNING, logger="flutterscope.adapters.attach"):
        assert main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout",
                     "0.3", "--record", str(recording)]) == 0
    # the NaN q of row 15 and the rates the backward difference derives from it (rows 16, 17)
    assert ("25 time steps (3 missing in 1 gap(s)); the first 2 row(s) before them only "
            "started the derived q' (the map has no qdot column: a second-order backward "
            "difference); 3 row(s) left out for a value that is not finite (NaN or "
            "infinity)\n") in capsys.readouterr().err
    assert [r.getMessage() for r in caplog.records if r.name == "flutterscope.adapters.attach"
            ] == ["the row at t = 0.16 s holds a value that is not finite (NaN or infinity: has "
                  "the solver diverged?): left out, a gap in the step numbers; later ones are "
                  "counted"]
    samples = [m.message for m in read_recording(recording) if m.channel == "sample"]
    assert [sample.step for sample in samples] == [*range(13), *range(16, 28)]
    assert all(np.isfinite(list(sample.q) + list(sample.qdot)).all() for sample in samples)


def test_step_numbers_count_time_steps_and_do_not_drift_with_a_dt_off_in_its_digits():
    numbers = StepNumbers(1e-3)
    solver_dt = 1e-3 * (1 + 1e-4)  # time / dt is half a step off after 5000 steps
    times = solver_dt * np.r_[0:3000, 3003:6000]  # three rows lost at step 3000
    steps = [numbers.number(time) for time in times]
    assert steps == [*range(3000), *range(3003, 6000)]
    assert (numbers.n_gaps, numbers.n_missing) == (1, 3)


def test_a_file_written_every_kth_step_with_the_solvers_dt_is_refused_naming_run_dt():
    # every row a gap: the service would restart at each and never predict
    numbers = StepNumbers(1e-3)
    with pytest.raises(TailMapError, match=r"the first 9 rows are 10 time steps of 0.001 s "
                                           r"apart: the solver writes every 10th step; give "
                                           r"run.dt = 0.01 \(the rows' interval\)"):
        for time in 1e-2 * np.arange(100):
            numbers.number(time)


def test_many_lost_rows_log_a_few_gaps_and_count_all(caplog):
    numbers = StepNumbers(1e-3)
    # every third row lost after the first ten: 1, 1, ... then 2, 1, 2, 1, ...
    increments = np.r_[np.ones(10, int), np.tile([2, 1], 45)]
    steps = [numbers.number(1e-3 * step) for step in np.r_[0, np.cumsum(increments)]]
    assert steps == [0, *np.cumsum(increments)]
    assert (numbers.n_gaps, numbers.n_missing) == (45, 45)
    gap_lines = [r.message for r in caplog.records if "a gap in the step numbers" in r.message]
    assert len(gap_lines) == 5
    assert gap_lines[-1].endswith("further gaps are counted, not logged")


@pytest.mark.parametrize(
    "outputs", [["--record", "run.mcap"], ["--publish", "--zenoh-port", "0"]],
    ids=["record", "publish"],
)
def test_an_inconsistent_flight_condition_is_a_usage_error_before_anything_opens(
        tmp_path, capsys, monkeypatch, outputs):
    monkeypatch.chdir(tmp_path)
    map_file(tmp_path / "map.toml", 'preset = "su2"\n', dynamic_pressure=1200.0)
    # no history file yet and port 0 (refused by any session): the map is checked first
    assert main(["attach", "tail", "history.csv", "--map", "map.toml", "--idle-timeout", "2",
                 *outputs]) == 2
    assert capsys.readouterr().err == (
        "flutterscope attach: error: map.toml: run.dynamic_pressure: expected density * "
        "velocity**2 / 2 = 1000.0 [Pa] to 1e-06 relative (or none: derived); found 1200.0\n"
    )
    assert not (tmp_path / "run.mcap").exists()


def test_a_run_id_that_cannot_be_a_key_is_a_usage_error_naming_the_option(tmp_path, capsys):
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\n')
    assert main(["attach", "tail", str(tmp_path / "history.csv"), "--map", str(map_path),
                 "--run-id", "my run", "--idle-timeout", "2",
                 "--record", str(tmp_path / "run.mcap")]) == 2
    assert capsys.readouterr().err == (
        "flutterscope attach: error: --run-id: expected letters, digits, '_', '.', '-'; "
        "found 'my run'\n"
    )
    assert not (tmp_path / "run.mcap").exists()


def test_a_file_that_never_appears_is_named_in_the_waiting_line_and_the_error(
        tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    map_file(tmp_path / "map.toml", 'preset = "su2"\n')
    assert main(["attach", "tail", "nosuch.dat", "--map", "map.toml", "--idle-timeout", "0.3",
                 "--record", "run.mcap"]) == 2
    assert capsys.readouterr().err == (
        "attach tail: waiting for 'nosuch.dat' to appear (for up to --idle-timeout 0.3 s)\n"
        "flutterscope attach: error: 'nosuch.dat' did not appear within --idle-timeout 0.3 s\n"
    )
    assert not (tmp_path / "run.mcap").exists()


class WriteWhenWaitedFor(logging.Handler):
    """Writes ``history`` (su2_history's arguments) once the follower of its path has said
    it is waiting for the file: in the poll that found it missing, so the file appears
    after the command started following it and before its next poll, however loaded the
    machine is."""

    def __init__(self, *history):
        super().__init__(logging.DEBUG)
        self.history = history
        self.waiting = f"{history[0]} does not exist yet: waiting for it to appear"
        self.n_written = 0

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage() == self.waiting:
            su2_history(*self.history)
            self.n_written += 1


def test_a_file_that_appears_after_the_start_is_followed(tmp_path, capsys, caplog):
    path = tmp_path / "history.csv"
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    writer = WriteWhenWaitedFor(path, lambda step: (0.0, 0.0), (0.5, 0.1), 6)
    tail_logger = logging.getLogger("flutterscope.adapters.tail")
    caplog.set_level(logging.DEBUG, logger=tail_logger.name)
    tail_logger.addHandler(writer)
    try:
        # the idle timeout runs from the start only until the file is there, a poll later
        assert main(["attach", "tail", str(path), "--map", str(map_path),
                     "--idle-timeout", "1.5"]) == 0
    finally:
        tail_logger.removeHandler(writer)
    assert writer.n_written == 1
    captured = capsys.readouterr()
    assert captured.err.startswith(f"attach tail: waiting for {str(path)!r} to appear")
    # said once: the follower's line of the missing file is below -v's INFO
    assert [r.getMessage() for r in caplog.records
            if r.name == tail_logger.name and r.levelno >= logging.INFO] == []
    assert len(captured.out.splitlines()) == 1 + 4  # header and the rows after the first two


def test_a_folder_given_as_the_file_is_a_usage_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "adir").mkdir()
    map_file(tmp_path / "map.toml", 'preset = "su2"\n')
    assert main(["attach", "tail", "adir", "--map", "map.toml"]) == 2
    assert capsys.readouterr().err == (
        "flutterscope attach: error: FILE 'adir': expected the column file the solver writes; "
        "found a folder\n"
    )


def test_a_file_too_short_to_give_dt_says_so_and_how_to_give_it(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    su2_history(tmp_path / "history.csv", lambda step: (0.0, 0.0), (0.5, 0.1), 3)
    map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    assert main(["attach", "tail", "history.csv", "--map", "map.toml",
                 "--idle-timeout", "0.3"]) == 2
    assert capsys.readouterr().err == (
        "flutterscope attach: error: 'history.csv': 1 time step(s) came within --idle-timeout "
        "0.3 s (with no qdot column the first two rows only start the derived rate); dt is read "
        "from the spacing of the first ones, two at least (or give run.dt in map.toml)\n"
    )


def test_dt_from_the_files_is_the_median_spacing_of_the_first_steps(tmp_path, capsys):
    # the first rows the sampler yields (the first two only start the derived rate) are
    # 0.05 s apart, then 0.01 s (four rows lost): dt 0.01 s, one gap of 4 steps
    times = [0.0, 0.01, 0.02, *np.round(0.07 + 0.01 * np.arange(10), 10)]
    path = su2_history(tmp_path / "history.csv", lambda step: (0.001 * step, 0.0), (0.5, 0.1),
                       len(times), times)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    recording = tmp_path / "run.mcap"
    assert main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout", "0.3",
                 "--record", str(recording)]) == 0
    (info,) = [m.message for m in read_recording(recording) if m.channel == "info"]
    assert info.dt == pytest.approx(0.01)  # not the first interval's 0.05 s
    assert "(4 missing in 1 gap(s))" in capsys.readouterr().err


def option(argv: list[str], name: str):
    """The argparse action of option ``name`` of the (sub)command ``argv``."""
    parser = build_parser()
    for word in argv:
        (subparsers,) = [a for a in parser._actions if a.dest in ("command", "source")]
        parser = subparsers.choices[word]
    (action,) = [a for a in parser._actions if name in a.option_strings]
    return action


def test_the_help_of_each_attach_source_is_true_for_that_source():
    # tail has no --run: its --idle-timeout must not send the reader to one
    assert "--run" in option(["attach", "openfoam"], "--idle-timeout").help
    assert "--run" not in option(["attach", "tail"], "--idle-timeout").help
    assert "FILE does not exist yet" in option(["attach", "tail"], "--idle-timeout").help
    assert "run.run_id of the map" in option(["attach", "tail"], "--run-id").help
    assert "DIR's name" in option(["attach", "openfoam"], "--run-id").help
    # one --wait-for-subscriber for every command that publishes a run: unit and default
    for source in ("openfoam", "tail"):
        wait = option(["attach", source], "--wait-for-subscriber")
        same = option(["sim"], "--wait-for-subscriber")
        assert (wait.default, wait.help) == (same.default, same.help)
        assert "[s]" in wait.help


def test_a_tail_run_says_it_comes_from_attach_tail_and_which_file(tmp_path):
    path = su2_history(tmp_path / "history.csv", lambda step: (0.0, 0.0), (0.5, 0.1), 5)
    map_path = map_file(tmp_path / "map.toml", """
        [files.history]
        format = "csv"
        header = true
        time = "Cur_Time"
        [columns]
        q = ["plunge(airfoil)", "pitch(airfoil)"]
        force = ["CL", "CMz"]
        """)
    recording = tmp_path / "run.mcap"
    assert main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout", "0.3",
                 "--record", str(recording)]) == 0
    (summary,) = summarize_recording(recording)
    assert (summary.source, summary.model_name) == ("flutterscope attach tail", str(path))


def test_attach_under_a_run_id_already_live_is_a_usage_error(tmp_path, capsys):
    path = su2_history(tmp_path / "history.csv", lambda step: (0.002 * step, 0.0), (0.5, 0.1), 6)
    map_path = map_file(tmp_path / "map.toml", 'preset = "su2"\nrows_per_step = "one"\n')
    earlier = tmp_path / "earlier.mcap"
    earlier.write_bytes(b"an earlier recording")
    with live_run_id("taken") as (_, port):
        status = main(["attach", "tail", str(path), "--map", str(map_path), "--idle-timeout",
                       "0.2", "--publish", "--wait-for-subscriber", "0", "--run-id", "taken",
                       "--record", str(earlier), "--zenoh-role", "client", "--zenoh-port",
                       str(port)])
    assert status == 2
    assert earlier.read_bytes() == b"an earlier recording"  # refused before it opened
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"flutterscope attach: error: {run_id_in_use('taken')}")


def test_attach_tail_prints_qddot_too_when_the_map_gives_it(tmp_path, capsys):
    # SU2's history has no rates: the map takes q'' (as a solver writing it would) from two
    # other columns, here the force's, so the printed values can be checked
    lines = printed_samples(tmp_path, capsys, """
        [columns]
        qddot = ["CL", "CMz"]
        """)
    assert lines[0] == ("step,time,q[plunge],q[pitch],qdot[plunge],qdot[pitch],qddot[plunge],"
                        "qddot[pitch],force[plunge],force[pitch]")
    first = [float(value) for value in lines[1].split(",")]
    assert first[6:8] == pytest.approx([0.5, 0.1])  # CL, CMz unscaled, unsigned
    assert first[8:] == pytest.approx([-0.5, -0.1])  # the preset's signs on the force
