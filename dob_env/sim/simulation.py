"""The one closed-loop simulator of dob-env: (25) + (32) + (33) + DOB, single and batched.

:class:`ClosedLoop` (:mod:`dob_env.sim.closed_loop`) holds ``N`` sampled-data loops as
arrays and advances them with the numba kernel of :mod:`dob_env.sim.kernel`;
:class:`LoopState` and :class:`LoopMetrics` (:mod:`dob_env.sim.loop_state`) are its state
and accumulators; :func:`simulate` and :func:`simulate_batch` (:mod:`dob_env.sim.run`) run
whole scenarios on it into a :class:`SimulationResult` (:mod:`dob_env.sim.results`);
``dob simulate`` and the Gymnasium environments use the same kernel, so a zero-residual env
episode equals :func:`simulate` sample for sample. :func:`simulate_reference`
(:mod:`dob_env.sim.reference`) is an independent ``solve_ivp`` reference for validation.
This module gathers them under one name.
"""

from __future__ import annotations

from dob_env.model.discrete import discretize_zoh
from dob_env.sim.closed_loop import ClosedLoop
from dob_env.sim.kernel import PARAMS, SIGNALS, STATE
from dob_env.sim.loop_state import LoopMetrics, LoopState
from dob_env.sim.reference import simulate_reference
from dob_env.sim.results import SimulationResult, W2Extraction
from dob_env.sim.run import MAX_RECORD_BYTES, check_recording, extract_w2, simulate, simulate_batch

__all__ = [
    "MAX_RECORD_BYTES",
    "PARAMS",
    "SIGNALS",
    "STATE",
    "ClosedLoop",
    "LoopMetrics",
    "LoopState",
    "SimulationResult",
    "W2Extraction",
    "check_recording",
    "discretize_zoh",
    "extract_w2",
    "simulate",
    "simulate_batch",
    "simulate_reference",
]
