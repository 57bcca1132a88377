"""The guard of a learned correction: its gate, its limits (base and policy), its config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.classical import TwoDofAgent
from agents.guard import GuardConfig, GuardedAgent, load_guard_config
from agents.linear import LinearFeedbackAgent
from dob_env.errors import ConfigError
from dob_env.sim.randomization import load_scenario_or_distribution
from train.evaluation.evaluate import episode_metrics, run_seeds

INNER = LinearFeedbackAgent({"tracking_error": 6.0}, base="two-dof", action_scale=5.0)
DIM = 11


def _obs(errors) -> np.ndarray:
    """Observations whose tracking-error entry (scale 0.1 rad) holds ``errors`` [rad]."""
    o = np.zeros((len(errors), DIM), np.float32)
    o[:, 0] = np.asarray(errors) / 0.1
    return o


def test_the_gate_is_the_running_rms_over_e0_capped_at_one():
    agent = GuardedAgent(INNER, e0=0.01, tau=0.5, control_dt=0.01)
    alpha = math.exp(-0.01 / 0.5)
    errors = [0.002, -0.03, 0.004, 0.0, 0.05]
    state, ref = None, 0.0
    for k, e in enumerate(errors):
        a, state = agent.predict(_obs([e]), state, np.array([k == 0]))
        ref = alpha * ref + (1 - alpha) * float(np.float32(e / 0.1)) ** 2 * 0.01
        g = min(1.0, math.sqrt(ref) / 0.01)
        inner, _ = INNER.predict(_obs([e]))
        assert state[0] == pytest.approx(ref, rel=1e-12)
        assert a[0, 0] == pytest.approx(float(inner[0, 0]) * g, rel=1e-6)


def test_episode_start_clears_the_guard_of_that_env_only():
    agent = GuardedAgent(INNER, e0=0.01)
    _, state = agent.predict(_obs([0.05, 0.05]))
    _, again = agent.predict(_obs([0.0, 0.0]), state, np.array([True, False]))
    assert again[0] == 0.0 and again[1] == pytest.approx(agent.alpha * state[1])


def test_a_huge_e0_is_the_base_and_a_tiny_one_the_policy():
    src = load_scenario_or_distribution("test")

    def rms(agent):
        return episode_metrics(run_seeds([agent], src, 3, 0)[0], 1.0)["rms_e_settled"]

    base, policy = rms(TwoDofAgent()), rms(INNER)
    # a 1e-11 N m correction still flips a few quantization steps of the encoder: 1e-4
    assert np.allclose(rms(GuardedAgent(INNER, e0=1e9)), base, rtol=1e-4)
    assert np.allclose(rms(GuardedAgent(INNER, e0=1e-12)), policy, rtol=1e-6)
    assert not np.allclose(base, policy, rtol=1e-2)  # the two limits differ


def test_bad_guard_settings_name_their_field(tmp_path):
    with pytest.raises(ConfigError, match="e0"):
        GuardConfig(inner="residual", e0=-1.0)
    path = tmp_path / "guard.yaml"
    path.write_text("inner: residual\ne0: 0.006\nmargin: 2\n")
    with pytest.raises(ConfigError, match="margin"):
        load_guard_config(path)
    with pytest.raises(ConfigError, match="inner"):
        GuardedAgent(_Gain({"tracking_error": 1.0}), 0.1)


class _Gain(LinearFeedbackAgent):
    kind = "gain"
