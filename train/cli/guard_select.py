"""Choose the guard's error level ``e0`` on validation draws and write ``guard.yaml``.

Every candidate ``e0`` (and the unguarded policy) runs validation draws of the training
distributions, ``train`` and ``train_families`` from seed 200000 (neither the bench's
draws, which start at seeds 0 and 100000, nor those the training runs chose their best
model on, 100000 onwards; the bench's families are other files), with every shipped
training seed of the inner agent, the same episodes for every candidate. The score is the mean over the two distributions of the settled RMS error
(from 1 s); the lowest wins. The result, with every candidate's score, is written as the
``guard.yaml`` :mod:`agents.guard` loads.

Usage: ``python -m train.cli.guard_select --inner residual_im --out
agents/models/residual_im_guarded/guard.yaml``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from agents.guard import GuardConfig, GuardedAgent
from agents.registry import load_agent_seeds
from dob_env.files import write_text_atomic
from dob_env.sim.randomization import load_scenario_or_distribution
from train.evaluation.evaluate import episode_metrics, run_seeds

__all__ = ["main", "select"]

VALIDATION = ("train", "train_families")
SEED = 200000


def select(inner: str, grid, episodes: int = 32, tau: float = 0.5) -> tuple[float | None, dict]:
    """``(best e0 or None for no guard, {candidate: score})``."""
    seeds = load_agent_seeds(inner)
    dt = 0.01
    candidates: dict[str, list] = {"none": seeds}
    for e0 in grid:
        candidates[f"{e0:g}"] = [GuardedAgent(a, e0, tau, control_dt=dt) for a in seeds]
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inner", default="residual_im")
    parser.add_argument("--grid", type=float, nargs="+", default=[0.0015, 0.003, 0.006, 0.012])
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--tau", type=float, default=0.5)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    best, scores = select(args.inner, args.grid, args.episodes, args.tau)
    for key, s in scores.items():
        print(f"e0 {key:>7}: " + "  ".join(f"{k} {v:.5f}" for k, v in s.items()))
    if best is None:
        print("the unguarded policy scores best on the validation draws: nothing written")
        return 1
    cfg = GuardConfig(
        inner=args.inner,
        e0=best,
        tau=args.tau,
        description=f"{args.inner} with its correction faded out where the base tracks "
        f"within {best:g} rad (running RMS, {args.tau:g} s)",
        selection={
            "command": "python -m train.cli.guard_select " + " ".join(argv or sys.argv[1:]),
            "validation": f"{', '.join(VALIDATION)}: {args.episodes} episodes from seed {SEED}",
            "scores": scores,
        },
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(
        {k: getattr(cfg, k) for k in ("inner", "e0", "tau", "description", "selection")},
        sort_keys=False,
    )
    write_text_atomic(args.out, text)
    print(f"e0 = {best:g} rad -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
