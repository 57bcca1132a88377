"""Synthesis methods against the best-known design, and the objective/pole-bound trade-off.

Usage: ``python -m benchmarks.bench_synthesis_methods [--out DIR] [--quick]`` (also run by
``make bench``).

Part 1, the targets of issue 4, for the paper's problem and the non-paper one
(``configs/synthesis/other_3hz.yaml``), each with and without the implementability bound:

* ``global``: seeded CMA-ES runs polished by ``nlp`` and ``nonsmooth``, the best-known design;
* ``nlp 1`` / ``nlp 8``: the NLP from ``L0`` alone, and with 7 more seeded random starts;
* ``nonsmooth 1`` / ``nonsmooth 4``: the non-smooth BFGS from ``L0``, and screened over 4
  starts.

``gap`` is the objective's excess over the best feasible design of the row's problem (the
best of every method run here, normally ``global``'s), in percent; ``<=5%&<10s`` marks the
target "within 5 % of the best known in under 10 s". Every design is judged by the exact
norms (:func:`dob_env.synthesis.result.make_result`); wall times are this machine's, measured in the
same run.

Part 2, the trade-off between the band objective (38) and the bound
:math:`|\\lambda| \\le R` on the observer poles, for 8 bounds from the paper's L (126 rad/s)
to 2 pi 1 kHz, with :func:`dob_env.synthesis.problem.sampled_spectral_radius` at 1 ms: a value
``>= 1`` means a 1 kHz implementation of that design is unstable for some K_N in the
uncertainty set. Written as a table and as ``DIR/tradeoff.png``.
"""

from __future__ import annotations

import argparse
import math
import time
import warnings
from pathlib import Path

import numpy as np

from dob_env.designs import load_design
from dob_env.synthesis.compare import tradeoff_curve
from dob_env.synthesis.problem import evaluate_gain, load_problem
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisWarning
from dob_env.units import TWO_PI

__all__ = ["main", "run_targets", "run_tradeoff"]

PROBLEMS = (
    ("paper, no bound", "configs/synthesis/paper.yaml", ()),
    ("paper, |lam|<=2pi40", "configs/synthesis/paper_implementable.yaml", ()),
    ("3 Hz, |lam|<=2pi60", "configs/synthesis/other_3hz.yaml", ()),
    ("3 Hz, no bound", "configs/synthesis/other_3hz.yaml", ("max_pole_magnitude=null",)),
)
#: (label, method, config overrides, method options)
RUNS = (
    ("nlp 1", "nlp", ("solver.starts=1",), {}),
    ("nlp 8", "nlp", ("solver.starts=8",), {}),
    ("nonsmooth 1", "nonsmooth", (), {"starts": 1}),
    ("nonsmooth 4", "nonsmooth", (), {"starts": 4}),
)


def _solve(cfg, overrides, method, options):
    problem = load_problem(cfg, list(overrides))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SynthesisWarning)
        t0 = time.perf_counter()
        res = synthesize(problem, method, **options)
    return res, time.perf_counter() - t0


def run_targets(quick: bool = False) -> list[dict]:
    """Part 1: every local configuration against ``global``, per problem; prints the table."""
    rows = []
    global_opts = {"runs": 2, "max_evaluations": 800} if quick else {}
    for name, cfg, extra in PROBLEMS:
        print(f"\n{name}: {cfg} {' '.join('--set ' + o for o in extra)}".rstrip(), flush=True)
        results = [("global", *_solve(cfg, extra, "global", global_opts))]
        for label, method, over, opts in RUNS:
            results.append((label, *_solve(cfg, (*extra, *over), method, opts)))
        feas = [r for _, r, _ in results if r.feasible]
        best = min(r.objective for r in feas) if feas else math.nan
        best_by = next((lab for lab, r, _ in results if r.feasible and r.objective == best), "-")
        print(
            f"  {'method':12s} {'objective':>12s} {'gap [%]':>9s} {'time [s]':>9s} "
            f"{'iters':>6s} {'||WuT||':>8s} {'max|lam|':>9s} {'feasible':>8s} {'<=5%&<10s':>9s}"
        )
        for label, res, secs in results:
            gap = 100.0 * (res.objective / best - 1.0) if res.feasible else math.inf
            target = res.feasible and gap <= 5.0 and secs < 10.0
            flag = "(ref)" if label == "global" else ("yes" if target else "no")
            print(
                f"  {label:12s} {res.objective:12.6g} {gap:9.3f} {secs:9.2f} {res.iterations:6d} "
                f"{res.metrics.wu_t:8.5f} {res.metrics.max_abs_eig:9.1f} "
                f"{'yes' if res.feasible else 'NO':>8s} {flag:>9s}"
            )
            rows.append(
                {
                    "problem": name,
                    "method": label,
                    "objective": res.objective,
                    "gap_percent": gap,
                    "seconds": secs,
                    "feasible": res.feasible,
                    "target_met": target,
                }
            )
        print(f"  best known: {best:.8g} (from {best_by})")
        met = [lab for lab, res, secs in results[1:] if _met(res, secs, best)]
        print(f"  5 % / 10 s target met by: {', '.join(met) if met else 'none'}")
    return rows


def _met(res, secs, best) -> bool:
    return bool(res.feasible and res.objective <= 1.05 * best and secs < 10.0)


def run_tradeoff(out: Path, quick: bool = False) -> list[dict]:
    """Part 2: objective against the pole bound, for both problems; table and PNG."""
    paper_R = evaluate_gain(
        load_problem("configs/synthesis/paper.yaml"), load_design("paper")
    ).max_abs_eig
    bounds = np.geomspace(paper_R, TWO_PI * 1000.0, 4 if quick else 8)
    curves = {}
    for name, cfg in (
        ("paper", "configs/synthesis/paper.yaml"),
        ("3 Hz", "configs/synthesis/other_3hz.yaml"),
    ):
        problem = load_problem(cfg, ["solver.starts=8"])
        t0 = time.perf_counter()
        rows = tradeoff_curve(problem, list(bounds), method="nlp", dt=1e-3)
        print(
            f"\ntrade-off, {name} problem ({cfg}, nlp with 8 starts per bound, "
            f"{time.perf_counter() - t0:.1f} s)"
        )
        print(
            f"  {'bound [rad/s]':>13s} {'[Hz]':>7s} {'objective':>12s} {'||WuT||':>8s} "
            f"{'max|lam|':>9s} {'feasible':>8s} {'rho(1 kHz)':>10s} {'1 kHz loop':>10s}"
        )
        for r in rows:
            ok = r["spectral_radius"] < 1.0
            print(
                f"  {r['bound']:13.1f} {r['bound'] / TWO_PI:7.1f} {r['objective']:12.6g} "
                f"{r['wu_t']:8.5f} {r['max_abs_eig']:9.1f} {'yes' if r['feasible'] else 'NO':>8s} "
                f"{r['spectral_radius']:10.5f} {'stable' if ok else 'UNSTABLE':>10s}"
            )
        curves[name] = rows
    _plot(curves, out / "tradeoff.png")
    print(f"\n  wrote {out / 'tradeoff.png'}")
    return [dict(problem=k, **r) for k, rows in curves.items() for r in rows]


def _plot(curves: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.8, 4.2))
    for (name, rows), marker in zip(curves.items(), "os", strict=False):
        R = np.array([r["bound"] for r in rows])
        obj = np.array([r["objective"] for r in rows])
        feas = np.array([r["feasible"] for r in rows])
        stable = np.array([r["spectral_radius"] < 1.0 for r in rows])
        (line,) = ax.loglog(R / TWO_PI, np.where(feas, obj, np.nan), "-", label=f"{name} problem")
        c = line.get_color()
        ax.loglog(R[stable & feas] / TWO_PI, obj[stable & feas], marker, color=c, mfc=c)
        ax.loglog(R[~stable & feas] / TWO_PI, obj[~stable & feas], marker, color=c, mfc="none")
        if np.any(~feas):
            ax.loglog(R[~feas] / TWO_PI, obj[~feas], "x", color=c)
    ax.plot([], [], "ko", label="1 kHz sampled loop stable")
    ax.plot([], [], "ko", mfc="none", label="1 kHz sampled loop unstable")
    ax.plot([], [], "kx", label="no feasible design found")
    ax.set_xlabel("bound on observer poles |lambda| / (2 pi) [Hz]")
    ax.set_ylabel("band objective (38)")
    ax.set_title("Objective vs implementability bound (nlp, 8 starts)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Print both tables and write the trade-off figure."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"), help="directory of tradeoff.png")
    parser.add_argument("--quick", action="store_true", help="smaller budgets (smoke run)")
    parser.add_argument(
        "--part", choices=("all", "targets", "tradeoff"), default="all", help="what to run"
    )
    args = parser.parse_args([] if argv is None else argv)
    if args.part in ("all", "targets"):
        run_targets(args.quick)
    if args.part in ("all", "tradeoff"):
        run_tradeoff(args.out, args.quick)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
