"""The ``dob`` command line: ``dob synth``, ``dob simulate``, ``dob reproduce`` and more.

Each subcommand lives in its own module of :mod:`train` exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Errors in user input print one line on
stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from dob_env.errors import DobEnvError

__all__ = ["COMMANDS", "main"]

#: Subcommand name -> module implementing it.
COMMANDS: dict[str, str] = {
    "synth": "train.synth_cmd",
    "simulate": "train.simulate_cmd",
    "reproduce": "train.reproduce",
    "agents": "train.agents_cmd",
    "train": "train.train_cmd",
    "evaluate": "train.evaluate_cmd",
    "tune": "train.tune_cmd",
    "tune-gain": "train.tune_gain_cmd",
    "bench": "train.bench_cmd",
}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``dob`` parser with every available subcommand."""
    parser = _Parser(
        prog="dob", description="Robust disturbance rejection with disturbance observers."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, modname in COMMANDS.items():
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue  # not built yet
            raise
        # argparse %-formats help strings (HELP texts say "95 % CIs")
        text = mod.HELP.replace("%", "%%")
        p = sub.add_parser(name, help=text, description=text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dob`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except DobEnvError as exc:
        sys.stderr.write(f"dob {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dob: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
