"""Environment speed: ``dob_env/BacklashPendulumResidual-v0`` single and vectorized.

Env steps per second (one step = 10 physics samples of 1 ms), measured in the same run as
Gymnasium's peers: ``Pendulum-v1`` unwrapped (single) and ``CartPoleVectorEnv`` at 1024
envs (one Euler step each). Episodes of the default training distribution (sensor noise,
quantization and delay on, a new scenario per reset) run with autoreset, so the reset
cost is included. Also: the kernel alone (``ClosedLoop.step`` of the same batch), which
bounds the vector env, and the SB3 adapter.

Issue bars: single env >= 0.5x Pendulum-v1 unwrapped (goal >= 1x); vector env at 1024
envs >= 2 M env-steps/s.

Usage: ``python -m benchmarks.bench_envs`` (or ``make bench``).
"""

from __future__ import annotations

import os
import time

import gymnasium as gym
import numpy as np

import dob_env  # noqa: F401  (registers the envs)
from dob_env import kernel
from dob_env.envs import RESIDUAL_ID

__all__ = ["main"]

BATCHES = (1, 16, 256, 1024)
#: Wall time per measurement [s] (best of REPEATS).
SECONDS = 0.6
REPEATS = 3


def _timed(run, n_steps: int) -> tuple[float, float]:
    """Best steps/s of ``run(n_steps)`` over REPEATS, and the CPU/wall ratio of that run."""
    best, ratio = 0.0, 1.0
    for _ in range(REPEATS):
        c0, t0 = time.process_time(), time.perf_counter()
        run(n_steps)
        wall = time.perf_counter() - t0
        rate = n_steps / wall
        if rate > best:
            best, ratio = rate, (time.process_time() - c0) / wall
    return best, ratio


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


def _measure_single(env, action, episode=None):
    run = _single_runner(env, action, episode)
    n = _calibrate(run)
    return _timed(run, n)


def _measure_vector(env, actions, n_envs: int):
    run = _vector_runner(env, actions)
    n = max(_calibrate(run), 450)  # at least one autoreset of every env (400-step episodes)
    rate, ratio = _timed(run, n)
    return rate * n_envs, ratio


def _row(name: str, rate: float, ratio: float, peer: float | None = None, label: str = "") -> None:
    rel = f"{rate / peer:8.2f}x {label}" if peer else ""
    print(f"{name:48s} {rate:14,.0f} {ratio:9.2f}   {rel}")


def main() -> None:
    """Print the speed table."""
    print(f"CPU cores visible: {os.cpu_count()}; numba threads: {kernel.numba.get_num_threads()}")
    print("cpu/wall < 1: other processes took CPU; > 1: the parallel kernel used both cores.\n")
    print(f"{'environment':48s} {'env-steps/s':>14s} {'cpu/wall':>9s}   ratio")
    zero1 = np.zeros(1, np.float32)

    # --- peers and single env
    pend = gym.make("Pendulum-v1").unwrapped
    pend_rate, r = _measure_single(pend, zero1)
    _row("Pendulum-v1 unwrapped (peer)", pend_rate, r)
    env = gym.make(RESIDUAL_ID).unwrapped
    rate, r = _measure_single(env, zero1, episode=400)
    _row("Residual-v0 unwrapped (train, reset / 400)", rate, r, pend_rate, "of Pendulum-v1")
    env = gym.make(RESIDUAL_ID, scenario="case2").unwrapped
    rate, r = _measure_single(env, zero1)
    _row("Residual-v0 unwrapped (case2, no noise)", rate, r, pend_rate, "of Pendulum-v1")
    env = gym.make(RESIDUAL_ID)
    rate, r = _measure_single(env, zero1)
    _row("Residual-v0 via gym.make (TimeLimit etc.)", rate, r, pend_rate, "of Pendulum-v1")
    pend_made = gym.make("Pendulum-v1")
    rate, r = _measure_single(pend_made, zero1)
    _row("Pendulum-v1 via gym.make (peer)", rate, r, pend_rate, "of Pendulum-v1")

    # --- kernel cost inside one env step
    u = gym.make(RESIDUAL_ID).unwrapped
    u.reset(seed=0)
    loop, state = u._loop, u._state
    nz = np.zeros((1, u.n_substeps))
    res = np.zeros(1)

    def kernel_only(n):
        for _ in range(n):
            loop.step(state, 10, residual=res, noise=nz, validate=False)

    kernel_rate, r = _timed(kernel_only, _calibrate(kernel_only))
    _row("  ClosedLoop.step alone (1 env, 10 samples)", kernel_rate, r, pend_rate, "of Pendulum-v1")

    # --- vector env and its peer
    print()
    cart = gym.make_vec("CartPole-v1", num_envs=1024, vectorization_mode="vector_entry_point")
    cart_rate, r = _measure_vector(cart, np.ones(1024, dtype=np.int64), 1024)
    _row("CartPoleVectorEnv, 1024 envs (peer)", cart_rate, r)
    rates = {}
    for n in BATCHES:
        venv = gym.make_vec(RESIDUAL_ID, num_envs=n, vectorization_mode="vector_entry_point")
        rate, r = _measure_vector(venv, np.zeros((n, 1), np.float32), n)
        rates[n] = rate
        _row(f"Residual-v0 vector, {n} envs", rate, r, cart_rate, "of CartPoleVectorEnv")
    venv = gym.make_vec(
        RESIDUAL_ID, num_envs=1024, vectorization_mode="vector_entry_point", scenario="case2"
    )
    rate, r = _measure_vector(venv, np.zeros((1024, 1), np.float32), 1024)
    _row("Residual-v0 vector, 1024 envs, case2 (no noise)", rate, r, cart_rate, "of CartPole")
    u = gym.make_vec(RESIDUAL_ID, num_envs=1024, vectorization_mode="vector_entry_point")
    u.reset(seed=0)
    u = u.unwrapped
    loop, state = u._loop, u._state
    nz = np.zeros((1024, u.n_substeps))
    res = np.zeros(1024)

    def kernel_batch(n):
        for _ in range(n):
            loop.step(state, 10, residual=res, noise=nz, validate=False)

    kr, r = _timed(kernel_batch, _calibrate(kernel_batch))
    _row("  ClosedLoop.step alone (1024 envs, 10 samples)", kr * 1024, r, cart_rate, "of CartPole")

    # --- SB3 adapter over the native vector env
    try:
        from dob_env.envs.sb3 import make_sb3_vec_env
    except ImportError:  # pragma: no cover - SB3 is a dependency
        make_sb3_vec_env = None
    if make_sb3_vec_env is not None:
        for keys, label in ((None, "all info keys"), ((), "info_keys=()")):
            ad = make_sb3_vec_env(RESIDUAL_ID, 1024, seed=0, info_keys=keys)
            ad.reset()
            acts = np.zeros((1024, 1), np.float32)

            def sb3_run(n, ad=ad, acts=acts):
                for _ in range(n):
                    ad.step(acts)

            rate, r = _timed(sb3_run, max(_calibrate(sb3_run), 450))
            _row(f"SB3VecEnvAdapter, 1024 envs ({label})", rate * 1024, r, rates[1024], "of native")

    print()
    print(
        "bar: single unwrapped >= 0.5x Pendulum-v1 (goal 1x); vector 1024 >= 2,000,000/s: "
        f"{rates[1024]:,.0f}/s = {rates[1024] / 2e6:.2f}x the bar"
    )


if __name__ == "__main__":
    main()
