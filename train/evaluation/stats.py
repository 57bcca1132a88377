"""Statistics of the benchmark: bootstrap CIs, CVaR, high-frequency power, settling time.

Written here because none of SciPy's routines does exactly this: ``scipy.stats.bootstrap``
gives the percentile interval of one sample but not the two-level (training seed, then
episode) resampling that learned agents need, nor a paired difference over shared
episodes; the spectral fraction uses :func:`scipy.signal.periodogram`.

Every bootstrap draws its resamples with :func:`resample_indices` (the episodes of one
resample, then its training seeds) and evaluates all of them at once with array
operations.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import signal

from dob_env.errors import is_integer

__all__ = [
    "HF_CUTOFF_HZ",
    "bootstrap_mean_ci",
    "cvar",
    "hf_power_fraction",
    "paired_improvement_ci",
    "resample_indices",
    "settling_time",
]

#: Actions with power above this frequency count as chattering [Hz].
HF_CUTOFF_HZ = 10.0
#: Bootstrap resamples.
N_BOOT = 2000


def resample_indices(seed, n: int, n_seeds: int, n_boot: int) -> tuple[np.ndarray, np.ndarray]:
    """The episodes and training seeds of ``n_boot`` resamples drawn with ``seed``.

    Resample ``b`` draws ``n`` episodes with replacement, then (when ``n_seeds > 1``)
    ``n_seeds`` training seeds with replacement, in this order from
    ``numpy.random.default_rng(seed)``; the episodes are shared by every seed of the
    resample (all seeds were evaluated on the same draws). For an integer seed the result
    is cached (read-only arrays): the CIs of one evaluation's metrics reuse the same
    resamples.

    Returns
    -------
    (ndarray, ndarray)
        ``episodes`` of shape ``(n_boot, n)`` and ``seeds`` of shape ``(n_boot, n_seeds)``
        (all zeros for one seed).
    """
    if is_integer(seed):
        return _cached_indices(int(seed), int(n), int(n_seeds), int(n_boot))
    return _draw_indices(seed, n, n_seeds, n_boot)


def _draw_indices(seed, n: int, n_seeds: int, n_boot: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    if n_seeds == 1:  # one call draws the same numbers as n_boot calls of size n
        episodes, seeds = rng.integers(n, size=(n_boot, n)), np.zeros((n_boot, 1), np.intp)
    else:
        episodes = np.empty((n_boot, n), np.int64)
        seeds = np.empty((n_boot, n_seeds), np.int64)
        for b in range(n_boot):  # interleaved draws: the order the resamples always had
            episodes[b] = rng.integers(n, size=n)
            seeds[b] = rng.integers(n_seeds, size=n_seeds)
    episodes.setflags(write=False)
    seeds.setflags(write=False)
    return episodes, seeds


_cached_indices = functools.lru_cache(maxsize=16)(_draw_indices)


def _interval(stats: np.ndarray, level: float) -> tuple[float, float]:
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def bootstrap_mean_ci(
    values, *, level: float = 0.95, seed: int = 0, n_boot: int = N_BOOT
) -> tuple[float, tuple[float, float]]:
    """Mean and percentile-bootstrap CI of the mean.

    Parameters
    ----------
    values : array_like, shape (n,) or (n_seeds, n)
        One value per episode, or one row per training seed, every row over the same
        episodes (column ``k`` is episode ``k`` for every seed). With rows, each resample
        draws episodes with replacement and training seeds with replacement
        (:func:`resample_indices`), and every drawn seed is scored on the same drawn
        episodes: the two-level bootstrap of a learned agent, whose training seed and
        scenario draw both vary, and whose seeds share their draws. NaN entries are left
        out (a seed's mean is over its finite values among the drawn episodes).
    level : float
        Coverage (0.95).
    seed : int
        Seed of the resampling.

    Returns
    -------
    (float, (float, float))
        Mean (over seeds of each seed's mean) and interval; ``nan`` when no finite value
        exists.

    Notes
    -----
    Resampling episodes independently within each seed would treat the seeds' shared
    draws as independent ones and understate the episode-to-episode spread by about
    :math:`\\sqrt{n_{seeds}}` when the draws, not the seeds, dominate the variance.
    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    finite = np.isfinite(arr)
    arr, finite = arr[finite.any(axis=1)], finite[finite.any(axis=1)]
    if arr.size == 0:
        return math.nan, (math.nan, math.nan)
    if arr.shape[0] == 1:
        row = arr[0][finite[0]]
        episodes, _ = resample_indices(seed, row.size, 1, n_boot)
        return float(row.mean()), _interval(row[episodes].mean(axis=1), level)
    keep = finite.any(axis=0)  # episodes with a finite value for some seed
    arr, finite = arr[:, keep], finite[:, keep]
    mean = float(np.mean([r[f].mean() for r, f in zip(arr, finite, strict=True)]))
    n_seeds, n = arr.shape
    episodes, seeds = resample_indices(seed, n, n_seeds, n_boot)
    # how often each resample drew each episode, then every seed's mean over its draws
    counts = np.zeros((n_boot, n))
    np.add.at(counts, (np.arange(n_boot)[:, None], episodes), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        seed_means = (counts @ np.where(finite, arr, 0.0).T) / (counts @ finite.T)
    drawn = np.take_along_axis(seed_means, seeds, axis=1)
    ok = np.isfinite(drawn)
    stats = np.where(ok, drawn, 0.0).sum(axis=1) / np.maximum(ok.sum(axis=1), 1)
    stats = stats[ok.any(axis=1)]
    return mean, _interval(stats, level)


def paired_improvement_ci(
    candidate, baseline, *, level: float = 0.95, seed: int = 0, n_boot: int = N_BOOT
) -> tuple[float, tuple[float, float]]:
    """Relative improvement :math:`1 - \\bar c/\\bar b` [%] with a paired bootstrap CI.

    ``candidate`` (shape ``(n,)`` or ``(n_seeds, n)``) and ``baseline`` (shape ``(n,)``)
    hold the same episodes in the same order, so each resample draws the same episodes
    for both (and seeds for the candidate, :func:`resample_indices`). Positive: the
    candidate's mean is lower.
    """
    c = np.asarray(candidate, dtype=float)
    if c.ndim == 1:
        c = c[None, :]
    b = np.asarray(baseline, dtype=float).ravel()
    ok = np.isfinite(b) & np.all(np.isfinite(c), axis=0)
    c, b = c[:, ok], b[ok]
    if b.size == 0 or b.mean() == 0.0:
        return math.nan, (math.nan, math.nan)
    point = 100.0 * (1.0 - c.mean() / b.mean())
    n_seeds, n = c.shape
    episodes, seeds = resample_indices(seed, n, n_seeds, n_boot)
    # each resample's (seed, episode) values in the memory order of c[seeds][:, episodes]
    # (episode-major), so that its mean adds them in the order the loop always did
    drawn = c[seeds[:, None, :], episodes[:, :, None]].reshape(n_boot, n * n_seeds)
    stats = 100.0 * (1.0 - drawn.mean(axis=1) / b[episodes].mean(axis=1))
    return float(point), _interval(stats, level)


def cvar(values, fraction: float = 0.1) -> float:
    """Mean of the worst (largest) ``fraction`` of the finite values (CVaR)."""
    arr = np.sort(np.asarray(values, dtype=float)[np.isfinite(values)])
    if arr.size == 0:
        return math.nan
    k = max(1, math.ceil(fraction * arr.size))
    return float(arr[-k:].mean())


def hf_power_fraction(action, fs: float, cutoff_hz: float = HF_CUTOFF_HZ) -> float:
    """Fraction of the power of ``action`` above ``cutoff_hz`` (0 for an all-zero signal).

    The periodogram (:func:`scipy.signal.periodogram`, Hann window, no detrending, so a
    constant offset counts as power at 0 Hz) of the samples at rate ``fs``.
    """
    x = np.asarray(action, dtype=float)
    if x.size < 4 or not np.any(x):
        return 0.0
    f, p = signal.periodogram(x, fs=fs, window="hann", detrend=False, scaling="spectrum")
    total = float(p.sum())
    if total <= 0.0:
        return 0.0
    return float(p[f > cutoff_hz].sum() / total)


def settling_time(e, dt: float, *, window: float = 0.5, factor: float = 1.5) -> float:
    """Time after which the windowed RMS of ``e`` stays below ``factor`` × its steady level.

    The steady level is the median RMS of the windows of the last half of the record; the
    result is the start of the first window after which every window stays below
    ``factor`` times it (0 if all do).
    """
    x = np.asarray(e, dtype=float)
    n = max(1, round(window / dt))
    m = x.size // n
    if m < 2:
        return 0.0
    rms = np.sqrt(np.mean(x[: m * n].reshape(m, n) ** 2, axis=1))
    level = float(np.median(rms[m // 2 :]))
    above = np.flatnonzero(rms > factor * level)
    if above.size == 0:
        return 0.0
    return float((above[-1] + 1) * n * dt)
