"""The task of ``BacklashPendulumResidual``: settings, action map, reward, observation and info, once.

:class:`ResidualSettings` validates the env arguments and draws each episode's scenario,
:class:`GainResolver` gives the observer gain of a scenario, and :class:`ResidualTask` holds
the per-episode bookkeeping of residual envs and turns the closed loop's state into
observations, rewards and infos. The single env
(:class:`~dob_env.envs.residual.BacklashPendulumResidualEnv`) and the native vector env
(:class:`~dob_env.envs.residual_vector.BacklashPendulumResidualVectorEnv`) both call it, so
they cannot drift apart; the envs keep only what differs (random generators, sensor-noise
blocks, autoreset).

One code path, two number types: with ``n_envs=None`` (the single env) every quantity is a
Python ``float``, so that a step carries no array overhead; with ``n_envs=N`` it is an array of
shape ``(N,)``. The formulas use only arithmetic and :func:`_where`/:func:`_clip`, which
take either, so the floats of sub-env ``i`` are the single env's, bit for bit.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import os
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np

from dob_env.designs import DEFAULT_CONTROLLER, is_schedule, resolve_controller
from dob_env.envs.correction_shaping import (
    DEFAULT_NOTCH_WIDTH_HZ,
    CorrectionShaper,
    check_shaping,
)
from dob_env.envs.observation import (
    BACKLASH_WIDTH_SCALE,
    FREQ_SCALE,
    OBS_BOUND,
    OBSERVATION_ENTRIES,
    observation_names,
)
from dob_env.errors import ConfigError, check_finite, check_int, check_positive, format_bytes
from dob_env.model.discrete import OBSERVER_HOLDS
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.observer import nominal_augmented, nominal_key
from dob_env.model.signals import MAX_DELAY_STEPS
from dob_env.sim.closed_loop import REFERENCE_LAGS
from dob_env.sim.layout import SIG, SIGNAL_INDEX, ST
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from dob_env.sim.scenarios import Scenario

if TYPE_CHECKING:
    from dob_env.model.discrete import DiscreteObserver
    from dob_env.synthesis.schedule import ReferenceSchedule

#: The module that reads gain schedules, imported when a schedule is first read.
SCHEDULE_MODULE = "dob_env.synthesis.schedule"

__all__ = [
    "BASES",
    "COMPUTED_ENTRIES",
    "DEFAULT_CONTROLLER",
    "DEFAULT_RESIDUAL_LIMIT",
    "INFO_DTYPES",
    "INFO_KEYS",
    "RATE_ESTIMATES",
    "RESIDUAL_DEFAULTS",
    "SIGNAL_INFO",
    "GainResolver",
    "ResidualSettings",
    "ResidualTask",
    "StepTerms",
    "base_scenario",
    "episode_constants",
    "observation_program",
]

#: Keys of ``info`` (reset and step), in order.
INFO_KEYS = (
    "t",
    "e",
    "e_meas",
    "theta",
    "w_hat",
    "t_dist",
    "u",
    "v",
    "backlash_output",
    "residual",
    "correction",
    "reward_tracking",
    "reward_action",
    "reward_action_rate",
    "reward_divergence",
    "diverged",
    "clipped",
    "clipped_total",
    "at_bound",
    "at_bound_total",
)
#: info key -> signal column of the kernel (the other keys are task terms and flags).
SIGNAL_INFO = (
    ("t", SIG.t),
    ("e", SIG.e_true),
    ("e_meas", SIG.e),
    ("theta", SIG.theta),
    ("w_hat", SIG.w_hat),
    ("t_dist", SIG.t_dist),
    ("u", SIG.u),
    ("v", SIG.v),
    ("backlash_output", SIG.torque),
    ("residual", SIG.residual),
)
#: dtype of each info value in the vector env (floats elsewhere).
INFO_DTYPES = {
    **{k: np.float64 for k in INFO_KEYS},
    "diverged": np.bool_,
    "clipped": np.bool_,
    "clipped_total": np.int64,
    "at_bound_total": np.int64,
}


# --------------------------------------------------------------------------- settings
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


def base_scenario(source: Scenario | ScenarioDistribution) -> Scenario:
    """The scenario itself, or the base scenario of a distribution."""
    return source if isinstance(source, Scenario) else source.base


def _max_delay(source: Scenario | ScenarioDistribution) -> int:
    """The largest sensor delay [samples] the source can produce."""
    if isinstance(source, ScenarioDistribution) and source.families:
        return max(_max_delay(f) for f in source.members)
    base = base_scenario(source)
    d = base.sensor.delay_steps
    if isinstance(source, ScenarioDistribution):
        for key, _, hi in source.integer:
            if key == "sensor.delay_steps":
                d = max(d, int(hi))
        for key, values in source.choice:
            if key == "sensor.delay_steps":
                d = max(d, *(int(v) for v in values))
    return d


#: Internal models whose line :class:`GainResolver` remembers (cleared when full).
_MAX_LINES = 4096


class GainResolver:
    """Observer gain of each scenario's nominal model (cached by that model).

    Parameters
    ----------
    controller : str, path or array_like
        A controller name or design, as :func:`dob_env.designs.resolve_controller` takes
        it, a gain schedule over the reference frequency (a ``kind: reference_schedule``
        file of ``configs/designs/``, :mod:`dob_env.synthesis.schedule`), or a gain in the
        ``tf2ss`` realization (checked against each scenario's augmented system, errors
        naming ``controller``).

    Notes
    -----
    A schedule brings its own internal model: :meth:`resolve` gives the scenario with the
    schedule's modes, the last one at the reference frequency, and the scheduled gain.
    """

    def __init__(self, controller) -> None:
        self._schedule = None
        if isinstance(controller, str | os.PathLike):
            self._spec = controller
            self._array = None
            if is_schedule(controller):
                # by name on first use, as Gymnasium's entry points: the schedule module
                # loads python-control, which `dob agents` and env registration never need
                schedule = importlib.import_module(SCHEDULE_MODULE)
                self._schedule = schedule.load_schedule(controller)
        else:
            self._spec = None
            self._array = check_finite("controller", controller).ravel()
        self._cache: dict[tuple, np.ndarray | None] = {}
        self._lines: dict = {}  # internal model -> (its reference line [Hz], gain) (resolve)

    @property
    def schedule(self) -> ReferenceSchedule | None:
        """The gain schedule, if the controller is one."""
        return self._schedule

    def resolve(self, scenario: Scenario) -> tuple[Scenario, np.ndarray | None]:
        """``(scenario, L)``: the scenario with the controller's internal model, and its gain.

        A schedule puts a mode at the reference's main line
        (:meth:`~dob_env.synthesis.schedule.ReferenceSchedule.reference_line`) and takes its
        scheduled gain; without a line in its band (steps, ramps, chirps) its internal
        model drops that mode and the gain is the schedule's ``fallback`` design.
        """
        sch = self._schedule
        if sch is None:
            return scenario, self(scenario)
        f = sch.reference_line(scenario.reference, scenario.plant)
        exo = sch.fallback_exo() if f is None else sch.exo_for(f)
        if scenario.exo != exo:
            scenario = dataclasses.replace(scenario, exo=exo)
        if f is not None:
            # the schedule's table (or its exact path): no augmented system per frequency;
            # the line is remembered for observer()
            if len(self._lines) >= _MAX_LINES:
                self._lines.clear()
            L = sch.gain(f, plant=scenario.plant)
            self._lines[exo] = (f, L)
            return scenario, L
        key = nominal_key(scenario.plant, scenario.exo)
        L = self._cache.get(key)
        if L is None:
            aug = nominal_augmented(*key)
            if sch.fallback is None:
                raise ConfigError(
                    "controller",
                    f"the reference has no line in the schedule's band {sch.range_hz} Hz "
                    "and the schedule names no fallback design",
                )
            L = np.array(resolve_controller(sch.fallback, aug), dtype=float)
            L.setflags(write=False)
            self._cache[key] = L
        return scenario, L

    def observer(
        self, scenario: Scenario, L, hold: str, lookahead: float
    ) -> DiscreteObserver | None:
        """The discrete observer of a scheduled gain :meth:`resolve` gave, or ``None``.

        For a scenario :meth:`resolve` put a reference mode in, installed with the gain it
        gave, the schedule's
        :meth:`~dob_env.synthesis.schedule.ReferenceSchedule.observer` at that line (its
        table); ``None`` otherwise (the loop discretizes the gain itself). The
        ``observer_source`` of :class:`~dob_env.sim.closed_loop.ClosedLoop`.
        """
        sch = self._schedule
        line = None if sch is None else self._lines.get(scenario.exo)
        if line is None or not np.array_equal(line[1], L):
            return None
        return sch.observer(line[0], scenario.plant, dt=scenario.dt, hold=hold, lookahead=lookahead)

    def __call__(self, scenario: Scenario) -> np.ndarray | None:
        """The (read-only) gain for ``scenario``, or ``None`` for the loop without the DOB."""
        key = nominal_key(scenario.plant, scenario.exo)
        if key in self._cache:
            return self._cache[key]
        aug = nominal_augmented(*key)
        if self._array is not None:
            L = aug.check_gain(self._array, field="controller")
        elif self._schedule is not None:
            scheduled, L = self.resolve(scenario)
            if scheduled.exo != scenario.exo:
                raise ConfigError(
                    "controller",
                    f"the gain schedule {self._spec!r} needs its own internal model; "
                    "use GainResolver.resolve(scenario)",
                )
            return L
        else:
            L = resolve_controller(self._spec, aug)
        if L is not None:
            L = np.array(L, dtype=float)
            L.setflags(write=False)
        self._cache[key] = L
        return L


def _check_bool(name: str, value) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ConfigError(name, f"expected True or False, got {value!r}")
    return bool(value)


# Limits of the env arguments, checked before anything is allocated: the sensor-noise
# buffer of one env (noise_block x physics samples per step, 8 bytes each), the delay
# buffer (as sensor.delay_steps), and the reward weights (the reward stays finite).
_MAX_NOISE_DRAWS = 2**23  # 64 MiB per env
_MIN_E_SCALE = 1e-6  # rad
#: The tracking term of the reward: ``-mean(e^2)/e_scale^2`` ("quadratic", the default)
#: or ``-log(1 + mean(e^2)/e_floor^2)`` ("log": relative accuracy at every error level).
TRACKING_REWARDS = ("quadratic", "log")
_MAX_REWARD_WEIGHT = 1e6


@dataclasses.dataclass(frozen=True)
class ResidualSettings:
    """Validated arguments of the residual envs (single and vector); see the env docstring.

    Build with :meth:`from_kwargs`, whose signature holds every default (one source:
    :data:`RESIDUAL_DEFAULTS` reads them off it); ``physics_dt``, ``n_substeps``,
    ``action_scale`` and ``max_delay_steps`` are then resolved.
    """

    source: Scenario | ScenarioDistribution
    controller: Any
    base: str
    control_dt: float
    physics_dt: float
    n_substeps: int
    residual_limit: float
    action_scale: float
    e_scale: float
    action_cost: float
    action_rate_cost: float
    divergence_penalty: float
    theta_limit: float | None
    privileged: bool
    rate_estimate: str
    tracking_reward: str
    e_floor: float
    rate_filter_hz: float
    noise_block: int
    max_delay_steps: int
    observer_hold: str
    w_hat_lookahead: float
    inverse_in_observer: bool
    residual_in_observer: bool
    reference_lag: str
    correction_shaping: str
    notch_width_hz: float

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
        tracking_reward: str = "quadratic",
        e_floor: float = 1e-3,
        rate_filter_hz: float = 20.0,
        noise_block: int = 50,
        max_delay_steps: int | None = None,
        observer_hold: str = "zoh",
        w_hat_lookahead: float = 0.0,
        inverse_in_observer: bool = True,
        residual_in_observer: bool = True,
        reference_lag: str = "none",
        correction_shaping: str = "none",
        notch_width_hz: float = DEFAULT_NOTCH_WIDTH_HZ,
        **unknown,
    ) -> ResidualSettings:
        """Validate the env arguments (each error names its argument)."""
        if unknown:
            raise ConfigError(
                sorted(unknown)[0],
                "unknown argument of the residual env; see help(dob_env.envs.residual."
                "BacklashPendulumResidualEnv) for its arguments",
            )
        for name, value in (
            ("control_dt", control_dt),
            ("physics_dt", physics_dt),
            ("residual_limit", residual_limit),
            ("action_scale", action_scale),
            ("e_scale", e_scale),
            ("action_cost", action_cost),
            ("action_rate_cost", action_rate_cost),
            ("divergence_penalty", divergence_penalty),
            ("theta_limit", theta_limit),
            ("rate_filter_hz", rate_filter_hz),
            ("w_hat_lookahead", w_hat_lookahead),
        ):
            if isinstance(value, str):  # float("1") would take it
                raise ConfigError(name, f"expected a number, got the string {value!r}")
        source = load_scenario_or_distribution(scenario)
        scenario0 = base_scenario(source)
        control_dt = check_positive("control_dt", control_dt)
        physics_dt = (
            scenario0.dt if physics_dt is None else check_positive("physics_dt", physics_dt)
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
        noise_block = check_int("noise_block", noise_block, 1)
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
        if tracking_reward not in TRACKING_REWARDS:
            raise ConfigError(
                "tracking_reward",
                f"must be one of {list(TRACKING_REWARDS)}, got {tracking_reward!r}",
            )
        e_floor = check_positive("e_floor", e_floor)
        if e_floor < _MIN_E_SCALE:
            raise ConfigError("e_floor", f"must be >= {_MIN_E_SCALE:g} rad, got {e_floor!r}")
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
        max_delay_steps = check_int("max_delay_steps", max_delay_steps, 0)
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
        if observer_hold not in OBSERVER_HOLDS:
            raise ConfigError(
                "observer_hold", f"must be one of {list(OBSERVER_HOLDS)}, got {observer_hold!r}"
            )
        w_hat_lookahead = check_positive("w_hat_lookahead", w_hat_lookahead, allow_zero=True)
        if w_hat_lookahead > control_dt:
            raise ConfigError(
                "w_hat_lookahead",
                f"must be <= control_dt ({control_dt:g} s): it is a sampled-data correction "
                f"of at most a few physics samples, got {w_hat_lookahead:g}",
            )
        if reference_lag not in REFERENCE_LAGS:
            raise ConfigError(
                "reference_lag", f"must be one of {list(REFERENCE_LAGS)}, got {reference_lag!r}"
            )
        correction_shaping, notch_width_hz = check_shaping(
            correction_shaping, notch_width_hz, control_dt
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
            tracking_reward=tracking_reward,
            e_floor=e_floor,
            rate_filter_hz=check_positive("rate_filter_hz", rate_filter_hz),
            noise_block=noise_block,
            max_delay_steps=max_delay_steps,
            observer_hold=observer_hold,
            w_hat_lookahead=w_hat_lookahead,
            inverse_in_observer=_check_bool("inverse_in_observer", inverse_in_observer),
            residual_in_observer=_check_bool("residual_in_observer", residual_in_observer),
            reference_lag=reference_lag,
            correction_shaping=correction_shaping,
            notch_width_hz=notch_width_hz,
        )
        out.episode_scenario(np.random.default_rng(0))  # fail now on a bad base scenario
        return out

    def loop_kwargs(self) -> dict:
        """The :class:`~dob_env.sim.simulation.ClosedLoop` arguments these settings fix."""
        return {
            "max_delay": self.max_delay_steps,
            "residual_limit": self.residual_limit,
            "observer_hold": self.observer_hold,
            "w_hat_lookahead": self.w_hat_lookahead,
            "residual_known": self.residual_in_observer,
            "reference_lag": self.reference_lag,
        }

    def feedforward(self, scenario: Scenario) -> ReferenceFeedforward | None:
        """The base controller's reference feedforward for ``scenario`` (``None`` for ``dob``).

        ``two-dof`` uses the nominal model of the scenario's plant and the nominal dead
        band (:meth:`dob_env.model.feedforward.ReferenceFeedforward.nominal`);
        ``inverse_in_observer`` says whether the DOB's known input includes the backlash
        inverse's shift.
        """
        if self.base == "dob":
            return None
        return ReferenceFeedforward.nominal(scenario.plant, shift_known=self.inverse_in_observer)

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
                source = load_scenario_or_distribution(value)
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


# --------------------------------------------------------------------------- task
#: The residual env's default arguments, ``{name: default}``, read off the signature of
#: :meth:`ResidualSettings.from_kwargs` (their one source; ``None``: resolved from the
#: scenario or another argument). Code that must agree with the env (the bench's
#: ``residual_limit``, the guard's ``control_dt``) takes its default from here.
RESIDUAL_DEFAULTS = MappingProxyType(
    {
        name: p.default
        for name, p in inspect.signature(ResidualSettings.from_kwargs).parameters.items()
        if p.kind is p.KEYWORD_ONLY
    }
)


def _episode_values(s: Scenario) -> tuple[float, ...]:
    """The reference's ``(A ω, ω, φ)`` and the privileged ``(δ_K, backlash width, f_d)``,
    each in its physical unit (:meth:`ResidualTask.observe` divides by the entry's scale)."""
    ref = s.reference
    p = s.plant
    dk = (p.K_N - p.K_N_nominal) / p.r_K if p.r_K > 0 else 0.0
    width = (s.backlash.delta1 - s.backlash.delta2) if s.backlash.enabled else 0.0
    return (ref.amplitude * ref.omega, ref.omega, ref.phase, dk, width, s.disturbance.freq_hz)


def episode_constants(s: Scenario) -> tuple[float, ...]:
    """Per-episode constants of the observation: reference ``(A ω, ω, φ)`` and privileged features.

    The reference rate is :math:`A\\omega\\cos(\\omega t + \\varphi)`, its acceleration
    :math:`-\\omega^2 y_{ref}`; the privileged features are ``(δ_K, backlash width, f_d)``,
    scaled.
    """
    aw, w, phi, dk, width, freq = _episode_values(s)
    return (aw, w, phi, dk, width / BACKLASH_WIDTH_SCALE, freq / FREQ_SCALE)


#: The observation entries the task computes (no kernel signal is the quantity itself), by
#: name; :meth:`ResidualTask.observe` gives each in its physical unit, divided by the
#: entry's scale as the signals are.
COMPUTED_ENTRIES = (
    "reference_rate",
    "reference_accel",
    "angle_rate_estimate",
    "innovation",
    "last_action",
    "delta_K",
    "backlash_width",
    "disturbance_freq",
)


def observation_program(privileged: bool = False) -> tuple[tuple[str, int, float], ...]:
    """``(name, signal row, scale)`` of each observation entry, in the table's order.

    The row is the kernel signal's (:data:`~dob_env.sim.layout.SIGNAL_INDEX`) for an entry
    whose ``signal`` is the quantity, ``-1`` for one of :data:`COMPUTED_ENTRIES`.

    Raises
    ------
    KeyError
        For an entry that is neither.
    """
    program = []
    for name in observation_names(privileged):
        e = OBSERVATION_ENTRIES[name]
        if name in COMPUTED_ENTRIES:
            program.append((name, -1, e.scale))
        elif e.signal is not None:
            program.append((name, SIGNAL_INDEX[e.signal], e.scale))
        else:
            raise KeyError(
                f"observation entry {name!r} has no kernel signal and no formula in "
                "dob_env.envs.residual_task.COMPUTED_ENTRIES"
            )
    return tuple(program)


def _where(cond, a, b):
    """``np.where`` for arrays, ``a if cond else b`` for scalars."""
    if isinstance(cond, np.ndarray):
        return np.where(cond, a, b)
    return a if cond else b


def _clip(x, lo: float, hi: float):
    """``np.clip`` for arrays, ``min(max(x, lo), hi)`` for scalars."""
    if isinstance(x, np.ndarray):
        return np.clip(x, lo, hi)
    return min(max(x, lo), hi)


class StepTerms:
    """The reward terms and flags of one step (floats, or arrays of shape ``(N,)``)."""

    __slots__ = ("at_bound", "clipped", "diverged", "r_act", "r_div", "r_rate", "r_track")

    def __init__(self, r_track, r_act, r_rate, r_div, diverged, clipped, at_bound) -> None:
        self.r_track, self.r_act, self.r_rate, self.r_div = r_track, r_act, r_rate, r_div
        self.diverged, self.clipped, self.at_bound = diverged, clipped, at_bound

    @property
    def reward(self):
        """:math:`R` = tracking + action + action-rate + divergence terms."""
        return self.r_track + self.r_act + self.r_rate + self.r_div

    @classmethod
    def zeros(cls, n: int | None) -> StepTerms:
        """All-zero terms (the reset info)."""
        if n is None:
            return cls(0.0, 0.0, 0.0, 0.0, False, False, 0.0)
        z = np.zeros(n)
        f = np.zeros(n, bool)
        return cls(z, z, z, z, f, f, z)


class ResidualTask:
    """Action map, reward, observation and info of one (``n_envs=None``) or ``N`` residual envs.

    Parameters
    ----------
    settings : ResidualSettings
        The validated env arguments (:class:`ResidualSettings`).
    n_envs : int or None
        ``None``: the single env (Python floats); ``N``: a vector env (arrays).

    Notes
    -----
    Per step: :meth:`correction` maps the actions to torques, the env runs the loop,
    :meth:`account` computes the reward terms from the loop's accumulators and advances
    the rate filter, :meth:`observe` builds the observations. :meth:`start` begins the
    episodes of some envs after their loop reset.
    """

    def __init__(self, settings, n_envs: int | None) -> None:
        st = settings
        self.n_envs = n_envs
        self.names = observation_names(st.privileged)
        self.dim = len(self.names)
        self._program = observation_program(st.privileged)
        self._scale = st.action_scale
        self._e2 = st.e_scale * st.e_scale
        self._log_track = st.tracking_reward == "log"
        self._f2 = st.e_floor * st.e_floor
        self._log1p = math.log1p if n_envs is None else np.log1p
        self._c = st.action_cost
        self._cd = st.action_rate_cost
        self._pen = st.divergence_penalty
        self._alpha = st.rate_filter_alpha
        self._beta = 1.0 - self._alpha
        self._cdt = st.control_dt
        self._rate_mode = st.rate_estimate
        self._cos = math.cos if n_envs is None else np.cos
        self._cache: tuple[list, list] | None = None
        #: The correction filter (``correction_shaping``), ``None`` without one.
        self.shaper = (
            None
            if st.correction_shaping == "none"
            else CorrectionShaper(st.correction_shaping, st.control_dt, st.notch_width_hz, n_envs)
        )
        if n_envs is None:
            self.a_prev = 0.0
            self.clipped_total = 0
            self.at_bound_total = 0
            self._n_acc = self._se2_acc = self._y_prev = self._rate_f = 0.0
            self._observer_rate = True
            self._has_dob = True
            self._table = False
            self._consts: list | np.ndarray = [0.0] * 6
        else:
            N = int(n_envs)
            self.a_prev = np.zeros(N)
            self.clipped_total = np.zeros(N, np.int64)
            self.at_bound_total = np.zeros(N, np.int64)
            self._n_acc = np.zeros(N)
            self._se2_acc = np.zeros(N)
            self._y_prev = np.zeros(N)
            self._rate_f = np.zeros(N)
            self._observer_rate = np.zeros(N, bool)
            self._has_dob = np.zeros(N, bool)
            self._table = np.zeros(N, bool)
            self._consts = np.zeros((6, N))

    def _columns(self, state):
        """``(x, sig)`` indexable by column: lists of floats (single) or ``(rows, N)`` views.

        The single env's lists are read once per step (:meth:`account` or :meth:`start`
        refresh them; :meth:`observe` and :meth:`info` reuse them).
        """
        if self.n_envs is None:
            if self._cache is None:
                self._cache = (state.xs[:, 0].tolist(), state.sgs[:, 0].tolist())
            return self._cache
        N = self.n_envs
        return state.xs[:, :N], state.sgs[:, :N]

    # ---- episodes
    def start(self, idx, scenarios: Sequence[Scenario], gains: Sequence, state) -> None:
        """Begin the episodes of the envs ``idx`` (ignored by the single env) after a reset."""
        observer = [
            g is not None if self._rate_mode == "auto" else self._rate_mode == "observer"
            for g in gains
        ]
        rate0 = [s.initial_state()[1] for s in scenarios]  # the filter starts at the initial rate
        self._cache = None
        if self.shaper is not None:
            self.shaper.start(idx, scenarios, gains)
        if self.n_envs is None:
            self._consts = list(_episode_values(scenarios[0]))
            self._observer_rate = observer[0]
            self._has_dob = gains[0] is not None
            self._table = not scenarios[0].is_sine
            self.a_prev = 0.0
            self.clipped_total = self.at_bound_total = 0
            self._n_acc = self._se2_acc = 0.0
            self._y_prev = float(state.sgs[SIG.y_meas, 0])
            self._rate_f = float(rate0[0])
            return
        idx = np.asarray(idx, dtype=np.int64)
        self._consts[:, idx] = np.array([_episode_values(s) for s in scenarios]).T
        self._observer_rate[idx] = observer
        self._has_dob[idx] = [g is not None for g in gains]
        self._table[idx] = [not s.is_sine for s in scenarios]
        self.a_prev[idx] = 0.0
        self.clipped_total[idx] = 0
        self.at_bound_total[idx] = 0
        self._n_acc[idx] = 0.0
        self._se2_acc[idx] = 0.0
        self._y_prev[idx] = state.sgs[SIG.y_meas, idx]
        self._rate_f[idx] = rate0

    # ---- step
    def correction(self, a):
        """``(a_clipped, torque, clipped)``: actions clipped to [-1, 1], scaled [N m], shaped.

        The torque is the correction that reaches the loop: with ``correction_shaping`` the
        scaled action through the episode's filter (:mod:`dob_env.envs.correction_shaping`;
        the filter advances one sample). The reward's action terms stay on the action.
        """
        clipped = (a > 1.0) | (a < -1.0)
        a = _clip(a, -1.0, 1.0)
        torque = a * self._scale
        if self.shaper is not None:
            torque = self.shaper.step1(torque) if self.n_envs is None else self.shaper.step(torque)
        return a, torque, clipped

    def account(self, state, a, clipped, active=None) -> StepTerms:
        """Reward terms of the step just run, from the loop's accumulators; advance filters.

        ``active`` (vector env only: bool, shape ``(N,)``) marks the envs whose step counts
        (the others are about to be autoreset); default all.
        """
        self._cache = None
        x, sig = self._columns(state)
        n1 = x[ST.n_samples] + 0.0  # a copy for arrays
        se1 = x[ST.sum_e2] + 0.0
        nb1 = x[ST.n_at_bound] + 0.0
        samples = n1 - self._n_acc
        denom = _where(samples > 1.0, samples, 1.0)
        mse = (se1 - self._se2_acc) / denom
        at_bound = (nb1 - self.at_bound_total) / denom
        self._n_acc, self._se2_acc = n1, se1
        if self.n_envs is None:
            self.at_bound_total = int(nb1)
            self.clipped_total += int(clipped)
        else:
            self.at_bound_total = nb1.astype(np.int64)
            self.clipped_total += clipped if active is None else clipped & active
        diverged = x[ST.diverged] != 0.0
        if self._log_track:  # every doubling of the error costs about the same
            r_track = -self._log1p(mse / self._f2)
        else:
            r_track = -(mse / self._e2)
        torque = a * self._scale
        r_act = -(self._c * (torque * torque))
        d = torque - self.a_prev * self._scale
        r_rate = -(self._cd * (d * d))
        r_div = _where(diverged, -self._pen, 0.0)
        self.a_prev = a
        if self.n_envs is None:
            diff = not self._observer_rate
            any_diff = diff
        else:
            diff = ~self._observer_rate
            any_diff = bool(diff.any())
        if any_diff:
            y = sig[SIG.y_meas]
            f = self._alpha * self._rate_f + self._beta * ((y - self._y_prev) / self._cdt)
            self._rate_f = _where(diff, f, self._rate_f)
            self._y_prev = _where(diff, y + 0.0, self._y_prev)
        return StepTerms(r_track, r_act, r_rate, r_div, diverged, clipped, at_bound)

    def step(self, state, a, clipped, active=None):
        """``(obs, reward, diverged, info)``: :meth:`account`, :meth:`observe`, :meth:`info`."""
        terms = self.account(state, a, clipped, active)
        return self.observe(state), terms.reward, terms.diverged, self.info(state, terms)

    # ---- observation and info
    def observe(self, state) -> np.ndarray:
        """float32 observation: shape ``(dim,)`` (single) or ``(N, dim)`` (layout: the env docstring)."""
        _, sig = self._columns(state)
        c = self._consts
        rate = _where(self._observer_rate, sig[SIG.ydot_hat], self._rate_f)
        w = c[1]
        if self.n_envs is None:
            tab = self._table
            any_tab = tab
        else:
            tab = self._table
            any_tab = bool(tab.any())
        ref_rate = c[0] * self._cos(w * sig[SIG.t] + c[2])
        ref_acc = -(w * w) * sig[SIG.y_ref]
        if any_tab:  # a general reference: its exact rate and acceleration, from the kernel
            ref_rate = _where(tab, sig[SIG.ydot_ref], ref_rate)
            ref_acc = _where(tab, sig[SIG.yddot_ref], ref_acc)
        computed = {  # the entries of COMPUTED_ENTRIES, in their physical units
            "reference_rate": ref_rate,
            "reference_accel": ref_acc,
            "angle_rate_estimate": rate,
            "innovation": _where(self._has_dob, sig[SIG.y_meas] - sig[SIG.y_hat], 0.0),
            "last_action": self.a_prev,
            "delta_K": c[3],
            "backlash_width": c[4],
            "disturbance_freq": c[5],
        }
        vals = [
            (computed[name] if row < 0 else sig[row]) / scale for name, row, scale in self._program
        ]
        if self.n_envs is None:
            if min(vals) < -OBS_BOUND or max(vals) > OBS_BOUND:
                vals = [_clip(v, -OBS_BOUND, OBS_BOUND) for v in vals]
            return np.array(vals, dtype=np.float32)
        o = np.stack(vals, axis=1)
        np.clip(o, -OBS_BOUND, OBS_BOUND, out=o)
        return o.astype(np.float32)

    def info(self, state, terms: StepTerms) -> dict:
        """Every :data:`INFO_KEYS` entry: Python scalars (single) or arrays of the vector dtypes."""
        _, sig = self._columns(state)
        info = {key: sig[col] for key, col in SIGNAL_INFO}
        info["correction"] = self.a_prev * self._scale
        info["reward_tracking"] = terms.r_track
        info["reward_action"] = terms.r_act
        info["reward_action_rate"] = terms.r_rate
        info["reward_divergence"] = terms.r_div
        info["diverged"] = terms.diverged
        info["clipped"] = terms.clipped
        info["clipped_total"] = self.clipped_total
        info["at_bound"] = terms.at_bound
        info["at_bound_total"] = self.at_bound_total
        if self.n_envs is None:
            return {key: _PY_TYPES[key](info[key]) for key in INFO_KEYS}
        return {key: np.array(info[key], dtype=INFO_DTYPES[key]) for key in INFO_KEYS}


#: Python type of each info value in the single env.
_PY_TYPES = {
    key: {np.bool_: bool, np.int64: int}.get(dtype, float) for key, dtype in INFO_DTYPES.items()
}
