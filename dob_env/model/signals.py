"""The signals of §5.2 and the sensor: reference, disturbance torque, encoder and noise.

:func:`reference_signal`, :func:`disturbance_torque` and :func:`quantize` are the formulas,
once: the numba kernel of :mod:`dob_env.sim.kernel` compiles these very functions.
:class:`ReferenceConfig`, :class:`DisturbanceConfig` and :class:`SensorConfig` are the
validated sections ``reference``, ``disturbance`` and ``sensor`` of a scenario
(:class:`dob_env.sim.scenarios.Scenario`).

Each of ``reference`` and ``disturbance`` is a *sum of components*: the paper's sine (the
keys ``amplitude``, ``freq_hz``, ``phase``, and ``damping`` for the disturbance) plus any of
the optional sub-sections of :mod:`dob_env.model.waveforms` (``multisine``, ``steps``,
``chirp``, ``ramp`` and a constant ``hold`` for references; ``multisine``, ``steps``,
``chirp``, ``pulse`` and colored ``noise`` for disturbances). A section with none of them is
*sine-only* (:attr:`ReferenceConfig.is_sine`), the only case the paper and the kernel's
phasor recurrences know; the others reach the kernel as per-sample tables
(:mod:`dob_env.sim.exogenous`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from dob_env.errors import ConfigError, check_int, check_positive, check_real, relocated, short_repr
from dob_env.model.waveforms import Chirp, ColoredNoise, MultiSine, Pulse, Ramp, Steps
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


#: Optional components of each section: (field, class).
_REF_PARTS = (("multisine", MultiSine), ("steps", Steps), ("chirp", Chirp), ("ramp", Ramp))
_DIST_PARTS = (
    ("multisine", MultiSine),
    ("steps", Steps),
    ("chirp", Chirp),
    ("pulse", Pulse),
    ("noise", ColoredNoise),
)


def _highest(obj) -> tuple[str, float]:
    """The field (relative to the section) and value of the highest frequency of ``obj``."""
    best = ("freq_hz", obj.freq_hz)
    if obj.multisine is not None:
        for i, ln in enumerate(obj.multisine.lines):
            if ln.freq_hz > best[1]:
                best = (f"multisine.lines[{i}].freq_hz", ln.freq_hz)
    if obj.chirp is not None:
        for key in ("f0_hz", "f1_hz"):
            if getattr(obj.chirp, key) > best[1]:
                best = (f"chirp.{key}", getattr(obj.chirp, key))
    return best


def _check_parts(obj, section: str, parts) -> None:
    """Each optional component is ``None`` or its class (a mapping is converted)."""
    for name, cls in parts:
        value = getattr(obj, name)
        if value is None or isinstance(value, cls):
            continue
        if isinstance(value, dict):
            allowed = {f.name for f in dataclasses.fields(cls)}
            unknown = set(value) - allowed
            if unknown:
                raise ConfigError(
                    f"{section}.{name}.{sorted(unknown)[0]}",
                    f"unknown key; allowed keys are {sorted(allowed)}",
                )
            with relocated(f"{section}.{name}", name):
                object.__setattr__(obj, name, cls(**value))
            continue
        raise ConfigError(f"{section}.{name}", f"expected a mapping, got {short_repr(value)}")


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
    multisine: MultiSine | None = None
    steps: Steps | None = None
    chirp: Chirp | None = None
    pulse: Pulse | None = None
    noise: ColoredNoise | None = None

    def __post_init__(self) -> None:
        _check_parts(self, "disturbance", _DIST_PARTS)
        object.__setattr__(self, "amplitude", check_real("disturbance.amplitude", self.amplitude))
        object.__setattr__(
            self, "freq_hz", check_positive("disturbance.freq_hz", self.freq_hz, allow_zero=True)
        )
        object.__setattr__(
            self, "damping", check_positive("disturbance.damping", self.damping, allow_zero=True)
        )
        object.__setattr__(self, "phase", check_real("disturbance.phase", self.phase))

    @property
    def omega(self) -> float:
        """Angular frequency :math:`2\\pi f_d` [rad/s]."""
        return TWO_PI * self.freq_hz

    @property
    def is_sine(self) -> bool:
        """Whether the torque is the paper's (decaying) sine alone."""
        return all(getattr(self, name) is None for name, _ in _DIST_PARTS)

    @property
    def max_freq_hz(self) -> float:
        """Highest frequency of a periodic component (the Nyquist check)."""
        return _highest(self)[1]

    def highest_frequency(self) -> tuple[str, float]:
        """``(field, Hz)`` of the highest frequency (``freq_hz``, ``chirp.f1_hz``, ...)."""
        return _highest(self)

    def __call__(self, t):
        """:math:`T_{dist}(t)` for scalar or array ``t``: the sine plus every component."""
        if self.is_sine:
            return disturbance_torque(t, self.amplitude, self.omega, self.damping, self.phase)
        if self.amplitude == 0.0:  # the sine off: skip its transcendentals
            out = np.zeros(np.shape(t))
        else:
            out = disturbance_torque(t, self.amplitude, self.omega, self.damping, self.phase)
        for name, _ in _DIST_PARTS:
            part = getattr(self, name)
            if part is not None:
                out = out + part(t)
        return out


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
    multisine: MultiSine | None = None
    steps: Steps | None = None
    chirp: Chirp | None = None
    ramp: Ramp | None = None
    hold: float = 0.0

    def __post_init__(self) -> None:
        _check_parts(self, "reference", _REF_PARTS)
        if self.steps is not None and self.steps.transition <= 0:
            raise ConfigError(
                "reference.steps.transition",
                "must be > 0: a reference needs bounded derivatives (the feedforward uses them)",
            )
        object.__setattr__(self, "hold", check_real("reference.hold", self.hold))
        object.__setattr__(self, "amplitude", check_real("reference.amplitude", self.amplitude))
        object.__setattr__(
            self, "freq_hz", check_positive("reference.freq_hz", self.freq_hz, allow_zero=True)
        )
        object.__setattr__(self, "phase", check_real("reference.phase", self.phase))

    @property
    def omega(self) -> float:
        """Angular frequency :math:`2\\pi f` [rad/s]."""
        return TWO_PI * self.freq_hz

    @property
    def is_sine(self) -> bool:
        """Whether the reference is the paper's sine alone."""
        return self.hold == 0.0 and all(getattr(self, name) is None for name, _ in _REF_PARTS)

    @property
    def max_freq_hz(self) -> float:
        """Highest frequency of a periodic component (the Nyquist check)."""
        return _highest(self)[1]

    def highest_frequency(self) -> tuple[str, float]:
        """``(field, Hz)`` of the highest frequency (``freq_hz``, ``chirp.f1_hz``, ...)."""
        return _highest(self)

    def lines(self) -> list[tuple[float, float]]:
        """``(freq_hz, amplitude)`` of every sinusoidal line (the sine and the multisine's).

        What a controller knows of the reference's spectrum: the internal model of
        ``two-dof:im`` adds a mode at these frequencies.
        """
        out = []
        if self.amplitude != 0.0 and self.freq_hz > 0.0:
            out.append((self.freq_hz, abs(self.amplitude)))
        if self.multisine is not None:
            out += [(ln.freq_hz, abs(ln.amplitude)) for ln in self.multisine.lines if ln.amplitude]
        return out

    def __call__(self, t):
        """:math:`y_{ref}(t)` for scalar or array ``t``: the sine plus every component."""
        out = reference_signal(t, self.amplitude, self.omega, self.phase)
        if self.is_sine:
            return out
        if self.amplitude == 0.0:
            return self._parts(t, 0)
        return out + self._parts(t, 0)

    def _parts(self, t, order: int):
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.hold if order == 0 else 0.0)
        for name, _ in _REF_PARTS:
            part = getattr(self, name)
            if part is not None:
                out = out + part(t, order)
        return out

    def derivative(self, t, order: int = 1):
        """:math:`d^n y_{ref}/dt^n` at scalar or array ``t`` (closed form, ``order`` 0..3).

        The sine's is :math:`A\\omega^n \\sin(\\omega t + \\varphi + n\\pi/2)`, each
        component's its own closed form (:mod:`dob_env.model.waveforms`): the reference is
        known to the controller, so its derivatives are exact, not estimated.
        """
        order = check_int("order", order, 0)
        w = self.omega
        if not self.is_sine and order > 3:
            raise ConfigError(
                "order", f"the reference components give derivatives up to 3, got {order}"
            )
        if not self.is_sine and self.amplitude == 0.0:  # the sine off
            return self._parts(t, order)
        out = (self.amplitude * w**order) * np.sin(w * t + self.phase + order * (0.5 * math.pi))
        if self.is_sine:
            return out
        return out + self._parts(t, order)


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
    bias : float
        Constant offset [rad] added to every measurement (0: none).
    nominal_delay_steps : int or None
        The sensor's datasheet latency [samples]: what a controller may know of
        ``delay_steps`` (:attr:`nominal_delay`). ``None`` (default): the sensor is as its
        datasheet says, ``delay_steps``. A scenario distribution fixes it to its base
        scenario's delay when the file does not give it
        (:class:`dob_env.sim.randomization.ScenarioDistribution`), so that a drawn delay
        never reaches a controller through it.

    Notes
    -----
    :math:`y_{meas,k} = \\mathrm{quantize}(\\theta(t_k - d\\,dt)) + \\sigma_n n_k + b` with
    :math:`n_k \\sim \\mathcal N(0, 1)`: the encoder quantizes the (delayed) angle, then
    noise is added. Before the first ``d`` samples the delayed angle is the initial angle.
    """

    noise_std: float = 0.0
    quantization: float = 0.0
    delay_steps: int = 0
    bias: float = 0.0
    nominal_delay_steps: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "bias", check_real("sensor.bias", self.bias))
        object.__setattr__(
            self, "noise_std", check_positive("sensor.noise_std", self.noise_std, allow_zero=True)
        )
        object.__setattr__(
            self,
            "quantization",
            check_positive("sensor.quantization", self.quantization, allow_zero=True),
        )
        d = check_int("sensor.delay_steps", self.delay_steps, 0, MAX_DELAY_STEPS)
        object.__setattr__(self, "delay_steps", d)
        n = self.nominal_delay_steps
        if n is not None:
            n = check_int("sensor.nominal_delay_steps", n, 0, MAX_DELAY_STEPS)
            object.__setattr__(self, "nominal_delay_steps", n)

    @property
    def nominal_delay(self) -> int:
        """The latency [samples] a controller may know: ``nominal_delay_steps``, else
        ``delay_steps`` (a sensor without a separate datasheet figure)."""
        n = self.nominal_delay_steps
        return self.delay_steps if n is None else n
