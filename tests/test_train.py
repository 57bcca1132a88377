"""``dob train``: config validation, the run folder, determinism, loading the trained agent."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents import load_run
from agents.config import load_agent_config, parse_config
from dob_env.errors import ConfigError
from train.training.run import train

ROOT = Path(__file__).resolve().parents[1]


def _tiny(seed: int = 0, **changes):
    cfg = load_agent_config("residual").replace(seed=seed, n_timesteps=1024, n_envs=4)
    agent = cfg.agent
    import dataclasses

    ev = dataclasses.replace(agent.eval, episodes=2, every=0)
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(agent, eval=ev))
    hp = {**cfg.hyperparams, "n_steps": 128, "batch_size": 128, "n_epochs": 2}
    return dataclasses.replace(cfg, hyperparams=hp, **changes)


def test_shipped_configs_load():
    cfg = load_agent_config("residual")
    assert cfg.env_id == "dob_env/BacklashPendulumResidual-v1"
    assert cfg.agent.env_kwargs["base"] == "two-dof"
    assert cfg.agent.env_kwargs["controller"] == "im_schedule_asrun"  # the strongest row's gains
    assert cfg.to_yaml_dict()["dob"]["name"] == "residual"


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["dob"].update(algo="dqn"), "dob.algo"),
        (lambda d: d["dob"].update(colour=1), "dob.colour"),
        (lambda d: d[next(k for k in d if "/" in k)].update(n_stepz=3), "n_stepz"),
        (
            lambda d: d[next(k for k in d if "/" in k)].update(policy_kwargs="dict(net_arch=[8])"),
            "policy_kwargs",
        ),
        (lambda d: d[next(k for k in d if "/" in k)].update(n_envs=0), "n_envs"),
        (lambda d: d.update(extra={}), "extra"),
        (lambda d: d.pop("dob"), "dob"),
    ],
    ids=["algo", "dob-key", "hyperparam", "string-policy-kwargs", "n_envs", "top-key", "no-dob"],
)
def test_bad_configs_raise_config_error_naming_the_key(mutate, field):
    data = yaml.safe_load((ROOT / "configs/agents/residual.yaml").read_text())
    mutate(data)
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert field in err.value.field


def test_same_seed_trains_identical_parameters_and_another_seed_differs(tmp_path):
    import torch

    results = []
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train(_tiny(seed), tmp_path / name, progress=False)
        results.append(load_run(tmp_path / name, trust=True, model_file="model.zip"))
    sa, sb, sc = (r.model.policy.state_dict() for r in results)
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_run_folder_holds_config_command_model_statistics_and_evaluations(tmp_path):
    out = tmp_path / "run"
    result = train(_tiny(), out, progress=False, command="dob train --config residual")
    names = {p.name for p in out.iterdir()}
    assert {
        "config.yml",
        "command.txt",
        "model.zip",
        "best_model.zip",
        "obs_norm.npz",
        "vecnormalize.pkl",
        "evaluations.csv",
        "result.json",
        "tb",
    } <= names
    assert result.timesteps >= 1024 and np.isfinite(result.best_rms_e_settled)
    # the resolved config re-loads as a config (dob train --config <out>/config.yml)
    again = load_agent_config(out / "config.yml")
    assert again.n_timesteps == 1024 and again.agent.env_kwargs["base"] == "two-dof"
    agent = load_run(out, trust=True)
    a, _ = agent.predict(np.zeros((3, 11), np.float32))
    assert a.shape == (3, 1) and np.all(np.abs(a) <= 1.0)
    assert agent.env_kwargs["base"] == "two-dof" and "scenario" not in agent.env_kwargs
    with pytest.raises(ConfigError, match="already holds"):
        train(_tiny(), out, progress=False)


def test_dob_train_cli_trains_and_rejects_bad_input_in_one_line(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    data = yaml.safe_load((ROOT / "configs/agents/residual.yaml").read_text())
    env = next(k for k in data if "/" in k)
    data[env].update(n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    data["dob"]["eval"].update(episodes=1, every=0)
    cfg.write_text(yaml.safe_dump(data))
    cmd = [sys.executable, "-m", "train.cli", "train", "--config", str(cfg)]
    ok = subprocess.run(
        [*cmd, "--total-timesteps", "256", "--out", str(tmp_path / "r"), "--no-progress"],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert "best held-out settled RMS e" in ok.stdout
    data[env]["learning_rat"] = 1e-3
    cfg.write_text(yaml.safe_dump(data))
    bad = subprocess.run([*cmd, "--out", str(tmp_path / "s")], capture_output=True, text=True)
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and "learning_rat" in bad.stderr


def test_recurrent_ppo_trains_and_its_agent_carries_the_lstm_state(tmp_path):
    pytest.importorskip("sb3_contrib")
    import dataclasses

    cfg = load_agent_config("residual_lstm").replace(n_timesteps=256, n_envs=2)
    ev = dataclasses.replace(cfg.agent.eval, episodes=1, every=0)
    cfg = dataclasses.replace(
        cfg,
        agent=dataclasses.replace(cfg.agent, eval=ev),
        hyperparams={**cfg.hyperparams, "n_steps": 64, "batch_size": 64, "n_epochs": 1},
    )
    train(cfg, tmp_path / "r", progress=False)
    agent = load_run(tmp_path / "r", trust=True)
    assert agent.recurrent
    obs = np.zeros((3, 11), np.float32)
    start, go_on = np.ones(3, bool), np.zeros(3, bool)
    a_fresh, state = agent.predict(obs, None, start)
    assert a_fresh.shape == (3, 1) and state is not None
    # the memory matters: the same observation after another history gives another action
    _, after_ones = agent.predict(obs + 1.0, None, start)
    a_after_ones, _ = agent.predict(obs, after_ones, go_on)
    _, after_zeros = agent.predict(obs, None, start)
    a_after_zeros, _ = agent.predict(obs, after_zeros, go_on)
    assert not np.allclose(a_after_ones, a_after_zeros)
    # and episode_start clears it: a new episode acts as a fresh start
    a_restart, _ = agent.predict(obs, after_ones, start)
    np.testing.assert_allclose(a_restart, a_fresh, rtol=1e-6)


def test_a_first_reset_that_fails_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    # a draw that the distribution's load-time checks let through and a reset refuses
    import inspect

    from dob_env.sim.randomization import ScenarioDistribution

    sample = ScenarioDistribution.sample

    def bad_draw(self, rng):
        if any(frame.function == "reset" for frame in inspect.stack()):
            raise ConfigError("steps.times", "must be >= 0 and increasing, got [2.4, 2.1]")
        return sample(self, rng)  # the env's own check of its source at construction

    monkeypatch.setattr(ScenarioDistribution, "sample", bad_draw)
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match="first reset") as err:
        train(_tiny(), out, progress=False)
    assert err.value.field == "steps.times"
    assert not out.exists()  # no command.txt, config.yml or tb/ to block the next --out
    monkeypatch.undo()
    assert train(_tiny(), out, progress=False).timesteps >= 1024  # the same --out, now fine
