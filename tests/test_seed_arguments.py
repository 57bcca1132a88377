"""Every command's ``--seed`` is the same argument type: an integer in [0, 2**32 - 1], anything
else one line and exit 2 before any work (``dob simulate --seed -1`` was a numpy traceback)."""

from __future__ import annotations

import pytest

from agents.config import AgentConfig
from dob_env.errors import ConfigError
from train.cli import COMMANDS as COMMANDS_OF_DOB
from train.cli import build_parser, main
from train.cli.argtypes import MAX_SEED, seed_int

#: Every command that takes ``--seed``, with the other arguments it needs.
COMMANDS = {
    "simulate": ["simulate", "--scenario", "case2", "--set", "sensor.noise_std=0.001"],
    "evaluate": ["evaluate", "--agent", "dob", "--scenario", "case2"],
    "certify": ["certify", "--agent", "residual"],
    "train": ["train", "--config", "residual"],
    "tune-gain": ["tune-gain", "--generations", "1"],
}


def test_every_seed_option_of_the_cli_uses_the_seed_type():
    seen = {}
    for name in COMMANDS_OF_DOB:
        sub = build_parser([name])._subparsers._group_actions[0].choices[name]
        for action in sub._actions:
            if "--seed" in action.option_strings:
                seen[name] = action.type
    assert set(seen) == set(COMMANDS)  # the audit: no other command takes a seed
    assert all(t is seed_int for t in seen.values()), seen


@pytest.mark.parametrize("value", ["-1", str(MAX_SEED + 1), "1.5", "nan", "x"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_bad_seed_is_one_line_and_exit_2(command, value, capsys, tmp_path):
    argv = [*COMMANDS[command], "--seed", value]
    if command in ("train", "tune-gain"):
        argv += ["--out", str(tmp_path / "out")]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == ""
    assert lines[-1].startswith(f"dob {command}: error: argument --seed: expected an integer")
    assert "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()


def test_the_largest_seed_runs_and_gives_the_noise_of_that_seed(capsys):
    argv = [*COMMANDS["simulate"], "--set", "duration=0.2", "--json"]
    assert main([*argv, "--seed", str(MAX_SEED)]) == 0
    big = capsys.readouterr().out
    assert main([*argv, "--seed", "0"]) == 0
    zero = capsys.readouterr().out
    assert big != zero  # the seed reaches the sensor noise


def test_the_config_seed_has_the_same_bound():
    AgentConfig(seed=MAX_SEED)
    with pytest.raises(ConfigError, match=r"^dob\.seed: expected an integer <= "):
        AgentConfig(seed=MAX_SEED + 1)
