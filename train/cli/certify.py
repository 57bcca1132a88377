"""``dob certify``: the margins of the loop a residual agent closes, base vs with its policy.

Examples
--------
``dob certify --agent residual --out out/certify``
``dob certify --agent two-dof --json``
``dob certify --agent runs/residual/seed_0 --trust --episodes 20 --sdp``
``dob certify --agent residual --jobs 2`` (the five seeds in two worker processes)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tqdm import tqdm

from agents.registry import load_agent_seeds
from dob_env.errors import ConfigError
from train.certify.report import format_table, write_certificate
from train.certify.run import (
    DELAY_COST,
    MAX_KN_POINTS,
    MAX_NOMINAL_DELAY,
    MAX_POINTS,
    MAX_TOTAL_DELAY,
    POINTS_COST,
    CertifyOptions,
    certify,
)
from train.cli.argtypes import AGENT_HELP, int_at_least, seconds, seed_int
from train.evaluation.workers import default_jobs
from train.io.outdir import claim_folder

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob certify``."""
    parser.add_argument(
        "--agent",
        required=True,
        help=AGENT_HELP,
    )
    parser.add_argument(
        "--trust",
        action="store_true",
        help="allow loading a model zip from outside the package, or importing a "
        "package.module:attribute controller (both run code)",
    )
    parser.add_argument("--json", action="store_true", help="print the certificate as JSON")
    parser.add_argument("--out", type=Path, help="write report.md, certificate.json and a PNG here")
    parser.add_argument(
        "--episodes", type=int_at_least(1), default=50, help="episodes of each distribution (50)"
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of episode 0 (0)")
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=["case2", "test"],
        metavar="SCENARIO",
        help="scenarios and distributions of the operating points (case2 test)",
    )
    parser.add_argument(
        "--points",
        type=int_at_least(1, MAX_POINTS, POINTS_COST),
        default=64,
        help=f"visited states with own margins (64, at most {MAX_POINTS})",
    )
    parser.add_argument(
        "--kn-points",
        type=int_at_least(2, MAX_KN_POINTS, POINTS_COST),
        default=7,
        help=f"slopes of the K_N set (7, at most {MAX_KN_POINTS})",
    )
    parser.add_argument(
        "--max-delay",
        type=int_at_least(1, MAX_TOTAL_DELAY, DELAY_COST),
        default=40,
        help=f"largest extra delay tried (40; --delay + --max-delay at most {MAX_TOTAL_DELAY})",
    )
    parser.add_argument(
        "--delay",
        type=int_at_least(0, MAX_NOMINAL_DELAY, DELAY_COST),
        default=0,
        help=f"sensor delay of the nominal model (0; at most {MAX_NOMINAL_DELAY})",
    )
    parser.add_argument(
        "--burn-in", type=seconds(), default=1.0, help="Lyapunov estimate's transient [s] (1)"
    )
    parser.add_argument(
        "--sdp", action="store_true", help="also solve LipSDP-Neuron (SCS; minutes per policy)"
    )
    parser.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help=f"worker processes, one training seed each at a time (default: this machine's "
        f"cores, {default_jobs()}; a single seed runs here); the certificate is the same for "
        "every N",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Certify, print the table (or the JSON) and write the report."""
    if args.delay + args.max_delay > MAX_TOTAL_DELAY:
        raise ConfigError(
            "--max-delay",
            f"--delay + --max-delay must be at most {MAX_TOTAL_DELAY} samples ({DELAY_COST}),"
            f" got {args.delay} + {args.max_delay}",
        )
    options = CertifyOptions(
        scenarios=tuple(args.scenarios),
        episodes=args.episodes,
        seed=args.seed,
        kn_points=args.kn_points,
        points=args.points,
        max_delay=args.max_delay,
        delay_steps=args.delay,
        burn_in=args.burn_in,
        sdp=args.sdp,
    )
    agents = load_agent_seeds(args.agent, trust=args.trust)
    if args.out is not None:
        with claim_folder(args.out):
            cert = _certify(agents, options, args)
            paths = write_certificate(cert, args.out)
    else:
        cert = _certify(agents, options, args)
        paths = {}
    if args.json:
        print(json.dumps(cert, indent=1, allow_nan=False))
        return 0
    print(format_table(cert))
    print(f"({cert['seconds']:.0f} s)")
    for p in paths.values():
        print(f"  wrote {p}")
    return 0


def _certify(agents, options: CertifyOptions, args: argparse.Namespace) -> dict:
    jobs = default_jobs() if args.jobs is None else args.jobs
    where = {"jobs": jobs, "spec": args.agent, "trust": args.trust}
    if args.no_progress:
        return certify(agents, options, **where)

    bar = tqdm(
        total=None,
        desc="dob certify",
        unit="stage",
        leave=False,
        file=sys.stderr,
        disable=None,  # no bar on a non-terminal stderr (a log file)
    )

    def progress(done, total, label):
        bar.total = total
        bar.set_postfix_str(label[:48])
        bar.update(1)

    try:
        return certify(agents, options, progress=progress, **where)
    finally:
        bar.close()
