"""An independent ``scipy.integrate.solve_ivp`` reference of the closed loop, for validation.

Nothing here is shared with the kernel: the plant, controller and observer are integrated
as ODEs with their sampled inputs held (or the observer's measurement moving linearly, for
the first-order-hold observer), at tight tolerances.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from dob_env.errors import ConfigError, NonFiniteError, check_finite
from dob_env.model.controller import control_law
from dob_env.model.discrete import OBSERVER_HOLDS
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.signals import quantize
from dob_env.sim.kernel import SIGNALS
from dob_env.sim.loop_state import LoopMetrics
from dob_env.sim.results import SimulationResult
from dob_env.sim.scenarios import Scenario

__all__ = ["simulate_reference"]


def simulate_reference(
    scenario: Scenario,
    L=None,
    *,
    continuous: bool = False,
    n_steps: int | None = None,
    rtol: float = 1e-11,
    atol: float = 1e-12,
    noise=None,
    residual=None,
    feedforward: ReferenceFeedforward | None = None,
    residual_limit: float | None = None,
    observer_hold: str = "zoh",
    w_hat_lookahead: float = 0.0,
) -> SimulationResult:
    """Independent ``scipy.integrate.solve_ivp`` reference of the closed loop (for validation).

    Parameters
    ----------
    scenario : Scenario
    L : array_like or None
        Observer gain (``tf2ss``) or ``None`` (no DOB).
    continuous : bool
        ``False``: the same sampled-data loop as the kernel, but each interval integrated
        by ``solve_ivp`` as one continuous ODE of plant, controller and observer with the
        sampled inputs held (no ``expm``, no RK4). ``True``: the fully continuous loop
        (no sampling, ideal sensor, no backlash), evaluated at the sample times.
    n_steps : int, optional
        Samples to simulate (default: the whole scenario).
    rtol, atol : float
        ``solve_ivp`` tolerances (DOP853).
    noise : array_like, shape (T,), optional
        Standard-normal sensor noise draws (sampled mode only).
    residual : array_like, shape (T,), optional
        Residual torque per sample, added to v and to the observer input (sampled mode).
    feedforward : ReferenceFeedforward, optional
        Added to the residual (sampled mode), evaluated with its own formula
        (:meth:`ReferenceFeedforward.__call__`), not the kernel's phasor form.
    residual_limit : float, optional
        Bound on the total residual (sampled mode).
    observer_hold : {"zoh", "foh"}
        Sampled mode: the observer (18) integrated with the measurement held over the sample
        (``"zoh"``), or moving linearly from :math:`y_k` to :math:`y_{k+1}` (``"foh"``: the
        interval is integrated once :math:`y_{k+1}` is measured, before :math:`\\hat w_{k+1}`
        is read), as :mod:`dob_env.model.discrete` discretizes them.
    w_hat_lookahead : float
        Time [s] ahead at which ŵ is read (:meth:`AugmentedSystem.readouts`).

    Returns
    -------
    SimulationResult
        Single run; metrics computed with NumPy from the arrays.
    """
    if observer_hold not in OBSERVER_HOLDS:
        raise ConfigError(
            "observer_hold", f"must be one of {list(OBSERVER_HOLDS)}, got {observer_hold!r}"
        )
    s = scenario
    T = s.n_steps if n_steps is None else int(n_steps)
    dt = s.dt
    p = s.plant
    K = s.controller.ss()
    Ak, Bk = np.asarray(K.A, float), np.asarray(K.B, float).ravel()
    Ck, Dk = np.asarray(K.C, float).ravel(), float(np.asarray(K.D)[0, 0])
    nk = Ak.shape[0]
    if L is None:
        no = 0
        Ao = np.zeros((0, 0))
        Bo = np.zeros((0, 2))
        Cw = np.zeros(0)
        rate = np.zeros((3, 0))
    else:
        aug = s.augmented_system()
        obs = aug.observer_ss(aug.check_gain(L))
        Ao, Bo = np.asarray(obs.A, float), np.asarray(obs.B, float)
        readouts = aug.readouts(w_hat_lookahead)
        Cw = readouts[0]
        no = Ao.shape[0]
        rate = readouts[1:]  # the rate, output and modes readouts
    t_grid = np.arange(T) * dt
    rec = {name: np.zeros(T) for name in SIGNALS}

    if continuous:
        if s.backlash.enabled:
            raise ConfigError("backlash.enabled", "the continuous reference has no backlash")
        if s.sensor.noise_std or s.sensor.quantization or s.sensor.delay_steps:
            raise ConfigError("sensor", "the continuous reference needs an ideal sensor")

        def signals(t, z):
            th, om = z[0], z[1]
            xk, xo = z[2 : 2 + nk], z[2 + nk :]
            e = s.reference(t) - th
            u = Ck @ xk + Dk * e
            w = Cw @ xo if no else 0.0
            v = control_law(th, u, w, 0.0, p)
            return th, om, xk, xo, e, u, w, v

        def rhs(t, z):
            th, om, xk, xo, e, u, w, v = signals(t, z)
            dz = np.empty_like(z)
            dz[0] = om
            kn = float(s.drift.slope(p.K_N, t)) if s.drift.active else p.K_N
            dz[1] = p.dynamics(th, om, kn * v, s.disturbance(t))
            dz[2 : 2 + nk] = Ak @ xk + Bk * e
            if no:
                dz[2 + nk :] = Ao @ xo + Bo @ np.array([u - w, th])
            return dz

        z0 = np.zeros(2 + nk + no)
        z0[0], z0[1] = s.initial_state()
        if no and s.start != "rest":
            z0[2 + nk :] = aug.consistent_state(z0[0], z0[1])
        sol = solve_ivp(
            rhs, (0.0, t_grid[-1]), z0, method="DOP853",
            t_eval=t_grid, rtol=rtol, atol=atol,
        )  # fmt: skip
        if not sol.success:
            raise NonFiniteError("reference", f"solve_ivp failed: {sol.message}")
        for k in range(T):
            th, om, xk, xo, e, u, w, v = signals(t_grid[k], sol.y[:, k])
            _fill(rec, k, t_grid[k], s, th, om, th, e, u, w, v, p.K_N * v, xo, rate, 0.0)
    else:
        bl = s.backlash_operator()
        bl_state = bl.initial_output() if bl is not None else 0.0
        nz = np.zeros(T) if noise is None else check_finite("noise", noise).ravel()
        rr = np.zeros(T) if residual is None else check_finite("residual", residual).ravel()
        if feedforward is not None:
            rr = rr + feedforward(s.reference, t_grid, dt=dt)
        if residual_limit is not None:
            rr = np.clip(rr, -residual_limit, residual_limit)
        z = np.zeros(2 + nk + no)
        z[0], z[1] = s.initial_state()
        if no and s.start != "rest":
            z[2 + nk :] = aug.consistent_state(z[0], z[1])
        history = []
        foh = observer_hold == "foh" and no > 0
        pending = None  # FOH: the observer interval waiting for the next measurement
        for k in range(T):
            t = t_grid[k]
            th, om = z[0], z[1]
            history.append(th)
            d = s.sensor.delay_steps
            seen = history[k - d] if k >= d else history[0]
            y = quantize(seen, s.sensor.quantization) + s.sensor.noise_std * nz[k] + s.sensor.bias
            if pending is not None:
                z[2 + nk :] = _observer_interval(Ao, Bo, z[2 + nk :], *pending, y, dt, rtol, atol)
            xk, xo = z[2 : 2 + nk], z[2 + nk :]
            e = s.reference(t) - y
            u = Ck @ xk + Dk * e
            w = Cw @ xo if no else 0.0
            v = control_law(y, u, w, rr[k], p)
            v_obs = u - w + rr[k]  # the observer's known input (18)
            kn = float(s.drift.slope(p.K_N, t)) if s.drift.active else p.K_N
            if bl is not None:
                follow = s.backlash.slope_up is None and s.backlash.slope_down is None
                op = s.backlash.operator(kn) if (s.drift.active and follow) else bl
                bl_state = op(v, bl_state)
                t_in = bl_state
            else:
                t_in = kn * v
            _fill(rec, k, t, s, th, om, y, e, u, w, v, t_in, xo, rate, rr[k])
            obs_in = np.array([v_obs, y])

            def rhs(tt, zz, t_in=t_in, e=e, obs_in=obs_in):
                dz = np.empty_like(zz)
                dz[0] = zz[1]
                dz[1] = p.dynamics(zz[0], zz[1], t_in, s.disturbance(tt))
                dz[2 : 2 + nk] = Ak @ zz[2 : 2 + nk] + Bk * e
                if no:
                    dz[2 + nk :] = 0.0 if foh else Ao @ zz[2 + nk :] + Bo @ obs_in
                return dz

            sol = solve_ivp(rhs, (t, t + dt), z, method="DOP853", rtol=rtol, atol=atol)
            if not sol.success:
                raise NonFiniteError("reference", f"solve_ivp failed at t={t}: {sol.message}")
            z = sol.y[:, -1].copy()
            if foh:
                pending = (v_obs, y)
    traj = np.stack([rec[name] for name in SIGNALS], axis=-1)[None]
    metrics = LoopMetrics.from_arrays(rec["e_true"], rec["e"], rec["u"], rec["v"], dt)
    return SimulationResult._from_traj(t_grid, traj, metrics, [s], [L], batched=False)


def _observer_interval(Ao, Bo, xo, v_obs, y0, y1, dt, rtol, atol) -> np.ndarray:
    """The observer (18) over one sample with ``v_obs`` held and ``y`` linear from ``y0`` to ``y1``."""

    def rhs(tau, x):
        return Ao @ x + Bo @ np.array([v_obs, y0 + (y1 - y0) * tau / dt])

    sol = solve_ivp(rhs, (0.0, dt), xo, method="DOP853", rtol=rtol, atol=atol)
    if not sol.success:
        raise NonFiniteError("reference", f"solve_ivp failed: {sol.message}")
    return sol.y[:, -1]


def _fill(rec, k, t, s, th, om, y, e, u, w, v, t_in, xo, rate, r) -> None:
    yref = s.reference(t)
    rec["t"][k] = t
    rec["y_ref"][k] = yref
    rec["theta"][k] = th
    rec["omega"][k] = om
    rec["y_meas"][k] = y
    rec["e"][k] = e
    rec["e_true"][k] = yref - th
    rec["u"][k] = u
    rec["w_hat"][k] = w
    rec["v"][k] = v
    rec["torque"][k] = t_in
    rec["t_dist"][k] = s.disturbance(t)
    ydot, yhat, wm = (rate @ xo) if xo.size else (0.0, 0.0, 0.0)
    rec["ydot_hat"][k] = ydot
    rec["residual"][k] = r
    rec["y_hat"][k] = yhat
    rec["w_hat_modes"][k] = wm
