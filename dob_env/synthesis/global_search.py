"""Global search for the observer gain: seeded CMA-ES restarts, polished locally.

The method ``"global"`` of :func:`dob_env.synthesis.registry.synthesize`: its best feasible point is
the "best known" design of a problem config, the reference the local methods are measured
against (``benchmarks/bench_synthesis_methods.py``).
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from tqdm import tqdm

from dob_env.analysis.freqresp import ObserverPolynomialMap
from dob_env.errors import (
    ConfigError,
    NonFiniteError,
    check_int,
    check_positive,
    reject_unknown_keys,
)
from dob_env.synthesis.nlp import solve_nlp
from dob_env.synthesis.nonsmooth import refine_nonsmooth
from dob_env.synthesis.problem import (
    SynthesisProblem,
    check_necessary_conditions,
    evaluate_gain,
    initial_gain,
    loop_model,
)
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning, is_feasible, make_result
from dob_env.synthesis.toolkit import (
    GridNLP,
    PoleParametrization,
    base_grid,
    single_threaded_blas,
)

__all__ = ["GlobalOptions", "solve_global"]


@dataclass(frozen=True)
class GlobalOptions:
    """Options of the ``global`` method (keyword arguments of :func:`solve_global`).

    Parameters
    ----------
    runs : int
        CMA-ES runs. The first starts from ``L0`` (or ``x0``), the others from seeded
        random observer polynomials.
    seed : int
        Seed: the same seed gives the same design.
    popsize : int
        Population of each CMA-ES run (0: CMA-ES's default, 8 for five variables).
    max_evaluations : int
        Fitness evaluations per run.
    sigma0 : float
        Initial step size, as a fraction of each variable's range.
    penalty : float
        Weight of the grid constraint violation (log units) in the fitness.
    polish : int
        How many of the best distinct CMA-ES points are polished by ``nlp``.
    nonsmooth : bool
        Also polish the best design by ``nonsmooth`` (exact-norm BFGS).
    nonsmooth_evaluations : int
        Exact-evaluation budget of that polish.
    """

    runs: int = 4
    seed: int = 0
    popsize: int = 0
    max_evaluations: int = 2000
    sigma0: float = 0.3
    penalty: float = 100.0
    polish: int = 3
    nonsmooth: bool = True
    nonsmooth_evaluations: int = 600

    def __post_init__(self) -> None:
        for name, low in (
            ("runs", 1),
            ("seed", 0),
            ("popsize", 0),
            ("max_evaluations", 10),
            ("polish", 1),
            ("nonsmooth_evaluations", 1),
        ):
            check_int(f"global.{name}", getattr(self, name), low)
        if self.popsize == 1:
            raise ConfigError("global.popsize", "must be 0 (default) or >= 2")
        s = check_positive("global.sigma0", self.sigma0)
        if s > 1.0:
            raise ConfigError("global.sigma0", f"must be <= 1 (a fraction of the range), got {s}")
        object.__setattr__(self, "sigma0", s)
        object.__setattr__(self, "penalty", check_positive("global.penalty", self.penalty))
        if not isinstance(self.nonsmooth, bool):
            raise ConfigError("global.nonsmooth", f"expected true or false, got {self.nonsmooth!r}")

    @classmethod
    def from_options(cls, options: dict) -> GlobalOptions:
        """Build from keyword options, rejecting unknown keys (named ``global.<key>``)."""
        reject_unknown_keys("global", options, [f.name for f in fields(cls)])
        return cls(**options)


@contextlib.contextmanager
def _preserved_numpy_rng():
    """CMA-ES seeds NumPy's global generator; restore it so callers see no side effect."""
    state = np.random.get_state()  # noqa: NPY002 - cma uses the legacy global generator
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


class _Fitness:
    """Grid penalty fitness of normalized pole coordinates ``z`` in ``[0, 1]^n``."""

    def __init__(self, nlp: GridNLP, penalty: float) -> None:
        self.nlp = nlp
        lo, hi = np.array(nlp.param.bounds()).T
        self.lo, self.span = lo, hi - lo
        self.penalty = penalty
        self.evaluations = 0

    def x(self, z) -> np.ndarray:
        return self.nlp.param.clip(self.lo + np.clip(np.asarray(z, dtype=float), 0, 1) * self.span)

    def z(self, x) -> np.ndarray:
        return np.clip((np.asarray(x, dtype=float) - self.lo) / self.span, 0.0, 1.0)

    def __call__(self, z) -> tuple[float, float, float]:
        """``(fitness, log band peak, violation)`` on the grid."""
        self.evaluations += 1
        x = self.x(z)
        try:
            wps, _, _, _ = self.nlp.responses(x)
            viol = self.nlp.violation(x)
        except (NonFiniteError, np.linalg.LinAlgError, FloatingPointError):
            return 1e6, math.inf, math.inf
        band = float(np.max(wps[self.nlp.band]))
        return band + self.penalty * viol, band, viol


def _cma_run(fit: _Fitness, z0, opt: GlobalOptions, seed: int, budget, bar, hist) -> list[dict]:
    """One CMA-ES run; returns its evaluated points ranked (feasible on the grid first)."""
    import cma  # optional (the global extra): loaded when the method runs

    cma_opts = {
        "seed": seed,
        "bounds": [0.0, 1.0],
        "maxfevals": budget,
        "verbose": -9,
        "tolfun": 1e-12,
        "tolx": 1e-9,
    }
    if opt.popsize:
        cma_opts["popsize"] = opt.popsize
    with _preserved_numpy_rng(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        es = cma.CMAEvolutionStrategy(np.asarray(z0, dtype=float), opt.sigma0, cma_opts)
        best: dict | None = None
        pool: list[dict] = []
        gens = 0
        while not es.stop():
            Z = es.ask()
            vals = []
            for z in Z:
                fval, band, viol = fit(z)
                vals.append(fval)
                cand = {"z": np.array(z), "fitness": fval, "band": band, "violation": viol}
                pool.append(cand)
                if best is None or fval < best["fitness"]:
                    best = cand
            es.tell(Z, vals)
            gens += 1
            if bar is not None:
                bar.update(len(Z))
            if best is not None and math.isfinite(best["band"]):
                hist["objective"].append(math.exp(best["band"]))
                hist["wu_t"].append(math.nan)
                hist["wp_s"].append(math.nan)
                hist["phase"].append("cma")
    pool.sort(key=lambda c: c["fitness"])
    return [{"gens": gens, **c} for c in pool[: 4 * max(opt.polish, 1)]]


def _distinct(cands: list[dict], k: int, tol: float = 0.02) -> list[dict]:
    """The ``k`` best candidates, skipping those within ``tol`` (normalized) of a kept one."""
    kept: list[dict] = []
    for c in sorted(cands, key=lambda c: c["fitness"]):
        if all(np.max(np.abs(c["z"] - d["z"])) > tol for d in kept):
            kept.append(c)
        if len(kept) == k:
            break
    return kept


def solve_global(
    problem: SynthesisProblem,
    *,
    progress: bool = False,
    x0: Sequence[float] | None = None,
    **options,
) -> SynthesisResult:
    """Best-known design: seeded CMA-ES runs on the grid, polished by ``nlp`` and ``nonsmooth``.

    Parameters
    ----------
    problem : SynthesisProblem
        Problem (``solver`` options apply to the ``nlp`` polish).
    progress : bool
        Progress bar (stderr).
    x0 : sequence of float, optional
        Starting gain ``L`` (``tf2ss``) of the first CMA-ES run instead of ``L0``. The result
        is never worse than ``x0`` (or ``L0``) when that start is feasible.
    **options
        Fields of :class:`GlobalOptions`.

    Returns
    -------
    SynthesisResult
        Built by :func:`dob_env.synthesis.result.make_result`; ``candidates`` lists the exact
        objective of every polished candidate (``inf`` when infeasible).

    Raises
    ------
    ConfigError
        On an unknown option, or a problem no gain can satisfy.

    Notes
    -----
    1. Variables: the pole coordinates of :class:`~dob_env.synthesis.toolkit.PoleParametrization`
       scaled to the unit box, so (24d) and a coarse form of the disk bound are the box.
    2. Fitness: :math:`\\log` of the grid band peak plus ``penalty`` times the largest
       grid violation of (24b), (24c) and the disk bound (log units), on the grid of
       ``nlp`` (fast, vectorized; a grid can miss a narrow peak, hence step 4).
    3. ``runs`` CMA-ES runs (N. Hansen's ``cma`` package), the first from ``L0`` (or
       ``x0``), the others from seeded random polynomials, each seeded from ``seed``.
    4. The ``polish`` best distinct points are polished by ``nlp`` (which also solves from
       ``L0`` each time), the best of those by ``nonsmooth``; every candidate, and the
       start itself, is judged by the exact norms, and the best feasible one is returned.
    """
    opt = GlobalOptions.from_options(options)
    check_necessary_conditions(problem)
    try:
        import cma  # noqa: F401  (optional, the global extra: checked before the method runs)
    except ImportError as exc:  # pragma: no cover - cma is a declared extra
        raise ConfigError(
            "method", "method 'global' needs the cma package (pip install cma)"
        ) from exc
    with single_threaded_blas():
        return _solve(problem, opt, progress=progress, x0=x0)


def _solve(problem: SynthesisProblem, opt: GlobalOptions, *, progress: bool, x0) -> SynthesisResult:
    t0 = time.perf_counter()
    solver = problem.solver
    loop = loop_model(problem)
    aug = loop.aug
    pmap = ObserverPolynomialMap(aug)
    param = PoleParametrization(
        aug.n,
        problem.sigma_s * (1.0 + solver.pole_margin),
        problem.radius * (1.0 - solver.pole_margin),
    )
    nlp = GridNLP(problem, loop, pmap, param, base_grid(problem, loop))
    fit = _Fitness(nlp, opt.penalty)

    start_L = initial_gain(problem, loop) if x0 is None else aug.check_gain(x0, "x0")
    start_name = "L0" if x0 is None else "x0"
    rng = np.random.default_rng(opt.seed)
    z_starts = [fit.z(param.from_poles(aug.eigenvalues(start_L)))]
    while len(z_starts) < opt.runs:
        z_starts.append(fit.z(param.random(rng)))

    bar = None
    if progress:
        bar = tqdm(
            total=opt.runs * opt.max_evaluations,
            desc="dob synth (global: cma-es)",
            unit="eval",
            leave=False,
        )
    history = {"objective": [], "wu_t": [], "wp_s": [], "phase": []}
    cands: list[dict] = []
    gens = 0
    for i, z0 in enumerate(z_starts):
        ranked = _cma_run(fit, z0, opt, 1 + 1000 * opt.seed + i, opt.max_evaluations, bar, history)
        if ranked:
            gens += ranked[0]["gens"]
        cands.extend(ranked)
    if bar is not None:
        bar.close()

    # Polish: nlp from each of the best distinct points, then nonsmooth from the best.
    pick = _distinct(cands, opt.polish)
    quiet = replace(problem, solver=replace(solver, starts=1))
    designs: list[tuple[str, np.ndarray, SynthesisResult | None]] = [(start_name, start_L, None)]
    pbar = None
    if progress:
        pbar = tqdm(
            total=len(pick) + int(opt.nonsmooth), desc="dob synth (global: polish)", leave=False
        )
    nit = gens
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SynthesisWarning)
        for k, c in enumerate(pick):
            L = pmap.gain(param.coefficients(fit.x(c["z"])))
            designs.append((f"cma{k}", L, None))
            res = solve_nlp(quiet, x0=L)
            designs.append((f"cma{k}+nlp", res.L, res))
            nit += res.get("total_iterations", res.iterations)
            if pbar is not None:
                pbar.update(1)
        judged = [(name, L, res, evaluate_gain(problem, L, loop)) for name, L, res in designs]
        ok = [d for d in judged if is_feasible(problem, d[3])]
        if opt.nonsmooth and ok:
            name, L, _, _ = min(ok, key=lambda d: d[3].band_objective)
            res = refine_nonsmooth(problem, L, max_evaluations=opt.nonsmooth_evaluations)
            nit += res.get("total_iterations", res.iterations)
            judged.append((f"{name}+nonsmooth", res.L, res, res.metrics))
            if pbar is not None:
                pbar.update(1)
    if pbar is not None:
        pbar.close()
    ok = [d for d in judged if is_feasible(problem, d[3])]
    if ok:
        name, L, res, _ = min(ok, key=lambda d: d[3].band_objective)
        msg = f"{opt.runs} CMA-ES runs ({fit.evaluations} grid evaluations), best from {name}"
    else:
        name, L, res, _ = min(judged, key=lambda d: _violation_key(problem, d[3]))
        msg = (
            f"no feasible point found by {opt.runs} CMA-ES runs ({fit.evaluations} grid "
            f"evaluations) and {len(pick)} nlp polishes; closest: {name}"
        )
    if res is not None:
        for key in history:
            history[key].extend(res.history.get(key, []))
    return make_result(
        problem,
        L,
        method="global",
        iterations=nit,
        seconds=time.perf_counter() - t0,
        history=history,
        message=msg,
        converged=bool(ok),
        loop=loop,
        total_iterations=nit,
        starts=opt.runs,
        evaluations=fit.evaluations,
        candidates={
            d[0]: (d[3].band_objective if is_feasible(problem, d[3]) else math.inf) for d in judged
        },
        start_objectives=sorted(d[3].band_objective for d in ok),
    )


def _violation_key(problem: SynthesisProblem, m) -> float:
    """How far an infeasible design is from feasibility (log units, for ranking)."""
    if not m.stable:
        return math.inf
    parts = [
        math.log(max(m.wu_t, 1e-300)),
        math.log(max(m.wp_s, 1e-300) / problem.gamma),
        (m.max_re_eig + problem.sigma_s) / problem.sigma_s,
    ]
    if problem.max_pole_magnitude is not None:
        parts.append(math.log(m.max_abs_eig / problem.max_pole_magnitude))
    return max(0.0, *parts)
