"""The SB3 ``VecEnv`` adapter against SB3's own ``DummyVecEnv`` of the single envs.

``DummyVecEnv`` is SB3's reference implementation of its VecEnv contract (same-step reset,
``terminal_observation``, ``TimeLimit.truncated``, ``reset_infos``, seeding). The adapter
over any Gymnasium vector env (native or ``SyncVectorEnv``, every autoreset mode) must give
exactly its results; then tiny PPO and SAC runs train through it.
"""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

from dob_env.envs import RESIDUAL_ID
from dob_env.envs.sb3 import SB3VecEnvAdapter, make_sb3_vec_env
from dob_env.errors import ConfigError

KWARGS = {"scenario": "train", "max_episode_steps": 5, "theta_limit": 0.25}


def _same(a, b, path="") -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (path, set(a) ^ set(b))
        for k in a:
            _same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert type(a) is type(b) and a == b, (path, a, b)


def _dummy(n):
    return DummyVecEnv([lambda: gym.make(RESIDUAL_ID, **KWARGS) for _ in range(n)])


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
@pytest.mark.parametrize("vectorization", ["vector_entry_point", "sync"])
def test_adapter_equals_dummy_vec_env_of_the_single_envs(mode, vectorization):
    n = 3
    if vectorization == "sync":
        extra = {"vector_kwargs": {"autoreset_mode": AutoresetMode(mode)}}
    else:
        extra = {"autoreset_mode": mode}
    adapter = make_sb3_vec_env(RESIDUAL_ID, n, vectorization_mode=vectorization, **KWARGS, **extra)
    reference = _dummy(n)
    assert adapter.seed(5) == reference.seed(5)
    _same(adapter.reset(), reference.reset(), "reset")
    _same(adapter.reset_infos, reference.reset_infos, "reset_infos")
    rng = np.random.default_rng(1)
    n_done = 0
    for k in range(12):
        actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        got, want = adapter.step(actions), reference.step(actions)
        _same(list(got), list(want), f"step {k}")
        _same(adapter.reset_infos, reference.reset_infos, f"reset_infos {k}")
        n_done += int(got[2].sum())
    assert n_done >= n  # every env crossed at least one autoreset


def test_adapter_follows_the_vec_env_contract():
    venv = make_sb3_vec_env(RESIDUAL_ID, 2, seed=0, **KWARGS)
    obs = venv.reset()
    assert obs.shape == (2, 11) and obs.dtype == np.float32
    truncated_seen = terminated_seen = False
    for _ in range(12):
        obs, rewards, dones, infos = venv.step(np.zeros((2, 1), np.float32))
        assert rewards.dtype == np.float32 and dones.dtype == bool and len(infos) == 2
        for done, info in zip(dones, infos, strict=True):
            assert isinstance(info["TimeLimit.truncated"], bool)
            if done:
                assert info["terminal_observation"].shape == (11,)
                truncated_seen |= info["TimeLimit.truncated"]
                terminated_seen |= info["diverged"]
                assert info["TimeLimit.truncated"] is (not info["diverged"])
            else:
                assert "terminal_observation" not in info
    assert truncated_seen and terminated_seen
    assert venv.get_attr("render_mode") == [None, None]
    assert len(venv.get_attr("scenario")) == 2
    assert venv.get_attr("scenario", indices=1)[0] is venv.venv.unwrapped.scenarios[1]
    assert venv.env_is_wrapped(Monitor) == [False, False]
    assert venv.env_method("get_attr", "num_envs", indices=[0]) == [(2, 2)]
    venv.set_options({"plant.K_N": 1.4})
    venv.reset()
    assert all(s.plant.K_N == 1.4 for s in venv.get_attr("scenario"))
    venv.set_options([{"plant.K_N": 1.4}, {"plant.K_N": 1.3}])
    with pytest.raises(ConfigError, match="options"):
        venv.reset()
    venv.close()


def test_adapter_over_sync_vector_env_reaches_the_single_envs():
    venv = make_sb3_vec_env(RESIDUAL_ID, 2, vectorization_mode="sync", **KWARGS)
    venv.seed(0)
    venv.reset()
    assert venv.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    assert venv.env_method("get_wrapper_attr", "n_substeps") == [10, 10]
    venv.set_attr("spam", 3, indices=[1])
    assert venv.get_attr("spam", indices=[1]) == [3]


def test_adapter_rejects_a_non_vector_env():
    with pytest.raises(ConfigError, match="venv"):
        SB3VecEnvAdapter(gym.make(RESIDUAL_ID))


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_ppo_and_sac_train_for_64_steps_through_the_adapter(algo):
    import stable_baselines3 as sb3

    venv = make_sb3_vec_env(RESIDUAL_ID, 2, seed=0, **KWARGS)
    venv = VecNormalize(VecMonitor(venv))
    kwargs = {"policy_kwargs": {"net_arch": [16]}, "seed": 0, "device": "cpu"}
    if algo == "PPO":
        model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, **kwargs)
    else:
        model = sb3.SAC("MlpPolicy", venv, learning_starts=16, batch_size=16, **kwargs)
    model.learn(total_timesteps=64)
    assert model.num_timesteps >= 64
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 1) and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_training_without_info_keys_learns_exactly_the_same_policy(algo):
    # dob train passes info_keys=(): SB3 reads only terminal_observation and
    # TimeLimit.truncated, which the adapter always sets (episodes end every 5 steps here)
    import stable_baselines3 as sb3
    import torch

    params = []
    for keys in (None, ()):
        venv = VecNormalize(make_sb3_vec_env(RESIDUAL_ID, 2, seed=0, info_keys=keys, **KWARGS))
        kwargs = {"policy_kwargs": {"net_arch": [16]}, "seed": 0, "device": "cpu"}
        if algo == "PPO":
            model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, **kwargs)
        else:
            model = sb3.SAC("MlpPolicy", venv, learning_starts=16, batch_size=16, **kwargs)
        model.learn(total_timesteps=64)
        params.append(model.policy.state_dict())
    assert params[0].keys() == params[1].keys()
    assert all(torch.equal(params[0][k], params[1][k]) for k in params[0])


def test_dob_train_builds_its_env_without_info_keys():
    from agents.config import load_agent_config
    from train.training.run import make_env

    cfg = load_agent_config("residual").replace(n_envs=2)
    env = make_env(cfg, 0)
    adapter = env
    while not isinstance(adapter, SB3VecEnvAdapter) and hasattr(adapter, "venv"):
        adapter = adapter.venv  # VecNormalize, VecMonitor
    assert isinstance(adapter, SB3VecEnvAdapter) and adapter.info_keys == frozenset()
    env.close()


def test_staggered_first_episodes_end_at_their_drawn_lengths_then_run_whole():
    # stagger_seed cuts sub-env i's first episode after k_i ~ U{1..T} steps (truncated, its
    # last observation kept), then every episode runs its T steps: the sub-envs out of phase
    n, T = 4, 8
    kw = {"scenario": "train", "max_episode_steps": T}
    plain = make_sb3_vec_env(RESIDUAL_ID, n, seed=3, info_keys=(), **kw)
    stag = make_sb3_vec_env(RESIDUAL_ID, n, seed=3, info_keys=(), stagger_seed=1, **kw)
    np.testing.assert_array_equal(plain.reset(), stag.reset())
    first = np.random.default_rng(1).integers(1, T + 1, n)
    zero = np.zeros((n, 1), np.float32)
    ends: dict[int, list[int]] = {i: [] for i in range(n)}
    for t in range(1, 3 * T + 1):
        (p_obs, _, _, _), (s_obs, _, s_done, s_info) = plain.step(zero), stag.step(zero)
        for i in range(n):
            if t < first[i]:  # the same episode until its cut
                np.testing.assert_array_equal(s_obs[i], p_obs[i])
            if s_done[i]:
                ends[i].append(t)
                assert s_info[i]["TimeLimit.truncated"]
                if t == first[i] < T:  # the last observation is the uncut episode's at t
                    np.testing.assert_array_equal(s_info[i]["terminal_observation"], p_obs[i])
    for i in range(n):
        assert ends[i] == [int(first[i]) + k * T for k in range(3) if first[i] + k * T <= 3 * T]
    assert len(set(first.tolist())) > 1  # the draw puts them out of phase (seed 1)
    stag.reset()  # every full reset draws new lengths
    assert stag._first_left.shape == (n,) and (stag._first_left >= 1).all()


def test_stagger_needs_a_vector_env_with_an_episode_length():
    venv = gym.make_vec(RESIDUAL_ID, num_envs=2, vectorization_mode="vector_entry_point")
    venv.unwrapped.max_episode_steps = None
    with pytest.raises(ConfigError, match="stagger_seed"):
        SB3VecEnvAdapter(venv, stagger_seed=0)
