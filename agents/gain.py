"""Gain agents: choose the observer gain L once per episode from the designer's context.

``predict`` maps the context (the observation of ``dob_env/ObserverGainTuning-v0``) to an
action of the env's pole map; :func:`gain_for` turns it into the gain L of that scenario's
nominal model, exactly as the env does (:meth:`dob_env.envs.gain.GainTask.context`).

:class:`FixedGainAgent` plays one action whatever the context: what a black-box tuner
such as CMA-ES (:func:`tune_cmaes`, the ``cmaes`` agent) finds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent
from dob_env.config import read_yaml
from dob_env.envs.gain import GainTask
from dob_env.errors import ConfigError, check_finite
from dob_env.sim.scenarios import Scenario

__all__ = ["FixedGainAgent", "GainAgent", "TuneResult", "gain_for", "tune_cmaes"]


class GainAgent(Agent):
    """Base of the agents that set L per episode (their residual is zero).

    Parameters
    ----------
    name, description : str
    task_kwargs : dict, optional
        Arguments of :class:`~dob_env.envs.gain.GainTask` (pole region, problem) the agent
        was built for; its observation and action mean what they mean there.
    """

    kind = "gain"

    def __init__(self, name: str, description: str = "", task_kwargs: dict | None = None):
        super().__init__(name, description)
        self.task_kwargs = dict(task_kwargs or {})

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"base": "dob"}

    def task(self, scenario) -> GainTask:
        """The gain task (context and pole map) of ``scenario`` for this agent."""
        return GainTask(scenario, **self.task_kwargs)


def gain_for(task: GainTask, scenario: Scenario, action) -> np.ndarray:
    """The observer gain L (``tf2ss``) that ``action`` gives for ``scenario``."""
    a, _ = task.check_actions(action)
    gmap, _ = task.context(scenario)
    return gmap.gain(a[0])


class FixedGainAgent(GainAgent):
    """One pole-map action for every context.

    Parameters
    ----------
    name : str
    action : array_like, shape (n,)
        In ``[-1, 1]`` (see :class:`dob_env.envs.gain_param.PoleMap`).
    description : str
    task_kwargs : dict, optional
    """

    def __init__(self, name: str, action, description: str = "", task_kwargs=None) -> None:
        super().__init__(name, description, task_kwargs)
        a = check_finite("action", action).ravel()
        if np.any(np.abs(a) > 1.0):
            raise ConfigError("action", f"entries must lie in [-1, 1], got {a.tolist()}")
        self.action = a.astype(np.float32)

    @property
    def action_dim(self) -> int:
        return self.action.size

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.ndim == 1:
            return self.action.copy(), state
        return np.tile(self.action, (obs.shape[0], 1)), state

    @classmethod
    def from_file(cls, path: str | Path, name: str | None = None) -> FixedGainAgent:
        """Load ``{name, action, task_kwargs, ...}`` written by :meth:`save`."""
        data = read_yaml(path, "agent")
        allowed = {"name", "action", "description", "task_kwargs", "result", "command"}
        for key in data:
            if key not in allowed:
                raise ConfigError(f"agent.{key}", f"unknown key; allowed are {sorted(allowed)}")
        if "action" not in data:
            raise ConfigError("agent.action", f"{path} has no action")
        return cls(
            name or data.get("name", Path(path).stem),
            data["action"],
            data.get("description", ""),
            data.get("task_kwargs"),
        )


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune_cmaes` found and what it cost."""

    action: np.ndarray
    score: float
    evaluations: int
    generations: int
    seconds: float
    history: tuple[float, ...]

    def as_dict(self) -> dict:
        """JSON/YAML-ready."""
        return {
            "action": [float(x) for x in self.action],
            "score": float(self.score),
            "evaluations": int(self.evaluations),
            "generations": int(self.generations),
            "seconds": round(float(self.seconds), 2),
            "best_per_generation": [float(x) for x in self.history],
        }


def tune_cmaes(
    scenario="train",
    *,
    episodes: int = 64,
    seed: int = 0,
    generations: int = 40,
    popsize: int = 12,
    sigma0: float = 0.4,
    task_kwargs: dict | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> TuneResult:
    """CMA-ES over one pole-map action, on the gain env's episode reward (seeded).

    The objective of a candidate is the mean reward of ``dob_env/ObserverGainTuning-v0``
    (:math:`-\\mathrm{RMS}(e)` of the episode, ``-divergence_penalty`` if it diverges)
    over the same ``episodes`` scenario draws and sensor-noise seeds (``seed`` ...
    ``seed + episodes - 1``, common random numbers), all simulated in one batch per
    generation. The search starts from the centre of the action box with step
    ``sigma0`` and is bounded to ``[-1, 1]`` (``cma``'s own bound handling).

    Returns
    -------
    TuneResult
    """
    import cma

    from dob_env.envs.gain_vector import ObserverGainTuningVectorEnv

    kwargs = {"metrics": False, **(task_kwargs or {})}
    venv = ObserverGainTuningVectorEnv(num_envs=episodes, scenario=scenario, **kwargs)
    n = venv.single_action_space.shape[0]
    es = cma.CMAEvolutionStrategy(
        np.zeros(n),
        sigma0,
        {"bounds": [-1.0, 1.0], "popsize": popsize, "seed": seed + 1, "verbose": -9},
    )
    t0 = time.perf_counter()
    history = []
    best_a, best_f = np.zeros(n), -np.inf
    evaluations = 0
    for gen in range(generations):
        cands = es.ask()
        scores = []
        for c in cands:
            venv.reset(seed=seed)
            _, r, *_ = venv.step(np.tile(np.asarray(c, np.float32), (episodes, 1)))
            f = float(np.mean(r))
            scores.append(f)
            evaluations += 1
            if f > best_f:
                best_f, best_a = f, np.asarray(c, float).copy()
        es.tell(cands, [-f for f in scores])
        history.append(max(scores))
        if progress is not None:
            progress(gen, best_f)
    venv.close()
    return TuneResult(
        action=np.clip(best_a, -1.0, 1.0),
        score=best_f,
        evaluations=evaluations,
        generations=generations,
        seconds=time.perf_counter() - t0,
        history=tuple(history),
    )
