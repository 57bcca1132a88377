"""The paper's model, one concept per module: plant (25), backlash, controller (32)-(33),
exo-system (35)-(36), observer (16)-(18) and the reference feedforward of the 2-DOF design.

This floor imports only :mod:`dob_env.errors` (and its own modules); everything else in
dob-env builds on it.
"""

from dob_env.model.backlash import Backlash
from dob_env.model.controller import OuterController, feedback_linearization, paper_lead_compensator
from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
from dob_env.model.observer import REALIZATION, AugmentedSystem
from dob_env.model.plant import PendulumParams, nominal_realization

__all__ = [
    "REALIZATION",
    "AugmentedSystem",
    "Backlash",
    "ExoSystem",
    "OuterController",
    "PendulumParams",
    "ResonantMode",
    "feedback_linearization",
    "nominal_realization",
    "paper_exo_system",
    "paper_lead_compensator",
]
