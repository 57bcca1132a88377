"""Extended Luenberger observer (16)-(20) and the DOB filters Q(s, L) = G1, G2 it induces."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import expm

from dob_env.errors import AssumptionError, ConfigError, check_finite
from dob_env.model.disturbance import ExoSystem
from dob_env.model.plant import (
    PendulumParams,
    check_detectable,
    nominal_realization,
    nominal_zeros,
)

if TYPE_CHECKING:
    import control as ct

__all__ = [
    "REALIZATION",
    "AugmentedSystem",
    "consistent_state",
    "nominal_augmented",
    "nominal_key",
]

#: Name of the coordinates every observer gain ``L`` of dob-env is expressed in.
REALIZATION = "tf2ss"


@dataclass(frozen=True, eq=False)
class AugmentedSystem:
    """Nominal plant plus exo-system, eq. (16), and the observer built on it.

    Parameters
    ----------
    plant : PendulumParams
        Gives the nominal plant :math:`P_n` in its ``tf2ss`` realization
        (see :func:`dob_env.model.plant.nominal_realization`).
    exo : ExoSystem
        Internal model of the disturbance.

    Notes
    -----
    State :math:`\\tilde x = [x_p; x_w]` with

    .. math:: \\tilde A = \\begin{bmatrix} A_p & B_p C_w \\\\ 0 & A_w \\end{bmatrix},\\;
              \\tilde B = \\begin{bmatrix} B_p \\\\ 0 \\end{bmatrix},\\;
              \\tilde C = [C_p\\ 0],\\; \\tilde C_w = [0\\ C_w].

    Every gain ``L`` (shape ``(n_p + n_w,)``) is in the ``tf2ss`` realization of
    :math:`P_n` (``C_p = [0, \\bar K_N/J]``), the coordinates of the paper's
    :math:`L_0` and :math:`L`.
    """

    plant: PendulumParams
    exo: ExoSystem

    def __post_init__(self) -> None:
        self.exo.check_plant_zeros(nominal_zeros(self.plant))
        check_detectable("(17)", self.A, self.C)
        if not np.any(np.abs(self.exo.eigenvalues) <= 1e-12):
            raise AssumptionError("Theorem 1", "A_w must have an eigenvalue at the origin")

    @cached_property
    def plant_ss(self) -> ct.StateSpace:
        """:math:`P_n` in the ``tf2ss`` realization."""
        return nominal_realization(self.plant)

    @property
    def n_p(self) -> int:
        """Plant order."""
        return self.plant_ss.nstates

    @property
    def n(self) -> int:
        """Augmented order :math:`n_p + n_w`."""
        return self.n_p + self.exo.n

    @cached_property
    def A(self) -> np.ndarray:
        """:math:`\\tilde A` of (16b)."""
        Ap, Bp = np.asarray(self.plant_ss.A), np.asarray(self.plant_ss.B)
        Aw, Cw = self.exo.A, self.exo.C
        top = np.hstack([Ap, Bp @ Cw])
        bottom = np.hstack([np.zeros((Aw.shape[0], Ap.shape[1])), Aw])
        return np.vstack([top, bottom])

    @cached_property
    def B(self) -> np.ndarray:
        """:math:`\\tilde B` of (16b), shape ``(n, 1)``."""
        return np.vstack([np.asarray(self.plant_ss.B), np.zeros((self.exo.n, 1))])

    @cached_property
    def C(self) -> np.ndarray:
        """:math:`\\tilde C` of (16b), shape ``(1, n)``."""
        return np.hstack([np.asarray(self.plant_ss.C), np.zeros((1, self.exo.n))])

    @cached_property
    def Cw(self) -> np.ndarray:
        """:math:`\\tilde C_w = [0\\ C_w]` of (20), shape ``(1, n)``: reads :math:`\\hat w`."""
        return np.hstack([np.zeros((1, self.n_p)), self.exo.C])

    def check_gain(self, L, field: str = "L") -> np.ndarray:
        """Return ``L`` as a float vector of length ``n``, or raise naming ``field``."""
        arr = check_finite(field, L).ravel()
        if arr.shape != (self.n,):
            raise ConfigError(
                field, f"expected {self.n} entries ({REALIZATION} realization), got {arr.size}"
            )
        return arr

    def error_matrix(self, L) -> np.ndarray:
        """Observer error dynamics :math:`\\tilde A - L \\tilde C` of (18)."""
        L = self.check_gain(L)
        return self.A - np.outer(L, self.C)

    def place(self, poles: Sequence[complex]) -> np.ndarray:
        """Gain ``L`` placing the eigenvalues of :math:`\\tilde A - L\\tilde C` at ``poles``.

        Uses :func:`control.place` on the dual pair. For the paper's poles
        ``{-8, -12, -18, -24, -34}`` this gives :math:`L_0` of §5.
        """
        import control as ct

        poles = np.asarray(poles, dtype=complex).ravel()
        if poles.size != self.n:
            raise ConfigError("poles", f"expected {self.n} poles, got {poles.size}")
        check_finite("poles", np.concatenate([poles.real, poles.imag]))
        return np.asarray(ct.place(self.A.T, self.C.T, poles)).T.ravel()

    def observer_ss(self, L) -> ct.StateSpace:
        """The observer (18) as a system with inputs ``[v, y]`` and output :math:`\\hat w`."""
        import control as ct

        A = self.error_matrix(L)
        B = np.hstack([self.B, self.check_gain(L).reshape(-1, 1)])
        return ct.ss(A, B, self.Cw, np.zeros((1, 2)))

    def Q(self, L) -> ct.StateSpace:
        """:math:`Q(s, L) = G_1(s) = \\tilde C_w (sI - \\tilde A + L\\tilde C)^{-1}(-\\tilde B)`, (20)."""
        import control as ct

        return ct.ss(self.error_matrix(L), -self.B, self.Cw, 0.0)

    def G2(self, L) -> ct.StateSpace:
        """:math:`G_2(s) = \\tilde C_w (sI - \\tilde A + L\\tilde C)^{-1} L` of (20)."""
        import control as ct

        L = self.check_gain(L)
        return ct.ss(self.error_matrix(L), L.reshape(-1, 1), self.Cw, 0.0)

    def readouts(self, lookahead: float = 0.0) -> np.ndarray:
        """The observer's readouts ``[C̃w; C_rate; C̃; C̃w_modes]``, shape ``(4, n)``.

        Rows: :math:`\\hat w = \\tilde C_w \\hat x`; the rate estimate
        :math:`\\hat{\\dot y} = [C_p A_p,\\ 0]\\hat x` (relative degree 2,
        :math:`C_p B_p = 0`, so :math:`\\dot y = C_p A_p x_p`; for the pendulum
        :math:`\\hat x_p[0]\\,\\bar K_N/J`); the predicted output
        :math:`\\hat y = \\tilde C \\hat x`; and the part of :math:`\\hat w` the internal
        model's resonant modes explain (:math:`\\hat w_2` of (23): :math:`\\tilde C_w`
        without its integrator entries).

        Parameters
        ----------
        lookahead : float
            Time :math:`h \\ge 0` [s] ahead at which :math:`\\hat w` (and its modes' part)
            is read: :math:`[0\\ \\ C_w e^{A_w h}]\\hat x`, the internal model's own
            prediction of the disturbance (0: the paper's :math:`\\tilde C_w \\hat x`).
        """
        h = check_finite("w_hat_lookahead", lookahead).item()
        if h < 0:
            raise ConfigError("w_hat_lookahead", f"must be >= 0, got {h}")
        Ap, Cp = np.asarray(self.plant_ss.A), np.asarray(self.plant_ss.C)
        cw = np.asarray(self.Cw, dtype=float)[0].copy()
        if h > 0.0:
            cw[self.n_p :] = (self.exo.C @ expm(self.exo.A * h))[0]
        rate = np.zeros(self.n)
        rate[: self.n_p] = (Cp @ Ap)[0]
        modes = cw.copy()
        modes[self.n_p : self.n_p + self.exo.integrator_order] = 0.0
        return np.vstack([cw, rate, np.asarray(self.C, dtype=float)[0], modes])

    def consistent_state(self, y, ydot) -> np.ndarray:
        """Observer state :math:`\\hat{\\tilde x}` matching an output and its rate, no disturbance.

        Solves :math:`C_p \\hat x_p = y`, :math:`C_p A_p \\hat x_p = \\dot y` (the plant has
        relative degree 2, so :math:`\\dot y = C_p A_p x_p`) and sets :math:`\\hat x_w = 0`.

        Parameters
        ----------
        y, ydot : float or ndarray, shape (N,)
            Output and output rate.

        Returns
        -------
        ndarray, shape (n,) or (N, n)
            In the ``tf2ss`` realization (for the paper's plant
            :math:`\\hat x_p = [J\\dot y, J y]/\\bar K_N`).
        """
        return consistent_state(self.plant_ss, self.n, y, ydot)

    def eigenvalues(self, L) -> np.ndarray:
        """Eigenvalues of :math:`\\tilde A - L\\tilde C`."""
        return np.linalg.eigvals(self.error_matrix(L))


def consistent_state(plant_ss: ct.StateSpace, n: int, y, ydot) -> np.ndarray:
    """:meth:`AugmentedSystem.consistent_state` of an observer of order ``n`` on ``plant_ss``.

    It needs only the plant's realization and the order, so a loop that installs a
    scheduled observer (whose internal model changes every episode) does not build the
    augmented system to start it.
    """
    Ap, Cp = np.asarray(plant_ss.A), np.asarray(plant_ss.C)
    obsv = np.vstack([Cp, Cp @ Ap])  # invertible: (A2) and relative degree 2
    y, ydot = np.broadcast_arrays(check_finite("y", y), check_finite("ydot", ydot))
    xp = np.linalg.solve(obsv, np.vstack([y.ravel(), ydot.ravel()]))  # (n_p, N)
    out = np.zeros((y.size, n))
    out[:, : Ap.shape[0]] = xp.T
    return out[0] if y.ndim == 0 else out


#: Augmented systems kept by :func:`nominal_augmented` (a bench's mass reset of 1024 envs
#: builds each one once between drawing the scenarios and installing their observers).
NOMINAL_CACHE_SIZE = 2048


def nominal_key(plant: PendulumParams, exo: ExoSystem) -> tuple:
    """What an observer depends on: the nominal model (m, l, b, k, K̄N) and the exo-system.

    The arguments of :func:`nominal_augmented`, and the key of every memo of observer gains.
    """
    return (plant.m, plant.l, plant.b, plant.k, plant.K_N_nominal, exo)


@lru_cache(maxsize=NOMINAL_CACHE_SIZE)
def nominal_augmented(
    m: float, l: float, b: float, k: float, K_N_nominal: float, exo: ExoSystem
) -> AugmentedSystem:
    """The augmented system (16) of a nominal model and ``exo``, built once.

    :class:`AugmentedSystem` depends on the plant only through its nominal model
    (:math:`m, l, b, k, \\bar K_N`), and building one checks (A1)-(A3) (a few
    milliseconds), so the envs, the gain schedule and the simulator share one object per
    nominal model and internal model (an LRU cache of :data:`NOMINAL_CACHE_SIZE`). Its
    ``plant`` has :math:`K_N = \\bar K_N`.

    Examples
    --------
    >>> aug = nominal_augmented(*nominal_key(scenario.plant, scenario.exo))  # doctest: +SKIP
    """
    plant = PendulumParams(m=m, l=l, b=b, k=k, K_N=K_N_nominal, K_N_nominal=K_N_nominal)
    return AugmentedSystem(plant, exo)
