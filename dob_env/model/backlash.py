"""Backlash (play) operator N(.) of Fig. 4 and its bound n_v, eqs. (26)-(28)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dob_env.errors import ConfigError, check_finite, check_in_range, check_positive

__all__ = ["Backlash", "backlash_step"]


@dataclass(frozen=True)
class Backlash:
    """Backlash with dead-band edges ``delta1 >= delta2`` and branch slopes.

    The output follows the right branch :math:`m_1 (v - \\Delta_1)` while ``v`` pushes it
    up, the left branch :math:`m_2 (v - \\Delta_2)` while ``v`` pulls it down, and holds
    its value in between (the dead band of width :math:`\\Delta_1 - \\Delta_2`).

    Parameters
    ----------
    delta1 : float
        Right edge :math:`\\Delta_1` (input at which the up-going branch meets zero).
    delta2 : float
        Left edge :math:`\\Delta_2 \\le \\Delta_1`.
    slope_up : float
        Slope :math:`m_1 > 0` of the up-going (right) branch.
    slope_down : float or None
        Slope :math:`m_2 > 0` of the down-going (left) branch; ``None`` means ``slope_up``.

    Notes
    -----
    Discrete-time play operator: :math:`N_k = \\mathrm{clip}(N_{k-1}, \\ell(v_k), h(v_k))`
    with :math:`\\ell, h` the lower and upper of the two branches at :math:`v_k`. With
    unequal slopes the branches cross at one input; beyond it the dead band closes and the
    output is pinned between them. Case II of §5.2 is ``Backlash(0.15, -0.15, 0.75)``.
    """

    delta1: float
    delta2: float
    slope_up: float = 1.0
    slope_down: float | None = None

    def __post_init__(self) -> None:
        d1 = check_in_range("backlash.delta1", self.delta1, -math.inf, math.inf)
        d2 = check_in_range("backlash.delta2", self.delta2, -math.inf, math.inf)
        if d1 < d2:
            raise ConfigError("backlash.delta1", f"must be >= delta2 ({d2}), got {d1}")
        m1 = check_positive("backlash.slope_up", self.slope_up)
        m2 = (
            m1
            if self.slope_down is None
            else check_positive("backlash.slope_down", self.slope_down)
        )
        object.__setattr__(self, "delta1", d1)
        object.__setattr__(self, "delta2", d2)
        object.__setattr__(self, "slope_up", m1)
        object.__setattr__(self, "slope_down", m2)

    @property
    def width(self) -> float:
        """Dead-band width :math:`\\Delta_1 - \\Delta_2`."""
        return self.delta1 - self.delta2

    def initial_output(self) -> float:
        """Output at rest for ``v = 0``: zero if zero lies in the dead band, else the nearest branch."""
        return float(
            backlash_step(0.0, 0.0, self.delta1, self.delta2, self.slope_up, self.slope_down)
        )

    def __call__(self, v, state):
        """Advance the operator one sample: return the new output (which is also the new state)."""
        return backlash_step(v, state, self.delta1, self.delta2, self.slope_up, self.slope_down)

    def trace(self, v_seq) -> np.ndarray:
        """Output sequence for an input sequence, starting at rest."""
        v_seq = check_finite("v", v_seq)
        out = np.empty_like(v_seq)
        state = self.initial_output()
        for i, v in enumerate(v_seq):
            state = self(v, state)
            out[i] = state
        return out

    def eta_bound(self, K_N: float, v_max: float | None = None) -> float:
        """Bound :math:`n_v` on :math:`\\eta = N(v) - K_N v` of (26)-(27).

        Parameters
        ----------
        K_N : float
            Slope of the linear part in (26).
        v_max : float, optional
            Bound on :math:`|v|`. Needed when a branch slope differs from ``K_N``,
            because :math:`\\eta` then grows without bound with :math:`|v|`.

        Returns
        -------
        float
            The smallest :math:`n_v` with :math:`K_N v - n_v \\le N(v) \\le K_N v + n_v`
            (``inf`` if unbounded and ``v_max`` is not given).
        """
        K_N = check_positive("K_N", K_N)
        equal = np.isclose(self.slope_up, K_N) and np.isclose(self.slope_down, K_N)
        if v_max is None:
            if not equal:
                return float("inf")
            v_grid = np.array([0.0])
        else:
            v_max = check_positive("v_max", v_max)
            v_grid = np.array([-v_max, v_max])
        # Extremes of a piecewise-linear function over [-v_max, v_max] are at the ends.
        lo = np.minimum(
            self.slope_up * (v_grid - self.delta1), self.slope_down * (v_grid - self.delta2)
        )
        hi = np.maximum(
            self.slope_up * (v_grid - self.delta1), self.slope_down * (v_grid - self.delta2)
        )
        return float(np.max(np.maximum(hi - K_N * v_grid, K_N * v_grid - lo)))


def backlash_step(v, state, delta1, delta2, slope_up, slope_down):
    """One sample of the play operator, vectorized (the single implementation).

    Parameters
    ----------
    v : float or ndarray
        Input :math:`v_k`.
    state : float or ndarray
        Previous output :math:`N_{k-1}`.
    delta1, delta2, slope_up, slope_down : float or ndarray
        Edges and slopes as in :class:`Backlash`.

    Returns
    -------
    float or ndarray
        :math:`N_k`.
    """
    right = slope_up * (v - delta1)
    left = slope_down * (v - delta2)
    lower = np.minimum(right, left)
    upper = np.maximum(right, left)
    return np.minimum(np.maximum(state, lower), upper)
