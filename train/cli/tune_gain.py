"""``dob tune-gain``: CMA-ES over one observer pole set, on the gain env's episode reward.

Writes the ``cmaes`` agent: a :class:`agents.gain.FixedGainAgent` YAML file with the
action, what it scored and what it cost, and the command that produced it
(:func:`train.training.tune_gain.tune_gain_agent`; every candidate runs on the same draws and noise).

Examples
--------
``dob tune-gain --episodes 128 --generations 150 --popsize 12 --seed 0``
``dob tune-gain --generations 5 --out out/cmaes_quick.yaml --json``
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from tqdm import tqdm

from dob_env.errors import ConfigError
from dob_env.files import check_new_file, check_writable
from dob_env.sim.randomization import load_scenario_or_distribution
from train.cli.argtypes import int_at_least, seed_int
from train.io.output_lock import lock_for_file
from train.training.tune_gain import CONSTRAINT_PENALTY, tune_gain_agent

__all__ = ["DEFAULT_OUT", "add_arguments", "default_out", "run"]

#: Where ``--out`` writes by default: a run folder (under ``$DOB_RUNS`` if set), never the
#: shipped agent (``agents/models/cmaes/cmaes.yaml``, which only an explicit ``--out PATH
#: --force`` replaces).
DEFAULT_OUT = Path("runs/cmaes/cmaes.yaml")


def default_out() -> Path:
    """:data:`DEFAULT_OUT`, under ``$DOB_RUNS`` instead of ``runs`` when it is set."""
    root = os.environ.get("DOB_RUNS")
    return DEFAULT_OUT if not root else Path(root) / DEFAULT_OUT.relative_to("runs")


def _step(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value <= 2.0:
        raise argparse.ArgumentTypeError(f"expected a step in (0, 2], got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob tune-gain``."""
    parser.add_argument(
        "--scenario",
        default="train",
        help="scenario or distribution of the tuning draws (name or path; default train)",
    )
    parser.add_argument(
        "--episodes", type=int_at_least(1), default=64, help="draws per candidate (default 64)"
    )
    parser.add_argument(
        "--generations", type=int_at_least(1), default=40, help="CMA-ES generations (default 40)"
    )
    parser.add_argument(
        "--popsize", type=int_at_least(2), default=12, help="candidates per generation (12)"
    )
    parser.add_argument(
        "--seed",
        type=seed_int,
        default=0,
        help="seed of CMA-ES and of the first draw (draw k uses seed + k; default 0)",
    )
    parser.add_argument(
        "--sigma0", type=_step, default=0.4, help="initial step in action units (default 0.4)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"the agent file to write, a new one (default {DEFAULT_OUT}, under $DOB_RUNS if set)",
    )
    parser.add_argument("--force", action="store_true", help="let --out overwrite an existing file")
    parser.add_argument(
        "--constrained",
        action="store_true",
        help="score a candidate that breaks (24b), (24c), (24d) or the sampled (24b) (the "
        f"exact norms of the synthesis) as infeasible: each violation costs "
        f"{CONSTRAINT_PENALTY:g} per unit",
    )
    parser.add_argument("--name", default="cmaes", help="the agent's name in its file")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _check_out(out: Path, force: bool = False) -> None:
    """Fail now, not after the CMA-ES run: a bad name, an existing file (unless ``force``),
    or a folder that refuses a file."""
    if out.is_dir():
        raise ConfigError("--out", f"{out} is a folder; give a .yaml file name")
    if out.suffix not in (".yaml", ".yml"):
        raise ConfigError("--out", f"expected a .yaml or .yml file name, got {out}")
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ConfigError("--out", f"{parent} is not a folder")
    check_writable(out.parent, field="--out")
    check_new_file(out, field="--out", force=force)


def run(args: argparse.Namespace) -> int:
    """Tune, write the agent file, report the score and the cost."""
    load_scenario_or_distribution(args.scenario)  # a bad source fails now, naming it
    if args.out is None:
        args.out = default_out()
    _check_out(args.out, args.force)
    with lock_for_file(args.out, field="--out"):  # one process writes this agent file
        return _tune(args)


def _tune(args: argparse.Namespace) -> int:
    bar = None
    progress = None
    if not args.no_progress:
        bar = tqdm(total=args.generations, desc="cma-es", unit="gen", file=sys.stderr, disable=None)

        def progress(gen: int, best: float) -> None:
            bar.update(1)
            bar.set_postfix(best=f"{best:.5f}")

    # every option spelled out: the line re-creates the file whatever the defaults become
    command = (
        f"dob tune-gain --scenario {shlex.quote(str(args.scenario))} --episodes "
        f"{args.episodes} --generations {args.generations} --popsize {args.popsize} "
        f"--seed {args.seed} --sigma0 {args.sigma0} --out {shlex.quote(str(args.out))}"
        + (" --constrained" if args.constrained else "")
        + (f" --name {shlex.quote(args.name)}" if args.name != "cmaes" else "")
    )
    try:
        tuned = tune_gain_agent(
            args.scenario,
            episodes=args.episodes,
            seed=args.seed,
            generations=args.generations,
            popsize=args.popsize,
            sigma0=args.sigma0,
            constrained=args.constrained,
            name=args.name,
            command=command,
            progress=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    agent, result, info = tuned.agent, tuned.result, tuned.info
    try:
        path = agent.save(args.out, overwrite=args.force)  # never over a file made meanwhile
    except ConfigError as exc:
        raise ConfigError("--out", exc.message) from exc
    if args.json:
        print(json.dumps({"out": str(path), "action": agent.to_dict()["action"], **info}, indent=2))
    else:
        print(
            f"cmaes: mean reward {result.score:.6f} (start {result.start_score:.6f}) on "
            f"{args.episodes} {args.scenario} draws after {result.generations} generations, "
            f"{result.evaluations} evaluations in {result.seconds:.1f} s; wrote {path}"
        )
    return 0
