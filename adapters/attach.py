"""The sources behind ``flutterscope attach``: follow the files a running solver appends to.

:class:`OpenFoamSource` follows a wingMotion-type OpenFOAM case (optionally starting
pimpleFoam on it), :class:`TailSource` any solver's column files as a tail map describes
them. Each yields rows (:class:`~flutterscope.adapters.tail.TailRow`) while the solver runs,
until its process ends or no new row came for the idle timeout, and describes the run
(``run_info``). :func:`publish_steps` publishes the numbered rows over zenoh and passes the
service's stop decision on to the source; :func:`record_steps` writes them to an MCAP file.
"""

from __future__ import annotations

import logging
import os
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from flutterscope.adapters.foamdict import FoamDictError
from flutterscope.adapters.openfoam import read_case, sampler
from flutterscope.adapters.openfoam_setup import OpenFoamError, request_stop, start_solver
from flutterscope.adapters.publisher import default_run_id, describe_stop, describe_undelivered
from flutterscope.adapters.solver import SolverRun, run_info
from flutterscope.adapters.tail import TailSampler
from flutterscope.adapters.tailmap import TailMapError, load_tail_map, tail_run_info
from flutterscope.files.recording import RecordingWriter
from flutterscope.wire.codec import RejectedMessage, make_sample, validate_sample
from flutterscope.wire.keys import run_key

logger = logging.getLogger(__name__)

# Rows whose median spacing is dt when the map gives none.
DT_ROWS = 5


class AttachError(Exception):
    """What attach was given does not fit the files it follows (a case that cannot be read,
    a map's file that is a folder, no time step within the idle timeout): one line for the
    user."""


@dataclass(frozen=True)
class Following:
    """How a source follows its files.

    Attributes
    ----------
    run_id : str or None
        The run's id; None for the source's default.
    idle_timeout : float
        End when no new time step came for this long [s] (not while a solver the source
        started still runs).
    poll_interval : float
        How often to look for new rows in the files [s].
    """

    run_id: str | None = None
    idle_timeout: float = 60.0
    poll_interval: float = 0.05


class FollowedSource:
    """Rows of a sampler while the solver runs: until its process ends or the files idle.

    Attributes
    ----------
    n_non_finite : int
        Rows left out because a value of theirs is not finite (NaN or infinity: a solver
        that diverged writes them), which every subscriber would refuse; their steps are a
        gap in the step numbers.
    """

    def __init__(self, following: Following):
        self.following = following
        self.process = None
        self.sampler = None
        self.n_non_finite = 0

    def rows(self):
        following, sampler = self.following, self.sampler
        last_progress = time.monotonic()
        while True:
            finished = self.process is not None and self.process.poll() is not None
            new_rows = sampler.poll()
            yield from self._finite(new_rows)
            if new_rows:
                last_progress = time.monotonic()
            elif finished:
                yield from self._finite(self._finish())
                return
            elif (self.process is None
                  and time.monotonic() - last_progress > following.idle_timeout):
                logger.info("no new time step for %.1f s: done", following.idle_timeout)
                yield from self._finite(self._finish())
                return
            else:
                time.sleep(following.poll_interval)

    def _finite(self, rows):
        """``rows`` but those with a value that is not finite, counted; the first said."""
        for row in rows:
            if _all_finite(row):
                yield row
                continue
            self.n_non_finite += 1
            if self.n_non_finite == 1:
                logger.warning("the row at t = %g s holds a value that is not finite (NaN or "
                               "infinity: has the solver diverged?): left out, a gap in the "
                               "step numbers; later ones are counted", row.time)

    def _finish(self):
        return []

    def unpublished_rows(self) -> str:
        """What the summary line adds about rows read but not published; "" for none."""
        if not self.n_non_finite:
            return ""
        return (f"; {self.n_non_finite} row(s) left out for a value that is not finite (NaN "
                "or infinity)")

    def stop(self, reason: str) -> None:
        logger.warning("the service asked to stop (%s); this source cannot stop its solver", reason)


class OpenFoamSource(FollowedSource):
    """A wingMotion-type OpenFOAM case (sixDoFRigidBodyMotion, or a forced motion).

    Parameters
    ----------
    case_dir : path
        The case the solver writes into.
    reference_length : float, optional
        Semi-chord [m] (default: measured on the tutorial's wing surface).
    run_solver : bool
        Start pimpleFoam on the case and follow it until it ends.
    following : Following
        Run id, idle timeout and poll interval.
    """

    def __init__(self, case_dir: str | Path, *, reference_length: float | None = None,
                 run_solver: bool = False, following: Following = Following()):
        super().__init__(following)
        self.case_dir = Path(case_dir)
        try:
            self.case = read_case(self.case_dir, reference_length=reference_length)
        except (OSError, FoamDictError, OpenFoamError) as error:
            raise AttachError(str(error)) from None
        self.sampler = sampler(self.case_dir, self.case)
        # The solver starts before any zenoh session exists (sessions are not fork-safe).
        self.process = start_solver(self.case_dir) if run_solver else None

    def run_info(self, rows):
        case = self.case
        run_id = self.following.run_id or _run_id(f"openfoam-{self.case_dir.resolve().name}")
        return run_info(
            run_id=run_id,
            modes=case.modes,
            dt=case.time_step,
            mass=case.mass,
            damping=case.damping,
            stiffness=case.stiffness,
            dynamic_pressure=case.dynamic_pressure,
            velocity=case.velocity,
            density=case.density,
            reference_length=case.reference_length,
            source=("OpenFOAM pimpleFoam, prescribed motion (tabulated6DoFMotion)"
                    if case.forced_motion else "OpenFOAM pimpleFoam, sixDoFRigidBodyMotion"),
            model_name=str(self.case_dir),
            description="q = (plunge [m], pitch about +z [rad]); f = (lift, moment about the "
            "centre of rotation) minus "
            + (f"the force at rest; a {case.motion.kind} motion, M D K of the coupled case"
               if case.forced_motion else "the steady start's"),
            forced_motion=case.forced_motion,
        )

    def _finish(self):
        check = getattr(self.sampler, "check", lambda: None)()
        if check is not None:  # a forced motion: did the mesh follow the table?
            logger.info(
                "the wing's mean displacement followed the motion to %.2g m of a %.2g m peak "
                "(gain %.6f on the plunge, lever %.4g m on the pitch, %d steps)",
                check.residual, check.peak, check.gain, check.lever, check.samples,
            )
        return []

    def stop(self, reason: str) -> None:
        logger.info("the service asked to stop (%s): stopAt writeNow", reason)
        request_stop(self.case_dir)


class TailSource(FollowedSource):
    """Any solver's column files, as a TOML tail map describes them.

    Parameters
    ----------
    file : path
        The (first) column file of the map; the map's other files are beside it.
    map_path : path
        The TOML map: files, columns, offsets, scales and signs, ``[run]``, ``[structure]``.
    following : Following
        Run id (default: ``run.run_id`` of the map, else from the file's name), idle
        timeout (counted from the start while a file does not exist yet) and poll interval.
    on_stop : str or None
        A shell command run once when the service asks the run to stop, with the stop
        (``STOP from ... at step N: reason``) in the environment variable
        :data:`STOP_VARIABLE`: flutterscope did not start the solver, so this is how its
        decision can reach it (``touch STOP``, ``scancel $SLURM_JOB_ID``, ...). None: the
        stop is only logged.
    """

    def __init__(self, file: str | Path, map_path: str | Path, *,
                 following: Following = Following(), on_stop: str | None = None):
        super().__init__(following)
        self.file = file
        self.map_path = map_path
        self.on_stop = on_stop
        try:
            self.tail_map = load_tail_map(map_path)
        except (OSError, TailMapError) as error:
            raise AttachError(str(error)) from None
        first = Path(file)
        self.paths = {
            name: first if index == 0 else first.parent / spec.path
            for index, (name, spec) in enumerate(self.tail_map.files.items())
        }
        for name, path in self.paths.items():
            if path.is_dir():
                where = "FILE" if path == first else f"files.{name}.path of {map_path}"
                raise AttachError(
                    f"{where} {str(path)!r}: expected the column file the solver writes; "
                    "found a folder"
                )
        # attach tail says which files it waits for (missing_files): the followers need not
        self.sampler = TailSampler(self.tail_map, self.paths, announce_missing=False)

    def stop(self, reason: str) -> None:
        if self.on_stop is None:
            super().stop(reason)
            return
        logger.info("the service asked to stop (%s): running --on-stop %r", reason, self.on_stop)
        status = subprocess.run(self.on_stop, shell=True, check=False,
                                env={**os.environ, STOP_VARIABLE: reason}).returncode
        if status != 0:
            logger.warning("--on-stop %r failed with status %d", self.on_stop, status)

    def missing_files(self) -> str:
        """The files of the map that do not exist (yet), as text; "" for none."""
        return ", ".join(repr(str(path)) for path in self.paths.values() if not path.exists())

    def _finish(self):
        return self.sampler.flush()

    def unpublished_rows(self) -> str:
        count = self.sampler.n_rate_start
        started = "" if not count else (
            f"; the first {count} row(s) before them only started the derived q' (the map "
            "has no qdot column: a second-order backward difference)")
        return started + super().unpublished_rows()

    def run_info(self, rows):
        run = dict(self.tail_map.run)
        # Nothing is published or recorded before the first step has come; dt, when the map
        # leaves it out, is the median spacing of the first steps (they stay in `rows`), so
        # that one irregular first interval (a restart, a lost row) does not set it.
        needed = 1 if "dt" in run else 2
        taken = rows.peek(1 if "dt" in run else DT_ROWS)
        if len(taken) < needed:
            self._no_steps(len(taken), needed)
        if "dt" not in run:
            run["dt"] = float(np.median(np.diff([row.time for row in taken])))
        run["run_id"] = self.following.run_id or run.get("run_id") or _run_id(Path(self.file).stem)
        try:
            return tail_run_info(
                self.tail_map,
                run_id=run["run_id"],
                dt=run["dt"],
                source=run.get("source", "flutterscope attach tail"),
                model_name=run.get("model_name", str(self.file)),
            )
        except TailMapError as error:
            raise AttachError(f"{self.map_path}: {error}") from None

    def _no_steps(self, n_steps: int, needed: int):
        idle = f"--idle-timeout {self.following.idle_timeout:g} s"
        missing = self.missing_files()
        if missing:
            raise AttachError(f"{missing} did not appear within {idle}")
        if needed == 1:
            raise AttachError(f"{str(self.file)!r}: no time step came within {idle}")
        derived = "" if "qdot" in self.tail_map.columns else (
            " (with no qdot column the first two rows only start the derived rate)"
        )
        raise AttachError(
            f"{str(self.file)!r}: {n_steps} time step(s) came within {idle}{derived}; dt "
            f"is read from the spacing of the first ones, two at least (or give run.dt in "
            f"{self.map_path})"
        )


#: The environment variable that holds the stop for a tail source's ``on_stop`` command.
STOP_VARIABLE = "FLUTTERSCOPE_STOP"


class Rows:
    """A generator with a push-back buffer (so dt can be read from the first rows)."""

    def __init__(self, generator):
        self.generator = generator
        self.pushed_back: list = []

    def __iter__(self):
        while self.pushed_back:
            yield self.pushed_back.pop(0)
        yield from self.generator

    def peek(self, count: int) -> list:
        """Take the next ``count`` rows of the generator (fewer if it ends first) and put
        them back in front of it."""
        taken = []
        for row in self.generator:
            taken.append(row)
            if len(taken) == count:
                break
        self.pushed_back.extend(taken)
        return taken


def publish_steps(source: FollowedSource, info, steps, *, session,
                  wait_for_subscriber: float, on_disconnect: str = "drop") -> int:
    """Publish ``steps`` (``(step number, row)`` pairs) on ``session``, passing the
    service's stop decision on to ``source`` once; the number of samples sent. Steps that
    reached nobody (no subscriber: a router outage) are said at the end (a warning)."""
    with SolverRun(info, session=session, wait_for_subscriber=wait_for_subscriber,
                   on_disconnect=on_disconnect) as solver_run:
        stop_sent = False
        n_steps = 0
        for step, row in steps:
            solver_run.next_step = step  # the row's own number: gaps stay gaps
            solver_run.publish_step(
                row.time, q=row.q, qdot=row.qdot, force=row.force, qddot=row.qddot,
                excitation=row.excitation,
            )
            n_steps += 1
            if solver_run.stop_requested and not stop_sent:
                stop_sent = True
                source.stop(describe_stop(solver_run.control))
        publisher = solver_run.publisher
        if publisher.undelivered:
            logger.warning("attach: %s", describe_undelivered(
                publisher.n_undelivered, n_steps, publisher.undelivered))
    return n_steps


def record_steps(path: str, info, steps) -> int:
    """Write ``info`` and ``steps`` (``(step number, row)`` pairs) to the MCAP file ``path``;
    the number of samples written."""
    n_steps = 0
    with RecordingWriter(path) as writer:
        writer.write_message(run_key(info.run_id, "info"), info)
        topic = run_key(info.run_id, "sample")
        for step, row in steps:
            sample = make_sample(step, row.time, row.q, row.qdot, row.qddot, row.force,
                                 row.excitation)
            writer.write_message(topic, sample)
            n_steps += 1
    return n_steps


def _all_finite(row) -> bool:
    """Whether every value of ``row`` is finite, by the rule every subscriber applies to its
    Sample (:func:`~flutterscope.wire.codec.validate_sample`)."""
    sample = make_sample(0, row.time, row.q, row.qdot, row.qddot, row.force, row.excitation)
    try:
        validate_sample(sample, len(row.q))
    except RejectedMessage as rejection:
        if rejection.reason != "not_finite":
            raise  # a row of another length: the sampler's bug, not the solver's
        return False
    return True


def _run_id(text: str) -> str:
    """A default run id from ``text`` (the case or file name): its characters that cannot be
    in a run id replaced by ``-``, then the UTC time and random digits, so that two attaches
    of one case never publish under one id (``publisher.default_run_id``)."""
    return default_run_id(re.sub(r"[^A-Za-z0-9_.\-]", "-", text) or "run")
