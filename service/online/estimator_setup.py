"""The estimator a tracker runs: the one a ``--model`` name and the tracker's options make
(docs/method.md §5.2, §5.4-5.5; the prefilter and instrumental variables of §5.7), the
prefilter's cutoff from the structure's frequencies, and the import of the estimators'
numerics ahead of the first run.
"""

from __future__ import annotations

import numpy as np
from flutterscope.online.settings import (
    check_drift_terms,
    check_fixed_lags,
    check_instruments,
    check_model,
)


def prefilter_cutoff(structural_roots: np.ndarray, prefilter: float) -> float | None:
    """The ``--prefilter`` multiple as a cutoff [rad/s]: times the highest structural
    frequency ``|lambda|`` of ``structural_roots`` [1/s] (the structure's own modes, from
    ``M, D, K``, known before any fit); None for ``prefilter`` 0 (no prefilter)."""
    return prefilter * float(np.abs(structural_roots).max()) if prefilter else None


def make_estimator(name: str, *, has_acceleration: bool,
                   fixed_lags: tuple[float, ...] | None = None,
                   prefilter_cutoff: float | None = None,
                   instruments: bool = False, drift_terms: int = 0):
    """A fresh, unfitted estimator for ``--model NAME``.

    Parameters
    ----------
    name : str
        One of :data:`~flutterscope.online.settings.MODEL_NAMES`.
    has_acceleration : bool
        Whether the run's samples carry ``qddot``; the rational model regresses on it when
        they do (apparent mass), and goes without otherwise.
    fixed_lags : tuple of float, optional
        The rational model's lag roots [-], kept fixed. None (default): estimated from the
        data, the more accurate choice; fixed roots cost the same per sample throughout
        (no estimate and rebuild stalling the run), for many concurrent runs or a hard
        latency bound. Only the rational model has lag roots.
    prefilter_cutoff : float, optional
        Low-pass every channel at this frequency [rad/s] before the fit (the force models'
        ``prefilter_cutoff``): less errors-in-variables bias from noise on ``q, q', q''``.
    instruments : bool, default False
        Fit the rational model's coefficients by instrumental variables
        (``RationalModel(regression="instrumental_variables")``): most of that bias removed,
        at a larger variance. Only the rational model has it.
    drift_terms : int, default 0
        The rational model's drift (``RationalModel(drift_terms=...)``): a constant and a
        low-order polynomial in time per mode, fitted and left out of the prediction.
    """
    from flutterscope.ident.mimo import CoupledMimo, MimoModel
    from flutterscope.ident.rational import RationalModel

    check_model(name)
    fixed_lags = check_fixed_lags(fixed_lags, name)
    check_instruments(instruments, name)
    check_drift_terms(drift_terms, name)
    cutoff = {"prefilter_cutoff": prefilter_cutoff}
    if name == "rational":
        regression = "instrumental_variables" if instruments else "least_squares"
        lags = {} if fixed_lags is None else {"lags": fixed_lags, "estimate_lags": False}
        return RationalModel(use_acceleration=has_acceleration, regression=regression,
                             drift_terms=drift_terms, **lags, **cutoff)
    elif name == "mimo":
        return MimoModel(order=4, **cutoff)
    elif name == "mimo0":
        return MimoModel(order=1, **cutoff)
    elif name == "mimo-ar":
        return MimoModel(order=4, autoregressive=2, **cutoff)
    else:  # coupled
        if prefilter_cutoff is not None:
            raise ValueError("the coupled model has no prefilter")
        return CoupledMimo()



def import_numerics() -> None:
    """Import what a tracker imports with its first samples and predictions (the
    estimators, whose lag roots need scipy.signal, and the prediction, whose branch
    tracking needs scipy.optimize):
    4 s on a loaded 2-core machine, which the service pays once before any run starts
    instead of with the first run's first samples, whose stop it would delay by as much."""
    import flutterscope.ident.mimo  # noqa: F401
    import flutterscope.ident.prediction  # noqa: F401
    import flutterscope.ident.rational  # noqa: F401
    import scipy.optimize  # noqa: F401

