"""N sampled-data closed loops (25) + (32) + (33) + DOB as arrays, advanced by the kernel.

:class:`ClosedLoop` packs each loop's plant, backlash, signals, sensor and its exactly
discretized controller and observer into the per-env constants of
:mod:`dob_env.sim.kernel` (filled by name), the signal tables of scenarios that are not
sine-only (:mod:`dob_env.sim.exogenous`), and advances them all in one kernel call.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from dob_env.errors import ConfigError, NonFiniteError, check_finite, check_int
from dob_env.model.backlash import backlash_step
from dob_env.model.controller import OuterController, feedback_linearization
from dob_env.model.discrete import (
    OBSERVER_HOLDS,
    DiscreteObserver,
    blas_one_thread,
    discrete_observers,
    discretize_zoh,
)
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.model.observer import (
    AugmentedSystem,
    consistent_state,
    nominal_augmented,
    nominal_key,
)
from dob_env.model.plant import nominal_realization
from dob_env.model.signals import MAX_DELAY_STEPS, quantize, reference_signal
from dob_env.sim import kernel as _k
from dob_env.sim.exogenous import exogenous_tables, table_samples
from dob_env.sim.layout import EXO, EXO_ROWS, N_STATE, PAR, PARAM_INDEX, PARAMS, SIG, SIGNALS, ST
from dob_env.sim.loop_state import LoopMetrics, LoopState
from dob_env.sim.scenarios import Scenario

__all__ = [
    "REFERENCE_LAGS",
    "ClosedLoop",
    "check_lag_steps",
    "gain_list",
    "is_single_gain",
    "lag_columns",
]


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
    return nominal_key(s.plant, s.exo)


def _augmented(key: tuple) -> AugmentedSystem:
    """The augmented system (16) of a nominal model (shared; see :func:`_nominal_key`)."""
    return nominal_augmented(*key)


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
    dt = out[:, PAR.dt]
    ref_rot = np.exp(1j * out[:, PAR.ref_omega] * dt)
    dist_rot = np.exp((-out[:, PAR.dist_decay] + 1j * out[:, PAR.dist_omega]) * (0.5 * dt))
    out[:, PAR.ref_rot_re], out[:, PAR.ref_rot_im] = ref_rot.real, ref_rot.imag
    out[:, PAR.dist_rot_re], out[:, PAR.dist_rot_im] = dist_rot.real, dist_rot.imag
    # (32) is -mgl sin(y)/K̄N: its gain, from the control law itself (kernel docstring)
    plant = _k.PlantView(*(out[:, PARAM_INDEX[name]] for name in _k.PlantView._fields))
    out[:, PAR.fl_gain] = feedback_linearization(0.5 * np.pi, plant)
    out[:, PAR.residual_limit] = np.inf
    out[:, PAR.ff_shift_known] = 1.0
    out[:, PAR.residual_known] = 1.0
    out[:, PAR.ref_lag_cos] = 1.0  # no reference lag: y_ref(t) (ClosedLoop.set_reference_lags)
    return out


#: Choices of :class:`ClosedLoop`'s ``reference_lag``: the controller compares the
#: measurement with :math:`y_{ref}(t)` (``"none"``) or with the reference delayed by its
#: sensor's datasheet latency, ``sensor.nominal_delay`` (``"nominal"``).
REFERENCE_LAGS = ("none", "nominal")


def check_lag_steps(steps, n: int) -> np.ndarray:
    """Lags [samples] as integers in ``[0, MAX_DELAY_STEPS]``, shape ``(n,)``."""
    arr = np.asarray(steps)
    arr = np.broadcast_to(arr, (n,)) if arr.ndim == 0 else arr.ravel()
    if arr.shape != (n,):
        raise ConfigError("reference_lag", f"expected {n} lags, got {arr.size}")
    if arr.dtype.kind not in "iu" and not (
        arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr))
    ):
        raise ConfigError("reference_lag", f"expected whole numbers of samples, got {arr.tolist()}")
    out = arr.astype(np.int64)
    if (out < 0).any() or (out > MAX_DELAY_STEPS).any():
        raise ConfigError(
            "reference_lag", f"must lie in [0, {MAX_DELAY_STEPS}] samples, got {out.tolist()}"
        )
    return out


def lag_columns(steps: np.ndarray, omega: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """The kernel's ``ref_lag_steps``, ``ref_lag_cos``, ``ref_lag_sin`` rows, shape (3, n).

    :math:`\\sin(\\varphi - \\omega\\hat d\\,dt) = \\sin\\varphi\\cos(\\omega\\hat d\\,dt)
    - \\cos\\varphi\\sin(\\omega\\hat d\\,dt)`: the carried unit phasor rotated back.
    A lag of 0 is exactly ``(0, 1, 0)``.
    """
    steps = np.asarray(steps, dtype=np.int64)
    angle = omega * (steps * dt)
    return np.stack([steps.astype(float), np.cos(angle), np.sin(angle)])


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


def is_single_gain(gains) -> bool:
    """``None`` or one gain vector (not a list/stack of gains)."""
    if gains is None:
        return True
    if isinstance(gains, np.ndarray):
        return gains.ndim == 1
    return all(np.isscalar(g) for g in gains)


def gain_list(gains, n_envs: int) -> list[np.ndarray | None]:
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
    residual_known : bool
        Whether the observer's known input includes the residual ``r`` (default True). With
        False the correction reaches the plant outside it: the DOB estimates and rejects it
        like a disturbance at its internal model's modes. All loops.
    reference_lag : {"none", "nominal"}
        What the controller compares the measurement with: :math:`y_{ref}(t)` (``"none"``,
        default), or the reference delayed by each loop's datasheet sensor latency
        :math:`\\hat d` = ``scenario.sensor.nominal_delay`` (``"nominal"``, never the
        true ``delay_steps`` of a draw): :math:`e = y_{ref}(t - \\hat d\\,dt) - y_{meas}`.
        Only the reference input of the comparison changes, not the feedback loop, so the
        loop's stability and its guarantees do not depend on :math:`\\hat d`;
        :meth:`set_reference_lags` changes it online. The true error ``e_true`` is always
        :math:`y_{ref}(t) - \\theta(t)`.
    observer_source : callable, optional
        ``observer_source(scenario, L, hold, lookahead) -> DiscreteObserver | None``: the
        discrete observer of the gain ``L`` installed with ``scenario`` if the caller has it
        already (a gain schedule's table,
        :meth:`dob_env.envs.residual_task.GainResolver.observer`), else ``None`` (the loop
        discretizes the gain itself). Asked at every install with a gain.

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
        residual_known: bool = True,
        reference_lag: str = "none",
        observer_source=None,
    ) -> None:
        if observer_source is not None and not callable(observer_source):
            raise ConfigError("observer_source", "expected a callable or None")
        self._observer_source = observer_source
        if reference_lag not in REFERENCE_LAGS:
            raise ConfigError(
                "reference_lag", f"must be one of {list(REFERENCE_LAGS)}, got {reference_lag!r}"
            )
        self._lag_mode = reference_lag
        if not isinstance(residual_known, bool | np.bool_):
            raise ConfigError("residual_known", f"expected true or false, got {residual_known!r}")
        self._residual_known = bool(residual_known)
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
        gl = gain_list(gains, len(scenarios))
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
        block[PAR.residual_limit] = self._limits[envs]
        block[PAR.residual_known] = 1.0 if self._residual_known else 0.0
        if self._lag_mode == "nominal":  # the datasheet latency, never the draw's delay
            lags = np.array([s.sensor.nominal_delay for s in scenarios], dtype=np.int64)
            block[[PAR.ref_lag_steps, PAR.ref_lag_cos, PAR.ref_lag_sin]] = lag_columns(
                lags, block[PAR.ref_omega], block[PAR.dt]
            )
        for j, (s, ff) in enumerate(zip(scenarios, ffl, strict=True)):
            if ff is not None:
                block[PAR.ff_shift_known, j] = 1.0 if ff.shift_known else 0.0
                if not s.is_sine:  # the table carries the feedforward
                    continue
                for name, value in ff.kernel_coefficients(s.reference, s.dt)._asdict().items():
                    block[PARAM_INDEX[f"ff_{name}"], j] = value
        self._install_tables(envs, scenarios, ffl)
        ctrl: dict[tuple, list[int]] = {}
        obs: dict[tuple, list[int]] = {}
        checked: list[np.ndarray | None] = [None] * envs.size
        observers: list[DiscreteObserver | None] = [None] * envs.size
        source = self._observer_source
        for j, (s, L) in enumerate(zip(scenarios, gl, strict=True)):
            if s.sensor.delay_steps >= max(self._n_buf, 1):
                raise ConfigError(
                    "sensor.delay_steps",
                    f"{s.sensor.delay_steps} exceeds the allocated {max(self._n_buf - 1, 0)}",
                )
            ctrl.setdefault((s.controller, s.dt), []).append(j)
            ob = None if L is None or source is None else source(s, L, self._hold, self._lookahead)
            if ob is not None:  # the source's observer of this gain (a schedule's table)
                Lc = check_finite("L", L).ravel()
                if Lc.shape != (ob.n,) or ob.hold != self._hold or ob.lookahead != self._lookahead:
                    raise ConfigError(
                        "observer_source",
                        f"gave an observer of order {ob.n}, hold {ob.hold!r} and lookahead "
                        f"{ob.lookahead} for a gain of {Lc.size} entries (the loop: hold "
                        f"{self._hold!r}, lookahead {self._lookahead})",
                    )
                checked[j] = Lc
                observers[j] = ob
                block[od0:end, j] = self._observer_rows(ob)
            elif L is not None:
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
        with blas_one_thread():  # one limit for all the expm calls, not one per observer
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
            ex = np.zeros((self._N, len(EXO_ROWS), K))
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
    def reference_lag(self) -> str:
        """How the loops' reference lags are chosen (``"none"`` or ``"nominal"``)."""
        return self._lag_mode

    @property
    def reference_lags(self) -> np.ndarray:
        """Each loop's reference lag :math:`\\hat d` [samples] (a copy)."""
        return self.par[:, PAR.ref_lag_steps].astype(np.int64)

    def set_reference_lags(self, envs, steps) -> None:
        """Compare the loops ``envs`` with the reference delayed by ``steps`` samples.

        Takes effect at the next sample (an online estimate of the latency may call it
        between steps); only the comparator's reference changes, not the loop.
        """
        envs = np.atleast_1d(np.asarray(envs, dtype=np.int64))
        lags = check_lag_steps(steps, envs.size)
        cols = lag_columns(lags, self._C[PAR.ref_omega, envs], self._C[PAR.dt, envs])
        self._C[PAR.ref_lag_steps, envs] = cols[0]
        self._C[PAR.ref_lag_cos, envs] = cols[1]
        self._C[PAR.ref_lag_sin, envs] = cols[2]

    @property
    def residual_known(self) -> bool:
        """Whether the observer's known input includes the residual."""
        return self._residual_known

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
        return self.par[:, PAR.dt].copy()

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
        width = N_STATE + self._n_ctrl + self._n_obs + self._n_buf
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
        x[ST.theta] = th0
        x[ST.omega] = om0
        for j in starts or ():
            i = int(idx[j])
            L = self._gains[i]
            if L is not None:
                plant_ss = nominal_realization(self._scenarios[i].plant)
                xo0 = N_STATE + self._n_ctrl
                x[xo0 : xo0 + L.size, j] = consistent_state(plant_ss, L.size, th0[j], om0[j])
        # rest output of the play operator for v = 0 (Backlash.initial_output)
        x[ST.backlash_state] = backlash_step(
            0.0, 0.0, p[PAR.delta1], p[PAR.delta2], p[PAR.slope_up], p[PAR.slope_down]
        )
        if self._n_buf:
            x[-self._n_buf :] = th0
        # carried transcendentals at t = 0 (the kernel recomputes them there anyway)
        x[ST.sin_theta] = np.sin(th0)
        x[ST.cos_theta] = np.cos(th0)
        x[ST.ref_re] = np.cos(p[PAR.ref_phase])
        x[ST.ref_im] = np.sin(p[PAR.ref_phase])
        x[ST.dist_re] = p[PAR.dist_amplitude] * np.cos(p[PAR.dist_phase])
        x[ST.dist_im] = p[PAR.dist_amplitude] * np.sin(p[PAR.dist_phase])
        sig = np.zeros((len(SIGNALS), n))
        yref = reference_signal(0.0, p[PAR.ref_amplitude], p[PAR.ref_omega], p[PAR.ref_phase])
        if self._EX is not None:
            tab = p[PAR.exo_table] != 0.0
            yref = np.where(tab, self._EX[idx, EXO.y_ref, 0], yref)
        y = np.empty(n)
        steps = p[PAR.quantization]
        for q in np.unique(steps):  # quantize takes one step size at a time
            sel = steps == q
            y[sel] = quantize(th0[sel], float(q))
        y = y + p[PAR.sensor_bias]
        if self._hold != "zoh":  # the FOH observer's state is xi = x_hat - Gamma_1 y
            xo0 = N_STATE + self._n_ctrl
            for j, i in enumerate(idx.tolist()):
                ob = self._observers[i]
                if ob is not None:
                    x[xo0 : xo0 + ob.n, j] = ob.initial_state(x[xo0 : xo0 + ob.n, j], y[j])
        sig[SIG.y_ref] = yref
        sig[SIG.theta] = th0
        sig[SIG.omega] = om0
        sig[SIG.y_meas] = y
        lag = p[PAR.ref_lag_steps]
        ylag = reference_signal(
            -lag * p[PAR.dt], p[PAR.ref_amplitude], p[PAR.ref_omega], p[PAR.ref_phase]
        )
        if self._EX is not None:  # a table's reference before t = 0 is its first sample
            ylag = np.where(p[PAR.exo_table] != 0.0, self._EX[idx, EXO.y_ref, 0], ylag)
        sig[SIG.e] = ylag - y
        sig[SIG.e_true] = yref - th0
        if envs is None:
            state.xs[:, :N] = x
            state.sgs[:, :N] = sig
        else:
            state.xs[:, idx] = x
            state.sgs[:, idx] = sig
        state.dt[idx] = p[PAR.dt]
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
            n_substeps = check_int("n_substeps", n_substeps, 1, whole_floats=True)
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

    def prepared_step(self, state: LoopState, residual: np.ndarray, noise: np.ndarray):
        """``run(noise)``: :meth:`step` of ``state`` by ``noise.shape[1]`` samples, prepared once.

        For a hot loop of few envs (the single env), where the checks and look-ups of
        :meth:`step` cost more than the physics. ``residual`` (shape ``(N,)``) is a float64
        buffer the caller fills before each call; ``noise`` (``(N, n_substeps)``, standard
        normals) is the template of the noise buffers ``run`` takes: float64,
        C-contiguous and of that shape (checked here, once; zeros for no noise).
        ``run(noise)`` gives the numbers of ``step(state, n_substeps, residual=residual,
        noise=noise)`` and is valid until the next :meth:`set_envs` or :meth:`reset` (which
        may grow the signal tables).
        """
        N = self.n_envs
        for name, arr, ndim in (("residual", residual, 1), ("noise", noise, 2)):
            if not (
                isinstance(arr, np.ndarray)
                and arr.dtype == np.float64
                and arr.flags.c_contiguous
                and arr.ndim == ndim
                and arr.shape[0] == N
            ):
                raise ConfigError(
                    name, f"expected a C-contiguous float64 buffer of {N} rows, {ndim}-D"
                )
        if state.xs.shape[1] != self._M or state.n_envs != N:
            raise ConfigError("state", "does not belong to this ClosedLoop")
        traj = self._no_traj.get(0)
        if traj is None:
            traj = self._no_traj[0] = np.zeros((N, 0, len(SIGNALS)))
        kern = self._kernel
        if kern is None:
            kern = self._kernel = _k.compiled_kernel(self._n_ctrl, self._n_obs, N)
        EX, TD = self.tables
        xs, sgs, C, T, XN = state.xs, state.sgs, self._C, self._T, self._XN
        n_chunks = self._n_chunks
        if N < _k.PARALLEL_MIN_ENVS:

            def run(nz: np.ndarray) -> None:
                kern(xs, sgs, C, residual, nz, traj, T, XN, EX, TD, 0, n_chunks, 0)

            return run
        slots = self._slots

        def run_batch(nz: np.ndarray) -> None:
            _k.run_kernel(kern, (xs, sgs, C, residual, nz, traj, T, XN, EX, TD), N, slots)

        return run_batch

    def kernel_parts(self, state: LoopState) -> tuple:
        """``(kern, xs, sgs, C, T, XN, EX, TD, n_chunks)``: what :meth:`prepared_step` binds.

        For a caller that calls the compiled kernel from its own compiled code (the single
        env fuses it with its task step): ``kern(xs, sgs, C, residual, noise, traj, T, XN,
        EX, TD, 0, n_chunks, 0)`` is :meth:`step` of ``state`` by ``noise.shape[1]``
        samples (fewer than :data:`~dob_env.sim.kernel.PARALLEL_MIN_ENVS` envs: one call),
        valid until the next :meth:`set_envs` or :meth:`reset`.
        """
        if self.n_envs >= _k.PARALLEL_MIN_ENVS:
            raise ConfigError("n_envs", f"kernel_parts is for fewer than {_k.PARALLEL_MIN_ENVS}")
        if state.xs.shape[1] != self._M or state.n_envs != self.n_envs:
            raise ConfigError("state", "does not belong to this ClosedLoop")
        kern = self._kernel
        if kern is None:
            kern = self._kernel = _k.compiled_kernel(self._n_ctrl, self._n_obs, self.n_envs)
        EX, TD = self.tables
        return (kern, state.xs, state.sgs, self._C, self._T, self._XN, EX, TD, self._n_chunks)

    def metrics(self, state: LoopState) -> LoopMetrics:
        """Metrics accumulated in ``state`` since its reset."""
        return LoopMetrics.from_state(state)
