"""Evaluation: the process ``dob evaluate --agent residual --scenario test --episodes 50``.

Usage: ``python -m benchmarks.bench_evaluate`` (also run by ``make bench``).

The command runs as a fresh process :data:`ROUNDS` times, in turns with its peer
``python -c pass``; the table gives the median wall and CPU time (user + system of the
child) and the ratio to the peer. A second child times the phases of the same evaluation
in-process (imports, loading the five training seeds, the episodes of all seeds in one
vector env, the metrics with their bootstrap CIs and the robust metrics), which shows where
the time goes. Issue 15's target: the process <= 3 s.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys

from benchmarks.bench_startup import run_timed

__all__ = ["main"]

ROUNDS = 3
ARGS = ["evaluate", "--agent", "residual", "--scenario", "test", "--episodes", "50", "--json"]

_PHASES = """
import json, sys, time
t = [time.perf_counter()]
import numpy as np
from agents.registry import load_agent_seeds
from train.evaluation.evaluate import episode_metrics, robust_metrics, run_seeds, summarize
t.append(time.perf_counter())
agents = load_agent_seeds("residual")
t.append(time.perf_counter())
batches = run_seeds(agents, "test", 50, 0)
t.append(time.perf_counter())
per_seed = [episode_metrics(b, 1.0) for b in batches]
metrics = summarize(per_seed, np.stack([b.diverged for b in batches]), 0)
t.append(time.perf_counter())
robust_metrics(agents[0], batches)
t.append(time.perf_counter())
names = ["imports", "load 5 seeds", "episodes (5 x 50, one env)", "metrics + CIs", "robust"]
print(json.dumps(dict(zip(names, np.diff(t).tolist()))))
"""


def main() -> dict[str, float]:
    """Time the process in turns with its peer, then its phases; print both."""
    runs = {
        "python -c pass (peer)": [sys.executable, "-c", "pass"],
        "dob evaluate ... --episodes 50": [sys.executable, "-m", "train.cli", *ARGS],
    }
    walls: dict[str, list[float]] = {name: [] for name in runs}
    cpus: dict[str, list[float]] = {name: [] for name in runs}
    load = [os.getloadavg()[0]]
    for _ in range(ROUNDS):
        for name, argv in runs.items():
            wall, cpu, _ = run_timed(argv)
            walls[name].append(wall)
            cpus[name].append(cpu)
        load.append(os.getloadavg()[0])
    peer = statistics.median(walls["python -c pass (peer)"])
    print(
        f"dob evaluate, median of {ROUNDS} fresh processes, in turns with the peer; "
        f"load average {min(load):.2f}-{max(load):.2f}"
    )
    print(f"{'command':32s} {'wall s':>7} {'cpu s':>7} {'vs peer':>8}")
    out = {}
    for name in runs:
        wall, cpu = statistics.median(walls[name]), statistics.median(cpus[name])
        out[name] = wall
        print(f"{name:32s} {wall:7.3f} {cpu:7.3f} {wall / peer:7.1f}x")
    proc = subprocess.run(
        [sys.executable, "-c", _PHASES], capture_output=True, text=True, check=True
    )
    phases = json.loads(proc.stdout.strip().splitlines()[-1])
    print("phases of the same evaluation in one process [s]:")
    for name, seconds in phases.items():
        print(f"  {name:30s} {seconds:7.3f}")
    return out


if __name__ == "__main__":
    main()
