"""Run folders are owned and nothing in them is lost: a lock per run folder (a second
``dob train`` on it fails at once, a killed run's stale lock is reported and taken over),
checkpoints verified against their manifest before ``--resume`` (a damaged newest one is
passed over in one line, none whole is one line and exit 2), and the training episodes'
statistics in TensorBoard with a learning curve in the folder.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from agents.config import load_agent_config
from dob_env.envs import RESIDUAL_ID
from dob_env.errors import ConfigError
from train.cli import main
from train.io.output_lock import LOCK_NAME, OutputLock
from train.training import checkpoint as ckpt
from train.training.run import train

ROOT = Path(__file__).resolve().parents[1]

#: PPO with checkpoints at 512, 1024 and 1536 of 2048 steps (the last two are kept).
SPEC = {
    "dob": {
        "name": "tiny_run",
        "algo": "ppo",
        "seed": 3,
        "env_kwargs": {"scenario": "train", "base": "two-dof"},
        "eval": {"episodes": 2, "every": 512},
        "checkpoint_every": 512,
    },
    RESIDUAL_ID: {
        "n_envs": 4,
        "n_timesteps": 2048,
        "normalize": {"norm_obs": True, "norm_reward": True},
        "n_steps": 128,
        "batch_size": 256,
        "n_epochs": 2,
        "gamma": 0.98,
        "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -1.0},
    },
}


def _config(tmp_path: Path, **section) -> Path:
    spec = {**SPEC, RESIDUAL_ID: {**SPEC[RESIDUAL_ID], **section}}
    path = tmp_path / "tiny_run.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# ---- the lock
def test_a_second_training_on_the_same_folder_fails_at_once_and_loses_nothing(tmp_path, capsys):
    config = _config(tmp_path, n_timesteps=1024)
    out = tmp_path / "run"
    argv = ["train", "--config", str(config), "--out", str(out), "--seed", "0", "--no-progress"]
    first = subprocess.Popen(
        [sys.executable, "-m", "train.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "config.yml").exists():  # written under the lock
            assert first.poll() is None, first.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "the first run never started"
            time.sleep(0.05)
        code = main(["train", "--config", str(config), "--out", str(out), "--seed", "1"])
        # refused while the first run holds the folder, not after waiting for it to end
        first_running = first.poll() is None
        err = capsys.readouterr().err
    finally:
        _, first_err = first.communicate(timeout=300)
    assert code == 2 and first_running
    assert err.count("\n") == 1 and f"is in use by pid {first.pid} on " in err, err
    assert first.returncode == 0, first_err[-2000:]
    # the first run's folder is its own, whole: its seed, its model, no lock left
    assert yaml.safe_load((out / "config.yml").read_text())["dob"]["seed"] == 0
    assert json.loads((out / "result.json").read_text())["timesteps"] == 1024
    assert (out / "model.zip").is_file() and not (out / LOCK_NAME).exists()


def test_a_lock_held_in_this_process_refuses_a_training_too(tmp_path):
    cfg = load_agent_config(_config(tmp_path))
    with OutputLock(tmp_path / "run"), pytest.raises(ConfigError, match="is in use by pid"):
        train(cfg, tmp_path / "run", progress=False)


def test_a_stale_lock_is_reported_and_taken_over(tmp_path, capsys):
    config = _config(tmp_path, n_timesteps=512, n_envs=2)
    out = tmp_path / "run"
    out.mkdir()
    pid = _dead_pid()
    record = {"pid": pid, "host": socket.gethostname(), "started": "earlier", "command": "x"}
    (out / LOCK_NAME).write_text(json.dumps(record) + "\n")
    assert main(["train", "--config", str(config), "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert f"took over the stale lock of pid {pid}" in err and "not running" in err
    assert err.count("\n") == 1 and not (out / LOCK_NAME).exists()


def test_a_lock_of_another_host_is_refused_naming_the_file_to_remove(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_NAME).write_text(json.dumps({"pid": 1, "host": "elsewhere"}) + "\n")
    with pytest.raises(ConfigError, match=r"pid 1 on elsewhere.*remove .*\.dob\.lock"):
        OutputLock(out).acquire()


# ---- checkpoints
def _tags(run: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for events in (run / "tb").rglob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    return tags


def _as_if_killed(run: Path) -> None:
    """What a run killed after its last checkpoint leaves: no result, a stale lock."""
    for name in ("result.json", "model.zip", "obs_norm.npz", "vecnormalize.pkl"):
        (run / name).unlink()
    record = {"pid": _dead_pid(), "host": socket.gethostname()}
    (run / LOCK_NAME).write_text(json.dumps(record) + "\n")


def _assert_identical(a: Path, b: Path) -> None:
    """Every tensor of the final models equal, and the same best score at the same step."""
    import torch
    from stable_baselines3.common.save_util import load_from_zip_file

    def same(x, y, where: str) -> None:
        if isinstance(x, torch.Tensor):
            assert torch.equal(x, y), where
        elif isinstance(x, dict):
            assert x.keys() == y.keys(), where
            for k in x:
                same(x[k], y[k], f"{where}.{k}")
        elif isinstance(x, list | tuple):
            assert len(x) == len(y), where
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                same(u, v, f"{where}[{i}]")
        else:
            assert x == y, where

    pa, pb = (load_from_zip_file(p / "model.zip")[1] for p in (a, b))
    same(pa, pb, "params")
    ra, rb = (json.loads((p / "result.json").read_text()) for p in (a, b))
    for key in ("timesteps", "best_rms_e_settled", "best_step"):
        assert ra[key] == rb[key], key


def test_a_damaged_newest_checkpoint_is_passed_over_in_one_line(tmp_path, capsys):
    cfg = load_agent_config(_config(tmp_path))
    train(cfg, tmp_path / "uninterrupted", progress=False)
    run = tmp_path / "run"
    train(cfg, run, progress=False)
    kept = ckpt.checkpoint_folders(run)
    assert [p.name for p in kept] == ["step_1536", "step_1024"]
    manifest = json.loads((kept[0] / "checkpoint.json").read_text())["files"]
    assert {"model.zip", "env.pkl", "state.pkl"} <= set(manifest)
    assert all(len(e["sha256"]) == 64 and e["bytes"] > 0 for e in manifest.values())
    _as_if_killed(run)
    # none whole: one line, exit 2, nothing changed
    broken = tmp_path / "broken"
    shutil.copytree(run, broken)
    for folder in ckpt.checkpoint_folders(broken):
        model = folder / "model.zip"
        model.write_bytes(model.read_bytes()[:1000])
    capsys.readouterr()
    assert main(["train", "--resume", str(broken), "--no-progress"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("dob train: error: --resume: no whole checkpoint in ")
    assert "step_1536: model.zip has 1000 bytes" in err[-1] and "step_1024" in err[-1]
    # the newest truncated: resumed from the one before, and still the uninterrupted result
    state = kept[0] / "state.pkl"
    state.write_bytes(state.read_bytes()[:-10])
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    notes = [x for x in capsys.readouterr().err.splitlines() if "damaged checkpoint" in x]
    assert len(notes) == 1
    assert "step_1536: state.pkl has" in notes[0] and "resuming from step_1024" in notes[0]
    _assert_identical(tmp_path / "uninterrupted", run)
    assert ckpt.verify_checkpoint(ckpt.latest_checkpoint(run)) is None


def test_training_episodes_are_in_tensorboard_and_a_learning_curve_in_the_folder(tmp_path):
    cfg = load_agent_config(_config(tmp_path, n_timesteps=1024, n_envs=2, n_steps=256))
    out = tmp_path / "run"
    train(cfg, out, progress=False)
    tags = _tags(out)
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean", "eval/rms_e_settled"} <= tags, tags
    curve = out / "learning_curve.png"
    assert curve.stat().st_size > 10_000
    assert curve.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != "tb"]


def test_a_folder_holding_an_unfinished_run_is_refused_pointing_at_resume(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.yml").write_text("dob: {}\n")
    cfg = load_agent_config(_config(tmp_path))
    with pytest.raises(ConfigError, match=r"unfinished run.*--resume"):
        train(cfg, out, progress=False)
    assert os.listdir(out) == ["config.yml"]


def test_a_damaged_latest_json_resumes_from_the_newest_whole_checkpoint(tmp_path, capsys):
    cfg = load_agent_config(_config(tmp_path))
    done = tmp_path / "uninterrupted"
    train(cfg, done, progress=False)
    run = tmp_path / "run"
    shutil.copytree(done, run)
    _as_if_killed(run)
    shutil.rmtree(run / "checkpoints" / "step_1536")  # so that resuming writes one again
    (run / "checkpoints" / "latest.json").write_text("garbage{")
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    notes = [x for x in capsys.readouterr().err.splitlines() if "latest.json" in x]
    assert len(notes) == 1, notes
    assert notes[0].startswith("note: ") and "resuming from step_1024, the newest whole" in notes[0]
    _assert_identical(done, run)
    assert ckpt.latest_checkpoint(run).name == "step_1536"  # named again, and written anew
    assert ckpt.verify_checkpoint(run / "checkpoints" / "step_1536") is None


def test_a_damaged_latest_json_without_a_whole_checkpoint_is_one_error(tmp_path):
    root = tmp_path / "checkpoints"
    (root / "step_512").mkdir(parents=True)  # no manifest
    (root / "latest.json").write_text('{"dir": "/etc"}')
    with pytest.raises(ConfigError, match=r"^--resume: no whole checkpoint in ") as info:
        ckpt.load_latest(tmp_path, None)
    assert "does not name a checkpoint folder" in str(info.value)
    assert "step_512: no checkpoint.json" in str(info.value)
    # a pointer never leads out of checkpoints/
    for pointer in ('{"dir": "../../.."}', '{"dir": "step_1/../.."}', '{"step": 1}', "[]", "5"):
        (root / "latest.json").write_text(pointer)
        with pytest.raises(ConfigError, match="does not name a checkpoint folder"):
            ckpt.latest_checkpoint(tmp_path)
    (root / "latest.json").write_text('{"step": 512, "dir": "step_512"}')
    assert ckpt.latest_checkpoint(tmp_path) == root / "step_512"
