"""Aggregates across the benchmark's tasks, as ``rliable`` defines them (Agarwal et al., 2021).

A *task* is a held-out signal family of the suite (``families`` of the benchmark config);
a *run* is a training seed (one run for a classical agent). The score of a run on a task is
``base_rms / agent_rms``: the family base's settled RMS over the agent's (both over the same
episodes), so 1 is the base, above 1 better. From the matrix ``(runs, tasks)`` of each agent:
the interquartile mean (IQM) with a stratified bootstrap CI, the probability of improvement
of each learned agent over the strongest classical row with its CI, and performance profiles
(the fraction of run-task scores above a threshold) with theirs.

Why not ``rliable`` itself: its bootstrap evaluates the statistic once per replicate in
Python (``scipy.stats.mannwhitneyu`` per task and replicate for the probability of
improvement), 164 s of the 178 s the quick bench's report took; and its stratified draws come
from NumPy's global generator whatever ``random_state`` it is given (``np.random.choice`` in
``StratifiedBootstrap.update_indices``), so its intervals are not reproducible. Here every
replicate is drawn as rliable draws it (the same calls, in the same order, on a
``RandomState`` of the bench's seed) and all replicates are evaluated at once with array
operations: the IQM is scipy's ``trim_mean`` per row, the probability of improvement the
Mann-Whitney U statistic counted over every pair (ties 1/2), a profile a count above each
threshold. :mod:`train.bench.aggregates_reference` runs rliable's own functions on the same draws;
``tests/test_aggregates.py`` checks that both give the same numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dob_env.plain import finite_or_none
from train.io.figures import save_figure

__all__ = [
    "CONFIDENCE",
    "REPS",
    "TAUS",
    "aggregate_streams",
    "bootstrap_draws",
    "interval_aggregates",
    "iqm",
    "percentile_ci",
    "performance_profiles",
    "probability_of_improvement",
    "profile",
    "rliable_aggregates",
    "score_matrices",
    "write_profile_figure",
]

#: Bootstrap replications of the intervals.
REPS = 2000
#: Coverage of the intervals.
CONFIDENCE = 0.95
#: The thresholds of the performance profiles.
TAUS = np.linspace(0.0, 3.0, 61)
#: Pairs compared at once by :func:`probability_of_improvement` (bounds its memory).
_CHUNK = 1 << 22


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


def aggregate_streams(seed: int) -> tuple[np.random.RandomState, np.random.RandomState]:
    """The generators of the intervals (IQM, then improvement) and of the profiles.

    Two independent MT19937 streams of ``SeedSequence(seed)``'s children, as
    ``RandomState`` (rliable draws with ``RandomState.choice``; these draw the same way).
    """
    kids = np.random.SeedSequence(int(seed)).spawn(2)
    return tuple(np.random.RandomState(np.random.MT19937(k)) for k in kids)


def bootstrap_draws(
    rs: np.random.RandomState, shapes: list[tuple[int, int]], reps: int = REPS
) -> list[np.ndarray]:
    """rliable's stratified resamples of arrays of ``shapes`` ``(runs, tasks)``, drawn at once.

    Replicate ``r`` draws, for each array in turn, ``rs.choice(runs, (runs, tasks))``: a run
    for every cell, each task resampled on its own (rliable's ``StratifiedBootstrap``, and
    ``StratifiedIndependentBootstrap`` for several arrays). Returns one ``(reps, runs,
    tasks)`` array of run indices per shape, the same numbers those classes draw in
    ``reps`` iterations from a generator in the same state.
    """
    # choice(n, shape) is randint(0, n, shape); a one-run array draws nothing, and randint's
    # draws of one call of size (reps, ...) are those of reps calls: so unless two arrays
    # both draw, each is one call
    drawing = [i for i, (n, _) in enumerate(shapes) if n > 1]
    out = [np.zeros((reps, n, t), np.int64) for n, t in shapes]
    if len(drawing) == 1:
        n, t = shapes[drawing[0]]
        out[drawing[0]][:] = rs.randint(0, n, size=(reps, n, t))
    elif drawing:
        for r in range(reps):
            for i in drawing:
                out[i][r] = rs.randint(0, shapes[i][0], size=shapes[i])
    return out


def _resample(scores: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``scores[idx[r, i, t], t]`` for every replicate: ``(reps, runs, tasks)``."""
    return scores[idx, np.arange(scores.shape[1])]


def iqm(scores: np.ndarray) -> np.ndarray:
    """The interquartile mean of the last two axes (``(..., runs, tasks)``), as scipy's
    ``trim_mean(x, 0.25, axis=None)`` computes it for each leading index."""
    flat = scores.reshape(*scores.shape[:-2], -1)
    n = flat.shape[-1]
    lo = int(0.25 * n)
    hi = n - lo
    part = np.partition(flat, (lo, hi - 1), axis=-1)
    return np.mean(part[..., lo:hi], axis=-1)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) averaged over tasks, for ``x`` ``(..., runs_x, tasks)`` and ``y``
    ``(..., runs_y, tasks)``.

    Per task the Mann-Whitney U statistic of ``x`` over ``y`` (pairs with ``x > y`` plus
    half of the ties) over ``runs_x * runs_y`` (rliable's ``probability_of_improvement``;
    its 0.5 for identical columns is what U gives them). Exact: U counts halves.
    """
    lead = np.broadcast_shapes(x.shape[:-2], y.shape[:-2])
    x = np.broadcast_to(x, (*lead, *x.shape[-2:])).reshape(-1, *x.shape[-2:])
    y = np.broadcast_to(y, (*lead, *y.shape[-2:])).reshape(-1, *y.shape[-2:])
    nx, ny, nt = x.shape[1], y.shape[1], x.shape[2]
    u = np.empty((x.shape[0], nt))
    step = max(1, _CHUNK // max(1, nx * ny * nt))
    for s in range(0, x.shape[0], step):
        a, b = x[s : s + step, :, None, :], y[s : s + step, None, :, :]
        u[s : s + step] = np.sum(a > b, axis=(1, 2)) + 0.5 * np.sum(a == b, axis=(1, 2))
    return np.mean(u / (nx * ny), axis=-1).reshape(lead)


def profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The fraction of run-task scores above each of ``taus``: ``(..., len(taus))``."""
    flat = scores.reshape(*scores.shape[:-2], -1)
    count = np.sum(flat[..., :, None] > np.asarray(taus), axis=-2)
    return count / flat.shape[-1]


def percentile_ci(values: np.ndarray, size: float = CONFIDENCE) -> np.ndarray:
    """``(2, ...)``: the percentile interval of the replicates ``values`` (axis 0), as
    ``arch``'s ``conf_int(method="percentile")`` computes it for rliable."""
    alpha = (1.0 - size) / 2
    return np.percentile(values, [100 * alpha, 100 * (1.0 - alpha)], axis=0)


def interval_aggregates(
    scores: dict[str, np.ndarray],
    strongest: str | None,
    learned: list[str],
    rs: np.random.RandomState,
    reps: int = REPS,
) -> dict:
    """The IQM of every agent and the improvement of each learned one over ``strongest``.

    Draws from ``rs`` what rliable's ``get_interval_estimates`` draws: the IQM of every
    agent in turn, then each probability of improvement. Returns ``{"iqm": {agent:
    {"value", "ci95"}}, "probability_of_improvement": {agent: {"over", "value", "ci95"}}}``.
    """
    out: dict = {"iqm": {}, "probability_of_improvement": {}}
    for name, s in scores.items():
        (idx,) = bootstrap_draws(rs, [s.shape], reps)
        ci = percentile_ci(iqm(_resample(s, idx)))
        out["iqm"][name] = {
            "value": finite_or_none(iqm(s)),
            "ci95": [finite_or_none(v) for v in ci],
        }
    if strongest is None or strongest not in scores:
        return out
    y = scores[strongest]
    for name in learned:
        if name not in scores:
            continue
        x = scores[name]
        ix, iy = bootstrap_draws(rs, [x.shape, y.shape], reps)
        ci = percentile_ci(probability_of_improvement(_resample(x, ix), _resample(y, iy)))
        out["probability_of_improvement"][name] = {
            "over": strongest,
            "value": finite_or_none(probability_of_improvement(x, y)),
            "ci95": [finite_or_none(v) for v in ci],
        }
    return out


def performance_profiles(
    scores: dict[str, np.ndarray],
    taus: np.ndarray,
    rs: np.random.RandomState,
    reps: int = REPS,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Score distributions at ``taus`` and their ``(2, len(taus))`` intervals, per agent.

    rliable's ``create_performance_profile`` (score distributions, percentile intervals),
    drawing from ``rs``.
    """
    prof, cis = {}, {}
    for name, s in scores.items():
        (idx,) = bootstrap_draws(rs, [s.shape], reps)
        prof[name] = profile(s, taus)
        cis[name] = percentile_ci(profile(_resample(s, idx), taus))
    return prof, cis


def rliable_aggregates(
    res, strongest: str | None, learned: list[str], seed: int | None = None
) -> dict:
    """IQM per agent and, for each learned agent, its probability of improvement over ``strongest``.

    Returns ``{"tasks", "iqm": {agent: {"value", "ci95"}}, "probability_of_improvement":
    {agent: {"over", "value", "ci95"}}}`` (``{}`` when the suite has no families). The
    bootstrap draws from the first of :func:`aggregate_streams` of ``seed`` (the suite's
    ``seed`` unless given): the same seed gives the same intervals.
    """
    scores, tasks = score_matrices(res)
    if not scores or not tasks:
        return {}
    seed = res.config.seed if seed is None else seed
    rs, _ = aggregate_streams(seed)
    return {"tasks": tasks, **interval_aggregates(scores, strongest, learned, rs)}


def write_profile_figure(res, path: Path, seed: int | None = None) -> Path | None:
    """Performance profiles of every agent over the family scores, as a PNG.

    The intervals draw from the second of :func:`aggregate_streams` of ``seed`` (the
    suite's ``seed`` unless given).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scores, tasks = score_matrices(res)
    if not scores:
        return None
    seed = res.config.seed if seed is None else seed
    _, rs = aggregate_streams(seed)
    prof, cis = performance_profiles(scores, TAUS, rs)
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in scores:
        (line,) = ax.plot(TAUS, prof[name], label=name)
        ax.fill_between(TAUS, cis[name][0], cis[name][1], color=line.get_color(), alpha=0.15)
    ax.axvline(1.0, color="k", lw=0.6, ls=":")
    ax.set_xlabel(f"score τ = settled RMS of {res.config.family_base} / the agent's")
    ax.set_ylabel("fraction of (run, family) with score > τ")
    ax.set_title(f"performance profiles over {len(tasks)} families (rliable's, 95 % CI)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110, field="out")
