"""``dob train`` checkpoints and ``--resume``: a run killed (SIGKILL) after a checkpoint and
resumed ends bit-identical to an uninterrupted run of the same seed (PPO and SAC), and a
checkpoint interrupted while being written leaves the previous one usable.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from agents.config import load_agent_config
from dob_env.envs import RESIDUAL_ID
from train.cli import main
from train.training import checkpoint as ckpt
from train.training.run import resume, train

ROOT = Path(__file__).resolve().parents[1]

PPO = {
    "dob": {
        "name": "tiny_ppo",
        "algo": "ppo",
        "seed": 3,
        "env_kwargs": {"scenario": "train", "base": "two-dof"},
        "eval": {"episodes": 2, "every": 1024},
        "checkpoint_every": 1024,
    },
    RESIDUAL_ID: {
        "n_envs": 4,
        "n_timesteps": 4096,
        "normalize": {"norm_obs": True, "norm_reward": True},
        "frame_stack": 2,  # VecFrameStack's stack is part of the env state too
        "n_steps": 128,
        "batch_size": 256,
        "n_epochs": 2,
        "gamma": 0.98,
        "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -1.0},
    },
}

SAC = {
    "dob": {
        "name": "tiny_sac",
        "algo": "sac",
        "seed": 5,
        "env_kwargs": {"scenario": "train", "base": "two-dof"},
        "eval": {"episodes": 2, "every": 300},
        "checkpoint_every": 200,
    },
    RESIDUAL_ID: {
        "n_envs": 2,
        "n_timesteps": 800,
        "normalize": {"norm_obs": True, "norm_reward": True},
        "learning_starts": 100,
        "buffer_size": 2000,
        "batch_size": 32,
        "gamma": 0.98,
        "policy_kwargs": {"net_arch": [16, 16]},
    },
}


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / f"{data['dob']['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _tensors(run: Path) -> dict:
    """Every tensor of the final model: parameters, optimizer states, SAC's log_ent_coef."""
    from stable_baselines3.common.save_util import load_from_zip_file

    _, params, variables = load_from_zip_file(run / "model.zip")
    out = {}

    def walk(prefix, value):
        if isinstance(value, torch.Tensor):
            out[prefix] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(value, list | tuple):
            for i, v in enumerate(value):
                walk(f"{prefix}[{i}]", v)

    walk("params", params)
    walk("variables", variables or {})
    return out


def _kill_after_checkpoint(config: Path, out: Path) -> None:
    """Start ``dob train`` in a subprocess; SIGKILL it once it has written a checkpoint."""
    cmd = ["train", "--config", str(config), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "train.cli", *cmd],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    latest = out / ckpt.CHECKPOINTS / ckpt.LATEST
    deadline = time.monotonic() + 180
    try:
        while not latest.exists():
            if proc.poll() is not None:
                raise AssertionError(f"dob train ended first: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                raise AssertionError("no checkpoint within 180 s")
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "result.json").exists(), "the run finished before the kill"


def _assert_identical(a: Path, b: Path) -> None:
    ta, tb = _tensors(a), _tensors(b)
    assert ta.keys() == tb.keys() and ta
    different = [k for k in ta if not torch.equal(ta[k], tb[k])]
    assert not different, different[:5]
    ra, rb = (json.loads((p / "result.json").read_text()) for p in (a, b))
    assert ra["timesteps"] == rb["timesteps"]
    assert ra["best_rms_e_settled"] == rb["best_rms_e_settled"]
    assert ra["best_step"] == rb["best_step"]
    ea, eb = ((p / "evaluations.csv").read_text().splitlines() for p in (a, b))
    strip = lambda lines: [",".join(x.split(",")[:1] + x.split(",")[2:]) for x in lines]  # noqa: E731
    assert strip(ea) == strip(eb)  # all but the seconds column


@pytest.mark.parametrize(
    "spec", [PPO, pytest.param(SAC, marks=pytest.mark.slow)], ids=["ppo", "sac"]
)
def test_killed_and_resumed_run_is_bit_identical(tmp_path, spec):
    config = _write(tmp_path, spec)
    cfg = load_agent_config(config)
    train(cfg, tmp_path / "uninterrupted", progress=False)
    _kill_after_checkpoint(config, tmp_path / "killed")
    step = json.loads((tmp_path / "killed" / "checkpoints" / "latest.json").read_text())["step"]
    assert 0 < step < cfg.n_timesteps
    assert main(["train", "--resume", str(tmp_path / "killed"), "--no-progress"]) == 0
    _assert_identical(tmp_path / "uninterrupted", tmp_path / "killed")
    # the run folder keeps the last two checkpoints (dob.keep_checkpoints), the newest latest
    kept = ckpt.checkpoint_folders(tmp_path / "killed")
    last = json.loads((tmp_path / "killed" / "checkpoints" / "latest.json").read_text())["step"]
    every = spec["dob"]["checkpoint_every"]
    assert [p.name for p in kept] == [f"step_{last}", f"step_{last - every}"]
    assert all(ckpt.verify_checkpoint(p) is None for p in kept)
    assert not (tmp_path / "killed" / ".dob.lock").exists()  # released (the stale one too)


def test_checkpoint_interrupted_while_written_keeps_the_previous_one(tmp_path, monkeypatch):
    spec = {**PPO, RESIDUAL_ID: {**PPO[RESIDUAL_ID], "n_timesteps": 2560}}
    spec["dob"] = {**PPO["dob"], "checkpoint_every": 512, "eval": {"episodes": 2, "every": 0}}
    config = _write(tmp_path, spec)
    cfg = load_agent_config(config)
    train(cfg, tmp_path / "uninterrupted", progress=False)

    real = ckpt._env_state
    calls = []

    def dies_on_second_write(env):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as a kill would stop it: mid-checkpoint
        return real(env)

    monkeypatch.setattr(ckpt, "_env_state", dies_on_second_write)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, run, progress=False)
    monkeypatch.setattr(ckpt, "_env_state", real)
    latest = ckpt.latest_checkpoint(run)
    assert latest is not None and latest.name == "step_512"
    leftovers = [p.name for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp")]
    assert leftovers  # the half-written one, never named latest
    resume(run, progress=False)
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp")]
    _assert_identical(tmp_path / "uninterrupted", run)


def test_checkpoint_every_zero_writes_none_and_resume_starts_again(tmp_path):
    spec = {**PPO, RESIDUAL_ID: {**PPO[RESIDUAL_ID], "n_timesteps": 512}}
    spec["dob"] = {**PPO["dob"], "eval": {"episodes": 2, "every": 0}}
    config = _write(tmp_path, spec)
    run = tmp_path / "run"
    args = ["--config", str(config), "--out", str(run), "--checkpoint-every", "0"]
    rc = main(["train", *args, "--no-progress"])
    assert rc == 0 and not (run / "checkpoints").exists()
    assert yaml.safe_load((run / "config.yml").read_text())["dob"]["checkpoint_every"] == 0
    # a run killed before its first checkpoint: --resume trains it again from step 0
    (run / "result.json").unlink()
    (run / "model.zip").unlink()
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert (run / "model.zip").is_file() and (run / "result.json").is_file()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--seed", "1"], "--seed: not with --resume"),
        (["--total-timesteps", "10"], "--total-timesteps: not with --resume"),
    ],
)
def test_resume_flags_rejected(tmp_path, capsys, extra, message):
    assert main(["train", "--resume", str(tmp_path), *extra]) == 2
    assert message in capsys.readouterr().err


def test_resume_needs_an_unfinished_run_folder(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path / "nothing")]) == 2
    assert "not a dob train run folder" in capsys.readouterr().err
    (tmp_path / "config.yml").write_text("dob: {}\n")
    (tmp_path / "result.json").write_text("{}\n")
    assert main(["train", "--resume", str(tmp_path)]) == 2
    assert "has finished" in capsys.readouterr().err


def test_config_and_resume_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--config", "residual", "--resume", "somewhere"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_checkpoint_every_validated(tmp_path):
    from dob_env.errors import ConfigError

    spec = {**PPO, "dob": {**PPO["dob"], "checkpoint_every": -1}}
    with pytest.raises(ConfigError, match=r"dob\.checkpoint_every"):
        load_agent_config(_write(tmp_path, spec))
