"""``dob_env/ObserverGainTuning-v0``: choose the DOB observer gain L, one decision per episode.

:class:`GainTask` holds everything the single env (:class:`ObserverGainTuningEnv`) and the
batched one (:class:`dob_env.envs.gain_vector.ObserverGainTuningVectorEnv`) share: the
scenario source, the observation, the action → L map (:mod:`dob_env.envs.gain_param`), the
batched evaluation on :class:`dob_env.sim.simulation.ClosedLoop` and the reward. Both envs run
their episodes through :meth:`GainTask.evaluate`, so a vector env equals N single envs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight
from dob_env.analysis.sampled import SampledLoop
from dob_env.config import parse_override
from dob_env.envs.gain_param import ObserverGainMap, PoleMap
from dob_env.envs.gain_rendering import GainRenderer, episode_title
from dob_env.errors import ConfigError, DobEnvError, NonFiniteError, check_positive
from dob_env.model.controller import OuterController
from dob_env.model.disturbance import ExoSystem
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.sim.layout import SIG
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from dob_env.sim.scenarios import Scenario
from dob_env.sim.simulation import ClosedLoop
from dob_env.synthesis.problem import SynthesisProblem, load_problem
from dob_env.units import TWO_PI

__all__ = [
    "DESIGNER_FEATURES",
    "INTERNAL_MODELS",
    "PRIVILEGED_FEATURES",
    "Episode",
    "GainTask",
    "ObserverGainTuningEnv",
]


#: Observation entries every designer knows: (name, scenario key, unit, low, high). The
#: bounds are finite (Gymnasium's checker asks for it) and generous; a scenario outside them
#: is rejected at ``reset`` naming its key.
DESIGNER_FEATURES: tuple[tuple[str, str, str, float, float], ...] = (
    ("m", "plant.m", "kg", 0.0, 100.0),
    ("l", "plant.l", "m", 0.0, 100.0),
    ("b", "plant.b", "N m s", 0.0, 100.0),
    ("k", "plant.k", "N m", 0.0, 1000.0),
    ("K_N_nominal", "plant.K_N_nominal", "-", 0.0, 100.0),
    ("r_K", "plant.r_K", "-", 0.0, 100.0),
    ("internal_model_hz", "exo.modes[0].omega", "Hz", 0.0, 500.0),
    ("ref_amplitude", "reference.amplitude", "rad", -2.0 * math.pi, 2.0 * math.pi),
    ("ref_freq_hz", "reference.freq_hz", "Hz", 0.0, 500.0),
    ("noise_std", "sensor.noise_std", "rad", 0.0, 1.0),
    ("quantization", "sensor.quantization", "rad", 0.0, 1.0),
    ("delay", "sensor.delay_steps", "s", 0.0, 10.0),
)
#: Opt-in entries (``privileged=True``) a designer does not know, appended after the above.
PRIVILEGED_FEATURES: tuple[tuple[str, str, str, float, float], ...] = (
    ("K_N", "plant.K_N", "-", 0.0, 100.0),
    ("backlash", "backlash.enabled", "0/1", 0.0, 1.0),
    ("delta1", "backlash.delta1", "-", -100.0, 100.0),
    ("delta2", "backlash.delta2", "-", -100.0, 100.0),
    ("dist_amplitude", "disturbance.amplitude", "N m", -1000.0, 1000.0),
    ("dist_freq_hz", "disturbance.freq_hz", "Hz", 0.0, 500.0),
    ("dist_damping", "disturbance.damping", "1/s", 0.0, 1000.0),
)
#: Choices of the ``internal_model`` argument.
INTERNAL_MODELS = ("scenario", "tuned")
#: Keys of ``reset(options=...)``.
RESET_OPTIONS = ("scenario", "set")
#: Constraint violations are capped here so that a penalized reward stays finite.
MAX_VIOLATION = 1e3
#: The Table 1 keys of ``info`` when ``metrics=True`` (the continuous-time design model's;
#: the sampled-loop fields of :class:`DesignMetrics` are computed by the evaluator).
METRIC_KEYS = tuple(
    f.name
    for f in dataclasses.fields(DesignMetrics)
    if f.name not in ("wu_t_sampled", "rho_sampled", "wu_t_sampled_as_run")
)


# --------------------------------------------------------------------------- sources
def _apply_set(scenario: Scenario, changes) -> Scenario:
    """``scenario`` with dotted-key changes (a mapping, or ``"a.b=v"`` strings), validated.

    The keys are set by :meth:`Scenario.with_overrides` (:func:`dob_env.config.set_dotted`);
    every error names its key under ``set.``.
    """
    if isinstance(changes, Mapping):
        overrides = {str(k): v for k, v in changes.items()}
    elif isinstance(changes, Sequence) and not isinstance(changes, str):
        overrides = {}
        for text in changes:
            parts, value = parse_override(text)
            overrides[".".join(parts)] = value
    else:
        raise ConfigError(
            "set", f"expected a mapping of dotted keys or 'key=value' strings, got {changes!r}"
        )
    try:
        return scenario.with_overrides(overrides)
    except DobEnvError as exc:
        field = "" if exc.field == "options" else f".{exc.field}"
        raise type(exc)(f"set{field}", exc.message) from exc


# --------------------------------------------------------------------------- design context
@lru_cache(maxsize=256)
def _design_context(
    nominal: PendulumParams,
    exo: ExoSystem,
    controller: OuterController,
    weight: PerformanceWeight,
    pole_map: PoleMap,
) -> tuple[ObserverGainMap, LoopModel]:
    """Gain map and nominal loop of one design context (cached: they depend on few keys)."""
    aug = AugmentedSystem(nominal, exo)
    return ObserverGainMap(aug, pole_map), LoopModel(aug, controller, weight)


def _memoized(loop: LoopModel, key: tuple, compute: Callable[[], Any]) -> Any:
    """``compute()``, memoized on the (cached, immutable) loop under ``key`` (1024 at most).

    A fixed-gain search (``dob tune-gain --constrained``) scores one gain on hundreds of
    draws that share one design context; its exact norms are the same for each.
    """
    memo = loop.__dict__.setdefault("_gain_env_memo", {})
    value = memo.get(key)
    if value is None:
        if len(memo) >= 1024:
            memo.clear()
        value = memo[key] = compute()
    return value


def _loop_metrics(loop: LoopModel, L: np.ndarray, pr) -> Any:
    """``loop.metrics`` of ``L`` (memoized)."""
    key = ("metrics", L.tobytes(), tuple(pr.band_hz), pr.gamma, pr.sigma_s)
    return _memoized(
        loop, key, lambda: loop.metrics(L, pr.band_hz, gamma=pr.gamma, sigma_s=pr.sigma_s)
    )


def _sampled_wu_t(loop: LoopModel, L: np.ndarray, s: Scenario, dm) -> float:
    """(24b) of ``L`` on the design model sampled at the scenario's ``dt`` (memoized).

    The loop the simulator runs: the paper's ZOH observer, the design model's slope
    uncertainty (:func:`dob_env.synthesis.problem.sampled_loop`); inf for an unstable L.
    """

    def compute() -> float:
        if not dm.stable:
            return math.inf
        sampled = SampledLoop(loop.aug.plant, loop.controller, loop.aug, L, s.dt, gravity=False)
        return float(sampled.wu_t().value)

    return _memoized(loop, ("sampled_wu_t", L.tobytes(), float(s.dt)), compute)


@dataclasses.dataclass(frozen=True)
class Episode:
    """One drawn episode: the scenario as simulated and the observation a designer gets.

    Attributes
    ----------
    scenario : Scenario
        The scenario, with the env's duration and the designer's internal model
        (``scenario.exo``) installed.
    obs : ndarray of float32
        The observation (see :data:`DESIGNER_FEATURES`, :data:`PRIVILEGED_FEATURES`).
    """

    scenario: Scenario
    obs: np.ndarray


class GainTask:
    """Configuration and per-episode logic of the gain-tuning env (shared by single and vector).

    The parameters are those of :class:`ObserverGainTuningEnv` (without ``render_mode``).
    """

    def __init__(
        self,
        scenario="train",
        *,
        problem="paper_implementable",
        sigma: float | None = None,
        radius: float | None = None,
        duration: float | None = 4.0,
        internal_model: str = "scenario",
        freq_error: float = 0.0,
        privileged: bool = False,
        metrics: bool = True,
        penalty_wu_t: float = 0.0,
        penalty_wp_s: float = 0.0,
        penalty_decay: float = 0.0,
        divergence_penalty: float = 10.0,
        penalty_wu_t_sampled: float = 0.0,
    ) -> None:
        self.source = load_scenario_or_distribution(scenario)
        if isinstance(problem, SynthesisProblem):
            self.problem = problem
        elif isinstance(problem, str | Path):
            self.problem = load_problem(problem)
        else:
            raise ConfigError(
                "problem", f"expected a SynthesisProblem, a name or a path, got {problem!r}"
            )
        sigma = self.problem.sigma_s if sigma is None else check_positive("sigma", sigma)
        if radius is None:
            radius = self.problem.max_pole_magnitude
            if radius is None:
                raise ConfigError(
                    "radius",
                    "the problem sets no max_pole_magnitude; pass radius= (rad/s) to bound the poles",
                )
        radius = check_positive("radius", radius)
        self.duration = None if duration is None else check_positive("duration", duration)
        if internal_model not in INTERNAL_MODELS:
            raise ConfigError(
                "internal_model", f"expected one of {list(INTERNAL_MODELS)}, got {internal_model!r}"
            )
        self.internal_model = internal_model
        self.freq_error = check_positive("freq_error", freq_error, allow_zero=True)
        for name, flag in (("privileged", privileged), ("metrics", metrics)):
            if not isinstance(flag, bool | np.bool_):
                raise ConfigError(name, f"expected True or False, got {flag!r}")
        self.privileged = bool(privileged)
        self.metrics = bool(metrics)
        self.penalty_wu_t = check_positive("penalty_wu_t", penalty_wu_t, allow_zero=True)
        self.penalty_wp_s = check_positive("penalty_wp_s", penalty_wp_s, allow_zero=True)
        self.penalty_decay = check_positive("penalty_decay", penalty_decay, allow_zero=True)
        self.penalty_wu_t_sampled = check_positive(
            "penalty_wu_t_sampled", penalty_wu_t_sampled, allow_zero=True
        )
        self.divergence_penalty = check_positive(
            "divergence_penalty", divergence_penalty, allow_zero=True
        )
        if not self.metrics and (
            self.penalty_wu_t > 0 or self.penalty_wp_s > 0 or self.penalty_wu_t_sampled > 0
        ):
            raise ConfigError(
                "metrics", "penalties on (24b)/(24c) need the exact norms: pass metrics=True"
            )
        base = self.source.base if isinstance(self.source, ScenarioDistribution) else self.source
        if self.duration is not None and self.duration != base.duration:
            # the episode length, checked now (size limit, whole multiple of dt), not at reset
            dataclasses.replace(base, duration=self.duration)
        self.n = 2 + base.exo.n
        self.pole_map = PoleMap(self.n, sigma, radius)
        feats = DESIGNER_FEATURES + (PRIVILEGED_FEATURES if self.privileged else ())
        self.feature_names = tuple(f[0] for f in feats)
        self._feature_keys = tuple(f[1] for f in feats)
        self.observation_space = spaces.Box(
            low=np.array([f[3] for f in feats], dtype=np.float32),
            high=np.array([f[4] for f in feats], dtype=np.float32),
            dtype=np.float32,
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n,), dtype=np.float32)

    # ---- episodes
    def draw(self, rng: np.random.Generator, options: Mapping | None = None) -> Episode:
        """Draw the next episode's scenario from ``rng`` and build its observation.

        Parameters
        ----------
        rng : numpy.random.Generator
            The only source of randomness (the env's ``np_random``).
        options : mapping, optional
            ``{"scenario": source, "set": {dotted key: value}}``: this episode's source (see
            :func:`dob_env.sim.randomization.load_scenario_or_distribution`) and changes to the drawn scenario. Other keys are rejected.
        """
        options = {} if options is None else options
        if not isinstance(options, Mapping):
            raise ConfigError("options", f"expected a mapping, got {options!r}")
        for key in options:
            if key not in RESET_OPTIONS:
                raise ConfigError(
                    f"options.{key}", f"unknown key; allowed keys are {list(RESET_OPTIONS)}"
                )
        source = self.source
        if options.get("scenario") is not None:
            try:
                source = load_scenario_or_distribution(options["scenario"])
            except DobEnvError as exc:
                raise type(exc)(f"options.{exc.field}", exc.message) from exc
        s = source.sample(rng) if isinstance(source, ScenarioDistribution) else source
        if options.get("set") is not None:
            try:
                s = _apply_set(s, options["set"])
            except DobEnvError as exc:
                raise type(exc)(f"options.{exc.field}", exc.message) from exc
        if self.duration is not None and s.duration != self.duration:
            s = dataclasses.replace(s, duration=self.duration)
        if self.internal_model == "tuned":
            z = float(rng.standard_normal())
            s = self._tuned(s, z)
        if 2 + s.exo.n != self.n:
            raise ConfigError(
                "scenario.exo",
                f"observer order {2 + s.exo.n} differs from the action size {self.n} of this env",
            )
        return Episode(scenario=s, obs=self._observation(s))

    def _tuned(self, s: Scenario, z: float) -> Scenario:
        """The designer's internal model: first resonant mode at the estimated vibration frequency."""
        if not s.exo.modes or s.disturbance.freq_hz <= 0.0:
            return s
        omega = s.disturbance.omega * math.exp(self.freq_error * z)
        modes = (dataclasses.replace(s.exo.modes[0], omega=omega), *s.exo.modes[1:])
        return dataclasses.replace(s, exo=dataclasses.replace(s.exo, modes=modes))

    def observe(self, s: Scenario) -> np.ndarray:
        """The designer's observation of scenario ``s`` (what ``reset`` returns for it)."""
        return self._observation(s)

    def _observation(self, s: Scenario) -> np.ndarray:
        p = s.plant
        f_w = s.exo.modes[0].omega / TWO_PI if s.exo.modes else 0.0
        values = [
            p.m, p.l, p.b, p.k, p.K_N_nominal, p.r_K, f_w,
            s.reference.amplitude, s.reference.freq_hz,
            s.sensor.noise_std, s.sensor.quantization, s.sensor.delay_steps * s.dt,
        ]  # fmt: skip
        if self.privileged:
            values += [
                p.K_N, float(s.backlash.enabled), s.backlash.delta1, s.backlash.delta2,
                s.disturbance.amplitude, s.disturbance.freq_hz, s.disturbance.damping,
            ]  # fmt: skip
        obs = np.array(values, dtype=np.float32)
        space = self.observation_space
        bad = ~(np.isfinite(obs) & (obs >= space.low) & (obs <= space.high))
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(
                f"scenario.{self._feature_keys[i]}",
                f"{values[i]!r} is outside the observation bound [{space.low[i]:g}, "
                f"{space.high[i]:g}] of {self.feature_names[i]!r}",
            )
        return obs

    def context(self, s: Scenario) -> tuple[ObserverGainMap, LoopModel]:
        """Gain map and nominal loop model of the designer's view of ``s`` (cached)."""
        p = s.plant
        nominal = PendulumParams(
            m=p.m, l=p.l, b=p.b, k=p.k, g=p.g, K_N=p.K_N_nominal,
            K_N_nominal=p.K_N_nominal, r_K=p.r_K,
        )  # fmt: skip
        weight = self.problem.weight
        if s.exo.modes and weight.omega > 0.0 and weight.omega != s.exo.modes[0].omega:
            weight = dataclasses.replace(weight, omega=s.exo.modes[0].omega)
        return _design_context(nominal, s.exo, s.controller, weight, self.pole_map)

    # ---- actions
    def check_actions(self, actions, n_envs: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Validate and clip actions.

        Parameters
        ----------
        actions : array_like
            Shape ``(n,)`` (``n_envs`` None) or ``(n_envs, n)``, real numbers.
        n_envs : int, optional
            Batch size of a vector env.

        Returns
        -------
        (ndarray, ndarray)
            Clipped float64 actions of shape ``(N, n)`` and the number of clipped entries per
            row.

        Raises
        ------
        ConfigError
            On a wrong shape or a non-real dtype (bool, complex, object, str).
        NonFiniteError
            On NaN or inf.
        """
        shape = (self.n,) if n_envs is None else (n_envs, self.n)
        try:
            arr = np.asarray(actions)
        except (TypeError, ValueError) as exc:
            raise ConfigError("action", f"expected a real array of shape {shape}") from exc
        if arr.dtype.kind not in "fiu":
            raise ConfigError("action", f"expected real numbers, got dtype {arr.dtype}")
        if arr.shape != shape:
            raise ConfigError("action", f"expected shape {shape}, got {arr.shape}")
        a = arr.astype(np.float64).reshape(-1, self.n)
        if not np.all(np.isfinite(a)):
            raise NonFiniteError("action", f"must be finite, got {arr.tolist()}")
        clipped = np.clip(a, -1.0, 1.0)
        return clipped, np.count_nonzero(clipped != a, axis=1)

    # ---- evaluation
    def evaluate(
        self,
        episodes: Sequence[Episode],
        actions: np.ndarray,
        rngs: Sequence[np.random.Generator],
        *,
        n_clipped: np.ndarray | None = None,
        record: bool = False,
    ) -> tuple[np.ndarray, list[dict], list[np.ndarray | None]]:
        """Simulate the episodes with the gains of ``actions``, all in one batched run.

        Parameters
        ----------
        episodes : sequence of Episode
        actions : ndarray, shape (N, n)
            Checked and clipped (:meth:`check_actions`).
        rngs : sequence of Generator
            One per episode: the sensor noise of episode i is
            ``rngs[i].standard_normal(T)`` when its sensor is noisy (nothing is drawn
            otherwise).
        n_clipped : ndarray of int, optional
            Clipped entries per action (reported in ``info``).
        record : bool
            Also return ``(t, y_ref, e)`` arrays per episode (for rendering).

        Returns
        -------
        rewards : ndarray, shape (N,)
        infos : list of dict
        records : list of (ndarray, shape (3, T)) or None
        """
        N = len(episodes)
        n_clipped = np.zeros(N, dtype=np.int64) if n_clipped is None else n_clipped
        gains, poles, loops = [], [], []
        for ep, a in zip(episodes, actions, strict=True):
            gmap, loop_model = self.context(ep.scenario)
            gains.append(gmap.gain(a))
            poles.append(self.pole_map.poles(a))
            loops.append(loop_model)
        # One ClosedLoop per (dt, length) group; every loop of a group runs in one kernel call.
        groups: dict[tuple, list[int]] = {}
        for i, ep in enumerate(episodes):
            groups.setdefault((ep.scenario.dt, ep.scenario.n_steps), []).append(i)
        sim: list[Any] = [None] * N
        records: list[np.ndarray | None] = [None] * N
        noisy = [ep.scenario.sensor.noise_std > 0.0 for ep in episodes]
        for (dt, T), idx in groups.items():
            loop = ClosedLoop.from_scenarios([episodes[i].scenario for i in idx])
            loop.set_gains(range(len(idx)), np.stack([gains[i] for i in idx]))
            noise = None
            if any(noisy[i] for i in idx):
                noise = np.zeros((len(idx), T))
                for j, i in enumerate(idx):
                    if noisy[i]:
                        noise[j] = rngs[i].standard_normal(T)
            state = loop.reset()
            traj = loop.step(state, T, noise=noise, record=record, validate=False)
            m = loop.metrics(state)
            for j, i in enumerate(idx):
                sim[i] = m[j]
                if record:
                    t = np.arange(T) * dt
                    records[i] = np.stack([t, traj[j, :, SIG.y_ref], traj[j, :, SIG.e_true]])
        rewards = np.empty(N)
        infos = []
        for i in range(N):
            r, info = self._score(episodes[i].scenario, gains[i], poles[i], loops[i], sim[i])
            info["action_clipped"] = int(n_clipped[i])
            rewards[i] = r
            infos.append(info)
        return rewards, infos, records

    def _score(self, s: Scenario, L, poles, loop: LoopModel, m) -> tuple[float, dict]:
        diverged = bool(m.diverged[0])
        rms_e = math.inf if diverged else float(m.rms_e[0])
        info: dict[str, Any] = {
            "rms_e": rms_e,
            "max_abs_e": math.inf if diverged else float(m.max_abs_e[0]),
            "rms_u": math.inf if diverged else float(m.rms_u[0]),
            "diverged": diverged,
            "diverged_at": float(m.diverged_at[0]),
            "L": np.asarray(L, dtype=float),
            "poles": np.asarray(poles, dtype=complex),
        }
        pr = self.problem
        if self.metrics:
            dm = _loop_metrics(loop, np.asarray(L, dtype=float), pr)
            info.update({k: v for k, v in dm.as_dict().items() if k in METRIC_KEYS})
            if self.penalty_wu_t_sampled > 0:
                info["wu_t_sampled"] = _sampled_wu_t(loop, np.asarray(L, dtype=float), s, dm)
        else:
            info["max_re_eig"] = float(np.max(poles.real))
            info["max_abs_eig"] = float(np.max(np.abs(poles)))
            info["stable"] = bool(info["max_re_eig"] < 0.0)
        tracking = -self.divergence_penalty if diverged else -rms_e
        penalty = self.penalty_decay * _violation(info["max_re_eig"] + pr.sigma_s)
        if self.metrics:
            penalty += self.penalty_wu_t * _violation(info["wu_t"] - 1.0)
            penalty += self.penalty_wp_s * _violation(info["wp_s"] - pr.gamma)
            if self.penalty_wu_t_sampled > 0:
                penalty += self.penalty_wu_t_sampled * _violation(info["wu_t_sampled"] - 1.0)
        info["reward_tracking"] = float(tracking)
        info["penalty"] = float(penalty)
        info["K_N"] = float(s.plant.K_N)
        info["dist_freq_hz"] = float(s.disturbance.freq_hz)
        return float(tracking - penalty), info


def _violation(excess: float) -> float:
    """``max(0, excess)``, capped at :data:`MAX_VIOLATION` (also for ``inf``)."""
    if math.isnan(excess):
        return MAX_VIOLATION
    return min(max(excess, 0.0), MAX_VIOLATION)


# --------------------------------------------------------------------------- the env
class ObserverGainTuningEnv(gym.Env):
    """Choose the observer gain L of the DOB for a drawn scenario: a contextual bandit.

    **Description**

    The closed loop of El-Shaer & Bajodah §5 — inverted pendulum (25), feedback
    linearization (32), lead compensator (33) and the disturbance observer (16)-(20) —
    runs one whole episode (default 4 s at 1 kHz, backlash, disturbance torque and sensor
    as the scenario says) with the observer gain L the agent chooses. One decision per
    episode: ``reset`` draws a scenario and shows what a *designer* knows of it, ``step``
    takes the design, simulates it with :mod:`dob_env.sim.simulation` and returns
    :math:`-\\mathrm{RMS}(e)` of the true tracking error :math:`e = y_{ref} - \\theta`.

    **Action Space**

    ``Box(-1, 1, (5,), float32)``: observer **pole locations**
    (:class:`dob_env.envs.gain_param.PoleMap`), mapped to L exactly through the observer
    polynomial (:class:`dob_env.analysis.freqresp.ObserverPolynomialMap`). With
    :math:`t = (a + 1)/2` and :math:`X = \\ln(R/\\sigma)`:

    ===  ================  ========================================
    Num  Action            Meaning
    ===  ================  ========================================
    0    real pole         :math:`\\lambda = -\\sigma e^{X t_0}`
    1    pair 1 magnitude  :math:`\\omega_1 = \\sigma e^{X t_1}`
    2    pair 1 spread     :math:`\\psi_1` from complex (:math:`-\\omega e^{\\pm j\\psi}`, max angle :math:`\\arccos(\\sigma/\\omega)`) through a double pole to real (:math:`-\\omega e^{\\pm\\psi}`)
    3    pair 2 magnitude  :math:`\\omega_2`, as 1
    4    pair 2 spread     :math:`\\psi_2`, as 2
    ===  ================  ========================================

    Every action gives a stable observer with :math:`\\max \\mathrm{Re}\\,\\lambda \\le -\\sigma`
    (default :math:`\\sigma = \\sigma_S = 8`, so (24d) holds by construction) and
    :math:`\\max|\\lambda| \\le R` (default :math:`R = 2\\pi\\cdot 40` rad/s, the bound at which
    a 1 kHz implementation stays stable, ``configs/synthesis/paper_implementable.yaml``), and
    every pole set in that region is reached: our bounded NLP design
    (``configs/designs/nlp_implementable.yaml``) and the paper's all-real :math:`L_0` among
    them. Why poles rather than L: L spans five orders of magnitude and is mostly unstable
    in a box, and the same L is a different observer for another nominal model or internal
    model, while a pole set means the same for every context. Out-of-range entries are
    clipped (counted in ``info["action_clipped"]``); NaN/inf, a wrong shape or a non-real
    dtype raise a :class:`~dob_env.errors.DobEnvError` (a ``ValueError``).

    **Observation Space**

    ``Box(float32)`` of 12 entries (19 with ``privileged=True``): the designer's knowledge.

    ===  ==================================================================================  =====  =====  ====
    Num  Observation                                                                         Unit   Min    Max
    ===  ==================================================================================  =====  =====  ====
    0    pendulum mass m                                                                     kg     0      100
    1    pendulum length l                                                                   m      0      100
    2    viscous friction b                                                                  N m s  0      100
    3    torsional stiffness k                                                               N m    0      1000
    4    nominal actuator slope K̄N                                                           -      0      100
    5    slope uncertainty radius r_K                                                        -      0      100
    6    internal-model frequency ω_w/2π (first resonant mode of the exo-system; 0 if none)  Hz     0      500
    7    reference amplitude A                                                               rad    -2π    2π
    8    reference frequency f                                                               Hz     0      500
    9    sensor noise std                                                                    rad    0      1
    10   encoder quantization step                                                           rad    0      1
    11   measurement delay (delay_steps · dt)                                                s      0      10
    12   *privileged*: true slope K_N                                                        -      0      100
    13   *privileged*: backlash on (1) / off (0)                                             -      0      1
    14   *privileged*: backlash edge Δ1                                                      -      -100   100
    15   *privileged*: backlash edge Δ2                                                      -      -100   100
    16   *privileged*: T_dist amplitude                                                      N m    -1000  1000
    17   *privileged*: T_dist frequency                                                      Hz     0      500
    18   *privileged*: T_dist decay rate                                                     1/s    0      1000
    ===  ==================================================================================  =====  =====  ====

    Raw physical values (normalize them, e.g. with SB3's ``VecNormalize``). The bounds are
    finite and generous; a scenario outside them is rejected at ``reset`` with its key
    named. In the default distributions (``configs/scenarios/train.yaml``, ``test.yaml``)
    the reference (7, 8), the noise level (9) and the delay (11) vary; the nominal model
    and the internal model are fixed, and what the designer cannot know (K_N, backlash,
    T_dist) varies behind them.

    The internal model is the designer's: with ``internal_model="scenario"`` (default) it is
    the scenario's ``exo`` section (the paper's 5 Hz model, while the training distribution
    draws T_dist at 3-7 Hz); with ``"tuned"`` its first resonant mode is moved to the
    scenario's vibration frequency times :math:`e^{\\epsilon z}`, :math:`z \\sim N(0, 1)` from
    ``np_random`` and :math:`\\epsilon` = ``freq_error`` (a designer's estimate). The weight
    :math:`W_p` of (37) follows the internal model's frequency.

    **Rewards**

    :math:`r = -\\mathrm{RMS}(e) - c_b [\\|W_uT\\|_\\infty - 1]_+ - c_c [\\|W_p(1-Q)\\|_\\infty -
    \\gamma]_+ - c_d [\\max\\mathrm{Re}\\,\\lambda + \\sigma_S]_+` over the episode, with
    :math:`c_b, c_c, c_d` = ``penalty_wu_t``, ``penalty_wp_s``, ``penalty_decay`` (default 0)
    and :math:`\\gamma, \\sigma_S` from ``problem``; violations are capped at
    :data:`MAX_VIOLATION`. A diverged loop scores :math:`-`\\ ``divergence_penalty``
    (default 10, below any non-diverged :math:`-\\mathrm{RMS}(e)` since
    :math:`|e| \\le \\theta_{limit} + |A|` before divergence) minus the penalties. Range:
    :math:`[-d - 10^3 (c_b + c_c + c_d), 0]` with :math:`d` = ``divergence_penalty``; 0 is
    perfect tracking.

    **Starting State**

    Every episode starts from the zero state of §5.2. ``reset`` draws the scenario from
    ``scenario`` (a distribution is sampled with ``np_random``; a fixed scenario is used as
    is). ``reset(options={"scenario": ..., "set": {"plant.K_N": 1.4}})`` overrides the source
    and keys for that episode (unknown keys raise naming the key).

    **Episode End**

    ``terminated=True`` after the one step. A loop whose :math:`|\\theta|` passes
    ``theta_limit`` or turns non-finite stops there: ``info["diverged"]=True``, a finite
    reward as above, and the (finite) observation of the episode's context. The env sets no
    truncation (a ``TimeLimit`` may). Stepping again without ``reset`` evaluates another
    gain on the same scenario (new sensor-noise draws): handy for black-box tuners, while
    RL code resets after each step.

    **Info**

    ``rms_e``, ``max_abs_e``, ``rms_u`` (inf if diverged), ``diverged``, ``diverged_at`` [s]
    (inf if not), ``L`` (``tf2ss`` realization), ``poles``, ``action_clipped``,
    ``reward_tracking``, ``penalty``, ``K_N`` and ``dist_freq_hz`` (for evaluation by
    context) and, with ``metrics=True`` (default), every Table 1 quantity of L by exact
    norms (:meth:`dob_env.analysis.loop.LoopModel.metrics`): ``wu_t``, ``wp_s``, ``max_re_eig``,
    ``max_abs_eig``, ``band_objective``, ``band_peak_hz``, ``cutoff_hz``, ``q_dc``,
    ``stable``, ``feasible``. Those norms cost several times the simulation itself
    (``benchmarks/bench_env_gain.py`` measures both on your machine);
    ``metrics=False`` keeps only ``max_re_eig``, ``max_abs_eig`` and ``stable`` (from the
    chosen poles, free) and forbids the (24b)/(24c) penalties.

    **Arguments**

    .. code-block:: python

        import gymnasium as gym
        import dob_env
        env = gym.make("dob_env/ObserverGainTuning-v0", scenario="train", metrics=True)

    * ``scenario``: ``"train"`` (default), ``"test"``, ``"case1"``, ``"case2"``, a YAML path,
      a :class:`~dob_env.sim.scenarios.Scenario` or a
      :class:`~dob_env.sim.randomization.ScenarioDistribution`.
    * ``problem``: synthesis config giving :math:`W_p`, the band, :math:`\\gamma`,
      :math:`\\sigma_S` and the pole bound (default ``"paper_implementable"``).
    * ``sigma``, ``radius``: pole region (default :math:`\\sigma_S` and the problem's
      ``max_pole_magnitude``).
    * ``duration``: simulated seconds per episode (default 4; ``None`` keeps the scenario's).
    * ``internal_model`` (``"scenario"`` | ``"tuned"``), ``freq_error`` (default 0).
    * ``privileged``: append the hidden scenario facts to the observation.
    * ``metrics``: compute the Table 1 metrics (default True).
    * ``penalty_wu_t``, ``penalty_wp_s``, ``penalty_decay``, ``divergence_penalty``.
    * ``penalty_wu_t_sampled`` (default 0): cost per unit of (24b) above 1 on the design
      model sampled at the scenario's ``dt`` as the simulator runs it (the sampled (24b) of
      :func:`dob_env.synthesis.problem.evaluate_gain`); its value is ``info["wu_t_sampled"]``.
    * ``render_mode``: ``"rgb_array"`` (e(t) and the pole map, matplotlib Agg) or ``"human"``.

    **Version History**

    * v0: initial version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(self, scenario="train", *, render_mode: str | None = None, **kwargs) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                "render_mode",
                f"expected one of {self.metadata['render_modes']}, got {render_mode!r}",
            )
        self.task = GainTask(scenario, **kwargs)
        self.render_mode = render_mode
        self.observation_space = self.task.observation_space
        self.action_space = self.task.action_space
        self._episode: Episode | None = None
        self._last: tuple[dict, np.ndarray | None] | None = None
        self._renderer: GainRenderer | None = None

    @property
    def episode(self) -> Episode | None:
        """The current episode (scenario as simulated, observation), ``None`` before reset."""
        return self._episode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Draw a scenario; return its observation and ``info`` (empty)."""
        super().reset(seed=seed)
        self._episode = self.task.draw(self.np_random, options)
        self._last = None
        if self.render_mode == "human":
            self.render()
        return self._episode.obs.copy(), {}

    def step(self, action):
        """Simulate the episode with the gain of ``action``; always ``terminated=True``."""
        if self._episode is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a, n_clipped = self.task.check_actions(action)
        rewards, infos, records = self.task.evaluate(
            [self._episode],
            a,
            [self.np_random],
            n_clipped=n_clipped,
            record=self.render_mode is not None,
        )
        self._last = (infos[0], records[0])
        if self.render_mode == "human":
            self.render()
        return self._episode.obs.copy(), float(rewards[0]), True, False, infos[0]

    def render(self):
        """``rgb_array``: an RGB frame of e(t) and the pole map; ``human``: a window."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        if self._renderer is None:
            self._renderer = GainRenderer(self.render_mode, self.metadata["render_fps"])
        info, record = self._last if self._last is not None else (None, None)
        poles = None if info is None else info["poles"]
        return self._renderer.draw(
            record,
            poles,
            self.task.pole_map,
            episode_title(None if self._episode is None else self._episode.scenario, info),
        )

    def close(self) -> None:
        """Close the render window, if any (safe to call twice)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # figures do not pickle; a new one is made on demand
        return state
