"""``dob_env/BacklashPendulumResidual-v1``: a residual torque on top of the DOB-augmented loop.

The env runs the one closed-loop simulator of :mod:`dob_env.sim.simulation` (plant (25),
backlash, feedback linearization (32), lead compensator (33) and the DOB observer (18)) and
adds the agent's residual torque to the control signal. Its settings, gain choice, reward,
observation and info are :mod:`dob_env.envs.residual_task`'s, shared with the vector env of
:mod:`dob_env.envs.residual_vector`, which gives the same numbers.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dob_env.envs.observation import (
    observation_names,
    observation_space,
)
from dob_env.envs.rendering import PendulumRenderer, RenderFrameData
from dob_env.envs.residual_compiled import CompiledTask
from dob_env.envs.residual_task import (
    GainResolver,
    ResidualSettings,
    StepTerms,
    base_scenario,
)
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.scenarios import Scenario
from dob_env.sim.simulation import ClosedLoop

__all__ = ["BacklashPendulumResidualEnv"]


def _action_value(action) -> float:
    """The scalar of a ``(1,)`` float action; raises naming ``action`` otherwise."""
    if isinstance(action, np.ndarray):
        arr = action
    elif isinstance(action, list | tuple):
        try:
            arr = np.asarray(action)
        except ValueError as exc:
            raise ConfigError("action", f"expected a float array of shape (1,): {exc}") from exc
    else:
        raise ConfigError(
            "action", f"expected a float array of shape (1,), got {type(action).__name__}"
        )
    if arr.dtype.kind != "f":
        raise ConfigError("action", f"expected a floating-point array, got dtype {arr.dtype}")
    if arr.shape != (1,):
        raise ConfigError("action", f"expected shape (1,), got {arr.shape}")
    value = float(arr[0])
    if not math.isfinite(value):
        raise NonFiniteError("action", f"must be finite, got {value!r}")
    return value


# --------------------------------------------------------------------------- the env
class BacklashPendulumResidualEnv(gym.Env):
    """A residual torque on top of the DOB-augmented loop of the backlash pendulum.

    **Description**

    The inverted pendulum (25) of El-Shaer & Bajodah with actuator backlash, tracking
    :math:`y_{ref} = A\\sin(2\\pi f t + \\varphi)` under a disturbance torque
    :math:`T_{dist}`, controlled by the paper's DOB-augmented loop: feedback linearization
    (32), lead compensator (33) and the disturbance observer (18) with gain ``controller``
    (default: our NLP design with the sensor-robust bound :math:`|\\lambda| \\le 2\\pi\\cdot 20`
    rad/s, ``nlp_robust``; the 40 Hz ``nlp_implementable`` design diverges in some draws of
    the sensor-realistic training and test distributions, see
    ``configs/synthesis/paper_robust.yaml``). The agent adds a correction torque
    :math:`r_a` to that controller's output, on top of the base controller ``base``:

    :math:`v = -mgl\\sin(y)/\\bar K_N + u - \\hat w + r`, with the total residual
    :math:`r = \\mathrm{clip}(r_{ff} + r_a, \\pm` ``residual_limit``:math:`)`, and the
    observer is driven by :math:`u - \\hat w + r` (not :math:`u - \\hat w`).

    - ``base="dob"`` (default): :math:`r_{ff} = 0`, the paper's DOB loop alone.
    - ``base="two-dof"``: :math:`r_{ff}` is the nominal inverse-model reference feedforward
      with a backlash inverse (:class:`dob_env.model.feedforward.ReferenceFeedforward`, derived
      there), evaluated by the loop at every physics sample: the strongest classical
      design, and an agent on top of it learns a correction to it.

    **Why the residual enters the observer.** The DOB estimates every input-side torque the
    nominal model does not explain. If it saw only :math:`u - \\hat w`, the agent's
    :math:`r` would be such an unexplained torque: ŵ would converge to :math:`-r` within
    the observer bandwidth and cancel the action. Feeding :math:`u - \\hat w + r` makes the
    residual a *known* input, so the DOB keeps rejecting only the true disturbance
    :math:`T_{dist}` and the backlash error η, and the agent's torque reaches the plant.

    Every physics sample (``physics_dt``, default 1 ms) runs the one simulator kernel of
    :mod:`dob_env.sim.simulation`; one env step holds the action for
    ``control_dt / physics_dt`` samples (default 10 ms / 1 ms = 10). With
    :math:`a \\equiv 0` an episode equals ``dob simulate`` / :func:`dob_env.sim.simulation.simulate`
    of the same scenario, sensor-noise seed, feedforward and bound, sample for sample.

    **Action Space**

    ``Box(-1, 1, shape=(1,), float32)``, scaled by ``action_scale`` [N m] (default:
    ``residual_limit``): :math:`r_a = a \\cdot` ``action_scale``. Out-of-range actions are
    clipped and counted (``info["clipped"]``, ``info["clipped_total"]``); samples whose
    total residual reaches ``residual_limit`` are counted too (``info["at_bound"]``, the
    fraction of this step's samples, and ``info["at_bound_total"]``). NaN/inf raise
    :class:`~dob_env.errors.NonFiniteError`; a wrong shape or a non-float dtype raises
    :class:`~dob_env.errors.ConfigError` (both are ``ValueError``).

    ===  =========================  ===  ===
    Num  Action                     Min  Max
    ===  =========================  ===  ===
    0    correction / action_scale  -1   1
    ===  =========================  ===  ===

    **Observation Space**

    ``Box(-10, 10, shape=(11,), float32)`` (18 with ``privileged=True``). Each entry is a
    quantity divided by a fixed scale (:mod:`dob_env.envs.observation`) and clipped to
    ±10. All of them come from the last physics sample the controller processed (the
    loop is one sample behind the agent's decision: the realistic computation delay).
    The measurements are those of the scenario's sensor: quantized (4096-count encoder in
    the training and test distributions), noisy and delayed. The reference and its
    derivatives are known exactly, as to any real controller.

    ===  ==========================================  ==========  ===  ===
    Num  Observation                                 Scale       Min  Max
    ===  ==========================================  ==========  ===  ===
    0    measured tracking error y_ref − y_meas      0.1 rad     -10  10
    1    reference y_ref                             1 rad       -10  10
    2    reference rate ẏ_ref = A ω cos(ω t + φ)     5 rad/s     -10  10
    3    reference acceleration ÿ_ref = −ω² y_ref    50 rad/s²   -10  10
    4    DOB estimate ŵ                              5 (N m/K̄N)  -10  10
    5    ŵ of the internal model's resonant modes    5 (N m/K̄N)  -10  10
    6    measured angle y_meas                       1 rad       -10  10
    7    angular-rate estimate ẏ̂ (see below)         5 rad/s     -10  10
    8    observer innovation y_meas − ŷ (0 w/o DOB)  0.002 rad   -10  10
    9    last action a                               1           -1   1
    10   total residual r at the last sample         5 N m       -10  10
    ===  ==========================================  ==========  ===  ===

    The rate estimate is never the true rate. ``rate_estimate="observer"`` reads the
    observer state, :math:`\\hat{\\dot y} = \\hat x_p[0]\\,\\bar K_N/J` in the ``tf2ss``
    realization (0 without a DOB); ``"difference"`` low-passes the difference of
    successive measurements at the control rate (first order, ``rate_filter_hz``);
    ``"auto"`` (default) is the observer with a DOB and the difference without. ŵ of the
    modes (:math:`\\hat w_2` of (23)) and the innovation tell what the DOB's internal model
    explains and what it does not: a disturbance at the model's 5 Hz is in the first, one
    off it in the second.

    Privileged (simulator truth, opt-in with ``privileged=True``; a real controller does
    not have these):

    ===  ==========================================  =======
    Num  Observation                                 Scale
    ===  ==========================================  =======
    11   true angle θ                                1 rad
    12   true rate θ̇                                 5 rad/s
    13   true tracking error y_ref − θ               0.1 rad
    14   disturbance torque T_dist                   5 N m
    15   slope error δ_K = (K_N − K̄N)/r_K            1
    16   backlash dead band Δ1 − Δ2 (0 if disabled)  0.5
    17   disturbance frequency f_d                   10 Hz
    ===  ==========================================  =======

    **Rewards**

    :math:`R = -\\overline{e^2}/e_{scale}^2 - c\\,r_a^2 - c_\\Delta (r_a - r_{a,prev})^2
    - P\\,[\\text{diverged}]`, where :math:`\\overline{e^2}` is the mean over the step's
    physics samples of the true tracking error :math:`(y_{ref} - \\theta)^2` (the same
    samples as the simulator's RMS), :math:`r_a` the correction in N m, ``e_scale`` = 0.1
    rad, ``action_cost`` c = 0.01 and ``action_rate_cost`` :math:`c_\\Delta` = 0.05 per
    (N m)² (discourages chattering; in physical units, so that a larger ``action_scale``
    does not make chattering cheaper) and ``divergence_penalty`` P = 1000 (so that ending
    an episode early never pays). The maximum is 0; each term is in ``info``.
    ``tracking_reward="log"`` replaces the first term by
    :math:`-\\log(1 + \\overline{e^2}/e_{floor}^2)` (``e_floor`` = 1e-3 rad): every doubling
    of the error then costs about the same, so an error of 2 mrad where the base is
    nearly exact weighs as much as one of 20 mrad elsewhere.

    **Starting State**

    The scenario's initial state (``start``): at rest in the paper's ``case1`` and
    ``case2`` (θ = θ̇ = 0, controller and observer at zero); on the reference in the
    ``train`` and ``test`` distributions (θ(0) = y_ref(0), θ̇(0) = ẏ_ref(0), the observer's
    plant states consistent, its disturbance states at zero). With a distribution
    (default ``"train"``) each reset draws a new scenario from ``self.np_random``; the
    sensor noise is drawn from ``self.np_random`` too, in blocks of ``noise_block``
    steps (standard normals, scaled by the scenario's ``noise_std``).

    **Episode End**

    *Termination*: ``|θ|`` beyond ``theta_limit`` (default: the scenario's, π) or any
    non-finite value in the loop; then ``info["diverged"]`` is True and the observation
    is the last finite one (never NaN). *Truncation*: only by ``TimeLimit``
    (``max_episode_steps=400``, 4 s at 100 Hz, set at registration).

    **Info**

    ``t`` (time of the sample observed), ``e`` (true tracking error), ``e_meas``,
    ``theta``, ``w_hat``, ``t_dist``, ``u`` (lead compensator), ``v`` (total control (32)
    with the residual), ``backlash_output`` (actuator torque :math:`T_{in}`), ``residual``
    (total residual r at the last sample) and ``correction`` (:math:`r_a`) [N m],
    ``reward_tracking``, ``reward_action``, ``reward_action_rate``,
    ``reward_divergence``, ``diverged``, ``clipped`` (this step), ``clipped_total`` (this
    episode), ``at_bound`` (fraction of this step's samples at ``residual_limit``) and
    ``at_bound_total`` (samples this episode). All Python ``float``/``bool``/``int``.
    :attr:`scenario` is the episode's scenario.

    **Arguments**

    - ``scenario``: scenario or distribution: a name in ``configs/scenarios/``
      (``case1``, ``case2``, ``train`` (default), ``test``), a path, or a ``Scenario`` /
      ``ScenarioDistribution``.
    - ``controller``: observer gain: ``"nlp_robust"`` (default), ``"nlp_implementable"``,
      ``"paper"``, ``"nlp"``, ``"l0"``, ``"none"`` (no DOB), a design file, a gain schedule
      over the reference frequency (``"im_schedule"``: it brings its own internal model,
      the paper's modes plus one at the episode's reference frequency), or an array
      (``tf2ss``).
    - ``observer_hold``: ``"zoh"`` (default, the paper's observer with the measurement held
      over the sample) or ``"foh"`` (its first-order-hold equivalent), and
      ``w_hat_lookahead`` (0 s): the time ahead at which ŵ is read
      (:mod:`dob_env.model.discrete`).
    - ``inverse_in_observer`` (True): whether the DOB's known input includes the 2-DOF
      feedforward's backlash-inverse shift (True, the shipped ``two-dof``) or treats the
      inverse as part of the actuator (False; ``two-dof:im``).
    - ``residual_in_observer`` (True): whether the DOB's known input includes the residual.
      False sends the correction to the plant outside it: the DOB then estimates it with
      the disturbance and rejects it at its internal model's modes (the reference line,
      5 Hz, DC), so the correction acts only through :math:`1 - Q`, where the base is
      not already exact (``configs/agents/residual_im_shaped.yaml``).
    - ``reference_lag`` ("none"): ``"nominal"`` compares the measurement with the
      reference delayed by the sensor's datasheet latency ``sensor.nominal_delay`` (never
      the draw's true delay), :math:`e = y_{ref}(t - \\hat d\\,dt) - y_{meas}`
      (``two-dof:im+lat``). The observation's ``e`` is then that compared error; its
      reference and derivatives stay :math:`y_{ref}(t)`, the reference as it is known.
    - ``correction_shaping`` ("none"): ``"notch"`` or ``"one_minus_q"`` filters the
      correction at the control rate before it reaches the loop, so that it cannot act at
      the lines where the base's internal model makes it exact (DC, its modes, the
      scheduled reference line): notches of ``notch_width_hz`` (0.2 Hz) there, or the
      design's own :math:`1 - Q(z)` (:mod:`dob_env.envs.correction_shaping`). The reward's
      action terms and ``info["correction"]`` stay on the agent's command; ``info["residual"]``
      is what the loop got.
    - ``base``: ``"dob"`` (default) or ``"two-dof"`` (see Description).
    - ``control_dt`` (0.01 s), ``physics_dt`` (the scenario's dt, 1 ms).
    - ``residual_limit`` (5 N m: the 2-DOF feedforward stays below it on 99.8 % of the
      test distribution's samples), ``action_scale`` (default ``residual_limit``),
      ``e_scale``, ``action_cost``, ``action_rate_cost``, ``divergence_penalty``,
      ``theta_limit``, ``tracking_reward`` ("quadratic" or "log") and ``e_floor``.
    - ``privileged`` (False), ``rate_estimate`` ("auto"), ``rate_filter_hz`` (20).
    - ``noise_block`` (50 steps), ``max_delay_steps`` (what the scenario needs).
    - ``render_mode``: ``"rgb_array"`` or ``"human"`` (pygame).

    ``reset(options=...)`` overrides scenario keys for that episode, dotted or nested,
    validated (an unknown key raises :class:`~dob_env.errors.ConfigError` naming it),
    takes another ``"scenario"``, or another ``"controller"`` (observer gain: a name or
    an array, for that episode; what a gain agent chose):

    >>> import gymnasium as gym, dob_env
    >>> env = gym.make("dob_env/BacklashPendulumResidual-v1", scenario="train")
    >>> obs, info = env.reset(seed=0, options={"plant.K_N": 1.2})
    >>> obs.shape, obs.dtype
    ((11,), dtype('float32'))

    **Version History**

    * v1: the reference acceleration, the DOB's resonant-mode estimate, its innovation and
      the total residual are observed; ``base``
      (``"two-dof"``: the reference feedforward under the agent); the action is scaled by
      ``action_scale`` and the total residual bounded by ``residual_limit`` (default 5 N m,
      was 1); action costs in N m; the train and test distributions start on the
      reference. v0 was never released and is not registered.
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # noqa: RUF012
    #: The task's implementation: the compiled step (the plain-Python
    #: :class:`~dob_env.envs.residual_task.ResidualTask` is its reference, same numbers).
    task_class = CompiledTask

    def __init__(self, scenario="train", *, render_mode: str | None = None, **kwargs) -> None:
        self.settings = ResidualSettings.from_kwargs(scenario, **kwargs)
        st = self.settings
        self._gains = GainResolver(st.controller)
        self._gains.resolve(base_scenario(st.source))  # fail now on a bad controller
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                "render_mode",
                f"must be one of {self.metadata['render_modes']}, got {render_mode!r}",
            )
        self.render_mode = render_mode
        fps = round(1.0 / st.control_dt)
        if fps != self.metadata["render_fps"]:
            self.metadata = {**type(self).metadata, "render_fps": fps}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = observation_space(st.privileged)
        self._task = self.task_class(st, None)
        self._shaper = self._task.shaper
        self._scale = st.action_scale
        self._r = np.zeros(1)
        self._nz = np.zeros((1, st.n_substeps))  # the noise of a scenario without any
        self._nz3 = self._nz[None]  # as one block of one step
        self._fused = None
        self._run = self._step_task = None
        self._renderer = None
        self._loop: ClosedLoop | None = None
        self._state = None
        self._scenario: Scenario | None = None
        self._gain = None
        self._n_sub = st.n_substeps
        self._block = st.noise_block
        self._noise = np.zeros((self._block, 1, self._n_sub))
        self._noise_pos = self._block
        self._noisy = False

    # ---- public state
    @property
    def scenario(self) -> Scenario | None:
        """The current episode's scenario (``None`` before the first reset)."""
        return self._scenario

    @property
    def gain(self) -> np.ndarray | None:
        """The episode's observer gain L (``tf2ss``), or ``None`` without a DOB."""
        return None if self._gain is None else self._gain.copy()

    @property
    def feedforward(self) -> ReferenceFeedforward | None:
        """The episode's reference feedforward (``base="two-dof"``), else ``None``."""
        return None if self._loop is None else self._loop.feedforwards[0]

    @property
    def n_substeps(self) -> int:
        """Physics samples per env step."""
        return self._n_sub

    @property
    def observation_names(self) -> tuple[str, ...]:
        """Names of the observation entries."""
        return observation_names(self.settings.privileged)

    @property
    def loop_state(self):
        """The :class:`~dob_env.sim.simulation.LoopState` of the running episode (a copy)."""
        return None if self._state is None else self._state.copy()

    # ---- gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode (see the class docstring for ``options``)."""
        super().reset(seed=seed)
        st = self.settings
        source, overrides = st.split_options(options)
        given, gain_spec = st.gain_option(options)
        s = st.episode_scenario(self.np_random, source, overrides)
        s, L = (GainResolver(gain_spec) if given else self._gains).resolve(s)
        ff = st.feedforward(s)
        if self._loop is None:
            self._new_loop(s, L, ff)
        else:
            try:
                self._loop.set_envs([0], [s], [L], feedforward=[ff])
            except ConfigError:  # needs a larger controller, observer or delay buffer
                self._new_loop(s, L, ff)
            else:
                self._loop.reset(self._state)
        self._scenario, self._gain = s, L
        self._noisy = s.sensor.noise_std > 0.0
        self._noise_pos = self._block
        self._prepare()
        self._task.start([0], [s], [L], self._state)
        obs = self._task.observe(self._state)
        info = self._task.info(self._state, StepTerms.zeros(None))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _prepare(self) -> None:
        """The step's kernel call and task step, bound to this episode's loop and buffers."""
        self._run = self._loop.prepared_step(self._state, self._r, self._nz)
        if isinstance(self._task, CompiledTask):  # the kernel and the task in one call
            self._step_task = self._task.step1
            parts = self._loop.kernel_parts(self._state)
            self._fused = self._task.fused_step1(parts)
        else:  # the reference path
            self._step_task = self._reference_step
            self._fused = None

    def _reference_step(self, a: float, clipped: bool):
        return self._task.step(self._state, a, clipped)

    def _new_loop(self, s: Scenario, L, ff) -> None:
        st = self.settings
        self._loop = ClosedLoop.from_scenario(
            s, L, feedforward=ff, observer_source=self._gains.observer, **st.loop_kwargs()
        )
        self._state = self._loop.reset()

    def step(self, action):
        """Apply the residual ``action`` for one control period."""
        if (
            type(action) is np.ndarray
            and action.shape == (1,)
            and action.dtype.kind == "f"
            and math.isfinite(a := float(action[0]))
        ):
            pass
        else:
            a = _action_value(action)
        if self._state is None:
            raise ConfigError("reset", "call reset() before step()")
        # the action map of ResidualTask.correction, on floats
        clipped = a > 1.0 or a < -1.0
        if clipped:
            a = min(max(a, -1.0), 1.0)
        r = a * self._scale
        if self._shaper is not None:
            r = self._shaper.step1(r)
        if self._noisy:
            if self._noise_pos == self._block:
                self._noise = self.np_random.standard_normal((self._block, 1, self._n_sub))
                self._noise_pos = 0
            noise, pos = self._noise, self._noise_pos
            self._noise_pos += 1
        else:
            noise, pos = self._nz3, 0  # zeros
        if self._fused is not None:
            obs, reward, diverged, info = self._fused(a, clipped, r, noise, pos)
        else:  # the reference path
            self._r[0] = r
            self._run(noise[pos])
            obs, reward, diverged, info = self._step_task(a, clipped)
        if self.render_mode == "human":
            self.render()
        return obs, reward, diverged, False, info

    def render(self):
        """Draw the pendulum, the reference angle and the torques (see ``render_mode``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="rgb_array" or "human" to gym.make.'
            )
            return None
        if self._state is None:
            raise ConfigError("reset", "call reset() before render()")
        if self._renderer is None:
            self._renderer = PendulumRenderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self._frame(0))

    def _frame(self, i: int) -> RenderFrameData:
        return RenderFrameData.from_state(self._state, i, self.settings.residual_limit)

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; re-created on render()
        state["_run"] = state["_step_task"] = state["_fused"] = None  # closures over buffers
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._loop is not None:
            self._prepare()
