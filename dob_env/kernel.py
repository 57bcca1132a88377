"""Batched numba step kernel of the sampled-data closed loop (25) + (32) + (33) + DOB.

This is the one simulator core: :func:`dob_env.simulation.simulate`, ``dob simulate`` and
the Gymnasium environments all advance the loop through :func:`step_kernel`. The physics
and control laws are not re-implemented here: the kernel compiles
:meth:`dob_env.plant.PendulumParams.dynamics`, :func:`dob_env.backlash.backlash_step`,
:func:`dob_env.controller.feedback_linearization` and the signal functions of
:mod:`dob_env.scenarios` with numba and calls them.

Array layout (``N`` environments; column names in :data:`PARAMS`, :data:`STATE`,
:data:`SIGNALS`):

``par``     ``(N, len(PARAMS))``  per-env constants (plant, backlash, signals, sensor, dt).
``state``   ``(N, S)``            :data:`STATE` scalars, then the controller state
                                   ``x_k`` (``n_k``), the observer state ``x̂`` (``n_o``)
                                   and the delay ring buffer (``n_buf``).
``sig``     ``(N, len(SIGNALS))`` the signals of the latest sampling instant.
``Kd``      ``(N, n_k+1, n_k+1)`` discrete controller ``[[A_d, B_d], [C, D]]``.
``Od``      ``(N, n_o, n_o+2)``   discrete observer ``[A_d, B_d]``, inputs ``[u-ŵ+r, y]``.
``Co``      ``(N, 2, n_o)``       readouts: row 0 gives ŵ, row 1 the rate estimate ẏ̂.
"""

from __future__ import annotations

import collections
import hashlib
import inspect
import os

import numba
import numpy as np

from dob_env.backlash import backlash_step
from dob_env.controller import feedback_linearization
from dob_env.plant import PendulumParams
from dob_env.scenarios import disturbance_torque, quantize, reference_signal

__all__ = [
    "CHUNK",
    "PARALLEL_MIN_ENVS",
    "PARAMS",
    "SIGNALS",
    "STATE",
    "THREADING_LAYER",
    "PlantView",
    "step_kernel",
]

#: Per-env constants, columns of ``par``.
PARAMS = (
    "m",
    "l",
    "b",
    "k",
    "g",
    "K_N",
    "K_N_nominal",
    "r_K",
    "J",
    "mgl",
    "backlash",
    "delta1",
    "delta2",
    "slope_up",
    "slope_down",
    "ref_amplitude",
    "ref_omega",
    "ref_phase",
    "dist_amplitude",
    "dist_omega",
    "dist_decay",
    "dist_phase",
    "noise_std",
    "quantization",
    "delay_steps",
    "theta_limit",
    "dt",
)
(
    P_M,
    P_L,
    P_B,
    P_K,
    P_G,
    P_KN,
    P_KNN,
    P_RK,
    P_J,
    P_MGL,
    P_BL,
    P_D1,
    P_D2,
    P_M1,
    P_M2,
    P_RA,
    P_RW,
    P_RP,
    P_DA,
    P_DW,
    P_DS,
    P_DP,
    P_NOISE,
    P_QUANT,
    P_DELAY,
    P_THLIM,
    P_DT,
) = range(len(PARAMS))

#: Scalar state columns of ``state`` (followed by ``x_k``, ``x̂`` and the delay buffer).
#: ``step`` is the sample counter k (time ``k*dt``); ``diverged`` is 0/1 and
#: ``diverged_step`` the k at which it happened; ``n_samples``..``max_abs_e`` accumulate
#: the metrics over the samples taken (true tracking error, u, v, measured error).
STATE = (
    "step",
    "theta",
    "omega",
    "backlash_state",
    "diverged",
    "diverged_step",
    "n_samples",
    "sum_e2",
    "sum_u2",
    "sum_v2",
    "max_abs_e",
    "sum_e_meas2",
)
(
    S_STEP,
    S_TH,
    S_OM,
    S_BLS,
    S_DIV,
    S_DIVK,
    S_N,
    S_SE2,
    S_SU2,
    S_SV2,
    S_EMAX,
    S_SEM2,
) = range(len(STATE))
S_BASE = len(STATE)

#: Signals at a sampling instant t_k, columns of ``sig`` and of recorded trajectories.
#: ``e`` is the measured error ``y_ref - y_meas`` the controller uses, ``e_true`` the
#: tracking error ``y_ref - theta``; ``torque`` is the actuator output T_in held on
#: ``[t_k, t_k + dt)``; ``ydot_hat`` the observer's rate estimate (0 without DOB).
SIGNALS = (
    "t",
    "y_ref",
    "theta",
    "omega",
    "y_meas",
    "e",
    "e_true",
    "u",
    "w_hat",
    "v",
    "torque",
    "t_dist",
    "ydot_hat",
    "residual",
)
(
    G_T,
    G_YREF,
    G_TH,
    G_OM,
    G_Y,
    G_E,
    G_ET,
    G_U,
    G_W,
    G_V,
    G_TIN,
    G_TD,
    G_YD,
    G_R,
) = range(len(SIGNALS))

#: numba threading layer for the parallel kernel unless ``NUMBA_THREADING_LAYER`` is set.
#: On a shared machine OpenMP's fork/join waits for a descheduled worker for whole time
#: slices (measured: 1.9 M substeps/s at 1024 loops versus 6.9 M with "workqueue"), and
#: torch in the same process brings its own OpenMP pool.
THREADING_LAYER = "workqueue"
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = THREADING_LAYER

#: Batches at least this large use the ``parallel=True`` kernel.
PARALLEL_MIN_ENVS = 64
#: Envs per parallel work item (the env loop inside a chunk is innermost).
CHUNK = 32

#: Stand-in for :class:`~dob_env.plant.PendulumParams` inside numba code: the same fields
#: plus the derived ``J`` and ``mgl`` (computed by the dataclass's own properties).
PlantView = collections.namedtuple(
    "PlantView", ["m", "l", "b", "k", "g", "K_N", "K_N_nominal", "r_K", "J", "mgl"]
)

_DEPENDENCIES = (
    PendulumParams.dynamics,
    backlash_step,
    feedback_linearization,
    reference_signal,
    disturbance_torque,
    quantize,
)

_dynamics = numba.njit(cache=True, error_model="numpy")(PendulumParams.dynamics)
_backlash = numba.njit(cache=True, error_model="numpy")(backlash_step)
_feedback_lin = numba.njit(cache=True, error_model="numpy")(feedback_linearization)
_reference = numba.njit(cache=True, error_model="numpy")(reference_signal)
_disturbance = numba.njit(cache=True, error_model="numpy")(disturbance_torque)
_quantize = numba.njit(cache=True, error_model="numpy")(quantize)


def _dependency_stamp() -> int:
    """Hash of the sources compiled into the kernel.

    numba's on-disk cache only watches the file defining the cached function; the kernel
    captures this stamp in its closure, which numba hashes into the cache key, so an edit
    to the plant, backlash, controller or signal code recompiles the kernel.
    """
    text = "\n".join(inspect.getsource(f) for f in _DEPENDENCIES)
    return int(hashlib.sha256(text.encode()).hexdigest()[:12], 16)


def _make_kernel(parallel: bool, stamp: int):
    flag = 1 if parallel else 0

    @numba.njit(cache=True, parallel=parallel, nogil=True, error_model="numpy")
    def kernel(state, sig, par, Kd, Od, Co, residual, noise, traj, scratch):
        if stamp < 0 or flag < 0:  # pragma: no cover - never true; keys the cache
            return
        n_env = state.shape[0]
        nk = Kd.shape[1] - 1
        no = Od.shape[1]
        nbuf = state.shape[1] - S_BASE - nk - no
        n_sub = noise.shape[1]
        record = traj.shape[1] > 0
        xk0 = S_BASE
        xo0 = S_BASE + nk
        b0 = xo0 + no
        n_chunks = (n_env + CHUNK - 1) // CHUNK
        # Chunks of envs run in parallel; inside a chunk the env loop is innermost so
        # that the CPU overlaps the independent per-env dependency chains.
        for ch in numba.prange(n_chunks):
            lo = ch * CHUNK
            hi = min(n_env, lo + CHUNK)
            for j in range(n_sub):
                for i in range(lo, hi):
                    pv = PlantView(
                        par[i, P_M],
                        par[i, P_L],
                        par[i, P_B],
                        par[i, P_K],
                        par[i, P_G],
                        par[i, P_KN],
                        par[i, P_KNN],
                        par[i, P_RK],
                        par[i, P_J],
                        par[i, P_MGL],
                    )
                    bl_on = par[i, P_BL] != 0.0
                    d1 = par[i, P_D1]
                    d2 = par[i, P_D2]
                    m1 = par[i, P_M1]
                    m2 = par[i, P_M2]
                    ra = par[i, P_RA]
                    rw = par[i, P_RW]
                    rp = par[i, P_RP]
                    da = par[i, P_DA]
                    dw = par[i, P_DW]
                    ds = par[i, P_DS]
                    dp = par[i, P_DP]
                    nstd = par[i, P_NOISE]
                    qstep = par[i, P_QUANT]
                    delay = int(par[i, P_DELAY])
                    thlim = par[i, P_THLIM]
                    dt = par[i, P_DT]
                    r = residual[i]
                    if state[i, S_DIV] != 0.0:
                        if record:
                            for c in range(sig.shape[1]):
                                traj[i, j, c] = sig[i, c]
                        continue
                    kstep = state[i, S_STEP]
                    t = kstep * dt
                    th = state[i, S_TH]
                    om = state[i, S_OM]
                    # --- sensor: delay (ring buffer, pre-filled with the initial angle),
                    # quantization, then additive noise
                    if nbuf > 0:
                        ik = int(kstep)
                        state[i, b0 + ik % nbuf] = th
                        th_seen = state[i, b0 + (ik - delay) % nbuf]
                    else:
                        th_seen = th
                    y = _quantize(th_seen, qstep) + nstd * noise[i, j]
                    # --- controller (33), observer readouts, control law (32)
                    yref = _reference(t, ra, rw, rp)
                    e = yref - y
                    e_true = yref - th
                    u = Kd[i, nk, nk] * e
                    for a in range(nk):
                        u += Kd[i, nk, a] * state[i, xk0 + a]
                    w_hat = 0.0
                    ydot_hat = 0.0
                    for a in range(no):
                        w_hat += Co[i, 0, a] * state[i, xo0 + a]
                        ydot_hat += Co[i, 1, a] * state[i, xo0 + a]
                    v_obs = u - w_hat + r
                    v = _feedback_lin(y, pv) + v_obs
                    # --- actuator: backlash N(v), or the linear slope K_N
                    if bl_on:
                        t_in = _backlash(v, state[i, S_BLS], d1, d2, m1, m2)
                    else:
                        t_in = pv.K_N * v
                    # T_dist at the end of a committed step is T_dist at the next sample (the
                    # same expression: (k + 1) * dt == k' * dt exactly), so it is reused.
                    td0 = scratch[i, nk + no] if j > 0 else _disturbance(t, da, dw, ds, dp)
                    if not (
                        np.isfinite(u)
                        and np.isfinite(w_hat)
                        and np.isfinite(v)
                        and np.isfinite(t_in)
                        and np.isfinite(y)
                        and np.isfinite(ydot_hat)
                    ):
                        state[i, S_DIV] = 1.0
                        state[i, S_DIVK] = kstep
                        if record:
                            for c in range(sig.shape[1]):
                                traj[i, j, c] = sig[i, c]
                        continue
                    sig[i, G_T] = t
                    sig[i, G_YREF] = yref
                    sig[i, G_TH] = th
                    sig[i, G_OM] = om
                    sig[i, G_Y] = y
                    sig[i, G_E] = e
                    sig[i, G_ET] = e_true
                    sig[i, G_U] = u
                    sig[i, G_W] = w_hat
                    sig[i, G_V] = v
                    sig[i, G_TIN] = t_in
                    sig[i, G_TD] = td0
                    sig[i, G_YD] = ydot_hat
                    sig[i, G_R] = r
                    if record:
                        for c in range(sig.shape[1]):
                            traj[i, j, c] = sig[i, c]
                    state[i, S_N] += 1.0
                    state[i, S_SE2] += e_true * e_true
                    state[i, S_SU2] += u * u
                    state[i, S_SV2] += v * v
                    state[i, S_SEM2] += e * e
                    if abs(e_true) > state[i, S_EMAX]:
                        state[i, S_EMAX] = abs(e_true)
                    # --- plant (25): RK4 over [t_k, t_k + dt] with T_in held
                    tdh = _disturbance((kstep + 0.5) * dt, da, dw, ds, dp)
                    td1 = _disturbance((kstep + 1.0) * dt, da, dw, ds, dp)
                    h = dt
                    k1t = om
                    k1w = _dynamics(pv, th, om, t_in, td0)
                    k2t = om + 0.5 * h * k1w
                    k2w = _dynamics(pv, th + 0.5 * h * k1t, k2t, t_in, tdh)
                    k3t = om + 0.5 * h * k2w
                    k3w = _dynamics(pv, th + 0.5 * h * k2t, k3t, t_in, tdh)
                    k4t = om + h * k3w
                    k4w = _dynamics(pv, th + h * k3t, k4t, t_in, td1)
                    th_new = th + (h / 6.0) * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
                    om_new = om + (h / 6.0) * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
                    # --- exact ZOH updates of the controller and the observer
                    ok = np.isfinite(th_new) and np.isfinite(om_new) and abs(th_new) <= thlim
                    for a in range(nk):
                        acc = Kd[i, a, nk] * e
                        for b in range(nk):
                            acc += Kd[i, a, b] * state[i, xk0 + b]
                        scratch[i, a] = acc
                        ok = ok and np.isfinite(acc)
                    for a in range(no):
                        acc = Od[i, a, no] * v_obs + Od[i, a, no + 1] * y
                        for b in range(no):
                            acc += Od[i, a, b] * state[i, xo0 + b]
                        scratch[i, nk + a] = acc
                        ok = ok and np.isfinite(acc)
                    if not ok:
                        # freeze at t_k: the last good state and its signals stay in place
                        state[i, S_DIV] = 1.0
                        state[i, S_DIVK] = kstep
                        continue
                    state[i, S_TH] = th_new
                    state[i, S_OM] = om_new
                    state[i, S_BLS] = t_in if bl_on else state[i, S_BLS]
                    for a in range(nk + no):
                        state[i, xk0 + a] = scratch[i, a]
                    state[i, S_STEP] = kstep + 1.0
                    scratch[i, nk + no] = td1

    return kernel


_STAMP = _dependency_stamp()
_serial_kernel = _make_kernel(False, _STAMP)
_parallel_kernel = _make_kernel(True, _STAMP)


def step_kernel(state, sig, par, Kd, Od, Co, residual, noise, traj, scratch) -> None:
    """Advance ``N`` closed loops by ``noise.shape[1]`` samples of ``dt``, in place.

    Parameters
    ----------
    state : ndarray, shape (N, S)
        Loop state (layout in the module docstring); updated in place.
    sig : ndarray, shape (N, len(SIGNALS))
        Overwritten with the signals of the last sampling instant processed.
    par : ndarray, shape (N, len(PARAMS))
        Per-env constants.
    Kd, Od, Co : ndarray
        Discrete controller, discrete observer and observer readouts (module docstring).
    residual : ndarray, shape (N,)
        Residual torque r added to ``v`` and to the observer input, held over the call.
    noise : ndarray, shape (N, n_substeps)
        Standard-normal draws, scaled by ``par[:, noise_std]``; its width sets the number
        of samples advanced.
    traj : ndarray, shape (N, n_substeps, len(SIGNALS)) or (N, 0, len(SIGNALS))
        Filled with the signals of every sample when its second axis is not empty.
    scratch : ndarray, shape (N, n_k + n_o + 1)
        Work space.

    Notes
    -----
    Per sample ``t_k = k dt`` and env: measure :math:`y_k`; :math:`e_k = y_{ref}(t_k) - y_k`;
    :math:`u_k = C_k x_k + D_k e_k`; :math:`\\hat w_k = \\tilde C_w \\hat x_k`;
    :math:`v_k = -mgl\\sin(y_k)/\\bar K_N + u_k - \\hat w_k + r` (32); :math:`T_{in} = N(v_k)`
    or :math:`K_N v_k`; RK4 of (25) over one ``dt`` with :math:`T_{in}` held and
    :math:`T_{dist}` at the stage times; then :math:`x_{k+1} = A_d x_k + B_d e_k` and
    :math:`\\hat x_{k+1} = A_{d} \\hat x_k + B_{d} [u_k - \\hat w_k + r, y_k]`.
    If the new angle leaves ``theta_limit`` or any value is non-finite, the env is flagged
    diverged and frozen at its last good state (no NaN is written).
    """
    kern = _parallel_kernel if state.shape[0] >= PARALLEL_MIN_ENVS else _serial_kernel
    kern(state, sig, par, Kd, Od, Co, residual, noise, traj, scratch)
