"""What an instrumental-variable fit would gain against the errors-in-variables bias.

Not a flutterscope estimator (yet): a batch check of the next step for noisy structural
signals. The rows of the default rational model (``flutterscope.ident.lags.rational_design``,
with the lag roots the model estimates on the noise-free run, so only the coefficient fit
differs) are fitted by least squares and by instrumental variables
``Theta = (Z^T Phi)^-1 Z^T Y``, instruments ``Z`` the rows ``d`` samples earlier except the
``q''`` columns, which instrument themselves: white forcing makes ``q''`` nearly uncorrelated
with its own past (a weak instrument), and noise on ``q''`` does not bias the fit
(``bench_ident_noise_channels``). Noise on ``q, q'`` at an earlier sample is independent of
the current row's, so those columns lose their bias. Same data as
``bench_ident_noise_channels``: 1 % noise on every channel, 60 slowest periods (BAH) and 10
(Jones), three realizations. The in-run baseline is least squares on the same rows.
"""

from __future__ import annotations

import numpy as np
from flutterscope.ident.lags import rational_design
from flutterscope.ident.models import RationalModel
from flutterscope.model.flutter import structural_eigenvalues, trace_branches

from bench.bench_ident_noise_channels import N_REALIZATIONS, NOISE
from tests.ident_simulation import (
    acceptance_run,
    add_noise,
    bah_section,
    run_setting,
    samples_of,
    white_force_response,
)

DELAYS = (1, 2, 4)


def flutter_error(model: RationalModel, coefficients: np.ndarray, run) -> float:
    """Relative error of the flutter dynamic pressure of ``coefficients`` (n_modes,
    n_parameters) in ``model``'s regression (its roots and layout)."""
    condition = run.condition
    eigenproblem = model.eigenproblem(coefficients, condition)
    grid = np.linspace(0.0, 1.5 * run.flutter, 31)
    diagram = trace_branches(
        eigenproblem, np.full_like(grid, condition.velocity), 2 * grid / condition.velocity**2,
        structural_eigenvalues(condition.mass, condition.damping, condition.stiffness),
    )
    flutter = diagram.flutter
    return np.nan if flutter is None else flutter.dynamic_pressure / run.flutter - 1


def instrumental_fit(regressors: np.ndarray, targets: np.ndarray, delay: int,
                     acceleration: slice) -> np.ndarray:
    """``(Z^T Phi)^-1 Z^T Y`` with ``Z`` the rows ``delay`` earlier, ``q''`` columns current."""
    instruments = regressors[:-delay].copy()
    current = regressors[delay:]
    instruments[:, acceleration] = current[:, acceleration]
    return np.linalg.solve(instruments.T @ current, instruments.T @ targets[delay:]).T


def main() -> None:
    cases = (("bah", run_setting(bah_section(), upper=1e6), 60), ("jones", acceptance_run(), 10))
    print("| truth, periods | least squares | " + " | ".join(
        f"IV, instruments {d} sample{'s' if d > 1 else ''} earlier" for d in DELAYS) + " |")
    print("|---|---|" + "---|" * len(DELAYS))
    for name, run, periods in cases:
        condition = run.condition
        n_modes = condition.n_modes
        acceleration = slice(2 * n_modes, 3 * n_modes)
        errors = {key: [] for key in ("ls", *DELAYS)}
        for seed in range(N_REALIZATIONS):
            signals = white_force_response(run.section, run.run_pressure, run.dt,
                                           np.random.default_rng(seed), 1, run.n_samples(periods))
            model = RationalModel().fit(samples_of(signals, run.dt), condition)
            noisy = samples_of(add_noise(signals, NOISE, np.random.default_rng(100 + seed)),
                               run.dt)
            regressors, targets = rational_design(noisy, model.lags_, condition,
                                                  use_acceleration=True)
            least_squares = np.linalg.lstsq(regressors, targets, rcond=None)[0].T
            errors["ls"].append(flutter_error(model, least_squares, run))
            for delay in DELAYS:
                errors[delay].append(flutter_error(
                    model, instrumental_fit(regressors, targets, delay, acceleration), run))
        cells = [", ".join(f"{100 * e:+.2f} %" for e in errors[key]) for key in errors]
        print(f"| {name}, {periods} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
