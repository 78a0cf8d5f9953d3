"""``flutterscope openfoam prepare DIR``: a small, fast copy of OpenFOAM's wingMotion tutorial."""

from __future__ import annotations

import argparse

from flutterscope.adapters.motion import MOTION_KINDS
from flutterscope.adapters.openfoam_setup import EXCITATION_KINDS, EXCITATION_STATIC_FRACTION
from flutterscope.cli import UsageError, option_error


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "openfoam",
        help="prepare OpenFOAM's wingMotion tutorial as a flutterscope run",
        description="Prepare OpenFOAM's wingMotion tutorial (a 2-D wing on plunge and pitch "
        "springs) for a live flutterscope run: copy, coarser wing mesh, fixed time step, "
        "forces every step, steady start; then run it with `pimpleFoam -case DIR` and "
        "`flutterscope attach openfoam DIR`.",
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    prepare = actions.add_parser(
        "prepare", help="copy, edit and mesh the tutorial into DIR",
        description="Copy OpenFOAM's wingMotion tutorial into DIR and edit it for a live run: "
        "a coarser wing mesh, a fixed time step, the generalized forces written every step, "
        "a steady start; with --motion a forced run (a known multisine or 3211 of plunge and "
        "pitch), with --excitation the coupled case under a known applied force. Meshes it "
        "unless --no-mesh. Then `pimpleFoam -case DIR` and `flutterscope attach openfoam DIR`.")
    prepare.add_argument("case_dir", metavar="DIR", help="new case folder")
    prepare.add_argument(
        "--stiffness-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="multiply both spring stiffnesses (30 gives ~12 Hz modes; default 1)",
    )
    prepare.add_argument(
        "--rho-inf", type=float, metavar="RHO", help="free-stream density [kg/m^3] (default 1)"
    )
    prepare.add_argument(
        "--end-time", type=float, default=0.3, metavar="T", help="simulated time [s] (default 0.3)"
    )
    prepare.add_argument(
        "--time-step", type=float, default=1e-4, metavar="DT",
        help="fixed time step [s] (default 1e-4)"
    )
    prepare.add_argument(
        "--wing-refinement",
        type=int,
        default=4,
        metavar="N",
        help="snappyHexMesh level at the wing (tutorial 5; default 4, 9.5k cells)",
    )
    prepare.add_argument(
        "--stiffness",
        metavar="H,THETA",
        help="plunge [N/m] and pitch [N m/rad] spring stiffnesses instead of the scaled ones",
    )
    prepare.add_argument(
        "--mass-scale",
        type=float,
        default=1.0,
        metavar="S",
        help="multiply mass, moment of inertia and initial angular momentum (default 1)",
    )
    prepare.add_argument(
        "--rotation-centre",
        type=float,
        metavar="X",
        help="chordwise x of the centre of rotation, where both springs attach [m] (tutorial "
        "0.25, the quarter chord, where the wing does not flutter)",
    )
    prepare.add_argument(
        "--motion",
        choices=MOTION_KINDS,
        help="a forced-motion case: the wing follows this plunge and pitch signal (the springs' "
        "structure is kept for the prediction); without, the coupled case",
    )
    prepare.add_argument(
        "--motion-amplitude",
        metavar="H,THETA",
        help="peak plunge [m] and pitch [deg] of the motion (default 0.2 %% of the chord and "
        "0.3 deg: linear aerodynamics, forces well above the solver's noise)",
    )
    prepare.add_argument(
        "--motion-band",
        metavar="LOW:HIGH",
        help="multisine band [rad/s] (default 0.3 x the lowest to 3 x the highest structural "
        "frequency); a 3211's time unit is pi over its mean",
    )
    prepare.add_argument(
        "--excitation",
        choices=EXCITATION_KINDS,
        help="the coupled case with an applied, known multisine force on both modes: four "
        "pre-stretched ropes (linearSpringDamper) with moving anchors; the springs are "
        "softened by the stiffness the ropes add, so the structure stays the one asked for",
    )
    prepare.add_argument(
        "--excitation-amplitude",
        metavar="F,M",
        help="peak plunge force [N] and pitch moment [N m] of the excitation (default the "
        f"springs' force at {100 * EXCITATION_STATIC_FRACTION:g} %% of the default motion "
        "amplitudes)",
    )
    prepare.add_argument(
        "--excitation-band",
        metavar="LOW:HIGH",
        help="multisine band of the excitation [rad/s] (default as --motion-band's)",
    )
    prepare.add_argument(
        "--no-mesh", action="store_true", help="only write the files (no meshing, no steady start)"
    )
    prepare.set_defaults(func=run)


#: The two-number options, their separator and form: parsed in :func:`run`, so that a bad
#: one is one line (an argparse type's error prints the whole usage first).
PAIR_OPTIONS = {"stiffness": (",", "H,THETA"), "motion_amplitude": (",", "H,THETA"),
                "motion_band": (":", "LOW:HIGH"), "excitation_amplitude": (",", "F,M"),
                "excitation_band": (":", "LOW:HIGH")}
#: The argument of each prepare_case field its messages name ('stiffness_scale: ...').
FIELD_OPTIONS = {"case_dir": "DIR", **{name: "--" + name.replace("_", "-") for name in (
    "stiffness_scale", "stiffness", "mass_scale", "rotation_centre", "rho_inf", "end_time",
    "time_step", "wing_refinement", "motion", "motion_amplitude", "motion_band",
    "excitation", "excitation_amplitude", "excitation_band")}}


def _numbers(text: str, option: str, separator: str, form: str) -> tuple[float, float]:
    """``text`` as the two numbers of ``option`` (``A,B`` or ``LOW:HIGH``: ``form``)."""
    parts = text.split(separator)
    try:
        if len(parts) != 2:
            raise ValueError
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(f"{option}: expected {form} (two numbers); found {text!r}") from None


def run(args: argparse.Namespace) -> int:
    from flutterscope.adapters.openfoam_setup import OpenFoamError, prepare_case

    for name, (separator, form) in PAIR_OPTIONS.items():
        if getattr(args, name) is not None:
            setattr(args, name, _numbers(getattr(args, name), FIELD_OPTIONS[name], separator,
                                         form))
    try:
        case_dir = prepare_case(
            args.case_dir,
            stiffness_scale=args.stiffness_scale,
            stiffness=args.stiffness,
            mass_scale=args.mass_scale,
            rotation_centre=args.rotation_centre,
            rho_inf=args.rho_inf,
            end_time=args.end_time,
            time_step=args.time_step,
            wing_refinement=args.wing_refinement,
            motion=args.motion,
            motion_amplitude=args.motion_amplitude,
            motion_band=args.motion_band,
            excitation=args.excitation,
            excitation_amplitude=args.excitation_amplitude,
            excitation_band=args.excitation_band,
            mesh=not args.no_mesh,
        )
    except (ValueError, FileExistsError, OpenFoamError) as error:
        raise option_error(error, FIELD_OPTIONS) from None
    if not args.no_mesh:  # unmeshed, it has no steady start to read yet
        from flutterscope.adapters.openfoam import read_case

        for line in case_summary(read_case(case_dir), args.end_time):
            print(line)
    print(
        f"prepared {case_dir}: run `pimpleFoam -case {case_dir}` (WM_PROJECT_DIR set) and "
        f"`flutterscope attach openfoam {case_dir} --publish`, or both at once with "
        f"`flutterscope attach openfoam {case_dir} --run --publish`"
    )
    return 0


def case_summary(case, end_time: float) -> list[str]:
    """What ``prepare`` designed, a few lines: the structure's uncoupled frequencies and
    their reduced frequencies, the steps and how many periods of the slowest mode they
    cover, the motion's band and peaks or the ropes' stiffness (``case``: a
    :class:`~flutterscope.adapters.openfoam.WingMotionCase`; ``end_time`` [s])."""
    import numpy as np

    omega = np.sqrt(np.diag(case.stiffness) / np.diag(case.mass))  # M, K diagonal (read_case)
    reduced = omega * case.reference_length / case.velocity
    slowest_period = 2.0 * np.pi / omega.min()
    n_steps = round(end_time / case.time_step)
    lines = [
        f"  structure: uncoupled plunge {omega[0]:.4g} rad/s, pitch {omega[1]:.4g} rad/s; "
        f"k = omega b / V = {reduced[0]:.3g}, {reduced[1]:.3g} (b {case.reference_length:.4g} "
        f"m, V {case.velocity:.4g} m/s, rho {case.density:.4g} kg/m^3, dynamic pressure "
        f"{0.5 * case.density * case.velocity**2:.4g} Pa)",
        f"  time: dt {case.time_step:g} s to {end_time:g} s, {n_steps} steps, "
        f"{end_time / slowest_period:.3g} periods of the slowest mode ({slowest_period:.4g} s)",
    ]
    if case.motion is not None:
        time = np.arange(n_steps + 1) * case.time_step
        peaks = np.abs(case.motion.evaluate(time)[0]).max(axis=0)
        lines.append(f"  motion: {case.motion.kind} after {case.motion.start_time:g} s at rest, "
                     f"peaks plunge {peaks[0]:.4g} m, pitch {np.degrees(peaks[1]):.4g} deg"
                     + _lines_of(case.motion))
    if case.ropes is not None:
        stiffness = [rope.stiffness for rope in case.ropes.ropes]
        lines.append(f"  ropes: {len(stiffness)} linearSpringDamper of {min(stiffness):.4g} N/m "
                     "each (the springs softened by as much), their multisine force published "
                     "as the excitation")
    return lines


def _lines_of(motion) -> str:
    """``, lines LOW-HIGH rad/s`` of a multisine ``motion``; '' for a 3211."""
    frequencies = [value for channel in motion.channels for value in channel.frequencies]
    if not frequencies:
        return ""
    return f", lines {min(frequencies):.4g}-{max(frequencies):.4g} rad/s"
