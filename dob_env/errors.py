"""Exception types of dob-env."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

__all__ = [
    "AssumptionError",
    "ConfigError",
    "DobEnvError",
    "NonFiniteError",
    "check_finite",
    "check_in_range",
    "check_positive",
    "check_real",
    "format_bytes",
    "reject_unknown_keys",
]


class DobEnvError(ValueError):
    """Base class of every input error raised by dob-env.

    Parameters
    ----------
    field : str
        Dotted name of the offending field or argument, e.g. ``"plant.m"``.
    message : str
        What is wrong with it.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


class ConfigError(DobEnvError):
    """A parameter, argument or configuration value is invalid."""


class AssumptionError(DobEnvError):
    """A standing assumption of the paper ((A1)-(A4), Theorem 1) is violated.

    ``field`` holds the assumption's label, e.g. ``"(A3)"``.
    """


class NonFiniteError(DobEnvError):
    """A value that must be finite is NaN or infinite."""


def check_finite(field: str, value) -> np.ndarray:
    """Return ``value`` as a float array, raising :class:`NonFiniteError` on NaN/inf."""
    if type(value) is float:  # the common case, without the array reductions
        if math.isfinite(value):
            return np.array(value)
        raise NonFiniteError(field, f"must be finite, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError as exc:
        raise NonFiniteError(field, f"must be finite, got {value!r}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"expected a real number or array, got {value!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(field, f"must be finite, got {value!r}")
    return arr


def check_real(field: str, value) -> float:
    """Return ``value`` as a finite float; a boolean is refused (``True`` is no number here)."""
    if type(value) is float and math.isfinite(value):
        return value
    if isinstance(value, bool):
        raise ConfigError(field, f"expected a real number, got {value!r}")
    return float(check_finite(field, value))


def _scalar(field: str, value) -> float:
    if isinstance(value, bool | np.bool_):
        raise ConfigError(field, f"expected a real number, got the boolean {value!r}")
    try:
        out = float(value)
    except OverflowError as exc:
        raise NonFiniteError(field, f"must be finite, got {value!r}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"expected a real number, got {value!r}") from exc
    if not math.isfinite(out):
        raise NonFiniteError(field, f"must be finite, got {value!r}")
    return out


def check_positive(field: str, value, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, raising unless it is finite and > 0 (>= 0 if allowed)."""
    out = _scalar(field, value)
    if out < 0 or (out == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(field, f"must be {bound}, got {out!r}")
    return out


def check_in_range(field: str, value, low: float, high: float) -> float:
    """Return ``value`` as a float, raising unless ``low <= value <= high``."""
    out = _scalar(field, value)
    if not low <= out <= high:
        raise ConfigError(field, f"must lie in [{low}, {high}], got {out!r}")
    return out


def reject_unknown_keys(section: str, given: Iterable[str], allowed: Iterable[str]) -> None:
    """Raise :class:`ConfigError` naming the first key of ``given`` not in ``allowed``."""
    allowed = set(allowed)
    for key in given:
        if key not in allowed:
            name = f"{section}.{key}" if section else str(key)
            raise ConfigError(name, f"unknown key; allowed keys are {sorted(allowed)}")


def format_bytes(n: float) -> str:
    """``n`` bytes as a short binary-prefixed size, e.g. ``"7.11 PiB"`` (for error messages)."""
    units = ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB")
    n = float(n)
    i = 0
    while abs(n) >= 1024.0 and i < len(units) - 1:
        n /= 1024.0
        i += 1
    return f"{n:.0f} B" if i == 0 else f"{n:.3g} {units[i]}"
