"""Plain data: what JSON and YAML take, from dataclasses, NumPy values and tuples.

:func:`to_plain` is the one converter of the project's written files (designs, agent
configs, gain agents, the bench's journal, trajectories' scenarios); :func:`finite_or_none`
is how a number that may be NaN or infinite enters JSON, which has neither (``null``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["finite_or_none", "to_plain"]


def finite_or_none(value: Any) -> Any:
    """``value`` as a float, or ``None`` when it is NaN or infinite (JSON has no NaN).

    ``None``, booleans and integers pass unchanged (NumPy ones as Python ones), so a
    mapping of mixed metrics can go through it whole; anything else that is a real number
    becomes a ``float``.
    """
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    out = float(value)
    return out if math.isfinite(out) else None


def to_plain(value: Any, *, non_finite_as_none: bool = False) -> Any:
    """``value`` as plain Python data, recursively: what ``json`` and ``yaml.safe_dump`` take.

    A dataclass becomes its fields' mapping, a mapping a ``dict`` with ``str`` keys, a
    list, tuple or array a ``list``, a NumPy scalar its Python value; anything else is
    returned as it is. With ``non_finite_as_none``, a NaN or infinite float becomes
    ``None`` (for JSON).
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    if isinstance(value, Mapping):
        return {
            str(k): to_plain(v, non_finite_as_none=non_finite_as_none) for k, v in value.items()
        }
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [to_plain(v, non_finite_as_none=non_finite_as_none) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if non_finite_as_none and isinstance(value, float) and not math.isfinite(value):
        return None
    return value
