"""Autoreset cost: one redraw of a sub-env of the vector env, against another tree.

The vector env's autoreset draws a new scenario from each ended sub-env's generator,
resolves its observer gain (for ``im_schedule``: a new internal model at the drawn
reference line and its scheduled gain), and installs it in the loop. This measures the CPU
time of :meth:`BacklashPendulumResidualVectorEnv._redraw` per sub-env (256 sub-envs at
once), split into its stages, for the default training distribution and for the
``two-dof:im`` loop, in this tree and in the tree given by ``--against`` (a checkout of an
older commit), in interleaved rounds of separate processes. CPU time (``process_time``),
not wall time, so that another process on the machine does not count; the ratio
``this / other`` is the figure (below 1: faster here).

Each child also hashes the gains it resolved, every float array of the loop after the
installs and 20 steps of the redrawn loops; with another tree the two hashes are compared
(the same run, the same machine): a change of speed only must leave them bit-identical.

Usage: ``python -m benchmarks.bench_autoreset [--against PATH | --against-rev REV]
[--rounds 5]`` (``--against-rev main``: this repository's ``main``, exported by
``git archive`` to a temporary folder).
"""

from __future__ import annotations

import argparse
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


def measure(case: str, n_envs: int = 256, reps: int = 3) -> dict[str, float]:
    """CPU µs per sub-env of each redraw stage (this process's tree)."""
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
    env._redraw(idx)  # warm-up: numba, the design files
    times = dict.fromkeys(("draw", "gain", "install", "start"), 0.0)

    def timed(stage, fn, *args):
        t0 = time.process_time()
        out = fn(*args)
        times[stage] += time.process_time() - t0
        return out

    digest = hashlib.sha256()
    for _ in range(reps):
        for i in idx.tolist():
            s = timed("draw", env.settings.episode_scenario, env._rngs[i])
            env._scenarios[i], env._gain_list[i] = timed("gain", env._gains.resolve, s)
        timed("install", env._install, idx)
        timed("start", env._start, idx)
        for L in env._gain_list:
            digest.update(b"-" if L is None else np.ascontiguousarray(L).tobytes())
        _update(digest, env._loop)
    for _ in range(20):  # the episodes the redrawn loops run
        obs, reward, *_ = env.step(np.zeros((n_envs, 1), dtype=np.float32))
        digest.update(np.ascontiguousarray(obs).tobytes())
        digest.update(np.ascontiguousarray(reward).tobytes())
    out = {k: v / (reps * n_envs) * 1e6 for k, v in times.items()}
    out["total"] = sum(out.values())
    out["digest"] = digest.hexdigest()
    return out


def _update(digest, loop) -> None:
    """Hash every float array the loop holds (its installed observer and plant rows)."""
    for name, value in sorted(vars(loop).items()):
        if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(value).tobytes())


def _child(tree: Path, case: str) -> dict[str, float]:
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
    print(f"autoreset, CPU µs per sub-env (median of {args.rounds} interleaved rounds)")
    for case in CASES:
        rows = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                rows[name].append(_child(tree, case))
        digests = {n: {r.pop("digest") for r in rs} for n, rs in rows.items()}
        med = {
            n: {k: float(np.median([r[k] for r in rs])) for k in rs[0]} for n, rs in rows.items()
        }
        line = "  ".join(f"{k} {v:8.1f}" for k, v in med["this"].items())
        print(f"{case:>15}: {line}")
        if "other" in med:
            o = med["other"]
            line = "  ".join(f"{k} {v:8.1f}" for k, v in o.items())
            print(f"{'(other)':>15}: {line}")
            same = len(digests["this"]) == 1 and digests["this"] == digests["other"]
            print(
                f"{'ratio':>15}: this/other total {med['this']['total'] / o['total']:.3f}, "
                f"gains, loop arrays and 20 steps after the redraws "
                f"{'bit-identical' if same else 'DIFFERENT'}"
            )


if __name__ == "__main__":
    main()
