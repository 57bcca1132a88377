"""The package imports, exposes its public API, starts lazily, and the CLI reports bad input in one line."""

import importlib.metadata
import importlib.util
import json
import subprocess
import sys

import pytest

import dob_env
from train.cli import COMMANDS

#: What ``import dob_env`` and ``dob --help`` must not load (seconds of start-up each).
HEAVY = ("torch", "stable_baselines3", "matplotlib", "control")


def _loaded_after(code: str) -> list[str]:
    """The modules of :data:`HEAVY` in ``sys.modules`` after running ``code`` in a fresh Python."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_public_api_names_exist():
    for name in dob_env.__all__:
        assert hasattr(dob_env, name), name


def test_import_dob_env_loads_neither_torch_sb3_matplotlib_nor_python_control():
    assert _loaded_after("import dob_env") == []


def test_a_lazy_name_imports_its_module_on_first_use():
    # the probe itself: reading dob_env.LoopModel must load python-control
    assert "control" in _loaded_after("import dob_env\ndob_env.LoopModel")


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["agents", "--help"]])
def test_dob_help_loads_neither_torch_sb3_matplotlib_nor_python_control(argv):
    code = (
        "import sys\nfrom train.cli import main\n"
        f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
    )
    assert _loaded_after(code) == []


def test_dob_agents_loads_neither_torch_sb3_matplotlib_nor_python_control():
    code = "from train.cli import main\nmain(['agents'])"
    assert _loaded_after(code) == []


def test_dob_evaluate_of_a_classical_agent_loads_neither_torch_nor_sb3():
    # a classical agent needs no policy: the evaluator, its metrics and the certificate
    # line must not pull torch or SB3 (python-control stays: the robust metrics use it)
    code = (
        "from train.cli import main\n"
        "rc = main(['evaluate', '--agent', 'two-dof', '--scenario', 'case2', '--no-progress'])\n"
        "assert rc == 0, rc"
    )
    loaded = _loaded_after(code)
    assert "torch" not in loaded and "stable_baselines3" not in loaded, loaded


def test_dob_version_prints_the_installed_version():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"dob {importlib.metadata.version('dob-env')}"
    assert dob_env.__version__ == importlib.metadata.version("dob-env")


def test_cli_rejects_unknown_subcommand_with_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "no-such-command"], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1


def test_every_cli_command_module_exists_and_defines_its_arguments_and_run():
    for cmd in COMMANDS.values():
        assert importlib.util.find_spec(cmd.module) is not None, cmd.module
        mod = importlib.import_module(cmd.module)
        assert callable(mod.add_arguments) and callable(mod.run), cmd.module


def test_cli_help_lists_every_command_with_its_help():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert all(name in proc.stdout for name in COMMANDS)
    assert "95 % CIs" in proc.stdout


def test_a_subcommand_help_shows_its_own_arguments():
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "evaluate", "--help"], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "--episodes" in proc.stdout and "--trust" in proc.stdout
