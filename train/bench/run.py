"""``dob bench``: every registered agent on one suite, with CIs, chattering and robustness.

For each agent (every training seed of a learned one) and each scenario or sweep point of
the suite (:mod:`train.bench.config`, ``configs/benchmark/default.yaml``), the one
evaluator (:func:`train.evaluation.evaluate.evaluate`) runs the same scenario draws and sensor-noise
seeds. Each evaluation is appended to ``results.jsonl`` as it finishes
(:mod:`train.bench.journal`; ``dob bench --resume`` skips the ones there). At the end the
results are written as ``results.json`` (a list of ``dob evaluate`` objects, with
a ``sweep`` field where it applies), ``results.csv``, ``report.md`` (the verdict at a
glance, :mod:`train.bench.headline`: settled RMS e on the headline scenarios with 95 % CIs,
the change against the strongest classical row with a paired CI, the worst held-out family
and a safety mark; then the full tables, chattering and robustness beside every RMS, and
the measured transients that justify each settle window), the same report as one
self-contained ``report.html`` (:mod:`train.bench.html`) and PNG figures.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.registry import BASES, CLASSICAL_ROWS, GAIN_AGENTS, LEARNED, load_agent_seeds
from dob_env.errors import ConfigError, DobEnvError
from dob_env.files import atomic_path, write_text_atomic
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from train.bench.aggregates import rliable_aggregates
from train.bench.certificates import DISK_MARGIN_RATIO_BAR
from train.bench.config import BenchConfig, check_suite_sources
from train.bench.config import suite_runs as _runs
from train.bench.journal import BenchJournal
from train.bench.pool import EvalTask, auto_jobs, run_tasks
from train.certify.report import format_against, format_range
from train.evaluation.evaluate import (
    episode_metrics,
    robust_metrics,
    run_seeds,
    summarize,
)
from train.evaluation.stats import paired_improvement_ci, settling_time

__all__ = [
    "BenchResult",
    "aggregates_markdown",
    "certificate_markdown",
    "compare_agents",
    "family_markdown",
    "family_summary",
    "fixed_source",
    "headline",
    "keeps_guarantees",
    "run_bench",
    "strongest_classical",
]


def fixed_source(source, key: str, value: float):
    """``source`` with ``key`` held at ``value`` (a distribution keeps drawing the rest).

    ``backlash_width`` sets a symmetric dead band of that width with the backlash on.
    """
    if not isinstance(source, ScenarioDistribution):
        if key == "backlash_width":
            changes = {"backlash": {"enabled": True, "delta1": value / 2, "delta2": -value / 2}}
        else:
            changes = {key: value}
        return source.with_overrides(changes)
    if key == "backlash_width":
        choice = tuple(c for c in source.choice if c[0] != "backlash.enabled")
        base = source.base.with_overrides({"backlash.enabled": True})
        return dataclasses.replace(
            source,
            base=base,
            choice=choice,
            backlash_width=(value, value),
            backlash_asymmetry=(0.0, 0.0),
            name=f"{source.name}[{key}={value:g}]",
        )

    def keep(rows):
        return tuple(r for r in rows if r[0] != key)

    return dataclasses.replace(
        source,
        base=source.base.with_overrides({key: value}),
        uniform=keep(source.uniform),
        log_uniform=keep(source.log_uniform),
        integer=keep(source.integer),
        choice=keep(source.choice),
        name=f"{source.name}[{key}={value:g}]",
    )


@dataclasses.dataclass
class BenchResult:
    """Everything ``dob bench`` measured (see :func:`run_bench`)."""

    results: list[dict]
    per_episode: dict[tuple[str, str], np.ndarray]
    skipped: dict[str, str]
    settling: dict[str, dict[str, float]]
    seconds: float
    config: BenchConfig
    quick: bool
    traces: dict[str, tuple[np.ndarray, np.ndarray]]
    family_traces: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = dataclasses.field(
        default_factory=dict
    )
    #: Evaluations read back from ``results.jsonl`` (``--resume``) rather than run.
    resumed: int = 0
    #: Per agent: its certificate cells (:func:`train.bench.certificates.agent_certificate`).
    certificates: dict[str, dict] = dataclasses.field(default_factory=dict)


def run_bench(
    cfg: BenchConfig,
    *,
    quick: bool = False,
    trust: bool = False,
    progress=None,
    journal: BenchJournal | None = None,
    certify: bool = False,
    certificates_out: str | Path | None = None,
    sources: dict | None = None,
    jobs: int | None = 1,
) -> BenchResult:
    """Run the suite ``cfg`` (``quick``: fewer episodes and sweep points).

    Parameters
    ----------
    cfg : BenchConfig
    quick : bool
    trust : bool
        Allow agents given as run folders outside the package.
    progress : callable, optional
        ``progress(done, total, label)`` after each evaluation.
    journal : BenchJournal, optional
        Each finished evaluation is appended to it at once (``results.jsonl``), and the
        evaluations it already holds (``--resume``) are read back instead of run.
    certify : bool
        Compute the certificate (``dob certify``) of every residual agent with a policy that
        has no stored certificate of its files (:mod:`train.bench.certificates`); otherwise such
        an agent's certificate cells say it is missing and how to make it.
    certificates_out : str or Path, optional
        Folder where computed certificates are written (``<folder>/<agent>/``) and looked
        up again (``--resume``).
    sources : dict, optional
        What :func:`train.bench.config.check_suite_sources` returned for ``cfg`` (default:
        it is called here, before anything runs).
    jobs : int or None
        Worker processes for the evaluations (:mod:`train.bench.pool`; 1: all in this
        process; ``None``: :func:`~train.bench.pool.auto_jobs` of the episodes to run,
        summed over the training seeds). The results are the same for every ``jobs``,
        and so is their order in ``results`` and in ``results.jsonl``.
    """
    t0 = time.perf_counter()
    # every entry's scenario and settle window, before any work
    loaded = check_suite_sources(cfg) if sources is None else sources
    agents: dict[str, list] = {}
    skipped: dict[str, str] = {}
    for spec in cfg.agents:
        try:
            agents[spec] = load_agent_seeds(spec, trust=trust)
        except DobEnvError as exc:
            if spec in (*LEARNED, *GAIN_AGENTS):
                skipped[spec] = exc.message
                continue
            raise
    certificates = {
        spec: _certificate(spec, seeds, certify, certificates_out) for spec, seeds in agents.items()
    }
    runs = _runs(cfg, quick)
    sources: dict[str, Any] = {}
    results: list[dict] = []
    per_episode: dict[tuple[str, str], np.ndarray] = {}
    settling: dict[str, dict[str, float]] = {}
    traces: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    family_traces: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    family_names = {f.name for f in cfg.families}
    env_overrides = {"residual_limit": cfg.residual_limit}
    # every evaluation in the suite's order; those in the journal (--resume) read back
    order: list[tuple[str, str]] = []
    outs: dict[int, tuple] = {}
    tasks: list[EvalTask] = []
    for label, scenario, run, value in runs:
        for name in agents:
            row = None if journal is None else journal.done.get((name, label))
            if row is not None:  # finished by an earlier run (--resume)
                outs[len(order)] = BenchJournal.unpack(row)
            else:
                tasks.append(EvalTask(len(order), name, label, scenario, run, value))
            order.append((name, label))
    resumed = len(outs)
    total, done = len(order), 0
    for i in sorted(outs):
        done += 1
        if progress is not None:
            progress(done, total, f"{order[i][0]} on {order[i][1]}")

    def local(task: EvalTask) -> tuple:  # one evaluation in this process
        key = f"{task.scenario}|{getattr(task.run, 'key', '')}|{task.value}"
        if key not in sources:
            src = loaded.get(task.scenario) or load_scenario_or_distribution(task.scenario)
            sources[key] = (
                src if task.value is None else fixed_source(src, task.run.key, task.value)
            )
        return _evaluate_row(
            task.name, agents[task.name], task.label, task.scenario, sources[key], task.run,
            task.value, env_overrides, family_names,
        )  # fmt: skip

    if jobs is None:  # the machine's cores where workers pay for their start-up
        jobs = auto_jobs(sum(t.run.episodes * len(agents[t.name]) for t in tasks))
    finished = run_tasks(
        tasks, jobs=jobs, env_overrides=env_overrides, families=family_names, trust=trust,
        local=local,
    )  # fmt: skip
    with contextlib.closing(finished):
        for i, out in finished:
            outs[i] = out
            if journal is not None:
                journal.append(BenchJournal.row(out[0], order[i][1], *out[1:]))
            done += 1
            if progress is not None:
                progress(done, total, f"{order[i][0]} on {order[i][1]}")
    if journal is not None:
        journal.rewrite(order)  # the suite's order, whatever order the workers finished in
    for i, (name, label) in enumerate(order):
        entry, per_ep, settle_time, trace, family_trace = outs[i]
        if family_trace is not None:
            family_traces.setdefault(label, {})[name] = family_trace
        results.append(entry)
        per_episode[(name, label)] = per_ep
        if settle_time is not None:
            settling.setdefault(label, {})[name] = settle_time
        if trace is not None:
            traces[name] = trace
    return BenchResult(
        results=results,
        per_episode=per_episode,
        skipped=skipped,
        settling=settling,
        seconds=time.perf_counter() - t0,
        config=cfg,
        quick=quick,
        traces=traces,
        family_traces=family_traces,
        resumed=resumed,
        certificates=certificates,
    )


def _certificate(spec: str, seeds: list, compute: bool, out: str | Path | None) -> dict:
    """The certificate cells of one agent of the bench (stored, computed or missing)."""
    from train.bench.certificates import agent_certificate

    folder = None
    if out is not None:
        folder = Path(out) / "".join(c if c.isalnum() or c in "-_@" else "_" for c in spec)
    return agent_certificate(spec, seeds, compute=compute, out=folder, also=folder)


def _evaluate_row(name, seeds, label, scenario, source, run, value, env_overrides, families):
    """One evaluation of the suite: the entry, per-episode settled RMS, transient, trace,
    family trace."""
    batches = run_seeds(seeds, source, run.episodes, run.seed, env_overrides=env_overrides)
    metrics = [episode_metrics(b, run.settle) for b in batches]
    diverged = np.stack([b.diverged for b in batches])
    first = seeds[0]
    entry = {
        "agent": name,
        "kind": first.kind,
        "scenario": label,
        "source": str(scenario),
        "episodes": run.episodes,
        "seed": run.seed,
        "settle": float(run.settle),
        "training_seeds": [s for a in seeds for s in a.trained_seeds],
        "residual_limit": batches[0].residual_limit,
        "metrics": summarize(metrics, diverged, seed=run.seed),
        "robust": robust_metrics(first, batches),
    }
    if value is not None:
        entry["sweep"] = {"name": run.name, "key": run.key, "value": float(value)}
    family_trace = None
    if label in families:
        entry["family"] = label
        if name in TRACE_AGENTS:
            b = batches[0]
            n0 = int(b.n_valid[0])
            family_trace = (b.t[:n0], b.e[0, :n0])
    per_ep = np.stack([m["rms_e_settled"] for m in metrics])
    settle_time = trace = None
    if value is None and name in ("dob", "two-dof", "residual"):
        b = batches[0]
        if name in ("dob", "two-dof"):
            ts = [
                settling_time(b.e[i, : b.n_valid[i]], b.dt)
                for i in range(b.episodes)
                if not b.diverged[i]
            ]
            settle_time = float(np.median(ts)) if ts else math.nan
        if label == "case2":
            trace = (b.t[: b.n_valid[0]], b.e[0, : b.n_valid[0]])
    return entry, per_ep, settle_time, trace, family_trace


# --------------------------------------------------------------------------- outputs
#: Agents whose first episode of every family is drawn in its PNG.
TRACE_AGENTS = ("dob", "two-dof", "two-dof:im", "residual")


def family_summary(res: BenchResult) -> dict:
    """Per agent and family: settled RMS, its ratio to ``family_base`` with a paired CI.

    The ratio is ``1 - improvement`` of :func:`train.evaluation.stats.paired_improvement_ci` over the
    episodes both agents share (and the candidate's training seeds); ``worst`` is the
    family with the largest ratio, ``diverged`` the fraction of episodes that diverged.
    A learned agent with a classical base (:data:`agents.registry.BASES`) also gets
    ``vs_base``: the same ratio to its own base, and ``worst_vs_base``.
    """
    base = res.config.family_base
    out: dict[str, dict] = {}

    def ratio(cand, ref):
        if ref is None or cand is None:
            return None, [None, None]
        ok = np.isfinite(ref[0]) & np.all(np.isfinite(cand), axis=0)
        if ok.sum() < 2:
            return None, [None, None]
        point, (lo, hi) = paired_improvement_ci(cand[:, ok], ref[0][ok], seed=0)
        return 1.0 - point / 100.0, [1.0 - hi / 100.0, 1.0 - lo / 100.0]

    for fam in res.config.families:
        ref = res.per_episode.get((base, fam.name))
        for name in dict.fromkeys(r["agent"] for r in res.results):
            e = _entry(res, name, fam.name)
            if e is None:
                continue
            row = out.setdefault(name, {"families": {}})
            cell = {
                "rms": e["metrics"]["rms_e_settled"]["mean"],
                "ci95": e["metrics"]["rms_e_settled"]["ci95"],
                "diverged": e["metrics"]["diverged_fraction"],
                "ratio": None,
                "ratio_ci95": [None, None],
            }
            cand = res.per_episode.get((name, fam.name))
            cell["ratio"], cell["ratio_ci95"] = ratio(cand, ref)
            own = BASES.get(name)
            if own is not None:
                row["base"] = own
                r, ci = ratio(cand, res.per_episode.get((own, fam.name)))
                row.setdefault("vs_base", {})[fam.name] = {"ratio": r, "ratio_ci95": ci}
            row["families"][fam.name] = cell
    for row in out.values():
        ratios = {k: c["ratio"] for k, c in row["families"].items() if c["ratio"] is not None}
        row["worst"] = max(ratios, key=ratios.get) if ratios else None
        own = {k: c["ratio"] for k, c in row.get("vs_base", {}).items() if c["ratio"] is not None}
        if own:
            row["worst_vs_base"] = max(own, key=own.get)
    return out


def family_markdown(res: BenchResult) -> str:
    """The per-family tables and the summary (ratio to the family base, worst family)."""
    if not res.config.families:
        return ""
    summ = family_summary(res)
    base = res.config.family_base
    fams = [f.name for f in res.config.families]
    lines = [
        f"## Signal families (settled RMS e as a ratio to `{base}`, paired 95 % CI)",
        "",
        "| agent | " + " | ".join(fams) + " | worst family |",
        "|---" * (len(fams) + 2) + "|",
    ]
    for name, row in summ.items():
        cells = []
        for f in fams:
            c = row["families"].get(f)
            if c is None or c["ratio"] is None:
                if c is None or not c["rms"]:
                    cells.append("n/a")
                else:  # fewer than two episodes where both ran to the end: no paired ratio
                    cells.append(f"n/a (RMS {c['rms']:.4f}, {c['diverged']:.0%} div)")
                continue
            lo, hi = c["ratio_ci95"]
            div = f", {c['diverged']:.0%} div" if c["diverged"] else ""
            cells.append(f"{c['ratio']:.2f} [{lo:.2f}, {hi:.2f}]{div}")
        worst = row["worst"] or "-"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {worst} |")
    own_rows = [(n, r) for n, r in summ.items() if r.get("vs_base")]
    if own_rows:
        lines += [
            "",
            "Learned agents against their own classical base (ratio of settled RMS, paired "
            "95 % CI; the target is <= 1.1 on every family):",
            "",
            "| agent | base | " + " | ".join(fams) + " | worst family |",
            "|---" * (len(fams) + 3) + "|",
        ]
        for name, row in own_rows:
            cells = []
            for f in fams:
                c = row["vs_base"].get(f)
                if c is None or c["ratio"] is None:
                    cells.append("n/a")
                    continue
                lo, hi = c["ratio_ci95"]
                flag = " ✗" if c["ratio"] > 1.1 else ""
                cells.append(f"{c['ratio']:.2f} [{lo:.2f}, {hi:.2f}]{flag}")
            lines.append(
                f"| {name} | {row['base']} | "
                + " | ".join(cells)
                + f" | {row.get('worst_vs_base', '-')} |"
            )
    for fam in res.config.families:
        # the episodes that ran (--quick cuts them); several counts if the rows differ
        ran = sorted({r["episodes"] for r in res.results if r.get("family") == fam.name})
        if not ran:
            ran = [min(fam.episodes, res.config.quick.episodes) if res.quick else fam.episodes]
        lines += [
            "",
            f"### {fam.name} (`{fam.scenario}`, {'/'.join(map(str, ran))} episodes)",
            "",
            "| agent | settled RMS e [95 % CI] | diverged | HF power | HF RMS [N m] |",
            "|---|---|---|---|---|",
        ]
        for r in res.results:
            if r.get("family") != fam.name:
                continue
            m = r["metrics"]
            lines.append(
                f"| {r['agent']} | {_fmt(m['rms_e_settled'])} | {m['diverged_fraction']:.0%} | "
                f"{m['hf_power_fraction']:.2%} | {m['hf_rms_u']:.4f} |"
            )
    return "\n".join(lines)


def aggregates_markdown(res: BenchResult) -> str:
    """IQM over the families and the probability of improvement over the strongest row."""
    h = headline(res)
    learned = list(h["vs_strongest"])
    agg = rliable_aggregates(res, h["strongest"], learned)
    if not agg:
        return ""
    lines = [
        f"## Aggregates over the families (rliable; score = {res.config.family_base}'s settled "
        "RMS / the agent's, higher is better)",
        "",
        "| agent | IQM [95 % CI] | P(improvement over the strongest classical) [95 % CI] |",
        "|---|---|---|",
    ]
    for name, v in agg["iqm"].items():
        lo, hi = v["ci95"]
        p = agg["probability_of_improvement"].get(name)
        ptxt = "-"
        if p is not None and p["value"] is not None:
            ptxt = f"{p['value']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}] over {p['over']}"
        lines.append(f"| {name} | {v['value']:.3f} [{lo:.3f}, {hi:.3f}] | {ptxt} |")
    return "\n".join(lines)


def _fmt(entry) -> str:
    from train.bench.headline import format_estimate

    if entry is None:
        return "n/a"
    return format_estimate(entry.get("mean"), *entry["ci95"])


def _entry(res: BenchResult, agent: str, scenario: str) -> dict | None:
    return next((r for r in res.results if r["agent"] == agent and r["scenario"] == scenario), None)


def keeps_guarantees(res: BenchResult, agent: str) -> bool:
    """Whether a classical agent's gains keep (24b)-(24d) and the sampled (24b) everywhere.

    Every headline scenario's episodes: no gain breaks a constraint
    (``robust.violation_fraction == 0``) and no episode diverged.
    """
    for sc in res.config.headline:
        e = _entry(res, agent, sc)
        if e is None:
            return False
        rob = e["robust"]
        if rob.get("wu_t") is None or rob.get("violation_fraction", 1.0) > 0.0:
            return False
        if e["metrics"]["diverged_fraction"] > 0.0:
            return False
    return True


def strongest_classical(res: BenchResult) -> str | None:
    """The classical agent with the lowest settled RMS on the last headline scenario among
    those that keep their guarantees (:func:`keeps_guarantees`); ``None`` if none does."""
    sc = res.config.headline[-1]
    best, best_rms = None, math.inf
    for name in dict.fromkeys(r["agent"] for r in res.results):
        e = _entry(res, name, sc)
        if e is None or name not in CLASSICAL_ROWS or not keeps_guarantees(res, name):
            continue
        rms = e["metrics"]["rms_e_settled"]["mean"]
        if rms is not None and rms < best_rms:
            best, best_rms = name, rms
    return best


def compare_agents(res: BenchResult, candidate: str, base: str) -> dict:
    """Paired comparison of ``candidate`` against ``base`` on each headline scenario.

    ``improvement_percent`` is the reduction of the settled RMS (positive: the candidate is
    better) with a bootstrap CI over the shared episodes (and the candidate's seeds).
    """
    compare = {}
    for sc in res.config.headline:
        cand = res.per_episode.get((candidate, sc))
        ref = res.per_episode.get((base, sc))
        if cand is None or ref is None:
            continue
        point, (lo, hi) = paired_improvement_ci(cand, ref[0], seed=0)
        ec, eb = _entry(res, candidate, sc), _entry(res, base, sc)
        ci_c, ci_b = ec["metrics"]["rms_e_settled"]["ci95"], eb["metrics"]["rms_e_settled"]["ci95"]
        separate = None
        if None not in ci_c and None not in ci_b:
            separate = bool(ci_c[1] < ci_b[0] or ci_b[1] < ci_c[0])
        compare[sc] = {
            "improvement_percent": point,
            "paired_ci95": [lo, hi],
            "cis_separate": separate,
            "paired_ci_excludes_zero": bool(lo > 0 or hi < 0),
        }
    return compare


def headline(res: BenchResult, *, verdict: bool = False) -> dict:
    """Rows of the headline table, the strongest classical row and the comparisons.

    ``strongest`` is :func:`strongest_classical`; every learned agent is compared with it
    (``vs_strongest``) and with ``two-dof`` (``residual_vs_two_dof``, kept for the shipped
    ``residual``). ``verdict``: also the values of the short headline table, one dict per
    agent (:func:`train.bench.headline.verdict_rows`).
    """
    names = [r["agent"] for r in res.results]
    agents = list(dict.fromkeys(names))
    rows = []
    for name in agents:
        row = {"agent": name, "certificate": res.certificates.get(name)}
        for sc in res.config.headline:
            row[sc] = _entry(res, name, sc)
        rows.append(row)
    strongest = strongest_classical(res)
    learned = [
        n for n in agents if n not in CLASSICAL_ROWS and _entry(res, n, res.config.headline[-1])
    ]
    vs_strongest = {}
    if strongest is not None:
        vs_strongest = {n: compare_agents(res, n, strongest) for n in learned}
    vs_base = {
        n: {"base": BASES[n], **compare_agents(res, n, BASES[n])}
        for n in learned
        if n in BASES and _entry(res, BASES[n], res.config.headline[-1])
    }
    out = {
        "rows": rows,
        "strongest": strongest,
        "vs_strongest": vs_strongest,
        "vs_base": vs_base,
        "residual_vs_two_dof": compare_agents(res, "residual", "two-dof"),
    }
    if verdict:
        from train.bench.headline import verdict_rows

        out["verdict"] = verdict_rows(res, out)
    return out


def headline_markdown(res: BenchResult) -> str:
    """The verdict at a glance: the short headline table (:mod:`train.bench.headline`)."""
    from train.bench.headline import verdict_markdown

    return verdict_markdown(res)


def certificate_markdown(res: BenchResult) -> str:
    """The certificate of every agent: margins of the loop with its policy beside the base's."""
    if not res.certificates:
        return ""
    lines = [
        "## Certificates: the loop each residual policy closes (`dob certify`)",
        "",
        "Linearized at θ = 0 without backlash, the policy at its median Jacobian along the "
        "case2 and test episodes (worst training seed of each figure): a local, linearized "
        "estimate, not a proof; the Lipschitz small-gain column is the proof, where it holds. "
        "Bars: disk margin ≥ 0.8× the base's, the K_N uncertainty set inside the stable range, "
        "no episode with a positive top Lyapunov exponent.",
        "",
        "| agent | status | disk margin: with policy / base | delay margin [samples]: with / "
        "base | stable K_N: with policy / base | episodes with λ > 0 | small gain | bars |",
        "|---|---|---|---|---|---|---|---|",
    ]

    for name, c in res.certificates.items():
        if c["status"] in ("not certifiable", "missing"):
            lines.append(f"| {name} | {c['status']}: {c['reason']} | | | | | | |")
            continue
        dm = "unstable" if c["disk_margin"] is None else f"{c['disk_margin']:.3f}"
        bdm = "-" if c["base_disk_margin"] is None else f"{c['base_disk_margin']:.3f}"
        ratio = c["disk_margin_ratio"]
        ratio = "" if ratio is None else f" ({format_against(ratio, DISK_MARGIN_RATIO_BAR)}×)"
        where = f"{c['status']} ({c['seeds']} seeds, {c['episodes']} episodes/distribution)"
        verdict = "✓" if c["meets_bars"] else "✗ " + "; ".join(c["failed"])
        lines.append(
            f"| {name} | {where} | {dm} / {bdm}{ratio} | {c['delay_margin_samples']} / "
            f"{c['base_delay_margin_samples']} | {format_range(c['stable_kn'], c['kn_set'])} / "
            f"{format_range(c['base_stable_kn'], c['kn_set'])} | "
            f"{c['positive_lyapunov_fraction']:.0%} of "
            f"{c['lyapunov_episodes']} | {'certified' if c['small_gain_certified'] else 'no'} | "
            f"{verdict} |"
        )
    return "\n".join(lines)


def write_outputs(res: BenchResult, out: str | Path) -> dict[str, Path]:
    """``results.json``, ``results.csv``, ``report.md``, ``report.html`` and the PNGs in ``out``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create {out}: {exc.strerror}") from exc
    paths = {}
    p = out / "results.json"
    write_text_atomic(p, json.dumps(res.results, indent=1, allow_nan=False) + "\n", field="--out")
    paths["json"] = p
    p = out / "results.csv"
    with atomic_path(p, field="--out") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["agent", "kind", "scenario", "sweep_key", "sweep_value", "episodes", "seeds", "settle",
             "rms_e", "rms_e_lo", "rms_e_hi", "rms_e_settled", "settled_lo", "settled_hi",
             "cvar10_settled", "max_abs_e", "rms_u", "diverged_fraction", "hf_power_fraction",
             "at_bound_fraction", "wu_t", "wp_s", "max_re_eig", "violation_fraction"]
        )  # fmt: skip
        for r in res.results:
            m, rob, sw = r["metrics"], r["robust"], r.get("sweep", {})
            w.writerow(
                [r["agent"], r["kind"], r["scenario"], sw.get("key", ""), sw.get("value", ""),
                 r["episodes"], len(r["training_seeds"]) or 1, r["settle"],
                 m["rms_e"]["mean"], *m["rms_e"]["ci95"], m["rms_e_settled"]["mean"],
                 *m["rms_e_settled"]["ci95"], m["cvar10_rms_e_settled"], m["max_abs_e"]["mean"],
                 m["rms_u"]["mean"], m["diverged_fraction"], m["hf_power_fraction"],
                 m["at_bound_fraction"], rob.get("wu_t"), rob.get("wp_s"), rob.get("max_re_eig"),
                 rob.get("violation_fraction", "")]
            )  # fmt: skip
    paths["csv"] = p
    from train.bench.figures import write_figures

    paths.update(write_figures(res, out))
    text = report_markdown(res, paths)
    p = out / "report.md"
    write_text_atomic(p, text, field="--out")
    paths["report"] = p
    from train.bench.html import report_html

    p = out / "report.html"
    write_text_atomic(p, report_html(text, paths, title="dob bench"), field="--out")
    paths["html"] = p
    return paths


def report_markdown(res: BenchResult, paths: dict[str, Path]) -> str:
    """The whole report: the verdict at a glance, then the full tables under headers."""
    from train.bench.headline import comparisons_markdown, scores_markdown

    cfg = res.config
    lines = [
        "# dob bench" + (" --quick" if res.quick else ""),
        "",
        f"{len(res.results)} evaluations in {res.seconds:.0f} s"
        + (f" ({res.resumed} of them read back from results.jsonl)" if res.resumed else "")
        + ". Every agent ran the same scenario "
        "draws and sensor-noise seeds (episode k of a scenario uses seed `seed + k`). Learned "
        "agents: the mean over their training seeds, with a two-level bootstrap CI (seeds, then "
        f"episodes). Total residual bounded by {cfg.residual_limit:g} N m for every agent.",
        "",
        "## Headline: who wins, by how much, is it safe",
        "",
        headline_markdown(res),
        "",
        "## Every agent on the headline scenarios: settled RMS tracking error [rad]",
        "",
        scores_markdown(res),
        "",
        "HF power: fraction of the residual action's power above 10 Hz (chattering), worst of "
        "the headline scenarios; HF RMS: the RMS of that part in N m (for agents on `two-dof` "
        "the action is the feedforward plus the correction, so the fraction is of a larger "
        "signal). At bound: fraction of samples whose total residual reached "
        "the bound. Robust metrics: Table 1's (24b)-(24d) of the agent's observer gain on the "
        "nominal loop (for gain agents the mean over episodes, and the fraction of episodes whose "
        "gain breaks one of them).",
        "",
        "## Paired comparisons (Δ: change of the settled RMS, negative: lower error)",
        "",
        comparisons_markdown(res) or "No learned agent to compare.",
        "",
        family_markdown(res),
        "",
        aggregates_markdown(res),
        "",
        certificate_markdown(res),
        "",
        "## Settled windows",
        "",
        "| scenario | settle [s] | measured transient, dob [s] | measured transient, two-dof [s] |",
        "|---|---|---|---|",
    ]
    for sc in cfg.scenarios:
        st = res.settling.get(sc.name, {})
        d, t = st.get("dob", math.nan), st.get("two-dof", math.nan)
        flag = (
            " (window starts before the measured transient ends)" if sc.settle < max(d, t) else ""
        )
        lines.append(f"| {sc.name} | {sc.settle:g}{flag} | {d:.2f} | {t:.2f} |")
    lines += [
        "",
        "Measured transient: the median over the episodes of the time after which the 0.5 s "
        "windowed RMS error stays below 1.5 times its median over the second half of the "
        "episode (`train.evaluation.stats.settling_time`).",
        "",
        "## All scenarios",
        "",
        "| agent | scenario | settled RMS e [95 % CI] | RMS e (whole) | CVaR10 | diverged | HF power |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res.results:
        if "sweep" in r or "family" in r:
            continue
        m = r["metrics"]
        cv = "-" if m["cvar10_rms_e_settled"] is None else f"{m['cvar10_rms_e_settled']:.4f}"
        lines.append(
            f"| {r['agent']} | {r['scenario']} | {_fmt(m['rms_e_settled'])} | {_fmt(m['rms_e'])} | "
            f"{cv} | {m['diverged_fraction']:.0%} | {m['hf_power_fraction']:.2%} |"
        )
    if res.skipped:
        lines += ["", "## Skipped agents", ""]
        lines += [f"- `{k}`: {v}" for k, v in res.skipped.items()]
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" + "\n" for k, p in paths.items() if p.suffix == ".png"]
    return "\n".join(lines) + "\n"
