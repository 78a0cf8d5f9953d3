"""``flutterscope sim``: the built-in Newmark simulation of a model or case at one dynamic
pressure, written to MCAP directly (fast) and/or published over zenoh step by step."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

from flutterscope.cli import UsageError, option_error
from flutterscope.wire.session import SAMPLE_CACHE

logger = logging.getLogger(__name__)

#: What ``sim --help`` says of the command: plain text (the module's docstring is reST).
DESCRIPTION = (
    "Simulate a model or built-in case at one dynamic pressure with the built-in Newmark "
    "integrator (average acceleration) and write the run to an MCAP file directly (fast) "
    "and/or publish it over zenoh step by step. Generalized coordinates and forces are in "
    "each mode's own units: m and N for a displacement, rad and N m for a rotation."
)
EXCITATIONS = ("random", "multisine", "impulse", "none")
DEFAULT_EXCITATION = "random"
DEFAULT_STEPS = 10_000
#: The VALUE of each nonlinearity's MODE:VALUE, what it must be and its unit, as its --help
#: names them (adapters.simulation.Nonlinearity checks the rule).
NONLINEARITY_VALUES = {
    "freeplay": ("GAP", "a finite number > 0", "[unit of that coordinate: m or rad]"),
    "cubic": ("COEF", "a finite number", "[N/m^3 or N m/rad^3]"),
}
#: The option of each settings field the library's messages name ('dt: expected ...').
FIELD_OPTIONS = {"dt": "--dt", "noise": "--noise", "amplitude": "--amplitude",
                 "seed": "--seed", "lags": "--lags"}


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sim",
        help="simulate a model at one dynamic pressure (Newmark), record and/or publish it",
        description=DESCRIPTION,
    )
    from flutterscope.cli.flutter import add_model_arguments
    from flutterscope.cli.session_options import add_publisher_arguments

    add_model_arguments(parser)
    parser.add_argument(
        "--dynamic-pressure",
        type=float,
        required=True,
        metavar="Q",
        help="dynamic pressure of the run [Pa], at the model's velocity",
    )
    parser.add_argument(
        "--dt",
        type=float,
        help="time step [s]; at least 4 samples per period of the fastest mode at this "
        "dynamic pressure (default: 40 samples per period)",
    )
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--steps", type=int, metavar="N",
                        help=f"number of samples, the one at t=0 included (default "
                        f"{DEFAULT_STEPS})")
    length.add_argument("--duration", type=float, metavar="SECONDS",
                        help="simulated time [s], instead of --steps")
    parser.add_argument(
        "--excitation",
        choices=EXCITATIONS,
        default=DEFAULT_EXCITATION,
        help="applied force on every mode: white noise, a multisine of 16 lines over the "
        "structural frequencies, an impulse at t=0, or none (free decay from the static "
        f"deflection) (default {DEFAULT_EXCITATION})",
    )
    parser.add_argument(
        "--amplitude",
        type=float,
        metavar="F",
        help="excitation amplitude on every mode, a generalized force [N or N m]: random: "
        "the white noise's standard deviation; multisine: its RMS; impulse: the impulse "
        "[N s or N m s]; none: the static load released at t=0. Default: per mode the "
        "force that deflects it statically by 0.01 [unit of that coordinate: m or rad]",
    )
    parser.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="SIGMA",
        help="Gaussian measurement noise on q, qdot, qddot and force, relative to each "
        "channel's RMS [-] (default 0: none)",
    )
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the random excitation and the noise (default 0; the same "
                        "seed, the same run)")
    parser.add_argument(
        "--freeplay",
        action="append",
        default=[],
        metavar="MODE:GAP",
        help="freeplay on MODE (index or name): no stiffness of its own within +-GAP "
        "[unit of that coordinate: m or rad], GAP > 0; repeatable",
    )
    parser.add_argument(
        "--cubic",
        action="append",
        default=[],
        metavar="MODE:COEF",
        help="cubic stiffness COEF*q^3 on MODE (index or name) [N/m^3 or N m/rad^3], "
        "hardening when > 0; repeatable",
    )
    parser.add_argument(
        "--lags",
        type=str,
        metavar="BETA,BETA,...",
        help="Roger lag roots of the rational fit, reduced frequencies [-], kept as given "
        "(default: 4 optimized; the fit is weighted, exact at k = 0 and at the flutter "
        "frequency of its own state space)",
    )
    parser.add_argument("--record", type=Path, metavar="FILE.mcap",
                        help="write the run to this MCAP file (replaced if it exists; {time} in "
                        "the name: the UTC start time)")
    parser.add_argument(
        "--publish",
        action="store_true",
        help="publish over zenoh step by step; stops on a Control STOP",
    )
    parser.add_argument(
        "--pace",
        type=float,
        metavar="STEPS_PER_S",
        help="with --publish: at most this many steps per second, as a solver of that speed "
        "would run, the steps due within 5 ms sent together (default: as fast as the "
        "subscribers take them)",
    )
    parser.add_argument("--run-id", help="run id (default sim-<UTC time>-<6 random hex digits>, "
                        "unique to this run); refused when a live run already has it")
    parser.add_argument(
        "--cache-samples", default=str(SAMPLE_CACHE), metavar="N",
        help="with --publish: the last N samples kept for subscribers to recover after an "
        f"outage; older ones are lost, and counted (default {SAMPLE_CACHE}: 10 s at 1000 "
        "steps/s)")
    add_publisher_arguments(parser, on_disconnect=("wait", "a simulation can pause"))
    parser.set_defaults(func=run)


def _cache_samples(text: str) -> int:
    """``--cache-samples`` as an integer >= 1, parsed in :func:`run`: one line when bad (an
    argparse type's error prints the whole usage first)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise UsageError(f"--cache-samples: expected an integer >= 1; found {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from flutterscope.adapters.publisher import RunIdInUse, default_run_id
    from flutterscope.adapters.simulation_run import SimulationRun, StreamInterrupted
    from flutterscope.cli.flutter import resolve_model
    from flutterscope.cli.paths import check_recording_output
    from flutterscope.cli.session_options import checked_run_id
    from flutterscope.live.signals import how_ended
    from flutterscope.model.flutter import WarnOnce
    from flutterscope.model.newmark import DivergedResponse
    from flutterscope.validation import validate_number
    from flutterscope.wire.convert import is_reference_divergence

    if args.record is None and not args.publish:
        raise UsageError("nothing to do: give --record FILE.mcap and/or --publish")
    if args.record is not None:
        args.record = check_recording_output(args.record, "--record")
    args.cache_samples = _cache_samples(args.cache_samples)
    if args.pace is not None:
        if not args.publish:
            raise UsageError(f"--pace: expected only with --publish (it paces the published "
                             f"steps); found --pace {args.pace} without --publish")
        try:  # stream_run's own check, before any file is written
            validate_number(args.pace, "--pace", "[steps/s]")
        except ValueError as error:
            raise UsageError(str(error)) from None
    model = resolve_model(args.model, args.overrides, args.modes)
    # the fit's matching sweeps and the run's reference sweep track the same branches:
    # their warnings once
    warn_once = WarnOnce()
    aerodynamics = default_rational_fit(model, args.lags, warn_once)
    settings = _settings(args, model)
    run_id = checked_run_id(args.run_id) or default_run_id("sim")
    try:
        simulation_run = SimulationRun(model, aerodynamics, settings, run_id=run_id,
                                       warn_once=warn_once)
    except ValueError as error:
        raise option_error(error, FIELD_OPTIONS) from None
    reference = simulation_run.info.reference_flutter_dynamic_pressure
    if simulation_run.info.HasField("reference_flutter_dynamic_pressure") \
            and settings.dynamic_pressure > reference:
        if is_reference_divergence(simulation_run.info):
            logger.warning(
                "run at %g Pa, above the reference static divergence point %.6g Pa of the "
                "simulated system (its linear stability boundary): its response drifts away "
                "from equilibrium until it diverges (a growing real root swamps the "
                "excitation, so the run identifies poorly); below it is where this tool "
                "identifies a run and predicts its boundaries", settings.dynamic_pressure,
                reference)
        else:
            logger.warning(
                "run at %g Pa, above the reference flutter point %.6g Pa of the simulated "
                "system (its linear flutter boundary): %s; below the flutter point is where "
                "this tool predicts it", settings.dynamic_pressure, reference,
                _above_flutter(settings.nonlinearities, model.modes))
    started = time.perf_counter()
    try:
        n_samples, stopped, control = _execute(simulation_run, args)
    except DivergedResponse as diverged:  # the samples before it are recorded/published
        kept = [f"{verb} steps 0..{diverged.step - 1}{where}" for verb, where, wanted in (
            ("recorded", f" to {args.record}", args.record is not None),
            ("published", "", args.publish)) if wanted]
        print(f"flutterscope sim: {diverged}; run at {settings.dynamic_pressure:g} Pa, "
              f"{_reference_text(simulation_run.info)}; "
              + " and ".join(kept) + _rigid_body_note(model), file=sys.stderr)
        return 1
    except RunIdInUse as error:
        raise UsageError(str(error)) from None
    except StreamInterrupted as interrupted:  # the recording is finished by now
        n_samples = interrupted.n_samples
        done = (f"recorded {n_samples} samples to {args.record}" if args.record is not None
                else f"published {n_samples} samples")
        print(f"flutterscope sim: {how_ended(interrupted.signal_number)} before step "
              f"{n_samples}; {done}", file=sys.stderr)
        return 128 + interrupted.signal_number
    elapsed = time.perf_counter() - started
    info = simulation_run.info
    print(
        f"run {run_id}: {n_samples} samples, dt {info.dt:.6g} s, dynamic pressure "
        f"{info.dynamic_pressure:.6g} Pa, {_reference_text(info)}, "
        f"{n_samples / max(elapsed, 1e-9):,.0f} steps/s"
        + (", stopped by control" if stopped else "")
    )
    if stopped and control is not None:
        from flutterscope.adapters.publisher import describe_stop

        print(f"stopped by control: {describe_stop(control)}")
    if args.record is not None:
        print(f"recorded {args.record}")
    return 0


def _above_flutter(nonlinearities, modes: tuple[str, ...]) -> str:
    """What a run above its linear flutter point does: grow until it diverges, unless a
    hardening cubic stiffness bounds it (freeplay and a softening cubic do not: beyond the
    gap, and ever more with amplitude, the system is the linear one or softer)."""
    hardening = [f"{modes[n.mode]} {n.value:g}" for n in nonlinearities
                 if n.kind == "cubic" and n.value > 0]
    if hardening:
        return ("the hardening cubic stiffness (" + ", ".join(hardening) + ") may bound the "
                "growing motion in a limit cycle, which a linear model cannot describe, so the "
                "run identifies poorly")
    return ("its response grows until it diverges (a growing mode swamps the excitation, so "
            "the run identifies poorly)")


def _rigid_body_note(model) -> str:
    """What a divergence means for a free-free model: its rigid-body modes diverge."""
    from flutterscope.model.pk import rigid_body_modes

    rigid = rigid_body_modes(model)
    if not rigid:
        return ""
    names = ", ".join(f"{index} ({model.modes[index]})" for index in rigid)
    return (f"; the model has rigid-body modes {names}: with no stiffness of their own, "
            "any aerodynamic stiffness that pushes them (a statically unstable aircraft) "
            "or a drift of the excitation makes a long linear run grow without bound, a "
            "rigid-body divergence, not flutter; --modes elastic keeps the elastic modes")


def _reference_text(info) -> str:
    """"reference flutter X Pa (density sweep at V m/s)", "reference static divergence X Pa
    (...)" (the first instability the RunInfo gives, found along the density at the run's
    velocity: ``flutter``'s default velocity sweep finds another point) or "reference flutter
    none found (...)"."""
    from flutterscope.wire.convert import is_reference_divergence

    sweep = f"density sweep at {info.velocity:.6g} m/s"
    if not info.HasField("reference_flutter_dynamic_pressure"):
        return f"reference flutter none found ({sweep})"
    kind = "static divergence" if is_reference_divergence(info) else "flutter"
    return f"reference {kind} {info.reference_flutter_dynamic_pressure:.6g} Pa ({sweep})"


def _execute(simulation_run, args) -> tuple[int, bool, object]:
    """Produce every chunk into the recording and/or the publisher; (samples, stopped, the
    last Control received or None)."""
    import contextlib

    from flutterscope.adapters.simulation_run import stream_run
    from flutterscope.cli.paths import writing
    from flutterscope.files.recording import RecordingWriter
    from flutterscope.live.signals import stop_on_signals

    info = simulation_run.info
    with contextlib.ExitStack() as stack:
        # Ctrl-C and SIGTERM end the stream between two samples, and are held off until the
        # recording and the publisher are closed (entered first, left last): one during the
        # closing would leave the file without its summary.
        stop = stack.enter_context(stop_on_signals()).event
        # The session before the writer: opening the writer truncates the file, and a
        # session that cannot open must leave an earlier recording of that name as it was.
        publisher = None
        if args.publish:
            from flutterscope.adapters.publisher import RunPublisher
            from flutterscope.cli.session_options import session_from_arguments

            session = stack.enter_context(session_from_arguments(args))
            publisher = stack.enter_context(
                RunPublisher(info, session=session, wait_for_subscriber=args.wait_for_subscriber,
                             on_disconnect=args.on_disconnect,
                             cache_samples=args.cache_samples)
            )
        writer = None
        if args.record is not None:
            with writing(args.record, "--record"):
                writer = stack.enter_context(RecordingWriter(args.record))
        n_samples, stopped = stream_run(simulation_run, writer=writer, publisher=publisher,
                                        pace=args.pace, stop=stop)
        if publisher is not None and publisher.undelivered:
            from flutterscope.adapters.publisher import describe_undelivered

            said = describe_undelivered(publisher.n_undelivered, n_samples,
                                        publisher.undelivered)
            print(f"sim: {said}")
            if writer is not None:
                writer.write_metadata("flutterscope/undelivered", {
                    "run_id": info.run_id, "text": said,
                    "steps": ",".join(f"{a}-{b}" for a, b in publisher.undelivered)})
        return n_samples, stopped, None if publisher is None else publisher.control


def _settings(args, model):
    from flutterscope.adapters.simulation_run import SimulationSettings

    nonlinearities = tuple(
        _nonlinearity(text, model.modes, kind)
        for kind, texts in (("freeplay", args.freeplay), ("cubic", args.cubic))
        for text in texts
    )
    if args.duration is None and args.steps is None:
        args.steps = DEFAULT_STEPS
    for name, value, expected in (("--steps", args.steps, "an integer > 0 [samples]"),
                                  ("--duration", args.duration, "a number > 0 [s]")):
        if value is not None and not value > 0:
            raise UsageError(f"{name}: expected {expected}; found {value}")
    if args.dynamic_pressure is not None and not args.dynamic_pressure > 0:
        # a run's forces are identified per unit dynamic pressure: the service refuses 0
        raise UsageError("--dynamic-pressure: expected a number > 0 [Pa] (wind on); "
                         f"found {args.dynamic_pressure}")
    return SimulationSettings(
        dynamic_pressure=args.dynamic_pressure,
        n_steps=args.steps,
        duration=args.duration,
        dt=args.dt,
        excitation=args.excitation,
        amplitude=args.amplitude,
        noise=args.noise,
        seed=args.seed,
        nonlinearities=nonlinearities,
    )


def _nonlinearity(text: str, modes: tuple[str, ...], kind: str):
    """The Nonlinearity of ``--freeplay`` or ``--cubic`` ``MODE:VALUE`` (kind ``freeplay`` or
    ``cubic``); UsageError naming the option otherwise."""
    from flutterscope.model.newmark import Nonlinearity

    option = f"--{kind}"
    name, requirement, unit = NONLINEARITY_VALUES[kind]
    mode, separator, value = text.rpartition(":")
    if not separator:
        raise UsageError(f"{option}: expected MODE:{name}, {name} {requirement} {unit}; "
                         f"found {text!r}")
    if mode in modes:
        index = modes.index(mode)
    elif mode.isdigit() and int(mode) < len(modes):
        index = int(mode)
    else:
        raise UsageError(
            f"{option}: expected MODE an index 0..{len(modes) - 1} or one of {list(modes)}; "
            f"found {mode!r} in {text!r}"
        )
    try:
        return Nonlinearity(kind, index, float(value))
    except ValueError:  # not a number, or not one the nonlinearity takes
        raise UsageError(
            f"{option}: expected {name} {requirement} {unit} after MODE:; found {value!r} in "
            f"{text!r}"
        ) from None


def default_rational_fit(model, lags_text: str | None = None, warn_once=None):
    """The default fit (weighted Roger, flutter-matched in a density sweep at the model's
    velocity, as the reference flutter point is found), with ``--lags`` as fixed roots;
    ``warn_once`` logs its matching sweeps' warnings (``rational_fit``)."""
    from flutterscope.cli.flutter import parse_lag_roots
    from flutterscope.model.sweep import DEFAULT_FIT, rational_fit, warn_if_fit_is_off

    lags = parse_lag_roots(lags_text) if lags_text else None
    try:
        fit, _ = rational_fit(model, replace(DEFAULT_FIT, lags=lags), sweep="density",
                              warn_once=warn_once)
    except ValueError as error:
        raise option_error(error, FIELD_OPTIONS) from None
    logger.info("%s fit, %d aerodynamic states, largest flutter-range element error %.3g%s",
                fit.method, fit.aerodynamics.n_states, fit.flutter_range_error.max(),
                "" if fit.matched_frequency is None
                else f", exact at the flutter k = {fit.matched_frequency:.4g}")
    warn_if_fit_is_off(fit, "the simulated system, its reference flutter point included, "
                            "follows the fit, not the table (compare flutter --method pk)")
    return fit.aerodynamics
