"""The asymmetric actor-critic: the critic reads simulator truth, the actor never does."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from gymnasium import spaces

from agents import load_run
from agents.asymmetric import AsymmetricActorCriticPolicy
from agents.config import load_agent_config, parse_config
from dob_env.envs.observation import OBSERVATION_NAMES, PRIVILEGED_NAMES, observation_space
from dob_env.errors import ConfigError
from train.training.run import train

N_ACTOR = len(OBSERVATION_NAMES)


def _policy(seed: int = 0) -> AsymmetricActorCriticPolicy:
    torch.manual_seed(seed)
    return AsymmetricActorCriticPolicy(
        observation_space(privileged=True),
        spaces.Box(-1.0, 1.0, (1,), np.float32),
        lambda _: 3e-4,
        actor_entries=N_ACTOR,
        net_arch=[16, 16],
    )


def _with_other_truth(obs: np.ndarray, rng) -> np.ndarray:
    other = obs.copy()
    other[:, N_ACTOR:] = rng.uniform(-5.0, 5.0, other[:, N_ACTOR:].shape)
    return other


def test_the_actor_ignores_the_privileged_entries_and_the_critic_reads_them():
    policy = _policy()
    rng = np.random.default_rng(0)
    obs = rng.uniform(-2.0, 2.0, (8, N_ACTOR + len(PRIVILEGED_NAMES))).astype(np.float32)
    other = _with_other_truth(obs, rng)
    t, t_other = torch.as_tensor(obs), torch.as_tensor(other)
    with torch.no_grad():
        mean = policy.get_distribution(t).distribution.mean
        mean_other = policy.get_distribution(t_other).distribution.mean
        value, value_other = policy.predict_values(t), policy.predict_values(t_other)
        _, value_fwd, _ = policy(t)
    np.testing.assert_array_equal(mean.numpy(), mean_other.numpy())
    assert np.all(np.abs(value.numpy() - value_other.numpy()) > 0)
    np.testing.assert_array_equal(value_fwd.numpy(), value.numpy())
    # the measurable entries do move the actor
    moved = obs.copy()
    moved[:, 0] += 1.0
    with torch.no_grad():
        mean_moved = policy.get_distribution(torch.as_tensor(moved)).distribution.mean
    assert np.all(np.abs(mean_moved.numpy() - mean.numpy()) > 0)


def test_its_actor_gets_no_gradient_through_the_privileged_entries():
    policy = _policy()
    obs = torch.ones((4, N_ACTOR + len(PRIVILEGED_NAMES)), requires_grad=True)
    policy.get_distribution(obs).distribution.mean.sum().backward()
    grad = obs.grad.numpy()
    assert np.all(grad[:, N_ACTOR:] == 0.0) and np.any(grad[:, :N_ACTOR] != 0.0)


def _asym_config(**agent_changes):
    cfg = load_agent_config("residual_asym").replace(n_timesteps=256, n_envs=2)
    ev = dataclasses.replace(cfg.agent.eval, episodes=1, every=0)
    agent = dataclasses.replace(cfg.agent, eval=ev, checkpoint_every=0, **agent_changes)
    hp = {**cfg.hyperparams, "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    return dataclasses.replace(cfg, agent=agent, hyperparams=hp)


def test_a_trained_asymmetric_agent_acts_on_the_measurement_alone(tmp_path):
    train(_asym_config(), tmp_path / "r", progress=False)
    agent = load_run(tmp_path / "r", trust=True)
    assert isinstance(agent.model.policy, AsymmetricActorCriticPolicy)
    assert agent.model.policy.actor_entries == N_ACTOR
    rng = np.random.default_rng(1)
    obs = rng.uniform(-2.0, 2.0, (5, N_ACTOR + len(PRIVILEGED_NAMES))).astype(np.float32)
    a, _ = agent.predict(obs, None, np.ones(5, bool))
    b, _ = agent.predict(_with_other_truth(obs, rng), None, np.ones(5, bool))
    np.testing.assert_array_equal(a, b)
    # the direct actor (the evaluator's fast path) is the policy's own predict
    direct, _ = agent.model.predict(agent.normalize(obs), deterministic=True)
    np.testing.assert_allclose(a, direct, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    ("dob", "message"),
    [
        ({"env_kwargs": {"base": "two-dof"}}, "needs dob.env_kwargs.privileged: true"),
        ({"algo": "sac", "env_kwargs": {"privileged": True}}, "needs ppo or a2c"),
        ({"asymmetric_critic": "yes", "env_kwargs": {"privileged": True}}, "expected true or"),
    ],
)
def test_a_bad_asymmetric_config_names_the_key(dob, message):
    data = {
        "dob": {"name": "x", "asymmetric_critic": True, **dob},
        "dob_env/BacklashPendulumResidual-v1": {"n_envs": 2},
    }
    with pytest.raises(ConfigError, match=message) as err:
        parse_config(data)
    assert err.value.field == "dob.asymmetric_critic"
