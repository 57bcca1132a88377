"""Synthesis (24)/(38): wall time and iterations from L0, against plain SLSQP with FD gradients.

Usage: ``python -m benchmarks.bench_synthesis`` (also run by ``make bench``).

For the printed problem (``configs/synthesis/paper.yaml``) and the implementable one
(``paper_implementable.yaml``, ``|lambda| <= 2 pi 40 rad/s``) the table gives, measured in
the same run:

* ``nlp L0``: :func:`dob_env.synthesis.registry.synthesize` with one start, from ``L0`` (the fast
  local mode);
* ``nlp 40``: the shipped config (``L0`` and 39 seeded random starts);
* ``peer``: plain ``scipy.optimize.minimize(method="SLSQP")`` from ``L0`` directly on the
  gain ``L``, with its default finite-difference gradients, the band objective (38) as the
  max over a grid, and (24b)-(24d) (and the bound) as grid/eigenvalue constraints.

Every design is judged by the exact norms (:meth:`dob_env.analysis.loop.LoopModel.metrics`).
``obj/best`` divides the objective by that of ``nlp 40``; ``time/peer`` divides wall time by
the peer's. ``hits`` counts the random starts that end within 0.1 % of the best objective:
many independent starts agreeing is the evidence that the best is the best.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from scipy.optimize import minimize

from dob_env.analysis.freqresp import system_response
from dob_env.designs import load_design
from dob_env.synthesis.problem import evaluate_gain, initial_gain, load_problem, loop_model
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisWarning
from dob_env.units import TWO_PI

__all__ = ["main", "plain_slsqp_peer"]

CONFIGS = (
    ("printed", "configs/synthesis/paper.yaml"),
    ("|lam|<=2pi40", "configs/synthesis/paper_implementable.yaml"),
)


def plain_slsqp_peer(problem, *, maxiter: int = 200) -> tuple[np.ndarray, int, float]:
    """Plain SLSQP with finite differences from ``L0`` on the gain itself.

    Returns ``(L, iterations, seconds)``. Responses come from the state-space models of
    :class:`dob_env.analysis.loop.LoopModel` on a fixed grid (no parametrization, no analytic
    gradient, no exchange, no multi-start): the baseline issue 2 says stalls.
    """
    t0 = time.perf_counter()
    loop = loop_model(problem)
    lo, hi = problem.band_hz
    band = np.geomspace(TWO_PI * lo, TWO_PI * hi, 160)
    wide = np.geomspace(1e-2, 1e5, 700)

    def objective(L):
        try:
            return float(np.max(np.abs(system_response(loop.Wp_S(L), band))))
        except Exception:
            return 1e6

    def cons(L):
        try:
            eig = loop.aug.eigenvalues(L)
            out = [
                1.0 - loop.Wu * np.max(np.abs(system_response(loop.T(L), wide))),
                problem.gamma - np.max(np.abs(system_response(loop.Wp_S(L), wide))),
                -problem.sigma_s - np.max(eig.real),
            ]
            if problem.max_pole_magnitude is not None:
                out.append(1.0 - np.max(np.abs(eig)) / problem.max_pole_magnitude)
            return np.array(out)
        except Exception:
            return -1e6 * np.ones(4)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(
            objective,
            initial_gain(problem, loop),
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": cons}],
            options={"maxiter": maxiter},
        )
    return np.asarray(res.x), int(res.nit), time.perf_counter() - t0


def _row(label, metrics, problem, iterations, seconds, best, peer_seconds, extra=""):
    feas = metrics.feasible and (
        problem.max_pole_magnitude is None
        or metrics.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    )
    return (
        f"  {label:9s} {metrics.band_objective:11.4g} {metrics.band_objective / best:9.3g} "
        f"{metrics.wu_t:8.4f} {metrics.wp_s:7.3f} {metrics.max_re_eig:9.2f} "
        f"{metrics.max_abs_eig:9.1f} {'yes' if feas else 'NO':>5s} {iterations:6d} "
        f"{seconds:8.2f} {seconds / peer_seconds:9.3g} {extra}"
    )


def main() -> None:
    """Print the benchmark table."""
    for name, cfg in CONFIGS:
        problem = load_problem(cfg)
        paper = evaluate_gain(problem, load_design("paper"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SynthesisWarning)
            full = synthesize(problem)
            fast = synthesize(load_problem(cfg, ["solver.starts=1"]))
        L_peer, nit_peer, t_peer = plain_slsqp_peer(problem)
        peer = evaluate_gain(problem, L_peer)
        best = full.objective
        objs = np.asarray(full.start_objectives)
        hits = int(np.sum(objs <= best * 1.001))
        print(f"\n{name}: {cfg}")
        print(
            f"  {'run':9s} {'objective':>11s} {'obj/best':>9s} {'WuT':>8s} {'WpS':>7s} "
            f"{'maxRe':>9s} {'max|lam|':>9s} {'feas':>5s} {'iters':>6s} {'seconds':>8s} "
            f"{'time/peer':>9s}"
        )
        print(_row("nlp L0", fast.metrics, problem, fast.iterations, fast.seconds, best, t_peer))
        print(
            _row(
                "nlp 40",
                full.metrics,
                problem,
                full.get("total_iterations", full.iterations),
                full.seconds,
                best,
                t_peer,
                f"hits {hits}/{full.starts}",
            )
        )
        print(_row("peer", peer, problem, nit_peer, t_peer, best, t_peer))
        print(
            f"  paper L   {paper.band_objective:11.4g} {paper.band_objective / best:9.3g} "
            f"{paper.wu_t:8.4f} {paper.wp_s:7.3f} {paper.max_re_eig:9.2f} "
            f"{paper.max_abs_eig:9.1f} {'yes' if paper.feasible else 'NO':>5s}"
        )
        print(
            f"  peer/nlp-L0: time {t_peer / fast.seconds:.3g}x, objective "
            f"{peer.band_objective / fast.objective:.3g}x"
        )


if __name__ == "__main__":
    main()
