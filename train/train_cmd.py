"""``dob train``: train an agent from a config in RL Zoo's format (see :mod:`train.training`)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from train.agent_config import MAX_TIMESTEPS, load_agent_config
from train.training import default_out, train

HELP = "train an SB3 agent from configs/agents/<name>.yaml into a run folder"


def _positive_int(text: str) -> int:
    try:
        value = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob train``."""
    parser.add_argument("--config", required=True, help="configs/agents/<name>.yaml or a name")
    parser.add_argument("--seed", type=_positive_int, help="training seed (default: the config's)")
    parser.add_argument(
        "--total-timesteps", type=_positive_int, help="training budget (default: n_timesteps)"
    )
    parser.add_argument("--out", type=Path, help="run folder (default runs/<name>/seed_<seed>)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Train and report the run folder, the time and the best held-out score."""
    cfg = load_agent_config(args.config)
    changes = {}
    if args.seed is not None:
        changes["seed"] = args.seed
    if args.total_timesteps is not None:
        if not 1 <= args.total_timesteps <= MAX_TIMESTEPS:
            from dob_env.errors import ConfigError

            raise ConfigError("--total-timesteps", f"must lie in [1, {MAX_TIMESTEPS}]")
        changes["n_timesteps"] = args.total_timesteps
    if changes:
        cfg = cfg.replace(**changes)
    out = args.out or default_out(cfg)
    command = "dob " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    result = train(cfg, out, progress=not args.no_progress, command=command)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        d = result.as_dict()
        print(
            f"trained {cfg.agent.name} ({cfg.agent.algo}, seed {cfg.agent.seed}) for "
            f"{d['timesteps']} steps in {d['seconds']} s ({d['steps_per_second']} steps/s); "
            f"best held-out settled RMS e {d['best_rms_e_settled']:.5f} at step "
            f"{d['best_step']}; run folder {out}"
        )
    return 0
