"""Tables of a gain schedule against the reference frequency: Chebyshev interpolation per segment.

A :class:`~dob_env.synthesis.schedule.ReferenceSchedule` gives its gain at a frequency
by an exact computation (the internal model at that frequency, its augmented system, the
map from the observer polynomial to the gain), and the loop discretizes that gain with a
matrix exponential: together several hundred microseconds, paid at every autoreset,
because the reference frequency is drawn anew each episode. Between two grid points of
the schedule the pole coordinates are linear in the frequency, so the gain and the
discretized observer are analytic functions of it there (rational in
:math:`\\omega` and exponentials of matrices affine in it). :class:`ChebyshevTable`
samples such a function once on the Chebyshev points of each segment and evaluates it by
the barycentric formula, which is numerically stable on these points (Higham, *The
numerical stability of barycentric Lagrange interpolation*, IMA J. Numer. Anal. 24, 2004)
and converges geometrically for analytic functions (Trefethen, *Approximation Theory and
Approximation Practice*, ch. 8). Each segment is built when a point in it is first asked for
(an evaluation that draws its references from part of the band pays for that part only),
and its error is estimated then, from the decay of its Chebyshev coefficients: a segment
whose estimate exceeds the tolerance is refused; :func:`dob_env.synthesis.schedule.verify_schedule` checks the
schedule's constraints on what the table gives, and compares it with the exact path.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable

import numpy as np

from dob_env.errors import ConfigError, NonFiniteError, check_finite, check_int

__all__ = ["TABLE_DEGREE", "TABLE_TOLERANCE", "ChebyshevTable"]

#: Polynomial degree per segment. On the shipped schedules (segments of 0.125 Hz) the gain's
#: interpolation error against the exact path is 4e-8 of each entry's largest magnitude at
#: degree 8, 6e-12 at 12 and 2e-13 at 16 (the exact path's own rounding); 12 keeps three
#: orders of magnitude below the tolerance at 13 exact evaluations per segment.
TABLE_DEGREE = 12
#: Largest accepted error estimate of a table, relative to each entry's largest magnitude.
TABLE_TOLERANCE = 1e-9


class ChebyshevTable:
    """A vector-valued function of one variable, tabulated per segment on Chebyshev points.

    Parameters
    ----------
    breaks : sequence of float
        Increasing segment ends; the function may have kinks there, never inside.
    degree : int
        Polynomial degree per segment (``degree + 1`` samples each).
    tolerance : float
        Largest accepted error estimate of a segment, relative to each entry's largest
        magnitude on it.

    Notes
    -----
    The table holds numbers only. The exact function ``fn(x) -> 1-D array`` is passed to
    each call and evaluated at the nodes of a segment the first time a point of it is
    asked for; a built segment never changes, so the values do not depend on the order of
    the calls, and the table pickles without the function.

    A segment's error estimate is the larger of its last two Chebyshev coefficients'
    magnitudes relative to the entry's scale (its largest magnitude at the nodes): for a
    function analytic on the segment the coefficients decay geometrically and the
    interpolation error is of the order of the first neglected one, hence below these.
    """

    def __init__(
        self, breaks, *, degree: int = TABLE_DEGREE, tolerance: float = TABLE_TOLERANCE
    ) -> None:
        b = check_finite("table.breaks", breaks).ravel()
        if b.size < 2 or np.any(np.diff(b) <= 0):
            raise ConfigError("table.breaks", "expected at least two increasing segment ends")
        p = check_int("table.degree", degree, 2)
        k = np.arange(p + 1)
        t = -np.cos(np.pi * k / p)  # increasing on [-1, 1], ends included
        t[0], t[-1] = -1.0, 1.0
        if p % 2 == 0:
            t[p // 2] = 0.0
        lo, hi = b[:-1, None], b[1:, None]
        nodes = 0.5 * (lo + hi) + 0.5 * (hi - lo) * t
        nodes[:, 0], nodes[:, -1] = b[:-1], b[1:]  # the breaks themselves, bit for bit
        w = (-1.0) ** k
        w[0] *= 0.5
        w[-1] *= 0.5
        half = np.ones(p + 1)
        half[0] = half[-1] = 0.5
        j = np.arange(p + 1)
        # values at the points -cos(pi k / p), reversed, to Chebyshev coefficients: a DCT-I
        self._dct = np.cos(np.pi * np.outer(j, j) / p) * half[None, :] * (2.0 / p)
        self.breaks = b
        self.degree = p
        self.tolerance = float(tolerance)
        self.nodes = nodes
        self._weights = w
        self._break_list = b.tolist()
        n = b.size - 1
        self._values: list[np.ndarray | None] = [None] * n
        self._scale: list[np.ndarray | None] = [None] * n
        self._estimate: list[float | None] = [None] * n

    @property
    def segments(self) -> int:
        """Number of segments."""
        return self.breaks.size - 1

    @property
    def built(self) -> list[int]:
        """The segments built so far."""
        return [s for s, v in enumerate(self._values) if v is not None]

    @property
    def error_estimate(self) -> float:
        """The largest error estimate of the built segments (0 before any)."""
        return max((e for e in self._estimate if e is not None), default=0.0)

    def segment_of(self, x: float) -> int:
        """The segment holding ``x`` (the last one for its upper end).

        Raises
        ------
        ConfigError
            If ``x`` lies outside ``[breaks[0], breaks[-1]]``.
        NonFiniteError
            If ``x`` is not finite.
        """
        b = self._break_list
        x = float(x)
        if not b[0] <= x <= b[-1]:  # also NaN
            check_finite("table.x", x)
            raise ConfigError("table.x", f"{x:g} lies outside the table's [{b[0]:g}, {b[-1]:g}]")
        return min(bisect.bisect_right(b, x) - 1, len(b) - 2)

    def scale_at(self, x: float, fn: Callable[[float], np.ndarray]) -> np.ndarray:
        """Each entry's largest magnitude at the nodes of ``x``'s segment (built if needed)."""
        s = self.segment_of(x)
        self._build(s, fn)
        return self._scale[s]

    def build_all(self, fn: Callable[[float], np.ndarray]) -> ChebyshevTable:
        """Build every segment now; returns the table."""
        for s in range(self.segments):
            self._build(s, fn)
        return self

    def _build(self, s: int, fn: Callable[[float], np.ndarray]) -> None:
        if self._values[s] is not None:
            return
        values = np.array([np.asarray(fn(float(x)), dtype=float) for x in self.nodes[s]])
        if values.ndim != 2 or not np.all(np.isfinite(values)):
            raise NonFiniteError("table", "the tabulated function is not finite at a node")
        scale = np.max(np.abs(values), axis=0)
        scale = np.where(scale > 0, scale, 1.0)
        c = self._dct @ values[::-1]
        c[0] *= 0.5
        c[-1] *= 0.5
        est = float(np.max(np.abs(c[-2:]) / scale))
        if not est <= self.tolerance:
            lo, hi = self.breaks[s], self.breaks[s + 1]
            raise ConfigError(
                "table",
                f"error estimate {est:.3g} on [{lo:g}, {hi:g}] exceeds the tolerance "
                f"{self.tolerance:.3g} at degree {self.degree}: the function is not smooth "
                "enough between its breaks",
            )
        values.setflags(write=False)
        self._values[s], self._scale[s], self._estimate[s] = values, scale, est

    def __call__(self, x: float, fn: Callable[[float], np.ndarray]) -> np.ndarray:
        """The interpolated vector at ``x`` (a new array); ``fn`` builds its segment if needed.

        The barycentric formula on the segment's nodes; at a node the stored value itself
        (so the table is exact at the breaks, the schedule's grid).
        """
        s = self.segment_of(x)
        self._build(s, fn)
        values = self._values[s]
        d = float(x) - self.nodes[s]
        hit = np.flatnonzero(d == 0.0)
        if hit.size:
            return values[hit[0]].copy()
        c = self._weights / d
        return (c @ values) / c.sum()
