"""Mode tracking and flutter location against closed-form answers."""

import dataclasses
import logging

import numpy as np
import pytest
import scipy.linalg
from flutterscope.model.crossings import _damping_ratio, _damping_ratio_change
from flutterscope.model.eigenproblems import statespace_eigenproblem, structural_eigenvalues
from flutterscope.model.flutter import FlutterDiagram, WarnOnce, trace_branches
from flutterscope.model.statespace import (
    RationalAerodynamics,
    damping_ratio_derivative,
    modal_properties,
)
from flutterscope.model.tracking import MAX_STEP_HALVINGS


def quasi_static(q0: np.ndarray) -> RationalAerodynamics:
    """``Q(p) = Q0``: aerodynamic stiffness only, no states."""
    n_modes = q0.shape[0]
    zeros = np.zeros((n_modes, n_modes))
    return RationalAerodynamics(
        q0=q0, q1=zeros, q2=zeros, state_matrix=np.zeros((0, 0)),
        input_matrix=np.zeros((0, n_modes)), output_matrix=np.zeros((n_modes, 0)),
    )


# Two modes coupled by circulatory-like stiffness: K - qd Q0 = [[k1, -qd s1], [qd s2, k2]],
# damping diag(c1, c2). The flutter determinant at lam = i omega,
#   (k1 - omega^2 + i c1 omega)(k2 - omega^2 + i c2 omega) + qd^2 s1 s2 = 0,
# gives from its imaginary part omega^2 = (c1 k2 + c2 k1) / (c1 + c2) and from its real part
# qd^2 = (c1 c2 omega^2 - (k1 - omega^2)(k2 - omega^2)) / (s1 s2).
K1, K2, S1, S2, C1, C2 = 4.0, 9.0, 0.03, 0.02, 0.05, 0.4


def coalescence_problem():
    mass = np.eye(2)
    damping = np.diag([C1, C2])
    stiffness = np.diag([K1, K2])
    q0 = np.array([[0.0, S1], [-S2, 0.0]])
    eigenproblem = statespace_eigenproblem(mass, damping, stiffness, quasi_static(q0), 1.0)
    return eigenproblem, structural_eigenvalues(mass, damping, stiffness)


def exact_flutter() -> tuple[float, float]:
    """Flutter dynamic pressure [Pa] and frequency [rad/s] of :func:`coalescence_problem`."""
    omega_squared = (C1 * K2 + C2 * K1) / (C1 + C2)
    qd_squared = (C1 * C2 * omega_squared - (K1 - omega_squared) * (K2 - omega_squared)) / (
        S1 * S2
    )
    return float(np.sqrt(qd_squared)), float(np.sqrt(omega_squared))


def test_structural_eigenvalues_are_damped_roots_in_frequency_order():
    omega = np.array([3.0, 1.0])
    zeta = np.array([0.02, 0.1])
    mass = np.diag([2.0, 5.0])
    stiffness = mass * omega**2
    damping = mass * 2 * zeta * omega
    roots = structural_eigenvalues(mass, damping, stiffness)
    expected = -zeta * omega + 1j * omega * np.sqrt(1 - zeta**2)
    np.testing.assert_allclose(roots, expected[::-1], rtol=1e-12)


def test_structural_eigenvalues_give_one_root_per_rigid_or_overdamped_mode():
    mass = np.eye(3)
    stiffness = np.diag([0.0, 1.0, 4.0])
    damping = np.diag([0.5, 3.0, 0.0])  # mode 1: overdamped, roots -0.38 and -2.62
    roots = structural_eigenvalues(mass, damping, stiffness)
    assert roots.shape == (3,)
    np.testing.assert_allclose(sorted(roots.real[:2]), [-0.5 * (3 - np.sqrt(5)), 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(roots[2], 2j, rtol=1e-12)


def test_flutter_of_coalescing_modes_matches_closed_form_to_relative_tolerance():
    eigenproblem, start = coalescence_problem()
    velocity = np.linspace(1.0, 150.0, 25)  # grid spacing far coarser than the tolerance
    diagram = trace_branches(eigenproblem, velocity, np.full(25, 0.01), start)
    assert isinstance(diagram, FlutterDiagram)
    exact, frequency = exact_flutter()
    assert diagram.flutter is not None
    assert diagram.flutter.dynamic_pressure == pytest.approx(exact, rel=1e-4)
    assert diagram.flutter.frequency == pytest.approx(frequency, rel=1e-4)
    assert diagram.flutter.velocity == pytest.approx(np.sqrt(2 * exact / 0.01), rel=1e-4)
    # Not the nearest grid point: no sweep point lies within 1 % of the answer.
    assert np.min(np.abs(diagram.dynamic_pressure / exact - 1)) > 1e-2


def test_density_sweep_from_zero_finds_the_same_flutter_point():
    eigenproblem, start = coalescence_problem()
    density = np.linspace(0.0, 0.01, 17)
    diagram = trace_branches(eigenproblem, np.full(17, 150.0), density, start)
    exact, _ = exact_flutter()
    assert diagram.flutter.dynamic_pressure == pytest.approx(exact, rel=1e-4)
    assert diagram.flutter.density == pytest.approx(2 * exact / 150.0**2, rel=1e-4)
    # At density 0 the branches are the structure's own roots.
    np.testing.assert_allclose(diagram.eigenvalue[0], start, rtol=1e-12)


def test_branches_keep_their_mode_when_frequencies_cross():
    # Uncoupled modes: stiffness k1 - qd a falls, k2 + qd a rises; they cross at qd = 2.5.
    mass, stiffness = np.eye(2), np.diag([4.0, 9.0])
    a = 1.0
    eigenproblem = statespace_eigenproblem(
        mass, 0.02 * mass, stiffness, quasi_static(np.diag([a, -a])), 1.0
    )
    start = structural_eigenvalues(mass, 0.02 * mass, stiffness)
    velocity = np.linspace(0.5, 2.8, 12)  # qd = 0.5 V^2: 0.125 .. 3.9
    diagram = trace_branches(eigenproblem, velocity, np.ones(12), start)
    qd = diagram.dynamic_pressure
    for branch, effective in enumerate((4.0 - qd * a, 9.0 + qd * a)):
        # Roots of lam^2 + 0.02 lam + k_eff: the branch stays on its own mode.
        expected = -0.01 + 1j * np.sqrt(effective - 1e-4)
        np.testing.assert_allclose(diagram.eigenvalue[:, branch], expected, rtol=1e-10)
    assert diagram.flutter is None


def generic_problem(damping_of_branch_one):
    """A closure that is not a state space: fixed shapes, prescribed roots (plus a lag)."""

    def eigenproblem(velocity, density):
        zeta = damping_of_branch_one(velocity)
        roots = np.array([
            -0.01 + 2j,
            -zeta * 5.0 + 5j * np.sqrt(1 - zeta**2),
            -3.0 + 0j,  # an aerodynamic lag root
            -0.01 - 2j,
        ])
        shapes = np.array([[1, 0, 0.3, 1], [0, 1, 0.3, 0]], dtype=complex)
        return roots, shapes

    return eigenproblem


def test_round_off_sign_changes_are_not_flutter():
    eigenproblem = generic_problem(lambda v: 1e-12 * np.cos(7 * v))
    start = np.array([-0.01 + 2j, 5j])
    diagram = trace_branches(eigenproblem, np.linspace(1, 10, 30), np.ones(30), start)
    assert np.any(np.diff(np.sign(diagram.damping_ratio[:, 1])) != 0)
    assert diagram.flutter is None


def test_ignored_branch_is_never_the_flutter_mode():
    eigenproblem = generic_problem(lambda v: 0.05 - 0.01 * v)
    start = np.array([-0.01 + 2j, 5j])
    velocity = np.linspace(1, 10, 12)
    found = trace_branches(eigenproblem, velocity, np.ones(12), start)
    # zeta = 0.05 - 0.01 V crosses zero at V = 5 exactly.
    assert found.flutter.mode == 1
    assert found.flutter.velocity == pytest.approx(5.0, rel=1e-4)
    ignored = trace_branches(eigenproblem, velocity, np.ones(12), start, ignore=[1])
    assert ignored.flutter is None


def test_sweep_with_falling_dynamic_pressure_is_rejected():
    eigenproblem, start = coalescence_problem()
    with pytest.raises(ValueError, match="must increase strictly"):
        trace_branches(eigenproblem, np.array([2.0, 1.0]), np.ones(2), start)


def test_ignore_out_of_range_is_rejected_with_the_allowed_range():
    eigenproblem, start = coalescence_problem()
    with pytest.raises(ValueError, match=r"0 \.\. 1; found \[5\]"):
        trace_branches(eigenproblem, np.array([1.0, 2.0]), np.ones(2), start, ignore=[5])


@pytest.mark.parametrize(("arguments", "message"), [
    (dict(damping=np.eye(3)),
     r"damping: expected shape \(2, 2\) \(n_modes, n_modes\) like mass; found shape \(3, 3\)"),
    (dict(aerodynamics=quasi_static(np.zeros((3, 3)))),
     r"aerodynamics.q0: expected shape \(2, 2\) \(n_modes, n_modes\) like mass; found shape "
     r"\(3, 3\)"),
    (dict(aerodynamics=quasi_static(np.array([[0.0, np.inf], [0.0, 0.0]]))),
     r"aerodynamics.q0: expected finite values; found inf at index \[0, 1\]"),
    (dict(reference_length=-1.0),
     r"reference_length: expected a finite number > 0 \[m\]; found -1.0"),
])
def test_statespace_eigenproblem_rejects_bad_inputs_when_built(arguments, message):
    inputs = dict(mass=np.eye(2), damping=np.zeros((2, 2)), stiffness=np.diag([K1, K2]),
                  aerodynamics=quasi_static(np.zeros((2, 2))), reference_length=1.0)
    with pytest.raises(ValueError, match=message):
        statespace_eigenproblem(**{**inputs, **arguments})


def test_statespace_eigenproblem_rejects_a_non_positive_velocity_or_negative_density():
    eigenproblem, _ = coalescence_problem()
    with pytest.raises(ValueError, match=r"velocity: expected a finite number > 0 \[m/s\]; "
                                         r"found 0.0"):
        eigenproblem(0.0, 1.0)
    with pytest.raises(ValueError, match=r"density: expected a finite number >= 0 "
                                         r"\[kg/m\^3\]; found -0.1"):
        eigenproblem(1.0, -0.1)


def test_structural_eigenvalues_name_a_non_square_or_non_finite_matrix():
    with pytest.raises(ValueError, match=r"mass: expected a square matrix .*found shape "
                                         r"\(2, 3\)"):
        structural_eigenvalues(np.ones((2, 3)), np.eye(2), np.eye(2))
    with pytest.raises(ValueError, match=r"stiffness: expected finite values; found nan"):
        structural_eigenvalues(np.eye(2), np.eye(2), np.full((2, 2), np.nan))


#: Three undamped pairs (k_a, k_b) with antisymmetric coupling s: the roots of
#: [[k_a, -q s], [q s, k_b]] coalesce exactly (defective, one shape) at q s = (k_b - k_a)/2,
#: here q = 50, 100, 150 Pa, where no step halving can tell the two branches apart.
PAIRS = [(4.0, 9.0, 50.0), (16.0, 25.0, 100.0), (36.0, 49.0, 150.0)]


def coalescing_pairs_problem():
    """The eigenproblem of :data:`PAIRS` (V = 1 m/s, b = 1 m) and its structural roots."""
    stiffness = np.diag([k for k_a, k_b, _ in PAIRS for k in (k_a, k_b)])
    q0 = scipy.linalg.block_diag(*[np.array([[0.0, 1.0], [-1.0, 0.0]]) * (k_b - k_a) / (2 * q)
                                   for k_a, k_b, q in PAIRS])
    mass, damping = np.eye(6), np.zeros((6, 6))
    eigenproblem = statespace_eigenproblem(mass, damping, stiffness, quasi_static(q0), 1.0)
    return eigenproblem, structural_eigenvalues(mass, damping, stiffness)


def test_ambiguous_tracking_warns_once_per_owner_with_each_step_at_debug(caplog):
    pairs = PAIRS
    eigenproblem, start = coalescing_pairs_problem()
    density = np.linspace(0.0, 400.0, 41)  # V = 1 m/s: q = density / 2
    warn_once = WarnOnce()  # a run's tracker's
    # the sweep's summary is trace_branches' (model.flutter), each step's the tracker's
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model"):
        for _ in range(3):  # a run's tracker repeats its analysis at every prediction
            trace_branches(eigenproblem, np.ones(41), density, start, warn_once=warn_once)
    records = [r for r in caplog.records if r.name == "flutterscope.model.flutter"]
    warnings = [r for r in records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1
    # each coalescence sits on a grid point (density 2 q): the step into it and the step
    # out of it are ambiguous
    ambiguous = 2 * len(pairs)
    assert (f"stayed ambiguous at {ambiguous} step(s) of a {density.size}-point sweep, each "
            f"halved {MAX_STEP_HALVINGS} times (the first at velocity 1 m/s, density "
            ) in warnings[0].getMessage()
    summaries = [r for r in records if "stayed ambiguous" in r.getMessage()]
    assert [r.levelno for r in summaries] == [logging.WARNING, logging.DEBUG, logging.DEBUG]
    steps = [r for r in caplog.records if r.getMessage().startswith("mode tracking ambiguous")]
    assert {r.name for r in steps} == {"flutterscope.model.tracking"}
    assert len(steps) == 3 * ambiguous and all(r.levelno == logging.DEBUG for r in steps)
    # Each ambiguous step is at a coalescence: within one halved step of density 2 q.
    finest = (density[1] - density[0]) / 2**MAX_STEP_HALVINGS
    for record in steps:
        at = record.args[2]
        assert min(abs(at - 2 * q) for _, _, q in pairs) <= finest + 1e-9
    caplog.clear()
    # an unrelated analysis (its own WarnOnce, by default) warns again
    with caplog.at_level(logging.DEBUG, logger="flutterscope.model.flutter"):
        trace_branches(eigenproblem, np.ones(41), density, start)
    assert sum(r.levelno >= logging.WARNING for r in caplog.records) == 1


@pytest.mark.parametrize("round_off", [1e-17, 0.0, -1e-17])
def test_an_undamped_branch_that_loses_damping_at_once_flutters_at_zero(round_off):
    # One mode, M = K = 1, D = round_off, and 'aerodynamics' that are pure negative damping
    # -qd c q': unstable at any air at all (a force of the wrong sign on an undamped
    # structure). Whatever sign round-off gives zeta at qd = 0, flutter is at 0 Pa; the same
    # with positive damping has none.
    from flutterscope.model.eigenproblems import quadratic_eigenproblem
    from flutterscope.model.flutter import trace_branches

    def eigenproblem(sign):
        def solve(velocity, density):
            load = 0.5 * density * velocity**2
            return quadratic_eigenproblem(np.eye(1), np.array([[round_off - sign * load]]),
                                          np.eye(1))
        return solve

    density = np.linspace(0.0, 2.0, 11)
    start = np.array([1j])
    unstable = trace_branches(eigenproblem(1.0), np.ones(11), density, start).flutter
    assert unstable is not None
    assert (unstable.dynamic_pressure, unstable.density, unstable.mode) == (0.0, 0.0, 0)
    assert unstable.frequency == pytest.approx(1.0)
    assert trace_branches(eigenproblem(-1.0), np.ones(11), density, start).flutter is None


def jones_problem():
    """Jones' typical section with its two lag states (real lag roots among the roots)."""
    from tests.reference_systems import typical_section

    section = typical_section()
    eigenproblem = statespace_eigenproblem(section.mass, section.damping, section.stiffness,
                                           section.aerodynamics, section.reference_length)
    return eigenproblem, structural_eigenvalues(section.mass, section.damping,
                                                section.stiffness)


@pytest.mark.parametrize("problem", [jones_problem, coalescing_pairs_problem])
def test_a_batch_gives_each_condition_the_roots_it_gives_alone(problem):
    eigenproblem, _ = problem()
    velocity = np.linspace(0.5, 3.0, 7)
    density = np.linspace(0.0, 40.0, 7)
    eigenvalues, shapes = eigenproblem.batch(velocity, density)
    assert eigenvalues.shape[0] == shapes.shape[0] == 7
    for point, (v, rho) in enumerate(zip(velocity, density, strict=True)):
        alone_eigenvalues, alone_shapes = eigenproblem(v, rho)
        np.testing.assert_array_equal(eigenvalues[point], alone_eigenvalues)
        np.testing.assert_array_equal(shapes[point], alone_shapes)
    with pytest.raises(ValueError, match=r"velocity, density: expected .*velocity > 0"):
        eigenproblem.batch(np.array([1.0, 0.0]), np.array([1.0, 1.0]))


def test_roots_alone_and_their_null_vector_shapes_are_the_eigenvectors_of_the_state_space():
    # A 2-mode sweep takes its roots without eigenvectors and each root's shape as the null
    # vector of its characteristic matrix: against the state space's own eig (another
    # method), the same roots and, up to a phase, the same q parts of the eigenvectors.
    eigenproblem, _ = jones_problem()
    velocity = np.full(7, 1.5)
    density = np.linspace(0.0, 40.0, 7)
    roots = eigenproblem.batch_roots(velocity, density)
    shapes = eigenproblem.displacement_shapes(velocity, density, roots)
    eigenvalues, vectors = eigenproblem.batch(velocity, density)
    for point in range(7):
        order = [int(np.argmin(np.abs(eigenvalues[point] - root))) for root in roots[point]]
        np.testing.assert_allclose(roots[point], eigenvalues[point, order], rtol=1e-12)
        # (eig's eigenvectors have unit norm: a q part of norm 0 is a lag state that moves
        # no coordinate, e.g. every lag root at qd = 0; its direction is round-off)
        moving = np.linalg.norm(vectors[point][:, order], axis=0) > 1e-3
        reference = vectors[point][:, order][:, moving]
        reference /= np.linalg.norm(reference, axis=0)
        np.testing.assert_allclose(
            np.abs(np.sum(reference.conj() * shapes[point][:, moving], axis=0)), 1.0, rtol=0,
            atol=1e-10)
        assert np.count_nonzero(moving) >= 4  # the structural pair and coupled lag roots
        # A zero shape only where eig's q part is 0 or a rounding: a root on a pole, or
        # within 2 eps of it (a lag's combination that Jones' rank-one lag matrices leave
        # uncoupled, at any qd), never a coupled lag root
        zero = (shapes[point] == 0).all(axis=0)
        assert (np.linalg.norm(vectors[point][:, order][:, zero], axis=0) < 1e-12).all()
        if density[point] == 0:  # every lag root on its pole: eig's q parts exactly 0
            assert np.count_nonzero(~moving) == 4
            assert zero[~moving].all()
    # At qd = 0 at any velocity, also where p = s b/V misses the pole by a rounding
    velocities = np.linspace(0.1, 30.0, 201)
    still = np.zeros_like(velocities)
    roots = eigenproblem.batch_roots(velocities, still)
    shapes = eigenproblem.displacement_shapes(velocities, still, roots)
    lag = roots.imag == 0
    assert np.count_nonzero(lag) == 4 * len(velocities)
    assert (np.swapaxes(shapes, 1, 2)[lag] == 0).all()
    # a state matrix that is not diagonal, or more than 2 modes: no roots alone
    from tests.reference_systems import typical_section

    section = typical_section()
    aerodynamics = section.aerodynamics
    coupled = statespace_eigenproblem(
        section.mass, section.damping, section.stiffness,
        RationalAerodynamics(aerodynamics.q0, aerodynamics.q1, aerodynamics.q2,
                             aerodynamics.state_matrix + 1e-3 * np.ones_like(
                                 aerodynamics.state_matrix),
                             aerodynamics.input_matrix, aerodynamics.output_matrix),
        section.reference_length)
    assert coupled.batch_roots(velocity, density) is None
    assert coalescing_pairs_problem()[0].batch_roots(velocity, density) is None


@pytest.mark.parametrize("problem, top", [(jones_problem, 3.0), (coalescing_pairs_problem,
                                                                 400.0)])
def test_steps_confirmed_at_once_are_the_steps_taken_one_by_one(problem, top):
    # The reference is the step-by-step continuation (one advance per point, from the
    # previous state): the vectorized confirmation must give the same branches exactly,
    # also where steps are ambiguous and halved (the coalescing pairs, at every 10th point).
    from flutterscope.model.tracking import BranchTracker

    eigenproblem, start = problem()
    density = np.linspace(0.0, top, 41)
    velocity = np.ones(41)
    tracker = BranchTracker(eigenproblem, len(start), frozenset())
    candidates = tracker.solve_all(velocity, density)
    first = tracker.initial(1.0, np.zeros(0), start, candidates.part(0, 1))
    at_once = tracker.advance_all(first, velocity[1:], density[1:], candidates.part(1, 41))
    one_by_one = [first]
    for index in range(1, 41):
        one_by_one.append(tracker.advance(one_by_one[-1], velocity[index], density[index]))
    assert len(at_once) == 40
    for state, reference in zip(at_once, one_by_one[1:], strict=True):
        np.testing.assert_array_equal(state.eigenvalue, reference.eigenvalue)
        np.testing.assert_array_equal(state.slope, reference.slope)
    # and a plain closure (no batch: solved point by point) tracks the same diagram
    batched = trace_branches(eigenproblem, velocity, density, start)
    plain = trace_branches(lambda v, rho: eigenproblem(v, rho), velocity, density, start)
    np.testing.assert_array_equal(batched.eigenvalue, plain.eigenvalue)
    assert batched.flutter == plain.flutter


def test_the_lowest_of_two_branches_crossing_in_different_intervals_is_the_flutter_point():
    # Two independent coalescence blocks (the closed form above), the second with 1.5 times
    # the stiffness and twice the coupling: each block flutters at its own dynamic pressure,
    # the second's lower. Only the lowest interval's crossing need be located; the answer
    # is the second block's exact point, on its branch.
    def exact(k1, k2, s1, s2):
        omega_squared = (C1 * k2 + C2 * k1) / (C1 + C2)
        q_squared = (C1 * C2 * omega_squared - (k1 - omega_squared) * (k2 - omega_squared)) / (
            s1 * s2)
        return float(np.sqrt(q_squared)), float(np.sqrt(omega_squared))

    blocks = [(K1, K2, S1, S2), (1.5 * K1, 1.5 * K2, 2 * S1, 2 * S2)]
    mass = np.eye(4)
    damping = np.diag([C1, C2, C1, C2])
    stiffness = np.diag([k for k1, k2, _, _ in blocks for k in (k1, k2)])
    q0 = scipy.linalg.block_diag(*[np.array([[0.0, s1], [-s2, 0.0]])
                                   for _, _, s1, s2 in blocks])
    eigenproblem = statespace_eigenproblem(mass, damping, stiffness, quasi_static(q0), 1.0)
    start = structural_eigenvalues(mass, damping, stiffness)
    (first, _), (second, frequency) = (exact(*block) for block in blocks)
    assert second < 0.8 * first  # different grid intervals below
    density = np.linspace(0.0, 2.5 * first, 26)
    diagram = trace_branches(eigenproblem, np.ones(26), density, start, relative_tolerance=1e-8)
    assert diagram.flutter.dynamic_pressure == pytest.approx(second, rel=1e-8)
    assert diagram.flutter.frequency == pytest.approx(frequency, rel=1e-8)
    # both blocks' branches cross on the grid; the flutter mode is the one that crosses first
    unstable = np.any(diagram.damping_ratio < 0, axis=0)
    assert np.count_nonzero(unstable) == 2
    crossing = np.where(unstable, np.argmax(diagram.damping_ratio < 0, axis=0), 99)
    assert diagram.flutter.mode == int(np.argmin(crossing))


def damped_jones_problem():
    """:func:`jones_problem` with 2 % structural damping: it flutters at a positive load."""
    from tests.reference_systems import typical_section

    section = typical_section(structural_damping_ratio=0.02)
    eigenproblem = statespace_eigenproblem(section.mass, section.damping, section.stiffness,
                                           section.aerodynamics, section.reference_length)
    return eigenproblem, structural_eigenvalues(section.mass, section.damping,
                                                section.stiffness)


def test_pressure_derivative_of_every_root_matches_central_differences():
    eigenproblem, _ = damped_jones_problem()
    velocity, density = 2.0, 1.0
    eigenvalues, shapes, derivative = eigenproblem.with_pressure_derivative(velocity, density)
    alone_eigenvalues, alone_shapes = eigenproblem(velocity, density)
    np.testing.assert_array_equal(eigenvalues, alone_eigenvalues)
    np.testing.assert_array_equal(shapes, alone_shapes)
    step = 1e-6 * density
    plus, minus = (eigenproblem(velocity, density + sign * step)[0] for sign in (1, -1))
    # The structural roots (the lag roots, one per mode and lag, are repeated: no derivative)
    oscillatory = eigenvalues.imag != 0
    assert np.count_nonzero(oscillatory) == 4
    for index in np.flatnonzero(oscillatory):
        root, found = eigenvalues[index], derivative(int(index))
        central = (plus[np.argmin(np.abs(plus - root))] - minus[np.argmin(np.abs(minus - root))]
                   ) / (2 * step * 0.5 * velocity**2)
        assert abs(found - central) <= 1e-6 * abs(found)


def test_newton_flutter_point_of_a_density_sweep_matches_closed_form_to_1e_10():
    eigenproblem, start = coalescence_problem()
    diagram = trace_branches(eigenproblem, np.full(17, 150.0), np.linspace(0.0, 0.01, 17),
                             start, relative_tolerance=1e-10, newton=True)
    exact, frequency = exact_flutter()
    assert diagram.flutter.dynamic_pressure == pytest.approx(exact, rel=1e-10)
    assert diagram.flutter.frequency == pytest.approx(frequency, rel=1e-10)
    assert abs(diagram.flutter.eigenvalue - 1j * frequency) <= 1e-10 * frequency


def test_newton_flutter_point_of_lagged_aerodynamics_is_brents_on_the_same_branch():
    # Jones' section with lag states (a velocity-dependent Q(p)), the same tracked branch
    # searched by Brent's method.
    eigenproblem, start = damped_jones_problem()
    velocity, density = np.full(21, 2.0), np.linspace(0.0, 2.0, 21)
    newton = trace_branches(eigenproblem, velocity, density, start, relative_tolerance=1e-10,
                            newton=True)
    brent = trace_branches(eigenproblem, velocity, density, start, relative_tolerance=1e-10)
    assert newton.flutter is not None and brent.flutter is not None
    assert 0.1 < newton.flutter.dynamic_pressure < 3.9  # inside the sweep, not at its ends
    assert newton.flutter.mode == brent.flutter.mode
    assert newton.flutter.dynamic_pressure == pytest.approx(brent.flutter.dynamic_pressure,
                                                            rel=1e-9)
    assert newton.flutter.frequency == pytest.approx(brent.flutter.frequency, rel=1e-9)


class _LosingRoot:
    """One mode whose eigenproblem loses its root with Im >= 0 from density 2 kg/m^3 on."""

    @staticmethod
    def roots(density: float) -> np.ndarray:
        return (np.array([-0.1 + 2j, -0.1 - 2j]) if density < 2.0
                else np.array([-0.1 - 2j, -0.2 - 1j]))

    def __call__(self, velocity, density):
        return self.roots(density), np.ones((1, 2), dtype=complex)


class _BatchLosingRoot(_LosingRoot):
    def batch(self, velocity, density):
        return (np.array([self.roots(rho) for rho in density]),
                np.ones((len(density), 1, 2), dtype=complex))


@pytest.mark.parametrize("eigenproblem", [_LosingRoot(), _BatchLosingRoot()])
def test_too_few_candidate_roots_stop_the_sweep_naming_the_first_such_condition(eigenproblem):
    # One point at a time or the whole sweep in one batch: the same one line
    with pytest.raises(ValueError, match=r"^eigenproblem returned 0 roots with Im >= 0 at "
                                         r"velocity 1\.0, density 2\.0; expected at least 1$"):
        trace_branches(eigenproblem, np.ones(5), np.arange(5.0), np.array([-0.1 + 2j]))


@pytest.mark.parametrize("eigenvalue", [-0.1 + 2j, 0.3 - 1.5j, 1e-3 + 40j, -5.0 + 1e-8j, 0j,
                                        -2.0 + 0j, 0.5 + 0j])
def test_the_searches_scalar_damping_ratio_and_its_change_are_the_array_versions(eigenvalue):
    # The flutter search's plain-float copies against statespace's array functions, also at
    # lambda = 0 (zeta and its change taken as 0) and at real roots
    change = 0.7 - 0.2j
    assert abs(_damping_ratio(eigenvalue)
               - float(modal_properties(np.array([eigenvalue]))[1][0])) <= 1e-15
    scale = abs(change) / abs(eigenvalue) if eigenvalue != 0 else 1.0  # |d zeta| at most
    array = float(damping_ratio_derivative(np.array([eigenvalue]), np.array([change]))[0])
    assert abs(_damping_ratio_change(eigenvalue, change) - array) <= 1e-15 * scale
    if eigenvalue.imag == 0:  # both weights (of Re and Im of the change) vanish: exactly 0
        assert _damping_ratio_change(eigenvalue, change) == array == 0.0


def lag_divergence_problem():
    """One mode ``q'' + 0.1 q' + 4 q = qd Q(s b / V) q``, ``b = 1`` m, with no aerodynamic
    stiffness but a lag, ``Q(p) = 0.5 / (p + 0.5)``: ``Q(0) = 1``. The constant term of
    the characteristic polynomial is ``0.5 (4 - qd Q(0))``, so a real root crosses zero at
    ``qd = 4`` Pa exactly, and it is the lag root: the mode's own pair stays oscillatory
    (its stiffness is still 4 there) and stable."""
    aerodynamics = RationalAerodynamics(
        q0=np.zeros((1, 1)), q1=np.zeros((1, 1)), q2=np.zeros((1, 1)),
        state_matrix=np.array([[-0.5]]), input_matrix=np.array([[1.0]]),
        output_matrix=np.array([[0.5]]),
    )
    mass, damping, stiffness = np.eye(1), np.array([[0.1]]), np.array([[4.0]])
    return (statespace_eigenproblem(mass, damping, stiffness, aerodynamics, 1.0),
            structural_eigenvalues(mass, damping, stiffness))


def test_a_lag_root_that_crosses_zero_is_divergence_at_the_exact_pressure():
    eigenproblem, start = lag_divergence_problem()
    velocity = np.full(30, 2.0)
    density = np.linspace(0.0, 4.0, 30)  # qd = 2 rho: 0 .. 8 Pa
    diagram = trace_branches(eigenproblem, velocity, density, start)
    divergence = diagram.flutter
    assert divergence.kind == "divergence"
    assert divergence.dynamic_pressure == pytest.approx(4.0, rel=1e-4)
    assert divergence.frequency == 0.0 and divergence.mode == 0
    # The tracked branch is untouched, and stable all along: without the search, nothing.
    tracked_only = trace_branches(eigenproblem, velocity, density, start,
                                  divergence="off")
    assert tracked_only.flutter is None
    np.testing.assert_array_equal(diagram.eigenvalue, tracked_only.eigenvalue)
    assert (diagram.damping_ratio > 0).all()


def test_divergence_found_one_condition_at_a_time_is_the_batchs():
    # An eigenproblem without batch (p-k's kind) has its roots recorded as it is solved.
    eigenproblem, start = lag_divergence_problem()
    velocity, density = np.full(30, 2.0), np.linspace(0.0, 4.0, 30)
    one_by_one = trace_branches(lambda v, rho: eigenproblem(v, rho), velocity, density, start)
    batch = trace_branches(eigenproblem, velocity, density, start)
    assert one_by_one.flutter.kind == "divergence"
    assert one_by_one.flutter.dynamic_pressure == pytest.approx(
        batch.flutter.dynamic_pressure, rel=1e-4)


def test_divergence_before_the_tracked_flutter_point_is_reported_with_a_warning(caplog):
    # Hodges & Pierce's section with the elastic axis at a = 0.2: the Roger fit's state
    # space has a real root that goes unstable before its pitch branch flutters. Its zero
    # crossing is where K - qd Q(0) is singular, Q(0) = Q0 - C A^-1 B of the fit (the fit's
    # own exact divergence), and the quasi-steady q_D = K_theta / (2 pi 2b b (1/2 + a))
    # (tests/test_model_pk.py) to the fit's accuracy at k -> 0.
    from flutterscope.files.cases import build_case
    from flutterscope.model.sweep import fit_table

    model = build_case("typical-section", {"a": 0.2, "e": 0.1})
    aerodynamics = fit_table(model).aerodynamics
    eigenproblem = statespace_eigenproblem(model.mass, model.damping, model.stiffness,
                                           aerodynamics, model.reference_length)
    start = structural_eigenvalues(model.mass, model.damping, model.stiffness)
    velocity = np.linspace(0.2, 4.0, 40)
    density = np.full(40, model.density)
    with caplog.at_level(logging.WARNING, logger="flutterscope.model.flutter"):
        diagram = trace_branches(eigenproblem, velocity, density, start)
    tracked_only = trace_branches(eigenproblem, velocity, density, start,
                                  divergence="off")
    steady = (aerodynamics.q0 - aerodynamics.output_matrix
              @ np.linalg.solve(aerodynamics.state_matrix, aerodynamics.input_matrix))
    singular = scipy.linalg.eigvals(model.stiffness, steady)
    exact = min(value.real for value in singular if value.imag == 0 and value.real > 0)
    divergence = diagram.flutter
    assert divergence.kind == "divergence" and divergence.frequency == 0.0
    assert divergence.dynamic_pressure == pytest.approx(exact, rel=1e-4)
    assert divergence.dynamic_pressure == pytest.approx(0.24 / (2 * np.pi * 2 * 0.7), rel=2e-3)
    # The tracked pitch branch still flutters later, with the same numbers as without.
    assert tracked_only.flutter.kind == "flutter"
    assert tracked_only.flutter.dynamic_pressure > 1.1 * divergence.dynamic_pressure
    np.testing.assert_array_equal(diagram.eigenvalue, tracked_only.eigenvalue)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "static divergence" in warnings[0]


def _jones_section_statespace(sign: float = 1.0):
    """The Jones typical section (undamped structure) and its exact Roger state space; with
    ``sign`` -1 the aerodynamic force of the wrong sign."""
    import dataclasses

    from flutterscope.files.cases import build_case
    from flutterscope.model.rfa import fit_roger

    model = build_case("typical-section", {"theodorsen": "jones"})
    aerodynamics = fit_roger(model.gaf, lags=np.array([0.0455, 0.3])).aerodynamics
    aerodynamics = dataclasses.replace(
        aerodynamics, q0=sign * aerodynamics.q0, q1=sign * aerodynamics.q1,
        q2=sign * aerodynamics.q2, output_matrix=sign * aerodynamics.output_matrix)
    return (model, statespace_eigenproblem(model.mass, model.damping, model.stiffness,
                                           aerodynamics, model.reference_length),
            structural_eigenvalues(model.mass, model.damping, model.stiffness))


@pytest.mark.parametrize("past", [1.05, 1.5, 3.0])
def test_a_first_sweep_point_past_flutter_still_locates_the_crossing(past):
    # The undamped section's pitch branch gains damping from no air on and loses it at
    # flutter: a coarse density sweep whose first point after no air is already past
    # flutter crosses inside that interval. It was taken for a branch that loses damping
    # at once, flutter at 0 Pa. The reference: the same sweep on a fine grid.
    model, eigenproblem, start = _jones_section_statespace()
    velocity = model.velocity
    fine = trace_branches(eigenproblem, np.full(81, velocity), np.linspace(0, 0.1, 81), start)
    density = np.array([0.0, past, 2 * past]) * fine.flutter.density
    coarse = trace_branches(eigenproblem, np.full(3, velocity), density, start)
    assert (coarse.flutter.kind, coarse.flutter.mode) == ("flutter", fine.flutter.mode)
    assert coarse.flutter.dynamic_pressure == pytest.approx(fine.flutter.dynamic_pressure,
                                                            rel=2e-4)


def test_an_undamped_branch_that_loses_damping_at_once_flutters_at_no_air():
    # A force of the wrong sign: every bit of air destabilizes the pitch branch.
    model, eigenproblem, start = _jones_section_statespace(sign=-1.0)
    density = np.linspace(0.0, 0.04, 21)
    diagram = trace_branches(eigenproblem, np.full(21, model.velocity), density, start)
    assert diagram.flutter.dynamic_pressure == 0.0
    assert diagram.damping_ratio[1, diagram.flutter.mode] < 0


def _changed(problem, factor: float):
    """The damped Jones section's eigenproblem with its structural stiffness scaled: a
    changed model whose flutter point moves (an identified model from one prediction to
    the next), and its flutter point traced over a whole density sweep (the reference)."""
    from tests.reference_systems import typical_section

    section = typical_section(structural_damping_ratio=0.02)
    eigenproblem = statespace_eigenproblem(section.mass, section.damping,
                                           factor * section.stiffness, section.aerodynamics,
                                           section.reference_length)
    start = structural_eigenvalues(section.mass, section.damping, factor * section.stiffness)
    traced = trace_branches(eigenproblem, np.full(41, 2.0), np.linspace(0.0, 2.0, 41), start,
                            relative_tolerance=1e-10, newton=True).flutter
    return eigenproblem, traced


@pytest.mark.parametrize("factor", [1.0, 1.01, 0.97])
def test_a_followed_flutter_point_is_the_traced_one_of_the_changed_model(factor):
    from flutterscope.model.crossings import follow_flutter

    _, earlier = _changed(damped_jones_problem, 1.0)
    eigenproblem, traced = _changed(damped_jones_problem, factor)
    assert abs(traced.dynamic_pressure / earlier.dynamic_pressure - 1) > 0.005 or factor == 1
    # from the earlier point, as a tracker knows it: its pressure, frequency and branch
    start = dataclasses.replace(earlier, eigenvalue=None)
    followed = follow_flutter(eigenproblem.with_pressure_derivative, 2.0, start, 1e-10)
    assert followed.mode == traced.mode == earlier.mode
    assert followed.dynamic_pressure == pytest.approx(traced.dynamic_pressure, rel=1e-9)
    assert followed.frequency == pytest.approx(traced.frequency, rel=1e-9)
    assert followed.density == pytest.approx(2 * followed.dynamic_pressure / 2.0**2, rel=1e-15)


def test_a_flutter_point_too_far_or_on_a_branch_that_gains_damping_is_not_followed():
    from flutterscope.model.crossings import follow_flutter

    eigenproblem, traced = _changed(damped_jones_problem, 1.0)
    derivative = eigenproblem.with_pressure_derivative
    far = dataclasses.replace(traced, dynamic_pressure=0.5 * traced.dynamic_pressure,
                              eigenvalue=None)
    assert follow_flutter(derivative, 2.0, far, 1e-10) is None  # a Newton step of > 25 %
    # the other branch (plunge, gaining damping with the load) near the flutter frequency
    roots = eigenproblem(2.0, traced.density)[0]
    other = roots[(roots.imag > 0) & (np.abs(roots - traced.eigenvalue) > 1e-6)]
    plunge = other[np.argmin(np.abs(other - traced.eigenvalue))]
    wrong = dataclasses.replace(traced, eigenvalue=complex(plunge))
    assert follow_flutter(derivative, 2.0, wrong, 1e-10) is None
