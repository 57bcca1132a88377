"""Non-smooth H∞ synthesis of the observer gain (hinfstruct-like): BFGS and gradient sampling.

The method ``"nonsmooth"`` of :func:`dob_env.synthesis.registry.synthesize`. Every function value is an
exact norm (the Hamiltonian level-set peaks of :mod:`dob_env.analysis.hinf`), and every gradient is the
derivative of the response at the peak frequency (Danskin), from the closed forms of
:mod:`dob_env.analysis.freqresp`. No frequency grid is involved.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy.optimize import minimize
from tqdm import tqdm

from dob_env.analysis.freqresp import FrequencyGrid, ObserverPolynomialMap
from dob_env.errors import (
    ConfigError,
    NonFiniteError,
    check_int,
    check_positive,
    reject_unknown_keys,
)
from dob_env.synthesis.problem import (
    SynthesisProblem,
    check_necessary_conditions,
    initial_gain,
    loop_model,
)
from dob_env.synthesis.result import SynthesisResult, make_result
from dob_env.synthesis.toolkit import (
    GridNLP,
    PoleParametrization,
    exact_peaks,
    single_threaded_blas,
)

__all__ = [
    "ExactPoint",
    "NonsmoothModel",
    "NonsmoothOptions",
    "gradient_sampling",
    "min_norm_element",
    "nonsmooth_bfgs",
    "refine_nonsmooth",
    "solve_nonsmooth",
]


@dataclass(frozen=True)
class NonsmoothOptions:
    """Options of the ``nonsmooth`` method (keyword arguments of :func:`solve_nonsmooth`).

    Parameters
    ----------
    starts : int
        Local runs: the first from ``L0`` (then ``x0`` if given), the others from seeded
        random observer polynomials, each screened with ``screen_evaluations`` before the
        best is finished. ``1`` is the from-``L0`` local mode (hinfstruct's default); the
        default 4 also finds feasible designs where the start from ``L0`` stalls in
        phase I (e.g. ``configs/synthesis/other_3hz.yaml``).
    seed : int
        Seed of the random starts.
    max_iterations : int
        BFGS iterations per BFGS run.
    restarts : int
        BFGS restarts with a fresh Hessian from the point where a run stopped (HIFOO does
        the same: a BFGS run at a kink often stops with a badly conditioned inverse Hessian).
    sampling_iterations : int
        Iterations of the gradient-sampling phase after BFGS (0 skips it).
    sampling_radius : float
        Initial sampling radius :math:`\\epsilon` (in the log-scaled pole coordinates).
    min_sampling_radius : float
        Gradient sampling stops once :math:`\\epsilon` falls below this.
    tol : float
        Stationarity tolerance on the min-norm element of the convex hull of gradients.
    penalty : float
        Initial weight :math:`\\rho` of the exact penalty.
    penalty_growth : float
        Factor applied to :math:`\\rho` while the penalized minimizer is infeasible.
    max_penalty : float
        Largest weight tried.
    restore_margin : float
        Phase I (minimizing the largest constraint violation) stops once every constraint
        holds with this margin (log units).
    max_evaluations : int
        Budget of exact evaluations (function and gradient) of phases I and II per local
        run; gradient sampling adds at most ``sampling_iterations * (2n + 41)``.
    screen_evaluations : int
        With several starts, each gets this budget first (no gradient sampling); only the
        best then runs with ``max_evaluations``.
    """

    starts: int = 4
    seed: int = 0
    max_iterations: int = 200
    restarts: int = 2
    sampling_iterations: int = 8
    sampling_radius: float = 1e-3
    min_sampling_radius: float = 1e-6
    tol: float = 1e-6
    penalty: float = 100.0
    penalty_growth: float = 10.0
    max_penalty: float = 1e5
    restore_margin: float = 0.05
    max_evaluations: int = 800
    screen_evaluations: int = 150

    def __post_init__(self) -> None:
        for name in ("starts", "max_iterations", "max_evaluations", "screen_evaluations"):
            check_int(f"nonsmooth.{name}", getattr(self, name), 1)
        for name in ("seed", "restarts", "sampling_iterations"):
            check_int(f"nonsmooth.{name}", getattr(self, name), 0)
        for name in ("sampling_radius", "min_sampling_radius", "tol", "penalty"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        object.__setattr__(
            self,
            "restore_margin",
            check_positive("restore_margin", self.restore_margin, allow_zero=True),
        )
        growth = check_positive("penalty_growth", self.penalty_growth)
        if growth <= 1.0:
            raise ConfigError("penalty_growth", f"must be > 1, got {growth}")
        object.__setattr__(self, "penalty_growth", growth)
        object.__setattr__(self, "max_penalty", check_positive("max_penalty", self.max_penalty))
        if self.max_penalty < self.penalty:
            raise ConfigError("max_penalty", "must be >= penalty")
        if self.min_sampling_radius > self.sampling_radius:
            raise ConfigError("min_sampling_radius", "must be <= sampling_radius")

    @classmethod
    def from_options(cls, options: dict) -> NonsmoothOptions:
        """Build from keyword options, rejecting unknown keys (named ``nonsmooth.<key>``)."""
        reject_unknown_keys("nonsmooth", options, [f.name for f in fields(cls)])
        return cls(**options)


# --------------------------------------------------------------------------- exact model


@dataclass(frozen=True)
class ExactPoint:
    """Exact values and peak-frequency gradients at one point of the pole coordinates.

    Attributes
    ----------
    x : ndarray
        Pole coordinates (:class:`~dob_env.synthesis.toolkit.PoleParametrization`, all ``>= 0``).
    L : ndarray
        Observer gain (``tf2ss`` realization).
    band, wu_t, wp_s : float
        Exact band objective (38), :math:`\\|W_u T\\|_\\infty`, :math:`\\|W_p(1-Q)\\|_\\infty`.
    frequencies : (float, float, float)
        Peak frequencies [rad/s] of the three.
    log_band : float
        :math:`\\log` of the band objective.
    grad_band : ndarray
        Its gradient in ``x`` (derivative of :math:`\\log|W_p(1-Q)(j\\omega^*)|`).
    constraints : ndarray
        Constraint values, feasible when ``<= 0``: (24b) and (24c) in log units against
        their targets, then the disk bound (relative units).
    constraint_grads : ndarray
        Their gradients, shape ``(m, n)``.
    """

    x: np.ndarray
    L: np.ndarray
    band: float
    wu_t: float
    wp_s: float
    frequencies: tuple[float, float, float]
    log_band: float
    grad_band: np.ndarray
    constraints: np.ndarray
    constraint_grads: np.ndarray

    @property
    def violation(self) -> float:
        """Largest constraint value (``<= 0``: feasible)."""
        return float(np.max(self.constraints))

    @property
    def feasible(self) -> bool:
        """Every constraint holds (at its target)."""
        return self.violation <= 0.0


class NonsmoothModel:
    """The problem (24)/(38) in pole coordinates, evaluated with the exact norms.

    Parameters
    ----------
    problem : SynthesisProblem
        Problem; its ``solver`` section supplies the margins shared with ``nlp``
        (``wu_t_margin``: target :math:`\\|W_u T\\|_\\infty \\le 1 - m`;
        ``pole_margin``: (24d) and the disk bound tightened by that relative margin).

    Notes
    -----
    Why pole coordinates (:class:`~dob_env.synthesis.toolkit.PoleParametrization`) and not ``L``:

    * every point is a stable observer with decay rate :math:`\\ge \\sigma_S`, so (24d) is
      the bound ``x >= 0`` and every H∞ norm is finite (in ``L`` the norms are ``inf``
      outside the stability region, and the spectral abscissa is not even Lipschitz at
      multiple eigenvalues);
    * the implementability bound is a pair of smooth inequalities per factor;
    * the coordinates grow like logarithms of the pole frequencies, so a unit step means
      the same from the decay rate to kHz; ``L`` spans 10 orders of magnitude.

    The bound ``x >= 0`` is removed by :math:`x = |y|` (:meth:`penalized`): the boundary of
    (24d) becomes one more kink of the kind BFGS and gradient sampling handle anyway.
    """

    def __init__(self, problem: SynthesisProblem) -> None:
        self.problem = problem
        self.loop = loop_model(problem)
        self.pmap = ObserverPolynomialMap(self.loop.aug)
        opt = problem.solver
        self.param = PoleParametrization(
            self.loop.aug.n,
            problem.sigma_s * (1.0 + opt.pole_margin),
            problem.radius * (1.0 - opt.pole_margin),
        )
        self._nlp = GridNLP(
            problem, self.loop, self.pmap, self.param, FrequencyGrid(self.loop, np.ones(1))
        )
        self.log_wut_max = math.log(1.0 - opt.wu_t_margin)
        self.log_gamma = math.log(problem.gamma)
        self.evaluations = 0
        self._cache: dict[bytes, ExactPoint | None] = {}

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.param.size

    def start(self, L) -> np.ndarray:
        """Pole coordinates of a gain (poles outside the region are moved onto its edge)."""
        L = self.loop.aug.check_gain(L, "x0")
        return self.param.from_poles(self.loop.aug.eigenvalues(L))

    def gain(self, x) -> np.ndarray:
        """Observer gain of pole coordinates ``x``."""
        return self.pmap.gain(self.param.coefficients(x))

    def peak_gradients(self, x, frequencies: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Gradients in ``x`` of :math:`\\log|W_p(1-Q)|` and :math:`\\log|W_u T|` at ``frequencies``.

        Returns two arrays of shape ``(n, k)``. At :math:`\\omega = 0` and
        :math:`\\omega = \\infty` the responses do not depend on the gain (:math:`Q(0) = 1`
        by Theorem 1, :math:`Q(\\infty) = 0` since :math:`Q` is strictly proper): the
        gradient is zero there.
        """
        w = np.asarray(frequencies, dtype=float)
        dps = np.zeros((self.n, w.size))
        dut = np.zeros((self.n, w.size))
        ok = np.isfinite(w) & (w > 0)
        if np.any(ok):
            grid = FrequencyGrid(self.loop, w[ok])
            _, dwps, _, dwut = self._nlp.with_grid(grid).responses(np.asarray(x, dtype=float))
            pos = np.searchsorted(grid.omega, w[ok])
            dps[:, ok] = dwps[:, pos]
            dut[:, ok] = dwut[:, pos]
        return dps, dut

    def evaluate(self, x) -> ExactPoint | None:
        """Exact values and gradients at ``x`` (``None`` where the gain is not computable)."""
        x = np.asarray(x, dtype=float)
        key = x.tobytes()
        if key in self._cache:
            return self._cache[key]
        if len(self._cache) > 4096:
            self._cache.clear()
        self.evaluations += 1
        try:
            pt = self._evaluate(x)
        except (NonFiniteError, np.linalg.LinAlgError, FloatingPointError, OverflowError):
            pt = None
        self._cache[key] = pt
        return pt

    def _evaluate(self, x: np.ndarray) -> ExactPoint | None:
        if not np.all(np.isfinite(x)) or np.any(x < 0) or np.max(x) > 60.0:
            return None
        L = self.gain(x)
        (bv, bw), (tv, tw), (pv, pw) = exact_peaks(self.problem, self.loop, L)
        if not all(math.isfinite(v) and v > 0 for v in (bv, tv, pv)):
            return None
        dps, dut = self.peak_gradients(x, [bw, tw, pw])
        cons = [math.log(tv) - self.log_wut_max, math.log(pv) - self.log_gamma]
        grads = [dut[:, 1], dps[:, 2]]
        p = self.param
        if p.n_quad:
            g, J = p.disk(x)
            cons.extend(-g)
            grads.extend(-J)
        if p.odd:  # first-order factor s + c: c <= R
            _, _, c = p.factors(x)
            dga = p.sigma * math.exp(x[-1])
            cons.append(c / p.radius - 1.0)
            e = np.zeros(self.n)
            e[-1] = dga / p.radius
            grads.append(e)
        return ExactPoint(
            x=x,
            L=L,
            band=float(bv),
            wu_t=float(tv),
            wp_s=float(pv),
            frequencies=(float(bw), float(tw), float(pw)),
            log_band=math.log(bv),
            grad_band=dps[:, 0],
            constraints=np.array(cons, dtype=float),
            constraint_grads=np.array(grads, dtype=float),
        )

    # functions of the unconstrained variable y (x = |y|) ---------------------------
    def penalized(self, rho: float | None) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
        """``y -> (value, gradient)`` of the exact penalty or, for ``rho=None``, of phase I.

        Phase I is :math:`\\max_i c_i(|y|)`, the largest constraint value. Phase II is
        :math:`\\log f(|y|) + \\rho \\max(0, \\max_i c_i(|y|))`, the exact (l-infinity)
        penalty of the band objective ``f``: for :math:`\\rho` above the multipliers its
        local minimizers are those of (24)/(38). Both are max-type functions; their
        gradient is the one of the active piece (a subgradient at kinks).
        """

        def fun(y):
            y = np.asarray(y, dtype=float)
            pt = self.evaluate(np.abs(y))
            if pt is None:
                return math.inf, np.zeros_like(y)
            i = int(np.argmax(pt.constraints))
            c, dc = pt.constraints[i], pt.constraint_grads[i]
            if rho is None:
                val, grad = c, dc
            elif c > 0:
                val, grad = pt.log_band + rho * c, pt.grad_band + rho * dc
            else:
                val, grad = pt.log_band, pt.grad_band
            sign = np.where(y < 0, -1.0, 1.0)
            return float(val), grad * sign

        return fun


# --------------------------------------------------------------------------- algorithms


def min_norm_element(G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest-norm point of the convex hull of the rows of ``G``, and its weights.

    Solves :math:`\\min_\\lambda \\|G^T\\lambda\\|^2` over the unit simplex (a small QP).
    """
    G = np.atleast_2d(np.asarray(G, dtype=float))
    k = G.shape[0]
    if k == 1:
        return G[0].copy(), np.ones(1)
    scale = max(float(np.max(np.abs(G))), 1e-300)
    Gs = G / scale
    Q = Gs @ Gs.T
    lam0 = np.full(k, 1.0 / k)
    res = minimize(
        lambda lam: float(lam @ Q @ lam),
        lam0,
        jac=lambda lam: 2.0 * Q @ lam,
        method="SLSQP",
        bounds=[(0.0, 1.0)] * k,
        constraints=[
            {"type": "eq", "fun": lambda lam: lam.sum() - 1.0, "jac": lambda lam: np.ones(k)}
        ],
        options={"ftol": 1e-14, "maxiter": 200},
    )
    lam = np.clip(res.x, 0.0, None)
    lam = lam / lam.sum() if lam.sum() > 0 else lam0
    # Never worse than the best single vertex (SLSQP may stop early on degenerate hulls).
    j = int(np.argmin(np.einsum("ij,ij->i", G, G)))
    g = lam @ G
    if float(g @ g) > float(G[j] @ G[j]):
        lam = np.zeros(k)
        lam[j] = 1.0
        g = G[j].copy()
    return g, lam


@dataclass
class _Run:
    """State of one optimization path (shared by BFGS and gradient sampling)."""

    y: np.ndarray
    f: float
    g: np.ndarray
    nit: int = 0
    stop: str = ""
    stationarity: float = math.inf


def _weak_wolfe(fun, y, f, g, d, *, c1=1e-4, c2=0.9, max_steps=40):
    """Weak Wolfe line search of Lewis and Overton (doubling, then bisection).

    Returns ``(t, y_new, f_new, g_new, wolfe)``; ``t = 0`` when no step satisfies the
    Armijo condition (the direction is no descent direction in practice: a kink).
    ``wolfe`` says whether the curvature condition holds too.
    """
    gd = float(g @ d)
    lo, hi, t = 0.0, math.inf, 1.0
    best = None
    for _ in range(max_steps):
        yt = y + t * d
        ft, gt = fun(yt)
        if not math.isfinite(ft) or ft > f + c1 * t * gd:
            hi = t
        else:
            if best is None or ft < best[2]:
                best = (t, yt, ft, gt)
            if float(gt @ d) < c2 * gd:
                lo = t
            else:
                return t, yt, ft, gt, True
        t = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo
        if math.isfinite(hi) and hi - lo < 1e-14 * max(1.0, hi):
            break
    if best is not None:
        return (*best, False)
    return 0.0, y, f, g, False


def nonsmooth_bfgs(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    y0,
    *,
    max_iter: int = 200,
    tol: float = 1e-6,
    target: float = -math.inf,
    ball: float = 1e-3,
    callback: Callable[[np.ndarray], None] | None = None,
    stop_when: Callable[[], bool] | None = None,
) -> _Run:
    """BFGS with a weak Wolfe line search on a non-smooth function (Lewis and Overton, 2013).

    Parameters
    ----------
    fun : callable
        ``y -> (value, gradient)``; a gradient wherever the function is differentiable
        (almost everywhere for the max-type functions here). ``inf`` marks points outside
        the domain.
    y0 : array_like
        Start.
    max_iter : int
        Iteration limit.
    tol : float
        Stop when the min-norm element of the convex hull of the gradients at the last
        iterates within ``ball`` of the current one is below ``tol`` (the termination test
        of HANSO, an approximate Clarke stationarity certificate).
    target : float
        Stop once the value is ``<= target`` (phase I).
    ball : float
        Radius of that neighbourhood.
    callback : callable, optional
        Called with each new iterate.
    stop_when : callable, optional
        Checked after each iteration; ``True`` stops the run (an evaluation budget).

    Returns
    -------
    _Run
        Final point, value, gradient, iterations, stop reason and stationarity measure.

    Notes
    -----
    On non-smooth functions BFGS still converges to Clarke stationary points in practice:
    the inverse Hessian becomes ill-conditioned along the directions where the function is
    V-shaped, and the weak (not strong) Wolfe conditions are what lets the line search
    succeed there. References: A. S. Lewis and M. L. Overton, "Nonsmooth optimization via
    quasi-Newton methods", Math. Program. 141 (2013); J. V. Burke, D. Henrion, A. S. Lewis,
    M. L. Overton, "HIFOO - a MATLAB package for fixed-order controller design and H∞
    optimization", IFAC ROCOND (2006).
    """
    y = np.asarray(y0, dtype=float).copy()
    f, g = fun(y)
    run = _Run(y=y, f=f, g=g)
    if not math.isfinite(f):
        run.stop = "start outside the domain"
        return run
    n = y.size
    H = np.eye(n)
    first = True
    recent: list[tuple[np.ndarray, np.ndarray]] = [(y.copy(), g.copy())]
    for _ in range(max_iter):
        if f <= target:
            run.stop = "target reached"
            break
        d = -H @ g
        if not float(g @ d) < 0:
            H = np.eye(n)
            d = -g
        if not np.any(d):
            run.stop, run.stationarity = "zero gradient", 0.0
            break
        t, y_new, f_new, g_new, wolfe = _weak_wolfe(fun, y, f, g, d)
        if t == 0.0:
            run.stop = "line search found no decrease (kink)"
            break
        s, dg = y_new - y, g_new - g
        sy = float(s @ dg)
        if wolfe and sy > 1e-300:
            if first:
                H = (sy / float(dg @ dg)) * np.eye(n)
                first = False
            rho = 1.0 / sy
            V = np.eye(n) - rho * np.outer(s, dg)
            H = V @ H @ V.T + rho * np.outer(s, s)
        y, f, g = y_new, f_new, g_new
        run.nit += 1
        if callback is not None:
            callback(y)
        recent = [(z, gz) for z, gz in recent[-(2 * n) :] if np.max(np.abs(z - y)) <= ball]
        recent.append((y.copy(), g.copy()))
        gstar, _ = min_norm_element(np.array([gz for _, gz in recent]))
        run.stationarity = float(np.linalg.norm(gstar))
        if run.stationarity <= tol:
            run.stop = "stationary (min-norm gradient in the neighbourhood below tol)"
            break
        if stop_when is not None and stop_when():
            run.stop = "evaluation budget"
            break
    else:
        run.stop = "iteration limit"
    run.y, run.f, run.g = y, f, g
    return run


def gradient_sampling(
    fun: Callable[[np.ndarray], tuple[float, np.ndarray]],
    run: _Run,
    rng: np.random.Generator,
    *,
    iterations: int,
    radius: float,
    min_radius: float,
    tol: float,
    callback: Callable[[np.ndarray], None] | None = None,
) -> _Run:
    """Gradient sampling (Burke, Lewis and Overton, 2005) from the end of a BFGS run.

    Each iteration samples ``2n`` gradients in the ball of radius :math:`\\epsilon` around
    the iterate; the min-norm element :math:`g^*` of their convex hull (with the gradient
    at the iterate) is a descent direction for the non-smooth function unless the point is
    :math:`\\epsilon`-stationary (``|g*| <= tol``), in which case :math:`\\epsilon` shrinks.
    The final :math:`|g^*|` at the final radius is the stationarity measure reported.
    """
    y, f, g = run.y, run.f, run.g
    n = y.size
    eps = radius
    for _ in range(iterations):
        if eps < min_radius:
            break
        u = rng.standard_normal((2 * n, n))
        u *= (rng.uniform(size=(2 * n, 1)) ** (1.0 / n)) / np.linalg.norm(u, axis=1, keepdims=True)
        G = [g]
        for du in u:
            fs, gs = fun(y + eps * du)
            if math.isfinite(fs):
                G.append(gs)
        gstar, _ = min_norm_element(np.array(G))
        norm = float(np.linalg.norm(gstar))
        run.stationarity = norm
        if norm <= tol:
            eps *= 0.1
            continue
        d = -gstar
        t, accepted = 1.0, False
        for _ in range(40):
            ft, gt = fun(y + t * d)
            if math.isfinite(ft) and ft < f - 1e-6 * t * norm * norm:
                accepted = True
                break
            t *= 0.5
        run.nit += 1
        if not accepted:
            eps *= 0.1
            continue
        y, f, g = y + t * d, ft, gt
        if callback is not None:
            callback(y)
    run.y, run.f, run.g = y, f, g
    run.stop += f"; gradient sampling to radius {eps:.1e}, |g*| = {run.stationarity:.2e}"
    return run


# --------------------------------------------------------------------------- driver

#: Violation (log units) below which a penalized minimizer counts as on the boundary: the
#: weight is not raised (the best strictly feasible iterate nearby is returned).
_SETTLED = 1e-5


class _Tracker:
    """Keeps the best feasible (and the least infeasible) exact point seen, and the path."""

    def __init__(self, model: NonsmoothModel) -> None:
        self.model = model
        self.best: ExactPoint | None = None
        self.least: ExactPoint | None = None
        self.history = {"objective": [], "wu_t": [], "wp_s": [], "phase": []}
        self.phase = "restore"

    def see(self, y) -> None:
        pt = self.model.evaluate(np.abs(np.asarray(y, dtype=float)))
        if pt is None:
            return
        h = self.history
        h["objective"].append(pt.band)
        h["wu_t"].append(pt.wu_t)
        h["wp_s"].append(pt.wp_s)
        h["phase"].append(self.phase)
        self.offer(pt)

    def offer(self, pt: ExactPoint) -> None:
        if pt.feasible and (self.best is None or pt.band < self.best.band):
            self.best = pt
        if self.least is None or pt.violation < self.least.violation:
            self.least = pt


def _local(model: NonsmoothModel, x0: np.ndarray, opt: NonsmoothOptions, rng) -> dict:
    """Phase I (if needed), the penalty rounds with BFGS restarts, then gradient sampling."""
    tracker = _Tracker(model)
    budget0 = model.evaluations
    y = np.asarray(x0, dtype=float).copy()
    tracker.see(y)
    nit = 0
    notes = []
    pt = model.evaluate(np.abs(y))
    if pt is None:
        return {"tracker": tracker, "nit": 0, "notes": ["start is not computable"], "rho": None}

    def over_budget() -> bool:
        return model.evaluations - budget0 >= opt.max_evaluations

    # Phase I: drive the largest constraint value below -min(restore_margin, violation):
    # far inside from a bad start, just inside from a nearly feasible one (a polish).
    if pt.violation > 0:
        target = -min(opt.restore_margin, pt.violation)
        fun = model.penalized(None)
        for _ in range(opt.restarts + 1):
            run = nonsmooth_bfgs(
                fun,
                y,
                max_iter=opt.max_iterations,
                tol=opt.tol,
                target=target,
                callback=tracker.see,
                stop_when=over_budget,
            )
            nit += run.nit
            y = run.y
            if run.f <= target or run.nit == 0 or over_budget():
                break
        if run.f > 0:
            notes.append(
                f"phase I stalled at largest constraint value {run.f:.4g} ({run.stop}): "
                "no feasible point found from this start"
            )
            return {"tracker": tracker, "nit": nit, "notes": notes, "rho": None}
        notes.append(f"phase I: feasible after {nit} iterations")

    # Phase II: exact penalty, weight raised while the minimizer is infeasible.
    tracker.phase = "bfgs"
    rho = opt.penalty
    run = None
    while True:
        fun = model.penalized(rho)
        for _ in range(opt.restarts + 1):
            f_before = fun(y)[0]
            run = nonsmooth_bfgs(
                fun,
                y,
                max_iter=opt.max_iterations,
                tol=opt.tol,
                callback=tracker.see,
                stop_when=over_budget,
            )
            nit += run.nit
            y = run.y
            if run.nit == 0 or run.f >= f_before - 1e-12 * abs(f_before) or over_budget():
                break
        pt = model.evaluate(np.abs(y))
        if (
            pt is None
            or pt.violation <= _SETTLED
            or rho * opt.penalty_growth > opt.max_penalty
            or over_budget()
        ):
            break
        rho *= opt.penalty_growth
    stop = run.stop if run is not None else ""
    stationarity = run.stationarity if run is not None else math.inf
    if opt.sampling_iterations and run is not None:
        tracker.phase = "sampling"
        base = run.nit
        run = gradient_sampling(
            model.penalized(rho),
            run,
            rng,
            iterations=opt.sampling_iterations,
            radius=opt.sampling_radius,
            min_radius=opt.min_sampling_radius,
            tol=opt.tol,
            callback=tracker.see,
        )
        nit += run.nit - base
        stop, stationarity = run.stop, run.stationarity
    notes.append(f"penalty weight {rho:g}; stop: {stop}")
    if over_budget():
        notes.append(f"evaluation budget {opt.max_evaluations} exhausted")
    return {
        "tracker": tracker,
        "nit": nit,
        "notes": notes,
        "rho": rho,
        "stationarity": stationarity,
    }


def solve_nonsmooth(
    problem: SynthesisProblem,
    *,
    progress: bool = False,
    x0: Sequence[float] | None = None,
    **options,
) -> SynthesisResult:
    """Solve (24)/(38) by non-smooth BFGS and gradient sampling on the exact H∞ norms.

    Parameters
    ----------
    problem : SynthesisProblem
        Problem. ``solver.wu_t_margin`` and ``solver.pole_margin`` give the same design
        targets as ``nlp``; ``solver.pole_cap`` bounds the poles when the problem has no
        ``max_pole_magnitude``.
    progress : bool
        Progress bar over the starts (stderr).
    x0 : sequence of float, optional
        Extra starting gain ``L`` (``tf2ss``), tried right after ``L0``.
    **options
        Fields of :class:`NonsmoothOptions` (``starts``, ``seed``, ``max_iterations``, ...).

    Returns
    -------
    SynthesisResult
        Built by :func:`dob_env.synthesis.result.make_result`. ``stationarity`` is the last
        min-norm gradient measure; ``evaluations`` counts exact evaluations.

    Raises
    ------
    ConfigError
        On an unknown option, or a problem that no gain can satisfy
        (:func:`dob_env.synthesis.problem.check_necessary_conditions`).

    Notes
    -----
    In the spirit of hinfstruct (Apkarian and Noll, "Nonsmooth H∞ synthesis", IEEE TAC 51,
    2006) and HIFOO (Burke, Henrion, Lewis, Overton, 2006): the functions are maxima over
    frequency of :math:`|W_p(1 - Q)|` (band and whole axis) and :math:`|W_u T|`, evaluated
    exactly; at the peak frequency :math:`\\omega^*` their gradient is that of
    :math:`\\log|G(j\\omega^*, x)|` (Danskin), from the closed forms of
    :mod:`dob_env.analysis.freqresp`.

    1. Variables: pole coordinates :math:`x = |y|` (see :class:`NonsmoothModel`).
    2. Phase I (only from an infeasible start): minimize the largest constraint value
       :math:`\\max_i c_i`, a max of H∞ norms, until every constraint holds with margin.
    3. Phase II: the exact penalty :math:`\\log f + \\rho\\max(0, \\max_i c_i)`, by BFGS
       with weak Wolfe line search (Lewis-Overton), restarted with a fresh Hessian;
       :math:`\\rho` grows while the minimizer is infeasible.
    4. Gradient sampling around the BFGS end point gives the stationarity certificate
       (and escapes kinks where BFGS stalled).
    5. The answer is the best point seen that satisfies every constraint by the exact
       norms (constraints are evaluated at every iterate, so this costs nothing).
    """
    t0 = time.perf_counter()
    opt = NonsmoothOptions.from_options(options)
    check_necessary_conditions(problem)
    with single_threaded_blas():
        model = NonsmoothModel(problem)
        starts = [("L0", model.start(initial_gain(problem, model.loop)))]
        if x0 is not None:
            starts.append(("x0", model.start(x0)))
        rng = np.random.default_rng(opt.seed)
        while len(starts) < opt.starts:
            starts.append((f"random{len(starts)}", model.param.random(rng)))
        return _solve(model, opt, starts, progress=progress, t0=t0)


def refine_nonsmooth(
    problem: SynthesisProblem, L, *, progress: bool = False, **options
) -> SynthesisResult:
    """Run the ``nonsmooth`` local method from the gain ``L`` only (no ``L0``, no random starts).

    Used to polish designs found elsewhere (the ``global`` method); options as for
    :func:`solve_nonsmooth` (``starts`` and ``seed`` are ignored).
    """
    t0 = time.perf_counter()
    opt = NonsmoothOptions.from_options(options)
    check_necessary_conditions(problem)
    with single_threaded_blas():
        model = NonsmoothModel(problem)
        return _solve(model, opt, [("x0", model.start(L))], progress=progress, t0=t0)


def _rank(run: dict) -> tuple[bool, float]:
    """Sort key of a run: feasible first, then by band objective (or by violation)."""
    tr = run["tracker"]
    if tr.best is not None:
        return (False, tr.best.band)
    return (True, math.inf if tr.least is None else tr.least.violation)


def _solve(model: NonsmoothModel, opt: NonsmoothOptions, starts, *, progress: bool, t0: float):
    problem, loop = model.problem, model.loop
    iterator = starts
    bar = None
    if progress:
        bar = tqdm(starts, desc="dob synth (nonsmooth)", unit="start", leave=False)
        iterator = bar
    screen = opt
    if len(starts) > 1:
        screen = replace(opt, max_evaluations=opt.screen_evaluations, sampling_iterations=0)
    runs = []
    for name, xs in iterator:
        out = _local(model, xs, screen, np.random.default_rng([opt.seed, len(runs)]))
        out["name"] = name
        runs.append(out)
        if bar is not None:
            ok = [r["tracker"].best.band for r in runs if r["tracker"].best is not None]
            bar.set_postfix(best=f"{min(ok):.4g}" if ok else "none")
    if bar is not None:
        bar.close()
    if len(starts) > 1:
        # Screened: finish the most promising start with the full budget.
        lead = min(runs, key=_rank)
        pt0 = lead["tracker"].best or lead["tracker"].least
        if pt0 is not None:
            out = _local(model, pt0.x, opt, np.random.default_rng([opt.seed, len(runs)]))
            out["name"] = lead["name"]
            out["nit"] += lead["nit"]
            hist = lead["tracker"].history
            for key in hist:
                hist[key].extend(out["tracker"].history[key])
            out["tracker"].history = hist
            out["notes"] = [
                f"screened {len(starts)} starts with {opt.screen_evaluations} evaluations each"
            ] + out["notes"]
            runs.append(out)
    feasible = [r for r in runs if r["tracker"].best is not None]
    total_nit = sum(r["nit"] for r in runs)
    if feasible:
        best = min(feasible, key=lambda r: r["tracker"].best.band)
        pt = best["tracker"].best
    else:
        best = min(
            runs,
            key=lambda r: math.inf if r["tracker"].least is None else r["tracker"].least.violation,
        )
        pt = best["tracker"].least
        if pt is None:
            raise NonFiniteError("synthesis", "no start gave a computable gain")
    msg = f"{len(starts)} start(s), best from {best['name']}; " + "; ".join(best["notes"])
    if not feasible:
        msg = "no feasible point found by any start: " + msg
    elif problem.max_pole_magnitude is None:
        if np.max(np.abs(model.param.poles(pt.x))) >= 0.995 * problem.radius:
            msg += (
                f"; no implementability bound: the numerical safeguard |lambda| <= "
                f"{problem.radius:.4g} rad/s (solver.pole_cap) is active"
            )
    return make_result(
        problem,
        pt.L,
        method="nonsmooth",
        iterations=best["nit"],
        seconds=time.perf_counter() - t0,
        history=best["tracker"].history,
        message=msg,
        converged=bool(feasible),
        loop=loop,
        total_iterations=total_nit,
        starts=len(starts),
        evaluations=model.evaluations,
        stationarity=float(best.get("stationarity", math.inf)),
        start_objectives=sorted(r["tracker"].best.band for r in feasible),
    )
