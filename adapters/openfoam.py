"""OpenFOAM's wingMotion tutorial as a flutterscope run source.

The tutorial ``incompressible/pimpleFoam/RAS/wingMotion`` (OpenFOAM v1912) is a 2-D wing
on a plunge spring and a torsion spring, moved by ``sixDoFRigidBodyMotion``
(:mod:`flutterscope.adapters.openfoam_setup` prepares and runs it). This module

- reads the structure and the flight condition from the case (:func:`read_case`);
- turns the files the solver appends to into generalized coordinates and forces
  (:class:`WingMotionSampler`).

Generalized coordinates, in OpenFOAM's own right-handed axes (x downstream, y up, z span)::

    q = (plunge, pitch)
    plunge = (r_CoR - r_CoR,0) . d         [m]    d: direction of the `line` constraint (+y)
    pitch  = rotation about +z - its value in referenceOrientation     [rad]
    f      = (F . d, M_z about the moving centre of rotation)           [N, N m]

Positive pitch about +z is nose-down for a flow along +x. ``f`` is work-conjugate to ``q``
(virtual work ``f . dq``), so ``M qddot + D qdot + K q = f + gravity``. The forces function
object takes moments about a fixed point ``CofR``; the moment about the moving centre of
rotation adds ``(CofR - r_CoR) x F``, i.e. ``plunge * F_x`` for d = +y.

The structure is the one the solver integrates, which was checked against its output:
``sixDoFRigidBodyMotion`` moves the centre of rotation with the body mass and turns the
body about it with the inertia carried there by the parallel-axis theorem, with no inertial
coupling between the two, so the generalized mass is diagonal::

    M = diag(m, J_zz + m |r|^2),  r = r_CoM - r_CoR,0
    K = diag(k_linear, k_angular + m g . r)      (g . r: the gravity pendulum term)
    D = diag(c_linear, c_angular)

With these, ``M qddot + D qdot + K q - f`` of a real run is constant (the weight) to within
0.1 % of the force's spread (``tests/test_openfoam_live.py``). The solver couples
explicitly: the motion at step k uses the force of step k - 1.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
from flutterscope.adapters.foamdict import FoamDictError, lookup, read_foam_dict
from flutterscope.adapters.motion import PrescribedMotion
from flutterscope.adapters.openfoam_setup import (
    COUPLED_DICT,
    DISPLACEMENT_NAME,
    EXTRUDE_CASE,
    MESH_FOLDER,
    MOTION_FILE,
    OpenFoamError,
)
from flutterscope.adapters.ropes import ROPE_TYPE, RopeSet, rope_set
from flutterscope.adapters.tail import ColumnFile, RowJoiner, StepOrder, TailRow
from flutterscope.adapters.tailmap import FileSpec

logger = logging.getLogger(__name__)

STATE_FILE = Path("postProcessing/sixDoFRigidBodyState/0/sixDoFRigidBodyState.dat")
DISPLACEMENT_FILE = Path(f"postProcessing/{DISPLACEMENT_NAME}/0/surfaceFieldValue.dat")
# Columns of the files once OpenFOAM's parentheses are blanked out.
_STATE = {"time": 0, "centre_of_rotation": slice(1, 4), "rotation": slice(7, 10),
          "velocity": slice(10, 13), "omega": slice(13, 16)}  # fmt: skip
_TOTAL = slice(1, 4)  # (total_x total_y total_z) of force.dat and moment.dat
_OPENFOAM_FILE = FileSpec(format="whitespace", header=False, comment="#", strip="()")


@dataclass(frozen=True)
class WingMotionCase:
    """Structure, flight condition and output files of a wingMotion case.

    Attributes
    ----------
    modes : tuple of str
        ``("plunge", "pitch")``.
    mass, damping, stiffness : ndarray, shape (2, 2)
        Generalized [kg, kg m^2], [kg/s, N m s/rad], [N/m, N m/rad] (module docstring).
    centre_of_rotation : ndarray, shape (3,)
        Initial centre of rotation [m].
    plunge_direction : ndarray, shape (3,)
        Unit vector of the line constraint.
    reference_pitch : float
        Rotation about +z of the springs' referenceOrientation [rad].
    moment_point : ndarray, shape (3,)
        ``CofR`` of the forces function object [m].
    density, velocity : float
        Free stream ``rhoInf`` [kg/m^3] and speed [m/s].
    reference_length : float
        Semi-chord of the wing [m].
    time_step : float
        The fixed solver time step [s].
    angle_unit : {'degrees', 'radians'}
        Unit of the angles in the state file.
    forces_name : str
        Name of the forces function object (its output folder).
    steady_force : ndarray, shape (2,)
        Generalized force of the steady start at ``q = 0`` [N, N m] (:func:`steady_force`);
        the sampler of a coupled case publishes ``f - steady_force``.
    ropes : RopeSet or None
        The ropes of a coupled case with an applied excitation
        (:func:`~flutterscope.adapters.openfoam_setup.make_ropes`); their stiffness is in
        ``stiffness``, the rest of their force is the published ``excitation``.
    motion : PrescribedMotion or None
        The plunge and pitch of a forced-motion case (``constant/flutterscopeMotion.json``,
        written by :func:`~flutterscope.adapters.openfoam_setup.make_forced`); None for a
        coupled case. The structure is then the coupled case's (``dynamicMeshDict.coupled``).
    initial_q : ndarray, shape (2,), or None
        ``q`` at t = 0 (the dictionary's own centre of rotation and orientation) of a
        coupled case whose solver is ``symplectic`` without acceleration damping or
        relaxation: its state's ``q''`` follows exactly from ``q`` and ``q'``
        (:class:`WingMotionSampler`). None: no ``q''`` is derived (another solver, or a
        forced-motion case, whose ``q''`` is the table's).
    """

    @property
    def forced_motion(self) -> bool:
        """Whether the wing's motion is prescribed (the structure is not in the loop)."""
        return self.motion is not None


    modes: tuple[str, ...]
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    centre_of_rotation: np.ndarray
    plunge_direction: np.ndarray
    reference_pitch: float
    moment_point: np.ndarray
    density: float
    velocity: float
    reference_length: float
    time_step: float
    angle_unit: str
    forces_name: str
    steady_force: np.ndarray
    motion: PrescribedMotion | None = None
    ropes: RopeSet | None = None
    initial_q: np.ndarray | None = None

    @property
    def dynamic_pressure(self) -> float:
        """``rhoInf |U|^2 / 2`` [Pa]."""
        return 0.5 * self.density * self.velocity**2

    @property
    def rest_time(self) -> float:
        """How long the wing rests before its motion or its excitation starts [s]: the
        sampler publishes the force less its mean over the rest's second half (0: less the
        steady start's only)."""
        if self.motion is not None:
            return self.motion.start_time
        return self.ropes.rest_time if self.ropes is not None else 0.0


def read_case(case_dir: str | Path, *, reference_length: float | None = None) -> WingMotionCase:
    """Structure and flight condition of a wingMotion case (see the module docstring).

    Parameters
    ----------
    case_dir : path
        The transient case (``constant/dynamicMeshDict``, ``system/controlDict``,
        ``0/include/initialConditions``).
    reference_length : float or None
        Semi-chord [m]; None measures it on the wing surface of the tutorial's mesh case.
    """
    case_dir = Path(case_dir)
    if not case_dir.is_dir():
        raise OpenFoamError(f"{case_dir}: expected an OpenFOAM case folder; it does not exist")
    forced = (case_dir / MOTION_FILE).exists()
    motion_path = case_dir / (COUPLED_DICT if forced else "constant/dynamicMeshDict")
    # all at once, by name, before a bare errno of the first one read
    missing = [name for name in (str(motion_path.relative_to(case_dir)), "system/controlDict",
                                 "0/include/initialConditions")
               if not (case_dir / name).is_file()]
    if missing:
        raise OpenFoamError(f"{case_dir}: expected a wingMotion-type OpenFOAM case "
                            f"(flutterscope openfoam prepare makes one); found no "
                            f"{', '.join(missing)}")
    motion_dict = read_foam_dict(motion_path)
    parts = structure(motion_dict, str(motion_path))
    controls = read_foam_dict(case_dir / "system/controlDict")
    if str(controls.get("adjustTimeStep", "no")) in ("yes", "on", "true"):
        raise OpenFoamError(
            f"{case_dir}/system/controlDict: adjustTimeStep is on; flutterscope needs a fixed "
            "time step (set adjustTimeStep no, or prepare the case with flutterscope)"
        )
    state_function, forces_name, forces_function = _function_objects(controls, case_dir, forced)
    free_stream = read_foam_dict(case_dir / "0/include/initialConditions")
    velocity = np.asarray(lookup(free_stream, "flowVelocity", source="initialConditions"), float)
    return WingMotionCase(
        modes=("plunge", "pitch"),
        mass=parts.mass,
        damping=parts.damping,
        stiffness=parts.stiffness,
        centre_of_rotation=parts.centre,
        plunge_direction=parts.direction,
        reference_pitch=parts.reference_pitch,
        moment_point=np.asarray(forces_function.get("CofR", parts.centre), dtype=float),
        density=parts.density,
        velocity=float(np.linalg.norm(velocity)),
        reference_length=(
            reference_length if reference_length is not None else semi_chord(case_dir)
        ),
        time_step=float(lookup(controls, "deltaT", source="controlDict")),
        angle_unit=str(state_function.get("angleFormat", "radians")),
        forces_name=forces_name,
        steady_force=steady_force(case_dir, parts.direction),
        motion=(PrescribedMotion.from_dict(json.loads((case_dir / MOTION_FILE).read_text()))
                if forced else None),
        ropes=None if forced else parts.ropes,
        initial_q=None if forced or not _symplectic(motion_dict) else np.array(
            [0.0, parts.initial_pitch - parts.reference_pitch]),
    )


def _symplectic(motion: dict) -> bool:
    """Whether ``sixDoFRigidBodyMotion`` (its dictionary ``motion``) integrates with the
    ``symplectic`` solver and neither damps nor relaxes the acceleration (both default 1).

    Its step (OpenFOAM's ``sixDoFSolvers/symplectic/symplectic.C``): ``v* = v_{k-1} +
    dt/2 a_{k-1}``, ``x_k = x_{k-1} + dt v*`` (the rotation likewise, about the one free
    axis), then ``a_k`` from the forces, ``v_k = v* + dt/2 a_k``; so ``a_k = 2 (v_k -
    (x_k - x_{k-1}) / dt) / dt`` exactly. ``accelerationDamping`` scales both half steps
    and ``accelerationRelaxation`` blends ``a_k`` with ``a_{k-1}``; with either the
    relation no longer gives the acceleration the structure's equations set.
    """
    solver = motion.get("solver")
    kind = solver.get("type") if isinstance(solver, dict) else None
    return kind == "symplectic" and all(
        float(motion.get(name, 1.0)) == 1.0
        for name in ("accelerationDamping", "accelerationRelaxation"))


class Structure(NamedTuple):
    """What :func:`structure` reads from a ``sixDoFRigidBodyMotion`` dictionary: the
    :class:`WingMotionCase` attributes of the same names, ``centre`` its
    ``centre_of_rotation``, ``direction`` its ``plunge_direction``, ``density`` ``rhoInf``;
    ``initial_pitch`` the rotation about +z of the body's ``orientation`` [rad]."""

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    centre: np.ndarray
    direction: np.ndarray
    reference_pitch: float
    density: float
    initial_pitch: float = 0.0
    ropes: RopeSet | None = None


def structure(motion: dict, source: str) -> Structure:
    """The structure ``sixDoFRigidBodyMotion`` integrates, from its dictionary's entries.

    Ropes (``linearSpringDamper`` restraints, :mod:`flutterscope.adapters.ropes`) add their
    stiffness ``K_ropes`` to the springs'.

    Parameters
    ----------
    motion : dict
        ``constant/dynamicMeshDict`` of a coupled case, parsed
        (:func:`~flutterscope.adapters.foamdict.read_foam_dict`).
    source : str
        Its path, for the messages.
    """
    mass = float(lookup(motion, "mass", source=source))
    centre_of_mass = np.asarray(lookup(motion, "centreOfMass", source=source), dtype=float)
    inertia = np.asarray(lookup(motion, "momentOfInertia", source=source), dtype=float)
    line, axis = _constraints(motion, source)
    centre = np.asarray(line["centreOfRotation"], dtype=float)
    direction = np.asarray(line["direction"], dtype=float)
    direction = direction / np.linalg.norm(direction)
    linear, angular = _restraints(motion, source, centre)
    arm = centre_of_mass - centre
    gravity = np.asarray(motion.get("g", [0.0, 0.0, 0.0]), dtype=float)
    pitch_inertia = inertia[2] + mass * (arm[0] ** 2 + arm[1] ** 2)
    orientation = np.asarray(angular.get("referenceOrientation", motion.get("orientation")), float)
    initial = np.asarray(motion.get("orientation", np.eye(3).ravel().tolist()), float)
    initial_pitch = _angle_z(initial)
    try:
        ropes = rope_set(lookup(motion, "restraints", source=source), mass=mass, centre=centre,
                         plunge_direction=direction, initial_pitch=initial_pitch, source=source)
        rope_stiffness = ropes.stiffness if ropes is not None else np.zeros((2, 2))
    except ValueError as error:
        raise FoamDictError(str(error)) from None
    return Structure(
        mass=np.diag([mass, pitch_inertia]),
        damping=np.diag([float(linear.get("damping", 0.0)), float(angular.get("damping", 0.0))]),
        stiffness=np.diag(
            [float(linear["stiffness"]), float(angular["stiffness"]) + mass * gravity @ arm]
        ) + rope_stiffness,
        centre=centre,
        direction=direction,
        reference_pitch=_angle_z(orientation),
        density=float(lookup(motion, "rhoInf", source=source)),
        initial_pitch=initial_pitch,
        ropes=ropes,
    )


def _angle_z(orientation: np.ndarray) -> float:
    """Rotation about +z [rad] of an orientation tensor (9 values, row-major)."""
    matrix = orientation.reshape(3, 3)
    return math.atan2(matrix[1, 0], matrix[0, 0])


def steady_force(case_dir: str | Path, plunge_direction: np.ndarray) -> np.ndarray:
    """Generalized force of the steady start at the rest attitude, ``ndarray, shape (2,)``.

    The last row of the steady case's forces output (moments taken about the centre of
    rotation by :func:`prepare_case`). Zeros, with a warning, for a case without one.
    """
    forces_dir = Path(case_dir) / MESH_FOLDER / EXTRUDE_CASE / "postProcessing/forces/0"
    rows = {}
    for name in ("force", "moment"):
        column_file = ColumnFile(forces_dir / f"{name}.dat", _OPENFOAM_FILE)
        found, _ = column_file.poll()
        if not found:
            logger.warning(
                "%s has no steady forces: publishing the total force, not its perturbation",
                forces_dir,
            )
            return np.zeros(2)
        rows[name] = found[-1][_TOTAL]
    return np.array([rows["force"] @ plunge_direction, rows["moment"][2]])


def wing_vertices(case_dir: str | Path) -> np.ndarray:
    """x, y of the vertices of the wing surface (``*.obj`` of the mesh case) [m], shape
    (n_vertices, 2)."""
    surfaces = sorted(Path(case_dir).glob(f"{MESH_FOLDER}/*/constant/triSurface/*.obj"))
    if not surfaces:
        raise OpenFoamError(
            f"no wing surface (*.obj) under {case_dir}/{MESH_FOLDER}: give the reference "
            "length (semi-chord) explicitly"
        )
    return np.array(
        [
            line.split()[1:4]
            for line in surfaces[0].read_text().splitlines()
            if line.startswith("v ")
        ],
        dtype=float,
    )[:, :2]


def semi_chord(case_dir: str | Path) -> float:
    """Half the largest distance between two vertices of the wing surface (``*.obj``) [m]."""
    vertices = wing_vertices(case_dir)
    # The diameter of an airfoil's outline is its chord: the vertex farthest from any point
    # is a tip (leading or trailing edge), and the vertex farthest from that is the other.
    tip = vertices[np.argmax(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1))]
    return 0.5 * float(np.max(np.linalg.norm(vertices - tip, axis=1)))


class WingMotionSampler:
    """Generalized coordinates and forces of a running wingMotion case, step by step.

    A case whose wing rests first (``case.rest_time``: a forced motion, or ropes that hold
    the wing at its equilibrium before their excitation starts) publishes ``f - f_rest``,
    ``f_rest`` the mean over the second half of the rest: pimpleFoam's own force at rest,
    which differs from the steady start's by ~1 % of the steady moment (enough to bias the
    moment model, which has no constant term). Rows are held until it is known.

    Parameters
    ----------
    case_dir : path
        The transient case the solver writes into.
    case : WingMotionCase
        Its description (:func:`read_case`).

    Attributes
    ----------
    order : StepOrder
        Times emitted so far (``order.last_time``).
    rest_force_ : ndarray, shape (2,), or None
        ``f_rest`` less the steady start's force [N, N m]; zeros without a rest; None until
        the rest is over.
    """

    #: The file whose first column is the step's time.
    time_file = "state"

    def __init__(self, case_dir: str | Path, case: WingMotionCase):
        self.case = case
        self.files = self._column_files(Path(case_dir), case)
        tolerance = 1e-6 * case.time_step
        self._joiner = RowJoiner(self.files, lambda name, row: float(row[0]), tolerance)
        self.order = StepOrder(tolerance)
        self._angle = 1.0 if case.angle_unit == "radians" else math.pi / 180.0
        if case.angle_unit not in ("radians", "degrees"):
            raise ValueError(
                f"angle_unit: expected 'radians' or 'degrees'; found {case.angle_unit!r}"
            )
        # no rest to measure: the steady start's force is the reference
        self.rest_force_: np.ndarray | None = None if case.rest_time > 0.0 else np.zeros(2)
        self._held: list[TailRow] = []
        # the step before the next row (time, q), from which its q'' follows
        self._previous = None if case.initial_q is None else (0.0, case.initial_q)

    def _column_files(self, case_dir: Path, case: WingMotionCase) -> dict[str, ColumnFile]:
        forces_dir = case_dir / "postProcessing" / case.forces_name / "0"
        return {
            "state": ColumnFile(case_dir / STATE_FILE, _OPENFOAM_FILE),
            "force": ColumnFile(forces_dir / "force.dat", _OPENFOAM_FILE),
            "moment": ColumnFile(forces_dir / "moment.dat", _OPENFOAM_FILE),
        }

    def poll(self) -> list[TailRow]:
        """The time steps whose rows (one per file) are complete, in order (after the rest,
        if the wing rests first)."""
        rows = []
        for joined in self._joiner.poll():
            time = float(joined[self.time_file][0])
            if self.order.accept(time):
                row = self.generalized(time, joined)
                if row is not None:
                    rows.append(row)
        if self.rest_force_ is None:
            self._held.extend(rows)
            rows = self._release()
            if self.rest_force_ is None:  # still resting
                return []
        if not self.rest_force_.any():
            return rows
        return [replace(row, force=row.force - self.rest_force_) for row in rows]

    def _release(self) -> list[TailRow]:
        """The held rows once the rest is over (its mean force known), else none."""
        start = self.case.rest_time
        if not self._held or self._held[-1].time < start - 0.5 * self.case.time_step:
            return []
        resting = [row.force for row in self._held if 0.5 * start <= row.time < start]
        self.rest_force_ = np.mean(resting, axis=0) if resting else np.zeros(2)
        logger.info("force at rest (pimpleFoam's own, less the steady start's): %s",
                    np.array2string(self.rest_force_, precision=4))
        held, self._held = self._held, []
        return held

    def generalized(self, time: float, rows: dict[str, np.ndarray]) -> TailRow | None:
        """q, qdot, f (and q'' when ``case.initial_q`` is set) of one step from its state,
        force and moment rows; None for a row whose step before is missing (a gap: its q''
        cannot be derived, and the gap grows by one step)."""
        case, state = self.case, rows["state"]
        direction = case.plunge_direction
        centre = state[_STATE["centre_of_rotation"]]
        force = rows["force"][_TOTAL]
        moment = rows["moment"][_TOTAL]
        plunge = (centre - case.centre_of_rotation) @ direction
        rotation = self._angle * state[_STATE["rotation"]][2]
        q = np.array([plunge, rotation - case.reference_pitch])
        excitation = None
        if case.ropes is not None:  # as OpenFOAM applied it: this step's state and time
            excitation = case.ropes.excitation(
                centre, rotation - case.ropes.initial_pitch, q, time
            )
        qdot = np.array(
            [state[_STATE["velocity"]] @ direction, self._angle * state[_STATE["omega"]][2]]
        )
        qddot = None
        if self._previous is not None:  # the symplectic step (_symplectic): exact
            previous_time, previous_q = self._previous
            self._previous = time, q
            if abs(time - previous_time - case.time_step) > 1e-6 * case.time_step:
                return None
            qddot = 2.0 * (qdot - (q - previous_q) / case.time_step) / case.time_step
        return TailRow(
            time=time,
            q=q,
            qdot=qdot,
            qddot=qddot,
            force=generalized_force(case, centre, force, moment) - case.steady_force,
            excitation=excitation,
        )


def generalized_force(case: WingMotionCase, centre: np.ndarray, force: np.ndarray,
                      moment: np.ndarray) -> np.ndarray:
    """``(F . d, M_z about the moving centre of rotation)``, ``ndarray, shape (2,)`` [N, N m].

    ``force``, ``moment``: totals of the forces function object, shape (3,), the moment
    about its fixed ``CofR``; ``centre``: where the centre of rotation is now, shape (3,).
    """
    # M_CoR = M_CofR + (CofR - r_CoR) x F
    moment_about_centre = moment[2] + np.cross(case.moment_point - centre, force)[2]
    return np.array([force @ case.plunge_direction, moment_about_centre])


class MotionCheck(NamedTuple):
    """How the wing's mesh followed the prescribed motion (:meth:`ForcedMotionSampler.check`).

    The least-squares fit ``y = gain * plunge + lever * pitch`` of the wing's area-averaged
    displacement along the plunge direction: ``gain`` 1 and a ``lever`` of the wing's
    centroid aft of the centre of rotation when the mesh moved as the table says.

    Attributes
    ----------
    gain : float
        [-].
    lever : float
        [m].
    residual : float
        Largest ``|y - fit|`` [m].
    peak : float
        Largest ``|y|`` [m].
    samples : int
    """

    gain: float
    lever: float
    residual: float
    peak: float
    samples: int


class ForcedMotionSampler(WingMotionSampler):
    """Generalized coordinates and forces of a running forced-motion case, step by step.

    OpenFOAM writes no motion record in this mode: ``q, q', q''`` come from the prescribed
    motion (exact, analytic) at each step's time, the forces from the forces function
    object, and the wing's mean displacement (``wingDisplacement``) is kept to check the
    mesh followed (:meth:`check`). The published force is ``f - f_rest`` as in
    :class:`WingMotionSampler`, the rest the one before the motion starts.

    Parameters
    ----------
    case_dir : path
    case : WingMotionCase
        A forced-motion case (``case.motion`` set).

    Attributes
    ----------
    order : StepOrder
    rest_force_ : ndarray, shape (2,), or None
    """

    time_file = "force"

    def __init__(self, case_dir: str | Path, case: WingMotionCase):
        if case.motion is None:
            raise ValueError("ForcedMotionSampler needs a forced-motion case (case.motion)")
        super().__init__(case_dir, case)
        self._displacement: list[tuple[float, float, float]] = []

    def _column_files(self, case_dir: Path, case: WingMotionCase) -> dict[str, ColumnFile]:
        forces_dir = case_dir / "postProcessing" / case.forces_name / "0"
        return {
            "force": ColumnFile(forces_dir / "force.dat", _OPENFOAM_FILE),
            "moment": ColumnFile(forces_dir / "moment.dat", _OPENFOAM_FILE),
            "displacement": ColumnFile(case_dir / DISPLACEMENT_FILE, _OPENFOAM_FILE),
        }

    def generalized(self, time: float, rows: dict[str, np.ndarray]) -> TailRow:
        """q, qdot, qddot and the total f - f_steady of one step from its rows."""
        case = self.case
        q, qdot, qddot = (values[0] for values in case.motion.evaluate([time]))
        centre = case.centre_of_rotation + q[0] * case.plunge_direction
        displacement = rows["displacement"][_TOTAL] @ case.plunge_direction
        self._displacement.append((displacement, q[0], q[1]))
        force = generalized_force(case, centre, rows["force"][_TOTAL], rows["moment"][_TOTAL])
        return TailRow(time=time, q=q, qdot=qdot, qddot=qddot, force=force - case.steady_force)

    def check(self) -> MotionCheck | None:
        """How the mesh followed the motion over the steps so far; None before two."""
        if len(self._displacement) < 2:
            return None
        displacement, plunge, pitch = np.array(self._displacement).T
        basis = np.column_stack([plunge, pitch])
        (gain, lever), *_ = np.linalg.lstsq(basis, displacement, rcond=None)
        residual = np.max(np.abs(displacement - basis @ [gain, lever]))
        return MotionCheck(float(gain), float(lever), float(residual),
                           float(np.max(np.abs(displacement))), displacement.size)


def sampler(case_dir: str | Path, case: WingMotionCase):
    """The sampler for ``case``: :class:`ForcedMotionSampler` for a forced-motion case,
    :class:`WingMotionSampler` otherwise."""
    if case.forced_motion:
        return ForcedMotionSampler(case_dir, case)
    return WingMotionSampler(case_dir, case)


def _constraints(motion: dict, source: str) -> tuple[dict, dict]:
    constraints = lookup(motion, "constraints", source=source)
    kinds = {entry.get("sixDoFRigidBodyMotionConstraint"): entry for entry in constraints.values()}
    if set(kinds) != {"line", "axis"}:
        raise FoamDictError(
            f"{source}: flutterscope reads plunge-pitch cases: expected one 'line' and one "
            f"'axis' constraint; found {sorted(map(str, kinds))}"
        )
    axis = np.asarray(kinds["axis"]["axis"], dtype=float)
    if not np.allclose(np.abs(axis), [0.0, 0.0, 1.0]):
        raise FoamDictError(
            f"{source}: expected the axis constraint along z; found {axis.tolist()}"
        )
    return kinds["line"], kinds["axis"]


def _restraints(motion: dict, source: str, centre: np.ndarray) -> tuple[dict, dict]:
    restraints = lookup(motion, "restraints", source=source)
    kinds = {entry.get("sixDoFRigidBodyMotionRestraint"): entry for entry in restraints.values()
             if isinstance(entry, dict)}
    expected = {"linearSpring", "linearAxialAngularSpring"}
    if set(kinds) - {ROPE_TYPE} != expected:
        raise FoamDictError(
            f"{source}: expected restraints {sorted(expected)} (and {ROPE_TYPE} ropes); found "
            f"{sorted(map(str, kinds))}"
        )
    linear = kinds["linearSpring"]
    anchored_at_centre = np.allclose(linear["anchor"], centre) and np.allclose(
        linear["refAttachmentPt"], centre
    )
    if not anchored_at_centre or float(linear.get("restLength", 0.0)) != 0.0:
        raise FoamDictError(
            f"{source}: the linearSpring must be anchored and attached at the centre of "
            f"rotation {centre.tolist()} with restLength 0 (else plunge and pitch stiffness "
            f"couple); found anchor {linear['anchor']}, refAttachmentPt "
            f"{linear['refAttachmentPt']}, restLength {linear.get('restLength', 0.0)}"
        )
    return linear, kinds["linearAxialAngularSpring"]


def _function_objects(controls: dict, case_dir: Path, forced: bool) -> tuple[dict, str, dict]:
    functions = controls.get("functions", {})
    # A forced case has no rigid-body state: the wing's mean displacement checks the motion.
    wanted = "surfaceFieldValue" if forced else "sixDoFRigidBodyState"
    state = [
        entry
        for entry in functions.values()
        if isinstance(entry, dict) and entry.get("type") == wanted
    ]
    forces = [
        (name, entry)
        for name, entry in functions.items()
        if isinstance(entry, dict) and entry.get("type") == "forces"
    ]
    if not state or not forces:
        raise OpenFoamError(
            f"{case_dir}/system/controlDict: expected a {wanted} and a forces function object "
            "(prepare the case with `flutterscope openfoam prepare`)"
        )
    name, entry = forces[0]
    if entry.get("writeControl") != "timeStep" or float(entry.get("writeInterval", 0)) != 1:
        raise OpenFoamError(f"function object {name}: must write every time step")
    return state[0], name, entry
