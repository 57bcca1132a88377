"""Environment speed: ``dob_env/BacklashPendulumResidual-v1`` single and vectorized.

Env steps per second (one step = 10 physics samples of 1 ms), measured in the same run as
Gymnasium's peers: ``Pendulum-v1`` unwrapped (single) and ``CartPoleVectorEnv`` at 1024
envs (one Euler step each). Episodes of the default training distribution (sensor noise,
quantization and delay on, a new scenario per reset) run with autoreset, so the reset
cost is included. Also: the kernel alone (``ClosedLoop.step`` of the same batch) with one
thread and split over :data:`dob_env.sim.kernel.THREADS`, the time split of one vector step
(kernel / autoreset / the rest), and the SB3 adapter.

Every row shows the wall-clock rate, the CPU time this process used per wall second
(``cpu/wall``; below 1 other processes took the CPU, above 1 several threads ran) and the
rate per CPU second. The machine is shared, so the last section also estimates a quiet
2-core machine from single-thread measurements (labelled as an estimate).

Issue bars: single env >= 0.5x Pendulum-v1 unwrapped (goal >= 1x); vector env at 1024
envs >= 2 M env-steps/s. Issue 23's targets: single env >= 2x Pendulum-v1 unwrapped; vector
env at 1024 envs >= 0.3x ``CartPoleVectorEnv`` and >= 0.9x its own kernel alone.

Usage: ``python -m benchmarks.bench_envs`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np

import dob_env  # noqa: F401  (registers the envs)
from dob_env.envs import RESIDUAL_ID
from dob_env.envs import residual_vector as rv
from dob_env.sim import kernel
from dob_env.sim.simulation import ClosedLoop

__all__ = ["main"]

BATCHES = (1, 16, 256, 1024)
#: Wall time per measurement [s]; every row is measured ROUNDS times, in turns.
SECONDS = 0.5
ROUNDS = 3


def _calibrate(run, target: float = SECONDS) -> int:
    """Steps that take about ``target`` seconds (after a warm-up that compiles/caches)."""
    n = 64
    while True:
        t0 = time.perf_counter()
        run(n)
        dt = time.perf_counter() - t0
        if dt > 0.05:
            return max(n, int(n * target / dt))
        n *= 4


def _single_runner(env, action, episode: int | None):
    """Step ``env`` ``n`` times, resetting every ``episode`` steps or when it ends."""
    env.reset(seed=0)
    state = {"k": 0}

    def run(n):
        step, reset = env.step, env.reset
        k = state["k"]
        for _ in range(n):
            _, _, terminated, truncated, _ = step(action)
            k += 1
            if terminated or truncated or k == episode:
                reset()
                k = 0
        state["k"] = k

    return run


def _vector_runner(env, actions):
    env.reset(seed=0)

    def run(n):
        step = env.step
        for _ in range(n):
            step(actions)

    return run


def _row(name: str, rate: float, ratio: float, peer: float | None = None, label: str = "") -> None:
    rel = f"{rate / peer:8.2f}x {label}" if peer else ""
    print(f"{name:50s} {rate:13,.0f} {ratio:8.2f} {rate / max(ratio, 1e-9):13,.0f}   {rel}")


class _threads:
    """Context: the kernel splits large batches over ``n`` threads (1: one call)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self):
        self.saved = kernel.THREADS
        kernel.THREADS = self.n

    def __exit__(self, *exc):
        kernel.THREADS = self.saved


def _interleaved(runs: dict, rounds: int = ROUNDS) -> dict[str, tuple[float, float]]:
    """Best calls/s and its cpu/wall for each ``name: (run, n)``, measured in alternation.

    On a shared machine the load changes from second to second; measuring the peers and
    the envs in turns, best of ``rounds``, keeps their ratios comparable.
    """
    best: dict[str, tuple[float, float]] = {}
    for _ in range(rounds):
        for name, (run, n, threads) in runs.items():
            with _threads(threads):
                c0, t0 = time.process_time(), time.perf_counter()
                run(n)
                wall = time.perf_counter() - t0
                cpu = time.process_time() - c0
            if n / wall > best.get(name, (0.0, 1.0))[0]:
                best[name] = (n / wall, cpu / wall)
    return best


def _vector_split(n_envs: int, n_steps: int = 1200) -> dict[str, float]:
    """Seconds per vector step in the kernel, in autoresets and in the rest (one thread)."""
    acc = {"kernel": 0.0, "autoreset": 0.0}
    step, redraw = ClosedLoop.step, rv.BacklashPendulumResidualVectorEnv._redraw

    def timed_step(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = step(self, *args, **kwargs)
        acc["kernel"] += time.perf_counter() - t0
        return out

    def timed_redraw(self, idx):
        t0 = time.perf_counter()
        redraw(self, idx)
        acc["autoreset"] += time.perf_counter() - t0

    env = gym.make_vec(RESIDUAL_ID, num_envs=n_envs, vectorization_mode="vector_entry_point")
    actions = np.zeros((n_envs, 1), np.float32)
    env.reset(seed=0)
    ClosedLoop.step, rv.BacklashPendulumResidualVectorEnv._redraw = timed_step, timed_redraw
    try:
        with _threads(1):
            for _ in range(20):
                env.step(actions)
            acc["kernel"] = acc["autoreset"] = 0.0
            c0, t0 = time.process_time(), time.perf_counter()
            for _ in range(n_steps):
                env.step(actions)
            wall = time.perf_counter() - t0
            cpu = time.process_time() - c0
    finally:
        ClosedLoop.step, rv.BacklashPendulumResidualVectorEnv._redraw = step, redraw
    out = {k: v / n_steps for k, v in acc.items()}
    out["total"] = wall / n_steps
    out["rest"] = out["total"] - out["kernel"] - out["autoreset"]
    out["cpu/wall"] = cpu / wall
    return out


def _prepare_single(env, action, episode=None):
    run = _single_runner(env, action, episode)
    return run, _calibrate(run)


def _prepare_vector(env, n_envs: int, threads: int = 1):
    with _threads(threads):  # work-space slots are allocated at the first reset
        run = _vector_runner(env, np.zeros((n_envs, 1), np.float32))
        return run, max(_calibrate(run), 450)  # at least one autoreset of every env


def _prepare_kernel(env, n_envs: int, threads: int = 1):
    with _threads(threads):  # work-space slots are allocated at the first reset
        env.reset(seed=0)
    u = env.unwrapped
    loop, state = u._loop, u._state
    nz = np.zeros((n_envs, u.n_substeps))
    res = np.zeros(n_envs)

    def run(n):
        for _ in range(n):
            loop.step(state, 10, residual=res, noise=nz, validate=False)

    return run, _calibrate(run)


def _prepare_prepared_kernel(env):
    """The single env's own kernel call (``ClosedLoop.prepared_step``) alone: its floor."""
    env.reset(seed=0)
    u = env.unwrapped
    nz = np.zeros((1, u.n_substeps))
    call = u._loop.prepared_step(u._state, np.zeros(1), nz)

    def run(n):
        for _ in range(n):
            call(nz)

    return run, _calibrate(run)


def _make_vec(n_envs: int, **kwargs):
    return gym.make_vec(
        RESIDUAL_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **kwargs
    )


def main() -> None:
    """Print the speed table."""
    print(
        f"CPU cores visible: {os.cpu_count()}; kernel threads: {kernel.THREADS} "
        f"(batches >= {kernel.PARALLEL_MIN_ENVS} envs); best of {ROUNDS} rounds, rows in turns"
    )
    print("cpu/wall < 1: other processes took CPU; > 1: kernel threads ran on both cores.\n")
    print(f"{'environment':50s} {'env-steps/s':>13s} {'cpu/wall':>8s} {'per CPU-s':>13s}   ratio")
    zero1 = np.zeros(1, np.float32)

    # --- peers and single env
    runs = {
        "pendulum": (*_prepare_single(gym.make("Pendulum-v1").unwrapped, zero1), 1),
        "train": (*_prepare_single(gym.make(RESIDUAL_ID).unwrapped, zero1, 400), 1),
        "case2": (*_prepare_single(gym.make(RESIDUAL_ID, scenario="case2").unwrapped, zero1), 1),
        "made": (*_prepare_single(gym.make(RESIDUAL_ID), zero1), 1),
        "pendulum_made": (*_prepare_single(gym.make("Pendulum-v1"), zero1), 1),
        "kernel1": (*_prepare_kernel(gym.make(RESIDUAL_ID), 1), 1),
        "prepared1": (*_prepare_prepared_kernel(gym.make(RESIDUAL_ID)), 1),
    }
    res = _interleaved(runs)
    pend = res["pendulum"][0]
    _row("Pendulum-v1 unwrapped (peer)", *res["pendulum"])
    _row("Residual-v1 unwrapped (train, reset / 400)", *res["train"], pend, "of Pendulum-v1")
    _row("Residual-v1 unwrapped (case2, no noise)", *res["case2"], pend, "of Pendulum-v1")
    _row("Residual-v1 via gym.make (TimeLimit etc.)", *res["made"], pend, "of Pendulum-v1")
    _row("Pendulum-v1 via gym.make (peer)", *res["pendulum_made"], pend, "of Pendulum-v1")
    _row("  ClosedLoop.step alone (1 env, 10 samples)", *res["kernel1"], pend, "of Pendulum-v1")
    _row("  prepared kernel call alone (the env's own)", *res["prepared1"], pend,
         "of Pendulum-v1")  # fmt: skip
    single = res["train"][0]

    # --- vector env and its peer
    print()
    cart = gym.make_vec("CartPole-v1", num_envs=1024, vectorization_mode="vector_entry_point")
    cart_run = _vector_runner(cart, np.ones(1024, dtype=np.int64))
    runs = {"cart": (cart_run, max(_calibrate(cart_run), 450), 1)}
    for n in BATCHES:
        runs[f"vec{n}"] = (*_prepare_vector(_make_vec(n), n), 1)
    runs["vec1024_t2"] = (*_prepare_vector(_make_vec(1024), 1024, threads=2), 2)
    runs["case2"] = (*_prepare_vector(_make_vec(1024, scenario="case2"), 1024), 1)
    runs["kernel"] = (*_prepare_kernel(_make_vec(1024), 1024), 1)
    runs["kernel_t2"] = (*_prepare_kernel(_make_vec(1024), 1024, threads=2), 2)
    res = _interleaved(runs)
    n_envs = {"vec1": 1, "vec16": 16, "vec256": 256}
    per_step = {k: (rate * n_envs.get(k, 1024), r) for k, (rate, r) in res.items()}
    cart_rate = per_step["cart"][0]
    _row("CartPoleVectorEnv, 1024 envs (peer)", *per_step["cart"])
    for n in BATCHES:
        _row(f"Residual-v1 vector, {n} envs", *per_step[f"vec{n}"], cart_rate, "of CartPole")
    _row("Residual-v1 vector, 1024 envs, kernel 2 threads", *per_step["vec1024_t2"],
         cart_rate, "of CartPole")  # fmt: skip
    _row("Residual-v1 vector, 1024 envs, case2 (no noise)", *per_step["case2"],
         cart_rate, "of CartPole")  # fmt: skip
    _row("  ClosedLoop.step alone (1024 envs, 1 thread)", *per_step["kernel"],
         cart_rate, "of CartPole")  # fmt: skip
    _row("  ClosedLoop.step alone (1024 envs, 2 threads)", *per_step["kernel_t2"],
         cart_rate, "of CartPole")  # fmt: skip
    vec1024 = per_step["vec1024"][0]
    print(
        f"{'Residual-v1 vector, 1024 envs / its kernel alone':50s} "
        f"{vec1024 / per_step['kernel'][0]:8.2f}x (1 thread; the kernel row draws no noise "
        "and resets nothing)"
    )

    # --- SB3 adapter over the native vector env
    try:
        from dob_env.envs.sb3 import make_sb3_vec_env
    except ImportError:  # pragma: no cover - SB3 is a dependency
        make_sb3_vec_env = None
    if make_sb3_vec_env is not None:
        runs = {}
        for keys, label in ((None, "all info keys"), ((), "info_keys=()")):
            ad = make_sb3_vec_env(RESIDUAL_ID, 1024, seed=0, info_keys=keys)
            ad.reset()
            acts = np.zeros((1024, 1), np.float32)

            def sb3_run(n, ad=ad, acts=acts):
                for _ in range(n):
                    ad.step(acts)

            runs[label] = (sb3_run, max(_calibrate(sb3_run), 450), 1)
        for label, (rate, r) in _interleaved(runs, rounds=2).items():
            _row(f"SB3VecEnvAdapter, 1024 envs ({label})", rate * 1024, r, vec1024, "of native")

    # --- where a vector step goes, and a quiet 2-core machine (estimate)
    split = _vector_split(1024)
    print(
        "\none vector step at 1024 envs, kernel on 1 thread "
        f"(cpu/wall {split['cpu/wall']:.2f}): {split['total'] * 1e6:,.0f} us = kernel "
        f"{split['kernel'] * 1e6:,.0f} + autoreset {split['autoreset'] * 1e6:,.0f} "
        f"(~2.5 new scenarios per step) + rest {split['rest'] * 1e6:,.0f} "
        "(actions, noise draws, rewards, observation, infos)"
    )
    k_rate, k_ratio = per_step["kernel"]
    kernel_1t = k_rate / max(k_ratio, 1e-9)  # env-steps per CPU second, one thread
    python_s = split["total"] - split["kernel"]
    est = 1024 / (python_s + split["kernel"] / 2)
    print(
        "ESTIMATE for a quiet 2-core machine (not measured): kernel alone 2 x "
        f"{kernel_1t:,.0f} = {2 * kernel_1t:,.0f} env-steps/s ({20 * kernel_1t / 1e6:.1f} M "
        f"substeps/s); vector env 1024 / (python part + kernel / 2) = {est:,.0f} env-steps/s"
    )
    print(
        f"\nbar: single unwrapped >= 0.5x Pendulum-v1 (goal 1x): {single / pend:.2f}x; "
        f"vector 1024 >= 2,000,000/s: {vec1024:,.0f}/s = {vec1024 / 2e6:.2f}x the bar"
    )


if __name__ == "__main__":
    main()
