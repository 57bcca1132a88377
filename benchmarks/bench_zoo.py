"""RL Zoo against ``dob train``: the same PPO hyperparameters, the same budget, one run.

``rl_zoo3.train`` with ``configs/zoo/ppo.yml`` (a ``DummyVecEnv`` of 16 single envs) and
``dob train --config residual`` (the native vector env), each for the same number of
steps, in subprocesses one after the other; and RL Zoo once more without
``--num-threads 1``, torch's default of one thread per core. The steps per second are
RL Zoo's own ``fps`` and ``dob train``'s reported rate (its final held-out evaluation
included), and the ratio to ``dob train`` is printed for each.

Usage: ``python -m benchmarks.bench_zoo [steps]`` (default 65536; needs the ``zoo`` extra).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from dob_env.envs import RESIDUAL_ID
from dob_env.resources import configs_root

__all__ = ["main"]


def _zoo(steps: int, folder: Path, threads: bool) -> float:
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", RESIDUAL_ID]
    cmd += ["--gym-packages", "dob_env", "--conf-file", str(configs_root() / "zoo" / "ppo.yml")]
    cmd += ["-f", str(folder), "-n", str(steps), "--eval-freq", "-1", "--seed", "0"]
    if threads:
        cmd += ["--num-threads", "1"]
    folder.mkdir(parents=True, exist_ok=True)
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=folder).stdout
    return float(re.findall(r"\|\s+fps\s+\|\s+(\d+)", out)[-1])


def _dob(steps: int, folder: Path) -> float:
    cmd = [sys.executable, "-m", "train.cli", "train", "--config", "residual", "--json"]
    cmd += ["--total-timesteps", str(steps), "--out", str(folder / "dob"), "--no-progress"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return float(json.loads(out)["steps_per_second"])


def main(steps: int = 65536) -> None:
    """Print the steps per second of each run and its ratio to ``dob train``'s."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        dob = _dob(steps, root)
        runs = {
            "dob train": dob,
            "rl_zoo3 --num-threads 1": _zoo(steps, root / "z1", True),
            "rl_zoo3 (torch's default threads)": _zoo(steps, root / "z2", False),
        }
    for name, rate in runs.items():
        print(f"{name:36s} {rate:8.0f} steps/s   {dob / rate:5.2f}x the time of dob train")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 65536)
