"""flutterscope demo: the whole system on the built-in wing section, on loopback only.

An in-process zenoh router, the built-in Newmark simulation of a wing section (the typical
section in SI: 1.5 m chord, plunge 4 Hz, pitch 10 Hz, sea-level air at 94 m/s, Jones'
aerodynamics) at half its flutter dynamic pressure with random forcing on both modes, the
online service (identification, prediction, stop decision), the recorder and the live view
(the rerun viewer when a display is available; always an .rrd). The service stops the run
when its flutter prediction has converged; the demo prints predicted against exact flutter
dynamic pressure and the steps used, and leaves runs/<run_id>/ with recording.mcap,
view.rrd and flutter.png. With --case another built-in case (e.g. agard-445.6, the four-mode
AGARD 445.6 wing, with --set mach=...) is simulated the same way, on the rational fit
`sim` integrates; 'exact' is then that fit's state space and p-k is on the case's table."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from flutterscope.cli import UsageError
from flutterscope.cli.tracker_options import (
    add_tracker_arguments,
    settings_from_arguments,
    sweep_caveat,
)

if TYPE_CHECKING:
    from flutterscope.online.settings import TrackerSettings

# R.T. Jones' lags: with them a Roger fit of the Jones table is exact, so the simulated
# system is exactly the one whose eigenvalues give the reference answer.
JONES_LAGS = (0.0455, 0.3)
# The built-in case the demo simulates: a section in metres, hertz and sea-level air
# (``typical-section`` is the same in the textbook's nondimensional numbers).
DEMO_CASE = "wing-section"
# Built-in cases the demo does not simulate, and why (what a user who asks is told).
NOT_DEMO_CASES = {
    "bah": "its two rigid-body modes leave two regressor directions unspanned, so nothing "
           "is predicted, and its other modes alone give the flutter point but no "
           "converged interval within 60,000 steps",
}


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the main job: simulate, identify online, predict flutter, stop early, show it",
        description=__doc__,
    )
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"), metavar="DIR",
                        help="where runs/<run_id>/ goes (default ./runs)")
    parser.add_argument("--fraction", type=float, default=0.5, metavar="F",
                        help="run dynamic pressure as a fraction of the exact flutter one "
                        "(default 0.5)")
    parser.add_argument("--max-steps", type=int, default=20000, metavar="N",
                        help="the run's limit in steps, at least 1000 (default 20000)")
    parser.add_argument("--pace", type=float, default=1000.0, metavar="STEPS_PER_S",
                        help="simulation speed, as a solver would run, the steps due within "
                        "5 ms sent together (default 1000 steps/s)")
    parser.add_argument("--viewer", default=None,
                        metavar="spawn|serve|save:FILE.rrd|connect:URL|none",
                        help="live view besides runs/<run_id>/view.rrd, as watch's (default: "
                        "spawn when a display is available, else none)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the random forcing (default 0; the same seed, the same run)")
    parser.add_argument("--case", default=DEMO_CASE, metavar="CASE",
                        help=f"built-in case to simulate (default {DEMO_CASE}; e.g. "
                        f"agard-445.6; not {', '.join(NOT_DEMO_CASES)})")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="parameter of the case (repeatable)")
    # the other options at the service's defaults
    add_tracker_arguments(parser, ["fixed_lags", "sweep", "model"])
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np
    from flutterscope.adapters.publisher import default_run_id
    from flutterscope.adapters.simulation_run import SimulationRun, SimulationSettings
    from flutterscope.cli.flutter import resolve_model
    from flutterscope.cli.sim import default_rational_fit
    from flutterscope.files.cases import CASES
    from flutterscope.model.flutter import WarnOnce
    from flutterscope.model.rfa import fit_roger
    from flutterscope.model.sweep import flutter_analysis
    from flutterscope.wire.convert import is_reference_divergence

    if not 0 < args.fraction < 1:
        raise UsageError(f"--fraction: expected a number in (0, 1); found {args.fraction}")
    if args.max_steps < 1000:
        raise UsageError(f"--max-steps: expected an integer >= 1000; found {args.max_steps}")
    if not args.pace > 0:
        raise UsageError(f"--pace: expected a number > 0 [steps/s]; found {args.pace}")
    # The service's defaults but the roots: the whole set is recorded for `analyze`.
    settings = settings_from_arguments(args)
    caveat = sweep_caveat(settings, "demo")
    if caveat:
        print(caveat, file=sys.stderr)
    demo_cases = ", ".join(sorted(set(CASES) - set(NOT_DEMO_CASES)))
    if args.case in NOT_DEMO_CASES:
        raise UsageError(f"--case: expected a case the demo simulates ({demo_cases}); found "
                         f"{args.case!r}: {NOT_DEMO_CASES[args.case]}")
    if args.case not in CASES:
        raise UsageError(f"--case: expected a built-in case ({demo_cases}); "
                         f"found {args.case!r}")
    # the fit's matching sweeps and the probe's and the run's reference sweeps track the
    # same branches: their warnings once
    warn_once = WarnOnce()
    if args.case == DEMO_CASE:
        model = resolve_model(DEMO_CASE, ["theodorsen=jones", *args.overrides])
        aerodynamics = fit_roger(model.gaf, lags=np.array(JONES_LAGS)).aerodynamics
        table = "the Jones table"
    else:  # what `sim` integrates: the default fit, flutter-matched
        model = resolve_model(args.case, args.overrides)
        aerodynamics = default_rational_fit(model, warn_once=warn_once)
        table = "the table"
    probe = SimulationRun(model, aerodynamics,
                          SimulationSettings(dynamic_pressure=model.dynamic_pressure, n_steps=1),
                          run_id="probe", warn_once=warn_once)
    if is_reference_divergence(probe.info):
        # the demo's table and stop compare the prediction's flutter point with the exact one
        raise UsageError(
            f"--set: expected a case that flutters first; found one that diverges statically "
            f"at {probe.info.reference_flutter_dynamic_pressure:.6g} Pa, below its flutter "
            "point (simulate it with `flutterscope sim` and `analyze` the recording)")
    # the run is at a fraction of the flutter point of the density sweep at its velocity
    run_pressure = args.fraction * probe.info.reference_flutter_dynamic_pressure
    if settings.sweep == "density":
        exact_flutter = probe.info.reference_flutter_dynamic_pressure
        pk = flutter_analysis(model, method="pk", sweep="density").flutter
    else:  # the answers along the velocity at the run's density
        run_density = 2.0 * run_pressure / model.velocity**2
        exact_flutter = _exact_velocity_flutter(model, aerodynamics, run_density, run_pressure)
        pk = flutter_analysis(replace(model, density=run_density), method="pk",
                              sweep="velocity").flutter
    run_id = default_run_id("demo")  # two demos started in one second are two runs
    simulation = SimulationRun(
        model, aerodynamics,
        SimulationSettings(dynamic_pressure=run_pressure,
                           n_steps=args.max_steps, excitation="random", seed=args.seed),
        run_id=run_id, source="flutterscope demo (Newmark average acceleration)",
        warn_once=warn_once,
    )
    directory = args.runs_dir / run_id
    directory.mkdir(parents=True, exist_ok=True)
    info = simulation.info
    print(f"{model.name}\nrun {run_id}: dynamic pressure {info.dynamic_pressure:.6g} Pa"
          f" ({100 * args.fraction:.0f} % of the exact flutter "
          f"{probe.info.reference_flutter_dynamic_pressure:.6g} Pa at its velocity), "
          f"{info.velocity:.4g} m/s in air of {info.density:.4g} kg/m^3, "
          f"dt {simulation.dt:.4g} s, limit {args.max_steps} steps", flush=True)
    outcome = _run_system(simulation, directory, args, settings)
    if outcome["error"] is not None:
        error = outcome["error"]
        print(f"flutterscope demo: the simulation failed: {type(error).__name__}: {error}",
              file=sys.stderr)
        return 1
    tracker = outcome["tracker"]
    final = tracker.latest_prediction_
    # The answer the service stopped the run on; samples already on their way came in after
    # the STOP, so the last prediction is a later one.
    at_stop = outcome["predictions"].get(tracker.monitor_.converged_at_step_, final)
    _print_table(at_stop, final, exact_flutter, (pk, table), outcome, args.max_steps, tracker)
    if final is not None and final.identifiable:
        from flutterscope.figures.diagram import predicted_diagram_figure
        from flutterscope.figures.save import save_figure

        save_figure(predicted_diagram_figure(final, tracker.run), directory / "flutter.png")
    print(f"wrote {directory}/recording.mcap, view.rrd" +
          (", flutter.png" if (directory / "flutter.png").exists() else ""))
    converged = tracker.monitor_.converged_
    accurate = (at_stop is not None and at_stop.flutter_dynamic_pressure is not None
                and abs(at_stop.flutter_dynamic_pressure / exact_flutter - 1) <= 0.01)
    return 0 if converged and accurate else 1


def _run_system(simulation, directory: Path, args, settings: TrackerSettings) -> dict:
    """Router, service, recorder and view in this process; the simulation in a thread.

    The thread is not a daemon (zenoh's callback threads of the simulation's session would
    be daemons too, and one woken after finalization began aborts the process:
    docs/architecture.md). Whatever ends the wait (Ctrl-C), the simulation is told to stop
    at its next sample and joined while the router and the service still run.
    """
    import contextlib

    from flutterscope.cli.watch import open_view
    from flutterscope.files.recording import RecordingWriter
    from flutterscope.live.service import WatchService
    from flutterscope.live.signals import how_ended, stop_on_signals
    from flutterscope.online.records import PredictionRecord
    from flutterscope.wire.convert import settings_message
    from flutterscope.wire.session import free_port, open_session
    from tqdm import tqdm

    port = free_port()
    published = {"steps": 0, "stopped": False, "error": None}
    stop = threading.Event()
    predictions = {}  # by step

    def on_samples(run_id, last_step, n_samples) -> None:
        if progress.n == 0:  # time from the first sample, not from the set-up before it
            progress.reset()  # (its seconds made the first estimate hours; tqdm keeps the total)
        progress.update(n_samples)

    def on_record(run_id, record) -> None:
        if not isinstance(record, PredictionRecord):
            return  # an estimate of the current modes
        predictions[record.step] = record
        progress.set_postfix_str(progress_text(record))

    with contextlib.ExitStack() as stack:
        # Ctrl-C and SIGTERM end the service's loop between two polls, not inside a tracker's
        # update or a recording's write, and are held off until everything is closed
        interruption = stack.enter_context(stop_on_signals())
        view = open_view(args.viewer, None, save_path=directory / "view.rrd")
        # closed however the rest fails: a served viewer would outlive us, holding its port
        stack.callback(view.close)
        # on a terminal only (as analyze's): in a log its carriage-return frames are noise
        progress = tqdm(total=args.max_steps, unit="step", desc="identified", leave=True,
                        disable=None)
        stack.callback(progress.close)
        session = stack.enter_context(open_session(role="router", port=port))
        recorder = stack.enter_context(RecordingWriter(directory / "recording.mcap"))
        recorder.write_settings(settings_message(settings))  # as watch --record: for analyze
        service = stack.enter_context(
            WatchService(session, settings=settings, view=view, recorder=recorder,
                         on_record=on_record, on_samples=on_samples, source="flutterscope demo")
        )
        thread = threading.Thread(target=_simulate, name="flutterscope demo simulation",
                                  args=(simulation, port, args.pace, published, stop))
        thread.start()

        def done() -> bool:
            # A simulation that died before announcing its run never finishes one: its
            # error ends the wait too.
            failed = not thread.is_alive() and published["error"] is not None
            return failed or simulation.info.run_id in service.finished

        try:
            service.run(interruption.event, until=done)
            if interruption.event.is_set():
                interruption.end_command()  # exit status 130 (Ctrl-C) or 143 (SIGTERM)
        except BaseException as error:
            stop.set()  # (the run has not ended: it would go on to --max-steps)
            thread.join()
            if isinstance(error, KeyboardInterrupt | SystemExit):
                how = how_ended(interruption.signal_number)
                progress.write(f"flutterscope demo: {how}; the simulation stopped after "
                               f"{published['steps']} of its {args.max_steps} steps",
                               file=sys.stderr)
            raise
        thread.join()
    return {"tracker": service.finished.get(simulation.info.run_id), "predictions": predictions,
            **published}


def progress_text(record) -> str:
    """What the progress bar says of a
    :class:`~flutterscope.online.records.PredictionRecord`: the flutter point and its
    interval's half-width in per cent (none for a point at 0 Pa, which has no relative
    width), and whether it converged."""
    flutter, interval = record.flutter_dynamic_pressure, record.flutter_interval
    if flutter is None:
        text = "no flutter predicted yet"
    else:
        text = f"flutter {flutter:.5g} Pa"
        if interval is not None and flutter > 0:
            text += f" +-{50 * (interval[1] - interval[0]) / flutter:.2g} %"
    return text + (", converged" if record.converged else "")


def _simulate(simulation, port: int, pace: float, published: dict,
              stop: threading.Event) -> None:
    """The built-in simulation as a solver runs: paced, publishing, obeying Control STOP;
    ended between two samples by ``stop``."""
    from flutterscope.adapters.publisher import RunPublisher
    from flutterscope.adapters.simulation_run import StreamInterrupted, stream_run

    try:
        with RunPublisher(simulation.info, role="client", port=port) as publisher:
            published["steps"], published["stopped"] = stream_run(
                simulation, publisher=publisher, pace=pace, stop=stop
            )
    except StreamInterrupted as interrupted:
        published["steps"] = interrupted.n_samples
    except Exception as error:  # reported by the main thread
        published["error"] = error


def _exact_velocity_flutter(model, aerodynamics, density: float, run_pressure: float) -> float:
    """The simulated system's exact flutter dynamic pressure [Pa] along the velocity at
    ``density`` [kg/m^3]: the eigenvalues of its state space (``model``'s structure closed
    with the rational ``aerodynamics`` the simulation integrates), tracked from no air up
    to 4 x the larger of ``run_pressure`` and the case's dynamic pressure [Pa] and located
    by root finding (:func:`~flutterscope.model.flutter.trace_branches`)."""
    import numpy as np
    from flutterscope.adapters.simulation_run import FLUTTER_SEARCH_FACTOR, FLUTTER_SEARCH_POINTS
    from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
    from flutterscope.model.flutter import trace_branches

    top = FLUTTER_SEARCH_FACTOR * max(run_pressure, model.dynamic_pressure)
    grid = np.linspace(0.0, top, FLUTTER_SEARCH_POINTS + 1)[1:]
    velocity = np.sqrt(2.0 * grid / density)
    eigenproblem = statespace_eigenproblem(model.mass, model.damping, model.stiffness,
                                           aerodynamics, model.reference_length)
    start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    flutter = trace_branches(eigenproblem, velocity, np.full_like(grid, density), start,
                             relative_tolerance=1e-10).flutter
    if flutter is None:
        raise UsageError(f"demo: the simulated system does not flutter up to {top:.4g} Pa "
                         f"along the velocity at {density:.4g} kg/m^3")
    return flutter.dynamic_pressure


def _print_table(at_stop, final, exact_flutter, reference, outcome, max_steps, tracker) -> None:
    """The answer at the stop and from every sample against the exact and p-k ones
    (``reference``: p-k's flutter point and the name of its table), and the flutter point at
    the stop in an engineer's units (Hz, EAS)."""
    import math

    from flutterscope.model.aeroelastic import equivalent_airspeed
    from flutterscope.online.predictions import sweep_text

    print()
    if at_stop is None or at_stop.flutter_dynamic_pressure is None:
        reason = at_stop.reason if at_stop is not None else "no prediction"
        print(f"no flutter predicted ({reason})")
        return
    rows = [(f"predicted at the stop (step {at_stop.step})", at_stop)]
    if final is not at_stop and final.flutter_dynamic_pressure is not None:
        rows.append((f"... from every sample (step {final.step})", final))
    rows = [(name, record.flutter_dynamic_pressure,
             "[{:.5g}, {:.5g}]".format(*(record.flutter_interval or (float("nan"),) * 2)))
            for name, record in rows]
    rows.append(("exact (simulated system)", exact_flutter, ""))
    pk, table = reference
    if pk is not None:
        rows.append((f"p-k on {table}", pk.dynamic_pressure, ""))
    frequency = "flutter frequency at the stop [Hz]"
    speed = "flutter EAS at the stop [m/s]"
    width = max(len(frequency), *(len(name) for name, _, _ in rows))
    print(f"{'flutter dynamic pressure':<{width}} {'[Pa]':>10}  {'error':>8}  95 % interval [Pa]")
    for name, value, interval in rows:
        print(f"{name:<{width}} {value:>10.6g}  {100 * (value / exact_flutter - 1):>+7.3f}%  "
              f"{interval}")
    print(f"(the flutter points {sweep_text(tracker.run.condition, at_stop)}; the interval "
          "covers the fit's noise, not an integration error or a model bias: "
          "docs/accuracy.md)")
    print(f"{frequency:<{width}} {at_stop.flutter_frequency / (2 * math.pi):>10.5g}")
    eas = equivalent_airspeed(at_stop.flutter_dynamic_pressure)
    print(f"{speed:<{width}} {eas:>10.5g}")
    converged_at = tracker.monitor_.converged_at_step_
    steps_used = outcome["steps"]
    print(f"steps used: {steps_used} of {max_steps} "
          + (f"(converged at step {converged_at}, stopped early: "
             f"{100 * (1 - steps_used / max_steps):.0f} % saved)" if outcome["stopped"]
             else "(not stopped early)"))
