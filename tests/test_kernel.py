"""The kernel's own numerics against their definitions: the small-offset sine and cosine
against ``np.sin``/``np.cos``, the carried signal phasors against the scenario signal
functions, the sine-given dynamics and the feedback-linearization gain against (25) and
(32), and the batching machinery (chunk sizes, threads, batched installs) against
one-loop runs."""

import dataclasses
import math

import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.model.controller import control_law, feedback_linearization
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.plant import PendulumParams
from dob_env.model.signals import disturbance_torque, reference_signal
from dob_env.sim import kernel
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import SIGNALS, ClosedLoop, simulate, simulate_batch

L_PAPER = load_design("paper")


def _grid(seed: int, n: int, d_max: float):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-4.0, 4.0, n)
    d = rng.uniform(-d_max, d_max, n)
    return x, d


def test_sin_offset_equals_numpy_sin_on_both_sides_of_the_taylor_threshold():
    x, d = _grid(0, 4000, 3.0 * kernel.OFFSET_MAX)
    got = np.array(
        [kernel.sin_offset(math.sin(a), math.cos(a), a, b) for a, b in zip(x, d, strict=True)]
    )
    small = np.abs(d) <= kernel.OFFSET_MAX
    assert small.sum() > 1000 and (~small).sum() > 1000
    # Taylor branch: exact sin(x + d) up to rounding (np.sin rounds x + d first)
    np.testing.assert_allclose(got[small], np.sin(x[small] + d[small]), rtol=0, atol=1e-15)
    # fallback branch: np.sin itself
    np.testing.assert_array_equal(got[~small], np.sin(x[~small] + d[~small]))


def test_sincos_offset_equals_numpy_sin_and_cos():
    x, d = _grid(1, 4000, 2.0 * kernel.OFFSET_MAX)
    s, c = np.array(
        [kernel.sincos_offset(math.sin(a), math.cos(a), a, b) for a, b in zip(x, d, strict=True)]
    ).T
    np.testing.assert_allclose(s, np.sin(x + d), rtol=0, atol=1e-15)
    np.testing.assert_allclose(c, np.cos(x + d), rtol=0, atol=1e-15)


def test_taylor_series_is_accurate_to_the_edge_of_its_range():
    d = np.linspace(-kernel.OFFSET_MAX, kernel.OFFSET_MAX, 2001)
    got = np.array([kernel.sincos_offset(0.0, 1.0, 0.0, float(b)) for b in d])
    np.testing.assert_allclose(got[:, 0], np.sin(d), rtol=2e-16, atol=0)
    np.testing.assert_allclose(got[:, 1], np.cos(d), rtol=2e-16, atol=0)


def test_rotate_is_the_complex_product():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(2, 50)) + 1j * rng.normal(size=(2, 50))
    got = np.array(
        [kernel.rotate(p.real, p.imag, q.real, q.imag) for p, q in zip(a, b, strict=True)]
    )
    np.testing.assert_allclose(got[:, 0] + 1j * got[:, 1], a * b, rtol=1e-15)


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        [
            "disturbance.freq_hz=7.3",
            "disturbance.damping=0.3",
            "disturbance.phase=1.1",
            "disturbance.amplitude=1.7",
            "reference.freq_hz=0.9",
            "reference.phase=0.4",
        ],
        ["disturbance.freq_hz=0.0", "disturbance.damping=0.8", "reference.freq_hz=0.0"],
    ],
    ids=["case1", "damped-off-model", "zero-frequency"],
)
def test_carried_phasors_reproduce_the_scenario_signal_functions(overrides):
    s = load_scenario("case1", ["duration=20.0", *overrides])
    sim = simulate(s, L_PAPER)
    assert not sim.diverged
    ref, dist = s.reference, s.disturbance
    y_ref = reference_signal(sim.t, ref.amplitude, ref.omega, ref.phase)
    t_dist = disturbance_torque(sim.t, dist.amplitude, dist.omega, dist.damping, dist.phase)
    # the functions themselves round their argument w t + phi to ~1e-13 at t = 20 s
    assert np.max(np.abs(sim.y_ref - y_ref)) < 1e-12
    assert np.max(np.abs(sim.t_dist - t_dist)) < 1e-12
    # exact at the anchors, where the recurrence restarts
    anchors = np.arange(0, s.n_steps, kernel.ANCHOR_EVERY)
    np.testing.assert_array_equal(sim.y_ref[anchors], y_ref[anchors])


def test_carried_sine_and_cosine_of_theta_track_the_angle():
    s = load_scenario("case2", ["duration=3.0"])
    loop = ClosedLoop.from_scenario(s, L_PAPER)
    state = loop.reset()
    worst = 0.0
    for _ in range(200):
        loop.step(state, 13)  # ends between anchors
        th = state.theta
        worst = max(
            worst,
            float(np.max(np.abs(state.x[:, kernel.ST.sin_theta] - np.sin(th)))),
            float(np.max(np.abs(state.x[:, kernel.ST.cos_theta] - np.cos(th)))),
        )
    assert worst < 1e-14


def test_splitting_a_run_into_calls_of_any_length_changes_nothing():
    s = load_scenario("case2", ["duration=1.4", "sensor.delay_steps=2", "sensor.noise_std=0.001"])
    noise = np.random.default_rng(5).standard_normal((1, s.n_steps))
    full = simulate(s, L_PAPER, noise=noise[0])
    loop = ClosedLoop.from_scenario(s, L_PAPER, max_delay=2)
    state = loop.reset()
    parts, k = [], 0
    for n in [7, 1, 13, 40, 3] * 100:
        n = min(n, s.n_steps - k)
        if n == 0:
            break
        parts.append(loop.step(state, n, noise=noise[:, k : k + n], record=True)[0])
        k += n
    traj = np.concatenate(parts)
    for sig, attr in (("theta", "y"), ("w_hat", "w_hat"), ("v", "v"), ("t_dist", "t_dist")):
        np.testing.assert_array_equal(traj[:, SIGNALS.index(sig)], getattr(full, attr))


def test_dynamics_sin_is_eq_25_given_the_sine_and_dynamics_uses_it():
    rng = np.random.default_rng(3)
    for _ in range(10):
        p = PendulumParams(
            m=rng.uniform(0.05, 2.0),
            l=rng.uniform(0.1, 2.0),
            b=rng.uniform(0.0, 0.1),
            k=rng.uniform(0.0, 1.0),
            K_N=rng.uniform(0.2, 2.0),
        )
        th, om, tau, td = rng.normal(scale=2.0, size=(4, 40))
        s = np.sin(th + 0.01)  # any sine value, not necessarily sin(th)
        expected = (p.m * p.g * p.l * s - p.b * om - p.k * th + tau + td) / (p.m * p.l**2)
        np.testing.assert_allclose(p.dynamics_sin(s, th, om, tau, td), expected, rtol=1e-13)
        np.testing.assert_array_equal(
            p.dynamics(th, om, tau, td), p.dynamics_sin(np.sin(th), th, om, tau, td)
        )


def test_feedback_linearization_is_its_gain_times_sin_y():
    """The kernel applies (32) as feedback_linearization(pi/2, plant) * sin(y)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        p = PendulumParams(
            m=rng.uniform(0.05, 2.0), l=rng.uniform(0.1, 2.0), K_N_nominal=rng.uniform(0.2, 2.0)
        )
        y = rng.uniform(-4.0, 4.0, 50)
        gain = feedback_linearization(0.5 * np.pi, p)
        assert gain == pytest.approx(-p.mgl / p.K_N_nominal, rel=1e-15)
        np.testing.assert_allclose(
            feedback_linearization(y, p), gain * np.sin(y), rtol=1e-15, atol=1e-15 * abs(gain)
        )


@pytest.mark.parametrize("feedforward", [False, True])
def test_kernel_applies_the_control_law_32(feedforward):
    """The recorded v is control_law(y_meas, u, w_hat, residual) at every sample."""
    s = load_scenario("case2", ["duration=0.5", "sensor.noise_std=1e-3", "sensor.delay_steps=2"])
    rng = np.random.default_rng(7)
    residual = 0.3 * np.sin(np.arange(s.n_steps) * 0.05)
    if feedforward:
        res = simulate(
            s, L_PAPER, seed=3, residual=residual, feedforward=ReferenceFeedforward.nominal(s.plant)
        )
    else:
        res = simulate(s, L_PAPER, noise=rng.standard_normal(s.n_steps), residual=residual)
    v = control_law(res.y_meas, res.u, res.w_hat, res.residual, s.plant)
    assert np.ptp(res.residual) > 0.1 and np.ptp(res.w_hat) > 0.1
    np.testing.assert_allclose(res.v, v, rtol=1e-13, atol=1e-13)


def test_constant_rows_are_filled_by_name():
    """Every PARAMS column of ClosedLoop.par holds the scenario value of its name."""
    s = load_scenario(
        "case2", ["sensor.delay_steps=3", "sensor.noise_std=2e-3", "disturbance.damping=0.4"]
    )
    ff = ReferenceFeedforward.nominal(s.plant)
    par = ClosedLoop.from_scenario(s, L_PAPER, feedforward=ff, residual_limit=4.0).par[0]
    col = {name: par[kernel.PARAM_INDEX[name]] for name in kernel.PARAMS}
    bl = s.backlash_operator()
    expected = {
        **{f: getattr(s.plant, f) for f in kernel.PlantView._fields},
        "backlash": 1.0,
        "delta1": bl.delta1,
        "delta2": bl.delta2,
        "slope_up": bl.slope_up,
        "slope_down": bl.slope_down,
        "ref_amplitude": s.reference.amplitude,
        "ref_omega": s.reference.omega,
        "ref_phase": s.reference.phase,
        "dist_amplitude": s.disturbance.amplitude,
        "dist_omega": s.disturbance.omega,
        "dist_decay": 0.4,
        "dist_phase": s.disturbance.phase,
        "noise_std": 2e-3,
        "quantization": s.sensor.quantization,
        "delay_steps": 3.0,
        "theta_limit": s.theta_limit,
        "dt": s.dt,
        "fl_gain": feedback_linearization(0.5 * np.pi, s.plant),
        "residual_limit": 4.0,
        "ff_shift_known": 1.0,
        "exo_table": 0.0,
        "slopes_drift": 0.0,
        "sensor_bias": 0.0,
        "residual_known": 1.0,
        "ref_lag_steps": 0.0,  # compared with y_ref(t) (reference_lag="none")
        "ref_lag_cos": 1.0,
        "ref_lag_sin": 0.0,
        **{f"ff_{k}": v for k, v in ff.kernel_coefficients(s.reference, s.dt)._asdict().items()},
    }
    for name, value in expected.items():
        assert col[name] == value, name
    rot = np.exp(1j * s.reference.omega * s.dt)
    assert (col["ref_rot_re"], col["ref_rot_im"]) == (rot.real, rot.imag)
    assert set(expected) | {"ref_rot_re", "ref_rot_im", "dist_rot_re", "dist_rot_im"} == set(
        kernel.PARAMS
    )
    assert kernel.PAR.dt == kernel.PARAMS.index("dt") and kernel.SIG.v == kernel.SIGNALS.index("v")


def test_chunk_sizes_and_padding_give_the_single_loop_numbers():
    """N = 1 (chunk 1), 5 (chunk 16) and 45 (two chunks of 32, padded) agree exactly."""
    base = load_scenario("case2", ["duration=0.3"])
    scenarios = [
        dataclasses.replace(base, plant=dataclasses.replace(base.plant, K_N=0.4 + 0.03 * i))
        for i in range(45)
    ]
    singles = [simulate(s, L_PAPER) for s in (scenarios[0], scenarios[4], scenarios[44])]
    for n in (5, 45):
        batch = simulate_batch(scenarios[:n], [L_PAPER] * n)
        for i, single in zip((0, 4, 44), singles, strict=True):
            if i < n:
                np.testing.assert_array_equal(batch[i].y, single.y)
                np.testing.assert_array_equal(batch[i].w_hat, single.w_hat)


def test_threaded_pieces_equal_one_call(monkeypatch):
    monkeypatch.setattr(kernel, "THREADS", 3)
    monkeypatch.setattr(kernel, "PARALLEL_MIN_ENVS", 10**9)
    s = load_scenario("case2", ["duration=0.5", "sensor.noise_std=0.001"])
    rng = np.random.default_rng(6)
    scenarios = [
        dataclasses.replace(s, plant=dataclasses.replace(s.plant, K_N=k))
        for k in rng.uniform(0.3, 1.7, 200)
    ]
    noise = rng.standard_normal((200, 30))
    one = ClosedLoop.from_scenarios(scenarios, L_PAPER)
    split = ClosedLoop.from_scenarios(scenarios, L_PAPER)
    a, b = one.reset(), split.reset()
    one.step(a, 30, noise=noise)
    monkeypatch.setattr(kernel, "PARALLEL_MIN_ENVS", 64)
    split.step(b, 30, noise=noise)
    np.testing.assert_array_equal(a.xs, b.xs)
    np.testing.assert_array_equal(a.sgs, b.sgs)


def test_batched_install_equals_installing_one_by_one():
    a = load_scenario("case1", ["duration=0.3"])
    b = load_scenario("case2", ["duration=0.3", "sensor.delay_steps=1"])
    L0 = a.augmented_system().place((-8, -12, -18, -24, -34))
    scen = [b, a, b]
    gains = [L_PAPER, None, L0]
    one = ClosedLoop.from_scenarios([a] * 4, max_delay=1)
    many = ClosedLoop.from_scenarios([a] * 4, max_delay=1)
    for i, s, L in zip((3, 0, 1), scen, gains, strict=True):
        one.set_env(i, s, L)
    many.set_envs([3, 0, 1], scen, gains)
    np.testing.assert_array_equal(one._C, many._C)
    assert one.scenarios == many.scenarios
    sa, sb = one.reset(), many.reset()
    np.testing.assert_array_equal(one.step(sa, 50, record=True), many.step(sb, 50, record=True))


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_one_sample_is_rk4_of_the_plant_with_the_torque_held(case):
    """Each sample's plant step is one classical RK4 step of (25): against a plain RK4 of
    ``PendulumParams.dynamics`` (np.sin at the stages, T_dist from its function at t,
    t + dt/2, t + dt) to rounding (the kernel's stage sines are offsets from the carried
    sine), and against solve_ivp of the same interval at tight tolerance to RK4's local
    error."""
    from scipy.integrate import solve_ivp

    s = load_scenario(case)
    p, dist = s.plant, s.disturbance
    loop = ClosedLoop.from_scenario(s, L_PAPER)
    state = loop.reset()
    loop.step(state, 37)  # somewhere inside an episode, between anchors
    for _ in range(5):
        th, om, t = float(state.theta[0]), float(state.omega[0]), float(state.t[0])
        traj = loop.step(state, 1, record=True)[0]
        t_in = traj[0, SIGNALS.index("torque")]
        dt = s.dt

        def f(tt, x, t_in=t_in):
            td = disturbance_torque(tt, dist.amplitude, dist.omega, dist.damping, dist.phase)
            return np.array([x[1], p.dynamics(x[0], x[1], t_in, td)])

        x0 = np.array([th, om])
        k1 = f(t, x0)
        k2 = f(t + dt / 2, x0 + dt / 2 * k1)
        k3 = f(t + dt / 2, x0 + dt / 2 * k2)
        k4 = f(t + dt, x0 + dt * k3)
        rk4 = x0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = np.array([state.theta[0], state.omega[0]])
        np.testing.assert_allclose(got, rk4, rtol=1e-13, atol=1e-15)
        exact = solve_ivp(f, (t, t + dt), x0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
        # RK4's local (truncation) error, O(dt^5): 2e-13 in the angle and 4e-12 in the rate
        # at dt = 1 ms on these cases; an error in a stage's weight or time is O(dt^2)
        np.testing.assert_allclose(got, exact, rtol=0, atol=1e-11)
