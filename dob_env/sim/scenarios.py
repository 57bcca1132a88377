"""Closed-loop scenarios: plant, backlash, disturbance, reference, sensor, controller, exo-system.

A :class:`Scenario` is a frozen, validated dataclass loaded from YAML with
:func:`dob_env.config.load_yaml` (unknown keys are rejected, ``--set a.b=v`` overrides).
It composes the model's pieces (:mod:`dob_env.model`): the plant, the backlash section
below, the signals and sensor of :mod:`dob_env.model.signals`, the controller and the
exo-system, with the timing of one experiment.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dob_env.config import apply_overrides, from_dict, read_yaml, set_dotted, to_dict
from dob_env.errors import ConfigError, check_positive, format_bytes
from dob_env.model.backlash import Backlash
from dob_env.model.controller import OuterController, paper_lead_compensator
from dob_env.model.disturbance import ExoSystem, paper_exo_system
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.model.signals import DisturbanceConfig, ReferenceConfig, SensorConfig
from dob_env.model.waveforms import Drift
from dob_env.resources import configs_root, resolve_config

__all__ = [
    "MAX_SAMPLES",
    "SCENARIO_DIR",
    "START_MODES",
    "BacklashConfig",
    "Scenario",
    "load_scenario",
]

#: Where the named scenarios (``case1``, ``case2``, ...) live.
SCENARIO_DIR = configs_root() / "scenarios"
#: Choices of :attr:`Scenario.start`: the paper's pendulum at rest, or on the reference.
START_MODES = ("rest", "reference")
#: Largest number of samples ``duration / dt`` of one scenario (27.8 h at 1 ms): its noise
#: draws alone take 8 bytes a sample, a recording of every signal far more.
MAX_SAMPLES = 10**8


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class BacklashConfig:
    """Actuator backlash :math:`N(\\cdot)` of Fig. 4 (section ``backlash``).

    Parameters
    ----------
    enabled : bool
        ``False`` means :math:`T_{in} = K_N v` (Case I); ``True`` means :math:`T_{in} = N(v)`.
    delta1, delta2 : float
        Dead-band edges :math:`\\Delta_1 \\ge \\Delta_2` [same unit as v].
    slope_up, slope_down : float or None
        Branch slopes :math:`m_1, m_2`; each ``None`` means ``plant.K_N``, so that
        overriding ``plant.K_N`` also moves the backlash slope (Case II: both 0.75).
    """

    enabled: bool = False
    delta1: float = 0.15
    delta2: float = -0.15
    slope_up: float | None = None
    slope_down: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool | np.bool_):
            raise ConfigError("backlash.enabled", f"expected true or false, got {self.enabled!r}")
        object.__setattr__(self, "enabled", bool(self.enabled))
        # Validates delta1 >= delta2 and the slopes (errors name backlash.<key>).
        self.operator(1.0)

    def operator(self, K_N: float) -> Backlash:
        """The play operator, with ``None`` slopes replaced by ``K_N``."""
        up = K_N if self.slope_up is None else self.slope_up
        down = K_N if self.slope_down is None else self.slope_down
        return Backlash(delta1=self.delta1, delta2=self.delta2, slope_up=up, slope_down=down)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop experiment of §5.2: plant (25), actuator, signals, controllers, timing.

    Parameters
    ----------
    plant : PendulumParams
        Pendulum (25) and actuator slope; ``plant.K_N`` is the true slope used when the
        backlash is off (:math:`T_{in} = K_N v`), ``plant.K_N_nominal`` the model value.
    backlash : BacklashConfig
        Actuator backlash :math:`N(\\cdot)`.
    disturbance : DisturbanceConfig
        :math:`T_{dist}(t)`.
    reference : ReferenceConfig
        :math:`y_{ref}(t)`.
    sensor : SensorConfig
        Measurement model of the angle.
    controller : OuterController
        Outer controller :math:`K(s)` (default: the lead compensator (33)).
    exo : ExoSystem
        Internal model of the DOB (default: (35)-(36), :func:`paper_exo_system`).
    duration : float
        Simulated time [s]. The paper gives none; Cases I and II use 10 s.
    dt : float
        Physics and controller sample time [s] (default 1 ms); ``duration`` must be a
        whole multiple of it.
    theta_limit : float
        Divergence bound on :math:`|\\theta|` [rad] (default :math:`\\pi`).
    drift : Drift
        Drift of the actuator slope within the episode (default none;
        :class:`dob_env.model.waveforms.Drift`). The backlash slopes that follow
        ``plant.K_N`` (``null``) follow the drift too.
    start : {"rest", "reference"}
        Initial state. ``"rest"`` (default, the paper's Cases I and II): pendulum,
        controller and observer at zero. ``"reference"``: the pendulum starts on the
        reference, :math:`\\theta(0) = y_{ref}(0)`, :math:`\\dot\\theta(0) = \\dot y_{ref}(0)`,
        the observer's plant states consistent with them and its disturbance states at
        zero (:meth:`initial_state`), so that the error measures disturbance rejection
        rather than the start-up transient.

    Raises
    ------
    ConfigError
        Naming the offending key, e.g. ``"backlash.delta1: must be >= delta2"``.
    """

    plant: PendulumParams = field(default_factory=PendulumParams)
    backlash: BacklashConfig = field(default_factory=BacklashConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    controller: OuterController = field(default_factory=paper_lead_compensator)
    exo: ExoSystem = field(default_factory=paper_exo_system)
    duration: float = 10.0
    dt: float = 1e-3
    theta_limit: float = math.pi
    start: str = "rest"
    drift: Drift = field(default_factory=Drift)

    def __post_init__(self) -> None:
        for name, cls in (
            ("plant", PendulumParams),
            ("backlash", BacklashConfig),
            ("disturbance", DisturbanceConfig),
            ("reference", ReferenceConfig),
            ("sensor", SensorConfig),
            ("controller", OuterController),
            ("exo", ExoSystem),
            ("drift", Drift),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ConfigError(name, f"expected a {cls.__name__} section")
        duration = check_positive("duration", self.duration)
        dt = check_positive("dt", self.dt)
        if dt > duration:
            raise ConfigError("dt", f"must be <= duration ({duration}), got {dt}")
        ratio = duration / dt
        if ratio > MAX_SAMPLES:
            raise ConfigError(
                "duration",
                f"{duration:g} s at dt {dt:g} s needs {ratio:.3g} samples ({format_bytes(8 * ratio)} "
                f"per recorded signal); the limit is {MAX_SAMPLES:.0e} samples",
            )
        if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
            raise ConfigError("duration", f"must be a whole multiple of dt ({dt}), got {duration}")
        nyquist = 0.5 / dt
        for name in ("reference", "disturbance"):
            key, freq = getattr(self, name).highest_frequency()
            if freq >= nyquist:
                raise ConfigError(
                    f"{name}.{key}",
                    f"must be below the Nyquist frequency 1/(2 dt) = {nyquist:g} Hz of "
                    f"dt {dt:g} s, got {freq:g}",
                )
        object.__setattr__(self, "duration", duration)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "theta_limit", check_positive("theta_limit", self.theta_limit))
        if self.start not in START_MODES:
            raise ConfigError("start", f"must be one of {list(START_MODES)}, got {self.start!r}")
        # Builds the operator with the plant slope; raises naming backlash.<key>.
        self.backlash_operator()
        lo, _ = self.drift.range(self.plant.K_N)
        if lo <= 0.0:
            raise ConfigError("drift", f"the slope must stay > 0; the drift reaches {lo:g}")

    @property
    def is_sine(self) -> bool:
        """Whether the signals are the paper's sines alone and the slope does not drift.

        Such a scenario runs on the kernel's phasor recurrences; any other on per-sample
        tables of its signals (:mod:`dob_env.sim.exogenous`).
        """
        return self.reference.is_sine and self.disturbance.is_sine and not self.drift.active

    @property
    def n_steps(self) -> int:
        """Number of samples :math:`t_k = k\\,dt`, :math:`k = 0 \\dots` ``n_steps - 1``."""
        return round(self.duration / self.dt)

    def times(self) -> np.ndarray:
        """Sample times :math:`t_k = k\\,dt`."""
        return np.arange(self.n_steps) * self.dt

    def initial_state(self) -> tuple[float, float]:
        """Initial angle and rate :math:`(\\theta(0), \\dot\\theta(0))` set by :attr:`start`."""
        if self.start == "reference":
            ref = self.reference
            return float(ref(0.0)), float(ref.derivative(0.0, 1))
        return 0.0, 0.0

    def backlash_operator(self) -> Backlash | None:
        """The backlash of this scenario, or ``None`` if disabled."""
        op = self.backlash.operator(self.plant.K_N)
        return op if self.backlash.enabled else None

    def augmented_system(self) -> AugmentedSystem:
        """Nominal plant plus exo-system (16), the model the DOB is built on."""
        return AugmentedSystem(self.plant, self.exo)

    def with_overrides(self, overrides) -> Scenario:
        """This scenario with dotted or nested key changes, validated like a file.

        ``s.with_overrides({"plant.K_N": 1.2, "disturbance": {"freq_hz": 2.0}})``; an
        unknown key raises :class:`~dob_env.errors.ConfigError` naming it.
        """
        if not isinstance(overrides, Mapping):
            raise ConfigError("options", f"expected a mapping, got {type(overrides).__name__}")
        data = to_dict(self)
        for key, value in overrides.items():
            set_dotted(data, key, value, field="options")
        return from_dict(Scenario, data)

    def without_disturbance(self) -> Scenario:
        """This scenario with :math:`T_{dist} \\equiv 0` (first run of the ŵ2 extraction)."""
        return dataclasses.replace(
            self, disturbance=dataclasses.replace(self.disturbance, amplitude=0.0)
        )


def load_scenario(name_or_path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario YAML file.

    Parameters
    ----------
    name_or_path : str or Path
        A path, or the name of a file in ``configs/scenarios/`` (``"case1"``, ``"case2"``).
    overrides : sequence of str
        ``"dotted.key=value"`` overrides, e.g. ``["plant.K_N=1.4"]``.

    Raises
    ------
    ConfigError
        If the file is missing, unreadable, empty or a scenario distribution (a file with a
        ``base`` key, such as ``train``), a key is unknown or a value invalid (the key is
        named).
    """
    path = resolve_config("scenarios", name_or_path, field="scenario")
    data = read_yaml(path)
    if "base" in data or "families" in data:
        raise ConfigError(
            "scenario",
            f"{str(name_or_path)!r} is a scenario distribution ({path} has a 'base' key), "
            "not a fixed scenario; pass a fixed scenario such as case1 or case2, or the path "
            "of a scenario file (distributions are for the envs' scenario= argument)",
        )
    return from_dict(Scenario, apply_overrides(data, overrides))
