"""``dob bench --jobs N`` against ``--jobs 1``: the wall-time ratio, and the same results.

Usage: ``python -m benchmarks.bench_bench_jobs [--suite NAME] [--full] [--jobs N]
[--agents A ...] [--baseline DIR]`` (also run by ``make bench``, with the defaults: the
default suite with ``--quick``, ``--jobs`` the machine's cores).

Each configuration runs once as a fresh ``dob bench`` process (its own interpreter, so
each pays its imports and agent loads as a user does), ``--jobs 1`` first, into temporary
folders. The table gives each one's wall time and the ratio of the one-process run to
the N-worker run (the speed-up), each one's CPU time (its workers' included: on a shared
machine the steadier measure of the work done), the load average before and after, and
whether the runs wrote the same ``results.jsonl`` as ``--jobs 1`` (byte for byte: the
same rows in the same order), ``results.json`` and report numbers. On a machine shared
with other work the ratio is a lower bound of the speed-up on idle cores.

``--baseline DIR`` adds a third configuration: ``--jobs N`` of the code in ``DIR`` (a copy
of an earlier commit, e.g. ``git archive <commit> | tar -x -C DIR``, run with
``PYTHONPATH=DIR``), last; its ratio is the speed-up of this code over that one, and its
outputs must be the same as this code's.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main"]


def _report_numbers(out: Path) -> list[str]:
    lines = (out / "report.md").read_text().splitlines()
    return [x for x in lines if " evaluations in " not in x]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _run(argv: list[str], root: Path | None = None) -> tuple[float, float]:
    """Wall time and CPU time (the process and its workers) of one ``dob bench``."""
    env = None if root is None else {**os.environ, "PYTHONPATH": str(root)}
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "train.cli", "bench", *argv, "--no-progress"],
        check=True,
        stdout=subprocess.DEVNULL,
        env=env,
    )
    return time.perf_counter() - t0, _children_cpu() - c0


def _same(a: Path, b: Path) -> dict[str, bool]:
    return {
        "results.jsonl": (a / "results.jsonl").read_bytes() == (b / "results.jsonl").read_bytes(),
        "results.json": (a / "results.json").read_bytes() == (b / "results.json").read_bytes(),
        "report numbers": _report_numbers(a) == _report_numbers(b),
    }


def main(argv: list[str] | None = None) -> dict:
    """Run both configurations; print the table and return the figures."""
    from train.evaluation.workers import default_jobs

    parser = argparse.ArgumentParser(prog="bench_bench_jobs", description=__doc__.split("\n")[0])
    parser.add_argument("--suite", default="default")
    parser.add_argument("--full", action="store_true", help="the whole suite, not --quick")
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--agents", nargs="+")
    parser.add_argument("--baseline", type=Path, help="a copy of earlier code, run last")
    args = parser.parse_args(argv)
    common = ["--suite", args.suite] + ([] if args.full else ["--quick"])
    if args.agents:
        common += ["--agents", *args.agents]
    with tempfile.TemporaryDirectory(prefix="bench_jobs_") as tmp:
        configs = {f"--jobs {j}": (j, None) for j in (1, args.jobs)}
        if args.baseline is not None:
            configs[f"baseline --jobs {args.jobs}"] = (args.jobs, args.baseline.resolve())
        outs = {name: Path(tmp) / f"run{i}" for i, name in enumerate(configs)}
        load = [os.getloadavg()[0]]
        wall, cpu = {}, {}
        for name, (j, root) in configs.items():
            argv = [*common, "--out", str(outs[name]), "--jobs", str(j)]
            wall[name], cpu[name] = _run(argv, root)
            load.append(os.getloadavg()[0])
        one, many = "--jobs 1", f"--jobs {args.jobs}"
        same = {name: _same(outs[one], outs[name]) for name in configs if name != one}
        rows = len((outs[one] / "results.jsonl").read_bytes().splitlines()) - 1
    what = f"dob bench --suite {args.suite}" + ("" if args.full else " --quick")
    print(
        f"{what}: {rows} evaluations, each configuration once as a fresh process; load "
        f"average {min(load):.2f}-{max(load):.2f} over the run"
    )
    print(
        f"{'configuration':22s} {'wall s':>8}  {'vs --jobs 1':>11}  {'this code vs it':>15}  "
        f"{'CPU s':>7}  {'CPU vs it':>9}"
    )
    for name in configs:
        print(
            f"{name:22s} {wall[name]:8.1f}  {wall[one] / wall[name]:10.2f}x  "
            f"{wall[name] / wall[many]:14.2f}x  {cpu[name]:7.1f}  {cpu[name] / cpu[many]:8.2f}x"
        )
    for name, checks in same.items():
        print(
            f"identical to --jobs 1, {name}: "
            + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in checks.items())
        )
    return {
        "wall": wall,
        "cpu": cpu,
        "ratio": wall[one] / wall[many],
        "identical": same,
        "evaluations": rows,
    }


if __name__ == "__main__":
    main()
