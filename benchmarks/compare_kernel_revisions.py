"""Bit-identity of the step kernel against another revision's, in one process.

Loads ``dob_env/sim/kernel.py`` of a git revision (default ``main``) as a second module and
runs every workload twice, once on this tree's kernel and once on that one (the rest of the
code is this tree's: :func:`dob_env.sim.kernel._kernel`, the factory every
:class:`~dob_env.sim.simulation.ClosedLoop` compiles through, is swapped), then compares
every output array byte for byte. The workloads: ``simulate`` of case1 and case2 (with and
without the DOB; with sensor delay, noise, quantization, a residual, the feedforward and a
residual bound), ``simulate_batch``-style vector runs of the classical agents ``dob``,
``two-dof``, ``two-dof:im`` and ``two-dof:im+lat`` on 20 draws of ``test``, on case2 and on
signal families (the tables path), the single residual env and the vector residual env with
random actions across autoresets (serial and split over two kernel threads), and the
observer-gain env.

This is a tool for a change that should not move any number (a refactor of the kernel):
both kernels must share the layout (the script checks the tables). It needs git and
the revision's file; it is not a test, since a test cannot depend on another revision.

Usage: ``python -m benchmarks.compare_kernel_revisions [--base main]``; exit 1 on the
first difference (named), 0 when every array is identical.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np

import dob_env  # noqa: F401  (registers the envs)
from dob_env.designs import load_design
from dob_env.envs import GAIN_ID, RESIDUAL_ID
from dob_env.envs import residual_vector as rv
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim import kernel
from dob_env.sim.scenarios import load_scenario
from dob_env.sim.simulation import simulate

__all__ = ["main"]

ROOT = Path(__file__).resolve().parents[1]
AGENTS = ("dob", "two-dof", "two-dof:im", "two-dof:im+lat")


def _load_revision(rev: str, folder: Path):
    """``dob_env/sim/kernel.py`` of ``rev`` imported as a module of its own."""
    text = subprocess.run(
        ["git", "show", f"{rev}:dob_env/sim/kernel.py"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    # compiled in memory only: its dispatchers of the shared laws (dynamics_sin, ...) would
    # otherwise write overloads typed by this module's own classes (its PlantView) into
    # those laws' on-disk caches, which no later process could load
    for flag in ('"cache": True', "cache=True"):
        text = text.replace(flag, flag.replace("True", "False"))
    path = folder / "kernel_base.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("kernel_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["kernel_base"] = mod
    spec.loader.exec_module(mod)
    return mod


def _check_same_layout(base) -> None:
    # the arrays the rest of the code fills and reads (the work space T is the kernel's own)
    for name in ("PARAMS", "STATE", "SIGNALS", "EXO_ROWS", "N_READOUTS"):
        if getattr(base, name) != getattr(kernel, name):
            raise SystemExit(f"the layouts differ in {name}: the kernels are not comparable")
    for nk, no in ((2, 5), (3, 9)):
        if base.const_rows(nk, no) != kernel.const_rows(nk, no):
            raise SystemExit("the layouts differ in const_rows")


def _arrays(out, prefix: str = ""):
    """``(name, ndarray)`` of every array, number and flag in a nested result."""
    if dataclasses.is_dataclass(out) and not isinstance(out, type):
        out = {f.name: getattr(out, f.name) for f in dataclasses.fields(out)}
    if isinstance(out, dict):
        for k in sorted(out, key=str):
            yield from _arrays(out[k], f"{prefix}.{k}")
    elif isinstance(out, list | tuple):
        for k, v in enumerate(out):
            yield from _arrays(v, f"{prefix}[{k}]")
    elif isinstance(out, np.ndarray | float | int | bool | np.generic):
        yield prefix, np.asarray(out)


def _simulations() -> dict:
    paper, robust = load_design("paper"), load_design("nlp_robust")
    out = {}
    for case in ("case1", "case2"):
        s = load_scenario(case)
        out[f"{case} paper"] = simulate(s, paper)
        out[f"{case} robust"] = simulate(s, robust)
        out[f"{case} no DOB"] = simulate(s, None)
    s = load_scenario(
        "case2",
        ["sensor.delay_steps=3", "sensor.noise_std=1e-3", "sensor.quantization=4096"],
    )
    residual = 0.3 * np.sin(np.arange(s.n_steps) * 0.05)
    out["case2 sensor+residual"] = simulate(s, paper, seed=4, residual=residual)
    out["case2 feedforward+limit"] = simulate(
        s,
        robust,
        seed=5,
        residual=residual,
        feedforward=ReferenceFeedforward.nominal(s.plant),
        residual_limit=0.8,
    )
    return out


def _agents() -> dict:
    from agents.registry import load_agent
    from train.evaluation.evaluate import run_episodes

    out = {}
    for name in AGENTS:
        agent = load_agent(name)
        out[f"{name} test"] = run_episodes(agent, "test", 20, seed=0)
        out[f"{name} case2"] = run_episodes(agent, "case2", 1, seed=0)
    out["two-dof train_families"] = run_episodes(
        load_agent("two-dof"), "train_families", 20, seed=3
    )
    return out


def _single_env() -> dict:
    env = gym.make(RESIDUAL_ID)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=1)
    rows = {"obs": [obs], "reward": [], "done": [], "info": []}
    for _ in range(600):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        rows["obs"].append(obs)
        rows["reward"].append(reward)
        rows["done"].append((term, trunc))
        rows["info"].append({k: v for k, v in info.items() if not isinstance(v, str)})
        if term or trunc:
            obs, _ = env.reset()
            rows["obs"].append(obs)
    return rows


def _gain_env() -> dict:
    env = gym.make(GAIN_ID)
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=4)
    rows = {"obs": [obs], "reward": []}
    for _ in range(6):
        obs, reward, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        rows["obs"].append(obs)
        rows["reward"].append(reward)
        if term or trunc:
            obs, _ = env.reset()
            rows["obs"].append(obs)
    return rows


def _vector_env(n_envs: int, threads: int) -> dict:
    saved = kernel.THREADS
    kernel.THREADS = threads  # work-space slots are allocated with the loop
    try:
        env = rv.BacklashPendulumResidualVectorEnv(n_envs)
        rng = np.random.default_rng(1)
        obs, _ = env.reset(seed=2)
        rows = {"obs": [obs], "reward": [], "term": [], "trunc": []}
        for _ in range(700):
            obs, reward, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
            rows["obs"].append(obs)
            rows["reward"].append(reward)
            rows["term"].append(term)
            rows["trunc"].append(trunc)
        return rows
    finally:
        kernel.THREADS = saved


WORKLOADS = {
    "simulate": _simulations,
    "agents": _agents,
    "single env": _single_env,
    "gain env": _gain_env,
    "vector env 16": lambda: _vector_env(16, 1),
    "vector env 96, 2 threads": lambda: _vector_env(96, 2),
}


def _run(factory, work):
    """``work()`` with every ClosedLoop compiling through ``factory``; and the number of
    kernel calls (a loop cached from before the swap would not count)."""
    calls = [0]

    def counted(nk, no, chunk):
        kern = factory(nk, no, chunk)

        def call(*args):
            calls[0] += 1
            kern(*args)

        return call

    saved = kernel._kernel
    kernel._kernel = counted
    try:
        return work(), calls[0]
    finally:
        kernel._kernel = saved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default="main", help="git revision of the other kernel")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        base = _load_revision(args.base, Path(tmp))
        _check_same_layout(base)
        total = 0
        for name, work in WORKLOADS.items():
            new, n_new = _run(kernel._kernel, work)
            old, n_old = _run(base._kernel, work)
            if n_new != n_old or n_new == 0:
                print(f"{name}: {n_new} and {n_old} kernel calls: not both kernels ran")
                return 1
            new, old = dict(_arrays(new)), dict(_arrays(old))
            if new.keys() != old.keys():
                print(f"{name}: different outputs {sorted(new.keys() ^ old.keys())[:5]}")
                return 1
            values = 0
            for key, a in new.items():
                b = old[key]
                if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
                    print(f"{name}{key}: differs from {args.base}")
                    return 1
                values += a.size
            total += values
            print(
                f"{name}: {n_new:,} kernel calls each, {len(new)} arrays, {values:,} values, "
                f"bit-identical to {args.base}"
            )
    print(f"all identical: {total:,} values")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
