"""``dob evaluate``: score one agent on a scenario or distribution, the same draws for every agent.

Examples
--------
``dob evaluate --agent two-dof --scenario test --episodes 50 --json``
``dob evaluate --agent runs/residual/seed_0 --trust --scenario case2 --settle 4``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from agents.registry import load_agent_seeds
from dob_env.sim.randomization import load_scenario_or_distribution
from train.bench.certificates import agent_certificate
from train.cli.argtypes import AGENT_HELP, int_at_least, seconds, seed_int
from train.cli.flags import named_by_flags
from train.evaluation.evaluate import DEFAULT_SETTLE, dumps, evaluate, is_deterministic
from train.evaluation.formatting import format_range
from train.evaluation.workers import EVALUATE_POOL_MIN_EPISODES, auto_jobs, default_jobs

__all__ = [
    "DEFAULT_EPISODES",
    "add_arguments",
    "certificate_line",
    "format_table",
    "result_name",
    "run",
]

#: Episodes of a scenario with random draws or sensor noise (a deterministic one runs 1).
DEFAULT_EPISODES = 50


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob evaluate``."""
    parser.add_argument(
        "--agent",
        required=True,
        help=AGENT_HELP,
    )
    parser.add_argument(
        "--scenario",
        required=True,
        help="case1, case2, train, test or a scenario/distribution file",
    )
    parser.add_argument(
        "--episodes",
        type=int_at_least(1),
        help=f"episodes (default {DEFAULT_EPISODES}; 1 for a deterministic scenario such as "
        "case1 or case2, whose episodes are all the same)",
    )
    parser.add_argument("--seed", type=seed_int, default=0, help="seed of episode 0 (0)")
    parser.add_argument(
        "--settle",
        type=seconds(),
        default=DEFAULT_SETTLE,
        help="start [s] of the settled window (1.0)",
    )
    parser.add_argument(
        "--trajectories",
        type=Path,
        metavar="DIR",
        help="write DIR/episode_<k>.npz (DIR/seed_<s>/episode_<k>.npz for each training "
        "seed s of a learned agent)",
    )
    parser.add_argument(
        "--trust",
        action="store_true",
        help="allow loading a model zip from outside the package, or importing a "
        "package.module:attribute controller (both run code)",
    )
    parser.add_argument(
        "--certify",
        action="store_true",
        help="compute the certificate (dob certify) of a residual policy without a stored "
        "one; without it, a stored certificate of the agent's files is reported",
    )
    parser.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="worker processes, one task per batch of 64 episodes of every training seed "
        f"(default: this machine's cores, {default_jobs()}, from {EVALUATE_POOL_MIN_EPISODES} "
        "episodes times training seeds, where workers pay for their start-up, else 1); the "
        "result is the same for every N",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _ci(entry: dict, digits: int = 5) -> tuple[str, str]:
    if entry["mean"] is None:
        return "n/a", "(all diverged)"
    lo, hi = entry["ci95"]
    if lo is None or hi is None:
        return f"{entry['mean']:.{digits}f}", ""
    return f"{entry['mean']:.{digits}f}", f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _robust(rob: dict, key: str, fmt: str) -> str:
    """The mean of a robust metric over the episodes ("n/a" where it does not exist)."""
    value = rob.get(key)
    return "n/a" if value is None else format(value, fmt)


def _broken(rob: dict) -> str:
    """Which of (24b), the sampled (24b), (24c) and (24d) the episodes' gains break."""
    parts = [f"{c} {f:.0%}" for c, f in rob.get("violations", {}).items() if f > 0]
    if parts:
        return "broken: " + ", ".join(parts)
    return "" if not rob.get("violation_fraction") else "(24b)-(24d) or the sampled (24b)"


def result_name(scenario) -> str:
    """The scenario's name as results show it (a file's stem)."""
    return Path(str(scenario)).stem


def format_table(result: dict) -> str:
    """The text summary of :func:`train.evaluation.evaluate.evaluate`: one aligned, rounded table."""
    m, rob = result["metrics"], result["robust"]
    rows: list[tuple[str, str, str]] = [
        ("RMS e, whole episode [rad]", *_ci(m["rms_e"])),
        (f"RMS e, t >= {result['settle']:g} s [rad]", *_ci(m["rms_e_settled"])),
        ("max |e| [rad]", *_ci(m["max_abs_e"])),
        ("RMS residual [N m]", *_ci(m["rms_u"], 4)),
    ]
    cvar = m["cvar10_rms_e_settled"]
    rows.append(("CVaR10 of settled RMS e [rad]", "n/a" if cvar is None else f"{cvar:.5f}", ""))
    rows += [
        ("diverged", f"{m['diverged_fraction']:.1%}", ""),
        ("HF power (> 10 Hz)", f"{m['hf_power_fraction']:.2%}", ""),
        ("at the residual bound", f"{m['at_bound_fraction']:.2%}", ""),
    ]
    if rob.get("wu_t") is not None:
        rows += [
            ("||Wu T||inf (24b)", _robust(rob, "wu_t", ".4f"), ""),
            ("||Wu T||inf, sampled loop (24b)", _robust(rob, "wu_t_sampled", ".4f"), ""),
            ("||Wp (1 - Q)||inf (24c)", _robust(rob, "wp_s", ".4f"), ""),
            ("max Re eig (24d) [1/s]", _robust(rob, "max_re_eig", ".2f"), ""),
        ]
        if "violation_fraction" in rob:
            rows.append(
                (
                    "episodes breaking a condition",
                    f"{rob['violation_fraction']:.0%}",
                    _broken(rob),
                )
            )
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"  {'':<{w0}}  {'mean':>{w1}}  95 % CI"]
    lines += [f"  {a:<{w0}}  {b:>{w1}}  {c}".rstrip() for a, b, c in rows]
    return "\n".join(lines)


def certificate_line(cert: dict) -> str:
    """One line of a certificate's cells (:func:`train.bench.certificates.agent_certificate`)."""
    if cert["status"] in ("not certifiable", "missing"):
        return f"{cert['status']} ({cert['reason']})"

    dm = "unstable" if cert["disk_margin"] is None else f"{cert['disk_margin']:.3f}"
    verdict = "bars kept" if cert["meets_bars"] else "misses: " + "; ".join(cert["failed"])
    return (
        f"{cert['status']}: disk margin {dm} (base {cert['base_disk_margin']:.3f}), stable K_N "
        f"{format_range(cert['stable_kn'], cert['kn_set'])}, "
        f"{cert['positive_lyapunov_fraction']:.0%} of episodes with "
        f"a positive exponent; {verdict}"
    )


def run(args: argparse.Namespace) -> int:
    """Evaluate and print a summary (or the JSON object)."""
    source = load_scenario_or_distribution(args.scenario)  # a bad name fails first
    agents = load_agent_seeds(args.agent, trust=args.trust)

    # a stored certificate is read (and a damaged one refused) before the episodes run
    certificate = agent_certificate(args.agent, agents)
    deterministic = is_deterministic(source)
    episodes = args.episodes or (1 if deterministic else DEFAULT_EPISODES)
    note = None
    if deterministic and args.episodes is None:
        note = (
            f"{result_name(args.scenario)} is deterministic, a fixed scenario without sensor "
            "noise whose episodes are all the same: 1 episode ran (--episodes N for more)"
        )
    bar = None
    if not args.no_progress:
        bar = tqdm(
            total=episodes * len(agents),
            desc=f"evaluate {agents[0].name}",
            unit="episode",
            file=sys.stderr,
            disable=None,  # no bar on a non-terminal stderr (a log file)
            bar_format="{l_bar}{bar}| {n:.0f}/{total_fmt} episodes [{elapsed}<{remaining}]",
            leave=False,
        )
    try:
        with named_by_flags(trajectories="--trajectories"):
            result = evaluate(
                agents,
                source,
                episodes=episodes,
                seed=args.seed,
                settle=args.settle,
                trajectories=args.trajectories,
                progress=None if bar is None else bar.update,
                jobs=(
                    auto_jobs(episodes * len(agents), EVALUATE_POOL_MIN_EPISODES)
                    if args.jobs is None
                    else args.jobs
                ),
                spec=args.agent,
                trust=args.trust,
            )
    finally:
        if bar is not None:
            bar.close()
    result["scenario"] = result_name(args.scenario)
    if args.certify and certificate["status"] == "missing":
        certificate = agent_certificate(args.agent, agents, compute=True)
    result["certificate"] = certificate
    if args.json:
        print(dumps(result))
        return 0
    seeds = result["training_seeds"]
    count = f"{episodes} episode{'s' if episodes != 1 else ''}"
    print(
        f"{result['agent']} on {result['scenario']}: {count} from seed {result['seed']}"
        + (f", training seeds {seeds}" if seeds else "")
    )
    if note:
        print(f"  note: {note}")
    print(format_table(result))
    print(f"  certificate: {certificate_line(result['certificate'])}")
    if args.trajectories:
        print(f"  trajectories in {args.trajectories}")
    return 0
