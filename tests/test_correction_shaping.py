"""The correction shaping of the residual envs (``correction_shaping``): a filter of the agent's
torque that cannot act at the lines where the base's internal model is exact.

Checked against independent references: python-control's continuous ``1 - Q(s, L)`` of the
design (its poles, zeros and frequency response on a dense grid), the theorem ``Q(0) = 1``,
:func:`scipy.signal.sosfilt` for the runtime filter, and the single env against the vector
env in one run.
"""

import control as ct
import numpy as np
import pytest
from scipy import signal

from dob_env.envs.correction_shaping import (
    CorrectionShaper,
    internal_model_lines,
    notch_sos,
    shaping_sos,
)
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.envs.residual_task import GainResolver, ResidualSettings
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError
from dob_env.model.observer import nominal_augmented, nominal_key
from dob_env.sim.randomization import load_distribution

T = 0.01  # the control period of the shipped configs
WIDTH = 0.2  # Hz
LOOP = {
    "base": "two-dof",
    "controller": "im_schedule_asrun",
    "observer_hold": "foh",
    "w_hat_lookahead": 5e-4,
    "inverse_in_observer": False,
    "reference_lag": "nominal",
}


def _episodes(n=3, seed=11):
    """``n`` test draws with the schedule's internal model resolved, and their gains."""
    dist = load_distribution("test")
    rng = np.random.default_rng(seed)
    resolver = GainResolver("im_schedule_asrun")
    return [resolver.resolve(dist.sample(rng)) for _ in range(n)]


def _response(sos, f_hz):
    return signal.sosfreqz(sos, worN=2 * np.pi * np.asarray(f_hz) * T)[1]


def test_notch_has_zero_gain_at_every_line_of_the_episodes_internal_model():
    for s, _ in _episodes():
        lines = internal_model_lines(s.exo)
        assert lines[0] == 0.0 and len(lines) == 3  # DC, the 5 Hz mode, the reference line
        f_ref = s.reference.omega / (2 * np.pi)
        assert lines[2] == pytest.approx(2 * np.pi * f_ref)  # the schedule's mode
        sos = notch_sos(lines, WIDTH, T)
        h = _response(sos, np.array(lines) / (2 * np.pi))
        assert np.max(np.abs(h)) < 1e-9
        # unity far from every line (10 widths), up to Nyquist
        f = np.linspace(0.05, 49.9, 4000)
        far = np.min(np.abs(f[:, None] - np.array(lines) / (2 * np.pi)), axis=1) > 10 * WIDTH
        assert np.allclose(np.abs(_response(sos, f[far])), 1.0, atol=0.02)
        # -3 dB at half the width on either side of a resonant line
        f5 = lines[1] / (2 * np.pi)
        edges = np.abs(_response(sos[1:2], [f5 - WIDTH / 2, f5 + WIDTH / 2]))
        assert np.allclose(edges, 2**-0.5, atol=0.01)


def test_one_minus_q_is_the_designs_sensitivity_matched_at_the_control_rate():
    for s, L in _episodes():
        aug = nominal_augmented(*nominal_key(s.plant, s.exo))
        Q = aug.Q(L)
        assert ct.dcgain(Q) == pytest.approx(1.0, abs=1e-9)  # Theorem: Q(0) = 1
        F = 1 - Q
        sos = shaping_sos("one_minus_q", s, L, T, WIDTH)
        # (1 - Q)(z = 1) = 0: the DC line, and zero gain at the reference line
        w_ref = s.reference.omega
        h_lines = _response(sos, [0.0, w_ref / (2 * np.pi)])
        assert np.max(np.abs(h_lines)) < 1e-6
        # the matched map z = e^{sT} of python-control's poles and zeros, on a dense grid:
        # each factor (e^{jwT} - e^{cT}) is T (jw - c) e^{(jw + c)T/2} sinh(x)/x, x = (jw - c)T/2
        p, z = ct.poles(F), ct.zeros(F)
        assert len(z) == len(p) == aug.n
        f = np.linspace(0.01, 49.0, 2000)
        jw = 2j * np.pi * f
        hc = F.frequency_response(2 * np.pi * f).complex.ravel()

        def sinhc(x):
            return np.sinh(x) / x

        ratio = np.prod(sinhc((jw[:, None] - z[None]) * T / 2), axis=1) / np.prod(
            sinhc((jw[:, None] - p[None]) * T / 2), axis=1
        )
        hd = _response(sos, f)
        np.testing.assert_allclose(hd, hc * ratio, rtol=1e-6, atol=1e-9)
        # below 2 Hz the matched filter stays within 10 % of the continuous one
        low = f < 2.0
        np.testing.assert_allclose(np.abs(hd[low]), np.abs(hc[low]), rtol=0.1)


@pytest.mark.parametrize("kind", ["notch", "one_minus_q"])
def test_runtime_filter_is_scipys_sosfilt_per_env(kind):
    eps = _episodes(3)
    rng = np.random.default_rng(3)
    x = rng.standard_normal((3, 300))
    vec = CorrectionShaper(kind, T, WIDTH, 3)
    vec.start([0, 1, 2], [s for s, _ in eps], [L for _, L in eps])
    out = np.stack([vec.step(x[:, k]) for k in range(x.shape[1])], axis=1)
    for i, (s, L) in enumerate(eps):
        ref = signal.sosfilt(shaping_sos(kind, s, L, T, WIDTH), x[i])
        np.testing.assert_allclose(out[i], ref, rtol=1e-10, atol=1e-12)
        single = CorrectionShaper(kind, T, WIDTH, None)
        single.start([0], [s], [L])
        np.testing.assert_array_equal([single.step1(v) for v in x[i].tolist()], out[i])
    # a new episode starts from a zero state
    vec.start([1], [eps[1][0]], [eps[1][1]])
    first = vec.step(np.zeros(3))
    assert first[1] == 0.0


def test_envs_send_the_shaped_correction_to_the_loop_single_and_vector_alike():
    kw = {**LOOP, "correction_shaping": "notch", "action_scale": 0.5}
    n, steps = 2, 300
    vec = BacklashPendulumResidualVectorEnv(num_envs=n, scenario="test", **kw)
    vec.reset(seed=5)
    actions = np.full((n, 1), 0.8, np.float32)  # a constant command: the DC notch removes it
    torques = np.array([vec.step(actions)[4]["residual"] for _ in range(1)])
    shaped = [vec.last_correction.copy()]
    for _ in range(steps - 1):
        vec.step(actions)
        shaped.append(vec.last_correction.copy())
    shaped = np.array(shaped)
    sos = shaping_sos("notch", vec.scenarios[0], vec.gains[0], T, WIDTH)
    np.testing.assert_allclose(
        shaped[:, 0], signal.sosfilt(sos, np.full(steps, 0.5 * float(actions[0, 0]))), rtol=1e-12
    )
    assert abs(shaped[-1, 0]) < 0.25 * abs(shaped[0, 0])  # decaying towards zero at DC
    assert np.isfinite(torques).all()
    single = BacklashPendulumResidualEnv(scenario="test", **kw)
    single.reset(seed=5)
    vec.reset(seed=5)
    for k in range(20):
        a = np.array([np.sin(0.3 * k)], np.float32)
        o1, r1, *_, i1 = single.step(a)
        o2, r2, *_, i2 = vec.step(np.tile(a, (n, 1)))
        np.testing.assert_array_equal(o1, o2[0])
        assert r1 == r2[0]
        assert i1["residual"] == i2["residual"][0]


def test_no_shaping_is_the_unshaped_env_bit_for_bit():
    a = BacklashPendulumResidualVectorEnv(num_envs=2, scenario="test", **LOOP)
    b = BacklashPendulumResidualVectorEnv(
        num_envs=2, scenario="test", correction_shaping="none", **LOOP
    )
    oa, _ = a.reset(seed=2)
    ob, _ = b.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(10):
        act = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(
            a.last_correction, np.clip(act[:, 0].astype(float), -1, 1) * 5.0
        )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"correction_shaping": "notches"}, "correction_shaping"),
        ({"correction_shaping": 1}, "correction_shaping"),
        ({"correction_shaping": "notch", "notch_width_hz": 0.0}, "notch_width_hz"),
        ({"correction_shaping": "notch", "notch_width_hz": "0.2"}, "notch_width_hz"),
        ({"correction_shaping": "notch", "notch_width_hz": 30.0}, "notch_width_hz"),
        ({"correction_shaping": "notch", "notch_width_hz": float("nan")}, "notch_width_hz"),
    ],
)
def test_bad_shaping_settings_raise_naming_the_field(kwargs, field):
    with pytest.raises(ConfigError) as info:
        ResidualSettings.from_kwargs("test", **LOOP, **kwargs)
    assert info.value.field == field


def test_one_minus_q_without_a_dob_is_refused():
    s, _ = _episodes(1)[0]
    with pytest.raises(ConfigError) as info:
        shaping_sos("one_minus_q", s, None, T, WIDTH)
    assert info.value.field == "correction_shaping"


def test_certify_refuses_a_shaped_agent_whose_filter_the_lifted_loop_does_not_model():
    from types import SimpleNamespace

    from train.certify.run import _check_agent

    agent = SimpleNamespace(
        kind="residual", name="shaped", env_kwargs={**LOOP, "correction_shaping": "notch"}
    )
    with pytest.raises(ConfigError, match="correction_shaping"):
        _check_agent(agent)
    _check_agent(SimpleNamespace(kind="residual", name="plain", env_kwargs=dict(LOOP)))
