"""Classical residual agents: the DOB loop alone and the 2-DOF design (zero learning).

Both return a zero residual: what distinguishes them is the loop they run on
(:attr:`~agents.base.Agent.env_kwargs`), built by the one implementation in
:mod:`dob_env` (control law (32), lead compensator (33), the DOB and, for ``two-dof``,
:class:`dob_env.model.feedforward.ReferenceFeedforward`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.base import Agent
from agents.lipschitz import FeedforwardNetwork
from dob_env.designs import CONTROLLER_NAMES, DEFAULT_CONTROLLER
from dob_env.envs.observation import OBSERVATION_NAMES
from dob_env.errors import ConfigError
from dob_env.resources import config_names

__all__ = ["TwoDofAgent", "ZeroResidualAgent"]


class ZeroResidualAgent(Agent):
    """The DOB-augmented loop with no residual: the classical rows of the benchmark.

    Parameters
    ----------
    controller : str
        Observer gain: ``"nlp_robust"`` (default, the env's), ``"nlp_implementable"``,
        ``"paper"``, ``"l0"``, ``"nlp"`` or ``"none"`` (no DOB: the lead compensator (33)
        and feedback linearization (32) alone).
    name : str, optional
        Registry name (default ``"dob"``, or ``"dob:<controller>"``).
    """

    classical = True

    def __init__(
        self,
        controller: str = DEFAULT_CONTROLLER,
        name: str | None = None,
        *,
        loop: dict[str, Any] | None = None,
    ) -> None:
        if controller not in CONTROLLER_NAMES and controller not in config_names("designs"):
            raise ConfigError(
                "controller",
                f"expected one of {list(CONTROLLER_NAMES)}, a shipped design or gain schedule "
                f"{config_names('designs')}, got {controller!r}",
            )
        if name is None:
            name = "dob" if controller == DEFAULT_CONTROLLER else f"dob:{controller}"
        what = "no DOB" if controller == "none" else f"DOB with the {controller} gain"
        super().__init__(name, f"paper's loop (32)+(33), {what}, zero residual")
        self.controller = controller
        self.loop = dict(loop or {})

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"controller": self.controller, "base": "dob", **self.loop}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        if obs.ndim == 1:
            return np.zeros(1, np.float32), state
        return np.zeros((obs.shape[0], 1), np.float32), state

    def observation_jacobian(self, observation) -> np.ndarray:
        """Zeros: the residual does not depend on the observation."""
        return np.zeros(np.atleast_2d(np.asarray(observation)).shape)

    def network(self) -> FeedforwardNetwork:
        """The zero policy (every Lipschitz bound is 0)."""
        return FeedforwardNetwork.zero(OBSERVATION_NAMES)


class TwoDofAgent(ZeroResidualAgent):
    """The strongest classical design: the NLP DOB plus the reference feedforward (2-DOF).

    The residual env with ``base="two-dof"`` adds, at every controller sample,

    .. math:: r_{ff}(t) = \\frac{J\\ddot y_{ref} + b\\dot y_{ref} + k y_{ref}}{\\bar K_N}
              + \\begin{cases}\\Delta_1 & \\dot r_{lin} > 0 \\\\ \\Delta_2 & \\dot r_{lin} < 0
              \\end{cases}

    evaluated half a sample ahead. Derivation: on the reference the lead compensator's
    error vanishes, the feedback linearization (32) cancels gravity, and the DOB sees the
    feedforward as a known input, so the nominal plant (25) needs exactly the inverse-model
    torque :math:`(J\\ddot y_{ref} + b\\dot y_{ref} + k y_{ref})/\\bar K_N`; the backlash of
    Fig. 4 delays the output by :math:`\\Delta_1` (rising) or :math:`\\Delta_2` (falling),
    which the inverse adds back. Every parameter is nominal (:math:`J, b, k, \\bar K_N` of
    (25)/(30), :math:`\\Delta_1 = -\\Delta_2 = 0.15` of §5.2.2), none is tuned on the test
    scenarios (:class:`dob_env.model.feedforward.ReferenceFeedforward` holds the law and its
    full derivation). This agent adds nothing to it: its action is zero.
    """

    def __init__(
        self,
        controller: str = DEFAULT_CONTROLLER,
        name: str = "two-dof",
        *,
        loop: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(controller, name, loop=loop)
        self.description = (
            f"2-DOF: {controller} DOB + nominal inverse-model reference feedforward "
            "+ backlash inverse, zero residual"
        )

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"controller": self.controller, "base": "two-dof", **self.loop}
