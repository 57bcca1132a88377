"""Shaping of a residual agent's correction, so that it cannot act where the base is exact.

The DOB's internal model makes the base loop exact at its lines: DC (the integrator), the
modes of the exo-system (the 5 Hz vibration) and, with a gain schedule, the episode's
reference line. A learned correction that carries power at those frequencies can only add
error there (issue 22: on case2 the learned seeds put 2-118 % of the base's settled error
power back at the reference line and 25-357 % at 5 Hz). ``correction_shaping`` filters the
agent's torque :math:`r_a` at the control rate before it reaches the loop,
:math:`r = F(z)\\,r_a`, with one of:

- ``"notch"``: a notch at every line of the episode's internal model (what the controller
  knows: the scenario's ``exo`` after the gain schedule put its mode at the reference line;
  never the draw's true disturbance frequency). A resonant mode at :math:`\\omega_i` gets
  :func:`scipy.signal.iirnotch` (width ``notch_width_hz``), the integrator a first-order
  Butterworth high-pass (:func:`scipy.signal.butter`) at half that width: a notch at DC of
  the same -3 dB width.
- ``"one_minus_q"``: the DOB's own sensitivity :math:`1 - Q(s, L)` of the episode's design
  (:meth:`dob_env.model.observer.AugmentedSystem.Q`), discretized at the control rate by the
  matched pole-zero map :math:`z = e^{sT}`. Its zeros are the internal model's eigenvalues
  (:math:`1 - Q = \\Delta_w r/\\Delta`, :mod:`dob_env.analysis.freqresp`), so they land on
  the unit circle at the same lines; the gain is :math:`e^{-T(\\sum z_i - \\sum p_i)/2}`,
  which makes each factor :math:`(e^{j\\omega T} - e^{z T})` equal to
  :math:`T(j\\omega - z)` up to :math:`\\sinh(x)/x`, :math:`x = (j\\omega - z)T/2`, so the
  discrete response follows the continuous one to second order in :math:`\\omega T`.

Both are cascades of second-order sections (``sos`` rows ``[b0 b1 b2 1 a1 a2]``, as
:mod:`scipy.signal`), run by :class:`CorrectionShaper` in transposed direct form II, per
env, the state starting at zero with each episode. Hand-written because the envs need one
step per control period for many envs with per-env coefficients, which
:func:`scipy.signal.sosfilt` does not do; ``tests/test_correction_shaping.py`` checks it
against :func:`scipy.signal.sosfilt`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dob_env.errors import ConfigError
from dob_env.model.disturbance import ExoSystem
from dob_env.model.observer import nominal_augmented, nominal_key

__all__ = [
    "CORRECTION_SHAPINGS",
    "DEFAULT_NOTCH_WIDTH_HZ",
    "CorrectionShaper",
    "check_shaping",
    "internal_model_lines",
    "notch_sos",
    "one_minus_q_sos",
    "shaping_sos",
]

#: Choices of ``correction_shaping``.
CORRECTION_SHAPINGS = ("none", "notch", "one_minus_q")
#: Default -3 dB width of each notch [Hz].
DEFAULT_NOTCH_WIDTH_HZ = 0.2
#: The identity section (padding of cascades with fewer sections).
_IDENTITY = np.array([1.0, 0.0, 0.0, 1.0, 0.0, 0.0])


def check_shaping(kind, width_hz, control_dt: float) -> tuple[str, float]:
    """Validated ``(correction_shaping, notch_width_hz)``; errors name the argument."""
    if not isinstance(kind, str) or kind not in CORRECTION_SHAPINGS:
        raise ConfigError(
            "correction_shaping", f"must be one of {list(CORRECTION_SHAPINGS)}, got {kind!r}"
        )
    if isinstance(width_hz, bool) or not isinstance(width_hz, int | float | np.floating):
        raise ConfigError("notch_width_hz", f"expected a number [Hz], got {width_hz!r}")
    w = float(width_hz)
    nyquist = 0.5 / control_dt
    if not math.isfinite(w) or w <= 0.0 or w >= 0.5 * nyquist:
        raise ConfigError(
            "notch_width_hz",
            f"must be in (0, {0.5 * nyquist:g}) Hz (a quarter of the control rate), got {w!r}",
        )
    return kind, w


def internal_model_lines(exo: ExoSystem) -> tuple[float, ...]:
    """The lines [rad/s] at which an internal model makes the DOB exact: 0, then each mode's ω."""
    lines = [0.0] if exo.integrator_order >= 1 else []
    return (*lines, *(float(m.omega) for m in exo.modes))


def notch_sos(lines: Sequence[float], width_hz: float, control_dt: float) -> np.ndarray:
    """Second-order sections of notches at ``lines`` [rad/s] of ``width_hz`` each.

    A line at 0 is a first-order Butterworth high-pass at ``width_hz / 2`` (gain 1 at
    Nyquist, 0 at DC); every other line below Nyquist a :func:`scipy.signal.iirnotch` of
    quality ``f / width_hz``. Lines at or above Nyquist (none for the shipped models) raise.
    """
    from scipy import signal  # on first use: importing the envs does not load SciPy's signal

    fs = 1.0 / control_dt
    rows = []
    for w in lines:
        f = float(w) / (2.0 * math.pi)
        if f == 0.0:
            b, a = signal.butter(1, 0.5 * width_hz, btype="highpass", fs=fs)
            rows.append([b[0], b[1], 0.0, 1.0, a[1] / a[0], 0.0])
            continue
        if not 0.0 < f < 0.5 * fs:
            raise ConfigError(
                "correction_shaping", f"a line at {f:g} Hz is not below Nyquist ({0.5 * fs:g} Hz)"
            )
        b, a = signal.iirnotch(f, f / width_hz, fs=fs)
        rows.append(np.concatenate([b / a[0], a / a[0]]))
    if not rows:
        return _IDENTITY[None].copy()
    return np.array(rows, dtype=float)


def one_minus_q_sos(exo: ExoSystem, plant, gain, control_dt: float) -> np.ndarray:
    """Second-order sections of :math:`1 - Q(z)`: the design's :math:`1 - Q(s, L)` matched at ``control_dt``.

    Parameters
    ----------
    exo : ExoSystem
        The episode's internal model (with a schedule: its modes, the last at the reference).
    plant : PendulumParams
        The scenario's plant (its nominal model builds the observer).
    gain : array_like
        The observer gain L (``tf2ss``).
    control_dt : float
        The sample time T [s] of the correction.
    """
    from scipy import signal

    aug = nominal_augmented(*nominal_key(plant, exo))
    A = aug.error_matrix(gain)
    # 1 - Q = 1 + C̃w (sI - A)^{-1} B̃: D = 1, so its zeros are the eigenvalues of A - B̃ C̃w
    Bq, Cq = aug.B, aug.Cw  # Q = Cw (sI - A)^{-1} (-B)
    poles = np.linalg.eigvals(A)
    zeros = np.linalg.eigvals(A - Bq @ Cq)
    T = float(control_dt)
    k = math.exp(-0.5 * T * float(np.sum(zeros).real - np.sum(poles).real))
    return signal.zpk2sos(np.exp(zeros * T), np.exp(poles * T), k)


def shaping_sos(kind: str, scenario, gain, control_dt: float, width_hz: float) -> np.ndarray:
    """The sections of one episode: its scenario (internal model resolved) and observer gain."""
    if kind == "none":
        return _IDENTITY[None].copy()
    if kind == "notch":
        return notch_sos(internal_model_lines(scenario.exo), width_hz, control_dt)
    if gain is None:
        raise ConfigError("correction_shaping", "'one_minus_q' needs a DOB (controller 'none')")
    return one_minus_q_sos(scenario.exo, scenario.plant, gain, control_dt)


class CorrectionShaper:
    """The correction filter of ``n_envs`` envs (``None``: the single env, Python floats).

    Parameters
    ----------
    kind : str
        One of :data:`CORRECTION_SHAPINGS` (not ``"none"``: then no shaper is built).
    control_dt, width_hz : float
        The control period [s] and the notches' width [Hz].
    n_envs : int or None
        The number of envs.
    """

    def __init__(self, kind: str, control_dt: float, width_hz: float, n_envs: int | None):
        self.kind, self.control_dt, self.width_hz = kind, float(control_dt), float(width_hz)
        self.n_envs = n_envs
        self._cache: dict[tuple, np.ndarray] = {}
        n = 1 if n_envs is None else int(n_envs)
        self.sos = np.tile(_IDENTITY, (n, 1, 1))  # (N, sections, 6)
        self.zi = np.zeros((n, 1, 2))
        self._rows: list[tuple[float, ...]] = []  # the single env's sections, as floats
        self._z: list[list[float]] = []

    def _episode_sos(self, scenario, gain) -> np.ndarray:
        key = (
            nominal_key(scenario.plant, scenario.exo),
            None if gain is None else tuple(np.asarray(gain, float).ravel().tolist()),
        )
        sos = self._cache.get(key)
        if sos is None:
            sos = shaping_sos(self.kind, scenario, gain, self.control_dt, self.width_hz)
            self._cache[key] = sos
        return sos

    def start(self, idx, scenarios: Sequence, gains: Sequence) -> None:
        """Coefficients of the new episodes of envs ``idx`` (``[0]`` single), state at zero."""
        idx = [0] if self.n_envs is None else [int(i) for i in idx]
        new = [self._episode_sos(s, g) for s, g in zip(scenarios, gains, strict=True)]
        width = max(sec.shape[0] for sec in new)
        if width > self.sos.shape[1]:
            pad = np.tile(_IDENTITY, (self.sos.shape[0], width - self.sos.shape[1], 1))
            self.sos = np.concatenate([self.sos, pad], axis=1)
            self.zi = np.concatenate([self.zi, np.zeros((self.zi.shape[0], pad.shape[1], 2))], 1)
        for i, sec in zip(idx, new, strict=True):
            self.sos[i] = _IDENTITY
            self.sos[i, : sec.shape[0]] = sec
            self.zi[i] = 0.0
        if self.n_envs is None:
            self._rows = [tuple(r) for r in new[0].tolist()]
            self._z = [[0.0, 0.0] for _ in self._rows]

    def step1(self, x: float) -> float:
        """One sample of the single env's filter."""
        for (b0, b1, b2, _, a1, a2), z in zip(self._rows, self._z, strict=True):
            y = b0 * x + z[0]
            z[0] = b1 * x - a1 * y + z[1]
            z[1] = b2 * x - a2 * y
            x = y
        return x

    def step(self, x: np.ndarray) -> np.ndarray:
        """One sample of every env's filter: ``x`` of shape ``(N,)``, a new array out."""
        x = np.array(x, dtype=float)
        sos, zi = self.sos, self.zi
        for k in range(sos.shape[1]):
            c = sos[:, k]
            z = zi[:, k]
            y = c[:, 0] * x + z[:, 0]
            z[:, 0] = c[:, 1] * x - c[:, 4] * y + z[:, 1]
            z[:, 1] = c[:, 2] * x - c[:, 5] * y
            x = y
        return x
