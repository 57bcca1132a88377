"""The one observation table: the env's docstring, its formulas and the Jacobian's units."""

from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
import pytest

from agents.jacobian import OBSERVATION_CHANNELS, OBSERVATION_UNITS
from dob_env.envs import RESIDUAL_ID
from dob_env.envs.observation import (
    ACCEL_SCALE,
    ANGLE_SCALE,
    BACKLASH_WIDTH_SCALE,
    ERROR_SCALE,
    FREQ_SCALE,
    INNOVATION_SCALE,
    OBS_BOUND,
    OBSERVATION_NAMES,
    OBSERVATION_TABLE,
    PRIVILEGED_NAMES,
    RATE_SCALE,
    TORQUE_SCALE,
    observation_names,
    observation_table_rst,
)
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.envs.residual_compiled import COMPUTED
from dob_env.envs.residual_task import COMPUTED_ENTRIES, ResidualTask
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.sim.kernel import SIGNAL_INDEX as S


class _PythonEnv(BacklashPendulumResidualEnv):
    task_class = ResidualTask  # the plain-Python task, whose observe() the table generates


class _PythonVectorEnv(BacklashPendulumResidualVectorEnv):
    task_class = ResidualTask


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


def _positional_observe(task, state) -> np.ndarray:
    """The observation as ``ResidualTask.observe`` wrote it before the table generated it:
    one positional list of formulas (the reference of the generated one)."""
    where = np.where if task.n_envs is not None else (lambda c, a, b: a if c else b)
    _, sig = task._columns(state)
    c = task._consts  # (A ω, ω, φ, δ_K, width, f_d) in their units
    rate = where(task._observer_rate, sig[S["ydot_hat"]], task._rate_f)
    w = c[1]
    tab = task._table
    ref_rate = c[0] * task._cos(w * sig[S["t"]] + c[2])
    ref_acc = -(w * w) * sig[S["y_ref"]]
    if tab if task.n_envs is None else bool(tab.any()):
        ref_rate = where(tab, sig[S["ydot_ref"]], ref_rate)
        ref_acc = where(tab, sig[S["yddot_ref"]], ref_acc)
    vals = [
        sig[S["e"]] / ERROR_SCALE,
        sig[S["y_ref"]] / ANGLE_SCALE,
        ref_rate / RATE_SCALE,
        ref_acc / ACCEL_SCALE,
        sig[S["w_hat"]] / TORQUE_SCALE,
        sig[S["w_hat_modes"]] / TORQUE_SCALE,
        sig[S["y_meas"]] / ANGLE_SCALE,
        rate / RATE_SCALE,
        where(task._has_dob, (sig[S["y_meas"]] - sig[S["y_hat"]]) / INNOVATION_SCALE, 0.0),
        task.a_prev,
        sig[S["residual"]] / TORQUE_SCALE,
    ]
    if task.dim > len(vals):
        vals += [
            sig[S["theta"]] / ANGLE_SCALE,
            sig[S["omega"]] / RATE_SCALE,
            sig[S["e_true"]] / ERROR_SCALE,
            sig[S["t_dist"]] / TORQUE_SCALE,
            c[3],
            c[4] / BACKLASH_WIDTH_SCALE,  # episode_constants' scaled values
            c[5] / FREQ_SCALE,
        ]
    if task.n_envs is None:
        return np.array(np.clip(vals, -OBS_BOUND, OBS_BOUND), dtype=np.float32)
    return np.clip(np.stack(vals, axis=1), -OBS_BOUND, OBS_BOUND).astype(np.float32)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"privileged": True},
        {"privileged": True, "rate_estimate": "difference", "scenario": "case2"},
        {"controller": "none", "scenario": "test"},
        {"scenario": "train_families", "base": "two-dof", "privileged": True},
    ],
)
@pytest.mark.parametrize("vector", [False, True])
def test_the_observation_generated_from_the_table_is_the_positional_one_bit_for_bit(kwargs, vector):
    env = _PythonVectorEnv(num_envs=3, **kwargs) if vector else _PythonEnv(**kwargs)
    assert isinstance(env._task, ResidualTask)
    env.reset(seed=11)
    rng = np.random.default_rng(2)
    shape = (3, 1) if vector else (1,)
    for _ in range(40):
        env.step(rng.uniform(-1.5, 1.5, shape).astype(np.float32))
        new = env._task.observe(env._state)
        ref = _positional_observe(env._task, env._state)
        assert new.dtype == ref.dtype == np.float32
        assert np.array_equal(new, ref)


def test_both_task_steps_compute_the_same_entries_and_read_the_rest_from_the_kernel():
    assert set(COMPUTED) == set(COMPUTED_ENTRIES)
    for e in OBSERVATION_TABLE:
        assert (e.name in COMPUTED_ENTRIES) != (e.signal is not None), e.name
