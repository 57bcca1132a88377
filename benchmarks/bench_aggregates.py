"""The report's family aggregates: :mod:`train.bench.aggregates` against rliable on the same draws.

Usage: ``python -m benchmarks.bench_aggregates [--reps N]`` (also run by ``make bench``;
``N`` defaults to the report's 2000, where rliable's path takes about a minute).

A synthetic result set of the quick bench's shape: 15 agents (10 classical rows of one run,
5 learned agents of 5 training seeds) on 7 families of 10 episodes, scored against a
family base. Times, in one run and from generators in the same state, the IQM of every
agent and the probability of improvement of each learned one over the strongest classical
row (:func:`train.bench.aggregates.interval_aggregates` against rliable's
``get_interval_estimates``), and the performance profiles at 61 thresholds
(:func:`train.bench.aggregates.performance_profiles` against ``create_performance_profile``);
prints each wall time, the ratio, and the largest difference between the two paths'
numbers. Then the whole share of the report: :func:`train.bench.aggregates.rliable_aggregates`
and :func:`train.bench.aggregates.write_profile_figure` (the PNG) on the result set. The shape
of the score matrices, hence the time, does not depend on the episodes (a score is a run's
mean over them): the full suite's report costs the same.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from train.bench.aggregates import (
    REPS,
    TAUS,
    aggregate_streams,
    interval_aggregates,
    performance_profiles,
    rliable_aggregates,
    score_matrices,
    write_profile_figure,
)

__all__ = ["main", "synthetic_result"]

CLASSICAL = ["dob:none", "dob:l0", "dob:paper", "dob:nlp", "dob", "two-dof", "two-dof:im"]
CLASSICAL += ["two-dof:im+lat", "cmaes", "cmaes:constrained"]
LEARNED = ["gain", "residual", "residual_im", "residual_im_log", "residual_lstm"]
FAMILIES = ["sine", "steps", "multisine", "chirp", "noise", "drift", "ood"]


def synthetic_result(episodes: int = 10, seeds: int = 5, seed: int = 0) -> SimpleNamespace:
    """A result set with what :func:`train.bench.aggregates.score_matrices` reads (the quick
    bench's shape): per-episode settled RMS ``(runs, episodes)`` of every agent per family."""
    rng = np.random.default_rng(seed)
    per_episode = {}
    for k, agent in enumerate(CLASSICAL + LEARNED):
        runs = seeds if agent in LEARNED else 1
        level = 0.8 + 0.05 * k
        for fam in FAMILIES:
            per_episode[(agent, fam)] = level * rng.lognormal(0.0, 0.3, (runs, episodes))
    config = SimpleNamespace(
        family_base="two-dof", families=[SimpleNamespace(name=f) for f in FAMILIES], seed=0
    )
    results = [{"agent": a} for a in CLASSICAL + LEARNED]
    return SimpleNamespace(config=config, results=results, per_episode=per_episode)


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _largest_difference(fast: dict, ref: dict) -> float:
    worst = 0.0
    for kind in ("iqm", "probability_of_improvement"):
        for name, v in fast[kind].items():
            a = np.array([v["value"], *v["ci95"]])
            b = np.array([ref[kind][name]["value"], *ref[kind][name]["ci95"]])
            worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


def main(argv: list[str] | None = None) -> None:
    """Print the wall times of both paths, their ratio and how far their numbers differ."""
    from train.bench.aggregates_reference import (
        reference_interval_aggregates,
        reference_performance_profiles,
    )

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=REPS, help="bootstrap replications")
    args = parser.parse_args(argv)
    res = synthetic_result()
    scores, _ = score_matrices(res)
    strongest = "dob"
    shapes = sorted({s.shape for s in scores.values()})
    print(
        f"{len(scores)} agents (score matrices {shapes}) on {len(FAMILIES)} families, "
        f"{args.reps} replicates, {len(LEARNED)} probabilities of improvement over {strongest}"
    )
    print(f"{'what':<34} {'rliable [s]':>12} {'fast [s]':>10} {'ratio':>8} {'max |diff|':>11}")
    fast, t_fast = _timed(
        lambda: interval_aggregates(scores, strongest, LEARNED, aggregate_streams(0)[0], args.reps)
    )
    ref, t_ref = _timed(
        lambda: reference_interval_aggregates(
            scores, strongest, LEARNED, aggregate_streams(0)[0], args.reps
        )
    )
    diff = _largest_difference(fast, ref)
    print(
        f"{'IQM + improvement':<34} {t_ref:12.2f} {t_fast:10.3f} {t_ref / t_fast:8.0f} {diff:11.1e}"
    )
    (prof, ci), t_fast_p = _timed(
        lambda: performance_profiles(scores, TAUS, aggregate_streams(0)[1], args.reps)
    )
    (rprof, rci), t_ref_p = _timed(
        lambda: reference_performance_profiles(scores, TAUS, aggregate_streams(0)[1], args.reps)
    )
    diff_p = max(
        float(np.max(np.abs(np.vstack([prof[n], ci[n]]) - np.vstack([rprof[n], rci[n]]))))
        for n in scores
    )
    print(
        f"{'performance profiles':<34} {t_ref_p:12.2f} {t_fast_p:10.3f} "
        f"{t_ref_p / t_fast_p:8.0f} {diff_p:11.1e}"
    )
    total_ref, total_fast = t_ref + t_ref_p, t_fast + t_fast_p
    print(
        f"{'all aggregates':<34} {total_ref:12.2f} {total_fast:10.3f} "
        f"{total_ref / total_fast:8.0f} {max(diff, diff_p):11.1e}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        _, t_report = _timed(
            lambda: (
                rliable_aggregates(res, strongest, LEARNED),
                write_profile_figure(res, Path(tmp) / "performance_profiles.png"),
            )
        )
    print(f"the report's share (aggregates, scores and the profile PNG): {t_report:.2f} s")


if __name__ == "__main__":
    main()
