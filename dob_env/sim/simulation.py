"""The one closed-loop simulator of dob-env: (25) + (32) + (33) + DOB, single and batched.

:class:`ClosedLoop` holds ``N`` sampled-data loops as arrays (per-env plant, backlash,
signals, sensor and exactly discretized controller and observer) and advances them with
the numba kernel of :mod:`dob_env.sim.kernel`. :func:`simulate` and :func:`simulate_batch` run
whole scenarios on it; ``dob simulate`` and the Gymnasium environments use the same
kernel, so a zero-residual env episode equals :func:`simulate` sample for sample.
:func:`simulate_reference` is an independent ``solve_ivp`` reference for validation.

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
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.integrate import solve_ivp

from dob_env.errors import ConfigError, NonFiniteError, check_finite, format_bytes
from dob_env.model.backlash import backlash_step
from dob_env.model.controller import OuterController, control_law, feedback_linearization
from dob_env.model.discrete import (
    OBSERVER_HOLDS,
    DiscreteObserver,
    discrete_observers,
    discretize_zoh,
)
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.model.signals import quantize, reference_signal
from dob_env.sim import kernel as _k
from dob_env.sim.exogenous import exogenous_tables, table_samples
from dob_env.sim.kernel import PARAM_INDEX, PARAMS, SIGNAL_INDEX, SIGNALS, STATE
from dob_env.sim.scenarios import Scenario

__all__ = [
    "MAX_RECORD_BYTES",
    "PARAMS",
    "SIGNALS",
    "STATE",
    "ClosedLoop",
    "LoopMetrics",
    "LoopState",
    "SimulationResult",
    "W2Extraction",
    "check_recording",
    "discretize_zoh",
    "extract_w2",
    "simulate",
    "simulate_batch",
    "simulate_reference",
]

#: Largest trajectory array :func:`simulate_batch` records (bytes); use ``record=False`` above.
MAX_RECORD_BYTES = 2_000_000_000


# --------------------------------------------------------------------------- discretization
def _readonly(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.setflags(write=False)
    return arrays


@lru_cache(maxsize=64)
def _controller_block(controller: OuterController, dt: float) -> np.ndarray:
    """``[[A_d, B_d], [C, D]]`` of the ZOH-discretized outer controller (33) (cached)."""
    sys = controller.ss()
    A, B = np.asarray(sys.A, float), np.asarray(sys.B, float)
    C, D = np.asarray(sys.C, float), np.asarray(sys.D, float)
    nk = A.shape[0]
    out = np.zeros((nk + 1, nk + 1))
    if nk:
        Ad, Bd = discretize_zoh(A, B, dt)
        out[:nk, :nk] = Ad
        out[:nk, nk] = Bd[:, 0]
        out[nk, :nk] = C[0]
    out[nk, nk] = D[0, 0]
    return _readonly(out)[0]


def _nominal_key(s: Scenario) -> tuple:
    """What the observer depends on: the nominal model (J, b, k, K̄N) and the exo-system."""
    p = s.plant
    return (p.m, p.l, p.b, p.k, p.K_N_nominal, s.exo)


@lru_cache(maxsize=64)
def _augmented(key: tuple) -> AugmentedSystem:
    """The augmented system (16) of a nominal model (cached; see :func:`_nominal_key`)."""
    m, l, b, k, knn, exo = key
    plant = PendulumParams(m=m, l=l, b=b, k=k, K_N=knn, K_N_nominal=knn)
    return AugmentedSystem(plant, exo)


def _observer_blocks_many(
    aug: AugmentedSystem, gains: Sequence[np.ndarray], dt: float, hold: str, lookahead: float
) -> list[DiscreteObserver]:
    """Discrete observers of many gains (:func:`dob_env.model.discrete.discrete_observers`)."""
    return discrete_observers(aug, gains, dt, hold=hold, lookahead=lookahead)


@lru_cache(maxsize=256)
def _observer_block(
    key: tuple, L: tuple, dt: float, hold: str, lookahead: float
) -> DiscreteObserver:
    """Discrete observer of one gain (cached; its arrays are read-only)."""
    obs = _observer_blocks_many(_augmented(key), [np.asarray(L)], dt, hold, lookahead)[0]
    _readonly(obs.Od, obs.readouts, obs.feedthrough, obs.gamma1)
    return obs


def _scenario_params(s: Scenario) -> dict[str, float]:
    """The :data:`PARAMS` a scenario gives directly, by name (the rest are derived).

    A scenario that is not sine-only runs on its tables (:mod:`dob_env.sim.exogenous`):
    its phasor amplitudes are 0 and ``exo_table`` is 1.
    """
    p, bl_cfg, ref, dist, sen = s.plant, s.backlash, s.reference, s.disturbance, s.sensor
    bl = bl_cfg.operator(p.K_N)
    table = not s.is_sine
    follow = bl_cfg.slope_up is None and bl_cfg.slope_down is None
    return {
        "exo_table": 1.0 if table else 0.0,
        "slopes_drift": 1.0 if (table and follow) else 0.0,
        "sensor_bias": sen.bias,
        **{name: getattr(p, name) for name in _k.PlantView._fields},  # m, l, ..., J, mgl
        "backlash": 1.0 if bl_cfg.enabled else 0.0,
        "delta1": bl.delta1,
        "delta2": bl.delta2,
        "slope_up": bl.slope_up,
        "slope_down": bl.slope_down,
        "ref_amplitude": 0.0 if table else ref.amplitude,
        "ref_omega": ref.omega,
        "ref_phase": ref.phase,
        "dist_amplitude": 0.0 if table else dist.amplitude,
        "dist_omega": dist.omega,
        "dist_decay": dist.damping,
        "dist_phase": dist.phase,
        "noise_std": sen.noise_std,
        "quantization": sen.quantization,
        "delay_steps": float(sen.delay_steps),
        "theta_limit": s.theta_limit,
        "dt": s.dt,
    }


def _params_rows(scenarios: Sequence[Scenario]) -> np.ndarray:
    """The kernel's per-env constants (:data:`PARAMS`) of ``scenarios``, shape (n, P).

    Every column is filled by its name (:data:`~dob_env.sim.kernel.PARAM_INDEX`); the
    feedforward columns stay 0 (:meth:`ClosedLoop.set_envs` writes them).
    """
    out = np.zeros((len(scenarios), len(PARAMS)))
    for j, s in enumerate(scenarios):
        for name, value in _scenario_params(s).items():
            out[j, PARAM_INDEX[name]] = value
    # rotation factors of the carried phasors (dob_env.sim.kernel): e^{i w_r dt} for the
    # reference, e^{(-sigma + i w) dt/2} for T_dist
    dt = out[:, _k.P_DT]
    ref_rot = np.exp(1j * out[:, _k.P_RW] * dt)
    dist_rot = np.exp((-out[:, _k.P_DS] + 1j * out[:, _k.P_DW]) * (0.5 * dt))
    out[:, _k.P_RQR], out[:, _k.P_RQI] = ref_rot.real, ref_rot.imag
    out[:, _k.P_DQR], out[:, _k.P_DQI] = dist_rot.real, dist_rot.imag
    # (32) is -mgl sin(y)/K̄N: its gain, from the control law itself (kernel docstring)
    plant = _k.PlantView(*(out[:, PARAM_INDEX[name]] for name in _k.PlantView._fields))
    out[:, _k.P_FLG] = feedback_linearization(0.5 * np.pi, plant)
    out[:, _k.P_RLIM] = np.inf
    out[:, _k.P_FFSK] = 1.0
    return out


def _feedforward_list(feedforward, n_envs: int) -> list[ReferenceFeedforward | None]:
    if feedforward is None or isinstance(feedforward, ReferenceFeedforward):
        return [feedforward] * n_envs
    out = list(feedforward)
    if len(out) != n_envs:
        raise ConfigError("feedforward", f"expected {n_envs} entries, got {len(out)}")
    for j, ff in enumerate(out):
        if ff is not None and not isinstance(ff, ReferenceFeedforward):
            raise ConfigError(
                f"feedforward[{j}]", f"expected a ReferenceFeedforward, got {type(ff).__name__}"
            )
    return out


def _limit_list(limit, n_envs: int) -> np.ndarray:
    if limit is None:
        return np.full(n_envs, np.inf)
    arr = np.asarray(limit, dtype=float)
    arr = np.broadcast_to(arr, (n_envs,)) if arr.ndim == 0 else arr.ravel()
    if arr.shape != (n_envs,):
        raise ConfigError("residual_limit", f"expected {n_envs} entries, got {arr.size}")
    if np.isnan(arr).any() or (arr <= 0).any():
        raise ConfigError("residual_limit", f"must be > 0 (inf: no bound), got {arr.tolist()}")
    return arr.copy()


def _is_single_gain(gains) -> bool:
    """``None`` or one gain vector (not a list/stack of gains)."""
    if gains is None:
        return True
    if isinstance(gains, np.ndarray):
        return gains.ndim == 1
    return all(np.isscalar(g) for g in gains)


def _gain_list(gains, n_envs: int) -> list[np.ndarray | None]:
    if gains is None:
        return [None] * n_envs
    if isinstance(gains, np.ndarray) and gains.ndim == 2:
        rows = list(gains)
    elif isinstance(gains, np.ndarray) and gains.ndim == 1:
        rows = [gains] * n_envs
    else:
        rows = list(gains)
        if rows and all(np.isscalar(g) for g in rows):
            rows = [np.asarray(rows, dtype=float)] * n_envs
    if len(rows) == 1 and n_envs > 1:
        rows = rows * n_envs
    if len(rows) != n_envs:
        raise ConfigError("gains", f"expected {n_envs} gains (one per scenario), got {len(rows)}")
    return [None if g is None else np.asarray(g, dtype=float) for g in rows]


# --------------------------------------------------------------------------- state & metrics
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
        return self.x[:, _k.S_STEP].astype(np.int64)

    @property
    def t(self) -> np.ndarray:
        """Current time :math:`k\\,dt` of each loop [s]."""
        return self.x[:, _k.S_STEP] * self.dt

    @property
    def theta(self) -> np.ndarray:
        """Pendulum angle θ [rad]."""
        return self.x[:, _k.S_TH]

    @property
    def omega(self) -> np.ndarray:
        """Pendulum rate θ̇ [rad/s]."""
        return self.x[:, _k.S_OM]

    @property
    def backlash_output(self) -> np.ndarray:
        """State of the play operator (last actuator output when backlash is on)."""
        return self.x[:, _k.S_BLS]

    @property
    def diverged(self) -> np.ndarray:
        """Boolean flags: |θ| passed ``theta_limit`` or a value went non-finite."""
        return self.x[:, _k.S_DIV] != 0.0

    @property
    def x_ctrl(self) -> np.ndarray:
        """Controller state, shape (N, n_ctrl) (a view)."""
        return self.x[:, _k.S_BASE : _k.S_BASE + self.n_ctrl]

    @property
    def x_obs(self) -> np.ndarray:
        """Observer state :math:`\\hat x = [\\hat x_p; \\hat x_w]` (tf2ss), shape (N, n_obs) (a view)."""
        o = _k.S_BASE + self.n_ctrl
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
        n = x[:, _k.S_N]
        safe = np.maximum(n, 1.0)
        div = x[:, _k.S_DIV] != 0.0
        return cls(
            n_samples=n.astype(np.int64),
            rms_e=np.sqrt(x[:, _k.S_SE2] / safe),
            max_abs_e=x[:, _k.S_EMAX].copy(),
            rms_e_meas=np.sqrt(x[:, _k.S_SEM2] / safe),
            rms_u=np.sqrt(x[:, _k.S_SU2] / safe),
            rms_v=np.sqrt(x[:, _k.S_SV2] / safe),
            diverged=div,
            diverged_at=np.where(div, x[:, _k.S_DIVK] * state.dt, np.inf),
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


# --------------------------------------------------------------------------- the loop
class ClosedLoop:
    """``N`` sampled-data closed loops (25) + (32) + (33) + DOB, advanced by one kernel.

    Parameters
    ----------
    scenarios : sequence of Scenario
        One per loop (plant, backlash, signals, sensor, controller, exo-system, dt).
    gains : sequence of (ndarray or None), optional
        Observer gain per loop in the ``tf2ss`` realization; ``None`` runs that loop
        without the DOB (:math:`\\hat w \\equiv 0`). Default: no DOB anywhere.
    n_ctrl, n_obs, max_delay : int, optional
        Allocate room for larger controllers, observers or delays than the initial
        scenarios need, so that :meth:`set_env` / :meth:`set_envs` can later install them.
    feedforward : ReferenceFeedforward or sequence of (ReferenceFeedforward or None), optional
        Reference feedforward of each loop (the 2-DOF design,
        :class:`dob_env.model.feedforward.ReferenceFeedforward`), evaluated by the kernel at
        every sample and added to the residual. Default: none.
    residual_limit : float or sequence of float, optional
        Bound on the total residual :math:`|r_{ff} + r|` [N m per unit v] of each loop
        (clipped sample by sample and counted in ``n_at_bound``). Default: none (inf).
    observer_hold : {"zoh", "foh"}
        How the observer is discretized (:mod:`dob_env.model.discrete`): the paper's form
        with the measurement held over the sample (``"zoh"``, default), or its exact
        first-order-hold equivalent (``"foh"``, the sampled-data correction). All loops.
    w_hat_lookahead : float
        Time [s] ahead at which the DOB estimate is read
        (:meth:`dob_env.model.observer.AugmentedSystem.readouts`); 0 (default) is the paper's.

    Notes
    -----
    Loops of different orders share one batch: smaller controllers and observers are
    zero-padded, which adds exact zeros and changes no result.
    """

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        gains: Sequence[np.ndarray | None] | np.ndarray | None = None,
        *,
        n_ctrl: int | None = None,
        n_obs: int | None = None,
        max_delay: int | None = None,
        feedforward=None,
        residual_limit=None,
        observer_hold: str = "zoh",
        w_hat_lookahead: float = 0.0,
    ) -> None:
        if observer_hold not in OBSERVER_HOLDS:
            raise ConfigError(
                "observer_hold", f"must be one of {list(OBSERVER_HOLDS)}, got {observer_hold!r}"
            )
        self._hold = observer_hold
        self._lookahead = float(check_finite("w_hat_lookahead", w_hat_lookahead))
        if self._lookahead < 0:
            raise ConfigError("w_hat_lookahead", f"must be >= 0, got {self._lookahead}")
        scenarios = [scenarios] if isinstance(scenarios, Scenario) else list(scenarios)
        if not scenarios:
            raise ConfigError("scenarios", "need at least one scenario")
        for i, s in enumerate(scenarios):
            if not isinstance(s, Scenario):
                raise ConfigError(f"scenarios[{i}]", f"expected a Scenario, got {type(s).__name__}")
        gl = _gain_list(gains, len(scenarios))
        need_k = max(_controller_block(s.controller, s.dt).shape[0] - 1 for s in scenarios)
        need_o = max(2 + s.exo.n for s in scenarios)
        need_d = max(s.sensor.delay_steps for s in scenarios)
        self._n_ctrl = max(need_k, n_ctrl or 0)
        self._n_obs = max(need_o, n_obs or 0)
        delay = max(need_d, max_delay or 0)
        self._n_buf = delay + 1 if delay > 0 else 0
        N = len(scenarios)
        self._N = N
        self._M = _k.padded_width(N)
        self._rows = _k.const_rows(self._n_ctrl, self._n_obs)
        self._C = np.zeros((self._rows[3], self._M))
        self._scenarios: list[Scenario] = [None] * N  # type: ignore[list-item]
        self._gains: list[np.ndarray | None] = [None] * N
        self._observers: list[DiscreteObserver | None] = [None] * N
        self._EX: np.ndarray | None = None
        self._TD: np.ndarray | None = None
        self._ff: list[ReferenceFeedforward | None] = _feedforward_list(feedforward, N)
        self._limits = _limit_list(residual_limit, N)
        self.set_envs(np.arange(N), scenarios, gl)
        nt, nx = _k.work_sizes(N, self._n_ctrl, self._n_obs)
        self._T, self._XN = np.zeros(nt), np.zeros(nx)
        self._zero_r = np.zeros(N)
        self._kernel = None
        self._n_chunks = -(-N // _k.chunk_size(N))
        self._slots = _k.work_slots(self._T, N, self._n_ctrl, self._n_obs)
        self._zero_noise: dict[int, np.ndarray] = {}
        self._no_traj: dict[int, np.ndarray] = {}

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_kernel"] = None  # compiled code is looked up again after unpickling
        return state

    # ---- construction
    @classmethod
    def from_scenario(cls, scenario: Scenario, L=None, **kwargs) -> ClosedLoop:
        """A single loop (``N = 1``) for ``scenario`` with observer gain ``L`` (or none)."""
        return cls([scenario], [L], **kwargs)

    @classmethod
    def from_scenarios(cls, scenarios: Sequence[Scenario], gains=None, **kwargs) -> ClosedLoop:
        """A batch: ``gains`` is ``None``, one ``L`` for all, an ``(N, n)`` array or a list."""
        return cls(scenarios, gains, **kwargs)

    def set_env(self, i: int, scenario: Scenario, L=None) -> None:
        """Install ``scenario`` and gain ``L`` (``None``: no DOB) in loop ``i``.

        Call :meth:`reset` for that loop afterwards. Raises :class:`ConfigError` if the
        scenario needs more controller/observer states or delay than allocated.
        """
        self.set_envs([i], [scenario], [L])

    def set_envs(self, envs, scenarios: Sequence[Scenario], gains=None, feedforward="keep") -> None:
        """Install ``scenarios[j]`` with gain ``gains[j]`` in loop ``envs[j]``, all at once.

        The batched form of :meth:`set_env` (what the vector envs' autoreset uses): one
        vectorized parameter block, controller and observer blocks looked up once per
        distinct model. Call :meth:`reset` for those loops afterwards.

        Parameters
        ----------
        envs : sequence of int
            Loop indices (distinct).
        scenarios : sequence of Scenario
            One per index.
        gains : sequence of (ndarray or None), optional
            Observer gains (``tf2ss``); ``None`` entries (or ``gains=None``) mean no DOB.
        feedforward : "keep", None, ReferenceFeedforward or sequence, optional
            Reference feedforward of these loops; ``"keep"`` (default) keeps each loop's
            current one (re-evaluated for the new scenario's reference).

        Raises
        ------
        ConfigError
            If a scenario needs more controller/observer states or delay than allocated,
            or a gain has the wrong length.
        """
        envs = np.asarray(envs, dtype=np.int64).ravel()
        scenarios = list(scenarios)
        if len(scenarios) != envs.size:
            raise ConfigError("scenarios", f"expected {envs.size} scenarios, got {len(scenarios)}")
        gl = [None] * envs.size if gains is None else list(gains)
        if len(gl) != envs.size:
            raise ConfigError("gains", f"expected {envs.size} gains, got {len(gl)}")
        kd0, od0, _, end = self._rows
        nk_all = self._n_ctrl
        if isinstance(feedforward, str) and feedforward == "keep":
            ffl = [self._ff[i] for i in envs.tolist()]
        else:
            ffl = _feedforward_list(feedforward, envs.size)
        block = np.zeros((end, envs.size))
        block[: len(PARAMS)] = _params_rows(scenarios).T
        block[_k.P_RLIM] = self._limits[envs]
        for j, (s, ff) in enumerate(zip(scenarios, ffl, strict=True)):
            if ff is not None:
                block[_k.P_FFSK, j] = 1.0 if ff.shift_known else 0.0
                if not s.is_sine:  # the table carries the feedforward
                    continue
                for name, value in ff.kernel_coefficients(s.reference, s.dt)._asdict().items():
                    block[PARAM_INDEX[f"ff_{name}"], j] = value
        self._install_tables(envs, scenarios, ffl)
        ctrl: dict[tuple, list[int]] = {}
        obs: dict[tuple, list[int]] = {}
        checked: list[np.ndarray | None] = [None] * envs.size
        for j, (s, L) in enumerate(zip(scenarios, gl, strict=True)):
            if s.sensor.delay_steps >= max(self._n_buf, 1):
                raise ConfigError(
                    "sensor.delay_steps",
                    f"{s.sensor.delay_steps} exceeds the allocated {max(self._n_buf - 1, 0)}",
                )
            ctrl.setdefault((s.controller, s.dt), []).append(j)
            if L is not None:
                key = _nominal_key(s)
                Lc = _augmented(key).check_gain(L, field="L")
                checked[j] = Lc
                obs.setdefault((key, tuple(Lc.tolist()), s.dt), []).append(j)
        for (controller, dt), js in ctrl.items():
            Kd = _controller_block(controller, dt)
            nk = Kd.shape[0] - 1  # order of the minimal realization
            if nk > nk_all:
                raise ConfigError("controller", f"order {nk} exceeds the allocated {nk_all}")
            kd = np.zeros((nk_all + 1, nk_all + 1))
            kd[:nk, :nk] = Kd[:nk, :nk]
            kd[:nk, nk_all] = Kd[:nk, nk]
            kd[nk_all, :nk] = Kd[nk, :nk]
            kd[nk_all, nk_all] = Kd[nk, nk]
            block[kd0:od0, js] = kd.reshape(-1, 1)
        observers: list[DiscreteObserver | None] = [None] * envs.size
        for (key, Lt, dt), js in obs.items():
            ob = _observer_block(key, Lt, dt, self._hold, self._lookahead)
            block[od0:end, js] = self._observer_rows(ob).reshape(-1, 1)
            for j in js:
                observers[j] = ob
        self._C[:, envs] = block
        for j, i in enumerate(envs.tolist()):
            self._ff[i] = ffl[j]
            self._scenarios[i] = scenarios[j]
            self._gains[i] = None if checked[j] is None else np.array(checked[j], dtype=float)
            self._observers[i] = observers[j]

    def _install_tables(self, envs: np.ndarray, scenarios, ffl) -> None:
        """Signal tables of the envs whose scenario is not sine-only (grown as needed)."""
        need = [(j, s) for j, s in enumerate(scenarios) if not s.is_sine]
        if not need:
            return
        n = max(table_samples(s) for _, s in need)
        if self._EX is None or self._EX.shape[2] < n:
            K = n if self._EX is None else max(n, self._EX.shape[2])
            ex = np.zeros((self._N, len(_k.EXO_ROWS), K))
            td = np.zeros((self._N, 2 * K + 1))
            if self._EX is not None:
                k0 = self._EX.shape[2]
                ex[:, :, :k0] = self._EX
                td[:, : 2 * k0 + 1] = self._TD
            self._EX, self._TD = ex, td
        K = self._EX.shape[2]
        for j, s in need:
            i = int(envs[j])
            ex, td = exogenous_tables(s, ffl[j], table_samples(s))
            m = ex.shape[1]
            self._EX[i, :, :m] = ex
            self._EX[i, :, m:] = ex[:, -1:]  # past the episode the last sample holds
            self._TD[i, : 2 * m + 1] = td
            self._TD[i, 2 * m + 1 :] = td[-1]
        del K

    @property
    def tables(self) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's ``EX`` and ``TD`` tables (empty when every env is sine-only)."""
        if self._EX is None:
            return _k.no_tables()
        return self._EX, self._TD

    def set_gain(self, i: int, L=None) -> None:
        """Replace the observer gain of loop ``i`` (``None``: no DOB), keeping its scenario."""
        self._install_gain(i, L)

    def set_gains(self, envs, gains) -> None:
        """Replace the observer gains of the loops ``envs`` at once (one batched ``expm``).

        Parameters
        ----------
        envs : sequence of int
            Loop indices.
        gains : array_like, shape (len(envs), n)
            Gains in the ``tf2ss`` realization (no ``None`` here; use :meth:`set_gain`).
        """
        envs = [int(i) for i in np.atleast_1d(envs)]
        gains = np.atleast_2d(np.asarray(gains, dtype=float))
        if gains.shape[0] != len(envs):
            raise ConfigError("gains", f"expected {len(envs)} gains, got {gains.shape[0]}")
        groups: dict[tuple, list[int]] = {}
        for j, i in enumerate(envs):
            s = self._scenarios[i]
            groups.setdefault((_nominal_key(s), s.dt), []).append(j)
        for (key, dt), js in groups.items():
            aug = _augmented(key)
            checked = [aug.check_gain(gains[j], field=f"gains[{j}]") for j in js]
            obs = _observer_blocks_many(aug, checked, dt, self._hold, self._lookahead)
            for j, L, ob in zip(js, checked, obs, strict=True):
                self._write_observer(envs[j], ob, L)

    def _install_gain(self, i: int, L) -> None:
        if L is None:
            _, od0, _, end = self._rows
            self._C[od0:end, i] = 0.0
            self._gains[i] = None
            self._observers[i] = None
            return
        s = self._scenarios[i]
        key = _nominal_key(s)
        aug = _augmented(key)
        L = aug.check_gain(L, field="L")
        ob = _observer_block(key, tuple(L.tolist()), s.dt, self._hold, self._lookahead)
        self._write_observer(i, ob, L)

    def _observer_rows(self, ob: DiscreteObserver) -> np.ndarray:
        """The constant rows ``Od``, ``Co`` and the feedthroughs of one observer, zero-padded."""
        n, no_all = ob.n, self._n_obs
        if n > no_all:
            raise ConfigError("exo", f"observer order {n} exceeds the allocated {no_all}")
        od = np.zeros((no_all, no_all + 2))
        od[:n, :n] = ob.Od[:, :n]
        od[:n, no_all:] = ob.Od[:, n:]
        co = np.zeros((_k.N_READOUTS, no_all))
        co[:, :n] = ob.readouts
        return np.concatenate([od.ravel(), co.ravel(), ob.feedthrough])

    def _write_observer(self, i: int, ob: DiscreteObserver, L) -> None:
        _, od0, _, end = self._rows
        self._C[od0:end, i] = self._observer_rows(ob)
        self._gains[i] = np.array(L, dtype=float)
        self._observers[i] = ob

    # ---- properties
    @property
    def par(self) -> np.ndarray:
        """Per-loop constants :data:`PARAMS`, shape (N, len(PARAMS)) (a view)."""
        return self._C[: len(PARAMS), : self._N].T

    @property
    def Kd(self) -> np.ndarray:
        """Discrete controllers ``[[A_d, B_d], [C, D]]``, shape (N, n_k+1, n_k+1) (a view)."""
        kd0, od0, _, _ = self._rows
        n = self._n_ctrl + 1
        return self._C[kd0:od0, : self._N].reshape(n, n, self._N).transpose(2, 0, 1)

    @property
    def Od(self) -> np.ndarray:
        """Discrete observers ``[A_d, B_d]``, shape (N, n_o, n_o+2) (a view)."""
        _, od0, co0, _ = self._rows
        n = self._n_obs
        return self._C[od0:co0, : self._N].reshape(n, n + 2, self._N).transpose(2, 0, 1)

    @property
    def Co(self) -> np.ndarray:
        """Observer readouts (ŵ, ẏ̂, ŷ, ŵ of the modes), shape (N, 4, n_o) (a view)."""
        _, _, co0, _ = self._rows
        cf0 = _k.feedthrough_row(self._n_ctrl, self._n_obs)
        return (
            self._C[co0:cf0, : self._N]
            .reshape(_k.N_READOUTS, self._n_obs, self._N)
            .transpose(2, 0, 1)
        )

    @property
    def Cf(self) -> np.ndarray:
        """Feedthroughs of the readouts from the measured angle, shape (N, 4) (a view)."""
        cf0 = _k.feedthrough_row(self._n_ctrl, self._n_obs)
        return self._C[cf0 : self._rows[3], : self._N].T

    @property
    def observer_hold(self) -> str:
        """How the observers are discretized (``"zoh"`` or ``"foh"``)."""
        return self._hold

    @property
    def w_hat_lookahead(self) -> float:
        """Time [s] ahead at which ŵ is read."""
        return self._lookahead

    @property
    def n_envs(self) -> int:
        """Number of loops N."""
        return self._N

    @property
    def n_ctrl(self) -> int:
        """Allocated controller order."""
        return self._n_ctrl

    @property
    def n_obs(self) -> int:
        """Allocated observer order."""
        return self._n_obs

    @property
    def dt(self) -> np.ndarray:
        """Sample time of each loop [s]."""
        return self.par[:, _k.P_DT].copy()

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        """The installed scenarios."""
        return tuple(self._scenarios)

    @property
    def gains(self) -> tuple[np.ndarray | None, ...]:
        """The installed observer gains (``None`` = no DOB)."""
        return tuple(self._gains)

    @property
    def feedforwards(self) -> tuple[ReferenceFeedforward | None, ...]:
        """The installed reference feedforwards (``None`` = none)."""
        return tuple(self._ff)

    @property
    def residual_limits(self) -> np.ndarray:
        """Bound on the total residual of each loop (inf: none)."""
        return self._limits.copy()

    # ---- running
    def reset(self, state: LoopState | None = None, envs=None, *, theta0=None, omega0=None):
        """Initial state of all loops or of the loops ``envs``.

        Parameters
        ----------
        state : LoopState, optional
            Reset in place (only ``envs``, if given); a new state is created if omitted.
        envs : int, sequence of int or bool mask, optional
            Which loops to reset (default all).
        theta0, omega0 : float or ndarray, optional
            Initial angle and rate of the reset loops. Default: each scenario's
            :meth:`~dob_env.sim.scenarios.Scenario.initial_state` (0 for ``start: rest``; on
            the reference for ``start: reference``, with the observer's plant states
            consistent, :meth:`~dob_env.model.observer.AugmentedSystem.consistent_state`). The
            delay buffer is filled with ``theta0``; the controller and the observer's
            disturbance states start at 0.

        Returns
        -------
        LoopState
            After a reset, ``sig`` holds the reference and the noise-free measurement at
            t = 0; the control signals are 0 until the first step.
        """
        N = self.n_envs
        width = _k.S_BASE + self._n_ctrl + self._n_obs + self._n_buf
        if state is None:
            state = LoopState(
                np.zeros((width, self._M)),
                np.zeros((len(SIGNALS), self._M)),
                self._n_ctrl,
                self._n_obs,
                self.dt,
            )
        elif state.xs.shape != (width, self._M) or state.n_envs != N:
            raise ConfigError("state", f"expected {N} loops of width {width}, got {state.x.shape}")
        idx = np.arange(N) if envs is None else np.atleast_1d(np.arange(N)[envs])
        n = idx.size
        starts = None
        if theta0 is None and omega0 is None:
            starts = [j for j, i in enumerate(idx.tolist()) if self._scenarios[i].start != "rest"]
        if starts:
            init = np.array([self._scenarios[i].initial_state() for i in idx.tolist()])
            th0, om0 = init[:, 0], init[:, 1]
        else:
            th0 = np.zeros(n) if theta0 is None else check_finite("theta0", theta0)
            om0 = np.zeros(n) if omega0 is None else check_finite("omega0", omega0)
            th0, om0 = np.broadcast_to(th0, n), np.broadcast_to(om0, n)
        p = self._C[: len(PARAMS), idx]  # (P, n)
        x = np.zeros((width, n))
        x[_k.S_TH] = th0
        x[_k.S_OM] = om0
        for j in starts or ():
            i = int(idx[j])
            if self._gains[i] is not None:
                aug = _augmented(_nominal_key(self._scenarios[i]))
                xo0 = _k.S_BASE + self._n_ctrl
                x[xo0 : xo0 + aug.n, j] = aug.consistent_state(th0[j], om0[j])
        # rest output of the play operator for v = 0 (Backlash.initial_output)
        x[_k.S_BLS] = backlash_step(0.0, 0.0, p[_k.P_D1], p[_k.P_D2], p[_k.P_M1], p[_k.P_M2])
        if self._n_buf:
            x[-self._n_buf :] = th0
        # carried transcendentals at t = 0 (the kernel recomputes them there anyway)
        x[_k.S_SIN] = np.sin(th0)
        x[_k.S_COS] = np.cos(th0)
        x[_k.S_RRE] = np.cos(p[_k.P_RP])
        x[_k.S_RIM] = np.sin(p[_k.P_RP])
        x[_k.S_DRE] = p[_k.P_DA] * np.cos(p[_k.P_DP])
        x[_k.S_DIM] = p[_k.P_DA] * np.sin(p[_k.P_DP])
        sig = np.zeros((len(SIGNALS), n))
        yref = reference_signal(0.0, p[_k.P_RA], p[_k.P_RW], p[_k.P_RP])
        if self._EX is not None:
            tab = p[_k.P_TAB] != 0.0
            yref = np.where(tab, self._EX[idx, _k.EXO_ROWS.index("y_ref"), 0], yref)
        y = np.empty(n)
        steps = p[_k.P_QUANT]
        for q in np.unique(steps):  # quantize takes one step size at a time
            sel = steps == q
            y[sel] = quantize(th0[sel], float(q))
        y = y + p[_k.P_BIAS]
        if self._hold != "zoh":  # the FOH observer's state is xi = x_hat - Gamma_1 y
            xo0 = _k.S_BASE + self._n_ctrl
            for j, i in enumerate(idx.tolist()):
                ob = self._observers[i]
                if ob is not None:
                    x[xo0 : xo0 + ob.n, j] = ob.initial_state(x[xo0 : xo0 + ob.n, j], y[j])
        sig[_k.G_YREF] = yref
        sig[_k.G_TH] = th0
        sig[_k.G_OM] = om0
        sig[_k.G_Y] = y
        sig[_k.G_E] = yref - y
        sig[_k.G_ET] = yref - th0
        if envs is None:
            state.xs[:, :N] = x
            state.sgs[:, :N] = sig
        else:
            state.xs[:, idx] = x
            state.sgs[:, idx] = sig
        state.dt[idx] = p[_k.P_DT]
        return state

    def step(
        self,
        state: LoopState,
        n_substeps: int = 1,
        *,
        residual=None,
        noise=None,
        record: bool = False,
        validate: bool = True,
    ) -> np.ndarray:
        """Advance every loop by ``n_substeps`` samples of its ``dt``, in place.

        Parameters
        ----------
        state : LoopState
            From :meth:`reset`; updated in place. Diverged loops stay frozen.
        n_substeps : int
            Samples to advance (the residual env uses 10 of 1 ms per 100 Hz action).
        residual : ndarray, shape (N,), optional
            Residual torque r held over the call, added to v and to the observer input
            (``u - ŵ + r``) so that the DOB does not cancel it. Default 0.
        noise : ndarray, shape (N, n_substeps), optional
            Standard-normal draws for the sensor noise (scaled by ``sensor.noise_std``).
            Default 0.
        record : bool
            Return the signals of every sample, shape ``(N, n_substeps, len(SIGNALS))``.
        validate : bool
            Check shapes and finiteness of ``residual`` and ``noise`` (skip in hot loops
            whose inputs are already checked).

        Returns
        -------
        ndarray
            ``state.sig`` (signals of the last sample, live: copy to keep) or the recording.
        """
        N = self.n_envs
        if validate:
            if isinstance(n_substeps, bool) or int(n_substeps) != n_substeps or n_substeps < 1:
                raise ConfigError("n_substeps", f"must be an integer >= 1, got {n_substeps!r}")
            if (
                state.xs.shape[1] != self._M
                or state.n_envs != N
                or state.n_obs != self._n_obs
                or state.n_ctrl != self._n_ctrl
                or not (state.xs.flags.c_contiguous and state.sgs.flags.c_contiguous)
            ):
                raise ConfigError("state", "does not belong to this ClosedLoop")
        n_substeps = int(n_substeps)
        if residual is None:
            r = self._zero_r
        else:
            r = np.asarray(residual, dtype=float)
            if validate:
                r = np.broadcast_to(r, (N,)) if r.ndim == 0 else r
                if r.shape != (N,):
                    raise ConfigError("residual", f"expected shape ({N},), got {r.shape}")
                if not np.isfinite(r).all():
                    raise NonFiniteError("residual", "must be finite")
                r = np.ascontiguousarray(r)
        if noise is None:
            nz = self._zero_noise.get(n_substeps)
            if nz is None:
                nz = self._zero_noise[n_substeps] = np.zeros((N, n_substeps))
        else:
            nz = np.asarray(noise, dtype=float)
            if validate:
                if nz.shape != (N, n_substeps):
                    raise ConfigError(
                        "noise", f"expected shape ({N}, {n_substeps}), got {nz.shape}"
                    )
                if not np.isfinite(nz).all():
                    raise NonFiniteError("noise", "must be finite")
                nz = np.ascontiguousarray(nz)
        if record:
            traj = np.empty((N, n_substeps, len(SIGNALS)))
        else:
            traj = self._no_traj.get(0)
            if traj is None:
                traj = self._no_traj[0] = np.zeros((N, 0, len(SIGNALS)))
        kern = self._kernel
        if kern is None:  # the compiled kernel of step_kernel, looked up once per loop
            kern = self._kernel = _k.compiled_kernel(self._n_ctrl, self._n_obs, N)
        EX, TD = self.tables
        args = (state.xs, state.sgs, self._C, r, nz, traj, self._T, self._XN, EX, TD)
        if N < _k.PARALLEL_MIN_ENVS:
            kern(*args, 0, self._n_chunks, 0)
        else:
            _k.run_kernel(kern, args, N, self._slots)
        return traj if record else state.sig

    def metrics(self, state: LoopState) -> LoopMetrics:
        """Metrics accumulated in ``state`` since its reset."""
        return LoopMetrics.from_state(state)


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class SimulationResult:
    """Recorded closed-loop run(s): arrays of shape ``(T,)`` (single) or ``(N, T)`` (batch).

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times :math:`t_k = k\\,dt`.
    y_ref, y, y_meas, omega : ndarray
        Reference, true angle θ, measured angle, true rate.
    e, e_true : ndarray
        Measured error :math:`y_{ref} - y_{meas}` (what the controller uses) and true
        tracking error :math:`y_{ref} - \\theta`.
    u, w_hat, v, torque, t_dist, ydot_hat, residual : ndarray
        Outer-controller output, DOB estimate ŵ, total control v (32), actuator output
        :math:`T_{in}`, disturbance, observer rate estimate, residual torque.
    y_hat, w_hat_modes : ndarray
        The observer's predicted output (innovation ``y_meas - y_hat``) and the part of ŵ
        its resonant modes explain.
    metrics : LoopMetrics
        Accumulated by the kernel (over the samples before divergence, if any).
    scenarios : tuple of Scenario
    gains : tuple of (ndarray or None)

    Notes
    -----
    After a divergence the arrays hold the frozen last good sample. The summary
    properties (``rms_e`` ...) are ``inf`` for a diverged loop; ``metrics`` keeps the
    values accumulated before it. Signal arrays are ``None`` when run with ``record=False``.
    """

    t: np.ndarray
    metrics: LoopMetrics
    scenarios: tuple
    gains: tuple
    y_ref: np.ndarray | None = None
    y: np.ndarray | None = None
    y_meas: np.ndarray | None = None
    omega: np.ndarray | None = None
    e: np.ndarray | None = None
    e_true: np.ndarray | None = None
    u: np.ndarray | None = None
    w_hat: np.ndarray | None = None
    v: np.ndarray | None = None
    torque: np.ndarray | None = None
    t_dist: np.ndarray | None = None
    ydot_hat: np.ndarray | None = None
    residual: np.ndarray | None = None
    y_hat: np.ndarray | None = None
    w_hat_modes: np.ndarray | None = None
    batched: bool = field(default=False)

    _FIELDS = (
        ("y_ref", "y_ref"),
        ("y", "theta"),
        ("y_meas", "y_meas"),
        ("omega", "omega"),
        ("e", "e"),
        ("e_true", "e_true"),
        ("u", "u"),
        ("w_hat", "w_hat"),
        ("v", "v"),
        ("torque", "torque"),
        ("t_dist", "t_dist"),
        ("ydot_hat", "ydot_hat"),
        ("residual", "residual"),
        ("y_hat", "y_hat"),
        ("w_hat_modes", "w_hat_modes"),
    )

    @classmethod
    def _from_traj(cls, t, traj, metrics, scenarios, gains, batched) -> SimulationResult:
        arrays = {}
        if traj is not None:
            for attr, sig in cls._FIELDS:
                col = traj[:, :, SIGNAL_INDEX[sig]]
                arrays[attr] = col if batched else col[0]
        return cls(
            t=t,
            metrics=metrics,
            scenarios=tuple(scenarios),
            gains=tuple(gains),
            batched=batched,
            **arrays,
        )

    def _summary(self, values: np.ndarray):
        out = np.where(self.metrics.diverged, np.inf, values)
        return out if self.batched else float(out[0])

    @property
    def rms_e(self):
        """RMS of the true tracking error :math:`y_{ref} - \\theta` (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_e)

    @property
    def max_abs_e(self):
        """Peak :math:`|y_{ref} - \\theta|` (``inf`` if diverged)."""
        return self._summary(self.metrics.max_abs_e)

    @property
    def rms_e_meas(self):
        """RMS of the measured error :math:`y_{ref} - y_{meas}` (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_e_meas)

    @property
    def rms_u(self):
        """RMS of the outer-controller output u (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_u)

    @property
    def rms_v(self):
        """RMS of the total control v of (32) (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_v)

    @property
    def diverged(self):
        """Whether the loop(s) diverged."""
        d = self.metrics.diverged
        return d if self.batched else bool(d[0])

    @property
    def diverged_at(self):
        """Time of divergence [s], ``inf`` if none."""
        d = self.metrics.diverged_at
        return d if self.batched else float(d[0])

    def __len__(self) -> int:
        return len(self.scenarios)

    def __getitem__(self, i: int) -> SimulationResult:
        """Loop ``i`` of a batch, as a single result."""
        if not self.batched:
            raise TypeError("not a batched result")
        arrays = {}
        for attr, _ in self._FIELDS:
            a = getattr(self, attr)
            arrays[attr] = None if a is None else a[i]
        return SimulationResult(
            t=self.t,
            metrics=self.metrics[i],
            scenarios=(self.scenarios[i],),
            gains=(self.gains[i],),
            batched=False,
            **arrays,
        )


@dataclass(frozen=True)
class W2Extraction:
    """ŵ2 as the paper extracts it (§5.2): ŵ with :math:`T_{dist}` minus ŵ1 without it."""

    t: np.ndarray
    w_hat: np.ndarray
    w_hat1: np.ndarray
    w_hat2: np.ndarray
    t_dist: np.ndarray


# --------------------------------------------------------------------------- runners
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
        n = len(_gain_list(gains, 1)) if _is_single_gain(gains) else len(gains)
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


# --------------------------------------------------------------------------- reference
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
