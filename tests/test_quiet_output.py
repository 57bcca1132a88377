"""What a newcomer reads is what was meant: help texts without argparse's ``%%``, no
pygame greeting or SDL warning from the headless renderer, no progress bars in a log."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

from train.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_texts_show_no_doubled_percent(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text and "%%" not in text


def test_the_headless_renderer_prints_nothing():
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    code = (
        "import gymnasium as gym, dob_env\n"
        "env = gym.make('dob_env/BacklashPendulumResidual-v1', scenario='case2',"
        " render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "assert env.render().shape == (500, 500, 3)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and "XDG_RUNTIME_DIR" not in proc.stderr
    assert "pygame" not in proc.stderr.lower(), proc.stderr


def test_reproduce_draws_no_progress_bar_into_a_log(tmp_path, monkeypatch):
    """stderr is not a terminal here (pytest captures it): the synthesis bars stay off."""
    import train.cli.reproduce as reproduce

    seen = {}

    class Stop(Exception):
        pass

    def build_report(stored, progress, methods):
        seen["progress"] = progress
        raise Stop

    monkeypatch.setattr(reproduce, "build_report", build_report)
    with pytest.raises(Stop):
        main(["reproduce", "--out", str(tmp_path)])
    assert seen == {"progress": False}


def test_certify_draws_no_progress_bar_into_a_log(monkeypatch, capsys):
    """stderr is not a terminal here (pytest captures it): certify's stage bar stays off."""
    import train.cli.certify as certify_cmd

    def certify(agents, options, progress=None, **where):
        for done in range(1, 4):
            progress(done, 3, f"stage {done}")
        return {"stages": 3}

    monkeypatch.setattr(certify_cmd, "certify", certify)
    args = argparse.Namespace(jobs=1, agent="residual", trust=False, no_progress=False)
    assert certify_cmd._certify([], None, args) == {"stages": 3}
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""
