"""The synthesis methods by name, and :func:`synthesize`, the one entry point.

``nlp`` is registered here; ``sdp``, ``nonsmooth`` and ``global`` live in their own modules
and are imported on first use (:data:`LAZY_METHODS`), so that ``import dob_env`` does not
load them (``sdp`` and ``global`` need the optional cvxpy and cma when they run).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

from dob_env.errors import ConfigError
from dob_env.synthesis.nlp import solve_nlp
from dob_env.synthesis.problem import SynthesisProblem
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning

__all__ = ["LAZY_METHODS", "METHODS", "available_methods", "register_method", "synthesize"]

#: Synthesis methods by name; each takes ``(problem, *, progress=...)`` and returns a
#: :class:`SynthesisResult` (built with :func:`make_result`).
METHODS: dict[str, Callable[..., SynthesisResult]] = {"nlp": solve_nlp}

#: Built-in methods living in their own modules, imported on first use.
LAZY_METHODS: dict[str, str] = {
    "sdp": "dob_env.synthesis.sdp:solve_sdp",
    "nonsmooth": "dob_env.synthesis.nonsmooth:solve_nonsmooth",
    "global": "dob_env.synthesis.global_search:solve_global",
}


def available_methods() -> list[str]:
    """Names accepted by :func:`synthesize` (registered and built-in lazy ones)."""
    return sorted(set(METHODS) | set(LAZY_METHODS))


def _method(name: str) -> Callable[..., SynthesisResult]:
    if name not in METHODS and name in LAZY_METHODS:
        module, func = LAZY_METHODS[name].split(":")
        try:
            METHODS[name] = getattr(importlib.import_module(module), func)
        except (ModuleNotFoundError, AttributeError) as exc:
            raise ConfigError("method", f"method {name!r} is not available: {exc}") from exc
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(
            "method", f"unknown method {name!r}; available: {available_methods()}"
        ) from None


def register_method(name: str, solver: Callable[..., SynthesisResult]) -> None:
    """Make ``solver`` available as ``synthesize(problem, method=name)``."""
    if not isinstance(name, str) or not name:
        raise ConfigError("method", f"expected a non-empty name, got {name!r}")
    METHODS[name] = solver


def synthesize(
    problem: SynthesisProblem, method: str = "nlp", *, progress: bool = False, **options: Any
) -> SynthesisResult:
    """Synthesize an observer gain for ``problem`` with ``method``.

    Parameters
    ----------
    problem : SynthesisProblem
        The problem (24)/(38).
    method : str
        Key of :data:`METHODS` (``"nlp"``).
    progress : bool
        Progress bar on stderr.
    **options
        Passed to the method.

    Returns
    -------
    SynthesisResult

    Warns
    -----
    SynthesisWarning
        When the result is not a success (not feasible by the exact norms).
    """
    if not isinstance(problem, SynthesisProblem):
        raise ConfigError("problem", f"expected a SynthesisProblem, got {type(problem).__name__}")
    try:
        solver = _method(method)
    except TypeError:
        raise ConfigError("method", f"expected a method name, got {method!r}") from None
    res = solver(problem, progress=progress, **options)
    if not res.success:
        warnings.warn(
            f"synthesis ({method}) did not succeed: {res.message}", SynthesisWarning, stacklevel=2
        )
    return res
