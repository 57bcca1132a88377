"""``dob tune``: the tune section, Optuna studies on a journal file and on a real PostgreSQL
server shared by worker processes, a worker killed mid-trial, continuing a study.

The PostgreSQL server is a throw-away cluster made by the ``postgres_url`` fixture (initdb
in a temp dir, started on a free loopback port as the ``postgres`` user when run as root,
stopped afterwards); the tests using it skip, loudly, only where no server binary exists.
"""

import glob
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import optuna
import pytest
import yaml

from agents.config import load_agent_config, parse_config
from dob_env.envs import RESIDUAL_ID
from dob_env.errors import ConfigError
from train.cli import main
from train.training.tune import apply_params, open_storage, trial_values, tune

ROOT = Path(__file__).resolve().parents[1]

#: A study small enough for the default suite: 1024 steps and 2 held-out episodes a trial.
SPEC = {
    "dob": {
        "name": "tiny_tune",
        "algo": "ppo",
        "seed": 0,
        "env_kwargs": {"scenario": "train", "base": "two-dof"},
        "eval": {"episodes": 2},
    },
    RESIDUAL_ID: {
        "n_envs": 4,
        "n_timesteps": 1024,
        "normalize": {"norm_obs": True, "norm_reward": True},
        "n_steps": 64,
        "batch_size": 128,
        "n_epochs": 1,
        "policy_kwargs": {"net_arch": [8], "log_std_init": -1.0},
    },
    "tune": {
        "pruner": "median",
        "evaluations": 2,
        "startup_trials": 2,
        "params": {
            "learning_rate": {"low": "1e-5", "high": "1e-3", "log": True},
            "n_steps": {"choices": [32, 64]},
            "policy_kwargs.log_std_init": {"low": -2, "high": 0},
            "policy_kwargs.net_arch": {"choices": [[8], [8, 8]]},
        },
    },
}


def _config(tmp_path: Path, **tune_changes) -> Path:
    spec = {**SPEC, "tune": {**SPEC["tune"], **tune_changes}}
    path = tmp_path / "tiny_tune.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def _worker(config: Path, out: Path, trials: int, storage: str, name: str = "s"):
    args = ["tune", "--config", str(config), "--trials", str(trials), "--out", str(out)]
    args += ["--storage", storage, "--study-name", name, "--no-progress"]
    args += ["--heartbeat", "1", "--grace", "3"]
    return subprocess.Popen(
        [sys.executable, "-m", "train.cli", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait(proc, timeout=240) -> str:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    return out


def _study(storage: str, name: str = "s"):
    return optuna.load_study(study_name=name, storage=open_storage(storage))


def _check_study(study, trials: int, out: Path) -> list:
    """N finished trials, each with its own run folder; nothing left running or lost."""
    states = optuna.trial.TrialState
    all_trials = study.get_trials(deepcopy=False)
    numbers = [t.number for t in all_trials]
    assert len(numbers) == len(set(numbers))
    assert not [t for t in all_trials if t.state in (states.RUNNING, states.WAITING)]
    finished = [t for t in all_trials if t.state in (states.COMPLETE, states.PRUNED)]
    assert len(finished) == trials, [(t.number, t.state) for t in all_trials]
    dirs = [t.user_attrs["run_dir"] for t in finished]
    assert len(set(dirs)) == trials
    for t in finished:
        run = Path(t.user_attrs["run_dir"])
        assert run.parent == out.resolve() and run.name.startswith(f"trial_{t.number}_")
        assert (run / "config.yml").is_file() and (run / "evaluations.csv").is_file()
        if t.state == states.COMPLETE:
            assert (run / "result.json").is_file()
    return finished


# ---- the tune section
def test_tune_section_parsed_validated_and_written_back(tmp_path):
    cfg = load_agent_config(_config(tmp_path))
    assert cfg.tune.pruner == "median" and cfg.tune.params["learning_rate"].low == 1e-5
    again = parse_config(cfg.to_yaml_dict())
    assert again.tune == cfg.tune


@pytest.mark.parametrize(
    "params, field",
    [
        ({"learning_rate": {"low": 1, "high": 0.5}}, "tune.params.learning_rate"),
        ({"learning_rate": {"low": 0, "high": 1, "log": True}}, "tune.params.learning_rate.low"),
        ({"learning_rate": {"choices": []}}, "tune.params.learning_rate.choices"),
        ({"learning_rate": {"low": 1e-5}}, "tune.params.learning_rate"),
        (
            {"learning_rate": {"low": 1e-5, "high": 1, "sigma": 2}},
            "tune.params.learning_rate.sigma",
        ),
        ({"n_steps": {"low": 1.5, "high": 8, "type": "int"}}, "tune.params.n_steps.low"),
        ({"n_timesteps": {"low": 1, "high": 8}}, "tune.params.n_timesteps"),
        ({}, "tune.params"),
    ],
)
def test_bad_tune_section_names_the_field(tmp_path, params, field):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**SPEC, "tune": {"params": params}}))
    with pytest.raises(ConfigError) as exc:
        load_agent_config(path)
    assert exc.value.field == field


def test_unknown_tune_key_rejected(tmp_path):
    with pytest.raises(ConfigError, match=r"tune\.sampler_seed"):
        load_agent_config(_config(tmp_path, sampler_seed=1))


def test_space_checked_against_the_config_before_the_study(tmp_path, capsys):
    config = _config(tmp_path, params={"learning_rat": {"low": 0.1, "high": 0.2}})
    assert main(["tune", "--config", str(config), "--trials", "1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "tune.params.learning_rat" in err and "unknown key" in err
    assert not (tmp_path / "study.journal").exists()


def test_apply_params_nested_and_list_choices(tmp_path):
    cfg = load_agent_config(_config(tmp_path))
    point = apply_params(
        cfg, {"policy_kwargs.net_arch": [8, 8], "dob.env_kwargs.action_scale": 0.5}
    )
    assert point.policy_kwargs["net_arch"] == [8, 8] and point.tune is None
    assert point.agent.env_kwargs["action_scale"] == 0.5
    assert trial_values(cfg.tune, {**dict.fromkeys(cfg.tune.params, 0), "n_steps": 64}) == {
        "learning_rate": 0,
        "n_steps": 64,
        "policy_kwargs.log_std_init": 0,
        "policy_kwargs.net_arch": [8],
    }


# ---- studies
def test_study_continues_and_best_config_retrains_unchanged(tmp_path):
    cfg = load_agent_config(_config(tmp_path))
    out = tmp_path / "study"
    first = tune(cfg, 2, out, progress=False)
    assert (first.n_finished, first.ran_here) == (2, 2)
    again = tune(cfg, 3, out, progress=False)  # the same storage: one more trial
    assert (again.n_finished, again.ran_here) == (3, 1)
    assert tune(cfg, 3, out, progress=False).ran_here == 0
    study = _study(str(out / "study.journal"), "tiny_tune")
    _check_study(study, 3, out)
    # the best trial's config is its run folder's config.yml, with the file's own budget
    # (n_timesteps, eval.every) instead of the study's, and the name <name>_tuned
    best = yaml.safe_load(again.best_config.read_text())
    run = Path(study.best_trial.user_attrs["run_dir"])
    trained = yaml.safe_load((run / "config.yml").read_text())
    assert trained["dob"]["eval"]["every"] == 512  # 1024 steps, tune.evaluations: 2
    assert best["dob"]["eval"]["every"] == cfg.agent.eval.every != 512
    assert best["dob"]["name"] == "tiny_tune_tuned" and trained["dob"]["name"] == "tiny_tune"
    for section in (trained, best):
        section["dob"]["eval"].pop("every")
        section["dob"].pop("name")
    assert best == trained
    assert "tune" not in best and best[RESIDUAL_ID]["n_timesteps"] == 1024
    # another budget or config is another study
    with pytest.raises(ConfigError, match="another config"):
        tune(cfg.replace(n_timesteps=2048), 4, out, progress=False)


def test_sampler_seeded(tmp_path):
    cfg = load_agent_config(_config(tmp_path, pruner="none"))
    a = tune(cfg.replace(n_timesteps=256), 2, tmp_path / "a", progress=False)
    b = tune(cfg.replace(n_timesteps=256), 2, tmp_path / "b", progress=False)
    pa = [t.params for t in _study(str(tmp_path / "a" / "study.journal"), "tiny_tune").trials]
    pb = [t.params for t in _study(str(tmp_path / "b" / "study.journal"), "tiny_tune").trials]
    assert pa == pb and pa[0] != pa[1]
    assert a.best_value == b.best_value


def _two_workers(tmp_path: Path, storage: str, trials: int = 4) -> None:
    config = _config(tmp_path)
    out = tmp_path / "study"
    workers = [_worker(config, out, trials, storage) for _ in range(2)]
    for w in workers:
        _wait(w)
    finished = _check_study(_study(storage), trials, out)
    assert len({t.user_attrs["pid"] for t in finished}) == 2  # both took part


def test_two_workers_share_a_journal_study_and_survive_a_kill(tmp_path):
    """Two workers on one journal; one is killed (SIGKILL) in its second trial. The study
    still ends with its N trials, none lost or twice; the killed trial ends FAIL and runs
    again, with its parameters, in the survivor (which waits for it to go stale)."""
    config = _config(tmp_path)
    storage = str(tmp_path / "study.journal")
    out = tmp_path / "study"
    victim = _worker(config, out, 6, storage)
    survivor = _worker(config, out, 6, storage)
    states = optuna.trial.TrialState
    deadline = time.monotonic() + 180
    killed = None
    while killed is None:
        assert time.monotonic() < deadline, "the victim never ran a second trial"
        assert victim.poll() is None, victim.communicate()[1][-2000:]
        try:  # the journal file exists a moment before the study is written into it
            trials = _study(storage).trials if Path(storage).exists() else []
        except KeyError:
            trials = []
        if trials:
            mine = [t for t in trials if t.user_attrs.get("pid") == victim.pid]
            done = [t for t in mine if t.state in (states.COMPLETE, states.PRUNED)]
            running = [t for t in mine if t.state == states.RUNNING]
            if done and running:
                killed = running[0]
        time.sleep(0.05)
    os.kill(victim.pid, signal.SIGKILL)
    victim.communicate()
    _wait(survivor)
    study = _study(storage)
    finished = _check_study(study, 6, out)
    assert {t.user_attrs["pid"] for t in finished} == {victim.pid, survivor.pid}
    failed = study.trials[killed.number]
    assert failed.state == states.FAIL
    retries = [t for t in study.trials if t.system_attrs.get("failed_trial") == killed.number]
    assert len(retries) == 1 and retries[0].params == failed.params
    assert retries[0].state in (states.COMPLETE, states.PRUNED)
    assert retries[0].user_attrs["pid"] == survivor.pid


# ---- PostgreSQL
def _pg_bindir() -> Path | None:
    initdb = shutil.which("initdb")
    if initdb:
        return Path(initdb).resolve().parent
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    """A throw-away PostgreSQL cluster on a free loopback port; its URL."""
    bindir = _pg_bindir()
    if bindir is None or not (bindir / "pg_ctl").exists():
        pytest.skip(
            "NO POSTGRESQL SERVER BINARIES (initdb, pg_ctl not on PATH nor in "
            "/usr/lib/postgresql/*/bin): the PostgreSQL study test did not run; "
            "apt-get install postgresql"
        )
    pytest.importorskip("psycopg", reason="pip install 'dob-env[postgres]'")
    root = Path(tempfile.mkdtemp(prefix="dob-pg-"))
    prefix: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root
        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            shutil.rmtree(root)
            pytest.skip("RUNNING AS ROOT WITHOUT A 'postgres' USER: cannot start the server")
        os.chown(root, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    data, port = root / "data", _free_port()

    def run(*cmd):
        subprocess.run([*prefix, *map(str, cmd)], check=True, capture_output=True, timeout=120)

    run(bindir / "initdb", "-D", data, "-U", "dob", "--auth=trust", "-E", "UTF8", "--no-sync")
    options = f"-c listen_addresses=127.0.0.1 -p {port} -k {root} -c fsync=off"
    run(bindir / "pg_ctl", "-D", data, "-o", options, "-l", root / "log", "-w", "start")
    try:
        yield f"postgresql://dob@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run(
            [*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
            capture_output=True,
            timeout=60,
        )
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_share_a_postgresql_study(tmp_path, postgres_url):
    _two_workers(tmp_path, postgres_url)


def test_unreachable_database_is_one_line(capsys, tmp_path):
    config = _config(tmp_path)
    url = f"postgresql://dob@127.0.0.1:{_free_port()}/postgres"
    assert main(["tune", "--config", str(config), "--trials", "1", "--storage", url]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dob tune: error: --storage: ") and err.count("\n") == 1


@pytest.mark.filterwarnings("ignore::optuna.exceptions.ExperimentalWarning")
@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used")
def test_journal_heartbeat_fails_and_requeues_a_silent_trial(tmp_path, monkeypatch):
    import train.training.tune as tune_module

    now = [1.0e9]  # the heartbeats' wall clock, moved by the test alone
    monkeypatch.setattr(tune_module, "_now", lambda: now[0])
    storage = open_storage(tmp_path / "s.journal", heartbeat=1, grace=2)
    study = optuna.create_study(storage=storage, study_name="hb")
    dead = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    storage.record_heartbeat(dead._trial_id)  # then its worker dies: no more beats
    now[0] += 2.0
    optuna.storages.fail_stale_trials(study)
    assert study.trials[0].state == optuna.trial.TrialState.RUNNING  # within the grace
    now[0] += 0.2
    optuna.storages.fail_stale_trials(study)
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.WAITING]
    assert study.trials[1].params == study.trials[0].params
    assert study.trials[1].system_attrs["failed_trial"] == 0


@pytest.mark.parametrize(("timeout", "ran"), [(0.5, 1), (2.5, 3), (3.0, 3)])
def test_timeout_starts_no_trial_after_it(tmp_path, monkeypatch, timeout, ran):
    import train.training.run
    import train.training.tune as tune_module

    now = [100.0]  # a clock that only a trial moves: each takes exactly 1 s
    started = []

    def one_second_trial(cfg, run_dir, **kwargs):
        started.append(now[0])
        now[0] += 1.0
        return types.SimpleNamespace(best_rms_e_settled=0.1 * len(started))

    monkeypatch.setattr(tune_module, "_clock", lambda: now[0])
    monkeypatch.setattr(train.training.run, "train", one_second_trial)
    cfg = load_agent_config(_config(tmp_path, pruner="none")).replace(n_timesteps=256)
    result = tune(cfg, 5, tmp_path / "s", timeout=timeout, progress=False)
    assert result.ran_here == result.n_finished == ran
    assert started == [100.0 + k for k in range(ran)]  # every start before the timeout


def test_trial_asked_after_the_budget_was_taken_ends_as_surplus(tmp_path, monkeypatch):
    import train.training.tune as tune_module

    cfg = load_agent_config(_config(tmp_path, pruner="none")).replace(n_timesteps=256)
    out = tmp_path / "s"
    tune(cfg, 1, out, progress=False)
    real, calls = tune_module._count, []

    def stale_count(study, *names):  # as if another worker finished between count and ask
        calls.append(names)
        return 0 if len(calls) == 1 else real(study, *names)

    monkeypatch.setattr(tune_module, "_count", stale_count)
    result = tune(cfg, 1, out, progress=False)
    assert (result.ran_here, result.n_finished) == (0, 1)
    extra = _study(str(out / "study.journal"), "tiny_tune").trials[1]
    assert extra.state == optuna.trial.TrialState.FAIL and extra.user_attrs["dob:surplus"]
    assert not list(out.glob("trial_1_*"))


# ---- trial folders and the study's folder
def test_trial_folders_are_never_shared_and_leftovers_never_reused(tmp_path):
    from train.training.tune import trial_dir

    cfg = load_agent_config(_config(tmp_path, pruner="none")).replace(n_timesteps=256)
    out = tmp_path / "s"
    # what an earlier study left here, its study.json and journal gone: trial folders with
    # trained models under the plain names an older dob-env used, and one of the new form
    for name in ("trial_0", "trial_1", "trial_0_tiny_tune_abcdef"):
        (out / name).mkdir(parents=True)
        (out / name / "model.zip").write_bytes(b"an earlier study's model")
    result = tune(cfg, 2, out, progress=False)
    assert result.ran_here == 2
    study = _study(str(out / "study.journal"), "tiny_tune")
    dirs = {Path(t.user_attrs["run_dir"]) for t in study.trials}
    assert len(dirs) == 2 and not dirs & {(out / n).resolve() for n in ("trial_0", "trial_1")}
    for name in ("trial_0", "trial_1", "trial_0_tiny_tune_abcdef"):  # untouched
        assert (out / name / "model.zip").read_bytes() == b"an earlier study's model"
    # the same number of the same study twice: two folders
    assert trial_dir(out, "tiny_tune", 7) != trial_dir(out, "tiny_tune", 7)
    # another study in this folder is refused before it runs a trial
    with pytest.raises(ConfigError, match=r"holds the trials of study 'tiny_tune'"):
        tune(cfg, 1, out, study_name="another", progress=False)


def test_best_config_keeps_the_files_budget_not_the_studys(tmp_path):
    cfg = load_agent_config(_config(tmp_path, pruner="none"))
    result = tune(cfg, 1, tmp_path / "s", total_timesteps=256, progress=False)
    best = load_agent_config(result.best_config)
    trained = load_agent_config(
        Path(
            _study(str(tmp_path / "s" / "study.journal"), "tiny_tune")
            .trials[0]
            .user_attrs["run_dir"]
        )
        / "config.yml"
    )
    assert trained.n_timesteps == 256 and trained.agent.eval.every == 128
    assert best.n_timesteps == cfg.n_timesteps == 1024
    assert best.agent.eval.every == cfg.agent.eval.every
    assert best.agent.name == "tiny_tune_tuned" and best.tune is None
    assert best.hyperparams["learning_rate"] == trained.hyperparams["learning_rate"]
