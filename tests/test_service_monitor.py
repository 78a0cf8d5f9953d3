"""The stop decision on synthetic prediction sequences whose answer is known by construction."""

import numpy as np
import pytest
from flutterscope.monitor import ConvergenceMonitor, window_converged


def feed(monitor, estimates, half_widths, *, identifiable=True, first_step=100, every=100):
    for index, (estimate, half_width) in enumerate(zip(estimates, half_widths, strict=True)):
        monitor.update(
            first_step + index * every,
            estimate,
            (estimate - half_width, estimate + half_width),
            identifiable=identifiable,
        )
    return monitor


def test_converges_at_the_first_prediction_that_completes_a_settled_narrow_window():
    # Estimates settle on 100 Pa; the half-width shrinks like 1/sqrt(n) from 20 % to
    # below 1 %. Predictions 0..9 are wide; from index 10 the half-width is <= 1 Pa.
    n = 30
    estimates = 100.0 + 5.0 / (1.0 + np.arange(n)) ** 2
    half_widths = np.where(np.arange(n) < 10, 20.0, 0.9)
    monitor = feed(ConvergenceMonitor(tolerance=0.01, window=5), estimates, half_widths)
    assert monitor.converged_
    # The window needs 5 narrow predictions whose estimates all lie in the current interval:
    # indices 10..14 are narrow; their estimates differ by < 0.05 Pa, well inside +-0.9 Pa.
    assert monitor.converged_at_step_ == 100 + 14 * 100
    assert "converged" in monitor.reason_


def test_a_narrow_interval_that_keeps_drifting_never_converges():
    # Each estimate moves 2 Pa while the half-width is 0.5 Pa: precise but not settled.
    estimates = 100.0 + 2.0 * np.arange(20)
    monitor = feed(ConvergenceMonitor(tolerance=0.01, window=3), estimates, np.full(20, 0.5))
    assert not monitor.converged_
    assert monitor.converged_at_step_ is None


def test_an_unidentifiable_or_missing_prediction_restarts_the_window():
    monitor = ConvergenceMonitor(tolerance=0.01, window=3)
    feed(monitor, [100.0, 100.0], [0.5, 0.5])
    monitor.update(300, None, None, identifiable=True)
    assert monitor.reason_ == "no flutter crossing in the prediction range"
    feed(monitor, [100.0, 100.0], [0.5, 0.5], first_step=400)
    assert not monitor.converged_
    monitor.update(600, 100.0, (99.5, 100.5), identifiable=False)
    assert monitor.reason_ == "model not identifiable"
    feed(monitor, [100.0] * 3, [0.5] * 3, first_step=700)
    assert monitor.converged_at_step_ == 900


def test_convergence_latches_and_reset_forgets_it():
    monitor = feed(ConvergenceMonitor(tolerance=0.01, window=2), [50.0, 50.0], [0.1, 0.1])
    assert monitor.converged_at_step_ == 200
    feed(monitor, [80.0], [30.0], first_step=300)
    assert monitor.converged_ and monitor.converged_at_step_ == 200
    monitor.reset()
    assert not monitor.converged_ and monitor.n_predictions_ == 0


def test_a_noise_free_answer_narrower_than_its_drift_converges_once_the_drift_is_small():
    # A noise-free fit: half-width 1e-8 relative, estimates drifting by 2e-5 relative per
    # prediction (integration error). Inside a tenth of the 1 % tolerance: settled.
    estimates = 100.0 * (1.0 + 2e-5 * np.arange(10))
    monitor = feed(ConvergenceMonitor(tolerance=0.01, window=5), estimates, np.full(10, 1e-6))
    assert monitor.converged_at_step_ == 100 + 4 * 100
    # The same drift with the floor switched off never settles inside the tiny interval.
    strict = ConvergenceMonitor(tolerance=0.01, window=5, settle_fraction=0.0)
    assert not feed(strict, estimates, np.full(10, 1e-6)).converged_
    # A drift of 0.06 % per prediction spans 0.24 % over the window: more than the floor.
    drifting = 100.0 * (1.0 + 6e-4 * np.arange(10))
    monitor = feed(ConvergenceMonitor(tolerance=0.01, window=5), drifting, np.full(10, 1e-6))
    assert not monitor.converged_


def test_window_converged_checks_half_width_relative_to_the_current_estimate():
    assert window_converged(np.array([100.0, 100.2]), 99.1, 100.9, tolerance=0.01)
    assert not window_converged(np.array([100.0, 100.2]), 98.9, 101.5, tolerance=0.01)
    assert not window_converged(np.array([97.0, 100.2]), 99.1, 100.9, tolerance=0.01)
    assert not window_converged(np.array([]), 99.0, 101.0, tolerance=0.01)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tolerance": 0.0}, r"ConvergenceMonitor.tolerance: expected a finite number > 0 "
                             r"\[-\]; found 0.0"),
        ({"window": 0}, r"ConvergenceMonitor.window: expected an integer >= 1; found 0"),
        ({"window": 2.5}, r"ConvergenceMonitor.window: .* found 2.5"),
        ({"window": True}, r"ConvergenceMonitor.window: .* found True"),
        ({"settle_fraction": -0.1}, r"ConvergenceMonitor.settle_fraction: .* found -0.1"),
        ({"settle_fraction": 1.5}, r"ConvergenceMonitor.settle_fraction: expected a finite "
                                   r"number in \[0, 1\] \[-\]; found 1.5"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_parameter_and_the_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ConvergenceMonitor(**kwargs).reset()


def test_a_tolerance_given_as_text_is_refused_by_name():
    # float("0.01") would pass a range check; the monitor takes numbers only, as the
    # command line parses its options before
    with pytest.raises(ValueError, match=r"ConvergenceMonitor.tolerance: .* found '0.01'"):
        ConvergenceMonitor(tolerance="0.01").reset()


def test_the_bounds_of_the_settle_fraction_are_allowed():
    for settle_fraction in (0.0, 1.0):
        assert ConvergenceMonitor(settle_fraction=settle_fraction).reset().reason_ == (
            "no prediction yet")
