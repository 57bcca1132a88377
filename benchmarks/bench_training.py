"""Training speed: PPO on ``BacklashPendulumResidual-v1`` against PPO on ``Pendulum-v1``.

Usage: ``python -m benchmarks.bench_training`` (also run by ``make bench``).

Env steps per second of ``model.learn`` (rollouts and updates) with the hyperparameters of
``configs/agents/residual.yaml`` (network, ``n_steps``, ``batch_size``, ``n_epochs``,
``VecNormalize``) at 8 envs and one torch thread, measured in the same run, in turns,
median of :data:`ROUNDS` rounds:

- ``dob train``'s env (:func:`train.training.make_env`: the native vector env through the
  SB3 adapter with ``info_keys=()``);
- the same with every info key copied into SB3's per-env dicts (``info_keys=None``, what
  training did before);
- the peer: ``Pendulum-v1`` in SB3's ``DummyVecEnv`` with the same wrappers and PPO.

A ratio above 1 means a training step on our env costs less than on Pendulum-v1 (whose
own step is cheap, so the update dominates both). Issue 15's target: >= 1x.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import time

import gymnasium as gym
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from dob_env.envs.sb3 import make_sb3_vec_env
from train.agent_config import load_agent_config, policy_kwargs_objects
from train.training import make_env

__all__ = ["main"]

N_ENVS = 8
ROUNDS = 5
#: Rollouts per measurement (each ``N_ENVS * n_steps`` env steps, then the updates).
ROLLOUTS = 2


def _model(env, cfg) -> PPO:
    return PPO(
        cfg.policy,
        env,
        seed=0,
        device="cpu",
        verbose=0,
        policy_kwargs=policy_kwargs_objects(cfg.policy_kwargs),
        **cfg.hyperparams,
    )


def _normalized(env, cfg):
    norm = dict(cfg.normalize or {})
    norm.setdefault("gamma", cfg.hyperparams.get("gamma", 0.99))
    return VecNormalize(env, **norm)


def main() -> dict[str, float]:
    """Time the three trainings in turns; print steps/s and the ratios; return the rates."""
    torch.set_num_threads(1)
    cfg = load_agent_config("residual")
    cfg = dataclasses.replace(cfg, n_envs=N_ENVS)
    kwargs = cfg.agent.env_kwargs
    models = {
        "residual, dob train's env (info_keys=())": _model(make_env(cfg, 0), cfg),
        "residual, every info key (before)": _model(
            _normalized(make_sb3_vec_env(cfg.env_id, N_ENVS, seed=0, **kwargs), cfg), cfg
        ),
        "Pendulum-v1, DummyVecEnv (peer)": _model(
            _normalized(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * N_ENVS), cfg), cfg
        ),
    }
    steps = ROLLOUTS * N_ENVS * cfg.hyperparams["n_steps"]
    for model in models.values():  # warm-up: the kernel's first call, torch's first update
        model.learn(N_ENVS * cfg.hyperparams["n_steps"])
    rates: dict[str, list[float]] = {name: [] for name in models}
    cpu: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(ROUNDS):
        for name, model in models.items():
            c0, t0 = time.process_time(), time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            wall = time.perf_counter() - t0
            rates[name].append(steps / wall)
            cpu[name].append((time.process_time() - c0) / wall)
    med = {name: statistics.median(r) for name, r in rates.items()}
    peer = med["Pendulum-v1, DummyVecEnv (peer)"]
    print(
        f"PPO, {N_ENVS} envs, 1 torch thread, configs/agents/residual.yaml hyperparameters "
        f"(n_steps {cfg.hyperparams['n_steps']}, batch {cfg.hyperparams['batch_size']}, "
        f"{cfg.hyperparams['n_epochs']} epochs); median of {ROUNDS} rounds of {steps} steps; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'training':45s} {'env-steps/s':>12} {'cpu/wall':>9} {'vs peer':>8}")
    for name, rate in med.items():
        print(f"{name:45s} {rate:12,.0f} {statistics.median(cpu[name]):9.2f} {rate / peer:7.2f}x")
    return med


if __name__ == "__main__":
    main()
