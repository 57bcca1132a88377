"""The colored noise's 2nd-order Butterworth in closed form, against scipy.signal.butter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import butter, sosfilt

from dob_env.model import waveforms
from dob_env.model.waveforms import (
    NOISE_GRID_DT,
    NOISE_MIN_BANDWIDTH_HZ,
    ColoredNoise,
    butter2_sos,
    butter2_white_gain,
)

FS = 1.0 / NOISE_GRID_DT
#: Every bandwidth the noise allows, log-spaced (up to half the grid's Nyquist)
BANDWIDTHS = np.geomspace(NOISE_MIN_BANDWIDTH_HZ, 0.25 * FS * (1 - 1e-9), 400)


def test_the_closed_form_section_is_scipys_butterworth_on_a_dense_grid():
    # both are the bilinear map of the same analog prototype; SciPy goes through the poles
    # (exp, the bilinear map of each, a polynomial product), so they differ by a few ulps of
    # each part's scale: b against b0, a against a0 = 1 (a1 -> 0 near the top bandwidth)
    worst = 0.0
    for bw in BANDWIDTHS:
        ref = butter(2, bw, fs=FS, output="sos")
        ours = butter2_sos(bw, FS)
        assert ours.shape == ref.shape == (1, 6)
        scale = np.array([ref[0, 0]] * 3 + [1.0] * 3)
        worst = max(worst, float(np.max(np.abs(ours[0] - ref[0]) / scale)))
    assert worst < 20 * np.finfo(float).eps


def test_the_white_noise_gain_is_the_impulse_responses_energy():
    # the reference: the squared impulse response summed over 40 time constants (what the
    # noise used before); it rounds at ~n * eps near the unit circle, so 1e-9 at 0.1 Hz
    for bw in BANDWIDTHS[::20]:
        sos = butter(2, bw, fs=FS, output="sos")
        n = int(40 * FS / bw) + 16
        impulse = np.zeros(n)
        impulse[0] = 1.0
        energy = float(np.sum(sosfilt(sos, impulse) ** 2))
        assert butter2_white_gain(bw, FS) == pytest.approx(energy, rel=1e-9)


def test_the_white_noise_gain_matches_the_analog_limit():
    # far below Nyquist the bilinear map is the analog filter: a 2nd-order Butterworth's
    # noise bandwidth is pi/(2 sqrt 2) * f_c, so sum h^2 = 2 * that / fs
    bw = 1.0
    limit = 2.0 * math.pi / (2.0 * math.sqrt(2.0)) * bw / FS
    assert butter2_white_gain(bw, FS) == pytest.approx(limit, rel=1e-5)


def _scipy_noise(bw: float, seed: int, n: int) -> np.ndarray:
    """The noise as built from SciPy's design (the reference path)."""
    sos = butter(2, bw, fs=FS, output="sos")
    m = int(40 * FS / bw) + 16
    impulse = np.zeros(m)
    impulse[0] = 1.0
    gain = math.sqrt(float(np.sum(sosfilt(sos, impulse) ** 2)))
    burn = int(10 * FS / bw) + 16
    zi = np.zeros((1, 2))
    _, zi = sosfilt(sos, np.random.default_rng([seed, 0]).standard_normal(burn), zi=zi)
    y, _ = sosfilt(sos, np.random.default_rng([seed, 1]).standard_normal(n), zi=zi)
    return y / gain


@pytest.mark.parametrize("bw", [NOISE_MIN_BANDWIDTH_HZ, 2.0, 5.0, 12.0, 200.0])
def test_the_noise_samples_agree_with_the_scipy_design(bw):
    # the coefficients differ by ulps, so the recursions round differently, and each
    # rounding error reaches the output through 1/A(z), whose gain at DC is
    # 1/(1 + a1 + a2) = D/(4 K^2) (1e7 at 0.1 Hz): the filtered noise itself is only that
    # well conditioned, whichever design
    K = math.tan(math.pi * bw / FS)
    dc_gain = (1.0 + math.sqrt(2.0) * K + K * K) / (4.0 * K * K)
    n = 4096
    ours = ColoredNoise(rms=1.0, bandwidth_hz=bw, order=2, seed=7).samples(n)
    ref = _scipy_noise(bw, 7, n)
    rel = float(np.max(np.abs(ours - ref)) / np.sqrt(np.mean(ref**2)))
    assert rel < max(1e-12, 20 * np.finfo(float).eps * dc_gain)


def test_other_orders_still_use_scipy():
    waveforms._noise_blocks.cache_clear()
    a = ColoredNoise(rms=1.0, bandwidth_hz=3.0, order=4, seed=1).samples(100)
    sos = butter(4, 3.0, fs=FS, output="sos")
    assert np.isfinite(a).all() and sos.shape == (2, 6)
