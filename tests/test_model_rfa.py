"""Rational function fits: exact recovery of rational tables, stability, flutter agreement."""

import numpy as np
import pytest
from flutterscope.files.cases import build_case
from flutterscope.model.aeroelastic import GafTable
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import trace_branches
from flutterscope.model.pk import pk_flutter
from flutterscope.model.rfa import default_lags, fit_pade, fit_roger

K = np.linspace(0.01, 2.0, 30)


def rational_table(numerator, denominator):
    """1x1 table of N(ik) / D(ik), coefficients in ascending powers of p."""
    p = 1j * K
    values = np.polyval(numerator[::-1], p) / np.polyval(denominator[::-1], p)
    return GafTable(reduced_frequencies=K, values=values[:, None, None])


def test_jones_typical_section_is_exactly_a_two_lag_roger_form():
    # 1 / (1 - i beta / k) = p / (p + beta): Jones' C(k) is Roger's lag term.
    model = build_case("typical-section", {"theodorsen": "jones"})
    fit = fit_roger(model.gaf, lags=[0.0455, 0.3])
    assert fit.relative_error.max() < 1e-10
    assert fit.relative_error.shape == (2, 2)


def test_pade_recovers_a_stable_rational_function_and_its_state_space_evaluates_it():
    numerator = np.array([0.3, -1.0, 0.5, 0.2, -0.1])  # m = 4
    denominator = np.array([1.0, 3.0, 2.0])  # roots p = -1, -0.5
    fit = fit_pade(rational_table(numerator, denominator), denominator_order=2)
    assert fit.relative_error[0, 0] < 1e-9
    extrapolated = 2.5 + 0.7j
    expected = np.polyval(numerator[::-1], extrapolated) / np.polyval(
        denominator[::-1], extrapolated
    )
    assert fit.aerodynamics.evaluate([extrapolated])[0, 0, 0] == pytest.approx(expected)
    np.testing.assert_allclose(
        sorted(np.linalg.eigvals(fit.aerodynamics.state_matrix).real), [-1.0, -0.5], rtol=1e-7
    )


def test_pade_reflects_unstable_poles_into_the_left_half_plane():
    # A right-half-plane pole at p = +0.4: |1/(p - 0.4)| = |1/(p + 0.4)| on p = ik.
    table = rational_table(np.array([1.0]), np.array([1.0, -2.5]))
    fit = fit_pade(table, denominator_order=1, numerator_order=0)
    # The Levy solution finds the pole at +0.4 exactly; it is reflected to -0.4.
    np.testing.assert_allclose(np.linalg.eigvals(fit.aerodynamics.state_matrix), [-0.4])


def test_fits_reject_orders_outside_the_papers_limits():
    table = rational_table(np.array([1.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match=r"denominator_order: expected an integer in \[1, 3\]; "
                                         r"found 4"):
        fit_pade(table, denominator_order=4)
    with pytest.raises(ValueError, match=r"denominator_order: expected an integer >= 1; found 0"):
        fit_pade(table, denominator_order=0)
    with pytest.raises(ValueError, match=r"numerator_order: expected an integer in "
                                         r"\[0, denominator_order \+ 2 = 3\]; found 4"):
        fit_pade(table, denominator_order=1, numerator_order=4)
    with pytest.raises(ValueError, match=r"lags: expected distinct numbers > 0 \[-\]; found "):
        fit_roger(table, lags=[0.1, -0.2])
    with pytest.raises(ValueError, match=r"n_lags: expected an integer >= 1; found 0"):
        default_lags(table.reduced_frequencies, 0)


@pytest.mark.parametrize("fit", [fit_roger, fit_pade])
def test_state_space_flutter_of_fitted_typical_section_agrees_with_pk(fit):
    model = build_case("typical-section")
    velocity = np.linspace(0.2, 4.0, 40)
    density = np.full(40, model.density)
    pk = pk_flutter(model, velocity, density).flutter
    aerodynamics = fit(model.gaf).aerodynamics
    eigenproblem = statespace_eigenproblem(
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length
    )
    start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    statespace = trace_branches(eigenproblem, velocity, density, start).flutter
    assert statespace.velocity == pytest.approx(pk.velocity, rel=5e-3)
    assert statespace.mode == pk.mode


def test_exact_roger_form_gives_the_pk_flutter_point_of_the_same_table():
    # For an exactly rational Q, the state space and p-k answers coincide at flutter.
    model = build_case("typical-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=[0.0455, 0.3]).aerodynamics
    velocity = np.linspace(0.2, 4.0, 40)
    density = np.full(40, model.density)
    eigenproblem = statespace_eigenproblem(
        model.mass, model.damping, model.stiffness, aerodynamics, model.reference_length
    )
    start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    statespace = trace_branches(eigenproblem, velocity, density, start).flutter
    pk = pk_flutter(model, velocity, density).flutter
    assert statespace.velocity == pytest.approx(pk.velocity, rel=2e-4)
    assert statespace.frequency == pytest.approx(pk.frequency, rel=2e-4)


def test_weighted_constrained_fits_recover_an_exact_rational_table():
    # Jones' section is exactly Roger's form with its two roots and 4 minimum-state states
    # (2 modes x 2 roots): any positive weights and exact constraints recover it.
    model = build_case("typical-section", {"theodorsen": "jones"})
    roger = fit_roger(model.gaf, lags=[0.0455, 0.3], match_frequency=0.3)
    assert roger.relative_error.max() < 1e-9
    assert roger.matched_frequency == 0.3
    # optimized roots started elsewhere find Jones' own
    optimized = fit_roger(model.gaf, n_lags=2)
    np.testing.assert_allclose(optimized.roots, [0.0455, 0.3], rtol=1e-3)


def test_constraints_hold_exactly_static_real_part_and_the_matched_frequency():
    from flutterscope.model.rfa import fit_minimum_state, table_at

    model = build_case("bah")
    for fit in (fit_roger(model.gaf, match_frequency=0.15),
                fit_minimum_state(model.gaf, n_states=6, match_frequency=0.15)):
        at = fit.aerodynamics.evaluate([0.15j, 1j * model.gaf.reduced_frequencies[0]])
        scale = np.abs(model.gaf.values).max()
        # the cubic spline of the table at 0.15, as p-k interpolates it
        assert np.abs(at[0] - table_at(model.gaf, 0.15)).max() < 1e-9 * scale
        assert np.abs(at[1].real - model.gaf.values[0].real).max() < 1e-9 * scale
        # modes 5 and 10 (indices 4 and 9) have no aerodynamics: fitted as none
        assert np.abs(fit.fitted[:, [4, 9], :]).max() < 1e-12 * scale
        assert np.all(np.linalg.eigvals(fit.aerodynamics.state_matrix).real < 0)


def test_minimum_state_needs_fewer_states_than_roger_for_the_same_form():
    from flutterscope.model.rfa import fit_minimum_state

    model = build_case("typical-section")
    fit = fit_minimum_state(model.gaf, n_states=4)
    assert fit.aerodynamics.n_states == 4
    # Theodorsen's exact table within 1 % over k <= 1 with 4 states in all
    assert fit.flutter_range_error.max() < 0.01


def test_bah_flutter_matched_state_space_agrees_with_pk_and_nastran():
    # The headline: the default fit's state-space flutter point is p-k's on the same table
    # (both solve the same equation at the crossing) and so Nastran's (394.03 m/s,
    # 3.178 Hz, its f06); rigid-body and uncoupled modes are not called flutter.
    from flutterscope.model.sweep import flutter_analysis

    model = build_case("bah")
    statespace = flutter_analysis(model, method="statespace", points=60).flutter
    pk = flutter_analysis(model, method="pk", points=60).flutter
    assert statespace.velocity == pytest.approx(pk.velocity, rel=0.01)
    assert statespace.frequency == pytest.approx(pk.frequency, rel=0.01)
    assert statespace.velocity == pytest.approx(394.03, rel=0.01)
    assert statespace.frequency / (2 * np.pi) == pytest.approx(3.178, rel=0.01)
    assert statespace.mode == pk.mode == 3


def test_bah_default_fit_is_within_2_percent_on_every_element_that_matters_for_k_le_1():
    # "Matters": the element's influence on the p-k flutter root at least 1e-3 of the
    # largest (docs/accuracy.md); the rigid-body rows are among them on this wing. Each
    # error against the element's own norm over the table's points k <= 1, and every
    # element against the size floor of rfa's second table.
    from flutterscope.model.pk import flutter_influence, pk_flutter
    from flutterscope.model.sweep import DEFAULT_FIT, rational_fit

    model = build_case("bah")
    pk = pk_flutter(model, np.linspace(30.0, 450.0, 30), np.full(30, model.density)).flutter
    influence = flutter_influence(model, pk)
    matters = influence >= 1e-3 * influence.max()
    assert matters[:2].any() and matters[:, :2].any()  # rigid-body rows and columns
    fit, _ = rational_fit(model, DEFAULT_FIT, sweep="velocity")
    inside = model.gaf.reduced_frequencies <= 1.0
    error = np.linalg.norm((fit.fitted - model.gaf.values)[inside], axis=0)
    norm = np.linalg.norm(model.gaf.values[inside], axis=0)
    assert (error[matters] <= 0.02 * norm[matters]).all()
    assert fit.flutter_range_error.max() <= 0.02
    assert fit.aerodynamics.n_states == 40


def test_select_modes_keeps_rows_and_columns_and_names_the_reduction():
    from flutterscope.model.aeroelastic import select_modes

    model = build_case("bah")
    elastic = select_modes(model, [2, 3, 5])
    assert elastic.modes == (model.modes[2], model.modes[3], model.modes[5])
    assert elastic.name.endswith("[modes 2, 3, 5]")
    np.testing.assert_array_equal(elastic.gaf.values[:, 1, 2], model.gaf.values[:, 3, 5])
    np.testing.assert_array_equal(elastic.stiffness, model.stiffness[np.ix_([2, 3, 5],
                                                                            [2, 3, 5])])
    with pytest.raises(ValueError, match=r"modes: expected distinct indices in 0..9; "
                                         r"found \[2, 2\]"):
        select_modes(model, [2, 2])


def test_a_flutter_matched_fit_logs_its_sweeps_tracking_warning_once(caplog):
    # `rfa bah`: the fit and its refits track the same ambiguous branches (the rigid-body
    # pair), one warning for them all, the repeats at DEBUG.
    import logging

    from flutterscope.model.sweep import rational_fit

    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.flutter"):
        fit, _ = rational_fit(build_case("bah"), sweep="velocity")
    summaries = [r for r in caplog.records if "stayed ambiguous" in r.getMessage()]
    assert fit.matched_frequency is not None  # refitted at least once
    assert len(summaries) >= 2
    assert [r.levelno for r in summaries] == [logging.WARNING] + [logging.DEBUG] * (
        len(summaries) - 1)
