"""``dob tune``: an Optuna study over a config's ``tune`` section, one ``dob train`` run per trial.

The objective is the held-out score of :class:`train.training.run.HeldOutEval` (the settled
RMS error on the config's fixed validation draws, lower is better), reported at each
evaluation so that the pruner (median or successive halving) can stop a poor trial early.
Trial ``n`` trains the config with the sampled values into
``<out>/trial_<n>_<study>_<token>``, a ``dob train`` run folder whose ``config.yml``
re-trains it with ``dob train --config``. The folder is created exclusively, its name
holds the study's name and a random token, and the trial records it (``run_dir``): no
two trials of any study can share one, and a folder left by an earlier study is never
taken for this one's. The ``<out>`` folder itself belongs to one study (``study.json``
names it; the workers of that study share it, another study is refused).

``<out>/best_config.yml`` is the config file given with the best trial's values: its
own ``n_timesteps`` and ``dob.eval.every`` (not the study's per-trial budget and
evaluations), no ``tune`` section, and the agent name ``<name>_tuned`` (so that
``dob train --config <out>/best_config.yml`` trains into ``runs/<name>_tuned/seed_<k>``,
beside the untuned runs).

Storage: a journal file by default (``<out>/study.journal``, Optuna's ``JournalStorage``
with a ``JournalFileBackend``), or any RDB URL (``postgresql://``, ``mysql://``,
``sqlite:///``). Processes started with the same storage and study name cooperate: the
trial count is the study's, not each process's, and re-running continues the study. A
worker that dies mid-trial stops its heartbeat; the next worker to start a trial marks
it FAIL and queues it again with the same parameters (Optuna's
``RetryHeartbeatStaleTrialCallback``). Optuna's ``RDBStorage`` has a heartbeat;
its ``JournalStorage`` has none, so :class:`HeartbeatJournalStorage` adds one (the
heartbeat is a trial system attribute in the journal).

What is written here rather than taken from Optuna: the journal heartbeat; the global
trial budget, checked before each trial and once more when the trial has its number
(``MaxTrialsCallback`` checks after a trial, counting none of those running elsewhere,
so each worker would overshoot), with a wait for the trials running elsewhere when they
are all that is left (one whose worker died then comes back here as a retry); and the
per-trial sampler seed (the same seed in every worker would draw the same first
parameters in each; seeding with the trial number keeps a one-worker study reproducible).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import secrets
import socket
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.storages._heartbeat import BaseHeartbeat
from optuna.trial import TrialState
from tqdm.auto import tqdm

from agents.config import TrainConfig, TuneConfig, parse_config
from dob_env.errors import ConfigError, check_int, is_integer
from dob_env.files import check_writable, write_text_atomic
from train.training import run as training_run

__all__ = [
    "FINISHED",
    "HeartbeatJournalStorage",
    "TuneResult",
    "apply_params",
    "best_config",
    "make_pruner",
    "make_sampler",
    "open_storage",
    "trial_config",
    "trial_dir",
    "trial_values",
    "tune",
]

#: Trial states that count towards ``--trials``.
FINISHED = ("COMPLETE", "PRUNED")
#: Default heartbeat interval and grace period [s] (a trial whose worker has not beaten
#: for ``grace`` seconds is failed and queued again).
HEARTBEAT, GRACE = 30, 120
#: Times a failed trial is queued again.
MAX_RETRY = 2
_BEAT = "dob:heartbeat"
_SURPLUS = "dob:surplus"
#: The clock of ``timeout`` and of the study's seconds (tests replace it by a counter).
_clock = time.perf_counter
#: The heartbeats' clock: wall time, shared by the workers (tests replace it).
_now = time.time


class HeartbeatJournalStorage(optuna.storages.JournalStorage, BaseHeartbeat):
    """Optuna's ``JournalStorage`` with a heartbeat, so that dead workers' trials end FAIL.

    Parameters
    ----------
    backend : optuna.storages.journal.BaseJournalBackend
    heartbeat_interval : int
        Seconds between a running trial's heartbeats.
    grace_period : int
        Seconds without a heartbeat after which a running trial is stale.
    callback : callable, optional
        Called with ``(study, trial)`` for each trial failed as stale.

    Notes
    -----
    Optuna drives it as it drives ``RDBStorage``'s heartbeat: ``Study.optimize`` beats in
    a thread during each trial and calls ``optuna.storages.fail_stale_trials`` before
    each one. A heartbeat is the worker's clock time, stored as a trial system attribute:
    the workers sharing a journal file must agree on the time (one machine, or clocks kept
    by NTP well within ``grace_period``).
    """

    def __init__(self, backend, heartbeat_interval: int, grace_period: int, callback=None) -> None:
        super().__init__(backend)
        self._heartbeat_interval = int(heartbeat_interval)
        self._grace_period = int(grace_period)
        self._stale_callback = callback

    def record_heartbeat(self, trial_id: int) -> None:
        """Stamp the running trial ``trial_id`` with the time."""
        try:
            self.set_trial_system_attr(trial_id, _BEAT, _now())
        except optuna.exceptions.UpdateFinishedTrialError:
            pass  # failed by another worker meanwhile: nothing left to keep alive

    def _get_stale_trial_ids(self, study_id: int) -> list[int]:
        now = _now()
        stale = []
        running = self.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,))
        for t in running:
            beat = t.system_attrs.get(_BEAT)
            if beat is None and t.datetime_start is not None:
                beat = t.datetime_start.timestamp()
            if beat is not None and now - float(beat) > self._grace_period:
                stale.append(t._trial_id)
        return stale

    def get_heartbeat_interval(self) -> int:
        """Seconds between heartbeats."""
        return self._heartbeat_interval

    def get_heartbeat_stale_trial_callback(self):
        """The callback run on each trial failed as stale (a retry)."""
        return self._stale_callback


def open_storage(storage: str | Path, *, heartbeat: int = HEARTBEAT, grace: int = GRACE):
    """The Optuna storage ``storage`` names, with a heartbeat and retry of failed trials.

    Parameters
    ----------
    storage : str or Path
        An RDB URL (anything with ``://``: ``postgresql://user@host:port/db``,
        ``sqlite:///path.db``) or the path of a journal file (created if missing).
    heartbeat, grace : int
        Heartbeat interval and grace period [s].
    """
    heartbeat = check_int("heartbeat", heartbeat, 1)  # whole seconds
    if not (is_integer(grace) and grace > heartbeat):
        raise ConfigError("grace", f"expected whole seconds > the heartbeat ({heartbeat})")
    text = os.fspath(storage)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        retry = optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
        if "://" in text:
            try:
                return _rdb_storage(text, heartbeat, grace, retry)
            except ImportError as exc:  # Optuna's wording of a missing driver
                raise ConfigError(
                    "storage",
                    f"no database driver for {text.split('://')[0]}:// ({_one_line(exc)}); "
                    "for postgresql:// pip install 'dob-env[postgres]'",
                ) from exc
            except Exception as exc:  # sqlalchemy's errors: bad URL, server not there
                raise ConfigError("storage", _one_line(exc)) from exc
        path = Path(text)
        if path.exists() and not path.is_file():
            raise ConfigError("storage", f"{path} is not a file")
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = optuna.storages.journal.JournalFileBackend(str(path))
        return HeartbeatJournalStorage(backend, heartbeat, grace, retry)


def _rdb_storage(url: str, heartbeat: int, grace: int, retry, attempts: int = 5):
    """``RDBStorage``, retried while another worker creates the tables of a new database.

    Workers starting at once on an empty database race to create Optuna's tables (and
    alembic's version row); the losers get "already exists" or a duplicate-key error,
    and find the tables made when they try again (optuna/optuna#1092).
    """
    import sqlalchemy.exc

    for attempt in range(attempts):
        try:
            return optuna.storages.RDBStorage(
                url,
                heartbeat_interval=heartbeat,
                grace_period=grace,
                heartbeat_stale_trial_callback=retry,
                engine_kwargs={"pool_pre_ping": True},
            )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.ProgrammingError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 * (attempt + 1))
    raise AssertionError("unreachable")


def _one_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


# ---- search space
def apply_params(cfg: TrainConfig, values: dict[str, Any]) -> TrainConfig:
    """``cfg`` with ``values`` (dotted config keys to values), validated as a config file is.

    The result has no ``tune`` section: it is one point of the space, what a trial trains
    and what ``dob train --config`` re-trains.
    """
    data = cfg.to_yaml_dict()
    data.pop("tune", None)
    for name, value in values.items():
        keys = name.split(".")
        node = data["dob"] if keys[0] == "dob" else data[cfg.env_id]
        if keys[0] == "dob":
            keys = keys[1:]
        for key in keys[:-1]:
            child = node.setdefault(key, {})
            if child is None:
                child = node[key] = {}
            if not isinstance(child, dict):
                raise ConfigError(f"tune.params.{name}", f"{key!r} does not hold a mapping")
            node = child
        node[keys[-1]] = value
    try:
        return parse_config(data, cfg.path)
    except ConfigError as exc:
        names = ", ".join(values)
        raise ConfigError(f"tune.params ({names})", str(exc)) from exc


def trial_config(cfg: TrainConfig, values: dict[str, Any]) -> TrainConfig:
    """What a trial trains: :func:`apply_params`, evaluated ``tune.evaluations`` times."""
    out = apply_params(cfg, values)
    if cfg.tune is not None and cfg.tune.evaluations > 0:
        every = max(1, out.n_timesteps // cfg.tune.evaluations)
        ev = dataclasses.replace(out.agent.eval, every=every)
        out = dataclasses.replace(out, agent=dataclasses.replace(out.agent, eval=ev))
    return out


def best_config(cfg: TrainConfig, values: dict[str, Any]) -> TrainConfig:
    """What ``best_config.yml`` holds: the config file's own budget with the searched values.

    :func:`apply_params` of ``cfg`` (its ``n_timesteps`` and ``dob.eval.every``, not the
    study's per-trial budget and evaluations), named ``<name>_tuned``.
    """
    out = apply_params(cfg, values)
    agent = dataclasses.replace(out.agent, name=f"{cfg.agent.name}_tuned")
    return dataclasses.replace(out, agent=agent)


def trial_dir(out: str | Path, study_name: str, number: int) -> Path:
    """Create the run folder of trial ``number`` of ``study_name`` in ``out``, exclusively.

    ``<out>/trial_<number>_<study>_<token>``: the study name (made file-safe) and a random
    token, created with ``mkdir`` without ``exist_ok``, so that no two trials of any study
    (a number taken twice, a retried trial, an earlier study in the same ``out``) can ever
    share a folder.
    """
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", study_name).strip("-.")[:40] or "study"
    for _ in range(100):
        path = Path(out) / f"trial_{number}_{safe}_{secrets.token_hex(3)}"
        try:
            path.mkdir(parents=True)
        except FileExistsError:
            continue
        except OSError as exc:
            raise ConfigError("out", f"cannot create {path}: {exc.strerror}") from exc
        return path
    raise ConfigError("out", f"no free trial folder name in {out}")  # pragma: no cover


def _claim_out(out: Path, study_name: str, storage: str) -> None:
    """Make ``out`` the folder of this study (``study.json``), or refuse another study's."""
    mine = {"study_name": study_name, "storage": storage}
    marker = out / "study.json"
    tmp = out / f".study.json.tmp{os.getpid()}"
    try:
        tmp.write_text(json.dumps(mine) + "\n")
        os.link(tmp, marker)  # atomic, and fails if another worker was first
    except FileExistsError:
        try:
            theirs = json.loads(marker.read_text())
        except (OSError, ValueError):
            theirs = None
        if not isinstance(theirs, dict) or {k: theirs.get(k) for k in mine} != mine:
            who = theirs if isinstance(theirs, dict) else {}
            raise ConfigError(
                "out",
                f"{out} holds the trials of study {who.get('study_name')!r} "
                f"({who.get('storage')}); pass another --out, or that study's "
                "--study-name and --storage",
            ) from None
    except OSError as exc:
        raise ConfigError("out", f"cannot write in {out}: {exc.strerror}") from exc
    finally:
        tmp.unlink(missing_ok=True)


def _storage_id(storage: str) -> str:
    """The storage as every worker of one machine names it (a journal: its absolute path)."""
    return storage if "://" in storage else str(Path(storage).resolve())


def trial_values(space: TuneConfig, params: dict[str, Any]) -> dict[str, Any]:
    """The config values of a trial's stored ``params`` (indices back to their choices)."""
    return {name: spec.value(params[name]) for name, spec in space.params.items()}


def check_space(cfg: TrainConfig) -> None:
    """Fail now (naming the parameter) if a corner of the search space is not a valid config."""
    space = cfg.tune
    if space is None:
        raise ConfigError(
            "tune", f"{cfg.path or 'the config'} has no tune section (the search space)"
        )
    for name, spec in space.params.items():
        for value in spec.corners():
            try:
                apply_params(cfg, {name: value})
            except ConfigError as exc:
                raise ConfigError(f"tune.params.{name}", f"{value!r}: {exc.message}") from exc


def make_sampler(space: TuneConfig, seed: int, trial_number: int):
    """The sampler of trial ``trial_number``, seeded with ``(seed, trial_number)``."""
    digest = hashlib.sha256(f"{seed}:{trial_number}".encode()).digest()
    sub = int.from_bytes(digest[:4], "little")
    if space.sampler == "random":
        return optuna.samplers.RandomSampler(seed=sub)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(
            seed=sub, n_startup_trials=space.startup_trials, constant_liar=True
        )


def make_pruner(space: TuneConfig):
    """``MedianPruner``, ``SuccessiveHalvingPruner`` or ``NopPruner``."""
    if space.pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=space.startup_trials)
    if space.pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner()
    return optuna.pruners.NopPruner()


# ---- the study
@dataclass(frozen=True)
class TuneResult:
    """A study after ``dob tune``: counts, the best trial, where its config is."""

    study_name: str
    storage: str
    out: Path
    n_finished: int
    n_complete: int
    n_pruned: int
    n_failed: int
    ran_here: int
    seconds: float
    best_number: int | None
    best_value: float | None
    best_params: dict
    best_config: Path | None

    def as_dict(self) -> dict:
        """JSON-ready."""
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        d["best_config"] = None if self.best_config is None else str(self.best_config)
        d["trials_per_hour"] = (
            round(self.ran_here * 3600.0 / self.seconds, 1) if self.seconds > 0 else None
        )
        return d


def _states(*names: str):
    return tuple(getattr(TrialState, n) for n in names)


def _count(study, *names: str) -> int:
    return len(study.get_trials(deepcopy=False, states=_states(*names)))


def _identity(cfg: TrainConfig) -> dict:
    """What every worker of a study must agree on (JSON, for the study's user attrs)."""
    return json.loads(json.dumps(cfg.to_yaml_dict()))


def _open_study(cfg: TrainConfig, storage, study_name: str, space: TuneConfig):
    study = optuna.create_study(
        storage=storage,
        study_name=study_name,
        direction="minimize",
        load_if_exists=True,
        pruner=make_pruner(space),
    )
    mine = _identity(cfg)
    theirs = study.user_attrs.get("dob_config")
    if theirs is None:
        study.set_user_attr("dob_config", mine)
    elif theirs != mine:
        raise ConfigError(
            "study_name",
            f"study {study_name!r} was started with another config or --total-timesteps; "
            "pass the same ones, or another --study-name",
        )
    return study


def tune(
    cfg: TrainConfig,
    trials: int,
    out: str | Path,
    *,
    total_timesteps: int | None = None,
    storage: str | Path | None = None,
    study_name: str | None = None,
    timeout: float | None = None,
    progress: bool = True,
    heartbeat: int = HEARTBEAT,
    grace: int = GRACE,
    log: Callable[[str], None] | None = None,
) -> TuneResult:
    """Run trials of the study until it has ``trials`` finished ones (or ``timeout``).

    Parameters
    ----------
    cfg : TrainConfig
        With a ``tune`` section; its ``n_timesteps`` is each trial's budget unless
        ``total_timesteps`` says otherwise, and the budget of ``best_config.yml``.
    total_timesteps : int, optional
        Each trial's budget (``dob tune --total-timesteps``); ``best_config.yml`` keeps
        ``cfg``'s own.
    trials : int
        Finished (complete or pruned) trials the study is to have, counted over every
        worker. When the trials left to run are running elsewhere, this worker waits for
        them; one whose worker died (no heartbeat for ``grace`` s) is failed and run
        again here.
    out : str or Path
        Folder of this study's trial run folders (``trial_<n>_<study>_<token>``, see
        :func:`trial_dir`) and ``best_config.yml``; checked writable before the first
        trial, and refused if it holds another study's trials (``study.json``).
    storage : str or Path, optional
        RDB URL or journal file (default ``<out>/study.journal``).
    study_name : str, optional
        Default: the agent's name.
    timeout : float, optional
        Seconds after which this worker starts no new trial.
    progress : bool
        A progress bar over the study's finished trials.
    heartbeat, grace : int
        See :func:`open_storage`.
    log : callable, optional
        Receives one line per trial this worker ends (default: none).
    """
    check_int("trials", trials, 1)
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise ConfigError("timeout", f"expected seconds > 0, got {timeout!r}")
    release = cfg  # what best_config.yml starts from: the file's own budget
    if total_timesteps is not None:
        cfg = cfg.replace(n_timesteps=int(total_timesteps))  # each trial's budget
    check_space(cfg)
    space = cfg.tune
    out = Path(out)
    if storage is None:  # the journal goes in out: check it first
        check_writable(out, field="out")
    storage_name = os.fspath(storage) if storage is not None else str(out / "study.journal")
    study_name = study_name or cfg.agent.name
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    store = open_storage(storage_name, heartbeat=heartbeat, grace=grace)
    study = _open_study(cfg, store, study_name, space)
    check_writable(out, field="out")  # before the first trial
    _claim_out(out, study_name, _storage_id(storage_name))
    seed = cfg.agent.seed if space.seed is None else space.seed
    host = socket.gethostname()

    def objective(trial) -> float:
        # another worker may have taken the last trial between our count and our ask
        earlier = [
            t
            for t in study.get_trials(deepcopy=False, states=_states(*FINISHED, "RUNNING"))
            if t.number < trial.number
        ]
        if len(earlier) >= trials:
            trial.set_user_attr(_SURPLUS, True)
            raise _Surplus(f"the study has its {trials} trials")
        tcfg = trial_config(cfg, {n: spec.suggest(trial) for n, spec in space.params.items()})
        run_dir = trial_dir(out, study_name, trial.number)
        trial.set_user_attr("run_dir", str(run_dir.resolve()))
        trial.set_user_attr("host", host)
        trial.set_user_attr("pid", os.getpid())
        reported: set[int] = set()

        def on_evaluation(step: int, score: float, final: bool) -> None:
            if step not in reported:
                reported.add(step)
                trial.report(score, step)
            if not final and trial.should_prune():
                raise optuna.TrialPruned(f"settled RMS e {score:.5g} at step {step}")

        command = (
            f"dob tune (study {study_name}, trial {trial.number}): "
            f"dob train --config {run_dir / 'config.yml'}"
        )
        result = training_run.train(
            tcfg, run_dir, progress=False, command=command, on_evaluation=on_evaluation
        )
        return result.best_rms_e_settled

    bar = None
    if progress:
        bar = tqdm(total=trials, desc=f"study {study_name}", unit="trial", disable=None)

    ran = 0

    def after_trial(study, frozen) -> None:
        nonlocal ran
        if not frozen.user_attrs.get(_SURPLUS):
            ran += 1
        if bar is not None:
            bar.n = min(_count(study, *FINISHED), trials)
            best = _best(study)
            if best is not None:
                bar.set_postfix(best=f"{best.value:.5g} (trial {best.number})", refresh=False)
            bar.refresh()
        if log is not None and not frozen.user_attrs.get(_SURPLUS):
            value = "" if frozen.value is None else f" {frozen.value:.5g}"
            params = trial_values(space, frozen.params) if frozen.params else {}
            log(f"trial {frozen.number} {frozen.state.name.lower()}{value} {params}")

    t0 = _clock()
    try:
        while True:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                optuna.storages.fail_stale_trials(study)
            finished = _count(study, *FINISHED)
            running = _count(study, "RUNNING")
            if bar is not None:
                bar.n = min(finished, trials)
                bar.refresh()
            if finished >= trials:
                break
            if timeout is not None and _clock() - t0 >= timeout:
                break
            if finished + running >= trials:
                # the rest runs in other workers: wait till it ends, or goes stale and
                # comes back as a retry to run here
                time.sleep(min(heartbeat, 5))
                continue
            study.sampler = make_sampler(space, seed, len(study.get_trials(deepcopy=False)))
            study.optimize(objective, n_trials=1, catch=(_Surplus,), callbacks=[after_trial])
    finally:
        if bar is not None:
            bar.close()
    seconds = _clock() - t0
    best = _best(study)
    best_path = None
    if best is not None:
        best_cfg = best_config(release, trial_values(space, best.params))
        best_path = out / "best_config.yml"
        text = (
            f"# best trial {best.number} of study {study_name} ({storage_name}): "
            f"held-out settled RMS e {best.value:.6g} in {cfg.n_timesteps} steps\n"
            f"# its run folder: {best.user_attrs.get('run_dir')}\n"
            f"# the searched values with this file's own budget ({best_cfg.n_timesteps} "
            f"steps, evaluated every {best_cfg.agent.eval.every}):\n"
            f"# dob train --config {best_path} --seed 0"
            f"   (-> runs/{best_cfg.agent.name}/seed_0)\n"
        )
        write_text_atomic(
            best_path,
            text + yaml.safe_dump(best_cfg.to_yaml_dict(), sort_keys=False),
            field="out",
        )
    return TuneResult(
        study_name=study_name,
        storage=storage_name,
        out=out,
        n_finished=_count(study, *FINISHED),
        n_complete=_count(study, "COMPLETE"),
        n_pruned=_count(study, "PRUNED"),
        n_failed=_count(study, "FAIL"),
        ran_here=ran,
        seconds=seconds,
        best_number=None if best is None else best.number,
        best_value=None if best is None else float(best.value),
        best_params={} if best is None else trial_values(space, best.params),
        best_config=best_path,
    )


class _Surplus(Exception):
    """A trial asked for after the study's budget was taken (by another worker)."""


def _best(study):
    done = study.get_trials(deepcopy=False, states=_states("COMPLETE"))
    return min(done, key=lambda t: t.value) if done else None
