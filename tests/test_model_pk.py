"""p-k flutter solutions against published numbers and the exact flutter determinant."""

import numpy as np
import pytest
from flutterscope.files.cases import build_case
from flutterscope.model.aeroelastic import GafTable
from flutterscope.model.pk import (
    PkEigenproblem,
    flutter_influence,
    pk_flutter,
    rigid_body_modes,
)
from flutterscope.model.rfa import table_at
from flutterscope.model.theodorsen import theodorsen_function, typical_section_gaf


def velocity_sweep(model, reduced_from, reduced_to, points):
    velocity = np.linspace(reduced_from, reduced_to, points) * model.reference_length
    return velocity, np.full(points, model.density)


@pytest.mark.parametrize(
    ("theodorsen", "reduced_speed", "frequency_ratio"),
    [("exact", 2.184, 0.649), ("jones", 2.170, 0.644)],
)
def test_typical_section_flutter_matches_hodges_and_pierce(
    theodorsen, reduced_speed, frequency_ratio
):
    model = build_case("typical-section", {"theodorsen": theodorsen})
    diagram = pk_flutter(model, *velocity_sweep(model, 0.2, 4.0, 40))
    # b = 1 m and omega_theta = 1 rad/s, so these are U / (b omega_theta), omega / omega_theta.
    assert diagram.flutter.velocity == pytest.approx(reduced_speed, rel=2e-3)
    assert diagram.flutter.frequency == pytest.approx(frequency_ratio, rel=5e-3)
    assert diagram.flutter.mode == 1  # the pitch branch goes unstable


def test_pk_flutter_point_is_a_root_of_the_exact_flutter_determinant():
    model = build_case("typical-section")
    flutter = pk_flutter(model, *velocity_sweep(model, 0.2, 4.0, 30)).flutter
    k = flutter.frequency * model.reference_length / flutter.velocity
    gaf = typical_section_gaf([k], -0.2, model.reference_length, theodorsen_function)[0]
    s = 1j * flutter.frequency
    matrix = s**2 * model.mass + s * model.damping + model.stiffness
    matrix = matrix - flutter.dynamic_pressure * gaf
    singular_values = np.linalg.svd(matrix, compute_uv=False)
    assert singular_values[-1] / singular_values[0] < 1e-4


def test_bah_wing_flutter_matches_nastran_and_skips_rigid_and_uncoupled_modes():
    model = build_case("bah")
    assert rigid_body_modes(model) == [0, 1]
    velocity = np.linspace(30.0, 450.0, 30)
    diagram = pk_flutter(model, velocity, np.full(30, model.density))
    # MSC Nastran SOL 145 PK: V = 394.03 m/s, 3.178 Hz, on its 4th structural mode.
    assert diagram.flutter.velocity == pytest.approx(394.03, rel=3e-3)
    assert diagram.flutter.frequency / (2 * np.pi) == pytest.approx(3.178, rel=1e-2)
    assert diagram.flutter.mode == 3
    # Never one root for two branches.
    for row in diagram.eigenvalue:
        assert len(np.unique(np.round(row, 10))) == model.n_modes


def test_flutter_influence_is_the_root_shift_of_the_exact_eigenvalues():
    # The BAH wing's flutter root with Q held at the flutter k: each element scaled by
    # 1 + 1e-6 moves the exact root of the 20 x 20 companion form by 1e-6 x its influence.
    model = build_case("bah")
    flutter = pk_flutter(model, np.linspace(30.0, 450.0, 30),
                         np.full(30, model.density)).flutter
    influence = flutter_influence(model, flutter)
    b, velocity, q = model.reference_length, flutter.velocity, flutter.dynamic_pressure
    k = flutter.frequency * b / velocity
    n = model.n_modes

    def root(table):
        damping = model.damping - q * (b / velocity) * table.imag / k
        stiffness = model.stiffness - q * table.real
        companion = np.block([
            [np.zeros((n, n)), np.eye(n)],
            [-np.linalg.solve(model.mass, stiffness), -np.linalg.solve(model.mass, damping)]])
        roots = np.linalg.eigvals(companion)
        return roots[np.argmin(np.abs(roots - 1j * flutter.frequency))]

    table = table_at(model.gaf, k)
    base = root(table)
    assert abs(base - 1j * flutter.frequency) < 1e-3 * flutter.frequency
    for i, j in [(3, 3), (0, 3), (2, 6), (1, 1), (8, 8)]:
        changed = table.copy()
        changed[i, j] *= 1 + 1e-6
        shift = abs(root(changed) - base) / flutter.frequency
        assert shift == pytest.approx(1e-6 * influence[i, j], rel=2e-2, abs=1e-12)
    inert = np.concatenate([influence[4], influence[:, 9]])  # modes without aerodynamics
    assert inert.max() < 1e-12 * influence.max()
    assert np.unravel_index(np.argmax(influence), influence.shape) == (3, 3)


def test_a_heavily_damped_mode_that_does_not_converge_is_information_not_a_warning(caplog):
    # The Jones typical section swept in density at V = 2 m/s (the demo's p-k reference):
    # past flutter the plunge branch is damped ~0.8, where the p-k iteration has no fixed
    # point; that cannot move the flutter point, so it is logged at INFO, not WARNING.
    import logging

    from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
    from flutterscope.model.flutter import trace_branches
    from flutterscope.model.rfa import fit_roger
    from flutterscope.model.sweep import flutter_analysis

    from tests.reference_systems import JONES_LAGS

    model = build_case("typical-section", {"theodorsen": "jones"})
    with caplog.at_level(logging.INFO, logger="flutterscope.model.pk"):
        result = flutter_analysis(model, method="pk", sweep="density")
    pk_records = [r for r in caplog.records if r.name == "flutterscope.model.pk"]
    assert any(r.levelno == logging.INFO and "heavily damped" in r.getMessage()
               for r in pk_records)
    assert not any(r.levelno >= logging.WARNING for r in pk_records)
    # R.T. Jones' approximation is exactly a two-lag Roger form: its state space is exact.
    aerodynamics = fit_roger(model.gaf, lags=JONES_LAGS).aerodynamics
    eigenproblem = statespace_eigenproblem(model.mass, model.damping, model.stiffness,
                                           aerodynamics, model.reference_length)
    density = np.linspace(0.0, 2 * result.flutter.density, 81)
    exact = trace_branches(eigenproblem, np.full_like(density, model.velocity), density,
                           structural_eigenvalues(model.mass, model.damping, model.stiffness))
    assert result.flutter.dynamic_pressure == pytest.approx(exact.flutter.dynamic_pressure,
                                                            rel=1e-4)


def test_non_convergence_warns_once_per_eigenproblem_and_heavily_damped_roots_never_do(
    caplog, monkeypatch
):
    # Heavily damped failures (every root counted as heavily damped here) are INFO and do
    # not use up the warning; the first lightly damped failure is the one WARNING, the later
    # ones (each condition fails every mode with one iteration) are at DEBUG, all counted.
    import logging

    from flutterscope.model import pk

    model = build_case("typical-section", {"theodorsen": "jones"})
    solver = pk.PkEigenproblem(model.mass, model.damping, model.stiffness, model.gaf,
                               model.reference_length, max_iterations=1)
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.pk"):
        monkeypatch.setattr(pk, "HEAVILY_DAMPED", -1.0)
        for density in (0.004, 0.008, 0.012):
            solver(model.velocity, density)
        assert {r.levelno for r in caplog.records} == {logging.INFO}
        monkeypatch.setattr(pk, "HEAVILY_DAMPED", 0.3)
        caplog.clear()
        for density in (0.002, 0.003):
            solver(model.velocity, density)
    failures = [r for r in caplog.records if "did not converge in 1 iterations"
                in r.getMessage()]
    assert [r.levelno for r in failures] == [logging.WARNING] + [logging.DEBUG] * 3
    assert solver.n_unconverged_ == 3 * 2 + 2 * 2


def _typical_section_inputs():
    model = build_case("typical-section")
    return dict(mass=model.mass, damping=model.damping, stiffness=model.stiffness,
                gaf=model.gaf, reference_length=model.reference_length)


@pytest.mark.parametrize(("change", "message"), [
    (dict(stiffness=np.ones((2, 3))),
     r"stiffness: expected shape \(2, 2\) \(n_modes, n_modes\) like mass; found shape \(2, 3\)"),
    (dict(reference_length=-1.0), r"reference_length: expected a finite number > 0 \[m\]; "
                                  r"found -1.0"),
    (dict(tolerance=0.0), r"tolerance: expected a finite number > 0 \[-\]; found 0.0"),
    (dict(max_iterations=0), r"max_iterations: expected an integer >= 1; found 0"),
    (dict(max_iterations=2.5), r"max_iterations: expected an integer >= 1; found 2.5"),
    (dict(relaxation=1.5), r"relaxation: expected a finite number in \(0, 1\] \[-\]; found 1.5"),
    (dict(relaxation=0.0), r"relaxation: expected a finite number in \(0, 1\] \[-\]; found 0.0"),
])
def test_pk_eigenproblem_names_the_bad_argument_what_it_expected_and_found(change, message):
    with pytest.raises(ValueError, match=message):
        PkEigenproblem(**(_typical_section_inputs() | change))


def test_pk_eigenproblem_refuses_a_table_of_other_modes_or_an_unsorted_one():
    inputs = _typical_section_inputs()
    gaf = inputs["gaf"]
    one_mode = GafTable(gaf.reduced_frequencies, gaf.values[:, :1, :1])
    with pytest.raises(ValueError, match=r"gaf.values: expected shape \(\d+, 2, 2\) "
                                         r"\(n_k, n_modes, n_modes\).*found shape \(\d+, 1, 1\)"):
        PkEigenproblem(**(inputs | dict(gaf=one_mode)))
    swapped = gaf.reduced_frequencies.copy()
    swapped[[2, 3]] = swapped[[3, 2]]
    with pytest.raises(ValueError, match=r"gaf.reduced_frequencies: expected strictly "
                                         r"increasing values; found .* at index 3"):
        PkEigenproblem(**(inputs | dict(gaf=GafTable(swapped, gaf.values))))


@pytest.mark.parametrize(("velocity", "density", "message"), [
    (0.0, 1.0, r"velocity: expected a finite number > 0 \[m/s\]; found 0.0"),
    (np.nan, 1.0, r"velocity: expected a finite number > 0 \[m/s\]; found nan"),
    (1.0, -0.1, r"density: expected a finite number >= 0 \[kg/m\^3\]; found -0.1"),
])
def test_pk_roots_need_a_positive_velocity_and_a_non_negative_density(velocity, density,
                                                                      message):
    solver = PkEigenproblem(**_typical_section_inputs())
    with pytest.raises(ValueError, match=message):
        solver(velocity, density)


def steady_divergence_pressure(a: float) -> float:
    """Quasi-steady divergence dynamic pressure [Pa] of the default typical section with its
    elastic axis at ``a`` semichords aft of midchord.

    Per unit span the steady lift is ``L = qd S C_L_alpha theta`` with ``S = 2b`` and
    ``C_L_alpha = 2 pi`` (Theodorsen's ``C(k -> 0) = 1``), acting at the quarter chord,
    ``e_AC = b (1/2 + a)`` ahead of the elastic axis: its nose-up moment
    ``qd S C_L_alpha e_AC theta`` cancels the spring ``K_theta theta`` at
    ``q_D = K_theta / (C_L_alpha S e_AC)``, ``K_theta = m b^2 r2 omega_theta^2`` (0.24 N m
    per rad with the case's m = 1 kg/m, b = 1 m, r2 = 0.24, omega_theta = 1 rad/s).
    """
    b, r2, omega_theta, mass = 1.0, 0.24, 1.0, 1.0
    return mass * b**2 * r2 * omega_theta**2 / (2 * np.pi * 2 * b * b * (0.5 + a))


def test_pk_crossing_at_zero_frequency_is_the_quasi_steady_divergence():
    # The elastic axis at 0.2 semichords aft of midchord (0.7 b behind the quarter chord):
    # the section diverges (q_D = 0.02728 Pa) before it flutters.
    model = build_case("typical-section", {"a": 0.2, "e": 0.1})
    divergence = pk_flutter(model, *velocity_sweep(model, 0.2, 4.0, 40)).flutter
    assert divergence.kind == "divergence"
    assert divergence.frequency == 0.0
    reference = steady_divergence_pressure(0.2)
    # The table starts at k = 1e-3, where p-k holds Q for a real root: its lift there is
    # Re C(1e-3) = 0.9984 of the steady one, so q_D / Re C(k_min) to the search's accuracy,
    # and the steady q_D to that 0.16 %.
    k_min = model.gaf.reduced_frequencies[0]
    lowest = theodorsen_function(np.array([k_min]))[0].real
    assert divergence.dynamic_pressure == pytest.approx(reference / lowest, rel=2e-4)
    assert divergence.dynamic_pressure == pytest.approx(reference, rel=2e-3)


def test_the_default_sections_flutter_is_still_flutter():
    model = build_case("typical-section")
    flutter = pk_flutter(model, *velocity_sweep(model, 0.2, 4.0, 40)).flutter
    assert flutter.kind == "flutter"
    assert flutter.frequency == pytest.approx(0.649, rel=5e-3)  # Hodges & Pierce
