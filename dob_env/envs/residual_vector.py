"""Native Gymnasium ``VectorEnv`` of ``dob_env/BacklashPendulumResidual-v1``.

All sub-envs live in one :class:`~dob_env.sim.simulation.ClosedLoop` (state arrays of shape
``(num_envs, ...)``) and advance in one call of the numba kernel per step. Each sub-env has
its own random generator, seeded like :class:`gymnasium.vector.SyncVectorEnv` seeds its
envs (``seed + i``), and draws its scenario and sensor noise in the same order as the
single env, so sub-env ``i`` gives exactly the numbers of a single env reset with seed
``seed + i``, across autoresets too.

Made with ``gym.make_vec("dob_env/BacklashPendulumResidual-v1", num_envs=N,
vectorization_mode="vector_entry_point", ...)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dob_env.envs.observation import observation_names, observation_space
from dob_env.envs.rendering import PendulumRenderer, RenderFrameData
from dob_env.envs.residual_compiled import CompiledTask
from dob_env.envs.residual_task import (
    INFO_KEYS,
    GainResolver,
    ResidualSettings,
    StepTerms,
    base_scenario,
)
from dob_env.errors import ConfigError, NonFiniteError, check_int, is_integer
from dob_env.sim.simulation import ClosedLoop

__all__ = ["BacklashPendulumResidualVectorEnv"]


def _autoreset_mode(value) -> AutoresetMode:
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        pass
    names = {m.name.lower(): m for m in AutoresetMode}
    if isinstance(value, str) and value.lower() in names:
        return names[value.lower()]
    raise ConfigError(
        "autoreset_mode", f"expected one of {[m.value for m in AutoresetMode]}, got {value!r}"
    )


class BacklashPendulumResidualVectorEnv(VectorEnv):
    """``num_envs`` residual pendulum envs batched in one closed-loop kernel.

    Takes every argument of :class:`~dob_env.envs.residual.BacklashPendulumResidualEnv`
    (same meaning, same defaults; see its docstring for spaces, reward, info and episode
    end) and:

    Parameters
    ----------
    num_envs : int
        Number of sub-envs.
    max_episode_steps : int or None
        Truncation after this many steps (``gym.make_vec`` passes the registered 400);
        ``None`` never truncates.
    autoreset_mode : AutoresetMode or str
        Gymnasium 1.x autoreset semantics (declared in ``metadata["autoreset_mode"]``):
        ``NEXT_STEP`` (default, as Gymnasium's vector envs), ``SAME_STEP`` (the ended
        episode's last observation and info go to ``infos["final_obs"]`` and
        ``infos["final_info"]``) or ``DISABLED`` (reset with
        ``reset(options={"reset_mask": mask})``).
    render_mode : {"rgb_array"} or None
        ``render()`` then returns one frame per sub-env.
    record_samples : bool
        Keep every physics sample of the last step in :attr:`last_samples` (what an
        evaluator computes its metrics from; default False).

    Notes
    -----
    ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i`` (a list gives one seed per
    sub-env); ``options`` are those of the single env, applied to every sub-env being
    reset, plus ``"reset_mask"`` (bool array of shape ``(num_envs,)``) to reset only some
    of them, in every autoreset mode, and ``"controllers"`` (a sequence of ``num_envs``
    observer gains, names or ``None``) to give each reset sub-env its own gain. Infos are Gymnasium's dict of arrays with ``_key``
    masks, the values and dtypes :class:`gymnasium.vector.SyncVectorEnv` would give.

    See Also
    --------
    dob_env.envs.residual.BacklashPendulumResidualEnv : spaces, reward, info, episode end.
    """

    metadata = {  # noqa: RUF012
        "render_modes": ["rgb_array"],
        "render_fps": 100,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }
    #: The task's implementation: the compiled step (the plain-Python
    #: :class:`~dob_env.envs.residual_task.ResidualTask` is its reference, same numbers).
    task_class = CompiledTask

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        record_samples: bool = False,
        scenario="train",
        **kwargs,
    ) -> None:
        num_envs = check_int("num_envs", num_envs, 1)
        if max_episode_steps is not None:
            max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                "render_mode",
                f"must be one of {self.metadata['render_modes']}, got {render_mode!r}",
            )
        self.settings = st = ResidualSettings.from_kwargs(scenario, **kwargs)
        self._gains = GainResolver(st.controller)
        self._gains.resolve(base_scenario(st.source))  # fail now on a bad controller
        self._mode = _autoreset_mode(autoreset_mode)
        self.metadata = {
            **type(self).metadata,
            "autoreset_mode": self._mode,
            "render_fps": round(1.0 / st.control_dt),
        }
        self.num_envs = N = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, N)
        self.single_observation_space = observation_space(st.privileged)
        self.observation_space = batch_space(self.single_observation_space, N)
        self._dim = self.single_observation_space.shape[0]
        self._renderer = None
        self._loop: ClosedLoop | None = None
        self._state = None
        self._rngs: list[np.random.Generator | None] = [None] * N
        self._scenarios: list = [None] * N
        self._gain_list: list = [None] * N
        self._ff_list: list = [None] * N
        if not isinstance(record_samples, bool):
            raise ConfigError("record_samples", f"expected True or False, got {record_samples!r}")
        self._record = record_samples
        self.last_samples: np.ndarray | None = None
        #: The correction torque [N m] of the last step that reached the loop, shape ``(N,)``
        #: (the scaled action, through the ``correction_shaping`` filter if any).
        self.last_correction: np.ndarray | None = None
        self._task = self.task_class(st, N)
        self._n_sub = st.n_substeps
        self._block = st.noise_block
        self._ar = np.arange(N)
        self._steps = np.zeros(N, np.int64)
        self._autoreset = np.zeros(N, bool)
        self._ended = np.zeros(N, bool)
        self._noisy = np.zeros(N, bool)
        self._noise = np.zeros((N, self._block, self._n_sub))
        self._ar_block = self._ar * self._block
        self._nz = np.zeros((N, self._n_sub))
        self._noise_pos = np.full(N, self._block, np.int64)

    # ---- public state
    @property
    def scenarios(self) -> tuple:
        """The current scenario of each sub-env."""
        return tuple(self._scenarios)

    @property
    def gains(self) -> tuple:
        """The current observer gain of each sub-env (``None``: no DOB)."""
        return tuple(self._gain_list)

    @property
    def episode_samples(self) -> np.ndarray:
        """Physics samples taken in each sub-env's current episode (frozen at a divergence)."""
        if self._state is None:
            return np.zeros(self.num_envs, np.int64)
        return self._state.n_samples

    @property
    def n_substeps(self) -> int:
        """Physics samples per env step."""
        return self._n_sub

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Names of the observation entries."""
        return observation_names(self.settings.privileged)

    def get_attr(self, name: str) -> tuple:
        """Attribute ``name`` of every sub-env (``"scenario"`` per sub-env, else shared)."""
        if name == "scenario":
            return self.scenarios
        value = getattr(self, name)
        return tuple(value for _ in range(self.num_envs))

    # ---- reset
    def reset(self, *, seed: int | list | None = None, options: dict[str, Any] | None = None):
        """Reset all sub-envs, or those of ``options["reset_mask"]``."""
        N = self.num_envs
        options = dict(options) if options else {}
        mask = options.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (N,):
                raise ConfigError(
                    "reset_mask", f"expected a bool array of shape ({N},), got {mask!r}"
                )
            if not mask.any():
                raise ConfigError("reset_mask", "must select at least one sub-env")
            if self._loop is None:
                raise ConfigError("reset_mask", "call reset() without a mask first")
        if seed is None:
            seeds = [None] * N
        elif is_integer(seed):
            seeds = [int(seed) + i for i in range(N)]
            super().reset(seed=int(seed))
        elif isinstance(seed, list | tuple) and len(seed) == N:
            seeds = list(seed)
        else:
            raise ConfigError("seed", f"expected None, an int or {N} seeds, got {seed!r}")
        st = self.settings
        per_env = options.pop("controllers", None)
        source, overrides = st.split_options(options)
        given, gain_spec = st.gain_option(options)
        if per_env is not None and (not isinstance(per_env, list | tuple) or len(per_env) != N):
            raise ConfigError("controllers", f"expected a sequence of {N} gains, names or None")
        gains = GainResolver(gain_spec) if given else self._gains
        idx = self._ar if mask is None else np.flatnonzero(mask)
        for i in idx:
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
            s = st.episode_scenario(self._rngs[i], source, overrides)
            if per_env is not None:
                L = None
                if per_env[i] is not None:
                    s, L = GainResolver(per_env[i]).resolve(s)
            else:
                s, L = gains.resolve(s)
            self._scenarios[i] = s
            self._gain_list[i] = L
            self._ff_list[i] = st.feedforward(s)
        if mask is None:
            self._loop = ClosedLoop.from_scenarios(
                self._scenarios,
                self._gain_list,
                feedforward=self._ff_list,
                observer_source=self._gains.observer,
                **st.loop_kwargs(),
            )
            self._state = self._loop.reset()
        else:
            self._install(idx)
        self._start(idx)
        infos = self._reset_info(idx, None if mask is None else mask.copy())
        return self._observe(), infos

    def _install(self, idx) -> None:
        """Put the drawn scenarios of ``idx`` into the loop (one batch) and reset those loops."""
        try:
            self._loop.set_envs(
                idx,
                [self._scenarios[i] for i in idx],
                [self._gain_list[i] for i in idx],
                feedforward=[self._ff_list[i] for i in idx],
            )
        except ConfigError as exc:
            raise ConfigError(
                exc.field,
                f"{exc.message} (the vector env allocates at its first reset; "
                "pass max_delay_steps=... for longer sensor delays)",
            ) from exc
        self._loop.reset(self._state, idx)

    def _start(self, idx) -> None:
        """Per-episode bookkeeping of the sub-envs ``idx`` after their loop reset."""
        scen = [self._scenarios[i] for i in idx]
        self._task.start(idx, scen, [self._gain_list[i] for i in idx], self._state)
        self._noisy[idx] = [s.sensor.noise_std > 0.0 for s in scen]
        self._noise_pos[idx] = self._block
        self._steps[idx] = 0
        self._autoreset[idx] = False
        self._ended[idx] = False

    # ---- step
    def _check_actions(self, actions) -> np.ndarray:
        N = self.num_envs
        if not isinstance(actions, np.ndarray):
            if isinstance(actions, list | tuple):
                actions = np.asarray(actions)
            else:
                raise ConfigError(
                    "actions",
                    f"expected a float array of shape ({N}, 1), got {type(actions).__name__}",
                )
        if actions.dtype.kind != "f":
            raise ConfigError(
                "actions", f"expected a floating-point array, got dtype {actions.dtype}"
            )
        if actions.shape != (N, 1):
            raise ConfigError("actions", f"expected shape ({N}, 1), got {actions.shape}")
        a = actions[:, 0].astype(np.float64)
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a))
            raise NonFiniteError("actions", f"must be finite (sub-envs {bad.tolist()})")
        return a

    def step(self, actions):
        """Step every sub-env (autoresetting as ``metadata["autoreset_mode"]`` says)."""
        N = self.num_envs
        a = self._check_actions(actions)
        if self._state is None:
            raise ConfigError("reset", "call reset() before step()")
        mode = self._mode
        if mode is AutoresetMode.DISABLED and self._ended.any():
            raise ConfigError(
                "reset_mask",
                f"sub-envs {np.flatnonzero(self._ended).tolist()} ended; reset them with "
                "reset(options={'reset_mask': mask}) before stepping (autoreset is disabled)",
            )
        pending = self._autoreset.copy()
        active = ~pending
        a, r, clipped = self._task.correction(a)
        self.last_correction = r
        # sensor noise: each sub-env draws blocks from its own generator, as the single env
        noisy = self._noisy & active
        refill = noisy & (self._noise_pos == self._block)
        if refill.any():
            for i in np.flatnonzero(refill).tolist():
                self._rngs[i].standard_normal(out=self._noise[i])
            self._noise_pos[refill] = 0
        # row (env, position) of the (N * block, n_sub) view of the noise blocks
        rows = self._ar_block + np.minimum(self._noise_pos, self._block - 1)
        noise_rows = self._noise.reshape(N * self._block, self._n_sub)  # a view
        nz = np.take(noise_rows, rows, axis=0, out=self._nz)
        self._noise_pos += noisy
        state = self._state
        rec = self._loop.step(
            state, self._n_sub, residual=r, noise=nz, record=self._record, validate=False
        )
        if self._record:
            self.last_samples = rec
        obs, reward, diverged, step_info = self._task.step(state, a, clipped, active)
        self._steps += 1
        terminated = diverged.copy()
        if self.max_episode_steps is None:
            truncated = np.zeros(self.num_envs, bool)
        else:
            truncated = self._steps >= self.max_episode_steps
        infos = self._with_masks(step_info, np.ones(self.num_envs, bool))
        if mode is AutoresetMode.NEXT_STEP:
            if pending.any():
                idx = np.flatnonzero(pending)
                self._redraw(idx)
                reward[idx] = 0.0
                terminated[idx] = False
                truncated[idx] = False
                self._overwrite_info(infos, idx)
                obs = self._observe()
            self._autoreset = terminated | truncated
        elif mode is AutoresetMode.SAME_STEP:
            done = terminated | truncated
            if done.any():
                idx = np.flatnonzero(done)
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in idx:
                    final_obs[i] = obs[i].copy()
                final_info = {}
                for key in INFO_KEYS:
                    final_info[key] = np.where(done, infos[key], np.zeros_like(infos[key]))
                    final_info[f"_{key}"] = done.copy()
                self._redraw(idx)
                self._overwrite_info(infos, idx)
                obs = self._observe()
                infos["final_obs"] = final_obs
                infos["_final_obs"] = done.copy()
                infos["final_info"] = final_info
                infos["_final_info"] = done.copy()
        else:
            self._ended = terminated | truncated
        return obs, reward, terminated, truncated, infos

    def _redraw(self, idx) -> None:
        """Autoreset the sub-envs ``idx``: next draw of their generator, as ``env.reset()``."""
        for i in idx:
            s, L = self._gains.resolve(self.settings.episode_scenario(self._rngs[i]))
            self._scenarios[i] = s
            self._gain_list[i] = L
        self._install(idx)
        self._start(idx)

    # ---- observations and infos
    def _observe(self) -> np.ndarray:
        return self._task.observe(self._state)

    def _step_info(self, terms: StepTerms, mask) -> dict:
        return self._with_masks(self._task.info(self._state, terms), mask)

    @staticmethod
    def _with_masks(values: dict, mask) -> dict:
        info = {}
        for key, value in values.items():
            info[key] = value
            info[f"_{key}"] = mask.copy()
        return info

    def _overwrite_info(self, infos: dict, idx) -> None:
        """Put the reset info of the freshly reset sub-envs ``idx`` into ``infos``."""
        fresh = self._task.info(self._state, StepTerms.zeros(self.num_envs))
        for key in INFO_KEYS:
            infos[key][idx] = fresh[key][idx]

    def _reset_info(self, idx, mask) -> dict:
        N = self.num_envs
        info = self._step_info(StepTerms.zeros(N), np.ones(N, bool) if mask is None else mask)
        if mask is not None:  # only the reset sub-envs report (SyncVectorEnv's zeros elsewhere)
            for key in INFO_KEYS:
                info[key][~mask] = 0
        return info

    # ---- rendering
    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per sub-env (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="rgb_array" to gym.make_vec.'
            )
            return None
        if self._state is None:
            raise ConfigError("reset", "call reset() before render()")
        if self._renderer is None:
            self._renderer = PendulumRenderer(self.render_mode, fps=self.metadata["render_fps"])
        limit = self.settings.residual_limit
        frames = []
        for i in range(self.num_envs):
            frames.append(self._renderer.render(RenderFrameData.from_state(self._state, i, limit)))
        return tuple(frames)

    def close_extras(self, **kwargs) -> None:
        """Close the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
