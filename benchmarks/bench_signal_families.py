"""Speed of the signal families: the sine family against another tree, the table path.

The kernel's general signals (per-sample tables, :mod:`dob_env.sim.exogenous`) must not
slow the sine family. This script measures, in fresh interleaved subprocesses (medians of
``--rounds`` rounds), the env steps per second of the residual env on the ``train``
distribution (sine-only) with zero actions:

* the single env (unwrapped, a reset every 400 steps), and the native vector env at 256
  envs (autoreset),
* for this tree and, with ``--against PATH``, for another checkout (e.g. a git worktree of
  the commit before the families: ``git worktree add /tmp/before b9e7018``), reporting the
  ratio this/other in the same run;
* and the families' table path (``family_steps``, ``family_noise``) against the sine family
  of this tree.

Usage: ``python -m benchmarks.bench_signal_families --against /tmp/before``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import sys, time, json
sys.path.insert(0, {root!r})
import numpy as np
import gymnasium as gym
import dob_env
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
assert dob_env.__file__.startswith({root!r}), dob_env.__file__
kind, scenario, seconds = {kind!r}, {scenario!r}, {seconds!r}
if kind == "single":
    env = gym.make("dob_env/BacklashPendulumResidual-v1", scenario=scenario).unwrapped
    a = np.zeros(1, np.float32)
    def run(n):
        env.reset(seed=0)
        for k in range(n):
            if k % 400 == 399:
                env.reset()
            env.step(a)
else:
    env = BacklashPendulumResidualVectorEnv(num_envs=256, scenario=scenario)
    a = np.zeros((256, 1), np.float32)
    def run(n):
        env.reset(seed=0)
        for _ in range(n):
            env.step(a)
run(50)
n = 50
while True:
    t0 = time.perf_counter(); run(n); dt = time.perf_counter() - t0
    if dt > 0.2:
        break
    n *= 4
n = max(n, int(n * seconds / dt))
t0 = time.perf_counter(); run(n); dt = time.perf_counter() - t0
per = 256 if kind == "vector" else 1
print(json.dumps({{"steps_per_s": n * per / dt}}))
"""


def _measure(root: str, kind: str, scenario: str, seconds: float) -> float:
    code = _CHILD.format(root=root, kind=kind, scenario=scenario, seconds=seconds)
    env = {**os.environ, "PYTHONPATH": root}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])["steps_per_s"]


def main(argv=None) -> None:
    """Print the table (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--against", help="another checkout to compare the sine family with")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--seconds", type=float, default=1.0)
    args = p.parse_args(argv)
    here = str(ROOT)
    rows = []
    cases = [("single", "train"), ("vector", "train")]
    for kind, scenario in cases:
        mine, other = [], []
        for _ in range(args.rounds):  # interleaved
            mine.append(_measure(here, kind, scenario, args.seconds))
            if args.against:
                other.append(_measure(args.against, kind, scenario, args.seconds))
        m = float(np.median(mine))
        o = float(np.median(other)) if other else float("nan")
        rows.append((f"{kind} env, {scenario} (sine)", m, o, m / o if other else float("nan")))
    for kind, fam in (
        ("single", "family_steps"),
        ("vector", "family_steps"),
        ("vector", "family_noise"),
    ):
        vals, sine = [], []
        for _ in range(args.rounds):
            vals.append(_measure(here, kind, fam, args.seconds))
            sine.append(_measure(here, kind, "train", args.seconds))
        m, s = float(np.median(vals)), float(np.median(sine))
        rows.append((f"{kind} env, {fam} (tables) vs train", m, s, m / s))
    print(f"{'case':45s} {'this [steps/s]':>15s} {'peer [steps/s]':>15s} {'ratio':>7s}")
    for name, m, o, r in rows:
        print(f"{name:45s} {m:15.4g} {o:15.4g} {r:7.3f}")


if __name__ == "__main__":
    main()
