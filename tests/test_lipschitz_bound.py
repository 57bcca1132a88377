"""dob.lipschitz_bound: the actor's Lipschitz bound holds by construction, as certify reads it."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from agents.config import load_agent_config, parse_config
from agents.jacobian import OBSERVATION_CHANNELS
from agents.lipschitz import network_of_modules
from agents.spectral import LipschitzProjection
from dob_env.envs.observation import OBSERVATION_NAMES, observation_space

BOUND, SCALE = 0.15, 0.5
LOOP = np.array([OBSERVATION_CHANNELS[n] is not None for n in OBSERVATION_NAMES])


def _setup(seed: int):
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    policy = ActorCriticPolicy(
        observation_space(),
        spaces.Box(-1.0, 1.0, (1,), np.float32),
        lambda _: 1e-1,  # a large step: the projection has work to do after it
        net_arch=[32, 32],
    )
    with torch.no_grad():  # random weights far above the bound
        for p in policy.parameters():
            p.normal_()
    var = rng.uniform(1e-4, 4.0, len(OBSERVATION_NAMES))
    vn = SimpleNamespace(norm_obs=True, epsilon=1e-8, obs_rms=SimpleNamespace(var=var))
    cb = LipschitzProjection(BOUND, SCALE, OBSERVATION_NAMES, vn)
    cb.model = SimpleNamespace(policy=policy)
    return policy, vn, cb


def _certified(policy, var) -> float:
    """What dob certify multiplies by ||H_raw||: its layer-norm bound x the largest loop gain."""
    gain = 1.0 / np.sqrt(var + 1e-8)
    modules = [*policy.mlp_extractor.policy_net, policy.action_net]
    net = network_of_modules(modules, input_gain=gain, output_scale=SCALE, names=OBSERVATION_NAMES)
    loop = [n for n, keep in zip(OBSERVATION_NAMES, LOOP, strict=True) if keep]
    r = net.restricted(loop)
    return r.layer_bound() * float(np.max(r.input_gain))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_certified_bound_holds_for_random_weights_and_after_an_optimizer_step(seed):
    policy, vn, cb = _setup(seed)
    assert _certified(policy, vn.obs_rms.var) > 10 * BOUND  # the test can fail
    cb._on_training_start()
    assert _certified(policy, vn.obs_rms.var) <= BOUND
    before = [p.detach().clone() for p in policy.mlp_extractor.policy_net.parameters()]
    obs = torch.as_tensor(
        np.random.default_rng(seed).normal(size=(64, len(LOOP))), dtype=torch.float32
    )
    for _ in range(3):
        loss = -(policy.action_net(policy.mlp_extractor.forward_actor(obs)) ** 2).sum()
        policy.optimizer.zero_grad()
        loss.backward()
        policy.optimizer.step()  # the post-step hook projects
    moved = any(
        not torch.equal(a, b)
        for a, b in zip(before, policy.mlp_extractor.policy_net.parameters(), strict=True)
    )
    assert moved
    assert _certified(policy, vn.obs_rms.var) <= BOUND


def test_a_normalization_that_narrows_projects_again_at_the_next_step():
    policy, vn, cb = _setup(2)
    cb._on_training_start()
    vn.obs_rms.var = vn.obs_rms.var * 0.25  # every gain doubles
    assert _certified(policy, vn.obs_rms.var) > BOUND
    cb._on_step()
    assert _certified(policy, vn.obs_rms.var) <= BOUND


@pytest.mark.parametrize(
    ("value", "algo"),
    [
        (-0.1, "ppo"),
        (0.0, "ppo"),
        (float("nan"), "ppo"),
        ("abc", "ppo"),
        (True, "ppo"),
        (0.1, "sac"),
    ],
)
def test_a_bad_lipschitz_bound_names_the_field(value, algo):
    data = {
        "dob": {"name": "x", "algo": algo, "lipschitz_bound": value},
        "dob_env/BacklashPendulumResidual-v1": {"n_envs": 2},
    }
    with pytest.raises(ValueError) as err:  # ConfigError; NonFiniteError for NaN
        parse_config(data)
    assert err.value.field == "dob.lipschitz_bound"


def test_the_shipped_config_sets_the_bound():
    assert load_agent_config("residual_lipschitz").agent.lipschitz_bound == pytest.approx(0.15)
