"""When a tracker predicts and when it starts fitting, counted in samples (docs/method.md
§8.1): the spacing of its predictions (8.1) and the warm-up of the lag filters of a run
joined late or restarted after a gap (8.2).
"""

from __future__ import annotations

import math

import numpy as np
from flutterscope.ident.data import RunCondition

#: Fewest samples between two predictions of a growing schedule (``predict_growth`` > 0),
#: unless ``predict_every`` is fewer. Not recorded in TrackerSettings: changing it changes
#: what ``analyze`` gives on every recording made with a growing schedule.
MIN_PREDICTION_SPACING = 25


def prediction_spacing(samples: int, predict_every: int, predict_growth: float) -> int:
    """Samples from a prediction made after ``samples`` samples to the next one.

    The estimate's error falls like one over the square root of the samples, so a prediction
    tells something new when the samples have grown by a fraction ``predict_growth`` since
    the last one: that spacing, at least :data:`MIN_PREDICTION_SPACING` and at most
    ``predict_every``.

    Parameters
    ----------
    samples : int
        Samples taken since the estimator's last start, at the prediction [samples].
    predict_every : int
        The most samples between two predictions [samples], > 0.
    predict_growth : float
        [-], finite and >= 0
        (:func:`~flutterscope.online.settings.validate_predict_growth`); 0: every
        ``predict_every``.

    Returns
    -------
    int
        [samples], in ``[min(MIN_PREDICTION_SPACING, predict_every), predict_every]``.
    """
    if predict_growth == 0 or predict_growth * samples >= predict_every:
        return predict_every  # also before math.ceil, which overflows on a huge growth
    return min(predict_every, max(MIN_PREDICTION_SPACING, math.ceil(predict_growth * samples)))



#: Start-up error of the lag filters left when the fit begins, relative to where it began.
WARMUP_DECAY = 1e-4


def warmup_samples(estimator, condition: RunCondition) -> int:
    """Samples to run through the regressor before fitting, when the run did not start
    from rest with the first sample (late join, restart after a gap).

    The rational model's lag states ``y_j' = q' - (V/b) beta_j y_j`` start at zero; their
    error decays like ``exp(-(V/b) beta_j t)``, so the slowest lag needs
    ``ln(1 / WARMUP_DECAY) b / (V beta_min)`` seconds. FIR models only wait for their
    taps to fill, which their regressors already do (no row until then): 0.
    """
    from flutterscope.ident.rational import RationalModel

    if not isinstance(estimator, RationalModel):
        return 0
    lags = np.asarray(estimator.lags, dtype=float).reshape(-1)
    if lags.size == 0:
        return 0
    settle_time = np.log(1.0 / WARMUP_DECAY) * condition.time_scale / lags.min()
    return int(np.ceil(settle_time / condition.dt))

