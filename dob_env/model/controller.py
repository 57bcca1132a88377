"""Outer controller K(s) of (33) and the control law (32) with its feedback linearization."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dob_env.errors import ConfigError, check_finite
from dob_env.model.plant import PendulumParams

if TYPE_CHECKING:
    import control as ct

__all__ = ["OuterController", "control_law", "feedback_linearization", "paper_lead_compensator"]


@dataclass(frozen=True)
class OuterController:
    """A proper SISO LTI controller :math:`u = K(s) e`, given by its transfer function.

    Parameters
    ----------
    num, den : sequence of float
        Numerator and denominator coefficients in descending powers of ``s``.

    Raises
    ------
    ConfigError
        If a coefficient is not finite, the denominator is zero, or ``K`` is not proper.

    Notes
    -----
    The default is the lead compensator (33), :math:`K(s) = 5(2.5 s + 1)/(0.25 s + 1)`.
    """

    num: Sequence[float] = field(default=(12.5, 5.0))
    den: Sequence[float] = field(default=(0.25, 1.0))

    def __post_init__(self) -> None:
        num = np.trim_zeros(check_finite("controller.num", self.num).ravel(), "f")
        den = np.trim_zeros(check_finite("controller.den", self.den).ravel(), "f")
        if den.size == 0:
            raise ConfigError("controller.den", "denominator is identically zero")
        if num.size == 0:
            num = np.zeros(1)
        if num.size > den.size:
            raise ConfigError(
                "controller.num",
                f"K(s) must be proper: numerator degree {num.size - 1} > "
                f"denominator degree {den.size - 1}",
            )
        object.__setattr__(self, "num", tuple(float(c) for c in num))
        object.__setattr__(self, "den", tuple(float(c) for c in den))

    def tf(self) -> ct.TransferFunction:
        """:math:`K(s)` as a python-control transfer function."""
        import control as ct

        return ct.tf(list(self.num), list(self.den))

    def ss(self) -> ct.StateSpace:
        """A minimal state-space realization ``(A_k, B_k, C_k, D_k)`` of (5)."""
        import control as ct

        return ct.tf2ss(self.tf())


def paper_lead_compensator() -> OuterController:
    """The lead compensator (33), :math:`K(s) = 5 (2.5 s + 1)/(0.25 s + 1)`."""
    return OuterController(num=(12.5, 5.0), den=(0.25, 1.0))


def feedback_linearization(y, params: PendulumParams):
    """Gravity-cancelling term of (32): :math:`-m g l \\sin(y) / \\bar K_N`.

    The whole law is :func:`control_law`.
    """
    return -params.mgl * np.sin(y) / params.K_N_nominal


def control_law(y, u, w_hat, r, params: PendulumParams):
    """The control law (32): :math:`v = -m g l \\sin(y)/\\bar K_N + u - \\hat w + r`.

    Parameters
    ----------
    y : float or ndarray
        Measured angle :math:`y` [rad] (delayed, quantized and noisy in a scenario with a
        sensor model).
    u : float or ndarray
        Output :math:`u = K(s) e` of the outer controller (33), :math:`e = y_{ref} - y`.
    w_hat : float or ndarray
        The DOB's disturbance estimate :math:`\\hat w` (0 without the DOB).
    r : float or ndarray
        Residual command: the reference feedforward plus an agent's residual (0 in the
        paper's loop).
    params : PendulumParams
        Gives :math:`mgl` and the nominal slope :math:`\\bar K_N`.

    Returns
    -------
    float or ndarray
        The actuator command :math:`v`; the actuator applies :math:`N(v)` (backlash) or
        :math:`K_N v`.

    Notes
    -----
    Evaluated as ``feedback_linearization(y) + (u - w_hat + r)``: the bracket is the known
    input of the observer (18). The kernel of :mod:`dob_env.sim.kernel` evaluates the same
    sum, with :math:`\\sin y` taken as an offset from the carried :math:`\\sin\\theta`
    (``tests/test_kernel.py`` checks its recorded ``v`` against this function), and
    :func:`dob_env.sim.simulation.simulate_reference` calls it.

    Examples
    --------
    >>> p = PendulumParams()
    >>> float(control_law(0.0, 1.0, 0.25, 0.0, p))  # sin(0) = 0: v = u - w_hat
    0.75
    """
    return feedback_linearization(y, params) + (u - w_hat + r)
