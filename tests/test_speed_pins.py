"""Speed-only changes leave every number as it was: digests of vector-env runs, pinned.

Each digest covers the observations, rewards, flags and every numeric info of 40 steps of
8 sub-envs with 7-step episodes (so autoreset redraws scenarios about every step), and the
scenarios the env holds at the end. The values were recorded before the autoreset and
observation fast paths of issue 15; a change that alters any bit of a draw, an observation
or a reward changes the digest.
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np
import pytest

from dob_env.envs import RESIDUAL_ID

IM = {"base": "two-dof", "controller": "im_schedule", "observer_hold": "foh"}


def _digest(scenario: str, **kwargs) -> str:
    env = gym.make_vec(
        RESIDUAL_ID,
        num_envs=8,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        max_episode_steps=7,
        **kwargs,
    )
    obs, info = env.reset(seed=3)
    h = hashlib.sha256(obs.tobytes())
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, r, te, tr, info = env.step(rng.uniform(-1, 1, (8, 1)))
        for x in (obs, r, te, tr):
            h.update(np.ascontiguousarray(x).tobytes())
        for key in sorted(info):
            v = info[key]
            if isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
                h.update(key.encode() + np.ascontiguousarray(v).tobytes())
    h.update(repr(list(env.unwrapped.scenarios)).encode())
    env.close()
    return h.hexdigest()[:16]


@pytest.mark.parametrize(
    ("scenario", "kwargs", "want"),
    [
        ("train", {}, "1f2241250c6319db"),
        ("train_families", {}, "c50b68b988f016ed"),
        ("test", IM, "9e7860097cc51cb2"),
    ],
)
def test_vector_env_runs_are_bit_identical_to_the_recorded_ones(scenario, kwargs, want):
    assert _digest(scenario, **kwargs) == want
