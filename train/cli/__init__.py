"""The ``dob`` command line: ``dob synth``, ``dob simulate``, ``dob reproduce`` and more.

The sub-commands are a static table, :data:`COMMANDS` (name, module, one-line help), as
pip keeps its own: ``dob --help`` and ``dob --version`` import none of them. The module
of the chosen sub-command (which exposes ``add_arguments(parser)`` and ``run(args) ->
int``) is imported only when that sub-command is named on the command line, so ``dob
agents`` never loads torch or python-control, and each sub-command's arguments stay beside
the code that reads them. Errors in user input print one line on stderr and exit with
status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from dob_env import __version__
from dob_env.errors import DobEnvError

__all__ = ["COMMANDS", "Command", "build_parser", "main"]


@dataclass(frozen=True)
class Command:
    """One ``dob`` sub-command.

    Attributes
    ----------
    module : str
        The module implementing it: ``add_arguments(parser)`` and ``run(args) -> int``.
    help : str
        One line for ``dob --help`` (and the sub-command's own description).
    """

    module: str
    help: str


#: Sub-command name -> its module and help, in the order ``dob --help`` lists them.
COMMANDS: dict[str, Command] = {
    "synth": Command(
        "train.cli.synth",
        "Synthesize the DOB observer gain L by the constrained H-inf problem (24)/(38).",
    ),
    "simulate": Command(
        "train.cli.simulate",
        "Simulate the closed loop (25)+(32)+(33)+DOB for a scenario and report RMS tracking error.",
    ),
    "reproduce": Command(
        "train.cli.reproduce",
        "Reproduce every number of the paper beside ours: writes DIR/report.md and figures.",
    ),
    "agents": Command(
        "train.cli.agents", "list the registered agents (classical and learned), one line each"
    ),
    "train": Command(
        "train.cli.train", "train an SB3 agent from configs/agents/<name>.yaml into a run folder"
    ),
    "evaluate": Command(
        "train.cli.evaluate",
        "evaluate an agent (name or run folder) on a scenario: RMS e with 95 % CIs, "
        "chattering, robustness",
    ),
    "tune": Command(
        "train.cli.tune",
        "tune an agent's hyperparameters with Optuna (search space: the config's tune section)",
    ),
    "tune-gain": Command(
        "train.cli.tune_gain",
        "tune one observer pole set by CMA-ES on the gain env's reward (the cmaes agent)",
    ),
    "bench": Command(
        "train.cli.bench",
        "benchmark every agent on one suite (case1, case2, train, test, sweeps, families) "
        "with 95 % CIs",
    ),
    "certify": Command(
        "train.cli.certify",
        "certify a residual agent: disk, delay and slope margins, Lyapunov exponents and "
        "Lipschitz bounds of its loop, base vs with the policy",
    ),
    "export": Command(
        "train.cli.export",
        "export a learned agent's actor (each training seed) as ONNX, its observation "
        "normalization folded in",
    ),
}


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line and exit 2."""

    def error(self, message: str):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _chosen(argv: Sequence[str]) -> str | None:
    """The sub-command named in ``argv``: its first token that is not an option.

    The top-level options (``-h``, ``--version``) take no value, so the first other token
    is the sub-command (or an unknown name, which argparse then rejects).
    """
    for token in argv:
        if token == "--":
            return None
        if not token.startswith("-"):
            return token
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``dob`` parser, with the arguments of the sub-command ``argv`` names.

    Parameters
    ----------
    argv : sequence of str, optional
        The command line (without the program name; default ``sys.argv[1:]``). Only the
        module of the sub-command it names is imported; every other sub-command appears
        with its help alone.
    """
    argv = sys.argv[1:] if argv is None else argv
    parser = _Parser(
        prog="dob", description="Robust disturbance rejection with disturbance observers."
    )
    parser.add_argument("--version", action="version", version=f"dob {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    chosen = _chosen(argv)
    for name, cmd in COMMANDS.items():
        # argparse %-formats help strings (the texts say "95 % CIs"), not descriptions
        text = cmd.help.replace("%", "%%")
        p = sub.add_parser(name, help=text, description=cmd.help)
        if name == chosen:
            mod = importlib.import_module(cmd.module)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dob`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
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
