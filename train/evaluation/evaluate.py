"""The one evaluator: every agent on the same scenario draws and noise seeds, metrics with CIs.

:func:`run_episodes` runs ``episodes`` episodes of ``dob_env/BacklashPendulumResidual-v1``
in one native vector env: sub-env ``k`` is the single env reset with seed ``seed + k``, so
its scenario draw and its sensor noise depend on the seed only, never on the agent.
:func:`run_seeds` runs the training seeds of a learned agent in one pass: one vector env
holds every seed's episodes (each seed's sub-env ``k`` seeded ``seed + k``), so the seeds
see the same draws and each gives exactly the numbers it gives alone. The
agent's :attr:`~agents.base.Agent.env_kwargs` choose the loop (``base``, ``controller``,
``action_scale``); a gain agent first sees each draw's designer context and its gain is
installed for that episode. Every physics sample is recorded, and the metrics
(:func:`episode_metrics`, :func:`summarize`) are computed from exactly the arrays that
``--trajectories`` writes, so they can be recomputed from the files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.base import Agent
from agents.gain import gain_for
from agents.plugin import PredictError
from dob_env.config import to_dict
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError, check_int, is_integer
from dob_env.files import atomic_path, check_writable
from dob_env.memory import check_allocation
from dob_env.model.plant import PendulumParams
from dob_env.plain import finite_or_none, to_plain
from dob_env.sim.layout import SIG
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution
from dob_env.sim.scenarios import Scenario
from dob_env.synthesis.problem import SampledConstraint, evaluate_gain, load_problem
from train.evaluation import columns
from train.evaluation.formatting import VIOLATION_CONDITIONS
from train.evaluation.workers import check_jobs, worker_agent, worker_pool
from train.io.output_lock import LOCK_NAME, OutputLock

__all__ = [
    "DEFAULT_SETTLE",
    "EpisodeBatch",
    "check_recording",
    "episode_metrics",
    "evaluate",
    "is_deterministic",
    "join_batches",
    "robust_metrics",
    "run_episodes",
    "run_seeds",
    "summarize",
    "trajectory_dirs",
    "write_trajectories",
]

#: Default start [s] of the settled window (see ``dob bench``'s report for the measured
#: transients that justify the per-scenario values of the benchmark).
DEFAULT_SETTLE = 1.0
#: Episodes simulated in one vector env (bounds the memory of the recordings).
BATCH = 64
#: Columns of the recorded samples (``env.last_samples``), by name.


@dataclass
class EpisodeBatch:
    """Recorded episodes of one agent on one scenario source.

    Attributes
    ----------
    agent : str
    scenario : str
        Name of the source.
    seed : int
        Seed of episode 0 (episode ``k`` used ``seed + k``).
    dt : float
        Physics sample time [s].
    t : ndarray, shape (T,)
        Sample times.
    e : ndarray, shape (E, T)
        True tracking error :math:`y_{ref} - \\theta` at every sample; only the first
        ``n_valid`` samples of an episode are its own (after a divergence the slot holds
        the next, autoreset episode, which every metric leaves out).
    action : ndarray, shape (E, T)
        Total residual torque added to the DOB loop at every sample [N m] (the 2-DOF
        feedforward plus the correction for agents on ``two-dof``; zeros for gain agents).
    correction : ndarray, shape (E, T)
        The agent's own correction [N m] (its action times the action scale, through the
        ``correction_shaping`` filter if any, held over
        each control step), before it is added to the base's feedforward and bounded:
        what a learned residual itself adds (zeros for classical agents).
    n_valid : ndarray of int, shape (E,)
        Samples before the end or the divergence of each episode.
    diverged : ndarray of bool, shape (E,)
    residual_limit : float
        The env's bound on the total residual [N m].
    gains : list of (ndarray or None)
        Each episode's observer gain.
    scenarios : list of Scenario
    observations : ndarray, shape (E, T / n_sub, obs_dim), or None
        With ``record_observations``: the observation each control step acted on (step
        ``k`` saw the state after step ``k - 1``; valid for ``k < n_valid / n_sub``).
    n_substeps : int
        Physics samples per control step.
    n_samples : ndarray of int, shape (E,), or None
        Samples of each episode's own duration (its draw's; the families of a mixture may
        differ): ``n_valid <= n_samples <= T``. ``None``: every episode has ``T``.
    """

    agent: str
    scenario: str
    seed: int
    dt: float
    t: np.ndarray
    e: np.ndarray
    action: np.ndarray
    correction: np.ndarray
    n_valid: np.ndarray
    diverged: np.ndarray
    residual_limit: float
    gains: list = field(default_factory=list)
    scenarios: list = field(default_factory=list)
    observations: np.ndarray | None = None
    n_substeps: int = 1
    n_samples: np.ndarray | None = None

    @property
    def episodes(self) -> int:
        """Number of episodes E."""
        return self.e.shape[0]


def _source_name(spec) -> str:
    if isinstance(spec, str | Path):
        return Path(str(spec)).stem
    if isinstance(spec, ScenarioDistribution):
        return spec.name or "distribution"
    return "scenario"


#: Bytes recorded per physics sample of an episode: ``e``, ``action`` and ``correction``
#: (float64), and once more while the batches are joined.
_SAMPLE_BYTES = 3 * 2 * 8


def _base(source) -> Scenario:
    return source if isinstance(source, Scenario) else source.base


def _durations(source) -> tuple[float, float]:
    """``(shortest, longest)`` episode [s] of ``source`` (each draw keeps its own duration)."""
    if isinstance(source, Scenario):
        return source.duration, source.duration
    return source.durations


def is_deterministic(source) -> bool:
    """Whether every episode of ``source`` is the same, whatever its seed.

    True for a fixed :class:`~dob_env.sim.scenarios.Scenario` without sensor noise (the
    paper's case1 and case2): nothing is drawn, so a deterministic agent repeats one
    episode exactly. A distribution, or any sensor noise, makes episodes differ.
    """
    source = load_scenario_or_distribution(source)
    return isinstance(source, Scenario) and source.sensor.noise_std == 0


def check_recording(source, episodes: int, copies: int = 1) -> None:
    """Raise before running if ``copies`` recordings of ``episodes`` episodes do not fit.

    Every physics sample of every episode is recorded (``e`` and ``action``); the
    estimate is compared with the available memory (:func:`dob_env.memory.check_allocation`).

    Raises
    ------
    ConfigError
        Naming ``episodes``.
    """
    source = load_scenario_or_distribution(source)
    base = _base(source)
    seconds = _durations(source)[1]
    n_steps = round(seconds / base.dt)
    nbytes = float(copies) * episodes * n_steps * _SAMPLE_BYTES
    seeds = f" of each of {copies} training seeds" if copies > 1 else ""
    check_allocation(
        "episodes",
        nbytes,
        f"{episodes} episodes{seeds} of up to {seconds:g} s recorded at every physics sample "
        f"({n_steps} samples each)",
    )


def _episode_steps(scenario: Scenario, n_sub: int) -> int:
    """Control steps of an episode of ``scenario``: its own duration."""
    steps = scenario.n_steps / n_sub
    if steps != int(steps):
        raise ConfigError(
            "scenario", f"duration {scenario.duration} s is not a whole number of control steps"
        )
    return int(steps)


def run_episodes(
    agent: Agent,
    scenario,
    episodes: int,
    seed: int = 0,
    *,
    env_overrides: dict | None = None,
    deterministic: bool = True,
    batch: int = BATCH,
    progress: Callable[[float], None] | None = None,
    record_observations: bool = False,
) -> EpisodeBatch:
    """Run ``episodes`` episodes of ``agent`` on ``scenario`` (seeds ``seed + k``).

    Parameters
    ----------
    agent : Agent
    scenario : str, Path, Scenario or ScenarioDistribution
        A name in ``configs/scenarios/``, a path or an object.
    episodes : int
    seed : int
    env_overrides : dict, optional
        Env arguments that override the agent's (the benchmark's shared settings).
    deterministic : bool
        Passed to ``predict``.
    batch : int
        Episodes per vector env.
    progress : callable, optional
        Called after every control step with the episodes it advanced (a fraction).
    record_observations : bool
        Keep every observation the agent acted on (:attr:`EpisodeBatch.observations`).

    Returns
    -------
    EpisodeBatch

    Raises
    ------
    ConfigError
        Naming ``episodes`` or ``seed`` for a bad count, and ``episodes`` when the
        recording would not fit in memory (checked before anything is allocated).
    """
    return run_seeds(
        [agent],
        scenario,
        episodes,
        seed,
        env_overrides=env_overrides,
        deterministic=deterministic,
        batch=batch,
        progress=progress,
        record_observations=record_observations,
    )[0]


def run_seeds(
    agents: list[Agent],
    scenario,
    episodes: int,
    seed: int = 0,
    *,
    env_overrides: dict | None = None,
    deterministic: bool = True,
    batch: int = BATCH,
    progress: Callable[[float], None] | None = None,
    record_observations: bool = False,
) -> list[EpisodeBatch]:
    """:func:`run_episodes` of each agent (the training seeds of one agent), in one pass.

    Agents with the same kind and env arguments share one vector env per ``batch`` of
    episodes (``len(agents) * batch`` sub-envs): one step of the simulator serves them
    all, and each agent's ``predict`` sees its own sub-envs only. Every sub-env is seeded
    as in :func:`run_episodes`, so each batch is exactly the one its agent gives alone.
    The recordings of every agent are checked against the memory first
    (:func:`check_recording`).

    Returns
    -------
    list of EpisodeBatch
        One per agent, in order.

    Raises
    ------
    ConfigError
        Naming ``episodes`` for a count that is not >= 1 or whose recordings would not
        fit in memory, ``seed`` for a bad seed.
    """
    source = _checked_source(agents, scenario, episodes, seed)
    groups: dict[tuple, list[int]] = {}  # agents that can share a vector env
    for j, a in enumerate(agents):
        kwargs = {**a.env_kwargs, **(env_overrides or {})}
        groups.setdefault((a.kind, repr(sorted(kwargs.items()))), []).append(j)
    parts: list[list] = [[] for _ in agents]
    for members in groups.values():
        group = [agents[j] for j in members]
        kwargs = {**group[0].env_kwargs, **(env_overrides or {})}
        for start in range(0, episodes, batch):
            n = min(batch, episodes - start)
            with _one_torch_thread():
                outs = _run_batch(
                    group, source, n, seed + start, kwargs, deterministic, progress,
                    record_observations,
                )  # fmt: skip
            for j, out in zip(members, outs, strict=True):
                parts[j].append(out)
    return [_episode_batch(a, scenario, seed, p) for a, p in zip(agents, parts, strict=True)]


def _checked_source(agents: list[Agent], scenario, episodes, seed):
    """The source of :func:`run_seeds`, after its checks of the counts and the memory."""
    check_int("episodes", episodes, 1)
    check_int("seed", seed, 0)
    if not agents:
        raise ConfigError("agents", "expected at least one agent")
    source = load_scenario_or_distribution(scenario)
    check_recording(source, episodes, copies=len(agents))
    return source


@contextlib.contextmanager
def _one_torch_thread():
    """torch on one thread while the episodes run (none to limit if no agent loaded torch).

    A policy's batch of a few hundred rows is too small to split: extra threads only wait
    for each other, and worse on a shared machine (the project's one thread per process).
    The actions do not depend on the thread count.
    """
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def _pad(arrays: list[np.ndarray], T: int) -> np.ndarray:
    """The arrays joined along episodes, each zero-padded to ``T`` samples along axis 1."""
    return np.concatenate(
        [np.pad(a, [(0, 0), (0, T - a.shape[1])] + [(0, 0)] * (a.ndim - 2)) for a in arrays]
    )


def join_batches(agent: Agent, seed: int, chunks: list[EpisodeBatch]) -> EpisodeBatch:
    """One :class:`EpisodeBatch` of ``agent`` from its consecutive chunks of episodes
    (``chunks[0]`` starting at episode ``seed``), joined as :func:`run_seeds` joins its
    batches (each padded to the longest one's samples)."""
    first = chunks[0]
    longest = max(chunks, key=lambda c: c.t.shape[0])
    T = longest.t.shape[0]
    obs = None
    if first.observations is not None:
        obs = _pad([c.observations for c in chunks], T // first.n_substeps)
    return dataclasses.replace(
        first,
        agent=agent.name,
        seed=seed,
        t=longest.t,
        e=_pad([c.e for c in chunks], T),
        action=_pad([c.action for c in chunks], T),
        correction=_pad([c.correction for c in chunks], T),
        n_valid=np.concatenate([c.n_valid for c in chunks]),
        n_samples=(
            None if first.n_samples is None else np.concatenate([c.n_samples for c in chunks])
        ),
        diverged=np.concatenate([c.diverged for c in chunks]),
        gains=[g for c in chunks for g in c.gains],
        scenarios=[s for c in chunks for s in c.scenarios],
        observations=obs,
    )


def _episode_batch(agent: Agent, scenario, seed: int, parts: list[dict]) -> EpisodeBatch:
    first = parts[0]
    longest = max(parts, key=lambda p: p["t"].shape[0])  # batches of other durations
    T = longest["t"].shape[0]
    return EpisodeBatch(
        agent=agent.name,
        scenario=_source_name(scenario),
        seed=seed,
        dt=first["dt"],
        t=longest["t"],
        e=_pad([p["e"] for p in parts], T),
        action=_pad([p["action"] for p in parts], T),
        correction=_pad([p["correction"] for p in parts], T),
        n_valid=np.concatenate([p["n_valid"] for p in parts]),
        n_samples=np.concatenate([p["n_samples"] for p in parts]),
        diverged=np.concatenate([p["diverged"] for p in parts]),
        residual_limit=first["limit"],
        gains=[g for p in parts for g in p["gains"]],
        scenarios=[s for p in parts for s in p["scenarios"]],
        observations=(
            _pad([p["obs"] for p in parts], T // first["n_sub"])
            if parts[0]["obs"] is not None
            else None
        ),
        n_substeps=first["n_sub"],
    )


def _run_batch(
    agents: list[Agent],
    source,
    n: int,
    seed: int,
    kwargs: dict,
    deterministic: bool,
    progress: Callable[[float], None] | None = None,
    record_obs: bool = False,
) -> list[dict]:
    """``n`` episodes (seeds ``seed + k``) of each agent, agent ``j`` on sub-envs ``j n + k``."""
    S = len(agents)
    env = BacklashPendulumResidualVectorEnv(
        num_envs=S * n, scenario=source, max_episode_steps=None, record_samples=True, **kwargs
    )
    seeds = [seed + k for _ in range(S) for k in range(n)]
    rows = [slice(j * n, (j + 1) * n) for j in range(S)]
    n_sub = env.n_substeps
    options = None
    if agents[0].kind == "gain":
        env.reset(seed=seeds)  # the draws, to show each agent each episode's context
        gains = []
        for agent, sl in zip(agents, rows, strict=True):
            task = agent.task(source)
            draws = env.scenarios[sl]
            contexts = np.stack([task.observe(s) for s in draws])
            try:
                actions, _ = agent.predict(contexts, deterministic=deterministic)
            except PredictError as exc:
                raise exc.located(seeds[sl], None) from exc
            gains += [gain_for(task, s, a) for s, a in zip(draws, actions, strict=True)]
        options = {"controllers": gains}
    obs, _ = env.reset(seed=seeds, options=options)
    # each episode's own draw and gain: a diverged sub-env is redrawn (with the env's default
    # gain) on its next step, so env.gains / env.scenarios at the end are not the episodes'
    episode_gains, episode_scenarios = list(env.gains), list(env.scenarios)
    # each episode runs for its own draw's duration (the families of a mixture may differ);
    # the batch runs to the longest and every other episode's samples end at its own
    own = np.array([_episode_steps(s, n_sub) for s in episode_scenarios], np.int64) * n_sub
    steps = int(own.max()) // n_sub
    N = S * n
    T = steps * n_sub
    e = np.zeros((N, T))
    act = np.zeros((N, T))
    corr = np.zeros((N, T))
    alive = np.ones(N, bool)
    n_valid = np.zeros(N, np.int64)
    diverged = np.zeros(N, bool)
    states = [None] * S
    start = np.ones(n, bool)
    observations = np.zeros((N, steps, obs.shape[1]), np.float32) if record_obs else None
    for k in range(steps):
        if observations is not None:
            observations[:, k] = obs
        a = np.zeros((N, 1), np.float32)  # a new array: the env may keep the last one
        if agents[0].kind != "gain":
            for j, (agent, sl) in enumerate(zip(agents, rows, strict=True)):
                try:
                    aj, states[j] = agent.predict(obs[sl], states[j], start, deterministic)
                except PredictError as exc:  # a plugin's: name the episode and the step
                    raise exc.located(seeds[sl], k, env.settings.control_dt) from exc
                a[sl] = np.asarray(aj, np.float32).reshape(n, 1)
        start = np.zeros(n, bool)
        obs, _, terminated, _, _ = env.step(a)
        rec = env.last_samples  # (N, n_sub, signals)
        sl = slice(k * n_sub, (k + 1) * n_sub)
        e[:, sl] = rec[:, :, SIG.e_true]
        act[:, sl] = rec[:, :, SIG.residual]
        corr[:, sl] = env.last_correction[:, None]  # after the correction_shaping filter
        n_valid[alive] += n_sub
        hit = terminated & alive
        if hit.any():
            # the samples taken before the divergence: the kernel's sample counter
            n_valid[hit] = env.episode_samples[hit]
            diverged[hit] = True
            alive &= ~terminated
        alive &= n_valid < own  # an episode ends with its own duration
        if progress is not None:
            progress(S * n / steps)
    t = np.arange(T) * env.scenarios[0].dt
    common = {
        "t": t,
        "dt": float(env.scenarios[0].dt),
        "limit": float(env.settings.residual_limit),
        "n_sub": n_sub,
    }
    out = [
        {
            **common,
            "e": e[sl],
            "action": act[sl],
            "correction": corr[sl],
            "n_valid": n_valid[sl],
            "n_samples": own[sl],
            "diverged": diverged[sl],
            "gains": episode_gains[sl],
            "scenarios": episode_scenarios[sl],
            "obs": None if observations is None else observations[sl],
        }
        for sl in rows
    ]
    env.close()
    return out


def episode_metrics(batch: EpisodeBatch, settle: float) -> dict[str, np.ndarray]:
    """Per-episode metrics, from the recorded arrays only: one array of each column of
    :data:`~train.evaluation.columns.BENCH_COLUMNS` with a per-episode function, in its order.

    ``rms_e`` over the episode's valid samples, ``rms_e_settled`` over those with
    ``t >= settle``, ``max_abs_e``, ``rms_u`` (RMS of the residual action [N m]),
    ``hf_power_fraction`` (of the action, above 10 Hz), ``hf_rms_u`` (the RMS of that
    part [N m], comparable across agents whose actions differ in size),
    ``correction_hf_fraction`` and ``correction_hf_rms`` (the same of the agent's own
    correction alone, :attr:`EpisodeBatch.correction`: chattering a learned residual adds
    that the feedforward would hide), ``correction_rms`` (its RMS [N m]),
    ``at_bound_fraction`` (samples at the bound). Diverged episodes give ``nan`` RMS values (and count in
    ``diverged``).
    """
    if not (isinstance(settle, int | float) and math.isfinite(settle)) or settle < 0:
        raise ConfigError("settle", f"expected seconds >= 0, got {settle!r}")
    T = batch.t.shape[0]
    shortest = T if batch.n_samples is None or not len(batch.n_samples) else min(batch.n_samples)
    if settle >= (int(shortest) - 1) * batch.dt:
        raise ConfigError(
            "settle", f"{settle} s leaves no sample of the {shortest * batch.dt:g} s episodes"
        )
    E = batch.episodes
    cols = columns.per_episode_columns()
    out = {c.key: np.full(E, np.nan) if c.finished_only else np.zeros(E) for c in cols}
    s0 = math.ceil(settle / batch.dt - 1e-9)
    fs = 1.0 / batch.dt
    for i in range(E):
        n = int(batch.n_valid[i])
        ep = columns.Episode(
            batch.e[i, :n], batch.action[i, :n], batch.correction[i, :n], s0, fs,
            batch.residual_limit,
        )  # fmt: skip
        finished = not (batch.diverged[i] or n == 0)
        for c in cols:
            if finished or not c.finished_only:
                out[c.key][i] = c.episode(ep)
    return out


def summarize(per_seed: list[dict[str, np.ndarray]], diverged: np.ndarray, seed: int = 0) -> dict:
    """The ``metrics`` object of ``dob evaluate --json`` from per-episode metrics: the value
    of each column of :data:`~train.evaluation.columns.BENCH_COLUMNS` with a reducer, in its
    order.

    Parameters
    ----------
    per_seed : list of dict
        :func:`episode_metrics` of each training seed (one entry for classical agents),
        all over the same episodes.
    diverged : ndarray of bool, shape (n_seeds, E)
    seed : int
        Seed of the bootstrap.
    """
    stack = {k: np.stack([m[k] for m in per_seed]) for k in per_seed[0]}
    red = columns.Reduction(stack, diverged, seed)
    return {c.key: c.reduce(red, c.key) for c in columns.metric_columns()}


#: The keys of :func:`robust_metrics` averaged over the episodes.
ROBUST_KEYS = ("wu_t", "wu_t_sampled", "wu_t_sampled_as_run", "wp_s", "max_re_eig")


#: :func:`robust_metrics`' figures of each observer gain on each nominal loop, for this
#: process (at most :data:`GAIN_METRICS_CACHE`): a pure function of the key, the same
#: gains recur across the bench's evaluations (every scenario, sweep point and family of
#: an agent, every agent on one schedule), and one evaluation costs ~55 ms (two-dof:im on
#: 50 test draws: 2.8 s of robust metrics for 0.3 s of episodes).
_GAIN_METRICS: dict[tuple, dict] = {}
GAIN_METRICS_CACHE = 100_000


def robust_metrics(agent: Agent, batches: list[EpisodeBatch]) -> dict:
    """Table 1's metrics of the agent's observer gain(s) on each episode's nominal loop.

    ``wu_t`` (24b), ``wp_s`` (24c) and ``max_re_eig`` (24d) by exact norms
    (:meth:`dob_env.analysis.loop.LoopModel.metrics`, with the weight, band, γ and σS of
    ``configs/synthesis/paper_implementable.yaml`` and the episode's own internal model),
    and ``wu_t_sampled``, (24b) on the loop sampled as the env runs it (the episode's
    ``dt``, the agent's observer discretization and readout;
    :class:`dob_env.analysis.sampled.SampledLoop`) on the design model (``gravity=False``),
    and ``wu_t_sampled_as_run`` on the loop as it runs (``gravity=True``: gravity and the
    sampled feedback linearization, nominal slope, no sensor delay; informative, not in
    ``violation_fraction``). A fixed gain has one value; a gain
    schedule or a gain agent the mean over its episodes, plus ``worst`` (the largest of
    each) and ``violation_fraction``, the fraction of episodes whose gain breaks (24b),
    (24c), (24d) or the sampled (24b), with ``violations``, that fraction of each
    condition alone (:data:`VIOLATION_CONDITIONS`). ``None`` entries: no DOB.
    """
    kwargs = agent.env_kwargs
    cache: dict[tuple, dict] = {}
    rows = []
    base = load_problem("paper_implementable")
    for b in batches:
        for s, L in zip(b.scenarios, b.gains, strict=True):
            if L is None:
                rows.append(None)
                continue
            p = s.plant  # the metrics read its nominal model only: K_N is not in the key
            nom = (p.m, p.l, p.b, p.k, p.g, p.K_N_nominal, p.r_K)
            key = (tuple(np.round(L, 12)), nom, s.exo, s.controller, s.dt)
            if key not in cache:
                # the gain this evaluation computes for the key: its first episode's, exactly
                # (so the process-wide memo never changes which L is measured)
                exact = (
                    np.asarray(L, dtype=float).tobytes(), np.shape(L), nom, s.exo,
                    s.controller, s.dt, kwargs.get("observer_hold", "zoh"),
                    kwargs.get("w_hat_lookahead", 0.0), base,
                )  # fmt: skip
                if exact in _GAIN_METRICS:
                    cache[key] = _GAIN_METRICS[exact]
            if key not in cache:
                nominal = PendulumParams(
                    m=p.m, l=p.l, b=p.b, k=p.k, g=p.g, K_N=p.K_N_nominal,
                    K_N_nominal=p.K_N_nominal, r_K=p.r_K,
                )  # fmt: skip
                weight = base.weight
                if s.exo.modes and weight.omega > 0.0 and weight.omega != s.exo.modes[0].omega:
                    weight = dataclasses.replace(weight, omega=s.exo.modes[0].omega)
                n = 2 + s.exo.n
                problem = dataclasses.replace(
                    base,
                    plant=nominal,
                    exo=s.exo,
                    controller=s.controller,
                    weight=weight,
                    initial_poles=tuple(-8.0 - 4.0 * k for k in range(n)),
                    max_pole_magnitude=None,
                    sampled=SampledConstraint(
                        dt=s.dt,
                        observer_hold=kwargs.get("observer_hold", "zoh"),
                        w_hat_lookahead=kwargs.get("w_hat_lookahead", 0.0),
                    ),
                )
                m = evaluate_gain(problem, L)
                broken = {
                    "(24b)": not m.wu_t < 1.0,
                    "sampled (24b)": not m.wu_t_sampled < 1.0,
                    "(24c)": not m.wp_s <= problem.gamma,
                    "(24d)": not m.max_re_eig <= -problem.sigma_s,
                }
                cache[key] = {
                    "wu_t": m.wu_t,
                    "wu_t_sampled": m.wu_t_sampled,
                    "wu_t_sampled_as_run": m.wu_t_sampled_as_run,
                    "wp_s": m.wp_s,
                    "max_re_eig": m.max_re_eig,
                    "broken": broken,
                    "violates": any(broken.values()),
                }
                if len(_GAIN_METRICS) >= GAIN_METRICS_CACHE:
                    _GAIN_METRICS.clear()
                _GAIN_METRICS[exact] = cache[key]
            rows.append(cache[key])
    finite = [r for r in rows if r is not None]
    if not finite:
        return {k: None for k in ROBUST_KEYS}
    out = {k: finite_or_none(float(np.mean([r[k] for r in finite]))) for k in ROBUST_KEYS}
    out["worst"] = {k: finite_or_none(float(np.max([r[k] for r in finite]))) for k in ROBUST_KEYS}
    out["violation_fraction"] = float(np.mean([r["violates"] for r in finite]))
    out["violations"] = {
        c: float(np.mean([r["broken"][c] for r in finite])) for c in VIOLATION_CONDITIONS
    }
    return out


def write_trajectories(batch: EpisodeBatch, directory: str | Path, offset: int = 0) -> list[Path]:
    """One ``episode_<k>.npz`` per episode: the samples and what produced them.

    Arrays ``t``, ``e``, ``action``, ``diverged`` and ``residual_limit``, cut at the last
    valid sample (the metrics use exactly these), and, as 0-d arrays that load without
    pickle, ``agent`` (its name), ``scenario`` (the source's name), ``seed`` (the
    episode's) and ``draw`` (the episode's scenario as JSON, when the batch holds it).
    Each file is written under a temporary name and renamed when complete, so a full
    disk leaves no partial file (and is one :class:`ConfigError` naming
    ``--trajectories``).
    """
    d = Path(directory)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("trajectories", f"cannot create {d}: {exc.strerror}") from exc

    def draw(i: int) -> dict:
        if i >= len(batch.scenarios):
            return {}
        text = json.dumps(to_plain(to_dict(batch.scenarios[i])))
        return {"draw": np.array(text)}

    paths = []
    for i in range(batch.episodes):
        n = int(batch.n_valid[i])
        path = d / f"episode_{offset + i}.npz"
        with atomic_path(path, field="trajectories") as tmp:
            np.savez_compressed(
                tmp,
                t=batch.t[:n],
                e=batch.e[i, :n],
                action=batch.action[i, :n],
                diverged=np.array(bool(batch.diverged[i])),
                seed=np.array(batch.seed + i),
                residual_limit=np.array(batch.residual_limit),
                agent=np.array(batch.agent),
                scenario=np.array(batch.scenario),
                **draw(i),
            )
        paths.append(path)
    return paths


def trajectory_dirs(agents: list[Agent], directory: str | Path) -> list[Path]:
    """Where each training seed's trajectories go: ``DIR`` for one agent, else
    ``DIR/seed_<k>`` with ``k`` each agent's training seed (its index if it has none)."""
    d = Path(directory)
    if len(agents) == 1:
        return [d]
    out = []
    for j, a in enumerate(agents):
        k = a.trained_seeds[0] if len(a.trained_seeds) == 1 else j
        out.append(d / f"seed_{k}")
    if len(set(out)) != len(out):  # two agents of one training seed: number them
        out = [d / f"seed_{j}" for j in range(len(agents))]
    return out


def _check_fresh(folder: Path) -> None:
    """Refuse a trajectories folder that holds anything (its lock file aside)."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError("trajectories", f"{folder} exists and is not a folder")
    try:
        entries = [p.name for p in folder.iterdir()] if folder.exists() else []
    except OSError as exc:
        raise ConfigError("trajectories", f"cannot read {folder}: {exc.strerror}") from exc
    entries = sorted(n for n in entries if n != LOCK_NAME)
    if entries:
        shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
        raise ConfigError(
            "trajectories",
            f"{folder} is not empty (it holds {shown}); its files would mix with this "
            "run's: pass a new or empty folder",
        )


def _episode_chunk(spec: str, source, n: int, seed: int, env_overrides, batch: int) -> list:
    """Episodes ``seed .. seed + n - 1`` of every training seed of ``spec``, in a worker."""
    return run_seeds(worker_agent(spec), source, n, seed, env_overrides=env_overrides, batch=batch)


def run_seeds_in_workers(
    spec: str,
    agents: Sequence,
    source,
    episodes: int,
    seed: int,
    *,
    jobs: int,
    trust: bool = False,
    env_overrides: dict | None = None,
    batch: int | None = None,
    progress: Callable[[float], None] | None = None,
) -> list:
    """:func:`train.evaluation.evaluate.run_seeds` of the seeds ``agents`` of ``spec``, in workers.

    One task per batch of episodes (the batches :func:`~train.evaluation.evaluate.run_seeds` itself
    runs: the same sub-env seeds, the same batch sizes, every training seed in the one
    vector env as there), each in a worker that loads ``spec`` once; the chunks are
    joined in order, so each :class:`~train.evaluation.evaluate.EpisodeBatch` is the one
    ``run_seeds`` gives. Splitting the training seeds instead would cost more than it
    gains: one vector env steps them all at once. ``progress`` is called with the
    episodes of each chunk (times the seeds) as it finishes.
    """
    batch = BATCH if batch is None else batch
    starts = list(range(0, episodes, batch))
    workers = min(check_jobs(jobs), len(starts))
    parts: dict[int, list] = {}
    with worker_pool(workers, trust=trust) as pool:
        futures = {
            pool.submit(
                _episode_chunk, str(spec), source, min(batch, episodes - start), seed + start,
                env_overrides, batch,
            ): start
            for start in starts
        }  # fmt: skip
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                chunk = parts[futures[fut]] = fut.result()
                if len(chunk) != len(agents):
                    raise RuntimeError(f"{spec}: a worker loaded {len(chunk)} training seeds")
                if progress is not None:
                    progress(float(sum(b.episodes for b in chunk)))
    return [
        join_batches(a, seed, [parts[start][j] for start in starts]) for j, a in enumerate(agents)
    ]


def evaluate(
    agents: Agent | list[Agent],
    scenario,
    *,
    episodes: int = 50,
    seed: int = 0,
    settle: float = DEFAULT_SETTLE,
    trajectories: str | Path | None = None,
    env_overrides: dict | None = None,
    ci_seed: int | None = None,
    progress: Callable[[float], None] | None = None,
    jobs: int = 1,
    spec: str | Path | None = None,
    trust: bool = False,
) -> dict:
    """``dob evaluate``'s result for one agent (a list: one entry per training seed).

    Parameters
    ----------
    agents : Agent or list of Agent
    scenario : str, Path, Scenario or ScenarioDistribution
    episodes, seed, settle, env_overrides
        As in :func:`run_episodes` and :func:`episode_metrics`.
    trajectories : str or Path, optional
        Folder of the ``episode_<k>.npz`` files (:func:`trajectory_dirs`: ``DIR`` for one
        agent, ``DIR/seed_<k>`` for each training seed of a learned one). It belongs to
        this run: before the episodes run it must be new or empty (a folder holding
        anything is refused, so that no file of another run stays beside these), and it is
        locked (:class:`train.io.output_lock.OutputLock`) until the files are written.
    ci_seed : int, optional
        Seed of the bootstrap (default ``seed``).
    progress : callable, optional
        Called with the episodes advanced after every control step (of every seed), or
        after every batch of episodes with ``jobs > 1``.
    jobs : int
        Worker processes (:func:`run_seeds_in_workers`: one task per
        batch of :data:`BATCH` episodes of every training seed, each worker loading
        ``spec`` once); 1, or a single batch, runs here. The result is the same for every ``jobs``.
    spec, trust : optional
        How the workers load ``agents`` (:func:`agents.registry.load_agent_seeds`);
        without ``spec`` everything runs here.

    Returns
    -------
    dict
        ``{"agent", "scenario", "deterministic", "episodes", "seed", "settle",
        "training_seeds", "metrics": {...}, "robust": {...}}`` (the JSON of
        ``dob evaluate --json``; ``deterministic``: :func:`is_deterministic`).
    """
    seeds = agents if isinstance(agents, list) else [agents]
    source = load_scenario_or_distribution(scenario)
    dirs = None
    lock = contextlib.nullcontext()
    if trajectories is not None:
        if is_integer(episodes) and episodes >= 1:
            check_recording(source, episodes, copies=len(seeds))  # before a folder is made
        _check_fresh(Path(trajectories))
        lock = OutputLock(trajectories, field="trajectories")
    with lock:
        if trajectories is not None:
            _check_fresh(Path(trajectories))  # a run that started since the first check
            dirs = trajectory_dirs(seeds, trajectories)
            for d in dirs:
                check_writable(d, field="trajectories")
        chunks = math.ceil(episodes / BATCH) if isinstance(episodes, int) else 1
        if jobs > 1 and spec is not None and chunks > 1:
            _checked_source(seeds, source, episodes, seed)
            batches = run_seeds_in_workers(
                spec, seeds, source, episodes, seed, jobs=jobs, trust=trust,
                env_overrides=env_overrides, progress=progress,
            )  # fmt: skip
        else:
            batches = run_seeds(
                seeds, source, episodes, seed, env_overrides=env_overrides, progress=progress
            )
        for b in batches:
            b.scenario = _source_name(scenario)
        if dirs is not None:
            for b, d in zip(batches, dirs, strict=True):
                write_trajectories(b, d)
    per_seed = [episode_metrics(b, settle) for b in batches]
    diverged = np.stack([b.diverged for b in batches])
    first = seeds[0]
    result = {
        "agent": first.name,
        "kind": first.kind,
        "scenario": batches[0].scenario,
        "deterministic": is_deterministic(source),
        "episodes": episodes,
        "seed": seed,
        "settle": float(settle),
        "training_seeds": [s for a in seeds for s in a.trained_seeds],
        "residual_limit": batches[0].residual_limit,
        "metrics": summarize(per_seed, diverged, seed if ci_seed is None else ci_seed),
        "robust": robust_metrics(first, batches),
    }
    return result


def dumps(result: dict) -> str:
    """JSON text of a result (``NaN``/``inf`` already mapped to ``null``)."""
    return json.dumps(result, indent=2, allow_nan=False)
