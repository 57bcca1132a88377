"""Batched numba step kernel of the sampled-data closed loop (25) + (32) + (33) + DOB.

This is the one simulator core: :func:`dob_env.sim.simulation.simulate`, ``dob simulate`` and
the Gymnasium environments all advance the loop through :func:`step_kernel`. The physics
and control laws are not re-implemented here: the kernel compiles
:meth:`dob_env.model.plant.PendulumParams.dynamics_sin` (the formula of ``dynamics``),
:func:`dob_env.model.backlash.backlash_step` and the signal functions of
:mod:`dob_env.model.signals` (reference, disturbance torque, encoder quantization) with numba
and calls them; the feedback
linearization (32) enters as its gain ``feedback_linearization(pi/2, plant)`` times
:math:`\\sin y` (it is linear in :math:`\\sin y`; ``tests/test_kernel.py`` checks this), and
the whole law (32) is the sum :func:`dob_env.model.controller.control_law` evaluates (the
tests compare the kernel's recorded ``v`` with it).

Array layout
------------
Env-major ("structure of arrays"): every per-env quantity is a row with one column per
env, so that the loops over envs read and write contiguous memory and compile to SIMD
code. ``M >= N`` is the padded row length (:func:`padded_width`); column names in
:data:`PARAMS`, :data:`STATE`, :data:`SIGNALS`, :data:`WORK`:

======  ==========  ==============================================================
array   shape       holds
======  ==========  ==============================================================
``X``   ``(S, M)``  :data:`STATE` rows, then the controller state ``x_k`` (``n_k``
                    rows), the observer state ``x̂`` (``n_o``) and the delay ring
                    buffer (``n_buf``).
``SG``  ``(G, M)``  the :data:`SIGNALS` of the latest sampling instant.
``C``   ``(R, M)``  per-env constants: :data:`PARAMS`, the discrete controller
                    ``[[A_d, B_d], [C, D]]``, the discrete observer ``[A_d, B_d]``
                    (inputs ``[u-ŵ+r, y]``) and its readouts (ŵ, the rate estimate ẏ̂),
                    each row-major (:func:`const_rows`).
``T``   flat        work space (:data:`WORK` rows per chunk), ``XN`` the new
                    controller and observer states (:func:`work_sizes`).
======  ==========  ==============================================================

:class:`dob_env.sim.simulation.ClosedLoop` and :class:`~dob_env.sim.simulation.LoopState` own
these arrays and show them as ``(N, ...)`` views (``state.x``, ``state.sig``,
``loop.par``, ``loop.Kd``, ``loop.Od``, ``loop.Co``).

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

Compilation and threads
-----------------------
One serial ``nogil`` kernel per (controller order, observer order, chunk size), compiled
on first use and cached on disk. Batches of at least :data:`PARALLEL_MIN_ENVS` envs can be
split over :data:`THREADS` Python threads (:func:`run_kernel`); every env's numbers are the
same however the batch is split.
"""

from __future__ import annotations

import collections
import hashlib
import inspect
import itertools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
from numba import types
from numba.extending import intrinsic

from dob_env.errors import ConfigError
from dob_env.model.backlash import backlash_step
from dob_env.model.controller import feedback_linearization
from dob_env.model.plant import PendulumParams
from dob_env.model.signals import disturbance_torque, quantize, reference_signal

__all__ = [
    "ANCHOR_EVERY",
    "CHUNK",
    "EXO_ROWS",
    "N_READOUTS",
    "OFFSET_MAX",
    "PARALLEL_MIN_ENVS",
    "PARAMS",
    "PARAM_INDEX",
    "PIECES_PER_THREAD",
    "SIGNALS",
    "SIGNAL_INDEX",
    "STATE",
    "STATE_INDEX",
    "THREADS",
    "WORK",
    "WORK_INDEX",
    "PlantView",
    "chunk_size",
    "compiled_kernel",
    "const_rows",
    "feedthrough_row",
    "no_tables",
    "padded_width",
    "rotate",
    "run_kernel",
    "sin_offset",
    "sincos_offset",
    "step_kernel",
    "t_signal_row",
    "t_state_row",
    "work_sizes",
    "work_slots",
]


def _index(names: tuple[str, ...]) -> dict[str, int]:
    """``{name: position}`` of a layout tuple; the names must be distinct.

    The ``P_*``, ``S_*``, ``G_*`` and ``W_*`` constants are looked up by name here, so that
    adding or moving a name cannot shift another constant silently.
    """
    index = {name: i for i, name in enumerate(names)}
    if len(index) != len(names):
        raise ValueError(f"duplicate names in {names}")
    return index


#: Per-env constants, columns of ``par``. ``ref_rot_*`` is :math:`e^{i\omega_r dt}`,
#: ``dist_rot_*`` is :math:`e^{(-\sigma + i\omega) dt/2}`, ``fl_gain`` is
#: :math:`-mgl/\bar K_N` (``feedback_linearization(pi/2, plant)``). ``ff_*`` are the
#: reference feedforward of :class:`dob_env.model.feedforward.ReferenceFeedforward` in phasor form
#: (:meth:`~dob_env.model.feedforward.ReferenceFeedforward.kernel_coefficients`; all 0 without
#: one), ``residual_limit`` the bound on the total residual :math:`|r_{ff} + r|` (inf: none),
#: ``ff_shift_known`` 1 if the observer's known input includes the feedforward's backlash-
#: inverse shift (the shipped ``two-dof``), 0 if the inverse counts as part of the actuator
#: (:attr:`dob_env.model.feedforward.ReferenceFeedforward.shift_known`). ``exo_table`` is 1
#: for an env whose signals come from the per-sample tables ``EX``/``TD`` (a scenario that
#: is not sine-only, :mod:`dob_env.sim.exogenous`; its phasor amplitudes are then 0), and
#: ``slopes_drift`` 1 if its backlash slopes follow a drifting :math:`K_N`;
#: ``sensor_bias`` the constant measurement offset; ``residual_known`` 1 if the observer's
#: known input includes the residual r (the default: the DOB does not reject the correction),
#: 0 if the correction reaches the plant outside it, so that the DOB rejects it like a
#: disturbance at its internal model's modes and the correction acts through :math:`1-Q`.
#: ``ref_lag_*`` are the controller's estimate :math:`\hat d` of its sensor's latency
#: [samples] and :math:`(\cos \omega_r \hat d\,dt, \sin \omega_r \hat d\,dt)`: the
#: controller compares the measurement with the reference delayed by :math:`\hat d`,
#: :math:`e = y_{ref}(t - \hat d\,dt) - y_{meas}` (the carried phasor rotated back, the
#: table read :math:`\hat d` samples back); 0, 1, 0 (the default) is :math:`y_{ref}(t)`.
#: The true tracking error ``e_true`` is always :math:`y_{ref}(t) - \theta(t)`.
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
    "ff_sin",
    "ff_cos",
    "ff_delta1",
    "ff_delta2",
    "ff_rot_re",
    "ff_rot_im",
    "residual_limit",
    "ff_shift_known",
    "exo_table",
    "slopes_drift",
    "sensor_bias",
    "residual_known",
    "ref_lag_steps",
    "ref_lag_cos",
    "ref_lag_sin",
)
#: Index of each name of :data:`PARAMS`: its column of ``par`` (row of ``C``).
PARAM_INDEX = _index(PARAMS)
P_M = PARAM_INDEX["m"]
P_L = PARAM_INDEX["l"]
P_B = PARAM_INDEX["b"]
P_K = PARAM_INDEX["k"]
P_G = PARAM_INDEX["g"]
P_KN = PARAM_INDEX["K_N"]
P_KNN = PARAM_INDEX["K_N_nominal"]
P_RK = PARAM_INDEX["r_K"]
P_J = PARAM_INDEX["J"]
P_MGL = PARAM_INDEX["mgl"]
P_BL = PARAM_INDEX["backlash"]
P_D1 = PARAM_INDEX["delta1"]
P_D2 = PARAM_INDEX["delta2"]
P_M1 = PARAM_INDEX["slope_up"]
P_M2 = PARAM_INDEX["slope_down"]
P_RA = PARAM_INDEX["ref_amplitude"]
P_RW = PARAM_INDEX["ref_omega"]
P_RP = PARAM_INDEX["ref_phase"]
P_DA = PARAM_INDEX["dist_amplitude"]
P_DW = PARAM_INDEX["dist_omega"]
P_DS = PARAM_INDEX["dist_decay"]
P_DP = PARAM_INDEX["dist_phase"]
P_NOISE = PARAM_INDEX["noise_std"]
P_QUANT = PARAM_INDEX["quantization"]
P_DELAY = PARAM_INDEX["delay_steps"]
P_THLIM = PARAM_INDEX["theta_limit"]
P_DT = PARAM_INDEX["dt"]
P_RQR = PARAM_INDEX["ref_rot_re"]
P_RQI = PARAM_INDEX["ref_rot_im"]
P_DQR = PARAM_INDEX["dist_rot_re"]
P_DQI = PARAM_INDEX["dist_rot_im"]
P_FLG = PARAM_INDEX["fl_gain"]
P_FFS = PARAM_INDEX["ff_sin"]
P_FFC = PARAM_INDEX["ff_cos"]
P_FFD1 = PARAM_INDEX["ff_delta1"]
P_FFD2 = PARAM_INDEX["ff_delta2"]
P_FFQR = PARAM_INDEX["ff_rot_re"]
P_FFQI = PARAM_INDEX["ff_rot_im"]
P_RLIM = PARAM_INDEX["residual_limit"]
P_FFSK = PARAM_INDEX["ff_shift_known"]
P_TAB = PARAM_INDEX["exo_table"]
P_SLD = PARAM_INDEX["slopes_drift"]
P_BIAS = PARAM_INDEX["sensor_bias"]
P_RKN = PARAM_INDEX["residual_known"]
P_LAGK = PARAM_INDEX["ref_lag_steps"]
P_LAGC = PARAM_INDEX["ref_lag_cos"]
P_LAGS = PARAM_INDEX["ref_lag_sin"]

#: Scalar state columns of ``state`` (followed by ``x_k``, ``x̂`` and the delay buffer).
#: ``step`` is the sample counter k (time ``k*dt``); ``diverged`` is 0/1 and
#: ``diverged_step`` the k at which it happened; ``n_samples``..``max_abs_e`` accumulate
#: the metrics over the samples taken (true tracking error, u, v, measured error).
#: ``sin_theta``..``dist_im`` are the carried transcendentals at sample k (module
#: docstring): :math:`\sin\theta_k`, :math:`\cos\theta_k`, the reference's unit phasor and
#: the :math:`T_{dist}` phasor. ``n_at_bound`` counts the samples whose total residual
#: reached ``residual_limit``.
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
    "n_at_bound",
)
#: Index of each name of :data:`STATE`: its row of ``X``.
STATE_INDEX = _index(STATE)
S_STEP = STATE_INDEX["step"]
S_TH = STATE_INDEX["theta"]
S_OM = STATE_INDEX["omega"]
S_BLS = STATE_INDEX["backlash_state"]
S_DIV = STATE_INDEX["diverged"]
S_DIVK = STATE_INDEX["diverged_step"]
S_N = STATE_INDEX["n_samples"]
S_SE2 = STATE_INDEX["sum_e2"]
S_SU2 = STATE_INDEX["sum_u2"]
S_SV2 = STATE_INDEX["sum_v2"]
S_EMAX = STATE_INDEX["max_abs_e"]
S_SEM2 = STATE_INDEX["sum_e_meas2"]
S_SIN = STATE_INDEX["sin_theta"]
S_COS = STATE_INDEX["cos_theta"]
S_RRE = STATE_INDEX["ref_re"]
S_RIM = STATE_INDEX["ref_im"]
S_DRE = STATE_INDEX["dist_re"]
S_DIM = STATE_INDEX["dist_im"]
S_NBND = STATE_INDEX["n_at_bound"]
S_BASE = len(STATE)

#: Observer readouts (rows of ``Co``): ŵ, the rate estimate ẏ̂, the predicted output ŷ
#: and the resonant modes' part of ŵ (:meth:`dob_env.model.observer.AugmentedSystem.readouts`).
N_READOUTS = 4

#: Signals at a sampling instant t_k, columns of ``sig`` and of recorded trajectories.
#: ``e`` is the measured error ``y_ref - y_meas`` the controller uses, ``e_true`` the
#: tracking error ``y_ref - theta``; ``torque`` is the actuator output T_in held on
#: ``[t_k, t_k + dt)``; ``ydot_hat`` the observer's rate estimate, ``y_hat`` its predicted
#: output (the innovation is ``y_meas - y_hat``) and ``w_hat_modes`` the resonant modes'
#: part of ŵ (all 0 without DOB); ``residual`` the total residual (feedforward + r).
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
    "y_hat",
    "w_hat_modes",
    "ydot_ref",
    "yddot_ref",
)
#: Index of each name of :data:`SIGNALS`: its column of ``sig`` (row of ``SG``).
SIGNAL_INDEX = _index(SIGNALS)
G_T = SIGNAL_INDEX["t"]
G_YREF = SIGNAL_INDEX["y_ref"]
G_TH = SIGNAL_INDEX["theta"]
G_OM = SIGNAL_INDEX["omega"]
G_Y = SIGNAL_INDEX["y_meas"]
G_E = SIGNAL_INDEX["e"]
G_ET = SIGNAL_INDEX["e_true"]
G_U = SIGNAL_INDEX["u"]
G_W = SIGNAL_INDEX["w_hat"]
G_V = SIGNAL_INDEX["v"]
G_TIN = SIGNAL_INDEX["torque"]
G_TD = SIGNAL_INDEX["t_dist"]
G_YD = SIGNAL_INDEX["ydot_hat"]
G_R = SIGNAL_INDEX["residual"]
G_YH = SIGNAL_INDEX["y_hat"]
G_WM = SIGNAL_INDEX["w_hat_modes"]
G_YDR = SIGNAL_INDEX["ydot_ref"]
G_YDDR = SIGNAL_INDEX["yddot_ref"]

#: Batches at least this large are split over :data:`THREADS` threads (if more than one).
#: Each thread runs the GIL-free (``nogil``) kernel on its share of the chunks rather than
#: numba's ``parallel=True`` code for the same loops, which was slower per thread, and a
#: thread that a shared machine deschedules only delays the pieces it took
#: (``benchmarks/bench_envs.py`` and ``bench_simulation.py`` time the splits).
PARALLEL_MIN_ENVS = 64
#: Kernel threads for large batches (environment variable ``DOB_ENV_THREADS``, default
#: 1). Work-space slots are allocated for this many, so set it before building a
#: ClosedLoop. More threads help only with idle cores: on a shared machine whose cores are
#: busy each thread runs slower (``benchmarks/bench_envs.py`` measures 1 and 2 threads).


def _threads_from_env() -> int:
    text = os.environ.get("DOB_ENV_THREADS", "1")
    if not text.strip().isdigit() or int(text) < 1:
        raise ConfigError("DOB_ENV_THREADS", f"expected an integer >= 1, got {text!r}")
    return int(text)


THREADS = _threads_from_env()
#: Pieces of work per thread (threads take the next piece when they finish one).
PIECES_PER_THREAD = 4
#: Envs per chunk (the unit of the SIMD loops, :func:`chunk_size`): the work space of a
#: chunk stays in L1 at 32; larger chunks gave no gain (``benchmarks/bench_simulation.py``
#: times the batched kernel).
CHUNK = 32
#: The carried sines, cosines and phasors are recomputed exactly at every sample k with
#: ``k % ANCHOR_EVERY == 0`` (a multiple of the residual env's 10 samples per step). Over
#: 1 s of Case I/II the recurrence stays within 6e-15 of ``disturbance_torque`` with 20,
#: 50 or 100 (the function's own rounding of its argument dominates); each anchor costs
#: about six ``sin``/``exp`` calls per env.
ANCHOR_EVERY = 100
#: :func:`sin_offset` / :func:`sincos_offset` use their Taylor series for
#: ``|delta| <= OFFSET_MAX`` (truncation below 1e-19) and ``np.sin``/``np.cos`` above.
OFFSET_MAX = 1.0 / 32.0

HALF_PI = 0.5 * math.pi

#: Stand-in for :class:`~dob_env.model.plant.PendulumParams` inside numba code: the same fields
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


def _dependency_stamp() -> int:
    """Hash of the sources compiled into the kernel.

    numba's on-disk cache only watches the file defining the cached function; the kernel
    captures this stamp in its closure, which numba hashes into the cache key, so an edit
    to the plant, backlash, controller or signal code recompiles the kernel.
    """
    text = "\n".join(inspect.getsource(f) for f in _DEPENDENCIES)
    return int(hashlib.sha256(text.encode()).hexdigest()[:12], 16)


#: Per-sample work rows of ``T`` (:func:`work_sizes`); after them ``T`` holds a copy
#: of the :data:`STATE` rows with ``x_k`` and ``x̂`` (from row :func:`t_state_row`) and
#: of the :data:`SIGNALS` (from :func:`t_signal_row`) for the duration of a call.
WORK = (
    "active",
    "y",
    "e",
    "e_true",
    "y_ref",
    "u",
    "w_hat",
    "ydot_hat",
    "v_obs",
    "v",
    "t_in",
    "td0",
    "td_half",
    "td1",
    "z1_re",
    "ok",
    "sin_a",
    "flag",
    "offset",
    "k1",
    "k2",
    "k3",
    "t2",
    "t3",
    "t4",
    "th_new",
    "om_new",
    "sin_new",
    "cos_new",
    "residual",
    "ring_pos",
    "noise",
    "r_total",
    "at_bound",
    "y_hat",
    "w_hat_modes",
    "ff_shift",
    "x_y_ref",
    "x_y_ref_lag",
    "x_ff_lin",
    "x_ff_shift",
    "x_dK_N",
    "x_ydot_ref",
    "x_yddot_ref",
    "x_td0",
    "x_td_half",
    "x_td1",
)
#: Index of each name of :data:`WORK`: its row of a work-space chunk of ``T``.
WORK_INDEX = _index(WORK)
W_ACT = WORK_INDEX["active"]
W_Y = WORK_INDEX["y"]
W_E = WORK_INDEX["e"]
W_ET = WORK_INDEX["e_true"]
W_YREF = WORK_INDEX["y_ref"]
W_U = WORK_INDEX["u"]
W_WH = WORK_INDEX["w_hat"]
W_YD = WORK_INDEX["ydot_hat"]
W_VOBS = WORK_INDEX["v_obs"]
W_V = WORK_INDEX["v"]
W_TIN = WORK_INDEX["t_in"]
W_TD0 = WORK_INDEX["td0"]
W_TDH = WORK_INDEX["td_half"]
W_TD1 = WORK_INDEX["td1"]
W_ZRE = WORK_INDEX["z1_re"]
W_OK = WORK_INDEX["ok"]
W_SA = WORK_INDEX["sin_a"]
W_FLAG = WORK_INDEX["flag"]
W_D = WORK_INDEX["offset"]
W_K1 = WORK_INDEX["k1"]
W_K2 = WORK_INDEX["k2"]
W_K3 = WORK_INDEX["k3"]
W_T2 = WORK_INDEX["t2"]
W_T3 = WORK_INDEX["t3"]
W_T4 = WORK_INDEX["t4"]
W_THN = WORK_INDEX["th_new"]
W_OMN = WORK_INDEX["om_new"]
W_SN = WORK_INDEX["sin_new"]
W_CN = WORK_INDEX["cos_new"]
W_R = WORK_INDEX["residual"]
W_POS = WORK_INDEX["ring_pos"]
W_NZ = WORK_INDEX["noise"]
W_RT = WORK_INDEX["r_total"]
W_ATB = WORK_INDEX["at_bound"]
W_YH = WORK_INDEX["y_hat"]
W_WM = WORK_INDEX["w_hat_modes"]
W_SH = WORK_INDEX["ff_shift"]
W_XY = WORK_INDEX["x_y_ref"]
W_XYL = WORK_INDEX["x_y_ref_lag"]
W_XFL = WORK_INDEX["x_ff_lin"]
W_XFS = WORK_INDEX["x_ff_shift"]
W_XKN = WORK_INDEX["x_dK_N"]
W_XYD = WORK_INDEX["x_ydot_ref"]
W_XYDD = WORK_INDEX["x_yddot_ref"]
W_XT0 = WORK_INDEX["x_td0"]
W_XTH = WORK_INDEX["x_td_half"]
W_XT1 = WORK_INDEX["x_td1"]
#: Rows of the per-sample table ``EX`` (:func:`dob_env.sim.exogenous.exogenous_tables`).
EXO_ROWS = ("y_ref", "ff_lin", "ff_shift", "dK_N", "ydot_ref", "yddot_ref")


def t_state_row(n_ctrl: int, n_obs: int) -> int:
    """First row of ``T`` holding the state copy (same order as ``X``)."""
    return len(WORK)


def t_signal_row(n_ctrl: int, n_obs: int) -> int:
    """First row of ``T`` holding the signals copy."""
    return len(WORK) + S_BASE + n_ctrl + n_obs


def work_sizes(n_envs: int, n_ctrl: int, n_obs: int) -> tuple[int, int]:
    """Lengths of the two flat work spaces ``T`` and ``XN`` (the new ``x_k``, ``x̂``).

    One slot per thread (:data:`THREADS`): ``T`` has the :data:`WORK` rows, a copy of the
    state and signals of the chunk being advanced, ``XN`` ``n_ctrl + n_obs`` rows, each
    row ``chunk + 8`` long. The loops that compile to SIMD code write only there: the
    rows of one array are a compile-time distance apart, so the compiler proves them
    independent without runtime checks.
    """
    row = chunk_size(n_envs) + 8
    slots = max(1, THREADS)
    n_t = t_signal_row(n_ctrl, n_obs) + len(SIGNALS)
    return slots * row * n_t, slots * row * (n_ctrl + n_obs)


def work_slots(T: np.ndarray, n_envs: int, n_ctrl: int, n_obs: int) -> int:
    """Number of work-space slots in ``T`` (threads that can run at once)."""
    row = chunk_size(n_envs) + 8
    return T.shape[0] // (row * (t_signal_row(n_ctrl, n_obs) + len(SIGNALS)))


def const_rows(n_ctrl: int, n_obs: int) -> tuple[int, int, int, int]:
    """Row offsets of the per-env constants: ``(Kd, Od, Co, total)`` after :data:`PARAMS`.

    ``Kd`` is ``[[A_d, B_d], [C, D]]`` of the controller row by row (``(n_k+1)^2`` rows),
    ``Od`` the observer ``[A_d, B_d]`` row by row (``n_o (n_o+2)`` rows), ``Co`` the
    :data:`N_READOUTS` readouts (``N_READOUTS n_o`` rows), then their feedthroughs from the
    measured angle (:data:`N_READOUTS` rows from :func:`feedthrough_row`; 0 for the paper's
    ZOH observer, see :class:`dob_env.model.discrete.DiscreteObserver`).
    """
    kd0 = len(PARAMS)
    od0 = kd0 + (n_ctrl + 1) ** 2
    co0 = od0 + n_obs * (n_obs + 2)
    return kd0, od0, co0, co0 + N_READOUTS * (n_obs + 1)


def feedthrough_row(n_ctrl: int, n_obs: int) -> int:
    """First row of the readouts' feedthroughs :math:`f` (:func:`const_rows`)."""
    return const_rows(n_ctrl, n_obs)[2] + N_READOUTS * n_obs


def chunk_size(n_envs: int) -> int:
    """Envs per chunk: :data:`CHUNK`; 16 for smaller batches (the compiler vectorizes
    loops of at least 16 iterations); 1 for a single env (straight scalar code)."""
    if n_envs >= CHUNK:
        return CHUNK
    return 16 if n_envs > 1 else 1


def padded_width(n_envs: int) -> int:
    """Row length of the env-major arrays: whole chunks (:func:`chunk_size`), plus a line.

    The kernel computes whole chunks (the extra columns hold inactive envs). A row stride
    that is a multiple of 4 kB would put every row of a column in the same L1 cache set;
    one extra 64-byte line avoids that.
    """
    chunk = chunk_size(n_envs)
    width = -(-n_envs // chunk) * chunk
    if (width * 8) % 4096 == 0:
        width += 8
    return width


@numba.njit(**_JIT, inline="always")
def _small_sin_cos(d):
    """:math:`(\\sin d,\\ \\cos d - 1)` by their Taylor series (``|d| <= OFFSET_MAX``)."""
    d2 = d * d
    sd = d + d * d2 * (_S3 + d2 * (_S5 + d2 * (_S7 + d2 * _S9)))
    cm1 = d2 * (_C2 + d2 * (_C4 + d2 * (_C6 + d2 * _C8)))
    return sd, cm1


@numba.njit(**_JIT, inline="always")
def _shift_sin(s, c, sd, cm1):
    """:math:`\\sin(x + d) = s + (s(\\cos d - 1) + c \\sin d)`."""
    return s + (s * cm1 + c * sd)


@numba.njit(**_JIT, inline="always")
def _shift_cos(s, c, sd, cm1):
    """:math:`\\cos(x + d) = c + (c(\\cos d - 1) - s \\sin d)`."""
    return c + (c * cm1 - s * sd)


@numba.njit(**_JIT)
def sin_offset(s, c, x, d):
    """:math:`\\sin(x + d)` from :math:`s = \\sin x`, :math:`c = \\cos x` and a small ``d``.

    :math:`\\sin(x+d) = s + (s(\\cos d - 1) + c \\sin d)` with the Taylor series of
    :math:`\\sin d` and :math:`\\cos d - 1` for ``|d| <= OFFSET_MAX``; otherwise
    ``np.sin(x + d)``. The kernel evaluates exactly these expressions.
    """
    if abs(d) <= OFFSET_MAX:
        sd, cm1 = _small_sin_cos(d)
        return _shift_sin(s, c, sd, cm1)
    return np.sin(x + d)


@numba.njit(**_JIT)
def sincos_offset(s, c, x, d):
    """``(sin(x + d), cos(x + d))`` from ``s = sin x``, ``c = cos x`` (see :func:`sin_offset`)."""
    if abs(d) <= OFFSET_MAX:
        sd, cm1 = _small_sin_cos(d)
        return _shift_sin(s, c, sd, cm1), _shift_cos(s, c, sd, cm1)
    return np.sin(x + d), np.cos(x + d)


@numba.njit(**_JIT, inline="always")
def rotate(re, im, qr, qi):
    """Complex product :math:`(re + i\\,im)(qr + i\\,qi)` as ``(real, imag)``."""
    return re * qr - im * qi, re * qi + im * qr


@numba.njit(**_JIT, inline="always")
def _plant(C, i):
    u = np.uint64(i)
    return PlantView(
        C[P_M, u],
        C[P_L, u],
        C[P_B, u],
        C[P_K, u],
        C[P_G, u],
        C[P_KN, u],
        C[P_KNN, u],
        C[P_RK, u],
        C[P_J, u],
        C[P_MGL, u],
    )


@intrinsic
def _select(typingctx, cond, a, b):
    """``a if cond else b`` as one LLVM ``select`` (no branch), so that the loop vectorizes."""
    sig = types.float64(types.boolean, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        c, x, y = args
        return builder.select(c, x, y)

    return sig, codegen


@numba.njit(**_JIT, inline="always")
def _at(index):
    """``index`` as an unsigned integer: numba then emits no negative-index wraparound,
    whose select would hide the address pattern from the vectorizer."""
    return np.uint64(index)


@numba.njit(**_JIT, inline="always")
def _finite(x):
    """0.0 if ``x`` is finite, NaN otherwise (``inf - inf`` and ``nan - nan`` are NaN)."""
    return x - x


def _make_kernel(stamp: int, nk: int, no: int, chunk: int):
    anchor = ANCHOR_EVERY
    kd0, od0, co0, _ = const_rows(nk, no)
    cf0 = feedthrough_row(nk, no)
    kdd = kd0 + nk * (nk + 1) + nk  # D of the controller
    xk0 = S_BASE
    xo0 = S_BASE + nk
    b0 = xo0 + no  # first delay-buffer row of X
    n_state = S_BASE + nk + no  # rows of X copied into T
    n_sig = len(SIGNALS)
    chl = chunk + 8  # row stride of the work spaces (not a divisor of 4 kB)
    ts = t_state_row(nk, no)
    tg = t_signal_row(nk, no)
    n_t = tg + n_sig
    # offsets of the rows of T (multiples of chl; compile-time constants)
    ACT, Y, E, ET, YREF = W_ACT * chl, W_Y * chl, W_E * chl, W_ET * chl, W_YREF * chl
    U, WH, YD, VOBS, V = W_U * chl, W_WH * chl, W_YD * chl, W_VOBS * chl, W_V * chl
    TIN, TD0, TDH, TD1, ZRE = W_TIN * chl, W_TD0 * chl, W_TDH * chl, W_TD1 * chl, W_ZRE * chl
    OK, SA, FLG, D = W_OK * chl, W_SA * chl, W_FLAG * chl, W_D * chl
    K1, K2, K3, T2, T3, T4 = W_K1 * chl, W_K2 * chl, W_K3 * chl, W_T2 * chl, W_T3 * chl, W_T4 * chl
    THN, OMN, SN, CN = W_THN * chl, W_OMN * chl, W_SN * chl, W_CN * chl
    R, POS, NZ = W_R * chl, W_POS * chl, W_NZ * chl
    RT, ATB, YH, WM, SH = W_RT * chl, W_ATB * chl, W_YH * chl, W_WM * chl, W_SH * chl
    XY, XFL, XFS, XKN = W_XY * chl, W_XFL * chl, W_XFS * chl, W_XKN * chl
    XYL = W_XYL * chl
    XYD, XYDD, XT0, XTH, XT1 = W_XYD * chl, W_XYDD * chl, W_XT0 * chl, W_XTH * chl, W_XT1 * chl
    STEP, TH, OM, BLS = (
        (ts + S_STEP) * chl,
        (ts + S_TH) * chl,
        (ts + S_OM) * chl,
        (ts + S_BLS) * chl,
    )
    DIV, DIVK, NS = (ts + S_DIV) * chl, (ts + S_DIVK) * chl, (ts + S_N) * chl
    SE2, SU2, SV2 = (ts + S_SE2) * chl, (ts + S_SU2) * chl, (ts + S_SV2) * chl
    EMAX, SEM2, NBND = (ts + S_EMAX) * chl, (ts + S_SEM2) * chl, (ts + S_NBND) * chl
    SIN, COS, RRE, RIM = (
        (ts + S_SIN) * chl,
        (ts + S_COS) * chl,
        (ts + S_RRE) * chl,
        (ts + S_RIM) * chl,
    )
    DRE, DIM = (ts + S_DRE) * chl, (ts + S_DIM) * chl
    XK, XO = (ts + xk0) * chl, (ts + xo0) * chl
    GT, GYREF, GTH, GOM = (
        (tg + G_T) * chl,
        (tg + G_YREF) * chl,
        (tg + G_TH) * chl,
        (tg + G_OM) * chl,
    )
    GY, GE, GET, GU = (tg + G_Y) * chl, (tg + G_E) * chl, (tg + G_ET) * chl, (tg + G_U) * chl
    GW, GV, GTIN, GTD = (tg + G_W) * chl, (tg + G_V) * chl, (tg + G_TIN) * chl, (tg + G_TD) * chl
    GYD, GR = (tg + G_YD) * chl, (tg + G_R) * chl
    GYH, GWM = (tg + G_YH) * chl, (tg + G_WM) * chl
    GYDR, GYDDR = (tg + G_YDR) * chl, (tg + G_YDDR) * chl

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def kernel(X, SG, C, residual, noise, traj, T, XN, EX, TD, ch_lo, ch_hi, slot):
        if stamp < 0:  # pragma: no cover - never true; keys the cache
            return
        n_env = noise.shape[0]
        n_sub = noise.shape[1]
        nbuf = X.shape[0] - b0
        record = traj.shape[1] > 0
        n_tab = EX.shape[2]
        # Chunks ch_lo..ch_hi-1 of envs, using work-space slot `slot`. A chunk's state and
        # signals are copied into the work space T, whose rows are a compile-time
        # distance apart; every sample is then a sequence of loops over the chunk's envs
        # that touch only T, XN and the constants C. The branch-free ones compile to SIMD
        # code over envs; the ones with library calls or per-env control flow (anchors,
        # sensor, the rare Taylor fallbacks, recording) stay scalar.
        tb = slot * n_t * chl
        xb = slot * (nk + no) * chl
        for ch in range(ch_lo, ch_hi):
            lo = ch * chunk
            for r in range(n_state):
                for q in range(chunk):
                    T[_at(tb + (ts + r) * chl + q)] = X[r, lo + q]
            for c in range(n_sig):
                for q in range(chunk):
                    T[_at(tb + (tg + c) * chl + q)] = SG[c, lo + q]
            for q in range(chunk):
                o = tb + q
                for r in (XY, XYL, XFL, XFS, XKN, XYD, XYDD, XT0, XTH, XT1):
                    T[_at(o + r)] = 0.0
            for q in range(chunk):
                i = lo + q
                o = tb + q
                if i < n_env:
                    T[_at(o + R)] = residual[i]
                    T[_at(o + POS)] = float(int(T[_at(o + STEP)]) % nbuf) if nbuf > 0 else 0.0
                else:
                    T[_at(o + R)] = 0.0
                    T[_at(o + POS)] = 0.0
            for j in range(n_sub):
                # --- anchors and sensor (scalar): delay ring buffer, quantization, noise
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    if i >= n_env or T[_at(o + DIV)] != 0.0:
                        T[_at(o + ACT)] = 0.0
                        continue
                    T[_at(o + ACT)] = 1.0
                    if C[P_TAB, _at(i)] != 0.0:  # signals from the per-sample tables
                        kt = min(int(T[_at(o + STEP)]), n_tab - 1)
                        T[_at(o + XY)] = EX[i, 0, kt]
                        # the reference the controller compares with: d̂ samples back
                        T[_at(o + XYL)] = EX[i, 0, max(kt - int(C[P_LAGK, _at(i)]), 0)]
                        T[_at(o + XFL)] = EX[i, 1, kt]
                        T[_at(o + XFS)] = EX[i, 2, kt]
                        T[_at(o + XKN)] = EX[i, 3, kt]
                        T[_at(o + XYD)] = EX[i, 4, kt]
                        T[_at(o + XYDD)] = EX[i, 5, kt]
                        T[_at(o + XT0)] = TD[i, 2 * kt]
                        T[_at(o + XTH)] = TD[i, 2 * kt + 1]
                        T[_at(o + XT1)] = TD[i, 2 * kt + 2]
                    th = T[_at(o + TH)]
                    if int(T[_at(o + STEP)]) % anchor == 0:
                        t = T[_at(o + STEP)] * C[P_DT, _at(i)]
                        T[_at(o + SIN)] = np.sin(th)
                        T[_at(o + COS)] = np.cos(th)
                        rw = C[P_RW, _at(i)]
                        rp = C[P_RP, _at(i)]
                        T[_at(o + RIM)] = _reference(t, 1.0, rw, rp)
                        T[_at(o + RRE)] = _reference(t, 1.0, rw, rp + HALF_PI)
                        da = C[P_DA, _at(i)]
                        dw = C[P_DW, _at(i)]
                        ds = C[P_DS, _at(i)]
                        dp = C[P_DP, _at(i)]
                        T[_at(o + DIM)] = _disturbance(t, da, dw, ds, dp)
                        T[_at(o + DRE)] = _disturbance(t, da, dw, ds, dp + HALF_PI)
                    if nbuf > 0:
                        pos = int(T[_at(o + POS)])  # = step % nbuf
                        X[b0 + pos, i] = th
                        seen = pos - int(C[P_DELAY, _at(i)])
                        T[_at(o + Y)] = X[b0 + (seen + nbuf if seen < 0 else seen), i]
                    else:
                        T[_at(o + Y)] = th
                    T[_at(o + NZ)] = noise[i, j]
                # --- encoder quantization of the (delayed) angle, then additive noise
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th_seen = T[_at(o + Y)]
                    T[_at(o + Y)] = (
                        _quantize(th_seen, C[P_QUANT, _at(i)]) + C[P_NOISE, _at(i)] * T[_at(o + NZ)]
                    ) + C[P_BIAS, _at(i)]
                # --- controller (33), observer readouts, sin(y) as an offset from theta
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th = T[_at(o + TH)]
                    y = T[_at(o + Y)]
                    yref = C[P_RA, _at(i)] * T[_at(o + RIM)] + T[_at(o + XY)]
                    # y_ref(t - d̂ dt): sin(φ - ω d̂ dt) = Im(phasor) cos - Re(phasor) sin
                    lag_im = (
                        T[_at(o + RIM)] * C[P_LAGC, _at(i)] - T[_at(o + RRE)] * C[P_LAGS, _at(i)]
                    )
                    e = (C[P_RA, _at(i)] * lag_im + T[_at(o + XYL)]) - y
                    T[_at(o + YREF)] = yref
                    T[_at(o + E)] = e
                    T[_at(o + ET)] = yref - th
                    u = C[kdd, _at(i)] * e
                    for a in range(nk):
                        u += C[kdd - nk + a, _at(i)] * T[_at(o + XK + a * chl)]
                    w_hat = C[cf0, _at(i)] * y
                    ydot_hat = C[cf0 + 1, _at(i)] * y
                    y_hat = C[cf0 + 2, _at(i)] * y
                    w_modes = C[cf0 + 3, _at(i)] * y
                    for a in range(no):
                        xa = T[_at(o + XO + a * chl)]
                        w_hat += C[co0 + a, _at(i)] * xa
                        ydot_hat += C[co0 + no + a, _at(i)] * xa
                        y_hat += C[co0 + 2 * no + a, _at(i)] * xa
                        w_modes += C[co0 + 3 * no + a, _at(i)] * xa
                    T[_at(o + U)] = u
                    T[_at(o + WH)] = w_hat
                    T[_at(o + YD)] = ydot_hat
                    T[_at(o + YH)] = y_hat
                    T[_at(o + WM)] = w_modes
                    d = y - th
                    sd, cm1 = _small_sin_cos(d)
                    T[_at(o + SA)] = _shift_sin(T[_at(o + SIN)], T[_at(o + COS)], sd, cm1)
                    T[_at(o + FLG)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
                for q in range(chunk):
                    o = tb + q
                    if T[_at(o + FLG)] != 0.0 and T[_at(o + ACT)] != 0.0:
                        th = T[_at(o + TH)]
                        T[_at(o + SA)] = np.sin(th + (T[_at(o + Y)] - th))
                # --- reference feedforward (dob_env.model.feedforward) at t + h from the carried
                # unit phasor of the reference, plus the residual, bounded
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    qr = C[P_FFQR, _at(i)]
                    qi = C[P_FFQI, _at(i)]
                    s_h = T[_at(o + RIM)] * qr + T[_at(o + RRE)] * qi
                    c_h = T[_at(o + RRE)] * qr - T[_at(o + RIM)] * qi
                    fs = C[P_FFS, _at(i)]
                    fc = C[P_FFC, _at(i)]
                    slope = fs * c_h - fc * s_h
                    shift = _select(
                        slope > 0.0,
                        C[P_FFD1, _at(i)],
                        _select(slope < 0.0, C[P_FFD2, _at(i)], 0.0),
                    )
                    r_tot = T[_at(o + R)] + (
                        (fs * s_h + fc * c_h + shift) + (T[_at(o + XFL)] + T[_at(o + XFS)])
                    )
                    lim = C[P_RLIM, _at(i)]
                    T[_at(o + ATB)] = _select(abs(r_tot) >= lim, 1.0, 0.0)
                    T[_at(o + RT)] = min(max(r_tot, -lim), lim)
                    T[_at(o + SH)] = (1.0 - C[P_FFSK, _at(i)]) * (shift + T[_at(o + XFS)])
                # --- control law (32) as model.controller.control_law: v = fl(y) + (u - ŵ + r);
                # actuator, validity; T_dist at t + dt/2 and t + dt
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    u = T[_at(o + U)]
                    w_hat = T[_at(o + WH)]
                    v_cmd = u - w_hat + T[_at(o + RT)]
                    v = C[P_FLG, _at(i)] * T[_at(o + SA)] + v_cmd
                    # the observer's known input (without the residual r if it is unknown)
                    v_obs = v_cmd - T[_at(o + SH)] - (1.0 - C[P_RKN, _at(i)]) * T[_at(o + R)]
                    dkn = T[_at(o + XKN)]
                    dsl = C[P_SLD, _at(i)] * dkn
                    t_bl = _backlash(
                        v,
                        T[_at(o + BLS)],
                        C[P_D1, _at(i)],
                        C[P_D2, _at(i)],
                        C[P_M1, _at(i)] + dsl,
                        C[P_M2, _at(i)] + dsl,
                    )
                    t_in = _select(C[P_BL, _at(i)] != 0.0, t_bl, (C[P_KN, _at(i)] + dkn) * v)
                    bad = (
                        _finite(u)
                        + _finite(w_hat)
                        + _finite(v)
                        + _finite(t_in)
                        + _finite(T[_at(o + Y)])
                        + _finite(T[_at(o + YD)])
                    )
                    T[_at(o + OK)] = _select(bad == 0.0, 1.0, 0.0)
                    T[_at(o + VOBS)] = v_obs
                    T[_at(o + V)] = v
                    T[_at(o + TIN)] = t_in
                    qr = C[P_DQR, _at(i)]
                    qi = C[P_DQI, _at(i)]
                    zh_re, zh_im = rotate(T[_at(o + DRE)], T[_at(o + DIM)], qr, qi)
                    z1_re, z1_im = rotate(zh_re, zh_im, qr, qi)
                    T[_at(o + TD0)] = T[_at(o + DIM)]
                    T[_at(o + TDH)] = zh_im
                    T[_at(o + TD1)] = z1_im
                    T[_at(o + ZRE)] = z1_re
                # --- the sample: signals and metrics of the valid envs, divergence of the
                # others (their last good signals stay)
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    act = T[_at(o + ACT)] != 0.0
                    good = act & (T[_at(o + OK)] != 0.0)
                    e_true = T[_at(o + ET)]
                    e = T[_at(o + E)]
                    u = T[_at(o + U)]
                    v = T[_at(o + V)]
                    T[_at(o + GT)] = _select(
                        good, T[_at(o + STEP)] * C[P_DT, _at(i)], T[_at(o + GT)]
                    )
                    T[_at(o + GYREF)] = _select(good, T[_at(o + YREF)], T[_at(o + GYREF)])
                    T[_at(o + GTH)] = _select(good, T[_at(o + TH)], T[_at(o + GTH)])
                    T[_at(o + GOM)] = _select(good, T[_at(o + OM)], T[_at(o + GOM)])
                    T[_at(o + GY)] = _select(good, T[_at(o + Y)], T[_at(o + GY)])
                    T[_at(o + GE)] = _select(good, e, T[_at(o + GE)])
                    T[_at(o + GET)] = _select(good, e_true, T[_at(o + GET)])
                    T[_at(o + GU)] = _select(good, u, T[_at(o + GU)])
                    T[_at(o + GW)] = _select(good, T[_at(o + WH)], T[_at(o + GW)])
                    T[_at(o + GV)] = _select(good, v, T[_at(o + GV)])
                    T[_at(o + GTIN)] = _select(good, T[_at(o + TIN)], T[_at(o + GTIN)])
                    T[_at(o + GTD)] = _select(
                        good, T[_at(o + TD0)] + T[_at(o + XT0)], T[_at(o + GTD)]
                    )
                    ydr = C[P_RA, _at(i)] * C[P_RW, _at(i)] * T[_at(o + RRE)] + T[_at(o + XYD)]
                    w2 = C[P_RW, _at(i)] * C[P_RW, _at(i)]
                    yddr = -w2 * (C[P_RA, _at(i)] * T[_at(o + RIM)]) + T[_at(o + XYDD)]
                    T[_at(o + GYDR)] = _select(good, ydr, T[_at(o + GYDR)])
                    T[_at(o + GYDDR)] = _select(good, yddr, T[_at(o + GYDDR)])
                    T[_at(o + GYD)] = _select(good, T[_at(o + YD)], T[_at(o + GYD)])
                    T[_at(o + GR)] = _select(good, T[_at(o + RT)], T[_at(o + GR)])
                    T[_at(o + GYH)] = _select(good, T[_at(o + YH)], T[_at(o + GYH)])
                    T[_at(o + GWM)] = _select(good, T[_at(o + WM)], T[_at(o + GWM)])
                    ns = T[_at(o + NS)]
                    T[_at(o + NS)] = _select(good, ns + 1.0, ns)
                    se2 = T[_at(o + SE2)]
                    T[_at(o + SE2)] = _select(good, se2 + e_true * e_true, se2)
                    su2 = T[_at(o + SU2)]
                    T[_at(o + SU2)] = _select(good, su2 + u * u, su2)
                    sv2 = T[_at(o + SV2)]
                    T[_at(o + SV2)] = _select(good, sv2 + v * v, sv2)
                    sem2 = T[_at(o + SEM2)]
                    T[_at(o + SEM2)] = _select(good, sem2 + e * e, sem2)
                    nbnd = T[_at(o + NBND)]
                    T[_at(o + NBND)] = _select(good, nbnd + T[_at(o + ATB)], nbnd)
                    emax = T[_at(o + EMAX)]
                    T[_at(o + EMAX)] = _select(good & (abs(e_true) > emax), abs(e_true), emax)
                    lost = act & ~good
                    T[_at(o + DIV)] = _select(lost, 1.0, T[_at(o + DIV)])
                    T[_at(o + DIVK)] = _select(lost, T[_at(o + STEP)], T[_at(o + DIVK)])
                    T[_at(o + ACT)] = _select(good, 1.0, 0.0)
                if record:
                    for q in range(chunk):
                        i = lo + q
                        if i < n_env:
                            for c in range(n_sig):
                                traj[i, j, c] = T[_at(tb + (tg + c) * chl + q)]
                # --- plant (25): RK4 over [t_k, t_k + dt] with T_in held, one loop per
                # stage; sin(theta) at the stages as offsets from the carried sin/cos
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th = T[_at(o + TH)]
                    om = T[_at(o + OM)]
                    k1 = _dynamics(
                        _plant(C, i),
                        T[_at(o + SIN)],
                        th,
                        om,
                        T[_at(o + TIN)],
                        T[_at(o + TD0)] + T[_at(o + XT0)],
                    )
                    hh = 0.5 * C[P_DT, _at(i)]
                    T[_at(o + K1)] = k1
                    T[_at(o + T2)] = om + hh * k1
                    d = hh * om
                    T[_at(o + D)] = d
                    sd, cm1 = _small_sin_cos(d)
                    T[_at(o + SA)] = _shift_sin(T[_at(o + SIN)], T[_at(o + COS)], sd, cm1)
                    T[_at(o + FLG)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
                for q in range(chunk):
                    o = tb + q
                    if T[_at(o + FLG)] != 0.0 and T[_at(o + ACT)] != 0.0:
                        T[_at(o + SA)] = np.sin(T[_at(o + TH)] + T[_at(o + D)])
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th = T[_at(o + TH)]
                    t2 = T[_at(o + T2)]
                    k2 = _dynamics(
                        _plant(C, i),
                        T[_at(o + SA)],
                        th + T[_at(o + D)],
                        t2,
                        T[_at(o + TIN)],
                        T[_at(o + TDH)] + T[_at(o + XTH)],
                    )
                    hh = 0.5 * C[P_DT, _at(i)]
                    T[_at(o + K2)] = k2
                    T[_at(o + T3)] = T[_at(o + OM)] + hh * k2
                    d = hh * t2
                    T[_at(o + D)] = d
                    sd, cm1 = _small_sin_cos(d)
                    T[_at(o + SA)] = _shift_sin(T[_at(o + SIN)], T[_at(o + COS)], sd, cm1)
                    T[_at(o + FLG)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
                for q in range(chunk):
                    o = tb + q
                    if T[_at(o + FLG)] != 0.0 and T[_at(o + ACT)] != 0.0:
                        T[_at(o + SA)] = np.sin(T[_at(o + TH)] + T[_at(o + D)])
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th = T[_at(o + TH)]
                    t3 = T[_at(o + T3)]
                    k3 = _dynamics(
                        _plant(C, i),
                        T[_at(o + SA)],
                        th + T[_at(o + D)],
                        t3,
                        T[_at(o + TIN)],
                        T[_at(o + TDH)] + T[_at(o + XTH)],
                    )
                    h = C[P_DT, _at(i)]
                    T[_at(o + K3)] = k3
                    T[_at(o + T4)] = T[_at(o + OM)] + h * k3
                    d = h * t3
                    T[_at(o + D)] = d
                    sd, cm1 = _small_sin_cos(d)
                    T[_at(o + SA)] = _shift_sin(T[_at(o + SIN)], T[_at(o + COS)], sd, cm1)
                    T[_at(o + FLG)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
                for q in range(chunk):
                    o = tb + q
                    if T[_at(o + FLG)] != 0.0 and T[_at(o + ACT)] != 0.0:
                        T[_at(o + SA)] = np.sin(T[_at(o + TH)] + T[_at(o + D)])
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    th = T[_at(o + TH)]
                    om = T[_at(o + OM)]
                    t4 = T[_at(o + T4)]
                    k4 = _dynamics(
                        _plant(C, i),
                        T[_at(o + SA)],
                        th + T[_at(o + D)],
                        t4,
                        T[_at(o + TIN)],
                        T[_at(o + TD1)] + T[_at(o + XT1)],
                    )
                    h6 = C[P_DT, _at(i)] / 6.0
                    th_new = th + h6 * (om + 2.0 * T[_at(o + T2)] + 2.0 * T[_at(o + T3)] + t4)
                    om_new = om + h6 * (
                        T[_at(o + K1)] + 2.0 * T[_at(o + K2)] + 2.0 * T[_at(o + K3)] + k4
                    )
                    T[_at(o + THN)] = th_new
                    T[_at(o + OMN)] = om_new
                    d = th_new - th
                    sd, cm1 = _small_sin_cos(d)
                    s0 = T[_at(o + SIN)]
                    c0 = T[_at(o + COS)]
                    T[_at(o + SN)] = _shift_sin(s0, c0, sd, cm1)
                    T[_at(o + CN)] = _shift_cos(s0, c0, sd, cm1)
                    T[_at(o + FLG)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
                    bad = _finite(th_new) + _finite(om_new)
                    T[_at(o + OK)] = _select(
                        (bad == 0.0) & (abs(th_new) <= C[P_THLIM, _at(i)]), 1.0, 0.0
                    )
                for q in range(chunk):
                    o = tb + q
                    if T[_at(o + FLG)] != 0.0 and T[_at(o + ACT)] != 0.0:
                        th_new = T[_at(o + THN)]
                        T[_at(o + SN)] = np.sin(th_new)
                        T[_at(o + CN)] = np.cos(th_new)
                # --- exact ZOH updates of the controller and the observer (into XN)
                for a in range(nk):
                    for q in range(chunk):
                        i = lo + q
                        o = tb + q
                        acc = C[kd0 + a * (nk + 1) + nk, _at(i)] * T[_at(o + E)]
                        for b in range(nk):
                            acc += C[kd0 + a * (nk + 1) + b, _at(i)] * T[_at(o + XK + b * chl)]
                        XN[_at(xb + a * chl + q)] = acc
                for a in range(no):
                    for q in range(chunk):
                        i = lo + q
                        o = tb + q
                        r0 = od0 + a * (no + 2)
                        acc = (
                            C[r0 + no, _at(i)] * T[_at(o + VOBS)]
                            + C[r0 + no + 1, _at(i)] * T[_at(o + Y)]
                        )
                        for b in range(no):
                            acc += C[r0 + b, _at(i)] * T[_at(o + XO + b * chl)]
                        XN[_at(xb + (nk + a) * chl + q)] = acc
                # --- commit, or freeze at t_k on divergence (no NaN is ever stored)
                for q in range(chunk):
                    i = lo + q
                    o = tb + q
                    bad = 0.0
                    for a in range(nk + no):
                        bad += _finite(XN[_at(xb + a * chl + q)])
                    act = T[_at(o + ACT)] != 0.0
                    good = act & (T[_at(o + OK)] != 0.0) & (bad == 0.0)
                    lost = act & ~good
                    T[_at(o + DIV)] = _select(lost, 1.0, T[_at(o + DIV)])
                    T[_at(o + DIVK)] = _select(lost, T[_at(o + STEP)], T[_at(o + DIVK)])
                    r_re, r_im = rotate(
                        T[_at(o + RRE)], T[_at(o + RIM)], C[P_RQR, _at(i)], C[P_RQI, _at(i)]
                    )
                    T[_at(o + TH)] = _select(good, T[_at(o + THN)], T[_at(o + TH)])
                    T[_at(o + OM)] = _select(good, T[_at(o + OMN)], T[_at(o + OM)])
                    bl = good & (C[P_BL, _at(i)] != 0.0)
                    T[_at(o + BLS)] = _select(bl, T[_at(o + TIN)], T[_at(o + BLS)])
                    for a in range(nk + no):
                        xa = T[_at(o + XK + a * chl)]
                        T[_at(o + XK + a * chl)] = _select(good, XN[_at(xb + a * chl + q)], xa)
                    step = T[_at(o + STEP)]
                    T[_at(o + STEP)] = _select(good, step + 1.0, step)
                    T[_at(o + SIN)] = _select(good, T[_at(o + SN)], T[_at(o + SIN)])
                    T[_at(o + COS)] = _select(good, T[_at(o + CN)], T[_at(o + COS)])
                    T[_at(o + RRE)] = _select(good, r_re, T[_at(o + RRE)])
                    T[_at(o + RIM)] = _select(good, r_im, T[_at(o + RIM)])
                    T[_at(o + DRE)] = _select(good, T[_at(o + ZRE)], T[_at(o + DRE)])
                    T[_at(o + DIM)] = _select(good, T[_at(o + TD1)], T[_at(o + DIM)])
                    pos = T[_at(o + POS)] + 1.0
                    pos = _select(pos >= nbuf, 0.0, pos)
                    T[_at(o + POS)] = _select(good, pos, T[_at(o + POS)])
            for r in range(n_state):
                for q in range(chunk):
                    X[r, lo + q] = T[_at(tb + (ts + r) * chl + q)]
            for c in range(n_sig):
                for q in range(chunk):
                    SG[c, lo + q] = T[_at(tb + (tg + c) * chl + q)]

    return kernel


_STAMP = _dependency_stamp()
_KERNELS: dict[tuple[int, int, int], object] = {}


def _kernel(nk: int, no: int, chunk: int):
    """The kernel compiled for controller order ``nk``, observer order ``no`` and ``chunk``.

    These are compile-time constants: the small matrix-vector products unroll and the
    loops over a chunk have a fixed trip count, which lets the compiler vectorize them.
    Each combination is compiled once (and cached on disk by numba).
    """
    key = (nk, no, chunk)
    kern = _KERNELS.get(key)
    if kern is None:
        kern = _KERNELS[key] = _make_kernel(_STAMP, nk, no, chunk)
    return kern


_POOL: tuple[int, int, ThreadPoolExecutor] | None = None


def _pool(workers: int) -> ThreadPoolExecutor:
    """The worker threads (created on first use, again after a fork or a new size)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid() or _POOL[1] != workers:
        _POOL = (os.getpid(), workers, ThreadPoolExecutor(workers, "dob-kernel"))
    return _POOL[2]


def compiled_kernel(n_ctrl: int, n_obs: int, n_envs: int):
    """The compiled kernel :func:`step_kernel` runs for these orders and batch size.

    ``kern(X, SG, C, residual, noise, traj, T, XN, EX, TD, ch_lo, ch_hi, slot)`` advances the
    chunks ``ch_lo .. ch_hi - 1`` (:func:`chunk_size` envs each) using work-space slot
    ``slot``; it releases the GIL.
    """
    return _kernel(int(n_ctrl), int(n_obs), chunk_size(n_envs))


def run_kernel(kern, args: tuple, n_envs: int, slots: int) -> None:
    """Run ``kern`` over all chunks of ``n_envs`` envs, split over threads if large.

    Below :data:`PARALLEL_MIN_ENVS` envs, or with one thread, one call does everything.
    Otherwise the chunks are cut into :data:`PIECES_PER_THREAD` pieces per thread and
    ``min(THREADS, slots)`` threads (this one and pool workers) take pieces until none
    are left, each with its own work-space slot; results do not depend on the split.
    """
    n_chunks = -(-n_envs // chunk_size(n_envs))
    threads = min(THREADS, slots, n_chunks)
    if n_envs < PARALLEL_MIN_ENVS or threads <= 1:
        kern(*args, 0, n_chunks, 0)
        return
    n_pieces = min(n_chunks, threads * PIECES_PER_THREAD)
    bounds = [n_chunks * k // n_pieces for k in range(n_pieces + 1)]
    pieces = iter(itertools.pairwise(bounds))
    lock = threading.Lock()

    def work(slot: int) -> None:
        while True:
            with lock:
                piece = next(pieces, None)
            if piece is None:
                return
            kern(*args, piece[0], piece[1], slot)

    futures = [_pool(threads - 1).submit(work, slot) for slot in range(1, threads)]
    try:
        work(0)
    finally:
        for f in futures:
            f.result()


def step_kernel(
    X, SG, C, residual, noise, traj, T, XN, n_ctrl: int, n_obs: int, EX=None, TD=None
) -> None:
    """Advance ``N`` closed loops by ``noise.shape[1]`` samples of ``dt``, in place.

    Parameters
    ----------
    X : ndarray, shape (S, M), C-contiguous
        Loop state, one column per env (``M >= N`` padded; layout in the module
        docstring); updated in place.
    SG : ndarray, shape (len(SIGNALS), M)
        Overwritten with the signals of the last sampling instant processed.
    C : ndarray, shape (const_rows(n_ctrl, n_obs)[3], M)
        Per-env constants: :data:`PARAMS`, then ``Kd``, ``Od``, ``Co`` (:func:`const_rows`).
    residual : ndarray, shape (N,)
        Residual torque r added to ``v`` and to the observer input, held over the call.
    noise : ndarray, shape (N, n_substeps)
        Standard-normal draws, scaled by ``noise_std``; its shape sets ``N`` and the
        number of samples advanced.
    traj : ndarray, shape (N, n_substeps, len(SIGNALS)) or (N, 0, len(SIGNALS))
        Filled with the signals of every sample when its second axis is not empty.
    T, XN : ndarray, shapes (work_sizes(N, n_ctrl, n_obs),)
        Work spaces.
    n_ctrl, n_obs : int
        Controller and observer orders (compile-time constants of the kernel).
    EX, TD : ndarray, shapes (N, len(EXO_ROWS), K) and (N, 2K + 1), optional
        Per-sample signal tables of the envs whose ``exo_table`` is 1 (sample ``k``, and
        the disturbance at every half sample; past ``K`` the last entry holds). Default:
        none (every env sine-only).

    Notes
    -----
    Per sample ``t_k = k dt`` and env: measure :math:`y_k`;
    :math:`e_k = y_{ref}(t_k - \\hat d\\,dt) - y_k` (:math:`\\hat d` the ``ref_lag_steps`` of
    :data:`PARAMS`, 0 by default);
    :math:`u_k = C_k x_k + D_k e_k`; :math:`\\hat w_k = \\tilde C_w \\hat x_k`;
    :math:`v_k = -mgl\\sin(y_k)/\\bar K_N + u_k - \\hat w_k + r` (32); :math:`T_{in} = N(v_k)`
    or :math:`K_N v_k`; RK4 of (25) over one ``dt`` with :math:`T_{in}` held and
    :math:`T_{dist}` at the stage times; then :math:`x_{k+1} = A_d x_k + B_d e_k` and
    :math:`\\hat x_{k+1} = A_{d} \\hat x_k + B_{d} [u_k - \\hat w_k + r, y_k]`.
    If the new angle leaves ``theta_limit`` or any value is non-finite, the env is flagged
    diverged and frozen at its last good state (no NaN is written).
    """
    n = noise.shape[0]
    chunk = chunk_size(n)
    if X.shape[1] < -(-n // chunk) * chunk:
        raise ValueError("kernel arrays are narrower than padded_width(N)")
    kern = compiled_kernel(n_ctrl, n_obs, n)
    if EX is None or TD is None:
        EX, TD = no_tables()
    args = (X, SG, C, residual, noise, traj, T, XN, EX, TD)
    run_kernel(kern, args, n, work_slots(T, n, n_ctrl, n_obs))


def no_tables() -> tuple[np.ndarray, np.ndarray]:
    """Empty ``EX``/``TD`` tables for batches of sine-only envs (never read by the kernel)."""
    return np.zeros((1, len(EXO_ROWS), 1)), np.zeros((1, 3))
