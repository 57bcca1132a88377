"""Observer-gain synthesis (24)/(38): one problem, several methods, one result type.

Stage-one placeholder: re-exports the public names of :mod:`dob_env.synthesis.nlp`.
"""

from dob_env.synthesis.nlp import (
    LAZY_METHODS,
    METHODS,
    PoleParametrization,
    SolverOptions,
    SynthesisProblem,
    SynthesisResult,
    SynthesisWarning,
    available_methods,
    evaluate_gain,
    initial_gain,
    load_problem,
    loop_model,
    make_result,
    register_method,
    sampled_spectral_radius,
    solve_nlp,
    synthesize,
)

__all__ = [
    "LAZY_METHODS",
    "METHODS",
    "PoleParametrization",
    "SolverOptions",
    "SynthesisProblem",
    "SynthesisResult",
    "SynthesisWarning",
    "available_methods",
    "evaluate_gain",
    "initial_gain",
    "load_problem",
    "loop_model",
    "make_result",
    "register_method",
    "sampled_spectral_radius",
    "solve_nlp",
    "synthesize",
]
