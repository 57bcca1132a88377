"""argparse types shared by the ``dob`` sub-commands (a bad value is a one-line usage error)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = ["int_at_least", "positive_int", "seconds"]


def int_at_least(low: int) -> Callable[[str], int]:
    """An integer ``>= low``; ``1e6``-style literals are accepted when they are whole."""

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
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


#: An integer >= 0 (steps, seeds, counts).
positive_int = int_at_least(0)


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
