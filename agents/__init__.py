"""Agents of dob-env: classical and learned controllers behind SB3's ``predict``.

``agents`` imports :mod:`dob_env` and never the other way round; :mod:`train` (the ``dob``
command line) imports both.
"""

from typing import TYPE_CHECKING

from dob_env.lazy import attach

if TYPE_CHECKING:  # lazy re-exports (dob_env.lazy): each imported on first use
    from agents.base import KINDS, Agent, PolicyPredictor
    from agents.classical import TwoDofAgent, ZeroResidualAgent
    from agents.gain import FixedGainAgent, GainAgent, gain_for, tune_cmaes
    from agents.learned import SHIPPED_DIR, SB3Agent, load_run
    from agents.linear import LinearFeedbackAgent
    from agents.onnx_agent import OnnxAgent, load_onnx_agents
    from agents.plugin import PluginAgent, load_plugin
    from agents.registry import NAMES, describe_agents, load_agent, load_agent_seeds

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "KINDS",
    "NAMES",
    "SHIPPED_DIR",
    "Agent",
    "FixedGainAgent",
    "GainAgent",
    "LinearFeedbackAgent",
    "OnnxAgent",
    "PluginAgent",
    "PolicyPredictor",
    "SB3Agent",
    "TwoDofAgent",
    "ZeroResidualAgent",
    "describe_agents",
    "gain_for",
    "load_agent",
    "load_agent_seeds",
    "load_onnx_agents",
    "load_plugin",
    "load_run",
    "tune_cmaes",
]
