"""The lifted loop of dob_env.analysis.lifted against python-control and the simulator."""

from __future__ import annotations

import dataclasses
import warnings

import control as ct
import numpy as np
import pytest

from agents.jacobian import channel_gains
from agents.linear import LinearFeedbackAgent
from dob_env.analysis.lifted import CHANNELS, LiftedLoop, top_lyapunov_exponent
from dob_env.analysis.sampled import INPUTS, OUTPUTS, SampledLoop
from dob_env.designs import load_design
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.errors import ConfigError
from dob_env.sim.scenarios import load_scenario

CASE = load_scenario("case2")
AUG = CASE.augmented_system()
L_ROBUST = load_design("nlp_robust")
LOOP = SampledLoop(CASE.plant, CASE.controller, AUG, L_ROBUST, 1e-3)
ZERO = np.zeros(len(CHANNELS))
#: Frequencies [rad/sample] of python-control's disk margins on the 1 kHz loop.
OMEGA = np.linspace(1e-4, np.pi / 1e-3, 20001)


def _row(**gains) -> np.ndarray:
    g = np.zeros(len(CHANNELS))
    for name, value in gains.items():
        g[CHANNELS.index(name)] = value
    return g


def _open_loop(closed: ct.StateSpace) -> ct.StateSpace:
    """The loop broken at the plant input, from the closed-loop map q -> v: L = -G/(1 + G)."""
    return ct.feedback(-closed, 1, sign=+1)


def _with_e_gain(loop: SampledLoop, K: float, K_N: float) -> ct.StateSpace:
    """q -> v of the 1 kHz loop with a policy rho_{k+1} = K e_k, by python-control interconnection."""
    sys = loop.system(K_N)
    plant = ct.ss(sys.A, sys.B, sys.C, sys.D, sys.dt, inputs=list(INPUTS), outputs=list(OUTPUTS))
    plant.name = "loop"
    policy = ct.ss([[0.0]], [[K]], [[1.0]], [[0.0]], sys.dt, inputs=["e"], outputs=["r"])
    policy.name = "policy"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # unused inputs and outputs of the interconnection
        return ct.interconnect(
            [plant, policy],
            connections=[["loop.r", "policy.r"], ["policy.e", "loop.e"]],
            inplist=["loop.q"],
            outlist=["loop.v"],
        )


def test_base_disk_margin_equals_python_control_disk_margins():
    lifted = LiftedLoop(LOOP, 10)
    dm = lifted.disk_margin(ZERO)
    G = LOOP.system()[OUTPUTS.index("v"), INPUTS.index("q")]
    DM, DGM, DPM = ct.disk_margins(_open_loop(G), OMEGA)
    # the lifted value is exact (ab13dd); python-control's is the minimum over its grid
    assert dm.alpha == pytest.approx(DM, rel=2e-5)
    assert dm.alpha <= DM * (1 + 1e-9)
    assert dm.gain_margin_db == pytest.approx(DGM, rel=1e-4)
    assert dm.phase_margin_deg == pytest.approx(DPM, rel=1e-4)


def test_lifting_keeps_the_base_loops_norms_and_eigenvalues():
    for n_sub in (1, 10):
        lifted = LiftedLoop(LOOP, n_sub)
        assert lifted.wu_t(ZERO) == pytest.approx(LOOP.wu_t().value, rel=1e-6)
        rho = LOOP.spectral_radius()
        assert lifted.spectral_radius(ZERO) == pytest.approx(rho**n_sub, rel=1e-10)
    lo, hi = LOOP.stable_slopes(high=4.0)
    got = LiftedLoop(LOOP, 10).stable_slopes(ZERO)
    np.testing.assert_allclose(got, [lo, hi], rtol=2e-4)


@pytest.mark.parametrize("K", [-2.0, 3.0])
def test_a_linear_policy_gives_python_controls_margins_of_the_loop_with_gain_K(K):
    # a = K e at the physics rate (one period = one sample): the loop is LTI at 1 kHz and
    # python-control builds it from the SampledLoop system and a one-sample-lag gain block
    K_N = 0.75
    closed = _with_e_gain(LOOP, K, K_N)
    lifted = LiftedLoop(LOOP, 1)
    g = _row(e=K)
    rho = float(np.max(np.abs(np.linalg.eigvals(closed.A))))
    assert lifted.spectral_radius(g, K_N=K_N) == pytest.approx(rho, rel=1e-12)
    DM, _, DPM = ct.disk_margins(_open_loop(closed), OMEGA)
    dm = lifted.disk_margin(g, K_N=K_N)
    assert dm.alpha == pytest.approx(DM, rel=2e-5)
    assert dm.phase_margin_deg == pytest.approx(DPM, rel=1e-4)
    peak = np.max(np.abs(closed(np.exp(1j * OMEGA * 1e-3))))
    assert lifted.wu_t(g, K_N=K_N) == pytest.approx(
        CASE.plant.uncertainty_weight() * peak, rel=1e-5
    )


def test_a_zero_policy_gives_the_base_loops_margins_exactly():
    lifted = LiftedLoop(LOOP, 10)
    z = lifted.disk_margin(ZERO)
    # the zero row in a loop with the residual at its bound on some samples changes nothing
    masked = lifted.disk_margin(ZERO, mask=np.r_[np.zeros(4), np.ones(6)])
    assert z == masked
    assert lifted.wu_t(ZERO) == lifted.wu_t(ZERO, mask=np.zeros(10))
    assert lifted.delay_margin(ZERO) == LiftedLoop(LOOP, 1).delay_margin(ZERO)


def test_delay_margin_is_the_first_destabilizing_sensor_delay():
    lifted = LiftedLoop(LOOP, 10)
    k = int(lifted.delay_margin(ZERO))
    assert k >= 1
    delayed = dataclasses.replace(LOOP, delay_steps=k)
    assert delayed.spectral_radius() < 1.0
    assert dataclasses.replace(LOOP, delay_steps=k + 1).spectral_radius() >= 1.0


def _monodromy(loop: SampledLoop, g: np.ndarray, n_sub: int, K_N: float) -> np.ndarray:
    """The period map written sample by sample (no lifting formulas): an independent reference."""
    A, B, C, _ = loop.matrices(K_N)
    ir = INPUTS.index("r")
    rows = {n: C[OUTPUTS.index(n)] for n in ("e", "w_hat", "w_hat_modes", "y", "ydot_hat")}
    rows["innovation"] = C[OUTPUTS.index("y")] - C[OUTPUTS.index("y_hat")]
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    for j in range(n + 1):
        x, rho = np.eye(n + 1)[j, :n], np.eye(n + 1)[j, n]
        for i in range(n_sub):
            if i == n_sub - 1:
                obs = {c: rows[c] @ x for c in rows}
            x = A @ x + B[:, ir] * rho
        new = sum(g[CHANNELS.index(c)] * v for c, v in obs.items())
        new += (g[CHANNELS.index("correction")] + g[CHANNELS.index("residual")]) * rho
        M[:n, j], M[n, j] = x, new
    return M


def test_transition_equals_the_period_map_written_sample_by_sample():
    g = _row(e=4.0, w_hat=0.2, w_hat_modes=-0.1, y=1.0, ydot_hat=-0.3, innovation=30.0)
    g += _row(correction=0.4, residual=-0.2)
    for K_N in (0.25, 1.0, 1.75):
        M = _monodromy(LOOP, g, 10, K_N)
        np.testing.assert_allclose(LiftedLoop(LOOP, 10).transition(g, K_N=K_N), M, atol=1e-12)


@pytest.mark.parametrize(("delay", "hold", "K_N"), [(0, "zoh", 1.0), (2, "foh", 0.75)])
def test_lifted_loop_reproduces_the_env_driven_by_a_linear_policy(delay, hold, K_N):
    # the residual env at small amplitude (no backlash, reference or disturbance, ideal
    # sensor with a delay), driven by a linear policy of every loop channel plus a PRBS
    # probe; the lifted loop with the same gains and probe gives the same samples
    gains = {
        "tracking_error": 3.0,
        "w_hat": 0.1,
        "w_hat_modes": -0.05,
        "angle_rate_estimate": -0.05,
        "innovation": 20.0,
        "last_action": 0.3,
        "residual": 0.1,
    }
    agent = LinearFeedbackAgent(gains, action_scale=1.0, loop={"observer_hold": hold})
    s = CASE.with_overrides(
        {
            "backlash.enabled": False,
            "plant.K_N": K_N,
            "disturbance.amplitude": 0.0,
            "reference.amplitude": 0.0,
            "sensor.delay_steps": delay,
            "duration": 2.0,
        }
    )
    env = BacklashPendulumResidualEnv(s, residual_limit=100.0, **agent.env_kwargs)
    steps = 150
    probe = 1e-3 * np.random.default_rng(5).choice([-1.0, 1.0], size=steps + 1)
    obs, _ = env.reset(seed=0)
    sim = np.empty((steps, 3))
    for j in range(steps):
        a = agent.predict(obs)[0] + probe[j] / agent.action_scale
        obs, _, term, _, info = env.step(a.astype(np.float32))
        assert not term
        sim[j] = info["e_meas"], info["w_hat"], info["v"]
    loop = SampledLoop(
        s.plant, s.controller, AUG, L_ROBUST, 1e-3, delay_steps=delay, observer_hold=hold
    )
    lifted = LiftedLoop(loop, 10)
    row = channel_gains(
        agent.observation_jacobian(np.zeros((1, 11))), np.zeros((1, 11)), env.observation_names, 1.0
    )[0]
    sys = lifted.system(row, K_N=K_N)
    x0 = np.zeros(sys.nstates)
    x0[-1] = probe[0]
    u = np.zeros((sys.ninputs, steps))
    u[-1] = probe[1 : steps + 1]
    resp = ct.forced_response(sys, T=np.arange(steps) * lifted.dt, U=u, X0=x0)
    y = resp.outputs
    lin = np.stack([y[sys.output_labels.index("e")], y[sys.output_labels.index("w_hat")], y[9]], 1)
    assert np.max(np.abs(lin[:, 0])) > 1e-6
    scale = np.max(np.abs(lin), axis=0)
    # float32 observations feed the policy: agreement to their rounding (6e-8 measured)
    assert np.max(np.abs(sim - lin) / scale) < 1e-6


def test_lyapunov_exponent_of_a_frozen_loop_is_its_spectral_radius_rate():
    lifted = LiftedLoop(LOOP, 10)
    g = _row(e=2.0, ydot_hat=-0.1)
    steps = 3000
    lam = top_lyapunov_exponent(lifted, np.tile(g, (steps, 1)), burn_in=500)
    rho = float(lifted.spectral_radius(g))
    assert lam == pytest.approx(np.log(rho) / lifted.dt, rel=2e-2)
    unstable = _row(e=60.0)
    assert lifted.spectral_radius(unstable) > 1.0
    assert top_lyapunov_exponent(lifted, np.tile(unstable, (400, 1)), burn_in=100) > 0.0


def test_bad_arguments_name_the_field():
    lifted = LiftedLoop(LOOP, 10)
    with pytest.raises(ConfigError, match="gains"):
        lifted.transition(np.zeros(3))
    with pytest.raises(ConfigError, match="masks"):
        lifted.transition(ZERO, masks=np.full(10, 2.0))
    with pytest.raises(ConfigError, match="n_sub"):
        LiftedLoop(LOOP, 0)
    with pytest.raises(ConfigError, match="burn_in"):
        top_lyapunov_exponent(lifted, np.zeros((5, len(CHANNELS))), burn_in=5)
