"""The policy's Jacobian and Lipschitz bounds (agents.jacobian, agents.lipschitz) against references."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.classical import TwoDofAgent
from agents.jacobian import channel_gains, physical_jacobian, sb3_actor, sb3_jacobian
from agents.linear import LinearFeedbackAgent
from agents.lipschitz import FeedforwardNetwork, lipsdp_neuron
from agents.registry import load_agent
from dob_env.analysis.lifted import CHANNELS
from dob_env.envs.observation import OBS_BOUND, OBSERVATION_NAMES, SCALES
from dob_env.errors import ConfigError

LOOP = [n for n in OBSERVATION_NAMES if not n.startswith("reference")]


@pytest.fixture(scope="module")
def residual():
    torch.set_num_threads(1)
    return load_agent("residual@0")


def _states(agent, n=64, seed=0):
    """Observations around the training statistics, mostly inside the action's range."""
    rng = np.random.default_rng(seed)
    obs = agent.obs_mean + 0.3 * np.sqrt(agent.obs_var) * rng.standard_normal((n, 11))
    return obs.astype(np.float32)


def test_autograd_jacobian_equals_finite_differences_of_the_actor(residual):
    obs = _states(residual)
    J, a = sb3_jacobian(residual, obs)
    forward, _ = sb3_actor(residual)
    x = torch.tensor(obs, dtype=torch.float64)
    h = 1e-6
    fd = np.empty_like(J)
    for i in range(11):
        e = torch.zeros(11, dtype=torch.float64)
        e[i] = h
        fd[:, i] = ((forward(x + e) - forward(x - e)) / (2 * h)).numpy()[:, 0]
    assert np.max(np.abs(J)) > 1.0
    np.testing.assert_allclose(J, fd, atol=1e-6 * np.max(np.abs(J)))
    # the float64 actor is the agent's own policy
    np.testing.assert_allclose(a, residual.predict(obs)[0][:, 0], atol=1e-5)


def test_jacobian_is_zero_where_the_action_is_clipped(residual):
    obs = _states(residual, n=256, seed=1) * np.float32(20.0)
    J, a = sb3_jacobian(residual, obs)
    clipped = np.abs(a) >= 1.0
    assert clipped.any()
    assert np.all(J[clipped] == 0.0)


def test_physical_jacobian_of_a_linear_policy_is_its_gains():
    gains = {"tracking_error": 12.0, "w_hat": -0.3, "angle_rate_estimate": 0.7, "last_action": 0.2}
    agent = LinearFeedbackAgent(gains, action_scale=2.0)
    obs = np.zeros((3, 11))
    P = physical_jacobian(agent.observation_jacobian(obs), OBSERVATION_NAMES, 2.0)
    for i, n in enumerate(OBSERVATION_NAMES):
        np.testing.assert_allclose(P[:, i], gains.get(n, 0.0), rtol=1e-14, atol=0)
    rows = channel_gains(agent.observation_jacobian(obs), obs, OBSERVATION_NAMES, 2.0)
    assert rows[0, CHANNELS.index("e")] == pytest.approx(12.0)
    assert rows[0, CHANNELS.index("correction")] == pytest.approx(0.2)
    # an entry the env clipped at its bound has no slope
    obs[1, OBSERVATION_NAMES.index("tracking_error")] = OBS_BOUND
    rows = channel_gains(agent.observation_jacobian(obs), obs, OBSERVATION_NAMES, 2.0)
    assert rows[1, CHANNELS.index("e")] == 0.0
    assert rows[0, CHANNELS.index("e")] == pytest.approx(12.0)


def test_linear_agent_acts_as_its_formula():
    agent = LinearFeedbackAgent({"tracking_error": 5.0}, action_scale=1.0)
    obs = np.zeros(11, np.float32)
    obs[0] = 0.5  # 0.05 rad
    a, _ = agent.predict(obs)
    assert a[0] == pytest.approx(5.0 * 0.5 * SCALES["tracking_error"], rel=1e-6)
    with pytest.raises(ConfigError, match="gains"):
        LinearFeedbackAgent({"no_such_entry": 1.0})


def test_lipschitz_bounds_cover_every_gradient_seen(residual):
    net = residual.network().restricted(LOOP)
    J, _ = sb3_jacobian(residual, _states(residual, n=2000, seed=2))
    idx = [OBSERVATION_NAMES.index(n) for n in LOOP]
    scale = net.output_scale
    grad = scale * J[:, idx] / net.input_gain  # N m per normalized unit
    seen = float(np.max(np.linalg.norm(grad, axis=1)))
    # the shipped policy's gradients are not trivial (about 0.24 N m per normalized unit for
    # residual@0, at 0.5 N m per unit action)
    assert 0.1 < seen <= net.layer_bound()
    assert seen <= net.path_bound()
    assert np.all(np.max(np.abs(grad), axis=0) <= net.path_bounds() * (1 + 1e-12))


def test_lipsdp_is_exact_on_a_single_neuron_and_between_the_bounds_on_a_small_net():
    w1 = np.array([[3.0, -4.0]])
    w2 = np.array([[2.0]])
    one = FeedforwardNetwork((w1, w2), ((0.0, 1.0),), np.ones(2), 1.5, ("a", "b"))
    res = lipsdp_neuron(one, eps=1e-6)
    assert res.bound == pytest.approx(1.5 * 2.0 * 5.0, rel=2e-3)  # s |w2| ||w1||
    assert res.bound >= 1.5 * 2.0 * 5.0 * (1 - 1e-9)  # an upper bound, after the re-check
    rng = np.random.default_rng(0)
    W = (rng.standard_normal((6, 3)), rng.standard_normal((6, 6)), rng.standard_normal((1, 6)))
    net = FeedforwardNetwork(W, ((0.0, 1.0), (0.0, 1.0)), np.ones(3), 1.0, ("a", "b", "c"))
    res = lipsdp_neuron(net, eps=1e-6)
    # the largest gradient over many points of the tanh network is a lower bound
    x = torch.tensor(rng.standard_normal((20000, 3)) * 2.0, requires_grad=True)
    Wt = [torch.tensor(M) for M in W]
    y = (Wt[2] @ torch.tanh(Wt[1] @ torch.tanh(Wt[0] @ x.T))).sum()
    (g,) = torch.autograd.grad(y, x)
    seen = float(g.norm(dim=1).max())
    assert seen <= res.bound <= net.layer_bound() * (1 + 1e-9)
    assert math.isfinite(res.bound)


def test_classical_agents_have_zero_jacobian_and_zero_bounds():
    agent = TwoDofAgent()
    assert np.all(agent.observation_jacobian(np.ones((4, 11))) == 0.0)
    net = agent.network()
    assert net.layer_bound() == 0.0
    assert net.path_bound() == 0.0
    assert lipsdp_neuron(net).bound == 0.0
