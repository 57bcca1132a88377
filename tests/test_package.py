"""The package imports, exposes its public API, and the CLI reports bad input in one line."""

import importlib.util
import subprocess
import sys

import dob_env
from train.cli import COMMANDS


def test_public_api_names_exist():
    for name in dob_env.__all__:
        assert hasattr(dob_env, name), name


def test_cli_rejects_unknown_subcommand_with_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1


def test_every_cli_command_module_exists():
    missing = [mod for mod in COMMANDS.values() if importlib.util.find_spec(mod) is None]
    assert not missing, missing


def test_cli_help_lists_every_command():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in COMMANDS)
