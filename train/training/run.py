"""``dob train``: train an SB3 agent from a config, evaluate it on held-out draws, keep the best.

The workflow reads top to bottom, CleanRL-style: :func:`make_env` builds the SB3 vector env
(the native dob-env vector env through :func:`dob_env.envs.sb3.make_sb3_vec_env`, then
``VecFrameStack`` and ``VecNormalize`` as the config says), :func:`make_model` the
algorithm, :class:`HeldOutEval` scores the policy every ``dob.eval.every`` steps with the
one evaluator of :mod:`train.evaluation.evaluate` (settled RMS error on fixed validation draws) and
keeps the best model, and :func:`train` writes the run folder::

    <out>/config.yml         resolved config (dob train --config <out>/config.yml re-runs it)
    <out>/command.txt        the command line
    <out>/model.zip          final model          obs_norm.npz, vecnormalize.pkl
    <out>/best_model.zip     best on the held-out draws   best_obs_norm.npz, best_vecnormalize.pkl
    <out>/evaluations.csv    step, seconds, settled RMS, full RMS, diverged fraction
    <out>/result.json        timing and the best score
    <out>/learning_curve.png training episode return and held-out score over the steps
    <out>/tb/                TensorBoard logs (rollout/ep_rew_mean and ep_len_mean from
                             VecMonitor, train/*, eval/*)
    <out>/checkpoints/       the last dob.keep_checkpoints checkpoints (every
                             dob.checkpoint_every steps), each with a manifest
    <out>/.dob.lock          while it runs: the owner's pid and host (train.io.output_lock)

Nothing is written before the whole config has been checked: its values and ranges
(:mod:`agents.config`, :mod:`agents.hyperparams`), the env and the held-out scenario,
the memory of the rollout or replay buffer, and the model itself, which is built once
before the run folder is created (what SB3 refuses, it refuses there). The run folder is
then locked: a second process on it fails at once.

The same config and seed give the same parameters on CPU (one torch thread), and so does
:func:`resume` after a kill: a run continued from its last checkpoint (see
:mod:`train.training.checkpoint`) ends bit-identical to one that was never interrupted.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback

from agents.config import TrainConfig, algo_class, load_agent_config, policy_kwargs_objects
from agents.learned import SB3Agent
from dob_env.envs.observation import observation_names
from dob_env.envs.residual_task import DEFAULT_RESIDUAL_LIMIT
from dob_env.errors import ConfigError, DobEnvError
from dob_env.files import atomic_path, write_text_atomic
from dob_env.memory import check_allocation
from dob_env.resources import configs_root
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from train.evaluation.evaluate import check_recording, episode_metrics, run_episodes
from train.io.output_lock import OutputLock
from train.training.checkpoint import Checkpointer, load_latest
from train.training.learning_curve import write_learning_curve

__all__ = [
    "EvaluationHook",
    "HeldOutEval",
    "TrainResult",
    "check_config",
    "make_env",
    "make_model",
    "resume",
    "save_obs_norm",
    "train",
]

#: Called after each held-out evaluation with ``(step, score, final)``; what it raises
#: (``optuna.TrialPruned``) ends the training.
EvaluationHook = Callable[[int, float, bool], None]


def make_env(cfg: TrainConfig, seed: int):
    """The training VecEnv: native vector env, ``VecMonitor`` (the training episodes'
    return and length for ``rollout/ep_rew_mean``), optional frame stack, optional
    ``VecNormalize``.

    The adapter copies no info key into SB3's per-env dicts (``info_keys=()``: the
    algorithms read only ``terminal_observation`` and ``TimeLimit.truncated``, which it
    always sets, and ``VecMonitor`` adds ``episode`` itself), which saves building
    ``n_envs`` dicts per key and step. With ``dob.stagger_starts`` the sub-envs' first
    episodes are cut at lengths drawn from ``seed`` (their episodes then run out of phase).
    """
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    from dob_env.envs.sb3 import make_sb3_vec_env  # imports SB3 (torch) at module level

    stagger = seed if cfg.agent.stagger_starts else None
    env = VecMonitor(
        make_sb3_vec_env(
            cfg.env_id,
            cfg.n_envs,
            seed=seed,
            info_keys=(),
            stagger_seed=stagger,
            **cfg.agent.env_kwargs,
        )
    )
    if cfg.frame_stack > 1:
        env = VecFrameStack(env, cfg.frame_stack)
    if cfg.normalize is not None:
        norm = dict(cfg.normalize)
        norm.setdefault("gamma", cfg.hyperparams.get("gamma", 0.99))
        env = VecNormalize(env, **norm)
    return env


def make_model(cfg: TrainConfig, env, seed: int, tensorboard_log: str | None = None):
    """The SB3 algorithm of the config on ``env`` (CPU)."""
    cls = algo_class(cfg.agent.algo)
    hp = dict(cfg.hyperparams)
    if "train_freq" in hp and isinstance(hp["train_freq"], list):
        hp["train_freq"] = tuple(hp["train_freq"])
    policy, policy_kwargs = cfg.policy, policy_kwargs_objects(cfg.policy_kwargs)
    if cfg.agent.asymmetric_critic:  # the critic sees simulator truth, the actor does not
        from agents.asymmetric import ACTOR_ENTRIES, AsymmetricActorCriticPolicy

        policy = AsymmetricActorCriticPolicy
        policy_kwargs["actor_entries"] = ACTOR_ENTRIES
    try:
        model = cls(
            policy,
            env,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            **hp,
        )
    except (TypeError, ValueError, AssertionError) as exc:
        raise ConfigError(cfg.env_id, f"{cfg.agent.algo}: {exc}") from exc
    return model


def _lipschitz_projection(cfg: TrainConfig, model, env):
    """With ``dob.lipschitz_bound``: the callback that keeps the actor under it (:mod:`agents.spectral`)."""
    bound = cfg.agent.lipschitz_bound
    if bound is None:
        return None
    from agents.spectral import LipschitzProjection

    kw = cfg.agent.env_kwargs
    scale = kw.get("action_scale") or kw.get("residual_limit", DEFAULT_RESIDUAL_LIMIT)
    names = observation_names(bool(kw.get("privileged", False)))
    return LipschitzProjection(float(bound), float(scale), names, _vecnormalize(env))


def _vecnormalize(env):
    from stable_baselines3.common.vec_env import VecNormalize

    return env if isinstance(env, VecNormalize) else None


def save_obs_norm(env, path: Path) -> None:
    """The VecNormalize observation statistics as plain arrays (read without unpickling)."""
    vn = _vecnormalize(env)
    if vn is None or not vn.norm_obs:
        return
    with atomic_path(path) as tmp:
        np.savez(
            tmp,
            mean=vn.obs_rms.mean,
            var=vn.obs_rms.var,
            count=np.array(vn.obs_rms.count),
            clip_obs=np.array(vn.clip_obs),
            epsilon=np.array(vn.epsilon),
        )


def _save_model(model, env, out: Path, prefix: str = "") -> None:
    """``<prefix>model.zip``, ``<prefix>obs_norm.npz``, ``<prefix>vecnormalize.pkl`` (atomic)."""
    with atomic_path(out / f"{prefix}model.zip") as tmp:
        model.save(tmp)
    save_obs_norm(env, out / f"{prefix}obs_norm.npz")
    vn = _vecnormalize(env)
    if vn is not None:
        with atomic_path(out / f"{prefix}vecnormalize.pkl") as tmp:
            vn.save(str(tmp))


def _agent_now(cfg: TrainConfig, model, env):
    """The current policy as an :class:`agents.learned.SB3Agent` (for the evaluator)."""
    vn = _vecnormalize(env)
    mean = var = None
    clip, eps = 10.0, 1e-8
    if vn is not None and vn.norm_obs:
        mean, var = vn.obs_rms.mean.copy(), vn.obs_rms.var.copy()
        clip, eps = vn.clip_obs, vn.epsilon
    return SB3Agent.from_config(cfg, model, obs_mean=mean, obs_var=var, clip_obs=clip, epsilon=eps)


class HeldOutEval(BaseCallback):
    """Every ``every`` env steps: settled RMS error on fixed held-out draws; keep the best.

    Parameters
    ----------
    cfg : TrainConfig
    out : Path
        The run folder (``best_model.zip``, ``best_obs_norm.npz``, ``evaluations.csv``).
    on_evaluation : EvaluationHook, optional
        Called after each evaluation with ``(step, score, final)`` (``dob tune`` reports
        to Optuna there, and prunes by raising ``optuna.TrialPruned``).
    """

    def __init__(
        self, cfg: TrainConfig, out: Path, on_evaluation: EvaluationHook | None = None
    ) -> None:
        super().__init__(verbose=0)
        self.cfg = cfg
        self.out = out
        self.every = cfg.agent.eval.every
        self.on_evaluation = on_evaluation
        self.best = np.inf
        self.best_step = -1
        self._next = self.every if self.every > 0 else None
        self._t0 = time.perf_counter()
        self._seconds_before = 0.0  # spent before a resume
        self.rows: list[dict[str, Any]] = []
        #: ``{"step", "ep_rew_mean", "ep_len_mean"}`` after each rollout (the curve).
        self.rollouts: list[dict[str, float]] = []

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps: best score and step, next evaluation, rows, time."""
        return {
            "best": self.best,
            "best_step": self.best_step,
            "next": self._next,
            "rows": [dict(r) for r in self.rows],
            "rollouts": [dict(r) for r in self.rollouts],
            "seconds": self._seconds_before + time.perf_counter() - self._t0,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` (and rewrite ``evaluations.csv`` to match)."""
        self.best, self.best_step = float(state["best"]), int(state["best_step"])
        self._next = state["next"]
        self.rows = [dict(r) for r in state["rows"]]
        self.rollouts = [dict(r) for r in state.get("rollouts", [])]
        self._seconds_before, self._t0 = float(state["seconds"]), time.perf_counter()
        self._write_rows()

    def _on_rollout_end(self) -> None:
        episodes = self.model.ep_info_buffer  # VecMonitor's last 100 training episodes
        if episodes:
            self.rollouts.append(
                {
                    "step": int(self.num_timesteps),
                    "ep_rew_mean": float(np.mean([e["r"] for e in episodes])),
                    "ep_len_mean": float(np.mean([e["l"] for e in episodes])),
                }
            )

    def write_curve(self) -> Path:
        """``learning_curve.png`` of the run so far."""
        a = self.cfg.agent
        return write_learning_curve(
            self.out, self.rollouts, self.rows, title=f"{a.name} ({a.algo}, seed {a.seed})"
        )

    def _write_rows(self) -> None:
        if not self.rows:
            (self.out / "evaluations.csv").unlink(missing_ok=True)
            return
        with atomic_path(self.out / "evaluations.csv") as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            w.writeheader()
            w.writerows(self.rows)

    def _on_step(self) -> bool:
        if self._next is not None and self.num_timesteps >= self._next:
            self._next += self.every
            self.evaluate()
        return True

    def evaluate(self, final: bool = False) -> float:
        """Score the current policy, log it, and save it if it is the best so far."""
        ev = self.cfg.agent.eval
        agent = _agent_now(self.cfg, self.model, self.training_env)
        batch = run_episodes(agent, ev.scenario, ev.episodes, ev.seed)
        m = episode_metrics(batch, ev.settle)
        div = float(np.mean(batch.diverged))
        settled = m["rms_e_settled"]
        # a diverged episode scores as the worst finite one, doubled: never a gain
        worst = np.nanmax(settled) if np.isfinite(settled).any() else 1.0
        score = float(np.mean(np.where(np.isfinite(settled), settled, 2.0 * worst)))
        row = {
            "step": int(self.num_timesteps),
            "seconds": round(self._seconds_before + time.perf_counter() - self._t0, 2),
            "rms_e_settled": score,
            "rms_e": float(np.nanmean(m["rms_e"])) if np.isfinite(m["rms_e"]).any() else None,
            "diverged_fraction": div,
            "hf_power_fraction": float(np.mean(m["hf_power_fraction"])),
        }
        self.rows.append(row)
        self.logger.record("eval/rms_e_settled", score)
        self.logger.record("eval/diverged_fraction", div)
        self.logger.record("eval/hf_power_fraction", row["hf_power_fraction"])
        if score < self.best:
            self.best, self.best_step = score, int(self.num_timesteps)
            _save_model(self.model, self.training_env, self.out, "best_")
        self._write_rows()
        if self.on_evaluation is not None:
            self.on_evaluation(int(self.num_timesteps), score, final)
        return score


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` did: the run folder, the time, the best held-out score."""

    out: Path
    seconds: float
    timesteps: int
    best_rms_e_settled: float
    best_step: int

    def as_dict(self) -> dict:
        """JSON-ready."""
        return {
            "out": str(self.out),
            "seconds": round(self.seconds, 1),
            "timesteps": self.timesteps,
            "steps_per_second": round(self.timesteps / max(self.seconds, 1e-9), 1),
            "best_rms_e_settled": self.best_rms_e_settled,
            "best_step": self.best_step,
        }


def _check_out(out: Path) -> None:
    """Refuse a run folder that is a file or already holds a trained model (no writes)."""
    if out.exists() and not out.is_dir():
        raise ConfigError("out", f"{out} exists and is not a folder")
    if (out / "model.zip").exists() or (out / "best_model.zip").exists():
        raise ConfigError("out", f"{out} already holds a trained model; pass another --out")
    if (out / "config.yml").exists():
        raise ConfigError(
            "out",
            f"{out} holds an unfinished run (config.yml); continue it with "
            f"dob train --resume {out}, or pass another --out",
        )


def _command_line(command: str | None) -> str:
    return command or " ".join(shlex.quote(a) for a in sys.argv)


def _scenario_seconds(source) -> float:
    """The shortest episode [s] of ``source`` (each draw of a mixture keeps its own)."""
    if isinstance(source, ScenarioDistribution):
        return source.durations[0]
    return float(source.duration)


def check_config(cfg: TrainConfig) -> None:
    """What a config needs besides its own values: the held-out scenario and settle window.

    (The training scenario and the env arguments are checked when the env is built.)

    Raises
    ------
    ConfigError
        Naming ``dob.eval.scenario``, ``dob.eval.settle`` or ``dob.eval.episodes`` (a
        recording that would not fit in memory).
    """
    ev = cfg.agent.eval
    try:
        source = load_scenario_or_distribution(ev.scenario)
    except ConfigError as exc:
        raise ConfigError("dob.eval.scenario", exc.message) from exc
    seconds = _scenario_seconds(source)
    if ev.settle >= seconds:
        raise ConfigError(
            "dob.eval.settle",
            f"{ev.settle:g} s leaves no sample of the {seconds:g} s episodes of {ev.scenario}",
        )
    try:
        check_recording(source, ev.episodes)
    except ConfigError as exc:
        raise ConfigError("dob.eval.episodes", exc.message) from exc


def _check_buffers(cfg: TrainConfig, env) -> None:
    """The rollout or replay buffer the model will allocate, against the memory there is."""
    obs = int(np.prod(env.observation_space.shape))
    act = int(np.prod(env.action_space.shape))
    hp = cfg.hyperparams
    if "buffer_size" in hp or cfg.agent.algo in ("sac", "td3", "ddpg"):
        n = int(hp.get("buffer_size", 1_000_000))
        per = 4 * (obs * (1 if hp.get("optimize_memory_usage") else 2) + act + 3)
        field, what = "buffer_size", f"a replay buffer of {n} samples"
    else:
        n = int(hp.get("n_steps", 2048)) * cfg.n_envs
        per = 4 * (obs + act + 6)
        field, what = "n_steps", f"a rollout of {n} samples"
    check_allocation(f"{cfg.env_id}.{field}", n * per, what)


def _check_first_reset(cfg: TrainConfig) -> None:
    """Reset a copy of the training env as ``learn`` will reset its own: its draws, checked.

    The copy is built and seeded as the run's env and closed again, so the run's env,
    generators and statistics are untouched; a draw that fails (a scenario the
    distribution's load-time checks let through) fails here, before anything is written.
    """
    probe = make_env(cfg, cfg.agent.seed)
    try:
        probe.reset()
    except DobEnvError as exc:
        raise type(exc)(
            exc.field, f"{exc.message} (a draw of the training env's first reset)"
        ) from exc
    finally:
        probe.close()


def _new_model(cfg: TrainConfig, out: Path):
    """Env and model of a run from step 0: every check that can fail, before any write."""
    check_config(cfg)
    try:
        env = make_env(cfg, cfg.agent.seed)
    except ConfigError as exc:  # an env argument: name it as the config does
        if exc.field.split(".")[0] in cfg.agent.env_kwargs:
            raise ConfigError(f"dob.env_kwargs.{exc.field}", exc.message) from exc
        raise
    try:
        _check_first_reset(cfg)
    except BaseException:
        env.close()
        raise
    try:
        _check_buffers(cfg, env)
        model = make_model(cfg, env, cfg.agent.seed, tensorboard_log=str(out / "tb"))
    except BaseException:
        env.close()
        raise
    return model, env


@contextlib.contextmanager
def _threads(threads: int):
    """Torch and BLAS/LAPACK (OpenBLAS, OpenMP) each on ``threads`` threads for the run.

    ``torch.set_num_threads`` leaves numpy's OpenBLAS at one thread per core; on a busy
    machine its worker threads wait for a CPU in every small ``expm`` of a reset (the
    observer readouts of each new draw), which cost about a quarter of a 16-env rollout
    (``benchmarks/bench_training.py``). ``threadpoolctl`` (a dependency) limits them too,
    for the duration of the run only.
    """
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(int(threads))
    with threadpool_limits(limits=int(threads)):
        yield


def train(
    cfg: TrainConfig,
    out: str | Path,
    *,
    progress: bool = True,
    command: str | None = None,
    threads: int = 1,
    on_evaluation: EvaluationHook | None = None,
) -> TrainResult:
    """Train ``cfg`` (its ``dob.seed`` and ``n_timesteps``) into the run folder ``out``.

    The config is checked whole (the env and the model are built) before anything is
    written; then ``out`` is locked (:class:`train.io.output_lock.OutputLock`) for the
    whole run, and a folder this call created is removed again if the run fails before
    it has started.

    Parameters
    ----------
    cfg : TrainConfig
    out : str or Path
        The run folder (created; refused if it already holds a model, or another process
        holds its lock).
    progress : bool
        Show SB3's progress bar (only when stderr is a terminal).
    command : str, optional
        The command line to record (default: ``sys.argv``).
    threads : int
        Threads of torch and of BLAS/OpenMP (1: one process per core, and bit-identical
        reruns).
    on_evaluation : EvaluationHook, optional
        See :class:`HeldOutEval`.

    Raises
    ------
    ConfigError
        For a bad config (naming the field), an ``out`` that holds a model or is in use,
        or a write that fails (a full disk).
    """
    out = Path(out)
    lock = OutputLock(out, field="out", command=_command_line(command))
    lock.check_free()
    _check_out(out)
    with _threads(threads):
        return _train(cfg, out, lock, command, progress, on_evaluation)


def _train(cfg: TrainConfig, out: Path, lock, command, progress, on_evaluation) -> TrainResult:
    """:func:`train` after the lock and folder checks, with its threads set."""
    model, env = _new_model(cfg, out)
    created = not out.exists()
    try:
        lock.acquire()
        _check_out(out)  # again, holding the lock
        write_text_atomic(
            out / "config.yml",
            f"# resolved by dob train from {_config_label(cfg.path)}\n"
            + yaml.safe_dump(cfg.to_yaml_dict(), sort_keys=False),
        )
        write_text_atomic(out / "command.txt", _command_line(command) + "\n")
    except BaseException:
        env.close()
        lock.release()
        if created:
            with contextlib.suppress(OSError):
                for name in ("config.yml", "command.txt"):
                    (out / name).unlink(missing_ok=True)
                out.rmdir()
        raise
    try:
        callback = HeldOutEval(cfg, out, on_evaluation)
        return _learn(cfg, out, model, env, callback, progress=progress, resumed=False)
    finally:
        lock.release()


def resume(
    out: str | Path,
    *,
    progress: bool = True,
    command: str | None = None,
    threads: int = 1,
    on_evaluation: EvaluationHook | None = None,
) -> TrainResult:
    """Continue the run folder ``out`` from its last whole checkpoint to its ``n_timesteps``.

    The config is the run folder's ``config.yml``. Model, optimizer, env (physics,
    generators, ``VecNormalize``), replay buffer, generators and the held-out evaluation's
    state come back from ``out/checkpoints`` (see :mod:`train.training.checkpoint`), so the result
    is the one of an uninterrupted run. Each checkpoint is verified against its manifest
    first; a damaged newest one is passed over for the previous one, in one line on
    stderr. A run without a checkpoint starts again from step 0 in the same folder.

    Parameters
    ----------
    out : str or Path
        A ``dob train`` run folder (locked while it runs; a stale lock of a killed run is
        taken over, in one line on stderr).
    progress, command, threads, on_evaluation
        As in :func:`train`.

    Raises
    ------
    ConfigError
        If ``out`` is not a run folder, the run has already finished, another process
        holds it, or no checkpoint is whole.
    """
    out = Path(out)
    lock = OutputLock(out, field="resume", command=_command_line(command))
    lock.check_free()
    if not (out / "config.yml").is_file():
        raise ConfigError("resume", f"{out} is not a dob train run folder (no config.yml)")
    if (out / "result.json").is_file():
        raise ConfigError("resume", f"the run in {out} has finished (result.json exists)")
    cfg = load_agent_config(out / "config.yml")
    with _threads(threads), lock:
        loaded = load_latest(out, cfg, tensorboard_log=str(out / "tb"))
        callback = HeldOutEval(cfg, out, on_evaluation)
        if loaded is None:  # killed before its first checkpoint: start again
            model, env = _new_model(cfg, out)
            for name in ("best_model.zip", "best_obs_norm.npz", "best_vecnormalize.pkl"):
                (out / name).unlink(missing_ok=True)
        else:
            _, model, env, eval_state = loaded
            callback.load_state_dict(eval_state)
        try:
            history = (out / "command.txt").read_text()
        except OSError:
            history = ""
        write_text_atomic(out / "command.txt", history + _command_line(command) + "\n")
        return _learn(cfg, out, model, env, callback, progress=progress, resumed=loaded is not None)


def _learn(
    cfg: TrainConfig, out: Path, model, env, callback: HeldOutEval, *, progress: bool, resumed: bool
) -> TrainResult:
    """Learn to ``cfg.n_timesteps`` (checkpointing), then save, evaluate and report."""
    callbacks: list = [callback]
    projection = _lipschitz_projection(cfg, model, env)
    if projection is not None:  # first: it projects before an evaluation saves the model
        callbacks.insert(0, projection)
    a = cfg.agent
    if a.checkpoint_every > 0:
        callbacks.append(Checkpointer(out, a.checkpoint_every, callback, keep=a.keep_checkpoints))
    t0 = time.perf_counter()
    try:
        model.learn(
            cfg.n_timesteps - (model.num_timesteps if resumed else 0),
            callback=callbacks,
            progress_bar=progress and sys.stderr.isatty(),
            tb_log_name="run",
            reset_num_timesteps=not resumed,
        )
        seconds = time.perf_counter() - t0 + (callback._seconds_before if resumed else 0.0)
        if projection is not None:
            projection.project()
        _save_model(model, env, out)
        callback.evaluate(final=True)  # the final policy competes for "best" too
        model.logger.dump(model.num_timesteps)
    finally:
        env.close()
        logger = getattr(model, "_logger", None)  # set by learn()
        if logger is not None:
            logger.close()  # TensorBoard's writer thread and file
    callback.write_curve()
    result = TrainResult(
        out=out,
        seconds=seconds,
        timesteps=int(model.num_timesteps),
        best_rms_e_settled=float(callback.best),
        best_step=callback.best_step,
    )
    write_text_atomic(out / "result.json", json.dumps(result.as_dict(), indent=2) + "\n")
    return result


def _config_label(path: str) -> str:
    """``configs/<kind>/<name>.yaml`` for a shipped config, else the path as given."""
    if not path:
        return "a config"

    try:
        rel = Path(path).resolve().relative_to(configs_root().resolve())
    except ValueError:
        return path
    return f"configs/{rel.as_posix()}"


def default_out(cfg: TrainConfig) -> Path:
    """``runs/<name>/seed_<seed>`` (under ``$DOB_RUNS`` if set)."""
    root = Path(os.environ.get("DOB_RUNS", "runs"))
    return root / cfg.agent.name / f"seed_{cfg.agent.seed}"
