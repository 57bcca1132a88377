"""Training speed: the old ``residual_im_log`` layout against the shipped ``residual``, in one run.

Usage: ``python -m benchmarks.bench_training [--steps N] [--rounds R]`` (also run by
``make bench``).

Env steps per second of ``model.learn`` (rollouts and PPO updates, through ``dob train``'s
own :func:`train.training.run.make_env` and :func:`train.training.run.make_model`, one torch
thread), for a fixed small budget: ``--rounds`` rounds (default 3) of ``--steps`` env steps
(default 32 768, whole rollouts of 4096) per configuration, in turns, so that the machine's
load falls on each alike; the median round is reported, wall and CPU time. The held-out
evaluations and checkpoints of a real run are not in it (``result.json`` of a run has the
whole time).

- ``configs/agents/residual_im_log.yaml`` as it trained its (retired) seeds: 16 sub-envs of
  256 steps per rollout, BLAS/LAPACK on numpy's default threads;
- the same with BLAS/LAPACK on one thread (what ``dob train`` now sets,
  ``train.training.run._threads``);
- ``configs/agents/residual.yaml``, the shipped MLP residual agent: 128 sub-envs of 32 steps
  (the same 4096 samples per rollout, the same minibatches and epochs), BLAS on one thread.

The ratio (``residual`` over the old layout) is the speed-up of a training step; the last line
is what it means for one seed's ``n_timesteps`` of learning.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time

import torch
from threadpoolctl import threadpool_limits

from agents.config import load_agent_config
from train.training.run import make_env, make_model

__all__ = ["main"]

#: (label, config, one BLAS thread); the label gets the config's sub-envs x n_steps
CASES = (
    ("residual_im_log, old layout", "residual_im_log", False),
    ("residual_im_log, BLAS 1 thread", "residual_im_log", True),
    ("residual (shipped)", "residual", True),
)


def _limit(one: bool):
    return threadpool_limits(limits=1, user_api="blas") if one else contextlib.nullcontext()


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Time the configurations in turns; print steps/s and the ratio; return the rates."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_training")
    ap.add_argument("--steps", type=int, default=32_768, help="env steps per round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    runs = {}
    for label, name, one in CASES:
        cfg = load_agent_config(name)
        label = f"{label} ({cfg.n_envs} x {cfg.hyperparams['n_steps']})"
        with _limit(one):
            model = make_model(cfg, make_env(cfg, 0), 0)
            model.learn(cfg.n_envs * cfg.hyperparams["n_steps"])  # warm-up: kernel, torch
        runs[label] = (cfg, model, one)
    wall: dict[str, list[float]] = {label: [] for label in runs}
    cpu: dict[str, list[float]] = {label: [] for label in runs}
    for _ in range(args.rounds):
        for label, (_, model, one) in runs.items():
            with _limit(one):
                c0, t0 = time.process_time(), time.perf_counter()
                model.learn(args.steps, reset_num_timesteps=False)
                wall[label].append(time.perf_counter() - t0)
                cpu[label].append(time.process_time() - c0)
    med = {label: args.steps / statistics.median(w) for label, w in wall.items()}
    med_cpu = {label: args.steps / statistics.median(c) for label, c in cpu.items()}
    print(
        f"PPO, 1 torch thread, {args.rounds} rounds of {args.steps} env steps per configuration "
        f"in turns (median round); load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'configuration':42s} {'steps/s (wall)':>15} {'steps/s (cpu)':>14} {'vs old':>9}")
    today, fast = next(iter(runs)), list(runs)[-1]
    for label in runs:
        print(
            f"{label:42s} {med[label]:15,.0f} {med_cpu[label]:14,.0f} "
            f"{med[label] / med[today]:8.2f}x"
        )
    n = runs[fast][0].n_timesteps
    print(
        f"ratio residual / old layout: {med[fast] / med[today]:.2f}x wall, "
        f"{med_cpu[fast] / med_cpu[today]:.2f}x cpu; {n:,} steps of learning: "
        f"{n / med[today]:.0f} s -> {n / med[fast]:.0f} s wall, "
        f"{n / med_cpu[today]:.0f} s -> {n / med_cpu[fast]:.0f} s cpu"
    )
    return med


if __name__ == "__main__":
    main()
