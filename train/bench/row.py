"""One evaluation of ``dob bench``: one agent on one scenario or sweep point of the suite.

:func:`evaluate_row` runs it (in this process or in a worker, :mod:`train.bench.pool`) with
the one evaluator (:func:`train.evaluation.evaluate.run_seeds`) and returns what the
report needs of it; :func:`fixed_source` holds a sweep's key at one value.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dob_env.sim.randomization import ScenarioDistribution
from train.evaluation.evaluate import episode_metrics, robust_metrics, run_seeds, summarize
from train.evaluation.stats import settling_time

__all__ = ["TRACE_AGENTS", "evaluate_row", "fixed_source"]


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


# --------------------------------------------------------------------------- outputs
#: Agents whose first episode of every family is drawn in its PNG.
TRACE_AGENTS = ("dob", "two-dof", "two-dof:im", "residual")


def evaluate_row(name, seeds, label, scenario, source, run, value, env_overrides, families):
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
