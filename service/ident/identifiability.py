"""Is a regression identifiable from the samples seen so far? (the paper's closed-loop problem)

Free decay of an autonomous aeroelastic system, with no excitation independent of the
aerodynamic feedback, keeps the regressor on an invariant subspace of the system's states:
a model with more regressor directions than that, or one that can also express the
structure's own reaction ``M q'' + D q' + K q`` (which equals ``f`` in free decay), has an
information matrix that is singular up to round-off and fits the data perfectly with
coefficients that predict nonsense at other dynamic pressures.

The test works on the *scaled* data information ``G = D^-1/2 Phi W Phi^T D^-1/2`` with
``D = diag(Phi W Phi^T)``, so it does not depend on the units of the regressors. It is the
fit's information (for the RLS ``P^-1 = S^-T S^-1``) less the prior ridge the fit started
from, so that never-excited directions show as ~0, not as the prior.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Identifiability:
    """The verdict on one fitted regression.

    Attributes
    ----------
    identifiable : bool
    reason : str
        Why not (empty when identifiable).
    reciprocal_condition : float
        Smallest over largest eigenvalue of the scaled information matrix [-]; 0 before
        enough samples.
    rank : int
        Number of scaled-information eigenvalues above ``tolerance`` times the largest.
    n_parameters : int
        Regressor length.
    """

    identifiable: bool
    reason: str
    reciprocal_condition: float
    rank: int
    n_parameters: int


#: Why an information matrix is singular when the model knows no other cause.
FREE_DECAY = ("free decay without an excitation independent of the aerodynamic feedback "
              "cannot separate aerodynamic from structural forces; excite it: an applied "
              "force on every mode (published as the samples' excitation), or a forced motion "
              "of the structure (e.g. flutterscope openfoam prepare --motion multisine)")
#: Why the information matrix of a forced run (non-zero excitation, prescribed motion) is
#: singular after many samples: the forcing leaves some direction unexcited.
UNDER_EXCITED = ("the run is forced, but its forcing does not separate aerodynamic from "
                 "structural forces in every direction (a force on one mode only, or an "
                 "impulse at the start, free decay after it): force every mode throughout "
                 "the run with a broadband signal (random, multisine)")
#: Samples per regressor below which a singular information matrix is put down to too few
#: samples rather than to the data: a forced run's first rows span fewer directions than
#: the regressors only because there are few of them (the Jones run: singular at 15-20
#: samples for 12 regressors, identifiable from 24).
SAMPLES_PER_REGRESSOR = 10
#: Periods of the slowest structural mode below which a forced run's singular information
#: is put down to its length rather than to its forcing: a forcing's lines at or below the
#: slowest mode's frequency (a multisine's lowest, 0.3 of it by default) have not been
#: through one cycle, and the mode's own response has not shown its frequency and decay
#: (two short OpenFOAM runs, 0.02-0.03 s of a 0.09 s period, forced on both modes by a
#: multisine, were blamed on the forcing).
SLOWEST_PERIODS = 2.0


def assess_information(
    information: np.ndarray,
    information_diagonal: np.ndarray,
    effective_samples: float,
    names: list[str],
    *,
    prior_weight: np.ndarray,
    tolerance: float,
    singular_cause: Callable[[np.ndarray], str],
    forced: bool | None = None,
    dt: float | None = None,
    slowest_period: float | None = None,
) -> Identifiability:
    """Rank and conditioning of the information matrix of a recursive fit.

    Parameters
    ----------
    information : ndarray, shape (n_parameters, n_parameters)
        ``Phi W Phi^T + diag(prior_weight)``, the fit's information (its prior included).
    information_diagonal : ndarray, shape (n_parameters,)
        ``diag(Phi W Phi^T)``, the data's own excitation of each regressor.
    effective_samples : float
        ``sum_k lambda^(n-k)``.
    names : list of str, length n_parameters
        Regressor names, for the reason.
    prior_weight : ndarray, shape (n_parameters,)
        ``lambda^n delta``: the prior's remaining share of the information.
    tolerance : float
        Smallest acceptable reciprocal condition of the scaled information [-].
    singular_cause : callable
        ``singular_cause(data_information) -> str``: a model's own explanation of a
        singular information (e.g. a relation its samples obey), '' when it has none; the
        reason then follows ``forced``.
    forced : bool or None
        Whether the samples are forced (``Samples.forced``). True: a singular information
        is put down to too few samples while fewer than :data:`SAMPLES_PER_REGRESSOR` per
        regressor, else to a forcing that misses a direction (:data:`UNDER_EXCITED`);
        False (no excitation, or all zero): free decay (:data:`FREE_DECAY`) however many
        samples; None (not known): too few samples while fewer than
        :data:`SAMPLES_PER_REGRESSOR` per regressor, else free decay. A forced run with
        enough samples but shorter than :data:`SLOWEST_PERIODS` periods of its slowest
        mode is said to be too short (given ``dt`` and ``slowest_period``) before its
        forcing is blamed (:data:`UNDER_EXCITED`).
    dt : float or None
        Sampling step [s]; with ``slowest_period``, gives the run's length in periods.
    slowest_period : float or None
        ``2 pi / |lambda|`` of the structure's slowest root [s] (None: not known, or a
        rigid-body mode).
    """
    n_parameters = len(information_diagonal)
    if effective_samples <= n_parameters:
        return Identifiability(
            False,
            f"{effective_samples:.0f} samples for {n_parameters} regressors: need more samples "
            "than regressors",
            0.0,
            0,
            n_parameters,
        )
    # Never excited: no more information than (ten times) what the prior put there.
    silent = np.flatnonzero(information_diagonal <= 10.0 * prior_weight)
    if silent.size:
        listed = ", ".join(names[i] for i in silent[:6])
        return Identifiability(
            False,
            f"{silent.size} regressors never excited ({listed}): every mode needs excitation",
            0.0,
            n_parameters - silent.size,
            n_parameters,
        )
    # Data information alone: minus the (decayed) prior ridge, so that directions the data
    # never excited show as ~0, not as the prior.
    information = information - np.diag(prior_weight)
    scale = 1.0 / np.sqrt(information_diagonal)
    eigenvalues = np.linalg.eigvalsh(scale[:, None] * information * scale)[::-1]
    reciprocal_condition = float(max(eigenvalues[-1], 0.0) / eigenvalues[0])
    rank = int(np.count_nonzero(eigenvalues > tolerance * eigenvalues[0]))
    if reciprocal_condition < tolerance:
        periods = (None if dt is None or slowest_period is None
                   else (effective_samples * dt, slowest_period))
        cause = singular_cause(information) or _singular_data(effective_samples,
                                                              n_parameters, forced, periods)
        return Identifiability(
            False,
            f"information matrix numerically singular: the data span {rank} of "
            f"{n_parameters} regressor directions (reciprocal condition "
            f"{reciprocal_condition:.1e} < {tolerance:.0e}); {cause}",
            reciprocal_condition,
            rank,
            n_parameters,
        )
    return Identifiability(True, "", reciprocal_condition, rank, n_parameters)


def _singular_data(effective_samples: float, n_parameters: int, forced: bool | None,
                   periods: tuple[float, float] | None = None) -> str:
    """Why the data's information is singular when the model knows no cause of its own
    (:func:`assess_information`'s ``forced``; ``periods``: the run's length [s] and its
    slowest structural period [s], None when not known)."""
    few = effective_samples < SAMPLES_PER_REGRESSOR * n_parameters
    if forced is False:
        return "the samples carry no excitation (absent or zero): " + FREE_DECAY
    known = "the run is forced (a non-zero excitation or a prescribed motion), but " if forced \
        else ""
    if not few and forced and periods is not None and \
            periods[0] < SLOWEST_PERIODS * periods[1]:
        length, period = periods
        return (f"{known}too short yet: its {effective_samples:.0f} samples ({length:.3g} s) "
                f"are {length / period:.2g} periods of its slowest structural mode "
                f"({period:.3g} s), fewer than {SLOWEST_PERIODS:g}: run it for at least "
                f"{SLOWEST_PERIODS * period:.3g} s, and for a period of a multisine's lowest "
                "line or a 3211's whole signal if longer (still singular then: the forcing "
                "misses a direction; force every mode throughout the run)")
    if not few:
        return UNDER_EXCITED if forced else FREE_DECAY
    return (f"{known}too few samples yet ({effective_samples:.0f} for {n_parameters} "
            f"regressors, fewer than {SAMPLES_PER_REGRESSOR} per regressor): more samples "
            "usually separate them")
