"""argparse types shared by the ``dob`` sub-commands (a bad value is a one-line usage error)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from agents.config import MAX_SEED

__all__ = ["AGENT_HELP", "MAX_SEED", "int_at_least", "positive_int", "seconds", "seed_int"]

#: ``--help`` of every command's ``--agent``: the forms ``agents.registry.load_agent`` takes.
AGENT_HELP = (
    "registered name (dob agents), run folder, package.module:attribute (a controller "
    "of your own, with --trust) or an .onnx policy (or a folder of seed_<k>.onnx)"
)


def int_at_least(low: int, high: int | None = None, why: str = "") -> Callable[[str], int]:
    """An integer ``>= low`` (and ``<= high``); ``1e6``-style literals when they are whole.

    ``why`` (a bound's reason) ends the message of a value above ``high``.
    """

    def parse(text: str) -> int:
        try:
            value = float(text) if "e" in text.lower() else int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}")
        value = int(value)
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        if high is not None and value > high:
            reason = f" ({why})" if why else ""
            raise argparse.ArgumentTypeError(
                f"expected an integer in [{low}, {high}], got {text!r}{reason}"
            )
        return value

    parse.__name__ = f"integer >= {low}" if high is None else f"integer in [{low}, {high}]"
    return parse


#: An integer >= 0 (steps, counts).
positive_int = int_at_least(0)
#: A seed: an integer in ``[0, MAX_SEED]`` (``--seed`` of every command).
seed_int = int_at_least(0, MAX_SEED, "numpy's np.random.seed takes no larger seed")
seed_int.__name__ = "seed"


def seconds(*, allow_zero: bool = True) -> Callable[[str], float]:
    """A finite duration in seconds, ``>= 0`` (or ``> 0`` with ``allow_zero=False``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
        ok = value >= 0 if allow_zero else value > 0
        if not (ok and math.isfinite(value)):
            bound = ">= 0" if allow_zero else "> 0"
            raise argparse.ArgumentTypeError(f"expected finite seconds {bound}, got {text!r}")
        return value

    parse.__name__ = "seconds"
    return parse
