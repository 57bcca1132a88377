"""The shared formatters: estimates, numbers against a bar, broken conditions, certificates.

Shared by the certificate's tables (:mod:`train.certify.report`), the bench's report
(:mod:`train.bench.report`, its columns :mod:`train.evaluation.columns`) and ``dob
evaluate``'s certificate line.
"""

from __future__ import annotations

import math

__all__ = [
    "RANGE_DIGITS",
    "VIOLATION_CONDITIONS",
    "breaks_text",
    "broken_conditions",
    "certificate_cells",
    "format_against",
    "format_estimate",
    "format_range",
    "is_finite",
    "verdict_digits",
]

#: The conditions of :func:`train.evaluation.evaluate.robust_metrics`' ``violations``, in
#: the order they are printed.
VIOLATION_CONDITIONS = ("(24b)", "sampled (24b)", "(24c)", "(24d)")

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


def is_finite(x) -> bool:
    """Whether ``x`` is a finite number (``None``, NaN and infinities are not)."""
    return x is not None and isinstance(x, int | float) and math.isfinite(x)


def format_estimate(
    mean: float | None, lo: float | None, hi: float | None, fmt: str = "{:.4f}"
) -> str:
    """``mean [lo, hi]``, or the value alone where the interval has zero width.

    A zero-width interval is the CI of one sample (a deterministic scenario, one episode of
    one seed): printing it as ``[x, x]`` would suggest a spread that was never measured.
    ``None`` or NaN prints ``n/a``.
    """
    if not is_finite(mean):
        return "n/a"
    if not (is_finite(lo) and is_finite(hi)) or lo == hi:
        return fmt.format(mean)
    return f"{fmt.format(mean)} [{fmt.format(lo)}, {fmt.format(hi)}]"


def _episodes_phrase(fraction: float) -> str:
    return "every episode" if fraction >= 1.0 else f"{fraction:.0%} of episodes"


def broken_conditions(robust: dict | None) -> dict[str, float]:
    """The conditions of Table 1 the loop's gain breaks, with the fraction of episodes.

    Read from ``robust["violations"]`` (:func:`train.evaluation.evaluate.robust_metrics`); results
    written before it existed give (24b) and the sampled (24b) from the worst values
    (a gain breaks them at ‖W_u T‖∞ ≥ 1), and an unexplained rest of ``violation_fraction``
    as "(24c) or (24d)". Empty: every condition kept, or no observer gain at all.
    """
    if not robust or robust.get("wu_t") is None:
        return {}
    per = robust.get("violations")
    if per is not None:
        return {c: float(per[c]) for c in VIOLATION_CONDITIONS if per.get(c)}
    frac = float(robust.get("violation_fraction") or 0.0)
    if frac == 0.0:
        return {}
    worst = robust.get("worst") or robust
    out = {}
    for cond, key in (("(24b)", "wu_t"), ("sampled (24b)", "wu_t_sampled")):
        value = worst.get(key, robust.get(key))
        if value is not None and value >= 1.0:
            out[cond] = frac
    return out or {"(24c) or (24d)": frac}


def breaks_text(broken: dict[str, float]) -> str:
    """``breaks (24b) and sampled (24b)``, each with its share of episodes unless all."""
    if not broken:
        return ""
    fractions = set(broken.values())
    names = list(broken)
    joined = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    if fractions == {1.0}:
        return f"breaks {joined}"
    if len(fractions) == 1:
        return f"breaks {joined} on {_episodes_phrase(fractions.pop())}"
    return "breaks " + ", ".join(f"{c} on {_episodes_phrase(f)}" for c, f in broken.items())


def certificate_cells(cert: dict | None) -> str:
    """``disk margin | verdict`` of a certificate's cells (two Markdown cells)."""
    if not cert or cert["status"] in ("not certifiable", "missing"):
        word = "-" if not cert else ("n/a" if cert["status"] == "not certifiable" else "missing")
        return f"- | {word}"
    dm, base = cert["disk_margin"], cert["base_disk_margin"]
    dm_s = "unstable" if dm is None else f"{dm:.2f}"
    base_s = "-" if base is None else f"{base:.2f}"
    verdict = "✓ bars kept" if cert["meets_bars"] else "✗ " + "; ".join(cert["failed"])
    return f"{dm_s} / {base_s} | {verdict}"
