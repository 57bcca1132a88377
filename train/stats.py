"""Statistics of the benchmark: bootstrap CIs, CVaR, high-frequency power, settling time.

Written here because none of SciPy's routines does exactly this: ``scipy.stats.bootstrap``
gives the percentile interval of one sample but not the two-level (training seed, then
episode) resampling that learned agents need, nor a paired difference over shared
episodes; the spectral fraction uses :func:`scipy.signal.periodogram`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

__all__ = [
    "HF_CUTOFF_HZ",
    "bootstrap_mean_ci",
    "cvar",
    "hf_power_fraction",
    "paired_improvement_ci",
    "settling_time",
]

#: Actions with power above this frequency count as chattering [Hz].
HF_CUTOFF_HZ = 10.0
#: Bootstrap resamples.
N_BOOT = 2000


def bootstrap_mean_ci(
    values, *, level: float = 0.95, seed: int = 0, n_boot: int = N_BOOT
) -> tuple[float, tuple[float, float]]:
    """Mean and percentile-bootstrap CI of the mean.

    Parameters
    ----------
    values : array_like, shape (n,) or (n_seeds, n)
        One value per episode, or one row per training seed. With rows, each resample
        draws seeds with replacement, then episodes with replacement within them (the
        two-level bootstrap of a learned agent: both its training seed and the scenario
        draw vary). NaN entries are left out.
    level : float
        Coverage (0.95).
    seed : int
        Seed of the resampling.

    Returns
    -------
    (float, (float, float))
        Mean and interval; ``nan`` when no finite value exists.
    """
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    rows = [r[np.isfinite(r)] for r in arr]
    rows = [r for r in rows if r.size]
    if not rows:
        return math.nan, (math.nan, math.nan)
    mean = float(np.mean([r.mean() for r in rows]))
    rng = np.random.default_rng(seed)
    stats = np.empty(n_boot)
    for b in range(n_boot):
        pick = rng.integers(len(rows), size=len(rows)) if len(rows) > 1 else [0]
        means = [rows[i][rng.integers(rows[i].size, size=rows[i].size)].mean() for i in pick]
        stats[b] = np.mean(means)
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return mean, (float(lo), float(hi))


def paired_improvement_ci(
    candidate, baseline, *, level: float = 0.95, seed: int = 0, n_boot: int = N_BOOT
) -> tuple[float, tuple[float, float]]:
    """Relative improvement :math:`1 - \\bar c/\\bar b` [%] with a paired bootstrap CI.

    ``candidate`` (shape ``(n,)`` or ``(n_seeds, n)``) and ``baseline`` (shape ``(n,)``)
    hold the same episodes in the same order, so each resample draws the same episodes
    for both (and seeds for the candidate). Positive: the candidate's mean is lower.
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
    rng = np.random.default_rng(seed)
    stats = np.empty(n_boot)
    n = b.size
    for k in range(n_boot):
        idx = rng.integers(n, size=n)
        rows = rng.integers(c.shape[0], size=c.shape[0]) if c.shape[0] > 1 else [0]
        stats[k] = 100.0 * (1.0 - c[rows][:, idx].mean() / b[idx].mean())
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return float(point), (float(lo), float(hi))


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
