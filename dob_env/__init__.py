"""dob-env: robust disturbance rejection with disturbance observers (El-Shaer & Bajodah).

The library, floor by floor (each imports only the floors above it in this list):

- :mod:`dob_env.errors`, :mod:`dob_env.config`, :mod:`dob_env.resources`,
  :mod:`dob_env.units`, :mod:`dob_env.files`, :mod:`dob_env.memory`, :mod:`dob_env.plain`:
  exceptions and the shared validators, YAML into dataclasses, the shipped configs,
  constants, atomic writes and bounded reads, memory checks, plain data for JSON and YAML;
- :mod:`dob_env.model`: plant (25), backlash, signals and sensor, controller and the law
  (32), exo-system, observer, reference feedforward;
- :mod:`dob_env.analysis`: exact H∞ norms, frequency responses, the loop's Table 1 metrics;
- :mod:`dob_env.synthesis`: the problem (24)/(38), its methods and their results (and
  :mod:`dob_env.designs`, the stored gains);
- :mod:`dob_env.sim`: scenarios, randomization, the numba kernel and the simulator;
- :mod:`dob_env.envs`: the Gymnasium environments, registered on ``import dob_env``.

The names below are the public API, importable from ``dob_env`` directly. Only the
exceptions, ``TWO_PI`` and the environments' registration are imported with the package;
every other name imports its module when it is first read (PEP 562, :mod:`dob_env.lazy`),
so ``import dob_env`` loads neither torch, SB3, python-control nor matplotlib.
"""

from typing import TYPE_CHECKING

from dob_env import envs  # noqa: F401  (registers the Gymnasium environments)
from dob_env.errors import AssumptionError, ConfigError, DobEnvError, NonFiniteError
from dob_env.lazy import attach
from dob_env.units import TWO_PI

if TYPE_CHECKING:  # the lazy re-exports (dob_env.lazy): each imported on first use
    from dob_env.analysis.hinf import PeakGain, hinf_norm, peak_gain
    from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight, cutoff_frequency
    from dob_env.analysis.sampled import SampledLoop
    from dob_env.designs import load_design, save_design
    from dob_env.model.backlash import Backlash
    from dob_env.model.controller import (
        OuterController,
        control_law,
        feedback_linearization,
        paper_lead_compensator,
    )
    from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
    from dob_env.model.feedforward import ReferenceFeedforward
    from dob_env.model.observer import REALIZATION, AugmentedSystem
    from dob_env.model.plant import PendulumParams, nominal_realization
    from dob_env.model.signals import DisturbanceConfig, ReferenceConfig, SensorConfig
    from dob_env.sim.randomization import (
        ScenarioDistribution,
        load_distribution,
        load_scenario_or_distribution,
    )
    from dob_env.sim.scenarios import BacklashConfig, Scenario, load_scenario
    from dob_env.sim.simulation import (
        ClosedLoop,
        SimulationResult,
        simulate,
        simulate_batch,
        simulate_reference,
    )
    from dob_env.synthesis.problem import SynthesisProblem, evaluate_gain, load_problem
    from dob_env.synthesis.registry import available_methods, synthesize
    from dob_env.synthesis.result import SynthesisResult, SynthesisWarning
    from dob_env.synthesis.schedule import ReferenceSchedule, load_schedule

__getattr__, __dir__ = attach(__name__, __file__)

__version__ = "0.1.0"

__all__ = [
    "REALIZATION",
    "TWO_PI",
    "AssumptionError",
    "AugmentedSystem",
    "Backlash",
    "BacklashConfig",
    "ClosedLoop",
    "ConfigError",
    "DesignMetrics",
    "DisturbanceConfig",
    "DobEnvError",
    "ExoSystem",
    "LoopModel",
    "NonFiniteError",
    "OuterController",
    "PeakGain",
    "PendulumParams",
    "PerformanceWeight",
    "ReferenceConfig",
    "ReferenceFeedforward",
    "ReferenceSchedule",
    "ResonantMode",
    "SampledLoop",
    "Scenario",
    "ScenarioDistribution",
    "SensorConfig",
    "SimulationResult",
    "SynthesisProblem",
    "SynthesisResult",
    "SynthesisWarning",
    "__version__",
    "available_methods",
    "control_law",
    "cutoff_frequency",
    "evaluate_gain",
    "feedback_linearization",
    "hinf_norm",
    "load_design",
    "load_distribution",
    "load_problem",
    "load_scenario",
    "load_scenario_or_distribution",
    "load_schedule",
    "nominal_realization",
    "paper_exo_system",
    "paper_lead_compensator",
    "peak_gain",
    "save_design",
    "simulate",
    "simulate_batch",
    "simulate_reference",
    "synthesize",
]
