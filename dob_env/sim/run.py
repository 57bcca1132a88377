"""Whole scenarios on the one simulator: :func:`simulate`, :func:`simulate_batch`, :func:`extract_w2`.

Examples
--------
>>> from dob_env.sim.scenarios import load_scenario
>>> from dob_env.designs import load_design
>>> res = simulate(load_scenario("case2"), load_design("paper"))
>>> round(res.rms_e, 3) < 0.1
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dob_env.errors import ConfigError, check_finite, format_bytes
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.closed_loop import ClosedLoop, gain_list, is_single_gain
from dob_env.sim.kernel import SIGNALS
from dob_env.sim.results import SimulationResult, W2Extraction
from dob_env.sim.scenarios import Scenario

__all__ = ["MAX_RECORD_BYTES", "check_recording", "extract_w2", "simulate", "simulate_batch"]

#: Largest trajectory array :func:`simulate_batch` records (bytes); use ``record=False`` above.
MAX_RECORD_BYTES = 2_000_000_000


def check_recording(scenario: Scenario, n_runs: int = 1) -> None:
    """Raise before recording ``n_runs`` runs of ``scenario`` would pass the size limit.

    Parameters
    ----------
    scenario : Scenario
        Its ``duration / dt`` sets the samples of each run.
    n_runs : int
        Runs recorded together (:func:`extract_w2` records 2).

    Raises
    ------
    ConfigError
        Naming ``duration``, with the size the recording would need and the limit
        :data:`MAX_RECORD_BYTES`.
    """
    need = n_runs * scenario.n_steps * len(SIGNALS) * 8
    if need > MAX_RECORD_BYTES:
        runs = f"{n_runs} runs of " if n_runs > 1 else ""
        raise ConfigError(
            "duration",
            f"{scenario.duration:g} s at dt {scenario.dt:g} s records {runs}"
            f"{scenario.n_steps:.3g} samples of {len(SIGNALS)} signals ({format_bytes(need)}); "
            f"the limit is {format_bytes(MAX_RECORD_BYTES)} (MAX_RECORD_BYTES)",
        )


def _draw_noise(scenarios: Sequence[Scenario], n_steps: int, seed, noise) -> np.ndarray | None:
    N = len(scenarios)
    if noise is not None:
        nz = check_finite("noise", noise)
        nz = nz.reshape(1, -1) if nz.ndim == 1 else nz
        if nz.shape != (N, n_steps):
            raise ConfigError("noise", f"expected shape ({N}, {n_steps}), got {nz.shape}")
        return np.ascontiguousarray(nz)
    if all(s.sensor.noise_std == 0.0 for s in scenarios):
        return None
    return np.random.default_rng(seed).standard_normal((N, n_steps))


def simulate(
    scenario: Scenario,
    L=None,
    *,
    seed: int | None = 0,
    noise=None,
    residual=None,
    feedforward: ReferenceFeedforward | None = None,
    residual_limit: float | None = None,
    observer_hold: str = "zoh",
    w_hat_lookahead: float = 0.0,
) -> SimulationResult:
    """Run ``scenario`` from its initial state (``scenario.start``) with observer gain ``L``.

    Parameters
    ----------
    scenario : Scenario
        The experiment (duration, dt, plant, backlash, signals, sensor, controllers).
    L : array_like or None
        Observer gain in the ``tf2ss`` realization; ``None`` runs without the DOB
        (:math:`\\hat w \\equiv 0`).
    seed : int or None
        Seed of the sensor noise (drawn as ``default_rng(seed).standard_normal((1, T))``
        only when ``sensor.noise_std > 0``).
    noise : array_like, shape (T,), optional
        Standard-normal draws to use instead.
    residual : float or array_like of shape (T,), optional
        Residual torque per sample, added to v and to the observer input.
    feedforward : ReferenceFeedforward, optional
        Reference feedforward (the 2-DOF design) added to the residual at every sample.
    residual_limit : float, optional
        Bound on the total residual :math:`|r_{ff} + r|` (default none).
    observer_hold, w_hat_lookahead
        The DOB's discretization and readout (see :class:`ClosedLoop`).

    Returns
    -------
    SimulationResult
    """
    if not isinstance(scenario, Scenario):
        raise ConfigError("scenario", f"expected a Scenario, got {type(scenario).__name__}")
    check_recording(scenario, 1)
    loop = ClosedLoop.from_scenario(
        scenario,
        L,
        feedforward=feedforward,
        residual_limit=residual_limit,
        observer_hold=observer_hold,
        w_hat_lookahead=w_hat_lookahead,
    )
    T = scenario.n_steps
    nz = _draw_noise([scenario], T, seed, noise)
    state = loop.reset()
    if residual is None or np.ndim(residual) == 0:
        r = None if residual is None else np.full(1, float(check_finite("residual", residual)))
        traj = loop.step(state, T, residual=r, noise=nz, record=True)
    else:
        rr = check_finite("residual", residual).ravel()
        if rr.size != T:
            raise ConfigError("residual", f"expected {T} samples, got {rr.size}")
        traj = np.empty((1, T, len(SIGNALS)))
        for k in range(T):
            traj[:, k : k + 1] = loop.step(
                state,
                1,
                residual=rr[k : k + 1],
                noise=None if nz is None else nz[:, k : k + 1],
                record=True,
                validate=False,
            )
    return SimulationResult._from_traj(
        scenario.times(), traj, loop.metrics(state), [scenario], loop.gains, batched=False
    )


def simulate_batch(
    scenarios: Scenario | Sequence[Scenario],
    gains=None,
    *,
    seed: int | None = 0,
    noise=None,
    record: bool = True,
    feedforward=None,
    residual_limit=None,
    observer_hold: str = "zoh",
    w_hat_lookahead: float = 0.0,
) -> SimulationResult:
    """Run many scenarios and/or gains as one batch on the kernel.

    Parameters
    ----------
    scenarios : Scenario or sequence of Scenario
        All must share ``dt`` and ``duration``. One scenario is repeated for every gain.
    gains : None, array_like (n,), array_like (N, n) or sequence of (array or None)
        Observer gains (``tf2ss``); ``None`` entries run without the DOB.
    seed : int or None
        Seed of the sensor noise, drawn as ``standard_normal((N, T))`` if any loop has
        noise (row i is loop i; for N = 1 it equals :func:`simulate`'s draw).
    noise : array_like, shape (N, T), optional
        Standard-normal draws to use instead.
    record : bool
        Keep every signal (arrays ``(N, T)``); ``False`` keeps only the metrics.
    feedforward : ReferenceFeedforward or sequence, optional
        Reference feedforward of every loop, or one per loop.
    residual_limit : float or sequence of float, optional
        Bound on the total residual of every loop, or one per loop.
    observer_hold, w_hat_lookahead
        The DOB's discretization and readout (see :class:`ClosedLoop`).

    Returns
    -------
    SimulationResult
        Batched: arrays ``(N, T)``, summary properties ``(N,)``, ``result[i]`` a single run.
    """
    if isinstance(scenarios, Scenario):
        n = len(gain_list(gains, 1)) if is_single_gain(gains) else len(gains)
        scenarios = [scenarios] * n
    scenarios = list(scenarios)
    if not scenarios:
        raise ConfigError("scenarios", "need at least one scenario")
    s0 = scenarios[0]
    for i, s in enumerate(scenarios):
        if not isinstance(s, Scenario):
            raise ConfigError(f"scenarios[{i}]", f"expected a Scenario, got {type(s).__name__}")
        if s.dt != s0.dt or s.n_steps != s0.n_steps:
            raise ConfigError(
                f"scenarios[{i}]", "all scenarios of a batch need the same dt and duration"
            )
    loop = ClosedLoop.from_scenarios(
        scenarios,
        gains,
        feedforward=feedforward,
        residual_limit=residual_limit,
        observer_hold=observer_hold,
        w_hat_lookahead=w_hat_lookahead,
    )
    N, T = loop.n_envs, s0.n_steps
    if record and N * T * len(SIGNALS) * 8 > MAX_RECORD_BYTES:
        raise ConfigError(
            "record",
            f"recording {N} x {T} samples needs {format_bytes(N * T * len(SIGNALS) * 8)}; "
            f"the limit is {format_bytes(MAX_RECORD_BYTES)} (MAX_RECORD_BYTES); pass "
            "record=False to keep the metrics only",
        )
    nz = _draw_noise(scenarios, T, seed, noise)
    state = loop.reset()
    traj = loop.step(state, T, noise=nz, record=record)
    return SimulationResult._from_traj(
        s0.times(), traj if record else None, loop.metrics(state), scenarios, loop.gains, True
    )


def extract_w2(scenario: Scenario, L, *, seed: int | None = 0, noise=None) -> W2Extraction:
    """ŵ2 of (23) extracted as in §5.2: ŵ2 = ŵ(with T_dist) − ŵ1(without T_dist).

    Both runs use the same noise draws, so sensor noise cancels as far as the loop is
    linear.
    """
    if not isinstance(scenario, Scenario):
        raise ConfigError("scenario", f"expected a Scenario, got {type(scenario).__name__}")
    check_recording(scenario, 2)
    both = simulate_batch(
        [scenario, scenario.without_disturbance()],
        [L, L],
        seed=seed,
        noise=None if noise is None else np.vstack([noise, noise]),
    )
    return W2Extraction(
        t=both.t,
        w_hat=both.w_hat[0],
        w_hat1=both.w_hat[1],
        w_hat2=both.w_hat[0] - both.w_hat[1],
        t_dist=both.t_dist[0],
    )
