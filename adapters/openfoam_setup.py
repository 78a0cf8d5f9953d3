"""Prepare and run OpenFOAM's wingMotion tutorial for flutterscope.

:func:`prepare_case` makes a small, fast copy of ``incompressible/pimpleFoam/RAS/wingMotion``
(OpenFOAM v1912, Debian's ``openfoam-examples``): coarser wing refinement, a fixed time
step (the identification needs one ``dt``), optional stiffer springs and another free-stream
density, a ``forces`` function object written every step, and the tutorial's steady start;
optionally another structure (mass, centre of rotation, spring stiffnesses) and, instead of
the springs, a prescribed plunge and pitch (a forced-motion run, :func:`make_forced`).
:func:`start_solver` runs it; :func:`request_stop` stops it cleanly. The Debian build has no
``bin/tools/RunFunctions``, so the utilities are run here directly, with ``WM_PROJECT_DIR``
set. Reading the case and its output: :mod:`flutterscope.adapters.openfoam`.
"""

from __future__ import annotations

import gzip
import json
import logging
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
from flutterscope.adapters.foamdict import lookup, read_foam_dict
from flutterscope.adapters.motion import MOTION_KINDS, PrescribedMotion, multisine, signal_3211
from flutterscope.adapters.ropes import RopeDesign, design_ropes, rope_entries

logger = logging.getLogger(__name__)

TUTORIAL = Path("incompressible/pimpleFoam/RAS/wingMotion")
# Where Debian's openfoam-examples and other installs put the tutorials.
TUTORIAL_ROOTS = (
    "/usr/share/doc/openfoam-examples/examples",
    "/usr/share/openfoam/tutorials",
    "/usr/lib/openfoam/openfoam/tutorials",
)
DEFAULT_PROJECT_DIR = "/usr/share/openfoam"
# Sub-cases of the tutorial that build the mesh, kept below the prepared case.
MESH_FOLDER = "mesh"
SNAPPY_CASE = "wingMotion_snappyHexMesh"
EXTRUDE_CASE = "wingMotion2D_simpleFoam"
TRANSIENT_CASE = "wingMotion2D_pimpleFoam"
FORCES_NAME = "forces"
# A forced-motion case: the coupled case's structure kept aside, the motion table OpenFOAM
# reads, the motion flutterscope evaluates q, q', q'' from, and the mesh's own record of it.
COUPLED_DICT = Path("constant/dynamicMeshDict.coupled")
MOTION_TABLE = Path("constant/wingMotion.dat")
MOTION_FILE = Path("constant/flutterscopeMotion.json")
DISPLACEMENT_NAME = "wingDisplacement"
#: Rest before a forced motion starts [s]: pimpleFoam's own rest force is measured over its
#: second half (it differs from the steady start's by ~1 % of the steady moment).
REST_TIME = 0.01
#: Default motion amplitudes: plunge as a fraction of the chord [-], pitch [deg].
PLUNGE_AMPLITUDE = 0.002
PITCH_AMPLITUDE_DEG = 0.3
#: Default multisine band, as multiples of the lowest and highest structural frequency.
BAND_MULTIPLES = (0.3, 3.0)
#: Kinds of applied excitation of a coupled case.
EXCITATION_KINDS = ("ropes",)
#: Default excitation peaks: the static force of this fraction of the default motion
#: amplitudes. With the tutorial's kick the response peaks at about 6 mm and 0.6 deg on the
#: flutter case; twice the force predicted the flutter 1.5 % high and the 6 x pitch damping
#: 0.0009 off, this one within 0.4 % and 0.0003 (BENCHMARKS.md).
EXCITATION_STATIC_FRACTION = 0.4
#: Default rest of a ropes run before its multisine [s]: none. The wing starts from the
#: tutorial's initial pitch kick, its free decay adds to the multisine's information, and
#: the force is published less the steady start's (a rest at q = 0 with pimpleFoam's rest
#: force subtracted predicted the flutter 4-6 % low, BENCHMARKS.md).
EXCITATION_REST_TIME = 0.0
#: The ropes carry this fraction of each stiffness (the springs the rest).
ROPE_STIFFNESS_FRACTION = 0.1
#: Anchor to attachment point at rest [m], and the ropes' stretch at rest as a fraction of
#: it: long ropes, so the geometric terms are tiny; taut while the points move < 1 m.
ROPE_LENGTH = 100.0
ROPE_STRETCH = 0.01
# Mesh utilities in the order the tutorial's Allrun runs them (no RunFunctions in Debian).
MESH_STEPS = (
    (SNAPPY_CASE, ("blockMesh",)),
    (SNAPPY_CASE, ("snappyHexMesh", "-overwrite")),
    (EXTRUDE_CASE, ("extrudeMesh",)),
    (EXTRUDE_CASE, ("createPatch", "-overwrite")),
)


class OpenFoamError(RuntimeError):
    """A case that cannot be prepared or read, or a utility that failed."""


def find_tutorial() -> Path:
    """Folder of the installed wingMotion tutorial."""
    roots = [os.environ.get("FOAM_TUTORIALS", ""), *TUTORIAL_ROOTS]
    for root in filter(None, roots):
        candidate = Path(root) / TUTORIAL
        if (candidate / TRANSIENT_CASE).is_dir():
            return candidate
    raise OpenFoamError(
        f"the OpenFOAM tutorial {TUTORIAL} is not installed (looked under {roots}); on Debian: "
        "apt-get install --no-install-recommends openfoam openfoam-examples"
    )


def foam_environment() -> dict[str, str]:
    """The environment OpenFOAM's utilities need (Debian's build wants WM_PROJECT_DIR)."""
    environment = dict(os.environ)
    environment.setdefault("WM_PROJECT_DIR", DEFAULT_PROJECT_DIR)
    return environment


def prepare_case(
    case_dir: str | Path,
    *,
    stiffness_scale: float = 1.0,
    stiffness: tuple[float, float] | None = None,
    mass_scale: float = 1.0,
    rotation_centre: float | None = None,
    rho_inf: float | None = None,
    end_time: float = 0.3,
    time_step: float = 1e-4,
    wing_refinement: int = 4,
    steady_iterations: int = 1000,
    motion: str | None = None,
    motion_amplitude: tuple[float, float] | None = None,
    motion_band: tuple[float, float] | None = None,
    excitation: str | None = None,
    excitation_amplitude: tuple[float, float] | None = None,
    excitation_band: tuple[float, float] | None = None,
    mesh: bool = True,
) -> Path:
    """Copy the tutorial into ``case_dir`` as a run-ready transient case and mesh it.

    As in the tutorial's Allrun, a steady simpleFoam solution at the rest attitude (springs
    unstretched) is mapped onto the transient case. Its forces are the steady reference
    ``f0`` that :class:`WingMotionSampler` subtracts, so the published force is the
    perturbation ``f - f0`` that vanishes at ``q = 0, qdot = 0``: the linear force models
    have no constant term. Released from rest, the wing swings about its aeroelastic
    equilibrium (weight plus steady lift), and with the tutorial's initial angular momentum
    this excites both modes. Run it with ``pimpleFoam -case case_dir``.

    Parameters
    ----------
    case_dir : path
        New folder (must not exist). The transient case is at its top; the mesh-building
        sub-cases go to ``case_dir/mesh``.
    stiffness_scale : float
        Multiplies both spring stiffnesses (the tutorial's modes are ~2 Hz; 30 gives
        ~12 Hz and a run of a few periods in about two minutes on one core).
    stiffness : (float, float) or None
        Plunge [N/m] and pitch [N m/rad] spring stiffnesses, instead of the scaled ones.
    mass_scale : float
        Multiplies the mass and the moment of inertia; a lighter wing feels more of the
        flow (the mass ratio ``m / (pi rho b^2 span)`` is 583 at the tutorial's 22.9 kg, 5 cm
        span and rhoInf 1). The initial angular momentum follows the pitch inertia about the
        centre of rotation (the tutorial's initial pitch rate).
    rotation_centre : float or None
        Chordwise position x of the centre of rotation (the elastic axis, where both springs
        attach) [m]; None keeps the tutorial's 0.25 (the quarter chord: the aerodynamic
        centre, so the wing does not flutter there). The centre of mass stays.
    rho_inf : float or None
        Free-stream density [kg/m^3] for forces and motion; None keeps the tutorial's 1.
    end_time : float
        Simulated time [s].
    time_step : float
        Fixed solver time step [s] (the adjustable step of the tutorial is switched off).
    wing_refinement : int
        snappyHexMesh refinement level at the wing (tutorial: 5; 4 has 9.5k cells).
    steady_iterations : int
        simpleFoam iterations of the steady start (converged after ~500 at level 4).
    motion : {None, 'multisine', '3211'}
        None: the coupled case (springs). Otherwise a forced-motion case
        (:func:`make_forced`) that moves the wing along this signal; the structure it would
        have had is kept in ``constant/dynamicMeshDict.coupled``.
    motion_amplitude : (float, float) or None
        Peak plunge [m] and pitch [deg] of the motion; default ``PLUNGE_AMPLITUDE`` of the
        chord and ``PITCH_AMPLITUDE_DEG``.
    motion_band : (float, float) or None
        Multisine band [rad/s]; default ``BAND_MULTIPLES`` of the structure's lowest and
        highest frequencies. For a 3211, its mean sets the time unit.
    excitation : {None, 'ropes'}
        'ropes': the coupled case with an applied, known generalized force on both modes
        (:func:`make_ropes`), a multisine like the motion's; the springs are softened by
        what the ropes add, so the structure is the one asked for.
    excitation_amplitude : (float, float) or None
        Peak plunge force [N] and pitch moment [N m] of the excitation; default the springs'
        force at ``EXCITATION_STATIC_FRACTION`` of the default motion amplitudes.
    excitation_band : (float, float) or None
        Its multisine band [rad/s]; default as the motion's.
    mesh : bool
        Mesh and run the steady start (about 15 s at level 4); False only writes the files.

    Returns
    -------
    Path
        ``case_dir``.
    """
    _check_positive(stiffness_scale=stiffness_scale, mass_scale=mass_scale, end_time=end_time,
                    time_step=time_step)
    if end_time < time_step:
        raise ValueError(f"end_time: expected at least one time_step ({time_step:g} s); found "
                         f"{end_time!r}")
    if rho_inf is not None:
        _check_positive(rho_inf=rho_inf)
    if stiffness is not None:
        _check_pair(stiffness, "stiffness")
    for band, name in ((motion_band, "motion_band"), (excitation_band, "excitation_band")):
        if band is not None:  # before the copy: a refused case leaves no folder behind
            _check_band(band, name)
    if motion is not None and motion not in MOTION_KINDS:
        raise ValueError(f"motion: expected one of {MOTION_KINDS} or None; found {motion!r}")
    if motion is None and (motion_amplitude is not None or motion_band is not None):
        raise ValueError("motion_amplitude and motion_band need a motion ('multisine', '3211')")
    if excitation is not None and excitation not in EXCITATION_KINDS:
        raise ValueError(
            f"excitation: expected one of {EXCITATION_KINDS} or None; found {excitation!r}"
        )
    if excitation is None and (excitation_amplitude is not None or excitation_band is not None):
        raise ValueError("excitation_amplitude and excitation_band need an excitation ('ropes')")
    if excitation is not None and motion is not None:
        raise ValueError(
            f"excitation: a forced motion ({motion!r}) has no structure to excite; give "
            "either motion or excitation"
        )
    if isinstance(wing_refinement, bool) or wing_refinement not in range(1, 8):
        raise ValueError(f"wing_refinement: expected an integer 1..7; found {wing_refinement!r}")
    if (isinstance(steady_iterations, bool) or not isinstance(steady_iterations, int)
            or steady_iterations < 1):
        raise ValueError(
            f"steady_iterations: expected an integer >= 1; found {steady_iterations!r}"
        )
    case_dir = Path(case_dir).absolute()  # the utilities run in other folders
    if case_dir.exists():
        raise FileExistsError(f"case_dir {str(case_dir)!r} exists; give a new folder")
    tutorial = find_tutorial()
    shutil.copytree(tutorial / TRANSIENT_CASE, case_dir)
    mesh_dir = case_dir / MESH_FOLDER
    for name in (SNAPPY_CASE, EXTRUDE_CASE):
        shutil.copytree(tutorial / name, mesh_dir / name)
    _gunzip_all(mesh_dir)
    if rotation_centre is not None:
        _check_on_the_wing(rotation_centre, case_dir)
    snappy_dict = mesh_dir / SNAPPY_CASE / "system/snappyHexMeshDict"
    _substitute(
        snappy_dict, r"level\s*\(\s*5\s+5\s*\)", f"level ({wing_refinement} {wing_refinement})"
    )
    _edit_dynamic_mesh_dict(
        case_dir / "constant/dynamicMeshDict",
        stiffness_scale=stiffness_scale, stiffness=stiffness, mass_scale=mass_scale,
        rotation_centre=rotation_centre, rho_inf=rho_inf,
    )  # fmt: skip
    structure = read_foam_dict(case_dir / "constant/dynamicMeshDict")
    centre = lookup(structure, "constraints.yLine.centreOfRotation")
    (case_dir / "system/controlDict").write_text(
        _control_dict(end_time, time_step, float(structure["rhoInf"]), centre)
    )
    rho_text = f"{float(structure['rhoInf']):.12g}"
    steady_case = mesh_dir / EXTRUDE_CASE
    forces_dict = steady_case / "system/forces"
    _substitute(forces_dict, r"writeInterval\s+\d+;", "writeInterval   1;")
    _substitute(forces_dict, r"rhoInf\s+[-+0-9.eE]+;", f"rhoInf          {rho_text};")
    centre_text = " ".join(f"{value:.12g}" for value in centre)
    _substitute(forces_dict, r"CofR\s*\([^)]*\);", f"CofR            ({centre_text});")
    steady_controls = steady_case / "system/controlDict"
    _substitute(steady_controls, r"\bendTime\s+\d+;", f"endTime         {steady_iterations};")
    _substitute(steady_controls, r"\bwriteInterval\s+\d+;", f"writeInterval   {steady_iterations};")
    if motion is not None:
        make_forced(case_dir, motion, end_time=end_time, time_step=time_step,
                    amplitude=motion_amplitude, band=motion_band)
    shutil.copytree(case_dir / "0.orig", case_dir / "0")
    if mesh:
        mesh_case(case_dir)
    if excitation is not None:  # after the steady start: the ropes hold its force at q = 0
        make_ropes(case_dir, end_time=end_time, time_step=time_step,
                   amplitude=excitation_amplitude, band=excitation_band)
    return case_dir


def make_forced(
    case_dir: str | Path,
    kind: str,
    *,
    end_time: float,
    time_step: float,
    amplitude: tuple[float, float] | None = None,
    band: tuple[float, float] | None = None,
    rest_time: float = REST_TIME,
) -> PrescribedMotion:
    """Turn a prepared (coupled, not yet meshed) case into a forced-motion case.

    The wing patch moves along a table (``solidBodyMotionDisplacement`` with
    ``tabulated6DoFMotion``, rotation about the springs' centre of rotation) and
    ``displacementLaplacian`` morphs the mesh around it; the flow returns the forces. So the
    aerodynamic force model is identified open loop, and predicts the coupled system whose
    structure stays in ``constant/dynamicMeshDict.coupled`` (read by
    :func:`~flutterscope.adapters.openfoam.read_case`). The wing rests for ``rest_time``
    first. Amplitudes: a plunge of 0.2 % of the chord and a pitch of 0.3 deg keep the
    aerodynamics linear (incidence changes under half a degree, against the 5.5 deg of the
    steady attitude, and a mesh that barely morphs) while the forces stand well above the
    solver's convergence noise.

    Parameters
    ----------
    case_dir : path
        A case :func:`prepare_case` wrote (before :func:`mesh_case` maps ``0``).
    kind : {'multisine', '3211'}
    end_time, time_step : float
        Of the run [s]; the table covers ``[0, end_time]`` at every step.
    amplitude : (float, float) or None
        Peak plunge [m] and pitch [deg]; see :func:`prepare_case`.
    band : (float, float) or None
        Multisine band [rad/s]; see :func:`prepare_case`.
    rest_time : float
        Rest before the motion starts [s].

    Returns
    -------
    PrescribedMotion
        Also written to ``constant/flutterscopeMotion.json``.
    """
    from flutterscope.adapters.openfoam import semi_chord, structure

    case_dir = Path(case_dir)
    motion_path = case_dir / "constant/dynamicMeshDict"
    coupled = read_foam_dict(motion_path)
    parts = structure(coupled, str(motion_path))
    if amplitude is None:
        amplitude = (PLUNGE_AMPLITUDE * 2.0 * semi_chord(case_dir), PITCH_AMPLITUDE_DEG)
    _check_pair(amplitude, "motion_amplitude")
    amplitudes = (float(amplitude[0]), np.radians(float(amplitude[1])))
    band = _band(band, parts, "motion_band")
    if kind == "multisine":
        motion = multisine(amplitudes, band, end_time - rest_time, start_time=rest_time)
        _warn_if_short("multisine motion", band, end_time - rest_time, end_time)
    elif kind == "3211":
        motion = signal_3211(amplitudes, 0.5 * (band[0] + band[1]), start_time=rest_time)
        if motion.end_time > end_time:
            logger.warning("the 3211 ends at %.4g s, after the run's end_time %.4g s",
                           motion.end_time, end_time)
    else:
        raise ValueError(f"motion: expected one of {MOTION_KINDS}; found {kind!r}")
    shutil.copyfile(motion_path, case_dir / COUPLED_DICT)
    motion_path.write_text(_FORCED_MESH_DICT)
    time = np.arange(round(end_time / time_step) + 3) * time_step
    q = motion.evaluate(time)[0]
    rows = "\n".join(
        f"({t:.12g} ((0 {plunge:.12g} 0) (0 0 {np.degrees(pitch):.12g})))"
        for t, (plunge, pitch) in zip(time, q, strict=True)
    )
    (case_dir / MOTION_TABLE).write_text(f"{time.size}\n(\n{rows}\n)\n")
    (case_dir / MOTION_FILE).write_text(json.dumps(motion.to_dict(), indent=1))
    centre_text = " ".join(f"{value:.12g}" for value in parts.centre)
    _substitute(
        case_dir / "0.orig/pointDisplacement",
        r"wing\s*\{[^}]*\}",
        _WING_MOTION_PATCH.format(centre=centre_text, table=(case_dir / MOTION_TABLE).absolute()),
    )
    controls = case_dir / "system/controlDict"
    text = re.sub(r"\n    sixDoFRigidBodyState\n    \{[^}]*\}", "", controls.read_text())
    controls.write_text(text.replace("functions\n{", "functions\n{" + _DISPLACEMENT_FUNCTION, 1))
    return motion


def make_ropes(
    case_dir: str | Path,
    *,
    end_time: float,
    time_step: float,
    amplitude: tuple[float, float] | None = None,
    band: tuple[float, float] | None = None,
    rest_time: float = EXCITATION_REST_TIME,
) -> RopeDesign:
    """Add an applied, known generalized force to a prepared coupled case: four ropes.

    Four ``linearSpringDamper`` restraints (:mod:`flutterscope.adapters.ropes`: the force
    law, the geometry, the exact generalized force) with anchors moving along tables apply
    a Schroeder multisine of plunge force and pitch moment on interleaved lines (as
    :func:`~flutterscope.adapters.motion.multisine` makes a motion) over a quintic ramp.
    By default (``rest_time`` 0) it starts at t = 0 and the tutorial's initial pitch kick
    is kept: the wing swings about its own equilibrium, its free decay adds to the
    multisine's information, and the sampler publishes the force less the steady start's.
    With a ``rest_time`` the ropes first hold the wing at ``q = 0`` against its weight and
    the steady start's force, without the kick, and the sampler subtracts pimpleFoam's own
    force at rest over the rest's second half, as in a forced run; on the flutter case
    that predicted the flutter 4-6 % low where the default came within 1 % (BENCHMARKS.md).
    The ropes add the stiffness ``4 k diag(1, d^2)``, a ``ROPE_STIFFNESS_FRACTION`` of each;
    the springs lose as much, so the structure stays the one the case was prepared with
    (:func:`~flutterscope.adapters.openfoam.read_case` reads springs and ropes back into
    it).

    Parameters
    ----------
    case_dir : path
        A coupled case :func:`prepare_case` wrote.
    end_time, time_step : float
        Of the run [s]; the tables have a row at every step.
    amplitude : (float, float) or None
        Peak plunge force [N] and pitch moment [N m]; see :func:`prepare_case`.
    band : (float, float) or None
        Multisine band [rad/s]; see :func:`prepare_case`.
    rest_time : float
        Rest at ``q = 0`` before the multisine starts [s]; 0: none, the kick kept.

    Returns
    -------
    RopeDesign
    """
    from flutterscope.adapters.openfoam import semi_chord, steady_force, structure

    case_dir = Path(case_dir)
    motion_path = case_dir / "constant/dynamicMeshDict"
    parsed = read_foam_dict(motion_path)
    parts = structure(parsed, str(motion_path))
    restraints = lookup(parsed, "restraints", source=str(motion_path))
    springs = {entry["sixDoFRigidBodyMotionRestraint"]: float(entry["stiffness"])
               for entry in restraints.values() if "stiffness" in entry}
    spring_stiffness = (springs["linearSpring"], springs["linearAxialAngularSpring"])
    if amplitude is None:
        amplitude = (
            EXCITATION_STATIC_FRACTION * spring_stiffness[0] * PLUNGE_AMPLITUDE
            * 2.0 * semi_chord(case_dir),
            EXCITATION_STATIC_FRACTION * spring_stiffness[1] * np.radians(PITCH_AMPLITUDE_DEG),
        )
    _check_pair(amplitude, "excitation_amplitude")
    band = _band(band, parts, "excitation_band")
    signal = multisine([float(value) for value in amplitude], band, end_time - rest_time,
                       start_time=rest_time)
    _warn_if_short("ropes' multisine force", band, end_time - rest_time, end_time)
    time = np.arange(round(end_time / time_step) + 3) * time_step
    mass = float(lookup(parsed, "mass", source=str(motion_path)))
    holding = np.zeros(2)  # no rest: the wing swings about its own equilibrium
    start = "from t = 0 s apply"
    if rest_time > 0.0:  # what holds it at q = 0: minus its weight and the steady start's force
        weight = mass * np.asarray(parsed.get("g", [0.0, 0.0, 0.0]), dtype=float)
        arm = (np.asarray(lookup(parsed, "centreOfMass", source=str(motion_path)), float)
               - parts.centre)
        holding = -(np.array([weight @ parts.direction, np.cross(arm, weight)[2]])
                    + steady_force(case_dir, parts.direction))
        start = (f"hold the wing at q = 0 (plunge {holding[0]:.6g} N, pitch {holding[1]:.6g} "
                 f"N m),\n    // then from t = {rest_time:g} s add")
    design = design_ropes(
        holding + signal.evaluate(time)[0], time, centre=parts.centre,
        plunge_direction=parts.direction,
        initial_pitch=parts.initial_pitch, stiffness=spring_stiffness,
        fraction=ROPE_STIFFNESS_FRACTION, length=ROPE_LENGTH,
        stretch=ROPE_STRETCH * ROPE_LENGTH,
    )
    remaining = iter(np.array(spring_stiffness) - design.stiffness)

    def softened(match: re.Match) -> str:  # the linear spring comes first, then the angular
        return f"{match.group(1)}{next(remaining):.12g};"

    text = re.sub(r"(\bstiffness\s+)([-+0-9.eE]+)\s*;", softened, motion_path.read_text())
    if rest_time > 0.0:  # at rest at q = 0: no initial kick
        text = re.sub(r"(\bangularMomentum\s+)\(([^)]*)\)\s*;", r"\g<1>(0 0 0);", text)
    note = (
        f"    // Written by flutterscope: four ropes {start} a known multisine force (plunge "
        f"{amplitude[0]:.6g} N, pitch "
        f"{amplitude[1]:.6g} N m peaks,\n    // band {band[0]:.6g}-{band[1]:.6g} rad/s) "
        f"and add {design.stiffness[0]:.6g} N/m and {design.stiffness[1]:.6g} N m/rad; the "
        "springs above lost as much.\n"
    )
    text, count = re.subn(r"(\nrestraints\s*\n?\{\n)",
                          lambda match: match.group(1) + note + rope_entries(design, mass) + "\n",
                          text, count=1)
    if count != 1:
        raise OpenFoamError(f"{motion_path}: expected a restraints dictionary to add ropes to")
    motion_path.write_text(text)
    return design


def mesh_case(case_dir: str | Path) -> None:
    """Mesh as the tutorial's Allrun does, solve the steady start, map it onto the case."""
    case_dir = Path(case_dir).absolute()  # the utilities run in other folders
    for sub_case, command in MESH_STEPS:
        run_utility(command, case_dir / MESH_FOLDER / sub_case, log_dir=case_dir)
    steady_case = case_dir / MESH_FOLDER / EXTRUDE_CASE
    shutil.rmtree(steady_case / "0", ignore_errors=True)
    shutil.copytree(steady_case / "0.orig", steady_case / "0")
    run_utility(("simpleFoam",), steady_case, log_dir=case_dir)
    target = case_dir / "constant/polyMesh"
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(steady_case / "constant/polyMesh", target)
    run_utility(
        ("mapFields", str(steady_case), "-sourceTime", "latestTime", "-consistent"),
        case_dir,
        log_dir=case_dir,
    )
    # mapFields leaves the (unmapped) point field aside; the motion solver needs it back.
    unmapped = case_dir / "0/pointDisplacement.unmapped"
    if unmapped.exists():
        unmapped.replace(case_dir / "0/pointDisplacement")


def run_utility(command: tuple[str, ...], case: Path, *, log_dir: Path) -> None:
    """Run one OpenFOAM utility on ``case``, its output in ``log_dir/log.<utility>``."""
    log_path = log_dir / f"log.{command[0]}"
    with open(log_path, "w") as log:
        try:
            status = subprocess.run(
                list(command),
                cwd=case,  # the tutorial's dictionaries name sibling cases relative to it
                stdout=log,
                stderr=subprocess.STDOUT,
                env=foam_environment(),
                check=False,
            ).returncode
        except FileNotFoundError:
            raise OpenFoamError(f"{command[0]} is not on PATH: is OpenFOAM installed?") from None
    if status != 0:
        tail = log_path.read_text()[-600:]
        raise OpenFoamError(f"{command[0]} failed with status {status}; end of {log_path}:\n{tail}")


def start_solver(case_dir: str | Path) -> subprocess.Popen:
    """Start ``pimpleFoam`` on the case (output in ``log.pimpleFoam``); the caller waits.
    :class:`OpenFoamError` when it is not on PATH."""
    case_dir = Path(case_dir).absolute()  # the utilities run in other folders
    log = open(case_dir / "log.pimpleFoam", "w")  # noqa: SIM115 - owned by the process
    try:
        return subprocess.Popen(
            ["pimpleFoam", "-case", str(case_dir)],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=foam_environment(),
        )
    except FileNotFoundError:
        raise OpenFoamError("pimpleFoam is not on PATH: is OpenFOAM installed?") from None
    finally:
        log.close()  # the child holds its own descriptor


def request_stop(case_dir: str | Path) -> None:
    """Ask a running solver to write its state and stop (``stopAt writeNow``).

    OpenFOAM re-reads ``system/controlDict`` during the run (``runTimeModifiable``), so this
    is how the service's stop decision reaches a solver that flutterscope did not start.
    """
    path = Path(case_dir) / "system/controlDict"
    _substitute(path, r"(?m)^(\s*stopAt\s+)\w+\s*;", r"\g<1>writeNow;")


def _edit_dynamic_mesh_dict(path: Path, *, stiffness_scale: float,
                            stiffness: tuple[float, float] | None, mass_scale: float,
                            rotation_centre: float | None, rho_inf: float | None) -> None:
    """The structure of the tutorial's dictionary, edited in its text (comments kept)."""
    springs = iter(stiffness) if stiffness is not None else None

    def spring(match: re.Match) -> str:  # the linear spring comes first, then the angular
        value = float(next(springs)) if springs else float(match.group(2)) * stiffness_scale
        return f"{match.group(1)}{value:.12g};"

    def scaled(match: re.Match) -> str:
        values = [float(value) * mass_scale for value in match.group(2).split()]
        if len(values) == 1:
            return f"{match.group(1)}{values[0]:.12g};"
        return match.group(1) + "(" + " ".join(f"{value:.12g}" for value in values) + ");"

    def moved(match: re.Match) -> str:
        point = match.group(2).split()
        point[0] = f"{rotation_centre:.12g}"
        return f"{match.group(1)}({' '.join(point)});"

    text = path.read_text()
    text, count = re.subn(r"(\bstiffness\s+)([-+0-9.eE]+)\s*;", spring, text)
    if count != 2:
        raise OpenFoamError(f"{path}: expected two spring stiffnesses, found {count}")
    text = re.sub(r"(\bmass\s+)([-+0-9.eE]+)\s*;", scaled, text)
    text = re.sub(r"(\bmomentOfInertia\s+)\(([^)]*)\)\s*;", scaled, text)
    if rotation_centre is not None:
        text = re.sub(r"(\b(?:centreOfRotation|anchor|refAttachmentPt)\s+)\(([^)]*)\)\s*;",
                      moved, text)
    if rho_inf is not None:
        text = re.sub(r"(\brhoInf\s+)[-+0-9.eE]+\s*;", rf"\g<1>{rho_inf:.12g};", text)
    # The same initial pitch rate: the angular momentum scales with the pitch inertia about
    # the centre of rotation.
    from flutterscope.adapters.foamdict import parse_foam_dict
    from flutterscope.adapters.openfoam import structure

    before = structure(parse_foam_dict(path.read_text()), str(path)).mass[1, 1]
    mass_scale = structure(parse_foam_dict(text), str(path)).mass[1, 1] / before
    text = re.sub(r"(\bangularMomentum\s+)\(([^)]*)\)\s*;", scaled, text)
    path.write_text(text)


def _substitute(path: Path, pattern: str, replacement: str) -> None:
    text, count = re.subn(pattern, replacement, path.read_text())
    if count == 0:
        raise OpenFoamError(f"{path}: expected to find {pattern!r} to edit; the tutorial changed?")
    path.write_text(text)


def _gunzip_all(folder: Path) -> None:
    for packed in folder.rglob("*.gz"):
        with gzip.open(packed, "rb") as source:
            packed.with_suffix("").write_bytes(source.read())
        packed.unlink()


def _control_dict(end_time: float, time_step: float, rho_inf: float, centre) -> str:
    centre_text = " ".join(f"{value:.12g}" for value in centre)
    return f"""FoamFile
{{
    version     2.0;
    format      ascii;
    class       dictionary;
    object      controlDict;
}}
// Written by flutterscope: fixed time step, state and forces written every step.
application     pimpleFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         {end_time:.12g};
deltaT          {time_step:.12g};
writeControl    runTime;
writeInterval   {end_time:.12g};
purgeWrite      0;
writeFormat     ascii;
writePrecision  12;
writeCompression off;
timeFormat      general;
timePrecision   12;
runTimeModifiable true;
adjustTimeStep  no;

functions
{{
    sixDoFRigidBodyState
    {{
        type            sixDoFRigidBodyState;
        libs            (sixDoFRigidBodyState);
        angleFormat     radians;
    }}
    {FORCES_NAME}
    {{
        type            forces;
        libs            (forces);
        writeControl    timeStep;
        writeInterval   1;
        log             false;
        patches         (wing);
        rho             rhoInf;
        rhoInf          {rho_inf:.12g};
        CofR            ({centre_text});
    }}
}}
"""


def _check_on_the_wing(rotation_centre: float, case_dir: Path) -> None:
    """``rotation_centre`` [m] within the chordwise extent of the wing surface the case was
    copied with; else the case folder is removed again and ValueError names the extent."""
    from flutterscope.adapters.openfoam import wing_vertices

    x = wing_vertices(case_dir)[:, 0]
    if not x.min() <= rotation_centre <= x.max():
        shutil.rmtree(case_dir)
        raise ValueError(
            f"rotation_centre: expected a chordwise x on the wing, {x.min():.4g} to "
            f"{x.max():.4g} m (chord {x.max() - x.min():.4g} m); found {rotation_centre!r}"
        )


def _warn_if_short(signal: str, band: tuple[float, float], duration: float,
                   end_time: float) -> None:
    """Warn when ``duration`` [s] of a multisine is shorter than the period of its lowest
    line ``band[0]`` [rad/s]: the run cannot tell that line from a drift, and the
    identification calls it too short (in periods of the slowest mode)."""
    period = 2.0 * np.pi / band[0]
    if duration < period:
        logger.warning(
            "the %s lasts %.4g s (end_time %.4g s), less than one period of its lowest line "
            "(%.4g rad/s: %.4g s); the identification needs a run of a few such periods: "
            "give end_time >= %.4g s, or a band that starts higher", signal, duration,
            end_time, band[0], period, end_time - duration + 2.0 * period,
        )


def _band(band: tuple[float, float] | None, parts, name: str) -> tuple[float, float]:
    """``band`` checked, or the default: ``BAND_MULTIPLES`` of the structure's lowest and
    highest frequencies (``parts``: a :class:`~flutterscope.adapters.openfoam.Structure`)."""
    if band is None:
        frequencies = np.sqrt(np.diag(parts.stiffness) / np.diag(parts.mass))  # both diagonal
        band = (BAND_MULTIPLES[0] * frequencies.min(), BAND_MULTIPLES[1] * frequencies.max())
    _check_band(band, name)
    return band


def _check_band(band: tuple[float, float], name: str) -> None:
    _check_pair(band, name)
    if not band[0] < band[1]:
        raise ValueError(f"{name}: expected LOW < HIGH [rad/s]; found {band[0]:g}:{band[1]:g}")


def _check_pair(values, name: str) -> None:
    if len(values) != 2 or not all(isinstance(value, int | float) and 0 < value < math.inf
                                   for value in values):
        raise ValueError(f"{name}: expected two finite numbers > 0; found {values!r}")


_FORCED_MESH_DICT = """FoamFile
{
    version     2.0;
    format      ascii;
    class       dictionary;
    object      dynamicMeshDict;
}
// Written by flutterscope: the wing patch moves along constant/wingMotion.dat (see
// 0/pointDisplacement), the mesh morphs around it. The structure of the coupled case is
// in constant/dynamicMeshDict.coupled.
dynamicFvMesh   dynamicMotionSolverFvMesh;
motionSolverLibs (fvMotionSolvers);
motionSolver    displacementLaplacian;
displacementLaplacianCoeffs
{
    diffusivity quadratic inverseDistance (wing);
}
"""

_WING_MOTION_PATCH = """wing
    {{
        type            solidBodyMotionDisplacement;
        solidBodyMotionFunction tabulated6DoFMotion;
        CofG            ({centre});
        timeDataFileName "{table}";
        value           uniform (0 0 0);
    }}"""

_DISPLACEMENT_FUNCTION = f"""
    {DISPLACEMENT_NAME}
    {{
        type            surfaceFieldValue;
        libs            (fieldFunctionObjects);
        writeControl    timeStep;
        writeInterval   1;
        log             false;
        writeFields     false;
        regionType      patch;
        name            wing;
        operation       areaAverage;
        fields          (cellDisplacement);
    }}"""


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or not 0 < value < math.inf):
            raise ValueError(f"{name}: expected a finite number > 0; found {value!r}")
