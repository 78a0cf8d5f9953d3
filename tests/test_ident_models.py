"""Estimators on the exactly simulated Jones typical section (the acceptance data)."""

import copy
import dataclasses

import numpy as np
import pytest
import scipy.integrate
from flutterscope.ident.closedloop import fir_eigenproblem
from flutterscope.ident.data import Samples
from flutterscope.ident.identifiability import FREE_DECAY, UNDER_EXCITED
from flutterscope.ident.mimo import CoupledMimo, MimoModel
from flutterscope.ident.prediction import predict
from flutterscope.ident.rational import RationalModel
from flutterscope.ident.regressors import (
    build_regressors,
    cubic_hold_weights,
    first_order_hold_weights,
)
from flutterscope.ident.rls import RecursiveLeastSquares, batch_least_squares
from flutterscope.model.statespace import RationalAerodynamics

from tests.reference_systems import (
    JONES_LAGS,
    acceptance_run,
    add_noise,
    free_decay,
    random_excitation,
    samples_of,
    simulate,
    typical_section,
    white_force_response,
)


@pytest.fixture(scope="module")
def jones():
    """Jones section at 50 % of its exact flutter dynamic pressure, 40 samples per period."""
    run = acceptance_run()
    return {
        "section": run.section,
        "flutter": run.flutter,
        "run_pressure": run.run_pressure,
        "dt": run.dt,
        "n_three_periods": run.n_samples(3),
        "condition": run.condition,
        "grid": np.linspace(0.0, 1.5 * run.flutter, 16),
    }


def excited(jones, n_samples, seeds):
    rng = np.random.default_rng(seeds)
    return white_force_response(jones["section"], jones["run_pressure"], jones["dt"], rng, 1,
                                n_samples)


def three_periods_of_free_decay(jones):
    return free_decay(jones["section"], jones["run_pressure"], jones["dt"],
                      jones["n_three_periods"])


def flutter_error(model, jones, samples):
    model.fit(samples, jones["condition"])
    prediction = predict(model, jones["condition"], jones["grid"], uncertainty=False)
    return prediction.flutter_dynamic_pressure / jones["flutter"] - 1


def test_rational_model_with_the_sections_lags_predicts_flutter_within_0p02_percent(jones):
    # The model structure contains the truth: only the cubic hold of q' between samples is
    # approximate (the first-order hold's O(dt^2) error was ~0.06 % here), and the flutter
    # point is bracketed to 1e-4.
    for seed in range(3):
        signals = excited(jones, jones["n_three_periods"], seed)
        model = RationalModel(lags=tuple(JONES_LAGS))
        assert abs(flutter_error(model, jones, samples_of(signals, jones["dt"]))) < 2e-4


def test_cubic_hold_step_integrates_a_cubic_input_exactly():
    # Reference: adaptive quadrature of y(dt) = int_0^dt e^{-rate (dt - t)} u(t) dt.
    rate, dt = 0.7, 0.13
    u = np.polynomial.Polynomial([1.0, -2.0, 5.0, 3.0])
    slope = u.deriv()
    exact = scipy.integrate.quad(lambda t: np.exp(-rate * (dt - t)) * u(t), 0, dt,
                                 epsabs=1e-15)[0]
    decay, now, following, slope_now, slope_next = cubic_hold_weights(rate, dt)
    step = now * u(0) + following * u(dt) + slope_now * slope(0) + slope_next * slope(dt)
    assert abs(step - exact) < 1e-14 * abs(exact)
    assert decay == pytest.approx(np.exp(-rate * dt), rel=1e-14)
    # On a linear input (slope (u1 - u0) / dt at both ends) it is the first-order hold.
    u0, u1 = 0.4, -1.1
    _, hold_now, hold_next = first_order_hold_weights(rate, dt)
    linear = now * u0 + following * u1 + (slope_now + slope_next) * (u1 - u0) / dt
    assert linear == pytest.approx(hold_now * u0 + hold_next * u1, rel=1e-12)


def test_rational_model_fixed_generic_lags_predict_flutter_within_half_percent_noise_free(
    jones,
):
    # Three periods of the slowest mode, no noise. The generic lags (0.05, 0.2, 0.6) do not
    # contain Jones' (0.0455, 0.3): the error depends on the excitation realization, so the
    # median over realizations is pinned (BENCHMARKS.md gives the spread; the default
    # estimates the lags instead, tests/test_ident_lags.py).
    errors = [
        flutter_error(RationalModel(lags=(0.05, 0.2, 0.6), estimate_lags=False), jones,
                      samples_of(excited(jones, jones["n_three_periods"], seed), jones["dt"]))
        for seed in range(7)
    ]
    assert np.median(np.abs(errors)) < 5e-3


def test_a_drift_term_removes_the_bias_of_a_force_the_motion_does_not_explain(jones):
    # A flow solver's mean force drifts: here a constant plus a linear drift per mode (20 %
    # and 20 % more of the force's RMS), felt by the structure and added to the published
    # force. Reference: the section's exact flutter point (the drift changes no eigenvalue).
    n_samples = 2 * jones["n_three_periods"]
    for seed in range(2):
        rng = np.random.default_rng(seed)
        forcing = random_excitation(rng, 1, n_samples, 2,
                                    0.01 * np.diag(jones["section"].stiffness))
        clean = simulate(jones["section"], jones["run_pressure"], jones["dt"], forcing)
        rms = np.sqrt(np.mean(clean["force"][0] ** 2, axis=0))
        drift = (0.2 + 0.2 * np.linspace(0.0, 1.0, n_samples))[:, None] * rms
        signals = simulate(jones["section"], jones["run_pressure"], jones["dt"],
                           forcing + drift)
        signals["force"] = signals["force"] + drift
        samples = samples_of(signals, jones["dt"])
        fixed = {"lags": tuple(JONES_LAGS), "estimate_lags": False}
        assert abs(flutter_error(RationalModel(**fixed), jones, samples)) > 0.01
        assert abs(flutter_error(RationalModel(drift_terms=2, **fixed), jones, samples)) < 2e-4
        # the lag roots estimated with the drift: Jones' own, the flutter point exact
        model = RationalModel(drift_terms=2)
        assert abs(flutter_error(model, jones, samples)) < 2e-4
        np.testing.assert_allclose(model.lags_[:2], JONES_LAGS, rtol=1e-3)
        # left out of the prediction, the drift's coefficients are the disturbance's
        constant = model.coefficients_[:, -2] * jones["run_pressure"]
        np.testing.assert_allclose(constant, 0.2 * rms, rtol=1e-3)
        # instrumental variables: the drift instruments itself, the answer the same
        instrumented = RationalModel(drift_terms=2, regression="instrumental_variables")
        assert abs(flutter_error(instrumented, jones, samples)) < 2e-4


def test_identified_roger_coefficients_match_the_section_when_the_lags_do(jones):
    signals = excited(jones, 4 * jones["n_three_periods"], 11)
    model = RationalModel(lags=tuple(JONES_LAGS)).fit(samples_of(signals, jones["dt"]),
                                                       jones["condition"])
    identified = RationalAerodynamics.from_roger(model.roger_coefficients_, JONES_LAGS)
    reduced_frequency = np.array([0.1, 0.3, 0.6])
    exact = jones["section"].aerodynamics.evaluate(1j * reduced_frequency)
    found = identified.evaluate(1j * reduced_frequency)
    # The first-order hold of q' in the lag filters errs by O((omega dt)^2) ~ 1e-3 here.
    assert np.max(np.abs(found - exact)) < 5e-3 * np.max(np.abs(exact))


def test_feeding_samples_one_by_one_gives_the_offline_replay_bit_for_bit(jones):
    # The service and the offline analysis feed the same samples through update in
    # different blocks; the lag estimates (default) run at the same sample counts.
    samples = samples_of(add_noise(excited(jones, 300, 5), 0.01, np.random.default_rng(0)),
                         jones["dt"])
    for make in (
        RationalModel,
        lambda: RationalModel(prefilter_cutoff=1.7),
        lambda: RationalModel(estimate_lags=False),
        lambda: RationalModel(regression="instrumental_variables"),
        lambda: MimoModel(order=3, autoregressive=1),
    ):
        offline = make().reset(jones["condition"]).update(samples)
        online = make().reset(jones["condition"])
        for index in range(samples.n_samples):
            online.update(samples[index : index + 1])
        np.testing.assert_array_equal(online.coefficients_, offline.coefficients_)
        np.testing.assert_array_equal(online.rls_.sqrt_covariance_,
                                      offline.rls_.sqrt_covariance_)


@pytest.mark.parametrize(
    "make",
    [
        lambda: RationalModel(lags=(0.05, 0.2, 0.6), estimate_lags=False),
        lambda: RationalModel(lags=(0.05, 0.2, 0.6), estimate_lags=False,
                              forgetting_factor=0.999),
        lambda: RationalModel(lags=(0.05, 0.3), estimate_lags=False, use_acceleration=False),
        lambda: MimoModel(order=4, autoregressive=2),
        lambda: CoupledMimo(lag=2),
    ],
)
def test_the_block_fit_equals_potter_per_sample_and_batch_least_squares(jones, make):
    # The estimators take their rows into blocks (one QR of the information factor each);
    # Potter's RLS fed the same rows one by one, and batch least squares (SVD) with the
    # same ridge, are the references. Fed in chunks of uneven length, as the service does.
    # With 1 % noise every model is identifiable (noise-free, the FIR models' lags are
    # collinear: coefficients the ridge sets, to 1e-9 by either path, and not used).
    samples = samples_of(add_noise(excited(jones, 2000, 21), 0.01, np.random.default_rng(21)),
                         jones["dt"])
    model = make().reset(jones["condition"])
    for start in range(0, 2000, 173):
        model.update(samples[start : start + 173])
    assert model.identifiable_, model.reason_
    rls = model.rls_
    regressors, targets = build_regressors(copy.deepcopy(model.regressor_), samples)
    potter = RecursiveLeastSquares(n_parameters=rls.n_parameters, n_outputs=rls.n_outputs,
                                   forgetting_factor=rls.forgetting_factor,
                                   prior_information=rls.prior_information)
    for regressor, target in zip(regressors, targets, strict=True):
        potter.update(regressor, target)
    batch = batch_least_squares(regressors, targets, forgetting_factor=rls.forgetting_factor,
                                ridge=rls.prior_information)
    scale = np.max(np.abs(batch))
    assert np.max(np.abs(model.coefficients_ - potter.coefficients_)) < 1e-10 * scale
    assert np.max(np.abs(model.coefficients_ - batch)) < 1e-10 * scale
    for name in ("residual_cost_", "covariance_"):
        found, expected = getattr(rls, name), getattr(potter, name)
        assert np.max(np.abs(found - expected)) < 1e-10 * np.max(np.abs(expected)), name
    assert rls.n_samples_seen_ == potter.n_samples_seen_ == len(targets)


@pytest.mark.parametrize(
    "model",
    [
        RationalModel(),
        RationalModel(use_acceleration=False),
        MimoModel(order=2),
        MimoModel(order=4),
        MimoModel(order=4, autoregressive=2),
    ],
    ids=["rational", "rational-no-qddot", "mimo-2", "mimo-4", "mimo*-4-2"],
)
def test_free_decay_is_flagged_not_identifiable_and_predicts_nothing(jones, model):
    model.fit(samples_of(three_periods_of_free_decay(jones), jones["dt"]), jones["condition"])
    assert not model.identifiable_
    assert "numerically singular" in model.reason_
    prediction = predict(model, jones["condition"], jones["grid"])
    assert not prediction.identifiable
    assert prediction.flutter_dynamic_pressure is None and prediction.damping_ratio is None


def test_free_decay_is_named_as_the_cause_when_the_samples_obey_no_integrator_relation(jones):
    # exact (matrix exponential) samples: no trapezoidal relation between q and q'
    model = MimoModel(order=4)
    model.fit(samples_of(three_periods_of_free_decay(jones), jones["dt"]), jones["condition"])
    assert ("free decay without an excitation independent of the aerodynamic feedback "
            "cannot separate aerodynamic from structural forces") in model.reason_
    # and the message names both fixes
    assert "excitation" in model.reason_.split("forces;")[1]
    assert "--motion multisine" in model.reason_


def test_a_forced_run_with_few_samples_yet_is_not_called_free_decay(jones):
    # Forced from the first step: its first rows are singular only because they are few
    # (15-21 samples for 12 regressors here), and the reason says so; the same model on
    # three periods of free decay (239 samples, 20 per regressor) is still free decay.
    signals = excited(jones, 60, 5)
    reasons = {}
    for n_samples in range(13, 60):
        model = RationalModel().fit(samples_of({name: values[:, :n_samples]
                                                for name, values in signals.items()},
                                               jones["dt"]), jones["condition"])
        reasons[n_samples] = model.reason_
    singular = [reason for reason in reasons.values() if "numerically singular" in reason]
    assert singular, "no singular start: the test means nothing"
    assert all("too few samples yet" in reason and "free decay" not in reason
               for reason in singular)
    assert reasons[59] == ""  # identifiable once there are more
    decay = RationalModel().fit(samples_of(three_periods_of_free_decay(jones), jones["dt"]),
                                jones["condition"])
    assert decay.reason_.endswith(FREE_DECAY) and "too few" not in decay.reason_


def test_the_samples_forcing_decides_between_too_few_samples_free_decay_and_under_excited(
        jones):
    # Samples that say whether they are forced (a tracker knows the excitation channel).
    decay = samples_of(three_periods_of_free_decay(jones), jones["dt"])  # 20 per regressor
    unforced = RationalModel().fit(dataclasses.replace(decay, forced=False), jones["condition"])
    assert unforced.forced_ is False
    assert unforced.reason_.endswith("the samples carry no excitation (absent or zero): "
                                     + FREE_DECAY)
    # forced at the start only (an impulse), free decay after: forced, but not in every
    # direction, and not for want of samples
    start, rest = decay[0:1], decay[1:decay.n_samples]
    impulse = RationalModel().reset(jones["condition"])
    impulse.update(dataclasses.replace(start, forced=True))
    impulse.update(dataclasses.replace(rest, forced=False))
    assert impulse.forced_ is True and impulse.reason_.endswith(UNDER_EXCITED)
    # a run forced from its first step, few samples yet: said to be forced
    signals = excited(jones, 60, 5)
    early = samples_of({name: values[:, :16] for name, values in signals.items()}, jones["dt"])
    forced = RationalModel().fit(dataclasses.replace(early, forced=True), jones["condition"])
    assert "numerically singular" in forced.reason_
    assert ("the run is forced (a non-zero excitation or a prescribed motion), but too few "
            "samples yet (16 for 12 regressors") in forced.reason_


def test_a_forced_run_shorter_than_two_slowest_periods_is_called_short_not_under_excited(
        jones):
    # The impulse run above (forced at its start, free decay after: 239 samples, 2.75
    # periods of the slowest mode) is under-excited; the same samples under a structure 25
    # times heavier (every period 5 times longer) are 0.55 periods: the reason says the run
    # is too short, in periods of the slowest mode, and not that the forcing misses a
    # direction. The period is checked against the undamped structure's own eigenvalues.
    import scipy.linalg

    decay = samples_of(three_periods_of_free_decay(jones), jones["dt"])
    heavy = dataclasses.replace(jones["condition"], mass=25.0 * jones["condition"].mass)
    omega = np.sqrt(scipy.linalg.eigvals(heavy.stiffness, heavy.mass).real)
    period = 2 * np.pi / omega.min()
    length = decay.n_samples * jones["dt"]
    assert 0.5 * period < length < period  # the case the comment says
    model = RationalModel().reset(heavy)
    model.update(dataclasses.replace(decay[0:1], forced=True))
    model.update(dataclasses.replace(decay[1:decay.n_samples], forced=False))
    assert "numerically singular" in model.reason_
    assert UNDER_EXCITED not in model.reason_
    assert ("the run is forced (a non-zero excitation or a prescribed motion), but too "
            "short yet: its ") in model.reason_
    rows = model.n_samples_seen_ * jones["dt"]  # the regression rows (some start lags)
    assert f"are {rows / period:.2g} periods of its slowest structural mode " \
        f"({period:.3g} s), fewer than 2" in model.reason_, model.reason_


def test_the_fir_models_drop_the_q_lags_newmark_samples_tie_and_predict_the_exact_flutter():
    # Newmark's average acceleration gives q_k - q_{k-1} = dt/2 (q'_k + q'_{k-1}) exactly:
    # n_modes (N - 1) of the 2 n_modes N motion directions are never spanned, whatever the
    # random force on both modes does. Dropped, the rest identifies the same forces; the
    # prediction is checked against the simulated system's exact flutter point.
    from flutterscope.wire.convert import run_description

    from tests.service_runs import jones_run

    run = jones_run()
    _, _, q, qdot, force, qddot = run.arrays()
    condition = run_description(run.info).condition
    step = q[1:] - q[:-1] - 0.5 * condition.dt * (qdot[1:] + qdot[:-1])
    assert np.max(np.abs(step)) < 1e-6 * np.max(np.abs(q[1:] - q[:-1]))  # the premise
    samples = Samples(dt=condition.dt, q=q, qdot=qdot, force=force, qddot=qddot)
    exact = run.info.reference_flutter_dynamic_pressure
    for order, tolerance in ((2, 0.05), (4, 0.01)):
        model = MimoModel(order=order).fit(samples, condition)
        assert model.identifiable_, model.reason_
        assert model.regressor_.n_parameters == 2 * (order + 1)   # q' lags and q_k, by mode
        assert "q[k-1][0]" not in model.regressor_.names
        prediction = predict(model, condition, np.linspace(0.05, 2.0, 60) * exact)
        assert prediction.flutter_dynamic_pressure == pytest.approx(exact, rel=tolerance)


def test_samples_of_no_integrator_keep_every_lag_of_the_fir_model(jones):
    # the exact step of the section, 1 % noise (no trapezoidal relation between q and q')
    samples = samples_of(add_noise(excited(jones, jones["n_three_periods"], 1), 0.01,
                                   np.random.default_rng(1)), jones["dt"])
    model = MimoModel(order=4).fit(samples, jones["condition"])
    assert model.identifiable_
    assert model.regressor_.n_parameters == 2 * 2 * 4 and "q[k-3][1]" in model.regressor_.names


def test_free_decay_does_not_defeat_the_static_mimo0(jones):
    # 2 n_modes = 4 regressors against 8 states: the information stays regular; the
    # static model is merely biased (BENCHMARKS.md), not unidentifiable.
    samples = samples_of(three_periods_of_free_decay(jones), jones["dt"])
    model = MimoModel(order=1).fit(samples, jones["condition"])
    assert model.identifiable_
    assert model.identifiability_.rank == 4


def test_excited_models_are_identifiable_with_one_percent_noise(jones):
    samples = samples_of(add_noise(excited(jones, jones["n_three_periods"], 1), 0.01,
                                   np.random.default_rng(1)), jones["dt"])
    for model in (RationalModel(), MimoModel(order=1), MimoModel(order=4),
                  MimoModel(order=4, autoregressive=2)):
        assert model.fit(samples, jones["condition"]).identifiable_, model.reason_


def test_too_few_samples_is_not_identifiable_and_says_why(jones):
    samples = samples_of(excited(jones, 6, 2), jones["dt"])
    model = RationalModel().fit(samples, jones["condition"])
    assert not model.identifiable_
    assert "need more rows than regressors" in model.reason_


def test_fir_loop_with_zero_force_model_has_the_structures_own_roots(jones):
    condition = jones["condition"]
    coefficients = np.zeros((2, 2 * (2 * 3 + 1)))
    eigenvalues, _ = fir_eigenproblem(coefficients, 3, 1, condition)(1.0, 1.0)
    structural = jones["section"].structural_eigenvalues(0.0)
    for root in structural:
        assert np.min(np.abs(eigenvalues - root)) < 1e-10 * abs(root)


def test_mimo0_loop_of_quasi_steady_forces_converges_to_the_exact_roots():
    # f = q2 (A0 q + A1 (b/V) q') exactly: MIMO0 holds it; the first-order hold of f over a
    # step is the only error, second order in dt.
    quasi_steady = typical_section(jones=False)
    aerodynamics = dataclasses.replace(
        quasi_steady.aerodynamics, q2=np.zeros((2, 2))
    )  # no apparent mass: MIMO0 has no q'' term
    section = dataclasses.replace(quasi_steady, aerodynamics=aerodynamics)
    run_pressure = 0.5
    exact = section.structural_eigenvalues(run_pressure)
    errors = []
    for dt in (0.02, 0.01):
        condition = section.condition(run_pressure, dt)
        time_scale = section.reference_length / section.velocity
        coefficients = np.hstack([time_scale * aerodynamics.q1, aerodynamics.q0])
        model_roots, _ = fir_eigenproblem(coefficients, 1, 0, condition)(
            section.velocity, condition.density
        )
        errors.append(max(np.min(np.abs(model_roots - root)) / abs(root) for root in exact))
    assert errors[0] < 1e-3
    assert 3.0 < errors[0] / errors[1] < 5.0  # second order


def test_coupled_mimo_recovers_quasi_steady_modes_within_0p1_percent():
    section = typical_section(jones=False)  # no lag states: 2 n_modes states, eqs. 5-16 exact
    run_pressure = 0.5 * section.flutter_dynamic_pressure()
    exact = section.structural_eigenvalues(run_pressure)
    dt = 2 * np.pi / exact.imag.max() / 40
    signals = free_decay(section, run_pressure, dt, 400)
    model = CoupledMimo(lag=2).fit(samples_of(signals, dt), section.condition(run_pressure, dt))
    modes = model.current_modes()
    exact_frequency = exact.imag
    exact_damping = -exact.real / np.abs(exact)
    np.testing.assert_allclose(modes.frequency, exact_frequency, rtol=1e-3)
    np.testing.assert_allclose(modes.damping_ratio, exact_damping, rtol=1e-3)


def test_predict_refuses_a_coupled_model_and_a_different_run(jones):
    samples = samples_of(excited(jones, 200, 3), jones["dt"])
    coupled = CoupledMimo().fit(samples, jones["condition"])
    with pytest.raises(TypeError, match="current_modes"):
        predict(coupled, jones["condition"], jones["grid"])
    model = RationalModel().fit(samples, jones["condition"])
    other = jones["section"].condition(2 * jones["run_pressure"], jones["dt"])
    with pytest.raises(ValueError, match="condition.dynamic_pressure: expected the fitted run"):
        predict(model, other, jones["grid"])


@pytest.mark.parametrize(
    ("model", "message"),
    [
        (RationalModel(lags=(0.1, -0.2)), r"RationalModel.lags: expected distinct"),
        (RationalModel(use_acceleration="yes"), r"expected one of \{True, False\}"),
        (MimoModel(order=0), r"MimoModel.order: expected an integer >= 1; found 0"),
        (MimoModel(order=True), r"MimoModel.order: expected an integer >= 1; found True"),
        (MimoModel(autoregressive=-1),
         r"MimoModel.autoregressive: expected an integer >= 0; found -1"),
        (CoupledMimo(lag=1.5), r"CoupledMimo.lag: expected an integer >= 1; found 1.5"),
        (RationalModel(relative_prior=0.5),
         r"RationalModel.relative_prior: expected a finite number in \(0, 0.001\) \[-\]; "
         r"found 0.5"),
        (MimoModel(relative_prior=-1e-12),
         r"MimoModel.relative_prior: expected a finite number in \(0, 0.001\) \[-\]; "
         r"found -1e-12"),
        (RationalModel(forgetting_factor=1.5),
         r"RationalModel.forgetting_factor: expected a finite number in \(0, 1\] \[-\]; "
         r"found 1.5"),
    ],
)
def test_bad_options_are_reported_at_fit_with_the_allowed_values(jones, model, message):
    samples = samples_of(excited(jones, 50, 4), jones["dt"])
    with pytest.raises(ValueError, match=message):
        model.fit(samples, jones["condition"])


def test_samples_with_inconsistent_shapes_name_the_field():
    with pytest.raises(ValueError, match=r"Samples.force: expected 2 columns"):
        Samples(dt=0.1, q=np.zeros((5, 2)), qdot=np.zeros((5, 2)), force=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"Samples.qdot: expected 5 rows"):
        Samples(dt=0.1, q=np.zeros((5, 2)), qdot=np.zeros((4, 2)), force=np.zeros((5, 2)))


def test_the_exact_jones_section_of_the_tests_is_the_model_cores_tabulated_case():
    # Independent implementations: the tests' Roger form of Jones' section against the
    # model core's Theodorsen table with Jones' function, element by element on the whole table.
    from flutterscope.model.section import typical_section as case_section

    case = case_section(theodorsen="jones", mass=20 * np.pi, velocity=2.17)
    section = typical_section()
    np.testing.assert_allclose(case.mass, section.mass, rtol=1e-12)
    np.testing.assert_allclose(case.stiffness, section.stiffness, rtol=1e-12)
    assert case.density == pytest.approx(1.0)
    table = case.gaf.values
    exact = section.aerodynamics.evaluate(1j * case.gaf.reduced_frequencies)
    assert np.max(np.abs(exact - table)) < 1e-10 * np.max(np.abs(table))


def test_streaming_prefilter_equals_scipy_sosfilt_sample_by_sample():
    import scipy.signal
    from flutterscope.ident.prefilter import StreamingLowPass

    rng = np.random.default_rng(7)
    signal = rng.standard_normal((300, 3))
    low_pass = StreamingLowPass(order=4, cutoff=2.0, dt=0.1, n_channels=3)
    streamed = np.array([low_pass.push(row) for row in signal])
    reference = scipy.signal.sosfilt(scipy.signal.butter(4, 2.0 / (np.pi / 0.1), output="sos"),
                                     signal, axis=0)
    np.testing.assert_allclose(streamed, reference, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match=r"prefilter cutoff: expected a frequency "
                                         r"in \(0, 31.4159\)"):
        StreamingLowPass(order=4, cutoff=40.0, dt=0.1, n_channels=1)


def test_mimo_prediction_carries_an_interval_around_its_estimate(jones):
    samples = samples_of(add_noise(excited(jones, jones["n_three_periods"], 6), 0.01,
                                   np.random.default_rng(6)), jones["dt"])
    model = MimoModel(order=4, autoregressive=2).fit(samples, jones["condition"])
    prediction = predict(model, jones["condition"], jones["grid"])
    assert prediction.flutter_low < prediction.flutter_dynamic_pressure < prediction.flutter_high
    assert np.all(prediction.damping_ratio_low <= prediction.damping_ratio)
    assert np.all(prediction.damping_ratio <= prediction.damping_ratio_high)
