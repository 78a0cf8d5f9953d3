"""``flutterscope openfoam prepare DIR``: a small, fast copy of OpenFOAM's wingMotion tutorial."""

from __future__ import annotations

import argparse

from flutterscope.cli import UsageError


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
    prepare = actions.add_parser("prepare", help="copy, edit and mesh the tutorial into DIR")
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
        "--end-time", type=float, default=0.3, metavar="T", help="simulated time [s] (0.3)"
    )
    prepare.add_argument(
        "--time-step", type=float, default=1e-4, metavar="DT", help="fixed time step [s] (1e-4)"
    )
    prepare.add_argument(
        "--wing-refinement",
        type=int,
        default=4,
        metavar="N",
        help="snappyHexMesh level at the wing (tutorial 5; default 4, 9.5k cells)",
    )
    prepare.add_argument(
        "--no-mesh", action="store_true", help="only write the files (no meshing, no steady start)"
    )
    prepare.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.adapters.openfoam_setup import OpenFoamError, prepare_case

    try:
        case_dir = prepare_case(
            args.case_dir,
            stiffness_scale=args.stiffness_scale,
            rho_inf=args.rho_inf,
            end_time=args.end_time,
            time_step=args.time_step,
            wing_refinement=args.wing_refinement,
            mesh=not args.no_mesh,
        )
    except (ValueError, FileExistsError, OpenFoamError) as error:
        raise UsageError(str(error)) from None
    print(
        f"prepared {case_dir}: run `pimpleFoam -case {case_dir}` (WM_PROJECT_DIR set) and "
        f"`flutterscope attach openfoam {case_dir} --publish`, or both at once with "
        f"`flutterscope attach openfoam {case_dir} --run --publish`"
    )
    return 0
