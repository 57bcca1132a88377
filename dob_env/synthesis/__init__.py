"""Observer-gain synthesis (24)/(38): one problem, several methods, one result type.

- :mod:`~dob_env.synthesis.problem`: :class:`SynthesisProblem` (and the ``nlp`` options),
  the loop it defines, the exact judgement of a gain, the infeasibility checks;
- :mod:`~dob_env.synthesis.result`: :class:`SynthesisResult`, built by :func:`make_result`
  for every method, so that every design is judged the same way;
- :mod:`~dob_env.synthesis.toolkit`: what the methods share (pole coordinates, the grid
  NLP, the exact peaks, the BLAS limit);
- one module per method: :mod:`~dob_env.synthesis.nlp`, :mod:`~dob_env.synthesis.sdp`,
  :mod:`~dob_env.synthesis.nonsmooth`, :mod:`~dob_env.synthesis.global_search`
  (method ``"global"``);
- :mod:`~dob_env.synthesis.registry`: the methods by name and :func:`synthesize`;
- :mod:`~dob_env.synthesis.compare`: every method on one problem, Table 1, the trade-off.

Imports flow problem → result → toolkit → methods → registry → compare; the floor uses
:mod:`dob_env.model` and :mod:`dob_env.analysis`, never :mod:`dob_env.sim` or the envs.
"""

from typing import TYPE_CHECKING

from dob_env.lazy import attach

if TYPE_CHECKING:  # lazy re-exports (dob_env.lazy): each imported on first use
    from dob_env.synthesis.nlp import solve_nlp
    from dob_env.synthesis.problem import (
        SampledConstraint,
        SolverOptions,
        SynthesisProblem,
        check_necessary_conditions,
        corner_radii,
        evaluate_gain,
        initial_gain,
        load_problem,
        loop_model,
        sampled_loop,
        sampled_spectral_radius,
    )
    from dob_env.synthesis.registry import (
        LAZY_METHODS,
        METHODS,
        available_methods,
        register_method,
        synthesize,
    )
    from dob_env.synthesis.result import SynthesisResult, SynthesisWarning, is_feasible, make_result
    from dob_env.synthesis.schedule import ReferenceSchedule, load_schedule, synthesize_schedule
    from dob_env.synthesis.toolkit import PoleParametrization

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "LAZY_METHODS",
    "METHODS",
    "PoleParametrization",
    "ReferenceSchedule",
    "SampledConstraint",
    "SolverOptions",
    "SynthesisProblem",
    "SynthesisResult",
    "SynthesisWarning",
    "available_methods",
    "check_necessary_conditions",
    "corner_radii",
    "evaluate_gain",
    "initial_gain",
    "is_feasible",
    "load_problem",
    "load_schedule",
    "loop_model",
    "make_result",
    "register_method",
    "sampled_loop",
    "sampled_spectral_radius",
    "solve_nlp",
    "synthesize",
    "synthesize_schedule",
]
