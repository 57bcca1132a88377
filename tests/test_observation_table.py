"""The one observation table: the env's docstring, its formulas and the Jacobian's units."""

from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
import pytest

from agents.jacobian import OBSERVATION_CHANNELS, OBSERVATION_UNITS
from dob_env.envs import RESIDUAL_ID
from dob_env.envs.observation import (
    OBS_BOUND,
    OBSERVATION_NAMES,
    OBSERVATION_TABLE,
    PRIVILEGED_NAMES,
    observation_names,
    observation_table_rst,
)
from dob_env.envs.residual import BacklashPendulumResidualEnv


def test_the_env_docstring_prints_the_table():
    doc = inspect.cleandoc(BacklashPendulumResidualEnv.__doc__)
    assert observation_table_rst() in doc
    assert observation_table_rst(privileged=True) in doc


def test_names_are_the_tables_in_order():
    assert observation_names(True) == tuple(e.name for e in OBSERVATION_TABLE)
    assert OBSERVATION_NAMES + PRIVILEGED_NAMES == observation_names(True)
    assert set(OBSERVATION_CHANNELS) == set(OBSERVATION_UNITS) == set(OBSERVATION_NAMES)


@pytest.mark.parametrize("scenario", ["train", "test"])
def test_each_signal_entry_is_its_kernel_signal_over_its_scale(scenario):
    env = gym.make(RESIDUAL_ID, scenario=scenario, privileged=True).unwrapped
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        state = env._state
        for i, entry in enumerate(OBSERVATION_TABLE):
            if entry.signal is None:
                continue
            want = np.float32(
                np.clip(state.signal(entry.signal)[0] / entry.scale, -OBS_BOUND, OBS_BOUND)
            )
            assert obs[i] == want, entry.name
            checked += 1
    assert checked == 30 * sum(e.signal is not None for e in OBSERVATION_TABLE)
