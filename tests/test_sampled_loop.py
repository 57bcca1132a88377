"""The sampled-data loop of dob_env.analysis.sampled against independent references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dob_env.analysis.sampled import SampledLoop
from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import ClosedLoop
from dob_env.synthesis.problem import evaluate_gain, load_problem, sampled_spectral_radius

CASE = load_scenario("case2")
AUG = CASE.augmented_system()
L_ROBUST = load_design("nlp_robust")


def _loop(**kw) -> SampledLoop:
    kw = {"gravity": False, **kw}
    return SampledLoop(CASE.plant, CASE.controller, AUG, L_ROBUST, kw.pop("dt", 1e-3), **kw)


def test_sampled_wu_t_tends_to_the_continuous_one_as_dt_shrinks():
    cont = evaluate_gain(load_problem("paper_robust"), L_ROBUST).wu_t
    gaps = [abs(_loop(dt=dt).wu_t().value - cont) for dt in (1e-3, 1e-4, 1e-5)]
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[2] < 1e-3


def test_sampled_peak_equals_a_dense_unit_circle_grid():
    loop = _loop()
    theta = np.linspace(1e-5, np.pi - 1e-5, 40001)
    grid = loop.wu_t_response(theta)
    exact = loop.wu_t()
    assert exact.value == pytest.approx(grid.max(), rel=1e-6)
    assert exact.frequency_hz == pytest.approx(theta[grid.argmax()] / (2 * np.pi * 1e-3), rel=1e-3)


def test_spectral_radius_equals_the_independent_zoh_model():
    problem = load_problem("paper_robust")
    worst = max(_loop().spectral_radius(k) for k in np.linspace(0.25, 1.75, 21))
    assert worst == pytest.approx(sampled_spectral_radius(problem, L_ROBUST, 1e-3), rel=1e-12)


@pytest.mark.parametrize(
    ("delay", "hold", "K_N", "known"),
    [(0, "zoh", 1.0, True), (2, "foh", 0.75, True), (1, "zoh", 1.25, False)],
)
def test_linear_loop_reproduces_the_simulator_at_small_angles(delay, hold, K_N, known):
    # no backlash, ideal sensor but a delay, no disturbance: the simulator's loop is the
    # linearization up to sin(theta) - theta ~ theta^3 / 6 (1e-10 relative at 1e-4 rad)
    s = CASE.with_overrides(
        {
            "backlash.enabled": False,
            "plant.K_N": K_N,
            "disturbance.amplitude": 0.0,
            "reference.amplitude": 0.0,
            "sensor.delay_steps": delay,
            "duration": 0.3,
        }
    )
    steps = 300
    rng = np.random.default_rng(3)
    r = 1e-2 * rng.choice([-1.0, 1.0], size=steps)  # a PRBS residual torque
    loop = ClosedLoop.from_scenario(s, L_ROBUST, observer_hold=hold, residual_known=known)
    state = loop.reset()
    theta = np.empty(steps)
    for k in range(steps):
        theta[k] = state.theta[0]
        loop.step(state, 1, residual=r[k : k + 1])
    lin = dataclasses.replace(
        _loop(observer_hold=hold, delay_steps=delay, residual_known=known), gravity=True
    )
    A, B, _, _ = lin.matrices(K_N)
    x = np.zeros(A.shape[0])
    th_lin = np.empty(steps)
    for k in range(steps):
        th_lin[k] = x[0]
        x = A @ x + B[:, 1] * r[k]
    assert np.max(np.abs(th_lin)) > 1e-6
    np.testing.assert_allclose(theta, th_lin, atol=1e-9 * np.max(np.abs(th_lin)) + 1e-15)


def test_a_residual_outside_the_known_input_is_rejected_at_the_internal_models_modes():
    # the DOB's internal model holds DC (an integrator) and the 5 Hz mode (zeta 0.002): a
    # residual the observer does not know is estimated with the disturbance and cancelled
    # there (exactly at DC, 60-fold at the lightly damped 5 Hz mode), and still acts between
    known, unknown = _loop(residual_known=True), _loop(residual_known=False)
    at = np.array([0.0, CASE.exo.modes[0].omega * 1e-3, 2 * np.pi * 2.0 * 1e-3])  # rad/sample
    g_known = np.abs(known.response(at, output="theta", input="r"))
    g_unknown = np.abs(unknown.response(at, output="theta", input="r"))
    assert g_known[0] > 0.1 and g_known[1] > 0.01
    assert g_unknown[0] < 1e-9 * g_known[0]
    assert g_unknown[1] < 0.05 * g_known[1]
    assert g_unknown[2] > 0.3 * g_known[2]


def test_stable_slope_edges_are_where_the_spectral_radius_reaches_one():
    loop = dataclasses.replace(_loop(), gravity=True, delay_steps=3)
    lo, hi = loop.stable_slopes(high=4.0)
    assert 0 < lo < 1.0 < hi
    assert loop.spectral_radius(hi * (1 - 1e-4)) < 1.0 < loop.spectral_radius(hi * (1 + 1e-4))
    assert loop.spectral_radius(lo * (1 + 1e-3)) < 1.0 < loop.spectral_radius(lo * (1 - 1e-3))


def test_small_gain_certifies_the_slopes_it_claims():
    # ||W_u T_d|| < 1 would prove stability for |K_N/K̄N - 1| <= W_u; nlp_robust breaks the
    # sampled (24b), and its stable range is still wider than the set, as measured
    loop = dataclasses.replace(_loop(), gravity=False)
    assert loop.wu_t().value > 1.0
    lo, hi = loop.stable_slopes(high=4.0)
    assert lo < 0.25 and hi > 1.75


def test_bad_arguments_name_the_field():
    with pytest.raises(ConfigError, match="delay_steps"):
        _loop(delay_steps=-1)
    with pytest.raises(ConfigError, match="dt"):
        _loop(dt=0.0)
    with pytest.raises(ConfigError, match="aug"):
        SampledLoop(CASE.plant, CASE.controller, None, L_ROBUST, 1e-3)
