"""Learned agents: a stable-baselines3 model from a ``dob train`` run folder.

A run folder holds ``config.yml`` (the resolved training config), ``model.zip`` (or
``best_model.zip``), ``obs_norm.npz`` (the ``VecNormalize`` observation statistics as
plain arrays) and ``vecnormalize.pkl`` (the same, pickled, for SB3 and RL Zoo users).

SB3 model zips unpickle Python objects when loaded, which can run code. So a model loads
only from :data:`SHIPPED_DIR` (the agents this package ships) or with ``trust=True``
(``dob evaluate --trust``). The observation statistics are read from ``obs_norm.npz``
with ``allow_pickle=False``, never from the pickle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent, batched
from dob_env.config import read_yaml
from dob_env.envs.residual_task import DEFAULT_RESIDUAL_LIMIT
from dob_env.errors import ConfigError

__all__ = ["SHIPPED_DIR", "SB3Agent", "is_shipped", "load_run"]

#: The trained agents this package ships (``agents/models/<name>/``).
SHIPPED_DIR = Path(__file__).resolve().parent / "models"
#: Files of a run folder, in order of preference for the policy.
MODEL_FILES = ("best_model.zip", "model.zip")
#: The observation statistics saved with each model file.
NORM_FILES = {"best_model.zip": "best_obs_norm.npz", "model.zip": "obs_norm.npz"}


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` lies inside :data:`SHIPPED_DIR`."""
    try:
        Path(path).resolve().relative_to(SHIPPED_DIR.resolve())
    except ValueError:
        return False
    return True


class SB3Agent(Agent):
    """An SB3 policy with its observation normalization and frame stack.

    Parameters
    ----------
    name : str
    model : stable_baselines3.common.base_class.BaseAlgorithm
    kind : {"residual", "gain"}
    env_kwargs : dict
        The env arguments it was trained with (``base``, ``controller``, ``action_scale``,
        ...; ``scenario`` removed).
    obs_mean, obs_var : ndarray, optional
        ``VecNormalize`` statistics of the (stacked) observation; ``None``: no normalization.
    clip_obs, epsilon : float
        ``VecNormalize``'s clip and epsilon.
    frame_stack : int
        Observations stacked as ``VecFrameStack`` does (oldest first); the stack is the
        ``state`` of :meth:`predict`.
    seeds : tuple of int
        Training seed(s).
    task_kwargs : dict, optional
        For gain agents: the gain task arguments.
    """

    def __init__(
        self,
        name: str,
        model,
        *,
        kind: str = "residual",
        env_kwargs: dict | None = None,
        obs_mean=None,
        obs_var=None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        frame_stack: int = 1,
        seeds: tuple[int, ...] = (),
        description: str = "",
        task_kwargs: dict | None = None,
    ) -> None:
        super().__init__(name, description)
        self.kind = kind
        self.model = model
        self._env_kwargs = dict(env_kwargs or {})
        self._env_kwargs.pop("scenario", None)
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, np.float64)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.frame_stack = int(frame_stack)
        self._seeds = tuple(seeds)
        self.task_kwargs = dict(task_kwargs or {})
        self._frame_dim = model.observation_space.shape[0] // self.frame_stack
        #: Whether the policy is recurrent (``predict``'s state is then its LSTM state).
        self.recurrent = hasattr(getattr(model, "policy", None), "lstm_actor")
        if self.recurrent and self.frame_stack > 1:
            raise ConfigError("frame_stack", "a recurrent policy keeps its own memory: use 1")

    @classmethod
    def from_config(
        cls,
        cfg,
        model,
        *,
        obs_mean=None,
        obs_var=None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        name: str | None = None,
        description: str = "",
    ) -> SB3Agent:
        """The agent a training config describes (``cfg``: :class:`train.agent_config.TrainConfig`).

        A policy of the gain env is a gain agent: its env arguments are its gain task's, and
        it runs on the DOB loop.
        """
        kind = "gain" if "ObserverGainTuning" in cfg.env_id else "residual"
        env_kwargs = dict(cfg.agent.env_kwargs)
        task_kwargs = {}
        if kind == "gain":
            task_kwargs = {k: v for k, v in env_kwargs.items() if k != "scenario"}
            env_kwargs = {"base": "dob"}
        return cls(
            name or cfg.agent.name,
            model,
            kind=kind,
            env_kwargs=env_kwargs,
            obs_mean=obs_mean,
            obs_var=obs_var,
            clip_obs=clip_obs,
            epsilon=epsilon,
            frame_stack=cfg.frame_stack,
            seeds=(cfg.agent.seed,),
            description=description,
            task_kwargs=task_kwargs,
        )

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._env_kwargs)

    @property
    def trained_seeds(self) -> tuple[int, ...]:
        return self._seeds

    @property
    def obs_dim(self) -> int:
        return self._frame_dim

    @property
    def action_dim(self) -> int:
        return int(self.model.action_space.shape[0])

    def task(self, scenario):
        """Gain agents: the gain task they were trained on, for ``scenario``."""
        from dob_env.envs.gain import GainTask

        return GainTask(scenario, **self.task_kwargs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``VecNormalize.normalize_obs`` with the stored statistics."""
        if self.obs_mean is None:
            return obs.astype(np.float32)
        z = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = batched(observation, self._frame_dim)
        n = obs.shape[0]
        if self.frame_stack > 1:
            d = self._frame_dim
            if state is None or state.shape != (n, d * self.frame_stack):
                state = np.zeros((n, d * self.frame_stack))
            else:
                state = state.copy()
            if episode_start is not None:
                state[np.asarray(episode_start, bool)] = 0.0
            state[:, :-d] = state[:, d:]
            state[:, -d:] = obs
            stacked = state
        else:
            stacked = obs
        obs_n = self.normalize(stacked)
        if self.recurrent:  # sb3-contrib's LSTM policies: the state is the LSTM state
            starts = np.ones(n, bool) if state is None else episode_start
            if starts is None:
                starts = np.zeros(n, bool)
            action, state = self.model.predict(
                obs_n,
                state=state,
                episode_start=np.asarray(starts, bool),
                deterministic=deterministic,
            )
        else:
            action, _ = self.model.predict(obs_n, deterministic=deterministic)
        action = np.asarray(action, np.float32).reshape(n, -1)
        return (action[0] if single else action), state

    def observation_jacobian(self, observation) -> np.ndarray:
        """:math:`\\partial a/\\partial obs` by autograd (:func:`agents.jacobian.sb3_jacobian`)."""
        from agents.jacobian import sb3_jacobian

        return sb3_jacobian(self, observation)[0]

    def network(self):
        """The actor as weights, with the normalization gains and the action scale."""
        from agents.jacobian import sb3_actor
        from agents.lipschitz import network_of_modules
        from dob_env.envs.observation import observation_names

        _, modules = sb3_actor(self)
        gain = (
            np.ones(self.obs_dim)
            if self.obs_mean is None
            else 1.0 / np.sqrt(self.obs_var + self.epsilon)
        )
        scale = self._env_kwargs.get("action_scale")
        if scale is None:
            scale = self._env_kwargs.get("residual_limit", DEFAULT_RESIDUAL_LIMIT)
        names = observation_names(bool(self._env_kwargs.get("privileged", False)))
        return network_of_modules(modules, input_gain=gain, output_scale=float(scale), names=names)


def load_run(
    path: str | Path, *, name: str | None = None, trust: bool = False, model_file: str | None = None
) -> SB3Agent:
    """Load the agent of a ``dob train`` run folder.

    Parameters
    ----------
    path : str or Path
        The run folder (holding ``config.yml``).
    name : str, optional
        Agent name (default: the config's ``dob.name``).
    trust : bool
        Required for a folder outside :data:`SHIPPED_DIR`: loading an SB3 zip unpickles
        code.
    model_file : str, optional
        ``best_model.zip`` or ``model.zip`` (default: the best model if present).

    Raises
    ------
    ConfigError
        Naming ``trust`` for an untrusted folder, ``agent`` for a folder that is not a run.
    """
    from train.agent_config import algo_class, parse_config

    run = Path(path)
    if not (run / "config.yml").is_file():
        raise ConfigError("agent", f"{run} is not a run folder (no config.yml)")
    if not trust and not is_shipped(run):
        raise ConfigError(
            "trust",
            f"{run} is not a shipped agent; SB3 model zips unpickle code when loaded, so "
            "pass --trust (trust=True) if you trust its origin",
        )
    cfg = parse_config(read_yaml(run / "config.yml", "config"), str(run / "config.yml"))
    files = (model_file,) if model_file else MODEL_FILES
    zips = [run / f for f in files if (run / f).is_file()]
    if not zips:
        raise ConfigError("agent", f"{run} holds none of {list(files)}")
    model = algo_class(cfg.agent.algo).load(zips[0], device="cpu")
    mean = var = None
    clip, eps = 10.0, 1e-8
    norm_file = run / NORM_FILES[zips[0].name]
    if norm_file.is_file():
        with np.load(norm_file, allow_pickle=False) as z:
            mean, var = z["mean"], z["var"]
            clip, eps = float(z["clip_obs"]), float(z["epsilon"])
    return SB3Agent.from_config(
        cfg,
        model,
        obs_mean=mean,
        obs_var=var,
        clip_obs=clip,
        epsilon=eps,
        name=name,
        description=cfg.agent.description or f"{cfg.agent.algo.upper()} ({zips[0].name})",
    )
