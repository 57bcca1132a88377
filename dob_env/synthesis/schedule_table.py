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
Approximation Practice*, ch. 8). Its error is estimated when it is built, from the decay
of each segment's Chebyshev coefficients, and the table is refused if the estimate
exceeds its tolerance; :func:`dob_env.synthesis.schedule.verify_schedule` checks the
schedule's constraints on what the table gives, and compares it with the exact path.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import InitVar, dataclass, field

import numpy as np

from dob_env.errors import ConfigError, NonFiniteError, check_finite

__all__ = ["TABLE_DEGREE", "TABLE_TOLERANCE", "ChebyshevTable"]

#: Polynomial degree per segment. On the shipped schedules (segments of 0.125 Hz) the gain's
#: interpolation error against the exact path is 4e-8 of each entry's largest magnitude at
#: degree 8, 6e-12 at 12 and 2e-13 at 16 (the exact path's own rounding); 16 is the default.
TABLE_DEGREE = 16
#: Largest accepted error estimate of a table, relative to each entry's largest magnitude.
TABLE_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class ChebyshevTable:
    """A vector-valued function of one variable, tabulated per segment on Chebyshev points.

    Parameters
    ----------
    breaks : sequence of float
        Increasing segment ends; the function may have kinks there, never inside.
    fn : callable
        ``fn(x) -> 1-D array`` (one length for every ``x``), the exact function; called at
        the nodes when the table is built, not kept (the table pickles without it).
    degree : int
        Polynomial degree per segment (``degree + 1`` samples each).
    tolerance : float
        Largest accepted error estimate, relative to each entry's largest magnitude.

    Attributes
    ----------
    nodes : ndarray, shape (segments, degree + 1)
        The Chebyshev points of the second kind of each segment, increasing.
    values : ndarray, shape (segments, degree + 1, size)
        ``fn`` at the nodes.
    error_estimate : float
        The largest, over segments and entries, of the last two Chebyshev coefficients'
        magnitude relative to the entry's scale: for a function analytic on the segment the
        coefficients decay geometrically, and the interpolation error is of the order of
        the first neglected one, hence below these.

    Raises
    ------
    ConfigError
        If ``breaks`` are not increasing, or ``error_estimate`` exceeds ``tolerance`` (the
        function is not smooth enough on a segment for this degree).
    NonFiniteError
        If ``fn`` gives a non-finite value.
    """

    breaks: np.ndarray
    fn: InitVar[Callable[[float], np.ndarray]]
    degree: int = TABLE_DEGREE
    tolerance: float = TABLE_TOLERANCE
    nodes: np.ndarray = field(init=False, repr=False)
    values: np.ndarray = field(init=False, repr=False)
    scale: np.ndarray = field(init=False, repr=False)
    error_estimate: float = field(init=False)
    _weights: np.ndarray = field(init=False, repr=False)
    _break_list: list = field(init=False, repr=False)

    def __post_init__(self, fn: Callable[[float], np.ndarray]) -> None:
        b = check_finite("table.breaks", self.breaks).ravel()
        if b.size < 2 or np.any(np.diff(b) <= 0):
            raise ConfigError("table.breaks", "expected at least two increasing segment ends")
        p = int(self.degree)
        if p < 2:
            raise ConfigError("table.degree", f"expected an integer >= 2, got {self.degree!r}")
        k = np.arange(p + 1)
        t = -np.cos(np.pi * k / p)  # increasing on [-1, 1], ends included
        t[0], t[-1] = -1.0, 1.0
        if p % 2 == 0:
            t[p // 2] = 0.0
        lo, hi = b[:-1, None], b[1:, None]
        nodes = 0.5 * (lo + hi) + 0.5 * (hi - lo) * t
        nodes[:, 0], nodes[:, -1] = b[:-1], b[1:]  # the breaks themselves, bit for bit
        values = np.array(
            [[np.asarray(fn(float(x)), dtype=float) for x in row] for row in nodes]
        )
        if not np.all(np.isfinite(values)):
            raise NonFiniteError("table", "the tabulated function is not finite at a node")
        w = (-1.0) ** k
        w[0] *= 0.5
        w[-1] *= 0.5
        scale = np.max(np.abs(values), axis=(0, 1))
        scale = np.where(scale > 0, scale, 1.0)
        # Chebyshev coefficients of each segment (values at -cos(pi k / p), reversed to the
        # points cos(pi k / p)): a DCT-I, written as a matrix product (p + 1 <= ~33)
        j = np.arange(p + 1)
        half = np.ones(p + 1)
        half[0] = half[-1] = 0.5
        T = np.cos(np.pi * np.outer(j, j) / p) * half[None, :] * (2.0 / p)
        c = np.einsum("jk,skm->sjm", T, values[:, ::-1])
        c[:, 0] *= 0.5
        c[:, -1] *= 0.5
        est = float(np.max(np.abs(c[:, -2:]) / scale))
        object.__setattr__(self, "breaks", b)
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "error_estimate", est)
        object.__setattr__(self, "_weights", w)
        object.__setattr__(self, "_break_list", b.tolist())
        if not est <= self.tolerance:
            raise ConfigError(
                "table",
                f"error estimate {est:.3g} exceeds the tolerance {self.tolerance:.3g} at degree "
                f"{p}: the function is not smooth enough between its breaks",
            )

    @property
    def size(self) -> int:
        """Length of the tabulated vector."""
        return self.values.shape[-1]

    def __call__(self, x: float) -> np.ndarray:
        """The interpolated vector at ``x`` (inside ``[breaks[0], breaks[-1]]``), a new array.

        The scalar path of :meth:`many` (the same formula; the sums may round differently),
        without its batch overhead: an autoreset reads one frequency.
        """
        x = float(x)
        b = self._break_list
        if not b[0] <= x <= b[-1]:  # also refuses NaN
            return self.many(np.array([x]))[0]  # raises, naming the range
        s = min(bisect.bisect_right(b, x) - 1, len(b) - 2)
        d = x - self.nodes[s]
        hit = np.flatnonzero(d == 0.0)
        if hit.size:
            return self.values[s, hit[0]].copy()
        c = self._weights / d
        return (c @ self.values[s]) / c.sum()

    def many(self, x: Sequence[float] | np.ndarray) -> np.ndarray:
        """The interpolated vectors at every ``x``, shape ``(len(x), size)`` (one batch).

        At a node the stored value itself (so the table is exact at the schedule's grid).

        Raises
        ------
        ConfigError
            If an ``x`` lies outside the table's range.
        """
        x = check_finite("table.x", x).ravel()
        b = self.breaks
        if x.size and (x.min() < b[0] or x.max() > b[-1]):
            bad = x[(x < b[0]) | (x > b[-1])][0]
            raise ConfigError("table.x", f"{bad:g} lies outside the table's [{b[0]:g}, {b[-1]:g}]")
        s = np.clip(np.searchsorted(b, x, side="right") - 1, 0, b.size - 2)
        d = x[:, None] - self.nodes[s]  # (m, p + 1)
        hit = d == 0.0
        d[hit] = 1.0
        c = self._weights / d
        out = np.einsum("mk,mkn->mn", c, self.values[s]) / c.sum(axis=1, keepdims=True)
        rows, cols = np.nonzero(hit)
        out[rows] = self.values[s[rows], cols]
        return out
