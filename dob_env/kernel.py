"""Batched numba step kernel of the sampled-data closed loop (25) + (32) + (33) + DOB.

This is the one simulator core: :func:`dob_env.simulation.simulate`, ``dob simulate`` and
the Gymnasium environments all advance the loop through :func:`step_kernel`. The physics
and control laws are not re-implemented here: the kernel compiles
:meth:`dob_env.plant.PendulumParams.dynamics_sin` (the formula of ``dynamics``),
:func:`dob_env.backlash.backlash_step`, the signal functions of :mod:`dob_env.scenarios`
and :func:`dob_env.scenarios.quantize` with numba and calls them; the feedback
linearization (32) enters as its gain ``feedback_linearization(pi/2, plant)`` times
:math:`\\sin y` (it is linear in :math:`\\sin y`; ``tests/test_kernel.py`` checks this).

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

Transcendentals
---------------
Per sample and env the loop needs :math:`\\sin y`, :math:`\\sin\\theta` at the four RK4
stages, :math:`y_{ref}` and :math:`T_{dist}` at three times. Instead of ~8 ``sin`` and 2
``exp`` calls, the kernel carries in its state

- :math:`(\\sin\\theta_k, \\cos\\theta_k)`, advanced with :func:`sincos_offset` (a short
  Taylor series of the small angle increment, ``sin``/``cos`` when it is not small); the
  RK4 stages and :math:`\\sin y` are offsets from it (:func:`sin_offset`);
- the unit phasor :math:`e^{i(\\omega_r t_k + \\varphi_r)}` of the reference and the
  phasor :math:`a e^{-\\sigma t_k} e^{i(\\omega t_k + \\varphi)}` of :math:`T_{dist}`
  (:func:`rotate`), advanced by the constant factors :math:`e^{i\\omega_r dt}` and
  :math:`e^{(-\\sigma + i\\omega) dt/2}` (columns of ``par``).

All of them are re-anchored to the exact values (``np.sin``, :func:`reference_signal`,
:func:`disturbance_torque`) at every sample ``k`` with ``k % ANCHOR_EVERY == 0``, so the
results depend on ``k`` only, not on how the samples are split into calls, and the drift
stays at a few ulp (``tests/test_kernel.py``).
"""

from __future__ import annotations

import collections
import hashlib
import inspect
import math
import os

import numba
import numpy as np

from dob_env.backlash import backlash_step
from dob_env.controller import feedback_linearization
from dob_env.plant import PendulumParams
from dob_env.scenarios import disturbance_torque, quantize, reference_signal

__all__ = [
    "ANCHOR_EVERY",
    "CHUNK",
    "OFFSET_MAX",
    "PARALLEL_MIN_ENVS",
    "PARAMS",
    "SIGNALS",
    "STATE",
    "THREADING_LAYER",
    "PlantView",
    "rotate",
    "sin_offset",
    "sincos_offset",
    "step_kernel",
]

#: Per-env constants, columns of ``par``. ``ref_rot_*`` is :math:`e^{i\omega_r dt}`,
#: ``dist_rot_*`` is :math:`e^{(-\sigma + i\omega) dt/2}`, ``fl_gain`` is
#: :math:`-mgl/\bar K_N` (``feedback_linearization(pi/2, plant)``).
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
    "ref_rot_re",
    "ref_rot_im",
    "dist_rot_re",
    "dist_rot_im",
    "fl_gain",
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
    P_RQR,
    P_RQI,
    P_DQR,
    P_DQI,
    P_FLG,
) = range(len(PARAMS))

#: Scalar state columns of ``state`` (followed by ``x_k``, ``x̂`` and the delay buffer).
#: ``step`` is the sample counter k (time ``k*dt``); ``diverged`` is 0/1 and
#: ``diverged_step`` the k at which it happened; ``n_samples``..``max_abs_e`` accumulate
#: the metrics over the samples taken (true tracking error, u, v, measured error).
#: ``sin_theta``..``dist_im`` are the carried transcendentals at sample k (module
#: docstring): :math:`\sin\theta_k`, :math:`\cos\theta_k`, the reference's unit phasor and
#: the :math:`T_{dist}` phasor.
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
    "sin_theta",
    "cos_theta",
    "ref_re",
    "ref_im",
    "dist_re",
    "dist_im",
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
    S_SIN,
    S_COS,
    S_RRE,
    S_RIM,
    S_DRE,
    S_DIM,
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
#: The carried sines, cosines and phasors are recomputed exactly at every sample k with
#: ``k % ANCHOR_EVERY == 0`` (a multiple of the residual env's 10 samples per step).
ANCHOR_EVERY = 20
#: :func:`sin_offset` / :func:`sincos_offset` use their Taylor series for
#: ``|delta| <= OFFSET_MAX`` (truncation below 1e-19) and ``np.sin``/``np.cos`` above.
OFFSET_MAX = 1.0 / 32.0

HALF_PI = 0.5 * math.pi

#: Stand-in for :class:`~dob_env.plant.PendulumParams` inside numba code: the same fields
#: plus the derived ``J`` and ``mgl`` (computed by the dataclass's own properties).
PlantView = collections.namedtuple(
    "PlantView", ["m", "l", "b", "k", "g", "K_N", "K_N_nominal", "r_K", "J", "mgl"]
)

_DEPENDENCIES = (
    PendulumParams.dynamics_sin,
    backlash_step,
    feedback_linearization,
    reference_signal,
    disturbance_torque,
    quantize,
)

_JIT = {"cache": True, "error_model": "numpy"}
_dynamics = numba.njit(**_JIT)(PendulumParams.dynamics_sin)
_backlash = numba.njit(**_JIT)(backlash_step)
_reference = numba.njit(**_JIT)(reference_signal)
_disturbance = numba.njit(**_JIT)(disturbance_torque)
_quantize = numba.njit(**_JIT)(quantize)

# Taylor coefficients of sin(d) - d = d^3 (S3 + d^2 (S5 + d^2 (S7 + d^2 S9))) and
# cos(d) - 1 = d^2 (C2 + d^2 (C4 + d^2 (C6 + d^2 C8))); for |d| <= 1/32 the first omitted
# terms are below 1e-24 and 3e-22.
_S3, _S5, _S7, _S9 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0
_C2, _C4, _C6, _C8 = -0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0


@numba.njit(**_JIT, inline="always")
def sin_offset(s, c, x, d):
    """:math:`\\sin(x + d)` from :math:`s = \\sin x`, :math:`c = \\cos x` and a small ``d``.

    :math:`\\sin(x+d) = s + (s(\\cos d - 1) + c \\sin d)` with the Taylor series of
    :math:`\\sin d` and :math:`\\cos d - 1` for ``|d| <= OFFSET_MAX``; otherwise
    ``np.sin(x + d)``.
    """
    if abs(d) <= OFFSET_MAX:
        d2 = d * d
        sd = d + d * d2 * (_S3 + d2 * (_S5 + d2 * (_S7 + d2 * _S9)))
        cm1 = d2 * (_C2 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
        return s + (s * cm1 + c * sd)
    return np.sin(x + d)


@numba.njit(**_JIT, inline="always")
def sincos_offset(s, c, x, d):
    """``(sin(x + d), cos(x + d))`` from ``s = sin x``, ``c = cos x`` (see :func:`sin_offset`)."""
    if abs(d) <= OFFSET_MAX:
        d2 = d * d
        sd = d + d * d2 * (_S3 + d2 * (_S5 + d2 * (_S7 + d2 * _S9)))
        cm1 = d2 * (_C2 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
        return s + (s * cm1 + c * sd), c + (c * cm1 - s * sd)
    return np.sin(x + d), np.cos(x + d)


@numba.njit(**_JIT, inline="always")
def rotate(re, im, qr, qi):
    """Complex product :math:`(re + i\\,im)(qr + i\\,qi)` as ``(real, imag)``."""
    return re * qr - im * qi, re * qi + im * qr


def _dependency_stamp() -> int:
    """Hash of the sources compiled into the kernel.

    numba's on-disk cache only watches the file defining the cached function; the kernel
    captures this stamp in its closure, which numba hashes into the cache key, so an edit
    to the plant, backlash, controller or signal code recompiles the kernel.
    """
    text = "\n".join(inspect.getsource(f) for f in _DEPENDENCIES)
    return int(hashlib.sha256(text.encode()).hexdigest()[:12], 16)


#: Rows of the per-chunk work space ``scratch[chunk]`` (see :func:`scratch_shape`).
(
    W_ACT,
    W_TH,
    W_OM,
    W_S0,
    W_C0,
    W_TIN,
    W_TD0,
    W_TDH,
    W_TD1,
    W_ZRE,
    W_E,
    W_VOBS,
    W_Y,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_T2,
    W_T3,
    W_T4,
    W_D,
    W_SD,
) = range(22)
W_X = 22


def scratch_shape(n_envs: int, n_ctrl: int, n_obs: int) -> tuple[int, int, int]:
    """Shape of the kernel's work space for ``n_envs`` loops: ``(chunks, rows, CHUNK)``."""
    return ((n_envs + CHUNK - 1) // CHUNK, W_X + n_ctrl + n_obs, CHUNK)


@numba.njit(**_JIT, inline="always")
def _plant(par, i):
    return PlantView(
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


def _make_kernel(parallel: bool, stamp: int, nk: int, no: int):
    flag = 1 if parallel else 0
    anchor = ANCHOR_EVERY

    @numba.njit(cache=True, parallel=parallel, nogil=True, error_model="numpy")
    def kernel(state, sig, par, Kd, Od, Co, residual, noise, traj, scratch):
        if stamp < 0 or flag < 0:  # pragma: no cover - never true; keys the cache
            return
        n_env = state.shape[0]
        nbuf = state.shape[1] - S_BASE - nk - no
        n_sub = noise.shape[1]
        n_sig = sig.shape[1]
        record = traj.shape[1] > 0
        xk0 = S_BASE
        xo0 = S_BASE + nk
        b0 = xo0 + no
        n_chunks = (n_env + CHUNK - 1) // CHUNK
        # Chunks of envs run in parallel. Inside a chunk each sample is done in phases
        # (control, the four RK4 stages, the state update), each a loop over the chunk's
        # envs: the short independent iterations keep many envs in flight at once, where
        # one long iteration per env would wait on its own dependency chain.
        for ch in numba.prange(n_chunks):
            lo = ch * CHUNK
            m = min(n_env, lo + CHUNK) - lo
            w = scratch[ch]
            act = w[W_ACT]
            wth = w[W_TH]
            wom = w[W_OM]
            ws0 = w[W_S0]
            wc0 = w[W_C0]
            wtin = w[W_TIN]
            wtd0 = w[W_TD0]
            wtdh = w[W_TDH]
            wtd1 = w[W_TD1]
            wk1 = w[W_K1]
            wk2 = w[W_K2]
            wk3 = w[W_K3]
            wk4 = w[W_K4]
            wt2 = w[W_T2]
            wt3 = w[W_T3]
            wt4 = w[W_T4]
            for j in range(n_sub):
                # --- phase 1: sensor, controller (33), observer readouts, control law (32),
                # actuator, signals and metrics of sample k; T_dist at the RK4 times
                for q in range(m):
                    i = lo + q
                    act[q] = 0.0
                    if state[i, S_DIV] != 0.0:
                        if record:
                            for c in range(n_sig):
                                traj[i, j, c] = sig[i, c]
                        continue
                    dt = par[i, P_DT]
                    r = residual[i]
                    kstep = state[i, S_STEP]
                    ik = int(kstep)
                    t = kstep * dt
                    th = state[i, S_TH]
                    om = state[i, S_OM]
                    # carried transcendentals at t_k (exact at the anchors)
                    if ik % anchor == 0:
                        s0 = np.sin(th)
                        c0 = np.cos(th)
                        rw = par[i, P_RW]
                        rp = par[i, P_RP]
                        ref_im = _reference(t, 1.0, rw, rp)
                        ref_re = _reference(t, 1.0, rw, rp + HALF_PI)
                        da = par[i, P_DA]
                        dw = par[i, P_DW]
                        ds = par[i, P_DS]
                        dp = par[i, P_DP]
                        td_im = _disturbance(t, da, dw, ds, dp)
                        td_re = _disturbance(t, da, dw, ds, dp + HALF_PI)
                        state[i, S_RRE] = ref_re
                        state[i, S_RIM] = ref_im
                        state[i, S_DRE] = td_re
                        state[i, S_DIM] = td_im
                    else:
                        s0 = state[i, S_SIN]
                        c0 = state[i, S_COS]
                        ref_im = state[i, S_RIM]
                        td_re = state[i, S_DRE]
                        td_im = state[i, S_DIM]
                    # sensor: delay (ring buffer, pre-filled with the initial angle),
                    # quantization, then additive noise
                    if nbuf > 0:
                        state[i, b0 + ik % nbuf] = th
                        th_seen = state[i, b0 + (ik - int(par[i, P_DELAY])) % nbuf]
                    else:
                        th_seen = th
                    y = _quantize(th_seen, par[i, P_QUANT]) + par[i, P_NOISE] * noise[i, j]
                    yref = par[i, P_RA] * ref_im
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
                    v = par[i, P_FLG] * sin_offset(s0, c0, th, y - th) + v_obs
                    # actuator: backlash N(v), or the linear slope K_N
                    if par[i, P_BL] != 0.0:
                        t_in = _backlash(
                            v,
                            state[i, S_BLS],
                            par[i, P_D1],
                            par[i, P_D2],
                            par[i, P_M1],
                            par[i, P_M2],
                        )
                    else:
                        t_in = par[i, P_KN] * v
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
                            for c in range(n_sig):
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
                    sig[i, G_TD] = td_im
                    sig[i, G_YD] = ydot_hat
                    sig[i, G_R] = r
                    if record:
                        for c in range(n_sig):
                            traj[i, j, c] = sig[i, c]
                    state[i, S_N] += 1.0
                    state[i, S_SE2] += e_true * e_true
                    state[i, S_SU2] += u * u
                    state[i, S_SV2] += v * v
                    state[i, S_SEM2] += e * e
                    if abs(e_true) > state[i, S_EMAX]:
                        state[i, S_EMAX] = abs(e_true)
                    # T_dist at t_k + dt/2 and t_k + dt (phasor rotations)
                    zh_re, zh_im = rotate(td_re, td_im, par[i, P_DQR], par[i, P_DQI])
                    z1_re, z1_im = rotate(zh_re, zh_im, par[i, P_DQR], par[i, P_DQI])
                    act[q] = 1.0
                    wth[q] = th
                    wom[q] = om
                    ws0[q] = s0
                    wc0[q] = c0
                    wtin[q] = t_in
                    wtd0[q] = td_im
                    wtdh[q] = zh_im
                    wtd1[q] = z1_im
                    w[W_ZRE, q] = z1_re
                    w[W_E, q] = e
                    w[W_VOBS, q] = v_obs
                    w[W_Y, q] = y
                # --- phases 2-5: the RK4 stages of (25) over [t_k, t_k + dt], T_in held
                for q in range(m):
                    if act[q] != 0.0:
                        i = lo + q
                        th = wth[q]
                        om = wom[q]
                        k1 = _dynamics(_plant(par, i), ws0[q], th, om, wtin[q], wtd0[q])
                        wk1[q] = k1
                        hh = 0.5 * par[i, P_DT]
                        wt2[q] = om + hh * k1
                        d = hh * om
                        w[W_D, q] = d
                        w[W_SD, q] = sin_offset(ws0[q], wc0[q], th, d)
                for q in range(m):
                    if act[q] != 0.0:
                        i = lo + q
                        th = wth[q]
                        d = w[W_D, q]
                        k2t = wt2[q]
                        k2 = _dynamics(_plant(par, i), w[W_SD, q], th + d, k2t, wtin[q], wtdh[q])
                        wk2[q] = k2
                        hh = 0.5 * par[i, P_DT]
                        wt3[q] = wom[q] + hh * k2
                        d = hh * k2t
                        w[W_D, q] = d
                        w[W_SD, q] = sin_offset(ws0[q], wc0[q], th, d)
                for q in range(m):
                    if act[q] != 0.0:
                        i = lo + q
                        th = wth[q]
                        d = w[W_D, q]
                        k3t = wt3[q]
                        k3 = _dynamics(_plant(par, i), w[W_SD, q], th + d, k3t, wtin[q], wtdh[q])
                        wk3[q] = k3
                        h = par[i, P_DT]
                        wt4[q] = wom[q] + h * k3
                        d = h * k3t
                        w[W_D, q] = d
                        w[W_SD, q] = sin_offset(ws0[q], wc0[q], th, d)
                for q in range(m):
                    if act[q] != 0.0:
                        i = lo + q
                        th = wth[q]
                        d = w[W_D, q]
                        wk4[q] = _dynamics(
                            _plant(par, i), w[W_SD, q], th + d, wt4[q], wtin[q], wtd1[q]
                        )
                # --- phase 6: new plant state, exact ZOH updates of controller and observer
                for q in range(m):
                    if act[q] == 0.0:
                        continue
                    i = lo + q
                    h = par[i, P_DT]
                    th = wth[q]
                    om = wom[q]
                    th_new = th + (h / 6.0) * (om + 2.0 * wt2[q] + 2.0 * wt3[q] + wt4[q])
                    om_new = om + (h / 6.0) * (wk1[q] + 2.0 * wk2[q] + 2.0 * wk3[q] + wk4[q])
                    ok = (
                        np.isfinite(th_new)
                        and np.isfinite(om_new)
                        and abs(th_new) <= par[i, P_THLIM]
                    )
                    e = w[W_E, q]
                    v_obs = w[W_VOBS, q]
                    y = w[W_Y, q]
                    for a in range(nk):
                        acc = Kd[i, a, nk] * e
                        for b in range(nk):
                            acc += Kd[i, a, b] * state[i, xk0 + b]
                        w[W_X + a, q] = acc
                        ok = ok and np.isfinite(acc)
                    for a in range(no):
                        acc = Od[i, a, no] * v_obs + Od[i, a, no + 1] * y
                        for b in range(no):
                            acc += Od[i, a, b] * state[i, xo0 + b]
                        w[W_X + nk + a, q] = acc
                        ok = ok and np.isfinite(acc)
                    if not ok:
                        # freeze at t_k: the last good state and its signals stay in place
                        state[i, S_DIV] = 1.0
                        state[i, S_DIVK] = state[i, S_STEP]
                        continue
                    s1, c1 = sincos_offset(ws0[q], wc0[q], th, th_new - th)
                    r_re, r_im = rotate(
                        state[i, S_RRE], state[i, S_RIM], par[i, P_RQR], par[i, P_RQI]
                    )
                    state[i, S_TH] = th_new
                    state[i, S_OM] = om_new
                    if par[i, P_BL] != 0.0:
                        state[i, S_BLS] = wtin[q]
                    for a in range(nk + no):
                        state[i, xk0 + a] = w[W_X + a, q]
                    state[i, S_STEP] += 1.0
                    state[i, S_SIN] = s1
                    state[i, S_COS] = c1
                    state[i, S_RRE] = r_re
                    state[i, S_RIM] = r_im
                    state[i, S_DRE] = w[W_ZRE, q]
                    state[i, S_DIM] = wtd1[q]

    return kernel


_STAMP = _dependency_stamp()
_KERNELS: dict[tuple[bool, int, int], object] = {}


def _kernel(parallel: bool, nk: int, no: int):
    """The kernel compiled for controller order ``nk`` and observer order ``no``.

    The orders are compile-time constants, so the matrix-vector products are unrolled;
    each combination is compiled once (and cached on disk by numba).
    """
    key = (parallel, nk, no)
    kern = _KERNELS.get(key)
    if kern is None:
        kern = _KERNELS[key] = _make_kernel(parallel, _STAMP, nk, no)
    return kern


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
    kern = _kernel(state.shape[0] >= PARALLEL_MIN_ENVS, Kd.shape[1] - 1, Od.shape[1])
    kern(state, sig, par, Kd, Od, Co, residual, noise, traj, scratch)
