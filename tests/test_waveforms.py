"""Waveforms of the signal families: exact derivatives, transitions, seeded colored noise."""

from __future__ import annotations

import numpy as np
import pytest

from dob_env.errors import ConfigError
from dob_env.model.waveforms import (
    NOISE_GRID_DT,
    NOISE_MIN_BANDWIDTH_HZ,
    Chirp,
    ColoredNoise,
    Drift,
    Line,
    MultiSine,
    Ramp,
    Steps,
    minimum_jerk,
)

WAVES = {
    "multisine": MultiSine(lines=(Line(0.4, 0.5, 0.3), Line(0.2, 1.3, -1.0))),
    "steps": Steps(times=(0.5, 1.5), values=(0.3, -0.2), initial=0.1, transition=0.4),
    "chirp_linear": Chirp(amplitude=0.5, f0_hz=0.25, f1_hz=1.5, start=0.2, duration=2.0),
    "chirp_log": Chirp(amplitude=0.5, f0_hz=0.3, f1_hz=2.0, start=0.2, duration=2.0, method="log"),
    "ramp": Ramp(slope=0.4, start=0.5, stop=1.8, corner=0.3),
}


@pytest.mark.parametrize("name", sorted(WAVES))
@pytest.mark.parametrize("order", [1, 2, 3])
def test_derivatives_match_central_differences(name, order):
    w = WAVES[name]
    t = np.array([0.37, 0.66, 1.01, 1.62, 2.11])  # away from the transitions' ends
    h = 1e-4
    numeric = (w(t + h, order - 1) - w(t - h, order - 1)) / (2 * h)
    np.testing.assert_allclose(w(t, order), numeric, rtol=1e-5, atol=1e-6 * max(1, order**3))


def test_minimum_jerk_starts_and_ends_at_rest():
    assert minimum_jerk(0.0) == 0.0 and minimum_jerk(1.0) == 1.0
    for order in (1, 2):
        assert minimum_jerk(np.array([0.0, 1.0]), order).tolist() == [0.0, 0.0]
    s = np.linspace(-0.5, 1.5, 2001)
    assert np.all(np.diff(minimum_jerk(s)) >= 0)  # monotone: no overshoot


def test_steps_reach_their_levels_and_a_jump_is_a_heaviside():
    w = WAVES["steps"]
    assert w(0.4) == pytest.approx(0.1) and w(1.0) == pytest.approx(0.3)
    assert w(3.0) == pytest.approx(-0.2)
    jump = Steps(times=(1.0,), values=(2.0,), transition=0.0)
    assert jump(np.array([0.999, 1.0])).tolist() == [0.0, 2.0]
    with pytest.raises(ConfigError, match=r"steps\.values"):
        Steps(times=(1.0, 2.0), values=(1.0,))
    with pytest.raises(ConfigError, match=r"steps\.times"):
        Steps(times=(2.0, 1.0), values=(1.0, 2.0))


def test_ramp_has_its_slope_between_the_corners_and_holds_after():
    w = WAVES["ramp"]
    assert w(1.1, 1) == pytest.approx(0.4)
    assert w(3.0, 1) == pytest.approx(0.0, abs=1e-15)
    assert w(3.0) == pytest.approx(0.4 * (1.8 - 0.5))


def test_chirp_frequency_sweeps_from_f0_to_f1():
    w = WAVES["chirp_linear"]
    _, p1, _, _ = w._phase(np.array([0.0, 2.2, 3.0]))
    np.testing.assert_allclose(p1 / (2 * np.pi), [0.25, 1.5, 1.5])


def test_colored_noise_has_its_rms_and_bandwidth_and_depends_on_the_seed_only():
    w = ColoredNoise(rms=0.5, bandwidth_hz=4.0, seed=11)
    t = np.arange(0, 60.0, NOISE_GRID_DT)
    x = w(t)
    assert np.sqrt(np.mean(x**2)) == pytest.approx(0.5, rel=0.08)
    spec = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(t.size, NOISE_GRID_DT)
    assert spec[f > 20.0].sum() < 1e-2 * spec.sum()  # 2nd order: -40 dB per decade
    np.testing.assert_array_equal(
        ColoredNoise(rms=0.5, bandwidth_hz=4.0, seed=11)(t[:999]), x[:999]
    )
    assert not np.allclose(ColoredNoise(rms=0.5, bandwidth_hz=4.0, seed=12)(t[:999]), x[:999])


@pytest.mark.parametrize("bandwidth_hz", [1e-6, 1e-3, 0.0999])
def test_colored_noise_below_the_lowest_bandwidth_is_refused_before_filtering(bandwidth_hz):
    with pytest.raises(ConfigError) as err:  # 1e-6 Hz: an 80e9-sample impulse response
        ColoredNoise(rms=0.5, bandwidth_hz=bandwidth_hz)
    assert err.value.field == "noise.bandwidth_hz" and "at least 0.1 Hz" in str(err.value)


def test_colored_noise_at_the_lowest_bandwidth_is_generated():
    # the bound itself: a 0.1 Hz noise over a 4 s episode (its start-up: 1e6 grid samples)
    t = np.arange(0.0, 4.0, 0.01)
    x = ColoredNoise(rms=0.5, bandwidth_hz=NOISE_MIN_BANDWIDTH_HZ, seed=3)(t)
    assert np.all(np.isfinite(x)) and 0.0 < np.sqrt(np.mean(x**2)) < 2.0
    # slow: no more than 2 pi 0.1 Hz x 0.01 s x rms x a few per sample
    assert np.max(np.abs(np.diff(x))) < 0.02


def test_drift_ramps_between_its_ends():
    d = Drift(kind="ramp", K_N_end=1.5, start=1.0, duration=2.0)
    np.testing.assert_allclose(d.slope(0.5, np.array([0.0, 2.0, 5.0])), [0.5, 1.0, 1.5])
    assert d.range(0.5) == (0.5, 1.5)
    with pytest.raises(ConfigError, match=r"drift\.kind"):
        Drift(kind="wobble")
