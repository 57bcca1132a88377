"""Aggregates across the benchmark's tasks with ``rliable`` (Agarwal et al., NeurIPS 2021).

A *task* is a held-out signal family of the suite (``families`` of the benchmark config);
a *run* is a training seed (one run for a classical agent). The score of a run on a task is
``base_rms / agent_rms``: the family base's settled RMS over the agent's (both over the same
episodes), so 1 is the base, above 1 better. From the matrix ``(runs, tasks)`` of each agent
``rliable`` gives the interquartile mean (IQM) with a stratified bootstrap CI, the
probability of improvement of each learned agent over the strongest classical row with its
CI, and performance profiles (the fraction of run-task scores above a threshold).
"""

from __future__ import annotations

import contextlib
import math
import warnings
from pathlib import Path

import numpy as np

from train.figures import save_figure

__all__ = ["REPS", "rliable_aggregates", "score_matrices", "write_profile_figure"]

#: Bootstrap replications of the rliable intervals.
REPS = 2000


def score_matrices(res, base: str | None = None) -> tuple[dict[str, np.ndarray], list[str]]:
    """``{agent: (runs, tasks)}`` scores (see the module docstring) and the task names."""
    cfg = res.config
    base = cfg.family_base if base is None else base
    tasks = [f.name for f in cfg.families]
    out: dict[str, np.ndarray] = {}
    agents = dict.fromkeys(r["agent"] for r in res.results)
    for name in agents:
        cols = []
        for t in tasks:
            a = res.per_episode.get((name, t))
            b = res.per_episode.get((base, t))
            if a is None or b is None:
                cols = None
                break
            ok = np.isfinite(b[0]) & np.all(np.isfinite(a), axis=0)
            if ok.sum() == 0:
                cols = None
                break
            ref = float(np.mean(b[0][ok]))
            cols.append(ref / np.mean(a[:, ok], axis=1))  # one score per run
        if cols:
            out[name] = np.stack(cols, axis=1)
    return out, tasks


def rliable_aggregates(res, strongest: str | None, learned: list[str]) -> dict:
    """IQM per agent and, for each learned agent, its probability of improvement over ``strongest``.

    Returns ``{"tasks", "iqm": {agent: {"value", "ci95"}}, "probability_of_improvement":
    {agent: {"value", "ci95"}}}`` (``{}`` when the suite has no families or ``rliable`` is
    missing: it is the ``stats`` extra).
    """
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError:  # pragma: no cover - optional extra
        return {}
    scores, tasks = score_matrices(res)
    if not scores or not tasks:
        return {}
    rs = np.random.RandomState(0)
    with _quiet_arch():
        return _aggregates(rly, metrics, scores, tasks, rs, strongest, learned)


@contextlib.contextmanager
def _quiet_arch():
    """rliable hands ``arch`` a ``RandomState`` (its seeded stream), which ``arch`` >= 7 warns
    about on every call: the stream is what makes the intervals reproducible, so say it once
    here instead."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message="random_state is deprecated", category=FutureWarning
        )
        yield


def _aggregates(rly, metrics, scores, tasks, rs, strongest, learned) -> dict:
    point, ci = rly.get_interval_estimates(
        scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=REPS, random_state=rs
    )
    out: dict = {"tasks": tasks, "iqm": {}, "probability_of_improvement": {}}
    for name in scores:
        out["iqm"][name] = {
            "value": _num(point[name][0]),
            "ci95": [_num(v) for v in ci[name][:, 0]],
        }
    if strongest is not None and strongest in scores:
        for name in learned:
            if name not in scores:
                continue
            pair = {f"{name},{strongest}": (scores[name], scores[strongest])}
            p, c = rly.get_interval_estimates(
                pair, metrics.probability_of_improvement, reps=REPS, random_state=rs
            )
            key = f"{name},{strongest}"
            out["probability_of_improvement"][name] = {
                "over": strongest,
                "value": _num(float(np.ravel(p[key])[0])),
                "ci95": [_num(float(v)) for v in np.ravel(c[key])],
            }
    return out


def write_profile_figure(res, path: Path) -> Path | None:
    """Performance profiles (rliable) of every agent over the family scores, as a PNG."""
    try:
        from rliable import library as rly
    except ImportError:  # pragma: no cover - optional extra
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores, tasks = score_matrices(res)
    if not scores:
        return None
    taus = np.linspace(0.0, 3.0, 61)
    with _quiet_arch():
        prof, cis = rly.create_performance_profile(scores, taus, reps=REPS)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in scores:
        (line,) = ax.plot(taus, prof[name], label=name)
        ax.fill_between(taus, cis[name][0], cis[name][1], color=line.get_color(), alpha=0.15)
    ax.axvline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel(f"score τ = settled RMS of {res.config.family_base} / the agent's")
    ax.set_ylabel("fraction of (run, family) with score > τ")
    ax.set_title(f"performance profiles over {len(tasks)} families (rliable, 95 % CI)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110, field="--out")


def _num(x):
    x = float(x)
    return x if math.isfinite(x) else None
