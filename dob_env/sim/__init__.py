"""Simulation: scenarios, their randomization, the numba kernel and the closed-loop simulator.

- :mod:`~dob_env.sim.scenarios`: the :class:`Scenario` of one experiment, loaded from YAML;
- :mod:`~dob_env.sim.randomization`: scenario distributions sampled with a Generator;
- :mod:`~dob_env.sim.kernel`: the batched numba step of the sampled-data loop, which
  compiles the laws of :mod:`dob_env.model`;
- :mod:`~dob_env.sim.simulation`: :class:`ClosedLoop`, :func:`simulate`,
  :func:`simulate_batch` and the independent ``solve_ivp`` reference.

Imports :mod:`dob_env.model`, never :mod:`dob_env.analysis`, :mod:`dob_env.synthesis` or
:mod:`dob_env.envs`.
"""

from typing import TYPE_CHECKING

from dob_env.lazy import attach

if TYPE_CHECKING:  # lazy re-exports (dob_env.lazy): each imported on first use
    from dob_env.sim.exogenous import exogenous_tables
    from dob_env.sim.randomization import (
        ScenarioDistribution,
        load_distribution,
        load_scenario_or_distribution,
    )
    from dob_env.sim.scenarios import Scenario, load_scenario
    from dob_env.sim.simulation import (
        ClosedLoop,
        LoopMetrics,
        LoopState,
        SimulationResult,
        extract_w2,
        simulate,
        simulate_batch,
        simulate_reference,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "ClosedLoop",
    "LoopMetrics",
    "LoopState",
    "Scenario",
    "ScenarioDistribution",
    "SimulationResult",
    "exogenous_tables",
    "extract_w2",
    "load_distribution",
    "load_scenario",
    "load_scenario_or_distribution",
    "simulate",
    "simulate_batch",
    "simulate_reference",
]
