"""The residual task's step in compiled code: reward, observation and info from the kernel's signals.

:class:`CompiledTask` is :class:`~dob_env.envs.residual_task.ResidualTask` with the per-step
work (:meth:`~dob_env.envs.residual_task.ResidualTask.account`, ``observe`` and ``info``)
done by one numba function, :func:`task_step`, that reads the closed loop's state and
signals and writes the observation and the info values into arrays the env allocates (one
float32 block and one float64 block per step: no per-key array, no Python float per
value). It keeps the episode bookkeeping of every env as rows of one float64 array
(:data:`TASK_ROWS`).

The observation is generated from the one table
(:data:`~dob_env.envs.observation.OBSERVATION_TABLE`): :func:`observation_program` turns
each entry into a row of ``(kind, signal row, scale)``, where ``kind`` is
:data:`KIND_SIGNAL` (the entry's ``signal`` divided by its ``scale``) or the code of one of
the quantities the task computes (:data:`COMPUTED`); an entry the compiled step does not
know raises at import. The info values follow :data:`~dob_env.envs.residual_task.INFO_KEYS`
and :data:`~dob_env.envs.residual_task.SIGNAL_INFO`.

The single env steps with one compiled call (:func:`fused_step1`, bound by
:meth:`CompiledTask.fused_step1`): the loop's kernel, then :func:`task_step`, on one float64
work buffer that holds the task rows, the constants, the observation program, the info block
and the residual torque (:func:`split_work`), so that the call unboxes a dozen arrays rather
than two calls' 23. The info dict is one literal (:func:`info_of_values`). The observation
stays a new array per step: a buffer the next step overwrites would break callers that keep
observations (replay buffers, lists of transitions), and copying one costs as much as
``np.empty``.

The formulas are those of :class:`ResidualTask`, operation for operation (same order, no
fast-math, ``math.cos``/``math.log1p`` as the single env calls them), so the numbers are
bit-identical to it; ``tests/test_residual_compiled.py`` compares the two paths in one run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np

from dob_env.envs.observation import OBS_BOUND, OBSERVATION_TABLE
from dob_env.envs.residual_task import (
    INFO_KEYS,
    SIGNAL_INFO,
    ResidualTask,
    StepTerms,
)
from dob_env.errors import ConfigError
from dob_env.sim.layout import SIG, SIGNAL_INDEX, ST

__all__ = [
    "COMPUTED",
    "INFO_ROWS",
    "KIND_SIGNAL",
    "TASK_ROWS",
    "CompiledTask",
    "fused_step1",
    "info_of_values",
    "observation_program",
    "split_work",
    "task_step",
    "work_size",
]

#: Rows of the task's per-env array: bookkeeping, episode constants, then this step's inputs.
TASK_ROWS = (
    "a_prev",
    "n_acc",
    "se2_acc",
    "y_prev",
    "rate_f",
    "clipped_total",
    "at_bound_total",
    "observer_rate",
    "has_dob",
    "table",
    "ref_amp_omega",
    "ref_omega",
    "ref_phase",
    "delta_K",
    "backlash_width",
    "disturbance_freq",
    "a",
    "clipped",
    "active",
    "ref_cos",
)
_P = {name: k for k, name in enumerate(TASK_ROWS)}
(
    A_PREV, N_ACC, SE2_ACC, Y_PREV, RATE_F, CLIPPED_TOTAL, AT_BOUND_TOTAL, OBSERVER_RATE,
    HAS_DOB, TABLE, C_AW, C_W, C_PHI, C_DK, C_WIDTH, C_FD, A_IN, CLIPPED_IN, ACTIVE_IN,
    REF_COS,
) = range(len(TASK_ROWS))  # fmt: skip

#: Kind of an observation entry that is a kernel signal divided by its scale.
KIND_SIGNAL = 0
#: Codes of the observation entries the task computes (not a kernel signal): the quantity
#: in its physical unit, divided by the entry's scale like the signals.
COMPUTED = {
    "reference_rate": 1,  # A ω cos(ω t + φ), or the kernel's ẏ_ref for a general reference
    "reference_accel": 2,  # −ω² y_ref, or the kernel's ÿ_ref
    "angle_rate_estimate": 3,  # the observer's ẏ̂ or the filtered difference
    "innovation": 4,  # y_meas − ŷ with a DOB, else 0
    "last_action": 5,  # a
    "delta_K": 6,  # (K_N − K̄N)/r_K
    "backlash_width": 7,  # Δ1 − Δ2 (0 if disabled)
    "disturbance_freq": 8,  # f_d
}

#: Rows of the info block: :data:`INFO_KEYS`, then the reward.
INFO_ROWS = (*INFO_KEYS, "reward")
_I = {name: k for k, name in enumerate(INFO_ROWS)}

# constants of the task: scalars of the settings, then the signal rows of SIGNAL_INFO
# (log_track: 0 quadratic, 1 log by math.log1p, 2 log by np.log1p after the call; numpy_cos:
# the reference's cos(ω t + φ) is np.cos's, in the ref_cos row, as the vector env's numpy path)
_K_SCALARS = (
    "scale", "e2", "log_track", "f2", "c", "cd", "pen", "alpha", "beta", "cdt", "numpy_cos",
)  # fmt: skip
_K_INFO = len(_K_SCALARS)


def observation_program(table=OBSERVATION_TABLE) -> np.ndarray:
    """``(len(table), 3)`` float64 rows ``(kind, signal row, scale)`` of the observation table.

    Raises
    ------
    KeyError
        For an entry that is neither a kernel signal nor one of :data:`COMPUTED`.
    """
    rows = []
    for e in table:
        if e.name in COMPUTED:
            rows.append((COMPUTED[e.name], -1, e.scale))
        elif e.signal is not None:
            rows.append((KIND_SIGNAL, SIGNAL_INDEX[e.signal], e.scale))
        else:
            raise KeyError(
                f"observation entry {e.name!r} has no kernel signal and no formula in "
                "dob_env.envs.residual_compiled.COMPUTED"
            )
    return np.array(rows, dtype=np.float64)


_PROGRAM = observation_program()
I_CORR, I_RT, I_RA, I_RR, I_RD = (
    _I["correction"],
    _I["reward_tracking"],
    _I["reward_action"],
    _I["reward_action_rate"],
    _I["reward_divergence"],
)
I_DIV, I_CL, I_CLT, I_AB, I_ABT, I_REW = (
    _I["diverged"],
    _I["clipped"],
    _I["clipped_total"],
    _I["at_bound"],
    _I["at_bound_total"],
    _I["reward"],
)
N_SIG_INFO = len(SIGNAL_INFO)
B = OBS_BOUND


_TASK_ROW_OF_KIND = (-1, -1, -1, -1, -1, A_PREV, C_DK, C_WIDTH, C_FD)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clip32(v):
    """``v`` clipped to the observation bound, as float32 (NaN passes)."""
    if v < -B:
        v = -B
    elif v > B:
        v = B
    return np.float32(v)


@numba.njit(cache=True, error_model="numpy")
def task_step(xs, sgs, P, K, prog, obs, info, n, dim, account):
    """Reward terms (``account``: 1), observation and info of the first ``n`` envs, in place.

    ``xs``/``sgs``: the loop's state and signals (rows, columns = envs); ``P``: the task
    rows (:data:`TASK_ROWS`), advanced when ``account``; ``K``: the settings' scalars and
    the info signal rows; ``prog``: :func:`observation_program`; ``obs``: flat float32
    ``(n * dim)``; ``info``: flat float64 ``(len(INFO_ROWS) * n)``, row-major by key.
    With ``account`` 0 the terms are zero (the reset info) and nothing advances.

    Each pass runs over the envs for a few rows at a time (the rows are contiguous in the
    envs; one pass over every row at once would stream from dozens of rows per env).
    """
    scale, e2, log_track, f2 = K[0], K[1], K[2], K[3]
    c, cd, pen, alpha, beta, cdt = K[4], K[5], K[6], K[7], K[8], K[9]
    numpy_cos = K[10] != 0.0
    rt, ra, rr, rd = I_RT * n, I_RA * n, I_RR * n, I_RD * n
    dv, cl, clt, ab, abt, rw = I_DIV * n, I_CL * n, I_CLT * n, I_AB * n, I_ABT * n, I_REW * n
    if account:
        for i in range(n):  # the tracking term and the samples at the bound
            n1 = xs[ST.n_samples, i] + 0.0
            se1 = xs[ST.sum_e2, i] + 0.0
            nb1 = xs[ST.n_at_bound, i] + 0.0
            samples = n1 - P[N_ACC, i]
            denom = samples if samples > 1.0 else 1.0
            mse = (se1 - P[SE2_ACC, i]) / denom
            info[ab + i] = (nb1 - P[AT_BOUND_TOTAL, i]) / denom
            P[N_ACC, i] = n1
            P[SE2_ACC, i] = se1
            P[AT_BOUND_TOTAL, i] = nb1
            if log_track == 1.0:
                info[rt + i] = -math.log1p(mse / f2)
            elif log_track == 2.0:
                info[rt + i] = mse / f2  # the caller takes -np.log1p of it
            else:
                info[rt + i] = -(mse / e2)
        for i in range(n):  # clipping, divergence
            clipped = P[CLIPPED_IN, i]
            if P[ACTIVE_IN, i] != 0.0:
                P[CLIPPED_TOTAL, i] += clipped
            info[cl + i] = clipped
            diverged = xs[ST.diverged, i] != 0.0
            info[dv + i] = 1.0 if diverged else 0.0
            info[rd + i] = -pen if diverged else 0.0
        for i in range(n):  # the action terms
            a = P[A_IN, i]
            torque = a * scale
            info[ra + i] = -(c * (torque * torque))
            d = torque - P[A_PREV, i] * scale
            info[rr + i] = -(cd * (d * d))
            P[A_PREV, i] = a
        for i in range(n):  # the difference rate filter
            if P[OBSERVER_RATE, i] == 0.0:
                y = sgs[SIG.y_meas, i]
                P[RATE_F, i] = alpha * P[RATE_F, i] + beta * ((y - P[Y_PREV, i]) / cdt)
                P[Y_PREV, i] = y + 0.0
        for i in range(n):
            info[rw + i] = info[rt + i] + info[ra + i] + info[rr + i] + info[rd + i]
    else:
        for k in (rt, ra, rr, rd, dv, cl, ab, rw):
            for i in range(n):
                info[k + i] = 0.0
    for i in range(n):
        info[clt + i] = P[CLIPPED_TOTAL, i]
        info[abt + i] = P[AT_BOUND_TOTAL, i]
        info[I_CORR * n + i] = P[A_PREV, i] * scale
    # observation, one entry (column) at a time
    for j in range(dim):
        kind = int(prog[j, 0])
        s = prog[j, 2]
        if kind == KIND_SIGNAL:
            row = int(prog[j, 1])
            for i in range(n):
                obs[i * dim + j] = _clip32(sgs[row, i] / s)
        elif kind == 1:  # reference rate
            for i in range(n):
                if P[TABLE, i] != 0.0:
                    v = sgs[SIG.ydot_ref, i]
                else:
                    if numpy_cos:
                        cs = P[REF_COS, i]
                    else:
                        cs = math.cos(P[C_W, i] * sgs[SIG.t, i] + P[C_PHI, i])
                    v = P[C_AW, i] * cs
                obs[i * dim + j] = _clip32(v / s)
        elif kind == 2:  # reference acceleration
            for i in range(n):
                if P[TABLE, i] != 0.0:
                    v = sgs[SIG.yddot_ref, i]
                else:
                    w = P[C_W, i]
                    v = -(w * w) * sgs[SIG.y_ref, i]
                obs[i * dim + j] = _clip32(v / s)
        elif kind == 3:  # rate estimate
            for i in range(n):
                if P[OBSERVER_RATE, i] != 0.0:
                    v = sgs[SIG.ydot_hat, i]
                else:
                    v = P[RATE_F, i]
                obs[i * dim + j] = _clip32(v / s)
        elif kind == 4:  # innovation
            for i in range(n):
                if P[HAS_DOB, i] != 0.0:
                    obs[i * dim + j] = _clip32((sgs[SIG.y_meas, i] - sgs[SIG.y_hat, i]) / s)
                else:
                    obs[i * dim + j] = 0.0
        else:  # a task row
            row = _TASK_ROW_OF_KIND[kind]
            for i in range(n):
                obs[i * dim + j] = _clip32(P[row, i] / s)
    # info: the signals
    for k in range(N_SIG_INFO):
        row = int(K[_K_INFO + k])
        for i in range(n):
            info[k * n + i] = sgs[row, i]


def _check_layout() -> None:
    """The compiled info rows follow INFO_KEYS and SIGNAL_INFO (fails at import if not)."""
    sig_keys = tuple(key for key, _ in SIGNAL_INFO)
    if INFO_KEYS[:N_SIG_INFO] != sig_keys:
        raise AssertionError("INFO_KEYS must start with the keys of SIGNAL_INFO")


_check_layout()
_BOOL_INFO = tuple(k for k in ("diverged", "clipped") if k in INFO_KEYS)
_INT_INFO = ("clipped_total", "at_bound_total")


def info_of_values(v: list, clipped: bool) -> tuple[float, bool, dict]:
    """``(reward, diverged, info)`` of the single env from the info block's values ``v``.

    ``v``: the values of :data:`INFO_ROWS` (a list or tuple of floats). The dict is one literal (Python builds it
    presized, without a key look-up per entry: a third cheaper than ``dict(zip(...))``);
    :func:`_check_info_literal` checks at import that its keys are :data:`INFO_KEYS`, in
    order.
    """
    t, e, em, th, wh, td, u, vv, bo, res, corr, rt, ra, rr, rd, dv, _, ct, ab, abt, rew = v
    div = dv != 0.0
    info = {
        "t": t, "e": e, "e_meas": em, "theta": th, "w_hat": wh, "t_dist": td, "u": u, "v": vv,
        "backlash_output": bo, "residual": res, "correction": corr, "reward_tracking": rt,
        "reward_action": ra, "reward_action_rate": rr, "reward_divergence": rd,
        "diverged": div, "clipped": clipped, "clipped_total": int(ct), "at_bound": ab,
        "at_bound_total": int(abt),
    }  # fmt: skip
    return rew, div, info


def _check_info_literal() -> None:
    """:func:`info_of_values` names the values of :data:`INFO_ROWS` (fails at import if not)."""
    v = [float(k + 1) for k in range(len(INFO_ROWS))]
    rew, _, d = info_of_values(v, False)
    if tuple(d) != INFO_KEYS or rew != v[I_REW]:
        raise AssertionError("info_of_values must list INFO_KEYS in order")
    for k, key in enumerate(INFO_KEYS):
        if key != "clipped" and float(d[key]) != (1.0 if key == "diverged" else v[k]):
            raise AssertionError(f"info_of_values: {key!r} is not the value of its row")


_check_info_literal()


def _count_row(row: int, doc: str) -> property:
    """A per-episode count of :class:`CompiledTask` read from its task row ``row``.

    An int for the single env, int64 per env otherwise; assignments (``ResidualTask.__init__``
    sets the counts) are ignored, the rows are the state.
    """

    def get(self):
        v = self._row(row)
        return int(v) if self.n_envs is None else v.astype(np.int64)

    def set_(self, value) -> None:
        pass

    return property(get, set_, doc=doc)


class CompiledTask(ResidualTask):
    """:class:`ResidualTask` whose step runs in :func:`task_step` (same numbers, bit for bit).

    The per-env bookkeeping lives in :attr:`rows` (:data:`TASK_ROWS` x envs); the
    attributes of :class:`ResidualTask` (``a_prev``, ``clipped_total``, ...) are read from
    it. :meth:`step` replaces ``account`` + ``observe`` + ``info``.
    """

    def __init__(self, settings, n_envs: int | None) -> None:
        super().__init__(settings, n_envs)
        st = settings
        self._n = 1 if n_envs is None else int(n_envs)
        self.rows = np.zeros((len(TASK_ROWS), self._n))
        self.consts = np.array(
            [
                st.action_scale,
                st.e_scale * st.e_scale,
                (1.0 if n_envs is None else 2.0) if st.tracking_reward == "log" else 0.0,
                st.e_floor * st.e_floor,
                st.action_cost,
                st.action_rate_cost,
                st.divergence_penalty,
                self._alpha,
                self._beta,
                st.control_dt,
                0.0 if n_envs is None else 1.0,
                *(float(col) for _, col in SIGNAL_INFO),
            ]
        )
        self.program = _PROGRAM
        self._info1 = np.zeros(len(INFO_ROWS))
        self.work = None
        if n_envs is None:  # one buffer for the fused step (fewer arrays to unbox)
            self.work = np.zeros(work_size())
            parts = split_work(self.work)[:4]
            arrays = (self.rows, self.consts, self.program, self._info1)
            for view, arr in zip(parts, arrays, strict=True):
                view[...] = arr
            self._views()
        self.rows[ACTIVE_IN] = 1.0

    def _views(self) -> None:
        """The rows, constants, program and info block as views of :attr:`work`."""
        self.rows, self.consts, self.program, self._info1 = split_work(self.work)[:4]

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.work is not None:  # a copy or unpickled: the views are copies now
            self._views()
        self._xs = self._sgs = None

    # ---- the bookkeeping of ResidualTask, read from the rows
    def _row(self, k: int):
        return float(self.rows[k, 0]) if self.n_envs is None else self.rows[k]

    @property
    def a_prev(self):
        """The last (clipped) action of each env."""
        return self._row(A_PREV)

    @a_prev.setter
    def a_prev(self, value) -> None:
        pass  # set through the rows (ResidualTask.__init__ assigns it)

    clipped_total = _count_row(CLIPPED_TOTAL, "Clipped actions this episode.")
    at_bound_total = _count_row(AT_BOUND_TOTAL, "Samples at ``residual_limit`` this episode.")

    # ---- episodes
    def start(self, idx, scenarios: Sequence, gains: Sequence, state) -> None:
        """Begin the episodes of the envs ``idx`` (``[0]`` for the single env) after a reset."""
        idx = np.array([0] if self.n_envs is None else idx, dtype=np.int64)
        if self.shaper is not None:
            self.shaper.start(idx, scenarios, gains)
        P = self.rows
        for i, s, g in zip(idx.tolist(), scenarios, gains, strict=True):
            if self._rate_mode == "auto":
                observer = g is not None
            else:
                observer = self._rate_mode == "observer"
            ref, p = s.reference, s.plant
            P[OBSERVER_RATE, i] = observer
            P[HAS_DOB, i] = g is not None
            P[TABLE, i] = not s.is_sine
            P[C_AW, i] = ref.amplitude * ref.omega
            P[C_W, i] = ref.omega
            P[C_PHI, i] = ref.phase
            P[C_DK, i] = (p.K_N - p.K_N_nominal) / p.r_K if p.r_K > 0 else 0.0
            P[C_WIDTH, i] = (s.backlash.delta1 - s.backlash.delta2) if s.backlash.enabled else 0.0
            P[C_FD, i] = s.disturbance.freq_hz
            P[RATE_F, i] = s.initial_state()[1]  # the filter starts at the initial rate
        for k in (A_PREV, CLIPPED_TOTAL, AT_BOUND_TOTAL, N_ACC, SE2_ACC):
            P[k, idx] = 0.0
        P[Y_PREV, idx] = state.sgs[SIG.y_meas, idx]
        self._xs, self._sgs = state.xs, state.sgs

    # ---- step
    def _run(self, state, account: int) -> tuple[np.ndarray, np.ndarray]:
        n = self._n
        P = self.rows
        if self.n_envs is not None:  # the numpy path's cos (np.cos may differ from libm's)
            np.cos(P[C_W] * state.sgs[SIG.t, :n] + P[C_PHI], out=P[REF_COS])
        obs = np.empty((n, self.dim), np.float32)
        info = np.empty((len(INFO_ROWS), n))
        task_step(
            state.xs, state.sgs, self.rows, self.consts, self.program,
            obs.reshape(-1), info.reshape(-1), n, self.dim, account,
        )  # fmt: skip
        if account and self.consts[2] == 2.0:  # the numpy path's log1p and sum
            info[I_RT] = -np.log1p(info[I_RT])
            info[I_REW] = info[I_RT] + info[I_RA] + info[I_RR] + info[I_RD]
        return obs, info

    def step(self, state, a, clipped, active=None):
        """``(obs, reward, diverged, info)`` of the step just run (see :meth:`account`).

        Single env: ``a`` and ``clipped`` are scalars, the info is the dict of Python
        scalars; vector env: arrays of shape ``(N,)`` and the dict of arrays.
        """
        P = self.rows
        P[A_IN] = a
        P[CLIPPED_IN] = clipped
        P[ACTIVE_IN] = 1.0 if active is None else active
        obs, info = self._run(state, 1)
        if self.n_envs is None:
            vals = info[:, 0].tolist()
            d = dict(zip(INFO_ROWS, vals, strict=True))
            reward = d.pop("reward")
            d["diverged"] = div = d["diverged"] != 0.0
            d["clipped"] = d["clipped"] != 0.0
            d["clipped_total"] = int(d["clipped_total"])
            d["at_bound_total"] = int(d["at_bound_total"])
            return obs[0], reward, div, d
        d = self._info_dict(info)
        return obs, info[I_REW], d["diverged"], d

    def step1(self, a: float, clipped: bool):
        """:meth:`step` of the single env (``n_envs=None``) on the state :meth:`start` saw.

        The floats and the info dict of :meth:`step`, with the fewest Python operations:
        the inputs go into the task rows, one compiled call, one ``tolist``.
        """
        P = self.rows
        P[A_IN, 0] = a
        P[CLIPPED_IN, 0] = clipped
        obs = np.empty(self.dim, np.float32)
        info = self._info1
        task_step(self._xs, self._sgs, P, self.consts, self.program, obs, info, 1, self.dim, 1)
        v = info.tolist()
        d = dict(zip(INFO_KEYS, v, strict=False))  # the last value, the reward, is left out
        d["diverged"] = div = v[I_DIV] != 0.0
        d["clipped"] = clipped
        d["clipped_total"] = int(v[I_CLT])
        d["at_bound_total"] = int(v[I_ABT])
        return obs, v[I_REW], div, d

    def fused_step1(self, parts: tuple):
        """``step(a, clipped, r, noise, pos)``: :meth:`step1` with the loop's step in the call.

        ``parts``: :meth:`~dob_env.sim.simulation.ClosedLoop.kernel_parts` of the single
        env's loop and state; ``r``: the residual torque of the step [N m];
        ``noise[pos]``: the step's ``(1, n_substeps)`` standard normals. Returns what
        :meth:`step1` returns after the loop's step (the same numbers: the same compiled
        code in one call, with fewer arrays to unbox and no Python between).
        """
        if self.n_envs is not None:
            raise ConfigError("n_envs", "fused_step1 is the single env's")
        kern, xs, sgs, C, T, XN, EX, TD, n_chunks = parts
        run = fused_step1(kern)
        W, dim = self.work, self.dim
        empty, f32 = np.empty, np.float32

        def step(a: float, clipped: bool, r: float, noise: np.ndarray, pos: int):
            obs = empty(dim, f32)
            v = run(xs, sgs, C, noise, pos, T, XN, EX, TD, n_chunks, W, obs, a,
                    1.0 if clipped else 0.0, r)  # fmt: skip
            reward, div, d = info_of_values(v, clipped)
            return obs, reward, div, d

        return step

    @staticmethod
    def _info_dict(info: np.ndarray) -> dict:
        d = dict(zip(INFO_KEYS, info, strict=False))
        for key in _BOOL_INFO:
            d[key] = d[key] != 0.0
        for key in _INT_INFO:
            d[key] = d[key].astype(np.int64)
        return d

    def account(self, state, a, clipped, active=None) -> StepTerms:  # pragma: no cover
        """Not used: :meth:`step` accounts, observes and reports at once."""
        raise NotImplementedError("CompiledTask.step replaces account/observe/info")

    def observe(self, state) -> np.ndarray:
        """float32 observation: shape ``(dim,)`` (single) or ``(N, dim)``."""
        obs, _ = self._run(state, 0)
        return obs[0] if self.n_envs is None else obs

    def info(self, state, terms: StepTerms) -> dict:
        """The reset info (all-zero ``terms``; :meth:`step` gives the step's)."""
        _, info = self._run(state, 0)
        if self.n_envs is None:
            d = dict(zip(INFO_ROWS, info[:, 0].tolist(), strict=True))
            d.pop("reward")
            for key in _BOOL_INFO:
                d[key] = d[key] != 0.0
            for key in _INT_INFO:
                d[key] = int(d[key])
            return d
        return self._info_dict(info)


_FUSED: dict[int, object] = {}
_N_K = _K_INFO + N_SIG_INFO
_N_P = len(TASK_ROWS)
_N_I = len(INFO_ROWS)


_N_PROG = len(_PROGRAM)


def work_size() -> int:
    """Length of the single env's work buffer (:func:`split_work`)."""
    return _N_P + _N_K + 3 * _N_PROG + _N_I + 1


@numba.njit(cache=True)
def split_work(W):
    """Views of the single env's work buffer ``W``: ``(rows, consts, program, info, residual)``.

    The task rows (:data:`TASK_ROWS` x 1), the settings' constants, the observation
    program (:func:`observation_program`, every entry of the table), the info block (:data:`INFO_ROWS`) and the residual torque
    (``(1,)``) the kernel reads, in this order.
    """
    o1 = _N_P
    o2 = o1 + _N_K
    o3 = o2 + 3 * _N_PROG
    o4 = o3 + _N_I
    return (
        W[:o1].reshape((_N_P, 1)),
        W[o1:o2],
        W[o2:o3].reshape((_N_PROG, 3)),
        W[o3:o4],
        W[o4 : o4 + 1],
    )


def fused_step1(kern):
    """One compiled call for the single env: the kernel ``kern``, then :func:`task_step`.

    ``run(xs, sgs, C, noise, pos, T, XN, EX, TD, n_chunks, W, obs, a, clipped, r)``
    puts the action ``a`` and ``clipped`` (1.0/0.0) in the task rows and the residual
    torque ``r`` in the residual buffer (views of the work buffer ``W``,
    :func:`split_work`), advances the loop by ``noise[pos]`` (``(1, n_substeps)``) and
    writes the observation and the info values of the step (also returned, a tuple of
    floats), as the two calls in turn would (the same code, so the same numbers); one call
    unboxes fewer arrays than two.
    """
    key = id(kern)
    fn = _FUSED.get(key)
    if fn is None or fn[0] is not kern:
        fn = _FUSED[key] = (kern, _make_fused(kern))
    return fn[1]


@numba.njit(cache=True, inline="always")
def _values(v):
    """The info block ``v`` (:data:`INFO_ROWS`) as a tuple of floats: cheaper than ``tolist``."""
    return (
        v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], v[11], v[12],
        v[13], v[14], v[15], v[16], v[17], v[18], v[19], v[20],
    )  # fmt: skip


if _N_I != 21:  # pragma: no cover - fails at import when INFO_ROWS changes
    raise AssertionError("_values lists the 21 rows of INFO_ROWS")


def _make_fused(kern):
    @numba.njit(cache=True, error_model="numpy")
    def run(xs, sgs, C, noise, pos, T, XN, EX, TD, n_chunks, W, obs, a, cl, r):
        dim = obs.shape[0]
        P, K, prog, info, residual = split_work(W)
        P[A_IN, 0] = a
        P[CLIPPED_IN, 0] = cl
        residual[0] = r
        traj = np.empty((1, 0, sgs.shape[0]))
        kern(xs, sgs, C, residual, noise[pos], traj, T, XN, EX, TD, 0, n_chunks, 0)
        task_step(xs, sgs, P, K, prog, obs, info, 1, dim, 1)
        return _values(info)

    return run
