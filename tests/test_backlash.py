"""The backlash N(.) of Fig. 4: hysteresis loop, dead band, and the bound n_v of (27)."""

import math

import numpy as np
import pytest

from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.backlash import Backlash, backlash_step

CASE_II = Backlash(0.15, -0.15, 0.75)  # §5.2.2: dead band 0.3, slope 0.75


def _triangle(amplitude: float, n: int = 4001) -> tuple[np.ndarray, np.ndarray]:
    """0 -> A -> -A -> A, with the phase (+1 rising, -1 falling) of each sample."""
    up1 = np.linspace(0.0, amplitude, n)
    down = np.linspace(amplitude, -amplitude, 2 * n - 1)[1:]
    up2 = np.linspace(-amplitude, amplitude, 2 * n - 1)[1:]
    v = np.concatenate([up1, down, up2])
    phase = np.concatenate([np.ones(up1.size), -np.ones(down.size), np.ones(up2.size)])
    return v, phase


def _loop_reference(bl: Backlash, amplitude: float, v, phase) -> np.ndarray:
    """Closed-form output of Fig. 4 for the triangle (dead band contains 0, A beyond the edges).

    First rise: 0 until v = Delta1, then m1 (v - Delta1). Fall from A: flat at
    N_top = m1 (A - Delta1) until the down-branch m2 (v - Delta2) meets it, then on that
    branch. Second rise from -A: flat at N_bot = m2 (-A - Delta2) until the up-branch meets
    it, then on the up-branch.
    """
    d1, d2, m1, m2 = bl.delta1, bl.delta2, bl.slope_up, bl.slope_down
    n_top = m1 * (amplitude - d1)
    n_bot = m2 * (-amplitude - d2)
    out = np.empty_like(v)
    turned = np.flatnonzero(phase < 0)
    first_down, last_down = turned[0], turned[-1]
    for i, (vi, ph) in enumerate(zip(v, phase, strict=True)):
        if i < first_down:
            out[i] = 0.0 if vi <= d1 else m1 * (vi - d1)
        elif i <= last_down:
            out[i] = n_top if vi >= d2 + n_top / m2 else m2 * (vi - d2)
        else:
            out[i] = n_bot if vi <= d1 + n_bot / m1 else m1 * (vi - d1)
        assert ph in (1.0, -1.0)
    return out


@pytest.mark.parametrize(
    "bl",
    [
        CASE_II,
        Backlash(0.3, -0.1, 1.2),  # asymmetric edges
        Backlash(0.05, 0.0, 0.5),  # one edge at zero
        Backlash(0.2, -0.1, 1.0, 0.5),  # unequal slopes (branches cross at v = 0.5)
    ],
)
def test_triangle_input_traces_the_hysteresis_loop(bl):
    amplitude = 0.45
    v, phase = _triangle(amplitude)
    out = bl.trace(v)
    np.testing.assert_allclose(out, _loop_reference(bl, amplitude, v, phase), rtol=0, atol=1e-12)


def test_equal_slopes_hold_the_output_over_an_input_width_of_delta1_minus_delta2():
    n = 20001
    amplitude = 1.0
    step = amplitude / (n - 1)
    for bl in [CASE_II, Backlash(0.3, -0.1, 1.2), Backlash(0.7, 0.2, 2.0)]:
        v, _ = _triangle(amplitude, n=n)
        out = bl.trace(v)
        top, bottom = int(np.argmax(v)), int(np.argmin(v))
        for seg_v, seg_out in ((v[top:bottom], out[top:bottom]), (v[bottom:], out[bottom:])):
            moved = np.flatnonzero(np.abs(seg_out - seg_out[0]) > 1e-12)[0]
            width = abs(seg_v[moved - 1] - seg_v[0])  # input travelled while held
            assert width == pytest.approx(bl.width, abs=step + 1e-12)


def test_the_output_is_held_exactly_inside_the_dead_band():
    rng = np.random.default_rng(3)
    for bl in [CASE_II, Backlash(0.3, -0.1, 1.2), Backlash(0.2, -0.1, 1.0, 0.5)]:
        state = bl(0.4, bl.initial_output())  # on the up-branch
        held = state
        lo = bl.delta2 + held / bl.slope_down  # input where the down-branch reaches `held`
        hi = bl.delta1 + held / bl.slope_up  # input where the up-branch reaches `held`
        assert hi - lo > 0
        for v in rng.uniform(lo, hi, 500):
            state = bl(v, state)
            assert state == held  # exact, not approximate


def test_initial_output_is_zero_when_zero_is_in_the_dead_band_else_the_nearest_branch():
    assert CASE_II.initial_output() == 0.0
    assert Backlash(0.3, 0.1, 2.0).initial_output() == pytest.approx(2.0 * (0.0 - 0.1))
    assert Backlash(-0.1, -0.3, 2.0).initial_output() == pytest.approx(2.0 * (0.0 + 0.1))


def _random_input(rng, n: int, scale: float) -> np.ndarray:
    walk = np.cumsum(rng.normal(scale=0.05 * scale, size=n))
    jumps = rng.uniform(-scale, scale, size=n) * (rng.random(n) < 0.05)
    return walk + jumps


@pytest.mark.parametrize(
    "bl", [CASE_II, Backlash(0.3, -0.1, 1.2), Backlash(0.4, 0.1, 0.9), Backlash(0.0, -0.2, 2.0)]
)
def test_eta_stays_within_its_bound_and_the_bound_is_attained(bl):
    rng = np.random.default_rng(4)
    K_N = bl.slope_up
    n_v = bl.eta_bound(K_N)
    # closed form for equal slopes: eta in [-m Delta1, -m Delta2]
    assert n_v == pytest.approx(K_N * max(abs(bl.delta1), abs(bl.delta2)), rel=1e-14)
    worst = 0.0
    for _ in range(5):
        v = _random_input(rng, 5000, 2.0)
        eta = bl.trace(v) - K_N * v
        assert np.max(np.abs(eta)) <= n_v * (1 + 1e-12) + 1e-15
        worst = max(worst, float(np.max(np.abs(eta))))
    assert worst == pytest.approx(n_v, rel=1e-9)  # tight: the envelope is reached


def test_case_ii_bound_is_slope_times_half_the_dead_band():
    assert CASE_II.eta_bound(0.75) == pytest.approx(0.75 * 0.15, rel=1e-14)


def test_eta_bound_with_a_slope_mismatch_needs_an_input_bound():
    bl = Backlash(0.2, -0.1, 1.0, 0.5)
    assert math.isinf(bl.eta_bound(1.0))
    assert math.isinf(CASE_II.eta_bound(1.0))
    rng = np.random.default_rng(5)
    for b, K_N in [(bl, 1.0), (bl, 0.7), (CASE_II, 1.0)]:
        v_max = 1.5
        n_v = b.eta_bound(K_N, v_max=v_max)
        assert math.isfinite(n_v)
        for _ in range(5):
            v = np.clip(_random_input(rng, 4000, v_max), -v_max, v_max)
            assert np.max(np.abs(b.trace(v) - K_N * v)) <= n_v * (1 + 1e-12)
    # equal slopes but K_N != slope: |eta| grows like |slope - K_N| v_max
    assert CASE_II.eta_bound(1.0, v_max=2.0) == pytest.approx(0.25 * 2.0 + 0.75 * 0.15)


def test_delta1_below_delta2_is_rejected_naming_delta1():
    with pytest.raises(ConfigError, match=r"^backlash\.delta1: must be >= delta2"):
        Backlash(-0.15, 0.15, 0.75)


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"slope_up": 0.0}, ConfigError, r"^backlash\.slope_up: must be > 0"),
        ({"slope_up": -1.0}, ConfigError, r"^backlash\.slope_up: must be > 0"),
        ({"slope_down": 0.0}, ConfigError, r"^backlash\.slope_down: must be > 0"),
        ({"delta1": math.nan}, NonFiniteError, r"^backlash\.delta1: must be finite"),
        ({"delta2": -math.inf}, NonFiniteError, r"^backlash\.delta2: must be finite"),
        ({"delta1": [0.1, 0.2]}, ConfigError, r"^backlash\.delta1: expected a real number"),
        ({"slope_up": True}, ConfigError, r"^backlash\.slope_up: .*boolean"),
    ],
)
def test_bad_parameters_are_rejected_naming_the_field(kwargs, error, pattern):
    args = {"delta1": 0.15, "delta2": -0.15, "slope_up": 0.75} | kwargs
    with pytest.raises(error, match=pattern):
        Backlash(**args)


def test_equal_edges_give_a_linear_map_without_dead_band():
    bl = Backlash(0.1, 0.1, 2.0)
    v = np.random.default_rng(6).normal(size=200)
    np.testing.assert_allclose(bl.trace(v), 2.0 * (v - 0.1), rtol=0, atol=1e-15)


def test_trace_rejects_non_finite_input_naming_v():
    with pytest.raises(NonFiniteError, match=r"^v: must be finite"):
        CASE_II.trace([0.0, math.nan])
    with pytest.raises(ConfigError, match=r"^K_N: must be > 0"):
        CASE_II.eta_bound(0.0)


def test_vectorized_step_equals_the_scalar_loop():
    rng = np.random.default_rng(7)
    n_env, n_steps = 64, 300
    d2 = rng.uniform(-0.3, 0.1, n_env)
    d1 = d2 + rng.uniform(0.0, 0.4, n_env)
    m1 = rng.uniform(0.3, 2.0, n_env)
    m2 = np.where(rng.random(n_env) < 0.5, m1, rng.uniform(0.3, 2.0, n_env))
    v = np.cumsum(rng.normal(scale=0.1, size=(n_steps, n_env)), axis=0)
    objs = [Backlash(d1[i], d2[i], m1[i], m2[i]) for i in range(n_env)]
    state = np.array([b.initial_output() for b in objs])
    scalar = state.copy()
    for k in range(n_steps):
        state = backlash_step(v[k], state, d1, d2, m1, m2)
        for i, b in enumerate(objs):
            scalar[i] = b(float(v[k, i]), float(scalar[i]))
        np.testing.assert_array_equal(state, scalar)
    for i, b in enumerate(objs):
        assert b.trace(v[:, i])[-1] == state[i]
