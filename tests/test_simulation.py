"""The closed-loop simulator against independent references: solve_ivp of the same
sampled-data loop, solve_ivp of the continuous loop, python-control's linear loop, and
Theorem 1 (ŵ2 = Q T_dist); batching, chunking, sensors, residual and divergence."""

import dataclasses

import control as ct
import numpy as np
import pytest

from dob_env.designs import L0_POLES, load_design
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.sim import kernel
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import (
    SIGNALS,
    ClosedLoop,
    LoopMetrics,
    discretize_zoh,
    extract_w2,
    simulate,
    simulate_batch,
    simulate_reference,
)

L_PAPER = load_design("paper")


def _l0(scenario):
    return scenario.augmented_system().place(L0_POLES)


def _gain(name, scenario):
    return {"paper": L_PAPER, "l0": _l0(scenario), "none": None}[name]


@pytest.mark.parametrize("case", ["case1", "case2"])
@pytest.mark.parametrize("controller", ["paper", "l0", "none"])
def test_kernel_matches_solve_ivp_of_the_same_sampled_data_loop(case, controller):
    s = load_scenario(case, ["duration=1.0"])
    L = _gain(controller, s)
    sim = simulate(s, L)
    ref = simulate_reference(s, L, rtol=1e-11, atol=1e-12)
    assert np.max(np.abs(sim.y - ref.y)) < 1e-9
    assert np.max(np.abs(sim.omega - ref.omega)) < 1e-8
    assert np.max(np.abs(sim.w_hat - ref.w_hat)) < 1e-8
    assert np.max(np.abs(sim.u - ref.u)) < 1e-8
    assert np.max(np.abs(sim.torque - ref.torque)) < 1e-8
    np.testing.assert_allclose(sim.t_dist, ref.t_dist, rtol=0, atol=1e-14)


def test_kernel_matches_solve_ivp_with_sensor_delay_quantization_noise_and_residual():
    s = load_scenario(
        "case2",
        [
            "duration=0.5",
            "sensor.delay_steps=3",
            "sensor.quantization=0.0015339807878856412",  # 12-bit encoder
            "sensor.noise_std=0.002",
        ],
    )
    rng = np.random.default_rng(7)
    noise = rng.standard_normal(s.n_steps)
    residual = 0.2 * np.sin(np.arange(s.n_steps) * 0.01)
    sim = simulate(s, L_PAPER, noise=noise, residual=residual)
    ref = simulate_reference(s, L_PAPER, noise=noise, residual=residual)
    assert np.max(np.abs(sim.y - ref.y)) < 1e-9
    np.testing.assert_array_equal(sim.y_meas, ref.y_meas)
    assert np.max(np.abs(sim.w_hat - ref.w_hat)) < 1e-8
    assert np.max(np.abs(sim.v - ref.v)) < 1e-8


def test_sampling_error_against_the_continuous_loop_is_first_order_in_dt():
    s = load_scenario("case1", ["duration=1.0"])
    ref = simulate_reference(s, L_PAPER, continuous=True, rtol=1e-12, atol=1e-14)
    errors = []
    for dt in (2.5e-4, 1.25e-4):
        sim = simulate(dataclasses.replace(s, dt=dt), L_PAPER)
        stride = round(s.dt / dt)
        errors.append(np.max(np.abs(sim.y[::stride] - ref.y)))
    assert errors[0] < 1e-3
    assert 1.7 < errors[0] / errors[1] < 2.6


def _linear_discrete_loop(s, L):
    """The linearized sampled-data loop built and discretized by python-control."""
    p, dt = s.plant, s.dt
    A = [[0.0, 1.0], [(p.mgl - p.k) / p.J, -p.b / p.J]]
    plant = ct.ss(ct.c2d(ct.ss(A, [[0.0], [1.0 / p.J]], [[1.0, 0.0]], 0.0), dt, "zoh"))
    plant = ct.ss(plant, inputs="tin", outputs="y", name="plant")
    K = ct.ss(ct.c2d(s.controller.ss(), dt, "zoh"), inputs="e", outputs="u", name="K")
    obs = s.augmented_system().observer_ss(L)
    obs = ct.ss(ct.c2d(obs, dt, "zoh"), inputs=["vobs", "y"], outputs="what", name="obs")
    err = ct.summing_junction(["r", "-y"], "e", dt=dt, name="err")
    vobs = ct.summing_junction(["u", "-what"], "vobs", dt=dt, name="vobs")
    gain = [[-p.K_N * p.mgl / p.K_N_nominal, p.K_N]]  # T_in = K_N (-mgl y/K̄N + u - ŵ)
    act = ct.ss(
        np.zeros((0, 0)),
        np.zeros((0, 2)),
        np.zeros((1, 0)),
        gain,
        dt=dt,
        inputs=["y", "vobs"],
        outputs="tin",
        name="act",
    )
    return ct.interconnect([plant, K, obs, err, vobs, act], inputs="r", outputs=["y", "what", "u"])


def test_small_signal_loop_matches_python_control_linear_sampled_loop():
    amp = 1e-3
    s = load_scenario(
        "case1", ["duration=3.0", f"reference.amplitude={amp}", "disturbance.amplitude=0.0"]
    )
    sim = simulate(s, L_PAPER)
    resp = ct.forced_response(_linear_discrete_loop(s, L_PAPER), T=sim.t, U=sim.y_ref)
    y, w_hat, u = resp.outputs
    assert np.max(np.abs(sim.y - y)) < 1e-8 * amp
    assert np.max(np.abs(sim.u - u)) < 1e-8 * amp * 100
    assert np.max(np.abs(sim.w_hat - w_hat)) < 1e-8 * amp * 100


def test_small_signal_loop_is_close_to_the_continuous_nominal_loop():
    amp = 1e-3
    s = load_scenario(
        "case1", ["duration=3.0", f"reference.amplitude={amp}", "disturbance.amplitude=0.0"]
    )
    sim = simulate(s, L_PAPER)
    T = ct.feedback(s.plant.nominal_tf() * s.controller.tf(), 1)
    y = ct.forced_response(T, T=sim.t, U=sim.y_ref).outputs
    # the exact nominal DOB loop is y = PnK/(1+PnK) y_ref; sampling at 1 ms costs < 1 %
    assert np.max(np.abs(sim.y - y)) < 1e-2 * amp


def test_w_hat2_is_q_times_t_dist_in_case1():
    """Theorem 1 / Fig. 1b: with P = Pn, G_{w->ŵ} = Q, so ŵ2 = Q(jω_w) T_dist in steady state."""
    s = load_scenario("case1", ["duration=6.0"])
    w2 = extract_w2(s, L_PAPER)
    late = w2.t >= 3.0
    omega = s.disturbance.omega
    X = np.column_stack([np.sin(omega * w2.t[late]), np.cos(omega * w2.t[late])])
    (a, b), *_ = np.linalg.lstsq(X, w2.w_hat2[late], rcond=None)
    q = complex(ct.evalfr(s.augmented_system().Q(L_PAPER), 1j * omega))
    assert np.hypot(a, b) == pytest.approx(abs(q), rel=1e-2)
    assert np.arctan2(b, a) == pytest.approx(np.angle(q), abs=1e-2)
    np.testing.assert_allclose(w2.w_hat2, w2.w_hat - w2.w_hat1)


def test_observer_rate_estimate_tracks_the_true_rate():
    s = load_scenario("case1", ["duration=4.0"])
    sim = simulate(s, L_PAPER)
    late = sim.t >= 2.0
    err = np.sqrt(np.mean((sim.ydot_hat[late] - sim.omega[late]) ** 2))
    assert err < 0.02 * np.sqrt(np.mean(sim.omega[late] ** 2))
    assert np.all(simulate(s, None).ydot_hat == 0.0)


def test_batch_equals_single_runs_exactly(monkeypatch):
    c1 = load_scenario("case1", ["duration=0.5"])
    c2 = load_scenario("case2", ["duration=0.5", "plant.K_N=1.3"])
    c3 = load_scenario("case1", ["duration=0.5", "sensor.delay_steps=2", "sensor.noise_std=0.01"])
    scenarios = [c1, c2, c2, c3]
    gains = [None, L_PAPER, _l0(c2), L_PAPER]
    noise = np.random.default_rng(3).standard_normal((4, c1.n_steps))
    singles = [simulate(s, L, noise=n) for s, L, n in zip(scenarios, gains, noise, strict=True)]
    for parallel_min in (kernel.PARALLEL_MIN_ENVS, 1):
        monkeypatch.setattr(kernel, "PARALLEL_MIN_ENVS", parallel_min)
        batch = simulate_batch(scenarios, gains, noise=noise)
        for i, single in enumerate(singles):
            for name in ("y", "y_meas", "e", "u", "w_hat", "v", "torque", "t_dist", "ydot_hat"):
                np.testing.assert_array_equal(getattr(batch[i], name), getattr(single, name))
            assert batch[i].rms_e == single.rms_e


def test_stepping_ten_samples_at_a_time_equals_simulate_exactly():
    s = load_scenario("case2", ["duration=1.0"])
    full = simulate(s, L_PAPER)
    loop = ClosedLoop.from_scenario(s, L_PAPER)
    state = loop.reset()
    chunks = [loop.step(state, 10, record=True)[0] for _ in range(s.n_steps // 10)]
    traj = np.concatenate(chunks)
    for sig, attr in (
        ("theta", "y"),
        ("u", "u"),
        ("w_hat", "w_hat"),
        ("v", "v"),
        ("torque", "torque"),
    ):
        np.testing.assert_array_equal(traj[:, SIGNALS.index(sig)], getattr(full, attr))
    assert loop.metrics(state).rms_e[0] == full.rms_e


def test_kernel_metrics_equal_numpy_metrics_of_the_recording():
    s = load_scenario("case2", ["duration=2.0"])
    sim = simulate(s, L_PAPER)
    ref = LoopMetrics.from_arrays(sim.e_true, sim.e, sim.u, sim.v, s.dt)
    for name in ("rms_e", "max_abs_e", "rms_e_meas", "rms_u", "rms_v"):
        assert getattr(sim, name) == pytest.approx(float(getattr(ref, name)[0]), rel=1e-12)


def test_sensor_delay_quantization_and_noise_follow_their_definitions():
    d, q, std = 4, 0.001, 0.003
    s = load_scenario("case1", ["duration=0.5", f"sensor.delay_steps={d}"])
    sim = simulate(s, L_PAPER)
    np.testing.assert_array_equal(sim.y_meas[d:], sim.y[:-d])
    np.testing.assert_array_equal(sim.y_meas[:d], 0.0)
    s = load_scenario("case1", ["duration=0.5", f"sensor.quantization={q}"])
    sim = simulate(s, L_PAPER)
    assert np.max(np.abs(sim.y_meas - sim.y)) <= q / 2 + 1e-15
    np.testing.assert_allclose(sim.y_meas / q, np.round(sim.y_meas / q), atol=1e-9)
    s = load_scenario("case1", ["duration=0.5", f"sensor.noise_std={std}"])
    noise = np.random.default_rng(0).standard_normal(s.n_steps)
    sim = simulate(s, L_PAPER, noise=noise)
    np.testing.assert_allclose(sim.y_meas - sim.y, std * noise, atol=1e-15)
    np.testing.assert_allclose(sim.e, sim.y_ref - sim.y_meas)
    np.testing.assert_allclose(sim.e_true, sim.y_ref - sim.y)


def test_seeded_noise_is_reproducible_and_seed_dependent():
    s = load_scenario("case1", ["duration=0.2", "sensor.noise_std=0.01"])
    a, b, c = (
        simulate(s, L_PAPER, seed=1),
        simulate(s, L_PAPER, seed=1),
        simulate(s, L_PAPER, seed=2),
    )
    np.testing.assert_array_equal(a.y_meas, b.y_meas)
    assert not np.array_equal(a.y_meas, c.y_meas)


def test_residual_enters_the_actuator_and_the_observer_input():
    s = load_scenario("case1", ["duration=0.5"])
    c = 0.3
    with_r = simulate(s, L_PAPER, residual=c)
    np.testing.assert_array_equal(with_r.residual, c)
    ref = simulate_reference(s, L_PAPER, residual=np.full(s.n_steps, c))
    assert np.max(np.abs(with_r.y - ref.y)) < 1e-9
    assert np.max(np.abs(with_r.w_hat - ref.w_hat)) < 1e-8
    # the DOB sees r as a known input, so it does not estimate it as a disturbance
    assert np.max(np.abs(with_r.w_hat - simulate(s, L_PAPER).w_hat)) < 0.05 * c


def test_divergence_sets_the_flag_freezes_the_state_and_emits_no_nan():
    s = load_scenario("case1", ["duration=2.0", "controller.num=[-12.5, -5.0]"])
    sim = simulate(s, L_PAPER)
    assert sim.diverged
    assert 0.0 < sim.diverged_at < 2.0
    assert sim.rms_e == np.inf
    for name in ("y", "e", "u", "w_hat", "v", "torque", "ydot_hat"):
        arr = getattr(sim, name)
        assert np.all(np.isfinite(arr)), name
    k = round(sim.diverged_at / s.dt)
    assert np.all(sim.y[k:] == sim.y[k])
    assert np.all(np.abs(sim.y) <= s.theta_limit)


def test_overflow_to_inf_is_caught_as_divergence():
    s = load_scenario(
        "case1",
        [
            "duration=3.0",
            "theta_limit=1.0e308",
            "controller.num=[-10000.0]",
            "controller.den=[1.0]",
        ],
    )
    sim = simulate(s, None)
    assert sim.diverged
    for name in ("y", "omega", "e", "u", "v"):
        assert np.all(np.isfinite(getattr(sim, name))), name


def test_reset_of_one_loop_leaves_the_others_untouched():
    s = load_scenario("case2", ["duration=1.0"])
    loop = ClosedLoop.from_scenarios([s, s], [L_PAPER, None])
    state = loop.reset()
    loop.step(state, 50)
    before = state.x[1].copy()
    loop.reset(state, envs=[0])
    assert state.t[0] == 0.0 and state.theta[0] == 0.0 and not state.diverged[0]
    np.testing.assert_array_equal(state.x[1], before)
    fresh = loop.reset()
    loop.step(fresh, 50)
    loop.step(state, 50)
    np.testing.assert_array_equal(state.x[0], fresh.x[0])
    assert not np.array_equal(state.x[1], fresh.x[1])


def test_set_gain_changes_only_the_observer_of_that_loop():
    s = load_scenario("case1", ["duration=0.5"])
    loop = ClosedLoop.from_scenarios([s, s], [None, None])
    loop.set_gain(1, L_PAPER)
    state = loop.reset()
    traj = loop.step(state, s.n_steps, record=True)
    np.testing.assert_array_equal(traj[1, :, SIGNALS.index("w_hat")], simulate(s, L_PAPER).w_hat)
    np.testing.assert_array_equal(traj[0, :, SIGNALS.index("w_hat")], 0.0)


def test_step_rejects_bad_residual_and_noise():
    s = load_scenario("case1", ["duration=0.5"])
    loop = ClosedLoop.from_scenario(s, L_PAPER)
    state = loop.reset()
    with pytest.raises(NonFiniteError, match="residual"):
        loop.step(state, 10, residual=np.array([np.nan]))
    with pytest.raises(ConfigError, match="residual"):
        loop.step(state, 10, residual=np.zeros(3))
    with pytest.raises(ConfigError, match="noise"):
        loop.step(state, 10, noise=np.zeros((1, 9)))
    with pytest.raises(ConfigError, match="n_substeps"):
        loop.step(state, 0)


def test_wrong_gain_length_is_rejected_by_name():
    s = load_scenario("case1")
    with pytest.raises(ConfigError) as info:
        simulate(s, [1.0, 2.0, 3.0])
    assert info.value.field == "L"
    with pytest.raises(ConfigError, match="same dt and duration"):
        simulate_batch([s, dataclasses.replace(s, duration=5.0)], [None, None])


def test_zoh_discretization_matches_python_control_c2d():
    aug = load_scenario("case1").augmented_system()
    sys = aug.observer_ss(L_PAPER)
    Ad, Bd = discretize_zoh(sys.A, sys.B, 1e-3)
    ref = ct.c2d(sys, 1e-3, "zoh")
    np.testing.assert_allclose(Ad, ref.A, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Bd, ref.B, rtol=1e-12, atol=1e-14)


def test_dob_reduces_the_tracking_error_in_both_paper_cases():
    for case in ("case1", "case2"):
        s = load_scenario(case)
        with_dob, without = simulate_batch(s, [L_PAPER, None], record=False).rms_e
        assert with_dob < without


def test_set_gains_in_one_batch_equals_setting_them_one_by_one():
    s = load_scenario("case2", ["duration=0.2"])
    gains = L_PAPER * (1.0 + 0.05 * np.random.default_rng(1).standard_normal((3, 5)))
    one = ClosedLoop.from_scenarios([s] * 3, None)
    one.set_gains([0, 1, 2], gains)
    many = ClosedLoop.from_scenarios([s] * 3, list(gains))
    np.testing.assert_allclose(one.Od, many.Od, rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(one.Co, many.Co)
    for i in range(3):
        np.testing.assert_array_equal(one.gains[i], gains[i])


def test_controller_with_a_cancelling_factor_equals_the_reduced_controller():
    s = load_scenario("case1", ["duration=0.5"])
    padded = load_scenario(
        "case1",
        ["duration=0.5", "controller.num=[12.5, 5.0, 0.0]", "controller.den=[0.25, 1.0, 0.0]"],
    )
    np.testing.assert_allclose(simulate(padded, L_PAPER).y, simulate(s, L_PAPER).y, atol=1e-12)


def test_batch_of_one_scenario_broadcasts_over_gains():
    s = load_scenario("case1", ["duration=0.2"])
    assert len(simulate_batch(s, list(L_PAPER))) == 1
    assert len(simulate_batch(s, [L_PAPER, None, L_PAPER])) == 3
    assert len(simulate_batch(s, np.stack([L_PAPER] * 4), record=False)) == 4


def test_pickled_running_loop_continues_identically():
    import pickle

    s = load_scenario("case2", ["duration=0.2"])
    loop = ClosedLoop.from_scenarios([s, s], [L_PAPER, None])
    state = loop.reset()
    loop.step(state, 30)
    loop2, state2 = pickle.loads(pickle.dumps((loop, state)))
    np.testing.assert_array_equal(loop.step(state, 50), loop2.step(state2, 50))
