"""The task of ``BacklashPendulumResidual``: action map, reward, observation and info, once.

:class:`ResidualTask` holds the per-episode bookkeeping of residual envs and turns the closed
loop's state into observations, rewards and infos. The single env
(:class:`~dob_env.envs.residual.BacklashPendulumResidualEnv`) and the native vector env
(:class:`~dob_env.envs.residual_vector.BacklashPendulumResidualVectorEnv`) both call it, so
they cannot drift apart; the envs keep only what differs (random generators, sensor-noise
blocks, autoreset).

One code path, two number types: with ``n_envs=None`` (the single env) every quantity is a
Python ``float``, so that a step costs microseconds; with ``n_envs=N`` it is an array of
shape ``(N,)``. The formulas use only arithmetic and :func:`_where`/:func:`_clip`, which
take either, so the floats of sub-env ``i`` are the single env's, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dob_env.envs.observation import (
    ACCEL_SCALE,
    ANGLE_SCALE,
    BACKLASH_WIDTH_SCALE,
    ERROR_SCALE,
    FREQ_SCALE,
    INNOVATION_SCALE,
    OBS_BOUND,
    RATE_SCALE,
    TORQUE_SCALE,
    observation_names,
)
from dob_env.sim import kernel as _k
from dob_env.sim.scenarios import Scenario

__all__ = [
    "INFO_DTYPES",
    "INFO_KEYS",
    "SIGNAL_INFO",
    "ResidualTask",
    "StepTerms",
    "episode_constants",
]

#: Keys of ``info`` (reset and step), in order.
INFO_KEYS = (
    "t",
    "e",
    "e_meas",
    "theta",
    "w_hat",
    "t_dist",
    "u",
    "v",
    "backlash_output",
    "residual",
    "correction",
    "reward_tracking",
    "reward_action",
    "reward_action_rate",
    "reward_divergence",
    "diverged",
    "clipped",
    "clipped_total",
    "at_bound",
    "at_bound_total",
)
#: info key -> signal column of the kernel (the other keys are task terms and flags).
SIGNAL_INFO = (
    ("t", _k.G_T),
    ("e", _k.G_ET),
    ("e_meas", _k.G_E),
    ("theta", _k.G_TH),
    ("w_hat", _k.G_W),
    ("t_dist", _k.G_TD),
    ("u", _k.G_U),
    ("v", _k.G_V),
    ("backlash_output", _k.G_TIN),
    ("residual", _k.G_R),
)
#: dtype of each info value in the vector env (floats elsewhere).
INFO_DTYPES = {
    **{k: np.float64 for k in INFO_KEYS},
    "diverged": np.bool_,
    "clipped": np.bool_,
    "clipped_total": np.int64,
    "at_bound_total": np.int64,
}


def episode_constants(s: Scenario) -> tuple[float, ...]:
    """Per-episode constants of the observation: reference ``(A ω, ω, φ)`` and privileged features.

    The reference rate is :math:`A\\omega\\cos(\\omega t + \\varphi)`, its acceleration
    :math:`-\\omega^2 y_{ref}`; the privileged features are ``(δ_K, backlash width, f_d)``,
    scaled.
    """
    ref = s.reference
    p = s.plant
    dk = (p.K_N - p.K_N_nominal) / p.r_K if p.r_K > 0 else 0.0
    width = (s.backlash.delta1 - s.backlash.delta2) if s.backlash.enabled else 0.0
    return (
        ref.amplitude * ref.omega,
        ref.omega,
        ref.phase,
        dk,
        width / BACKLASH_WIDTH_SCALE,
        s.disturbance.freq_hz / FREQ_SCALE,
    )


def _where(cond, a, b):
    """``np.where`` for arrays, ``a if cond else b`` for scalars."""
    if isinstance(cond, np.ndarray):
        return np.where(cond, a, b)
    return a if cond else b


def _clip(x, lo: float, hi: float):
    """``np.clip`` for arrays, ``min(max(x, lo), hi)`` for scalars."""
    if isinstance(x, np.ndarray):
        return np.clip(x, lo, hi)
    return min(max(x, lo), hi)


class StepTerms:
    """The reward terms and flags of one step (floats, or arrays of shape ``(N,)``)."""

    __slots__ = ("at_bound", "clipped", "diverged", "r_act", "r_div", "r_rate", "r_track")

    def __init__(self, r_track, r_act, r_rate, r_div, diverged, clipped, at_bound) -> None:
        self.r_track, self.r_act, self.r_rate, self.r_div = r_track, r_act, r_rate, r_div
        self.diverged, self.clipped, self.at_bound = diverged, clipped, at_bound

    @property
    def reward(self):
        """:math:`R` = tracking + action + action-rate + divergence terms."""
        return self.r_track + self.r_act + self.r_rate + self.r_div

    @classmethod
    def zeros(cls, n: int | None) -> StepTerms:
        """All-zero terms (the reset info)."""
        if n is None:
            return cls(0.0, 0.0, 0.0, 0.0, False, False, 0.0)
        z = np.zeros(n)
        f = np.zeros(n, bool)
        return cls(z, z, z, z, f, f, z)


class ResidualTask:
    """Action map, reward, observation and info of one (``n_envs=None``) or ``N`` residual envs.

    Parameters
    ----------
    settings : ResidualSettings
        The validated env arguments (:class:`dob_env.envs.residual.ResidualSettings`).
    n_envs : int or None
        ``None``: the single env (Python floats); ``N``: a vector env (arrays).

    Notes
    -----
    Per step: :meth:`correction` maps the actions to torques, the env runs the loop,
    :meth:`account` computes the reward terms from the loop's accumulators and advances
    the rate filter, :meth:`observe` builds the observations. :meth:`start` begins the
    episodes of some envs after their loop reset.
    """

    def __init__(self, settings, n_envs: int | None) -> None:
        st = settings
        self.n_envs = n_envs
        self.names = observation_names(st.privileged)
        self.dim = len(self.names)
        self._privileged = st.privileged
        self._scale = st.action_scale
        self._e2 = st.e_scale * st.e_scale
        self._c = st.action_cost
        self._cd = st.action_rate_cost
        self._pen = st.divergence_penalty
        self._alpha = st.rate_filter_alpha
        self._beta = 1.0 - self._alpha
        self._cdt = st.control_dt
        self._rate_mode = st.rate_estimate
        self._cos = math.cos if n_envs is None else np.cos
        self._cache: tuple[list, list] | None = None
        if n_envs is None:
            self.a_prev = 0.0
            self.clipped_total = 0
            self.at_bound_total = 0
            self._n_acc = self._se2_acc = self._y_prev = self._rate_f = 0.0
            self._observer_rate = True
            self._has_dob = True
            self._consts: list | np.ndarray = [0.0] * 6
        else:
            N = int(n_envs)
            self.a_prev = np.zeros(N)
            self.clipped_total = np.zeros(N, np.int64)
            self.at_bound_total = np.zeros(N, np.int64)
            self._n_acc = np.zeros(N)
            self._se2_acc = np.zeros(N)
            self._y_prev = np.zeros(N)
            self._rate_f = np.zeros(N)
            self._observer_rate = np.zeros(N, bool)
            self._has_dob = np.zeros(N, bool)
            self._consts = np.zeros((6, N))

    def _columns(self, state):
        """``(x, sig)`` indexable by column: lists of floats (single) or ``(rows, N)`` views.

        The single env's lists are read once per step (:meth:`account` or :meth:`start`
        refresh them; :meth:`observe` and :meth:`info` reuse them).
        """
        if self.n_envs is None:
            if self._cache is None:
                self._cache = (state.xs[:, 0].tolist(), state.sgs[:, 0].tolist())
            return self._cache
        N = self.n_envs
        return state.xs[:, :N], state.sgs[:, :N]

    # ---- episodes
    def start(self, idx, scenarios: Sequence[Scenario], gains: Sequence, state) -> None:
        """Begin the episodes of the envs ``idx`` (ignored by the single env) after a reset."""
        observer = [
            g is not None if self._rate_mode == "auto" else self._rate_mode == "observer"
            for g in gains
        ]
        rate0 = [s.initial_state()[1] for s in scenarios]  # the filter starts at the initial rate
        self._cache = None
        if self.n_envs is None:
            self._consts = list(episode_constants(scenarios[0]))
            self._observer_rate = observer[0]
            self._has_dob = gains[0] is not None
            self.a_prev = 0.0
            self.clipped_total = self.at_bound_total = 0
            self._n_acc = self._se2_acc = 0.0
            self._y_prev = float(state.sgs[_k.G_Y, 0])
            self._rate_f = float(rate0[0])
            return
        idx = np.asarray(idx, dtype=np.int64)
        self._consts[:, idx] = np.array([episode_constants(s) for s in scenarios]).T
        self._observer_rate[idx] = observer
        self._has_dob[idx] = [g is not None for g in gains]
        self.a_prev[idx] = 0.0
        self.clipped_total[idx] = 0
        self.at_bound_total[idx] = 0
        self._n_acc[idx] = 0.0
        self._se2_acc[idx] = 0.0
        self._y_prev[idx] = state.sgs[_k.G_Y, idx]
        self._rate_f[idx] = rate0

    # ---- step
    def correction(self, a):
        """``(a_clipped, torque, clipped)``: actions clipped to [-1, 1] and scaled [N m]."""
        clipped = (a > 1.0) | (a < -1.0)
        a = _clip(a, -1.0, 1.0)
        return a, a * self._scale, clipped

    def account(self, state, a, clipped, active=None) -> StepTerms:
        """Reward terms of the step just run, from the loop's accumulators; advance filters.

        ``active`` (vector env only: bool, shape ``(N,)``) marks the envs whose step counts
        (the others are about to be autoreset); default all.
        """
        self._cache = None
        x, sig = self._columns(state)
        n1 = x[_k.S_N] + 0.0  # a copy for arrays
        se1 = x[_k.S_SE2] + 0.0
        nb1 = x[_k.S_NBND] + 0.0
        samples = n1 - self._n_acc
        denom = _where(samples > 1.0, samples, 1.0)
        mse = (se1 - self._se2_acc) / denom
        at_bound = (nb1 - self.at_bound_total) / denom
        self._n_acc, self._se2_acc = n1, se1
        if self.n_envs is None:
            self.at_bound_total = int(nb1)
            self.clipped_total += int(clipped)
        else:
            self.at_bound_total = nb1.astype(np.int64)
            self.clipped_total += clipped if active is None else clipped & active
        diverged = x[_k.S_DIV] != 0.0
        r_track = -(mse / self._e2)
        torque = a * self._scale
        r_act = -(self._c * (torque * torque))
        d = torque - self.a_prev * self._scale
        r_rate = -(self._cd * (d * d))
        r_div = _where(diverged, -self._pen, 0.0)
        self.a_prev = a
        if self.n_envs is None:
            diff = not self._observer_rate
            any_diff = diff
        else:
            diff = ~self._observer_rate
            any_diff = bool(diff.any())
        if any_diff:
            y = sig[_k.G_Y]
            f = self._alpha * self._rate_f + self._beta * ((y - self._y_prev) / self._cdt)
            self._rate_f = _where(diff, f, self._rate_f)
            self._y_prev = _where(diff, y + 0.0, self._y_prev)
        return StepTerms(r_track, r_act, r_rate, r_div, diverged, clipped, at_bound)

    # ---- observation and info
    def observe(self, state) -> np.ndarray:
        """float32 observation: shape ``(dim,)`` (single) or ``(N, dim)`` (layout: the env docstring)."""
        _, sig = self._columns(state)
        c = self._consts
        rate = _where(self._observer_rate, sig[_k.G_YD], self._rate_f)
        w = c[1]
        vals = [
            sig[_k.G_E] / ERROR_SCALE,
            sig[_k.G_YREF] / ANGLE_SCALE,
            c[0] * self._cos(w * sig[_k.G_T] + c[2]) / RATE_SCALE,
            -(w * w) * sig[_k.G_YREF] / ACCEL_SCALE,
            sig[_k.G_W] / TORQUE_SCALE,
            sig[_k.G_WM] / TORQUE_SCALE,
            sig[_k.G_Y] / ANGLE_SCALE,
            rate / RATE_SCALE,
            _where(self._has_dob, (sig[_k.G_Y] - sig[_k.G_YH]) / INNOVATION_SCALE, 0.0),
            self.a_prev,
            sig[_k.G_R] / TORQUE_SCALE,
        ]
        if self._privileged:
            vals += [
                sig[_k.G_TH] / ANGLE_SCALE,
                sig[_k.G_OM] / RATE_SCALE,
                sig[_k.G_ET] / ERROR_SCALE,
                sig[_k.G_TD] / TORQUE_SCALE,
                c[3],
                c[4],
                c[5],
            ]
        if self.n_envs is None:
            if min(vals) < -OBS_BOUND or max(vals) > OBS_BOUND:
                vals = [_clip(v, -OBS_BOUND, OBS_BOUND) for v in vals]
            return np.array(vals, dtype=np.float32)
        o = np.stack(vals, axis=1)
        np.clip(o, -OBS_BOUND, OBS_BOUND, out=o)
        return o.astype(np.float32)

    def info(self, state, terms: StepTerms) -> dict:
        """Every :data:`INFO_KEYS` entry: Python scalars (single) or arrays of the vector dtypes."""
        _, sig = self._columns(state)
        info = {key: sig[col] for key, col in SIGNAL_INFO}
        info["correction"] = self.a_prev * self._scale
        info["reward_tracking"] = terms.r_track
        info["reward_action"] = terms.r_act
        info["reward_action_rate"] = terms.r_rate
        info["reward_divergence"] = terms.r_div
        info["diverged"] = terms.diverged
        info["clipped"] = terms.clipped
        info["clipped_total"] = self.clipped_total
        info["at_bound"] = terms.at_bound
        info["at_bound_total"] = self.at_bound_total
        if self.n_envs is None:
            return {key: _PY_TYPES[key](info[key]) for key in INFO_KEYS}
        return {key: np.array(info[key], dtype=INFO_DTYPES[key]) for key in INFO_KEYS}


#: Python type of each info value in the single env.
_PY_TYPES = {
    key: {np.bool_: bool, np.int64: int}.get(dtype, float) for key, dtype in INFO_DTYPES.items()
}
