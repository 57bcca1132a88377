"""Speed of ``dob_env/ObserverGainTuning-v0``: closed-loop episodes (4 s simulated) per second.

Measured on the training distribution (backlash, noisy delayed encoder), single env and
the native vector env at N = 1, 16, 256, 1024, with and without the exact Table 1 metrics.
Peers in the same run: the bare simulator called once per episode (``simulate`` in a
loop), the bare batched simulator (``simulate_batch``, no env around it) and the
``solve_ivp`` reference of the same sampled-data loop. A breakdown of one batched step
says where the time goes. Target of issue 3: >= 200 episodes/s batched.

Usage: ``python -m benchmarks.bench_env_gain`` (or ``make bench``).
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from dob_env.envs.gain import GainTask, ObserverGainTuningEnv
from dob_env.envs.gain_vector import ObserverGainTuningVectorEnv
from dob_env.sim import kernel
from dob_env.sim.simulation import ClosedLoop, simulate, simulate_batch, simulate_reference

__all__ = ["main"]

BATCHES = (1, 16, 256, 1024)
#: Wall-time budget per measurement [s] (the best of the repeats is reported).
BUDGET = 1.0


def _timed(fn, episodes_per_call: int, budget: float | None = BUDGET, repeats: int = 3):
    """Episodes per second (best repeat) and the CPU/wall ratio of that repeat.

    ``budget=None`` times one call only (no warm-up; for the slow metric batches).
    """
    if budget is None:
        calls, repeats = 1, 1
    else:
        fn()  # warm-up: caches, numba dispatch
        t0 = time.perf_counter()
        fn()
        one = max(time.perf_counter() - t0, 1e-9)
        calls = max(1, int(budget / one))
    best, ratio = 0.0, 1.0
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(calls):
            fn()
        wall = time.perf_counter() - w0
        rate = calls * episodes_per_call / wall
        if rate > best:
            best, ratio = rate, (time.process_time() - c0) / wall
    return best, ratio


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 5)).astype(np.float32)


def _single_env(metrics: bool):
    env = ObserverGainTuningEnv("train", metrics=metrics)
    env.reset(seed=0)
    acts = _actions(64)
    k = [0]

    def run():
        env.reset()
        env.step(acts[k[0] % 64])
        k[0] += 1

    return run


def _vector_env(n: int, metrics: bool):
    venv = ObserverGainTuningVectorEnv(n, metrics=metrics)  # same-step autoreset
    venv.reset(seed=0)
    acts = _actions(n)
    return lambda: venv.step(acts)


def _peer_inputs(n: int):
    """Scenarios and gains of one batch, drawn as the env draws them."""
    task = GainTask("train", metrics=False)
    rng = np.random.default_rng(0)
    eps = [task.draw(rng) for _ in range(n)]
    gains = [task.context(ep.scenario)[0].gain(a) for ep, a in zip(eps, _actions(n), strict=True)]
    return [ep.scenario for ep in eps], gains


def _breakdown(n: int) -> dict[str, float]:
    """Seconds per episode of each stage of one batched step (no metrics, then metrics)."""
    task = GainTask("train", metrics=True)
    rng = np.random.default_rng(1)
    acts = _actions(n).astype(float)
    out = {}
    t = time.perf_counter()
    eps = [task.draw(rng) for _ in range(n)]
    out["draw scenario + observation"] = time.perf_counter() - t
    t = time.perf_counter()
    gains = [task.context(ep.scenario)[0].gain(a) for ep, a in zip(eps, acts, strict=True)]
    out["action -> poles -> L"] = time.perf_counter() - t
    t = time.perf_counter()
    loop = ClosedLoop.from_scenarios([ep.scenario for ep in eps])
    loop.set_gains(range(n), np.stack(gains))
    out["ClosedLoop setup + ZOH of N observers"] = time.perf_counter() - t
    T = eps[0].scenario.n_steps
    t = time.perf_counter()
    noise = np.stack([rng.standard_normal(T) for _ in range(n)])
    out["sensor noise draws"] = time.perf_counter() - t
    state = loop.reset()
    t = time.perf_counter()
    loop.step(state, T, noise=noise, validate=False)
    out["kernel (4000 samples each)"] = time.perf_counter() - t
    loop_model = task.context(eps[0].scenario)[1]
    pr = task.problem
    m = min(n, 16)
    t = time.perf_counter()
    for L in gains[:m]:
        loop_model.metrics(L, pr.band_hz, gamma=pr.gamma, sigma_s=pr.sigma_s)
    out["Table 1 metrics (exact norms)"] = (time.perf_counter() - t) / m * n
    return {k: v / n for k, v in out.items()}


def main() -> None:
    """Print the episodes-per-second table, the peers and the breakdown."""
    print(f"CPU cores visible: {os.cpu_count()}; numba threads: {kernel.numba.get_num_threads()}")
    print("episode = 4 s simulated at 1 kHz (4000 samples), training distribution, random actions")
    print("cpu/wall > 1: the parallel kernel used several cores; < 1: other processes took CPU\n")

    rows = []
    for metrics in (False, True):
        rate, ratio = _timed(_single_env(metrics), 1)
        rows.append(("single env (reset + step)", 1, metrics, rate, ratio))
    for n in BATCHES:
        for metrics in (False, True):
            budget = BUDGET if not metrics or n <= 16 else None  # one call for big metric batches
            rate, ratio = _timed(_vector_env(n, metrics), n, budget)
            rows.append(("vector env step", n, metrics, rate, ratio))

    # peers, same scenarios and gains
    scen, gains = _peer_inputs(1024)
    peer_loop, r_loop = _timed(
        lambda: [simulate(s, L) for s, L in zip(scen[:16], gains[:16], strict=True)], 16
    )
    peer_batch = {}
    for n in BATCHES:
        peer_batch[n] = _timed(lambda n=n: simulate_batch(scen[:n], gains[:n], record=False), n)
    short = 0.2  # solve_ivp is slow: time 0.2 s of one episode and scale to 4 s
    s_ref = dataclasses.replace(scen[0], duration=short)
    t0 = time.perf_counter()
    simulate_reference(s_ref, gains[0], rtol=1e-8, atol=1e-10)
    ivp_rate = short / 4.0 / (time.perf_counter() - t0)

    print(f"{'what':34s} {'N':>5s} {'metrics':>8s} {'episodes/s':>11s} {'cpu/wall':>9s} "
          f"{'vs simulate loop':>17s} {'vs simulate_batch':>18s}")  # fmt: skip
    for what, n, metrics, rate, ratio in rows:
        vs_batch = rate / peer_batch[n][0] if n in peer_batch else float("nan")
        print(
            f"{what:34s} {n:5d} {metrics!s:>8s} {rate:11.1f} {ratio:9.2f} "
            f"{rate / peer_loop:16.2f}x {vs_batch:17.2f}x"
        )
    print("\npeers (bare simulator, same scenarios and gains):")
    print(
        f"  simulate() in a loop                      {peer_loop:11.1f} episodes/s  (cpu/wall {r_loop:.2f})"
    )
    for n in BATCHES:
        rate, ratio = peer_batch[n]
        print(
            f"  simulate_batch(record=False), N = {n:4d}    {rate:11.1f} episodes/s  (cpu/wall {ratio:.2f})"
        )
    print(
        f"  solve_ivp reference (DOP853, rtol 1e-8)   {ivp_rate:11.4f} episodes/s  (0.2 s timed, scaled)"
    )
    best = max(r[3] for r in rows if r[0] == "vector env step" and not r[2])
    best_m = max(r[3] for r in rows if r[0] == "vector env step" and r[2])
    print(f"\nbest batched: {best:.0f} episodes/s without metrics ({best / 200:.1f}x the 200/s target), "
          f"{best_m:.0f} with metrics ({best_m / 200:.2f}x); {best / ivp_rate:.0f}x solve_ivp")  # fmt: skip

    n = 256
    parts = _breakdown(n)
    total = sum(v for k, v in parts.items() if "metrics" not in k)
    print(f"\nwhere one batched step (N = {n}) spends its time, per episode:")
    for k, v in parts.items():
        share = f"{100 * v / total:5.1f} % of the no-metrics step" if "metrics" not in k else ""
        print(f"  {k:40s} {1e3 * v:8.3f} ms  {share}")


if __name__ == "__main__":
    main()
