"""Batched ``dob_env/ObserverGainTuning-v0``: N one-step episodes per call, one kernel run."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dob_env.envs.gain import Episode, GainTask
from dob_env.envs.gain_rendering import GainRenderer, episode_title
from dob_env.errors import ConfigError, check_int, is_integer
from dob_env.sim.scenarios import Scenario

__all__ = ["ObserverGainTuningVectorEnv"]


def _stack_infos(infos: Sequence[dict], num_envs: int, rows: np.ndarray) -> dict:
    """Gymnasium's vector ``info`` layout: ``info[key]`` of shape ``(num_envs, ...)`` and a
    boolean mask ``info["_" + key]`` marking the envs ``rows`` that hold it."""
    out: dict = {}
    if not infos:
        return out
    for key in infos[0]:
        vals = [info[key] for info in infos]
        first = np.asarray(vals[0])
        arr = np.zeros((num_envs, *first.shape), dtype=first.dtype)
        arr[rows] = np.stack([np.asarray(v) for v in vals])
        mask = np.zeros(num_envs, dtype=bool)
        mask[rows] = True
        out[key] = arr
        out[f"_{key}"] = mask
    return out


class ObserverGainTuningVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~dob_env.envs.gain.ObserverGainTuningEnv`, simulated together.

    Every call to :meth:`step` evaluates the N episodes' gains in one batched run of the
    closed-loop kernel (:class:`dob_env.sim.simulation.ClosedLoop`, one loop per env, each with
    its own scenario and L), then computes the per-env reward and ``info`` exactly as the
    single env does (:meth:`dob_env.envs.gain.GainTask.evaluate` is shared). Sub-env ``i``
    has its own generator, seeded ``seed + i`` by ``reset(seed=seed)`` (or ``seed[i]`` for a
    list), so the vector env returns exactly what N single envs reset with those seeds
    return, observation for observation and reward for reward.

    Parameters
    ----------
    num_envs : int
        Number of sub-envs N.
    autoreset_mode : AutoresetMode or str
        ``SAME_STEP`` (default): each step ends every episode and returns the next
        episodes' observations, the ended ones in ``info["final_obs"]`` and their infos in
        ``info["final_info"]`` — N episodes per call, the natural mode for a bandit and the
        semantics of SB3's ``VecEnv``. ``NEXT_STEP``: the call after an episode's end resets
        it (reward 0). ``DISABLED``: reset ended envs with
        ``reset(options={"reset_mask": mask})``.
    max_episode_steps : int, optional
        Emulates ``TimeLimit`` (``truncated`` once an episode has that many steps); set by
        ``gym.make_vec`` from the registration, if any.
    render_mode : str, optional
        ``"rgb_array"``: :meth:`render` returns one frame per sub-env (the episodes are then
        recorded, ``N x T x 14`` floats: for small N). ``"human"``: draws sub-env 0.
    **kwargs
        Everything else goes to :class:`~dob_env.envs.gain.GainTask` (``scenario``,
        ``metrics``, penalties ...). With ``metrics=True`` (default) the exact Table 1
        norms (computed per env, serially) cost several times the batched simulation and
        dominate a step; ``metrics=False`` leaves the batched simulation
        (``benchmarks/bench_env_gain.py`` measures both).

    Examples
    --------
    >>> import gymnasium as gym, dob_env
    >>> envs = gym.make_vec("dob_env/ObserverGainTuning-v0", num_envs=4,
    ...                     vectorization_mode="vector_entry_point", metrics=False)
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape
    (4, 12)
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs,
    ) -> None:
        num_envs = check_int("num_envs", num_envs, 1)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError as exc:
            raise ConfigError(
                "autoreset_mode",
                f"expected one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}",
            ) from exc
        if max_episode_steps is not None:
            max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                "render_mode",
                f"expected one of {self.metadata['render_modes']}, got {render_mode!r}",
            )
        self.num_envs = num_envs
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.task = GainTask(**kwargs)
        self.single_observation_space = self.task.observation_space
        self.single_action_space = self.task.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] | None = None
        self._episodes: list[Episode | None] = [None] * self.num_envs
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._last: list[tuple[dict, np.ndarray | None] | None] = [None] * self.num_envs
        self._renderer: GainRenderer | None = None
        self._renderers: list[GainRenderer] = []

    # ---- seeding and resets
    def _seed(self, seed) -> None:
        N = self.num_envs
        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random(None)[0] for _ in range(N)]
            return
        if is_integer(seed):
            seeds = [int(seed) + i for i in range(N)]
        elif isinstance(seed, Sequence) and not isinstance(seed, str):
            if len(seed) != N:
                raise ConfigError("seed", f"expected {N} seeds, got {len(seed)}")
            seeds = list(seed)
        else:
            raise ConfigError("seed", f"expected an int, a list of {N} ints or None, got {seed!r}")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]

    def _draw(self, rows: np.ndarray, options) -> np.ndarray:
        for i in rows:
            self._episodes[i] = self.task.draw(self._rngs[i], options)
            self._last[i] = None
        self._needs_reset[rows] = False
        self._elapsed[rows] = 0
        return rows

    def _observations(self) -> np.ndarray:
        obs = np.zeros(self.observation_space.shape, dtype=np.float32)
        for i, ep in enumerate(self._episodes):
            if ep is not None:
                obs[i] = ep.obs
        return obs

    def reset(self, *, seed=None, options: dict | None = None):
        """Reset all sub-envs (or ``options["reset_mask"]``); seeds are ``seed + i``.

        ``options`` may also hold the single env's ``scenario`` and ``set`` keys, applied
        to every sub-env reset here.
        """
        if options is not None and not isinstance(options, Mapping):
            raise ConfigError("options", f"expected a mapping, got {options!r}")
        options = {} if options is None else dict(options)
        mask = options.pop("reset_mask", None)
        self._seed(seed)
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            m = np.asarray(mask)
            if m.dtype != bool or m.shape != (self.num_envs,):
                raise ConfigError(
                    "options.reset_mask", f"expected a bool array of shape ({self.num_envs},)"
                )
            rows = np.flatnonzero(m)
        self._draw(rows, options or None)
        if self.render_mode == "human":
            self.render()
        return self._observations(), {}

    # ---- stepping
    def _run(self, rows: np.ndarray, actions: np.ndarray, n_clipped: np.ndarray):
        eps = [self._episodes[i] for i in rows]
        record = self.render_mode is not None
        rewards, infos, records = self.task.evaluate(
            eps,
            actions[rows],
            [self._rngs[i] for i in rows],
            n_clipped=n_clipped[rows],
            record=record,
        )
        for j, i in enumerate(rows):
            self._last[i] = (infos[j], records[j])
        self._elapsed[rows] += 1
        return rewards, infos

    def step(self, actions):
        """Simulate the sub-envs' episodes with the gains of ``actions`` (shape ``(N, n)``)."""
        if self._rngs is None or any(ep is None for ep in self._episodes):
            raise ConfigError("reset", "call reset() before step()")
        N = self.num_envs
        a, n_clipped = self.task.check_actions(actions, N)
        rewards = np.zeros(N)
        terminated = np.zeros(N, dtype=bool)
        truncated = np.zeros(N, dtype=bool)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            reset_rows = np.flatnonzero(self._needs_reset)
            run_rows = np.flatnonzero(~self._needs_reset)
            self._draw(reset_rows, None)
        else:
            if self.autoreset_mode == AutoresetMode.DISABLED and self._needs_reset.any():
                raise ConfigError(
                    "reset",
                    f"sub-envs {np.flatnonzero(self._needs_reset).tolist()} have ended; reset them "
                    "with reset(options={'reset_mask': mask}) (autoreset is disabled)",
                )
            run_rows = np.arange(N)
        infos: dict = {}
        if run_rows.size:
            r, env_infos = self._run(run_rows, a, n_clipped)
            rewards[run_rows] = r
            terminated[run_rows] = True
            if self.max_episode_steps is not None:
                truncated[run_rows] = self._elapsed[run_rows] >= self.max_episode_steps
            step_infos = _stack_infos(env_infos, N, run_rows)
        else:
            step_infos = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            final_obs = np.empty(N, dtype=object)
            for i in range(N):
                final_obs[i] = self._episodes[i].obs.copy()
            self._draw(run_rows, None)
            infos["final_obs"] = final_obs
            infos["_final_obs"] = np.ones(N, dtype=bool)
            infos["final_info"] = step_infos
            infos["_final_info"] = np.ones(N, dtype=bool)
        else:
            infos = step_infos
            self._needs_reset = terminated | truncated
        if self.render_mode == "human":
            self.render()
        return self._observations(), rewards, terminated, truncated, infos

    # ---- rendering
    def _scenario(self, i: int) -> Scenario | None:
        ep = self._episodes[i]
        return None if ep is None else ep.scenario

    def render(self):
        """``rgb_array``: a tuple of frames (one per sub-env); ``human``: sub-env 0."""
        if self.render_mode is None:
            return None
        fps = self.metadata["render_fps"]
        if self.render_mode == "human":
            if self._renderer is None:
                self._renderer = GainRenderer("human", fps)
            info, record = self._last[0] if self._last[0] is not None else (None, None)
            poles = None if info is None else info["poles"]
            self._renderer.draw(
                record, poles, self.task.pole_map, episode_title(self._scenario(0), info)
            )
            return None
        while len(self._renderers) < self.num_envs:
            self._renderers.append(GainRenderer("rgb_array", fps))
        frames = []
        for i, rend in enumerate(self._renderers[: self.num_envs]):
            info, record = self._last[i] if self._last[i] is not None else (None, None)
            poles = None if info is None else info["poles"]
            frames.append(
                rend.draw(record, poles, self.task.pole_map, episode_title(self._scenario(i), info))
            )
        return tuple(frames)

    def close_extras(self, **kwargs) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._renderers = []

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_renderers"] = []
        return state
