"""Action → observer gain map of the gain-tuning env: observer POLE locations in a bounded region.

An action :math:`a \\in [-1, 1]^n` chooses the eigenvalues of :math:`\\tilde A - L\\tilde C`
inside the region

.. math:: \\mathcal R = \\{\\lambda : \\mathrm{Re}\\,\\lambda \\le -\\sigma,\\ |\\lambda| \\le R\\},

then ``L`` follows from the characteristic polynomial exactly
(:class:`dob_env.analysis.freqresp.ObserverPolynomialMap`, no pole-placement iteration). So every
action gives a stable observer with decay rate :math:`\\ge \\sigma` (constraint (24d) with
:math:`\\sigma = \\sigma_S`) whose fastest mode is :math:`\\le R` rad/s (the implementability
bound of ``configs/synthesis/paper_implementable.yaml``), and every pole set in
:math:`\\mathcal R` is reached by some action. Why poles and not ``L`` itself: ``L`` spans
five orders of magnitude, most ``L`` are unstable, and the same ``L`` means a different
observer for another nominal model or internal model; a pole location means the same thing
for every context.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dob_env.analysis.freqresp import ObserverPolynomialMap
from dob_env.errors import ConfigError, check_finite, check_int, check_positive
from dob_env.model.observer import AugmentedSystem

__all__ = ["ObserverGainMap", "PoleMap"]

#: Relative tolerance of the inverse map: poles this close outside the region are clamped.
_REGION_TOL = 1e-7


@dataclass(frozen=True)
class PoleMap:
    """Smooth map from :math:`[-1, 1]^n` onto the pole sets of the region :math:`\\mathcal R`.

    Parameters
    ----------
    n : int
        Observer order (number of poles), >= 1.
    sigma : float
        Minimum decay rate :math:`\\sigma > 0` [1/s]: every pole has
        :math:`\\mathrm{Re}\\,\\lambda \\le -\\sigma`.
    radius : float
        Maximum pole magnitude :math:`R > \\sigma` [rad/s].

    Notes
    -----
    With :math:`t = (a + 1)/2 \\in [0, 1]` and :math:`X = \\ln(R/\\sigma)`, the action is laid
    out as ``[c]`` (only when ``n`` is odd) followed by one ``(w, p)`` couple per quadratic
    factor:

    * real pole :math:`\\lambda = -\\sigma e^{X t_c}` (log-scaled magnitude in
      :math:`[\\sigma, R]`);
    * quadratic :math:`s^2 + 2\\zeta\\omega s + \\omega^2` with log-scaled
      :math:`\\omega = \\sigma e^{x}`, :math:`x = X t_w`, and a signed spread
      :math:`\\psi = \\psi_{lo} + t_p(\\psi_{hi} - \\psi_{lo})` with
      :math:`\\psi_{lo} = -\\arccos(e^{-x})`, :math:`\\psi_{hi} = \\min(x, X - x)`.
      For :math:`\\psi \\le 0` the pair is complex, :math:`\\lambda = -\\omega e^{\\pm j\\psi}`
      (:math:`\\zeta = \\cos\\psi`, angle :math:`|\\psi|` from the negative real axis); for
      :math:`\\psi \\ge 0` it is real, :math:`\\lambda = -\\omega e^{\\pm\\psi}`
      (:math:`\\zeta = \\cosh\\psi`). The bounds are exactly the region: a complex pair has
      :math:`\\mathrm{Re}\\,\\lambda = -\\omega\\cos\\psi \\le -\\sigma` iff
      :math:`|\\psi| \\le \\arccos(\\sigma/\\omega)`, a real pair stays in
      :math:`[\\sigma, R]` iff :math:`\\psi \\le \\min(\\ln(\\omega/\\sigma), \\ln(R/\\omega))`.

    The map is deterministic and continuous; the poles move at unit speed in
    :math:`\\psi` on both sides of :math:`\\psi = 0` (double real pole), the polynomial
    coefficients (and so ``L``) are :math:`C^1` there and :math:`C^\\infty` elsewhere, except
    across :math:`\\omega = \\sqrt{\\sigma R}` for real pairs (the kink of
    :math:`\\psi_{hi}`), where they stay Lipschitz. It is onto :math:`\\mathcal R`: real
    poles are paired with each other (the fastest is the single real pole when ``n`` is
    odd), so all-real designs such as the paper's :math:`L_0` are covered as well as
    complex ones. It is not one-to-one (swapping two factors gives the same poles);
    :meth:`action` returns the preimage with the factors sorted by :math:`\\omega`.
    """

    n: int
    sigma: float
    radius: float
    _X: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "n", check_int("n", self.n, 1))
        sigma = check_positive("sigma", self.sigma)
        radius = check_positive("radius", self.radius)
        if not radius > sigma:
            raise ConfigError("radius", f"must exceed sigma = {sigma}, got {radius}")
        object.__setattr__(self, "sigma", sigma)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "_X", math.log(radius / sigma))

    @property
    def n_quad(self) -> int:
        """Number of quadratic factors, ``n // 2``."""
        return self.n // 2

    @property
    def odd(self) -> bool:
        """Whether the action starts with a single real pole."""
        return self.n % 2 == 1

    # ------------------------------------------------------------------ forward
    def _check_action(self, action) -> np.ndarray:
        a = check_finite("action", action)
        if a.shape != (self.n,):
            raise ConfigError("action", f"expected shape ({self.n},), got {a.shape}")
        if np.any(np.abs(a) > 1.0):
            raise ConfigError("action", f"must lie in [-1, 1], got {a.tolist()}")
        return a

    def factors(self, action) -> tuple[float | None, np.ndarray, np.ndarray]:
        """``(c, omega, psi)``: the real pole's magnitude (or ``None``) and each quadratic's
        :math:`\\omega` and signed spread :math:`\\psi` (see the class notes)."""
        a = self._check_action(action)
        t = 0.5 * (a + 1.0)
        X, sig = self._X, self.sigma
        c = None
        if self.odd:
            c = sig * math.exp(X * float(t[0]))
            t = t[1:]
        x = X * t[0::2]
        omega = sig * np.exp(x)
        lo = -np.arccos(np.exp(-x))
        hi = np.minimum(x, X - x)
        psi = lo + t[1::2] * (hi - lo)
        return c, omega, psi

    def poles(self, action) -> np.ndarray:
        """The ``n`` poles of ``action`` (complex; conjugate pairs adjacent)."""
        c, omega, psi = self.factors(action)
        out = [] if c is None else [complex(-c)]
        for w, p in zip(omega, psi, strict=True):
            if p <= 0.0:
                z = -w * complex(math.cos(p), math.sin(-p))
                out += [z, z.conjugate()]
            else:
                out += [complex(-w * math.exp(p)), complex(-w * math.exp(-p))]
        return np.array(out, dtype=complex)

    def coefficients(self, action) -> np.ndarray:
        """Observer polynomial :math:`\\det(sI - \\tilde A + L\\tilde C)` (monic, descending).

        Built from the factors (:math:`2\\zeta\\omega` with :math:`\\zeta = \\cos\\psi` or
        :math:`\\cosh\\psi`), so repeated poles need no special care.
        """
        c, omega, psi = self.factors(action)
        out = np.ones(1) if c is None else np.array([1.0, c])
        for w, p in zip(omega, psi, strict=True):
            zeta = math.cos(p) if p <= 0.0 else math.cosh(p)
            out = np.convolve(out, [1.0, 2.0 * zeta * w, w * w])
        return out

    # ------------------------------------------------------------------ inverse
    def _t_of(self, value: float, lo: float, hi: float, what: str) -> float:
        span = hi - lo
        if span <= 0.0:
            return 0.0
        t = (value - lo) / span
        if t < -_REGION_TOL or t > 1.0 + _REGION_TOL:
            raise ConfigError(
                "poles",
                f"{what} lies outside the region Re(lambda) <= -{self.sigma:g}, "
                f"|lambda| <= {self.radius:g}",
            )
        return min(max(t, 0.0), 1.0)

    def action(self, poles) -> np.ndarray:
        """An action whose :meth:`poles` are ``poles`` (the inverse map).

        Parameters
        ----------
        poles : array_like of complex, shape (n,)
            Closed under conjugation, inside the region (within a relative tolerance of
            1e-7, clamped onto it).

        Returns
        -------
        ndarray, shape (n,)
            In :math:`[-1, 1]^n`; quadratic factors sorted by :math:`\\omega`, real poles
            paired by magnitude (the fastest is the single real pole if ``n`` is odd).

        Raises
        ------
        ConfigError
            If the count is wrong, a pole has no conjugate, or a pole lies outside the region.
        """
        p = np.asarray(poles, dtype=complex).ravel()
        if p.size != self.n:
            raise ConfigError("poles", f"expected {self.n} poles, got {p.size}")
        check_finite("poles", np.concatenate([p.real, p.imag]))
        scale = np.maximum(np.abs(p), 1.0)
        is_real = np.abs(p.imag) <= 1e-9 * scale
        upper = sorted(p[~is_real & (p.imag > 0)], key=abs)
        lower = sorted(p[~is_real & (p.imag < 0)], key=abs)
        if len(upper) != len(lower) or any(
            abs(u - np.conj(v)) > 1e-6 * max(abs(u), 1.0) for u, v in zip(upper, lower, strict=True)
        ):
            raise ConfigError("poles", "complex poles must come in conjugate pairs")
        real = sorted((-z.real for z in p[is_real]), reverse=True)  # magnitudes, fastest first
        X, sig = self._X, self.sigma
        if any(r <= 0.0 for r in real):
            raise ConfigError("poles", "a real pole is not in the left half-plane")
        t_c = None
        if self.odd:
            c = real.pop(0)
            t_c = self._t_of(math.log(c / sig), 0.0, X, f"real pole {-c:g}")
        quads = []  # (x, psi)
        for z in upper:
            w = abs(z)
            if w <= 0.0:
                raise ConfigError("poles", "a pole at the origin is outside the region")
            quads.append((math.log(w / sig), -math.atan2(z.imag, -z.real), z))
        for r1, r2 in zip(real[0::2], real[1::2], strict=True):
            quads.append((0.5 * math.log(r1 * r2 / sig**2), 0.5 * math.log(r1 / r2), r1))
        quads.sort(key=lambda q: q[0])
        t = [] if t_c is None else [t_c]
        for x, psi, z in quads:
            t_w = self._t_of(x, 0.0, X, f"pole {z:g}")
            x = X * t_w
            lo = -math.acos(min(math.exp(-x), 1.0))
            hi = min(x, X - x)
            t.append(t_w)
            t.append(self._t_of(psi, lo, hi, f"pole {z:g}"))
        return 2.0 * np.array(t) - 1.0


@dataclass(frozen=True, eq=False)
class ObserverGainMap:
    """Action → observer gain ``L`` (``tf2ss`` realization) for one augmented system.

    Parameters
    ----------
    aug : AugmentedSystem
        Nominal plant and internal model the observer is built on.
    poles : PoleMap
        The action → pole map; ``poles.n`` must equal ``aug.n``.

    Examples
    --------
    >>> from dob_env.sim.scenarios import load_scenario
    >>> gm = ObserverGainMap(load_scenario("case2").augmented_system(), PoleMap(5, 8.0, 251.3))
    >>> L = gm.gain([0.0] * 5)
    >>> bool(max(gm.aug.eigenvalues(L).real) <= -8.0)
    True
    """

    aug: AugmentedSystem
    poles: PoleMap
    _poly: ObserverPolynomialMap = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.poles.n != self.aug.n:
            raise ConfigError(
                "poles", f"pole map of order {self.poles.n} for an observer of order {self.aug.n}"
            )
        object.__setattr__(self, "_poly", ObserverPolynomialMap(self.aug))

    def gain(self, action) -> np.ndarray:
        """The observer gain ``L`` whose poles are ``self.poles.poles(action)``."""
        return self._poly.gain(self.poles.coefficients(action))

    def action(self, L) -> np.ndarray:
        """An action reproducing the gain ``L`` (raises if its poles leave the region)."""
        return self.poles.action(self.aug.eigenvalues(self.aug.check_gain(L)))
