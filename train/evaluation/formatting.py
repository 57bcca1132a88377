"""Numbers printed against a bar: as many decimals as the verdict needs to be seen.

Shared by the certificate's tables (:mod:`train.certify.report`), the bench's report
(:mod:`train.bench.report`) and ``dob evaluate``'s certificate line.
"""

from __future__ import annotations

__all__ = ["RANGE_DIGITS", "format_against", "format_range", "verdict_digits"]

#: Decimals of :func:`format_range` (at least; more where a bar needs them).
RANGE_DIGITS = 2


def format_range(r, bars=None) -> str:
    """``[lo, hi]`` of a stable range, or ``"unstable"`` where either end is missing.

    Parameters
    ----------
    r : sequence of two floats (or None)
    bars : sequence of two floats, optional
        The range ``r`` is judged against (the K_N set): as many decimals as it takes
        for every end that differs from its bar to print differently from it, so that a
        verdict such as "K_N set not inside the stable range" is visible in the numbers
        (``[0.25138, ...]`` against a set from 0.25, not ``[0.25, ...]``).
    """
    if not r or r[0] is None or r[1] is None:
        return "unstable"
    pairs = [(r[0], None), (r[1], None)]
    if bars is not None and len(bars) == 2 and None not in bars:
        pairs = list(zip(r, bars, strict=True))
    digits = max(verdict_digits(x, b) for x, b in pairs)
    return f"[{r[0]:.{digits}f}, {r[1]:.{digits}f}]"


def verdict_digits(x: float, bar: float | None, digits: int = RANGE_DIGITS) -> int:
    """Decimals (at least ``digits``) that print ``x`` differently from ``bar`` if it differs.

    So that a verdict against a bar is visible in the printed number: a ratio of 0.7996
    below a bar of 0.8 prints as 0.7996, not 0.80.
    """
    if bar is None:
        return digits
    x, bar = float(x), float(bar)
    while digits < 15 and x != bar and f"{x:.{digits}f}" == f"{bar:.{digits}f}":
        digits += 1
    return digits


def format_against(x: float | None, bar: float, digits: int = RANGE_DIGITS) -> str:
    """``x`` with the decimals of :func:`verdict_digits` (``"n/a"`` for ``None``)."""
    if x is None:
        return "n/a"
    return f"{x:.{verdict_digits(x, bar, digits)}f}"
