"""A full disk (ENOSPC, simulated by a writer that writes part of its file and then fails)
is one line and leaves no partial file: trajectories, results, configs, figures, agent
files, checkpoints and the benchmark's journal."""

from __future__ import annotations

import errno
import json
import pickle
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from agents import FixedGainAgent
from dob_env.errors import ConfigError
from dob_env.files import atomic_path, write_text_atomic
from train.bench.journal import BenchJournal
from train.cli import main


def _disk_full(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def _fills_the_disk_on(call: int, real):
    """A writer that writes half of its file on its ``call``-th call, then fails."""
    calls = []

    def writer(path, *args, **kwargs):
        calls.append(path)
        if len(calls) != call:
            return real(path, *args, **kwargs)
        Path(path).write_bytes(b"PK\x03\x04 half a file")
        raise OSError(errno.ENOSPC, "No space left on device")

    return writer


def _no_temporary_files(folder: Path) -> None:
    left = [p.name for p in folder.rglob("*") if ".tmp" in p.name]
    assert not left, left


def test_trajectories_on_a_full_disk_are_one_line_and_leave_no_partial_file(
    tmp_path, monkeypatch, capsys
):
    out = tmp_path / "traj"
    writer = _fills_the_disk_on(3, np.savez_compressed)
    monkeypatch.setattr(np, "savez_compressed", writer)
    argv = ["evaluate", "--agent", "two-dof", "--scenario", "test", "--episodes", "4"]
    assert main([*argv, "--trajectories", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(f"dob evaluate: error: --trajectories: cannot write {out}/episode_2.npz")
    assert err.rstrip().endswith("No space left on device")
    assert sorted(p.name for p in out.iterdir()) == ["episode_0.npz", "episode_1.npz"]
    for p in out.iterdir():  # the ones written are whole
        with np.load(p) as z:
            assert z["e"].size == z["t"].size > 0
    _no_temporary_files(out)


def test_an_atomic_write_that_fails_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "result.json"
    path.write_text('{"old": true}\n')
    monkeypatch.setattr(Path, "write_bytes", _fills_the_disk_on(1, Path.write_bytes))
    with pytest.raises(ConfigError, match=r"^out: cannot write .*result\.json: No space left"):
        write_text_atomic(path, '{"new": true}\n')
    assert path.read_text() == '{"old": true}\n'
    _no_temporary_files(tmp_path)


def test_a_figure_on_a_full_disk_leaves_no_file(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from train.io.figures import save_figure

    fig, _ = plt.subplots()
    fig.savefig = _fills_the_disk_on(1, fig.savefig)
    with pytest.raises(ConfigError, match=r"^--plot: cannot write .*e\.png: No space left"):
        save_figure(fig, tmp_path / "e.png", field="--plot")
    assert list(tmp_path.iterdir()) == []


def test_an_agent_file_on_a_full_disk_leaves_no_partial_file(tmp_path, monkeypatch):
    agent = FixedGainAgent("cmaes", np.zeros(5), "test")
    path = tmp_path / "cmaes.yaml"
    monkeypatch.setattr(Path, "write_bytes", _fills_the_disk_on(1, Path.write_bytes))
    with pytest.raises(ConfigError, match="No space left"):
        agent.save(path)
    assert list(tmp_path.iterdir()) == []


def test_a_journal_row_on_a_full_disk_is_cut_back_to_the_rows_before(tmp_path, monkeypatch):
    journal = BenchJournal(tmp_path, {"suite": "s"})
    journal.append({"agent": "dob", "label": "case2", "x": 1})
    before = (tmp_path / "results.jsonl").read_bytes()
    import train.bench.journal as bj

    monkeypatch.setattr(bj.os, "fsync", _disk_full)
    with pytest.raises(ConfigError, match=r"^--out: cannot write .*results\.jsonl"):
        journal.append({"agent": "dob", "label": "test", "x": 2})
    assert (tmp_path / "results.jsonl").read_bytes() == before
    again = BenchJournal(tmp_path, {"suite": "s"}, resume=True)
    assert list(again.done) == [("dob", "case2")]


def test_a_checkpoint_on_a_full_disk_is_one_line_and_keeps_the_previous_one(
    tmp_path, monkeypatch, capsys
):
    import yaml

    from dob_env.envs import RESIDUAL_ID
    from train.training import checkpoint as ckpt

    spec = {
        "dob": {
            "name": "tiny_disk",
            "seed": 0,
            "env_kwargs": {"scenario": "train", "base": "two-dof"},
            "eval": {"episodes": 1, "every": 0},
            "checkpoint_every": 256,
        },
        RESIDUAL_ID: {"n_envs": 2, "n_timesteps": 1024, "n_steps": 128, "batch_size": 128},
    }
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(spec))
    real, calls = pickle.dump, []

    def dump(obj, f, *args, **kwargs):  # the third checkpoint's env.pkl fills the disk
        calls.append(1)
        if len(calls) == 5:
            f.write(b"half")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(obj, f, *args, **kwargs)

    # only the checkpoint's own pickles (not torch's or SB3's)
    monkeypatch.setattr(
        ckpt, "pickle", SimpleNamespace(dump=dump, load=pickle.load, HIGHEST_PROTOCOL=5)
    )
    run = tmp_path / "run"
    assert main(["train", "--config", str(config), "--out", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "step_768: No space left on device" in err, err
    assert [p.name for p in ckpt.checkpoint_folders(run)] == ["step_512", "step_256"]
    assert ckpt.verify_checkpoint(ckpt.latest_checkpoint(run)) is None
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp")]
    assert json.loads((run / "checkpoints" / "latest.json").read_text())["step"] == 512


def test_atomic_path_removes_its_temporary_file_on_any_error(tmp_path):
    with pytest.raises(KeyError), atomic_path(tmp_path / "a.npz") as tmp:
        tmp.write_bytes(b"partial")
        raise KeyError("interrupted")
    assert list(tmp_path.iterdir()) == []
