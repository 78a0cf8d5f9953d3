"""``flutterscope attach openfoam DIR`` and ``flutterscope attach tail FILE --map MAP.toml``.

Follow the files a running solver appends to and publish one Sample per time step (with
``--publish``), record them (``--record FILE.mcap``), or print them as CSV (neither). With
``--publish`` and ``--record`` together the recording also holds what the service publishes
for the run (estimates, predictions, the stop decision). The sources are
:mod:`flutterscope.adapters.attach`; this module turns the arguments into them and prints.
"""

from __future__ import annotations

import argparse
import signal
import sys

from flutterscope.cli import UsageError


def register(subparsers) -> None:
    from flutterscope.cli.session_options import add_publisher_arguments

    parser = subparsers.add_parser(
        "attach",
        help="follow a running external solver and publish its time steps",
        description="Follow the output files of a running solver and publish one sample per "
        "time step: generalized coordinates q, their rates qdot and the generalized "
        "aerodynamic force.",
    )
    sources = parser.add_subparsers(dest="source", metavar="SOURCE", required=True)
    openfoam = sources.add_parser(
        "openfoam", help="a wingMotion-type OpenFOAM case",
        description="Follow a wingMotion-type OpenFOAM case (sixDoFRigidBodyMotion): plunge "
        "and pitch and their rates from the motion state, the force and moment from the "
        "forces function object. With --publish the samples go to the service over zenoh, "
        "with --record to an MCAP file; with neither they are printed as CSV.")
    openfoam.add_argument("case_dir", metavar="DIR", help="the case the solver writes into")
    openfoam.add_argument(
        "--run", action="store_true", help="start pimpleFoam on DIR and follow it until it ends"
    )
    openfoam.add_argument(
        "--reference-length",
        type=float,
        metavar="B",
        help="semi-chord [m] (default: measured on the tutorial's wing surface)",
    )
    tail = sources.add_parser(
        "tail", help="any solver's column file, described by a TOML map",
        description="Follow any solver's column files (e.g. SU2's history.csv) as a TOML map "
        "describes them: which columns are q and the force, their scales and signs, the "
        "structure and the flight condition. With --publish the samples go to the service "
        "over zenoh, with --record to an MCAP file; with neither they are printed as CSV.")
    tail.add_argument("file", metavar="FILE", help="the (first) column file of the map")
    tail.add_argument(
        "--map", required=True, metavar="MAP.toml",
        help="the TOML map: files, columns, offsets, scales and signs, [run], [structure]",
    )
    tail.add_argument(
        "--on-stop", metavar="CMD",
        help="with --publish: a shell command run once when the service asks the run to stop "
        "(the stop in $FLUTTERSCOPE_STOP), e.g. 'touch STOP' or 'scancel $SLURM_JOB_ID'; "
        "attach itself cannot stop a solver it did not start, and follows the files on "
        "until they idle",
    )
    # What differs between the sources: where the default run id comes from and what ends
    # the run (a solver attach started ends it; tail has no --run).
    source_help = {
        openfoam: (
            "run id (default: openfoam-<DIR's name>-<UTC time>-<6 hex digits>)",
            "end when no new time step came for S seconds [s] (default 60); with --run, "
            "attach follows the solver until it exits instead",
        ),
        tail: (
            "run id (default: run.run_id of the map, else <FILE's name>-<UTC time>-<6 hex "
            "digits>)",
            "end when no new time step came for S seconds, counted from the start while "
            "FILE does not exist yet [s] (default 60)",
        ),
    }
    for sub_parser, (run_id_help, idle_help) in source_help.items():
        sub_parser.add_argument("--run-id", help=run_id_help)
        sub_parser.add_argument("--publish", action="store_true", help="publish over zenoh")
        sub_parser.add_argument(
            "--record", metavar="FILE.mcap",
            help="record the run to MCAP (with --publish also what the service publishes for "
            "it; replaced if it exists; {time} in the name: the UTC start time)",
        )
        sub_parser.add_argument(
            "--idle-timeout", type=float, default=60.0, metavar="S", help=idle_help
        )
        sub_parser.add_argument(
            "--poll-interval", type=float, default=0.05, metavar="S",
            help="how often to look for new rows in the files [s] (default 0.05)"
        )
        add_publisher_arguments(sub_parser, on_disconnect=(
            "drop", "the solver does not wait for it"))
        sub_parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from flutterscope.adapters.attach import AttachError, Following, Rows, record_steps
    from flutterscope.adapters.openfoam_setup import OpenFoamError
    from flutterscope.adapters.publisher import RunIdInUse
    from flutterscope.adapters.tail import StepNumbers
    from flutterscope.adapters.tailmap import TailMapError
    from flutterscope.cli.paths import check_recording_output
    from flutterscope.cli.session_options import checked_run_id
    from flutterscope.live.processes import end_solver

    if args.record:
        args.record = check_recording_output(args.record, "--record")  # before the solver
    check_numeric_options(args)
    checked_run_id(args.run_id)
    following = Following(
        run_id=args.run_id, idle_timeout=args.idle_timeout, poll_interval=args.poll_interval
    )
    try:
        source = _source(args, following)
    except (AttachError, OpenFoamError) as error:  # OpenFoamError: --run without pimpleFoam
        raise UsageError(str(error)) from None
    try:
        if source.process is not None:
            exit_on_sigterm()  # a batch scheduler's SIGTERM must stop our solver too
        rows = Rows(source.rows())
        info = source.run_info(rows)
        numbers = StepNumbers(info.dt)
        steps = ((numbers.number(row.time), row) for row in rows)
        if args.publish:
            n_steps = _publish(args, source, info, steps)
        elif args.record:
            n_steps = record_steps(args.record, info, steps)
        else:
            n_steps = _print(info, steps)
    except (AttachError, TailMapError, RunIdInUse) as error:  # found once the files are read
        raise UsageError(str(error)) from None
    finally:
        end_solver(source)
    missing = (
        f" ({numbers.n_missing} missing in {numbers.n_gaps} gap(s))" if numbers.n_gaps else ""
    )
    print(
        f"attach {args.source}: run {info.run_id!r}, {n_steps} time steps{missing}"
        f"{source.unpublished_rows()}",
        file=sys.stderr,
    )
    if source.process is not None and source.process.returncode != 0:
        print(
            f"attach {args.source}: the solver failed with status {source.process.returncode}",
            file=sys.stderr,
        )
        return 1
    return 0


#: The numeric options of attach and their units: each must be finite and > 0 (the
#: reference length too: the service would refuse the run with a traceback-like message).
NUMERIC_OPTIONS = {"idle_timeout": "[s]", "poll_interval": "[s]", "reference_length": "[m]"}


def check_numeric_options(args: argparse.Namespace) -> None:
    """Every numeric option of ``args`` given (:data:`NUMERIC_OPTIONS`,
    ``--wait-for-subscriber``) finite and in range, before any file or solver is touched;
    else one :class:`~flutterscope.cli.UsageError` naming the option."""
    from flutterscope.cli.session_options import checked_wait_for_subscriber
    from flutterscope.validation import validate_number

    for name, unit in NUMERIC_OPTIONS.items():
        value = getattr(args, name, None)
        if value is not None:
            try:
                validate_number(value, "--" + name.replace("_", "-"), unit)
            except ValueError as error:
                raise UsageError(str(error)) from None
    checked_wait_for_subscriber(args.wait_for_subscriber)


def exit_on_sigterm() -> None:
    """Let SIGTERM end this process like Ctrl-C does, through every ``finally`` (Python's
    default for SIGTERM ends it on the spot, and a solver it started would run on)."""
    signal.signal(signal.SIGTERM, lambda number, frame: sys.exit(128 + number))


def _source(args: argparse.Namespace, following):
    """The source ``args`` name (an OpenFOAM one with ``--run`` starts the solver)."""
    from flutterscope.adapters.attach import OpenFoamSource, TailSource

    if args.source == "openfoam":
        return OpenFoamSource(
            args.case_dir, reference_length=args.reference_length, run_solver=args.run,
            following=following,
        )
    if args.source == "tail":
        from flutterscope.cli.paths import check_input_file

        check_input_file(args.map, "--map", "a TOML map file")
        source = TailSource(args.file, args.map, following=following, on_stop=args.on_stop)
        missing = source.missing_files()
        if missing:
            print(
                f"attach tail: waiting for {missing} to appear (for up to --idle-timeout "
                f"{args.idle_timeout:g} s)",
                file=sys.stderr,
                flush=True,
            )
        return source
    raise UsageError(f"SOURCE: expected one of {{openfoam, tail}}; found {args.source!r}")


def _publish(args: argparse.Namespace, source, info, steps) -> int:
    """Publish ``steps`` over the session the arguments describe, recording the run with
    what the service publishes for it when ``--record`` is given; the samples sent."""
    from contextlib import nullcontext

    from flutterscope.adapters.attach import publish_steps
    from flutterscope.adapters.publisher import refuse_a_live_run_id
    from flutterscope.cli.session_options import session_from_arguments
    from flutterscope.live.recorder import RunRecorder

    with session_from_arguments(args) as session:
        # before the recording opens: a refused id must leave an earlier file as it was
        refuse_a_live_run_id(session, info.run_id)
        recording = RunRecorder(session, args.record, info.run_id) if args.record else nullcontext()
        with recording:
            return publish_steps(
                source, info, steps, session=session, wait_for_subscriber=args.wait_for_subscriber,
                on_disconnect=args.on_disconnect,
            )


def _print(info, steps) -> int:
    """The samples as CSV on stdout, with q'' and the excitation when the source gives
    them; their count."""
    modes = list(info.modes)

    def header(kinds) -> None:
        print(",".join(["step", "time"] + [f"{kind}[{mode}]" for kind in kinds
                                           for mode in modes]))

    n_steps = 0
    for step, row in steps:
        kinds = ("q", "qdot", *(() if row.qddot is None else ("qddot",)), "force",
                 *(() if row.excitation is None else ("excitation",)))
        if n_steps == 0:  # once the first row says which signals there are
            header(kinds)
        values = [row.time, *(value for kind in kinds for value in getattr(row, kind))]
        print(f"{step}," + ",".join(f"{value:.12g}" for value in values), flush=True)
        n_steps += 1
    if n_steps == 0:  # no row: the signals every source has
        header(("q", "qdot", "force"))
    return n_steps
