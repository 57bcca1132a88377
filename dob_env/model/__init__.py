"""The paper's model, one concept per module, in the order of the loop.

- :mod:`~dob_env.model.plant`: the pendulum (25) and its nominal model (30)-(31);
- :mod:`~dob_env.model.backlash`: the actuator backlash of Fig. 4;
- :mod:`~dob_env.model.signals`: the reference, the disturbance torque and the sensor (§5.2);
- :mod:`~dob_env.model.controller`: the lead compensator (33) and the control law (32);
- :mod:`~dob_env.model.disturbance`: the exo-system (35)-(36), the DOB's internal model;
- :mod:`~dob_env.model.observer`: the augmented system (16) and the observer (18);
- :mod:`~dob_env.model.feedforward`: the reference feedforward of the 2-DOF design.

This floor imports only :mod:`dob_env.errors` and :mod:`dob_env.units`; everything else in
dob-env builds on it.
"""

from typing import TYPE_CHECKING

from dob_env.lazy import attach

if TYPE_CHECKING:  # lazy re-exports (dob_env.lazy): each imported on first use
    from dob_env.model.backlash import Backlash
    from dob_env.model.controller import (
        OuterController,
        feedback_linearization,
        paper_lead_compensator,
    )
    from dob_env.model.discrete import (
        DiscreteObserver,
        discrete_observer,
        discretize_foh,
        discretize_zoh,
    )
    from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
    from dob_env.model.feedforward import ReferenceFeedforward
    from dob_env.model.observer import REALIZATION, AugmentedSystem
    from dob_env.model.plant import PendulumParams, nominal_realization
    from dob_env.model.signals import (
        DisturbanceConfig,
        ReferenceConfig,
        SensorConfig,
        disturbance_torque,
        quantize,
        reference_signal,
    )
    from dob_env.model.waveforms import (
        Chirp,
        ColoredNoise,
        Drift,
        Line,
        MultiSine,
        Pulse,
        Ramp,
        Steps,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "REALIZATION",
    "AugmentedSystem",
    "Backlash",
    "Chirp",
    "ColoredNoise",
    "DiscreteObserver",
    "DisturbanceConfig",
    "Drift",
    "ExoSystem",
    "Line",
    "MultiSine",
    "OuterController",
    "PendulumParams",
    "Pulse",
    "Ramp",
    "ReferenceConfig",
    "ReferenceFeedforward",
    "ResonantMode",
    "SensorConfig",
    "Steps",
    "discrete_observer",
    "discretize_foh",
    "discretize_zoh",
    "disturbance_torque",
    "feedback_linearization",
    "nominal_realization",
    "paper_exo_system",
    "paper_lead_compensator",
    "quantize",
    "reference_signal",
]
