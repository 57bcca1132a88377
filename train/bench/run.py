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
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.registry import GAIN_AGENTS, LEARNED, load_agent_seeds
from dob_env.errors import DobEnvError
from dob_env.sim.randomization import load_scenario_or_distribution
from train.bench import row as bench_row
from train.bench.certificates import agent_certificate
from train.bench.config import BenchConfig, check_suite_sources
from train.bench.config import suite_runs as _runs
from train.bench.journal import BenchJournal
from train.bench.pool import EvalTask, auto_jobs, run_tasks
from train.bench.summary import BenchResult
from train.evaluation.workers import worker_pool

__all__ = ["run_bench"]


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
        process; ``None``: :func:`~train.evaluation.workers.auto_jobs` of the episodes to run,
        summed over the training seeds). The results are the same for every ``jobs``,
        and so is their order in ``results`` and in ``results.jsonl``.
    """
    t0 = time.perf_counter()
    # every entry's scenario and settle window, before any work
    loaded = check_suite_sources(cfg) if sources is None else sources
    early = _early_workers(cfg, quick, jobs, journal)
    with contextlib.ExitStack() as stack:
        # the workers start (and load the suite's agents) while this process loads its own
        pool = (
            stack.enter_context(worker_pool(early, trust=trust, preload=cfg.agents))
            if early > 1
            else None
        )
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
            spec: _certificate(spec, seeds, certify, certificates_out)
            for spec, seeds in agents.items()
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
                    src = loaded.get(scenario) or load_scenario_or_distribution(scenario)
                    cost = run.episodes * len(agents[name]) * _longest(src)
                    tasks.append(EvalTask(len(order), name, label, scenario, run, value, cost))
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
                    src
                    if task.value is None
                    else bench_row.fixed_source(src, task.run.key, task.value)
                )
            return bench_row.evaluate_row(
                task.name, agents[task.name], task.label, task.scenario, sources[key], task.run,
                task.value, env_overrides, family_names,
            )  # fmt: skip

        if jobs is None:  # the machine's cores where workers pay for their start-up
            jobs = auto_jobs(sum(t.run.episodes * len(agents[t.name]) for t in tasks))
        finished = run_tasks(
            tasks, jobs=jobs, env_overrides=env_overrides, families=family_names, trust=trust,
            local=local, pool=pool,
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
        classical=frozenset(spec for spec, seeds in agents.items() if seeds[0].classical),
    )


def _early_workers(cfg: BenchConfig, quick: bool, jobs: int | None, journal) -> int:
    """Workers to start before the agents load: ``jobs`` (or, for ``None``, the machine's
    cores when even one training seed per agent makes enough episodes); 0 when it is
    decided after they load, or one process runs everything."""
    todo = [
        run.episodes
        for label, _, run, _ in _runs(cfg, quick)
        for name in cfg.agents
        if journal is None or (name, label) not in journal.done
    ]
    if len(todo) < 2:
        return 0
    if jobs is None:
        return auto_jobs(sum(todo))
    return min(jobs, len(todo))


def _longest(source) -> float:
    """The longest episode [s] of a scenario or distribution (each draw has its own)."""
    return float(source.durations[1] if hasattr(source, "durations") else source.duration)


def _certificate(spec: str, seeds: list, compute: bool, out: str | Path | None) -> dict:
    """The certificate cells of one agent of the bench (stored, computed or missing)."""
    folder = None
    if out is not None:
        folder = Path(out) / "".join(c if c.isalnum() or c in "-_@" else "_" for c in spec)
    return agent_certificate(spec, seeds, compute=compute, out=folder, also=folder)
