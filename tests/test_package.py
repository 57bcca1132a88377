"""The package imports, exposes its public API, and the CLI reports bad input in one line."""

import subprocess
import sys

import dob_env


def test_public_api_names_exist():
    for name in dob_env.__all__:
        assert hasattr(dob_env, name), name


def test_cli_rejects_unknown_subcommand_with_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
