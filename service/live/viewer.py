"""The live rerun view of every run the service follows.

One rerun recording holds all runs, each under ``runs/<run_id>/``::

    diagram/damping/..., diagram/frequency/...  the predicted flutter diagram
    estimate/frequency/<mode>[_reference]       current frequency [Hz], with the run's
    estimate/damping_ratio/<mode>[_reference]   exact value when it knows one
    flutter/{estimate,low,high,reference}       the flutter point against time [m/s EAS]
    status/summary                              the answer in a few lines
    status/{identifiable,converged}             the same as 0/1 series (data, not shown)
    signals/q/<mode>, signals/force/<mode>      q and f against time

The flutter diagram is drawn against the equivalent airspeed ``EAS = sqrt(2 q / rho_0)``
(``rho_0`` the ISA sea-level density): EAS is exactly the dynamic pressure in speed units
whatever the prediction varies (by default the density at the run's true airspeed; with
``--sweep velocity`` the velocity at the run's density, said on the axis and in the
status), the run's own point at the run's EAS. A run the view is given no velocity for is
drawn against dynamic pressure. Frequencies are shown in Hz (the service's records are in rad/s).

What is rerun's and what is drawn by hand: rerun's time series are always against a
timeline, and it has no x-y plot, so the diagram is drawn into a 2-D view as line strips on a
canvas of its own (:data:`WIDTH` x :data:`HEIGHT`, y downwards) with axes, grid, tick labels
as point labels, each branch's interval band (damping ratio and frequency) as a fill of
thin translucent vertical strokes (rerun has no filled area in 2-D), the run's EAS as a
dashed line, the flutter point with its interval as a shaded column, and labels placed
where they do not collide (rerun places a label centred under its point and does not move
labels apart). The blueprint fixes
the 2-D views' visible bounds to the canvas with its margins, so nothing is cropped at any
panel size. Everything against time is rerun's own time series, showing the whole run. The
default blueprint lays each run out in one tab: the diagram large on the left, the status,
the flutter point against time, the current estimates and the signals on the right; a file
opened in the viewer starts at its end (the time panel follows the latest data). Timelines:
``step`` (sample number) and ``time`` (simulated time [s]).

The view is a thin shell over :class:`rerun.RecordingStream`: it takes plain arrays, so the
service, the offline analysis and the tests drive it the same way. Where it goes (spawn,
serve, save, connect, none) is :mod:`flutterscope.live.viewer_sinks`.
"""

from __future__ import annotations

import logging
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from flutterscope.live.viewer_sinks import (
    VIEWER_MODES,
    ViewerTarget,
    grpc_url,
    start_viewer_process,
    stop_process,
)
from flutterscope.model.aeroelastic import equivalent_airspeed
from flutterscope.wire.session import free_port

logger = logging.getLogger(__name__)

APPLICATION_ID = "flutterscope"

# Tableau 10 without its red, which marks flutter: one colour per mode in every panel.
MODE_COLOURS = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [148, 103, 189], [140, 86, 75],
        [227, 119, 194], [188, 189, 34], [23, 190, 207], [127, 127, 127],
    ],
    dtype=np.uint8,
)
FLUTTER_COLOUR = (235, 50, 50)
RUN_COLOUR = (235, 235, 235)  # neutral: no branch has it
GREY = (150, 150, 150)
GRID = (55, 55, 55)
BAND_ALPHA = 80
# The diagram canvas: x in [0, WIDTH], y in [0, HEIGHT] (2-D views draw y downwards), and
# the margins the view shows around it: tick labels left and below, the run's and the
# flutter point's labels above, the branches' names right, the axis title and what the bands
# are below.
WIDTH, HEIGHT = 190.0, 80.0
BOUNDS_X, BOUNDS_Y = (-20.0, WIDTH + 30.0), (-19.0, HEIGHT + 22.0)
BAND_STROKES = 320  # vertical strokes across the canvas width that fill a band


@dataclass
class _RunLayout:
    modes: tuple[str, ...]
    dynamic_pressure: float
    velocity: float | None
    density: float | None
    reference_frequency: np.ndarray | None
    reference_damping_ratio: np.ndarray | None
    reference_flutter_dynamic_pressure: float | None
    #: What the predictions vary (:data:`~flutterscope.ident.data.SWEEPS`).
    sweep: str = "density"
    last_prediction_wall_time: float = field(default=-np.inf)
    converged_at_step: int | None = None
    stop_step: int | None = None
    last_status: dict | None = None
    last_status_text: str | None = None

    def speed(self, dynamic_pressure):
        """The diagram's abscissa: EAS [m/s] of ``dynamic_pressure`` [Pa], or the dynamic
        pressure itself for a run without a velocity."""
        if self.velocity is None:
            return np.asarray(dynamic_pressure, dtype=float)
        return equivalent_airspeed(dynamic_pressure)

    @property
    def speed_title(self) -> str:
        return ("dynamic pressure [Pa]" if self.velocity is None
                else "equivalent airspeed EAS = \u221a(2 q / 1.225 kg/m\u00b3) [m/s]")

    @property
    def along(self) -> str:
        """What the prediction is along, from the run's condition: "V = 78.6 m/s, density
        varied" or "rho = 1.225 kg/m^3, velocity varied"; '' without a velocity."""
        if self.velocity is None:
            return ""
        if self.sweep == "velocity" and self.density is not None:
            return f"\u03c1 = {self.density:.4g} kg/m\u00b3, velocity varied"
        return f"V = {self.velocity:.4g} m/s, density varied"

    def speed_text(self, dynamic_pressure: float) -> str:
        if self.velocity is None:
            return f"{dynamic_pressure:.4g} Pa"
        return f"{float(self.speed(dynamic_pressure)):.4g} m/s"
    # the step of the last prediction logged: the same one again only redraws its diagram
    last_prediction_step: int | None = None


class LiveView:
    """Log the runs the service follows into one rerun recording.

    Parameters
    ----------
    stream : rerun.RecordingStream or None
        Where to log; None makes every method a no-op (``--viewer none``).
    min_prediction_interval : float, default 0.25
        Wall-clock seconds between two drawn flutter diagrams of one run: predictions that
        come faster are not drawn (their scalars still are), so the view never falls behind.
    """

    def __init__(
        self, stream: rr.RecordingStream | None, *, min_prediction_interval: float = 0.25
    ) -> None:
        self.stream = stream
        self.min_prediction_interval = min_prediction_interval
        self.processes: list[subprocess.Popen] = []
        self.serving: list[subprocess.Popen] = []
        #: where a viewer connects to a ``serve`` server (``rerun URL``); None otherwise
        self.serving_url: str | None = None
        self._runs: dict[str, _RunLayout] = {}

    @classmethod
    def open(
        cls,
        target: ViewerTarget,
        *,
        save_path: Path | None = None,
        recording_id: str | None = None,
        min_prediction_interval: float = 0.25,
    ) -> LiveView:
        """Open the sinks ``target`` names, plus an .rrd copy at ``save_path`` if given."""
        sinks: list = []
        processes: list[subprocess.Popen] = []
        if target.kind in ("spawn", "serve"):
            port = free_port() if target.port is None else target.port
            processes.append(start_viewer_process(target.kind, port))
            sinks.append(rr.GrpcSink(grpc_url(port)))
        elif target.kind == "save":
            sinks.append(rr.FileSink(str(target.path)))
        elif target.kind == "connect":
            sinks.append(rr.GrpcSink(target.url))
        elif target.kind != "none":
            raise ValueError(
                f"viewer: expected one of {{{', '.join(VIEWER_MODES)}}}; found "
                f"{target.kind!r}"
            )
        if save_path is not None and save_path != target.path:
            sinks.append(rr.FileSink(str(save_path)))
        if not sinks:
            return cls(None)
        stream = rr.RecordingStream(
            APPLICATION_ID, recording_id=recording_id, send_properties=False
        )
        stream.set_sinks(*sinks)
        view = cls(stream, min_prediction_interval=min_prediction_interval)
        view.processes = processes
        if target.kind == "serve":
            view.serving = list(processes)
            view.serving_url = grpc_url(port)
        return view

    def close(self) -> None:
        """Flush everything to the sinks. A spawned viewer window keeps running, so that the
        person watching can go on looking; a headless ``serve`` server is stopped with us
        (it would otherwise outlive the service, holding a port).

        A viewer that cannot take what is left (``connect:URL`` to a viewer that is not
        there, one that went away) is one warning, not an error: only the live view is
        incomplete, the service's results and its ``--record`` file are not."""
        stream, self.stream = self.stream, None
        if stream is not None:
            try:
                stream.flush()
                stream.disconnect()
            except RuntimeError as error:  # rerun's gRPC sink gave up connecting
                logger.warning("the live view is incomplete: %s", " ".join(str(error).split()))
        for process in self.serving:
            stop_process(process, timeout=10.0)
        self.serving.clear()

    # ---------------------------------------------------------------- runs and blueprint

    def add_run(
        self,
        run_id: str,
        modes: tuple[str, ...],
        dynamic_pressure: float,
        *,
        velocity: float | None = None,
        density: float | None = None,
        reference_frequency: np.ndarray | None = None,
        reference_damping_ratio: np.ndarray | None = None,
        reference_flutter_dynamic_pressure: float | None = None,
        sweep: str = "density",
    ) -> None:
        """Register a run: series styles, and a blueprint with one more tab.

        Parameters
        ----------
        modes : tuple of str, length n_modes
        dynamic_pressure : float
            The run's own dynamic pressure [Pa].
        velocity, density : float, optional
            The run's true airspeed [m/s] and air density [kg/m^3]; with a velocity the
            diagram is drawn against EAS, without against dynamic pressure.
        reference_frequency, reference_damping_ratio : ndarray, shape (n_modes,), optional
            Exact values at the run's dynamic pressure [rad/s], [-].
        reference_flutter_dynamic_pressure : float, optional
            Exact flutter dynamic pressure [Pa].
        sweep : {'density', 'velocity'}
            What the service's predictions vary (``TrackerSettings.sweep``): said on the
            diagram's axis and in the status.
        """
        run = _RunLayout(
            tuple(modes),
            float(dynamic_pressure),
            None if velocity is None else float(velocity),
            None if density is None else float(density),
            None if reference_frequency is None else np.asarray(reference_frequency, float),
            None if reference_damping_ratio is None else np.asarray(reference_damping_ratio, float),
            reference_flutter_dynamic_pressure,
            sweep,
        )
        self._runs[run_id] = run
        if self.stream is None:
            return
        root = f"runs/{run_id}"
        for index, mode in enumerate(modes):
            colour = mode_colour(index)
            for group in ("signals/q", "signals/force"):
                self._static(f"{root}/{group}/{mode}", rr.SeriesLines(colors=colour, names=mode))
            # estimates come every few hundred samples: dots; the exact value: a thin line
            for group in ("estimate/frequency", "estimate/damping_ratio"):
                self._static(f"{root}/{group}/{mode}",
                             rr.SeriesPoints(colors=colour, names=mode, marker_sizes=1.5))
                self._static(f"{root}/{group}/{mode}_reference",
                             rr.SeriesLines(colors=_faded(colour), names=f"{mode} exact",
                                            widths=5.0))
        for name, colour, width in (("estimate", FLUTTER_COLOUR, 2.0),
                                    ("low", GREY, 1.0), ("high", GREY, 1.0),
                                    ("reference", RUN_COLOUR, 1.0)):
            label = {"estimate": "predicted", "low": "95 % low", "high": "95 % high",
                     "reference": "exact"}[name]
            self._static(f"{root}/flutter/{name}",
                         rr.SeriesLines(colors=colour, names=label, widths=width))
        for name in ("identifiable", "converged"):
            self._static(f"{root}/status/{name}", rr.SeriesLines(names=name))
        self.stream.send_blueprint(blueprint(list(self._runs), self._runs), make_active=True)

    def _static(self, path: str, archetype) -> None:
        self.stream.log(path, archetype, static=True)

    # ---------------------------------------------------------------- data

    def log_samples(
        self, run_id: str, step: np.ndarray, time_s: np.ndarray, q: np.ndarray,
        force: np.ndarray,
    ) -> None:
        """q and f of a batch of samples.

        Parameters
        ----------
        step : ndarray of int, shape (n_samples,)
        time_s : ndarray, shape (n_samples,)
            Simulated time [s].
        q, force : ndarray, shape (n_samples, n_modes)
            Generalized coordinates (the units of the run's modes, e.g. m and rad) and
            generalized aerodynamic forces (their work-conjugates, e.g. N and N m).
        """
        if self.stream is None or len(step) == 0:
            return
        indexes = _time_columns(step, time_s)
        root = f"runs/{run_id}/signals"
        for index, mode in enumerate(self._runs[run_id].modes):
            self.stream.send_columns(
                f"{root}/q/{mode}", indexes=indexes, columns=rr.Scalars.columns(scalars=q[:, index])
            )
            self.stream.send_columns(
                f"{root}/force/{mode}", indexes=indexes,
                columns=rr.Scalars.columns(scalars=force[:, index]),
            )

    def log_estimate(
        self, run_id: str, step: int, time_s: float, frequency: np.ndarray,
        damping_ratio: np.ndarray, *, identifiable: bool,
    ) -> None:
        """Current frequency [rad/s] and damping ratio [-] per mode, shape (n_modes,);
        the view shows the frequency in Hz."""
        if self.stream is None:
            return
        run = self._runs[run_id]
        self._set_time(step, time_s)
        root = f"runs/{run_id}"
        for index, mode in enumerate(run.modes):
            if identifiable:
                self.stream.log(f"{root}/estimate/frequency/{mode}",
                                rr.Scalars(hertz(frequency[index])))
                self.stream.log(
                    f"{root}/estimate/damping_ratio/{mode}", rr.Scalars(damping_ratio[index])
                )
            if run.reference_frequency is not None:
                self.stream.log(
                    f"{root}/estimate/frequency/{mode}_reference",
                    rr.Scalars(hertz(run.reference_frequency[index])),
                )
            if run.reference_damping_ratio is not None:
                self.stream.log(
                    f"{root}/estimate/damping_ratio/{mode}_reference",
                    rr.Scalars(run.reference_damping_ratio[index]),
                )
        self.stream.log(f"{root}/status/identifiable", rr.Scalars(float(identifiable)))

    def log_prediction(
        self,
        run_id: str,
        step: int,
        time_s: float,
        *,
        dynamic_pressure: np.ndarray,
        damping_ratio: np.ndarray,
        frequency: np.ndarray,
        flutter_dynamic_pressure: float | None,
        flutter_interval: tuple[float, float] | None,
        damping_band: tuple[np.ndarray, np.ndarray] | None = None,
        frequency_band: tuple[np.ndarray, np.ndarray] | None = None,
        flutter_frequency: float | None,
        identifiable: bool,
        converged: bool,
        reason: str,
        flutter_mode: int | None = None,
        force_draw: bool = False,
    ) -> None:
        """One prediction: the flutter point against time, the status, and the diagram.

        Parameters
        ----------
        dynamic_pressure : ndarray, shape (n_points,)
            Grid [Pa]; empty for a flutter point alone (``flutter_point_only``), which
            leaves the last diagram drawn.
        damping_ratio, frequency : ndarray, shape (n_points, n_modes)
            Tracked branches [-], [rad/s].
        damping_band : (ndarray, ndarray), each shape (n_points, n_modes), optional
            Low and high edges of each damping ratio's interval [-], drawn as a band.
        frequency_band : (ndarray, ndarray), each shape (n_points, n_modes), optional
            The same of each frequency [rad/s].
        flutter_dynamic_pressure, flutter_interval, flutter_frequency
            The predicted flutter point [Pa], its interval [Pa] and frequency [rad/s];
            None when no crossing was found.
        flutter_mode : int, optional
            Index of the branch that goes unstable (named in the status).
        force_draw : bool
            Draw the diagram even if the last one was drawn less than
            ``min_prediction_interval`` ago (the final prediction of a run).
        """
        if self.stream is None:
            return
        run = self._runs[run_id]
        root = f"runs/{run_id}"
        self._set_time(step, time_s)
        # one row per prediction, however often it is drawn (a run's last one, again)
        if run.last_prediction_step != step:
            run.last_prediction_step = step
            if flutter_dynamic_pressure is not None:
                self.stream.log(f"{root}/flutter/estimate",
                                rr.Scalars(float(run.speed(flutter_dynamic_pressure))))
                if flutter_interval is not None:
                    self.stream.log(f"{root}/flutter/low",
                                    rr.Scalars(float(run.speed(flutter_interval[0]))))
                    self.stream.log(f"{root}/flutter/high",
                                    rr.Scalars(float(run.speed(flutter_interval[1]))))
            # The RunInfo's exact flutter point is along the density: of a velocity sweep's
            # predictions it is another point
            if run.reference_flutter_dynamic_pressure is not None and run.sweep == "density":
                reference = run.reference_flutter_dynamic_pressure
                self.stream.log(f"{root}/flutter/reference",
                                rr.Scalars(float(run.speed(reference))))
            self.stream.log(f"{root}/status/converged", rr.Scalars(float(converged)))
            if converged and run.converged_at_step is None:
                run.converged_at_step = int(step)
            run.last_status = dict(step=int(step), flutter_q=flutter_dynamic_pressure,
                                   interval=flutter_interval, flutter_frequency=flutter_frequency,
                                   flutter_mode=flutter_mode, identifiable=identifiable,
                                   converged=converged, reason=reason)
            self._log_status(run_id)
        now = time.monotonic()
        if not identifiable or len(dynamic_pressure) == 0 or (  # (a followed flutter point's)
            not force_draw and now - run.last_prediction_wall_time < self.min_prediction_interval
        ):
            return
        run.last_prediction_wall_time = now
        grid = np.asarray(dynamic_pressure, dtype=float)
        flutter = None
        if flutter_dynamic_pressure is not None:
            flutter = (flutter_dynamic_pressure, flutter_interval)
        self._draw_diagram(f"{root}/diagram/damping", run, grid, np.asarray(damping_ratio),
                           damping_band, flutter, 0.0, damping=True)
        self._draw_diagram(f"{root}/diagram/frequency", run, grid, hertz(np.asarray(frequency)),
                           None if frequency_band is None else tuple(hertz(np.asarray(edge))
                                                                     for edge in frequency_band),
                           flutter,
                           None if flutter_frequency is None else hertz(flutter_frequency),
                           damping=False)

    def log_stop(self, run_id: str, step: int, time_s: float, reason: str) -> None:
        """The service sent the run its stop at ``step``; the status says so."""
        if self.stream is None:
            return
        run = self._runs[run_id]
        run.stop_step = int(step)
        self._set_time(step, time_s)
        self._log_status(run_id)

    def _set_time(self, step: int, time_s: float) -> None:
        self.stream.set_time("step", sequence=int(step))
        self.stream.set_time("time", duration=float(time_s))

    def _log_status(self, run_id: str) -> None:
        run = self._runs[run_id]
        if run.last_status is None:
            return
        text = status_markdown(run, **run.last_status)
        if text == run.last_status_text:  # a run's final prediction comes twice
            return
        run.last_status_text = text
        self.stream.log(f"runs/{run_id}/status/summary",
                        rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    # ---------------------------------------------------------------- the diagram

    def _draw_diagram(
        self,
        path: str,
        run: _RunLayout,
        grid: np.ndarray,
        values: np.ndarray,
        band: tuple[np.ndarray, np.ndarray] | None,
        flutter: tuple[float, tuple[float, float] | None] | None,
        flutter_value: float | None,
        *,
        damping: bool,
    ) -> None:
        """One panel of the diagram on its own canvas: ``values`` (n_points, n_modes) over
        ``grid`` [Pa] against EAS (or dynamic pressure), the band's edges (each like
        ``values``) as a translucent fill, the run's EAS and the flutter point with its
        interval. A panel clears the band of an earlier prediction when this one has none.
        """
        band = None if band is None or np.size(band[0]) == 0 else np.asarray(band, float)
        finite = values[np.isfinite(values)]
        if grid.size < 2 or finite.size == 0:
            return
        speed = run.speed(grid)
        x_range = (0.0, float(speed.max()))
        low, high = float(finite.min()), float(finite.max())
        if damping:
            low, high = min(low, 0.0), max(high, 0.0)  # the stability boundary always shows
        else:
            low = 0.0  # frequencies from zero, as engineers draw them
        if band is not None:  # the band widens the axis, by at most half the branches'
            spread = high - low or 1.0
            edges = band[np.isfinite(band)]
            if edges.size:
                if damping:
                    low = max(min(low, float(edges.min())), low - 0.5 * spread)
                high = min(max(high, float(edges.max())), high + 0.5 * spread)
        pad = 0.06 * (high - low or abs(high) or 1.0)
        y_range = (low - (0.0 if not damping and low == 0.0 else pad), high + pad)
        canvas = _Canvas(x_range, y_range)
        n_modes = values.shape[1]
        colours = [mode_colour(index) for index in range(n_modes)]

        strips, tick_labels, tick_positions, grid_lines = canvas.axes()
        self.stream.log(f"{path}/grid", rr.LineStrips2D(np.array(grid_lines), colors=GRID,
                                                        radii=0.12,
                                                        draw_order=0.0))
        self.stream.log(f"{path}/axes", rr.LineStrips2D(strips, colors=GREY, radii=0.2,
                                                        draw_order=3.0))
        self.stream.log(
            f"{path}/ticks",
            rr.Points2D(np.vstack([tick_positions, [[WIDTH / 2, HEIGHT + 8.0]]]),
                        labels=[*tick_labels, run.speed_title],
                        radii=0.01, colors=GREY, draw_order=9.0),
        )
        if damping and y_range[0] < 0 < y_range[1]:
            self.stream.log(f"{path}/zero", rr.LineStrips2D(
                [canvas(np.array(x_range), np.zeros(2))], colors=GREY, radii=0.3,
                draw_order=3.0))
        if band is not None:
            strokes, stroke_colours = [np.zeros((0, 2, 2))], [np.zeros((0, 4), np.uint8)]
            for index in range(n_modes):
                lows = canvas.v(band[0][:, index])
                highs = canvas.v(band[1][:, index])
                found = _band_strokes(canvas.u(speed), lows, highs)
                strokes.append(found)
                stroke_colours.append(np.tile(np.array([*colours[index], BAND_ALPHA],
                                                       dtype=np.uint8), (len(found), 1)))
            # one (n, 2, 2) array: rerun's fast path (a list of 600 strips takes 30 ms)
            self.stream.log(f"{path}/band", rr.LineStrips2D(
                np.concatenate(strokes), colors=np.concatenate(stroke_colours),
                radii=0.5 * WIDTH / BAND_STROKES, draw_order=1.0))
            # a well-identified run's band is thinner than the line: say what it is and how wide
            self.stream.log(f"{path}/band_note", rr.Points2D(
                [[WIDTH / 2, HEIGHT + 14.5]], labels=[band_note(band, "" if damping else " Hz")],
                radii=0.01, colors=GREY, draw_order=9.0))
        else:
            for name in ("band", "band_note"):
                self.stream.log(f"{path}/{name}", rr.Clear(recursive=False))
        branches = np.array([np.clip(canvas(speed, values[:, index]), [-1e3, 0.0],
                                         [1e3, HEIGHT]) for index in range(n_modes)])
        self.stream.log(f"{path}/branches", rr.LineStrips2D(
            branches, colors=colours, radii=0.45, draw_order=5.0))
        self.stream.log(f"{path}/branch_labels", rr.Points2D(
            _branch_label_positions([strip[-1, 1] for strip in branches]),
            labels=list(run.modes), colors=colours, radii=0.01, draw_order=9.0))
        # the run's own condition: a dashed vertical line, labelled above the frame
        u_run = float(canvas.u(run.speed(run.dynamic_pressure)))
        self.stream.log(f"{path}/run_dynamic_pressure", rr.LineStrips2D(
            _dashes(u_run), colors=RUN_COLOUR, radii=0.22, draw_order=4.0))
        self.stream.log(f"{path}/run_label", rr.Points2D(
            [[u_run, -8.0]], labels=[f"run {run.speed_text(run.dynamic_pressure)}"],
            colors=RUN_COLOUR, radii=0.01, draw_order=9.0))
        if flutter is None:
            for name in ("flutter_point", "flutter_interval", "flutter_label", "flutter_line"):
                self.stream.log(f"{path}/{name}", rr.Clear(recursive=False))
            return
        flutter_q, interval = flutter
        u_flutter = float(canvas.u(run.speed(flutter_q)))
        self.stream.log(f"{path}/flutter_line", rr.LineStrips2D(
            [[[u_flutter, 0.0], [u_flutter, HEIGHT]]], colors=(*FLUTTER_COLOUR, 160),
            radii=0.2, draw_order=4.0))
        if interval is not None:
            u_low, u_high = (float(u) for u in canvas.u(run.speed(np.asarray(interval))))
            columns = np.arange(u_low, u_high, 0.5 * WIDTH / BAND_STROKES)[:4 * BAND_STROKES]
            if columns.size == 0:
                columns = np.array([u_low])
            self.stream.log(f"{path}/flutter_interval", rr.LineStrips2D(
                np.stack([np.column_stack([columns, np.zeros_like(columns)]),
                          np.column_stack([columns, np.full_like(columns, HEIGHT)])], axis=1),
                colors=(*FLUTTER_COLOUR, 50), radii=0.5 * WIDTH / BAND_STROKES,
                draw_order=2.0))
        else:
            self.stream.log(f"{path}/flutter_interval", rr.Clear(recursive=False))
        label = f"flutter {run.speed_text(flutter_q)}"
        if run.velocity is not None:
            label += f" (q {_si(flutter_q, 'Pa')})"
        if not damping and flutter_value is not None:
            label += f", {flutter_value:.3g} Hz"
        self.stream.log(f"{path}/flutter_label", rr.Points2D(
            [[u_flutter, -15.5]], labels=[label], colors=FLUTTER_COLOUR, radii=0.01,
            draw_order=9.0))
        if flutter_value is not None:
            self.stream.log(f"{path}/flutter_point", rr.Points2D(
                canvas(np.array([run.speed(flutter_q)]), np.array([flutter_value])),
                radii=1.3, colors=FLUTTER_COLOUR, draw_order=7.0))
        else:
            self.stream.log(f"{path}/flutter_point", rr.Clear(recursive=False))


class _Canvas:
    """Map data coordinates onto the diagram canvas and draw its axes with tick labels."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float]) -> None:
        self.x_range, self.y_range = x_range, y_range

    def u(self, x) -> np.ndarray:
        x0, x1 = self.x_range
        return (np.asarray(x, float) - x0) / ((x1 - x0) or 1.0) * WIDTH

    def v(self, y) -> np.ndarray:
        y0, y1 = self.y_range
        return HEIGHT - (np.asarray(y, float) - y0) / ((y1 - y0) or 1.0) * HEIGHT

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.column_stack([self.u(x), self.v(y)])

    def axes(self):
        """The frame and tick marks, the tick labels and their anchors, the grid lines.

        rerun centres a label under its anchor: the x labels hang below the axis, the y
        labels sit left of it, lifted by half a line."""
        frame = np.array([[0, 0], [0, HEIGHT], [WIDTH, HEIGHT], [WIDTH, 0], [0, 0]],
                         dtype=float)
        strips, labels, positions, grid = [frame], [], [], []
        for value, text in tick_labels(*self.x_range):
            u = float(self.u(value))
            strips.append(np.array([[u, HEIGHT], [u, HEIGHT + 1.5]]))
            grid.append(np.array([[u, 0.0], [u, HEIGHT]]))
            labels.append(text)
            positions.append([u, HEIGHT + 2.0])
        for value, text in tick_labels(*self.y_range):
            v = float(self.v(value))
            strips.append(np.array([[-1.5, v], [0, v]]))
            grid.append(np.array([[0.0, v], [WIDTH, v]]))
            labels.append(text)
            positions.append([-9.0, v - 2.3])
        return strips, labels, np.array(positions), grid


def nice_ticks(low: float, high: float, count: int = 5) -> np.ndarray:
    """Round tick values (1, 2, 2.5, 5 times a power of ten) covering ``[low, high]``."""
    span = high - low
    if not np.isfinite(span) or span <= 0:
        return np.array([low])
    raw = span / count
    magnitude = 10.0 ** np.floor(np.log10(raw))
    step = magnitude * min(m for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw)
    return np.arange(np.ceil(low / step), np.floor(high / step) + 1) * step


def tick_labels(low: float, high: float, count: int = 5) -> list[tuple[float, str]]:
    """``nice_ticks`` with their labels, written to the decimals of the tick step, so
    that a tick at zero reads ``0``, never ``-0`` or ``1e-17``."""
    ticks = nice_ticks(low, high, count)
    if ticks.size < 2:
        return [(float(value), f"{value:.3g}") for value in ticks]
    step = ticks[1] - ticks[0]
    decimals = max(0, -int(np.floor(np.log10(step) + 1e-9)))
    if not np.isclose(round(step, decimals), step, rtol=1e-6, atol=0.0):
        decimals += 1  # 0.25, 2.5: one more digit
    labels = []
    for value in ticks:
        text = f"{value:.{decimals}f}"
        if "." in text:
            text = text.rstrip("0").rstrip(".")
        if float(text) == 0.0:
            text = "0"
        labels.append((float(value), text))
    return labels


def band_note(band: np.ndarray, unit: str) -> str:
    """What the bands of a panel are, with the widest half-width of ``band`` (low and high
    edges, shape (2, n_points, n_modes)) in ``unit``."""
    widths = np.abs(band[1] - band[0])
    half = 0.5 * float(np.max(widths[np.isfinite(widths)], initial=0.0))
    return (f"bands: 95 % interval of each branch from the fit's noise, half-width up to "
            f"{half:.2g}{unit}")


def hertz(omega):
    """rad/s to Hz."""
    return np.asarray(omega, dtype=float) / (2.0 * np.pi)


def mode_colour(index: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in MODE_COLOURS[index % len(MODE_COLOURS)])


def _faded(colour) -> tuple[int, int, int, int]:
    return (*(int(c) for c in colour), 90)


def _band_strokes(u: np.ndarray, v_low: np.ndarray, v_high: np.ndarray) -> np.ndarray:
    """Vertical strokes, shape (n, 2, 2), that fill the band between two edges over ``u``
    (canvas units), one per :data:`BAND_STROKES` th of the width, clipped to the frame."""
    columns = np.linspace(0.0, WIDTH, BAND_STROKES + 1)[:-1] + 0.5 * WIDTH / BAND_STROKES
    ok = np.isfinite(u) & np.isfinite(v_low) & np.isfinite(v_high)
    if ok.sum() < 2:
        return np.zeros((0, 2, 2))
    inside = columns[(columns >= u[ok].min()) & (columns <= u[ok].max())]
    top = np.clip(np.interp(inside, u[ok], np.minimum(v_low, v_high)[ok]), 0.0, HEIGHT)
    bottom = np.clip(np.interp(inside, u[ok], np.maximum(v_low, v_high)[ok]), 0.0, HEIGHT)
    keep = bottom > top
    inside, top, bottom = inside[keep], top[keep], bottom[keep]
    return np.stack([np.column_stack([inside, top]), np.column_stack([inside, bottom])], axis=1)


def _dashes(u: float, dash: float = 2.5, gap: float = 1.5) -> np.ndarray:
    """A dashed vertical line at ``u`` over the frame's height, shape (n, 2, 2)."""
    starts = np.arange(0.0, HEIGHT, dash + gap)
    ends = np.minimum(starts + dash, HEIGHT)
    return np.stack([np.column_stack([np.full_like(starts, u), starts]),
                     np.column_stack([np.full_like(starts, u), ends])], axis=1)


def _branch_label_positions(ends: list[float], gap: float = 6.5) -> np.ndarray:
    """Anchors of the branches' names right of the frame, at each branch's last point,
    pushed apart so that no two overlap (labels hang ``2.3`` below their anchor)."""
    order = np.argsort(ends)
    placed = np.empty(len(ends))
    previous = -np.inf
    for index in order:
        previous = max(float(ends[index]), previous + gap)
        placed[index] = previous
    overflow = placed.max(initial=0.0) - (HEIGHT + 4.0)
    if overflow > 0:  # moved below the frame: shift the column up, spacing kept
        placed -= overflow
    return np.column_stack([np.full(len(ends), WIDTH + 15.0), placed - 2.3])


def _time_columns(step: np.ndarray, time_s: np.ndarray) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn("step", sequence=np.asarray(step, dtype=np.int64)),
        rr.TimeColumn("time", duration=np.asarray(time_s, dtype=float)),
    ]


def _si(value: float, unit: str) -> str:
    """``12.3 kPa`` style: three significant digits and a prefix."""
    for factor, prefix in ((1e6, "M"), (1e3, "k")):
        if abs(value) >= factor:
            return f"{value / factor:.4g} {prefix}{unit}"
    return f"{value:.4g} {unit}"


def status_markdown(run: _RunLayout, *, step, flutter_q, interval, flutter_frequency,
                    flutter_mode, identifiable, converged, reason) -> str:
    """The status in a few lines, the answer first: the predicted flutter point, its
    interval and what that interval covers, the exact value when known, convergence and
    the stop, then the run itself."""
    lines = []
    if flutter_q is not None:
        head = f"**flutter {run.speed_text(flutter_q)}**"
        if run.velocity is not None:
            head += f" EAS, q {_si(flutter_q, 'Pa')}"
        if flutter_frequency is not None:
            head += f", {float(hertz(flutter_frequency)):.3g} Hz"
        if flutter_mode is not None and 0 <= flutter_mode < len(run.modes):
            head += f" ({run.modes[flutter_mode]})"
        lines.append(head)
        if interval is not None:
            # in per cent of the dynamic pressure, as the stop's reason, --tolerance and
            # analyze say it (of the EAS, which goes as its square root, it would be half)
            half = (50.0 * (interval[1] - interval[0]) / flutter_q if flutter_q
                    else float("nan"))
            low, high = (float(run.speed(value)) for value in interval)
            # enough decimals to tell the two ends apart
            digits = 1 if not high > low else int(min(6, max(1, 1 - np.floor(
                np.log10(0.5 * (high - low))))))
            unit = "Pa" if run.velocity is None else "m/s EAS"
            lines.append(f"95 % interval of q \u00b1{half:.3g} % ({low:.{digits}f} to "
                         f"{high:.{digits}f} {unit}): the fit's noise only, not model or "
                         "time-step error")
        # a zero is no answer to compare with; the RunInfo's is along the density
        if run.reference_flutter_dynamic_pressure and run.sweep == "density":
            exact = run.reference_flutter_dynamic_pressure
            error = 100.0 * (flutter_q / exact - 1.0)
            exact_text = run.speed_text(exact)
            if run.velocity is not None:
                exact_text += f" EAS, q {_si(exact, 'Pa')}"
            lines.append(f"exact {exact_text}: predicted q {error:+.3g} %")
    elif identifiable:
        lines.append("**no flutter** in the predicted range")
    else:
        lines.append(f"**not identifiable yet**: {reason}")
    state = (f"converged since step {run.converged_at_step}" if run.converged_at_step
             is not None else "not converged")
    if run.stop_step is not None:
        state += f", stop sent at step {run.stop_step}"
    lines.append(f"{state}; step {step}")
    speed = (f"{run.speed_text(run.dynamic_pressure)} EAS, " if run.velocity is not None
             else "")
    density = f", \u03c1 {run.density:.4g} kg/m\u00b3" if run.density is not None else ""
    along = f"; predicted at its {run.along}" if run.along else ""
    lines.append(f"run: {speed}q {_si(run.dynamic_pressure, 'Pa')}{density}{along}")
    return "  \n".join(lines)


def blueprint(run_ids: list[str], runs: dict[str, _RunLayout] | None = None) -> rrb.Blueprint:
    """The default layout, one tab per run: the flutter diagram (damping over frequency,
    against EAS) large on the
    left; on the right the status, the flutter point against time, the current estimates
    over the whole run and the signals. The time panel follows the latest data, so a file
    opens at its end."""
    runs = runs or {}
    whole_run = rrb.TimeAxis(view_range=rrb.TimeRange(
        start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()))
    bounds = rrb.VisualBounds2D(x_range=BOUNDS_X, y_range=BOUNDS_Y)
    hidden = rrb.PlotLegend(visible=False)
    tabs = []
    for run_id in run_ids:
        root = f"/runs/{run_id}"
        run = runs.get(run_id)
        speed = "EAS" if run is None or run.velocity is not None else "dynamic pressure"
        unit = "m/s EAS" if run is None or run.velocity is not None else "Pa"
        # what the prediction is along: the run's velocity with the density varied, or
        # its density with the velocity varied
        along = "" if run is None or not run.along else f" at the run's {run.along}"
        tabs.append(rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin=f"{root}/diagram/damping", visual_bounds=bounds,
                                  name=f"predicted damping ratio [-] (> 0 stable) vs {speed}"
                                  f"{along}; band: 95 %"),
                rrb.Spatial2DView(origin=f"{root}/diagram/frequency", visual_bounds=bounds,
                                  name=f"predicted frequency [Hz] vs {speed}{along}; band: "
                                  "95 %"),
            ),
            rrb.Vertical(
                rrb.TextDocumentView(origin=f"{root}/status/summary", name="status"),
                rrb.TimeSeriesView(origin=f"{root}/flutter", axis_x=whole_run,
                                   plot_legend=rrb.PlotLegend(corner="RightBottom"),
                                   name=f"flutter [{unit}] vs time: predicted (red), 95 % "
                                   "(grey), exact (white)"),
                rrb.TimeSeriesView(origin=f"{root}/estimate/frequency", axis_x=whole_run,
                                   axis_y=_estimate_axis(run, "frequency"), plot_legend=hidden,
                                   name="frequency [Hz] at the run: estimates (dots), exact "
                                   "(broad line)"),
                rrb.TimeSeriesView(origin=f"{root}/estimate/damping_ratio", axis_x=whole_run,
                                   axis_y=_estimate_axis(run, "damping"), plot_legend=hidden,
                                   name="damping ratio [-] at the run: estimates, exact"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin=f"{root}/signals/q", name="q per mode"),
                    rrb.TimeSeriesView(origin=f"{root}/signals/force", name="f per mode"),
                ),
                row_shares=[1.25, 1.25, 1.0, 1.0, 1.2],
            ),
            column_shares=[3.0, 2.0],
            name=run_id,
        ))
    return rrb.Blueprint(
        rrb.Tabs(*tabs) if tabs else rrb.Grid(),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", play_state="following"),
    )


def _estimate_axis(run: _RunLayout | None, kind: str) -> rrb.ScalarAxis | None:
    """A y range that keeps the exact values off the panel's edges, when they are known
    (else rerun scales to the data)."""
    if run is None:
        return None
    if kind == "frequency" and run.reference_frequency is not None:
        # from a little below zero: a tick at zero on the bottom edge runs into the time axis's
        # first label
        top = 1.25 * float(hertz(run.reference_frequency).max())
        return rrb.ScalarAxis(range=(-0.06 * top, top))
    if kind == "damping" and run.reference_damping_ratio is not None:
        low = min(0.0, float(run.reference_damping_ratio.min()))
        high = max(0.0, float(run.reference_damping_ratio.max()))
        pad = 0.5 * (high - low or 0.1)
        return rrb.ScalarAxis(range=(low - pad, high + pad))
    return None
