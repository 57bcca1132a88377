"""Gymnasium environments of dob-env, registered on ``import dob_env``.

| id | single env | vector env |
|---|---|---|
| ``dob_env/BacklashPendulumResidual-v1`` | residual torque on top of the DOB loop | numpy/numba-batched |
| ``dob_env/ObserverGainTuning-v0`` | choose the observer gain L (contextual bandit) | batched |
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["GAIN_ID", "RESIDUAL_ID", "register_envs"]

RESIDUAL_ID = "dob_env/BacklashPendulumResidual-v1"
GAIN_ID = "dob_env/ObserverGainTuning-v0"


def register_envs() -> None:
    """Register the environments with Gymnasium (idempotent)."""
    if RESIDUAL_ID not in gym.registry:
        gym.register(
            id=RESIDUAL_ID,
            entry_point="dob_env.envs.residual:BacklashPendulumResidualEnv",
            vector_entry_point="dob_env.envs.residual_vector:BacklashPendulumResidualVectorEnv",
            max_episode_steps=400,  # 4 s at the default 100 Hz control rate
        )
    if GAIN_ID not in gym.registry:
        gym.register(
            id=GAIN_ID,
            entry_point="dob_env.envs.gain:ObserverGainTuningEnv",
            vector_entry_point="dob_env.envs.gain_vector:ObserverGainTuningVectorEnv",
            # No max_episode_steps: the env terminates itself after its one decision; a
            # TimeLimit(1) would add truncated=True to every terminal step (and fail
            # gymnasium's check_env, "Environment truncates after 1 step").
        )


register_envs()
