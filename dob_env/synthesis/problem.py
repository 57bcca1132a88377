"""The synthesis problem (24)/(38): its configuration, the loop it defines, its checks.

:class:`SynthesisProblem` is what every method of :mod:`dob_env.synthesis.registry` solves:
plant, controller, exo-system, weight, band and bounds, plus the options of the ``nlp``
method (:class:`SolverOptions`). The functions here judge a gain for a problem (the exact
Table 1 quantities, the sampled-data spectral radius) and reject problems that no gain can
satisfy, before any method runs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import control as ct
import numpy as np

from dob_env.analysis.hinf import is_stable
from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight
from dob_env.analysis.sampled import SampledLoop
from dob_env.config import load_yaml, to_dict
from dob_env.errors import ConfigError, check_finite, check_int, check_positive
from dob_env.model.controller import OuterController
from dob_env.model.discrete import OBSERVER_HOLDS
from dob_env.model.disturbance import ExoSystem, paper_exo_system
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.resources import resolve_config
from dob_env.units import TWO_PI

__all__ = [
    "SAMPLED_REPORT_DT",
    "WU_T_MODELS",
    "SampledConstraint",
    "SolverOptions",
    "SynthesisProblem",
    "check_necessary_conditions",
    "corner_radii",
    "evaluate_gain",
    "initial_gain",
    "load_problem",
    "loop_model",
    "sampled_loop",
    "sampled_loops_24b",
    "sampled_spectral_radius",
]

#: Choices of ``sampled.wu_t_model``: which sampled loop the sampled (24b) is required on.
#: ``design``: the sampled design model (``SampledLoop(gravity=False)``); ``as_run``: the
#: loop as it runs (``gravity=True``: gravity and the sampled feedback linearization, the
#: slope multiplying the whole command); ``both``: each of them.
WU_T_MODELS = ("design", "as_run", "both")


@dataclass(frozen=True)
class SolverOptions:
    """Options of the ``nlp`` method (section ``solver`` of a synthesis config).

    Parameters
    ----------
    starts : int
        Number of local solves. The first starts from ``L0``; the others from seeded
        random observer polynomials. ``1`` is the fast from-``L0`` local mode.
    seed : int
        Seed of the random starts (results are reproducible for a given seed).
    max_iterations : int
        Iteration limit of each SLSQP run.
    max_exchange : int
        Rounds of the exchange step (exact peak frequencies added to the grid).
    refine : int
        How many of the best grid solutions are refined by the exchange step.
    band_points, wide_points : int
        Grid sizes: log-spaced points in the objective band, and over ``wide_range_rad_s``
        for the whole-axis constraints (24b), (24c).
    wide_range_rad_s : (float, float)
        Frequency range [rad/s] of the whole-axis grid.
    wu_t_margin : float
        Design target :math:`\\|W_u T\\|_\\infty \\le 1 - \\text{margin}`, so that the strict
        inequality (24b) survives the passage from grid to exact norm.
    pole_margin : float
        Relative margin on the pole constraints: the solver keeps the poles left of
        :math:`-\\sigma_S(1 + m)` (24d) and inside :math:`|\\lambda| \\le R(1 - m)`, so that
        both survive the eigenvalue computation from ``L`` (a clustered root of the
        ``tf2ss`` realization moves by up to ~1e-5 relative).
    pole_cap : float
        Numerical safeguard on :math:`|\\lambda(\\tilde A - L\\tilde C)|` [rad/s] used when the
        problem has no ``max_pole_magnitude`` (the printed problem, whose infimum is only
        approached as the observer poles go to infinity).
    ftol : float
        SLSQP tolerance.
    """

    starts: int = 40
    seed: int = 0
    max_iterations: int = 300
    max_exchange: int = 6
    refine: int = 3
    band_points: int = 160
    wide_points: int = 700
    wide_range_rad_s: tuple[float, float] = (1e-2, 1e5)
    wu_t_margin: float = 1e-3
    pole_margin: float = 1e-4
    pole_cap: float = TWO_PI * 1000.0
    ftol: float = 1e-10

    def __post_init__(self) -> None:
        for name in ("starts", "max_iterations", "refine", "band_points", "wide_points"):
            check_int(f"solver.{name}", getattr(self, name), 1)
        check_int("solver.max_exchange", self.max_exchange, 0)
        check_int("solver.seed", self.seed, 0)
        lo, hi = (check_positive("solver.wide_range_rad_s", v) for v in self.wide_range_rad_s)
        if not lo < hi:
            raise ConfigError("solver.wide_range_rad_s", f"expected low < high, got {(lo, hi)}")
        object.__setattr__(self, "wide_range_rad_s", (lo, hi))
        for name in ("wu_t_margin", "pole_margin"):
            v = check_positive(f"solver.{name}", getattr(self, name), allow_zero=True)
            if v >= 0.5:
                raise ConfigError(f"solver.{name}", f"must be < 0.5, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "pole_cap", check_positive("solver.pole_cap", self.pole_cap))
        object.__setattr__(self, "ftol", check_positive("solver.ftol", self.ftol))


@dataclass(frozen=True)
class SampledConstraint:
    """(24b) on the loop as it runs, sampled at ``dt`` (section ``sampled`` of a problem).

    With this section the synthesis also requires :math:`\\|W_u T_d\\|_\\infty < 1` for
    the loop of :class:`dob_env.analysis.sampled.SampledLoop` (the design model of (11),
    plant and controller discretized by ZOH, the observer as the simulator runs it): the
    small-gain guarantee of (24b) where the loop actually runs, not only on the
    continuous-time model.

    Parameters
    ----------
    dt : float
        Sample time [s] (the simulator's 1 ms).
    observer_hold : {"zoh", "foh"}
        The observer's discretization (:mod:`dob_env.model.discrete`).
    w_hat_lookahead : float
        Time [s] ahead at which the estimate is read (:meth:`AugmentedSystem.readouts`).
    stability : tuple of (float, int)
        Corners ``(K_N, delay_steps)`` at which the sampled loop *as it runs* (gravity and
        the sampled feedback linearization linearized,
        :class:`~dob_env.analysis.sampled.SampledLoop` with ``gravity=True``) must be
        stable with spectral radius at most ``1 - stability_margin``: robust stability to
        the sensor delays of the envs, which (24b) does not cover. Default none.
    stability_margin : float
        Margin on those spectral radii.
    wu_t_model : {"design", "as_run", "both"}
        The sampled loop(s) on which the sampled (24b) is required (:data:`WU_T_MODELS`):
        the sampled design model (default; the feedback linearization exact), the loop as
        it runs at the nominal slope and without sensor delay (``SampledLoop(gravity=True)``:
        the slope's uncertainty then also multiplies the feedback linearization's
        command, whose cancellation it breaks), or both.
    """

    dt: float = 1e-3
    observer_hold: str = "zoh"
    w_hat_lookahead: float = 0.0
    stability: tuple[tuple[float, int], ...] = ()
    stability_margin: float = 2e-4
    wu_t_model: str = "design"

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", check_positive("sampled.dt", self.dt))
        if self.observer_hold not in OBSERVER_HOLDS:
            raise ConfigError(
                "sampled.observer_hold",
                f"must be one of {list(OBSERVER_HOLDS)}, got {self.observer_hold!r}",
            )
        object.__setattr__(
            self,
            "w_hat_lookahead",
            check_positive("sampled.w_hat_lookahead", self.w_hat_lookahead, allow_zero=True),
        )
        corners = []
        for i, corner in enumerate(self.stability):
            name = f"sampled.stability[{i}]"
            if not isinstance(corner, tuple | list) or len(corner) != 2:
                raise ConfigError(name, f"expected [K_N, delay_steps], got {corner!r}")
            kn = check_positive(name, corner[0])
            d = check_int(name, corner[1], 0, whole_floats=True)  # delay_steps
            corners.append((float(kn), d))
        object.__setattr__(self, "stability", tuple(corners))
        m = check_positive("sampled.stability_margin", self.stability_margin, allow_zero=True)
        if m >= 0.5:
            raise ConfigError("sampled.stability_margin", f"must be < 0.5, got {m}")
        object.__setattr__(self, "stability_margin", m)
        if not isinstance(self.wu_t_model, str) or self.wu_t_model not in WU_T_MODELS:
            raise ConfigError(
                "sampled.wu_t_model",
                f"must be one of {list(WU_T_MODELS)}, got {self.wu_t_model!r}",
            )

    @property
    def gravity_models(self) -> tuple[bool, ...]:
        """The ``gravity`` flags of the loops the sampled (24b) is required on."""
        return {"design": (False,), "as_run": (True,), "both": (False, True)}[self.wu_t_model]


@dataclass(frozen=True)
class SynthesisProblem:
    """The constrained H∞ problem (24), with the band-limited objective (38).

    Parameters
    ----------
    plant : PendulumParams
        Nominal plant (30) and uncertainty radius (31).
    controller : OuterController
        Outer controller :math:`K(s)` (33).
    exo : ExoSystem
        Disturbance internal model (35)-(36).
    weight : PerformanceWeight
        :math:`W_p` of (37).
    band_hz : (float, float)
        Band [Hz] of the objective (38).
    gamma : float
        Bound :math:`\\gamma` of (24c).
    sigma_s : float
        Decay rate :math:`\\sigma_S` of (24d) [1/s].
    initial_poles : tuple of float
        Real, distinct, negative poles placed by :meth:`AugmentedSystem.place` to get
        the initial gain :math:`L_0` (§5).
    max_pole_magnitude : float or None
        Implementability bound [rad/s] on :math:`|\\lambda_i(\\tilde A - L\\tilde C)|`;
        ``None`` is the problem as printed.
    sampled : SampledConstraint or None
        Also require (24b) on the sampled loop (:class:`SampledConstraint`); ``None``
        (default) is the problem as printed, continuous time only.
    solver : SolverOptions
        Options of the ``nlp`` method.

    Raises
    ------
    ConfigError
        On an empty band, :math:`\\gamma \\le 0`, :math:`\\sigma_S \\le 0`, a bad pole list,
        a bound that excludes every observer with decay rate :math:`\\sigma_S`, a non-finite
        value or an unknown key (via :func:`load_problem`), naming the field.
    """

    plant: PendulumParams = field(default_factory=PendulumParams)
    controller: OuterController = field(default_factory=OuterController)
    exo: ExoSystem = field(default_factory=paper_exo_system)
    weight: PerformanceWeight = field(default_factory=PerformanceWeight)
    band_hz: tuple[float, float] = (0.1, 8.0)
    gamma: float = 2.0
    sigma_s: float = 8.0
    initial_poles: tuple[float, ...] = (-8.0, -12.0, -18.0, -24.0, -34.0)
    max_pole_magnitude: float | None = None
    sampled: SampledConstraint | None = None
    solver: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self) -> None:
        if len(self.band_hz) != 2:
            raise ConfigError("band_hz", f"expected [low, high], got {self.band_hz!r}")
        lo = check_positive("band_hz", self.band_hz[0])
        hi = check_positive("band_hz", self.band_hz[1])
        if not lo < hi:
            raise ConfigError("band_hz", f"empty band: expected low < high, got {[lo, hi]}")
        object.__setattr__(self, "band_hz", (lo, hi))
        object.__setattr__(self, "gamma", check_positive("gamma", self.gamma))
        object.__setattr__(self, "sigma_s", check_positive("sigma_s", self.sigma_s))
        poles = check_finite("initial_poles", self.initial_poles).ravel()
        n = self.plant_order + self.exo.n
        if poles.size != n:
            raise ConfigError("initial_poles", f"expected {n} poles, got {poles.size}")
        if np.any(poles >= 0):
            raise ConfigError("initial_poles", f"poles must be < 0, got {poles.tolist()}")
        if np.unique(poles).size != poles.size:
            raise ConfigError("initial_poles", "poles must be distinct (single-output placement)")
        object.__setattr__(self, "initial_poles", tuple(float(p) for p in poles))
        if self.max_pole_magnitude is not None:
            r = check_positive("max_pole_magnitude", self.max_pole_magnitude)
            m = self.solver.pole_margin
            if r * (1.0 - m) <= self.sigma_s * (1.0 + m):
                raise ConfigError(
                    "max_pole_magnitude",
                    f"must exceed sigma_s = {self.sigma_s} (no pole fits in between), got {r}",
                )
            object.__setattr__(self, "max_pole_magnitude", r)
        if not isinstance(self.solver, SolverOptions):
            raise ConfigError("solver", "expected a solver section")

    @property
    def plant_order(self) -> int:
        """Order of the nominal plant (2)."""
        return 2

    @property
    def radius(self) -> float:
        """Bound on :math:`|\\lambda|` the solver enforces: the problem's, or the safeguard."""
        if self.max_pole_magnitude is not None:
            return self.max_pole_magnitude
        return self.solver.pole_cap

    def as_dict(self) -> dict:
        """Plain, YAML/JSON-ready dict (the inverse of :func:`load_problem`)."""
        return to_dict(self)


def load_problem(path, overrides: Sequence[str] = ()) -> SynthesisProblem:
    """Load a :class:`SynthesisProblem` from YAML (``--set key=value`` overrides allowed).

    ``path`` is a file or the name of one in ``configs/synthesis/`` (``"paper"``,
    ``"paper_implementable"``, ...).
    """
    return load_yaml(resolve_config("synthesis", path), SynthesisProblem, overrides)


def loop_model(problem: SynthesisProblem) -> LoopModel:
    """The :class:`LoopModel` (plant, exo-system, controller, weight) of ``problem``."""
    return LoopModel(
        AugmentedSystem(problem.plant, problem.exo), problem.controller, problem.weight
    )


def initial_gain(problem: SynthesisProblem, loop: LoopModel | None = None) -> np.ndarray:
    """:math:`L_0`: pole placement at ``problem.initial_poles`` (``tf2ss`` realization)."""
    loop = loop_model(problem) if loop is None else loop
    return loop.aug.place(problem.initial_poles)


#: Sample time [s] at which :func:`evaluate_gain` reports the sampled (24b) of a problem
#: without a ``sampled`` section (the simulator's 1 ms).
SAMPLED_REPORT_DT = 1e-3


def evaluate_gain(
    problem: SynthesisProblem, L, loop: LoopModel | None = None, *, dt: float | None = None
) -> DesignMetrics:
    """Every Table 1 quantity of ``L`` for ``problem``, by the exact norms of :mod:`dob_env.analysis.hinf`.

    ``wu_t_sampled`` is (24b) on the sampled design model at ``dt`` (default: the
    problem's ``sampled.dt``, or :data:`SAMPLED_REPORT_DT` without a ``sampled`` section)
    and ``wu_t_sampled_as_run`` on the loop as it runs (``SampledLoop(gravity=True)``,
    nominal slope, no sensor delay), both reported for every design; they enter
    ``feasible`` only when the problem has a ``sampled`` section, as its ``wu_t_model``
    says.
    """
    loop = loop_model(problem) if loop is None else loop
    m = loop.metrics(L, problem.band_hz, gamma=problem.gamma, sigma_s=problem.sigma_s)
    if problem.sampled is None and dt is None:
        dt = SAMPLED_REPORT_DT
    wu_td = wu_tr = math.inf
    if m.stable:
        design = sampled_loop(problem, L, dt=dt)
        wu_td = design.wu_t().value
        as_run = dataclasses.replace(design, gravity=True, observer=design.observer_model)
        wu_tr = as_run.wu_t().value
    feasible = m.feasible
    if problem.sampled is not None:
        values = {False: wu_td, True: wu_tr}
        feasible = feasible and all(values[g] < 1.0 for g in problem.sampled.gravity_models)
    rho = math.nan
    if problem.sampled is not None and problem.sampled.stability:
        rho = max(corner_radii(problem, L)) if m.stable else math.inf
        feasible = feasible and rho < 1.0
    return dataclasses.replace(
        m,
        wu_t_sampled=float(wu_td),
        wu_t_sampled_as_run=float(wu_tr),
        rho_sampled=float(rho),
        feasible=bool(feasible),
    )


def corner_radii(problem: SynthesisProblem, L) -> list[float]:
    """Spectral radii of the sampled loop as it runs at the ``sampled.stability`` corners."""
    loop = sampled_loop(problem, L)
    base = dataclasses.replace(loop, gravity=True, observer=loop.observer_model)
    out = []
    for kn, d in problem.sampled.stability:
        out.append(dataclasses.replace(base, delay_steps=d).spectral_radius(kn))
    return out


def sampled_loop(problem: SynthesisProblem, L, *, dt: float | None = None) -> SampledLoop:
    """The design model of ``problem`` sampled as the simulator runs it (:class:`SampledLoop`).

    Observer discretization and readout from ``problem.sampled`` (default: the paper's ZOH
    form at 1 ms); ``dt`` overrides the sample time.
    """
    spec = problem.sampled or SampledConstraint()
    return SampledLoop(
        problem.plant,
        problem.controller,
        AugmentedSystem(problem.plant, problem.exo),
        L,
        spec.dt if dt is None else dt,
        observer_hold=spec.observer_hold,
        w_hat_lookahead=spec.w_hat_lookahead,
        gravity=False,
    )


def sampled_loops_24b(problem: SynthesisProblem, L) -> list[SampledLoop]:
    """The sampled loops on which ``problem`` requires (24b) (``sampled.wu_t_model``).

    One observer discretization is shared; ``[]`` without a ``sampled`` section.
    """
    if problem.sampled is None:
        return []
    loop = sampled_loop(problem, L)
    return [
        dataclasses.replace(loop, gravity=g, observer=loop.observer_model)
        for g in problem.sampled.gravity_models
    ]


def sampled_spectral_radius(
    problem: SynthesisProblem, L, dt: float, *, points: int = 21, loop: LoopModel | None = None
) -> float:
    """Worst spectral radius of the loop run at sample time ``dt``, over the slope range.

    Plant, outer controller and observer (18) (inputs ``[v, y]`` held over the sample) are
    discretized by ZOH, as a ``1/dt`` Hz implementation would run them; the actuator slope
    sweeps :math:`K_N \\in [\\bar K_N - r_K, \\bar K_N + r_K]` (``points`` values), the
    uncertainty set of (3)/(31). A value ``< 1`` means the sampled loop is stable for every
    slope in the set; the continuous-time guarantee of (24b) does not carry over by itself
    when the observer is fast compared with ``1/dt``.

    Parameters
    ----------
    problem : SynthesisProblem
        Gives plant, controller and exo-system.
    L : array_like
        Observer gain (``tf2ss``).
    dt : float
        Sample time [s].
    points : int
        Slopes checked.
    """
    loop = loop_model(problem) if loop is None else loop
    dt = check_positive("dt", dt)
    check_int("points", points, 2)
    od = ct.c2d(loop.aug.observer_ss(L), dt, "zoh")
    pd = ct.c2d(loop.Pn, dt, "zoh")
    kd = ct.c2d(loop.K, dt, "zoh")
    Ap, Bp, Cp = (np.asarray(M, dtype=float) for M in (pd.A, pd.B, pd.C))
    Ak, Bk, Ck, Dk = (np.asarray(M, dtype=float) for M in (kd.A, kd.B, kd.C, kd.D))
    Ao, Bo, Co = (np.asarray(M, dtype=float) for M in (od.A, od.B, od.C))
    n_p, n_k, n_o = Ap.shape[0], Ak.shape[0], Ao.shape[0]
    # v = K(s)(0 - y) - w_hat, y = C_p x_p: v is a linear function of the joint state.
    V = np.hstack([-Dk @ Cp, Ck, -Co])
    Y = np.hstack([Cp, np.zeros((1, n_k + n_o))])
    base = np.zeros((n_p + n_k + n_o,) * 2)
    base[:n_p, :n_p] = Ap
    base[n_p : n_p + n_k, n_p : n_p + n_k] = Ak
    base[n_p : n_p + n_k] -= Bk @ Y
    base[n_p + n_k :, n_p + n_k :] = Ao
    base[n_p + n_k :] += Bo[:, :1] @ V + Bo[:, 1:2] @ Y
    plant = problem.plant
    worst = 0.0
    for kn in np.linspace(plant.K_N_nominal - plant.r_K, plant.K_N_nominal + plant.r_K, points):
        Acl = base.copy()
        Acl[:n_p] += (kn / plant.K_N_nominal) * Bp @ V
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(Acl)))))
    return worst


def check_necessary_conditions(problem: SynthesisProblem) -> None:
    """Raise :class:`ConfigError` when no observer gain can satisfy (24b)-(24c).

    Two bounds hold for every stabilizing ``L``, whatever the method:

    * :math:`Q` is strictly proper, so :math:`1 - Q(j\\omega) \\to 1` and
      :math:`\\|W_p(1 - Q)\\|_\\infty \\ge |W_p(j\\infty)|`: (24c) needs
      :math:`\\gamma \\ge |W_p(j\\infty)|`;
    * :math:`Q(0) = 1` (Theorem 1), so :math:`T(0) = 1` and
      :math:`\\|W_u T\\|_\\infty \\ge W_u`: (24b) needs :math:`W_u = r_K/\\bar K_N < 1`;

    and :math:`T` is stable only if :math:`K` stabilizes :math:`P_n`.

    Parameters
    ----------
    problem : SynthesisProblem
        The problem (24)/(38).

    Raises
    ------
    ConfigError
        Naming the field that makes the problem infeasible (``gamma``, ``plant.r_K`` or
        ``controller``) and the bound.
    """
    loop = loop_model(problem)
    if not is_stable(loop.S0):
        raise ConfigError(
            "controller", "K(s) does not stabilize P_n: T is unstable for every observer gain"
        )
    wp_inf = float(np.abs(np.asarray(loop.Wp.D, dtype=float)[0, 0]))
    if problem.gamma < wp_inf:
        raise ConfigError(
            "gamma",
            f"infeasible: every gain has ||Wp(1-Q)||_inf >= |Wp(j inf)| = {wp_inf:.6g} "
            f"(Q is strictly proper, 1 - Q -> 1), but gamma = {problem.gamma:g}",
        )
    if loop.Wu >= 1.0:
        raise ConfigError(
            "plant.r_K",
            f"infeasible: every gain has ||Wu T||_inf >= Wu = r_K/K_N_nominal = {loop.Wu:.6g} "
            "(T(0) = 1 since Q(0) = 1), so (24b) < 1 cannot hold",
        )
