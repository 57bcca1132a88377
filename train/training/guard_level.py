"""The guard's error level ``e0``, chosen on validation draws (``python -m train.cli.guard_select``).

Every candidate ``e0`` (and the unguarded policy) runs validation draws of the training
distributions, :data:`VALIDATION` from seed :data:`SEED` (neither the bench's draws, which
start at seeds 0 and 100000, nor those the training runs chose their best model on, 100000
onwards), with every shipped training seed of the inner agent, the same episodes for every
candidate. The score is the mean over the distributions of the settled RMS error (from
1 s); the lowest wins.
"""

from __future__ import annotations

import sys

import numpy as np
from tqdm import tqdm

from agents.guard import GuardedAgent
from agents.registry import load_agent_seeds
from dob_env.sim.randomization import load_scenario_or_distribution
from train.evaluation.evaluate import episode_metrics, run_seeds

__all__ = ["SEED", "VALIDATION", "select"]

#: The validation distributions.
VALIDATION = ("train", "train_families")
#: The first seed of the validation draws.
SEED = 200000


def select(inner: str, grid, episodes: int = 32, tau: float = 0.5) -> tuple[float | None, dict]:
    """``(best e0 or None for no guard, {candidate: score})``."""
    seeds = load_agent_seeds(inner)
    candidates: dict[str, list] = {"none": seeds}
    for e0 in grid:
        candidates[f"{e0:g}"] = [GuardedAgent(a, e0, tau) for a in seeds]
    scores = {}
    with tqdm(total=len(candidates) * len(VALIDATION), desc="guard", file=sys.stderr) as bar:
        for key, agents in candidates.items():
            per = []
            for name in VALIDATION:
                src = load_scenario_or_distribution(name)
                batches = run_seeds(agents, src, episodes, SEED)
                per.append(float(np.nanmean([episode_metrics(b, 1.0)["rms_e_settled"]
                                             for b in batches])))  # fmt: skip
                bar.update(1)
            scores[key] = {"mean": float(np.mean(per)), **dict(zip(VALIDATION, per, strict=True))}
    best = min(scores, key=lambda k: scores[k]["mean"])
    return (None if best == "none" else float(best)), scores
