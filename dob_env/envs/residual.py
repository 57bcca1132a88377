"""``dob_env/BacklashPendulumResidual-v1``: a residual torque on top of the DOB-augmented loop.

The env runs the one closed-loop simulator of :mod:`dob_env.sim.simulation` (plant (25),
backlash, feedback linearization (32), lead compensator (33) and the DOB observer (18)) and
adds the agent's residual torque to the control signal. :class:`ResidualSettings` and
:func:`load_scenario_source` are shared with the vector env of
:mod:`dob_env.envs.residual_vector`, which gives the same numbers.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dob_env.designs import CONTROLLER_NAMES, DESIGN_DIR, load_design, resolve_controller
from dob_env.envs.observation import (
    observation_names,
    observation_space,
)
from dob_env.envs.residual_task import INFO_KEYS, ResidualTask, StepTerms, episode_constants
from dob_env.errors import ConfigError, NonFiniteError, check_finite, check_positive, format_bytes
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.signals import MAX_DELAY_STEPS
from dob_env.sim import kernel as _k
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from dob_env.sim.scenarios import Scenario
from dob_env.sim.simulation import ClosedLoop

__all__ = [
    "BASES",
    "DEFAULT_CONTROLLER",
    "DEFAULT_RESIDUAL_LIMIT",
    "INFO_KEYS",
    "RATE_ESTIMATES",
    "BacklashPendulumResidualEnv",
    "ResidualSettings",
    "episode_constants",
    "load_scenario_source",
]

#: Default observer gain: our NLP design with the implementability bound on |λ|.
DEFAULT_CONTROLLER = "nlp_robust"
#: Base controllers under the agent: the DOB loop alone, or with the 2-DOF feedforward.
BASES = ("dob", "two-dof")
#: Default bound on the total residual torque [N m]: the 2-DOF feedforward stays below it
#: on 99.8 % of the test distribution's samples (``benchmarks/bench_residual_limit.py``).
DEFAULT_RESIDUAL_LIMIT = 5.0
#: Choices of ``rate_estimate``.
RATE_ESTIMATES = ("auto", "observer", "difference")
_RESET_OPTION = "scenario"
#: Reset option giving the episode's observer gain (what a gain agent chose).
_GAIN_OPTION = "controller"


# --------------------------------------------------------------------------- configuration
def load_scenario_source(spec) -> Scenario | ScenarioDistribution:
    """A fixed scenario or a scenario distribution, from a name, a path or an object.

    Parameters
    ----------
    spec : str, Path, Scenario or ScenarioDistribution
        A name in ``configs/scenarios/`` (``"case1"``, ``"case2"``, ``"train"``, ``"test"``)
        or a path. A YAML file with a ``base`` key is a distribution
        (:func:`dob_env.sim.randomization.load_distribution`), any other a scenario
        (:func:`dob_env.sim.scenarios.load_scenario`).

    Raises
    ------
    ConfigError
        Naming ``scenario`` if the file does not exist, or the offending key of the file.
    """
    if isinstance(spec, Scenario | ScenarioDistribution):
        return spec
    if not isinstance(spec, str | os.PathLike):
        raise ConfigError(
            "scenario",
            f"expected a scenario name, path, Scenario or ScenarioDistribution, "
            f"got {type(spec).__name__}",
        )
    return load_scenario_or_distribution(spec)


def _base_scenario(source: Scenario | ScenarioDistribution) -> Scenario:
    return source if isinstance(source, Scenario) else source.base


def _max_delay(source: Scenario | ScenarioDistribution) -> int:
    """The largest sensor delay [samples] the source can produce."""
    base = _base_scenario(source)
    d = base.sensor.delay_steps
    if isinstance(source, ScenarioDistribution):
        for key, _, hi in source.integer:
            if key == "sensor.delay_steps":
                d = max(d, int(hi))
        for key, values in source.choice:
            if key == "sensor.delay_steps":
                d = max(d, *(int(v) for v in values))
    return d


class _GainResolver:
    """Observer gain of each scenario's nominal model (cached by that model)."""

    def __init__(self, controller) -> None:
        if isinstance(controller, str | os.PathLike):
            self._spec = controller
            self._array = None
        else:
            self._spec = None
            self._array = check_finite("controller", controller).ravel()
        self._cache: dict[tuple, np.ndarray | None] = {}

    def __call__(self, scenario: Scenario) -> np.ndarray | None:
        p = scenario.plant
        key = (p.m, p.l, p.b, p.k, p.K_N_nominal, scenario.exo)
        if key in self._cache:
            return self._cache[key]
        aug = scenario.augmented_system()
        if self._array is not None:
            L = aug.check_gain(self._array, field="controller")
        else:
            name = str(self._spec)
            if name.lower() in CONTROLLER_NAMES:
                L = resolve_controller(name.lower(), aug)
            elif (DESIGN_DIR / f"{name}.yaml").is_file():
                L = aug.check_gain(load_design(name), field="controller")
            else:
                L = resolve_controller(name, aug)
        if L is not None:
            L = np.array(L, dtype=float)
            L.setflags(write=False)
        self._cache[key] = L
        return L


def _check_bool(name: str, value) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ConfigError(name, f"expected True or False, got {value!r}")
    return bool(value)


def _check_int(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ConfigError(name, f"expected an integer >= {low}, got {value!r}")
    return int(value)


# Limits of the env arguments, checked before anything is allocated: the sensor-noise
# buffer of one env (noise_block x physics samples per step, 8 bytes each), the delay
# buffer (as sensor.delay_steps), and the reward weights (the reward stays finite).
_MAX_NOISE_DRAWS = 2**23  # 64 MiB per env
_MIN_E_SCALE = 1e-6  # rad
_MAX_REWARD_WEIGHT = 1e6


@dataclasses.dataclass(frozen=True)
class ResidualSettings:
    """Validated arguments of the residual envs (single and vector); see the env docstring.

    Build with :meth:`from_kwargs`; ``physics_dt``, ``n_substeps`` and
    ``max_delay_steps`` are then resolved.
    """

    source: Scenario | ScenarioDistribution
    controller: Any = DEFAULT_CONTROLLER
    base: str = "dob"
    control_dt: float = 0.01
    physics_dt: float = 1e-3
    n_substeps: int = 10
    residual_limit: float = DEFAULT_RESIDUAL_LIMIT
    action_scale: float = DEFAULT_RESIDUAL_LIMIT
    e_scale: float = 0.1
    action_cost: float = 0.01
    action_rate_cost: float = 0.05
    divergence_penalty: float = 1000.0
    theta_limit: float | None = None
    privileged: bool = False
    rate_estimate: str = "auto"
    rate_filter_hz: float = 20.0
    noise_block: int = 50
    max_delay_steps: int = 0

    @classmethod
    def from_kwargs(
        cls,
        scenario="train",
        *,
        controller=DEFAULT_CONTROLLER,
        base: str = "dob",
        control_dt: float = 0.01,
        physics_dt: float | None = None,
        residual_limit: float = DEFAULT_RESIDUAL_LIMIT,
        action_scale: float | None = None,
        e_scale: float = 0.1,
        action_cost: float = 0.01,
        action_rate_cost: float = 0.05,
        divergence_penalty: float = 1000.0,
        theta_limit: float | None = None,
        privileged: bool = False,
        rate_estimate: str = "auto",
        rate_filter_hz: float = 20.0,
        noise_block: int = 50,
        max_delay_steps: int | None = None,
    ) -> ResidualSettings:
        """Validate the env arguments (each error names its argument)."""
        source = load_scenario_source(scenario)
        base_scenario = _base_scenario(source)
        control_dt = check_positive("control_dt", control_dt)
        physics_dt = (
            base_scenario.dt if physics_dt is None else check_positive("physics_dt", physics_dt)
        )
        ratio = control_dt / physics_dt
        n_sub = round(ratio)
        if n_sub < 1 or abs(ratio - n_sub) > 1e-9 * max(1.0, ratio):
            raise ConfigError(
                "control_dt",
                f"must be a whole multiple of the physics step {physics_dt} s, got {control_dt}",
            )
        if base not in BASES:
            raise ConfigError("base", f"must be one of {list(BASES)}, got {base!r}")
        residual_limit = check_positive("residual_limit", residual_limit)
        if action_scale is None:
            action_scale = residual_limit
        action_scale = check_positive("action_scale", action_scale)
        if rate_estimate not in RATE_ESTIMATES:
            raise ConfigError(
                "rate_estimate", f"must be one of {list(RATE_ESTIMATES)}, got {rate_estimate!r}"
            )
        if n_sub > _MAX_NOISE_DRAWS:
            raise ConfigError(
                "control_dt",
                f"{control_dt:g} s at physics_dt {physics_dt:g} s is {n_sub:.3g} physics samples "
                f"per step ({format_bytes(8 * n_sub)} of sensor noise); the limit is "
                f"{_MAX_NOISE_DRAWS} samples",
            )
        noise_block = _check_int("noise_block", noise_block, 1)
        if noise_block * n_sub > _MAX_NOISE_DRAWS:
            raise ConfigError(
                "noise_block",
                f"{noise_block} steps of {n_sub} physics samples need {noise_block * n_sub:.3g} "
                f"noise draws ({format_bytes(8 * noise_block * n_sub)}) per env; the limit is "
                f"{_MAX_NOISE_DRAWS} draws ({format_bytes(8 * _MAX_NOISE_DRAWS)})",
            )
        e_scale = check_positive("e_scale", e_scale)
        if e_scale < _MIN_E_SCALE:
            raise ConfigError(
                "e_scale",
                f"must be >= {_MIN_E_SCALE:g} rad (the reward divides by e_scale**2), got {e_scale!r}",
            )
        for name, weight in (
            ("action_cost", action_cost),
            ("action_rate_cost", action_rate_cost),
            ("divergence_penalty", divergence_penalty),
        ):
            if check_positive(name, weight, allow_zero=True) > _MAX_REWARD_WEIGHT:
                raise ConfigError(
                    name, f"must be <= {_MAX_REWARD_WEIGHT:g} (a finite reward), got {weight!r}"
                )
        need_delay = _max_delay(source)
        if max_delay_steps is None:
            max_delay_steps = need_delay
        max_delay_steps = _check_int("max_delay_steps", max_delay_steps, 0)
        if max_delay_steps > MAX_DELAY_STEPS:
            raise ConfigError(
                "max_delay_steps",
                f"must be <= {MAX_DELAY_STEPS} (MAX_DELAY_STEPS, the largest sensor.delay_steps), "
                f"got {max_delay_steps}",
            )
        if max_delay_steps < need_delay:
            raise ConfigError(
                "max_delay_steps", f"the scenario needs {need_delay}, got {max_delay_steps}"
            )
        out = cls(
            source=source,
            controller=controller,
            base=base,
            control_dt=control_dt,
            physics_dt=physics_dt,
            n_substeps=n_sub,
            residual_limit=residual_limit,
            action_scale=action_scale,
            e_scale=e_scale,
            action_cost=check_positive("action_cost", action_cost, allow_zero=True),
            action_rate_cost=check_positive("action_rate_cost", action_rate_cost, allow_zero=True),
            divergence_penalty=check_positive(
                "divergence_penalty", divergence_penalty, allow_zero=True
            ),
            theta_limit=None if theta_limit is None else check_positive("theta_limit", theta_limit),
            privileged=_check_bool("privileged", privileged),
            rate_estimate=rate_estimate,
            rate_filter_hz=check_positive("rate_filter_hz", rate_filter_hz),
            noise_block=noise_block,
            max_delay_steps=max_delay_steps,
        )
        out.episode_scenario(np.random.default_rng(0))  # fail now on a bad base scenario
        return out

    def feedforward(self, scenario: Scenario) -> ReferenceFeedforward | None:
        """The base controller's reference feedforward for ``scenario`` (``None`` for ``dob``).

        ``two-dof`` uses the nominal model of the scenario's plant and the nominal dead
        band (:meth:`dob_env.model.feedforward.ReferenceFeedforward.nominal`).
        """
        if self.base == "dob":
            return None
        return ReferenceFeedforward.nominal(scenario.plant)

    @property
    def rate_filter_alpha(self) -> float:
        """Pole :math:`e^{-2\\pi f_c \\Delta t_c}` of the difference filter."""
        return math.exp(-2.0 * math.pi * self.rate_filter_hz * self.control_dt)

    def split_options(self, options) -> tuple[Scenario | ScenarioDistribution | None, dict]:
        """``(source, overrides)`` of ``reset(options=...)``.

        ``options`` may hold ``"scenario"`` (a name, path or object, for this episode) and
        scenario keys, dotted (``"plant.K_N": 1.2``) or nested (``"plant": {"K_N": 1.2}``);
        the keys are validated when :meth:`episode_scenario` applies them.
        """
        if options is None:
            return None, {}
        if not isinstance(options, Mapping):
            raise ConfigError("options", f"expected a mapping, got {type(options).__name__}")
        source, overrides = None, {}
        for key, value in options.items():
            if key == _RESET_OPTION:
                source = load_scenario_source(value)
            elif key == _GAIN_OPTION:
                continue  # see gain_option
            elif key == "dt" or (isinstance(key, str) and key.startswith("dt.")):
                raise ConfigError("dt", "the physics step is fixed per env; pass physics_dt=...")
            elif key == "duration":
                raise ConfigError(
                    "duration",
                    "the episode length is set by max_episode_steps (the TimeLimit of "
                    "gym.make), not by the scenario's duration; pass max_episode_steps=...",
                )
            else:
                overrides[key] = value
        return source, overrides

    @staticmethod
    def gain_option(options):
        """The ``"controller"`` of ``reset(options=...)`` (a gain, a name or ``None``), if any.

        Returns ``(given, value)``: ``given`` is False when the option is absent.
        """
        if isinstance(options, Mapping) and _GAIN_OPTION in options:
            return True, options[_GAIN_OPTION]
        return False, None

    def episode_scenario(self, rng, source=None, overrides=None) -> Scenario:
        """Draw (with ``rng``) or take the episode's scenario and apply the env settings.

        Precedence: ``overrides`` > env arguments (``physics_dt``, ``theta_limit``) >
        the scenario file.
        """
        source = self.source if source is None else source
        s = source.sample(rng) if isinstance(source, ScenarioDistribution) else source
        changes = {}
        if s.dt != self.physics_dt:
            changes["dt"] = self.physics_dt
        if self.theta_limit is not None and s.theta_limit != self.theta_limit:
            changes["theta_limit"] = self.theta_limit
        if changes:
            s = dataclasses.replace(s, **changes)
        if overrides:
            s = s.with_overrides(overrides)
        return s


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
    """
    ## Description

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

    ## Action Space

    ``Box(-1, 1, shape=(1,), float32)``, scaled by ``action_scale`` [N m] (default:
    ``residual_limit``): :math:`r_a = a \\cdot` ``action_scale``. Out-of-range actions are
    clipped and counted (``info["clipped"]``, ``info["clipped_total"]``); samples whose
    total residual reaches ``residual_limit`` are counted too (``info["at_bound"]``, the
    fraction of this step's samples, and ``info["at_bound_total"]``). NaN/inf raise
    :class:`~dob_env.errors.NonFiniteError`; a wrong shape or a non-float dtype raises
    :class:`~dob_env.errors.ConfigError` (both are ``ValueError``).

    | Num | Action                      | Min | Max |
    |-----|-----------------------------|-----|-----|
    | 0   | correction / action_scale   | -1  | 1   |

    ## Observation Space

    ``Box(-10, 10, shape=(11,), float32)`` (18 with ``privileged=True``). Each entry is a
    quantity divided by a fixed scale (:mod:`dob_env.envs.observation`) and clipped to
    ±10. All of them come from the last physics sample the controller processed (the
    loop is one sample behind the agent's decision: the realistic computation delay).
    The measurements are those of the scenario's sensor: quantized (4096-count encoder in
    the training and test distributions), noisy and delayed. The reference and its
    derivatives are known exactly, as to any real controller.

    | Num | Observation                                   | Scale      | Min | Max |
    |-----|-----------------------------------------------|------------|-----|-----|
    | 0   | measured tracking error y_ref − y_meas        | 0.1 rad    | -10 | 10  |
    | 1   | reference y_ref                               | 1 rad      | -10 | 10  |
    | 2   | reference rate ẏ_ref = A ω cos(ω t + φ)       | 5 rad/s    | -10 | 10  |
    | 3   | reference acceleration ÿ_ref = −ω² y_ref      | 50 rad/s²  | -10 | 10  |
    | 4   | DOB estimate ŵ                                | 5 (N m/K̄N) | -10 | 10  |
    | 5   | ŵ of the internal model's resonant modes      | 5 (N m/K̄N) | -10 | 10  |
    | 6   | measured angle y_meas                         | 1 rad      | -10 | 10  |
    | 7   | angular-rate estimate ẏ̂ (see below)          | 5 rad/s    | -10 | 10  |
    | 8   | observer innovation y_meas − ŷ (0 w/o DOB)    | 0.002 rad  | -10 | 10  |
    | 9   | last action a                                 | 1          | -1  | 1   |
    | 10  | total residual r at the last sample           | 5 N m      | -10 | 10  |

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

    | Num | Observation                                  | Scale     |
    |-----|----------------------------------------------|-----------|
    | 11  | true angle θ                                 | 1 rad     |
    | 12  | true rate θ̇                                  | 5 rad/s   |
    | 13  | true tracking error y_ref − θ                | 0.1 rad   |
    | 14  | disturbance torque T_dist                    | 5 N m     |
    | 15  | slope error δ_K = (K_N − K̄N)/r_K             | 1         |
    | 16  | backlash dead band Δ1 − Δ2 (0 if disabled)   | 0.5       |
    | 17  | disturbance frequency f_d                    | 10 Hz     |

    ## Rewards

    :math:`R = -\\overline{e^2}/e_{scale}^2 - c\\,r_a^2 - c_\\Delta (r_a - r_{a,prev})^2
    - P\\,[\\text{diverged}]`, where :math:`\\overline{e^2}` is the mean over the step's
    physics samples of the true tracking error :math:`(y_{ref} - \\theta)^2` (the same
    samples as the simulator's RMS), :math:`r_a` the correction in N m, ``e_scale`` = 0.1
    rad, ``action_cost`` c = 0.01 and ``action_rate_cost`` :math:`c_\\Delta` = 0.05 per
    (N m)² (discourages chattering; in physical units, so that a larger ``action_scale``
    does not make chattering cheaper) and ``divergence_penalty`` P = 1000 (so that ending
    an episode early never pays). The maximum is 0; each term is in ``info``.

    ## Starting State

    The scenario's initial state (``start``): at rest in the paper's ``case1`` and
    ``case2`` (θ = θ̇ = 0, controller and observer at zero); on the reference in the
    ``train`` and ``test`` distributions (θ(0) = y_ref(0), θ̇(0) = ẏ_ref(0), the observer's
    plant states consistent, its disturbance states at zero). With a distribution
    (default ``"train"``) each reset draws a new scenario from ``self.np_random``; the
    sensor noise is drawn from ``self.np_random`` too, in blocks of ``noise_block``
    steps (standard normals, scaled by the scenario's ``noise_std``).

    ## Episode End

    *Termination*: |θ| beyond ``theta_limit`` (default: the scenario's, π) or any
    non-finite value in the loop; then ``info["diverged"]`` is True and the observation
    is the last finite one (never NaN). *Truncation*: only by ``TimeLimit``
    (``max_episode_steps=400``, 4 s at 100 Hz, set at registration).

    ## Info

    ``t`` (time of the sample observed), ``e`` (true tracking error), ``e_meas``,
    ``theta``, ``w_hat``, ``t_dist``, ``u`` (lead compensator), ``v`` (total control (32)
    with the residual), ``backlash_output`` (actuator torque :math:`T_{in}`), ``residual``
    (total residual r at the last sample) and ``correction`` (:math:`r_a`) [N m],
    ``reward_tracking``, ``reward_action``, ``reward_action_rate``,
    ``reward_divergence``, ``diverged``, ``clipped`` (this step), ``clipped_total`` (this
    episode), ``at_bound`` (fraction of this step's samples at ``residual_limit``) and
    ``at_bound_total`` (samples this episode). All Python ``float``/``bool``/``int``.
    :attr:`scenario` is the episode's scenario.

    ## Arguments

    - ``scenario``: scenario or distribution: a name in ``configs/scenarios/``
      (``case1``, ``case2``, ``train`` (default), ``test``), a path, or a ``Scenario`` /
      ``ScenarioDistribution``.
    - ``controller``: observer gain: ``"nlp_robust"`` (default), ``"nlp_implementable"``,
      ``"paper"``, ``"nlp"``, ``"l0"``, ``"none"`` (no DOB), a design file, or an array
      (``tf2ss``).
    - ``base``: ``"dob"`` (default) or ``"two-dof"`` (see Description).
    - ``control_dt`` (0.01 s), ``physics_dt`` (the scenario's dt, 1 ms).
    - ``residual_limit`` (5 N m: the 2-DOF feedforward stays below it on 99.8 % of the
      test distribution's samples), ``action_scale`` (default ``residual_limit``),
      ``e_scale``, ``action_cost``, ``action_rate_cost``, ``divergence_penalty``,
      ``theta_limit``.
    - ``privileged`` (False), ``rate_estimate`` ("auto"), ``rate_filter_hz`` (20).
    - ``noise_block`` (50 steps), ``max_delay_steps`` (what the scenario needs).
    - ``render_mode``: ``"rgb_array"`` or ``"human"`` (pygame).

    ``reset(options=...)`` overrides scenario keys for that episode, dotted or nested,
    validated (an unknown key raises :class:`~dob_env.errors.ConfigError` naming it),
    takes another ``"scenario"``, or another ``"controller"`` (observer gain: a name or
    an array, for that episode; what a gain agent chose):

    ```python
    >>> import gymnasium as gym, dob_env
    >>> env = gym.make("dob_env/BacklashPendulumResidual-v1", scenario="train")
    >>> obs, info = env.reset(seed=0, options={"plant.K_N": 1.2})
    >>> obs.shape, obs.dtype
    ((11,), dtype('float32'))

    ```

    ## Version History

    * v1: the reference acceleration, the DOB's resonant-mode estimate, its innovation and
      the total residual are observed; ``base``
      (``"two-dof"``: the reference feedforward under the agent); the action is scaled by
      ``action_scale`` and the total residual bounded by ``residual_limit`` (default 5 N m,
      was 1); action costs in N m; the train and test distributions start on the
      reference. v0 was never released and is not registered.
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}  # noqa: RUF012

    def __init__(self, scenario="train", *, render_mode: str | None = None, **kwargs) -> None:
        self.settings = ResidualSettings.from_kwargs(scenario, **kwargs)
        st = self.settings
        self._gains = _GainResolver(st.controller)
        self._gains(_base_scenario(st.source))  # fail now on a bad controller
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
        self._task = ResidualTask(st, None)
        self._r = np.zeros(1)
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
        L = _GainResolver(gain_spec)(s) if given else self._gains(s)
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
        self._task.start([0], [s], [L], self._state)
        obs = self._task.observe(self._state)
        info = self._task.info(self._state, StepTerms.zeros(None))
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _new_loop(self, s: Scenario, L, ff) -> None:
        st = self.settings
        self._loop = ClosedLoop.from_scenario(
            s, L, max_delay=st.max_delay_steps, feedforward=ff, residual_limit=st.residual_limit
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
        a, torque, clipped = self._task.correction(a)
        self._r[0] = torque
        if self._noisy:
            if self._noise_pos == self._block:
                self._noise = self.np_random.standard_normal((self._block, 1, self._n_sub))
                self._noise_pos = 0
            nz = self._noise[self._noise_pos]
            self._noise_pos += 1
        else:
            nz = None
        state = self._state
        self._loop.step(state, self._n_sub, residual=self._r, noise=nz, validate=False)
        terms = self._task.account(state, a, clipped)
        obs = self._task.observe(state)
        info = self._task.info(state, terms)
        if self.render_mode == "human":
            self.render()
        return obs, terms.reward, terms.diverged, False, info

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
            from dob_env.envs.rendering import PendulumRenderer

            self._renderer = PendulumRenderer(self.render_mode, fps=self.metadata["render_fps"])
        return self._renderer.render(self._frame(0))

    def _frame(self, i: int):
        from dob_env.envs.rendering import RenderFrameData

        sg = self._state.sig[i]
        return RenderFrameData(
            theta=float(sg[_k.G_TH]),
            y_ref=float(sg[_k.G_YREF]),
            t_dist=float(sg[_k.G_TD]),
            w_hat=float(sg[_k.G_W]),
            residual=float(sg[_k.G_R]),
            residual_limit=self.settings.residual_limit,
            diverged=bool(self._state.x[i, _k.S_DIV] != 0.0),
        )

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # pygame surfaces do not pickle; re-created on render()
        return state
