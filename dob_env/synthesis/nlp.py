"""The ``nlp`` method: multi-start SLSQP in pole coordinates on a grid, then exchange steps."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from dob_env.analysis.freqresp import ObserverPolynomialMap
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.synthesis.problem import (
    SynthesisProblem,
    corner_radii,
    initial_gain,
    loop_model,
    sampled_loops_24b,
)
from dob_env.synthesis.result import SynthesisResult, make_result
from dob_env.synthesis.toolkit import (
    FEAS_TOL,
    GridNLP,
    PoleParametrization,
    base_grid,
    exact_peaks,
    single_threaded_blas,
)

__all__ = ["solve_nlp"]


def solve_nlp(
    problem: SynthesisProblem,
    *,
    progress: bool = False,
    x0: Sequence[float] | None = None,
    from_x0_only: bool = False,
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
    from_x0_only : bool
        Start from ``x0`` alone (no ``L0``, no random starts): the repair of a design
        that is nearly feasible for a tightened problem.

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
    with single_threaded_blas():
        return _solve_nlp(problem, progress=progress, x0=x0, from_x0_only=from_x0_only)


def _solve_nlp(
    problem: SynthesisProblem, *, progress: bool, x0, from_x0_only: bool = False
) -> SynthesisResult:
    t0 = time.perf_counter()
    opt = problem.solver
    loop = loop_model(problem)
    aug = loop.aug
    pmap = ObserverPolynomialMap(aug)
    sigma = problem.sigma_s * (1.0 + opt.pole_margin)
    param = PoleParametrization(aug.n, sigma, problem.radius * (1.0 - opt.pole_margin))
    nlp = GridNLP(problem, loop, pmap, param, base_grid(problem, loop))

    L0 = initial_gain(problem, loop)
    starts = [("L0", param.from_poles(aug.eigenvalues(L0)))]
    if x0 is not None:
        starts.append(("x0", param.from_poles(aug.eigenvalues(aug.check_gain(x0, "x0")))))
    rng = np.random.default_rng(opt.seed)
    if from_x0_only:
        if x0 is None:
            raise ConfigError("x0", "from_x0_only needs a starting gain x0")
        starts = starts[1:]
    else:
        while len(starts) < opt.starts:
            starts.append((f"random{len(starts)}", param.random(rng)))

    runs = []
    total_nit = 0
    bar = None
    iterator = starts
    if progress:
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
            ok = [r["objective"] for r in runs if r["violation"] <= FEAS_TOL]
            bar.set_postfix(best=f"{min(ok):.4g}" if ok else "none")
    if bar is not None:
        bar.close()
    if not runs:
        raise NonFiniteError("synthesis", "every start failed")

    # Grid-feasible first, then by objective; refine the best few by the exchange step.
    runs.sort(key=lambda r: (r["violation"] > FEAS_TOL, r["objective"]))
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
        start_objectives=sorted(float(r["objective"]) for r in runs if r["violation"] <= FEAS_TOL),
        bound_active=bound_active,
    )


def _history(nlp: GridNLP, path, phase: str, history: dict) -> None:
    for x in path:
        obj, wut, wps = nlp.peaks(x)
        history["objective"].append(obj)
        history["wu_t"].append(wut)
        history["wp_s"].append(wps)
        history["phase"].append(phase)


def _exchange(problem, loop, nlp: GridNLP, run) -> dict:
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
        (bv, bw), (tv, tw), (pv, pw) = exact_peaks(problem, loop, L)
        history["objective"].append(bv)
        history["wu_t"].append(tv)
        history["wp_s"].append(pv)
        history["phase"].append("exact")
        feasible = bool(tv < 1.0 - 0.5 * margin and pv <= problem.gamma)
        sws = []
        if problem.sampled is not None:  # the sampled (24b), exactly (slycot's ab13dd)
            for sloop in sampled_loops_24b(problem, L):
                peak = sloop.wu_t()
                feasible = feasible and peak.value < 1.0 - 0.5 * margin
                sws.append(2.0 * math.pi * peak.frequency_hz)
            if problem.sampled.stability:
                rho = max(corner_radii(problem, L))
                feasible = feasible and rho < 1.0 - 0.5 * problem.sampled.stability_margin
        exact_obj = bv
        agree = bv <= grid_nlp.peaks(x)[0] * (1.0 + 1e-6)
        if (feasible and agree) or rounds == opt.max_exchange:
            break
        new = np.array([f for f in (bw, tw, pw, *sws) if math.isfinite(f) and f > 0])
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
