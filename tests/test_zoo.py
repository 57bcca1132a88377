"""RL Zoo on the dob-env envs, unmodified: the shipped hyperparameter files
(``configs/zoo/*.yml``) are valid, plain YAML and agree with ``configs/agents/*.yaml``;
``rl_zoo3.train`` trains on them and ``rl_zoo3.enjoy`` runs the result (subprocesses in a
temp dir, tiny budgets).
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from agents.config import load_agent_config, parse_config
from dob_env.envs import GAIN_ID, RESIDUAL_ID
from dob_env.resources import configs_root

if importlib.util.find_spec("rl_zoo3") is None:  # no import: it is slow
    pytest.skip(
        "the zoo extra is not installed: pip install 'dob-env[zoo]'", allow_module_level=True
    )

ZOO = configs_root() / "zoo"
#: The agents' configs each zoo entry mirrors.
AGENTS = {RESIDUAL_ID: "residual", GAIN_ID: "gain"}


def _entries():
    for path in sorted(ZOO.glob("*.yml")):
        for env_id, section in yaml.safe_load(path.read_text()).items():
            yield path.stem, env_id, section


def _as_agent_config(algo: str, env_id: str, section: dict):
    section = dict(section)
    env_kwargs = section.pop("env_kwargs", {})
    return parse_config({"dob": {"algo": algo, "env_kwargs": env_kwargs}, env_id: section})


def test_zoo_files_cover_both_envs_and_are_valid():
    seen = set()
    for algo, env_id, section in _entries():
        assert not isinstance(section.get("policy_kwargs"), str)
        assert not isinstance(section.get("normalize"), str)
        _as_agent_config(algo, env_id, section)  # every key a valid argument, no strings
        seen.add(env_id)
    assert {RESIDUAL_ID, GAIN_ID} <= seen


def test_zoo_entries_mirror_the_agents_configs():
    for algo, env_id, section in _entries():
        name = AGENTS.get(env_id)
        path = configs_root() / "agents" / f"{name}.yaml"
        if algo != "ppo" or not path.is_file():
            continue
        agent = load_agent_config(path)
        zoo = _as_agent_config(algo, env_id, section)
        assert zoo.agent.env_kwargs == agent.agent.env_kwargs, env_id
        for key in ("n_envs", "policy", "normalize", "frame_stack", "policy_kwargs"):
            assert getattr(zoo, key) == getattr(agent, key), (env_id, key)
        assert zoo.hyperparams == agent.hyperparams, env_id


def _zoo(module: str, tmp_path: Path, *args: str, env: str = RESIDUAL_ID) -> str:
    common = ["--algo", "ppo", "--env", env, "--gym-packages", "dob_env", "--num-threads", "1"]
    proc = subprocess.run(
        [sys.executable, "-m", f"rl_zoo3.{module}", *common, "-f", str(tmp_path / "logs"), *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.slow  # about a minute: RL Zoo trains, then enjoys (make test-all runs it)
def test_rl_zoo_trains_and_enjoys_the_residual_env(tmp_path):
    conf = str(ZOO / "ppo.yml")
    out = _zoo(
        "train",
        tmp_path,
        *("-n", "256", "--conf-file", conf, "--seed", "0", "--eval-freq", "-1"),
        *("--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"),
    )
    assert "Normalization activated" in out
    run = tmp_path / "logs" / "ppo" / "dob_env-BacklashPendulumResidual-v1_1"
    saved = run / "dob_env-BacklashPendulumResidual-v1"
    assert (run / "dob_env-BacklashPendulumResidual-v1.zip").is_file()
    assert (saved / "vecnormalize.pkl").is_file()
    # RL Zoo kept the env arguments of the shipped file (its config.yml is an OrderedDict dump)
    saved_config = (saved / "config.yml").read_text()
    assert "base: two-dof" in saved_config and "controller: im_schedule_asrun" in saved_config
    out = _zoo("enjoy", tmp_path, "--exp-id", "1", "-n", "410", "--no-render", "--deterministic")
    assert "Loading running average" in out and "Episode Length 400" in out


@pytest.mark.slow
def test_rl_zoo_trains_the_gain_env_and_optimizes_on_a_journal(tmp_path):
    conf = str(ZOO / "ppo.yml")
    tiny = ("--hyperparams", "n_envs:2", "n_steps:8", "batch_size:16", "n_epochs:1")
    _zoo(
        "train", tmp_path, "-n", "32", "--conf-file", conf, "--eval-freq", "-1", *tiny, env=GAIN_ID
    )
    assert (tmp_path / "logs" / "ppo" / "dob_env-ObserverGainTuning-v0_1").is_dir()
    # RL Zoo's own Optuna search on a journal file, as the first probe of this env ran it
    _zoo(
        "train",
        tmp_path,
        *("-n", "256", "--conf-file", conf, "--optimize", "--n-trials", "2", "--n-jobs", "1"),
        *("--storage", str(tmp_path / "zoo_study.log"), "--study-name", "zoo", "--eval-freq", "-1"),
        *(
            "--sampler",
            "random",
            "--pruner",
            "none",
            "--n-evaluations",
            "1",
            "--eval-episodes",
            "1",
        ),
        *tiny[:1],
        "n_envs:2",
    )
    import optuna

    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(tmp_path / "zoo_study.log"))
    )
    study = optuna.load_study(study_name="zoo", storage=storage)
    assert len(study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))) == 2


def test_the_documented_zoo_commands_run_torch_on_one_thread():
    """torch's default threads make RL Zoo 10x slower than dob train on a busy machine."""
    manual = (Path(__file__).resolve().parents[1] / "docs" / "agents.rst").read_text()
    for text in (manual, (ZOO / "ppo.yml").read_text()):
        commands = []
        for part in text.split("python -m rl_zoo3.train")[1:]:
            lines = part.splitlines()
            n = next(i for i, line in enumerate(lines) if not line.rstrip().endswith("\\"))
            commands.append(" ".join(lines[: n + 1]))
        assert commands and all("--num-threads 1" in c for c in commands), commands
