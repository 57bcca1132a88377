"""``dob tune``: tune an agent's hyperparameters with Optuna (see :mod:`train.training.tune`)."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from agents.config import MAX_TIMESTEPS, load_agent_config
from dob_env.errors import ConfigError
from train.cli.argtypes import positive_int, seconds
from train.cli.flags import named_by_flags
from train.training.tune import GRACE, HEARTBEAT, tune

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob tune``."""
    parser.add_argument("--config", required=True, help="configs/agents/<name>.yaml or a name")
    parser.add_argument(
        "--trials",
        type=positive_int,
        required=True,
        help="finished trials the study is to have, over all its workers",
    )
    parser.add_argument(
        "--total-timesteps",
        type=positive_int,
        help="each trial's budget (default n_timesteps; best_config.yml keeps the config's)",
    )
    parser.add_argument(
        "--storage",
        help="journal file (default <out>/study.journal) or RDB URL, e.g. "
        "postgresql://user@host:5432/db (password in ~/.pgpass); workers sharing it share "
        "the study",
    )
    parser.add_argument("--study-name", help="study name (default: the agent's name)")
    parser.add_argument(
        "--timeout", type=seconds(allow_zero=False), help="seconds after which no trial starts"
    )
    parser.add_argument(
        "--out", type=Path, help="folder of the trial run folders (default runs/<name>/tune)"
    )
    parser.add_argument(
        "--heartbeat",
        type=positive_int,
        default=HEARTBEAT,
        help=f"seconds between a running trial's heartbeats (default {HEARTBEAT})",
    )
    parser.add_argument(
        "--grace",
        type=positive_int,
        default=GRACE,
        help=f"seconds without heartbeat after which a trial is failed and retried "
        f"(default {GRACE})",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    """Run trials until the study has ``--trials``; report the best trial and its config."""
    with named_by_flags(
        out="--out",
        storage="--storage",
        study_name="--study-name",
        trials="--trials",
        timeout="--timeout",
    ):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    cfg = load_agent_config(args.config)
    if args.total_timesteps is not None and not 1 <= args.total_timesteps <= MAX_TIMESTEPS:
        raise ConfigError("--total-timesteps", f"must lie in [1, {MAX_TIMESTEPS}]")
    if args.trials < 1:
        raise ConfigError("--trials", "expected an integer >= 1")
    out = args.out or Path(os.environ.get("DOB_RUNS", "runs")) / cfg.agent.name / "tune"
    progress = not args.no_progress
    result = tune(
        cfg,
        args.trials,
        out,
        total_timesteps=args.total_timesteps,
        storage=args.storage,
        study_name=args.study_name,
        timeout=args.timeout,
        progress=progress,
        heartbeat=args.heartbeat,
        grace=args.grace,
        log=None if progress or args.json else print,
    )
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    d = result.as_dict()
    print(
        f"study {result.study_name} ({result.storage}): {result.n_finished} finished trials "
        f"({result.n_complete} complete, {result.n_pruned} pruned, {result.n_failed} failed); "
        f"{result.ran_here} ran here in {result.seconds:.0f} s ({d['trials_per_hour']} per hour)"
    )
    if result.best_number is not None:
        print(
            f"best: trial {result.best_number}, held-out settled RMS e {result.best_value:.5g}, "
            f"{result.best_params}; re-train with: dob train --config {result.best_config} "
            "--seed 0"
        )
    return 0
