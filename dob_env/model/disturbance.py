"""Exo-system (15) of the disturbance internal model, built from (23) and (35)-(36)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from dob_env.errors import AssumptionError, ConfigError, check_in_range, check_positive
from dob_env.model.plant import check_detectable

__all__ = ["ExoSystem", "ResonantMode", "paper_exo_system"]


@dataclass(frozen=True)
class ResonantMode:
    """A lightly damped mode :math:`\\omega^2/(s^2 + 2\\zeta\\omega s + \\omega^2)` with amplitude.

    Parameters
    ----------
    omega : float
        Natural frequency [rad/s], > 0.
    zeta : float
        Damping ratio, >= 0 (0 is a pure sinusoid).
    amplitude : float
        Output scaling :math:`A_2` of (23) and (36).
    """

    omega: float
    zeta: float = 0.0
    amplitude: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega", check_positive("exo.modes.omega", self.omega))
        object.__setattr__(
            self, "zeta", check_positive("exo.modes.zeta", self.zeta, allow_zero=True)
        )
        amp = check_in_range("exo.modes.amplitude", self.amplitude, -math.inf, math.inf)
        if amp == 0.0:
            raise ConfigError(
                "exo.modes.amplitude",
                "must be non-zero (the mode would be unobservable from w; for an undamped mode "
                "that violates (A3))",
            )
        object.__setattr__(self, "amplitude", amp)


@dataclass(frozen=True)
class ExoSystem:
    """Autonomous disturbance model :math:`\\dot x_w = A_w x_w,\\ w = C_w x_w`, eq. (15).

    Parameters
    ----------
    integrator_order : int
        Order :math:`n_{w1}` of :math:`W_1 = 1/s^{n_{w1}}` in (23); >= 1 so that
        :math:`A_w` has an eigenvalue at the origin (Theorem 1).
    integrator_amplitude : float
        Scaling :math:`A_1` of (23).
    modes : sequence of ResonantMode
        The resonant part :math:`W_2` of (23), one companion block per mode.

    Notes
    -----
    Each resonant block is the companion form :math:`[[0, 1], [-\\omega^2, -2\\zeta\\omega]]`.
    The paper's (36) prints the middle row of :math:`A_w` as ``[0 1 0]``; that matrix has no
    resonance at :math:`\\omega_w` (its eigenvalues are 0, 1 and :math:`-2\\zeta\\omega_w`, one
    of them unstable and none at :math:`\\pm j\\omega_w`). The row must be ``[0 0 1]``.
    The integrator chain is :math:`\\dot x_1 = x_2, \\dots, \\dot x_{n} = 0` read at
    :math:`x_1`, so :math:`C_w` carries :math:`A_1` on :math:`x_1` and :math:`A_2` on the
    first state of each mode, as in (36).
    """

    integrator_order: int = 1
    integrator_amplitude: float = 1.0
    modes: Sequence[ResonantMode] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        order = self.integrator_order
        if (
            isinstance(order, bool | np.bool_)
            or not isinstance(order, int | float | np.integer | np.floating)
            or not np.isfinite(order)
            or int(order) != order
        ):
            raise ConfigError("exo.integrator_order", f"must be an integer, got {order!r}")
        order = int(order)
        if order < 1:
            raise AssumptionError(
                "Theorem 1",
                f"A_w needs an eigenvalue at the origin: exo.integrator_order must be >= 1, got {order}",
            )
        amp = check_in_range(
            "exo.integrator_amplitude", self.integrator_amplitude, -math.inf, math.inf
        )
        if amp == 0.0:
            raise AssumptionError(
                "(A3)", "exo.integrator_amplitude = 0 makes the integrator undetectable"
            )
        modes = tuple(_as_mode(m, f"exo.modes[{i}]") for i, m in enumerate(self.modes))
        object.__setattr__(self, "integrator_order", order)
        object.__setattr__(self, "integrator_amplitude", amp)
        object.__setattr__(self, "modes", modes)
        check_detectable("(A3)", self.A, self.C, eigenvalues=self.eigenvalues)

    @property
    def n(self) -> int:
        """State dimension :math:`n_w`."""
        return self.integrator_order + 2 * len(self.modes)

    @cached_property
    def A(self) -> np.ndarray:
        """:math:`A_w` of (15) (built once per object, read-only).

        Block-diagonal: the integrator chain ``eye(order, k=1)``, then one companion block
        ``[[0, 1], [-omega^2, -2 zeta omega]]`` per mode (``scipy.linalg.block_diag`` of
        them, written out: its set-up cost more than the copy).
        """
        order = self.integrator_order
        A = np.zeros((self.n, self.n))
        A[:order, :order] = np.eye(order, k=1)
        for i, m in enumerate(self.modes):
            j = order + 2 * i
            A[j, j + 1] = 1.0
            A[j + 1, j] = -(m.omega**2)
            A[j + 1, j + 1] = -2.0 * m.zeta * m.omega
        A.setflags(write=False)
        return A

    @cached_property
    def eigenvalues(self) -> np.ndarray:
        """``numpy.linalg.eigvals(A)`` (computed once per object, read-only)."""
        eig = np.linalg.eigvals(self.A)
        eig.setflags(write=False)
        return eig

    @cached_property
    def C(self) -> np.ndarray:
        """:math:`C_w` of (15), shape ``(1, n_w)`` (built once per object, read-only)."""
        c = np.zeros((1, self.n))
        c[0, 0] = self.integrator_amplitude
        for i, m in enumerate(self.modes):
            c[0, self.integrator_order + 2 * i] = m.amplitude
        c.setflags(write=False)
        return c

    def with_last_mode(self, mode: ResonantMode) -> ExoSystem:
        r"""This exo-system with its last mode replaced by ``mode`` (as ``dataclasses.replace``).

        The (A3) check of :meth:`__post_init__` (an eigenvalue problem and the PBH test) is
        skipped where it provably passes: every block is observable on its own (the
        integrator chain read at its first state with :math:`A_1 \ne 0`, each companion
        block read at its first state with :math:`A_2 \ne 0`), and a block-diagonal pair
        of observable blocks with disjoint spectra is observable (PBH). With every
        :math:`\zeta < 1` a mode's eigenvalues are a complex pair, never 0, and two modes
        share one only if they are the same quadratic; so modes whose frequencies differ
        pairwise by more than 0.1 % give an observable, hence detectable, system. Closer
        ones take the full check. A gain schedule moves its reference mode this way every
        episode.
        """
        if not isinstance(mode, ResonantMode):
            raise ConfigError("exo.modes", f"expected a ResonantMode, got {mode!r}")
        if not self.modes:
            raise ConfigError("exo.modes", "there is no last mode to replace")
        modes = (*self.modes[:-1], mode)
        omegas = sorted(m.omega for m in modes)
        separated = all(m.zeta < 1.0 for m in modes) and all(
            b - a > 1e-3 * b for a, b in itertools.pairwise(omegas)
        )
        if not separated:
            return ExoSystem(self.integrator_order, self.integrator_amplitude, modes)
        out = object.__new__(ExoSystem)
        object.__setattr__(out, "integrator_order", self.integrator_order)
        object.__setattr__(out, "integrator_amplitude", self.integrator_amplitude)
        object.__setattr__(out, "modes", modes)
        return out

    def check_plant_zeros(self, plant_zeros) -> None:
        """(A4): no eigenvalue of :math:`A_w` may coincide with a zero of :math:`P_n`."""
        eig = self.eigenvalues
        for z in np.atleast_1d(plant_zeros):
            if np.any(np.abs(eig - z) <= 1e-9 * max(1.0, abs(z))):
                raise AssumptionError("(A4)", f"eigenvalue of A_w coincides with plant zero {z}")


def _as_mode(mode, field_name: str) -> ResonantMode:
    """A :class:`ResonantMode` from itself or from a mapping of its fields."""
    if isinstance(mode, ResonantMode):
        return mode
    if not isinstance(mode, Mapping):
        raise ConfigError(field_name, f"expected a ResonantMode or a mapping, got {mode!r}")
    unknown = set(mode) - {"omega", "zeta", "amplitude"}
    if unknown:
        raise ConfigError(
            f"{field_name}.{sorted(unknown)[0]}",
            "unknown key; allowed keys are ['amplitude', 'omega', 'zeta']",
        )
    if "omega" not in mode:
        raise ConfigError(f"{field_name}.omega", "missing")
    return ResonantMode(**mode)


def paper_exo_system() -> ExoSystem:
    """The exo-system (35)-(36): an integrator (A1 = 100) and 5 Hz, zeta = 0.002 (A2 = 500)."""
    return ExoSystem(
        integrator_order=1,
        integrator_amplitude=100.0,
        modes=(ResonantMode(omega=5.0 * 2.0 * np.pi, zeta=0.002, amplitude=500.0),),
    )
