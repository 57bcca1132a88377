"""Scenario loading and validation: the paper's Cases I/II, overrides, and bad keys/values."""

import dataclasses
import math

import numpy as np
import pytest

from dob_env.config import from_dict, to_dict
from dob_env.errors import ConfigError, DobEnvError
from dob_env.model.disturbance import paper_exo_system
from dob_env.model.signals import DisturbanceConfig, ReferenceConfig, SensorConfig, quantize
from dob_env.sim.scenarios import SCENARIO_DIR, BacklashConfig, Scenario, load_scenario


def test_case1_is_the_paper_case_without_backlash():
    s = load_scenario(SCENARIO_DIR / "case1.yaml")
    assert s.backlash_operator() is None
    assert s.plant.K_N == 1.0 and s.plant.K_N_nominal == 1.0
    assert (s.plant.m, s.plant.l, s.plant.b, s.plant.k, s.plant.g) == (0.25, 0.5, 0.001, 0.1, 9.81)
    assert s.reference.amplitude == pytest.approx(math.pi / 3, rel=1e-15)
    assert s.reference.freq_hz == 0.75
    assert s.disturbance.amplitude == 1.0 and s.disturbance.omega == pytest.approx(10 * math.pi)
    assert s.sensor == SensorConfig()
    assert s.controller.num == (12.5, 5.0) and s.controller.den == (0.25, 1.0)


def test_case2_has_symmetric_backlash_with_the_plant_slope():
    s = load_scenario("case2")
    op = s.backlash_operator()
    assert op is not None
    assert (op.delta1, op.delta2) == (0.15, -0.15)
    assert op.slope_up == op.slope_down == s.plant.K_N == 0.75


def test_exo_system_loads_from_a_list_of_mode_mappings():
    s = load_scenario("case1")
    ref = paper_exo_system()
    np.testing.assert_array_equal(s.exo.A, ref.A)
    np.testing.assert_array_equal(s.exo.C, ref.C)


def test_override_of_the_plant_slope_moves_a_default_backlash_slope():
    s = load_scenario("case2", ["plant.K_N=1.4"])
    assert s.plant.K_N == 1.4
    assert s.backlash_operator().slope_up == 1.4


def test_override_sets_nested_and_top_level_keys():
    s = load_scenario("case1", ["duration=2.0", "sensor.delay_steps=3", "backlash.enabled=true"])
    assert s.duration == 2.0 and s.n_steps == 2000
    assert s.sensor.delay_steps == 3
    assert s.backlash_operator() is not None


def test_dict_round_trip_reproduces_the_scenario():
    s = load_scenario("case2")
    assert from_dict(Scenario, to_dict(s)) == s


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("plant.mass=1.0", "plant.mass"),
        ("backlash.width=0.3", "backlash.width"),
        ("sensor.offset=0.1", "sensor.offset"),
        ("reference.steps.width=0.1", "reference.steps.width"),
        ("reference.omega=3.0", "reference.omega"),
        ("horizon=3.0", "horizon"),
    ],
)
def test_unknown_keys_are_rejected_by_name(override, field):
    with pytest.raises(ConfigError) as info:
        load_scenario("case1", [override])
    assert info.value.field == field


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("plant.m=-1.0", "plant.m"),
        ("backlash.delta1=-0.3", "backlash.delta1"),
        ("backlash.slope_up=0.0", "backlash.slope_up"),
        ("disturbance.damping=-0.5", "disturbance.damping"),
        ("disturbance.freq_hz=-1.0", "disturbance.freq_hz"),
        ("reference.amplitude=.nan", "reference.amplitude"),
        ("sensor.noise_std=-0.01", "sensor.noise_std"),
        ("sensor.quantization=-0.001", "sensor.quantization"),
        ("sensor.delay_steps=1.5", "sensor.delay_steps"),
        ("sensor.delay_steps=-1", "sensor.delay_steps"),
        ("duration=0.0", "duration"),
        ("duration=1.0005", "duration"),
        ("dt=20.0", "dt"),
        ("theta_limit=0.0", "theta_limit"),
        ("controller.num=[1.0, 2.0, 3.0]", "controller.num"),
        ("backlash.enabled=3", "backlash.enabled"),
    ],
)
def test_bad_values_are_rejected_by_name(override, field):
    with pytest.raises(DobEnvError) as info:
        load_scenario("case1", [override])
    assert info.value.field == field


def test_missing_scenario_file_is_a_config_error():
    with pytest.raises(ConfigError, match=r"cannot read"):
        load_scenario("no-such-scenario")


def test_disturbance_damping_is_an_exponential_decay_rate():
    d = DisturbanceConfig(amplitude=2.0, freq_hz=5.0, damping=0.7, phase=0.3)
    t = np.linspace(0.0, 2.0, 101)
    # one period later the sinusoid repeats and the envelope has shrunk by exp(-sigma T)
    np.testing.assert_allclose(d(t + 0.2), d(t) * math.exp(-0.7 * 0.2), rtol=1e-12, atol=1e-15)
    assert d(0.0) == pytest.approx(2.0 * math.sin(0.3))


def test_reference_is_a_phase_shifted_sinusoid():
    r = ReferenceConfig(amplitude=1.5, freq_hz=0.75, phase=0.4)
    assert r(1.0 / 3.0) == pytest.approx(1.5 * math.sin(0.5 * math.pi + 0.4))


def test_quantize_rounds_to_the_nearest_multiple_and_zero_switches_it_off():
    x = np.array([-0.26, -0.24, 0.0, 0.049, 0.051, 0.25])
    np.testing.assert_allclose(quantize(x, 0.1), [-0.3, -0.2, 0.0, 0.0, 0.1, 0.3])
    assert quantize(0.123456, 0.0) == 0.123456
    step = 2 * math.pi / 4096
    y = quantize(np.linspace(-1, 1, 1001), step)
    np.testing.assert_allclose(y / step, np.round(y / step), atol=1e-9)
    assert np.max(np.abs(y - np.linspace(-1, 1, 1001))) <= step / 2 + 1e-15


def test_without_disturbance_only_zeroes_the_amplitude():
    s = load_scenario("case2")
    s0 = s.without_disturbance()
    assert s0.disturbance.amplitude == 0.0
    assert dataclasses.replace(s0, disturbance=s.disturbance) == s


def test_backlash_section_defaults_to_plant_slope_per_branch():
    op = BacklashConfig(enabled=True, slope_up=0.5).operator(0.9)
    assert (op.slope_up, op.slope_down) == (0.5, 0.9)


_CROSSING = {
    # two load steps whose time ranges cross: each end is valid, (2.4, 2.1) is not
    "steps": (
        "base: case2\noverrides:\n  duration: 4.0\n  disturbance:\n    amplitude: 0.0\n"
        "    steps: {times: [1.4, 2.6], values: [0.5, -0.3], transition: 0.0}\n"
        "uniform:\n  disturbance.steps.times.0: [1.0, {hi0}]\n"
        "  disturbance.steps.times.1: [2.0, 3.4]\n",
        "uniform.disturbance.steps.times.0",
    ),
    # a slope range and a drift amplitude: K_N - |amplitude| crosses zero inside
    "drift": (
        "base: case2\noverrides:\n  duration: 4.0\n"
        "  drift: {kind: sine, amplitude: 0.1, period: 2.0}\n"
        "uniform:\n  plant.K_N: [0.25, 1.75]\n  drift.amplitude: [0.1, {hi0}]\n",
        "uniform.plant.K_N",
    ),
}


@pytest.mark.parametrize("case", sorted(_CROSSING))
def test_ranges_valid_at_their_ends_but_not_together_are_refused_at_load(tmp_path, case, capsys):
    from dob_env.sim.randomization import load_distribution
    from train.cli import main

    text, field = _CROSSING[case]
    bad, good = tmp_path / "bad.yaml", tmp_path / "good.yaml"
    bad.write_text(text.replace("{hi0}", "2.5" if case == "steps" else "0.5"))
    good.write_text(text.replace("{hi0}", "1.9" if case == "steps" else "0.2"))
    with pytest.raises(ConfigError, match="valid at their ends but not together") as err:
        load_distribution(bad)
    assert err.value.field == field
    # before: dob evaluate ran 20 episodes and failed at 100; now both fail at once
    for episodes in ("20", "100"):
        argv = ["evaluate", "--agent", "dob", "--scenario", str(bad), "--episodes", episodes]
        assert main([*argv, "--no-progress"]) == 2
        line = capsys.readouterr().err
        assert line.count("\n") == 1 and line.startswith(f"dob evaluate: error: {field}: ")
    # the same ranges without the crossing load, and every draw of them is a valid scenario
    dist = load_distribution(good)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        dist.sample(rng)
    # and the refused ranges do hold invalid draws inside: a point of both ranges
    inside = {
        "steps": {"disturbance.steps.times.0": 2.4, "disturbance.steps.times.1": 2.1},
        "drift": {"plant.K_N": 0.3, "drift.amplitude": 0.45},
    }[case]
    with pytest.raises(ConfigError):
        dist.base.with_overrides(inside)
