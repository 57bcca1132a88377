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
``checkpoint.json``    the manifest: step, time, and the size and SHA-256 of every file
=====================  ==============================================================

Nothing SB3 already saves is saved again by hand; what is written here is what SB3 has no
save for: the env (``VecNormalize.save`` drops the running discounted return, and there is
no save for a vector env's physics state) and the generators (``BaseAlgorithm.load``
re-seeds them all from the model's seed).

A checkpoint is written into a temporary folder, renamed into place, and only then named
by ``checkpoints/latest.json`` (written to a temporary file and ``os.replace``\\ d); the
checkpoints beyond the last ``dob.keep_checkpoints`` (default 2) are removed after that.
A kill at any moment leaves ``latest.json`` naming a complete checkpoint.

Before ``--resume`` uses a checkpoint, :func:`verify_checkpoint` compares every file with
the size and hash its manifest recorded. If the newest is damaged (a truncated file, a
disk error), :func:`load_latest` resumes from the previous one and says so in one line;
if ``latest.json`` itself is damaged, it resumes from the newest whole checkpoint folder,
in one line too; if none is whole, it is one :class:`ConfigError`.

A checkpoint unpickles Python objects when loaded (as SB3 model zips do): resume only run
folders you wrote.
"""

from __future__ import annotations

import json
import os
import pickle
import random
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.config import algo_class
from dob_env.errors import ConfigError
from dob_env.files import (
    atomic_path,
    fsync_dir,
    fsync_file,
    sha256_file,
    write_error,
    write_text_atomic,
)

__all__ = [
    "CHECKPOINTS",
    "Checkpointer",
    "atomic_path",
    "checkpoint_folders",
    "latest_checkpoint",
    "load_checkpoint",
    "load_latest",
    "restore_best",
    "rng_state",
    "save_checkpoint",
    "set_rng_state",
    "verify_checkpoint",
    "write_text_atomic",
]

#: Folder of a run folder holding the checkpoints.
CHECKPOINTS = "checkpoints"
#: File naming the last complete checkpoint.
LATEST = "latest.json"
#: Files of the run folder's best model, copied into each checkpoint.
BEST_FILES = ("best_model.zip", "best_obs_norm.npz", "best_vecnormalize.pkl")


#: Files every checkpoint holds.
REQUIRED = ("model.zip", "env.pkl", "state.pkl")


def _step_of(folder: Path) -> int | None:
    name = folder.name
    if not name.startswith("step_") or not name[5:].isdigit():
        return None
    return int(name[5:])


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


# ---- the env chain (native vector env, VecMonitor, VecFrameStack, VecNormalize)
def _env_state(env) -> dict[str, Any]:
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    state: dict[str, Any] = {
        "stacked_obs": None,
        "vecnormalize": None,
        "returns": None,
        "monitor": None,
    }
    e = env
    if isinstance(e, VecNormalize):
        state["vecnormalize"], state["returns"] = e, e.returns.copy()
        e = e.venv
    if isinstance(e, VecFrameStack):
        state["stacked_obs"] = e.stacked_obs
        e = e.venv
    if isinstance(e, VecMonitor):  # the episodes in progress (rollout/ep_rew_mean)
        state["monitor"] = {
            "returns": e.episode_returns.copy(),
            "lengths": e.episode_lengths.copy(),
            "count": e.episode_count,
        }
        e = e.venv
    state["base"] = e  # the SB3 adapter of the native vector env, pickled whole
    state["base_seeds"] = list(e._seeds)  # what the next reset() would seed
    return state


def _restore_env(state: dict[str, Any], frame_stack: int):
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor

    env = VecMonitor(state["base"])
    monitor = state.get("monitor")  # absent from checkpoints written before VecMonitor
    if monitor is not None:
        env.episode_returns = monitor["returns"]
        env.episode_lengths = monitor["lengths"]
        env.episode_count = monitor["count"]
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
    """The checkpoint folder ``checkpoints/latest.json`` names (``None``: there is none).

    It is the newest one written; :func:`verify_checkpoint` says whether it is whole.
    """
    root = _checkpoint_root(Path(run_dir))
    try:
        latest = json.loads((root / LATEST).read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise ConfigError("resume", f"cannot read {root / LATEST}: {exc}") from exc
    name = latest.get("dir") if isinstance(latest, dict) else None
    # only a checkpoint folder's own name (step_<N>): never a path out of checkpoints/
    if not isinstance(name, str) or _step_of(Path(name)) is None or name != Path(name).name:
        raise ConfigError("resume", f"{root / LATEST} does not name a checkpoint folder")
    return root / name


def checkpoint_folders(run_dir: str | Path) -> list[Path]:
    """The checkpoint folders of ``run_dir``, newest step first (temporary ones left out)."""
    root = _checkpoint_root(Path(run_dir))
    if not root.is_dir():
        return []
    steps = [(_step_of(p), p) for p in root.iterdir() if p.is_dir()]
    return [p for step, p in sorted((x for x in steps if x[0] is not None), reverse=True)]


def _manifest(folder: Path) -> dict[str, dict[str, Any]]:
    """``{relative path: {"bytes", "sha256"}}`` of every file of a checkpoint folder."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != "checkpoint.json":
            out[p.relative_to(folder).as_posix()] = {
                "bytes": p.stat().st_size,
                "sha256": sha256_file(p),
            }
    return out


def verify_checkpoint(path: str | Path) -> str | None:
    """``None`` if the checkpoint folder ``path`` is whole, else what is wrong (one phrase).

    Every file its manifest (``checkpoint.json``) lists must have the recorded size and
    SHA-256, and the model, env and state files must be among them. A manifest without
    sizes (written by an older dob-env) is checked for the files only.
    """
    path = Path(path)
    try:
        manifest = json.loads((path / "checkpoint.json").read_text())
    except FileNotFoundError:
        return "no checkpoint.json (manifest)"
    except (OSError, ValueError) as exc:
        return f"its manifest checkpoint.json cannot be read ({exc})"
    files = manifest.get("files") if isinstance(manifest, dict) else None
    step = manifest.get("step") if isinstance(manifest, dict) else None
    if step is not None and _step_of(path) is not None and step != _step_of(path):
        return f"its manifest is of step {step!r}, not {_step_of(path)}"
    if isinstance(files, list):  # an older manifest: names only
        missing = [n for n in REQUIRED if n not in files or not (path / n).is_file()]
        return f"{missing[0]} is missing" if missing else None
    if not isinstance(files, dict):
        return "its manifest checkpoint.json lists no files"
    for name in REQUIRED:
        if name not in files:
            return f"its manifest lists no {name}"
    for name, entry in files.items():
        p = path / name
        try:
            size = p.stat().st_size
        except OSError:
            return f"{name} is missing"
        if not isinstance(entry, dict) or size != entry.get("bytes"):
            want = entry.get("bytes") if isinstance(entry, dict) else "?"
            return f"{name} has {size} bytes, the manifest says {want}"
        if sha256_file(p) != entry.get("sha256"):
            return f"{name} does not match the SHA-256 of its manifest"
    return None


def save_checkpoint(
    run_dir: str | Path, model, eval_state: dict[str, Any], *, keep: int = 2
) -> Path:
    """Write a checkpoint of ``model`` (and its env) into ``run_dir/checkpoints``.

    Parameters
    ----------
    run_dir : str or Path
        The run folder.
    model : stable_baselines3.common.base_class.BaseAlgorithm
        At a rollout boundary.
    eval_state : dict
        :meth:`train.training.run.HeldOutEval.state_dict`.
    keep : int
        Checkpoints kept, this one included (the older ones are removed).

    Returns
    -------
    Path
        The checkpoint folder (named by ``checkpoints/latest.json`` on return).

    Raises
    ------
    ConfigError
        Naming ``out`` when the disk is full (or read-only); the previous checkpoints
        stay as they were, the partial one is removed.
    """
    run_dir = Path(run_dir)
    root = _checkpoint_root(run_dir)
    step = int(model.num_timesteps)
    name = f"step_{step}"
    final = root / name
    try:
        current = latest_checkpoint(run_dir)
    except ConfigError:  # a damaged pointer: this checkpoint replaces it
        current = None
    if current is not None and current.name == name:
        return final  # resumed from this very checkpoint
    tmp = root / f".tmp-{name}-{os.getpid()}"
    try:
        root.mkdir(parents=True, exist_ok=True)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        _write_checkpoint(tmp, run_dir, model, eval_state, step)
        if final.exists():  # a leftover of a run killed before it named this one latest
            shutil.rmtree(final)
        os.rename(tmp, final)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise write_error("out", final, exc) from exc
    fsync_dir(root)
    write_text_atomic(root / LATEST, json.dumps({"step": step, "dir": name}) + "\n")
    for old in checkpoint_folders(run_dir)[max(1, int(keep)) :]:
        shutil.rmtree(old, ignore_errors=True)
    for old in root.iterdir():  # killed writes
        if old.is_dir() and old.name.startswith(".tmp-"):
            shutil.rmtree(old, ignore_errors=True)
    return final


def _write_checkpoint(tmp: Path, run_dir: Path, model, eval_state, step: int) -> None:
    """The files of one checkpoint, then its manifest, all flushed to disk."""
    model.save(tmp / "model.zip")
    if getattr(model, "replay_buffer", None) is not None:
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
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
    for p in tmp.rglob("*"):
        if p.is_file():
            fsync_file(p)
    manifest = {"step": step, "time": time.time(), "files": _manifest(tmp), "best": best}
    (tmp / "checkpoint.json").write_text(json.dumps(manifest, indent=2) + "\n")
    fsync_file(tmp / "checkpoint.json")


def load_checkpoint(path: str | Path, cfg, **load_kwargs):
    """Rebuild the model, its env and the evaluation state from a checkpoint folder.

    Parameters
    ----------
    path : str or Path
        A checkpoint folder (see :func:`load_latest`, which verifies it first).
    cfg : TrainConfig
        The run's config (its algorithm and frame stack).
    **load_kwargs
        Passed to the algorithm's ``load`` (``tensorboard_log``, ...).

    Returns
    -------
    model, env, eval_state : tuple
        The generators are put back after loading (``load`` re-seeds them).
    """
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


def _note(line: str) -> None:
    sys.stderr.write(line + "\n")


def load_latest(
    run_dir: str | Path, cfg, *, report: Callable[[str], None] | None = None, **load_kwargs
):
    """Load the newest whole checkpoint of ``run_dir``, falling back past damaged ones.

    The candidates are the checkpoint ``latest.json`` names, then the others, newest
    first. Each is verified (:func:`verify_checkpoint`) and loaded; the first that
    passes both is used. When it is not the newest, ``report`` gets one line naming the
    damaged checkpoint(s) and the one used, the damaged ones are removed, and
    ``latest.json`` names the one used. A damaged ``latest.json`` (not JSON, or naming no
    ``step_<N>`` folder) is passed over the same way: the newest whole checkpoint folder
    is used, in one line, and ``latest.json`` names it again. Its best-model files are put back in the run
    folder (:func:`restore_best`).

    Parameters
    ----------
    run_dir : str or Path
    cfg : TrainConfig
    report : callable, optional
        Receives the one line about a fallback (default: stderr).
    **load_kwargs
        Passed to :func:`load_checkpoint`.

    Returns
    -------
    tuple or None
        ``(path, model, env, eval_state)``, or ``None`` if the run has no checkpoint.

    Raises
    ------
    ConfigError
        Naming ``--resume``, if there are checkpoints but none is whole.
    """
    report = _note if report is None else report
    run_dir = Path(run_dir)
    root = _checkpoint_root(run_dir)
    try:
        named = latest_checkpoint(run_dir)
        named_problem = None
    except ConfigError as exc:
        named, named_problem = None, exc.message
    candidates = [] if named is None else [named]
    candidates += [p for p in checkpoint_folders(run_dir) if named is None or p != named]
    if not candidates:
        if named_problem is not None:
            raise ConfigError("--resume", f"{named_problem}, and there is no checkpoint folder")
        return None
    damaged: list[tuple[Path, str]] = []
    for path in candidates:
        problem = "missing" if not path.is_dir() else verify_checkpoint(path)
        if problem is None:
            try:
                model, env, eval_state = load_checkpoint(path, cfg, **load_kwargs)
            except Exception as exc:  # any unpickling or SB3 failure
                problem = f"cannot be loaded ({type(exc).__name__}: {exc})".splitlines()[0]
        if problem is not None:
            damaged.append((path, problem))
            continue
        if named_problem is not None:  # the pointer, not a checkpoint, was damaged
            said = "".join(f"; damaged checkpoint {p.name}: {why}" for p, why in damaged)
            report(
                f"note: {named_problem}{said}; resuming from {path.name}, the newest whole "
                "checkpoint (verified against its checkpoint.json)"
            )
        elif damaged:
            said = "; ".join(f"{p.name}: {why}" for p, why in damaged)
            report(f"note: damaged checkpoint ({said}); resuming from {path.name}")
        if damaged or named_problem is not None:
            for p, _ in damaged:
                if p.is_dir() and (_step_of(p) or 0) > (_step_of(path) or 0):
                    shutil.rmtree(p, ignore_errors=True)
            step = _step_of(path)
            write_text_atomic(root / LATEST, json.dumps({"step": step, "dir": path.name}) + "\n")
        restore_best(path, run_dir)
        return path, model, env, eval_state
    said = "; ".join(
        ([] if named_problem is None else [named_problem])
        + [f"{p.name}: {why}" for p, why in damaged]
    )
    raise ConfigError("--resume", f"no whole checkpoint in {root} ({said})")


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


class Checkpointer(BaseCallback):
    """Save a checkpoint at the first rollout boundary at or past every ``every`` steps.

    Parameters
    ----------
    run_dir : Path
    every : int
        Env steps between checkpoints (> 0).
    held_out : HeldOutEval
        Its :meth:`~train.training.run.HeldOutEval.state_dict` goes into each checkpoint.
    keep : int
        Checkpoints kept (``dob.keep_checkpoints``).
    """

    def __init__(self, run_dir: Path, every: int, held_out, keep: int = 2) -> None:
        super().__init__(verbose=0)
        self.run_dir = Path(run_dir)
        self.every = int(every)
        self.keep = int(keep)
        self.held_out = held_out
        self._next: int | None = None
        self.saved: list[int] = []

    def _on_training_start(self) -> None:
        step = int(self.model.num_timesteps)
        self._next = (step // self.every + 1) * self.every

    def _on_rollout_start(self) -> None:
        step = int(self.model.num_timesteps)
        if self._next is not None and step >= self._next:
            save_checkpoint(self.run_dir, self.model, self.held_out.state_dict(), keep=self.keep)
            self.saved.append(step)
            self._next = (step // self.every + 1) * self.every

    def _on_step(self) -> bool:
        return True
