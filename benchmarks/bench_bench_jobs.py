"""``dob bench --jobs N`` against ``--jobs 1``: the wall-time ratio, and the same results.

Usage: ``python -m benchmarks.bench_bench_jobs [--suite NAME] [--full] [--jobs N]
[--agents A ...]`` (also run by ``make bench``, with the defaults: the default suite with
``--quick``, ``--jobs`` the machine's cores).

Each configuration runs once as a fresh ``dob bench`` process (its own interpreter, so
each pays its imports and agent loads as a user does), ``--jobs 1`` first, into temporary
folders. The table gives each one's wall time and the ratio of the one-process run to
the N-worker run (the speed-up), the load average before and after, and whether the two
runs wrote the same ``results.jsonl`` (byte for byte: the same rows in the same order),
``results.json`` and report numbers. On a machine shared with other work the ratio is a
lower bound of the speed-up on idle cores.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main"]


def _report_numbers(out: Path) -> list[str]:
    lines = (out / "report.md").read_text().splitlines()
    return [x for x in lines if " evaluations in " not in x]


def _run(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "train.cli", "bench", *argv, "--no-progress"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict:
    """Run both configurations; print the table and return the figures."""
    from train.evaluation.workers import default_jobs

    parser = argparse.ArgumentParser(prog="bench_bench_jobs", description=__doc__.split("\n")[0])
    parser.add_argument("--suite", default="default")
    parser.add_argument("--full", action="store_true", help="the whole suite, not --quick")
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--agents", nargs="+")
    args = parser.parse_args(argv)
    common = ["--suite", args.suite] + ([] if args.full else ["--quick"])
    if args.agents:
        common += ["--agents", *args.agents]
    with tempfile.TemporaryDirectory(prefix="bench_jobs_") as tmp:
        outs = {j: Path(tmp) / f"jobs{j}" for j in (1, args.jobs)}
        load = [os.getloadavg()[0]]
        wall = {}
        for j, out in outs.items():
            wall[j] = _run([*common, "--out", str(out), "--jobs", str(j)])
            load.append(os.getloadavg()[0])
        a, b = outs[1], outs[args.jobs]
        same = {
            "results.jsonl": (a / "results.jsonl").read_bytes()
            == (b / "results.jsonl").read_bytes(),
            "results.json": (a / "results.json").read_bytes() == (b / "results.json").read_bytes(),
            "report numbers": _report_numbers(a) == _report_numbers(b),
        }
        rows = len((a / "results.jsonl").read_bytes().splitlines()) - 1
    ratio = wall[1] / wall[args.jobs]
    what = f"dob bench --suite {args.suite}" + ("" if args.full else " --quick")
    print(
        f"{what}: {rows} evaluations, each configuration once as a fresh process; load "
        f"average {min(load):.2f}-{max(load):.2f} over the run"
    )
    print(f"{'configuration':14s} {'wall s':>8}  vs --jobs 1")
    for j in outs:
        print(f"--jobs {j:<7d} {wall[j]:8.1f}  {wall[1] / wall[j]:5.2f}x")
    print("identical results: " + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in same.items()))
    return {"wall": wall, "ratio": ratio, "identical": same, "evaluations": rows}


if __name__ == "__main__":
    main()
