"""Exception types of dob-env."""

from __future__ import annotations

import contextlib
import math
import reprlib
from collections.abc import Iterable, Iterator

import numpy as np

__all__ = [
    "AssumptionError",
    "ConfigError",
    "DobEnvError",
    "NonFiniteError",
    "check_finite",
    "check_in_range",
    "check_int",
    "check_positive",
    "check_real",
    "format_bytes",
    "is_integer",
    "is_number",
    "reject_unknown_keys",
    "relocate",
    "relocated",
    "short_repr",
]

#: Longest rendering of a value in an error message (:func:`short_repr`): messages are one
#: short line, never a dump of an array.
MAX_VALUE_CHARS = 60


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

    def __reduce__(self):
        # pickled with its two arguments, so an error raised in a worker process
        # (``dob bench --jobs``) arrives whole in the main one
        return type(self), (self.field, self.message)


class ConfigError(DobEnvError):
    """A parameter, argument or configuration value is invalid."""


class AssumptionError(DobEnvError):
    """A standing assumption of the paper ((A1)-(A4), Theorem 1) is violated.

    ``field`` holds the assumption's label, e.g. ``"(A3)"``.
    """


class NonFiniteError(DobEnvError):
    """A value that must be finite is NaN or infinite."""


def short_repr(value, limit: int = MAX_VALUE_CHARS) -> str:
    """``repr(value)`` cut to at most ``limit`` characters (long lists end in ``...``)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**limit:
        digits = int(abs(value).bit_length() * math.log10(2)) + 1  # str() refuses 4300+
        return f"an integer of about {digits} digits"
    r = reprlib.Repr()
    r.maxlist = r.maxtuple = r.maxdict = r.maxset = 4
    r.maxlevel = 2
    r.maxstring = r.maxother = limit
    text = r.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _index(idx) -> str:
    return "".join(f"[{int(i)}]" for i in idx)


def _first_unreadable(value, path: tuple = ()) -> tuple[tuple, object, str] | None:
    """Where ``value`` stops being a regular array of numbers: ``(index, entry, why)``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        lengths = {}
        for i, v in enumerate(value):
            bad = _first_unreadable(v, (*path, i))
            if bad is not None:
                return bad
            lengths[i] = len(v) if isinstance(v, list | tuple | np.ndarray) else None
        if len(set(lengths.values())) > 1:
            first = lengths[0]
            for i, n in lengths.items():
                if n != first:
                    what = "a number" if n is None else f"{n} entries"
                    want = "a number" if first is None else f"{first} entries"
                    return (*path, i), value[i], f"has {what} where entry [0] has {want}"
        return None
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.number):
        return path, value, "is not a number"
    return None


def check_finite(field: str, value) -> np.ndarray:
    """Return ``value`` as a float array, raising :class:`NonFiniteError` on NaN/inf.

    The message names the first offending entry by its index (``[3][2]``), never the
    whole array.
    """
    if type(value) is float:  # the common case, without the array reductions
        if math.isfinite(value):
            return np.array(value)
        raise NonFiniteError(field, f"must be finite, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError as exc:
        raise NonFiniteError(field, f"must be finite, got {short_repr(value)}") from exc
    except (TypeError, ValueError) as exc:
        bad = _first_unreadable(value)
        if bad is None or not bad[0]:
            msg = f"expected a real number or array, got {short_repr(value)}"
        else:
            idx, entry, why = bad
            msg = f"expected a real number or array; entry {_index(idx)} {why}"
            if why == "is not a number":
                msg += f" ({short_repr(entry)})"
        raise ConfigError(field, msg) from exc
    if not np.all(np.isfinite(arr)):
        if arr.ndim == 0:
            raise NonFiniteError(field, f"must be finite, got {float(arr)!r}")
        idx = tuple(np.argwhere(~np.isfinite(arr))[0])
        raise NonFiniteError(
            field, f"must be finite, got {float(arr[idx])!r} at {_index(idx)} (shape {arr.shape})"
        )
    return arr


def check_real(field: str, value) -> float:
    """Return ``value`` as a finite float; a boolean is refused (``True`` is no number here)."""
    if type(value) is float and math.isfinite(value):
        return value
    if isinstance(value, bool):
        raise ConfigError(field, f"expected a real number, got {short_repr(value)}")
    return float(check_finite(field, value))


def _scalar(field: str, value) -> float:
    if isinstance(value, bool | np.bool_):
        raise ConfigError(field, f"expected a real number, got the boolean {short_repr(value)}")
    try:
        out = float(value)
    except OverflowError as exc:
        raise NonFiniteError(field, f"must be finite, got {short_repr(value)}") from exc
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"expected a real number, got {short_repr(value)}") from exc
    if not math.isfinite(out):
        raise NonFiniteError(field, f"must be finite, got {short_repr(value)}")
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


def _span(lo: int | None, hi: int | None) -> str:
    if lo is not None and hi is not None:
        return f" in [{lo}, {hi}]"
    if lo is not None:
        return f" >= {lo}"
    return "" if hi is None else f" <= {hi}"


def is_integer(value) -> bool:
    """Whether ``value`` is a Python or NumPy integer (a boolean is not)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def is_number(value) -> bool:
    """Whether ``value`` is a JSON number as :func:`json.loads` returns one: a Python
    ``int`` or ``float`` (NaN and infinities included; a boolean is not).
    """
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_int(
    field: str,
    value,
    lo: int | None = None,
    hi: int | None = None,
    *,
    whole_floats: bool = False,
) -> int:
    """Return ``value`` as an ``int``, raising :class:`ConfigError` unless it is an integer
    in ``[lo, hi]`` (either bound may be ``None``: none).

    A Python or NumPy integer counts; a boolean does not (``True`` is no count here), nor
    does a float, unless ``whole_floats`` allows one with an integer value (YAML and the
    RL Zoo write ``1e6``). The message names the bound that fails: ``expected an integer
    >= 1, got 0``.
    """
    if whole_floats and isinstance(value, float | np.floating) and float(value).is_integer():
        value = int(value)
    if not is_integer(value):
        raise ConfigError(field, f"expected an integer{_span(lo, hi)}, got {short_repr(value)}")
    out = int(value)
    if lo is not None and out < lo:
        raise ConfigError(field, f"expected an integer >= {lo}, got {short_repr(out)}")
    if hi is not None and out > hi:
        raise ConfigError(field, f"expected an integer <= {hi}, got {short_repr(out)}")
    return out


def relocate(exc: DobEnvError, section: str, own: str = "", fields=None) -> DobEnvError | None:
    """``exc`` renamed to its place ``section`` in a larger config, or ``None`` to keep it.

    A component names its errors after its own section (``Chirp`` says ``chirp.f0_hz``)
    or bare (``freq_hz``); the code that builds it at ``section`` (``reference.chirp``)
    knows where it sits. A :class:`ConfigError` or :class:`NonFiniteError` whose field is
    ``own`` or starts with ``own.`` or ``own[`` becomes ``section`` plus the rest; a bare
    field (no dot or index; when ``fields`` is given, one of them) is put under
    ``section``. Any other field (one already under ``section``, another section's, an
    assumption label such as ``(A3)``) is kept.

    Parameters
    ----------
    exc : DobEnvError
        The error raised while building the component.
    section : str
        Dotted place of the component, e.g. ``"disturbance.chirp"``.
    own : str
        The name the component gives itself (default: the last part of ``section``,
        without an index).
    fields : collection of str, optional
        The component's own field names (default: any bare name counts as one).
    """
    if not isinstance(exc, ConfigError | NonFiniteError) or not section:
        return None
    own = own or section.rsplit(".", 1)[-1].split("[", 1)[0]
    field = exc.field
    if field == section or field.startswith((f"{section}.", f"{section}[")):
        return None
    if field == own or field.startswith((f"{own}.", f"{own}[")):
        new = section + field[len(own) :]
    elif "." not in field and "[" not in field and (fields is None or field in fields):
        new = f"{section}.{field}"
    else:
        return None
    out = type(exc)(new, exc.message)
    out.__cause__ = exc
    return out


@contextlib.contextmanager
def relocated(section: str, own: str = "", fields=None) -> Iterator[None]:
    """Re-raise the field errors of a block at ``section`` (see :func:`relocate`)."""
    try:
        yield
    except (ConfigError, NonFiniteError) as exc:
        new = relocate(exc, section, own, fields)
        if new is None:
            raise
        raise new from exc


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
