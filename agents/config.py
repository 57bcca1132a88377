"""Agent training configs: RL Zoo's hyperparameter format, read into validated dataclasses.

A config file (``configs/agents/<name>.yaml``) holds one section in RL Zoo's format, keyed
by the env id, and a ``dob`` section with what RL Zoo has no key for::

    dob:
      name: residual              # agent name; the run folder's default name
      algo: ppo                   # ppo | sac | td3 | a2c (stable-baselines3)
      seed: 0
      env_kwargs: {scenario: train, base: two-dof, action_scale: 1.0}
      eval: {scenario: train, episodes: 32, seed: 100000, every: 250000, settle: 1.0}
      checkpoint_every: 100000    # env steps between checkpoints (0: none); see --resume
    dob_env/BacklashPendulumResidual-v1:
      n_envs: 16
      n_timesteps: 4.0e6
      policy: MlpPolicy
      normalize: {norm_obs: true, norm_reward: true, gamma: 0.98}
      frame_stack: 1
      policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
      n_steps: 256                # every other key is an argument of the algorithm
      ...

An optional ``tune`` section holds the search space of ``dob tune`` (:class:`TuneConfig`);
each parameter is a dotted key of the env section (``learning_rate``,
``policy_kwargs.log_std_init``) or of the ``dob`` section (``dob.env_kwargs.action_scale``)::

    tune:
      pruner: median              # median | halving | none
      evaluations: 4              # held-out evaluations per trial (reported for pruning)
      params:
        learning_rate: {low: 1.0e-5, high: 1.0e-3, log: true}
        n_steps: {choices: [128, 256, 512]}
        policy_kwargs.log_std_init: {low: -2, high: 0}

The file is read with ``yaml.safe_load`` (:func:`dob_env.config.read_yaml`); nothing is
ever evaluated: ``policy_kwargs`` and ``normalize`` are YAML mappings, not Python strings
(RL Zoo ``eval``\\ s strings; a string here is an error). Unknown keys are rejected, the
algorithm's arguments against its constructor's signature, naming the key.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from agents.hyperparams import check_hyperparams, check_policy_kwargs
from dob_env.config import from_dict, read_yaml
from dob_env.errors import ConfigError, check_int
from dob_env.plain import to_plain
from dob_env.resources import resolve_config

__all__ = [
    "ALGOS",
    "ENV_KEYS",
    "MAX_SEED",
    "AgentConfig",
    "EvalConfig",
    "ParamSpace",
    "TrainConfig",
    "TuneConfig",
    "algo_class",
    "load_agent_config",
]

#: Largest seed: numpy's ``np.random.seed`` (which SB3's ``set_random_seed`` calls) takes
#: seeds in ``[0, 2**32 - 1]``, and every command takes the same range.
MAX_SEED = 2**32 - 1

#: Algorithms ``dob train`` knows (stable-baselines3 classes, imported when used).
ALGOS = ("ppo", "a2c", "sac", "td3", "ddpg", "recurrent_ppo")
#: The policy class each algorithm takes (``recurrent_ppo`` is sb3-contrib's, an LSTM).
POLICIES = {name: "MlpPolicy" for name in ALGOS} | {"recurrent_ppo": "MlpLstmPolicy"}
#: Keys of the env section that are not algorithm arguments (RL Zoo's names).
ENV_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "frame_stack", "policy_kwargs")
#: Largest training budget accepted (a typo guard: 1e9 steps are days on two cores).
MAX_TIMESTEPS = 10**9


def algo_class(name: str):
    """The stable-baselines3 class of ``name`` (one of :data:`ALGOS`)."""
    if name not in ALGOS:
        raise ConfigError("dob.algo", f"expected one of {list(ALGOS)}, got {name!r}")
    if name == "recurrent_ppo":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError as exc:  # an optional extra
            raise ConfigError(
                "dob.algo", "recurrent_ppo needs sb3-contrib: pip install 'dob-env[contrib]'"
            ) from exc
        return RecurrentPPO
    import stable_baselines3 as sb3

    return getattr(sb3, name.upper())


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation during training on held-out draws (section ``dob.eval``).

    Parameters
    ----------
    scenario : str
        Scenario or distribution (a name or a path). The default ``train`` with ``seed``
        far from the training seeds gives draws the agent never trained on.
    episodes : int
        Episodes per evaluation (the same draws every time).
    seed : int
        Seed of the first draw (episode ``k`` uses ``seed + k``).
    every : int
        Environment steps between evaluations (0: only at the end).
    settle : float
        Start [s] of the settled window whose RMS error is the score (lower is better).
    """

    scenario: str = "train"
    episodes: int = 32
    seed: int = 100_000
    every: int = 250_000
    settle: float = 1.0

    def __post_init__(self) -> None:
        for name, low in (("episodes", 1), ("seed", 0), ("every", 0)):
            object.__setattr__(self, name, check_int(f"dob.eval.{name}", getattr(self, name), low))
        if not (isinstance(self.settle, int | float) and math.isfinite(self.settle)) or (
            self.settle < 0
        ):
            raise ConfigError("dob.eval.settle", f"expected seconds >= 0, got {self.settle!r}")


@dataclass(frozen=True)
class AgentConfig:
    """The ``dob`` section: agent name, algorithm, seed, env arguments, evaluation.

    ``checkpoint_every`` is the number of env steps between checkpoints (taken at the
    next rollout boundary; 0: none), from which ``dob train --resume`` continues;
    ``keep_checkpoints`` how many of the last ones are kept (the newest damaged, resume
    falls back to the one before). ``stagger_starts`` cuts each training sub-env's first
    episode at a length drawn from the run's seed, so that the sub-envs run out of phase
    (:class:`dob_env.envs.sb3.SB3VecEnvAdapter`'s ``stagger_seed``; for many sub-envs
    with rollouts much shorter than an episode). ``asymmetric_critic`` gives the value
    function the simulator truth of ``env_kwargs.privileged: true`` and the actor only the
    measurable entries (:mod:`agents.asymmetric`; PPO or A2C). ``lipschitz_bound`` [N m
    per unit of the env's observation, before ``VecNormalize``] keeps a Lipschitz bound of
    the actor (layer norms x action scale x the largest normalization gain) under it by
    construction, a projection after every optimizer step (:mod:`agents.spectral`; PPO or
    A2C without the asymmetric critic; ``null``: unconstrained).
    """

    name: str = "agent"
    algo: str = "ppo"
    seed: int = 0
    description: str = ""
    env_kwargs: dict = field(default_factory=dict)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint_every: int = 100_000
    keep_checkpoints: int = 2
    stagger_starts: bool = False
    asymmetric_critic: bool = False
    lipschitz_bound: float | None = None

    def __post_init__(self) -> None:
        algo_class(self.algo)
        if self.lipschitz_bound is not None:
            b = self.lipschitz_bound
            if (
                isinstance(b, bool)
                or not isinstance(b, int | float)
                or not (math.isfinite(b) and b > 0)
            ):
                raise ConfigError(
                    "dob.lipschitz_bound", f"expected a finite number > 0 (N m), got {b!r}"
                )
            if self.algo not in ("ppo", "a2c"):
                raise ConfigError(
                    "dob.lipschitz_bound", f"needs ppo or a2c (a Gaussian actor), not {self.algo}"
                )
            if self.asymmetric_critic:
                raise ConfigError(
                    "dob.lipschitz_bound", "takes the plain actor, not dob.asymmetric_critic"
                )
            object.__setattr__(self, "lipschitz_bound", float(b))
        for name in ("stagger_starts", "asymmetric_critic"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"dob.{name}", f"expected true or false, got {getattr(self, name)!r}"
                )
        if self.asymmetric_critic:
            if self.algo not in ("ppo", "a2c"):
                raise ConfigError(
                    "dob.asymmetric_critic", f"needs ppo or a2c (an actor-critic), not {self.algo}"
                )
            if self.env_kwargs.get("privileged") is not True:
                raise ConfigError(
                    "dob.asymmetric_critic",
                    "needs dob.env_kwargs.privileged: true (the critic's simulator truth)",
                )
        # np.random.seed, which SB3 calls, takes no seed above MAX_SEED
        for name, low, high in (
            ("seed", 0, MAX_SEED),
            ("checkpoint_every", 0, None),
            ("keep_checkpoints", 1, None),
        ):
            object.__setattr__(self, name, check_int(f"dob.{name}", getattr(self, name), low, high))
        if not self.name or any(c in self.name for c in "/\\ "):
            raise ConfigError(
                "dob.name", f"expected a name without '/', '\\\\' or spaces, got {self.name!r}"
            )
        if "scenario" in self.env_kwargs and not isinstance(self.env_kwargs["scenario"], str):
            raise ConfigError("dob.env_kwargs.scenario", "expected a scenario name or path")


@dataclass(frozen=True)
class ParamSpace:
    """One searched hyperparameter (an entry of ``tune.params``).

    Either a range (``low``, ``high``, optional ``log`` or ``step``, ``type: int`` for
    integers) or ``choices`` (a list of values; lists and mappings are fine, Optuna then
    sees their index).
    """

    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    type: Literal["float", "int"] = "float"
    choices: list[Any] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        where = f"tune.params.{self.name}"
        if self.choices is not None:
            if self.low is not None or self.high is not None or self.step is not None:
                raise ConfigError(where, "give either choices or low/high, not both")
            if not self.choices:
                raise ConfigError(f"{where}.choices", "expected at least one value")
            return
        if self.low is None or self.high is None:
            raise ConfigError(where, "expected low and high, or choices")
        if not self.low < self.high:
            raise ConfigError(where, f"expected low < high, got {self.low} and {self.high}")
        if self.log and self.low <= 0:
            raise ConfigError(f"{where}.low", f"must be > 0 with log: true, got {self.low}")
        if self.log and self.step is not None:
            raise ConfigError(where, "give log or step, not both")
        if self.step is not None and self.step <= 0:
            raise ConfigError(f"{where}.step", f"must be > 0, got {self.step}")
        if self.type == "int":
            for key in ("low", "high", "step"):
                value = getattr(self, key)
                if value is not None and not float(value).is_integer():
                    raise ConfigError(f"{where}.{key}", f"expected an integer, got {value}")

    @property
    def scalar_choices(self) -> bool:
        """Whether every choice is a scalar Optuna stores as such (else it sees indices)."""
        return all(c is None or isinstance(c, bool | int | float | str) for c in self.choices or ())

    def suggest(self, trial) -> Any:
        """The value of this parameter in the Optuna ``trial``."""
        if self.choices is not None:
            if self.scalar_choices:
                return trial.suggest_categorical(self.name, list(self.choices))
            return self.choices[
                trial.suggest_categorical(self.name, list(range(len(self.choices))))
            ]
        if self.type == "int":
            step = 1 if self.step is None else int(self.step)
            return trial.suggest_int(
                self.name, int(self.low), int(self.high), step=step, log=self.log
            )
        return trial.suggest_float(self.name, self.low, self.high, step=self.step, log=self.log)

    def value(self, stored) -> Any:
        """The value a trial's stored parameter stands for (the choice behind an index)."""
        if self.choices is not None and not self.scalar_choices:
            return self.choices[int(stored)]
        return stored

    def corners(self) -> list:
        """The values that bound the space (to validate it before a study starts)."""
        if self.choices is not None:
            return list(self.choices)
        cast = int if self.type == "int" else float
        return [cast(self.low), cast(self.high)]


@dataclass(frozen=True)
class TuneConfig:
    """The ``tune`` section: search space, sampler and pruner of ``dob tune``.

    Parameters
    ----------
    params : dict of str to ParamSpace
        The search space, keyed by dotted config keys (see the module docstring).
    sampler : {"tpe", "random"}
        Optuna's ``TPESampler`` (default) or ``RandomSampler``.
    seed : int, optional
        Sampler seed (default ``dob.seed``); trial ``k`` samples with ``(seed, k)``.
    pruner : {"median", "halving", "none"}
        ``MedianPruner``, ``SuccessiveHalvingPruner`` or none.
    startup_trials : int
        Trials sampled at random before TPE models the space, and finished before the
        median pruner prunes.
    evaluations : int
        Held-out evaluations per trial, evenly spaced over its budget (each one reported
        to the pruner); 0 keeps ``dob.eval.every``.
    """

    params: dict = field(default_factory=dict)
    sampler: Literal["tpe", "random"] = "tpe"
    seed: int | None = None
    pruner: Literal["median", "halving", "none"] = "median"
    startup_trials: int = 5
    evaluations: int = 0

    def __post_init__(self) -> None:
        for key in ("startup_trials", "evaluations"):
            object.__setattr__(self, key, check_int(f"tune.{key}", getattr(self, key), 0))
        if self.seed is not None:
            object.__setattr__(self, "seed", check_int("tune.seed", self.seed, 0))
        if not self.params:
            raise ConfigError("tune.params", "expected at least one parameter to search")
        for name, space in self.params.items():
            if not isinstance(space, ParamSpace):
                raise ConfigError(f"tune.params.{name}", "expected a ParamSpace")

    @classmethod
    def from_mapping(cls, data) -> TuneConfig:
        """Validate the ``tune`` mapping of a config file."""
        if not isinstance(data, Mapping):
            raise ConfigError("tune", f"expected a mapping, got {type(data).__name__}")
        data = dict(data)
        params = data.pop("params", None)
        if not isinstance(params, Mapping) or not params:
            raise ConfigError("tune.params", "expected a mapping of parameter spaces")
        spaces = {}
        for name, spec in params.items():
            if not isinstance(name, str) or not name or name.split(".")[-1] == "":
                raise ConfigError("tune.params", f"bad parameter name {name!r}")
            if name in ("n_timesteps", "dob.seed", "dob.name", "dob.algo") or name.startswith(
                "tune"
            ):
                raise ConfigError(
                    f"tune.params.{name}", "cannot be searched (the budget is --total-timesteps)"
                )
            if not isinstance(spec, Mapping):
                raise ConfigError(f"tune.params.{name}", "expected a mapping (low/high or choices)")
            if "name" in spec:
                raise ConfigError(f"tune.params.{name}.name", "unknown key")
            spaces[name] = from_dict(ParamSpace, {**spec, "name": name}, f"tune.params.{name}")
        return from_dict(cls, {**data, "params": spaces}, "tune")

    def to_mapping(self) -> dict:
        """The section in its file format."""
        out = dataclasses.asdict(self)
        for spec in out["params"].values():
            del spec["name"]
            for key in [k for k, v in spec.items() if v == getattr(ParamSpace, k, None)]:
                del spec[key]
        return out


@dataclass(frozen=True)
class TrainConfig:
    """A whole training config: the ``dob`` section and the RL Zoo section of one env.

    Attributes
    ----------
    agent : AgentConfig
    env_id : str
    n_envs, n_timesteps : int
    policy : str
    normalize : dict or None
        ``VecNormalize`` arguments (``None``: no normalization).
    frame_stack : int
        Observations stacked by ``VecFrameStack`` (1: none).
    policy_kwargs : dict
    hyperparams : dict
        The algorithm's remaining constructor arguments.
    path : str
        The file it came from.
    tune : TuneConfig or None
        The ``tune`` section (``dob tune``'s search space); ``dob train`` ignores it.
    """

    agent: AgentConfig
    env_id: str
    n_envs: int = 8
    n_timesteps: int = 100_000
    policy: str = "MlpPolicy"
    normalize: dict | None = None
    frame_stack: int = 1
    policy_kwargs: dict = field(default_factory=dict)
    hyperparams: dict = field(default_factory=dict)
    path: str = ""
    tune: TuneConfig | None = None

    def replace(self, **changes) -> TrainConfig:
        """A copy with ``changes`` (``seed``, ``checkpoint_every``, ``keep_checkpoints`` go to
        the ``dob`` section)."""
        agent_keys = ("seed", "checkpoint_every", "keep_checkpoints")
        agent_changes = {k: changes.pop(k) for k in agent_keys if k in changes}
        cfg = self
        if agent_changes:
            cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, **agent_changes))
        return dataclasses.replace(cfg, **changes)

    def to_yaml_dict(self) -> dict:
        """The config in its file format (what the run folder's ``config.yml`` holds)."""
        agent = dataclasses.asdict(self.agent)
        section: dict[str, Any] = {
            "n_envs": self.n_envs,
            "n_timesteps": self.n_timesteps,
            "policy": self.policy,
            "frame_stack": self.frame_stack,
        }
        if self.normalize is not None:
            section["normalize"] = dict(self.normalize)
        if self.policy_kwargs:
            section["policy_kwargs"] = to_plain(self.policy_kwargs)
        section.update(to_plain(self.hyperparams))
        out = {"dob": agent, self.env_id: section}
        if self.tune is not None:
            out["tune"] = to_plain(self.tune.to_mapping())
        return out


def _check_no_strings(name: str, value) -> None:
    if isinstance(value, str):
        raise ConfigError(
            name,
            "expected a YAML mapping, got a string (RL Zoo evaluates such strings as "
            "Python; dob-env never does: write it as a mapping)",
        )


def parse_config(data: Mapping, path: str = "") -> TrainConfig:
    """Validate a config mapping (see the module docstring)."""
    data = dict(data)
    if "dob" not in data:
        raise ConfigError("dob", f"{path or 'config'} has no 'dob' section (agent name, algo)")
    agent = from_dict(AgentConfig, data.pop("dob") or {}, "dob")
    tune = TuneConfig.from_mapping(data.pop("tune")) if "tune" in data else None
    envs = [k for k in data if (isinstance(k, str) and "/" in k) or k in _KNOWN_ENV_NAMES]
    others = [k for k in data if k not in envs]
    if others:
        raise ConfigError(
            str(others[0]),
            "unknown top-level key; expected 'dob', one env id (e.g. "
            "'dob_env/BacklashPendulumResidual-v1') and optionally 'tune'",
        )
    if len(envs) != 1:
        raise ConfigError("env", f"expected exactly one env section, got {envs}")
    env_id = envs[0]
    section = dict(data[env_id] or {})
    if "env_kwargs" in section:
        raise ConfigError(f"{env_id}.env_kwargs", "put env arguments in dob.env_kwargs")
    # whole floats: the RL Zoo writes n_timesteps: !!float 1e6
    n_envs = check_int(f"{env_id}.n_envs", section.pop("n_envs", 8), 1, 4096, whole_floats=True)
    n_timesteps = check_int(
        f"{env_id}.n_timesteps",
        section.pop("n_timesteps", 100_000),
        1,
        MAX_TIMESTEPS,
        whole_floats=True,
    )
    want = POLICIES[agent.algo]
    policy = section.pop("policy", want)
    if policy != want:
        raise ConfigError(f"{env_id}.policy", f"{agent.algo} takes {want!r}, got {policy!r}")
    normalize = section.pop("normalize", None)
    if normalize is True:
        normalize = {}
    elif normalize is False:
        normalize = None
    if normalize is not None:
        _check_no_strings(f"{env_id}.normalize", normalize)
        if not isinstance(normalize, Mapping):
            raise ConfigError(f"{env_id}.normalize", "expected true, false or a mapping")
        allowed = {"norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon"}
        for key in normalize:
            if key not in allowed:
                raise ConfigError(
                    f"{env_id}.normalize.{key}", f"unknown key; allowed are {sorted(allowed)}"
                )
        normalize = dict(normalize)
    frame_stack = check_int(
        f"{env_id}.frame_stack", section.pop("frame_stack", 1), 1, 64, whole_floats=True
    )
    if agent.asymmetric_critic and frame_stack != 1:  # the actor's entries must lead the vector
        raise ConfigError(f"{env_id}.frame_stack", "an asymmetric critic takes frame_stack: 1")
    policy_kwargs = section.pop("policy_kwargs", {}) or {}
    _check_no_strings(f"{env_id}.policy_kwargs", policy_kwargs)
    if not isinstance(policy_kwargs, Mapping):
        raise ConfigError(f"{env_id}.policy_kwargs", "expected a mapping")
    check_policy_kwargs(f"{env_id}.policy_kwargs", policy_kwargs)
    cls = algo_class(agent.algo)
    params = inspect.signature(cls.__init__).parameters
    forbidden = {
        "self",
        "policy",
        "env",
        "seed",
        "device",
        "tensorboard_log",
        "verbose",
        "_init_setup_model",
        "policy_kwargs",
    }
    for key, value in section.items():
        if key not in params or key in forbidden:
            allowed = sorted(set(params) - forbidden)
            raise ConfigError(
                f"{env_id}.{key}", f"unknown key for {agent.algo}; allowed are {allowed}"
            )
        _check_no_strings_deep(f"{env_id}.{key}", key, value)
    defaults = {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}
    check_hyperparams(env_id, agent.algo, section, n_envs, defaults)
    return TrainConfig(
        agent=agent,
        env_id=env_id,
        n_envs=n_envs,
        n_timesteps=n_timesteps,
        policy=policy,
        normalize=normalize,
        frame_stack=frame_stack,
        policy_kwargs=dict(policy_kwargs),
        hyperparams=section,
        path=path,
        tune=tune,
    )


#: Env sections without a namespace that are still recognized (none yet).
_KNOWN_ENV_NAMES: tuple[str, ...] = ()


def _check_no_strings_deep(name: str, key: str, value) -> None:
    # Schedules and the like as strings ("lin_3e-4") would be parsed by RL Zoo; here a
    # hyperparameter is a number, a bool, a list or a mapping of those.
    if isinstance(value, str) and key not in ("train_freq",):
        raise ConfigError(name, f"expected a number, got the string {value!r}")


def policy_kwargs_objects(kwargs: Mapping) -> dict:
    """``policy_kwargs`` with ``activation_fn`` names replaced by the torch classes."""
    out = dict(kwargs)
    if "activation_fn" in out:
        import torch

        table = {
            "tanh": torch.nn.Tanh,
            "relu": torch.nn.ReLU,
            "elu": torch.nn.ELU,
            "leaky_relu": torch.nn.LeakyReLU,
            "gelu": torch.nn.GELU,
            "silu": torch.nn.SiLU,
        }
        out["activation_fn"] = table[out["activation_fn"]]
    return out


def load_agent_config(name_or_path: str | Path) -> TrainConfig:
    """Load ``configs/agents/<name>.yaml`` or a path (see the module docstring)."""
    path = resolve_config("agents", name_or_path)
    return parse_config(read_yaml(path, "config"), str(path))
