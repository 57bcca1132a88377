"""``dob train``: train an agent from a config in RL Zoo's format (see :mod:`train.training.run`)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from agents.config import MAX_TIMESTEPS, load_agent_config
from dob_env.errors import ConfigError
from train.cli.argtypes import positive_int, seed_int
from train.cli.flags import named_by_flags
from train.training.run import default_out, resume, train

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob train``."""
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--config", help="configs/agents/<name>.yaml or a name")
    what.add_argument(
        "--resume",
        type=Path,
        metavar="RUN_DIR",
        help="continue a killed run from its last checkpoint (bit-identical to an "
        "uninterrupted run; its config.yml is the config)",
    )
    parser.add_argument("--seed", type=seed_int, help="training seed (default: the config's)")
    parser.add_argument(
        "--total-timesteps", type=positive_int, help="training budget (default: n_timesteps)"
    )
    parser.add_argument("--out", type=Path, help="run folder (default runs/<name>/seed_<seed>)")
    parser.add_argument(
        "--checkpoint-every",
        type=positive_int,
        metavar="N",
        help="env steps between checkpoints (default: dob.checkpoint_every; 0: none)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Train (or resume) and report the run folder, the time and the best held-out score."""
    command = "dob " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.resume is not None:
        for flag, value in (
            ("--seed", args.seed),
            ("--total-timesteps", args.total_timesteps),
            ("--out", args.out),
            ("--checkpoint-every", args.checkpoint_every),
        ):
            if value is not None:
                raise ConfigError(
                    flag, "not with --resume (the run folder's config.yml says it all)"
                )
        out = args.resume
        with named_by_flags(resume="--resume"):
            result = resume(out, progress=not args.no_progress, command=command)
        cfg = load_agent_config(out / "config.yml")
    else:
        cfg = load_agent_config(args.config)
        changes = {}
        if args.seed is not None:
            changes["seed"] = args.seed
        if args.total_timesteps is not None:
            if not 1 <= args.total_timesteps <= MAX_TIMESTEPS:
                raise ConfigError("--total-timesteps", f"must lie in [1, {MAX_TIMESTEPS}]")
            changes["n_timesteps"] = args.total_timesteps
        if args.checkpoint_every is not None:
            changes["checkpoint_every"] = args.checkpoint_every
        if changes:
            cfg = cfg.replace(**changes)
        out = args.out or default_out(cfg)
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
