"""Exact discretizations (zero- and first-order hold) and the observer as the loop runs it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import block_diag, expm

from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.model.discrete import (
    READOUTS,
    blas_one_thread,
    discrete_observer,
    discretize_foh,
    discretize_zoh,
)
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import simulate, simulate_reference

RNG = np.random.default_rng(7)
A = np.array([[-1.0, 2.0, 0.0], [-2.0, -0.5, 1.0], [0.0, -1.0, -3.0]])
BH = RNG.standard_normal((3, 1))
BR = RNG.standard_normal((3, 2))


def test_discretizations_inside_an_outer_blas_limit_are_the_same_numbers():
    # the autoreset opens one limit around many discretizations; inner ones then do nothing
    alone = discretize_foh(A, BH, BR, 1e-3)
    with blas_one_thread():
        with blas_one_thread():
            nested = discretize_foh(A, BH, BR, 1e-3)
        after_inner = discretize_zoh(A, BR, 1e-3)
    for x, y in zip(alone, nested, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(discretize_zoh(A, BR, 1e-3), after_inner, strict=True):
        np.testing.assert_array_equal(x, y)


def test_foh_matches_solve_ivp_for_a_linearly_moving_input():
    dt = 0.05
    Ad, Bhd, g0, g1 = discretize_foh(A, BH, BR, dt)
    x0, uh, u0, u1 = RNG.standard_normal(3), 0.7, np.array([0.3, -1.1]), np.array([-0.4, 0.9])

    def rhs(t, x):
        return A @ x + BH[:, 0] * uh + BR @ (u0 + (u1 - u0) * t / dt)

    ref = solve_ivp(rhs, (0.0, dt), x0, rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(Ad @ x0 + Bhd[:, 0] * uh + g0 @ u0 + g1 @ u1, ref, atol=1e-11)


def test_foh_of_a_constant_input_is_the_zoh():
    dt = 1e-3
    Ad, _, g0, g1 = discretize_foh(A, np.zeros((3, 0)), BR, dt)
    Az, Bz = discretize_zoh(A, BR, dt)
    np.testing.assert_allclose(Ad, Az, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(g0 + g1, Bz, rtol=1e-11, atol=1e-16)


def test_zoh_observer_is_the_paper_form():
    s = load_scenario("case2")
    aug = s.augmented_system()
    L = load_design("nlp_robust")
    ob = discrete_observer(aug, L, 1e-3)
    Ad, Bd = discretize_zoh(aug.error_matrix(L), np.hstack([aug.B, L.reshape(-1, 1)]), 1e-3)
    np.testing.assert_array_equal(ob.Od, np.hstack([Ad, Bd]))
    np.testing.assert_array_equal(ob.feedthrough, np.zeros(len(READOUTS)))
    np.testing.assert_array_equal(ob.readouts[0], aug.Cw[0])


def test_foh_observer_state_and_feedthrough_reconstruct_the_estimate():
    s = load_scenario("case2")
    aug = s.augmented_system()
    L = load_design("nlp_robust")
    ob = discrete_observer(aug, L, 1e-3, hold="foh")
    x_hat, y = RNG.standard_normal(aug.n), 0.3
    xi = ob.initial_state(x_hat, y)
    np.testing.assert_allclose(ob.readouts @ xi + ob.feedthrough * y, ob.readouts @ x_hat)


def test_lookahead_readout_is_the_internal_models_prediction():
    aug = load_scenario("case2").augmented_system()
    h = 5e-4
    x = RNG.standard_normal(aug.n)
    free = block_diag(np.zeros((aug.n_p, aug.n_p)), aug.exo.A)  # the exo-states alone
    predicted = aug.Cw[0] @ expm(free * h) @ x
    assert aug.readouts(h)[0] @ x == pytest.approx(predicted, rel=1e-12)
    with pytest.raises(ConfigError, match="w_hat_lookahead"):
        aug.readouts(-1.0)


@pytest.mark.parametrize("hold", ["zoh", "foh"])
def test_kernel_runs_the_observer_as_the_solve_ivp_reference(hold):
    s = load_scenario("case2", ["duration=0.2"])
    L = load_design("nlp_robust")
    a = simulate(s, L, observer_hold=hold, w_hat_lookahead=5e-4)
    b = simulate_reference(s, L, observer_hold=hold, w_hat_lookahead=5e-4)
    np.testing.assert_allclose(a.y, b.y, atol=1e-10)
    np.testing.assert_allclose(a.w_hat, b.w_hat, atol=1e-7)


def test_foh_observer_removes_the_phantom_disturbance_of_the_held_measurement():
    # nominal plant on the reference with the 2-DOF feedforward: there is no disturbance,
    # but the ZOH observer, which holds y over the sample, sees one of about tau P^-1 y'
    s = load_scenario("case2", ["duration=0.5", "start=reference", "disturbance.amplitude=0"])
    s = dataclasses.replace(s, backlash=dataclasses.replace(s.backlash, enabled=False))
    s = s.with_overrides({"plant.K_N": 1.0})
    ff = ReferenceFeedforward.nominal(s.plant, backlash_inverse=False)
    L = load_design("nlp_robust")
    zoh = simulate(s, L, feedforward=ff, observer_hold="zoh")
    foh = simulate(s, L, feedforward=ff, observer_hold="foh")
    assert np.max(np.abs(zoh.w_hat)) > 0.1
    assert np.max(np.abs(foh.w_hat)) < 0.02 * np.max(np.abs(zoh.w_hat))
    assert np.sqrt(np.mean(foh.e_true**2)) < 0.2 * np.sqrt(np.mean(zoh.e_true**2))


def test_bad_observer_hold_names_the_field():
    with pytest.raises(ConfigError, match="observer_hold"):
        simulate(load_scenario("case2", ["duration=0.01"]), None, observer_hold="cubic")
