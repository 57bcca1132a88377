"""``dob evaluate``: score one agent on a scenario or distribution, the same draws for every agent.

Examples
--------
``dob evaluate --agent two-dof --scenario test --episodes 50 --json``
``dob evaluate --agent runs/residual/seed_0 --trust --scenario case2 --settle 4``
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.registry import load_agent_seeds
from train.argtypes import int_at_least, seconds
from train.evaluate import DEFAULT_SETTLE, dumps, evaluate

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob evaluate``."""
    parser.add_argument("--agent", required=True, help="registered name (dob agents) or run folder")
    parser.add_argument(
        "--scenario",
        required=True,
        help="case1, case2, train, test or a scenario/distribution file",
    )
    parser.add_argument("--episodes", type=int_at_least(1), default=50, help="episodes (50)")
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of episode 0 (0)")
    parser.add_argument(
        "--settle",
        type=seconds(),
        default=DEFAULT_SETTLE,
        help="start [s] of the settled window (1.0)",
    )
    parser.add_argument("--trajectories", type=Path, help="write episode_<k>.npz files here")
    parser.add_argument(
        "--trust", action="store_true", help="allow loading a model zip from outside the package"
    )
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Evaluate and print a summary (or the JSON object)."""
    agents = load_agent_seeds(args.agent, trust=args.trust)
    result = evaluate(
        agents,
        args.scenario,
        episodes=args.episodes,
        seed=args.seed,
        settle=args.settle,
        trajectories=args.trajectories,
    )
    if args.json:
        print(dumps(result))
        return 0
    m = result["metrics"]
    rob = result["robust"]

    def fmt(entry):
        if entry["mean"] is None:
            return "n/a (all diverged)"
        lo, hi = entry["ci95"]
        return f"{entry['mean']:.5f} [{lo:.5f}, {hi:.5f}]"

    seeds = result["training_seeds"]
    print(
        f"{result['agent']} on {result['scenario']}: {result['episodes']} episodes from seed "
        f"{result['seed']}" + (f", training seeds {seeds}" if seeds else "")
    )
    print(f"  RMS e (whole episode)     {fmt(m['rms_e'])} rad")
    print(f"  RMS e (t >= {result['settle']:g} s)       {fmt(m['rms_e_settled'])} rad")
    print(f"  CVaR10 settled RMS e      {m['cvar10_rms_e_settled']}")
    print(
        f"  diverged {m['diverged_fraction']:.1%}  HF power (>10 Hz) {m['hf_power_fraction']:.2%}"
        f"  at bound {m['at_bound_fraction']:.2%}"
    )
    if rob.get("wu_t") is not None:
        extra = (
            f"  breaks (24b)-(24d) in {rob['violation_fraction']:.0%} of episodes"
            if "violation_fraction" in rob
            else ""
        )
        print(
            f"  ||WuT|| {rob['wu_t']:.4f}  ||Wp(1-Q)|| {rob['wp_s']:.4f}  "
            f"max Re eig {rob['max_re_eig']:.2f}{extra}"
        )
    if args.trajectories:
        print(f"  trajectories in {args.trajectories}")
    return 0
