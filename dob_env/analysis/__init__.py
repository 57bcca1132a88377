"""Robust analysis of a DOB design: exact H∞ norms, frequency responses, loop metrics.

- :mod:`~dob_env.analysis.hinf`: exact peak gains and H∞ norms (Hamiltonian level sets);
- :mod:`~dob_env.analysis.loop`: the weights, :math:`S` and :math:`T` of (11) and every
  Table 1 quantity of a gain;
- :mod:`~dob_env.analysis.freqresp`: closed-form responses on a frequency grid, with the
  gradients the synthesis methods use.

Imports :mod:`dob_env.model`, never the floors above it.
"""

from typing import TYPE_CHECKING

from dob_env.lazy import attach

if TYPE_CHECKING:  # lazy re-exports (dob_env.lazy): each imported on first use
    from dob_env.analysis.freqresp import FrequencyGrid, ObserverPolynomialMap, system_response
    from dob_env.analysis.hinf import PeakGain, gain_crossings, hinf_norm, is_stable, peak_gain
    from dob_env.analysis.loop import DesignMetrics, LoopModel, PerformanceWeight, cutoff_frequency
    from dob_env.analysis.sampled import SampledLoop, SampledNorm

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "DesignMetrics",
    "FrequencyGrid",
    "LoopModel",
    "ObserverPolynomialMap",
    "PeakGain",
    "PerformanceWeight",
    "SampledLoop",
    "SampledNorm",
    "cutoff_frequency",
    "gain_crossings",
    "hinf_norm",
    "is_stable",
    "peak_gain",
    "system_response",
]
