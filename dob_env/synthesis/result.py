"""The result every synthesis method returns, judged the same way by the exact norms."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult

from dob_env.analysis.loop import DesignMetrics, LoopModel
from dob_env.model.observer import REALIZATION
from dob_env.synthesis.problem import SynthesisProblem, evaluate_gain, initial_gain, loop_model

__all__ = ["SynthesisResult", "SynthesisWarning", "is_feasible", "make_result"]


class SynthesisWarning(RuntimeWarning):
    """A synthesis returned without a design that is feasible by the exact norms."""


def is_feasible(problem: SynthesisProblem, metrics: DesignMetrics) -> bool:
    """Whether a design with these exact ``metrics`` is feasible for ``problem``.

    (24b) < 1, (24c) <= gamma and (24d) <= -sigma_S (:attr:`DesignMetrics.feasible`), and
    :math:`\\max|\\lambda| \\le` ``max_pole_magnitude`` (to 1e-9 relative) when the
    problem sets one. :func:`make_result` and every method judge designs by it.
    """
    if not metrics.feasible:
        return False
    r = problem.max_pole_magnitude
    return r is None or bool(metrics.max_abs_eig <= r * (1 + 1e-9))


class SynthesisResult(OptimizeResult):
    """Result of :func:`synthesize`: a :class:`scipy.optimize.OptimizeResult` with the design.

    Attributes
    ----------
    problem : SynthesisProblem
        The problem solved.
    method : str
        Solver used.
    L : ndarray
        Observer gain (``tf2ss`` realization); also ``x``.
    metrics : DesignMetrics
        Every Table 1 quantity of ``L``, by the exact norms.
    objective : float
        Band objective (38) of ``L`` (exact); also ``fun``.
    feasible : bool
        (24b)-(24d) hold by the exact norms (and the implementability bound, if any).
    success : bool
        The solver converged to a feasible design.
    history : dict of list
        Per iteration of the returned design's path: ``objective`` (band peak),
        ``wu_t``, ``wp_s`` (grid peaks; exact after each exchange round) and ``phase``.
    iterations : int
        Solver iterations along that path (``nit``).
    total_iterations : int
        Iterations over all starts.
    seconds : float
        Wall time.
    poles : ndarray
        Eigenvalues of :math:`\\tilde A - L\\tilde C`.
    L0 : ndarray
        Initial gain.
    """

    def as_dict(self) -> dict:
        """JSON-ready summary (``L``, ``metrics``, ``iterations``, ``seconds``, ...)."""
        out = {
            "method": self.method,
            "L": [float(v) for v in self.L],
            "realization": REALIZATION,
            "objective": float(self.objective),
            "feasible": bool(self.feasible),
            "success": bool(self.success),
            "metrics": self.metrics.as_dict(),
            "iterations": int(self.iterations),
            "total_iterations": int(self.get("total_iterations", self.iterations)),
            "seconds": float(self.seconds),
            "message": str(self.message),
            "max_pole_magnitude": self.problem.max_pole_magnitude,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
        }
        for key in ("bound_active", "starts", "start_objectives"):
            if key in self:
                val = self[key]
                out[key] = val.tolist() if isinstance(val, np.ndarray) else val
        return out


def make_result(
    problem: SynthesisProblem,
    L,
    *,
    method: str,
    iterations: int,
    seconds: float,
    history: dict | None = None,
    message: str = "",
    converged: bool = True,
    loop: LoopModel | None = None,
    **extra: Any,
) -> SynthesisResult:
    """Build a :class:`SynthesisResult`, judging ``L`` by the exact norms.

    Every method goes through here, so every result is checked the same way:
    ``feasible`` means (24b) < 1, (24c) <= gamma, (24d) <= -sigma_S by
    :meth:`LoopModel.metrics`, and :math:`\\max|\\lambda| \\le` ``max_pole_magnitude``
    when the problem sets one; ``success = converged and feasible``.
    """
    loop = loop_model(problem) if loop is None else loop
    L = loop.aug.check_gain(L)
    metrics = evaluate_gain(problem, L, loop)  # with the sampled (24b), for every design
    feasible = is_feasible(problem, metrics)
    success = bool(converged and feasible)
    if not feasible:
        why = _violations(problem, metrics)
        message = (message + "; " if message else "") + (
            "design is NOT feasible by the exact norms: " + "; ".join(why)
        )
    return SynthesisResult(
        x=L,
        L=L,
        fun=metrics.band_objective,
        objective=metrics.band_objective,
        metrics=metrics,
        feasible=bool(feasible),
        success=success,
        status=0 if success else 1,
        message=message,
        method=method,
        problem=problem,
        history=history or {"objective": [], "wu_t": [], "wp_s": [], "phase": []},
        iterations=int(iterations),
        nit=int(iterations),
        seconds=float(seconds),
        poles=loop.aug.eigenvalues(L),
        L0=initial_gain(problem, loop),
        **extra,
    )


def _violations(problem: SynthesisProblem, m: DesignMetrics) -> list[str]:
    """Human-readable list of the constraints ``m`` violates."""
    out = []
    if not m.stable:
        out.append("observer unstable")
    if not m.wu_t < 1.0:
        out.append(f"(24b) ||Wu T|| = {m.wu_t:.6g} >= 1")
    if problem.sampled is not None and problem.sampled.stability and not m.rho_sampled < 1.0:
        out.append(
            f"sampled loop unstable at a (K_N, delay) corner: spectral radius {m.rho_sampled:.6g}"
        )
    models = () if problem.sampled is None else problem.sampled.gravity_models
    if False in models and not m.wu_t_sampled < 1.0:
        out.append(
            f"(24b) on the loop sampled at {problem.sampled.dt:g} s: ||Wu T_d|| = "
            f"{m.wu_t_sampled:.6g} >= 1"
        )
    if True in models and not m.wu_t_sampled_as_run < 1.0:
        out.append(
            f"(24b) on the loop as it runs (gravity, sampled feedback linearization): "
            f"||Wu T_d|| = {m.wu_t_sampled_as_run:.6g} >= 1"
        )
    if not m.wp_s <= problem.gamma:
        out.append(f"(24c) ||Wp(1-Q)|| = {m.wp_s:.6g} > gamma = {problem.gamma:g}")
    if not m.max_re_eig <= -problem.sigma_s:
        out.append(f"(24d) max Re lambda = {m.max_re_eig:.6g} > -sigma_s = {-problem.sigma_s:g}")
    r = problem.max_pole_magnitude
    if r is not None and not m.max_abs_eig <= r * (1 + 1e-9):
        out.append(f"max |lambda| = {m.max_abs_eig:.6g} > max_pole_magnitude = {r:g}")
    return out or ["unknown"]
