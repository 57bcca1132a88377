""" "Classical" is an attribute of the agent (``Agent.classical``), not a list of names: the
registry's classical rows, a plugin's declaration and the bench's classical rows follow it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_bench_headline import synthetic

from agents.base import Agent
from agents.classical import TwoDofAgent, ZeroResidualAgent
from agents.gain import FixedGainAgent, GainAgent
from agents.guard import GuardedAgent
from agents.learned import SB3Agent
from agents.linear import LinearFeedbackAgent
from agents.onnx_agent import OnnxAgent
from agents.plugin import PluginAgent
from agents.registry import (
    CLASSICAL_ROWS,
    DOB_VARIANTS,
    GAIN_AGENTS,
    LEARNED,
    NAMES,
    agent_kind,
    load_agent,
)
from dob_env.errors import ConfigError
from train.bench.headline import headline, verdict_rows
from train.bench.summary import strongest_classical


class _Zero:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 1), np.float32), state


class _ClassicalZero(_Zero):
    classical = True


def test_the_classical_rows_are_the_agents_that_say_they_are_classical():
    loaded = {
        n: load_agent(n) for n in (*DOB_VARIANTS, *NAMES) if n not in (*LEARNED, *GAIN_AGENTS)
    }
    assert CLASSICAL_ROWS == tuple(n for n, a in loaded.items() if a.classical)
    assert {"dob", "two-dof", "two-dof:im+lat:asrun", *DOB_VARIANTS} <= set(CLASSICAL_ROWS)
    assert all(agent_kind(n) == "classical" for n in CLASSICAL_ROWS)
    assert ZeroResidualAgent.classical and TwoDofAgent.classical
    for cls in (Agent, SB3Agent, GainAgent, FixedGainAgent, OnnxAgent, GuardedAgent):
        assert cls.classical is False, cls.__name__
    assert LinearFeedbackAgent.classical is False


def test_a_plugin_is_not_classical_unless_it_says_so():
    assert PluginAgent("m:Zero", _Zero()).classical is False
    assert PluginAgent("m:ClassicalZero", _ClassicalZero()).classical is True


def test_the_kind_dob_agents_prints_is_the_kind_its_agent_has():
    """``agent_kind`` reads the registry without loading a shipped agent; every agent it can
    load without SB3 (the classical rows and the tuned gain files) says the same."""
    for n in (*CLASSICAL_ROWS, "cmaes", "cmaes:constrained"):
        assert load_agent(n).listed_kind == agent_kind(n), n
    assert {agent_kind(n) for n in LEARNED} == {"learned", "gain"}
    with pytest.raises(ConfigError, match="agent"):
        agent_kind("no-such-agent")


def test_a_plugin_is_listed_as_learned_unless_it_says_it_is_classical():
    assert PluginAgent("m:Zero", _Zero()).listed_kind == "learned"
    assert PluginAgent("m:ClassicalZero", _ClassicalZero()).listed_kind == "classical"


def test_the_bench_reads_classical_from_its_agents_not_from_their_names():
    res = synthetic()
    assert res.classical is None  # a result built without its agents: the registry's names
    h = headline(res)
    assert h["strongest"] == "two-dof:im" and "two-dof:im" not in h["vs_strongest"]
    # the same rows, with two-dof:im loaded as an agent that is not classical
    other = dataclasses.replace(res, classical=frozenset(CLASSICAL_ROWS) - {"two-dof:im"})
    assert strongest_classical(other) != "two-dof:im"
    kinds = {r["agent"]["name"]: r["kind"] for r in verdict_rows(other)}
    assert kinds["two-dof:im"] != "classical" and kinds["two-dof"] == "classical"
    assert "two-dof:im" in headline(other)["vs_strongest"] or headline(other)["strongest"] is None
    # and a residual agent that says it is classical is a classical row
    mine = dataclasses.replace(res, classical=frozenset(CLASSICAL_ROWS) | {"residual"})
    kinds = {r["agent"]["name"]: r["kind"] for r in verdict_rows(mine)}
    assert kinds["residual"] == "classical"
    assert "residual" not in headline(mine)["vs_strongest"]
