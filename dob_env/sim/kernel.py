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
code. ``M >= N`` is the padded row length (:func:`padded_width`); the rows are named by
the tables of :mod:`dob_env.sim.layout` (:data:`PARAMS`, :data:`STATE`, :data:`SIGNALS`,
:data:`WORK`) and read through their views (``C[PAR.dt, i]``, ``X[ST.theta, i]``):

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

Stages
------
The kernel is its step loop: per sample, a sequence of stages, each a small inlined njit
function that loops over the envs of a chunk: :func:`_sense` (anchors, tables, the delay
ring buffer), :func:`_encoder`, :func:`_controller` (the error and (33)), :func:`_observer`
(the readouts), :func:`_feedforward`, :func:`_actuator` (the control law (32) and the
backlash), :func:`_take_sample` (signals and metrics), :func:`_rk4` (the plant (25): one
stage function :func:`_rk4_stage` called for the four slopes, then :func:`_rk4_update`),
:func:`_zoh` (controller and observer updates) and :func:`_commit`. Inside a compiled
kernel the offsets of the work space (:class:`_KernelRows`: the views of :data:`WORK`,
:data:`STATE` and :data:`SIGNALS` scaled to rows of ``T``) are constants.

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
from dob_env.sim import layout
from dob_env.sim.layout import (
    EXO,
    EXO_ROWS,
    N_READOUTS,
    N_STATE,
    PAR,
    PARAM_INDEX,
    PARAMS,
    SIG,
    SIGNAL_INDEX,
    SIGNALS,
    ST,
    STATE,
    STATE_INDEX,
    WK,
    WORK,
    WORK_INDEX,
    const_rows,
    feedthrough_row,
    t_signal_row,
    t_state_row,
)

__all__ = [
    "ANCHOR_EVERY",
    "CHUNK",
    "EXO",
    "EXO_ROWS",
    "N_READOUTS",
    "N_STATE",
    "OFFSET_MAX",
    "PAR",
    "PARALLEL_MIN_ENVS",
    "PARAMS",
    "PARAM_INDEX",
    "PIECES_PER_THREAD",
    "SIG",
    "SIGNALS",
    "SIGNAL_INDEX",
    "ST",
    "STATE",
    "STATE_INDEX",
    "THREADS",
    "WK",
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
    to the plant, backlash, controller or signal code or to the layout recompiles the kernel.
    """
    text = "\n".join(inspect.getsource(f) for f in (*_DEPENDENCIES, layout))
    return int(hashlib.sha256(text.encode()).hexdigest()[:12], 16)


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
        C[PAR.m, u],
        C[PAR.l, u],
        C[PAR.b, u],
        C[PAR.k, u],
        C[PAR.g, u],
        C[PAR.K_N, u],
        C[PAR.K_N_nominal, u],
        C[PAR.r_K, u],
        C[PAR.J, u],
        C[PAR.mgl, u],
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


@numba.njit(**_JIT, inline="always")
def _hold(T, at, good, value):
    """``T[at] = value`` where ``good``, else ``T[at]`` keeps its value (one select)."""
    T[_at(at)] = _select(good, value, T[_at(at)])


# ---------------------------------------------------------------------------------------
# The stages of one sample. Each is a loop over the envs of a chunk: ``tb`` is the chunk's
# offset in the work space, ``lo`` its first env; in the loop ``o = tb + q`` is an env's
# offset and ``i = lo + q`` its column. ``L`` is the :class:`_KernelRows` of the compiled
# kernel: ``L.w``, ``L.s`` and ``L.g`` are the views of WORK, STATE and SIGNALS as offsets
# into ``T``. The loops without library calls or branches compile to SIMD code over the
# chunk. (A helper that takes an array and branches or calls another compiled function
# would be inlined with a reference-count increment and decrement of that array, opaque
# calls that keep the loop around it scalar; the per-env helpers are branch-free.)


@numba.njit(**_JIT, inline="always")
def _offset_sin(T, o, d, L):
    """``sin_a`` = :math:`\\sin(\\theta + d)` from the carried sine and cosine (Taylor series
    of the offset ``d``, stored in ``offset``); ``flag`` marks ``|d| > OFFSET_MAX``, whose
    sine :func:`_sin_fallback` recomputes."""
    w, s = L.w, L.s
    T[_at(o + w.offset)] = d
    sd, cm1 = _small_sin_cos(d)
    T[_at(o + w.sin_a)] = _shift_sin(T[_at(o + s.sin_theta)], T[_at(o + s.cos_theta)], sd, cm1)
    T[_at(o + w.flag)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)


@numba.njit(**_JIT, inline="always")
def _sin_fallback(T, tb, L):
    """``sin_a`` = ``np.sin(theta + offset)`` of the flagged active envs (large offsets)."""
    w = L.w
    for q in range(L.chunk):
        o = tb + q
        if T[_at(o + w.flag)] != 0.0 and T[_at(o + w.active)] != 0.0:
            T[_at(o + w.sin_a)] = np.sin(T[_at(o + L.s.theta)] + T[_at(o + w.offset)])


@numba.njit(**_JIT, inline="always")
def _load_chunk(T, X, SG, residual, tb, lo, n_env, nbuf, L):
    """Copy the chunk's state and signals into ``T``; clear its table rows; its residual
    and the ring-buffer position of its current sample."""
    w = L.w
    for r in range(L.n_state):
        for q in range(L.chunk):
            T[_at(tb + (L.ts + r) * L.chl + q)] = X[r, lo + q]
    for c in range(L.n_sig):
        for q in range(L.chunk):
            T[_at(tb + (L.tg + c) * L.chl + q)] = SG[c, lo + q]
    for q in range(L.chunk):
        o = tb + q
        for r in (
            w.x_y_ref,
            w.x_y_ref_lag,
            w.x_ff_lin,
            w.x_ff_shift,
            w.x_dK_N,
            w.x_ydot_ref,
            w.x_yddot_ref,
            w.x_td0,
            w.x_td_half,
            w.x_td1,
        ):
            T[_at(o + r)] = 0.0
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        if i < n_env:
            T[_at(o + w.residual)] = residual[i]
            step = T[_at(o + L.s.step)]
            T[_at(o + w.ring_pos)] = float(int(step) % nbuf) if nbuf > 0 else 0.0
        else:
            T[_at(o + w.residual)] = 0.0
            T[_at(o + w.ring_pos)] = 0.0


@numba.njit(**_JIT, inline="always")
def _store_chunk(T, X, SG, tb, lo, L):
    """Copy the chunk's state and signals back from ``T``."""
    for r in range(L.n_state):
        for q in range(L.chunk):
            X[r, lo + q] = T[_at(tb + (L.ts + r) * L.chl + q)]
    for c in range(L.n_sig):
        for q in range(L.chunk):
            SG[c, lo + q] = T[_at(tb + (L.tg + c) * L.chl + q)]


@numba.njit(**_JIT, inline="always")
def _sense(T, C, X, EX, TD, noise, tb, lo, j, n_env, nbuf, n_tab, L):
    """Sensor (scalar): whether each env runs; the signals of a table env at its sample
    (past the table's end its last entry); the carried sine, cosine and phasors re-anchored
    to their exact values at sample ``k % ANCHOR_EVERY == 0``; the angle the sensor sees
    through the delay ring buffer; the noise draw of sample ``j``."""
    w, s = L.w, L.s
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        if i >= n_env or T[_at(o + s.diverged)] != 0.0:
            T[_at(o + w.active)] = 0.0
            continue
        T[_at(o + w.active)] = 1.0
        if C[PAR.exo_table, _at(i)] != 0.0:  # signals from the per-sample tables
            kt = min(int(T[_at(o + s.step)]), n_tab - 1)
            T[_at(o + w.x_y_ref)] = EX[i, EXO.y_ref, kt]
            # the reference the controller compares with: d̂ samples back
            lag = int(C[PAR.ref_lag_steps, _at(i)])
            T[_at(o + w.x_y_ref_lag)] = EX[i, EXO.y_ref, max(kt - lag, 0)]
            T[_at(o + w.x_ff_lin)] = EX[i, EXO.ff_lin, kt]
            T[_at(o + w.x_ff_shift)] = EX[i, EXO.ff_shift, kt]
            T[_at(o + w.x_dK_N)] = EX[i, EXO.dK_N, kt]
            T[_at(o + w.x_ydot_ref)] = EX[i, EXO.ydot_ref, kt]
            T[_at(o + w.x_yddot_ref)] = EX[i, EXO.yddot_ref, kt]
            T[_at(o + w.x_td0)] = TD[i, 2 * kt]
            T[_at(o + w.x_td_half)] = TD[i, 2 * kt + 1]
            T[_at(o + w.x_td1)] = TD[i, 2 * kt + 2]
        th = T[_at(o + s.theta)]
        if int(T[_at(o + s.step)]) % ANCHOR_EVERY == 0:
            t = T[_at(o + s.step)] * C[PAR.dt, _at(i)]
            T[_at(o + s.sin_theta)] = np.sin(th)
            T[_at(o + s.cos_theta)] = np.cos(th)
            rw = C[PAR.ref_omega, _at(i)]
            rp = C[PAR.ref_phase, _at(i)]
            T[_at(o + s.ref_im)] = _reference(t, 1.0, rw, rp)
            T[_at(o + s.ref_re)] = _reference(t, 1.0, rw, rp + HALF_PI)
            da = C[PAR.dist_amplitude, _at(i)]
            dw = C[PAR.dist_omega, _at(i)]
            ds = C[PAR.dist_decay, _at(i)]
            dp = C[PAR.dist_phase, _at(i)]
            T[_at(o + s.dist_im)] = _disturbance(t, da, dw, ds, dp)
            T[_at(o + s.dist_re)] = _disturbance(t, da, dw, ds, dp + HALF_PI)
        if nbuf > 0:
            pos = int(T[_at(o + w.ring_pos)])  # = step % nbuf
            X[L.b0 + pos, i] = th
            seen = pos - int(C[PAR.delay_steps, _at(i)])
            T[_at(o + w.y)] = X[L.b0 + (seen + nbuf if seen < 0 else seen), i]
        else:
            T[_at(o + w.y)] = th
        T[_at(o + w.noise)] = noise[i, j]


@numba.njit(**_JIT, inline="always")
def _encoder(T, C, tb, lo, L):
    """Encoder quantization of the (delayed) angle, then additive noise and the bias."""
    w = L.w
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        T[_at(o + w.y)] = (
            _quantize(T[_at(o + w.y)], C[PAR.quantization, _at(i)])
            + C[PAR.noise_std, _at(i)] * T[_at(o + w.noise)]
        ) + C[PAR.sensor_bias, _at(i)]


@numba.njit(**_JIT, inline="always")
def _controller(T, C, tb, lo, L):
    """The reference; the measured error ``e`` (against the reference d̂ samples back) and
    the true error; the controller's output (33), :math:`u_k = C_k x_k + D_k e_k`; and
    :math:`\\sin y` (for (32)) as an offset from the carried :math:`\\sin\\theta`."""
    w, s, nk = L.w, L.s, L.nk
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        th = T[_at(o + s.theta)]
        y = T[_at(o + w.y)]
        yref = C[PAR.ref_amplitude, _at(i)] * T[_at(o + s.ref_im)] + T[_at(o + w.x_y_ref)]
        # y_ref(t - d̂ dt): sin(φ - ω d̂ dt) = Im(phasor) cos - Re(phasor) sin
        lag_im = (
            T[_at(o + s.ref_im)] * C[PAR.ref_lag_cos, _at(i)]
            - T[_at(o + s.ref_re)] * C[PAR.ref_lag_sin, _at(i)]
        )
        e = (C[PAR.ref_amplitude, _at(i)] * lag_im + T[_at(o + w.x_y_ref_lag)]) - y
        T[_at(o + w.y_ref)] = yref
        T[_at(o + w.e)] = e
        T[_at(o + w.e_true)] = yref - th
        u = C[L.kdd, _at(i)] * e
        for a in range(nk):
            u += C[L.kdd - nk + a, _at(i)] * T[_at(o + L.xk + a * L.chl)]
        T[_at(o + w.u)] = u
        _offset_sin(T, o, y - th, L)


@numba.njit(**_JIT, inline="always")
def _observer(T, C, tb, lo, L):
    """The observer's readouts from :math:`\\hat x_k` and the measured angle: ŵ, ẏ̂, ŷ and
    the resonant modes' part of ŵ."""
    w, cf0, co0, no = L.w, L.cf0, L.co0, L.no
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        y = T[_at(o + w.y)]
        w_hat = C[cf0, _at(i)] * y
        ydot_hat = C[cf0 + 1, _at(i)] * y
        y_hat = C[cf0 + 2, _at(i)] * y
        w_modes = C[cf0 + 3, _at(i)] * y
        for a in range(no):
            xa = T[_at(o + L.xo + a * L.chl)]
            w_hat += C[co0 + a, _at(i)] * xa
            ydot_hat += C[co0 + no + a, _at(i)] * xa
            y_hat += C[co0 + 2 * no + a, _at(i)] * xa
            w_modes += C[co0 + 3 * no + a, _at(i)] * xa
        T[_at(o + w.w_hat)] = w_hat
        T[_at(o + w.ydot_hat)] = ydot_hat
        T[_at(o + w.y_hat)] = y_hat
        T[_at(o + w.w_hat_modes)] = w_modes


@numba.njit(**_JIT, inline="always")
def _feedforward(T, C, tb, lo, L):
    """The reference feedforward (:mod:`dob_env.model.feedforward`) at :math:`t + h` from the
    carried unit phasor of the reference, plus the residual, bounded by ``residual_limit``."""
    w, s = L.w, L.s
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        qr = C[PAR.ff_rot_re, _at(i)]
        qi = C[PAR.ff_rot_im, _at(i)]
        s_h = T[_at(o + s.ref_im)] * qr + T[_at(o + s.ref_re)] * qi
        c_h = T[_at(o + s.ref_re)] * qr - T[_at(o + s.ref_im)] * qi
        fs = C[PAR.ff_sin, _at(i)]
        fc = C[PAR.ff_cos, _at(i)]
        slope = fs * c_h - fc * s_h
        shift = _select(
            slope > 0.0,
            C[PAR.ff_delta1, _at(i)],
            _select(slope < 0.0, C[PAR.ff_delta2, _at(i)], 0.0),
        )
        r_tot = T[_at(o + w.residual)] + (
            (fs * s_h + fc * c_h + shift) + (T[_at(o + w.x_ff_lin)] + T[_at(o + w.x_ff_shift)])
        )
        lim = C[PAR.residual_limit, _at(i)]
        T[_at(o + w.at_bound)] = _select(abs(r_tot) >= lim, 1.0, 0.0)
        T[_at(o + w.r_total)] = min(max(r_tot, -lim), lim)
        known = 1.0 - C[PAR.ff_shift_known, _at(i)]
        T[_at(o + w.ff_shift)] = known * (shift + T[_at(o + w.x_ff_shift)])


@numba.njit(**_JIT, inline="always")
def _actuator(T, C, tb, lo, L):
    """The control law (32) as :func:`dob_env.model.controller.control_law`,
    :math:`v = fl(y) + (u - \\hat w + r)`, and the observer's known input (without ``r`` if
    it is unknown); the actuator's torque, the backlash operator of ``v`` (slopes drifting
    with :math:`K_N`) or :math:`K_N v`; ``ok`` 0 if a value of the sample is not finite;
    :math:`T_{dist}` at :math:`t`, :math:`t + dt/2`, :math:`t + dt` (the RK4 stage times)
    from its carried phasor."""
    w, s = L.w, L.s
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        u = T[_at(o + w.u)]
        w_hat = T[_at(o + w.w_hat)]
        v_cmd = u - w_hat + T[_at(o + w.r_total)]
        v = C[PAR.fl_gain, _at(i)] * T[_at(o + w.sin_a)] + v_cmd
        known = 1.0 - C[PAR.residual_known, _at(i)]
        v_obs = v_cmd - T[_at(o + w.ff_shift)] - known * T[_at(o + w.residual)]
        dkn = T[_at(o + w.x_dK_N)]
        dsl = C[PAR.slopes_drift, _at(i)] * dkn
        t_bl = _backlash(
            v,
            T[_at(o + s.backlash_state)],
            C[PAR.delta1, _at(i)],
            C[PAR.delta2, _at(i)],
            C[PAR.slope_up, _at(i)] + dsl,
            C[PAR.slope_down, _at(i)] + dsl,
        )
        t_in = _select(C[PAR.backlash, _at(i)] != 0.0, t_bl, (C[PAR.K_N, _at(i)] + dkn) * v)
        bad = (
            _finite(u)
            + _finite(w_hat)
            + _finite(v)
            + _finite(t_in)
            + _finite(T[_at(o + w.y)])
            + _finite(T[_at(o + w.ydot_hat)])
        )
        T[_at(o + w.ok)] = _select(bad == 0.0, 1.0, 0.0)
        T[_at(o + w.v_obs)] = v_obs
        T[_at(o + w.v)] = v
        T[_at(o + w.t_in)] = t_in
        qr = C[PAR.dist_rot_re, _at(i)]
        qi = C[PAR.dist_rot_im, _at(i)]
        zh_re, zh_im = rotate(T[_at(o + s.dist_re)], T[_at(o + s.dist_im)], qr, qi)
        z1_re, z1_im = rotate(zh_re, zh_im, qr, qi)
        T[_at(o + w.td0)] = T[_at(o + s.dist_im)]
        T[_at(o + w.td_half)] = zh_im
        T[_at(o + w.td1)] = z1_im
        T[_at(o + w.z1_re)] = z1_re


@numba.njit(**_JIT, inline="always")
def _take_sample(T, C, tb, lo, L):
    """The sample's signals and metrics of the valid envs; divergence of an active env whose
    sample is not (its last good signals stay)."""
    w, s, g = L.w, L.s, L.g
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        act = T[_at(o + w.active)] != 0.0
        good = act & (T[_at(o + w.ok)] != 0.0)
        e_true = T[_at(o + w.e_true)]
        e = T[_at(o + w.e)]
        u = T[_at(o + w.u)]
        v = T[_at(o + w.v)]
        _hold(T, o + g.t, good, T[_at(o + s.step)] * C[PAR.dt, _at(i)])
        _hold(T, o + g.y_ref, good, T[_at(o + w.y_ref)])
        _hold(T, o + g.theta, good, T[_at(o + s.theta)])
        _hold(T, o + g.omega, good, T[_at(o + s.omega)])
        _hold(T, o + g.y_meas, good, T[_at(o + w.y)])
        _hold(T, o + g.e, good, e)
        _hold(T, o + g.e_true, good, e_true)
        _hold(T, o + g.u, good, u)
        _hold(T, o + g.w_hat, good, T[_at(o + w.w_hat)])
        _hold(T, o + g.v, good, v)
        _hold(T, o + g.torque, good, T[_at(o + w.t_in)])
        _hold(T, o + g.t_dist, good, T[_at(o + w.td0)] + T[_at(o + w.x_td0)])
        ra = C[PAR.ref_amplitude, _at(i)]
        rw = C[PAR.ref_omega, _at(i)]
        ydr = ra * rw * T[_at(o + s.ref_re)] + T[_at(o + w.x_ydot_ref)]
        yddr = -(rw * rw) * (ra * T[_at(o + s.ref_im)]) + T[_at(o + w.x_yddot_ref)]
        _hold(T, o + g.ydot_ref, good, ydr)
        _hold(T, o + g.yddot_ref, good, yddr)
        _hold(T, o + g.ydot_hat, good, T[_at(o + w.ydot_hat)])
        _hold(T, o + g.residual, good, T[_at(o + w.r_total)])
        _hold(T, o + g.y_hat, good, T[_at(o + w.y_hat)])
        _hold(T, o + g.w_hat_modes, good, T[_at(o + w.w_hat_modes)])
        _hold(T, o + s.n_samples, good, T[_at(o + s.n_samples)] + 1.0)
        _hold(T, o + s.sum_e2, good, T[_at(o + s.sum_e2)] + e_true * e_true)
        _hold(T, o + s.sum_u2, good, T[_at(o + s.sum_u2)] + u * u)
        _hold(T, o + s.sum_v2, good, T[_at(o + s.sum_v2)] + v * v)
        _hold(T, o + s.sum_e_meas2, good, T[_at(o + s.sum_e_meas2)] + e * e)
        _hold(T, o + s.n_at_bound, good, T[_at(o + s.n_at_bound)] + T[_at(o + w.at_bound)])
        emax = T[_at(o + s.max_abs_e)]
        _hold(T, o + s.max_abs_e, good & (abs(e_true) > emax), abs(e_true))
        lost = act & ~good
        _hold(T, o + s.diverged, lost, 1.0)
        _hold(T, o + s.diverged_step, lost, T[_at(o + s.step)])


@numba.njit(**_JIT, inline="always")
def _record(traj, T, tb, lo, j, n_env, L):
    """Sample ``j``'s signals of the chunk's envs into the trajectory."""
    for q in range(L.chunk):
        i = lo + q
        if i < n_env:
            for c in range(L.n_sig):
                traj[i, j, c] = T[_at(tb + (L.tg + c) * L.chl + q)]


@numba.njit(**_JIT, inline="always")
def _rk4_stage(T, C, tb, lo, first, om_row, sin_row, td_row, xt_row, k_row, next_row, c, last, L):
    """One RK4 stage of the plant (25) with :math:`T_{in}` held: the slope :math:`k` into
    ``k_row`` at the stage point :math:`(\\theta + d, \\omega_s)` (``d`` the ``offset``, none
    at the ``first`` stage; :math:`\\omega_s` in ``om_row``, its sine in ``sin_row``,
    :math:`T_{dist}` the sum of rows ``td_row`` and ``xt_row``); unless ``last``, the next
    point :math:`\\theta + c\\,dt\\,\\omega_s` (``offset``, ``sin_a``) and
    :math:`\\omega + c\\,dt\\,k` (``next_row``)."""
    w, s = L.w, L.s
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        th = T[_at(o + s.theta)]
        om_s = T[_at(o + om_row)]
        k = _dynamics(
            _plant(C, i),
            T[_at(o + sin_row)],
            _select(first, th, th + T[_at(o + w.offset)]),
            om_s,
            T[_at(o + w.t_in)],
            T[_at(o + td_row)] + T[_at(o + xt_row)],
        )
        T[_at(o + k_row)] = k
        if not last:
            h = c * C[PAR.dt, _at(i)]
            T[_at(o + next_row)] = T[_at(o + s.omega)] + h * k
            _offset_sin(T, o, h * om_s, L)


@numba.njit(**_JIT, inline="always")
def _rk4_update(T, C, tb, lo, L):
    """The RK4 update from the four slopes: the new angle and rate, their sine and cosine
    (offsets from the carried ones; ``flag`` marks a large step), ``ok`` 0 if they are not
    finite or the angle leaves ``theta_limit``."""
    w, s = L.w, L.s
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        th = T[_at(o + s.theta)]
        om = T[_at(o + s.omega)]
        h6 = C[PAR.dt, _at(i)] / 6.0
        th_new = th + h6 * (om + 2.0 * T[_at(o + w.t2)] + 2.0 * T[_at(o + w.t3)] + T[_at(o + w.t4)])
        om_new = om + h6 * (
            T[_at(o + w.k1)] + 2.0 * T[_at(o + w.k2)] + 2.0 * T[_at(o + w.k3)] + T[_at(o + w.k4)]
        )
        T[_at(o + w.th_new)] = th_new
        T[_at(o + w.om_new)] = om_new
        d = th_new - th
        sd, cm1 = _small_sin_cos(d)
        s0 = T[_at(o + s.sin_theta)]
        c0 = T[_at(o + s.cos_theta)]
        T[_at(o + w.sin_new)] = _shift_sin(s0, c0, sd, cm1)
        T[_at(o + w.cos_new)] = _shift_cos(s0, c0, sd, cm1)
        T[_at(o + w.flag)] = _select(abs(d) > OFFSET_MAX, 1.0, 0.0)
        bad = _finite(th_new) + _finite(om_new)
        ok = (bad == 0.0) & (abs(th_new) <= C[PAR.theta_limit, _at(i)])
        T[_at(o + w.ok)] = _select(ok, 1.0, 0.0)
    for q in range(L.chunk):
        o = tb + q
        if T[_at(o + w.flag)] != 0.0 and T[_at(o + w.active)] != 0.0:
            th_new = T[_at(o + w.th_new)]
            T[_at(o + w.sin_new)] = np.sin(th_new)
            T[_at(o + w.cos_new)] = np.cos(th_new)


@numba.njit(**_JIT, inline="always")
def _rk4(T, C, tb, lo, L):
    """The plant (25) over :math:`[t_k, t_k + dt]` with :math:`T_{in}` held: classical RK4,
    its four stages one function (:func:`_rk4_stage`; :math:`T_{dist}` at :math:`t`,
    :math:`t + dt/2`, :math:`t + dt/2`, :math:`t + dt`), then :func:`_rk4_update`."""
    w, s = L.w, L.s
    # k1 at (θ, ω); the next point θ + dt/2 ω, ω + dt/2 k1
    _rk4_stage(T, C, tb, lo, True, s.omega, s.sin_theta, w.td0, w.x_td0, w.k1, w.t2, 0.5, False, L)
    _sin_fallback(T, tb, L)
    # k2 at (θ + dt/2 ω, t2); the next point θ + dt/2 t2, ω + dt/2 k2
    _rk4_stage(
        T, C, tb, lo, False, w.t2, w.sin_a, w.td_half, w.x_td_half, w.k2, w.t3, 0.5, False, L
    )
    _sin_fallback(T, tb, L)
    # k3 at (θ + dt/2 t2, t3); the next point θ + dt t3, ω + dt k3
    _rk4_stage(
        T, C, tb, lo, False, w.t3, w.sin_a, w.td_half, w.x_td_half, w.k3, w.t4, 1.0, False, L
    )
    _sin_fallback(T, tb, L)
    # k4 at (θ + dt t3, t4)
    _rk4_stage(T, C, tb, lo, False, w.t4, w.sin_a, w.td1, w.x_td1, w.k4, w.t4, 1.0, True, L)
    _rk4_update(T, C, tb, lo, L)


@numba.njit(**_JIT, inline="always")
def _zoh(T, C, XN, tb, xb, lo, L):
    """Exact ZOH updates of the controller and the observer into ``XN``:
    :math:`x_{k+1} = A_d x_k + B_d e_k`, :math:`\\hat x_{k+1} = A_d \\hat x_k + B_d [v_{obs}, y]`."""
    nk, no, chl, w = L.nk, L.no, L.chl, L.w
    for a in range(nk):
        r0 = L.kd0 + a * (nk + 1)
        for q in range(L.chunk):
            i = lo + q
            o = tb + q
            acc = C[r0 + nk, _at(i)] * T[_at(o + w.e)]
            for b in range(nk):
                acc += C[r0 + b, _at(i)] * T[_at(o + L.xk + b * chl)]
            XN[_at(xb + a * chl + q)] = acc
    for a in range(no):
        r0 = L.od0 + a * (no + 2)
        for q in range(L.chunk):
            i = lo + q
            o = tb + q
            acc = (
                C[r0 + no, _at(i)] * T[_at(o + w.v_obs)] + C[r0 + no + 1, _at(i)] * T[_at(o + w.y)]
            )
            for b in range(no):
                acc += C[r0 + b, _at(i)] * T[_at(o + L.xo + b * chl)]
            XN[_at(xb + (nk + a) * chl + q)] = acc


@numba.njit(**_JIT, inline="always")
def _commit(T, C, XN, tb, xb, lo, nbuf, L):
    """Take the new state of a valid step; freeze the env at :math:`t_k` on divergence (no
    NaN is ever stored)."""
    w, s, chl = L.w, L.s, L.chl
    for q in range(L.chunk):
        i = lo + q
        o = tb + q
        x = xb + q
        bad = 0.0
        for a in range(L.nk + L.no):
            bad += _finite(XN[_at(x + a * chl)])
        act = T[_at(o + w.active)] != 0.0
        good = act & (T[_at(o + w.ok)] != 0.0) & (bad == 0.0)
        lost = act & ~good
        _hold(T, o + s.diverged, lost, 1.0)
        _hold(T, o + s.diverged_step, lost, T[_at(o + s.step)])
        r_re, r_im = rotate(
            T[_at(o + s.ref_re)],
            T[_at(o + s.ref_im)],
            C[PAR.ref_rot_re, _at(i)],
            C[PAR.ref_rot_im, _at(i)],
        )
        _hold(T, o + s.theta, good, T[_at(o + w.th_new)])
        _hold(T, o + s.omega, good, T[_at(o + w.om_new)])
        bl = good & (C[PAR.backlash, _at(i)] != 0.0)
        _hold(T, o + s.backlash_state, bl, T[_at(o + w.t_in)])
        for a in range(L.nk + L.no):  # (not _hold: a helper taking T in a loop costs a refcount)
            xa = T[_at(o + L.xk + a * chl)]
            T[_at(o + L.xk + a * chl)] = _select(good, XN[_at(x + a * chl)], xa)
        _hold(T, o + s.step, good, T[_at(o + s.step)] + 1.0)
        _hold(T, o + s.sin_theta, good, T[_at(o + w.sin_new)])
        _hold(T, o + s.cos_theta, good, T[_at(o + w.cos_new)])
        _hold(T, o + s.ref_re, good, r_re)
        _hold(T, o + s.ref_im, good, r_im)
        _hold(T, o + s.dist_re, good, T[_at(o + w.z1_re)])
        _hold(T, o + s.dist_im, good, T[_at(o + w.td1)])
        pos = T[_at(o + w.ring_pos)] + 1.0
        pos = _select(pos >= nbuf, 0.0, pos)
        _hold(T, o + w.ring_pos, good, pos)


#: The offsets one compiled kernel reads, compile-time constants of it (:func:`_kernel_rows`).
_KernelRows = collections.namedtuple(
    "_KernelRows",
    [
        "w",  # WK as offsets into T (row * chl)
        "s",  # ST as offsets into T
        "g",  # SIG as offsets into T
        "xk",  # first row of x_k in T (as an offset)
        "xo",  # first row of x̂ in T
        "nk",
        "no",
        "kd0",
        "od0",
        "co0",
        "cf0",
        "kdd",  # row of C holding the controller's D
        "b0",  # first delay-buffer row of X
        "chunk",
        "chl",  # row stride of the work spaces
        "ts",  # first row of T of the state copy
        "tg",  # first row of T of the signals copy
        "n_state",  # rows of X copied into T
        "n_sig",
        "n_t",  # rows of T per slot
    ],
)


def _kernel_rows(nk: int, no: int, chunk: int) -> _KernelRows:
    """The layout of the kernel for controller order ``nk``, observer order ``no`` and
    ``chunk``: the views of :data:`WORK`, :data:`STATE` and :data:`SIGNALS` as offsets into
    the work space ``T`` (their rows a compile-time distance ``chl`` apart)."""
    kd0, od0, co0, _ = const_rows(nk, no)
    chl = chunk + 8  # not a divisor of 4 kB
    ts = t_state_row(nk, no)
    tg = t_signal_row(nk, no)
    return _KernelRows(
        w=type(WK)(*(r * chl for r in WK)),
        s=type(ST)(*((ts + r) * chl for r in ST)),
        g=type(SIG)(*((tg + r) * chl for r in SIG)),
        xk=(ts + N_STATE) * chl,
        xo=(ts + N_STATE + nk) * chl,
        nk=nk,
        no=no,
        kd0=kd0,
        od0=od0,
        co0=co0,
        cf0=feedthrough_row(nk, no),
        kdd=kd0 + nk * (nk + 1) + nk,
        b0=N_STATE + nk + no,
        chunk=chunk,
        chl=chl,
        ts=ts,
        tg=tg,
        n_state=N_STATE + nk + no,
        n_sig=len(SIGNALS),
        n_t=tg + len(SIGNALS),
    )


def _make_kernel(stamp: int, nk: int, no: int, chunk: int):
    L = _kernel_rows(nk, no, chunk)

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def kernel(X, SG, C, residual, noise, traj, T, XN, EX, TD, ch_lo, ch_hi, slot):
        if stamp < 0:  # pragma: no cover - never true; keys the cache
            return
        n_env = noise.shape[0]
        n_sub = noise.shape[1]
        nbuf = X.shape[0] - L.b0
        record = traj.shape[1] > 0
        n_tab = EX.shape[2]
        # Chunks ch_lo..ch_hi-1 of envs, using work-space slot `slot`. A chunk's state and
        # signals are copied into the work space T, whose rows are a compile-time
        # distance apart; every sample is then a sequence of stages, each a loop over the
        # chunk's envs that touches only T, XN and the constants C. The branch-free ones
        # compile to SIMD code over envs; the ones with library calls or per-env control
        # flow (anchors, sensor, the rare Taylor fallbacks, recording) stay scalar.
        tb = slot * L.n_t * L.chl
        xb = slot * (nk + no) * L.chl
        for ch in range(ch_lo, ch_hi):
            lo = ch * chunk
            _load_chunk(T, X, SG, residual, tb, lo, n_env, nbuf, L)
            for j in range(n_sub):
                _sense(T, C, X, EX, TD, noise, tb, lo, j, n_env, nbuf, n_tab, L)
                _encoder(T, C, tb, lo, L)
                _controller(T, C, tb, lo, L)
                _sin_fallback(T, tb, L)
                _observer(T, C, tb, lo, L)
                _feedforward(T, C, tb, lo, L)
                _actuator(T, C, tb, lo, L)
                _take_sample(T, C, tb, lo, L)
                if record:
                    _record(traj, T, tb, lo, j, n_env, L)
                _rk4(T, C, tb, lo, L)
                _zoh(T, C, XN, tb, xb, lo, L)
                _commit(T, C, XN, tb, xb, lo, nbuf, L)
            _store_chunk(T, X, SG, tb, lo, L)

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
