"""The agents: one predict interface, the registry, trust for foreign model files."""

from __future__ import annotations

import numpy as np
import pytest

from agents import (
    NAMES,
    FixedGainAgent,
    SB3Agent,
    TwoDofAgent,
    ZeroResidualAgent,
    describe_agents,
    gain_for,
    load_agent,
)
from agents.learned import is_shipped, load_run
from dob_env.envs.gain import GainTask
from dob_env.errors import ConfigError
from dob_env.sim.randomization import load_distribution


@pytest.mark.parametrize("spec", ["dob", "two-dof", "dob:none", "dob:paper", "dob:l0"])
def test_classical_agents_predict_zero_for_one_and_for_a_batch(spec):
    agent = load_agent(spec)
    a, state = agent.predict(np.ones(11, np.float32))
    assert a.shape == (1,) and a.dtype == np.float32 and not a.any() and state is None
    a, _ = agent.predict(np.ones((4, 11), np.float32), None, np.ones(4, bool))
    assert a.shape == (4, 1) and not a.any()


def test_classical_agents_choose_their_loop():
    assert ZeroResidualAgent().env_kwargs == {"controller": "nlp_robust", "base": "dob"}
    assert TwoDofAgent().env_kwargs == {"controller": "nlp_robust", "base": "two-dof"}
    assert load_agent("dob:none").env_kwargs["controller"] == "none"
    assert "inverse-model" in TwoDofAgent.__doc__  # the derivation is documented


def test_registry_lists_the_required_names_once_each():
    assert {"dob", "two-dof", "cmaes", "residual", "gain"} <= set(NAMES)
    names = [row[0] for row in describe_agents()]
    assert len(names) == len(set(names))
    assert {"dob:none", "dob:l0", "dob:paper", "dob:nlp_implementable"} <= set(names)


def test_dob_agents_and_the_manual_use_one_vocabulary_of_kinds(capsys):
    """classical / learned / gain, and each agent of the manual's table of the same kind."""
    import re
    from pathlib import Path

    from agents.registry import AGENT_KINDS
    from train.cli import main

    assert main(["agents"]) == 0
    printed = dict(line.split()[:2] for line in capsys.readouterr().out.splitlines())
    assert set(printed.values()) == set(AGENT_KINDS) == {"classical", "learned", "gain"}
    assert printed == {name: kind for name, kind, _ in describe_agents()}
    manual = (Path(__file__).resolve().parents[1] / "docs" / "agents.rst").read_text()
    table = manual.split("   * - agent\n     - kind\n     - what it is\n")[1].split("\n\n")[0]
    # a list-table row: "   * - names", then "     - kind", then the description
    rows = re.findall(r"^   \* - (.+)\n     - (.+)$", table, flags=re.M)
    assert len(rows) >= 10
    for names, kind in rows:
        assert kind.strip() in AGENT_KINDS, kind
        for name in re.findall(r"``([^`]+)``", names):
            assert printed[name] == kind.strip(), name


@pytest.mark.parametrize(
    ("spec", "pattern"),
    [("nope", "registered agent"), ("dob:wrong", "controller"), ("residual@99", "seeds")],
)
def test_unknown_agent_specs_raise_config_error(spec, pattern, monkeypatch):
    with pytest.raises(ConfigError, match=pattern):
        load_agent(spec)


def test_a_run_folder_outside_the_package_needs_trust(tmp_path):
    (tmp_path / "config.yml").write_text("dob: {name: x}\n")
    with pytest.raises(ConfigError, match="trust") as err:
        load_run(tmp_path)
    assert err.value.field == "trust"
    assert not is_shipped(tmp_path)


class _EchoModel:
    """A stand-in SB3 model: returns the first entry of each (normalized) observation."""

    def __init__(self, dim: int) -> None:
        from gymnasium import spaces

        self.observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.action_space = spaces.Box(-1, 1, (1,), np.float32)
        self.seen: list[np.ndarray] = []

    def predict(self, obs, deterministic=True):
        self.seen.append(obs.copy())
        return obs[:, :1], None


def test_sb3_agent_stacks_frames_as_vec_frame_stack_does():
    # reference: SB3's VecFrameStack on a one-dimensional counter env
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    class Counter(gym.Env):
        def __init__(self):
            self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
            self.action_space = spaces.Box(-1, 1, (1,), np.float32)
            self.k = 0

        def reset(self, *, seed=None, options=None):
            self.k = 0
            return np.array([0.0, 0.0], np.float32), {}

        def step(self, action):
            self.k += 1
            return np.array([self.k, -self.k], np.float32), 0.0, False, False, {}

    venv = VecFrameStack(DummyVecEnv([Counter]), 3)
    ref = [venv.reset()]
    for _ in range(4):
        ref.append(venv.step(np.zeros((1, 1)))[0])
    agent = SB3Agent("x", _EchoModel(6), frame_stack=3)
    state = None
    obs = np.array([[0.0, 0.0]])
    for k, want in enumerate(ref):
        _, state = agent.predict(obs, state, np.array([k == 0]))
        np.testing.assert_array_equal(agent.model.seen[-1], want)
        obs = np.array([[k + 1.0, -(k + 1.0)]])


def test_sb3_agent_normalizes_like_vec_normalize():
    mean, var = np.array([1.0, -2.0]), np.array([4.0, 0.25])
    agent = SB3Agent("x", _EchoModel(2), obs_mean=mean, obs_var=var, clip_obs=3.0)
    agent.predict(np.array([5.0, 100.0]))
    got = agent.model.seen[-1][0]
    want = np.clip((np.array([5.0, 100.0]) - mean) / np.sqrt(var + 1e-8), -3, 3)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_fixed_gain_agent_round_trips_its_file_and_maps_to_the_env_gain(tmp_path):
    action = np.array([0.1, -0.2, 0.3, 0.0, -0.5])
    path = tmp_path / "g.yaml"
    path.write_text(f"name: g\naction: {action.tolist()}\n")
    agent = FixedGainAgent.from_file(path)
    a, _ = agent.predict(np.zeros((3, 12), np.float32))
    np.testing.assert_allclose(a, np.tile(action, (3, 1)), rtol=1e-6)
    # the gain of an action is the gain env's own (its info["L"])
    import gymnasium as gym

    from dob_env.envs import GAIN_ID

    env = gym.make(GAIN_ID, metrics=False)
    env.reset(seed=3)
    *_, info = env.step(action.astype(np.float32))
    s = env.unwrapped.episode.scenario
    L = gain_for(GainTask("train", metrics=False), s, action.astype(np.float32))
    np.testing.assert_allclose(L, info["L"], rtol=1e-12)


def test_fixed_gain_agent_rejects_out_of_box_actions():
    with pytest.raises(ConfigError, match="action"):
        FixedGainAgent("g", [2.0, 0, 0, 0, 0])


def test_gain_task_observation_is_what_reset_shows():
    import gymnasium as gym

    from dob_env.envs import GAIN_ID

    env = gym.make(GAIN_ID, metrics=False)
    obs, _ = env.reset(seed=5)
    task = GainTask("train", metrics=False)
    s = load_distribution("train").sample(np.random.default_rng(5))
    np.testing.assert_array_equal(task.observe(env.unwrapped.episode.scenario), obs)
    assert env.unwrapped.episode.scenario.reference == s.reference


def test_policy_predictor_restates_sb3s_protocol_and_agents_follow_it():
    import inspect

    from stable_baselines3.common.type_aliases import PolicyPredictor as SB3PolicyPredictor

    from agents import PolicyPredictor

    ours = inspect.signature(PolicyPredictor.predict).parameters
    theirs = inspect.signature(SB3PolicyPredictor.predict).parameters
    assert [(p.name, p.default) for p in ours.values()] == [
        (p.name, p.default) for p in theirs.values()
    ]
    agent = load_agent("residual@0")
    assert isinstance(agent, PolicyPredictor) and isinstance(agent.model, PolicyPredictor)
    assert isinstance(load_agent("two-dof"), PolicyPredictor)


@pytest.mark.parametrize("name", ["residual", "gain"])
def test_the_direct_actor_gives_exactly_the_actions_of_predict(name):
    from agents import load_agent_seeds

    rng = np.random.default_rng(0)
    clipped = False
    for agent in load_agent_seeds(name):
        assert agent.actor is not None, "the shipped PPO MLP policies take the direct path"
        dim = agent.model.observation_space.shape[0]
        # normalized observations, wide enough that some actions hit the bounds
        obs = rng.normal(0.0, 3.0, (257, dim)).astype(np.float32)
        want, _ = agent.model.predict(obs, deterministic=True)
        got = agent.actor(obs)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
        clipped |= bool(np.any(np.abs(want) == 1.0))
        one, _ = agent.model.predict(obs[3], deterministic=True)
        np.testing.assert_array_equal(agent.actor(obs[3:4])[0], one)
    if name == "residual":  # the clip to the action box is exercised (on some seed's actions)
        assert clipped


def test_sb3_agent_predict_on_env_observations_equals_the_models_predict():
    from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv

    agent = load_agent("residual@1")
    env = BacklashPendulumResidualVectorEnv(num_envs=50, scenario="test", **agent.env_kwargs)
    obs, _ = env.reset(seed=11)
    for _ in range(30):
        got, _ = agent.predict(obs)
        want, _ = agent.model.predict(agent.normalize(obs), deterministic=True)
        np.testing.assert_array_equal(got, want)
        obs, *_ = env.step(got)
    env.close()


def test_policies_other_than_a_gaussian_mlp_actor_critic_keep_predict():
    from stable_baselines3 import PPO, SAC

    from agents.learned import direct_actor

    assert direct_actor(PPO("MlpPolicy", "Pendulum-v1", n_steps=64, seed=0)) is not None
    assert direct_actor(PPO("MlpPolicy", "Pendulum-v1", n_steps=64, use_sde=True)) is None
    assert direct_actor(SAC("MlpPolicy", "Pendulum-v1", buffer_size=100)) is None
    assert direct_actor(_EchoModel(3)) is None
    assert SB3Agent("x", _EchoModel(3)).actor is None


@pytest.mark.parametrize(("name", "seed"), [("residual", 0), ("gain", 3)])
def test_a_policy_loaded_without_its_algorithm_equals_the_algorithms(name, seed):
    import torch
    from stable_baselines3 import PPO

    from agents.learned import SHIPPED_DIR, InferenceModel

    agent = load_agent(f"{name}@{seed}")
    assert isinstance(agent.model, InferenceModel)  # the fast path
    full = PPO.load(SHIPPED_DIR / name / f"seed_{seed}" / "best_model.zip", device="cpu")
    ours, theirs = agent.model.policy.state_dict(), full.policy.state_dict()
    assert ours.keys() == theirs.keys()
    assert all(torch.equal(ours[k], theirs[k]) for k in ours)
    obs = np.random.default_rng(1).normal(0.0, 2.0, (64, agent.model.observation_space.shape[0]))
    obs = obs.astype(np.float32)
    for deterministic in (True, False):
        torch.manual_seed(0)
        a, _ = agent.model.predict(obs, deterministic=deterministic)
        torch.manual_seed(0)
        b, _ = full.predict(obs, deterministic=deterministic)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name", ["residual", "residual_lstm"])
def test_a_shipped_residual_agent_runs_on_the_loop_of_its_registered_base(name):
    """The bench's Δ against the base (BASES) is a paired change only on the same loop."""
    from agents.registry import BASES, load_agent_seeds

    base = load_agent(BASES[name]).env_kwargs
    for agent in load_agent_seeds(name):
        own = agent.env_kwargs
        assert {k: own.get(k) for k in base} == base, agent.name
