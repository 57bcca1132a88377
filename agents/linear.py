"""A linear residual policy: gains on the physical observations (a reference for the certificate).

:class:`LinearFeedbackAgent` returns :math:`a = \\mathrm{clip}(\\sum_i k_i x_i / s, -1, 1)`
with :math:`x_i` the physical value of observation entry ``i`` (the env's entry times its
scale) and :math:`s` the action scale, so that the correction is :math:`\\sum_i k_i x_i`
N m: a lagged feedback at the control rate whose loop python-control can build. Its
Jacobian is exact and its Lipschitz constant is :math:`\\|k\\|`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.base import Agent, batched
from agents.jacobian import physical_scales
from agents.lipschitz import FeedforwardNetwork
from dob_env.envs.observation import OBSERVATION_NAMES
from dob_env.envs.residual_task import BASES, DEFAULT_CONTROLLER, DEFAULT_RESIDUAL_LIMIT
from dob_env.errors import ConfigError, check_finite, check_positive

__all__ = ["LinearFeedbackAgent"]


class LinearFeedbackAgent(Agent):
    """A correction torque linear in the physical observations, held over each control step.

    Parameters
    ----------
    gains : mapping of str to float
        N m of correction per unit of each observation entry (physical units of
        :data:`agents.jacobian.OBSERVATION_UNITS`: ``{"tracking_error": 5.0}`` is 5 N m/rad;
        ``"last_action"`` is per N m of the last correction). Unnamed entries get 0.
    name : str
    base, controller : str
        The loop it runs on (the residual env's ``base`` and ``controller``).
    action_scale : float
        N m per unit of action (default: the env's ``residual_limit``).
    loop : dict, optional
        Further env arguments (``observer_hold``, ``w_hat_lookahead``, ...).
    """

    def __init__(
        self,
        gains: Mapping[str, float],
        name: str = "linear",
        *,
        base: str = "dob",
        controller: str = DEFAULT_CONTROLLER,
        action_scale: float = DEFAULT_RESIDUAL_LIMIT,
        loop: Mapping[str, Any] | None = None,
    ) -> None:
        if not isinstance(gains, Mapping):
            raise ConfigError("gains", f"expected a mapping of entry -> gain, got {gains!r}")
        unknown = sorted(set(gains) - set(OBSERVATION_NAMES))
        if unknown:
            raise ConfigError("gains", f"unknown observation entries {unknown}")
        if base not in BASES:
            raise ConfigError("base", f"must be one of {list(BASES)}, got {base!r}")
        self.action_scale = check_positive("action_scale", action_scale)
        k = np.array([float(gains.get(n, 0.0)) for n in OBSERVATION_NAMES])
        self.gains = check_finite("gains", k)
        self.gains.setflags(write=False)
        terms = ", ".join(f"{v:g} {n}" for n, v in zip(OBSERVATION_NAMES, k, strict=True) if v)
        super().__init__(name, f"linear correction {terms or '0'} N m")
        self._row = self.gains * physical_scales(OBSERVATION_NAMES, self.action_scale)
        self._row = self._row / self.action_scale  # d a / d obs (env units)
        self._env = {"base": base, "controller": controller, "action_scale": self.action_scale}
        self._env.update(loop or {})

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._env)

    @property
    def obs_dim(self) -> int:
        return len(OBSERVATION_NAMES)

    def _raw(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(obs, dtype=float) @ self._row

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs, single = batched(observation, self.obs_dim)
        a = np.clip(self._raw(obs), -1.0, 1.0).astype(np.float32)[:, None]
        return (a[0] if single else a), state

    def observation_jacobian(self, observation) -> np.ndarray:
        """The constant row, zero where the action is clipped."""
        obs, _ = batched(observation, self.obs_dim)
        inside = np.abs(self._raw(obs)) <= 1.0
        return np.where(inside[:, None], self._row[None, :], 0.0)

    def network(self) -> FeedforwardNetwork:
        """One linear layer (no normalization)."""
        return FeedforwardNetwork(
            (self._row[None, :].copy(),),
            (),
            np.ones(self.obs_dim),
            self.action_scale,
            OBSERVATION_NAMES,
        )
