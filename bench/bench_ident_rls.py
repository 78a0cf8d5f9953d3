"""Online identification cost: RLS per sample against refitting by batch least squares.

For 2, 4, 10 and 20 modes, :class:`~flutterscope.ident.rational.RationalModel` with the
target configuration, three fixed lags (0.05, 0.2, 0.6) and acceleration on
(``6 n_modes`` regressors shared by ``n_modes`` outputs; the default before the lag roots
were estimated):

- ``fit``: samples/s of the estimator over a recorded batch (its rows built per block and
  fitted by the block QR of :class:`~flutterscope.ident.rls.BlockRecursiveLeastSquares`);
- ``update``: samples/s when each sample arrives as its own one-row ``Samples`` (the online
  service's path at its slowest, a sample per call; the rows are sliced beforehand, the
  per-call checks of ``update`` count);
- ``reference update``: the same calls with the model's regressor and RLS replaced by
  :class:`ReferenceRationalRegressor` and :class:`ReferenceRls`, the implementations
  before the per-sample speed work (commit f8ebd54), kept here to measure the gain in the
  same run; both paths must reach the same estimate;
- ``validated + update``: ``update`` plus building each one-row ``Samples`` through its
  public, validating constructor (a service wrapping every received sample);
- baseline: one batch least-squares refit (``numpy.linalg.lstsq``) on a 1000-sample window,
  the cost of getting the same estimate without recursion, per new sample.

The machine is shared: every rate is the best of ``REPEATS`` timings.

Then the 4-mode per-sample cost split into its parts; the current default model (lag
roots estimated, the estimates' rebuilds replaying the stored samples) fed one row at a
time from rest, amortized over ``N_DEFAULT`` samples; and 10^6 updates of the 4-mode
regression (24 regressors, 4 outputs) through the bare RLS, checking that the covariance
is still symmetric positive definite and that the information equals the accumulated
``Phi^T Phi`` to 1e-8.
"""

from __future__ import annotations

import os
import time
import timeit
from collections.abc import Callable
from math import sqrt

import numpy as np
from flutterscope.ident.data import RunCondition, Samples
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.regressors import (
    RationalRegressor,
    build_regressors,
    cubic_hold_weights,
    first_order_hold_weights,
)
from flutterscope.ident.rls import RecursiveLeastSquares

N_SAMPLES = 4000
N_ONE_ROW = 1000
REPEATS = 5
WINDOW = 1000
N_LONG = 1_000_000
N_DEFAULT = 8000
#: The target configuration: three fixed lags, q'' regressed.
FIXED_LAGS = {"lags": (0.05, 0.2, 0.6), "estimate_lags": False}


class ReferenceRationalRegressor(RationalRegressor):
    """``RationalRegressor.push`` as it was before the speed work: ~15 numpy calls a sample.

    Same rows as :class:`RationalRegressor` to rounding (the lag update summed in another
    order), kept only to time the gain in the same run.
    """

    def __init__(self, **options) -> None:
        super().__init__(**options)
        hold, now, following = (
            (cubic_hold_weights, [1, 3], [2, 4]) if self.use_acceleration
            else (first_order_hold_weights, [1], [2])
        )
        weights = np.array(
            [hold(beta / self.time_scale, options["dt"]) for beta in self.lags]
        ).reshape(len(self.lags), 1 + 2 * len(now))
        self._decay = weights[:, :1]
        self._weights_now = weights[:, now]
        self._weights_next = weights[:, following]
        self._time_scale_squared = self.time_scale**2

    def reset(self) -> None:
        self._lag_states = np.zeros((len(self.lags), self.n_modes))
        self._previous_held = None

    def push(self, q, qdot, qddot, force):
        held = np.array((qdot, qddot) if self.use_acceleration else (qdot,), dtype=float)
        if self._previous_held is not None:
            self._lag_states *= self._decay
            self._lag_states += self._weights_now @ self._previous_held
            self._lag_states += self._weights_next @ held
        self._previous_held = held
        if self.use_acceleration:
            parts = (q, self.time_scale * qdot, self._time_scale_squared * qddot)
        else:
            parts = (q, self.time_scale * qdot)
        row = np.concatenate((*parts, self._lag_states.ravel()))
        return row, force * self.inverse_dynamic_pressure

    def push_many(self, q, qdot, qddot, force):
        """``push`` of each sample, stacked (how the estimators take a block)."""
        rows = [self.push(*sample) for sample in zip(q, qdot, qddot, force, strict=True)]
        return (np.array([row for row, _ in rows]).reshape(len(rows), self.n_parameters),
                np.array([target for _, target in rows]).reshape(len(rows), self.n_modes))


class ReferenceRls:
    """``RecursiveLeastSquares.update`` as it was before the speed work.

    Potter's step with numpy products and outer-product temporaries on separate ``S``,
    ``Theta`` and ``J``; starts from the state of ``rls``.
    """

    def __init__(self, rls: RecursiveLeastSquares) -> None:
        self.forgetting_factor = rls.forgetting_factor
        self.sqrt_covariance_ = np.array(rls.sqrt_covariance_)
        self.coefficients_ = np.array(rls.coefficients_)
        self.residual_cost_ = np.array(rls.residual_cost_)
        self.n_samples_seen_ = rls.n_samples_seen_
        self.effective_samples_ = rls.effective_samples_

    def update(self, regressor: np.ndarray, target: np.ndarray) -> ReferenceRls:
        lam = self.forgetting_factor
        s = self.sqrt_covariance_
        f = regressor @ s
        alpha = lam + float(f @ f)
        s_f = s @ f
        s -= (s_f * (1.0 / (alpha + sqrt(lam * alpha))))[:, None] * f
        error = target - self.coefficients_ @ regressor
        self.coefficients_ += error[:, None] * (s_f * (1.0 / alpha))
        if lam != 1.0:
            s *= 1.0 / sqrt(lam)
            self.residual_cost_ *= lam
        self.residual_cost_ += error[:, None] * (error * (lam / alpha))
        self.effective_samples_ = lam * self.effective_samples_ + 1.0
        self.n_samples_seen_ += 1
        return self

    def update_many(self, regressors: np.ndarray, targets: np.ndarray) -> ReferenceRls:
        for regressor, target in zip(regressors, targets, strict=True):
            self.update(regressor, target)
        return self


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


def best_seconds(action: Callable[[], object]) -> float:
    """Shortest of ``REPEATS`` wall-clock timings of ``action()`` [s] (load only adds time)."""
    return min(timeit.repeat(action, number=1, repeat=REPEATS))


def warm_model(samples: Samples, condition: RunCondition, reference: bool) -> RationalModel:
    """A model past its warm-up (RLS started), optionally on the reference implementations."""
    model = RationalModel(**FIXED_LAGS).reset(condition)
    if reference:
        model.regressor_ = ReferenceRationalRegressor(
            n_modes=condition.n_modes,
            lags=np.asarray(model.lags, dtype=float),
            use_acceleration=model.use_acceleration,
            time_scale=condition.time_scale,
            dynamic_pressure=condition.dynamic_pressure,
            dt=condition.dt,
        )
    model.update(samples)
    if reference:
        model.rls_ = ReferenceRls(model.rls_)
    return model


def one_row_batches(samples: Samples) -> tuple[int, list[list[Samples]]]:
    """Where the timed rows start, and ``REPEATS`` batches of ``N_ONE_ROW`` one-row slices."""
    start = samples.n_samples - REPEATS * N_ONE_ROW
    return start, [
        [samples[index : index + 1] for index in range(begin, begin + N_ONE_ROW)]
        for begin in range(start, samples.n_samples, N_ONE_ROW)
    ]


def one_row_rate(model: RationalModel, batches: list[list[Samples]]) -> float:
    """Samples/s of ``model.update`` on one-row slices, best of one batch per repeat."""
    pending = iter(batches)

    def feed():
        for row in next(pending):
            model.update(row)

    return N_ONE_ROW / best_seconds(feed)


def one_row_rates(samples: Samples, condition: RunCondition) -> dict[str, float]:
    """Samples/s of one-row updates: optimized, reference, and with public validation."""
    start, batches = one_row_batches(samples)
    figures = {}
    estimates = {}
    for name, reference in (("update", False), ("reference", True)):
        model = warm_model(samples[:start], condition, reference)
        figures[name] = one_row_rate(model, batches)
        estimates[name] = np.array(model.coefficients_)
    figures["agreement"] = float(
        np.max(np.abs(estimates["update"] - estimates["reference"]))
        / np.max(np.abs(estimates["reference"]))
    )
    model = warm_model(samples[:start], condition, False)
    raw = [(samples.q[i], samples.qdot[i], samples.qddot[i], samples.force[i])
           for i in range(start, samples.n_samples)]
    pending = iter(range(0, len(raw), N_ONE_ROW))

    def validate_and_feed():
        begin = next(pending)
        for q, qdot, qddot, force in raw[begin : begin + N_ONE_ROW]:
            model.update(Samples(dt=samples.dt, q=q, qdot=qdot, qddot=qddot, force=force))

    figures["validated"] = N_ONE_ROW / best_seconds(validate_and_feed)
    return figures


def rates(n_modes: int) -> dict[str, float]:
    samples, condition = random_run(n_modes, N_SAMPLES + REPEATS * N_ONE_ROW)
    fit_samples = samples[:N_SAMPLES]
    figures = {"fit": N_SAMPLES / best_seconds(
        lambda: RationalModel(**FIXED_LAGS).fit(fit_samples, condition))}
    figures |= one_row_rates(samples, condition)
    n_parameters = 6 * n_modes
    rng = np.random.default_rng(1)
    design = rng.standard_normal((WINDOW, n_parameters))
    targets = rng.standard_normal((WINDOW, n_modes))
    figures["refit"] = 1.0 / best_seconds(lambda: np.linalg.lstsq(design, targets, rcond=None))
    return figures


def per_call_microseconds(action: Callable[[], object], calls: int = 20_000) -> float:
    """Best-of-``REPEATS`` cost of one ``action()`` [us]."""
    return 1e6 * best_seconds(lambda: [action() for _ in range(calls)]) / calls


def cost_split(n_modes: int = 4) -> list[tuple[str, float, float]]:
    """(part, reference [us], now [us]) of one 4-mode sample, each part timed alone."""
    samples, condition = random_run(n_modes, 200)
    options = dict(n_modes=n_modes, lags=np.array([0.05, 0.2, 0.6]), use_acceleration=True,
                   time_scale=condition.time_scale,
                   dynamic_pressure=condition.dynamic_pressure, dt=condition.dt)
    signals = (samples.q[7], samples.qdot[7], samples.qddot[7], samples.force[7])
    regressors, targets = build_regressors(RationalRegressor(**options), samples)
    regressor, target = regressors[7], targets[7]
    rls = RecursiveLeastSquares(n_parameters=regressor.size, n_outputs=n_modes)
    rls.update_many(regressors, targets)
    reference_rls = ReferenceRls(rls)
    new_push, old_push = RationalRegressor(**options), ReferenceRationalRegressor(**options)
    one_row = {name: getattr(samples, name)[7:8] for name in ("q", "qdot", "qddot", "force")}
    return [
        ("regressor push", per_call_microseconds(lambda: old_push.push(*signals)),
         per_call_microseconds(lambda: new_push.push(*signals))),
        ("RLS update", per_call_microseconds(lambda: reference_rls.update(regressor, target)),
         per_call_microseconds(lambda: rls.update(regressor, target))),
        # Before, a slice went through the public, validating constructor; it is the
        # reference here (that constructor is itself ~2.5x faster than it was).
        ("one-row `Samples` slice (reference: validating constructor)",
         per_call_microseconds(lambda: Samples(dt=samples.dt, **one_row)),
         per_call_microseconds(lambda: samples[7:8])),
    ]


def default_model_rate(n_modes: int = 4) -> tuple[float, int]:
    """One-row updates of ``RationalModel()`` from rest: samples/s and lag estimates made."""
    samples, condition = random_run(n_modes, N_DEFAULT)
    rows = [samples[index : index + 1] for index in range(N_DEFAULT)]
    model = RationalModel().reset(condition)
    estimates = 0
    start = time.perf_counter()
    for row in rows:
        before = model.lag_estimate_
        model.update(row)
        estimates += model.lag_estimate_ is not before
    seconds = time.perf_counter() - start
    return N_DEFAULT / seconds, estimates


def instruments_rate(n_modes: int = 4) -> float:
    """Samples/s of one-row updates of the fixed-lag model fitted by instrumental variables
    (``--instruments``), on the rows and batches of the table's least-squares ``update``."""
    samples, condition = random_run(n_modes, N_SAMPLES + REPEATS * N_ONE_ROW)
    start, batches = one_row_batches(samples)
    model = RationalModel(**FIXED_LAGS, regression="instrumental_variables")
    return one_row_rate(model.fit(samples[:start], condition), batches)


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
    print(f"load average at start: {os.getloadavg()[0]:.2f}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print()
    print("| modes | regressors | fit [samples/s] | update, one-row `Samples` [samples/s] "
          "| reference update [samples/s] | update / reference | validated + update "
          "[samples/s] | batch refit [refits/s] | update / refit | same estimate, relative |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    by_modes = {}
    for n_modes in (2, 4, 10, 20):
        f = by_modes[n_modes] = rates(n_modes)
        print(
            f"| {n_modes} | {6 * n_modes} | {f['fit']:,.0f} | {f['update']:,.0f} "
            f"| {f['reference']:,.0f} | {f['update'] / f['reference']:.2f} x "
            f"| {f['validated']:,.0f} | {f['refit']:,.0f} | {f['update'] / f['refit']:.0f} x "
            f"| {f['agreement']:.0e} |"
        )
    print()
    print("| 4 modes, per sample | reference [us] | now [us] | ratio |")
    print("|---|---|---|---|")
    for part, before, now in cost_split():
        print(f"| {part} | {before:.2f} | {now:.2f} | {before / now:.1f} x |")
    rate, estimates = default_model_rate()
    print()
    print(f"Default `RationalModel()` (3 estimated lags from (0.05, 0.2, 0.6)), 4 modes, "
          f"one-row updates from rest: {rate:,.0f} samples/s amortized over {N_DEFAULT} "
          f"samples, {rate / by_modes[4]['update']:.2f} x the table's fixed-lag one-row update "
          f"({estimates} lag estimates, each rebuilding the regression from the stored "
          f"samples).")
    instruments, least_squares = instruments_rate(), by_modes[4]["update"]
    print()
    print(f"With instrumental variables (`regression=\"instrumental_variables\"`, "
          f"`--instruments`), fixed lags, 4 modes, one-row updates: {instruments:,.0f} "
          f"samples/s against {least_squares:,.0f} by least squares (the table's 4-mode "
          f"update, same rows) in the same run ({instruments / least_squares:.2f} x; the IV "
          f"fit runs the least-squares one alongside).")
    seconds, definite, error = long_run()
    print()
    print("| 10^6 updates, 24 regressors, 4 outputs | value |")
    print("|---|---|")
    print(f"| time [s] | {seconds:.1f} ({N_LONG / seconds:,.0f} updates/s) |")
    print(f"| covariance symmetric positive definite | {definite} |")
    print(f"| information vs accumulated Phi^T Phi, relative | {error:.1e} |")
    print()
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
