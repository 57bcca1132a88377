"""Inverted pendulum of the paper's example: parameters, nonlinear dynamics, nominal model."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from dob_env.errors import AssumptionError, check_finite, check_positive

if TYPE_CHECKING:
    import control as ct

__all__ = ["PendulumParams", "check_detectable", "nominal_realization", "nominal_zeros"]


@dataclass(frozen=True)
class PendulumParams:
    """Physical parameters of the pendulum (25) and its actuator slope (30).

    Parameters
    ----------
    m : float
        Mass [kg].
    l : float
        Length [m].
    b : float
        Viscous friction [N m s]. May be zero.
    k : float
        Torsional stiffness [N m]. May be zero.
    g : float
        Gravity [m/s^2].
    K_N : float
        True actuator slope :math:`K_N = \\bar K_N + r_K \\delta_K` (the plant).
    K_N_nominal : float
        Nominal slope :math:`\\bar K_N` (the model the controller and DOB use).
    r_K : float
        Radius of the slope uncertainty, :math:`|\\delta_K| \\le 1`.

    Notes
    -----
    Equation (25) is :math:`m l^2 \\ddot\\theta + b\\dot\\theta + k\\theta = m g l \\sin\\theta
    + T_{in} + T_{dist}`. The printed state-space form (29) drops the factor
    :math:`1/(m l^2)` on ``k``, ``b`` and ``T_dist``; (25) is the one implemented here.
    """

    m: float = 0.25
    l: float = 0.5
    b: float = 0.001
    k: float = 0.1
    g: float = 9.81
    K_N: float = 1.0
    K_N_nominal: float = 1.0
    r_K: float = 0.75

    def __post_init__(self) -> None:
        for name in ("m", "l", "g", "K_N", "K_N_nominal"):
            object.__setattr__(self, name, check_positive(f"plant.{name}", getattr(self, name)))
        for name in ("b", "k", "r_K"):
            object.__setattr__(
                self, name, check_positive(f"plant.{name}", getattr(self, name), allow_zero=True)
            )

    @property
    def J(self) -> float:
        """Moment of inertia :math:`J = m l^2`."""
        return self.m * self.l**2

    @property
    def mgl(self) -> float:
        """Gravity torque coefficient :math:`m g l`."""
        return self.m * self.g * self.l

    def nominal_tf(self) -> ct.TransferFunction:
        """Nominal plant :math:`P_n(s) = \\bar K_N / (J s^2 + b s + k)`, eq. (30)."""
        import control as ct

        return ct.tf([self.K_N_nominal], [self.J, self.b, self.k])

    def true_tf(self) -> ct.TransferFunction:
        """Linear part of the true plant :math:`P(s) = K_N / (J s^2 + b s + k)`, eq. (30)."""
        import control as ct

        return ct.tf([self.K_N], [self.J, self.b, self.k])

    def uncertainty_weight(self) -> float:
        """Constant multiplicative uncertainty weight :math:`W_u = r_K/\\bar K_N`, eq. (31).

        Notes
        -----
        :math:`|P - P_n|/|P_n| = |K_N - \\bar K_N|/\\bar K_N \\le r_K/\\bar K_N` at every
        frequency (the paper writes :math:`r_K` with :math:`\\bar K_N = 1`).
        """
        return self.r_K / self.K_N_nominal

    def dynamics(self, theta, omega, torque, t_dist=0.0):
        """Angular acceleration of (25), vectorized over arrays.

        Parameters
        ----------
        theta, omega : float or ndarray
            Angle [rad] and rate [rad/s].
        torque : float or ndarray
            Actuator output :math:`T_{in} = N(v)` [N m].
        t_dist : float or ndarray
            External disturbance torque [N m].

        Returns
        -------
        ndarray
            :math:`\\ddot\\theta`.
        """
        return self.dynamics_sin(np.sin(theta), theta, omega, torque, t_dist)

    def dynamics_sin(self, sin_theta, theta, omega, torque, t_dist=0.0):
        """Angular acceleration of (25) given :math:`\\sin\\theta` (the formula of :meth:`dynamics`).

        :meth:`dynamics` is this with ``sin_theta = np.sin(theta)``; the simulation kernel
        calls it with a sine it obtains more cheaply (:mod:`dob_env.sim.kernel`).

        Parameters
        ----------
        sin_theta : float or ndarray
            :math:`\\sin\\theta`.
        theta, omega, torque, t_dist : float or ndarray
            As in :meth:`dynamics`.

        Returns
        -------
        ndarray
            :math:`\\ddot\\theta`.
        """
        return (self.mgl * sin_theta - self.b * omega - self.k * theta + torque + t_dist) / self.J


def nominal_realization(params: PendulumParams) -> ct.StateSpace:
    """Controllable canonical realization of :math:`P_n` returned by ``scipy.signal.tf2ss``.

    Built and checked once per nominal model (:math:`\\bar K_N, J, b, k`); the object is
    shared, so treat it as read-only.

    Every observer gain ``L`` in dob-env is expressed in this realization (MATLAB's
    ``tf2ss`` gives the same one):

    .. math:: A_p = \\begin{bmatrix} -b/J & -k/J \\\\ 1 & 0 \\end{bmatrix},\\;
              B_p = \\begin{bmatrix} 1 \\\\ 0 \\end{bmatrix},\\;
              C_p = [0,\\; \\bar K_N/J].

    Its states are :math:`x_p = (J/\\bar K_N)\\,[\\dot y,\\; y]`.

    Raises
    ------
    AssumptionError
        If :math:`P_n` is not minimum phase (A1) or :math:`(A_p, C_p)` not detectable (A2).
    """
    return _nominal_realization(params.K_N_nominal, params.J, params.b, params.k)


@lru_cache(maxsize=256)
def _nominal_realization(kn: float, J: float, b: float, k: float) -> ct.StateSpace:
    import control as ct
    from scipy import signal

    A, B, C, D = signal.tf2ss([kn], [J, b, k])
    sys = ct.ss(A, B, C, D)
    zeros = np.atleast_1d(ct.zeros(sys))
    if np.any(np.real(zeros) >= 0):
        raise AssumptionError("(A1)", f"nominal plant must be minimum phase, zeros {zeros}")
    check_detectable("(A2)", A, C)
    check_finite("plant realization", A)
    return sys


def nominal_zeros(params: PendulumParams) -> np.ndarray:
    """The zeros of :func:`nominal_realization` (``control.zeros``), computed once per model.

    Read-only; the (A4) check of every observer built on the model compares the internal
    model's eigenvalues with them.
    """
    return _nominal_zeros(params.K_N_nominal, params.J, params.b, params.k)


@lru_cache(maxsize=256)
def _nominal_zeros(kn: float, J: float, b: float, k: float) -> np.ndarray:
    import control as ct

    zeros = np.atleast_1d(ct.zeros(_nominal_realization(kn, J, b, k)))
    zeros.setflags(write=False)
    return zeros


def check_detectable(
    label: str, A: np.ndarray, C: np.ndarray, tol: float = 1e-9, eigenvalues=None
) -> None:
    """PBH test: ``[lambda I - A; C]`` has full column rank at every eigenvalue with Re >= 0.

    ``eigenvalues``: those of ``A`` (``numpy.linalg.eigvals(A)``) if the caller has them.
    The ranks are ``numpy.linalg.matrix_rank``'s (singular values above ``tol * scale``),
    the singular values of every PBH matrix from one batched SVD.
    """
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(A)))
    eig = np.linalg.eigvals(A) if eigenvalues is None else eigenvalues
    marginal = [lam for lam in eig if not lam.real < -tol * scale]
    if not marginal:
        return
    eye = np.eye(n)
    pbh = np.stack([np.vstack([lam * eye - A, C]) for lam in marginal])
    for lam, sv in zip(marginal, np.linalg.svd(pbh, compute_uv=False), strict=True):
        if np.count_nonzero(sv > tol * scale) < n:
            raise AssumptionError(label, f"mode at {lam:.6g} is not detectable from the output")
