"""An asymmetric actor-critic: the critic sees simulator truth, the actor only the measurement.

With ``dob.asymmetric_critic: true`` (and ``privileged: true`` in ``dob.env_kwargs``) the
residual env appends :data:`dob_env.envs.observation.PRIVILEGED_NAMES` to the observation
(true angle, rate and error, the disturbance torque, δ_K, the backlash width, the
disturbance frequency). The value function reads all of it, which can make the advantage
estimates less noisy; the actor reads only the :data:`ACTOR_ENTRIES` leading entries
(:data:`~dob_env.envs.observation.OBSERVATION_NAMES`), what a real controller measures: its
features are the observation with the privileged entries set to zero (a mask after
``VecNormalize``), so the deployed policy is a function of the measurement alone. The mask keeps one
``features_dim`` for both networks (SB3's ``MlpExtractor`` takes one); the actor's first
layer weights on the masked entries get no gradient and never act.

SB3 has no such policy; it is :class:`stable_baselines3.common.policies.ActorCriticPolicy`
with a separate, masking actor feature extractor (the critic keeps SB3's own
``FlattenExtractor``).
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from dob_env.envs.observation import OBSERVATION_NAMES
from dob_env.errors import ConfigError

__all__ = ["ACTOR_ENTRIES", "ActorView", "AsymmetricActorCriticPolicy"]

#: The actor's entries: the measurable observation (the privileged ones follow it).
ACTOR_ENTRIES = len(OBSERVATION_NAMES)


class ActorView(BaseFeaturesExtractor):
    """The flat observation with every entry from ``actor_entries`` on set to zero.

    Parameters
    ----------
    observation_space : gymnasium.spaces.Box
        A flat Box of the measurable entries followed by the privileged ones.
    actor_entries : int
        How many leading entries the actor sees.
    """

    def __init__(self, observation_space: spaces.Box, actor_entries: int) -> None:
        n = int(spaces.flatdim(observation_space))
        if not 0 < actor_entries <= n:
            raise ConfigError("actor_entries", f"expected 1..{n}, got {actor_entries!r}")
        super().__init__(observation_space, n)
        mask = torch.zeros(n)
        mask[:actor_entries] = 1.0
        # not persistent: the mask follows from actor_entries, a constructor argument
        self.register_buffer("mask", mask, persistent=False)
        self.actor_entries = int(actor_entries)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        """The observations, flattened, privileged entries zeroed."""
        return torch.flatten(observations, start_dim=1) * self.mask


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` whose actor sees the first ``actor_entries`` entries only.

    Parameters
    ----------
    observation_space, action_space, lr_schedule
        As :class:`~stable_baselines3.common.policies.ActorCriticPolicy`.
    actor_entries : int
        The number of measurable entries (the rest is the critic's alone).
    **kwargs
        Every other ``ActorCriticPolicy`` argument; ``share_features_extractor`` is
        always ``False`` and ``features_extractor_class`` SB3's ``FlattenExtractor``
        (the critic's).
    """

    def __init__(
        self, observation_space, action_space, lr_schedule, *, actor_entries: int, **kwargs
    ) -> None:
        for key in ("share_features_extractor", "features_extractor_class"):
            if key in kwargs:
                raise ConfigError(f"policy_kwargs.{key}", "fixed by the asymmetric policy")
        super().__init__(
            observation_space, action_space, lr_schedule, share_features_extractor=False, **kwargs
        )
        # The extractors hold no parameters, so the optimizer built in _build stays valid.
        self.actor_entries = int(actor_entries)
        self.pi_features_extractor = ActorView(observation_space, self.actor_entries)
        self.features_extractor = self.pi_features_extractor

    def _get_constructor_parameters(self) -> dict:
        data = super()._get_constructor_parameters()
        data.pop("share_features_extractor", None)
        data.pop("features_extractor_class", None)
        data["actor_entries"] = self.actor_entries
        return data
