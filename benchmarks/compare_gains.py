"""Gain agents on one objective: the gain env's mean reward (-RMS e of a 4 s episode).

Rows: the shipped ``cmaes`` action, the NLP designs and the paper's gains as fixed actions
of the same pole map (``dob`` = nlp_robust, ``dob:nlp_implementable``, ``dob:paper``,
``dob:l0``; their exact L is reproduced by :func:`agents.gain.action_for_gain`), and the
shipped learned ``gain`` agent (each seed sees every draw's context). Draw sets: the
draws ``cmaes`` was tuned on, held-out draws of the same distribution (seeds 100000+) and
the test distribution. Every row runs on the same draws and noise
(:class:`agents.gain.GainObjective`). Beside the RMS: Table 1's robust metrics of each gain
on the nominal loop (‖WuT‖∞ of (24b), ‖Wp(1-Q)‖∞ of (24c), max Re λ of (24d); for the
learned agent the mean over draws and the fraction of draws whose gain breaks one).

``--evaluate`` prints instead what the one evaluator (:func:`train.evaluation.evaluate.evaluate`,
the residual env with each agent's gain installed) reports for ``gain`` (every shipped
seed), ``cmaes``, ``dob`` and ``dob:nlp_implementable`` on ``test`` (seed 0) and on
held-out ``train`` draws (seed 100000): settled RMS with its CI, the diverged fraction
and the robust metrics.

Usage: ``python -m benchmarks.compare_gains [--episodes 256] [--evaluate [--eval-episodes
50]] [--json]`` (not a ``bench_`` module: ``make bench`` does not run it).
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from agents import load_agent, load_agent_seeds
from agents.gain import GainObjective
from agents.learned import SHIPPED_DIR
from dob_env.designs import resolve_controller
from train.evaluation.stats import bootstrap_mean_ci, paired_improvement_ci

__all__ = ["DESIGNS", "EVAL_AGENTS", "compare", "evaluate_agents", "main"]

#: Fixed-gain rows besides ``cmaes``: (agent name, design name).
DESIGNS = (
    ("dob", "nlp_robust"),
    ("dob:nlp_implementable", "nlp_implementable"),
    ("dob:paper", "paper"),
    ("dob:l0", "l0"),
)


#: Agents of ``--evaluate``.
EVAL_AGENTS = ("gain", "cmaes", "dob", "dob:nlp_implementable")


def evaluate_agents(episodes: int = 50, settle: float = 1.0) -> list[dict]:
    """:func:`train.evaluation.evaluate.evaluate` of :data:`EVAL_AGENTS` on test and held-out train."""
    from train.evaluation.evaluate import evaluate

    out = []
    for scenario, seed in (("test", 0), ("train", 100_000)):
        for name in EVAL_AGENTS:
            if name == "gain" and not _has_gain():
                continue
            agents = load_agent_seeds(name)
            r = evaluate(agents, scenario, episodes=episodes, seed=seed, settle=settle)
            if name == "gain":
                # per-seed settled RMS: each seed alone on the same draws
                r["per_seed_rms_e_settled"] = [
                    evaluate(a, scenario, episodes=episodes, seed=seed, settle=settle)["metrics"][
                        "rms_e_settled"
                    ]["mean"]
                    for a in agents
                ]
            out.append(r)
    return out


def eval_markdown(results: list[dict]) -> str:
    """The evaluator's results as Markdown."""
    lines = [
        "| scenario | agent | settled RMS e (95 % CI) | RMS e | diverged | ‖WuT‖∞ | "
        "‖Wp(1−Q)‖∞ | max Re λ | breaks (24b-d) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        m, rb = r["metrics"], r["robust"]
        s = m["rms_e_settled"]
        seeds = r.get("training_seeds") or []
        name = r["agent"] + (f" ({len(seeds)} seeds)" if len(seeds) > 1 else "")
        viol = rb.get("violation_fraction")
        lines.append(
            f"| {r['scenario']} (seed {r['seed']}) | {name} | {_fmt(s['mean'])} "
            f"[{_fmt(s['ci95'][0])}, {_fmt(s['ci95'][1])}] | {_fmt(m['rms_e']['mean'])} | "
            f"{m['diverged_fraction']:.3f} | {_fmt(rb['wu_t'], 3)} | {_fmt(rb['wp_s'], 3)} | "
            f"{_fmt(rb['max_re_eig'], 2)} | {'—' if viol is None else f'{viol:.2f}'} |"
        )
        if "per_seed_rms_e_settled" in r:
            per = ", ".join(_fmt(x) for x in r["per_seed_rms_e_settled"])
            lines.append(f"| | per seed | {per} | | | | | | |")
    return "\n".join(lines)


def _robust(objective: GainObjective, infos: list[dict], cache: dict) -> dict:
    """Table 1 metrics of each draw's gain (mean) and the fraction breaking (24b)-(24d)."""
    task = objective.task
    pr = task.problem
    rows = []
    for d, info in zip(objective.draws, infos, strict=True):
        L = np.asarray(info["L"])
        key = (tuple(np.round(L, 12)), d.scenario.plant.K_N_nominal, d.scenario.exo)
        if key not in cache:
            _, loop = task.context(d.scenario)
            m = loop.metrics(L, pr.band_hz, gamma=pr.gamma, sigma_s=pr.sigma_s)
            cache[key] = (
                m.wu_t,
                m.wp_s,
                m.max_re_eig,
                bool(m.wu_t >= 1.0 or m.wp_s > pr.gamma or m.max_re_eig > -pr.sigma_s),
            )
        rows.append(cache[key])
    arr = np.array([r[:3] for r in rows], float)
    return {
        "wu_t": float(arr[:, 0].mean()),
        "wp_s": float(arr[:, 1].mean()),
        "max_re_eig": float(arr[:, 2].mean()),
        "violation_fraction": float(np.mean([r[3] for r in rows])),
    }


def _row(name: str, rewards: np.ndarray, infos: list[list[dict]], objective, cache) -> dict:
    rms = -np.asarray(rewards, float)  # (n_seeds, E); diverged episodes count 10
    mean, (lo, hi) = bootstrap_mean_ci(rms)
    robust = [_robust(objective, inf, cache) for inf in infos]
    return {
        "agent": name,
        "rms_e": mean,
        "ci95": [lo, hi],
        "per_seed": [float(x) for x in rms.mean(axis=1)],
        "diverged": int(sum(bool(i["diverged"]) for inf in infos for i in inf)),
        "robust": {k: float(np.mean([r[k] for r in robust])) for k in robust[0]},
        "_rms": rms,
    }


def compare(draw_sets: list[tuple[str, str, int, int]], *, include_gain: bool = True) -> list:
    """One table per draw set ``(label, scenario, seed, episodes)``."""
    cmaes = load_agent("cmaes")
    gains = load_agent_seeds("gain") if include_gain and _has_gain() else []
    tables = []
    for label, scenario, seed, episodes in draw_sets:
        obj = GainObjective(scenario, episodes=episodes, seed=seed)
        aug = obj.task.context(obj.draws[0].scenario)[0].aug
        cache: dict = {}
        rows = []
        r, inf = obj.rewards(cmaes.action)
        rows.append(_row("cmaes", r, inf, obj, cache))
        for name, design in DESIGNS:
            a = obj.action_of(resolve_controller(design, aug))
            r, inf = obj.rewards(a)
            rows.append(_row(name, r, inf, obj, cache))
        if gains:
            per = [obj.agent_rewards(g) for g in gains]
            rows.append(
                _row(
                    f"gain ({len(gains)} seeds)",
                    np.stack([p[0] for p in per]),
                    [p[1] for p in per],
                    obj,
                    cache,
                )
            )
        base = rows[0]["_rms"][0]
        for row in rows:
            imp, (ilo, ihi) = paired_improvement_ci(row.pop("_rms"), base)
            row["vs_cmaes_pct"] = [imp, ilo, ihi]
        tables.append(
            {"label": label, "scenario": scenario, "seed": seed, "episodes": episodes, "rows": rows}
        )
    return tables


def _has_gain() -> bool:
    return (SHIPPED_DIR / "gain").is_dir()


def _fmt(x: float, digits: int = 5) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def markdown(tables: list) -> str:
    """The tables as Markdown."""
    out = []
    for t in tables:
        out.append(
            f"\n**{t['label']}** ({t['scenario']}, {t['episodes']} draws from seed {t['seed']})\n"
        )
        out.append(
            "| agent | RMS e [rad] (95 % CI) | vs cmaes [%] (95 % CI) | diverged | "
            "‖WuT‖∞ | ‖Wp(1−Q)‖∞ | max Re λ | breaks (24b-d) |"
        )
        out.append("|---|---|---|---|---|---|---|---|")
        for r in t["rows"]:
            rb = r["robust"]
            imp, lo, hi = r["vs_cmaes_pct"]
            out.append(
                f"| {r['agent']} | {_fmt(r['rms_e'])} [{_fmt(r['ci95'][0])}, "
                f"{_fmt(r['ci95'][1])}] | {imp:+.1f} [{lo:+.1f}, {hi:+.1f}] | {r['diverged']} | "
                f"{rb['wu_t']:.3f} | {rb['wp_s']:.3f} | {rb['max_re_eig']:.2f} | "
                f"{rb['violation_fraction']:.2f} |"
            )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Print the comparison (Markdown or JSON)."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.compare_gains", description=__doc__)
    p.add_argument("--episodes", type=int, default=256, help="held-out and test draws (256)")
    p.add_argument("--no-gain", action="store_true", help="leave out the learned gain agent")
    p.add_argument("--evaluate", action="store_true", help="the evaluator's table instead")
    p.add_argument("--eval-episodes", type=int, default=50, help="episodes of --evaluate (50)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.evaluate:
        results = evaluate_agents(args.eval_episodes)
        print(json.dumps(results, indent=2) if args.json else eval_markdown(results))
        return 0
    tuned = load_agent("cmaes").result
    sets = [
        ("tuning draws", tuned.get("scenario", "train"), tuned.get("seed", 0), tuned["episodes"]),
        ("held-out train draws", "train", 100_000, args.episodes),
        ("test", "test", 0, args.episodes),
    ]
    tables = compare(sets, include_gain=not args.no_gain)
    if args.json:
        print(json.dumps(tables, indent=2))
    else:
        print(markdown(tables))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
