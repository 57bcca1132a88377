"""Recorded closed-loop runs: the signals of every sample and the metrics of each loop."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dob_env.sim.kernel import SIGNAL_INDEX
from dob_env.sim.loop_state import LoopMetrics

__all__ = ["SimulationResult", "W2Extraction"]


@dataclass(frozen=True)
class SimulationResult:
    """Recorded closed-loop run(s): arrays of shape ``(T,)`` (single) or ``(N, T)`` (batch).

    Attributes
    ----------
    t : ndarray, shape (T,)
        Sample times :math:`t_k = k\\,dt`.
    y_ref, y, y_meas, omega : ndarray
        Reference, true angle θ, measured angle, true rate.
    e, e_true : ndarray
        Measured error :math:`y_{ref} - y_{meas}` (what the controller uses) and true
        tracking error :math:`y_{ref} - \\theta`.
    u, w_hat, v, torque, t_dist, ydot_hat, residual : ndarray
        Outer-controller output, DOB estimate ŵ, total control v (32), actuator output
        :math:`T_{in}`, disturbance, observer rate estimate, residual torque.
    y_hat, w_hat_modes : ndarray
        The observer's predicted output (innovation ``y_meas - y_hat``) and the part of ŵ
        its resonant modes explain.
    metrics : LoopMetrics
        Accumulated by the kernel (over the samples before divergence, if any).
    scenarios : tuple of Scenario
    gains : tuple of (ndarray or None)

    Notes
    -----
    After a divergence the arrays hold the frozen last good sample. The summary
    properties (``rms_e`` ...) are ``inf`` for a diverged loop; ``metrics`` keeps the
    values accumulated before it. Signal arrays are ``None`` when run with ``record=False``.
    """

    t: np.ndarray
    metrics: LoopMetrics
    scenarios: tuple
    gains: tuple
    y_ref: np.ndarray | None = None
    y: np.ndarray | None = None
    y_meas: np.ndarray | None = None
    omega: np.ndarray | None = None
    e: np.ndarray | None = None
    e_true: np.ndarray | None = None
    u: np.ndarray | None = None
    w_hat: np.ndarray | None = None
    v: np.ndarray | None = None
    torque: np.ndarray | None = None
    t_dist: np.ndarray | None = None
    ydot_hat: np.ndarray | None = None
    residual: np.ndarray | None = None
    y_hat: np.ndarray | None = None
    w_hat_modes: np.ndarray | None = None
    batched: bool = field(default=False)

    _FIELDS = (
        ("y_ref", "y_ref"),
        ("y", "theta"),
        ("y_meas", "y_meas"),
        ("omega", "omega"),
        ("e", "e"),
        ("e_true", "e_true"),
        ("u", "u"),
        ("w_hat", "w_hat"),
        ("v", "v"),
        ("torque", "torque"),
        ("t_dist", "t_dist"),
        ("ydot_hat", "ydot_hat"),
        ("residual", "residual"),
        ("y_hat", "y_hat"),
        ("w_hat_modes", "w_hat_modes"),
    )

    @classmethod
    def _from_traj(cls, t, traj, metrics, scenarios, gains, batched) -> SimulationResult:
        arrays = {}
        if traj is not None:
            for attr, sig in cls._FIELDS:
                col = traj[:, :, SIGNAL_INDEX[sig]]
                arrays[attr] = col if batched else col[0]
        return cls(
            t=t,
            metrics=metrics,
            scenarios=tuple(scenarios),
            gains=tuple(gains),
            batched=batched,
            **arrays,
        )

    def _summary(self, values: np.ndarray):
        out = np.where(self.metrics.diverged, np.inf, values)
        return out if self.batched else float(out[0])

    @property
    def rms_e(self):
        """RMS of the true tracking error :math:`y_{ref} - \\theta` (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_e)

    @property
    def max_abs_e(self):
        """Peak :math:`|y_{ref} - \\theta|` (``inf`` if diverged)."""
        return self._summary(self.metrics.max_abs_e)

    @property
    def rms_e_meas(self):
        """RMS of the measured error :math:`y_{ref} - y_{meas}` (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_e_meas)

    @property
    def rms_u(self):
        """RMS of the outer-controller output u (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_u)

    @property
    def rms_v(self):
        """RMS of the total control v of (32) (``inf`` if diverged)."""
        return self._summary(self.metrics.rms_v)

    @property
    def diverged(self):
        """Whether the loop(s) diverged."""
        d = self.metrics.diverged
        return d if self.batched else bool(d[0])

    @property
    def diverged_at(self):
        """Time of divergence [s], ``inf`` if none."""
        d = self.metrics.diverged_at
        return d if self.batched else float(d[0])

    def __len__(self) -> int:
        return len(self.scenarios)

    def __getitem__(self, i: int) -> SimulationResult:
        """Loop ``i`` of a batch, as a single result."""
        if not self.batched:
            raise TypeError("not a batched result")
        arrays = {}
        for attr, _ in self._FIELDS:
            a = getattr(self, attr)
            arrays[attr] = None if a is None else a[i]
        return SimulationResult(
            t=self.t,
            metrics=self.metrics[i],
            scenarios=(self.scenarios[i],),
            gains=(self.gains[i],),
            batched=False,
            **arrays,
        )


@dataclass(frozen=True)
class W2Extraction:
    """ŵ2 as the paper extracts it (§5.2): ŵ with :math:`T_{dist}` minus ŵ1 without it."""

    t: np.ndarray
    w_hat: np.ndarray
    w_hat1: np.ndarray
    w_hat2: np.ndarray
    t_dist: np.ndarray
