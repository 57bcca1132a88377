"""Autoreset cost: one redraw of a sub-env of the vector env, the table path against the exact.

The vector env's autoreset draws a new scenario from each ended sub-env's generator,
resolves its observer gain (for ``im_schedule``: a new internal model at the drawn
reference line and its scheduled gain), and installs it in the loop. This measures the CPU
time of :meth:`BacklashPendulumResidualVectorEnv._redraw` per sub-env (256 sub-envs at
once), split into its stages, for the default training distribution, the families and
the ``two-dof:im`` loop. CPU time (``process_time``), not wall time, so that another
process on the machine does not count.

For the scheduled cases each child process times both paths of the gain schedule in
interleaved repetitions, on the same env (a garbage collection, untimed, before each, so
that neither pays for the other's garbage): the tables
(:meth:`~dob_env.synthesis.schedule.ReferenceSchedule.gain_table` and
``observer_table``, what the envs run) and the exact per-frequency recomputation
(``tabulated=False``: the internal model's augmented system, the polynomial map and the
matrix exponential of each draw). The figure is the ratio ``table / exact`` (below 1:
the table is faster), with the largest relative change of the gains between the two
paths (each entry against its largest magnitude over the draws) and of the settled RMS
tracking error of the redrawn episodes (1 s, zero residual).

Each child also hashes the gains it resolved, every float array of the loop after the
installs and 20 steps of the redrawn loops; with another tree (``--against``) the two
hashes are compared (the same run, the same machine): a change of speed only must leave
them bit-identical.

Usage: ``python -m benchmarks.bench_autoreset [--against PATH | --against-rev REV]
[--rounds 5]`` (``--against-rev main``: this repository's ``main``, exported by
``git archive`` to a temporary folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["main", "measure"]

ROOT = Path(__file__).resolve().parents[1]
IM = {"base": "two-dof", "controller": "im_schedule", "observer_hold": "foh"}
CASES = {
    "train": ("train", {}),
    "train_families": ("train_families", {}),
    "im on train": ("train", IM),
    "im on test": ("test", IM),
}


def measure(case: str, n_envs: int = 256, reps: int = 3) -> dict:
    """CPU µs per sub-env of each redraw stage (this process's tree).

    For a scheduled loop (and a tree whose schedules have tables) also ``"exact"``: the
    same stages on the exact path, interleaved with the table's, and ``"change"``: the
    largest relative change of the gains and of the episodes' RMS error between them.
    """
    import gymnasium as gym

    import dob_env  # noqa: F401  (registers the envs)
    from dob_env.envs import RESIDUAL_ID

    scenario, kwargs = CASES[case]
    env = gym.make_vec(
        RESIDUAL_ID,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        **kwargs,
    ).unwrapped
    env.reset(seed=0)
    idx = np.arange(n_envs)
    env._redraw(idx)  # warm-up: numba, the design files, the schedule's tables
    schedule = env._gains.schedule
    paths = {"table": schedule}
    if schedule is not None and hasattr(schedule, "tabulated"):
        paths["exact"] = dataclasses.replace(schedule, tabulated=False)
    times = {p: dict.fromkeys(("draw", "gain", "install", "start"), 0.0) for p in paths}

    def timed(path, stage, fn, *args):
        t0 = time.process_time()
        out = fn(*args)
        times[path][stage] += time.process_time() - t0
        return out

    digest = hashlib.sha256()
    for _ in range(reps):
        for path, sch in paths.items():
            if sch is not None:
                env._gains._schedule = sch
            gc.collect()  # untimed: no path pays the collection of the other's garbage
            for i in idx.tolist():
                s = timed(path, "draw", env.settings.episode_scenario, env._rngs[i])
                env._scenarios[i], env._gain_list[i] = timed(path, "gain", env._gains.resolve, s)
            timed(path, "install", env._install, idx)
            timed(path, "start", env._start, idx)
            if path == "table":
                for L in env._gain_list:
                    digest.update(b"-" if L is None else np.ascontiguousarray(L).tobytes())
                _update(digest, env._loop)
    env._gains._schedule = schedule
    for _ in range(20):  # the episodes the redrawn loops run
        obs, reward, *_ = env.step(np.zeros((n_envs, 1), dtype=np.float32))
        digest.update(np.ascontiguousarray(obs).tobytes())
        digest.update(np.ascontiguousarray(reward).tobytes())
    out = {}
    for path in paths:
        row = {k: v / (reps * n_envs) * 1e6 for k, v in times[path].items()}
        row["total"] = sum(row.values())
        out[path] = row
    out["digest"] = digest.hexdigest()
    if "exact" in paths:
        out["change"] = _change(env, paths)
    return out


def _change(env, paths: dict) -> dict[str, float]:
    """Largest relative change of the gains and of the RMS error, table against exact.

    The same draws (each sub-env's generator copied) on both paths, 1 s episodes with zero
    residual; the RMS over [0.5, 1) s.
    """
    import copy

    rngs = [copy.deepcopy(r) for r in env._rngs]
    idx = np.arange(env.num_envs)
    gains, rms = {}, {}
    for path, sch in paths.items():
        env._gains._schedule = sch
        env._rngs = [copy.deepcopy(r) for r in rngs]
        env._redraw(idx)
        gains[path] = np.array([np.asarray(L, dtype=float) for L in env._gain_list])
        err = []
        steps = round(1.0 / env.settings.control_dt)
        for k in range(steps):
            _, _, _, _, info = env.step(np.zeros((env.num_envs, 1), dtype=np.float32))
            if k >= steps // 2:
                err.append(np.asarray(info["e"], dtype=float))
        rms[path] = np.sqrt(np.mean(np.square(err), axis=0))
    env._gains._schedule = paths["table"]
    scale = np.max(np.abs(gains["exact"]), axis=0)
    return {
        "gain": float(np.max(np.abs(gains["table"] - gains["exact"]) / scale)),
        "rms": float(np.max(np.abs(rms["table"] / rms["exact"] - 1.0))),
    }


def _update(digest, loop) -> None:
    """Hash every float array the loop holds (its installed observer and plant rows)."""
    for name, value in sorted(vars(loop).items()):
        if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(value).tobytes())


def _child(tree: Path, case: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1")
    code = (
        "import json, sys; from benchmarks.bench_autoreset import measure; "
        f"print(json.dumps(measure({case!r})))"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=tree, env=env, capture_output=True, text=True
    )
    if run.returncode != 0:
        raise SystemExit(f"{tree}: {run.stderr.strip().splitlines()[-1]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="another checkout to compare with")
    parser.add_argument(
        "--against-rev",
        help="a git revision of this repository to compare with (exported to a temporary "
        "folder with git archive), e.g. main or the commit before a change",
    )
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args(argv)
    trees = {"this": ROOT}
    if args.against_rev is not None:
        tmp = Path(tempfile.mkdtemp(prefix="bench_autoreset_"))
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", args.against_rev], capture_output=True, check=True
        )
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
        args.against = tmp
    if args.against is not None:
        other = args.against.resolve()
        if not (other / "benchmarks").is_dir():
            raise SystemExit(f"--against: {other} is not a dob-env checkout")
        # the older tree may not have this script: run this one on its package
        (other / "benchmarks" / "bench_autoreset.py").write_bytes(Path(__file__).read_bytes())
        trees["other"] = other
    print(f"autoreset, CPU µs per sub-env (median of {args.rounds} rounds)")
    for case in CASES:
        rows = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                rows[name].append(_child(tree, case))
        digests = {n: {r.pop("digest") for r in rs} for n, rs in rows.items()}
        this = rows["this"]
        for path in [p for p in ("table", "exact") if p in this[0]]:
            med = _median([r[path] for r in this])
            label = case if path == "table" else "(exact path)"
            print(f"{label:>15}: " + "  ".join(f"{k} {v:8.1f}" for k, v in med.items()))
        if "exact" in this[0]:
            ratio = float(np.median([r["table"]["total"] / r["exact"]["total"] for r in this]))
            gain = max(r["change"]["gain"] for r in this)
            rms = max(r["change"]["rms"] for r in this)
            print(
                f"{'ratio':>15}: table/exact total {ratio:.3f} (per round, median); "
                f"largest change: gains {gain:.1e} of each entry's scale, RMS {rms:.1e} relative"
            )
        if "other" in rows:
            med, o = (
                _median([r["table"] for r in this]),
                _median([r["table"] for r in rows["other"]]),
            )
            print(f"{'(other tree)':>15}: " + "  ".join(f"{k} {v:8.1f}" for k, v in o.items()))
            same = len(digests["this"]) == 1 and digests["this"] == digests["other"]
            print(
                f"{'ratio':>15}: this/other total {med['total'] / o['total']:.3f}, "
                f"gains, loop arrays and 20 steps after the redraws "
                f"{'bit-identical' if same else 'DIFFERENT'}"
            )


def _median(rows: list[dict]) -> dict[str, float]:
    return {k: float(np.median([r[k] for r in rows])) for k in rows[0]}


if __name__ == "__main__":
    main()
