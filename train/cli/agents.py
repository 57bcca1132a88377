"""``dob agents``: list the registered agents, one line each."""

from __future__ import annotations

import argparse

from agents.registry import describe_agents

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``dob agents`` takes no arguments."""


def run(args: argparse.Namespace) -> int:
    """Print ``name  kind  description`` for every agent (kind: classical, learned or gain)."""
    rows = describe_agents()
    width = max(len(r[0]) for r in rows)
    kinds = max(len(r[1]) for r in rows)
    for name, kind, text in rows:
        print(f"{name:<{width}}  {kind:<{kinds}}  {text}")
    return 0
