"""``dob train``: train an SB3 agent from a config, evaluate it on held-out draws, keep the best.

The workflow reads top to bottom, CleanRL-style: :func:`make_env` builds the SB3 vector env
(the native dob-env vector env through :func:`dob_env.envs.sb3.make_sb3_vec_env`, then
``VecFrameStack`` and ``VecNormalize`` as the config says), :func:`make_model` the
algorithm, :class:`HeldOutEval` scores the policy every ``dob.eval.every`` steps with the
one evaluator of :mod:`train.evaluate` (settled RMS error on fixed validation draws) and
keeps the best model, and :func:`train` writes the run folder::

    <out>/config.yml         resolved config (dob train --config <out>/config.yml re-runs it)
    <out>/command.txt        the command line
    <out>/model.zip          final model          obs_norm.npz, vecnormalize.pkl
    <out>/best_model.zip     best on the held-out draws   best_obs_norm.npz, best_vecnormalize.pkl
    <out>/evaluations.csv    step, seconds, settled RMS, full RMS, diverged fraction
    <out>/result.json        timing and the best score
    <out>/tb/                TensorBoard logs
    <out>/checkpoints/       the last checkpoint (every dob.checkpoint_every steps)

The same config and seed give the same parameters on CPU (one torch thread), and so does
:func:`resume` after a kill: a run continued from its last checkpoint (see
:mod:`train.checkpoint`) ends bit-identical to one that was never interrupted.
"""

from __future__ import annotations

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

from dob_env.errors import ConfigError
from train.agent_config import TrainConfig, algo_class, load_agent_config, policy_kwargs_objects
from train.checkpoint import (
    Checkpointer,
    atomic_path,
    latest_checkpoint,
    load_checkpoint,
    restore_best,
    write_text_atomic,
)

__all__ = [
    "EvaluationHook",
    "HeldOutEval",
    "TrainResult",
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
    """The training VecEnv: native vector env, optional frame stack, optional VecNormalize.

    The adapter copies no info key into SB3's per-env dicts (``info_keys=()``: the
    algorithms read only ``terminal_observation`` and ``TimeLimit.truncated``, which it
    always sets), which saves building ``n_envs`` dicts per key and step.
    """
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    from dob_env.envs.sb3 import make_sb3_vec_env

    env = make_sb3_vec_env(cfg.env_id, cfg.n_envs, seed=seed, info_keys=(), **cfg.agent.env_kwargs)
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
    try:
        return cls(
            cfg.policy,
            env,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs_objects(cfg.policy_kwargs),
            **hp,
        )
    except (TypeError, ValueError, AssertionError) as exc:
        raise ConfigError(cfg.env_id, f"{cfg.agent.algo}: {exc}") from exc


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
    from agents.learned import SB3Agent

    vn = _vecnormalize(env)
    mean = var = None
    clip, eps = 10.0, 1e-8
    if vn is not None and vn.norm_obs:
        mean, var = vn.obs_rms.mean.copy(), vn.obs_rms.var.copy()
        clip, eps = vn.clip_obs, vn.epsilon
    return SB3Agent.from_config(cfg, model, obs_mean=mean, obs_var=var, clip_obs=clip, epsilon=eps)


def _callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class HeldOutEval(_callback_base()):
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

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint keeps: best score and step, next evaluation, rows, time."""
        return {
            "best": self.best,
            "best_step": self.best_step,
            "next": self._next,
            "rows": [dict(r) for r in self.rows],
            "seconds": self._seconds_before + time.perf_counter() - self._t0,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state_dict` (and rewrite ``evaluations.csv`` to match)."""
        self.best, self.best_step = float(state["best"]), int(state["best_step"])
        self._next = state["next"]
        self.rows = [dict(r) for r in state["rows"]]
        self._seconds_before, self._t0 = float(state["seconds"]), time.perf_counter()
        self._write_rows()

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
        from train.evaluate import episode_metrics, run_episodes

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


def _prepare_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError("out", f"{out} exists and is not a folder")
    if (out / "model.zip").exists() or (out / "best_model.zip").exists():
        raise ConfigError("out", f"{out} already holds a trained model; pass another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("out", f"cannot create {out}: {exc.strerror}") from exc


def _command_line(command: str | None) -> str:
    return command or " ".join(shlex.quote(a) for a in sys.argv)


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

    Parameters
    ----------
    cfg : TrainConfig
    out : str or Path
        The run folder (created; refused if it already holds a model).
    progress : bool
        Show SB3's progress bar.
    command : str, optional
        The command line to record (default: ``sys.argv``).
    threads : int
        ``torch.set_num_threads`` (1: one process per core, and bit-identical reruns).
    on_evaluation : EvaluationHook, optional
        See :class:`HeldOutEval`.
    """
    import torch

    out = Path(out)
    _prepare_out(out)
    torch.set_num_threads(int(threads))
    seed = cfg.agent.seed
    write_text_atomic(
        out / "config.yml",
        f"# resolved by dob train from {_config_label(cfg.path)}\n"
        + yaml.safe_dump(cfg.to_yaml_dict(), sort_keys=False),
    )
    (out / "command.txt").write_text(_command_line(command) + "\n")
    env = make_env(cfg, seed)
    model = make_model(cfg, env, seed, tensorboard_log=str(out / "tb"))
    callback = HeldOutEval(cfg, out, on_evaluation)
    return _learn(cfg, out, model, env, callback, progress=progress, resumed=False)


def resume(
    out: str | Path,
    *,
    progress: bool = True,
    command: str | None = None,
    threads: int = 1,
    on_evaluation: EvaluationHook | None = None,
) -> TrainResult:
    """Continue the run folder ``out`` from its last checkpoint to its ``n_timesteps``.

    The config is the run folder's ``config.yml``. Model, optimizer, env (physics,
    generators, ``VecNormalize``), replay buffer, generators and the held-out evaluation's
    state come back from ``out/checkpoints`` (see :mod:`train.checkpoint`), so the result
    is the one of an uninterrupted run. A run without a checkpoint starts again from step 0
    in the same folder.

    Parameters
    ----------
    out : str or Path
        A ``dob train`` run folder.
    progress, command, threads, on_evaluation
        As in :func:`train`.

    Raises
    ------
    ConfigError
        If ``out`` is not a run folder or the run has already finished.
    """
    import torch

    out = Path(out)
    if not (out / "config.yml").is_file():
        raise ConfigError("--resume", f"{out} is not a dob train run folder (no config.yml)")
    if (out / "result.json").is_file():
        raise ConfigError("--resume", f"the run in {out} has finished (result.json exists)")
    cfg = load_agent_config(out / "config.yml")
    torch.set_num_threads(int(threads))
    with open(out / "command.txt", "a") as f:
        f.write(_command_line(command) + "\n")
    checkpoint = latest_checkpoint(out)
    callback = HeldOutEval(cfg, out, on_evaluation)
    if checkpoint is None:  # killed before its first checkpoint: start again
        for name in ("best_model.zip", "best_obs_norm.npz", "best_vecnormalize.pkl"):
            (out / name).unlink(missing_ok=True)
        env = make_env(cfg, cfg.agent.seed)
        model = make_model(cfg, env, cfg.agent.seed, tensorboard_log=str(out / "tb"))
        return _learn(cfg, out, model, env, callback, progress=progress, resumed=False)
    restore_best(checkpoint, out)
    model, env, eval_state = load_checkpoint(checkpoint, cfg, tensorboard_log=str(out / "tb"))
    callback.load_state_dict(eval_state)
    return _learn(cfg, out, model, env, callback, progress=progress, resumed=True)


def _learn(
    cfg: TrainConfig, out: Path, model, env, callback: HeldOutEval, *, progress: bool, resumed: bool
) -> TrainResult:
    """Learn to ``cfg.n_timesteps`` (checkpointing), then save, evaluate and report."""
    callbacks: list = [callback]
    if cfg.agent.checkpoint_every > 0:
        callbacks.append(Checkpointer(out, cfg.agent.checkpoint_every, callback))
    t0 = time.perf_counter()
    try:
        model.learn(
            cfg.n_timesteps - (model.num_timesteps if resumed else 0),
            callback=callbacks,
            progress_bar=progress,
            tb_log_name="run",
            reset_num_timesteps=not resumed,
        )
        seconds = time.perf_counter() - t0 + (callback._seconds_before if resumed else 0.0)
        _save_model(model, env, out)
        callback.evaluate(final=True)  # the final policy competes for "best" too
        model.logger.dump(model.num_timesteps)
    finally:
        env.close()
        logger = getattr(model, "_logger", None)  # set by learn()
        if logger is not None:
            logger.close()  # TensorBoard's writer thread and file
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
    from dob_env.resources import configs_root

    try:
        rel = Path(path).resolve().relative_to(configs_root().resolve())
    except ValueError:
        return path
    return f"configs/{rel.as_posix()}"


def default_out(cfg: TrainConfig) -> Path:
    """``runs/<name>/seed_<seed>`` (under ``$DOB_RUNS`` if set)."""
    root = Path(os.environ.get("DOB_RUNS", "runs"))
    return root / cfg.agent.name / f"seed_{cfg.agent.seed}"
