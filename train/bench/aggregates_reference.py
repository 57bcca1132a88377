"""The aggregates of :mod:`train.bench.aggregates` computed by ``rliable`` itself (the reference).

``rliable`` 1.2.0 (the ``stats`` extra) draws its stratified resamples from NumPy's global
generator, whatever ``random_state`` it is handed; so these functions put a copy of the
state of the given generator into the global one, call rliable, then put both back: the
global generator as it was, ``rs`` advanced by what rliable drew. Given generators in the
same state, they and :mod:`train.bench.aggregates` draw the same resamples. Slow (a Python call per
replicate); for tests and ``benchmarks/bench_aggregates.py``.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np

__all__ = ["reference_interval_aggregates", "reference_performance_profiles"]


@contextlib.contextmanager
def _global_stream(rs: np.random.RandomState):
    """numpy's global generator in ``rs``'s state for the block; ``rs`` then where it ended."""
    saved = np.random.get_state()  # noqa: NPY002
    np.random.set_state(rs.get_state())  # noqa: NPY002
    try:
        with warnings.catch_warnings():
            # rliable hands arch a RandomState, which arch >= 7 deprecates on every call
            warnings.filterwarnings(
                "ignore", message="random_state is deprecated", category=FutureWarning
            )
            yield
        rs.set_state(np.random.get_state())  # noqa: NPY002
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def reference_interval_aggregates(
    scores: dict[str, np.ndarray],
    strongest: str | None,
    learned: list[str],
    rs: np.random.RandomState,
    reps: int,
) -> dict:
    """:func:`train.bench.aggregates.interval_aggregates` by rliable's ``get_interval_estimates``."""
    from rliable import library as rly
    from rliable import metrics

    out: dict = {"iqm": {}, "probability_of_improvement": {}}
    with _global_stream(rs):
        point, ci = rly.get_interval_estimates(
            scores, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=reps
        )
        for name in scores:
            out["iqm"][name] = {"value": float(point[name][0]), "ci95": list(ci[name][:, 0])}
        if strongest is None or strongest not in scores:
            return out
        for name in learned:
            if name not in scores:
                continue
            key = f"{name},{strongest}"
            p, c = rly.get_interval_estimates(
                {key: (scores[name], scores[strongest])},
                metrics.probability_of_improvement,
                reps=reps,
            )
            out["probability_of_improvement"][name] = {
                "over": strongest,
                "value": float(np.ravel(p[key])[0]),
                "ci95": [float(v) for v in np.ravel(c[key])],
            }
    return out


def reference_performance_profiles(
    scores: dict[str, np.ndarray], taus: np.ndarray, rs: np.random.RandomState, reps: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """:func:`train.bench.aggregates.performance_profiles` by rliable's ``create_performance_profile``."""
    from rliable import library as rly

    with _global_stream(rs):
        return rly.create_performance_profile(scores, taus, reps=reps)
