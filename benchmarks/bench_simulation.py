"""Closed-loop simulator speed and accuracy: simulated seconds per wall second, single and
batched (1, 16, 256, 1024 loops), kernel cost of one env step (10 substeps), and the error
against the ``solve_ivp`` reference of the same sampled-data loop, whose own speed is the
peer measured in the same run.

Usage: ``python -m benchmarks.bench_simulation`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

import numpy as np

from dob_env.designs import L0_POLES, load_design
from dob_env.sim import kernel
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import ClosedLoop, simulate, simulate_reference

__all__ = ["main"]

BATCHES = (1, 16, 256, 1024)


def _best_of(fn, repeats: int = 3) -> tuple[float, float]:
    """Best wall time of ``fn()`` and the CPU/wall ratio of that run (< 1: CPU contention)."""
    best, ratio = np.inf, 1.0
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        if wall < best:
            best, ratio = wall, cpu / wall
    return best, ratio


def _bench_batch(scenario, L, n_envs: int, n_substeps: int, sim_seconds: float, threads: int):
    """Substeps per second of the kernel for ``n_envs`` loops advanced ``n_substeps`` per call."""
    saved = kernel.THREADS
    kernel.THREADS = threads  # work-space slots are allocated with the loop
    try:
        loop = ClosedLoop.from_scenarios([scenario] * n_envs, L)
        state = loop.reset()
        n_calls = max(1, round(sim_seconds / (n_substeps * scenario.dt)))
        loop.step(state, n_substeps, validate=False)  # compile / load the cache

        def run():
            loop.reset(state)
            for _ in range(n_calls):
                loop.step(state, n_substeps, validate=False)

        wall, ratio = _best_of(run)
    finally:
        kernel.THREADS = saved
    return n_envs * n_calls * n_substeps / wall, ratio


def main() -> None:
    """Print the speed and accuracy tables."""
    L = load_design("paper")
    case2 = load_scenario("case2")
    dt = case2.dt
    print(f"CPU cores visible: {os.cpu_count()}; kernel threads: {kernel.THREADS}")
    print("cpu/wall < 1 means other processes took CPU from this benchmark; 'per CPU-s' divides")
    print("by the CPU time this process got (all its threads).\n")

    # --- accuracy against solve_ivp of the same sampled-data loop, and the peer's speed
    print("accuracy: max |kernel - solve_ivp(DOP853, rtol=1e-11, atol=1e-12)| over 2 s")
    print(f"{'case':6s} {'controller':10s} {'max|dy| rad':>12s} {'max|dw_hat|':>12s}")
    ref_speed = []
    for case in ("case1", "case2"):
        s = load_scenario(case, ["duration=2.0"])
        for name, gain in (("paper", L), ("l0", s.augmented_system().place(L0_POLES))):
            sim = simulate(s, gain)
            t0 = time.perf_counter()
            ref = simulate_reference(s, gain, rtol=1e-11, atol=1e-12)
            ref_speed.append(s.duration / (time.perf_counter() - t0))
            dy = np.max(np.abs(sim.y - ref.y))
            dw = np.max(np.abs(sim.w_hat - ref.w_hat))
            print(f"{case:6s} {name:10s} {dy:12.2e} {dw:12.2e}")
    peer = float(np.median(ref_speed))
    print(f"\nsolve_ivp reference (peer): {peer:,.1f} simulated s per wall s\n")

    # --- single scenario through the public API
    wall, ratio = _best_of(lambda: simulate(case2, L))
    single = case2.duration / wall
    print(
        f"simulate(case2, paper L), {case2.duration:g} s: {single:,.0f} simulated s/wall s "
        f"= {single / peer:,.0f}x solve_ivp (cpu/wall {ratio:.2f})"
    )

    # --- one env step of 10 substeps, as the Gymnasium env calls it
    loop = ClosedLoop.from_scenario(case2, L)
    state = loop.reset()
    r = np.zeros(1)
    loop.step(state, 10, residual=r, validate=False)
    n = 20000

    def env_steps():
        loop.reset(state)
        for _ in range(n):
            loop.step(state, 10, residual=r, validate=False)

    wall, ratio = _best_of(env_steps)
    print(
        f"one env step (10 substeps of 1 ms, N = 1): {wall / n * 1e6:.2f} us per call "
        f"= {n / wall:,.0f} env steps/s (cpu/wall {ratio:.2f})\n"
    )

    # --- batches
    print("batched kernel, 10 substeps per call (the vector env's step):")
    print(
        f"{'N':>6s} {'threads':>8s} {'substeps/s':>12s} {'per CPU-s':>11s} {'sim s/wall s':>13s} "
        f"{'x peer':>10s} {'cpu/wall':>9s}"
    )
    for n_envs in BATCHES:
        for threads in (1, 2):
            if threads > 1 and n_envs < kernel.PARALLEL_MIN_ENVS:
                continue
            sim_seconds = min(20.0, max(0.5, 2e5 / n_envs * dt))
            rate, ratio = _bench_batch(case2, L, n_envs, 10, sim_seconds, threads)
            sim_rate = rate * dt
            print(
                f"{n_envs:6d} {threads:8d} {rate / 1e6:10.2f} M {rate / ratio / 1e6:9.2f} M "
                f"{sim_rate:13,.0f} {sim_rate / peer:10,.0f} {ratio:9.2f}"
            )
    print(
        f"\nkernel: chunks of {kernel.CHUNK} envs (SIMD loops over a chunk); batches of at "
        f"least {kernel.PARALLEL_MIN_ENVS} split over kernel.THREADS = {kernel.THREADS} "
        "thread(s) by default (DOB_ENV_THREADS)."
    )


if __name__ == "__main__":
    main()
