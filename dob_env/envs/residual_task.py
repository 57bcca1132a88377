"""The task of ``BacklashPendulumResidual``: action map, reward, observation and info, once.

:class:`ResidualTask` holds the per-episode bookkeeping of ``N`` residual envs as arrays of
shape ``(N,)`` and turns the closed loop's state into observations, rewards and infos. The
single env (:class:`~dob_env.envs.residual.BacklashPendulumResidualEnv`, ``N = 1``) and the
native vector env (:class:`~dob_env.envs.residual_vector.BacklashPendulumResidualVectorEnv`)
both call it, so they cannot drift apart; the envs keep only what differs (random
generators, sensor-noise blocks, autoreset).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dob_env import kernel as _k
from dob_env.envs.observation import (
    ACCEL_SCALE,
    ANGLE_SCALE,
    BACKLASH_WIDTH_SCALE,
    ERROR_SCALE,
    FREQ_SCALE,
    OBS_BOUND,
    RATE_SCALE,
    TORQUE_SCALE,
    observation_names,
)
from dob_env.scenarios import Scenario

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


class StepTerms:
    """The reward terms and flags of one step, arrays of shape ``(N,)``."""

    __slots__ = ("at_bound", "clipped", "diverged", "r_act", "r_div", "r_rate", "r_track")

    def __init__(self, r_track, r_act, r_rate, r_div, diverged, clipped, at_bound) -> None:
        self.r_track, self.r_act, self.r_rate, self.r_div = r_track, r_act, r_rate, r_div
        self.diverged, self.clipped, self.at_bound = diverged, clipped, at_bound

    @property
    def reward(self) -> np.ndarray:
        """:math:`R` = tracking + action + action-rate + divergence terms."""
        return self.r_track + self.r_act + self.r_rate + self.r_div

    @classmethod
    def zeros(cls, n: int) -> StepTerms:
        """All-zero terms (the reset info)."""
        z = np.zeros(n)
        f = np.zeros(n, bool)
        return cls(z, z, z, z, f, f, z)


class ResidualTask:
    """Action map, reward, observation and info of ``n_envs`` residual envs.

    Parameters
    ----------
    settings : ResidualSettings
        The validated env arguments (:class:`dob_env.envs.residual.ResidualSettings`).
    n_envs : int
        Number of envs whose bookkeeping this task holds.

    Notes
    -----
    Per step: :meth:`correction` maps the actions to torques, the env runs the loop,
    :meth:`account` computes the reward terms from the loop's accumulators and advances
    the rate filter, :meth:`observe` builds the observations. :meth:`start` begins the
    episodes of some envs after their loop reset.
    """

    def __init__(self, settings, n_envs: int) -> None:
        st = settings
        self.n_envs = N = int(n_envs)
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
        self.a_prev = np.zeros(N)
        self.clipped_total = np.zeros(N, np.int64)
        self.at_bound_total = np.zeros(N, np.int64)
        self._n_acc = np.zeros(N)
        self._se2_acc = np.zeros(N)
        self._y_prev = np.zeros(N)
        self._rate_f = np.zeros(N)
        self._observer_rate = np.zeros(N, bool)
        self._consts = np.zeros((6, N))

    # ---- episodes
    def start(self, idx, scenarios: Sequence[Scenario], gains: Sequence, state) -> None:
        """Begin the episodes of the envs ``idx`` (their loops were just reset)."""
        idx = np.asarray(idx, dtype=np.int64)
        self._consts[:, idx] = np.array([episode_constants(s) for s in scenarios]).T
        if self._rate_mode == "auto":
            self._observer_rate[idx] = [g is not None for g in gains]
        else:
            self._observer_rate[idx] = self._rate_mode == "observer"
        self.a_prev[idx] = 0.0
        self.clipped_total[idx] = 0
        self.at_bound_total[idx] = 0
        self._n_acc[idx] = 0.0
        self._se2_acc[idx] = 0.0
        self._y_prev[idx] = state.sgs[_k.G_Y, idx]
        # the difference filter starts at the initial rate, like the observer's states
        self._rate_f[idx] = [s.initial_state()[1] for s in scenarios]

    # ---- step
    def correction(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(a_clipped, torque, clipped)``: actions clipped to [-1, 1] and scaled [N m]."""
        clipped = (a > 1.0) | (a < -1.0)
        a = np.clip(a, -1.0, 1.0)
        return a, a * self._scale, clipped

    def account(self, state, a: np.ndarray, clipped: np.ndarray, active=None) -> StepTerms:
        """Reward terms of the step just run, from the loop's accumulators; advance filters.

        ``active`` (bool, shape ``(N,)``) marks the envs whose step counts (the others are
        about to be autoreset); default all.
        """
        x, sig = state.x, state.sig
        n1 = x[:, _k.S_N].copy()
        se1 = x[:, _k.S_SE2].copy()
        nb1 = x[:, _k.S_NBND].astype(np.int64)
        samples = n1 - self._n_acc
        mse = (se1 - self._se2_acc) / np.maximum(samples, 1.0)
        at_bound = (nb1 - self.at_bound_total) / np.maximum(samples, 1.0)
        self._n_acc, self._se2_acc = n1, se1
        self.at_bound_total = nb1
        counted = clipped if active is None else clipped & active
        self.clipped_total += counted
        diverged = x[:, _k.S_DIV] != 0.0
        r_track = -(mse / self._e2)
        torque = a * self._scale
        r_act = -(self._c * (torque * torque))
        d = torque - self.a_prev * self._scale
        r_rate = -(self._cd * (d * d))
        r_div = np.where(diverged, -self._pen, 0.0)
        self.a_prev = a
        diff = ~self._observer_rate
        if diff.any():
            y = sig[:, _k.G_Y]
            f = self._alpha * self._rate_f + self._beta * ((y - self._y_prev) / self._cdt)
            self._rate_f = np.where(diff, f, self._rate_f)
            self._y_prev = np.where(diff, y, self._y_prev)
        return StepTerms(r_track, r_act, r_rate, r_div, diverged, clipped, at_bound)

    # ---- observation and info
    def observe(self, state) -> np.ndarray:
        """Observations of every env, float32 of shape ``(N, dim)`` (layout: the env docstring)."""
        sig = state.sig
        c = self._consts
        rate = np.where(self._observer_rate, sig[:, _k.G_YD], self._rate_f)
        w = c[1]
        o = np.empty((self.n_envs, self.dim))
        o[:, 0] = sig[:, _k.G_E] / ERROR_SCALE
        o[:, 1] = sig[:, _k.G_YREF] / ANGLE_SCALE
        o[:, 2] = c[0] * np.cos(w * sig[:, _k.G_T] + c[2]) / RATE_SCALE
        o[:, 3] = -(w * w) * sig[:, _k.G_YREF] / ACCEL_SCALE
        o[:, 4] = sig[:, _k.G_W] / TORQUE_SCALE
        o[:, 5] = sig[:, _k.G_Y] / ANGLE_SCALE
        o[:, 6] = rate / RATE_SCALE
        o[:, 7] = self.a_prev
        o[:, 8] = sig[:, _k.G_R] / TORQUE_SCALE
        if self._privileged:
            o[:, 9] = sig[:, _k.G_TH] / ANGLE_SCALE
            o[:, 10] = sig[:, _k.G_OM] / RATE_SCALE
            o[:, 11] = sig[:, _k.G_ET] / ERROR_SCALE
            o[:, 12] = sig[:, _k.G_TD] / TORQUE_SCALE
            o[:, 13] = c[3]
            o[:, 14] = c[4]
            o[:, 15] = c[5]
        np.clip(o, -OBS_BOUND, OBS_BOUND, out=o)
        return o.astype(np.float32)

    def info_arrays(self, state, terms: StepTerms) -> dict[str, np.ndarray]:
        """Every :data:`INFO_KEYS` entry as an array of shape ``(N,)`` (copies)."""
        sig = state.sig
        info = {key: sig[:, col].copy() for key, col in SIGNAL_INFO}
        info["correction"] = self.a_prev * self._scale
        info["reward_tracking"] = terms.r_track
        info["reward_action"] = terms.r_act
        info["reward_action_rate"] = terms.r_rate
        info["reward_divergence"] = terms.r_div
        info["diverged"] = terms.diverged
        info["clipped"] = terms.clipped
        info["clipped_total"] = self.clipped_total.copy()
        info["at_bound"] = terms.at_bound
        info["at_bound_total"] = self.at_bound_total.copy()
        return {key: np.asarray(info[key], dtype=INFO_DTYPES[key]) for key in INFO_KEYS}

    def info_scalars(self, state, terms: StepTerms) -> dict:
        """The info of env 0 as Python ``float``/``bool``/``int`` (the single env's info)."""
        arrays = self.info_arrays(state, terms)
        return {key: value[0].item() for key, value in arrays.items()}
