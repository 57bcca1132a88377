"""Robust analysis of a DOB design: weights, S and T of (11), and every Table 1 quantity."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import cached_property

import control as ct
import numpy as np

from dob_env.analysis.hinf import gain_crossings, hinf_norm, is_stable, peak_gain
from dob_env.errors import ConfigError, check_finite, check_positive
from dob_env.model.controller import OuterController
from dob_env.model.observer import AugmentedSystem
from dob_env.units import TWO_PI

__all__ = [
    "DesignMetrics",
    "LoopModel",
    "PerformanceWeight",
    "cutoff_frequency",
]


@dataclass(frozen=True)
class PerformanceWeight:
    """The performance weight :math:`W_p(s)` of (37), with its constants as parameters.

    .. math:: W_p(s) = g\\,\\frac{s + z}{s + p}\\,
              \\frac{s^2 + 2 c_n \\zeta \\omega s + \\omega^2}{s^2 + 2 c_d \\zeta \\omega s + \\omega^2}

    Parameters
    ----------
    gain : float
        :math:`g` (0.5 in (37)).
    zero : float
        :math:`z` [rad/s] (:math:`2(2\\pi)` in (37)).
    pole : float
        :math:`p` [rad/s] (0.5 in (37)).
    omega : float
        Resonance :math:`\\omega` [rad/s] (:math:`\\omega_w`); 0 drops the second factor.
    zeta : float
        :math:`\\zeta` (0.002 in (37)).
    num_damping, den_damping : float
        :math:`c_n` and :math:`c_d` (0.8 and 1.5 in (37)).

    Notes
    -----
    As printed, :math:`c_n < c_d` makes the second factor a *notch* of depth
    :math:`c_n/c_d` at :math:`\\omega_w`, not a peak: the weight relaxes the demand on
    :math:`1 - Q` at the disturbance frequency. dob-env implements (37) as printed.
    """

    gain: float = 0.5
    zero: float = 2.0 * TWO_PI
    pole: float = 0.5
    omega: float = 5.0 * TWO_PI
    zeta: float = 0.002
    num_damping: float = 0.8
    den_damping: float = 1.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", check_positive("weight.gain", self.gain))
        object.__setattr__(self, "zero", check_positive("weight.zero", self.zero, allow_zero=True))
        object.__setattr__(self, "pole", check_positive("weight.pole", self.pole))
        object.__setattr__(
            self, "omega", check_positive("weight.omega", self.omega, allow_zero=True)
        )
        for name in ("zeta", "num_damping", "den_damping"):
            object.__setattr__(
                self, name, check_positive(f"weight.{name}", getattr(self, name), allow_zero=True)
            )
        if self.omega > 0 and self.zeta * self.den_damping <= 0:
            raise ConfigError(
                "weight.den_damping", "W_p must be stable: zeta * den_damping must be > 0"
            )

    def tf(self) -> ct.TransferFunction:
        """:math:`W_p(s)` as a transfer function."""
        s = ct.tf("s")
        w = self.gain * (s + self.zero) / (s + self.pole)
        if self.omega > 0:
            num = s**2 + 2 * self.num_damping * self.zeta * self.omega * s + self.omega**2
            den = s**2 + 2 * self.den_damping * self.zeta * self.omega * s + self.omega**2
            w = w * num / den
        return w


@dataclass(frozen=True)
class DesignMetrics:
    """Every quantity of Table 1 (and §5.1) for one observer gain ``L``.

    Attributes
    ----------
    wu_t : float
        :math:`\\|W_u T\\|_\\infty`, constraint (24b) (inf if unstable, including when
        ``K`` does not stabilize :math:`P_n`).
    wp_s : float
        :math:`\\|W_p (1 - Q)\\|_\\infty`, constraint (24c) (inf if unstable).
    max_re_eig : float
        :math:`\\max_i \\mathrm{Re}\\,\\lambda_i(\\tilde A - L\\tilde C)`, constraint (24d).
    max_abs_eig : float
        :math:`\\max_i |\\lambda_i(\\tilde A - L\\tilde C)|` [rad/s] (observer bandwidth).
    band_objective : float
        Objective (38): peak of :math:`|W_p(1 - Q)|` over the band.
    band_peak_hz : float
        Frequency [Hz] of that peak.
    cutoff_hz : float
        Highest frequency [Hz] at which :math:`|Q| = 1/\\sqrt 2` (-3 dB); ``nan`` when
        ``stable`` is False (undefined for an unstable :math:`Q`).
    q_dc : float
        :math:`Q(0)`, 1 by Theorem 1; ``nan`` when ``stable`` is False.
    stable : bool
        Whether :math:`\\tilde A - L\\tilde C` is Hurwitz.
    feasible : bool
        (24b) < 1, (24c) <= gamma and (24d) <= -sigma_S all hold (when limits are given),
        and the sampled (24b) when the problem requires it.
    wu_t_sampled : float
        (24b) on the sampled design model (:meth:`dob_env.analysis.sampled.SampledLoop.wu_t`,
        ``gravity=False``); ``nan`` when not computed.
    wu_t_sampled_as_run : float
        (24b) on the loop as it runs (``SampledLoop(gravity=True)``, nominal slope, no
        sensor delay); ``nan`` when not computed.
    rho_sampled : float
        Largest spectral radius of the sampled loop as it runs over the problem's
        ``sampled.stability`` corners (slope, delay); ``nan`` when none are set.
    """

    wu_t: float
    wp_s: float
    max_re_eig: float
    max_abs_eig: float
    band_objective: float
    band_peak_hz: float
    cutoff_hz: float
    q_dc: float
    stable: bool
    feasible: bool
    wu_t_sampled: float = math.nan
    rho_sampled: float = math.nan
    wu_t_sampled_as_run: float = math.nan

    def as_dict(self) -> dict:
        """Plain dict (JSON-ready)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class LoopModel:
    """The nominal loop a DOB is designed for: :math:`P_n`, :math:`K`, exo-system, weights.

    Parameters
    ----------
    aug : AugmentedSystem
        Nominal plant and exo-system.
    controller : OuterController
        Outer controller :math:`K(s)`.
    weight : PerformanceWeight
        :math:`W_p` of (37).

    Notes
    -----
    Builds :math:`S` and :math:`T` of (11) as

    .. math:: S = \\frac{P_n}{1 + P_n K}(1 - Q), \\qquad T = 1 - \\frac{1 - Q}{1 + P_n K},

    the second being (11) rewritten; :math:`W_u = r_K/\\bar K_N` from (31).
    """

    aug: AugmentedSystem
    controller: OuterController
    weight: PerformanceWeight

    @cached_property
    def Pn(self) -> ct.StateSpace:
        """Nominal plant in the ``tf2ss`` realization."""
        return self.aug.plant_ss

    @cached_property
    def K(self) -> ct.StateSpace:
        """Outer controller."""
        return self.controller.ss()

    @cached_property
    def S0(self) -> ct.StateSpace:
        """Nominal sensitivity :math:`1/(1 + P_n K)`."""
        return ct.feedback(ct.ss([], [], [], 1.0), self.Pn * self.K)

    @cached_property
    def PS0(self) -> ct.StateSpace:
        """:math:`P_n/(1 + P_n K)`."""
        return ct.feedback(self.Pn, self.K)

    @cached_property
    def Wp(self) -> ct.StateSpace:
        """:math:`W_p` as a state-space system."""
        return ct.tf2ss(self.weight.tf())

    @property
    def Wu(self) -> float:
        """:math:`W_u` of (31)."""
        return self.aug.plant.uncertainty_weight()

    def Q(self, L) -> ct.StateSpace:
        """:math:`Q(s, L)` (see :meth:`AugmentedSystem.Q`)."""
        return self.aug.Q(L)

    def one_minus_Q(self, L) -> ct.StateSpace:
        """:math:`1 - Q(s, L)`."""
        Q = self.aug.Q(L)
        return ct.ss(Q.A, Q.B, -Q.C, 1.0 - Q.D)

    def S(self, L) -> ct.StateSpace:
        """:math:`S(s, L)` of (11): minus the map from :math:`w` to :math:`e`."""
        return self.PS0 * self.one_minus_Q(L)

    def T(self, L) -> ct.StateSpace:
        """:math:`T(s, L)` of (11)."""
        return 1.0 - self.S0 * self.one_minus_Q(L)

    def Wp_S(self, L) -> ct.StateSpace:
        """:math:`W_p (1 - Q)`, the weighted estimation error of (13)."""
        return self.Wp * self.one_minus_Q(L)

    def metrics(
        self,
        L,
        band_hz: tuple[float, float] = (0.1, 8.0),
        *,
        gamma: float | None = None,
        sigma_s: float | None = None,
    ) -> DesignMetrics:
        """Every Table 1 quantity of the gain ``L`` (``tf2ss`` realization).

        Parameters
        ----------
        L : array_like, shape (n,)
            Observer gain.
        band_hz : (float, float)
            Band of the objective (38) in Hz.
        gamma, sigma_s : float, optional
            Limits of (24c) and (24d) for the ``feasible`` flag.
        """
        L = self.aug.check_gain(L)
        lo, hi = (check_positive("band_hz", f, allow_zero=True) for f in band_hz)
        if not lo < hi:
            raise ConfigError("band_hz", f"expected low < high, got {band_hz!r}")
        eig = self.aug.eigenvalues(L)
        stable = bool(np.max(eig.real) < 0)
        wp_s_sys = self.Wp_S(L)
        band = peak_gain(wp_s_sys, (TWO_PI * lo, TWO_PI * hi))
        if stable:
            # hinf_norm checks the stability of T itself, which also needs K to stabilize
            # P_n: an L-infinity peak of an unstable T is no H-infinity norm.
            wu_t = self.Wu * hinf_norm(self.T(L)).value
            wp_s = hinf_norm(wp_s_sys).value
        else:
            wu_t = wp_s = math.inf
        Q = self.Q(L)
        q_dc = float(np.real(ct.evalfr(Q, 0.0))) if stable else math.nan
        cutoff = cutoff_frequency(Q) / TWO_PI if stable else math.nan
        feasible = bool(stable and wu_t < 1.0)
        if gamma is not None:
            feasible = feasible and wp_s <= gamma
        if sigma_s is not None:
            feasible = feasible and float(np.max(eig.real)) <= -sigma_s
        return DesignMetrics(
            wu_t=float(wu_t),
            wp_s=float(wp_s),
            max_re_eig=float(np.max(eig.real)),
            max_abs_eig=float(np.max(np.abs(eig))),
            band_objective=float(band.value),
            band_peak_hz=float(band.frequency / TWO_PI),
            cutoff_hz=float(cutoff),
            q_dc=q_dc,
            stable=stable,
            feasible=feasible,
        )


def cutoff_frequency(Q, level: float = 1.0 / math.sqrt(2.0)) -> float:
    """Highest frequency [rad/s] at which :math:`|Q(j\\omega)|` equals ``level`` (-3 dB).

    Exact: the largest imaginary-axis eigenvalue of the Hamiltonian at ``level``
    (:func:`dob_env.analysis.hinf.gain_crossings`), not a grid search. For extreme gains (kHz
    observers whose Hamiltonian is too ill-conditioned for its imaginary eigenvalues to be
    resolved) the crossing is bracketed on a log grid and refined by ``scipy.optimize.brentq``.

    Raises
    ------
    ConfigError
        If ``Q`` is unstable or ``|Q|`` never reaches ``level``.
    """
    if not is_stable(Q):
        raise ConfigError("Q", "cut-off frequency is defined for a stable Q only")
    level = check_finite("level", level).item()
    w = gain_crossings(Q, level)
    if w.size:
        return float(w[-1])
    return _bracketed_crossing(Q, level)


def _bracketed_crossing(Q, level: float) -> float:
    from scipy.optimize import brentq

    def mag(w):
        return float(abs(ct.evalfr(Q, 1j * w)))

    poles = np.abs(np.asarray(ct.poles(Q)))
    hi = 1e4 * max(1.0, float(poles.max()) if poles.size else 1.0)
    grid = np.geomspace(1e-6 * max(1.0, float(poles.min()) if poles.size else 1.0), hi, 4001)
    vals = np.array([mag(w) for w in grid])
    above = np.nonzero(vals >= level)[0]
    if above.size == 0 or above[-1] == grid.size - 1:
        raise ConfigError("Q", f"|Q(jw)| never crosses {level:.4g}")
    i = int(above[-1])
    return float(brentq(lambda w: mag(w) - level, grid[i], grid[i + 1], xtol=1e-12, rtol=1e-12))
