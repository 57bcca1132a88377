"""H-infinity norm: ``hinf_norm`` (slycot's AB13DD, called directly) against python-control.

Usage: ``python -m benchmarks.bench_hinf`` (also run by ``make bench``).

For each system the table gives the median wall time, measured in the same run, of
:func:`dob_env.analysis.hinf.hinf_norm` (``slycot.ab13dd`` on the system's matrices, with
the peak frequency, and certified by one Hamiltonian level-set test), of the same without
the certificate (``certify=False``: AB13DD alone), of its peer ``control.norm(sys, "inf",
method="slycot")`` (the same AB13DD behind python-control's checks and conversions, no
frequency) and of the project's
own Boyd-Balakrishnan level-set iteration run over every frequency (``peak_gain(sys, (0,
inf))``, which ``hinf_norm`` was before and which now serves band-limited peaks only),
their ratios to the peer, and relative differences: ours vs the level sets, and each vs the
maximum over a 10^5-point log-spaced frequency grid (plus w = 0) spanning the poles. A norm
can never be below the grid maximum; ``-grid`` columns are >= 0 up to rounding, and small
only when the grid resolves the peak. ``local`` refines the grid with 4001 points within
0.1 % of each resonance and of our peak frequency: on lightly damped systems (``light #k``,
damping ratios down to 1e-5) the plain grid misses the peak and only the refined grid is a
reference. Discrete-time systems (``zoh ...``: the paper's loops sampled at 1 kHz) compare
against python-control alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import control as ct
import numpy as np

from dob_env.analysis.hinf import hinf_norm, peak_gain
from dob_env.analysis.loop import LoopModel, PerformanceWeight
from dob_env.designs import load_design
from dob_env.model.controller import paper_lead_compensator
from dob_env.model.disturbance import paper_exo_system
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams

__all__ = ["main"]

#: Relative accuracy of every method here (``hinf_norm``'s default ``rtol``).
TOL = 1e-9
GRID_POINTS = 100_000


def _median_time(fn: Callable[[], object], budget: float = 0.3, max_repeat: int = 200) -> float:
    """Median wall time of ``fn()`` over repeats filling about ``budget`` seconds."""
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < max_repeat and (len(times) < 3 or time.perf_counter() - start < budget):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _grid_max(sys: ct.StateSpace, n: int = GRID_POINTS) -> float:
    """Largest singular value over ``n`` log-spaced frequencies around the poles (and 0)."""
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    mag = np.abs(np.linalg.eigvals(A))
    w = np.concatenate([[0.0], np.geomspace(1e-3 * mag.min(), 1e3 * mag.max(), n)])
    eye = np.eye(A.shape[0])
    best = 0.0
    for start in range(0, w.size, 2048):
        wk = w[start : start + 2048]
        G = C @ np.linalg.solve(1j * wk[:, None, None] * eye - A, B) + D
        best = max(best, float(np.max(np.linalg.norm(G, 2, axis=(1, 2)))))
    return best


def _paper_systems() -> list[tuple[str, ct.StateSpace]]:
    aug = AugmentedSystem(PendulumParams(), paper_exo_system())
    loop = LoopModel(aug, paper_lead_compensator(), PerformanceWeight())
    out = []
    for name, L in (("paper L", load_design("paper")), ("L0", aug.place([-8, -12, -18, -24, -34]))):
        out.append((f"WuT, {name}", loop.Wu * loop.T(L)))
        out.append((f"Wp(1-Q), {name}", loop.Wp_S(L)))
    return out


def _random_systems(seed: int = 0) -> list[tuple[str, ct.StateSpace]]:
    saved = np.random.get_state()  # noqa: NPY002 - control.rss draws from the legacy generator
    np.random.seed(seed)  # noqa: NPY002
    try:
        out = []
        for order in (5, 10, 15, 20, 25, 30):
            for k in range(2):
                out.append((f"rss n={order} #{k}", ct.rss(order, 1, 1)))
        out.append(("rss n=10 2x2", ct.rss(10, 2, 2)))
        return out
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def _lightly_damped_systems(seed: int = 1) -> list[tuple[str, ct.StateSpace]]:
    """Sums of 2-4 modes at 0.1-1000 rad/s with damping ratios 1e-5 to 1e-2 (tf2ss form)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(6):
        total = None
        for _ in range(int(rng.integers(2, 5))):
            w, z = 10 ** rng.uniform(-1, 3), 10 ** rng.uniform(-5, -2)
            g = ct.tf([rng.normal(), rng.normal() * w], [1.0, 2 * z * w, w * w])
            total = g if total is None else total + g
        out.append((f"light #{k}", ct.tf2ss(total)))
    return out


def _local_max(sys: ct.StateSpace, centres, n: int = 4001) -> float:
    """Largest singular value on fine grids (relative half-width 1e-3) around ``centres``."""
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    eye = np.eye(A.shape[0])
    best = 0.0
    for c in centres:
        if not (math.isfinite(c) and c > 0):
            continue
        w = np.linspace(c * (1 - 1e-3), c * (1 + 1e-3), n)
        G = C @ np.linalg.solve(1j * w[:, None, None] * eye - A, B) + D
        best = max(best, float(np.max(np.linalg.norm(G, 2, axis=(1, 2)))))
    return best


def _rel(a: float, b: float) -> float:
    return (a - b) / abs(b) if b else math.nan


def _peer(sys) -> float:
    return float(ct.norm(sys, "inf", tol=TOL, method="slycot"))


def _discrete_systems() -> list[tuple[str, ct.StateSpace]]:
    return [(f"zoh {name}", ct.c2d(sys, 1e-3, "zoh")) for name, sys in _paper_systems()[:2]]


def _min_times(fns: list[Callable[[], object]], calls: int = 150) -> list[float]:
    """Least wall time of one call of each ``fn`` over ``calls`` calls, taking turns.

    On a shared machine a call is either undisturbed or longer; the functions alternate
    call by call, so a load falls on all of them alike, and the least time is the
    undisturbed one.
    """
    best = [math.inf] * len(fns)
    for _ in range(calls):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def _design_systems() -> list[tuple[str, ct.StateSpace]]:
    """The systems whose norms the synthesis and the checks of the shipped designs take.

    ``W_u T`` and ``W_p (1 - Q)`` of the paper's problem for every fixed design; of the
    ``im_schedule`` problem at three reference frequencies with their scheduled gains, and
    its sampled (24b) loop there (discrete time, as :meth:`SampledLoop.wu_t` takes it).
    """
    from dob_env.analysis.sampled import INPUTS, OUTPUTS
    from dob_env.synthesis.problem import loop_model, sampled_loop
    from dob_env.synthesis.schedule import load_schedule

    def sampled_sys(problem, L):
        loop = sampled_loop(problem, L)
        A, B, C, D = loop.matrices(None)
        iq, iv = INPUTS.index("q"), OUTPUTS.index("v")
        return ct.ss(A, B[:, iq : iq + 1], C[iv : iv + 1], D[iv : iv + 1, iq : iq + 1], loop.dt)

    schedule = load_schedule("im_schedule")
    out = []
    aug = AugmentedSystem(PendulumParams(), paper_exo_system())
    paper = LoopModel(aug, paper_lead_compensator(), PerformanceWeight())
    for name in ("paper", "nlp", "nlp_implementable", "nlp_robust", "nlp_robust_sampled"):
        L = load_design(name)
        out.append((f"WuT {name}", paper.Wu * paper.T(L)))
        out.append((f"Wp(1-Q) {name}", paper.Wp_S(L)))
    for f in (0.3, 1.0, 1.9):
        problem = schedule.problem_for(f)
        loop, L = loop_model(problem), schedule.gain(f)
        out.append((f"WuT im {f:g} Hz", loop.Wu * loop.T(L)))
        out.append((f"Wp(1-Q) im {f:g} Hz", loop.Wp_S(L)))
        out.append((f"sampled WuT im {f:g} Hz", sampled_sys(problem, L)))
    return out


def design_ratios() -> dict:
    """Certified ``hinf_norm`` against ``control.norm`` on the design problems' systems."""
    print(
        "H-inf norm on the design problems' systems: certified hinf_norm / control.norm(sys, "
        f"'inf', method='slycot') (tol {TOL:g}), least time of a call over 150 calls taking "
        "turns; bare = hinf_norm(certify=False), AB13DD alone"
    )
    head = f"{'system':<28} {'n':>3} {'norm':>11} {'cert us':>8} {'bare us':>8} {'ct us':>7} {'ratio':>6}"
    print(head)
    print("-" * len(head))
    ratios = []
    for name, sys in _design_systems():
        ours, peer = hinf_norm(sys, rtol=TOL), _peer(sys)
        if not abs(ours.value - peer) <= 1e-8 * abs(peer):  # the certificate corrected AB13DD
            print(f"  {name}: certified {ours.value:.12g}, control.norm {peer:.12g}")
        t_ours, t_bare, t_peer = _min_times(
            [
                lambda sys=sys: hinf_norm(sys, rtol=TOL),
                lambda sys=sys: hinf_norm(sys, rtol=TOL, certify=False),
                lambda sys=sys: _peer(sys),
            ]
        )
        ratios.append(t_ours / t_peer)
        print(
            f"{name:<28} {sys.nstates:>3} {ours.value:>11.6g} {1e6 * t_ours:>8.1f} "
            f"{1e6 * t_bare:>8.1f} {1e6 * t_peer:>7.1f} {ratios[-1]:>6.2f}"
        )
    r = np.array(ratios)
    print(
        f"certified/control.norm on the design systems: median {np.median(r):.2f}, "
        f"range {r.min():.2f}-{r.max():.2f}"
    )
    return {"median": float(np.median(r)), "min": float(r.min()), "max": float(r.max())}


def main() -> list[dict]:
    """Time and compare the norms; print the tables and return the rows of the second."""
    design_ratios()
    print()
    rows = []
    for name, sys in _paper_systems() + _random_systems() + _lightly_damped_systems():
        ours = hinf_norm(sys, rtol=TOL)
        levels = peak_gain(sys, (0.0, math.inf), rtol=TOL)
        t_ours = _median_time(lambda sys=sys: hinf_norm(sys, rtol=TOL))
        t_bare = _median_time(lambda sys=sys: hinf_norm(sys, rtol=TOL, certify=False))
        t_peer = _median_time(lambda sys=sys: _peer(sys))
        t_levels = _median_time(lambda sys=sys: peak_gain(sys, (0.0, math.inf), rtol=TOL))
        grid = _grid_max(sys)
        poles = np.linalg.eigvals(np.asarray(sys.A))
        local = max(grid, _local_max(sys, [ours.frequency, *np.abs(poles.imag)]))
        rows.append(
            {
                "system": name,
                "n": sys.nstates,
                "norm": ours.value,
                "ours_ms": 1e3 * t_ours,
                "peer_ms": 1e3 * t_peer,
                "levels_ms": 1e3 * t_levels,
                "ratio": t_ours / t_peer,
                "bare_ratio": t_bare / t_peer,
                "levels_ratio": t_levels / t_peer,
                "ours_vs_peer": _rel(ours.value, _peer(sys)),
                "ours_vs_levels": _rel(ours.value, levels.value),
                "ours_vs_grid": _rel(ours.value, grid),
                "ours_vs_local": _rel(ours.value, local),
                "levels_vs_local": _rel(levels.value, local),
            }
        )
    for name, sys in _discrete_systems():
        ours = hinf_norm(sys, rtol=TOL)
        t_ours = _median_time(lambda sys=sys: hinf_norm(sys, rtol=TOL))
        t_bare = _median_time(lambda sys=sys: hinf_norm(sys, rtol=TOL, certify=False))
        t_peer = _median_time(lambda sys=sys: _peer(sys))
        rows.append(
            {
                "system": name,
                "n": sys.nstates,
                "norm": ours.value,
                "ours_ms": 1e3 * t_ours,
                "peer_ms": 1e3 * t_peer,
                "levels_ms": math.nan,
                "ratio": t_ours / t_peer,
                "bare_ratio": t_bare / t_peer,
                "levels_ratio": math.nan,
                "ours_vs_peer": _rel(ours.value, _peer(sys)),
                "ours_vs_levels": math.nan,
                "ours_vs_grid": math.nan,
                "ours_vs_local": math.nan,
                "levels_vs_local": math.nan,
            }
        )
    head = (
        f"{'system':<20} {'n':>3} {'norm':>12} {'ours ms':>8} {'ct ms':>7} {'ratio':>6} {'bare':>5} "
        f"{'levels ms':>9} {'ratio':>6} {'ours-ct':>9} {'ours-lev':>9} {'ours-grid':>10} "
        f"{'ours-local':>10} {'lev-local':>10}"
    )
    print(
        f"H-inf norm (tol {TOL:g}): ours = slycot.ab13dd directly; ct = control.norm(sys, "
        "'inf', method='slycot'); bare = ours with certify=False over ct; levels = our level "
        "sets on [0, inf] (the old hinf_norm)"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['system']:<20} {r['n']:>3} {r['norm']:>12.6g} {r['ours_ms']:>8.3f} "
            f"{r['peer_ms']:>7.3f} {r['ratio']:>6.2f} {r['bare_ratio']:>5.2f} {r['levels_ms']:>9.3f} "
            f"{r['levels_ratio']:>6.2f} {r['ours_vs_peer']:>9.1e} {r['ours_vs_levels']:>9.1e} "
            f"{r['ours_vs_grid']:>10.2e} {r['ours_vs_local']:>10.2e} "
            f"{r['levels_vs_local']:>10.2e}"
        )
    ratios = np.array([r["ratio"] for r in rows])
    bare = np.array([r["bare_ratio"] for r in rows])
    levels = np.array([r["levels_ratio"] for r in rows if math.isfinite(r["levels_ratio"])])
    paper = np.array([r["ratio"] for r in rows if r["system"].startswith(("WuT", "Wp"))])
    agree = max(abs(r["ours_vs_levels"]) for r in rows if math.isfinite(r["ours_vs_levels"]))
    print(
        f"time ratio ours/ct: median {np.median(ratios):.2f} (range {ratios.min():.2f}"
        f"-{ratios.max():.2f}; the paper's loops {np.median(paper):.2f}); AB13DD alone "
        f"(certify=False)/ct: median {np.median(bare):.2f}; levels/ct: median {np.median(levels):.2f}; |ours-levels| max {agree:.1e}; "
        f"min(ours-grid) {min(r['ours_vs_grid'] for r in rows if math.isfinite(r['ours_vs_grid'])):.1e}"
    )
    return rows


if __name__ == "__main__":
    import sys as _sys

    design_ratios() if "--designs" in _sys.argv[1:] else main()
