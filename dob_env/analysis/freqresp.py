"""Closed-form frequency responses of the DOB loop in terms of the observer polynomial.

The synthesis (24)/(38) needs ``1 - Q`` and ``T`` on frequency grids, with gradients, for
thousands of candidate gains. This module gets them without forming ``Ã - L C̃`` at all:

.. math::
    1 - Q(s, L) = \\frac{\\Delta_w(s)\\, r(s)}{\\Delta(s)}, \\qquad
    \\Delta(s) = \\Delta_w(s)\\, r(s) + b(s)\\, \\nu(s),

where :math:`\\Delta = \\det(sI - \\tilde A + L\\tilde C)` is the observer polynomial,
:math:`\\Delta_w = \\det(sI - A_w)`, :math:`r = \\det(sI - A_p + L_1 C_p)`,
:math:`b` the numerator of :math:`P_n` and :math:`\\nu = C_w\\,\\mathrm{adj}(sI - A_w) L_2`.
For the pendulum (:math:`b` constant, :math:`\\deg \\nu < n_w`) the pair ``(r, b nu)`` is the
quotient and remainder of :math:`\\Delta / \\Delta_w`: the observer polynomial alone fixes
``L`` and every closed-loop response.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from dob_env.analysis.loop import LoopModel
from dob_env.errors import ConfigError, NonFiniteError, check_finite
from dob_env.model.observer import AugmentedSystem

__all__ = ["FrequencyGrid", "ObserverPolynomialMap", "system_response"]


def _charpoly(A: np.ndarray) -> np.ndarray:
    """Real characteristic polynomial (descending coefficients) of a small matrix."""
    return np.real(np.poly(A)) if A.size else np.ones(1)


@dataclass(frozen=True, eq=False)
class ObserverPolynomialMap:
    """Exact maps between an observer gain ``L`` and its characteristic polynomial.

    Parameters
    ----------
    aug : AugmentedSystem
        Plant (``tf2ss`` realization) and exo-system.

    Notes
    -----
    With :math:`\\tilde A - L\\tilde C = \\begin{bmatrix} A_p - L_1 C_p & B_p C_w \\\\
    -L_2 C_p & A_w\\end{bmatrix}` (19), a Schur complement and the matrix determinant lemma
    give

    .. math:: \\det(sI - \\tilde A + L\\tilde C) = \\Delta_w(s)\\, r(s) + b(s)\\, \\nu(s),

    with :math:`r(s) = \\det(sI - A_p + L_1 C_p) = \\det(sI - A_p) + C_p\\,
    \\mathrm{adj}(sI - A_p) L_1` and :math:`\\nu(s) = \\det(sI - A_w + L_2 C_w) -
    \\Delta_w(s)`, both affine in the gain. Likewise
    :math:`1 + \\tilde C_w (sI - \\tilde A + L\\tilde C)^{-1}\\tilde B =
    \\det(sI - \\tilde A + L\\tilde C + \\tilde B\\tilde C_w)/\\Delta(s)`, and
    :math:`\\tilde A + \\tilde B \\tilde C_w` is block-triangular, so
    :math:`1 - Q = \\Delta_w r / \\Delta`.

    For a plant without finite zeros (:math:`b` constant, true for (30)),
    :math:`\\deg b\\nu < \\deg \\Delta_w`, so ``r`` and ``b nu`` are the quotient and remainder
    of the polynomial division :math:`\\Delta/\\Delta_w`; :meth:`gain` inverts the map
    without the ill-conditioned Ackermann formula.
    """

    aug: AugmentedSystem
    delta_w: np.ndarray = field(init=False)
    plant_poly: np.ndarray = field(init=False)
    numerator: float = field(init=False)
    _P: np.ndarray = field(init=False, repr=False)
    _V: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        a, numerator, P = _plant_polynomials(self.aug.plant_ss)
        Aw, Cw = self.aug.exo.A, self.aug.exo.C
        dw = np.real(np.poly(self.aug.exo.eigenvalues))  # _charpoly(Aw): np.poly's own eigvals
        # _charpoly(Aw - outer(e_i, Cw)) for every i, the eigenvalues in one batched call (the
        # same LAPACK call per matrix; np.poly of a matrix is np.poly of its eigvals)
        n_w = Aw.shape[0]
        eigs = np.linalg.eigvals(Aw[None] - np.eye(n_w)[:, :, None] * Cw[0][None, None, :])
        V = np.column_stack([np.real(np.poly(e)) - dw for e in eigs])
        object.__setattr__(self, "delta_w", dw)
        object.__setattr__(self, "plant_poly", a)
        object.__setattr__(self, "numerator", numerator)
        object.__setattr__(self, "_P", P)
        object.__setattr__(self, "_V", V[1:])  # leading coefficient never changes

    @property
    def n(self) -> int:
        """Observer order :math:`n_p + n_w`."""
        return self.aug.n

    @property
    def n_p(self) -> int:
        """Plant order."""
        return self.aug.n_p

    def charpoly(self, L) -> np.ndarray:
        """:math:`\\det(sI - \\tilde A + L\\tilde C)`, descending coefficients, from the formula."""
        L = self.aug.check_gain(L)
        r = self.plant_poly + np.concatenate([[0.0], self._P @ L[: self.n_p]])
        nu = self._V @ L[self.n_p :]
        return np.polyadd(np.polymul(self.delta_w, r), self.numerator * nu)

    def split(self, coeffs) -> tuple[np.ndarray, np.ndarray]:
        """Quotient ``r`` (monic, degree ``n_p``) and remainder of ``coeffs / delta_w``."""
        c = np.asarray(coeffs, dtype=float)
        if c.shape != (self.n + 1,) or c[0] != 1.0:
            raise ConfigError("coeffs", f"expected a monic polynomial of degree {self.n}")
        r, rem = np.polydiv(c, self.delta_w)
        return r, rem

    def quotient_matrix(self) -> np.ndarray:
        """Matrix ``D`` with ``r = D @ coeffs`` (the division quotient is linear in ``coeffs``)."""
        n = self.n
        cols = []
        for k in range(n + 1):
            e = np.zeros(n + 1)
            e[k] = 1.0
            q = np.polydiv(e, self.delta_w)[0] if k <= self.n_p else np.zeros(1)
            cols.append(np.concatenate([np.zeros(self.n_p + 1 - q.size), q]))
        return np.column_stack(cols)

    def gain(self, coeffs) -> np.ndarray:
        """The gain ``L`` (``tf2ss`` realization) whose observer polynomial is ``coeffs``."""
        r, rem = self.split(coeffs)
        L1 = np.linalg.solve(self._P, r[1:] - self.plant_poly[1:])
        nu = np.concatenate([np.zeros(self.n - self.n_p - rem.size), rem]) / self.numerator
        L2 = np.linalg.solve(self._V, nu)
        L = np.concatenate([L1, L2])
        if not np.all(np.isfinite(L)):
            raise NonFiniteError("L", "observer polynomial maps to a non-finite gain")
        return L


@lru_cache(maxsize=256)
def _plant_polynomials(plant_ss) -> tuple:
    """The plant's part of :class:`ObserverPolynomialMap`, once per realization.

    ``(det(sI - A_p), b, P)``: the characteristic polynomial, the numerator (a constant)
    and the matrix of ``C_p adj(sI - A_p) e_i`` without its leading row; the arrays are
    read-only. Keyed by the realization object, which
    :func:`~dob_env.model.plant.nominal_realization` shares per nominal model.
    """
    Ap = np.asarray(plant_ss.A, dtype=float)
    Bp = np.asarray(plant_ss.B, dtype=float)
    Cp = np.asarray(plant_ss.C, dtype=float)
    a = _charpoly(Ap)
    num = _charpoly(Ap - Bp @ Cp) - a  # C_p adj(sI - A_p) B_p, determinant lemma
    num = np.trim_zeros(np.where(np.abs(num) > 1e-12 * np.max(np.abs(num)), num, 0.0), "f")
    if num.size != 1:
        raise ConfigError(
            "plant", "the polynomial synthesis needs a nominal plant without finite zeros"
        )
    P = np.column_stack([_charpoly(Ap - np.outer(e, Cp)) - a for e in np.eye(Ap.shape[0])])
    P = P[1:]  # leading coefficient never changes
    a.setflags(write=False)
    P.setflags(write=False)
    return a, float(num[0]), P


@dataclass(frozen=True, eq=False)
class FrequencyGrid:
    """The ``L``-independent responses of the loop sampled on a frequency grid.

    Parameters
    ----------
    loop : LoopModel
        Nominal loop.
    omega : array_like
        Frequencies [rad/s], > 0.

    Attributes
    ----------
    wp, s0, delta_w : ndarray (complex)
        :math:`W_p(j\\omega)`, :math:`S_0(j\\omega) = 1/(1 + P_n K)` and
        :math:`\\Delta_w(j\\omega)`.
    """

    loop: LoopModel
    omega: np.ndarray
    wp: np.ndarray = field(init=False, repr=False)
    s0: np.ndarray = field(init=False, repr=False)
    delta_w: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = check_finite("omega", self.omega).ravel()
        if w.size == 0 or np.any(w <= 0):
            raise ConfigError("omega", "frequencies must be > 0")
        w = np.unique(w)
        object.__setattr__(self, "omega", w)
        s = 1j * w
        object.__setattr__(self, "wp", system_response(self.loop.Wp, w))
        object.__setattr__(self, "s0", system_response(self.loop.S0, w))
        object.__setattr__(self, "delta_w", np.polyval(_charpoly(self.loop.aug.exo.A), s))

    def extended(self, extra) -> FrequencyGrid:
        """A grid with the frequencies ``extra`` added (sorted, duplicates dropped)."""
        w = np.unique(np.concatenate([self.omega, np.ravel(extra)]))
        return FrequencyGrid(self.loop, w)


def system_response(sys, omega) -> np.ndarray:
    """SISO response :math:`G(j\\omega)` of a state-space system at the frequencies ``omega``.

    One eigendecomposition of ``A``; falls back to a linear solve per frequency if ``A`` is
    defective.
    """
    A = np.asarray(sys.A, dtype=float)
    B = np.asarray(sys.B, dtype=float)[:, :1]
    C = np.asarray(sys.C, dtype=float)[:1]
    D = float(np.asarray(sys.D, dtype=float)[0, 0])
    w = np.asarray(omega, dtype=float)
    if A.shape[0] == 0:
        return np.full(w.shape, D, dtype=complex)
    lam, X = np.linalg.eig(A)
    if np.linalg.cond(X) < 1e8:
        cx = (C @ X).ravel()
        xb = np.linalg.solve(X, B).ravel()
        out = (cx * xb) @ (1.0 / (1j * w[None, :] - lam[:, None])) + D
    else:  # pragma: no cover - defective A
        eye = np.eye(A.shape[0])
        out = np.array([(C @ np.linalg.solve(1j * wi * eye - A, B))[0, 0] + D for wi in w])
    if not np.all(np.isfinite(out)):
        raise NonFiniteError("omega", "a frequency hits a pole on the imaginary axis")
    return out
