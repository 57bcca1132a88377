"""Signal families in the kernel: sine-only numbers unchanged, general signals exact."""

from __future__ import annotations

import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim import kernel
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import ClosedLoop, simulate, simulate_batch, simulate_reference

L = load_design("nlp_robust")
FAMILIES = (
    "family_steps",
    "family_multisine",
    "family_chirp",
    "family_noise",
    "family_drift",
    "family_ood",
    "family_twoline",
    "family_holdramp",
    "family_rest",
)


def test_sine_only_scenarios_give_the_numbers_of_before_the_signal_families():
    # pinned on the tree before this change (b9e7018) with the same calls (the first-0.8 s RMS
    # on a tree that reproduced b9e7018's pins bit for bit on the same kernel). Tolerances: the
    # OpenBLAS kernels (Prescott, Haswell, SkylakeX, an AMD EPYC's own) move case2's numbers (ideal sensor:
    # a perturbation neither grows nor decays, a 1e-9 rad phase change moves e by 1e-9) by at
    # most 2e-12 relatively, hence 1e-9. The three test draws (quantized, noisy, backlash)
    # amplify a rounding difference by about e^(3.8 t): the kernels differ by 1e-11 in the
    # first 0.8 s (hence 1e-8 there) and by 2e-7 in the 4 s RMS, which a 1e-9 rad phase change
    # already moves by 9e-4 (hence 1e-2, still far below a wrong amplitude, phase or sample).
    s = load_scenario("case2")
    r = simulate(s, L, feedforward=ReferenceFeedforward.nominal(s.plant), residual_limit=5.0)
    got = [r.rms_e, r.e_true[1234], r.w_hat[4321], r.v[9999]]
    want = [0.02239142017438058, 0.013080076092218007, -0.2984064964697567, -0.11221079211272512]
    assert got == pytest.approx(want, rel=1e-9, abs=0.0)
    d = load_distribution("test")
    b = simulate_batch([d.sample(np.random.default_rng(k)) for k in range(3)], L, seed=7)
    early = np.sqrt(np.mean(b.e_true[:, :800] ** 2, axis=1))
    want_early = [0.08173477719923992, 0.03382446129410246, 0.09428803180611735]
    assert early.tolist() == pytest.approx(want_early, rel=1e-8, abs=0.0)
    assert b.e_true[2, 777] == pytest.approx(-0.09641750429404405, rel=1e-8, abs=0.0)
    want_rms = [0.07085822887017848, 0.030497380753421555, 0.08277506228093041]
    assert b.rms_e.tolist() == pytest.approx(want_rms, rel=1e-2, abs=0.0)


def test_the_table_path_reproduces_the_phasor_path_for_a_sine():
    s = load_scenario("case2", ["duration=1.0"])
    line = {"amplitude": s.reference.amplitude, "freq_hz": s.reference.freq_hz, "phase": 0.0}
    as_table = s.with_overrides({"reference": {"amplitude": 0.0, "multisine": {"lines": [line]}}})
    assert s.is_sine and not as_table.is_sine
    ff = ReferenceFeedforward.nominal(s.plant)
    a = simulate(s, L, feedforward=ff)
    b = simulate(as_table, L, feedforward=ff)
    np.testing.assert_allclose(b.y, a.y, atol=1e-11)
    np.testing.assert_allclose(b.residual, a.residual, atol=1e-11)


@pytest.mark.parametrize(
    "overrides",
    [
        [
            "reference.amplitude=0",
            "reference.steps={times: [0.1], values: [0.4], transition: 0.15}",
            "disturbance.steps={times: [0.2], values: [0.5], transition: 0.05}",
        ],
        [
            "reference.amplitude=0",
            "reference.chirp={amplitude: 0.4, f0_hz: 0.5, f1_hz: 3, duration: 0.3}",
            "disturbance.amplitude=0",
            "disturbance.pulse={amplitude: 0.8, start: 0.1, width: 0.1, shape: half_sine}",
        ],
        [
            "reference.ramp={slope: 0.5, start: 0.05, stop: 0.2, corner: 0.05}",
            "reference.hold=0.1",
            "drift={kind: sine, amplitude: 0.3, period: 0.2}",
            "sensor.bias=0.002",
        ],
    ],
    ids=["steps", "chirp_pulse", "ramp_drift_bias"],
)
def test_general_signals_match_the_solve_ivp_reference(overrides):
    s = load_scenario("case2", ["duration=0.3", *overrides])
    ff = ReferenceFeedforward.nominal(s.plant)
    a = simulate(s, L, feedforward=ff, residual_limit=5.0)
    b = simulate_reference(s, L, feedforward=ff, residual_limit=5.0)
    np.testing.assert_allclose(a.y, b.y, atol=1e-9)
    np.testing.assert_allclose(a.t_dist, b.t_dist, atol=1e-12)
    np.testing.assert_allclose(a.y_ref, b.y_ref, atol=1e-12)


def test_the_kernel_reports_the_exact_reference_rate_and_acceleration():
    s = load_scenario(
        "case2",
        [
            "duration=0.5",
            "reference.amplitude=0",
            "reference.steps={times: [0.1], values: [0.4], transition: 0.3}",
        ],
    )
    loop = ClosedLoop.from_scenario(s, L)
    state = loop.reset()
    traj = loop.step(state, 400, record=True)[0]
    t = traj[:, kernel.SIG.t]
    np.testing.assert_allclose(
        traj[:, kernel.SIG.ydot_ref], s.reference.derivative(t, 1), atol=1e-12
    )
    np.testing.assert_allclose(
        traj[:, kernel.SIG.yddot_ref], s.reference.derivative(t, 2), atol=1e-12
    )


@pytest.mark.parametrize("name", FAMILIES)
def test_every_family_loads_and_draws_reproducibly(name):
    d = load_distribution(name)
    a = d.sample(np.random.default_rng(3))
    b = d.sample(np.random.default_rng(3))
    assert a == b
    assert name == "family_ood" or not a.is_sine


def test_a_mixture_draws_its_families_by_weight(tmp_path):
    path = tmp_path / "mix.yaml"
    path.write_text(
        "families:\n  - {distribution: test, weight: 3}\n  - {distribution: family_steps, weight: 1}\n"
    )
    d = load_distribution(path)
    rng = np.random.default_rng(0)
    draws = [d.sample(rng) for _ in range(400)]
    steps = sum(s.reference.steps is not None for s in draws)
    assert 70 < steps < 130  # expected 100


@pytest.mark.parametrize(
    ("override", "field"),
    [
        (
            "reference.steps={times: [1.0], values: [0.5], transition: 0.0}",
            "reference.steps.transition",
        ),
        ("reference.steps={times: [1.0, 2.0], values: [0.5]}", "reference.steps.values"),
        ("disturbance.noise={rms: 0.5, bandwidth_hz: 900}", "disturbance.noise.bandwidth_hz"),
        ("disturbance.pulse={amplitude: 1, shape: square}", "disturbance.pulse.shape"),
        ("reference.chirp={amplitude: 1, f1_hz: 600}", "reference.chirp.f1_hz"),
        ("drift={kind: ramp, K_N_end: -1}", "drift.K_N_end"),
        (
            "reference.multisine={lines: [{amplitude: 1, freq_hz: 1, width: 2}]}",
            "reference.multisine.lines[0].width",
        ),
    ],
)
def test_bad_signal_sections_name_the_field(override, field):
    with pytest.raises(ConfigError) as info:
        load_scenario("case2", [override])
    assert info.value.field == field
