"""Learned agents: a stable-baselines3 model from a ``dob train`` run folder.

A run folder holds ``config.yml`` (the resolved training config), ``model.zip`` (or
``best_model.zip``), ``obs_norm.npz`` (the ``VecNormalize`` observation statistics as
plain arrays) and ``vecnormalize.pkl`` (the same, pickled, for SB3 and RL Zoo users).

SB3 model zips unpickle Python objects when loaded, which can run code. So a model loads
only from :data:`SHIPPED_DIR` (the agents this package ships) or with ``trust=True``
(``dob evaluate --trust``). The observation statistics are read from ``obs_norm.npz``
with ``allow_pickle=False``, never from the pickle.

The deterministic action of an on-policy MLP policy (PPO, A2C: SB3's
``ActorCriticPolicy`` with a diagonal Gaussian) is computed by calling the policy's own
modules directly under ``torch.inference_mode`` (:func:`direct_actor`): the same layers on
the same float32 batch as ``model.predict``, without its per-call conversions and checks
and the action distribution object it builds, so the actions are identical
(``tests/test_agents.py`` compares them). Every other policy goes through ``predict``.

Such a policy is also loaded without its algorithm (:class:`InferenceModel`): loading a
PPO builds its rollout buffer and its torch optimizer, and the first torch optimizer of a
process imports ``torch._dynamo`` (seconds), all for a policy that never trains.

A run folder loads only if it is whole (:func:`check_model_file`,
:func:`load_obs_norm`): the zip readable with SB3's data and policy in it, its
observation and action spaces those of the env its config builds, and its observation
statistics present (and of the observation's shape) when the config normalizes
observations. Anything else is one :class:`ConfigError` naming the file: a policy fed
raw observations where it learned normalized ones would score a plausible, wrong number.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent, batched
from agents.config import algo_class, parse_config
from agents.lipschitz import network_of_modules
from dob_env.config import read_yaml
from dob_env.envs.observation import observation_names
from dob_env.envs.residual_task import DEFAULT_RESIDUAL_LIMIT
from dob_env.errors import ConfigError
from dob_env.files import sha256_file

__all__ = [
    "SHIPPED_DIR",
    "InferenceModel",
    "SB3Agent",
    "check_model_file",
    "direct_actor",
    "expected_spaces",
    "is_shipped",
    "load_model",
    "load_obs_norm",
    "load_run",
]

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


class _NoOptimizer:
    """The optimizer of a policy loaded for inference: it never steps, so it holds nothing."""

    def __init__(self, params, **kwargs) -> None:
        pass


def _constant_zero(_progress: float) -> float:
    return 0.0


class InferenceModel:
    """An SB3 on-policy model's policy, loaded without the algorithm, for inference.

    It offers what an evaluator uses of a ``BaseAlgorithm``: :attr:`policy`, the spaces
    and :meth:`predict` (the algorithm's own predict is ``policy.predict``).

    Parameters
    ----------
    policy : stable_baselines3.common.policies.ActorCriticPolicy
    """

    def __init__(self, policy) -> None:
        self.policy = policy
        self.observation_space = policy.observation_space
        self.action_space = policy.action_space

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """``BaseAlgorithm.predict``: the policy's action (and state)."""
        return self.policy.predict(observation, state, episode_start, deterministic)


def load_model(cls: type, path: str | Path):
    """The model of an SB3 zip: an :class:`InferenceModel` where possible, else ``algo.load``.

    A PPO or A2C ``MlpPolicy`` (SB3's ``ActorCriticPolicy``, no gSDE) is rebuilt from the
    zip's stored spaces and policy arguments and given its stored parameters (a strict
    ``load_state_dict``, as ``load`` does), with a no-op optimizer: the policy of
    ``algo.load`` without the algorithm (nor its orthogonal initialization, which the
    stored parameters overwrite). Any other model is loaded by ``algo.load``.

    Parameters
    ----------
    cls : type
        The SB3 algorithm class (``PPO``, ``SAC``, sb3-contrib's ``RecurrentPPO``, ...).
    path : str or Path
        The model zip (it unpickles code: check trust first).
    """
    from gymnasium import spaces
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.save_util import load_from_zip_file

    if issubclass(cls, OnPolicyAlgorithm) and cls.__module__.startswith("stable_baselines3."):
        data, params, variables = load_from_zip_file(path, device="cpu")
        kwargs = dict(data.get("policy_kwargs") or {})
        kwargs.pop("device", None)
        net_arch = kwargs.get("net_arch")
        if (
            data.get("policy_class") is ActorCriticPolicy
            and not data.get("use_sde", False)
            and not variables
            and isinstance(data.get("observation_space"), spaces.Box)
            and isinstance(data.get("action_space"), spaces.Box)
            and not (isinstance(net_arch, list) and net_arch and isinstance(net_arch[0], dict))
        ):
            kwargs["optimizer_class"] = _NoOptimizer
            kwargs["ortho_init"] = False  # the stored parameters replace any initialization
            policy = ActorCriticPolicy(
                data["observation_space"],
                data["action_space"],
                _constant_zero,
                use_sde=False,
                **kwargs,
            )
            policy.load_state_dict(params["policy"], strict=True)
            policy.set_training_mode(False)
            return InferenceModel(policy.to("cpu"))
    return cls.load(path, device="cpu")


def direct_actor(model) -> Callable[[np.ndarray], np.ndarray] | None:
    """The deterministic actions of ``model`` by a direct call of its policy's modules.

    Parameters
    ----------
    model : stable_baselines3.common.base_class.BaseAlgorithm or InferenceModel
        A loaded SB3 model.

    Returns
    -------
    callable or None
        ``act(obs)`` mapping a float32 batch ``(n, obs_dim)`` (already normalized) to the
        actions ``(n, action_dim)`` that ``model.predict(obs, deterministic=True)`` returns:
        the actor's mean action (``action_net`` on ``mlp_extractor.forward_actor`` of the
        features), clipped to the action space. ``None`` when the policy is not exactly an
        ``ActorCriticPolicy`` with a diagonal Gaussian on a Box action space and SB3's
        own ``predict`` (a recurrent, squashed, gSDE or SAC policy, a subclass overriding
        any of these steps, or no SB3 model at all): then use ``predict``.
    """
    try:
        import torch
        from gymnasium import spaces
        from stable_baselines3.common.base_class import BaseAlgorithm
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel, BasePolicy
    except ImportError:  # pragma: no cover - SB3 is a dependency
        return None
    policy = getattr(model, "policy", None)
    cls = type(policy)
    if not (
        (
            type(model) is InferenceModel
            or (isinstance(model, BaseAlgorithm) and type(model).predict is BaseAlgorithm.predict)
        )
        and isinstance(policy, ActorCriticPolicy)
        and cls.predict is BasePolicy.predict
        and cls._predict is ActorCriticPolicy._predict
        and cls.get_distribution is ActorCriticPolicy.get_distribution
        and cls._get_action_dist_from_latent is ActorCriticPolicy._get_action_dist_from_latent
        and type(policy.action_dist) is DiagGaussianDistribution
        and not policy.squash_output
        and isinstance(policy.action_space, spaces.Box)
        and type(policy.observation_space) is spaces.Box
        and len(policy.observation_space.shape) == 1
        and not hasattr(policy, "lstm_actor")
    ):
        return None
    shape = policy.action_space.shape
    low, high = policy.action_space.low, policy.action_space.high

    def act(obs: np.ndarray) -> np.ndarray:
        if policy.training:  # predict sets eval mode on every call; once is enough here
            policy.set_training_mode(False)
        with torch.inference_mode():
            obs_t = torch.as_tensor(obs, device=policy.device)
            features = BaseModel.extract_features(policy, obs_t, policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        return np.clip(mean.cpu().numpy().reshape((-1, *shape)), low, high)

    return act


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
        model_files: dict[str, str] | None = None,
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
        self._model_files = dict(model_files or {})
        self._frame_dim = model.observation_space.shape[0] // self.frame_stack
        #: Whether the policy is recurrent (``predict``'s state is then its LSTM state).
        self.recurrent = hasattr(getattr(model, "policy", None), "lstm_actor")
        if self.recurrent and self.frame_stack > 1:
            raise ConfigError("frame_stack", "a recurrent policy keeps its own memory: use 1")
        #: The deterministic actor called directly (:func:`direct_actor`), or ``None``.
        self.actor = None if self.recurrent else direct_actor(model)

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
        model_files: dict[str, str] | None = None,
    ) -> SB3Agent:
        """The agent a training config describes (``cfg``: :class:`agents.config.TrainConfig`).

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
            model_files=model_files,
        )

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._env_kwargs)

    @property
    def trained_seeds(self) -> tuple[int, ...]:
        return self._seeds

    @property
    def model_files(self) -> dict[str, str]:
        """``{file name: SHA-256}`` of the model zip and its observation statistics as loaded
        (a stored certificate names the files it measured by these)."""
        return dict(self._model_files)

    @property
    def obs_dim(self) -> int:
        return self._frame_dim

    @property
    def action_dim(self) -> int:
        return int(self.model.action_space.shape[0])

    def task(self, scenario):
        """Gain agents: the gain task they were trained on, for ``scenario``."""
        from dob_env.envs.gain import GainTask  # python-control: not for `dob agents`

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
        elif deterministic and self.actor is not None:
            action = self.actor(obs_n)
        else:
            action, _ = self.model.predict(obs_n, deterministic=deterministic)
        action = np.asarray(action, np.float32).reshape(n, -1)
        return (action[0] if single else action), state

    def observation_jacobian(self, observation) -> np.ndarray:
        """:math:`\\partial a/\\partial obs` by autograd (:func:`agents.jacobian.sb3_jacobian`)."""
        from agents.jacobian import sb3_jacobian  # python-control: not for `dob agents`

        return sb3_jacobian(self, observation)[0]

    def network(self):
        """The actor as weights, with the normalization gains and the action scale."""
        from agents.jacobian import sb3_actor  # python-control: not for `dob agents`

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


def expected_spaces(cfg) -> tuple:
    """The observation (frame-stacked) and action spaces a policy of ``cfg`` must have.

    The env the config describes is built once (``gym.make(cfg.env_id, **env_kwargs)``)
    and its spaces read; the frame stack repeats the observation bounds as SB3's
    ``VecFrameStack`` does.

    Returns
    -------
    observation_space, action_space : gymnasium.spaces.Space
    """
    import gymnasium as gym  # on first use: ``dob agents`` starts without it

    env = gym.make(cfg.env_id, disable_env_checker=True, **cfg.agent.env_kwargs)
    try:
        obs, act = env.observation_space, env.action_space
    finally:
        env.close()
    if cfg.frame_stack > 1 and isinstance(obs, gym.spaces.Box):
        n = cfg.frame_stack
        obs = gym.spaces.Box(
            np.repeat(obs.low, n, axis=-1), np.repeat(obs.high, n, axis=-1), dtype=obs.dtype
        )
    return obs, act


def _same_space(a, b) -> bool:
    from gymnasium.spaces import Box

    if isinstance(a, Box) and isinstance(b, Box):
        return (
            a.shape == b.shape
            and a.dtype == b.dtype
            and np.array_equal(a.low, b.low)
            and np.array_equal(a.high, b.high)
        )
    return a == b


def check_model_file(path: str | Path, cfg, spaces: tuple | None = None) -> None:
    """Refuse a model zip that SB3 could not load, or that is a policy of another env.

    Checks, without loading the policy: a readable zip (every member passes its CRC),
    SB3's ``data`` and ``policy.pth`` in it, and its observation and action spaces equal
    to ``spaces`` (default :func:`expected_spaces` of ``cfg``). Reading the spaces
    unpickles them (as SB3's ``load`` does): call it only on a file you trust.

    Raises
    ------
    ConfigError
        Naming ``agent``, with the file and what is wrong.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            bad = zf.testzip()
            raw = zf.read("data") if "data" in names else None
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as exc:
        raise ConfigError(
            "agent", f"{path} is not a readable zip file (truncated or damaged): {exc}"
        ) from exc
    missing = [n for n in ("data", "policy.pth") if n not in names]
    if missing:
        raise ConfigError("agent", f"{path} is a zip without SB3 model data (no {missing[0]!r})")
    if bad is not None:
        raise ConfigError("agent", f"{path} is damaged: {bad} fails its CRC check")
    try:
        data = json.loads(raw.decode("utf-8"))
    except ValueError as exc:  # UnicodeDecodeError and JSONDecodeError
        raise ConfigError("agent", f"{path}: its SB3 data cannot be read ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError("agent", f"{path}: its SB3 data is not a mapping")
    from stable_baselines3.common.save_util import json_to_data

    spaces = expected_spaces(cfg) if spaces is None else spaces
    wanted = dict(zip(("observation_space", "action_space"), spaces, strict=True))
    for key, want in wanted.items():
        if key not in data:
            raise ConfigError("agent", f"{path}: its SB3 data has no {key}")
        try:
            got = json_to_data(json.dumps({key: data[key]}))[key]
        except Exception as exc:  # a space pickled by another library version
            raise ConfigError("agent", f"{path}: its {key} cannot be read ({exc})") from exc
        if not _same_space(got, want):
            raise ConfigError(
                "agent",
                f"{path} is a policy of another env: its {key} {got} differs from the "
                f"{want} of {cfg.env_id} as its config.yml builds it",
            )


def load_obs_norm(path: str | Path, shape: tuple[int, ...]) -> dict[str, Any]:
    """The observation statistics of ``path`` (``obs_norm.npz``), checked.

    Returns
    -------
    dict
        ``mean``, ``var``, ``clip_obs``, ``epsilon``.

    Raises
    ------
    ConfigError
        Naming ``agent``: the file is missing, unreadable, or its statistics are not of
        the observation's ``shape`` or not finite (a variance below zero).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {
                "mean": np.asarray(z["mean"], np.float64),
                "var": np.asarray(z["var"], np.float64),
                "clip_obs": float(z["clip_obs"]),
                "epsilon": float(z["epsilon"]),
            }
    except FileNotFoundError as exc:
        raise ConfigError("agent", f"{path} is missing") from exc
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError(
            "agent", f"{path} cannot be read (truncated or damaged): {exc}".splitlines()[0]
        ) from exc
    for key in ("mean", "var"):
        if out[key].shape != tuple(shape):
            raise ConfigError(
                "agent", f"{path}: {key} has shape {out[key].shape}, the observation {shape}"
            )
    if not (np.all(np.isfinite(out["mean"])) and np.all(np.isfinite(out["var"]))):
        raise ConfigError("agent", f"{path}: the statistics are not finite")
    if np.any(out["var"] < 0) or not out["epsilon"] > 0 or not out["clip_obs"] > 0:
        raise ConfigError("agent", f"{path}: a variance < 0, or clip_obs or epsilon <= 0")
    return out


def _normalizes(cfg) -> bool:
    return cfg.normalize is not None and bool(cfg.normalize.get("norm_obs", True))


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
        Naming ``trust`` for an untrusted folder; ``agent`` for a folder that is not a
        run, or whose model file or observation statistics are not whole
        (:func:`check_model_file`, :func:`load_obs_norm`): a run that normalizes
        observations never loads without its statistics.
    """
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
    zip_path = zips[0]
    spaces = expected_spaces(cfg)
    check_model_file(zip_path, cfg, spaces)
    mean = var = None
    clip, eps = 10.0, 1e-8
    norm_file = run / NORM_FILES.get(zip_path.name, "obs_norm.npz")
    if _normalizes(cfg):
        if not norm_file.is_file():
            raise ConfigError(
                "agent",
                f"{norm_file} is missing: the config normalizes observations (normalize."
                f"norm_obs), and {zip_path.name} without its statistics would see raw "
                "observations and score a wrong number",
            )
        stats = load_obs_norm(norm_file, spaces[0].shape)
        mean, var = stats["mean"], stats["var"]
        clip, eps = stats["clip_obs"], stats["epsilon"]
    hashes = {zip_path.name: sha256_file(zip_path)}
    if mean is not None:
        hashes[norm_file.name] = sha256_file(norm_file)
    try:
        model = load_model(algo_class(cfg.agent.algo), zip_path)
    except Exception as exc:  # SB3's and torch's errors of a file that passed the checks
        raise ConfigError(
            "agent",
            f"{zip_path} cannot be loaded by {cfg.agent.algo} ({type(exc).__name__}: "
            f"{exc})".splitlines()[0],
        ) from exc
    return SB3Agent.from_config(
        cfg,
        model,
        obs_mean=mean,
        obs_var=var,
        clip_obs=clip,
        epsilon=eps,
        name=name,
        description=cfg.agent.description or f"{cfg.agent.algo.upper()} ({zips[0].name})",
        model_files=hashes,
    )
