"""LMI synthesis (``sdp``): the one-shot SDP of [9], its iterations, and ``nlp`` in the same run.

Usage: ``python -m benchmarks.bench_synthesis_sdp`` (also run by ``make bench``).

For the printed problem (``configs/synthesis/paper.yaml``) and the implementable one
(``paper_implementable.yaml``, ``|lambda| <= 2 pi 40 rad/s``) the table gives, measured in
the same run:

* ``one-shot``: the SDP of [9] alone (``iterations=0``): stacked bounded-real LMI and
  pole-region LMIs with one block-diagonal Lyapunov matrix. ``certified`` is the bound its
  certificate proves on ``||[Wu T; Wp(1-Q)]||``, ``exact`` the exact norm of its gain;
* ``alternate``: 10 rounds of the P-step / L-step alternation from it;
* ``ccp``: 30 rounds of the pure convex-concave (inner approximation) iteration;
* ``sdp``: the default method (convex-concave steps with a line search, until converged);
* ``nlp``: :func:`dob_env.synthesis.registry.synthesize` with the shipped config (the peer).

For the iterations ``certified`` and ``exact`` are
``max(||Wu T||, ||Wp(1-Q)||/gamma)``: the bound the per-channel LMI certificates of the
returned gain prove, and its exact value. Every other column is by the exact norms
(:meth:`dob_env.analysis.loop.LoopModel.metrics`); ``time/nlp`` divides wall time by nlp's.
The paper's printed Table 1 columns follow for comparison only (nothing is fitted to
them). ``rounds`` lists the certified bound along the default run (``history``).
"""

from __future__ import annotations

import math
import time
import warnings

from dob_env.synthesis.compare import paper_columns
from dob_env.synthesis.problem import load_problem
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisWarning

__all__ = ["main"]

CONFIGS = (
    ("printed", "configs/synthesis/paper.yaml"),
    ("|lam|<=2pi40", "configs/synthesis/paper_implementable.yaml"),
)

RUNS = (
    ("one-shot", "sdp", {"iterations": 0}),
    ("alternate", "sdp", {"iterations": 10, "step": "alternate"}),
    ("ccp", "sdp", {"iterations": 30, "line_search": False}),
    ("sdp", "sdp", {}),
    ("nlp", "nlp", {}),
)


def _feasible(res) -> bool:
    m, p = res.metrics, res.problem
    return bool(
        m.feasible and (p.max_pole_magnitude is None or m.max_abs_eig <= p.max_pole_magnitude)
    )


def _certified(label: str, res) -> tuple[float, float]:
    """(certified, exact) of the run's own objective; nan for nlp (no certificate)."""
    if res.method != "sdp":
        return math.nan, math.nan
    if label == "one-shot":
        return res.one_shot["gamma"], res.one_shot["stacked_exact"]
    m = res.metrics
    return res.lmi_objective, max(m.wu_t, m.wp_s / res.problem.gamma)


def main() -> None:
    """Print the benchmark table."""
    head = (
        f"  {'run':10s} {'seconds':>8s} {'time/nlp':>8s} {'iters':>6s} {'certified':>10s} "
        f"{'exact':>8s} {'WuT':>8s} {'Wp(1-Q)':>8s} {'maxRe':>8s} {'max|lam|':>9s} "
        f"{'band obj':>9s} {'feas':>5s}"
    )
    for name, cfg in CONFIGS:
        problem = load_problem(cfg)
        results = {}
        for label, method, options in RUNS:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SynthesisWarning)
                res = synthesize(problem, method, **options)
            results[label] = (res, time.perf_counter() - t0)
        t_nlp = results["nlp"][1]
        print(f"\n{name}: {cfg}")
        print(head)
        for label, (res, seconds) in results.items():
            cert, exact = _certified(label, res)
            m = res.metrics
            print(
                f"  {label:10s} {seconds:8.2f} {seconds / t_nlp:8.3g} {res.iterations:6d} "
                f"{cert:10.4g} {exact:8.4g} {m.wu_t:8.4f} {m.wp_s:8.4f} {m.max_re_eig:8.2f} "
                f"{m.max_abs_eig:9.1f} {m.band_objective:9.4g} "
                f"{'yes' if _feasible(res) else 'NO':>5s}"
            )
        paper = paper_columns(problem) or {}
        for label, col in paper.items():
            print(
                f"  {label:55s} {col.get('wu_t', math.nan):8.4f} "
                f"{col.get('wp_s', math.nan):8.4f} {col.get('max_re_eig', math.nan):8.2f}"
                "   (printed, comparison only)"
            )
        sdp = results["sdp"][0]
        cert = sdp.history["certified"]  # [0]: the one-shot bound, then one per round
        every = max(1, len(cert) // 12)
        trail = ", ".join(f"{c:.4g}" for c in cert[::every])
        print(f"  rounds (sdp, certified bound, every {every}): {trail}, ..., {cert[-1]:.4g}")
        one = sdp.one_shot
        print(
            f"  conservatism of [9]'s common block-diagonal P: certified {one['gamma']:.4g} "
            f"vs exact {one['stacked_exact']:.4g} ({one['gamma'] / one['stacked_exact']:.3g}x)"
        )


if __name__ == "__main__":
    main()
