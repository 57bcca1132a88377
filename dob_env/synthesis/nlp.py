"""Observer-gain synthesis (24)/(38): problem config, solvers behind one interface, results."""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, minimize

from dob_env.analysis.freqresp import FrequencyGrid, ObserverPolynomialMap
from dob_env.analysis.hinf import peak_gain
from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight
from dob_env.config import load_yaml, to_dict
from dob_env.errors import ConfigError, NonFiniteError, check_finite, check_positive
from dob_env.model.controller import OuterController
from dob_env.model.disturbance import ExoSystem, paper_exo_system
from dob_env.model.observer import REALIZATION, AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.resources import resolve_config
from dob_env.units import TWO_PI

__all__ = [
    "LAZY_METHODS",
    "METHODS",
    "PoleParametrization",
    "SolverOptions",
    "SynthesisProblem",
    "SynthesisResult",
    "SynthesisWarning",
    "available_methods",
    "evaluate_gain",
    "initial_gain",
    "load_problem",
    "loop_model",
    "make_result",
    "register_method",
    "sampled_spectral_radius",
    "solve_nlp",
    "synthesize",
]


class SynthesisWarning(RuntimeWarning):
    """A synthesis returned without a design that is feasible by the exact norms."""


# --------------------------------------------------------------------------- problem config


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
            _check_int(f"solver.{name}", getattr(self, name), 1)
        _check_int("solver.max_exchange", self.max_exchange, 0)
        _check_int("solver.seed", self.seed, 0)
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


def _check_int(name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ConfigError(name, f"expected an integer, got {value!r}")
    if value < low:
        raise ConfigError(name, f"must be >= {low}, got {value}")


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


def evaluate_gain(problem: SynthesisProblem, L, loop: LoopModel | None = None) -> DesignMetrics:
    """Every Table 1 quantity of ``L`` for ``problem``, by the exact norms of :mod:`dob_env.analysis.hinf`."""
    loop = loop_model(problem) if loop is None else loop
    return loop.metrics(L, problem.band_hz, gamma=problem.gamma, sigma_s=problem.sigma_s)


# --------------------------------------------------------------------------- result


class SynthesisResult(OptimizeResult):
    """Result of :func:`synthesize`: a :class:`scipy.optimize.OptimizeResult` with the design.

    Attributes
    ----------
    problem : SynthesisProblem
        The problem solved.
    method : str
        Solver used.
    L : ndarray
        Observer gain (``tf2ss`` realization); also ``x``.
    metrics : DesignMetrics
        Every Table 1 quantity of ``L``, by the exact norms.
    objective : float
        Band objective (38) of ``L`` (exact); also ``fun``.
    feasible : bool
        (24b)-(24d) hold by the exact norms (and the implementability bound, if any).
    success : bool
        The solver converged to a feasible design.
    history : dict of list
        Per iteration of the returned design's path: ``objective`` (band peak),
        ``wu_t``, ``wp_s`` (grid peaks; exact after each exchange round) and ``phase``.
    iterations : int
        Solver iterations along that path (``nit``).
    total_iterations : int
        Iterations over all starts.
    seconds : float
        Wall time.
    poles : ndarray
        Eigenvalues of :math:`\\tilde A - L\\tilde C`.
    L0 : ndarray
        Initial gain.
    """

    def as_dict(self) -> dict:
        """JSON-ready summary (``L``, ``metrics``, ``iterations``, ``seconds``, ...)."""
        out = {
            "method": self.method,
            "L": [float(v) for v in self.L],
            "realization": REALIZATION,
            "objective": float(self.objective),
            "feasible": bool(self.feasible),
            "success": bool(self.success),
            "metrics": self.metrics.as_dict(),
            "iterations": int(self.iterations),
            "total_iterations": int(self.get("total_iterations", self.iterations)),
            "seconds": float(self.seconds),
            "message": str(self.message),
            "max_pole_magnitude": self.problem.max_pole_magnitude,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
        }
        for key in ("bound_active", "starts", "start_objectives"):
            if key in self:
                val = self[key]
                out[key] = val.tolist() if isinstance(val, np.ndarray) else val
        return out


def make_result(
    problem: SynthesisProblem,
    L,
    *,
    method: str,
    iterations: int,
    seconds: float,
    history: dict | None = None,
    message: str = "",
    converged: bool = True,
    loop: LoopModel | None = None,
    **extra: Any,
) -> SynthesisResult:
    """Build a :class:`SynthesisResult`, judging ``L`` by the exact norms.

    Every method goes through here, so every result is checked the same way:
    ``feasible`` means (24b) < 1, (24c) <= gamma, (24d) <= -sigma_S by
    :meth:`LoopModel.metrics`, and :math:`\\max|\\lambda| \\le` ``max_pole_magnitude``
    when the problem sets one; ``success = converged and feasible``.
    """
    loop = loop_model(problem) if loop is None else loop
    L = loop.aug.check_gain(L)
    metrics = evaluate_gain(problem, L, loop)
    feasible = metrics.feasible
    if problem.max_pole_magnitude is not None:
        feasible = feasible and metrics.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    success = bool(converged and feasible)
    if not feasible:
        why = _violations(problem, metrics)
        message = (message + "; " if message else "") + (
            "design is NOT feasible by the exact norms: " + "; ".join(why)
        )
    return SynthesisResult(
        x=L,
        L=L,
        fun=metrics.band_objective,
        objective=metrics.band_objective,
        metrics=metrics,
        feasible=bool(feasible),
        success=success,
        status=0 if success else 1,
        message=message,
        method=method,
        problem=problem,
        history=history or {"objective": [], "wu_t": [], "wp_s": [], "phase": []},
        iterations=int(iterations),
        nit=int(iterations),
        seconds=float(seconds),
        poles=loop.aug.eigenvalues(L),
        L0=initial_gain(problem, loop),
        **extra,
    )


def _violations(problem: SynthesisProblem, m: DesignMetrics) -> list[str]:
    """Human-readable list of the constraints ``m`` violates."""
    out = []
    if not m.stable:
        out.append("observer unstable")
    if not m.wu_t < 1.0:
        out.append(f"(24b) ||Wu T|| = {m.wu_t:.6g} >= 1")
    if not m.wp_s <= problem.gamma:
        out.append(f"(24c) ||Wp(1-Q)|| = {m.wp_s:.6g} > gamma = {problem.gamma:g}")
    if not m.max_re_eig <= -problem.sigma_s:
        out.append(f"(24d) max Re lambda = {m.max_re_eig:.6g} > -sigma_s = {-problem.sigma_s:g}")
    r = problem.max_pole_magnitude
    if r is not None and not m.max_abs_eig <= r * (1 + 1e-9):
        out.append(f"max |lambda| = {m.max_abs_eig:.6g} > max_pole_magnitude = {r:g}")
    return out or ["unknown"]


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
    import control as ct

    loop = loop_model(problem) if loop is None else loop
    dt = check_positive("dt", dt)
    _check_int("points", points, 2)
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


# --------------------------------------------------------------------------- parametrization


@dataclass(frozen=True)
class PoleParametrization:
    """Observer polynomial as factors in the shifted variable :math:`p = s + \\sigma`.

    .. math:: \\Delta(s) = \\prod_{i} \\big(p^2 + \\alpha_i p + \\beta_i\\big)
              \\;[\\,(p + \\gamma)\\,]_{n\\ \\mathrm{odd}},\\qquad
              \\alpha_i = \\sigma\\,(e^{u_i} - 1),\\ \\beta_i = \\sigma^2 (e^{v_i} - 1),\\
              \\gamma = \\sigma\\,(e^{w} - 1),

    with :math:`u_i, v_i, w \\ge 0`. Every such :math:`\\Delta` has all roots at or left
    of :math:`-\\sigma`, and every real polynomial with that property is reached (pair the
    roots into real quadratics), so (24d) becomes simple bounds. Quadratics with
    :math:`\\alpha^2 > 4\\beta` have real roots, so the parametrization moves continuously
    between real and complex poles. The variables grow like logarithms for fast poles (even
    scaling from the decay rate to kHz) and stay linear at the boundary, so a pole that
    touches :math:`-\\sigma` keeps a gradient and can leave it again (a pure log-scale
    would trap it).

    Parameters
    ----------
    n : int
        Observer order.
    sigma : float
        Shift: decay rate including its margin.
    radius : float
        Bound on :math:`|\\lambda|`, enforced by :meth:`disk` (and variable bounds).
    """

    n: int
    sigma: float
    radius: float

    @property
    def n_quad(self) -> int:
        """Number of quadratic factors."""
        return self.n // 2

    @property
    def odd(self) -> bool:
        """Whether a first-order factor is present."""
        return self.n % 2 == 1

    @property
    def size(self) -> int:
        """Number of variables (equals ``n``)."""
        return self.n

    def bounds(self) -> list[tuple[float, float]]:
        """Box bounds: (24d) (lower, 0) and a coarse form of the disk bound (upper)."""
        sig, span = self.sigma, self.radius - self.sigma
        out = []
        for _ in range(self.n_quad):
            out += [
                (0.0, math.log1p(2.0 * span / sig)),
                (0.0, math.log1p((self.radius / sig) ** 2)),
            ]
        if self.odd:
            out.append((0.0, math.log1p(span / sig)))
        return out

    def clip(self, x) -> np.ndarray:
        """Project ``x`` onto the box bounds."""
        lo, hi = np.array(self.bounds()).T
        return np.clip(np.asarray(x, dtype=float), lo, hi)

    def _shifted(self, x):
        """(alpha, beta, gamma) and their derivatives w.r.t. their own variables."""
        x = np.asarray(x, dtype=float)
        sig = self.sigma
        eu = np.exp(x[0 : 2 * self.n_quad : 2])
        ev = np.exp(x[1 : 2 * self.n_quad : 2])
        al, dal = sig * (eu - 1.0), sig * eu
        be, dbe = sig**2 * (ev - 1.0), sig**2 * ev
        if self.odd:
            ew = math.exp(x[-1])
            ga, dga = sig * (ew - 1.0), sig * ew
        else:
            ga = dga = None
        return al, dal, be, dbe, ga, dga

    def factors(self, x) -> tuple[np.ndarray, np.ndarray, float | None]:
        """s-plane coefficients: quadratics :math:`s^2 + a_i s + b_i`, linear :math:`s + c`."""
        al, _, be, _, ga, _ = self._shifted(x)
        sig = self.sigma
        a = al + 2.0 * sig
        b = be + sig * al + sig**2
        c = ga + sig if ga is not None else None
        return a, b, c

    def _factor_polys(self, x) -> list[np.ndarray]:
        a, b, c = self.factors(x)
        polys = [np.array([1.0, ai, bi]) for ai, bi in zip(a, b, strict=True)]
        if c is not None:
            polys.append(np.array([1.0, c]))
        return polys

    def coefficients(self, x) -> np.ndarray:
        """Observer polynomial :math:`\\Delta`, monic, descending coefficients."""
        out = np.ones(1)
        for p in self._factor_polys(x):
            out = np.convolve(out, p)
        return out

    def coefficient_jacobian(self, x) -> np.ndarray:
        """:math:`\\partial \\Delta / \\partial x`, shape ``(n + 1, n)``."""
        polys = self._factor_polys(x)
        _, dal, _, dbe, _, dga = self._shifted(x)
        sig = self.sigma
        J = np.zeros((self.n + 1, self.size))
        for i in range(len(polys)):
            rest = np.ones(1)
            for j, q in enumerate(polys):
                if j != i:
                    rest = np.convolve(rest, q)
            if i < self.n_quad:
                du = np.convolve([dal[i], sig * dal[i]], rest)  # d(a s + b)/du_i
                dv = dbe[i] * rest
                J[-du.size :, 2 * i] = du
                J[-dv.size :, 2 * i + 1] = dv
            else:
                dw = dga * rest
                J[-dw.size :, -1] = dw
        return J

    def log_delta(self, x, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:math:`\\log\\Delta(s)` and its gradient (shape ``(n, len(s))``), from the factors."""
        a, b, c = self.factors(x)
        _, dal, _, dbe, _, dga = self._shifted(x)
        sig = self.sigma
        out = np.zeros(s.shape, dtype=complex)
        grad = np.zeros((self.size, s.size), dtype=complex)
        for i in range(self.n_quad):
            q = s * s + a[i] * s + b[i]
            out += np.log(q)
            grad[2 * i] = dal[i] * (s + sig) / q
            grad[2 * i + 1] = dbe[i] / q
        if c is not None:
            lin = s + c
            out += np.log(lin)
            grad[-1] = dga / lin
        return out, grad

    def poles(self, x) -> np.ndarray:
        """Roots of :math:`\\Delta` from the factors (no eigenvalue problem)."""
        a, b, c = self.factors(x)
        roots = []
        for ai, bi in zip(a, b, strict=True):
            sq = np.sqrt(complex(ai * ai / 4.0 - bi))
            roots += [-ai / 2.0 + sq, -ai / 2.0 - sq]
        if c is not None:
            roots.append(-c)
        return np.array(roots, dtype=complex)

    def disk(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Constraints ``g(x) >= 0`` equivalent to :math:`|\\lambda| \\le R`, and their Jacobian.

        For :math:`s^2 + a s + b` (Schur-Cohn on :math:`s = Rz`): :math:`1 - b/R^2 \\ge 0`
        and :math:`1 - a/R + b/R^2 \\ge 0`; the first-order factor is a box bound.
        """
        a, b, _ = self.factors(x)
        _, dal, _, dbe, _, _ = self._shifted(x)
        R, sig = self.radius, self.sigma
        g = np.zeros(2 * self.n_quad)
        J = np.zeros((2 * self.n_quad, self.size))
        for i in range(self.n_quad):
            da_du, db_du, db_dv = dal[i], sig * dal[i], dbe[i]
            g[2 * i] = 1.0 - b[i] / R**2
            J[2 * i, 2 * i] = -db_du / R**2
            J[2 * i, 2 * i + 1] = -db_dv / R**2
            g[2 * i + 1] = 1.0 - a[i] / R + b[i] / R**2
            J[2 * i + 1, 2 * i] = -da_du / R + db_du / R**2
            J[2 * i + 1, 2 * i + 1] = db_dv / R**2
        return g, J

    def _from_shifted(self, quads, lin) -> np.ndarray:
        sig = self.sigma
        x = []
        for al, be in quads:
            x += [math.log1p(max(al, 0.0) / sig), math.log1p(max(be, 0.0) / sig**2)]
        if self.odd:
            x.append(math.log1p(max(lin, 0.0) / sig))
        return self.clip(x)

    def from_poles(self, poles) -> np.ndarray:
        """Variables of a pole set (conjugate pairs, then adjacent real roots, paired).

        Poles right of :math:`-\\sigma` or outside the disk are moved onto the boundary
        (the result is projected onto the box bounds).
        """
        p = np.asarray(poles, dtype=complex).ravel()
        if p.size != self.n:
            raise ConfigError("poles", f"expected {self.n} poles, got {p.size}")
        tol = 1e-9
        cplx = sorted((z for z in p if z.imag > tol * max(1.0, abs(z))), key=lambda z: z.real)
        real = sorted(z.real for z in p if abs(z.imag) <= tol * max(1.0, abs(z)))
        if 2 * len(cplx) + len(real) != self.n or (len(real) % 2 == 1) != self.odd:
            raise ConfigError("poles", "complex poles must come in conjugate pairs")
        sig = self.sigma
        # Shift to p = s + sigma and clamp to the half-plane Re p <= 0.
        quads = []
        for z in cplx:
            re = min(z.real + sig, 0.0)
            quads.append((-2.0 * re, re * re + z.imag**2))
        shifted = [min(r + sig, 0.0) for r in real]
        lin = None
        if self.odd:
            lin = -shifted.pop(0)  # the fastest real pole is the first-order factor
        for k in range(0, len(shifted), 2):
            r1, r2 = shifted[k], shifted[k + 1]
            quads.append((-(r1 + r2), r1 * r2))
        return self._from_shifted(quads, lin)

    def random(self, rng: np.random.Generator, n_try: int = 200) -> np.ndarray:
        """A random point inside the disk: log-uniform natural frequencies, random damping."""
        span = self.radius - self.sigma
        x = self.clip(np.zeros(self.size))
        for _ in range(n_try):
            quads = []
            for _ in range(self.n_quad):
                om = math.exp(rng.uniform(0.0, math.log(span)))
                zeta = math.exp(rng.uniform(math.log(0.05), math.log(5.0)))
                quads.append((2.0 * zeta * om, om * om))
            lin = math.exp(rng.uniform(0.0, math.log(span))) if self.odd else None
            x = self._from_shifted(quads, lin)
            if self.n_quad == 0 or np.all(self.disk(x)[0] >= 0):
                return x
        return x  # pragma: no cover - practically unreachable


# --------------------------------------------------------------------------- nlp on a grid


#: Grid-constraint violation (log units) below which a point counts as feasible.
_FEAS_TOL = 1e-6
#: Margin (log units) at which phase I stops: every constraint holds by ~5 %.
_RESTORE_MARGIN = 0.05
#: Trust-box radii (log-scaled variables) of the active-set loop: beyond the largest the
#: box is dropped, below the smallest the loop stops.
_TRUST_MAX, _TRUST_MIN = 8.0, 1e-3
#: Stride of the grid skeleton always passed to SLSQP (see ``_GridNLP.active_points``).
_SKELETON = 16


class _GridNLP:
    """Epigraph form of (38) on a frequency grid, with analytic gradients.

    Variables ``z = [x, tau]``; minimize ``tau`` subject to, at grid frequencies,
    ``log|W_p(1-Q)| <= tau`` (band), ``log|W_p(1-Q)| <= log gamma`` and
    ``log|W_u T| <= log(1 - margin)`` (whole grid), and the disk bound.

    SLSQP sees only an *active set* of grid points (local maxima of each constrained
    response near its bound, with their neighbours); after each solve the whole grid is
    checked and new local maxima join the set until none is missing. This keeps the
    quadratic subproblems small while the grid stays dense.
    """

    def __init__(self, problem, loop, pmap, param, grid: FrequencyGrid):
        self.problem, self.loop, self.pmap, self.param = problem, loop, pmap, param
        self.grid = grid
        lo, hi = problem.band_hz
        w = grid.omega
        self.band = (w >= TWO_PI * lo * (1 - 1e-12)) & (w <= TWO_PI * hi * (1 + 1e-12))
        self.band_idx = np.flatnonzero(self.band)
        self.s = 1j * w
        self.D = pmap.quotient_matrix()
        self.log_wp = np.log(np.abs(grid.wp))
        self.log_dw = np.log(grid.delta_w)
        self.log_wu = math.log(loop.Wu)
        self.log_gamma = math.log(problem.gamma)
        self.log_wut_max = math.log(1.0 - problem.solver.wu_t_margin)
        self._cache_key = None
        self._cache = None

    def with_grid(self, grid: FrequencyGrid) -> _GridNLP:
        """The same problem on another grid."""
        return _GridNLP(self.problem, self.loop, self.pmap, self.param, grid)

    # responses ---------------------------------------------------------------
    def responses(self, x, idx: np.ndarray | None = None):
        """``log|Wp(1-Q)|``, ``log|Wu T|`` at grid points ``idx`` (all if None), and gradients.

        Returns arrays ``wps, dwps, wut, dwut`` of shapes ``(k,)``, ``(n, k)``.
        """
        x = np.asarray(x, dtype=float)
        key = (x.tobytes(), None if idx is None else idx.tobytes())
        if key == self._cache_key:
            return self._cache
        sl = slice(None) if idx is None else idx
        p = self.param
        s = self.s[sl]
        coeffs = p.coefficients(x)
        jac_c = p.coefficient_jacobian(x)
        r = self.D @ coeffs
        dr = self.D @ jac_c  # (n_p + 1, n)
        vander = s[None, :] ** np.arange(r.size - 1, -1, -1)[:, None]  # (n_p + 1, k)
        r_s = r @ vander
        dr_s = dr.T @ vander
        logd, dlogd = p.log_delta(x, s)
        logF = self.log_dw[sl] + np.log(r_s) - logd
        dlogF = dr_s / r_s - dlogd
        F = np.exp(logF)
        s0 = self.grid.s0[sl]
        T = 1.0 - s0 * F
        wps = self.log_wp[sl] + logF.real
        absT = np.abs(T)
        if not (np.all(np.isfinite(wps)) and np.all(np.isfinite(absT))):
            raise NonFiniteError("synthesis", "non-finite frequency response on the grid")
        wut = self.log_wu + np.log(np.maximum(absT, 1e-300))
        dwut = np.real((-s0 * F) * dlogF / T)
        self._cache_key = key
        self._cache = (wps, dlogF.real, wut, dwut)
        return self._cache

    def peaks(self, x) -> tuple[float, float, float]:
        """Grid peaks: band objective, ``||Wu T||``, ``||Wp (1-Q)||``."""
        wps, _, wut, _ = self.responses(x)
        return (
            float(np.exp(np.max(wps[self.band]))),
            float(np.exp(np.max(wut))),
            float(np.exp(np.max(wps))),
        )

    def violation(self, x) -> float:
        """Largest violation of the grid constraints (log units) and of the disk bound."""
        wps, _, wut, _ = self.responses(x)
        v = max(np.max(wps) - self.log_gamma, np.max(wut) - self.log_wut_max, 0.0)
        if self.param.n_quad:
            v = max(v, float(-np.min(self.param.disk(x)[0])))
        return float(v)

    # active set ----------------------------------------------------------------
    @staticmethod
    def _local_max(f: np.ndarray, floor: float) -> np.ndarray:
        """Indices of local maxima of ``f`` (plateau-safe) at or above ``floor``, +- 1."""
        if f.size == 1:
            return np.zeros(1, dtype=int)
        left = np.concatenate([[True], f[1:] >= f[:-1]])
        right = np.concatenate([f[:-1] >= f[1:], [True]])
        peak = np.flatnonzero(left & right & (f >= floor))
        near = np.concatenate([peak - 1, peak, peak + 1])
        return np.unique(np.clip(near, 0, f.size - 1))

    def active_points(self, x, tau_floor: float = 1.0) -> dict[str, np.ndarray]:
        """Grid indices SLSQP should see at ``x``, per constraint family.

        The local maxima near each bound (with neighbours) plus a fixed skeleton of every
        ``_SKELETON``-th grid point, which keeps SLSQP from stepping far into regions the
        local maxima do not describe.
        """
        wps, _, wut, _ = self.responses(x)
        fb = wps[self.band]
        skel = np.arange(0, wps.size, _SKELETON)
        return {
            "band": np.union1d(
                self.band_idx[self._local_max(fb, np.max(fb) - tau_floor)],
                self.band_idx[:: _SKELETON // 2],
            ),
            "wps": np.union1d(self._local_max(wps, self.log_gamma - tau_floor), skel),
            "wut": np.union1d(self._local_max(wut, self.log_wut_max - tau_floor), skel),
        }

    # SLSQP --------------------------------------------------------------------
    def _box(self, x0, radius):
        """Variable bounds intersected with the trust box ``|x - x0| <= radius``."""
        box = self.param.bounds()
        if radius is None:
            return box
        return [
            (max(lo, xi - radius), min(hi, xi + radius))
            for (lo, hi), xi in zip(box, x0, strict=True)
        ]

    def _slsqp(
        self, x0, act: dict[str, np.ndarray], *, max_iter, ftol, path, restore=False, radius=None
    ):
        """One SLSQP run on the active set ``act``.

        ``restore=False``: the epigraph problem, ``z = [x, tau]``. ``restore=True``: phase I,
        minimize the largest violation ``t`` of the constraints (24b), (24c) and the disk,
        ``z = [x, t]``, stopping once every one holds with margin ``_RESTORE_MARGIN``.
        """
        allidx = np.unique(np.concatenate([act["band"], act["wps"], act["wut"]]))
        pos = {k: np.searchsorted(allidx, v) for k, v in act.items()}
        disk = self.param.n_quad > 0
        slack = 1.0 if restore else 0.0  # weight of z[-1] in the constraint rows

        def cons(z):
            x, t = z[:-1], z[-1]
            wps, _, wut, _ = self.responses(x, allidx)
            parts = [
                self.log_gamma - wps[pos["wps"]] + slack * t,
                self.log_wut_max - wut[pos["wut"]] + slack * t,
            ]
            if not restore:
                parts.insert(0, t - wps[pos["band"]])
            if disk:
                parts.append(self.param.disk(x)[0] + slack * t)
            return np.concatenate(parts)

        def cons_jac(z):
            x = z[:-1]
            _, dwps, _, dwut = self.responses(x, allidx)
            nw, nt = pos["wps"].size, pos["wut"].size
            blocks = [
                np.hstack([-dwps[:, pos["wps"]].T, np.full((nw, 1), slack)]),
                np.hstack([-dwut[:, pos["wut"]].T, np.full((nt, 1), slack)]),
            ]
            if not restore:
                nb = pos["band"].size
                blocks.insert(0, np.hstack([-dwps[:, pos["band"]].T, np.ones((nb, 1))]))
            if disk:
                Jd = self.param.disk(x)[1]
                blocks.append(np.hstack([Jd, np.full((Jd.shape[0], 1), slack)]))
            return np.vstack(blocks)

        wps0, _, wut0, _ = self.responses(x0, allidx)
        if restore:
            t0 = max(
                float(np.max(wps0[pos["wps"]], initial=-np.inf)) - self.log_gamma,
                float(np.max(wut0[pos["wut"]], initial=-np.inf)) - self.log_wut_max,
                float(-np.min(self.param.disk(x0)[0])) if disk else -np.inf,
                0.0,
            )
            t_bounds = (-_RESTORE_MARGIN, max(50.0, 2 * t0))
        else:
            t0 = float(np.max(wps0[pos["band"]]))
            t_bounds = (-80.0, 20.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(
                lambda z: z[-1],
                np.concatenate([x0, [t0]]),
                jac=lambda z: np.concatenate([np.zeros(z.size - 1), [1.0]]),
                method="SLSQP",
                bounds=[*self._box(x0, radius), t_bounds],
                constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                callback=lambda z: path.append(np.array(z[:-1])),
                options={"maxiter": max_iter, "ftol": ftol},
            )
        return self.param.clip(res.x[:-1]), int(res.nit)

    def _merit(self, x, restore: bool) -> float:
        """What a round minimizes: grid violation (phase I) or grid band peak (phase II)."""
        if restore:
            return self.violation(x)
        wps = self.responses(x)[0]
        return float(np.max(wps[self.band]))

    def _rounds(self, x, act, *, max_iter, ftol, max_rounds, path, restore):
        """Active-set and trust-region loop around :meth:`_slsqp`; returns ``(x, nit)``.

        Each round solves on the current active set. A trial more violated than ``x`` on
        the whole grid (it met points it never saw, e.g. a sharp resonance between grid
        points, or SLSQP failed) is rejected, and the next rounds stay in a box
        ``|z - x| <= radius`` (log-scaled variables) a quarter of the rejected step; an
        accepted trial on the box edge doubles the radius. The loop ends when a trial
        inside the box finds no new active points.
        """
        nit = 0
        radius = None  # no trust box until a trial is rejected
        for _ in range(max_rounds):
            trial_path: list[np.ndarray] = []
            trial, k = self._slsqp(
                x,
                act,
                max_iter=max_iter,
                ftol=ftol,
                path=trial_path,
                restore=restore,
                radius=radius,
            )
            nit += k
            new = self.active_points(trial)
            grew = False
            for key in act:
                merged = np.union1d(act[key], new[key])
                grew = grew or merged.size > act[key].size
                act[key] = merged
            step = float(np.max(np.abs(trial - x)))
            limit = max(self.violation(x), _FEAS_TOL)
            if self.violation(trial) <= limit:
                x = trial
                path.extend(trial_path)
                if radius is not None and step >= 0.99 * radius:
                    radius = 2.0 * radius if 2.0 * radius < _TRUST_MAX else None
                    continue
                if not grew:
                    break
                continue
            # Rejected: keep the best iterate of the run that is acceptable on the whole
            # grid (progress made before SLSQP met unseen points), and shrink the box.
            best, best_key = None, self._merit(x, restore)
            for i, z in enumerate(trial_path):
                if self.violation(z) <= limit and self._merit(z, restore) < best_key:
                    best, best_key = i, self._merit(z, restore)
            if best is not None:
                path.extend(trial_path[: best + 1])
                step = float(np.max(np.abs(trial_path[best] - x)))
                x = trial_path[best]
            radius = 0.25 * (step if radius is None else min(radius, step))
            if radius < _TRUST_MIN:
                break
        return x, nit

    def solve(self, x0, *, max_iter: int, ftol: float, max_rounds: int = 60):
        """SLSQP from ``x0`` with the active-set loop; returns ``(x, nit, path)``.

        An infeasible start first goes through phase I (:meth:`_slsqp` with
        ``restore=True``), which SLSQP handles far more reliably than an infeasible
        epigraph problem. ``path`` lists the iterates (for the history of Fig. 5).
        """
        x = self.param.clip(x0)
        path = [x.copy()]
        act = self.active_points(x)
        nit = 0
        kw = {"max_iter": max_iter, "ftol": ftol, "max_rounds": max_rounds, "path": path}
        if self.violation(x) > _FEAS_TOL:
            x, k = self._rounds(x, act, restore=True, **kw)
            nit += k
        x, k = self._rounds(x, act, restore=False, **kw)
        return x, nit + k, path


def _base_grid(problem: SynthesisProblem, loop: LoopModel) -> FrequencyGrid:
    opt = problem.solver
    lo, hi = problem.band_hz
    band = np.geomspace(TWO_PI * lo, TWO_PI * hi, opt.band_points)
    wide = np.geomspace(*opt.wide_range_rad_s, opt.wide_points)
    # Resolve the lightly damped exo modes and the plant resonance.
    special = [m.omega for m in problem.exo.modes]
    special.append(math.sqrt(problem.plant.k / problem.plant.J) if problem.plant.k > 0 else 1.0)
    local = np.concatenate([w * np.linspace(0.9, 1.1, 41) for w in special])
    return FrequencyGrid(loop, np.concatenate([band, wide, local]))


def _exact_check(problem, loop, L):
    """Exact peaks and their frequencies: band objective, ||Wu T||, ||Wp(1-Q)||."""
    lo, hi = problem.band_hz
    wps_sys = loop.Wp_S(L)
    band = peak_gain(wps_sys, (TWO_PI * lo, TWO_PI * hi))
    wut = peak_gain(loop.T(L))
    wps = peak_gain(wps_sys)
    return (
        (band.value, band.frequency),
        (loop.Wu * wut.value, wut.frequency),
        (wps.value, wps.frequency),
    )


def solve_nlp(
    problem: SynthesisProblem,
    *,
    progress: bool = False,
    x0: Sequence[float] | None = None,
) -> SynthesisResult:
    """Solve (24)/(38) by multi-start SLSQP in pole coordinates on a frequency grid.

    Parameters
    ----------
    problem : SynthesisProblem
        Problem and solver options.
    progress : bool
        Show a progress bar over the starts (on stderr).
    x0 : sequence of float, optional
        Extra starting gain ``L`` (``tf2ss``), tried right after ``L0``.

    Returns
    -------
    SynthesisResult

    Notes
    -----
    1. Parametrization (:class:`PoleParametrization`): the observer polynomial is a product
       of quadratics in :math:`p = s + \\sigma_S` with log1p-scaled coefficients. (24d)
       becomes box bounds; the implementability bound is a pair of smooth inequalities per
       factor.
    2. Responses (:mod:`dob_env.analysis.freqresp`): :math:`1 - Q = \\Delta_w r/\\Delta` and
       :math:`T = 1 - S_0 (1 - Q)` in closed form, with analytic gradients, vectorized over
       the grid; ``L`` is recovered exactly from :math:`\\Delta`.
    3. Epigraph / semi-infinite form: minimize :math:`t` subject to
       :math:`\\log|W_p(1 - Q)(j\\omega_k)| \\le t` in the band,
       :math:`\\le \\log\\gamma` everywhere, and :math:`\\log|W_u T(j\\omega_k)| \\le
       \\log(1 - m)` everywhere, solved by SLSQP on an active set of grid points.
    4. Multi-start: ``L0`` (projected onto (24d)) then seeded random polynomials.
    5. Exchange: the best grid solutions are checked with the exact norms of
       :mod:`dob_env.analysis.hinf`; the exact peak frequencies (and neighbours) join the grid and
       SLSQP restarts warm, until the exact norms satisfy the constraints and the exact
       band peak equals the grid one.
    """
    with _single_threaded_blas():
        return _solve_nlp(problem, progress=progress, x0=x0)


@contextlib.contextmanager
def _single_threaded_blas():
    """Limit BLAS to one thread: the matrices here are tiny, and threaded BLAS on a shared
    machine makes the many small solves several times slower."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _solve_nlp(problem: SynthesisProblem, *, progress: bool, x0) -> SynthesisResult:
    t0 = time.perf_counter()
    opt = problem.solver
    loop = loop_model(problem)
    aug = loop.aug
    pmap = ObserverPolynomialMap(aug)
    sigma = problem.sigma_s * (1.0 + opt.pole_margin)
    param = PoleParametrization(aug.n, sigma, problem.radius * (1.0 - opt.pole_margin))
    nlp = _GridNLP(problem, loop, pmap, param, _base_grid(problem, loop))

    L0 = initial_gain(problem, loop)
    starts = [("L0", param.from_poles(aug.eigenvalues(L0)))]
    if x0 is not None:
        starts.append(("x0", param.from_poles(aug.eigenvalues(aug.check_gain(x0, "x0")))))
    rng = np.random.default_rng(opt.seed)
    while len(starts) < opt.starts:
        starts.append((f"random{len(starts)}", param.random(rng)))

    runs = []
    total_nit = 0
    bar = None
    iterator = starts
    if progress:
        from tqdm import tqdm

        bar = tqdm(starts, desc="dob synth (nlp)", unit="start", leave=False)
        iterator = bar
    for name, xs in iterator:
        try:
            x, nit, path = nlp.solve(xs, max_iter=opt.max_iterations, ftol=opt.ftol)
        except (NonFiniteError, np.linalg.LinAlgError, ValueError):
            continue
        total_nit += nit
        run = {"name": name, "x": x, "nit": nit, "path": path}
        run["objective"] = nlp.peaks(x)[0]
        run["violation"] = nlp.violation(x)
        runs.append(run)
        if bar is not None:
            ok = [r["objective"] for r in runs if r["violation"] <= _FEAS_TOL]
            bar.set_postfix(best=f"{min(ok):.4g}" if ok else "none")
    if bar is not None:
        bar.close()
    if not runs:
        raise NonFiniteError("synthesis", "every start failed")

    # Grid-feasible first, then by objective; refine the best few by the exchange step.
    runs.sort(key=lambda r: (r["violation"] > _FEAS_TOL, r["objective"]))
    refined = []
    for run in runs[: opt.refine]:
        refined.append(_exchange(problem, loop, nlp, run))
        total_nit += refined[-1]["extra_nit"]
    best = min(refined, key=lambda r: (not r["feasible"], r["exact_objective"]))
    L = pmap.gain(param.coefficients(best["x"]))
    bound_active = bool(np.max(np.abs(param.poles(best["x"]))) >= 0.995 * problem.radius)
    msg = f"{len(starts)} starts, best from {best['name']}, {best['rounds']} exchange rounds"
    if problem.max_pole_magnitude is None and bound_active:
        msg += (
            f"; no implementability bound: the numerical safeguard |lambda| <= "
            f"{problem.radius:.4g} rad/s (solver.pole_cap) is active, the printed problem's "
            "infimum is approached only as the observer poles go to infinity"
        )
    return make_result(
        problem,
        L,
        method="nlp",
        iterations=best["nit"],
        seconds=time.perf_counter() - t0,
        history=best["history"],
        message=msg,
        converged=best["feasible"],
        loop=loop,
        total_iterations=total_nit,
        starts=len(starts),
        start_objectives=sorted(float(r["objective"]) for r in runs if r["violation"] <= _FEAS_TOL),
        bound_active=bound_active,
    )


def _history(nlp: _GridNLP, path, phase: str, history: dict) -> None:
    for x in path:
        obj, wut, wps = nlp.peaks(x)
        history["objective"].append(obj)
        history["wu_t"].append(wut)
        history["wp_s"].append(wps)
        history["phase"].append(phase)


def _exchange(problem, loop, nlp: _GridNLP, run) -> dict:
    """Refine one grid solution until the exact norms agree with the grid (exchange step)."""
    opt = problem.solver
    x, nit = run["x"], run["nit"]
    history = {"objective": [], "wu_t": [], "wp_s": [], "phase": []}
    _history(nlp, run["path"], "grid", history)
    extra = 0
    margin = opt.wu_t_margin
    grid_nlp = nlp
    feasible, exact_obj, rounds = False, math.inf, 0
    for rounds in range(opt.max_exchange + 1):
        L = nlp.pmap.gain(nlp.param.coefficients(x))
        (bv, bw), (tv, tw), (pv, pw) = _exact_check(problem, loop, L)
        history["objective"].append(bv)
        history["wu_t"].append(tv)
        history["wp_s"].append(pv)
        history["phase"].append("exact")
        feasible = bool(tv < 1.0 - 0.5 * margin and pv <= problem.gamma)
        exact_obj = bv
        agree = bv <= grid_nlp.peaks(x)[0] * (1.0 + 1e-6)
        if (feasible and agree) or rounds == opt.max_exchange:
            break
        new = np.array([f for f in (bw, tw, pw) if math.isfinite(f) and f > 0])
        extra_w = np.concatenate([new * k for k in (0.995, 0.999, 1.0, 1.001, 1.005)])
        grid_nlp = grid_nlp.with_grid(grid_nlp.grid.extended(extra_w))
        x, k, path = grid_nlp.solve(x, max_iter=opt.max_iterations, ftol=opt.ftol)
        _history(grid_nlp, path[1:], "grid", history)
        nit += k
        extra += k
    return {
        "name": run["name"],
        "x": x,
        "nit": nit,
        "extra_nit": extra,
        "history": history,
        "feasible": feasible,
        "exact_objective": exact_obj,
        "rounds": rounds,
    }


# --------------------------------------------------------------------------- dispatch

#: Synthesis methods by name; each takes ``(problem, *, progress=...)`` and returns a
#: :class:`SynthesisResult` (built with :func:`make_result`).
METHODS: dict[str, Callable[..., SynthesisResult]] = {"nlp": solve_nlp}

#: Built-in methods living in their own modules, imported on first use.
LAZY_METHODS: dict[str, str] = {
    "sdp": "dob_env.synthesis.sdp:solve_sdp",
    "nonsmooth": "dob_env.synthesis.nonsmooth:solve_nonsmooth",
    "global": "dob_env.synthesis.global_search:solve_global",
}


def available_methods() -> list[str]:
    """Names accepted by :func:`synthesize` (registered and built-in lazy ones)."""
    return sorted(set(METHODS) | set(LAZY_METHODS))


def _method(name: str) -> Callable[..., SynthesisResult]:
    if name not in METHODS and name in LAZY_METHODS:
        import importlib

        module, func = LAZY_METHODS[name].split(":")
        try:
            METHODS[name] = getattr(importlib.import_module(module), func)
        except (ModuleNotFoundError, AttributeError) as exc:
            raise ConfigError("method", f"method {name!r} is not available: {exc}") from exc
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(
            "method", f"unknown method {name!r}; available: {available_methods()}"
        ) from None


def register_method(name: str, solver: Callable[..., SynthesisResult]) -> None:
    """Make ``solver`` available as ``synthesize(problem, method=name)``."""
    if not isinstance(name, str) or not name:
        raise ConfigError("method", f"expected a non-empty name, got {name!r}")
    METHODS[name] = solver


def synthesize(
    problem: SynthesisProblem, method: str = "nlp", *, progress: bool = False, **options: Any
) -> SynthesisResult:
    """Synthesize an observer gain for ``problem`` with ``method``.

    Parameters
    ----------
    problem : SynthesisProblem
        The problem (24)/(38).
    method : str
        Key of :data:`METHODS` (``"nlp"``).
    progress : bool
        Progress bar on stderr.
    **options
        Passed to the method.

    Returns
    -------
    SynthesisResult

    Warns
    -----
    SynthesisWarning
        When the result is not a success (not feasible by the exact norms).
    """
    if not isinstance(problem, SynthesisProblem):
        raise ConfigError("problem", f"expected a SynthesisProblem, got {type(problem).__name__}")
    try:
        solver = _method(method)
    except TypeError:
        raise ConfigError("method", f"expected a method name, got {method!r}") from None
    res = solver(problem, progress=progress, **options)
    if not res.success:
        warnings.warn(
            f"synthesis ({method}) did not succeed: {res.message}", SynthesisWarning, stacklevel=2
        )
    return res
