"""Reference feedforward (2-DOF) and the start-on-reference option, against independent references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.model.feedforward import NOMINAL_DEAD_BAND, ReferenceFeedforward
from dob_env.model.signals import ReferenceConfig
from dob_env.sim.scenarios import Scenario, load_scenario
from dob_env.sim.simulation import ClosedLoop, simulate, simulate_reference


@pytest.fixture(scope="module")
def case2() -> Scenario:
    return load_scenario("case2")


@pytest.fixture(scope="module")
def L_robust() -> np.ndarray:
    return load_design("nlp_robust")


@pytest.mark.parametrize("order", [0, 1, 2, 3])
def test_reference_derivative_matches_central_differences(order):
    ref = ReferenceConfig(amplitude=0.8, freq_hz=1.3, phase=0.4)
    t = np.linspace(0.0, 2.0, 41)
    h = 1e-4
    if order == 0:
        np.testing.assert_allclose(ref.derivative(t, 0), ref(t), rtol=0, atol=1e-15)
        return
    # central difference of the next-lower derivative: error (omega h)^2/6 ~ 1e-7 relative
    fd = (ref.derivative(t + h, order - 1) - ref.derivative(t - h, order - 1)) / (2 * h)
    scale = ref.amplitude * ref.omega**order
    np.testing.assert_allclose(ref.derivative(t, order), fd, rtol=0, atol=1e-6 * scale)


def test_reference_derivative_rejects_bad_order():
    with pytest.raises(ConfigError, match="order"):
        ReferenceConfig().derivative(0.0, -1)


def test_feedforward_is_the_inverse_of_the_nominal_model(case2):
    # J y'' + b y' + k y = K̄N r_lin on the reference: the definition of the inverse model
    p = case2.plant
    ff = ReferenceFeedforward.nominal(p, backlash_inverse=False, lookahead=0.0)
    ref = case2.reference
    t = np.linspace(0.0, 3.0, 301)
    lhs = p.J * ref.derivative(t, 2) + p.b * ref.derivative(t, 1) + p.k * ref(t)
    np.testing.assert_allclose(p.K_N_nominal * ff(ref, t, dt=case2.dt), lhs, atol=1e-12)


def test_backlash_inverse_adds_the_dead_band_edge_in_the_direction_of_motion(case2):
    p = case2.plant
    ref = case2.reference
    with_bl = ReferenceFeedforward.nominal(p)
    lin = ReferenceFeedforward.nominal(p, backlash_inverse=False)
    t = np.linspace(0.01, 3.0, 500)
    shift = with_bl(ref, t, dt=case2.dt) - lin(ref, t, dt=case2.dt)
    rising = np.gradient(lin(ref, t, dt=case2.dt), t) > 0
    interior = np.abs(np.gradient(lin(ref, t, dt=case2.dt), t)) > 1e-3  # away from turns
    np.testing.assert_allclose(shift[rising & interior], NOMINAL_DEAD_BAND[0])
    np.testing.assert_allclose(shift[~rising & interior], NOMINAL_DEAD_BAND[1])


def test_feedforward_rejects_a_reversed_dead_band():
    with pytest.raises(ConfigError, match=r"feedforward\.delta1"):
        ReferenceFeedforward(J=1.0, b=0.0, k=0.0, K_N_nominal=1.0, delta1=-0.1, delta2=0.1)


def test_kernel_applies_the_feedforward_law_at_every_sample(case2, L_robust):
    ff = ReferenceFeedforward.nominal(case2.plant)
    s = dataclasses.replace(case2, duration=2.0)
    out = simulate(s, L_robust, feedforward=ff)
    law = ff(s.reference, out.t, dt=s.dt)
    # the kernel's carried phasor drifts by a few ulp between anchors
    np.testing.assert_allclose(out.residual, law, rtol=0, atol=1e-12)


def test_kernel_with_feedforward_and_limit_matches_solve_ivp(case2, L_robust):
    s = dataclasses.replace(case2, duration=0.5, start="reference")
    ff = ReferenceFeedforward.nominal(s.plant)
    residual = 0.4 * np.sin(np.arange(s.n_steps) * 0.01)
    a = simulate(s, L_robust, feedforward=ff, residual_limit=0.9, residual=residual)
    b = simulate_reference(s, L_robust, feedforward=ff, residual_limit=0.9, residual=residual)
    assert np.abs(a.residual).max() == pytest.approx(0.9)  # the bound is reached
    np.testing.assert_allclose(a.residual, b.residual, atol=1e-13)
    np.testing.assert_allclose(a.e_true, b.e_true, atol=1e-9)
    np.testing.assert_allclose(a.w_hat, b.w_hat, atol=1e-8)
    np.testing.assert_allclose(a.y_hat, b.y_hat, atol=1e-9)
    np.testing.assert_allclose(a.w_hat_modes, b.w_hat_modes, atol=1e-8)


def test_readouts_split_the_estimate_and_predict_the_output(case2, L_robust):
    # w_hat = integrator part + modes part; y_hat tracks y_meas once the observer converged
    s = dataclasses.replace(case2, start="reference", duration=2.0)
    out = simulate(s, L_robust)
    aug = s.augmented_system()
    loop = ClosedLoop.from_scenario(s, L_robust)
    state = loop.reset()
    traj = loop.step(state, s.n_steps, record=True)[0]
    xw_int = aug.exo.integrator_amplitude  # C_w = [A1, A2, 0] of (36)
    assert xw_int == 100.0
    np.testing.assert_allclose(traj[:, loop_signal("w_hat_modes")], out.w_hat_modes)
    innovation = out.y_meas - out.y_hat
    assert np.abs(innovation[1000:]).max() < 0.05 * np.abs(out.y_meas[1000:]).max()
    # no DOB: every observer readout is 0
    none = simulate(s, None)
    assert not none.y_hat.any() and not none.w_hat_modes.any()


def test_samples_at_the_bound_are_counted(case2):
    s = dataclasses.replace(case2, duration=1.0)
    ff = ReferenceFeedforward.nominal(s.plant)
    loop = ClosedLoop.from_scenario(s, None, feedforward=ff, residual_limit=0.5)
    state = loop.reset()
    traj = loop.step(state, s.n_steps, record=True)
    law = ff(s.reference, s.times(), dt=s.dt)
    r = traj[0, :, loop_signal("residual")]
    assert state.x[0, loop_state("n_at_bound")] == np.count_nonzero(np.abs(law) >= 0.5)
    np.testing.assert_allclose(r, np.clip(law, -0.5, 0.5), atol=1e-12)


def loop_signal(name: str) -> int:
    from dob_env.sim.kernel import SIGNALS

    return SIGNALS.index(name)


def loop_state(name: str) -> int:
    from dob_env.sim.kernel import STATE

    return STATE.index(name)


def test_feedforward_removes_the_tracking_error_of_the_nominal_plant(case2):
    # nominal plant, no backlash, no disturbance, no DOB: the inverse model leaves only the
    # zero-order-hold error (the lead compensator alone leaves ~0.05 rad)
    s = dataclasses.replace(
        case2,
        start="reference",
        plant=dataclasses.replace(case2.plant, K_N=1.0),
        backlash=dataclasses.replace(case2.backlash, enabled=False),
        disturbance=dataclasses.replace(case2.disturbance, amplitude=0.0),
    )
    ff = ReferenceFeedforward.nominal(s.plant, backlash_inverse=False)
    assert np.abs(simulate(s, None).e_true).max() > 0.04
    assert np.abs(simulate(s, None, feedforward=ff).e_true).max() < 5e-4


def test_start_on_reference_sets_plant_and_observer_on_the_reference(case2, L_robust):
    ref = dataclasses.replace(case2.reference, phase=1.1)
    s = dataclasses.replace(case2, start="reference", reference=ref)
    loop = ClosedLoop.from_scenario(s, L_robust)
    state = loop.reset()
    assert state.theta[0] == pytest.approx(ref(0.0))
    assert state.omega[0] == pytest.approx(ref.derivative(0.0, 1))
    sig = state.sig[0]
    assert sig[loop_signal("e_true")] == pytest.approx(0.0, abs=1e-15)
    aug = s.augmented_system()
    xo = state.x_obs[0][: aug.n]
    # the observer's output and rate readouts equal y and y' (tf2ss: C x, C A x)
    Cp, Ap = np.asarray(aug.plant_ss.C), np.asarray(aug.plant_ss.A)
    assert (Cp @ xo[:2]).item() == pytest.approx(ref(0.0))
    assert (Cp @ Ap @ xo[:2]).item() == pytest.approx(ref.derivative(0.0, 1))
    np.testing.assert_array_equal(xo[2:], 0.0)


def test_rest_start_is_the_default_and_unchanged(case2):
    assert case2.start == "rest"
    assert case2.initial_state() == (0.0, 0.0)


def test_unknown_start_mode_names_the_field(case2):
    with pytest.raises(ConfigError, match="start"):
        dataclasses.replace(case2, start="upright")


def test_start_on_reference_matches_solve_ivp_with_sensor_delay(case2, L_robust):
    sensor = dataclasses.replace(case2.sensor, delay_steps=2, quantization=0.0015)
    ref = dataclasses.replace(case2.reference, phase=1.0)
    s = dataclasses.replace(case2, start="reference", duration=0.3, sensor=sensor, reference=ref)
    a = simulate(s, L_robust)
    b = simulate_reference(s, L_robust)
    np.testing.assert_allclose(a.e_true, b.e_true, atol=1e-9)
    np.testing.assert_allclose(a.w_hat, b.w_hat, atol=1e-9)
