"""The latency-aware comparator of ``two-dof:im+lat``: the controller compares the measurement
with the reference delayed by its sensor's datasheet latency, ``e = y_ref(t - d̂ dt) - y_meas``.

Checked against closed forms (the reference function at the delayed time, the recorded
reference a few samples back), against the undelayed comparator in the same run, and for
what the controller may know: the datasheet latency, never the draw's true delay.
"""

import dataclasses

import numpy as np
import pytest

from agents.registry import CLASSICAL_ROWS, IM_LAT_LOOP, IM_LOOP, load_agent
from dob_env.envs.residual_task import GainResolver, ResidualSettings
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.signals import SensorConfig, reference_signal
from dob_env.sim import kernel
from dob_env.sim.randomization import load_distribution
from dob_env.sim.simulation import SIGNALS, ClosedLoop
from train.evaluation.evaluate import robust_metrics, run_episodes

G = {name: i for i, name in enumerate(SIGNALS)}
DRAWS = 4  # test draws per check


def _draws(name: str, n: int = DRAWS, **sensor):
    """``n`` draws of a distribution (0.3 s long), with sensor fields replaced."""
    dist = load_distribution(name)
    rng = np.random.default_rng(7)
    out = []
    for _ in range(n):
        s = dataclasses.replace(dist.sample(rng), duration=0.3)
        if sensor:
            s = dataclasses.replace(s, sensor=dataclasses.replace(s.sensor, **sensor))
        out.append(s)
    return out


def _im_loop(scenarios, reference_lag="none"):
    """``two-dof:im``'s loop (schedule gain, FOH observer, feedforward) for ``scenarios``."""
    resolver = GainResolver("im_schedule")
    pairs = [resolver.resolve(s) for s in scenarios]
    ff = [ReferenceFeedforward.nominal(s.plant, shift_known=False) for s, _ in pairs]
    loop = ClosedLoop(
        [s for s, _ in pairs],
        [L for _, L in pairs],
        feedforward=ff,
        observer_hold="foh",
        w_hat_lookahead=5e-4,
        reference_lag=reference_lag,
        max_delay=3,
    )
    return loop


def _run(loop, n_samples=300, seed=0):
    noise = np.random.default_rng(seed).standard_normal((loop.n_envs, n_samples))
    state = loop.reset()
    return loop.step(state, n_samples, noise=noise, record=True).copy()


@pytest.mark.parametrize("family", ["test", "family_chirp"])
def test_a_zero_lag_compares_with_the_undelayed_reference_bit_for_bit(family):
    scenarios = _draws(family)
    plain = _im_loop(scenarios)
    rec = _run(plain)
    # the comparator of a zero lag is exactly y_ref(t) - y_meas (no rounding at all)
    np.testing.assert_array_equal(rec[..., G["e"]], rec[..., G["y_ref"]] - rec[..., G["y_meas"]])
    # a lagged loop set back to a lag of 0 is the plain loop, bit for bit
    lagged = _im_loop(scenarios)
    lagged.set_reference_lags(range(DRAWS), 3)
    assert not np.array_equal(_run(lagged), rec)
    lagged.set_reference_lags(range(DRAWS), 0)
    np.testing.assert_array_equal(_run(lagged), rec)


@pytest.mark.parametrize("lag", [1, 3])
def test_a_known_sine_lag_gives_the_delayed_reference_error(lag):
    scenarios = _draws("test", delay_steps=lag, nominal_delay_steps=lag)
    loop = _im_loop(scenarios, reference_lag="nominal")
    np.testing.assert_array_equal(loop.reference_lags, lag)
    rec = _run(loop)
    for i, s in enumerate(loop.scenarios):
        t = rec[i, :, G["t"]]
        r = s.reference
        delayed = reference_signal(t - lag * s.dt, r.amplitude, r.omega, r.phase)
        # the carried phasor rotated back: a few ulp of a unit phasor
        np.testing.assert_allclose(rec[i, :, G["e"]], delayed - rec[i, :, G["y_meas"]], atol=1e-13)
    # the metric is the true error at t, unchanged
    np.testing.assert_array_equal(
        rec[..., G["e_true"]], rec[..., G["y_ref"]] - rec[..., G["theta"]]
    )


def test_a_known_table_lag_reads_the_reference_that_many_samples_back():
    lag = 2
    loop = _im_loop(_draws("family_chirp", delay_steps=lag), reference_lag="nominal")
    rec = _run(loop)
    y_ref, y, e = rec[..., G["y_ref"]], rec[..., G["y_meas"]], rec[..., G["e"]]
    np.testing.assert_array_equal(e[:, lag:], y_ref[:, :-lag] - y[:, lag:])
    # before t = lag dt the table's reference is its first sample
    np.testing.assert_array_equal(e[:, :lag], y_ref[:, :1] - y[:, :lag])


def test_the_lag_changes_only_the_comparators_reference_not_the_loop():
    scenarios = _draws("test")
    plain, lagged = _im_loop(scenarios), _im_loop(scenarios, reference_lag="nominal")
    assert (
        lagged.reference_lags.tolist() == [2] * DRAWS
        and plain.reference_lags.tolist() == [0] * DRAWS
    )
    # every constant of the loop (plant, controller, observer, feedforward) is the same
    # object in both; only the three comparator columns differ
    lag_rows = [kernel.PAR.ref_lag_steps, kernel.PAR.ref_lag_cos, kernel.PAR.ref_lag_sin]
    keep = np.setdiff1d(np.arange(plain._C.shape[0]), lag_rows)
    np.testing.assert_array_equal(plain._C[keep], lagged._C[keep])
    for name in ("Kd", "Od", "Co", "Cf"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(lagged, name))
    # so the guarantees as dob evaluate measures them, (24b)-(24d) and the sampled (24b),
    # are two-dof:im's on the same draws
    im, lat = load_agent("two-dof:im"), load_agent("two-dof:im+lat")
    assert {k: v for k, v in lat.env_kwargs.items() if k != "reference_lag"} == im.env_kwargs
    b_im = run_episodes(im, "test", 2, seed=0)
    b_lat = run_episodes(lat, "test", 2, seed=0)
    for L1, L2 in zip(b_im.gains, b_lat.gains, strict=True):
        np.testing.assert_array_equal(L1, L2)
    assert robust_metrics(lat, [b_lat]) == robust_metrics(im, [b_im])
    assert not np.array_equal(b_im.e, b_lat.e)


def test_switching_the_lag_online_keeps_the_loop_bounded():
    # the comparator's reference jumps by at most A w 3 dt; the loop is the same throughout
    scenarios = _draws("test", n=8, delay_steps=3)
    loop = _im_loop(scenarios)
    state = loop.reset()
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(30):
        loop.set_reference_lags(range(8), rng.integers(0, 4, 8))
        rec = loop.step(state, 10, noise=rng.standard_normal((8, 10)), record=True)
        worst = max(worst, float(np.abs(rec[..., G["e_true"]]).max()))
    assert not state.x[:, kernel.ST.diverged].any()
    assert worst < 0.1


def test_the_controller_knows_the_datasheet_latency_never_the_draws_delay():
    env = BacklashPendulumResidualVectorEnv(
        num_envs=2, scenario="test", max_episode_steps=None, record_samples=True, **{
            "controller": "im_schedule", "base": "two-dof", **IM_LAT_LOOP
        }
    )  # fmt: skip
    recs = []
    for true_delay in (1, 3):
        env.reset(seed=[5, 6], options={"sensor.delay_steps": true_delay})
        assert [s.sensor.delay_steps for s in env.scenarios] == [true_delay] * 2
        assert [s.sensor.nominal_delay for s in env.scenarios] == [2, 2]
        env.step(np.zeros((2, 1), np.float32))
        recs.append((env.scenarios, env.last_samples.copy()))
    env.close()
    for scenarios, rec in recs:  # in both, the comparator is the reference 2 samples back
        for i, s in enumerate(scenarios):
            r = s.reference
            t = rec[i, :, G["t"]]
            delayed = reference_signal(t - 2 * s.dt, r.amplitude, r.omega, r.phase)
            np.testing.assert_allclose(
                rec[i, :, G["e"]], delayed - rec[i, :, G["y_meas"]], atol=1e-13
            )


def test_a_distribution_fixes_the_datasheet_latency_to_its_base_delay():
    dist = load_distribution("test")
    assert dist.base.sensor.delay_steps == 2 and dist.base.sensor.nominal_delay_steps == 2
    rng = np.random.default_rng(0)
    draws = [dist.sample(rng) for _ in range(40)]
    assert {s.sensor.delay_steps for s in draws} == {1, 2, 3}
    assert {s.sensor.nominal_delay for s in draws} == {2}
    # a fixed scenario's sensor is as its datasheet says, unless it gives another figure
    assert SensorConfig(delay_steps=3).nominal_delay == 3
    assert SensorConfig(delay_steps=3, nominal_delay_steps=1).nominal_delay == 1


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_a_bad_datasheet_latency_is_refused_by_name(bad):
    with pytest.raises(ConfigError, match=r"sensor\.nominal_delay_steps"):
        SensorConfig(nominal_delay_steps=bad)


def test_a_bad_reference_lag_is_refused_by_name():
    with pytest.raises(ConfigError, match="reference_lag"):
        ResidualSettings.from_kwargs("case2", reference_lag="true")
    loop = ClosedLoop(_draws("test", n=1))
    with pytest.raises(ConfigError, match="reference_lag"):
        ClosedLoop(_draws("test", n=1), reference_lag="oracle")
    for bad in (-1, 0.5, [1, 2]):
        with pytest.raises(ConfigError, match="reference_lag"):
            loop.set_reference_lags([0], bad)


def test_on_case2s_ideal_sensor_it_is_two_dof_im():
    lat = load_agent("two-dof:im+lat")
    assert lat.name in CLASSICAL_ROWS and lat.env_kwargs == {
        "controller": "im_schedule", "base": "two-dof", **IM_LOOP, "reference_lag": "nominal"
    }  # fmt: skip
    a = run_episodes(load_agent("two-dof:im"), "case2", 1, seed=0)
    b = run_episodes(lat, "case2", 1, seed=0)
    np.testing.assert_array_equal(a.e, b.e)
