"""The one interface every controller of dob-env has: SB3's ``predict``.

Two kinds of agent exist:

* **residual** agents act at every control step of ``dob_env/BacklashPendulumResidual-v1``:
  ``predict`` maps its observations to residual actions in ``[-1, 1]``. What loop they run
  on (``base``, ``controller``, ``action_scale``) is their :attr:`Agent.env_kwargs`.
* **gain** agents decide once per episode: ``predict`` maps the designer's context (the
  observation of ``dob_env/ObserverGainTuning-v0``) to an action of its pole map, from
  which :func:`agents.gain.gain_for` builds the observer gain L; the episode then runs
  with that L and a zero residual.

So one evaluator (:mod:`train.evaluation.evaluate`) scores classical and learned agents alike, in
single and vector form (``predict`` accepts one observation or a batch, as SB3's does).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from dob_env.errors import ConfigError

__all__ = ["AGENT_KINDS", "KINDS", "Agent", "PolicyPredictor", "batched", "listed_kind"]

#: The kinds of agent.
KINDS = ("residual", "gain")
#: The kinds ``dob agents``, the README's table of agents and the bench's headline print: a
#: classical loop, a learned residual correction, or a gain agent (one observer gain per
#: episode, tuned or learned).
AGENT_KINDS = ("classical", "learned", "gain")


def listed_kind(kind: str | None, classical: bool) -> str:
    """The word of :data:`AGENT_KINDS` for an agent of ``kind`` (:data:`KINDS`) and
    ``classical``: ``"classical"`` if it is, else ``"gain"`` for a gain agent, else
    ``"learned"`` (:attr:`Agent.listed_kind`; the headline's "kind" column reads it from a
    journal entry's ``kind`` and whether the agent is classical).
    """
    if classical:
        return "classical"
    return "gain" if kind == "gain" else "learned"


@runtime_checkable
class PolicyPredictor(Protocol):
    """What an evaluator needs of a policy: SB3's ``predict``.

    The protocol :class:`stable_baselines3.common.type_aliases.PolicyPredictor`, restated
    here so that importing an agent does not import SB3 (and torch): every SB3 model and
    every :class:`Agent` satisfies it (``tests/test_agents.py`` checks the signatures).
    """

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:
        """Actions for ``observation`` and the policy's next state (``None``: none)."""
        ...


def batched(observation: np.ndarray, dim: int) -> tuple[np.ndarray, bool]:
    """``(obs of shape (n, dim), was_single)``: SB3's convention for one or many observations."""
    obs = np.asarray(observation)
    if obs.ndim == 1:
        if obs.shape != (dim,):
            raise ValueError(f"observation: expected shape ({dim},), got {obs.shape}")
        return obs[None, :], True
    if obs.ndim != 2 or obs.shape[1] != dim:
        raise ValueError(f"observation: expected shape (n, {dim}), got {obs.shape}")
    return obs, False


class Agent(ABC):
    """A controller of the benchmark, classical or learned.

    Attributes
    ----------
    name : str
        Registry name (``dob``, ``two-dof``, ``cmaes``, ``residual``, ``gain``, ...).
    kind : {"residual", "gain"}
    description : str
        One line for ``dob agents``.
    classical : bool
        A classical design (its law and gains designed, nothing learned or tuned on
        episodes): ``dob bench`` reports it as a classical row and picks the strongest
        classical row among these agents. Default ``False``.
    listed_kind : {"classical", "learned", "gain"}
        What ``dob agents`` and the headline print, read from the two above
        (:func:`listed_kind`).
    """

    kind: ClassVar[str] = "residual"
    classical: ClassVar[bool] = False

    def __init__(self, name: str, description: str = "") -> None:
        self.name = name
        self.description = description

    @property
    def listed_kind(self) -> str:
        """``"classical"``, ``"learned"`` or ``"gain"`` (:func:`listed_kind`)."""
        return listed_kind(self.kind, self.classical)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """Arguments of the residual env this agent runs on (besides ``scenario``)."""
        return {}

    @property
    def action_dim(self) -> int:
        """Size of one action."""
        return 1

    @property
    def obs_dim(self) -> int | None:
        """Size of one observation (``None``: any)."""
        return None

    @property
    def trained_seeds(self) -> tuple[int, ...]:
        """Training seeds behind this agent (empty for classical agents)."""
        return ()

    @property
    def model_files(self) -> dict[str, str]:
        """``{file name: SHA-256}`` of the files the agent was loaded from (empty: none)."""
        return {}

    @abstractmethod
    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for one observation ``(obs_dim,)`` or a batch ``(n, obs_dim)``.

        Parameters
        ----------
        observation : ndarray
        state : any, optional
            The agent's memory (frame stack, LSTM state) returned by the last call.
        episode_start : ndarray of bool, shape (n,), optional
            Which envs start a new episode (their memory is cleared).
        deterministic : bool
            Classical agents ignore it; learned ones return their mean action.

        Returns
        -------
        (ndarray, state)
            Actions of shape ``(action_dim,)`` or ``(n, action_dim)``, and the new state.
        """

    def observation_jacobian(self, observation: np.ndarray) -> np.ndarray:
        """:math:`\\partial a/\\partial obs` of the deterministic action at each observation.

        Parameters
        ----------
        observation : ndarray, shape (n, obs_dim)

        Returns
        -------
        ndarray, shape (n, obs_dim)
            The derivative of the (clipped) action in ``[-1, 1]`` with respect to each
            observation entry, in the env's units (:mod:`agents.jacobian` converts them).

        Raises
        ------
        ConfigError
            Naming ``agent``, for an agent that cannot be differentiated (the default).
        """
        raise ConfigError("agent", f"{self.name}: its policy has no Jacobian (not differentiable)")

    def network(self):
        """The policy as a :class:`~agents.lipschitz.FeedforwardNetwork` (``None``: no weights).

        The Lipschitz bounds of :mod:`agents.lipschitz` take it.
        """
        return None

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
