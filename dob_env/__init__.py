"""dob-env: robust disturbance rejection with disturbance observers (El-Shaer & Bajodah).

The classical core (plant, backlash, controller, exo-system, observer, analysis, synthesis,
simulation) and Gymnasium environments built on it.
"""

from dob_env import envs  # noqa: F401  (registers the Gymnasium environments)
from dob_env.analysis.hinf import PeakGain, hinf_norm, peak_gain
from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight, cutoff_frequency
from dob_env.errors import AssumptionError, ConfigError, DobEnvError, NonFiniteError
from dob_env.model.backlash import Backlash
from dob_env.model.controller import OuterController, feedback_linearization, paper_lead_compensator
from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
from dob_env.model.observer import REALIZATION, AugmentedSystem
from dob_env.model.plant import PendulumParams, nominal_realization

__version__ = "0.1.0"

__all__ = [
    "REALIZATION",
    "AssumptionError",
    "AugmentedSystem",
    "Backlash",
    "ConfigError",
    "DesignMetrics",
    "DobEnvError",
    "ExoSystem",
    "LoopModel",
    "NonFiniteError",
    "OuterController",
    "PeakGain",
    "PendulumParams",
    "PerformanceWeight",
    "ResonantMode",
    "__version__",
    "cutoff_frequency",
    "feedback_linearization",
    "hinf_norm",
    "nominal_realization",
    "paper_exo_system",
    "paper_lead_compensator",
    "peak_gain",
]
