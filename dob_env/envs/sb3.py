"""Stable-Baselines3 ``VecEnv`` adapter for Gymnasium 1.x vector envs.

SB3 algorithms take their own :class:`stable_baselines3.common.vec_env.VecEnv`, not a
:class:`gymnasium.vector.VectorEnv`. :class:`SB3VecEnvAdapter` wraps any Gymnasium vector
env (the native vector envs of dob-env, ``SyncVectorEnv``, ``AsyncVectorEnv``) and gives
SB3's semantics: ``step`` returns ``(obs, rewards, dones, infos)`` with a list of one dict
per env; an ended sub-env is reset within the same step, its last observation is in
``infos[i]["terminal_observation"]``, ``infos[i]["TimeLimit.truncated"]`` says whether the
end was a truncation only, and the new episode's reset info is in ``reset_infos[i]``.

Importing this module imports SB3 (and torch); the rest of :mod:`dob_env.envs` does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from dob_env.envs import GAIN_ID, RESIDUAL_ID, check_num_envs
from dob_env.errors import ConfigError

__all__ = ["SB3VecEnvAdapter", "make_sb3_vec_env"]

_FINAL = ("final_obs", "final_info")


def _obs_row(obs, i: int):
    """Observation of env ``i`` (a copy) from a batched Box/Dict/Tuple observation."""
    if isinstance(obs, dict):
        return {k: _obs_row(v, i) for k, v in obs.items()}
    if isinstance(obs, tuple):
        return tuple(_obs_row(v, i) for v in obs)
    return np.array(obs[i], copy=True)


def _assign_rows(obs, new, mask: np.ndarray):
    """``obs`` with the rows of ``mask`` taken from ``new`` (a copy, any nesting)."""
    if isinstance(obs, dict):
        return {k: _assign_rows(obs[k], new[k], mask) for k in obs}
    if isinstance(obs, tuple):
        return tuple(_assign_rows(o, n, mask) for o, n in zip(obs, new, strict=True))
    out = np.array(obs, copy=True)
    out[mask] = np.asarray(new)[mask]
    return out


class SB3VecEnvAdapter(VecEnv):
    """A Gymnasium ``VectorEnv`` seen as an SB3 ``VecEnv``.

    Parameters
    ----------
    venv : gymnasium.vector.VectorEnv
        Any Gymnasium 1.x vector env. Its ``metadata["autoreset_mode"]`` decides how ended
        sub-envs are reset within the step, as SB3 requires:

        * ``SAME_STEP``: the vector env has reset them; the last observation and info are
          taken from ``infos["final_obs"]`` and ``infos["final_info"]``.
        * ``NEXT_STEP`` (also assumed when the key is missing) and ``DISABLED``: the
          adapter resets them at once with ``venv.reset(options={"reset_mask": dones})``,
          which clears the pending autoreset. The vector env must support
          ``reset_mask`` (Gymnasium's ``SyncVectorEnv``/``AsyncVectorEnv`` and the
          dob-env vector envs do; ``CartPoleVectorEnv`` does not).
    info_keys : sequence of str, optional
        Keys of the vector env's info to copy into the per-env info dicts (default all).
        ``()`` keeps only what SB3 needs (``terminal_observation``,
        ``TimeLimit.truncated``), which saves building ``num_envs`` dicts per key.
    stagger_seed : int, optional
        Stagger the sub-envs' episodes: after every full ``reset()``, the first episode of
        sub-env ``i`` is truncated after ``k_i`` steps, ``k_i`` drawn uniformly from
        ``1 .. venv.max_episode_steps`` by a generator seeded with ``stagger_seed``
        (``None``, default: no staggering). Sub-envs reset together run in phase, so that
        a rollout of ``n_steps`` much shorter than an episode holds one phase of it (every
        sub-env's start transient, then every sub-env's settled error); staggered, each
        rollout holds every phase. The cut episode ends as a truncation
        (``TimeLimit.truncated`` True, its ``terminal_observation`` set, the sub-env reset
        in the same step), as a time limit ends it: the observation holds no time, so
        what the agent sees is the same.

    Notes
    -----
    ``seed(s)`` makes the next ``reset()`` seed sub-env ``i`` with ``s + i`` (passed to the
    vector env as the int ``s``, which Gymnasium's vector envs expand the same way), so a
    :class:`~stable_baselines3.common.vec_env.DummyVecEnv` of the corresponding single envs
    gives the same numbers. ``set_options`` must give every env the same options (a
    Gymnasium vector env takes one ``options`` dict). Without per-env objects (a native
    vector env) ``get_attr`` returns the vector env's attribute for every index,
    ``env_method`` calls the method once, and ``env_is_wrapped`` is False.
    """

    #: Class defaults, for adapters pickled (in checkpoints) before ``stagger_seed`` existed.
    _stagger: np.random.Generator | None = None
    _first_left: np.ndarray | None = None

    def __init__(
        self,
        venv: VectorEnv,
        *,
        info_keys: Sequence[str] | None = None,
        stagger_seed: int | None = None,
    ) -> None:
        if not isinstance(venv, VectorEnv):
            raise ConfigError(
                "venv", f"expected a gymnasium.vector.VectorEnv, got {type(venv).__name__}"
            )
        mode = venv.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
        self.venv = venv
        self._info_keys = None if info_keys is None else frozenset(info_keys)
        self._actions: np.ndarray | None = None
        self._stagger: np.random.Generator | None = None
        #: Steps left in each sub-env's first (cut) episode; -1 once it has ended.
        self._first_left: np.ndarray | None = None
        if stagger_seed is not None:
            horizon = getattr(venv, "max_episode_steps", None)
            if not isinstance(horizon, int | np.integer) or horizon < 1:
                raise ConfigError(
                    "stagger_seed", "staggering needs a vector env with max_episode_steps"
                )
            self._horizon = int(horizon)
            self._stagger = np.random.default_rng(int(stagger_seed))
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    @property
    def info_keys(self) -> frozenset[str] | None:
        """The info keys copied into the per-env dicts (``None``: all)."""
        return self._info_keys

    # ---- reset / step
    def _reset_args(self) -> tuple[Any, Any]:
        seeds = self._seeds
        if all(s is None for s in seeds):
            seed = None
        elif all(s is not None for s in seeds) and all(
            int(s) == int(seeds[0]) + i for i, s in enumerate(seeds)
        ):
            seed = int(seeds[0])
        else:
            seed = list(seeds)
        first = self._options[0]
        if any(o != first for o in self._options[1:]):
            raise ConfigError(
                "options", "a Gymnasium vector env takes the same reset options for every env"
            )
        return seed, (dict(first) if first else None)

    def reset(self) -> VecEnvObs:
        """Reset every env with the seeds and options set by ``seed``/``set_options``."""
        seed, options = self._reset_args()
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.reset_infos = self._info_list(infos)
        self._reset_seeds()
        self._reset_options()
        if self._stagger is not None:
            self._first_left = self._stagger.integers(1, self._horizon + 1, self.num_envs)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step, reset the ended envs in the same step, and return SB3's four values."""
        if self._actions is None:
            raise ConfigError("actions", "call step_async() (or step()) first")
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        self._actions = None
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        info_list = self._info_list(infos)
        if dones.any():
            idx = np.flatnonzero(dones)
            if self.autoreset_mode is AutoresetMode.SAME_STEP:
                final_obs = infos["final_obs"]
                final = self._info_list(infos.get("final_info", {}))
                for i in idx:
                    self.reset_infos[i] = info_list[i]
                    info_list[i] = final[i]
                    info_list[i]["terminal_observation"] = final_obs[i]
            else:
                for i in idx:
                    info_list[i]["terminal_observation"] = _obs_row(obs, i)
                new_obs, reset_infos = self.venv.reset(options={"reset_mask": dones.copy()})
                reset_list = self._info_list(reset_infos)
                for i in idx:
                    self.reset_infos[i] = reset_list[i]
                obs = _assign_rows(obs, new_obs, dones)
        if self._first_left is not None:
            obs, cut = self._cut_first(obs, dones, info_list)
            dones, truncated = dones | cut, truncated | cut
        for i, d in enumerate(info_list):
            d["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, info_list

    def _cut_first(self, obs, dones: np.ndarray, info_list: list[dict]):
        """End the first episodes that reach their drawn length (``stagger_seed``); reset them.

        Returns the observations (the cut sub-envs' rows from their reset) and the mask
        of the cut sub-envs (disjoint from ``dones``, which have ended by themselves).
        """
        left = self._first_left
        running = left > 0
        left[running] -= 1
        cut = running & (left == 0) & ~dones
        left[dones | cut] = -1  # a first episode that ended by itself is over too
        if not cut.any():
            return obs, cut
        idx = np.flatnonzero(cut)
        for i in idx:
            info_list[i]["terminal_observation"] = _obs_row(obs, i)
        new_obs, reset_infos = self.venv.reset(options={"reset_mask": cut.copy()})
        reset_list = self._info_list(reset_infos)
        for i in idx:
            self.reset_infos[i] = reset_list[i]
        return _assign_rows(obs, new_obs, cut), cut

    def _info_list(self, infos: dict, keys=True) -> list[dict[str, Any]]:
        """Gymnasium's dict of arrays (with ``_key`` masks) as one dict per env."""
        n = self.num_envs
        out: list[dict[str, Any]] = [{} for _ in range(n)]
        for key, value in infos.items():
            if key.startswith("_") or key in _FINAL:
                continue
            if keys and self._info_keys is not None and key not in self._info_keys:
                continue
            mask = infos.get(f"_{key}")
            if isinstance(value, dict):
                col = self._info_list(value, keys=False)
            elif isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype != object:
                col = value.tolist()
            else:
                col = [value[i] for i in range(n)]
            if mask is None:
                for d, v in zip(out, col, strict=True):
                    d[key] = v
            else:
                for i in np.flatnonzero(mask):
                    out[i][key] = col[i]
        return out

    # ---- attributes and methods of the sub-envs
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of each env (via the vector env's ``get_attr`` when it has one)."""
        idx = list(self._get_indices(indices))
        envs = getattr(self.venv, "envs", None)
        if envs is not None:  # SyncVectorEnv: each env object
            return [envs[i].get_wrapper_attr(attr_name) for i in idx]
        getter = getattr(self.venv, "get_attr", None)
        if callable(getter):
            values = getter(attr_name)
            return [values[i] for i in idx]
        value = getattr(self.venv, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the envs ``indices`` (all, for a native vector env)."""
        idx = list(self._get_indices(indices))
        envs = getattr(self.venv, "envs", None)
        if envs is not None:  # SyncVectorEnv: each env object
            for i in idx:
                envs[i].set_wrapper_attr(attr_name, value)
            return
        setter = getattr(self.venv, "set_attr", None)
        if callable(setter):  # AsyncVectorEnv: one value per env
            if len(idx) == self.num_envs:
                setter(attr_name, value)
            else:
                values = list(self.get_attr(attr_name))
                for i in idx:
                    values[i] = value
                setter(attr_name, values)
            return
        if sorted(idx) != list(range(self.num_envs)):
            raise ConfigError(
                "indices", "a native vector env holds one attribute for all its sub-envs"
            )
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        """Call a method of the envs ``indices`` (once, on a native vector env)."""
        idx = list(self._get_indices(indices))
        envs = getattr(self.venv, "envs", None)
        if envs is not None:
            return [
                envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs) for i in idx
            ]
        caller = getattr(self.venv, "call", None)
        if callable(caller):
            results = caller(method_name, *method_args, **method_kwargs)
            return [results[i] for i in idx]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None):
        """Whether the envs ``indices`` are wrapped (False for a native vector env)."""
        from stable_baselines3.common.env_util import is_wrapped

        idx = list(self._get_indices(indices))
        envs = getattr(self.venv, "envs", None)
        if envs is None:
            return [False for _ in idx]
        return [is_wrapped(envs[i], wrapper_class) for i in idx]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One ``rgb_array`` frame per env (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            return [None for _ in range(self.num_envs)]
        return list(self.venv.render())

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()


def make_sb3_vec_env(
    env_id: str,
    num_envs: int = 1,
    *,
    seed: int | None = None,
    vectorization_mode: str = "vector_entry_point",
    info_keys: Sequence[str] | None = None,
    stagger_seed: int | None = None,
    **kwargs,
) -> SB3VecEnvAdapter:
    """``gym.make_vec`` wrapped in :class:`SB3VecEnvAdapter`, ready for an SB3 algorithm.

    Parameters
    ----------
    env_id : str
        E.g. ``"dob_env/BacklashPendulumResidual-v1"``.
    num_envs : int
        For the dob-env envs, checked first (:func:`dob_env.envs.check_num_envs`: at most
        :data:`dob_env.envs.MAX_NUM_ENVS`, and within the memory there is).
    seed : int, optional
        Seeds the first ``reset()`` (sub-env ``i`` gets ``seed + i``).
    vectorization_mode : str
        ``"vector_entry_point"`` (native, default), ``"sync"`` or ``"async"``.
    info_keys, stagger_seed : optional
        See :class:`SB3VecEnvAdapter`.
    **kwargs
        Passed to ``gym.make_vec`` (env arguments, ``autoreset_mode=...`` for the native
        dob-env vector envs, ``vector_kwargs=...``).

    Examples
    --------
    >>> from stable_baselines3 import PPO
    >>> venv = make_sb3_vec_env("dob_env/BacklashPendulumResidual-v1", 8, seed=0)
    >>> model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64)  # doctest: +SKIP
    """
    if env_id in (RESIDUAL_ID, GAIN_ID):  # before any sub-env is built, in every mode
        num_envs = check_num_envs(env_id, num_envs)
    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=vectorization_mode, **kwargs)
    adapter = SB3VecEnvAdapter(venv, info_keys=info_keys, stagger_seed=stagger_seed)
    if seed is not None:
        adapter.seed(seed)
    return adapter
