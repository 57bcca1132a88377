"""The bench's per-process caches change no number: YAML parsed once per text, and the
robust metrics of a gain computed once per exact gain and loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

import train.evaluation.evaluate as ev
from agents.registry import load_agent_seeds
from dob_env.config import read_yaml
from dob_env.errors import ConfigError
from dob_env.sim.randomization import load_scenario_or_distribution


def test_a_yaml_file_is_parsed_again_when_its_text_changes(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("a: 1\nb: [1, 2]\n")
    assert read_yaml(path) == {"a": 1, "b": [1, 2]}
    path.write_text("a: 2\nb: [1, 2]\n")  # same size, maybe the same mtime: the text decides
    assert read_yaml(path) == {"a": 2, "b": [1, 2]}
    path.unlink()
    with pytest.raises(ConfigError, match=r"c\.yaml"):  # still an error, whatever was parsed
        read_yaml(path)


def test_read_yaml_returns_a_copy_the_caller_may_change(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("a: {b: [1, 2]}\n")
    first = read_yaml(path)
    first["a"]["b"].append(3)
    assert read_yaml(path) == {"a": {"b": [1, 2]}}


def test_robust_metrics_from_the_memo_are_a_fresh_computation_and_skip_it(monkeypatch):
    agent = load_agent_seeds("two-dof:im")  # a gain schedule: one gain per draw
    batches = ev.run_seeds(agent, load_scenario_or_distribution("test"), 3, 0)
    assert len({np.asarray(L).tobytes() for L in batches[0].gains}) == 3
    ev._GAIN_METRICS.clear()
    fresh = ev.robust_metrics(agent[0], batches)
    calls = []
    real = ev.evaluate_gain
    monkeypatch.setattr(ev, "evaluate_gain", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = ev.robust_metrics(agent[0], batches)
    assert calls == []  # every gain from the memo
    assert json.dumps(again) == json.dumps(fresh)
    ev._GAIN_METRICS.clear()
    assert json.dumps(ev.robust_metrics(agent[0], batches)) == json.dumps(fresh)
    assert len(calls) == 3
