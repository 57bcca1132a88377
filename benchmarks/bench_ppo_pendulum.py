"""Training speed: PPO on ``dob train``'s env against PPO on ``Pendulum-v1``, in one run.

Usage: ``python -m benchmarks.bench_ppo_pendulum [--rounds R]`` (also run by ``make bench``).

Env steps per second of ``model.learn`` (rollouts and PPO updates) with the hyperparameters
of ``configs/agents/residual.yaml`` (network, ``n_steps``, ``batch_size``, ``n_epochs``,
``VecNormalize``) at 8 sub-envs, one torch thread and one BLAS thread (what ``dob train``
sets), measured in turns, median of ``--rounds`` rounds of at least :data:`MIN_STEPS` env
steps each (whole rollouts):

- ``dob train``'s env (:func:`train.training.run.make_env`: the native vector env through
  the SB3 adapter, ``VecMonitor``, ``VecNormalize``);
- the peer: ``Pendulum-v1`` in SB3's ``DummyVecEnv`` of 8, with the same wrappers, the same
  PPO (:func:`train.training.run.make_model`).

A ratio above 1 means a training step on our env costs less than one on Pendulum-v1 (whose
own step is a handful of float operations in Python, so the PPO update dominates both).
Issue 23's target: >= 1x.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import time

import gymnasium as gym
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize
from threadpoolctl import threadpool_limits

from agents.config import load_agent_config
from train.training.run import make_env, make_model

__all__ = ["main"]

N_ENVS = 8
#: Env steps per measurement, at least (whole rollouts of ``N_ENVS * n_steps`` steps, each
#: followed by its updates).
MIN_STEPS = 16_384


def _pendulum(cfg):
    env = VecMonitor(DummyVecEnv([lambda: gym.make("Pendulum-v1")] * N_ENVS))
    norm = dict(cfg.normalize or {})
    norm.setdefault("gamma", cfg.hyperparams.get("gamma", 0.99))
    return VecNormalize(env, **norm)


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Time both trainings in turns; print steps/s and the ratio; return the rates."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_ppo_pendulum")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    cfg = dataclasses.replace(load_agent_config("residual"), n_envs=N_ENVS)
    n_steps = cfg.hyperparams["n_steps"]
    steps = math.ceil(MIN_STEPS / (N_ENVS * n_steps)) * N_ENVS * n_steps
    load = [os.getloadavg()[0]]
    with threadpool_limits(limits=1, user_api="blas"):
        models = {
            "residual, dob train's env": make_model(cfg, make_env(cfg, 0), 0),
            "Pendulum-v1, DummyVecEnv (peer)": make_model(cfg, _pendulum(cfg), 0),
        }
        for model in models.values():  # warm-up: the kernel's first call, torch's first update
            model.learn(N_ENVS * n_steps)
        wall: dict[str, list[float]] = {name: [] for name in models}
        cpu: dict[str, list[float]] = {name: [] for name in models}
        for _ in range(args.rounds):
            for name, model in models.items():
                c0, t0 = time.process_time(), time.perf_counter()
                model.learn(steps, reset_num_timesteps=False)
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
    load.append(os.getloadavg()[0])
    rate = {name: steps / statistics.median(w) for name, w in wall.items()}
    rate_cpu = {name: steps / statistics.median(c) for name, c in cpu.items()}
    peer = "Pendulum-v1, DummyVecEnv (peer)"
    print(
        f"PPO, {N_ENVS} envs, 1 torch thread, configs/agents/residual.yaml hyperparameters "
        f"(n_steps {n_steps}, batch {cfg.hyperparams['batch_size']}, "
        f"{cfg.hyperparams['n_epochs']} epochs); median of {args.rounds} rounds of {steps} "
        f"steps in turns; load average {min(load):.2f}-{max(load):.2f}"
    )
    print(f"{'training':34s} {'steps/s (wall)':>15} {'steps/s (cpu)':>14} {'vs peer':>8}")
    for name in models:
        print(
            f"{name:34s} {rate[name]:15,.0f} {rate_cpu[name]:14,.0f} "
            f"{rate[name] / rate[peer]:7.2f}x"
        )
    return rate


if __name__ == "__main__":
    main()
