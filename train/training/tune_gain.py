"""The ``cmaes`` agent: one observer pole set tuned by CMA-ES on the gain env's reward.

:func:`tune_gain_agent` runs :func:`agents.gain.tune_cmaes` (every candidate on the same
draws and noise) and returns the :class:`agents.gain.FixedGainAgent` it found, with what it
scored and what it cost; ``dob tune-gain`` (:mod:`train.cli.tune_gain`) writes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.gain import FixedGainAgent, TuneResult, tune_cmaes

__all__ = ["CONSTRAINT_PENALTY", "GainTuning", "tune_gain_agent"]

#: Reward cost per unit of violation of (24b), (24c), (24d) or the sampled (24b) with
#: ``constrained``: an RMS error is a few 1e-2 rad, so a violation of 1e-5 already costs
#: as much.
CONSTRAINT_PENALTY = 1000.0


@dataclass(frozen=True)
class GainTuning:
    """What :func:`tune_gain_agent` found: the agent, CMA-ES's result, the agent's record."""

    agent: FixedGainAgent
    result: TuneResult
    info: dict[str, Any]


def tune_gain_agent(
    scenario,
    *,
    episodes: int,
    seed: int,
    generations: int,
    popsize: int,
    sigma0: float,
    constrained: bool = False,
    name: str = "cmaes",
    command: str | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> GainTuning:
    """Tune one pole set by CMA-ES on ``episodes`` draws of ``scenario`` from ``seed``.

    ``constrained``: a gain that breaks (24b)-(24d) or the sampled (24b) is penalized by
    :data:`CONSTRAINT_PENALTY` per unit of violation. ``command`` is stored in the agent's
    file (the line that re-creates it).
    """
    task_kwargs = {}
    if constrained:
        task_kwargs = {
            "metrics": True,
            "penalty_wu_t": CONSTRAINT_PENALTY,
            "penalty_wp_s": CONSTRAINT_PENALTY,
            "penalty_decay": CONSTRAINT_PENALTY,
            "penalty_wu_t_sampled": CONSTRAINT_PENALTY,
        }
    result = tune_cmaes(
        scenario,
        episodes=episodes,
        seed=seed,
        generations=generations,
        popsize=popsize,
        sigma0=sigma0,
        task_kwargs=task_kwargs or None,
        progress=progress,
    )
    info = {
        "objective": "mean reward of dob_env/ObserverGainTuning-v0 (-RMS e of a 4 s episode, "
        "-10 if diverged) on the draws reset with seeds seed .. seed+episodes-1",
        "scenario": str(scenario),
        "episodes": episodes,
        "seed": seed,
        "popsize": popsize,
        "sigma0": sigma0,
        "episodes_simulated": result.evaluations * episodes,
        **{k: v for k, v in result.as_dict().items() if k != "action"},
    }
    agent = FixedGainAgent(
        name,
        result.action,
        "one observer pole set tuned by CMA-ES on the gain env's reward "
        f"({scenario}, {episodes} draws from seed {seed})"
        + (
            ", infeasible gains penalized out ((24b)-(24d) and the sampled (24b))"
            if constrained
            else ""
        ),
        task_kwargs,
        result=info,
        command=command,
    )
    return GainTuning(agent=agent, result=result, info=info)
