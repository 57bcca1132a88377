"""``dob bench``: every registered agent on the benchmark suite; report, JSON, CSV and PNGs."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from tqdm import tqdm

from train.bench.config import check_suite_sources, load_bench_config
from train.bench.headline import headline, headline_markdown
from train.bench.journal import BenchJournal, expected_rows, suite_header
from train.bench.report import write_outputs
from train.bench.run import run_bench
from train.cli.argtypes import int_at_least
from train.cli.flags import named_by_flags
from train.evaluation.workers import POOL_MIN_EPISODES, default_jobs
from train.io.output_lock import OutputLock

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``dob bench``."""
    parser.add_argument(
        "--suite", default="default", help="configs/benchmark/<name>.yaml or a path"
    )
    parser.add_argument("--quick", action="store_true", help="fewer episodes and sweep points")
    parser.add_argument("--out", type=Path, default=Path("out/bench"), help="output folder")
    parser.add_argument(
        "--trust",
        action="store_true",
        help="allow run folders outside the package and package.module:attribute controllers",
    )
    parser.add_argument(
        "--agents",
        nargs="+",
        metavar="AGENT",
        help="agents to run instead of the suite's (names, run folders, folders of seeds, "
        "package.module:attribute controllers, .onnx policies)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="keep the evaluations already in OUT/results.jsonl (of the same suite, agents "
        "and --quick) and run only the others",
    )
    parser.add_argument(
        "--certify",
        action="store_true",
        help="compute the certificate (dob certify, about 3 min per five-seed agent) of every "
        "residual policy without a stored one; written to OUT/certificates/",
    )
    parser.add_argument(
        "--jobs",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help=f"worker processes for the evaluations (default: this machine's cores, "
        f"{default_jobs()}, when at least {POOL_MIN_EPISODES} episodes times training seeds "
        "are to run, else 1); the results are the same for every N",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print the headline as JSON")


def run(args: argparse.Namespace) -> int:
    """Run the suite, write the outputs and print the headline table."""
    with named_by_flags(out="--out"):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    cfg = load_bench_config(args.suite)
    if args.agents:
        cfg = dataclasses.replace(cfg, agents=tuple(args.agents))
    sources = check_suite_sources(cfg)  # every entry checked before --out is touched
    with OutputLock(args.out, field="--out"):
        journal = BenchJournal(
            args.out,
            suite_header(cfg, args.quick),
            resume=args.resume,
            expected=expected_rows(cfg, args.quick),
        )
        bar = tqdm(
            total=None,
            unit="eval",
            desc="dob bench",
            leave=False,
            disable=True if args.no_progress else None,  # None: no bar on a non-terminal
        )

        def progress(done, total, label):
            bar.total = total
            bar.set_postfix_str(label[:40])
            bar.update(1)

        try:
            res = run_bench(
                cfg,
                quick=args.quick,
                trust=args.trust,
                progress=progress,
                journal=journal,
                certify=args.certify,
                certificates_out=args.out / "certificates",
                sources=sources,
                jobs=args.jobs,
            )
        finally:
            bar.close()
        paths = write_outputs(res, args.out)
    if args.json:
        print(json.dumps(headline(res, verdict=True), indent=1, allow_nan=False))
    else:
        print(headline_markdown(res))
        for name, msg in res.skipped.items():
            print(f"(skipped {name}: {msg})")
        again = f" ({res.resumed} read back from results.jsonl)" if res.resumed else ""
        print(
            f"\n{len(res.results)} evaluations{again} in {res.seconds:.0f} s; "
            f"report: {paths['report']}"
        )
    return 0
