"""``dob reproduce``: every number the paper prints, set beside ours, with figures 5-10.

The workflow is :mod:`train.reproduce.paper`; this module holds the arguments, the files'
folder and the table printed on the terminal.

Examples
--------
``dob reproduce --out out/reproduce``
``dob reproduce --out out/reproduce --design nlp`` (use the stored design, skip synthesis)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from dob_env.files import check_writable, write_text_atomic
from dob_env.synthesis.compare import ALL_METHODS, format_table1, paper_columns, table1_rows
from train.cli.flags import named_by_flags
from train.reproduce.paper import (
    DESIGNS,
    Report,
    build_report,
    format_value,
    report_markdown,
    write_plots,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``dob reproduce``."""
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--stored",
        action="store_true",
        help="use the stored designs configs/designs/nlp*.yaml instead of running the "
        "synthesis now",
    )
    parser.add_argument(
        "--methods",
        default="all",
        help="synthesis methods for Table 1 in full on the printed problem: 'all' (nlp, "
        "sdp, nonsmooth, global; about a minute), a comma list, or 'none'",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="do not print the table")


def _print_table(rep: Report) -> None:
    table = Table(title="dob reproduce: paper vs ours")
    cols = ["quantity", "paper", "ours (paper's L)"] + [lab for _, _, lab in DESIGNS.values()]
    for col in [*cols, "verdict"]:
        table.add_column(col, justify="left" if col == "quantity" else "right")
    style = {"match": "green", "close": "yellow", "differs": "red"}
    for r in rep.rows:
        table.add_row(
            r.quantity,
            format_value(r.paper),
            format_value(r.ours),
            *(format_value(r.designs.get(k)) for k in DESIGNS),
            f"[{style.get(r.verdict, 'white')}]{r.verdict}[/]",
        )
    Console(width=140).print(table)


def run(args: argparse.Namespace) -> int:
    """Run ``dob reproduce``."""
    out: Path = args.out
    check_writable(out, field="--out")
    if args.methods == "all":
        methods = list(ALL_METHODS)
    elif args.methods in ("none", ""):
        methods = []
    else:
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    # progress bars only on a terminal: a log file would collect every redraw
    rep = build_report(
        args.stored, progress=not args.quiet and sys.stderr.isatty(), methods=methods
    )
    write_text_atomic(out / "report.md", report_markdown(rep), field="--out")
    if not args.no_plots:
        with named_by_flags(out="--out"):
            write_plots(rep, out)
    if not args.quiet:
        _print_table(rep)
        if rep.methods:
            rows = table1_rows(rep.methods, paper_columns(rep.methods[0].problem))
            print(format_table1(rows, title="\nTable 1 in full (printed problem, exact norms)"))
        print(f"wrote {out / 'report.md'}")
    return 0
