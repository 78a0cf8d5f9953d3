"""The lean Trust Region Reflective optimizer against scipy's own (the independent reference):
the same iterates, so the same point, status and count of evaluations, on problems whose
optimum is inside the box, on a bound, or reached by reflections off the bounds."""

import numpy as np
import pytest
import scipy.optimize
from flutterscope.ident.trust_region import least_squares_in_box


def rosenbrock(x):
    return np.array([10 * (x[1] - x[0] ** 2), 1 - x[0]])


def rosenbrock_jacobian(x):
    return np.array([[-20 * x[0], 10.0], [-1.0, 0.0]])


TIME = np.linspace(0.0, 4.0, 60)
DECAYS = 2.0 * np.exp(-1.3 * TIME) + 0.5 * np.exp(-0.2 * TIME) + 0.01 * np.sin(7 * TIME)


def two_decays(x):
    return x[0] * np.exp(-x[1] * TIME) + x[2] * np.exp(-x[3] * TIME) - DECAYS


def two_decays_jacobian(x):
    fast, slow = np.exp(-x[1] * TIME), np.exp(-x[3] * TIME)
    return np.stack([fast, -x[0] * TIME * fast, slow, -x[2] * TIME * slow], axis=1)


CASES = {
    # the optimum (1, 1) inside the box
    "inside": (rosenbrock, rosenbrock_jacobian, [-1.2, 1.0], [-2.0, -2.0], [2.0, 2.0]),
    # the box cuts the valley: the optimum on x1 = 0.8
    "on a bound": (rosenbrock, rosenbrock_jacobian, [-1.2, 0.5], [-2.0, -2.0], [2.0, 0.8]),
    # a tight box from a start near its corner: steps reflected off the bounds
    "reflected": (rosenbrock, rosenbrock_jacobian, [0.45, -0.45], [0.0, -0.5], [0.5, 0.3]),
    # four unknowns, the slow rate held at its upper bound below the data's 0.2
    "two decays": (two_decays, two_decays_jacobian, [1.0, 2.0, 1.0, 0.1],
                   [0.0, 0.5, 0.0, 0.0], [5.0, 5.0, 5.0, 0.15]),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("max_evaluations", [100, 6])
def test_the_same_steps_as_scipys_trf(case, max_evaluations):
    residual, jacobian, start, lower, upper = (
        item if callable(item) else np.array(item, dtype=float) for item in CASES[case])
    reference = scipy.optimize.least_squares(
        residual, start, jac=jacobian, bounds=(lower, upper), method="trf", x_scale=1.0,
        xtol=1e-6, ftol=1e-8, gtol=1e-8, max_nfev=max_evaluations)
    found = least_squares_in_box(residual, jacobian, start, lower, upper, xtol=1e-6,
                                 ftol=1e-8, gtol=1e-8, max_evaluations=max_evaluations)
    assert found.n_evaluations == reference.nfev
    # scipy evaluates the Jacobian at the point its ftol/xtol test accepted, and reports gtol
    # (1) when the gradient there is small too; this one stops without that Jacobian.
    assert found.status == reference.status or (reference.status == 1 and found.status > 1)
    np.testing.assert_allclose(found.x, reference.x, rtol=1e-9, atol=1e-12)
    if max_evaluations == 100:  # each case converges, and the checks bite
        assert found.status > 0 and reference.nfev > 5


def test_a_bound_that_holds_the_optimum_is_reached_to_the_tolerance():
    residual, jacobian, start, lower, upper = (
        item if callable(item) else np.array(item, dtype=float)
        for item in CASES["on a bound"])
    found = least_squares_in_box(residual, jacobian, start, lower, upper, xtol=1e-10,
                                 ftol=1e-12, gtol=1e-12)
    # On x1 = 0.8 the cost 100 (0.8 - x0^2)^2 + (1 - x0)^2 is least at x0 = 0.8948
    # (its derivative's root, by numpy's polynomial roots: an independent solve).
    roots = np.roots([400.0, 0.0, -318.0, -2.0])
    x0 = roots[np.argmin(np.abs(roots - 0.9))].real
    np.testing.assert_allclose(found.x, [x0, 0.8], rtol=1e-6)
