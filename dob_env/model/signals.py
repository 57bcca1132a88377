"""The signals of §5.2 and the sensor: reference, disturbance torque, encoder and noise.

:func:`reference_signal`, :func:`disturbance_torque` and :func:`quantize` are the formulas,
once: the numba kernel of :mod:`dob_env.sim.kernel` compiles these very functions.
:class:`ReferenceConfig`, :class:`DisturbanceConfig` and :class:`SensorConfig` are the
validated sections ``reference``, ``disturbance`` and ``sensor`` of a scenario
(:class:`dob_env.sim.scenarios.Scenario`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dob_env.errors import ConfigError, check_finite, check_positive
from dob_env.units import TWO_PI

__all__ = [
    "MAX_DELAY_STEPS",
    "DisturbanceConfig",
    "ReferenceConfig",
    "SensorConfig",
    "disturbance_torque",
    "quantize",
    "reference_signal",
]

#: Largest accepted measurement delay, in samples.
MAX_DELAY_STEPS = 10_000


def reference_signal(t, amplitude, omega, phase):
    """Reference :math:`y_{ref}(t) = A \\sin(\\omega t + \\varphi)` of §5.2.

    Scalar or array ``t``; also compiled by numba in :mod:`dob_env.sim.kernel`.
    """
    return amplitude * np.sin(omega * t + phase)


def disturbance_torque(t, amplitude, omega, decay, phase):
    """Disturbance :math:`T_{dist}(t) = a\\, e^{-\\sigma t} \\sin(\\omega t + \\varphi)`.

    ``decay`` is the exponential decay rate :math:`\\sigma \\ge 0` [1/s]; §5.2 uses
    :math:`\\sigma = 0`, :math:`a = 1`, :math:`\\omega = 2\\pi\\cdot 5`. Scalar or array ``t``;
    also compiled by numba in :mod:`dob_env.sim.kernel`. ``decay`` must be a scalar (the
    exponential is skipped when it is 0).
    """
    wave = amplitude * np.sin(omega * t + phase)
    if decay != 0.0:
        wave = wave * np.exp(-decay * t)
    return wave


def quantize(x, step):
    """Encoder quantization: round ``x`` to the nearest multiple of ``step`` (0 = off).

    Ties round up (``floor(x/step + 1/2)``), the same in NumPy and numba.
    """
    if step > 0.0:
        return step * np.floor(x / step + 0.5)
    return x


def _finite(name: str, value) -> float:
    if isinstance(value, bool):
        raise ConfigError(name, f"expected a real number, got {value!r}")
    return float(check_finite(name, value))


@dataclass(frozen=True)
class DisturbanceConfig:
    """External torque :math:`T_{dist}` (section ``disturbance``), see :func:`disturbance_torque`.

    Parameters
    ----------
    amplitude : float
        :math:`a` [N m]; 0 switches the disturbance off.
    freq_hz : float
        :math:`f_d = \\omega/2\\pi` [Hz], >= 0.
    damping : float
        Exponential decay rate :math:`\\sigma \\ge 0` [1/s] of the envelope
        :math:`e^{-\\sigma t}` (not a damping ratio). 0 is a pure sinusoid, as in §5.2.
    phase : float
        :math:`\\varphi` [rad].
    """

    amplitude: float = 1.0
    freq_hz: float = 5.0
    damping: float = 0.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _finite("disturbance.amplitude", self.amplitude))
        object.__setattr__(
            self, "freq_hz", check_positive("disturbance.freq_hz", self.freq_hz, allow_zero=True)
        )
        object.__setattr__(
            self, "damping", check_positive("disturbance.damping", self.damping, allow_zero=True)
        )
        object.__setattr__(self, "phase", _finite("disturbance.phase", self.phase))

    @property
    def omega(self) -> float:
        """Angular frequency :math:`2\\pi f_d` [rad/s]."""
        return TWO_PI * self.freq_hz

    def __call__(self, t):
        """:math:`T_{dist}(t)` for scalar or array ``t``."""
        return disturbance_torque(t, self.amplitude, self.omega, self.damping, self.phase)


@dataclass(frozen=True)
class ReferenceConfig:
    """Reference :math:`y_{ref} = A\\sin(2\\pi f t + \\varphi)` (section ``reference``).

    Parameters
    ----------
    amplitude : float
        :math:`A` [rad] (§5.2: :math:`\\pi/3`).
    freq_hz : float
        :math:`f` [Hz], >= 0 (§5.2: 0.75).
    phase : float
        :math:`\\varphi` [rad].
    """

    amplitude: float = math.pi / 3.0
    freq_hz: float = 0.75
    phase: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _finite("reference.amplitude", self.amplitude))
        object.__setattr__(
            self, "freq_hz", check_positive("reference.freq_hz", self.freq_hz, allow_zero=True)
        )
        object.__setattr__(self, "phase", _finite("reference.phase", self.phase))

    @property
    def omega(self) -> float:
        """Angular frequency :math:`2\\pi f` [rad/s]."""
        return TWO_PI * self.freq_hz

    def __call__(self, t):
        """:math:`y_{ref}(t)` for scalar or array ``t``."""
        return reference_signal(t, self.amplitude, self.omega, self.phase)

    def derivative(self, t, order: int = 1):
        """:math:`d^n y_{ref}/dt^n` at scalar or array ``t`` (closed form, ``order`` >= 0).

        :math:`A\\omega^n \\sin(\\omega t + \\varphi + n\\pi/2)`: the reference is known to
        the controller, so its derivatives are exact, not estimated.
        """
        if isinstance(order, bool) or not isinstance(order, int) or order < 0:
            raise ConfigError("order", f"expected an integer >= 0, got {order!r}")
        w = self.omega
        return (self.amplitude * w**order) * np.sin(w * t + self.phase + order * (0.5 * math.pi))


@dataclass(frozen=True)
class SensorConfig:
    """Angle measurement (section ``sensor``); all off in the paper's Cases I and II.

    Parameters
    ----------
    noise_std : float
        Standard deviation [rad] of additive white Gaussian noise per sample.
    quantization : float
        Encoder resolution [rad]; 0 = ideal (see :func:`quantize`).
    delay_steps : int
        Measurement delay in samples of ``dt``, 0..:data:`MAX_DELAY_STEPS`.

    Notes
    -----
    :math:`y_{meas,k} = \\mathrm{quantize}(\\theta(t_k - d\\,dt)) + \\sigma_n n_k` with
    :math:`n_k \\sim \\mathcal N(0, 1)`: the encoder quantizes the (delayed) angle, then
    noise is added. Before the first ``d`` samples the delayed angle is the initial angle.
    """

    noise_std: float = 0.0
    quantization: float = 0.0
    delay_steps: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "noise_std", check_positive("sensor.noise_std", self.noise_std, allow_zero=True)
        )
        object.__setattr__(
            self,
            "quantization",
            check_positive("sensor.quantization", self.quantization, allow_zero=True),
        )
        d = self.delay_steps
        if isinstance(d, bool) or not isinstance(d, int | np.integer):
            raise ConfigError("sensor.delay_steps", f"expected an integer, got {d!r}")
        if not 0 <= int(d) <= MAX_DELAY_STEPS:
            raise ConfigError(
                "sensor.delay_steps", f"must lie in [0, {MAX_DELAY_STEPS}], got {int(d)}"
            )
        object.__setattr__(self, "delay_steps", int(d))
