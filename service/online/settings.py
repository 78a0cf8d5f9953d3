"""The identification settings of a run: one frozen value from the command line (or the
library's caller) to :class:`~flutterscope.online.tracker.RunTracker`.

:class:`TrackerSettings` is the only description of the tracker's options: its fields are
the options, its defaults the defaults, its ``__post_init__`` their checks. The command line
builds its options from the fields (:mod:`flutterscope.cli.tracker_options`) and the wire
records the recorded ones as the ``TrackerSettings`` message
(:func:`flutterscope.wire.convert.settings_message`), so the three cannot drift apart
(tests/test_cli_tracker_options.py pins them to each other).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields

import numpy as np
from flutterscope.ident.data import SWEEPS
from flutterscope.online.monitor import validate_window_fraction
from flutterscope.validation import validate_count, validate_number

#: ``--model`` names and what they build. "rational" is the one that predicts best at
#: other dynamic pressures (docs/accuracy.md); "coupled" gives the current modes only.
MODEL_NAMES = ("rational", "mimo", "mimo0", "mimo-ar", "coupled")


def check_model(model) -> str:
    """``model`` if it is one of :data:`MODEL_NAMES`, or ValueError listing them."""
    if model not in MODEL_NAMES:
        raise ValueError(f"model: expected one of {{{', '.join(MODEL_NAMES)}}}; found {model!r}")
    return model


def check_fixed_lags(fixed_lags, model: str) -> tuple[float, ...] | None:
    """``fixed_lags`` as a tuple of floats (None: estimate the lag roots), or ValueError.

    The roots are the rational model's ``beta_j`` in reduced frequency [-]: finite, > 0 and
    distinct, at least one; only ``model`` "rational" has them.
    """
    if fixed_lags is None:
        return None
    if model != "rational":
        raise ValueError(
            f"fixed_lags: expected the 'rational' model (the one with lag roots); found model "
            f"{model!r}"
        )
    roots = tuple(float(value) for value in np.asarray(fixed_lags, dtype=float).reshape(-1))
    if not roots or not all(np.isfinite(root) and root > 0 for root in roots) \
            or len(set(roots)) != len(roots):
        raise ValueError(
            "fixed_lags: expected one or more distinct finite reduced frequencies > 0; found "
            f"{fixed_lags!r}"
        )
    return roots


def check_prefilter(prefilter, model: str, name: str = "prefilter") -> float:
    """``prefilter`` as a float >= 0 (0: none), or ValueError naming ``name``; the coupled
    MIMO has none."""
    value = validate_number(prefilter, name,
                            "[-] (a multiple of the highest structural frequency; 0: none)",
                            allow_zero=True)
    if value and model == "coupled":
        raise ValueError(f"{name}: a prefilter applies to the force models (rational, mimo, "
                         "mimo0, mimo-ar), not to the coupled model")
    return value


def check_instruments(instruments, model: str, name: str = "instruments") -> bool:
    """``instruments`` as a bool, or ValueError naming ``name``; only the rational model has
    an instrumental-variable fit."""
    if not isinstance(instruments, bool):
        raise ValueError(f"{name}: expected True or False; found {instruments!r}")
    if instruments and model != "rational":
        raise ValueError(f"{name}: expected the rational model (the instrumental-variable fit "
                         f"is its alone); found model {model!r}")
    return instruments


def check_drift_terms(drift_terms, model: str, name: str = "drift_terms") -> int:
    """``drift_terms`` as an int >= 0, or ValueError naming ``name``; only the rational model
    has a drift term."""
    value = validate_count(drift_terms, name, minimum=0)
    if value and model != "rational":
        raise ValueError(f"{name}: expected the rational model (the drift term is its alone); "
                         f"found model {model!r}")
    return value


def check_grid_max_ratio(ratio, name: str = "grid_max_ratio") -> float:
    """``ratio`` as a float >= 1, or ValueError naming ``name``: the grid
    ``[0, ratio * run dynamic pressure]`` reaches the run's own condition at least, where the
    model is identified (below it, the diagram stopped short of the run and a flutter
    point between the grid's end and the run was not found)."""
    value = validate_number(ratio, name, "[-] (times the run's dynamic pressure)")
    if value < 1.0:
        raise ValueError(f"{name}: expected a finite number >= 1 [-] (times the run's dynamic "
                         f"pressure: the grid reaches the run's own at least); found {ratio!r}")
    return value


#: What a velocity sweep assumes, in one line (said with ``--sweep velocity`` and in its help).
VELOCITY_SWEEP_CAVEAT = ("the velocity sweep assumes the aerodynamics do not change with Mach "
                         "number: true for an incompressible flow, not for a compressible CFD "
                         "run predicted at another speed")


def check_sweep(sweep, model: str, name: str = "sweep") -> str:
    """``sweep`` if it is one of :data:`~flutterscope.ident.data.SWEEPS` and ``model`` can
    predict along it, else ValueError naming ``name``: only the rational model's lags are
    in reduced frequency, so only it carries to another velocity; every model predicts
    along the density."""
    if sweep not in SWEEPS:
        raise ValueError(f"{name}: expected one of {{{', '.join(SWEEPS)}}}; found {sweep!r}")
    if sweep == "velocity" and model != "rational":
        raise ValueError(f"{name}: expected the rational model for a velocity sweep (only its "
                         "lags are in reduced frequency, the others' are tied to the run's "
                         f"velocity); found model {model!r}")
    return sweep


def validate_predict_growth(value, name: str = "predict_growth") -> float:
    """``value`` as a float when it is finite and >= 0 [-], else ValueError naming ``name``."""
    return validate_number(value, name, "[-]", allow_zero=True)


#: ``check(value, model, name)``: the value checked (and normalized) against the settings'
#: ``model``, or ValueError naming ``name``.
Check = Callable[[object, str, str], object]


def _setting(default, check: Check, *, recorded: bool = True):
    """A field of :class:`TrackerSettings` with its check; ``recorded``: a field of the
    ``TrackerSettings`` message and a command-line option."""
    return field(default=default, metadata={"check": check, "recorded": recorded})


def _count(value, model: str, name: str) -> int:
    return validate_count(value, name)


def _unitless(value, model: str, name: str) -> float:
    return validate_number(value, name, "[-]")


@dataclass(frozen=True)
class TrackerSettings:
    """How :class:`~flutterscope.online.tracker.RunTracker` identifies a run and when it
    predicts and stops; checked when built (ValueError naming the field).

    The fields down to ``drift_terms`` are the command-line options of the same names
    (``predict_every`` is ``--predict-every``) and the fields of the ``TrackerSettings``
    message, in its order; ``grid_points`` is the library's only (not recorded: ``analyze``
    uses its default). Values are normalized: ``fixed_lags`` a tuple of floats, ``prefilter``
    and the ratios floats.

    Attributes
    ----------
    model : str, default "rational"
        One of :data:`MODEL_NAMES`.
    fixed_lags : tuple of float, optional
        Keep the rational model's lag roots fixed at these reduced frequencies [-] instead
        of estimating them (see :func:`~flutterscope.online.estimator_setup.make_estimator`).
    predict_every : int, default 500
        Samples between two predictions (counted since the estimator's last start), the
        most with ``predict_growth``; also the most between two that trace the whole
        diagram (the growing schedule's in between give the flutter point alone,
        docs/method.md §8.1).
    estimate_every : int, default 250
        Samples between two estimates of the current modes.
    tolerance, window, window_fraction : float, int, float, default 0.01, 5, 0.5
        Of the :class:`~flutterscope.online.monitor.ConvergenceMonitor` (its
        ``window_fraction`` of the samples taken since the estimator's last start).
    prefilter : float, default 0.0
        Low-pass every channel at this multiple of the run's highest structural frequency
        (``M, K`` of the run) before the fit, e.g. 3 for noisy ``q, q', q''`` (measured
        data); 0: none, right for a flow solver's own structural state.
    instruments : bool, default False
        Fit the rational model by instrumental variables instead of least squares, for
        noisy ``q, q'`` (see :func:`~flutterscope.online.estimator_setup.make_estimator`); least
        squares is right for a flow solver's own structural state.
    predict_growth : float, default 0.125
        The samples between two predictions are this fraction of the samples taken since
        the estimator's last start, at least
        :data:`~flutterscope.online.schedule.MIN_PREDICTION_SPACING` (or ``predict_every``
        when fewer) and at most ``predict_every``
        (:func:`~flutterscope.online.schedule.prediction_spacing`): predictions come early
        while the estimate moves, and once the spacing reaches ``predict_every`` (at 4,000
        samples with the defaults) a run costs what ``predict_every`` alone does. 0: every
        ``predict_every`` samples.
    sweep : str, default "density"
        What the predictions vary to reach other dynamic pressures
        (:data:`~flutterscope.ident.data.SWEEPS`): the density at the run's velocity (the
        flutter point at the run's Mach number, any model), or the velocity at the run's
        density (the V-g sweep; the rational model only, and it assumes the aerodynamics do
        not change with Mach number: :data:`VELOCITY_SWEEP_CAVEAT`).
    grid_max_ratio : float, default 4.0
        The predictions' grid spans ``[0, grid_max_ratio * run dynamic pressure]``;
        finite, >= 1 [-] (the run's own condition inside). A flutter point beyond it is not
        found: raise it for a run far below flutter.
    drift_terms : int, default 0
        The rational model's drift, fitted with its coefficients and left out of the
        prediction: 0 none, 1 a constant force per mode, 2 a constant and a linear term in
        time, ... (:class:`~flutterscope.ident.rational.RationalModel`'s ``drift_terms``). For
        a flow solver's force, whose mean drifts as the flow relaxes from its start; only
        the rational model has it.
    grid_points : int, default 41
        Points of the dynamic-pressure grid of the flutter diagram, >= 2.
    """

    model: str = _setting("rational", lambda value, model, name: check_model(value))
    fixed_lags: tuple[float, ...] | None = _setting(
        None, lambda value, model, name: check_fixed_lags(value, model))
    predict_every: int = _setting(500, _count)
    estimate_every: int = _setting(250, _count)
    tolerance: float = _setting(0.01, _unitless)
    window: int = _setting(5, _count)
    prefilter: float = _setting(0.0, check_prefilter)
    instruments: bool = _setting(False, check_instruments)
    window_fraction: float = _setting(
        0.5, lambda value, model, name: validate_window_fraction(value, name))
    predict_growth: float = _setting(
        0.125, lambda value, model, name: validate_predict_growth(value, name))
    sweep: str = _setting("density", check_sweep)
    grid_max_ratio: float = _setting(
        4.0, lambda value, model, name: check_grid_max_ratio(value, name))
    drift_terms: int = _setting(0, check_drift_terms)
    # predict needs a strictly increasing grid of two points at least
    grid_points: int = _setting(
        41, lambda value, model, name: validate_count(value, name, minimum=2), recorded=False)

    def __post_init__(self) -> None:
        # in field order: the model first, which the checks after it depend on
        for item in fields(self):
            object.__setattr__(self, item.name,
                               check_setting(item.name, getattr(self, item.name), self.model))


def check_setting(name: str, value, model: str, label: str | None = None):
    """``value`` of the :class:`TrackerSettings` field ``name`` checked and normalized as the
    settings do, against ``model``; ValueError naming ``label`` (default ``name``: the
    command line names its option)."""
    check = TrackerSettings.__dataclass_fields__[name].metadata["check"]
    return check(value, model, name if label is None else label)


def recorded_fields() -> tuple[str, ...]:
    """The fields of :class:`TrackerSettings` that are command-line options and fields of the
    ``TrackerSettings`` message, in its order."""
    return tuple(item.name for item in fields(TrackerSettings) if item.metadata["recorded"])

