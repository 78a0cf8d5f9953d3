"""The block update of the square-root information factor against Potter's per-sample RLS.

:class:`~flutterscope.ident.rls.BlockRecursiveLeastSquares` (what the estimators fit by)
takes rows into blocks of ``block_rows`` counted from its start and takes each complete
block in one QR of the factor stacked on the block's rows (a square-root information
filter); :class:`~flutterscope.ident.rls.RecursiveLeastSquares` (Potter's form, which the
instrumental-variable fit keeps) takes one row per ``update``. Both are timed here on the same
rows, in the same run, with the estimate of each compared with batch least squares
(``batch_least_squares``, an SVD): 4 modes' 24 regressors and 4 outputs, the online
service's configuration; forgetting factor 1 and 0.999; the rows handed over in chunks of
1 (a sample as it arrives), 25 and 2,000 (the block's rows are the same either way, so the
estimate is the same bit for bit). The block path's ``Theta`` is read once at the end (a
prediction reads it), its cost included; reading it takes the held rows in.

``python -m bench.bench_rls_block``
"""

from __future__ import annotations

import os
import time
from functools import partial

import numpy as np
from flutterscope.ident.rls import (
    BLOCK_ROWS,
    BlockRecursiveLeastSquares,
    RecursiveLeastSquares,
    batch_least_squares,
)

N_SAMPLES = 20_000
N_PARAMETERS = 24
N_OUTPUTS = 4
PRIOR = 1e-8
CHUNKS = (1, 25, 2000)
REPEATS = 3


def rows(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Correlated regressors (a random mixing of smooth signals), targets with noise."""
    rng = np.random.default_rng(seed)
    time_axis = np.arange(N_SAMPLES) * 1e-3
    frequencies = rng.uniform(1, 60, N_PARAMETERS)
    signals = np.sin(np.outer(time_axis, frequencies) + rng.uniform(0, 6, N_PARAMETERS))
    regressors = signals @ rng.standard_normal((N_PARAMETERS, N_PARAMETERS))
    theta = rng.standard_normal((N_OUTPUTS, N_PARAMETERS))
    targets = regressors @ theta.T + 1e-3 * rng.standard_normal((N_SAMPLES, N_OUTPUTS))
    return regressors, targets


def timed(fit, regressors: np.ndarray, targets: np.ndarray,
          chunk: int) -> tuple[np.ndarray, float]:
    """``Theta`` after every row (``update`` per row for a chunk of 1, ``update_many`` per
    chunk otherwise) and the best of :data:`REPEATS` times [s], the final read included."""
    best, theta = np.inf, None
    for _ in range(REPEATS):
        model = fit()
        started = time.perf_counter()
        if chunk == 1:
            for regressor, target in zip(regressors, targets, strict=True):
                model.update(regressor, target)
        else:
            for start in range(0, N_SAMPLES, chunk):
                model.update_many(regressors[start:start + chunk], targets[start:start + chunk])
        theta = np.array(model.coefficients_)
        best = min(best, time.perf_counter() - started)
    return theta, best


def main() -> None:
    regressors, targets = rows()
    print(f"{N_SAMPLES:,} rows, {N_PARAMETERS} regressors, {N_OUTPUTS} outputs, blocks of "
          f"{BLOCK_ROWS} rows (load average {os.getloadavg()[0]:.1f}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}); best of {REPEATS}")
    print()
    print("| forgetting factor | path | rows handed over per call | per sample [us] | "
          "vs Potter | estimate vs batch least squares, relative |")
    print("|---|---|---|---|---|---|")
    for lam in (1.0, 0.999):
        reference = batch_least_squares(regressors, targets, forgetting_factor=lam, ridge=PRIOR)
        scale = np.abs(reference).max()
        options = dict(n_parameters=N_PARAMETERS, n_outputs=N_OUTPUTS, forgetting_factor=lam,
                       prior_information=PRIOR)
        theta, base = timed(partial(RecursiveLeastSquares, **options), regressors, targets, 1)
        print(f"| {lam:g} | Potter, one update per row | 1 | {1e6 * base / N_SAMPLES:.2f} | "
              f"1.00 | {np.abs(theta - reference).max() / scale:.1e} |")
        for chunk in CHUNKS:
            theta, cost = timed(partial(BlockRecursiveLeastSquares, **options), regressors,
                                targets, chunk)
            print(f"| {lam:g} | block QR of the information factor | {chunk:,} | "
                  f"{1e6 * cost / N_SAMPLES:.2f} | {cost / base:.2f} | "
                  f"{np.abs(theta - reference).max() / scale:.1e} |", flush=True)


if __name__ == "__main__":
    main()
