"""Online identification cost: RLS per sample against refitting by batch least squares.

For 2, 4, 10 and 20 modes, the default :class:`~flutterscope.ident.models.RationalModel`
(three lags, acceleration on: ``6 n_modes`` regressors shared by ``n_modes`` outputs):

- ``fit``: samples/s of the estimator over a recorded batch (regressor + Potter RLS per row);
- ``update``: samples/s when each sample arrives as its own one-row ``Samples`` (the online
  service's path, validation included);
- baseline: one batch least-squares refit (``numpy.linalg.lstsq``) on a 1000-sample window,
  the cost of getting the same estimate without recursion, per new sample.

Then 10^6 updates of the 4-mode regression (24 regressors, 4 outputs) through the bare RLS,
checking that the covariance is still symmetric positive definite and that the information
equals the accumulated ``Phi^T Phi`` to 1e-8.
"""

from __future__ import annotations

import time

import numpy as np
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.models import RationalModel
from flutterscope.ident.rls import RecursiveLeastSquares

N_SAMPLES = 4000
WINDOW = 1000
N_LONG = 1_000_000


def random_run(n_modes: int, n_samples: int, seed: int = 0) -> tuple[Samples, RunCondition]:
    """Smooth random motion and a force linear in it: the cost does not depend on physics."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    phase = rng.uniform(0, 2 * np.pi, (1, n_modes))
    frequency = rng.uniform(2.0, 20.0, (1, n_modes))
    time_axis = dt * np.arange(n_samples)[:, None]
    q = np.sin(frequency * time_axis + phase) + 0.1 * rng.standard_normal((n_samples, n_modes))
    qdot = frequency * np.cos(frequency * time_axis + phase)
    qddot = -(frequency**2) * q
    force = q @ rng.standard_normal((n_modes, n_modes)) + 0.01 * qdot
    samples = Samples(dt=dt, q=q, qdot=qdot, qddot=qddot, force=force)
    condition = RunCondition.from_density(
        density=1.0,
        velocity=50.0,
        reference_length=0.5,
        mass=np.eye(n_modes),
        damping=0.01 * np.eye(n_modes),
        stiffness=np.diag(frequency[0] ** 2),
        dt=dt,
    )
    return samples, condition


def rates(n_modes: int) -> dict[str, float]:
    samples, condition = random_run(n_modes, N_SAMPLES)
    model = RationalModel()
    start = time.perf_counter()
    model.fit(samples, condition)
    fit_rate = N_SAMPLES / (time.perf_counter() - start)

    model.reset(condition)
    rows = [samples[index : index + 1] for index in range(N_SAMPLES // 4)]
    start = time.perf_counter()
    for row in rows:
        model.update(row)
    update_rate = len(rows) / (time.perf_counter() - start)

    n_parameters = 6 * n_modes
    rng = np.random.default_rng(1)
    design = rng.standard_normal((WINDOW, n_parameters))
    targets = rng.standard_normal((WINDOW, n_modes))
    repeats = 20
    start = time.perf_counter()
    for _ in range(repeats):
        np.linalg.lstsq(design, targets, rcond=None)
    refit_rate = repeats / (time.perf_counter() - start)
    return {"fit": fit_rate, "update": update_rate, "refit": refit_rate}


def long_run() -> tuple[float, bool, float]:
    """10^6 updates: seconds, positive definite?, information error vs accumulated Phi^T Phi."""
    rng = np.random.default_rng(2)
    rls = RecursiveLeastSquares(n_parameters=24, n_outputs=4, prior_information=1e-12)
    information = np.zeros((24, 24))
    chunk = 100_000
    coefficients = rng.standard_normal((4, 24))
    start = time.perf_counter()
    for _ in range(N_LONG // chunk):
        regressors = rng.standard_normal((chunk, 24)) * np.logspace(-2, 2, 24)
        targets = regressors @ coefficients.T + rng.standard_normal((chunk, 4))
        rls.update_many(regressors, targets)
        information += regressors.T @ regressors
    seconds = time.perf_counter() - start
    covariance = rls.covariance_
    try:
        np.linalg.cholesky(covariance)
        definite = bool(np.array_equal(covariance, covariance.T))
    except np.linalg.LinAlgError:
        definite = False
    information += np.diag(rls.prior_information)
    error = float(np.max(np.abs(rls.information_ - information)) / np.max(np.abs(information)))
    return seconds, definite, error


def main() -> None:
    print("| modes | regressors | fit [samples/s] | update, one-row Samples [samples/s] "
          "| batch refit, 1000-sample window [refits/s] | fit / refit |")
    print("|---|---|---|---|---|---|")
    for n_modes in (2, 4, 10, 20):
        figures = rates(n_modes)
        print(
            f"| {n_modes} | {6 * n_modes} | {figures['fit']:,.0f} | {figures['update']:,.0f} "
            f"| {figures['refit']:,.0f} | {figures['fit'] / figures['refit']:.0f} x |"
        )
    seconds, definite, error = long_run()
    print()
    print("| 10^6 updates, 24 regressors, 4 outputs | value |")
    print("|---|---|")
    print(f"| time [s] | {seconds:.1f} ({N_LONG / seconds:,.0f} updates/s) |")
    print(f"| covariance symmetric positive definite | {definite} |")
    print(f"| information vs accumulated Phi^T Phi, relative | {error:.1e} |")


if __name__ == "__main__":
    main()
