"""Gain agents: choose the observer gain L once per episode from the designer's context.

``predict`` maps the context (the observation of ``dob_env/ObserverGainTuning-v0``) to an
action of the env's pole map; :func:`gain_for` turns it into the gain L of that scenario's
nominal model, exactly as the env does (:meth:`dob_env.envs.gain.GainTask.context`), and
:func:`action_for_gain` goes back from a gain (an NLP design, say) to its action.

:class:`FixedGainAgent` plays one action whatever the context: what a black-box tuner
such as CMA-ES (:func:`tune_cmaes`, the ``cmaes`` agent) finds. :class:`GainObjective` is
the tuner's objective, the gain env's mean episode reward on fixed draws, also used to
compare any fixed gain on the same footing.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.base import Agent
from dob_env.config import read_yaml
from dob_env.envs.gain import GainTask
from dob_env.errors import ConfigError, check_finite, check_int
from dob_env.files import write_text_atomic
from dob_env.memory import check_allocation
from dob_env.plain import to_plain
from dob_env.sim.scenarios import Scenario

__all__ = [
    "FixedGainAgent",
    "GainAgent",
    "GainObjective",
    "TuneResult",
    "action_for_gain",
    "gain_for",
    "tune_cmaes",
]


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
    """The observer gain L (``tf2ss``) that ``action`` gives for ``scenario``.

    The same L as ``info["L"]`` of the gain env stepped with ``action`` on ``scenario``
    (out-of-range entries are clipped, as the env does).
    """
    a, _ = task.check_actions(action)
    gmap, _ = task.context(scenario)
    return gmap.gain(a[0])


def action_for_gain(task: GainTask, scenario: Scenario, L) -> np.ndarray:
    """The pole-map action whose gain on ``scenario``'s nominal model is ``L``.

    The inverse of :func:`gain_for` (the preimage with the factors sorted, see
    :meth:`dob_env.envs.gain_param.PoleMap.action`).

    Raises
    ------
    ConfigError
        Naming ``poles`` if the poles of L leave the task's pole region.
    """
    gmap, _ = task.context(scenario)
    return gmap.action(L)


class GainObjective:
    """Mean reward of the gain env for pole-map actions, on fixed draws (common random numbers).

    Episode ``i`` is what ``dob_env/ObserverGainTuning-v0`` gives after
    ``reset(seed=seed + i)``: the scenario drawn from that seed and the sensor noise that
    follows it in the same generator. Every call evaluates every candidate on exactly these
    draws and noise sequences, so the objective is a deterministic function of the action,
    and the candidates of a call run in one batched simulation.

    Parameters
    ----------
    scenario : str, Path, Scenario or ScenarioDistribution
        Source of the draws (see :func:`dob_env.sim.randomization.load_scenario_or_distribution`).
    episodes : int
        Number of draws.
    seed : int
        Seed of draw 0.
    task_kwargs : dict, optional
        Further arguments of :class:`~dob_env.envs.gain.GainTask` (``metrics`` defaults to
        False here: the reward needs no norms).
    """

    def __init__(
        self, scenario="train", *, episodes: int = 64, seed: int = 0, task_kwargs=None
    ) -> None:
        from gymnasium.utils import seeding

        self.episodes = check_int("episodes", episodes, 1)
        self.seed = check_int("seed", seed, 0)
        self.task = GainTask(scenario, **{"metrics": False, **dict(task_kwargs or {})})
        rngs = [seeding.np_random(self.seed + i)[0] for i in range(self.episodes)]
        self.draws = [self.task.draw(rng) for rng in rngs]
        self._rngs = rngs  # positioned after the draw: the noise comes next
        self.evaluations = 0

    @property
    def action_dim(self) -> int:
        """Size of one action (the observer order)."""
        return self.task.n

    def _run(self, actions, m: int) -> tuple[np.ndarray, list[dict]]:
        """Rewards and infos of ``actions`` (shape ``(m * episodes, n)``, draw-major per block)."""
        a = np.asarray(actions)
        if a.dtype.kind in "fiu":
            a = a.astype(np.float32)  # the env's action dtype: what an agent plays
        E = self.episodes
        checked, clipped = self.task.check_actions(a, m * E)
        rngs = [copy.deepcopy(r) for _ in range(m) for r in self._rngs]
        r, infos, _ = self.task.evaluate(self.draws * m, checked, rngs, n_clipped=clipped)
        return r, infos

    def rewards(self, actions) -> tuple[np.ndarray, list[list[dict]]]:
        """Per-episode rewards and infos of each action (the same action on every draw).

        Parameters
        ----------
        actions : array_like, shape (m, n) or (n,)
            Rounded to float32 first, the dtype of the env's action space (so an action
            scores here exactly what it scores in the env and as a :class:`FixedGainAgent`).

        Returns
        -------
        rewards : ndarray, shape (m, episodes)
        infos : list (m) of list (episodes) of dict
            The gain env's ``info`` of each episode.
        """
        a = np.asarray(actions)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2:
            raise ConfigError("action", f"expected shape (m, {self.task.n}), got {a.shape}")
        m, E = a.shape[0], self.episodes
        r, infos = self._run(np.repeat(a, E, axis=0), m)
        self.evaluations += m
        return r.reshape(m, E), [infos[k * E : (k + 1) * E] for k in range(m)]

    def contexts(self) -> np.ndarray:
        """The observations of the draws, shape ``(episodes, obs_dim)`` (what ``reset`` shows)."""
        return np.stack([d.obs for d in self.draws])

    def agent_rewards(self, agent: Agent) -> tuple[np.ndarray, list[dict]]:
        """Per-episode rewards and infos of a gain agent that sees each draw's context.

        ``agent.predict(self.contexts())`` chooses one action per draw (deterministic).
        """
        actions, _ = agent.predict(self.contexts(), deterministic=True)
        r, infos = self._run(np.asarray(actions).reshape(self.episodes, -1), 1)
        self.evaluations += 1
        return r, infos

    def __call__(self, actions) -> np.ndarray:
        """Mean reward of each action, shape ``(m,)`` (a float for one action of shape (n,))."""
        single = np.asarray(actions).ndim == 1
        r, _ = self.rewards(actions)
        mean = r.mean(axis=1)
        return float(mean[0]) if single else mean

    def action_of(self, L) -> np.ndarray:
        """The action of gain ``L`` on the nominal model of draw 0 (:func:`action_for_gain`)."""
        return action_for_gain(self.task, self.draws[0].scenario, L)


class FixedGainAgent(GainAgent):
    """One pole-map action for every context.

    Parameters
    ----------
    name : str
    action : array_like, shape (n,)
        In ``[-1, 1]`` (see :class:`dob_env.envs.gain_param.PoleMap`).
    description : str
    task_kwargs : dict, optional
    result : dict, optional
        How the action was found (kept by :meth:`save` and :meth:`from_file`).
    command : str, optional
        The command that produced it.
    """

    def __init__(
        self,
        name: str,
        action,
        description: str = "",
        task_kwargs=None,
        *,
        result: Mapping | None = None,
        command: str | None = None,
    ) -> None:
        super().__init__(name, description, task_kwargs)
        a = check_finite("action", action).ravel()
        if a.size == 0:
            raise ConfigError("action", "expected at least one entry")
        if np.any(np.abs(a) > 1.0):
            raise ConfigError("action", f"entries must lie in [-1, 1], got {a.tolist()}")
        self.action = a.astype(np.float32)
        self.result = dict(result or {})
        self.command = command

    @property
    def action_dim(self) -> int:
        return self.action.size

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.ndim == 1:
            return self.action.copy(), state
        return np.tile(self.action, (obs.shape[0], 1)), state

    def to_dict(self) -> dict:
        """``{name, action, description, task_kwargs, result, command}`` (YAML-ready)."""
        out: dict[str, Any] = {
            "name": self.name,
            "action": [float(x) for x in self.action],
            "description": self.description,
            "task_kwargs": dict(self.task_kwargs),
        }
        if self.result:
            out["result"] = to_plain(self.result)
        if self.command:
            out["command"] = self.command
        return out

    def save(self, path: str | Path, *, overwrite: bool = True) -> Path:
        """Write :meth:`to_dict` as YAML (what :meth:`from_file` reads), atomically; parents
        are created. ``overwrite=False`` refuses an existing file (an exclusive create)."""
        p = Path(path)
        if p.is_dir():
            raise ConfigError("out", f"{p} is a folder; give a .yaml file name")
        if p.suffix not in (".yaml", ".yml"):
            raise ConfigError("out", f"expected a .yaml or .yml file name, got {p}")
        text = (
            f"# fixed-gain agent {self.name!r}: one observer pole-map action "
            "(dob_env/ObserverGainTuning-v0)\n"
            + yaml.safe_dump(self.to_dict(), sort_keys=False, width=1000)
        )
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError("out", f"cannot write {p}: {exc.strerror}") from exc
        return write_text_atomic(p, text, field="out", exclusive=not overwrite)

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
        for key in ("task_kwargs", "result"):
            if data.get(key) is not None and not isinstance(data[key], Mapping):
                raise ConfigError(f"agent.{key}", f"expected a mapping, got {data[key]!r}")
        return cls(
            name or data.get("name", Path(path).stem),
            data["action"],
            data.get("description", ""),
            data.get("task_kwargs"),
            result=data.get("result"),
            command=data.get("command"),
        )


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune_cmaes` found and what it cost.

    Attributes
    ----------
    action : ndarray
        The best action evaluated (in ``[-1, 1]``).
    score : float
        Its mean reward on the tuning draws (:class:`GainObjective`).
    start_score : float
        The mean reward of the starting point ``x0``.
    evaluations : int
        Objective evaluations (candidates), each over ``episodes`` episodes.
    generations : int
        CMA-ES generations run.
    seconds : float
    history : tuple of float
        Best mean reward of each generation.
    stop : str
        Why the search ended (``generations`` or CMA-ES's own criteria).
    """

    action: np.ndarray
    score: float
    start_score: float
    evaluations: int
    generations: int
    seconds: float
    history: tuple[float, ...]
    stop: str = "generations"

    def as_dict(self) -> dict:
        """JSON/YAML-ready."""
        return {
            "action": [float(x) for x in self.action],
            "score": float(self.score),
            "start_score": float(self.start_score),
            "evaluations": int(self.evaluations),
            "generations": int(self.generations),
            "seconds": round(float(self.seconds), 2),
            "stop": self.stop,
            "best_per_generation": [float(x) for x in self.history],
        }


#: Memory of one draw kept by :class:`GainObjective` (its scenario and generator) and of
#: one candidate's episode in a generation's batch [bytes]: measured (tracemalloc) at about
#: 4 KiB and 45 KiB for the gain env's 4 s episodes, doubled as a margin.
_DRAW_BYTES, _EPISODE_BYTES = 8 << 10, 96 << 10


def tune_cmaes(
    scenario="train",
    *,
    episodes: int = 64,
    seed: int = 0,
    generations: int = 40,
    popsize: int = 12,
    sigma0: float = 0.4,
    x0=None,
    task_kwargs: dict | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> TuneResult:
    """CMA-ES over one pole-map action, on the gain env's episode reward (seeded).

    The objective of a candidate is the mean reward of ``dob_env/ObserverGainTuning-v0``
    (:math:`-\\mathrm{RMS}(e)` of the episode, ``-divergence_penalty`` if it diverges)
    over the same ``episodes`` scenario draws and sensor-noise sequences (the env reset
    with seeds ``seed`` ... ``seed + episodes - 1``: common random numbers,
    :class:`GainObjective`); a generation's candidates are simulated in one batch. The
    search starts from ``x0`` (default the centre of the action box) with step ``sigma0``
    and is bounded to ``[-1, 1]`` (``cma``'s ``BoundTransform``: every candidate is in the
    box). CMA-ES draws its samples from its own generator seeded with ``seed``, never
    from ``numpy.random``'s global state, so the same arguments give the same result.

    Parameters
    ----------
    scenario : str, Path, Scenario or ScenarioDistribution
    episodes : int
        Draws per evaluation.
    seed : int
        Seed of the first draw and of CMA-ES.
    generations : int
        Most generations (CMA-ES may stop earlier on its own criteria).
    popsize : int
        Candidates per generation (>= 2).
    sigma0 : float
        Initial step size, in action units (the box has width 2).
    x0 : array_like, optional
        Starting point in ``[-1, 1]^n``.
    task_kwargs : dict, optional
        Arguments of the gain task (pole region, penalties, ...).
    progress : callable, optional
        ``progress(generation, best_so_far)`` after each generation.

    Returns
    -------
    TuneResult
    """
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - an optional dependency
        raise ConfigError(
            "cma", "CMA-ES needs the cma package: pip install 'dob-env[global]'"
        ) from exc

    generations = check_int("generations", generations, 1)
    popsize = check_int("popsize", popsize, 2)
    episodes = check_int("episodes", episodes, 1)
    if not (isinstance(sigma0, int | float) and math.isfinite(sigma0) and 0 < sigma0 <= 2):
        raise ConfigError("sigma0", f"expected a step in (0, 2], got {sigma0!r}")
    check_allocation(
        "episodes",
        episodes * (_DRAW_BYTES + popsize * _EPISODE_BYTES),
        f"{episodes} draws for {popsize} candidates a generation",
    )
    objective = GainObjective(scenario, episodes=episodes, seed=seed, task_kwargs=task_kwargs)
    n = objective.action_dim
    start = np.zeros(n) if x0 is None else check_finite("x0", x0).ravel()
    start = start.astype(np.float32).astype(float)
    if start.shape != (n,) or np.any(np.abs(start) > 1.0):
        raise ConfigError("x0", f"expected {n} entries in [-1, 1], got {start.tolist()}")
    rng = np.random.default_rng(seed)

    def randn(*shape):
        return rng.standard_normal(shape)

    t0 = time.perf_counter()
    start_score = objective(start)
    es = cma.CMAEvolutionStrategy(
        start,
        float(sigma0),
        {
            "bounds": [-1.0, 1.0],
            "popsize": popsize,
            "randn": randn,
            "seed": np.nan,  # seeding is the randn generator's
            "verbose": -9,
        },
    )
    history: list[float] = []
    best_a, best_f = start.copy(), start_score
    stop = "generations"
    for gen in range(generations):
        cands = np.array(es.ask()).astype(np.float32).astype(float)
        scores = objective(cands)
        k = int(np.argmax(scores))
        if scores[k] > best_f:
            best_f, best_a = float(scores[k]), cands[k].copy()
        es.tell(list(cands), [-float(f) for f in scores])
        history.append(float(scores[k]))
        if progress is not None:
            progress(gen, best_f)
        if es.stop():
            stop = ", ".join(sorted(es.stop()))
            break
    favorite = np.clip(np.asarray(es.result.xfavorite, np.float32), -1.0, 1.0).astype(float)
    f_fav = objective(favorite)
    if f_fav > best_f:
        best_f, best_a = f_fav, favorite
    return TuneResult(
        action=np.clip(best_a, -1.0, 1.0),
        score=float(best_f),
        start_score=float(start_score),
        evaluations=objective.evaluations,
        generations=len(history),
        seconds=time.perf_counter() - t0,
        history=tuple(history),
        stop=stop,
    )
