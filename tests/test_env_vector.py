"""The native vector env against Gymnasium's ``SyncVectorEnv`` of the single envs.

``SyncVectorEnv`` steps N independent single envs (each with its own ``TimeLimit``) and
applies Gymnasium's autoreset rules; the native env must give exactly its observations,
rewards, flags and infos (values, dtypes, masks, ``final_obs``/``final_info``), across
truncations, divergences and autoresets, with the serial and the parallel kernel.
"""

import copy
import os
import pickle

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

from dob_env.envs import RESIDUAL_ID
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.sim import kernel

# episodes end by truncation (max_episode_steps) and by divergence (small theta_limit
# against references up to pi/3 rad), so both kinds of autoreset happen within 14 steps
KWARGS = {"scenario": "train", "max_episode_steps": 6, "theta_limit": 0.25}


def _native(n, mode, **kwargs):
    return gym.make_vec(
        RESIDUAL_ID,
        num_envs=n,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **{**KWARGS, **kwargs},
    )


def _sync(n, mode, **kwargs):
    return gym.make_vec(
        RESIDUAL_ID,
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        **{**KWARGS, **kwargs},
    )


def _assert_same(a, b, what):
    assert data_equivalence(a, b, exact=True), what


def test_make_vec_builds_the_native_env_and_declares_its_autoreset_mode():
    env = gym.make_vec(RESIDUAL_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, BacklashPendulumResidualVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert env.unwrapped.max_episode_steps == 400  # from the registration
    assert env.observation_space.shape == (3, 11) and env.action_space.shape == (3, 1)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space
    same = _native(2, "SameStep")
    assert same.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


@pytest.mark.parametrize(
    ("mode", "parallel", "extra"),
    [
        (AutoresetMode.NEXT_STEP, False, {}),
        (AutoresetMode.NEXT_STEP, True, {}),
        (AutoresetMode.SAME_STEP, False, {}),
        (AutoresetMode.SAME_STEP, True, {}),
        (AutoresetMode.NEXT_STEP, False, {"controller": "none", "privileged": True}),
        (AutoresetMode.SAME_STEP, True, {"rate_estimate": "difference", "controller": "l0"}),
        (AutoresetMode.NEXT_STEP, False, {"scenario": "train_families", "base": "two-dof"}),
        (
            AutoresetMode.SAME_STEP,
            True,
            {
                "scenario": "family_chirp",
                "controller": "im_schedule",
                "base": "two-dof",
                "observer_hold": "foh",
                "w_hat_lookahead": 5e-4,
                "inverse_in_observer": False,
                "residual_in_observer": False,
            },
        ),
    ],
    ids=[
        "next",
        "next-parallel",
        "same",
        "same-parallel",
        "next-nodob-priv",
        "same-diff-l0",
        "next-families",
        "same-chirp-im",
    ],
)
def test_vector_env_equals_sync_vector_env_of_single_envs(mode, parallel, extra, monkeypatch):
    if parallel:  # the vector env on the parallel kernel, the single envs on the serial one
        monkeypatch.setattr(kernel, "PARALLEL_MIN_ENVS", 2)
    n = 5
    native, sync = _native(n, mode, **extra), _sync(n, mode, **extra)
    _assert_same(native.reset(seed=21), sync.reset(seed=21), "reset")
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for k in range(14):
        actions = rng.uniform(-1.3, 1.3, (n, 1)).astype(np.float32)
        a, b = native.step(actions), sync.step(actions)
        for name, x, y in zip(
            ("obs", "reward", "terminated", "truncated", "info"), a, b, strict=True
        ):
            _assert_same(x, y, f"step {k}: {name}")
        ends["terminated"] += int(a[2].sum())
        ends["truncated"] += int(a[3].sum())
    assert ends["terminated"] > 0 and ends["truncated"] > 0  # both kinds of end were crossed
    _assert_same(native.reset(), sync.reset(), "unseeded reset continues the generators")


def test_reset_mask_resets_only_the_selected_envs_as_sync_vector_env_does():
    n = 4
    native, sync = _native(n, "Disabled"), _sync(n, "Disabled")
    _assert_same(native.reset(seed=3), sync.reset(seed=3), "reset")
    rng = np.random.default_rng(1)
    for k in range(12):
        actions = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        a, b = native.step(actions), sync.step(actions)
        _assert_same(a, b, f"step {k}")
        done = a[2] | a[3]
        if done.any():
            opts = {"reset_mask": done, "plant.K_N": 1.1}
            _assert_same(native.reset(options=dict(opts)), sync.reset(options=dict(opts)), k)
    assert native.unwrapped.scenarios[0].plant.K_N == 1.1


def test_disabled_autoreset_refuses_to_step_an_ended_env():
    env = _native(2, "Disabled", max_episode_steps=1)
    env.reset(seed=0)
    env.step(np.zeros((2, 1), np.float32))
    with pytest.raises(ConfigError, match="reset_mask"):
        env.step(np.zeros((2, 1), np.float32))


@pytest.mark.parametrize(
    ("actions", "error"),
    [
        (np.full((3, 1), np.nan, np.float32), NonFiniteError),
        (np.zeros((3,), np.float32), ConfigError),
        (np.zeros((2, 1), np.float32), ConfigError),
        (np.zeros((3, 1), np.int64), ConfigError),
        (None, ConfigError),
    ],
    ids=["nan", "flat", "wrong-n", "int", "none"],
)
def test_bad_actions_raise_value_errors(actions, error):
    env = _native(3, "NextStep")
    env.reset(seed=0)
    with pytest.raises(error, match="actions"):
        env.step(actions)


def test_out_of_range_actions_are_clipped_and_counted_per_env():
    env = _native(2, "NextStep", max_episode_steps=50, theta_limit=3.0)
    env.reset(seed=0)
    *_, info = env.step(np.array([[2.0], [0.5]], np.float32))
    np.testing.assert_array_equal(info["clipped"], [True, False])
    *_, info = env.step(np.array([[-3.0], [0.5]], np.float32))
    np.testing.assert_array_equal(info["clipped_total"], [2, 0])


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"max_episode_steps": 0}, "max_episode_steps"),
        ({"autoreset_mode": "sometimes"}, "autoreset_mode"),
        ({"render_mode": "human"}, "render_mode"),
        ({"control_dt": 0.0015}, "control_dt"),
    ],
)
def test_bad_vector_arguments_raise_config_error_naming_them(kwargs, field):
    with pytest.raises(ConfigError) as err:
        BacklashPendulumResidualVectorEnv(**kwargs)
    assert err.value.field == field


def test_bad_seed_and_reset_mask_are_rejected():
    env = BacklashPendulumResidualVectorEnv(3)
    with pytest.raises(ConfigError, match="reset_mask"):
        env.reset(options={"reset_mask": np.ones(3, bool)})  # before any full reset
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="seed"):
        env.reset(seed=[1, 2])
    with pytest.raises(ConfigError, match="reset_mask"):
        env.reset(options={"reset_mask": np.zeros(3, bool)})
    with pytest.raises(ConfigError, match="reset_mask"):
        env.reset(options={"reset_mask": [True, False, True]})


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_vector_pickle_and_deepcopy_round_trip_continue_identically(how):
    env = BacklashPendulumResidualVectorEnv(3, max_episode_steps=20)
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(13):
        env.step(rng.uniform(-1, 1, (3, 1)).astype(np.float32))
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for k in range(30):  # crosses an autoreset
        actions = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        _assert_same(env.step(actions), twin.step(actions), k)


def test_vector_render_gives_one_rgb_frame_per_env():
    env = BacklashPendulumResidualVectorEnv(2, render_mode="rgb_array", scenario="case2")
    env.reset(seed=0)
    frames = env.render()
    assert len(frames) == 2 and all(f.shape == (500, 500, 3) for f in frames)
    env.close()
