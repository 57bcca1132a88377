"""``dob certify``'s workflow: the margins of the loop a residual policy closes, base vs with it.

:func:`certify` runs the agent on ``case2`` and the test draws (the evaluator's episodes,
observations recorded), differentiates its policy along them (:mod:`agents.jacobian`),
closes the 1 kHz loop of each episode with those gains at the control rate
(:class:`dob_env.analysis.lifted.LiftedLoop`) and bounds the policy's Lipschitz constant
(:mod:`agents.lipschitz`). It returns one JSON-ready dict (``None`` for non-finite values;
``dob evaluate --json`` and ``dob bench`` can embed it as ``certificate``):

* ``base``: the loop without the policy (zero gains);
* ``seeds``: per training seed, the Jacobian's distribution, the loop at the median
  Jacobian and over sampled operating points, the frozen-unstable fractions, the Lyapunov
  exponents along the episodes, the Lipschitz bounds and the small-gain test;
* ``summary``: the worst seed of each figure, and ``proofs``: which statements are proofs
  and which are local, linearized estimates, and whether each holds.

What is linearized: the pendulum about :math:`\\theta = 0` without backlash (gravity and the
feedback linearization (32) kept), at the nominal slope :math:`\\bar K_N` and the nominal
sensor delay unless a figure says otherwise; every frozen-time figure treats the
policy's gains at one visited state as constant.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import Agent
from agents.jacobian import (
    OBSERVATION_CHANNELS,
    OBSERVATION_UNITS,
    channel_gains,
    physical_jacobian,
    physical_scales,
)
from agents.lipschitz import lipsdp_neuron
from dob_env.analysis.lifted import CHANNELS, DiskMargin, LiftedLoop, top_lyapunov_exponent
from dob_env.analysis.sampled import SampledLoop
from dob_env.envs.observation import OBSERVATION_NAMES
from dob_env.errors import ConfigError, check_int
from dob_env.plain import finite_or_none
from dob_env.sim.randomization import load_scenario_or_distribution
from dob_env.sim.scenarios import Scenario
from train.evaluation.evaluate import run_episodes
from train.evaluation.workers import check_jobs, worker_agent, worker_pool

__all__ = [
    "DISK_MARGIN_RATIO_BAR",
    "MAX_KN_POINTS",
    "MAX_NOMINAL_DELAY",
    "MAX_POINTS",
    "MAX_TOTAL_DELAY",
    "CertifyOptions",
    "certify",
]

#: The bar of the disk margin with the policy, as a fraction of the base loop's.
DISK_MARGIN_RATIO_BAR = 0.8
#: Observation entries the loop drives (the others are the exogenous reference).
LOOP_ENTRIES = tuple(n for n in OBSERVATION_NAMES if OBSERVATION_CHANNELS[n] is not None)
Progress = Callable[[int, int, str], None]


#: Largest sensor delay of the nominal model [samples] (``delay_steps``, ``--delay``), and the
#: largest delay the delay sweep reaches (``delay_steps + max_delay``). Each sample of delay
#: is one more state of every loop analysed: CPU time of ``dob certify --agent residual
#: --episodes 5`` 11.9 s by default, 19.6 s with ``--delay 20``, 52.5 s with ``--delay 40``
#: (hours at 1000), 12.3 s with ``--max-delay 60`` (the sweep stops where the loop goes
#: unstable). The shipped scenarios' sensors lag 0-3 samples.
MAX_NOMINAL_DELAY, MAX_TOTAL_DELAY = 20, 60
#: Why: the end of their errors.
DELAY_COST = "each sample of delay is one more state of every loop analysed"
#: Largest ``points`` and ``kn_points``: each visited state and each slope of the K_N set is
#: a margin analysis more. CPU time of ``dob certify --agent residual --episodes 5``: 11.9 s
#: by default (64 states, 7 slopes), 93 s with ``--points 1024``, 50 s with
#: ``--kn-points 64``; ``--kn-points 1e9`` asked for an 8 GB grid.
MAX_POINTS, MAX_KN_POINTS = 1024, 64
#: Why: the end of their errors.
POINTS_COST = "each one is a margin analysis more; the cost grows linearly"


@dataclass(frozen=True)
class CertifyOptions:
    """Settings of :func:`certify` (each error names its field).

    Attributes
    ----------
    scenarios : tuple of str
        Scenarios and distributions whose episodes give the operating points.
    episodes : int
        Episodes of each distribution (a fixed scenario without sensor noise runs once).
    seed : int
        Seed of episode 0 (the evaluator's draws).
    kn_points : int
        Slopes of the uncertainty set :math:`[\\bar K_N - r_K, \\bar K_N + r_K]` the worst
        cases run over (evenly spaced, ends included).
    points : int
        Visited states (drawn at random, seeded) whose own margins give the distribution.
    max_delay : int
        Largest extra sensor delay [samples] the delay sweep tries.
    delay_steps : int
        Sensor delay of the nominal model [samples].
    burn_in : float
        Time [s] of each episode propagated before the Lyapunov growth is counted.
    sdp : bool
        Also solve LipSDP-Neuron (minutes per policy with SCS).
    """

    scenarios: tuple[str, ...] = ("case2", "test")
    episodes: int = 50
    seed: int = 0
    kn_points: int = 7
    points: int = 64
    max_delay: int = 40
    delay_steps: int = 0
    burn_in: float = 1.0
    sdp: bool = False

    def __post_init__(self) -> None:
        for name, low in (
            ("episodes", 1),
            ("seed", 0),
            ("kn_points", 2),
            ("points", 1),
            ("max_delay", 1),
            ("delay_steps", 0),
        ):
            check_int(name, getattr(self, name), low)
        for name, high in (("points", MAX_POINTS), ("kn_points", MAX_KN_POINTS)):
            if getattr(self, name) > high:
                raise ConfigError(
                    name, f"must be at most {high} ({POINTS_COST}), got {getattr(self, name)}"
                )
        if self.delay_steps > MAX_NOMINAL_DELAY:
            raise ConfigError(
                "delay_steps",
                f"must be at most {MAX_NOMINAL_DELAY} samples ({DELAY_COST}), got"
                f" {self.delay_steps}",
            )
        if self.delay_steps + self.max_delay > MAX_TOTAL_DELAY:
            raise ConfigError(
                "max_delay",
                f"delay_steps + max_delay must be at most {MAX_TOTAL_DELAY} samples"
                f" ({DELAY_COST}), got {self.delay_steps} + {self.max_delay}",
            )
        if not self.scenarios:
            raise ConfigError("scenarios", "expected at least one scenario")
        b = self.burn_in
        if not (isinstance(b, int | float) and math.isfinite(b) and b >= 0):
            raise ConfigError("burn_in", f"expected seconds >= 0, got {b!r}")


def _quantile(values, q: float) -> float:
    """The ``q`` percentile, a value of the sample (no interpolation between ``inf`` and a number)."""
    return float(np.percentile(values, q, method="nearest"))


# --------------------------------------------------------------------------- episodes
@dataclass
class _Episode:
    """One recorded episode: its scenario, loops and operating points."""

    source: str
    scenario: Scenario
    key: tuple
    lifted: LiftedLoop  # the nominal model of its base loop
    own: LiftedLoop  # its base loop with its own sensor delay
    gains: np.ndarray  # (S, 8)
    masks: np.ndarray  # (S, n_sub)
    jac: np.ndarray  # (S, 11) physical
    diverged: bool


def _check_agent(agent: Agent) -> None:
    if agent.kind != "residual":
        raise ConfigError(
            "agent", f"{agent.name} is a {agent.kind} agent; dob certify takes residual agents"
        )
    kw = agent.env_kwargs
    if kw.get("privileged", False):
        raise ConfigError("agent", f"{agent.name} observes simulator truth (privileged=True)")
    if kw.get("correction_shaping", "none") != "none":
        raise ConfigError(
            "agent",
            f"{agent.name}: the lifted loop does not model the correction_shaping filter "
            f"({kw['correction_shaping']!r}); its certificate would be another loop's",
        )
    if kw.get("rate_estimate", "auto") == "difference":
        raise ConfigError(
            "agent",
            f"{agent.name}: the lifted loop models the observer's rate estimate "
            "(rate_estimate 'auto' with a DOB, or 'observer')",
        )


def _loop_key(s: Scenario, L, kw: dict) -> tuple:
    return (
        s.plant.m, s.plant.l, s.plant.b, s.plant.k, s.plant.g, s.plant.K_N_nominal,
        s.plant.r_K, s.exo, s.controller, s.dt, None if L is None else np.asarray(L).tobytes(),
        kw.get("observer_hold", "zoh"), float(kw.get("w_hat_lookahead", 0.0)),
        bool(kw.get("residual_in_observer", True)),
    )  # fmt: skip


class _Loops:
    """The lifted base loops of the episodes, one per distinct loop and delay."""

    def __init__(self, n_sub: int, kw: dict, delay: int) -> None:
        self.n_sub, self.kw, self.delay = n_sub, kw, delay
        self.nominal: dict[tuple, LiftedLoop] = {}
        self.sources: dict[tuple, tuple[Scenario, Any]] = {}  # what each loop was built from
        self._own: dict[tuple, LiftedLoop] = {}

    def get(self, s: Scenario, L) -> tuple[tuple, LiftedLoop, LiftedLoop]:
        key = _loop_key(s, L, self.kw)
        if key not in self.nominal:
            aug = s.augmented_system() if L is not None else None
            loop = SampledLoop(
                s.plant, s.controller, aug, L, s.dt,
                delay_steps=self.delay,
                observer_hold=self.kw.get("observer_hold", "zoh"),
                w_hat_lookahead=float(self.kw.get("w_hat_lookahead", 0.0)),
                residual_known=bool(self.kw.get("residual_in_observer", True)),
            )  # fmt: skip
            self.nominal[key] = LiftedLoop(loop, self.n_sub)
            self.sources[key] = (s, L)
        nominal = self.nominal[key]
        d = s.sensor.delay_steps
        if (key, d) not in self._own:
            self._own[(key, d)] = nominal.with_delay(d - self.delay)
        return key, nominal, self._own[(key, d)]


def _episode_count(source, episodes: int) -> int:
    if isinstance(source, Scenario) and source.sensor.noise_std == 0.0:
        return 1  # deterministic: every episode is the same
    return episodes


def _record(
    agent: Agent, opts: CertifyOptions, loops: _Loops | None, loop_kw: dict
) -> tuple[list, _Loops]:
    """Run the agent and linearize its policy at every visited state.

    The base loops are ``loops`` (``None``: new ones, built with ``loop_kw``).
    """
    episodes: list[_Episode] = []
    names = OBSERVATION_NAMES
    kw = agent.env_kwargs
    for spec in opts.scenarios:
        source = load_scenario_or_distribution(spec)
        batch = run_episodes(
            agent, spec, _episode_count(source, opts.episodes), opts.seed,
            record_observations=True,
        )  # fmt: skip
        n_sub = batch.n_substeps
        if loops is None:
            loops = _Loops(n_sub, loop_kw, opts.delay_steps)
        scale = float(kw.get("action_scale") or batch.residual_limit)
        for e in range(batch.episodes):
            steps = int(batch.n_valid[e]) // n_sub
            if steps < 1:
                continue
            obs = batch.observations[e, :steps]
            jac = np.asarray(agent.observation_jacobian(obs), dtype=float)
            if jac.shape != obs.shape or not np.all(np.isfinite(jac)):
                raise ConfigError("agent", f"{agent.name}: its Jacobian is not finite")
            inside = np.abs(batch.action[e, : steps * n_sub]) < batch.residual_limit
            masks = np.ones((steps, n_sub))
            masks[1:] = inside.reshape(steps, n_sub)[:-1]
            s, L = batch.scenarios[e], batch.gains[e]
            key, nominal, own = loops.get(s, L)
            g = channel_gains(jac, obs, names, scale)
            if L is None and np.any(g[:, CHANNELS.index("ydot_hat")] != 0.0):
                raise ConfigError(
                    "agent", f"{agent.name}: without a DOB the rate estimate is a filter "
                    "this certificate does not model",
                )  # fmt: skip
            episodes.append(
                _Episode(
                    batch.scenario,
                    s,
                    key,
                    nominal,
                    own,
                    g,
                    masks,
                    physical_jacobian(jac, names, scale),
                    bool(batch.diverged[e]),
                )
            )
    if not episodes:
        raise ConfigError("episodes", "no episode lasted a control step")
    return episodes, loops


# --------------------------------------------------------------------------- figures
def _kn_grid(plant, points: int) -> np.ndarray:
    return np.linspace(plant.K_N_nominal - plant.r_K, plant.K_N_nominal + plant.r_K, points)


def _loop_figures(lifted: LiftedLoop, gains: np.ndarray, masks, grid, max_delay: int) -> dict:
    """Margins of the loop at each gain row: arrays over rows, nominal and worst over the grid."""
    pairs = list(zip(gains, masks, strict=True))
    dm_nominal = np.array([lifted.disk_margin(g, m).alpha for g, m in pairs])
    dm_grid = dm_nominal.copy()
    delay_nominal = lifted.delay_margin(gains, masks, max_delay=max_delay)
    delay_grid = delay_nominal.copy()
    for kn in grid:
        dm_grid = np.minimum(dm_grid, [lifted.disk_margin(g, m, K_N=kn).alpha for g, m in pairs])
        delay_grid = np.minimum(
            delay_grid, lifted.delay_margin(gains, masks, K_N=kn, max_delay=max_delay)
        )
    return {
        "dm_nominal": dm_nominal,
        "dm_grid": dm_grid,
        "delay_nominal": delay_nominal,
        "delay_grid": delay_grid,
        "wu_t": np.array([lifted.wu_t(g, m) for g, m in pairs]),
        "slopes": lifted.stable_slopes(gains, masks),
    }


def _margins(lifted_by_key: dict, items: list[tuple[tuple, np.ndarray, np.ndarray]], grid, opts):
    """:func:`_loop_figures` for rows that may sit on different base loops, in their order."""
    out: dict[str, list] = {}
    order = []
    for key in dict.fromkeys(k for k, _, _ in items):
        idx = [i for i, (k, _, _) in enumerate(items) if k == key]
        g = np.stack([items[i][1] for i in idx])
        m = np.stack([items[i][2] for i in idx])
        res = _loop_figures(lifted_by_key[key], g, m, grid, opts.max_delay)
        order += idx
        for name, arr in res.items():
            out.setdefault(name, []).append(arr)
    inv = np.argsort(np.array(order))
    return {name: np.concatenate(parts)[inv] for name, parts in out.items()}


def _summary_of(res: dict, kn_set: tuple[float, float]) -> dict:
    """The JSON figures of :func:`_margins`' rows: the worst row of each."""
    dm = float(np.min(res["dm_nominal"]))
    slopes = res["slopes"]
    lo, hi = float(np.max(slopes[:, 0])), float(np.min(slopes[:, 1]))
    if np.any(np.isnan(slopes)) or lo > hi:
        lo = hi = math.nan
    margins = DiskMargin.from_alpha(dm, stable=dm > 0.0)
    return {
        "disk_margin": finite_or_none(dm),
        "disk_gain_margin_db": finite_or_none(margins.gain_margin_db),
        "disk_phase_margin_deg": finite_or_none(margins.phase_margin_deg),
        "disk_margin_kn_set": finite_or_none(float(np.min(res["dm_grid"]))),
        "delay_margin_samples": int(np.min(res["delay_nominal"])),
        "delay_margin_kn_set": int(np.min(res["delay_grid"])),
        "wu_t": finite_or_none(float(np.max(res["wu_t"]))),
        "stable_kn": [finite_or_none(lo), finite_or_none(hi)],
        "kn_set_inside": bool(lo <= kn_set[0] and hi >= kn_set[1]),
    }


def _distribution(values: np.ndarray) -> dict:
    v = np.asarray(values, dtype=float)
    return {
        "median": finite_or_none(np.median(v)),
        "p5": finite_or_none(_quantile(v, 5)),
        "p95": finite_or_none(_quantile(v, 95)),
        "worst": finite_or_none(np.min(v)),
    }


def _jacobian_stats(episodes: list[_Episode]) -> dict:
    J = np.concatenate([e.jac for e in episodes])
    stats = {}
    for i, name in enumerate(OBSERVATION_NAMES):
        col = J[:, i]
        k = int(np.argmax(np.abs(col)))
        stats[name] = {
            "unit": f"N m/{OBSERVATION_UNITS[name]}",
            "loop": OBSERVATION_CHANNELS[name] is not None,
            "median": finite_or_none(np.median(col)),
            "p5": finite_or_none(_quantile(col, 5)),
            "p95": finite_or_none(_quantile(col, 95)),
            "worst": finite_or_none(col[k]),
        }
    return {"points": int(J.shape[0]), "entries": stats}


def _frozen(episodes: list[_Episode], grid) -> dict:
    """Frozen-time spectral radii at every visited state."""
    nominal, own, anywhere = [], [], []
    for e in episodes:
        r = e.lifted.spectral_radius(e.gains, e.masks)
        nominal.append(r)
        own.append(e.own.spectral_radius(e.gains, e.masks, K_N=e.scenario.plant.K_N))
        worst = r.copy()
        for kn in grid:
            worst = np.maximum(worst, e.lifted.spectral_radius(e.gains, e.masks, K_N=kn))
        anywhere.append(worst)
    nominal, own, anywhere = (np.concatenate(x) for x in (nominal, own, anywhere))
    return {
        "spectral_radius": {
            "median": finite_or_none(np.median(nominal)),
            "p95": finite_or_none(_quantile(nominal, 95)),
            "worst": finite_or_none(np.max(nominal)),
        },
        "unstable_fraction": float(np.mean(nominal >= 1.0)),
        "unstable_fraction_own_loop": float(np.mean(own >= 1.0)),
        "unstable_fraction_kn_set": float(np.mean(anywhere >= 1.0)),
    }


def _lyapunov(episodes: list[_Episode], burn_in: float, zero: bool) -> dict:
    """Top Lyapunov exponent along each episode (its own slope and delay).

    ``positive``: after the first ``burn_in`` seconds (the estimate's transient, from a
    random direction, discarded); ``positive_whole_episode``: the finite-time growth rate
    over the whole episode, transient included.
    """
    values, whole, by_source = [], [], {}
    for i, e in enumerate(episodes):
        S = e.gains.shape[0]
        b = min(round(burn_in / e.own.dt), S - 1)
        g = np.zeros_like(e.gains) if zero else e.gains
        kn = e.scenario.plant.K_N
        lam = top_lyapunov_exponent(e.own, g, e.masks, K_N=kn, burn_in=b, seed=i)
        lam0 = top_lyapunov_exponent(e.own, g, e.masks, K_N=kn, burn_in=0, seed=i)
        values.append(lam)
        whole.append(lam0)
        by_source.setdefault(e.source, []).append((lam, lam0))
    v, w = np.array(values), np.array(whole)
    return {
        "positive_fraction": float(np.mean(v > 0.0)),
        "positive": int(np.sum(v > 0.0)),
        "positive_whole_episode": int(np.sum(w > 0.0)),
        "episodes": len(values),
        "max": finite_or_none(np.max(v)),
        "max_whole_episode": finite_or_none(np.max(w)),
        "median": finite_or_none(np.median(v)),
        "by_scenario": {
            k: {
                "positive": int(sum(x[0] > 0 for x in xs)),
                "positive_whole_episode": int(sum(x[1] > 0 for x in xs)),
                "episodes": len(xs),
                "max": finite_or_none(max(x[0] for x in xs)),
            }
            for k, xs in by_source.items()
        },
        "burn_in_s": burn_in,
        "unit": "1/s",
    }


def _lipschitz(agent: Agent, lifted_by_key: dict, grid, opts: CertifyOptions) -> dict:
    """Lipschitz bounds of the policy on the loop entries and the small-gain test they imply."""
    net = agent.network()
    if net is None:
        return {"available": False}
    r = net.restricted(LOOP_ENTRIES)
    scale = net.output_scale
    phys = physical_scales(OBSERVATION_NAMES, scale)
    idx = [OBSERVATION_NAMES.index(n) for n in LOOP_ENTRIES]
    # weights of H: normalized units per physical unit, on the CHANNELS
    weights = np.zeros(len(CHANNELS))
    for n, i in zip(LOOP_ENTRIES, idx, strict=True):
        weights[CHANNELS.index(OBSERVATION_CHANNELS[n])] = net.input_gain[i] / phys[i]
    raw = np.zeros(len(CHANNELS))  # the same, per unit of the env's observation (no normalization)
    for n, i in zip(LOOP_ENTRIES, idx, strict=True):
        raw[CHANNELS.index(OBSERVATION_CHANNELS[n])] = 1.0 / phys[i]
    H, H_raw = (
        max(lifted.observation_gain(w, K_N=kn) for lifted in lifted_by_key.values() for kn in grid)
        for w in (weights, raw)
    )
    per_channel = r.path_bounds() * r.input_gain / phys[idx]
    bounds = {"layer_product": r.layer_bound(), "abs_path": r.path_bound()}
    sdp: dict[str, Any] = {"solved": False}
    if opts.sdp and r.slopes:
        res = lipsdp_neuron(r)
        bounds["lipsdp"] = res.bound
        sdp = {"solved": True, "solver": res.solver, "status": res.status,
               "seconds": res.seconds, "solver_bound": finite_or_none(res.solver_bound)}  # fmt: skip
    elif not r.slopes:
        bounds["lipsdp"] = bounds["layer_product"]  # a linear map: the norm is exact
    best = min(bounds.values())
    return {
        "available": True,
        "unit": "N m per normalized observation unit",
        "bounds": {k: finite_or_none(v) for k, v in bounds.items()},
        "best": finite_or_none(best),
        "lipsdp": sdp,
        "per_entry": {
            n: {"bound": finite_or_none(b), "unit": f"N m/{OBSERVATION_UNITS[n]}"}
            for n, b in zip(LOOP_ENTRIES, per_channel, strict=True)
        },
        "small_gain": {
            "observation_gain": finite_or_none(H),
            "loop_gain": finite_or_none(best * H),
            "certified": bool(best * H < 1.0),
            # ||diag(g) H_raw|| <= max(g) ||H_raw||: a bound of the normalized network times
            # the largest normalization gain, below 1 / raw_observation_gain, proves too
            "raw_observation_gain": finite_or_none(H_raw),
            "input_gain_max": finite_or_none(float(np.max(r.input_gain))),
        },
    }


def _curves(lifted: LiftedLoop, rows: dict[str, np.ndarray]) -> dict:
    """Disk margin against frequency (nominal slope) and against the slope, for the figure."""
    theta = np.linspace(1e-3, np.pi, 240)
    p = lifted.loop.plant
    slopes = np.linspace(0.05, 2.0 * p.K_N_nominal + p.r_K, 60)
    out = {"frequency_hz": list(theta / (2 * math.pi * lifted.dt)), "kn": list(slopes)}
    for name, g in rows.items():
        out[name] = {
            "disk_margin_vs_frequency": [
                finite_or_none(x) for x in lifted.disk_margin_response(g, theta)
            ],
            "disk_margin_vs_kn": [
                finite_or_none(lifted.disk_margin(g, K_N=k).alpha) for k in slopes
            ],
        }
    return out


# --------------------------------------------------------------------------- the certificate
def _seed_certificate(agent, episodes, loops: _Loops, grid, kn_set, opts, rng) -> dict:
    """Every figure of one policy (one training seed) but its ``targets`` (:func:`_targets`)."""
    keys = list(dict.fromkeys(e.key for e in episodes))
    gains = np.concatenate([e.gains for e in episodes])
    masks = np.concatenate([e.masks for e in episodes])
    owner = np.concatenate([np.full(e.gains.shape[0], i) for i, e in enumerate(episodes)])
    median = np.median(gains, axis=0)
    at_median = _margins(
        loops.nominal, [(k, median, np.ones(loops.n_sub)) for k in keys], grid, opts
    )
    pick = rng.choice(gains.shape[0], size=min(opts.points, gains.shape[0]), replace=False)
    items = [(episodes[owner[j]].key, gains[j], masks[j]) for j in pick]
    sampled = _margins(loops.nominal, items, grid, opts)
    covers = (sampled["slopes"][:, 0] <= kn_set[0]) & (sampled["slopes"][:, 1] >= kn_set[1])
    med = _summary_of(at_median, kn_set)
    lyapunov = _lyapunov(episodes, opts.burn_in, zero=False)
    return {
        "agent": agent.name,
        "training_seeds": list(agent.trained_seeds),
        "jacobian": _jacobian_stats(episodes),
        "median_gains": dict(zip(CHANNELS, (float(x) for x in median), strict=True)),
        "at_median_jacobian": med,
        "operating_points": {
            "points": len(pick),
            "disk_margin": _distribution(sampled["dm_nominal"]),
            "disk_margin_kn_set": _distribution(sampled["dm_grid"]),
            "delay_margin_samples": {
                "median": int(np.median(sampled["delay_nominal"])),
                "worst": int(np.min(sampled["delay_nominal"])),
                "worst_kn_set": int(np.min(sampled["delay_grid"])),
            },
            "wu_t": {
                "median": finite_or_none(np.median(sampled["wu_t"])),
                "p95": finite_or_none(_quantile(sampled["wu_t"], 95)),
                "worst": finite_or_none(np.max(sampled["wu_t"])),
            },
            "kn_set_inside_fraction": float(np.mean(covers)),
            "stable_kn_narrowest": (
                None
                if np.any(np.isnan(sampled["slopes"]))
                else [
                    finite_or_none(np.max(sampled["slopes"][:, 0])),
                    finite_or_none(np.min(sampled["slopes"][:, 1])),
                ]
            ),
        },
        "frozen": _frozen(episodes, grid),
        "lyapunov": lyapunov,
        "lipschitz": _lipschitz(agent, {k: loops.nominal[k] for k in keys}, grid, opts),
        "diverged": int(sum(e.diverged for e in episodes)),
    }


def _targets(seed: dict, base: dict) -> dict:
    """The bars of one seed's certificate against the base loop's."""
    med, base_dm = seed["at_median_jacobian"], base["disk_margin"]
    return {
        "disk_margin_ratio": finite_or_none(
            med["disk_margin"] / base_dm if med["disk_margin"] is not None and base_dm else None
        ),
        "disk_margin_ratio_ok": bool(
            med["disk_margin"] is not None
            and base_dm is not None
            and med["disk_margin"] >= DISK_MARGIN_RATIO_BAR * base_dm
        ),
        "kn_set_inside": med["kn_set_inside"],
        "no_positive_exponent": seed["lyapunov"]["positive"] == 0,
    }


def _proofs(base: dict, seeds: list[dict]) -> list[dict]:
    """What each figure is: a proof or a local estimate, and whether it holds."""
    sg = [s["lipschitz"].get("small_gain", {}).get("certified", False) for s in seeds]
    return [
        {
            "claim": "Lipschitz bounds of the policy (every bound listed; LipSDP after an exact "
            "eigenvalue re-check)",
            "kind": "proof",
            "holds": all(s["lipschitz"].get("available", False) for s in seeds),
        },
        {
            "claim": "small gain: bound x ||H|| < 1 proves the linear loop model (theta = 0, no "
            "backlash, total residual inside its bound, each slope of the grid) with the "
            "network as it is incrementally l2-stable",
            "kind": "proof",
            "holds": bool(sg) and all(sg),
        },
        {
            "claim": "the sampled (24b) of the base loop, W_u ||T|| < 1, proves the linear base "
            "loop stable for every slope of the uncertainty set",
            "kind": "proof",
            "holds": base["wu_t"] is not None and base["wu_t"] < 1.0,
        },
        {
            "claim": "the base loop's stable slope range, delay margin and disk margin "
            "(eigenvalues and exact H-infinity norms of the linear base loop)",
            "kind": "exact for the linear model",
            "holds": base["kn_set_inside"],
        },
        {
            "claim": "with the policy, the stable K_N range at the median Jacobian holds the "
            "uncertainty set and no episode has a positive Lyapunov exponent after the burn-in "
            "(the disk and delay margins, weighted T and frozen spectral radii at the median "
            "Jacobian and at sampled states are estimates of the same kind)",
            "kind": "local, linearized estimate (frozen gains; finite horizon)",
            "holds": all(s["at_median_jacobian"]["kn_set_inside"] for s in seeds)
            and all(s["lyapunov"]["positive"] == 0 for s in seeds),
        },
    ]


def _summary(seeds: list[dict]) -> dict:
    """The worst seed of each headline figure (``None``: unstable or unbounded somewhere)."""
    med = [s["at_median_jacobian"] for s in seeds]
    wu = [m["wu_t"] for m in med]
    lo = [m["stable_kn"][0] for m in med]
    hi = [m["stable_kn"][1] for m in med]
    unstable = any(x is None for x in lo + hi)
    return {
        "disk_margin_at_median": min(m["disk_margin"] for m in med),
        "disk_margin_p5": min(s["operating_points"]["disk_margin"]["p5"] for s in seeds),
        "delay_margin_at_median": min(m["delay_margin_samples"] for m in med),
        "wu_t_at_median": None if None in wu else max(wu),
        "stable_kn_at_median": None if unstable else [max(lo), min(hi)],
        "kn_set_inside_at_median": all(m["kn_set_inside"] for m in med),
        "positive_lyapunov_fraction": max(s["lyapunov"]["positive_fraction"] for s in seeds),
        "frozen_unstable_fraction": max(s["frozen"]["unstable_fraction"] for s in seeds),
        "small_gain_certified": all(
            s["lipschitz"].get("small_gain", {}).get("certified", False) for s in seeds
        ),
    }


def _seed_part(
    agent: Agent,
    index: int,
    opts: CertifyOptions,
    kw: dict,
    loops: _Loops | None = None,
    tick: Callable[[str], None] | None = None,
) -> dict:
    """The figures of training seed ``index`` that need no other seed (here or in a worker).

    ``kw`` is the ``env_kwargs`` of seed 0, whose loops every seed is measured on;
    ``loops`` the base loops the seeds before built (``None``: built here). Returns the
    seed's certificate without its ``targets``, what the base loops of its episodes are
    built from (in the order they were first met; a loop itself holds python-control
    objects no worker can send back), the key of its first episode's loop, its control
    period in physics samples and its uncertainty set, and for seed 0 the base loop's
    Lyapunov exponents (along seed 0's episodes).
    """
    episodes, loops = _record(agent, opts, loops, kw)
    if tick is not None:
        tick(f"{agent.name}: episodes and Jacobians")
    plant = episodes[0].lifted.loop.plant
    kn_set = (plant.K_N_nominal - plant.r_K, plant.K_N_nominal + plant.r_K)
    grid = _kn_grid(plant, opts.kn_points)
    rng = np.random.default_rng([opts.seed, index])  # the states sampled for this policy
    seed = _seed_certificate(agent, episodes, loops, grid, kn_set, opts, rng)
    keys = list(dict.fromkeys(e.key for e in episodes))
    return {
        "seed": seed,
        "sources": {k: loops.sources[k] for k in keys},
        "ref": episodes[0].key,
        "n_sub": loops.n_sub,
        "kn_set": kn_set,
        "model_files": agent.model_files,
        "base_lyapunov": _lyapunov(episodes, opts.burn_in, zero=True) if index == 0 else None,
        "_loops": loops,  # for the next seed in this process; not sent back by a worker
    }


def _seed_in_worker(spec: str, index: int, count: int, opts: CertifyOptions, kw: dict):
    """:func:`_seed_part` of seed ``index`` of ``spec``, in a worker: ``(index, part)``."""
    seeds = worker_agent(spec)
    if len(seeds) != count:
        raise ConfigError(
            "agent", f"{spec}: a worker loaded {len(seeds)} training seeds, this process {count}"
        )
    part = _seed_part(seeds[index], index, opts, kw)
    del part["_loops"]  # rebuilt by the main process from the part's sources
    return index, part


def _parts_in_workers(spec, seeds, opts, kw, workers: int, trust: bool, tick) -> list[dict]:
    """:func:`_seed_part` of every seed in ``workers`` worker processes, in seed order."""
    parts: dict[int, dict] = {}
    with worker_pool(workers, trust=trust) as pool:
        pending = {
            pool.submit(_seed_in_worker, str(spec), i, len(seeds), opts, kw)
            for i in range(len(seeds))
        }
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in sorted(done, key=lambda f: f.result()[0]):
                i, part = fut.result()
                if part["model_files"] != seeds[i].model_files:
                    raise ConfigError(
                        "agent", f"{spec}: the files of seed {i} changed while it was certified"
                    )
                parts[i] = part
                tick(f"{seeds[i].name}: episodes and Jacobians")
                tick(f"{seeds[i].name}: margins, exponents, Lipschitz")
    return [parts[i] for i in range(len(seeds))]


def certify(
    agents: Agent | Sequence[Agent],
    options: CertifyOptions | None = None,
    *,
    progress: Progress | None = None,
    jobs: int = 1,
    spec: str | None = None,
    trust: bool = False,
) -> dict:
    """The certificate of a residual agent (a list: one policy per training seed).

    Parameters
    ----------
    agents : Agent or sequence of Agent
        Residual agents (learned or classical) on the same loop; classical ones have zero
        gains and reproduce the base loop's figures exactly.
    options : CertifyOptions, optional
    progress : callable, optional
        Called as ``progress(done, total, label)`` after each stage (with ``jobs > 1``,
        a seed's two stages as it finishes).
    jobs : int
        Worker processes (:mod:`train.evaluation.workers`) that certify the training seeds,
        one seed per task, each worker loading ``spec`` once; 1, or a single seed, runs
        here. The certificate is the same for every ``jobs`` (but its ``seconds``).
    spec, trust : optional
        How the workers load ``agents`` (:func:`agents.registry.load_agent_seeds`);
        without ``spec`` everything runs here.

    Returns
    -------
    dict
        ``{"agent", "kind", "settings", "models", "base", "seeds", "summary", "proofs",
        "curves", "seconds"}``, JSON-ready (``None`` for non-finite values); ``models`` holds
        each seed's ``{file name: SHA-256}`` (:attr:`agents.base.Agent.model_files`), by which
        a stored certificate is matched to the files it measured.
    """
    opts = options or CertifyOptions()
    seeds = list(agents) if isinstance(agents, Sequence) else [agents]
    if not seeds:
        raise ConfigError("agent", "no agent to certify")
    for a in seeds:
        _check_agent(a)
    for scenario in opts.scenarios:  # a bad name: one error here, before any worker starts
        load_scenario_or_distribution(scenario)
    t0 = time.perf_counter()
    total, done = 2 * len(seeds) + 1, 0

    def tick(label: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, label)

    kw = seeds[0].env_kwargs  # the loop every seed is measured on
    workers = min(check_jobs(jobs), len(seeds))
    if workers > 1 and spec is not None:
        parts = _parts_in_workers(spec, seeds, opts, kw, workers, trust, tick)
        loops = _Loops(parts[0]["n_sub"], kw, opts.delay_steps)
    else:
        parts, loops = [], None
        for i, a in enumerate(seeds):
            parts.append(_seed_part(a, i, opts, kw, loops, tick))
            loops = parts[-1].pop("_loops")  # shared: the next seeds reuse its loops
            tick(f"{a.name}: margins, exponents, Lipschitz")
    for i, part in enumerate(parts[1:], start=1):
        for what in ("n_sub", "kn_set"):
            if part[what] != parts[0][what]:
                raise ConfigError(
                    "agent",
                    f"seed {i}'s episodes have another {what} ({part[what]}) than seed 0's "
                    f"({parts[0][what]})",
                )
    for part in parts:  # every seed's base loops, in the order first met
        for s, L in part["sources"].values():
            loops.get(s, L)
    nominal = loops.nominal
    ref = nominal[parts[0]["ref"]]
    kn_set = parts[0]["kn_set"]
    grid = _kn_grid(ref.loop.plant, opts.kn_points)
    zero, ones = np.zeros(len(CHANNELS)), np.ones(parts[0]["n_sub"])
    base_res = _margins(nominal, [(k, zero, ones) for k in nominal], grid, opts)
    base = _summary_of(base_res, kn_set)
    base["spectral_radius"] = finite_or_none(
        max(float(lifted.spectral_radius(zero)) for lifted in nominal.values())
    )
    base["lyapunov"] = parts[0]["base_lyapunov"]
    base["loops"] = len(nominal)
    out_seeds = [part["seed"] for part in parts]
    for s in out_seeds:
        s["targets"] = _targets(s, base)
    tick("base loop")
    rows = {"base": zero}
    for i, s in enumerate(out_seeds):
        rows[f"seed {i}"] = np.array([s["median_gains"][c] for c in CHANNELS])
    first = seeds[0]
    return {
        "agent": first.name,
        "kind": first.kind,
        "settings": dataclasses.asdict(opts)
        | {
            "kn_set": list(kn_set),
            "kn_grid": [float(k) for k in grid],
            "control_dt": ref.dt,
            "dt": ref.loop.dt,
            "linearization": "theta = 0, no backlash, nominal slope, "
            f"sensor delay {opts.delay_steps} samples (Lyapunov: each episode's slope and delay)",
        },
        "models": [a.model_files for a in seeds],
        "base": base,
        "seeds": out_seeds,
        "summary": _summary(out_seeds),
        "proofs": _proofs(base, out_seeds),
        "curves": _curves(ref, rows),
        "seconds": time.perf_counter() - t0,
    }
