"""Waveforms of the benchmark's signal families, each with its exact derivatives.

References are known to the controller in advance, so every reference waveform gives its
value and its first three derivatives in closed form (the 2-DOF feedforward needs
:math:`\\dot y, \\ddot y` and the direction of :math:`\\dddot y`). Disturbance waveforms
need only their value. Every waveform is a frozen, validated dataclass (a YAML section, see
:class:`dob_env.model.signals.ReferenceConfig` and
:class:`dob_env.model.signals.DisturbanceConfig`), evaluated on scalars or arrays.

Transitions (steps, ramp corners) use the minimum-jerk quintic
:math:`p(s) = 10 s^3 - 15 s^4 + 6 s^5` on :math:`s \\in [0, 1]` (Flash & Hogan 1985), whose
first and second derivatives vanish at both ends: :math:`\\dot y` and :math:`\\ddot y` are
continuous, :math:`\\dddot y` bounded.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from dob_env.errors import (
    ConfigError,
    check_finite,
    check_int,
    check_positive,
    check_real,
    relocated,
    short_repr,
)
from dob_env.units import TWO_PI

__all__ = [
    "CHIRP_METHODS",
    "NOISE_GRID_DT",
    "NOISE_MIN_BANDWIDTH_HZ",
    "PULSE_SHAPES",
    "Chirp",
    "ColoredNoise",
    "Drift",
    "Line",
    "MultiSine",
    "Pulse",
    "Ramp",
    "Steps",
    "butter2_sos",
    "butter2_white_gain",
    "minimum_jerk",
]

#: Frequency sweeps of :class:`Chirp`.
CHIRP_METHODS = ("linear", "log")
#: Shapes of :class:`Pulse`.
PULSE_SHAPES = ("rect", "half_sine")
#: Grid [s] on which :class:`ColoredNoise` is generated (linear between its points).
NOISE_GRID_DT = 5e-4
#: Samples per generated block of :class:`ColoredNoise` (each block has its own seed): 4.1 s.
_NOISE_BLOCK = 1 << 13
#: Lowest ``bandwidth_hz`` of :class:`ColoredNoise` [Hz]. Its time constant
#: :math:`1/(2\pi\,0.1) = 1.6` s is a fraction of an episode (4-10 s); slower noise is a
#: drift within an episode, which the ``drift``, ``steps`` and ``ramp`` sections describe.
#: Its start-up (the impulse response of the exact gain, 40 time constants, and a burn-in of
#: ten) filters :math:`10^5/` ``bandwidth_hz`` grid samples: :math:`10^6` (8 MB, 40 ms) here,
#: against 80e9 (596 GiB) at 1e-6 Hz.
NOISE_MIN_BANDWIDTH_HZ = 0.1


def _check_order(order: int) -> int:
    return check_int("order", order, 0, 3)


def minimum_jerk(s, order: int = 0):
    """The quintic :math:`p(s)` (0 below 0, 1 above 1) or its ``order``-th derivative in ``s``.

    The polynomial is evaluated only where :math:`0 < s < 1` (a transition is short
    against an episode).
    """
    if order not in (0, 1, 2, 3):
        raise ConfigError("order", f"expected 0..3, got {order!r}")
    s = np.asarray(s, dtype=float)
    inside = (s > 0.0) & (s < 1.0)
    out = np.array(s >= 1.0, dtype=float) if order == 0 else np.zeros(s.shape)
    c = s[inside]
    if c.size:
        if order == 0:
            v = c * c * c * (10.0 + c * (-15.0 + 6.0 * c))
        elif order == 1:
            v = 30.0 * c * c * (1.0 - c) ** 2
        elif order == 2:
            v = 60.0 * c * (1.0 - c) * (1.0 - 2.0 * c)
        else:
            v = 60.0 - 360.0 * c + 360.0 * c * c
        out[inside] = v
    return out


def _integral_minimum_jerk(s, order: int):
    """:math:`Q(s) = \\int_0^s p` (0 below 0, :math:`s - 1/2` above 1) and its derivatives."""
    s = np.asarray(s, dtype=float)
    if order >= 1:
        return minimum_jerk(s, order - 1)
    c = np.clip(s, 0.0, 1.0)
    q = c**4 * (2.5 + c * (-3.0 + c))
    return np.where(s > 1.0, s - 0.5, q)


@dataclass(frozen=True)
class Line:
    """One line :math:`a \\sin(2\\pi f t + \\varphi)` of a :class:`MultiSine`."""

    amplitude: float = 0.0
    freq_hz: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        # bare names: the multisine that holds the line puts them at ``lines[i]``
        object.__setattr__(self, "amplitude", check_real("amplitude", self.amplitude))
        object.__setattr__(self, "freq_hz", check_positive("freq_hz", self.freq_hz))
        object.__setattr__(self, "phase", check_real("phase", self.phase))


@dataclass(frozen=True)
class MultiSine:
    """A sum of sines :math:`\\sum_i a_i \\sin(2\\pi f_i t + \\varphi_i)` (section ``multisine``)."""

    lines: tuple[Line, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.lines, Mapping):
            raise ConfigError(
                "multisine.lines",
                f"expected a list of lines, got a mapping with keys {short_repr(list(self.lines))}"
                " (an index into lines needs a multisine that has them)",
            )
        lines = []
        for i, ln in enumerate(self.lines):
            with relocated(f"multisine.lines[{i}]"):
                lines.append(_as(Line, ln, f"multisine.lines[{i}]"))
        lines = tuple(lines)
        if not lines:
            raise ConfigError("multisine.lines", "needs at least one line")
        object.__setattr__(self, "lines", lines)

    def __call__(self, t, order: int = 0):
        """Value (``order`` 0) or ``order``-th derivative at ``t``."""
        order = _check_order(order)
        t = np.asarray(t, dtype=float)
        out = np.zeros(t.shape)
        for ln in self.lines:
            w = TWO_PI * ln.freq_hz
            out = out + ln.amplitude * w**order * np.sin(w * t + ln.phase + order * 0.5 * math.pi)
        return out

    @property
    def max_freq_hz(self) -> float:
        """Highest line frequency."""
        return max(ln.freq_hz for ln in self.lines)


@dataclass(frozen=True)
class Steps:
    """Set-points: ``values[i]`` from ``times[i]`` on, each transition minimum-jerk (section ``steps``).

    Parameters
    ----------
    times : tuple of float
        Start of each transition [s], increasing, >= 0.
    values : tuple of float
        The level after each transition.
    initial : float
        The level before the first transition.
    transition : float
        Duration [s] of each transition; 0 is a jump at ``times[i]`` (disturbances only:
        a reference needs bounded derivatives).
    """

    times: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    initial: float = 0.0
    transition: float = 0.2

    def __post_init__(self) -> None:
        times = check_finite("steps.times", self.times).ravel()
        values = check_finite("steps.values", self.values).ravel()
        if times.size == 0:
            raise ConfigError("steps.times", "needs at least one step")
        if values.size != times.size:
            raise ConfigError(
                "steps.values", f"expected {times.size} values (one per time), got {values.size}"
            )
        if np.any(times < 0) or np.any(np.diff(times) <= 0):
            raise ConfigError(
                "steps.times", f"must be >= 0 and increasing, got {short_repr(times.tolist())}"
            )
        object.__setattr__(self, "times", tuple(float(v) for v in times))
        object.__setattr__(self, "values", tuple(float(v) for v in values))
        object.__setattr__(self, "initial", check_real("steps.initial", self.initial))
        object.__setattr__(
            self, "transition", check_positive("steps.transition", self.transition, allow_zero=True)
        )

    def __call__(self, t, order: int = 0):
        """Value or ``order``-th derivative (a jump has none: its derivatives are 0)."""
        order = _check_order(order)
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.initial if order == 0 else 0.0)
        prev = self.initial
        T = self.transition
        for t0, v in zip(self.times, self.values, strict=True):
            jump = v - prev
            if T > 0:
                out = out + jump * minimum_jerk((t - t0) / T, order) / T**order
            elif order == 0:
                out = out + jump * (t >= t0)
            prev = v
        return out


@dataclass(frozen=True)
class Chirp:
    """A sweep :math:`a \\sin(\\phi(t) + \\varphi)` from ``f0_hz`` to ``f1_hz`` (section ``chirp``).

    The instantaneous frequency is ``f0_hz`` before ``start``, sweeps linearly or
    logarithmically to ``f1_hz`` over ``duration`` seconds, and stays at ``f1_hz`` after.
    """

    amplitude: float = 0.0
    f0_hz: float = 0.5
    f1_hz: float = 2.0
    start: float = 0.0
    duration: float = 4.0
    method: str = "linear"
    phase: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", check_real("chirp.amplitude", self.amplitude))
        object.__setattr__(self, "f0_hz", check_positive("chirp.f0_hz", self.f0_hz))
        object.__setattr__(self, "f1_hz", check_positive("chirp.f1_hz", self.f1_hz))
        object.__setattr__(
            self, "start", check_positive("chirp.start", self.start, allow_zero=True)
        )
        object.__setattr__(self, "duration", check_positive("chirp.duration", self.duration))
        if self.method not in CHIRP_METHODS:
            raise ConfigError(
                "chirp.method",
                f"must be one of {list(CHIRP_METHODS)}, got {short_repr(self.method)}",
            )
        object.__setattr__(self, "phase", check_real("chirp.phase", self.phase))

    @property
    def max_freq_hz(self) -> float:
        """Highest instantaneous frequency."""
        return max(self.f0_hz, self.f1_hz)

    def _phase(self, t):
        """:math:`\\phi` and its first three derivatives at ``t``."""
        tau = np.asarray(t, dtype=float) - self.start
        D, f0, f1 = self.duration, self.f0_hz, self.f1_hz
        u = np.clip(tau, 0.0, D)
        inside = (tau > 0.0) & (tau < D)
        if self.method == "linear":
            k = (f1 - f0) / D
            f = f0 + k * u
            fd = np.where(inside, k, 0.0)
            fdd = np.zeros(tau.shape)
            cycles = f0 * u + 0.5 * k * u * u
        else:
            beta = math.log(f1 / f0) / D
            f = f0 * np.exp(beta * u)
            fd = np.where(inside, beta * f, 0.0)
            fdd = np.where(inside, beta * beta * f, 0.0)
            cycles = f0 * np.expm1(beta * u) / beta if beta != 0.0 else f0 * u
        cycles = (
            cycles + np.where(tau < 0.0, f0 * tau, 0.0) + np.where(tau > D, f1 * (tau - D), 0.0)
        )
        return TWO_PI * cycles, TWO_PI * f, TWO_PI * fd, TWO_PI * fdd

    def __call__(self, t, order: int = 0):
        """Value or ``order``-th derivative (chain rule through :math:`\\phi`)."""
        order = _check_order(order)
        phi, p1, p2, p3 = self._phase(t)
        x = phi + self.phase
        s, c, a = np.sin(x), np.cos(x), self.amplitude
        if order == 0:
            return a * s
        if order == 1:
            return a * c * p1
        if order == 2:
            return a * (c * p2 - s * p1 * p1)
        return a * (c * p3 - 3.0 * s * p1 * p2 - c * p1**3)


@dataclass(frozen=True)
class Ramp:
    """A ramp of ``slope`` from ``start`` to ``stop``, corners smoothed over ``corner`` (section ``ramp``).

    Its rate is ``slope`` times the difference of two minimum-jerk steps, so the angle,
    rate and acceleration are continuous and the jerk bounded.
    """

    slope: float = 0.0
    start: float = 0.5
    stop: float = 2.0
    corner: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "slope", check_real("ramp.slope", self.slope))
        object.__setattr__(self, "start", check_positive("ramp.start", self.start, allow_zero=True))
        object.__setattr__(self, "stop", check_real("ramp.stop", self.stop))
        if self.stop <= self.start:
            raise ConfigError("ramp.stop", f"must be > start ({self.start}), got {self.stop}")
        object.__setattr__(self, "corner", check_positive("ramp.corner", self.corner))

    def __call__(self, t, order: int = 0):
        """Value or ``order``-th derivative."""
        order = _check_order(order)
        t = np.asarray(t, dtype=float)
        c = self.corner
        scale = self.slope * c ** (1 - order)
        return scale * (
            _integral_minimum_jerk((t - self.start) / c, order)
            - _integral_minimum_jerk((t - self.stop) / c, order)
        )


@dataclass(frozen=True)
class Pulse:
    """A pulse of ``amplitude`` on ``[start, start + width)`` (section ``pulse``, disturbances)."""

    amplitude: float = 0.0
    start: float = 1.0
    width: float = 0.1
    shape: str = "rect"

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", check_real("pulse.amplitude", self.amplitude))
        object.__setattr__(
            self, "start", check_positive("pulse.start", self.start, allow_zero=True)
        )
        object.__setattr__(self, "width", check_positive("pulse.width", self.width))
        if self.shape not in PULSE_SHAPES:
            raise ConfigError(
                "pulse.shape", f"must be one of {list(PULSE_SHAPES)}, got {short_repr(self.shape)}"
            )

    def __call__(self, t):
        """Value at ``t``."""
        t = np.asarray(t, dtype=float)
        s = (t - self.start) / self.width
        on = (s >= 0.0) & (s < 1.0)
        if self.shape == "rect":
            return np.where(on, self.amplitude, 0.0)
        return np.where(on, self.amplitude * np.sin(math.pi * np.clip(s, 0.0, 1.0)), 0.0)


@dataclass(frozen=True)
class ColoredNoise:
    """Band-limited colored noise (section ``noise``, disturbances).

    Seeded white noise on a :data:`NOISE_GRID_DT` grid through a Butterworth low-pass of
    ``order`` and cut-off ``bandwidth_hz`` (``scipy.signal``), scaled to ``rms`` by the
    filter's exact white-noise gain, stationary from the start (a burn-in of ten time
    constants), and linear between the grid points. The ``seed`` makes the realization a
    function of the scenario alone: a distribution draws it from the episode's generator.
    """

    rms: float = 0.0
    bandwidth_hz: float = 5.0
    order: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "rms", check_positive("noise.rms", self.rms, allow_zero=True))
        bw = check_positive("noise.bandwidth_hz", self.bandwidth_hz)
        if bw < NOISE_MIN_BANDWIDTH_HZ:
            raise ConfigError(
                "noise.bandwidth_hz",
                f"must be at least {NOISE_MIN_BANDWIDTH_HZ:g} Hz (slower noise is a drift within"
                f" an episode and its filter's start-up grows as 1/bandwidth), got {bw:g}",
            )
        if bw >= 0.25 / NOISE_GRID_DT:
            raise ConfigError(
                "noise.bandwidth_hz",
                f"must be below {0.25 / NOISE_GRID_DT:g} Hz (half the grid's Nyquist), got {bw}",
            )
        object.__setattr__(self, "bandwidth_hz", bw)
        for name, low, high in (("order", 1, 8), ("seed", 0, 2**63 - 1)):
            object.__setattr__(
                self, name, check_int(f"noise.{name}", getattr(self, name), low, high)
            )

    def samples(self, n: int) -> np.ndarray:
        """The first ``n`` grid values (unit RMS before scaling), deterministic in the seed."""
        blocks = -(-int(n) // _NOISE_BLOCK)
        return _noise_blocks(self.bandwidth_hz, self.order, self.seed, blocks)[:n]

    def __call__(self, t):
        """Value at ``t`` (linear between the grid points)."""
        t = np.asarray(t, dtype=float)
        if self.rms == 0.0:
            return np.zeros(t.shape)
        if np.any(t < 0):
            raise ConfigError("t", "colored noise is defined for t >= 0")
        pos = t / NOISE_GRID_DT
        n = int(np.max(pos, initial=0.0)) + 2
        grid = self.samples(n)
        i = np.minimum(np.floor(pos).astype(np.int64), n - 2)
        frac = pos - i
        return self.rms * (grid[i] + frac * (grid[i + 1] - grid[i]))


def butter2_sos(bandwidth_hz: float, fs: float) -> np.ndarray:
    r"""The 2nd-order Butterworth low-pass of ``scipy.signal.butter(2, ..., output="sos")``.

    In closed form: the bilinear transform with pre-warping, :math:`K = \tan(\pi f_c/f_s)`,
    :math:`D = 1 + \sqrt 2 K + K^2`, :math:`b = (K^2/D)\,[1, 2, 1]`,
    :math:`a = [1,\ 2(K^2 - 1)/D,\ (1 - \sqrt 2 K + K^2)/D]`. It agrees with SciPy's
    (analog poles, bilinear map, ``zpk2sos``) to rounding: within a few ulps of each part's
    scale (``b`` of ``b0``, ``a`` of 1) over the bandwidths the noise allows
    (``tests/test_colored_noise_filter.py``).

    Returns
    -------
    ndarray, shape (1, 6)
        One second-order section ``[b0, b1, b2, 1, a1, a2]``.
    """
    K = math.tan(math.pi * bandwidth_hz / fs)
    K2 = K * K
    r2 = math.sqrt(2.0) * K
    D = 1.0 + r2 + K2
    b0 = K2 / D
    return np.array([[b0, 2.0 * b0, b0, 1.0, 2.0 * (K2 - 1.0) / D, (1.0 - r2 + K2) / D]])


def butter2_white_gain(bandwidth_hz: float, fs: float) -> float:
    r""":math:`\sum_k h_k^2` of :func:`butter2_sos`: its output variance for unit white noise.

    The filter is :math:`b_0 (1 + z^{-1})^2` on the AR(2) process :math:`1/A(z)`, whose
    autocovariances are :math:`\gamma_0 = (1 + a_2)/((1 - a_2)(1 + a_1 + a_2)(1 - a_1 +
    a_2))`, :math:`\gamma_1 = -a_1\gamma_0/(1 + a_2)`, :math:`\gamma_2 = -a_1\gamma_1 -
    a_2\gamma_0` (Yule-Walker), so :math:`\sum h^2 = b_0^2 (6\gamma_0 + 8\gamma_1 +
    2\gamma_2)`. The factors of :math:`\gamma_0` are written from :math:`K` and :math:`D`
    (:math:`1 - a_2 = 2\sqrt 2 K/D`, :math:`1 + a_1 + a_2 = 4K^2/D`, :math:`1 - a_1 + a_2
    = 4/D`), free of the cancellation near the unit circle: accurate to a few ulps (an
    impulse-response sum over 40 time constants loses up to 5e-10 at 0.1 Hz).
    """
    K = math.tan(math.pi * bandwidth_hz / fs)
    K2 = K * K
    r2 = math.sqrt(2.0) * K
    D = 1.0 + r2 + K2
    b0 = K2 / D
    a1 = 2.0 * (K2 - 1.0) / D
    a2 = (1.0 - r2 + K2) / D
    g0 = ((2.0 + 2.0 * K2) / D) / ((2.0 * r2 / D) * (4.0 * K2 / D) * (4.0 / D))
    return b0 * b0 * g0 * ((6.0 - 2.0 * a2) - (8.0 - 2.0 * a1) * a1 / (1.0 + a2))


@lru_cache(maxsize=32)
def _noise_blocks(bandwidth_hz: float, order: int, seed: int, blocks: int) -> np.ndarray:
    """Unit-RMS filtered noise of ``blocks`` blocks (read-only, cached).

    Order 2 (the families' noise) designs its filter and its white-noise gain in closed
    form (:func:`butter2_sos`, :func:`butter2_white_gain`); other orders by
    ``scipy.signal.butter`` and the sum of the squared impulse response.
    """
    from scipy.signal import butter, sosfilt  # heavy: imported on first use

    fs = 1.0 / NOISE_GRID_DT
    if order == 2:
        sos = butter2_sos(bandwidth_hz, fs)
        gain = math.sqrt(butter2_white_gain(bandwidth_hz, fs))
    else:
        sos = butter(order, bandwidth_hz, fs=fs, output="sos")
        # white-noise gain: sum of the squared impulse response (decays in ~10 / bandwidth)
        n_imp = int(40 * fs / bandwidth_hz) + 16
        impulse = np.zeros(n_imp)
        impulse[0] = 1.0
        gain = math.sqrt(float(np.sum(sosfilt(sos, impulse) ** 2)))
    burn = int(10 * fs / bandwidth_hz) + 16
    rng = np.random.default_rng([seed, 0])
    zi = np.zeros((sos.shape[0], 2))  # at rest (sosfilt_zi's shape)
    _, zi = sosfilt(sos, rng.standard_normal(burn), zi=zi)
    out = []
    for b in range(blocks):
        white = np.random.default_rng([seed, b + 1]).standard_normal(_NOISE_BLOCK)
        y, zi = sosfilt(sos, white, zi=zi)
        out.append(y / gain)
    arr = np.concatenate(out)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Drift:
    """Actuator-slope drift within an episode (section ``drift`` of a scenario).

    ``kind: ramp`` moves :math:`K_N` linearly from the plant's value to ``K_N_end`` over
    ``[start, start + duration]``; ``kind: sine`` adds ``amplitude`` times
    :math:`\\sin(2\\pi t/\\mathrm{period})`. ``kind: none`` (default) is no drift.
    """

    kind: str = "none"
    K_N_end: float = 1.0
    start: float = 0.0
    duration: float = 4.0
    amplitude: float = 0.0
    period: float = 4.0

    def __post_init__(self) -> None:
        if self.kind not in ("none", "ramp", "sine"):
            raise ConfigError(
                "drift.kind",
                f"must be one of ['none', 'ramp', 'sine'], got {short_repr(self.kind)}",
            )
        object.__setattr__(self, "K_N_end", check_positive("drift.K_N_end", self.K_N_end))
        object.__setattr__(
            self, "start", check_positive("drift.start", self.start, allow_zero=True)
        )
        object.__setattr__(self, "duration", check_positive("drift.duration", self.duration))
        object.__setattr__(self, "amplitude", check_real("drift.amplitude", self.amplitude))
        object.__setattr__(self, "period", check_positive("drift.period", self.period))

    @property
    def active(self) -> bool:
        """Whether the slope moves at all."""
        return self.kind != "none"

    def slope(self, K_N: float, t):
        """:math:`K_N(t)` from the plant's slope ``K_N``."""
        t = np.asarray(t, dtype=float)
        if self.kind == "ramp":
            u = np.clip((t - self.start) / self.duration, 0.0, 1.0)
            return K_N + (self.K_N_end - K_N) * u
        if self.kind == "sine":
            return K_N + self.amplitude * np.sin(TWO_PI * t / self.period)
        return np.full(t.shape, float(K_N))

    def range(self, K_N: float) -> tuple[float, float]:
        """Smallest and largest slope the drift reaches."""
        if self.kind == "ramp":
            return min(K_N, self.K_N_end), max(K_N, self.K_N_end)
        if self.kind == "sine":
            return K_N - abs(self.amplitude), K_N + abs(self.amplitude)
        return K_N, K_N


def _as(cls, value, name: str):
    """``cls`` from itself or from a mapping of its fields (unknown keys rejected)."""
    if isinstance(value, cls):
        return value
    if not isinstance(value, dict):
        raise ConfigError(name, f"expected a mapping, got {short_repr(value)}")
    allowed = {f.name for f in dataclasses.fields(cls)}
    for key in value:
        if key not in allowed:
            raise ConfigError(f"{name}.{key}", f"unknown key; allowed keys are {sorted(allowed)}")
    return cls(**value)
