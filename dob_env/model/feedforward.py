"""Inverse-model reference feedforward with a backlash inverse: the 2-DOF part of ``two-dof``.

The paper's loop (32)-(33) is one-degree-of-freedom: the lead compensator acts on the
tracking error only, so following :math:`y_{ref} = A\\sin(\\omega t + \\varphi)` needs an
error. A control engineer who knows the reference (and any real controller does) adds the
torque the nominal model needs to follow it. This module holds that law once; the kernel of
:mod:`dob_env.sim.kernel` evaluates the same formula at every controller sample (``tests``
check the kernel against :meth:`ReferenceFeedforward.__call__`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dob_env.errors import ConfigError, check_finite, check_positive
from dob_env.model.plant import PendulumParams
from dob_env.model.signals import ReferenceConfig

__all__ = ["NOMINAL_DEAD_BAND", "PhasorCoefficients", "ReferenceFeedforward"]

#: Nominal dead band :math:`(\Delta_1, \Delta_2)` of the backlash, §5.2.2 (width 0.3).
NOMINAL_DEAD_BAND = (0.15, -0.15)


class PhasorCoefficients(NamedTuple):
    """The law in phasor form (:meth:`ReferenceFeedforward.kernel_coefficients`).

    The kernel keeps them in its ``par`` columns ``ff_<field>`` (``ff_sin``, ``ff_cos``,
    ..., :data:`dob_env.sim.kernel.PARAMS`).
    """

    sin: float  #: :math:`F_s`, the coefficient of :math:`\sin x`
    cos: float  #: :math:`F_c`, the coefficient of :math:`\cos x`
    delta1: float  #: shift while :math:`r_{lin}` rises
    delta2: float  #: shift while it falls
    rot_re: float  #: :math:`\cos \omega h`
    rot_im: float  #: :math:`\sin \omega h`


@dataclass(frozen=True)
class ReferenceFeedforward:
    """Reference feedforward :math:`r_{ff}(t)` added to the DOB loop (the 2-DOF design).

    Parameters
    ----------
    J, b, k : float
        Nominal inertia :math:`ml^2` [kg m²], damping [N m s] and stiffness [N m] of (25).
    K_N_nominal : float
        Nominal actuator slope :math:`\\bar K_N` of (30).
    delta1, delta2 : float
        Nominal dead-band edges :math:`\\Delta_1 \\ge \\Delta_2` of the backlash inverse
        (0, 0 switches it off).
    lookahead : float or None
        Time [s] ahead of the sample at which the law is evaluated; ``None`` (default)
        means half the controller sample time, the middle of the interval over which the
        zero-order hold applies the value.
    shift_known : bool
        Whether the DOB's known input includes the backlash-inverse shift (True, the
        shipped ``two-dof``: the observer then sees the shift, which the backlash absorbs,
        as a square-wave disturbance of :math:`\\pm\\Delta` and works against it), or
        treats the inverse as part of the actuator, whose model is then
        :math:`\\bar K_N v` before the inverse (False).

    Notes
    -----
    **Derivation.** The plant (25) with the control law (32) and the DOB reads

    .. math:: J\\ddot\\theta + b\\dot\\theta + k\\theta = mgl\\sin\\theta
              + N(v) + T_{dist}, \\qquad
              v = -\\frac{mgl\\sin y}{\\bar K_N} + u - \\hat w + r.

    For the nominal model (:math:`N(v) = \\bar K_N v`, :math:`y = \\theta`, no
    disturbance) the feedback linearization cancels gravity and
    :math:`J\\ddot\\theta + b\\dot\\theta + k\\theta = \\bar K_N (u - \\hat w + r)`. On
    the reference, :math:`\\theta \\equiv y_{ref}`, the error and hence :math:`u` vanish,
    and :math:`\\hat w` stays 0 because :math:`r` is also fed to the observer (a known
    input, see the residual env). So the torque the reference needs is

    .. math:: r_{lin}(t) = \\frac{J\\ddot y_{ref} + b\\dot y_{ref} + k y_{ref}}{\\bar K_N}.

    **Backlash inverse.** On the branches of Fig. 4 the actuator gives
    :math:`N(v) = m_1 (v - \\Delta_1)` while :math:`v` increases and
    :math:`m_2 (v - \\Delta_2)` while it decreases, so the inverse adds :math:`\\Delta_1`
    or :math:`\\Delta_2`. The feedback part of :math:`v` is small once the loop is on the
    reference, so the direction is that of the feedforward itself:

    .. math:: r_{ff}(t) = r_{lin}(t) + \\begin{cases} \\Delta_1, & \\dot r_{lin}(t) > 0\\\\
              \\Delta_2, & \\dot r_{lin}(t) < 0 \\\\ 0, & \\dot r_{lin}(t) = 0.\\end{cases}

    Every parameter is the nominal model's (:meth:`nominal`): :math:`J, b, k, \\bar K_N`
    of (25)/(30) and the dead band of §5.2.2; nothing is tuned on the test scenarios.
    The law is evaluated at :math:`t + h`, ``h = lookahead``: the value is held by the
    zero-order hold over :math:`[t, t + \\Delta t)`, whose middle is :math:`\\Delta t/2`.

    Examples
    --------
    >>> from dob_env.sim.scenarios import load_scenario
    >>> s = load_scenario("case2")
    >>> ff = ReferenceFeedforward.nominal(s.plant)
    >>> round(float(ff(s.reference, 0.2, dt=s.dt)), 4)  # N m per unit v, at t = 0.2 s
    -1.2401
    """

    J: float
    b: float
    k: float
    K_N_nominal: float
    delta1: float = NOMINAL_DEAD_BAND[0]
    delta2: float = NOMINAL_DEAD_BAND[1]
    lookahead: float | None = None
    shift_known: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "J", check_positive("feedforward.J", self.J))
        for name in ("b", "k", "delta1", "delta2"):
            value = getattr(self, name)
            if isinstance(value, bool):
                raise ConfigError(f"feedforward.{name}", f"expected a real number, got {value!r}")
            object.__setattr__(self, name, float(check_finite(f"feedforward.{name}", value)))
        knn = check_finite("feedforward.K_N_nominal", self.K_N_nominal)
        if float(knn) == 0.0:
            raise ConfigError("feedforward.K_N_nominal", "must be nonzero")
        object.__setattr__(self, "K_N_nominal", float(knn))
        if self.delta1 < self.delta2:
            raise ConfigError(
                "feedforward.delta1", f"must be >= delta2 ({self.delta2}), got {self.delta1}"
            )
        if self.lookahead is not None:
            la = check_positive("feedforward.lookahead", self.lookahead, allow_zero=True)
            object.__setattr__(self, "lookahead", la)

    @classmethod
    def nominal(
        cls,
        plant: PendulumParams,
        *,
        backlash_inverse: bool = True,
        dead_band: tuple[float, float] = NOMINAL_DEAD_BAND,
        lookahead: float | None = None,
        shift_known: bool = True,
    ) -> ReferenceFeedforward:
        """The law of the nominal model of ``plant`` (its ``K_N_nominal``, not ``K_N``)."""
        d1, d2 = dead_band if backlash_inverse else (0.0, 0.0)
        return cls(
            J=plant.J,
            b=plant.b,
            k=plant.k,
            K_N_nominal=plant.K_N_nominal,
            delta1=d1,
            delta2=d2,
            lookahead=lookahead,
            shift_known=bool(shift_known),
        )

    def horizon(self, dt: float) -> float:
        """The lookahead [s] at controller sample time ``dt``."""
        return 0.5 * dt if self.lookahead is None else self.lookahead

    def linear(self, reference: ReferenceConfig, t):
        """:math:`r_{lin}(t) = (J\\ddot y_{ref} + b\\dot y_{ref} + k y_{ref})/\\bar K_N` (no shift)."""
        return (
            self.J * reference.derivative(t, 2)
            + self.b * reference.derivative(t, 1)
            + self.k * reference(t)
        ) / self.K_N_nominal

    def parts(self, reference: ReferenceConfig, t, *, dt: float):
        """``(r_lin, shift)`` at ``t + h``: the inverse-model torque and the backlash-inverse shift."""
        tt = np.asarray(t, dtype=float) + self.horizon(dt)
        lin = self.linear(reference, tt)
        slope = (  # d r_lin / dt: the direction of the command v
            self.J * reference.derivative(tt, 3)
            + self.b * reference.derivative(tt, 2)
            + self.k * reference.derivative(tt, 1)
        ) / self.K_N_nominal
        shift = np.where(slope > 0, self.delta1, np.where(slope < 0, self.delta2, 0.0))
        return lin, shift

    def __call__(self, reference: ReferenceConfig, t, *, dt: float):
        """:math:`r_{ff}(t + h)` [N m per unit v] at scalar or array sample times ``t``."""
        lin, shift = self.parts(reference, t, dt=dt)
        out = lin + shift
        return float(out) if np.ndim(out) == 0 else out

    def kernel_coefficients(self, reference: ReferenceConfig, dt: float) -> PhasorCoefficients:
        """``(F_s, F_c, Δ1, Δ2, cos ωh, sin ωh)``: the law in the kernel's phasor form.

        With :math:`x = \\omega(t + h) + \\varphi`,
        :math:`r_{lin} = F_s \\sin x + F_c \\cos x`, :math:`F_s = A(k - J\\omega^2)/\\bar K_N`,
        :math:`F_c = A b\\omega/\\bar K_N`, and :math:`\\dot r_{lin}` has the sign of
        :math:`F_s\\cos x - F_c\\sin x` (for :math:`\\omega > 0`).
        """
        A, w = reference.amplitude, reference.omega
        h = self.horizon(dt)
        fs = A * (self.k - self.J * w * w) / self.K_N_nominal
        fc = A * self.b * w / self.K_N_nominal
        if w == 0.0:  # a constant reference: no direction, no backlash shift
            return PhasorCoefficients(fs, fc, 0.0, 0.0, 1.0, 0.0)
        return PhasorCoefficients(
            fs, fc, self.delta1, self.delta2, math.cos(w * h), math.sin(w * h)
        )
