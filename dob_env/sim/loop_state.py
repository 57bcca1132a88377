"""The state of N sampled-data loops and the metrics their kernel accumulates.

:class:`LoopState` owns the kernel's env-major arrays (:mod:`dob_env.sim.kernel`) and shows
them as named ``(N, ...)`` views; :class:`LoopMetrics` reads the accumulators.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dob_env.errors import ConfigError
from dob_env.sim.layout import N_STATE, SIGNAL_INDEX, SIGNALS, ST

__all__ = ["LoopMetrics", "LoopState"]


@dataclass
class LoopState:
    """Mutable state of ``N`` loops; :meth:`ClosedLoop.step` updates it in place.

    The kernel keeps the state env-major (one column per loop, rows padded to ``M >= N``
    columns, see :mod:`dob_env.sim.kernel`); :attr:`x` and :attr:`sig` are ``(N, ...)`` views
    of that storage (writes through them reach the kernel).

    Attributes
    ----------
    xs : ndarray, shape (S, M)
        :data:`~dob_env.sim.kernel.STATE` rows, controller state, observer state, delay buffer.
    sgs : ndarray, shape (len(SIGNALS), M)
        Signals of the latest sampling instant (see :data:`~dob_env.sim.kernel.SIGNALS`).
    n_ctrl, n_obs : int
        Controller and observer orders (padded to the batch maximum).
    dt : ndarray, shape (N,)
        Sample times.
    """

    xs: np.ndarray
    sgs: np.ndarray
    n_ctrl: int
    n_obs: int
    dt: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """State, shape (N, S) (a view): row i is loop i."""
        views = self.__dict__.get("_views")
        if views is None or views[0] is not self.xs or views[1] is not self.sgs:
            views = self._make_views()
        return views[2]

    @property
    def sig(self) -> np.ndarray:
        """Signals of the latest sampling instant, shape (N, len(SIGNALS)) (a view)."""
        views = self.__dict__.get("_views")
        if views is None or views[0] is not self.xs or views[1] is not self.sgs:
            views = self._make_views()
        return views[3]

    def _make_views(self) -> tuple:
        n = self.dt.shape[0]
        views = (self.xs, self.sgs, self.xs[:, :n].T, self.sgs[:, :n].T)
        self.__dict__["_views"] = views
        return views

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_views", None)  # views are rebuilt on the unpickled arrays
        return state

    @property
    def n_envs(self) -> int:
        """Number of loops."""
        return self.dt.shape[0]

    @property
    def step_count(self) -> np.ndarray:
        """Samples taken so far, k (int array)."""
        return self.x[:, ST.step].astype(np.int64)

    @property
    def n_samples(self) -> np.ndarray:
        """Samples the metrics accumulated so far (frozen at a divergence; int array)."""
        return self.x[:, ST.n_samples].astype(np.int64)

    @property
    def t(self) -> np.ndarray:
        """Current time :math:`k\\,dt` of each loop [s]."""
        return self.x[:, ST.step] * self.dt

    @property
    def theta(self) -> np.ndarray:
        """Pendulum angle θ [rad]."""
        return self.x[:, ST.theta]

    @property
    def omega(self) -> np.ndarray:
        """Pendulum rate θ̇ [rad/s]."""
        return self.x[:, ST.omega]

    @property
    def backlash_output(self) -> np.ndarray:
        """State of the play operator (last actuator output when backlash is on)."""
        return self.x[:, ST.backlash_state]

    @property
    def diverged(self) -> np.ndarray:
        """Boolean flags: ``|θ|`` passed ``theta_limit`` or a value went non-finite."""
        return self.x[:, ST.diverged] != 0.0

    @property
    def x_ctrl(self) -> np.ndarray:
        """Controller state, shape (N, n_ctrl) (a view)."""
        return self.x[:, N_STATE : N_STATE + self.n_ctrl]

    @property
    def x_obs(self) -> np.ndarray:
        """Observer state :math:`\\hat x = [\\hat x_p; \\hat x_w]` (tf2ss), shape (N, n_obs) (a view)."""
        o = N_STATE + self.n_ctrl
        return self.x[:, o : o + self.n_obs]

    def signal(self, name: str) -> np.ndarray:
        """Column ``name`` of :attr:`sig` (a view), e.g. ``"w_hat"`` or ``"e"``."""
        if name not in SIGNAL_INDEX:
            raise ConfigError("signal", f"unknown signal {name!r}; known: {list(SIGNALS)}")
        return self.sig[:, SIGNAL_INDEX[name]]

    def copy(self) -> LoopState:
        """Deep copy."""
        return LoopState(self.xs.copy(), self.sgs.copy(), self.n_ctrl, self.n_obs, self.dt.copy())


@dataclass(frozen=True)
class LoopMetrics:
    """Metrics accumulated by the kernel over the samples taken, one entry per loop.

    Attributes
    ----------
    n_samples : ndarray of int
        Samples accumulated (fewer than the run if the loop diverged).
    rms_e, max_abs_e : ndarray
        RMS and peak of the true tracking error :math:`y_{ref} - \\theta`.
    rms_e_meas : ndarray
        RMS of the measured error :math:`y_{ref} - y_{meas}` the controller sees.
    rms_u, rms_v : ndarray
        RMS of the outer-controller output u and of the total control v (32).
    diverged : ndarray of bool
    diverged_at : ndarray
        Time of divergence [s]; ``inf`` where the loop did not diverge.
    """

    n_samples: np.ndarray
    rms_e: np.ndarray
    max_abs_e: np.ndarray
    rms_e_meas: np.ndarray
    rms_u: np.ndarray
    rms_v: np.ndarray
    diverged: np.ndarray
    diverged_at: np.ndarray

    @classmethod
    def from_state(cls, state: LoopState) -> LoopMetrics:
        """Read the accumulators of ``state``."""
        x = state.x
        n = x[:, ST.n_samples]
        safe = np.maximum(n, 1.0)
        div = x[:, ST.diverged] != 0.0
        return cls(
            n_samples=n.astype(np.int64),
            rms_e=np.sqrt(x[:, ST.sum_e2] / safe),
            max_abs_e=x[:, ST.max_abs_e].copy(),
            rms_e_meas=np.sqrt(x[:, ST.sum_e_meas2] / safe),
            rms_u=np.sqrt(x[:, ST.sum_u2] / safe),
            rms_v=np.sqrt(x[:, ST.sum_v2] / safe),
            diverged=div,
            diverged_at=np.where(div, x[:, ST.diverged_step] * state.dt, np.inf),
        )

    @classmethod
    def from_arrays(cls, e_true, e_meas, u, v, dt: float) -> LoopMetrics:
        """The same metrics computed with NumPy from recorded (non-diverged) arrays."""
        e_true, e_meas, u, v = (np.atleast_2d(np.asarray(a, float)) for a in (e_true, e_meas, u, v))
        n = e_true.shape[-1]
        return cls(
            n_samples=np.full(e_true.shape[0], n),
            rms_e=np.sqrt(np.mean(e_true**2, axis=-1)),
            max_abs_e=np.max(np.abs(e_true), axis=-1),
            rms_e_meas=np.sqrt(np.mean(e_meas**2, axis=-1)),
            rms_u=np.sqrt(np.mean(u**2, axis=-1)),
            rms_v=np.sqrt(np.mean(v**2, axis=-1)),
            diverged=np.zeros(e_true.shape[0], bool),
            diverged_at=np.full(e_true.shape[0], np.inf),
        )

    def __getitem__(self, i) -> LoopMetrics:
        return LoopMetrics(**{f: np.atleast_1d(getattr(self, f)[i]) for f in self.__annotations__})
