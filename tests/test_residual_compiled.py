"""The compiled task step gives the numbers of the plain-Python ``ResidualTask``, bit for bit.

Both paths run in the same process on the same draws: the envs with ``task_class =
ResidualTask`` (the reference: the formulas written once in Python) against the shipped envs
(:class:`~dob_env.envs.residual_compiled.CompiledTask`), for the single env and the vector
env, with clipped actions, divergences (a small ``theta_limit``), autoresets, the log
tracking reward, the difference rate estimate, the privileged entries and a general
(tabulated) reference under the 2-DOF base with the scheduled internal model.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode

from dob_env.envs.observation import OBSERVATION_TABLE
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.envs.residual_compiled import CompiledTask, observation_program
from dob_env.envs.residual_task import ResidualTask
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError


class _ReferenceEnv(BacklashPendulumResidualEnv):
    task_class = ResidualTask


class _ReferenceVectorEnv(BacklashPendulumResidualVectorEnv):
    task_class = ResidualTask


SETTINGS = [
    pytest.param({}, id="train"),
    pytest.param(
        {"privileged": True, "tracking_reward": "log", "rate_estimate": "difference"},
        id="privileged-log-difference",
    ),
    pytest.param({"scenario": "case2", "controller": "none"}, id="case2-no-dob"),
    pytest.param({"theta_limit": 0.3, "action_scale": 20.0}, id="divergences"),
    pytest.param(
        {
            "scenario": "train_families",
            "base": "two-dof",
            "controller": "im_schedule",
            "observer_hold": "foh",
        },
        id="families-two-dof-im",
    ),
]


def _same(a, b) -> bool:
    return data_equivalence(a, b, exact=True)


def _same_info(new: dict, ref: dict) -> None:
    assert list(new) == list(ref)
    for key in ref:
        assert type(new[key]) is type(ref[key]), key
        if isinstance(ref[key], np.ndarray):
            assert new[key].dtype == ref[key].dtype, key
        assert _same(new[key], ref[key]), key


@pytest.mark.parametrize("kwargs", SETTINGS)
def test_single_env_compiled_step_equals_python_task(kwargs):
    new, ref = BacklashPendulumResidualEnv(**kwargs), _ReferenceEnv(**kwargs)
    assert isinstance(new._task, CompiledTask)
    o1, i1 = new.reset(seed=5)
    o2, i2 = ref.reset(seed=5)
    assert _same(o1, o2)
    _same_info(i1, i2)
    rng = np.random.default_rng(1)
    ended = 0
    for k in range(120):
        a = rng.uniform(-1.6, 1.6, 1)  # some actions clipped
        s1, s2 = new.step(a), ref.step(a)
        assert s1[0].dtype == np.float32 and s1[0].shape == s2[0].shape
        assert _same(s1[:4], s2[:4]), k
        assert type(s1[1]) is type(s2[1]) and type(s1[2]) is type(s2[2])
        _same_info(s1[4], s2[4])
        if s1[2] or k % 40 == 39:
            ended += bool(s1[2])
            r1, r2 = new.reset(), ref.reset()
            assert _same(r1[0], r2[0])
            _same_info(r1[1], r2[1])
    if kwargs.get("theta_limit"):
        assert ended > 0  # the divergence path ran


@pytest.mark.parametrize("kwargs", SETTINGS)
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_compiled_step_equals_python_task(kwargs, mode):
    args = {"max_episode_steps": 7, "autoreset_mode": mode, **kwargs}
    new, ref = BacklashPendulumResidualVectorEnv(6, **args), _ReferenceVectorEnv(6, **args)
    r1, r2 = new.reset(seed=3), ref.reset(seed=3)
    assert _same(r1, r2)
    rng = np.random.default_rng(2)
    for k in range(25):
        a = rng.uniform(-1.6, 1.6, (6, 1))
        s1, s2 = new.step(a), ref.step(a)
        assert _same(s1, s2), k
        for key, value in s2[4].items():
            if isinstance(value, np.ndarray):
                assert s1[4][key].dtype == value.dtype, key
    mask = np.array([True, False, True, False, False, True])
    assert _same(new.reset(options={"reset_mask": mask}), ref.reset(options={"reset_mask": mask}))


class _UnfusedEnv(BacklashPendulumResidualEnv):
    """The compiled task without the fused call: the kernel call, then ``step1``."""

    def _prepare(self) -> None:
        super()._prepare()
        self._fused = None


@pytest.mark.parametrize(
    "kwargs",
    [
        pytest.param({}, id="train"),
        pytest.param({"correction_shaping": "notch", "privileged": True}, id="notch-privileged"),
        pytest.param({"theta_limit": 0.3, "action_scale": 20.0}, id="divergences"),
    ],
)
def test_single_env_fused_step_equals_kernel_call_then_task_step(kwargs):
    new, ref = BacklashPendulumResidualEnv(**kwargs), _UnfusedEnv(**kwargs)
    assert _same(new.reset(seed=7), ref.reset(seed=7))
    assert new._fused is not None and ref._fused is None
    rng = np.random.default_rng(4)
    resets = 0
    for k in range(300):  # several noise blocks, resets, clipped actions
        a = rng.uniform(-1.4, 1.4, 1)
        s1, s2 = new.step(a), ref.step(a)
        assert _same(s1[:4], s2[:4]), k
        _same_info(s1[4], s2[4])
        assert new._task.a_prev == ref._task.a_prev
        assert new._task.clipped_total == ref._task.clipped_total
        if s1[2] or k % 90 == 89:
            resets += 1
            assert _same(new.reset(), ref.reset())
    assert resets >= 3


def test_single_env_copy_continues_the_episode():
    env = BacklashPendulumResidualEnv()
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.2]))
    twin = copy.deepcopy(env)
    for k in range(60):  # past a block of sensor noise
        a = np.array([0.1 * np.sin(k)])
        assert _same(env.step(a), twin.step(a)), k


def test_observation_program_follows_the_table_and_rejects_an_unknown_entry():
    prog = observation_program()
    assert prog.shape == (len(OBSERVATION_TABLE), 3)
    assert list(prog[:, 2]) == [e.scale for e in OBSERVATION_TABLE]
    odd = dataclasses.replace(OBSERVATION_TABLE[0], name="mystery", signal=None)
    with pytest.raises(KeyError, match="mystery"):
        observation_program((*OBSERVATION_TABLE, odd))


def test_prepared_step_rejects_a_buffer_of_the_wrong_shape():
    env = BacklashPendulumResidualEnv()
    env.reset(seed=0)
    loop, state = env._loop, env._state
    with pytest.raises(ConfigError, match="residual"):
        loop.prepared_step(state, np.zeros(2), np.zeros((1, 10)))
    with pytest.raises(ConfigError, match="noise"):
        loop.prepared_step(state, np.zeros(1), np.zeros((1, 10), np.float32))
