"""The shipped MLP ``residual`` agent runs on the strongest classical row's loop.

Its env (``configs/agents/residual.yaml``, and the config each shipped seed was trained
with) driven by a zero correction must be ``two-dof:im+lat:asrun`` itself: the same
trajectory, sample for sample, on the same draws and sensor-noise seeds in one run. The
reward's arguments (action costs, the log tracking term) may differ, the loop may not.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents import load_agent
from agents.classical import ZeroResidualAgent
from agents.config import load_agent_config
from agents.registry import BASES, learned_seeds
from train.evaluation.evaluate import run_episodes

STAR = "two-dof:im+lat:asrun"


class _ZeroOnLoop(ZeroResidualAgent):
    """A zero correction on the loop a training config describes."""

    def __init__(self, env_kwargs: dict[str, Any]) -> None:
        super().__init__(name="zero on residual's loop")
        self._kwargs = {k: v for k, v in env_kwargs.items() if k != "scenario"}

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._kwargs)


def _config_kwargs() -> dict[str, Any]:
    return dict(load_agent_config("residual").agent.env_kwargs)


def _shipped_kwargs() -> dict[str, Any]:
    runs = learned_seeds("residual")
    assert runs, "no shipped residual seed"
    return dict(load_agent_config(runs[0] / "config.yml").agent.env_kwargs)


def test_the_residual_agents_base_is_the_strongest_classical_row():
    assert BASES["residual"] == STAR


@pytest.mark.parametrize("kwargs", [_config_kwargs, _shipped_kwargs], ids=["config", "shipped"])
def test_a_zero_correction_on_residuals_env_is_the_star_agent(kwargs):
    star = load_agent(STAR)
    zero = _ZeroOnLoop(kwargs())
    assert zero.env_kwargs != star.env_kwargs  # the reward's arguments differ, not the loop
    for scenario in ("test", "case2"):
        want = run_episodes(star, scenario, 3 if scenario == "test" else 1, seed=7)
        got = run_episodes(zero, scenario, 3 if scenario == "test" else 1, seed=7)
        assert not want.diverged.any()
        np.testing.assert_array_equal(got.e, want.e)
        np.testing.assert_array_equal(got.action, want.action)
        np.testing.assert_array_equal(got.n_valid, want.n_valid)


def test_every_shipped_seed_of_residual_was_trained_on_one_loop():
    loops = [
        load_agent_config(r / "config.yml").agent.env_kwargs for r in learned_seeds("residual")
    ]
    assert len(loops) >= 10
    assert all(loop == _config_kwargs() for loop in loops)
