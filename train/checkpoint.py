"""Checkpoints of a ``dob train`` run, and resuming from the last one with nothing lost.

Every ``dob.checkpoint_every`` env steps, at the first rollout boundary past it (the start
of SB3's ``collect_rollouts``, after the previous update: PPO's rollout of
``n_steps * n_envs`` steps, or one ``train_freq`` step for SAC/TD3), :class:`Checkpointer`
writes ``<run>/checkpoints/step_<N>/``:

=====================  ==============================================================
``model.zip``          the SB3 model (``model.save``): parameters, optimizer states,
                       step counter, ``_last_obs``, episode buffers, schedules
``replay_buffer.pkl``  the replay buffer (off-policy algorithms only)
``env.pkl``            the training env: the native vector env whole (physics state,
                       noise blocks, scenarios and each sub-env's ``np_random``), the
                       frame stack, ``VecNormalize`` with its running return
``state.pkl``          the random generators (python ``random``, numpy's global one,
                       torch's, the action space's) and the :class:`HeldOutEval` state
``best/``              the best model so far, as the run folder had it at that step
``checkpoint.json``    step, time and files, for people
=====================  ==============================================================

Nothing SB3 already saves is saved again by hand; what is written here is what SB3 has no
save for: the env (``VecNormalize.save`` drops the running discounted return, and there is
no save for a vector env's physics state) and the generators (``BaseAlgorithm.load``
re-seeds them all from the model's seed).

A checkpoint is written into a temporary folder, renamed into place, and only then named
by ``checkpoints/latest.json`` (written to a temporary file and ``os.replace``\\ d); the
previous checkpoint is removed after that. A kill at any moment leaves ``latest.json``
naming a complete checkpoint.

A checkpoint unpickles Python objects when loaded (as SB3 model zips do): resume only run
folders you wrote.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import random
import shutil
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dob_env.errors import ConfigError

__all__ = [
    "CHECKPOINTS",
    "Checkpointer",
    "atomic_path",
    "latest_checkpoint",
    "load_checkpoint",
    "restore_best",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
    "write_text_atomic",
]

#: Folder of a run folder holding the checkpoints.
CHECKPOINTS = "checkpoints"
#: File naming the last complete checkpoint.
LATEST = "latest.json"
#: Files of the run folder's best model, copied into each checkpoint.
BEST_FILES = ("best_model.zip", "best_obs_norm.npz", "best_vecnormalize.pkl")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a folder be opened
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it (``os.replace``) when all went well.

    The temporary name keeps the suffix (SB3 and numpy add ``.zip``/``.npz`` otherwise).

    Examples
    --------
    >>> with atomic_path(out / "model.zip") as tmp:  # doctest: +SKIP
    ...     model.save(tmp)
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        _fsync_file(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


# ---- random generators
def rng_state(model) -> dict[str, Any]:
    """Every generator training draws from: python, numpy's global, torch's, the action space's."""
    import torch

    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002  (SB3's buffers draw from it)
        "torch": torch.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state,
    }


def set_rng_state(model, state: dict[str, Any]) -> None:
    """Put back what :func:`rng_state` returned."""
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])
    model.action_space.np_random.bit_generator.state = state["action_space"]


# ---- the env chain (native vector env, VecFrameStack, VecNormalize)
def _env_state(env) -> dict[str, Any]:
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    state: dict[str, Any] = {"stacked_obs": None, "vecnormalize": None, "returns": None}
    e = env
    if isinstance(e, VecNormalize):
        state["vecnormalize"], state["returns"] = e, e.returns.copy()
        e = e.venv
    if isinstance(e, VecFrameStack):
        state["stacked_obs"] = e.stacked_obs
        e = e.venv
    state["base"] = e  # the SB3 adapter of the native vector env, pickled whole
    state["base_seeds"] = list(e._seeds)  # what the next reset() would seed
    return state


def _restore_env(state: dict[str, Any], frame_stack: int):
    from stable_baselines3.common.vec_env import VecFrameStack

    env = state["base"]
    if frame_stack > 1:
        env = VecFrameStack(env, frame_stack)
        env.stacked_obs = state["stacked_obs"]
    vn = state["vecnormalize"]
    if vn is not None:
        vn.set_venv(env)  # what VecNormalize.load does; it zeroes the running return
        vn.returns = state["returns"]
        env = vn
    return env


# ---- save / load
def _checkpoint_root(run_dir: Path) -> Path:
    return Path(run_dir) / CHECKPOINTS


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The folder of the last complete checkpoint of ``run_dir`` (``None``: there is none)."""
    root = _checkpoint_root(Path(run_dir))
    try:
        latest = json.loads((root / LATEST).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise ConfigError("resume", f"cannot read {root / LATEST}: {exc}") from exc
    path = root / str(latest.get("dir", ""))
    if not (path / "model.zip").is_file():
        raise ConfigError("resume", f"{root / LATEST} names {path}, which holds no model.zip")
    return path


def save_checkpoint(run_dir: str | Path, model, eval_state: dict[str, Any]) -> Path:
    """Write a checkpoint of ``model`` (and its env) into ``run_dir/checkpoints``.

    Parameters
    ----------
    run_dir : str or Path
        The run folder.
    model : stable_baselines3.common.base_class.BaseAlgorithm
        At a rollout boundary.
    eval_state : dict
        :meth:`train.training.HeldOutEval.state_dict`.

    Returns
    -------
    Path
        The checkpoint folder (named by ``checkpoints/latest.json`` on return).
    """
    run_dir = Path(run_dir)
    root = _checkpoint_root(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    step = int(model.num_timesteps)
    name = f"step_{step}"
    final = root / name
    current = latest_checkpoint(run_dir)
    if current is not None and current.name == name:
        return final  # resumed from this very checkpoint
    tmp = root / f".tmp-{name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    files = ["model.zip", "env.pkl", "state.pkl"]
    model.save(tmp / "model.zip")
    if getattr(model, "replay_buffer", None) is not None:
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        files.append("replay_buffer.pkl")
    with open(tmp / "env.pkl", "wb") as f:
        pickle.dump(_env_state(model.get_env()), f, protocol=pickle.HIGHEST_PROTOCOL)
    state = {"step": step, "rng": rng_state(model), "eval": eval_state}
    with open(tmp / "state.pkl", "wb") as f:
        pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
    best = [n for n in BEST_FILES if (run_dir / n).is_file()]
    if best:
        (tmp / "best").mkdir()
        for n in best:
            shutil.copy2(run_dir / n, tmp / "best" / n)
    (tmp / "checkpoint.json").write_text(
        json.dumps({"step": step, "time": time.time(), "files": files, "best": best}, indent=2)
        + "\n"
    )
    for p in tmp.rglob("*"):
        if p.is_file():
            _fsync_file(p)
    if final.exists():  # a leftover of a run killed before it named this one latest
        shutil.rmtree(final)
    os.rename(tmp, final)
    _fsync_dir(root)
    write_text_atomic(root / LATEST, json.dumps({"step": step, "dir": name}) + "\n")
    for old in root.iterdir():  # the previous checkpoint and any killed writes
        if old.is_dir() and old.name != name:
            shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(path: str | Path, cfg, **load_kwargs):
    """Rebuild the model, its env and the evaluation state from a checkpoint folder.

    Parameters
    ----------
    path : str or Path
        A folder returned by :func:`latest_checkpoint`.
    cfg : TrainConfig
        The run's config (its algorithm and frame stack).
    **load_kwargs
        Passed to the algorithm's ``load`` (``tensorboard_log``, ...).

    Returns
    -------
    model, env, eval_state : tuple
        The generators are put back after loading (``load`` re-seeds them).
    """
    from train.agent_config import algo_class

    path = Path(path)
    with open(path / "env.pkl", "rb") as f:
        env_state = pickle.load(f)
    with open(path / "state.pkl", "rb") as f:
        state = pickle.load(f)
    env = _restore_env(env_state, cfg.frame_stack)
    cls = algo_class(cfg.agent.algo)
    model = cls.load(path / "model.zip", env=env, device="cpu", force_reset=False, **load_kwargs)
    if (path / "replay_buffer.pkl").is_file():
        model.load_replay_buffer(path / "replay_buffer.pkl", truncate_last_traj=False)
    env_state["base"]._seeds = env_state["base_seeds"]  # load() seeded the next reset
    set_rng_state(model, state["rng"])
    return model, env, state["eval"]


def restore_best(path: str | Path, run_dir: str | Path) -> None:
    """Put the checkpoint's best-model files back into the run folder (atomically)."""
    best = Path(path) / "best"
    run_dir = Path(run_dir)
    for n in BEST_FILES:
        src = best / n
        if src.is_file():
            with atomic_path(run_dir / n) as tmp:
                shutil.copy2(src, tmp)
        elif (run_dir / n).exists():
            (run_dir / n).unlink()  # written after the checkpoint: it will be again


def _callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class Checkpointer(_callback_base()):
    """Save a checkpoint at the first rollout boundary at or past every ``every`` steps.

    Parameters
    ----------
    run_dir : Path
    every : int
        Env steps between checkpoints (> 0).
    held_out : HeldOutEval
        Its :meth:`~train.training.HeldOutEval.state_dict` goes into each checkpoint.
    """

    def __init__(self, run_dir: Path, every: int, held_out) -> None:
        super().__init__(verbose=0)
        self.run_dir = Path(run_dir)
        self.every = int(every)
        self.held_out = held_out
        self._next: int | None = None
        self.saved: list[int] = []

    def _on_training_start(self) -> None:
        step = int(self.model.num_timesteps)
        self._next = (step // self.every + 1) * self.every

    def _on_rollout_start(self) -> None:
        step = int(self.model.num_timesteps)
        if self._next is not None and step >= self._next:
            save_checkpoint(self.run_dir, self.model, self.held_out.state_dict())
            self.saved.append(step)
            self._next = (step // self.every + 1) * self.every

    def _on_step(self) -> bool:
        return True
