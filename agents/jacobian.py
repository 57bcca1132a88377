"""The policy's Jacobian :math:`\\partial a/\\partial obs`, by autograd, and its gains in physical units.

:func:`sb3_jacobian` differentiates an SB3 actor-critic policy with torch autograd through
what :meth:`agents.learned.SB3Agent.predict` does: the ``VecNormalize`` normalization and its
clip, the actor network, and the clip of the action to ``[-1, 1]``; in float64, on a copy of
the modules (the agent's own stay float32). :func:`physical_jacobian` turns it into N m of
correction per unit of each observed quantity, and :func:`channel_gains` into the gain rows
of the lifted loop (:data:`dob_env.analysis.lifted.CHANNELS`): entries the env clipped at
:data:`~dob_env.envs.observation.OBS_BOUND` get a zero gain (the clip's slope).
"""

from __future__ import annotations

import copy
import weakref

import numpy as np

from dob_env.analysis.lifted import CHANNELS
from dob_env.envs.observation import OBS_BOUND, OBSERVATION_ENTRIES, OBSERVATION_NAMES, SCALES
from dob_env.errors import ConfigError

__all__ = [
    "EXOGENOUS",
    "OBSERVATION_CHANNELS",
    "OBSERVATION_UNITS",
    "channel_gains",
    "physical_jacobian",
    "physical_scales",
    "sb3_actor",
    "sb3_jacobian",
]

#: Observation entry -> the loop channel it reads (``None``: exogenous, the reference);
#: from the one observation table (:data:`dob_env.envs.observation.OBSERVATION_TABLE`).
OBSERVATION_CHANNELS = {n: OBSERVATION_ENTRIES[n].channel for n in OBSERVATION_NAMES}
#: The exogenous entries (not driven by the loop).
EXOGENOUS = tuple(k for k, v in OBSERVATION_CHANNELS.items() if v is None)
#: Physical unit of each entry of :func:`physical_jacobian` (the derivative is N m per unit).
OBSERVATION_UNITS = {n: OBSERVATION_ENTRIES[n].unit for n in OBSERVATION_NAMES}


#: The float64 actors built so far (one per agent, dropped with it).
_ACTORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _check_names(names) -> tuple[str, ...]:
    names = tuple(names)
    if names != OBSERVATION_NAMES:
        raise ConfigError(
            "agent",
            f"the certificate reads the {len(OBSERVATION_NAMES)} measurable observation "
            f"entries {list(OBSERVATION_NAMES)}; got {list(names)} (privileged observations "
            "are simulator truth, not part of a loop that can run)",
        )
    return names


def physical_scales(names, action_scale: float) -> np.ndarray:
    """Physical value per observation unit of each entry (the last action: ``action_scale`` N m)."""
    return np.array(
        [action_scale if n == "last_action" else SCALES[n] for n in _check_names(names)]
    )


def physical_jacobian(jacobian, names, action_scale: float) -> np.ndarray:
    """N m of correction per unit of each observed quantity (:data:`OBSERVATION_UNITS`).

    Parameters
    ----------
    jacobian : array_like, shape (n, dim)
        :math:`\\partial a/\\partial obs` in the env's units (``a`` in ``[-1, 1]``).
    names : sequence of str
        The observation entries (:data:`~dob_env.envs.observation.OBSERVATION_NAMES`).
    action_scale : float
        N m per unit of action.
    """
    J = np.asarray(jacobian, dtype=float)
    return action_scale * J / physical_scales(names, action_scale)


def channel_gains(jacobian, observations, names, action_scale: float) -> np.ndarray:
    """Gain rows of the lifted loop (:data:`~dob_env.analysis.lifted.CHANNELS`), shape ``(n, 8)``.

    The derivative of the correction [N m] with respect to each loop-driven channel, zero
    where the env clipped the entry (``|obs| >= OBS_BOUND``).
    """
    names = _check_names(names)
    P = physical_jacobian(jacobian, names, action_scale)
    obs = np.asarray(observations, dtype=float)
    if obs.shape != P.shape:
        raise ConfigError("observations", f"expected shape {P.shape}, got {obs.shape}")
    P = np.where(np.abs(obs) >= OBS_BOUND, 0.0, P)
    out = np.zeros((P.shape[0], len(CHANNELS)))
    for i, n in enumerate(names):
        ch = OBSERVATION_CHANNELS[n]
        if ch is not None:
            out[:, CHANNELS.index(ch)] += P[:, i]
    return out


def sb3_actor(agent):
    """``(forward, modules)``: the float64 actor of an SB3 agent as a torch function of its observation.

    ``forward(obs)`` maps a float64 tensor of env observations ``(n, dim)`` to the clipped
    deterministic action ``(n, 1)``; ``modules`` are the actor's layers in order (for the
    Lipschitz bounds). Raises :class:`ConfigError` naming ``agent`` for what it does not
    cover (recurrent policies, frame stacks, squashed or non-Gaussian actions, image or
    dict observations).
    """
    import torch
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    cached = _ACTORS.get(agent)
    if cached is not None:
        return cached
    policy = agent.model.policy
    if getattr(agent, "recurrent", False) or agent.frame_stack != 1:
        raise ConfigError(
            "agent",
            f"{agent.name}: the linearized loop takes a memoryless policy (frame_stack 1, "
            "not recurrent); a policy with memory adds states this certificate does not model",
        )
    if not isinstance(policy, ActorCriticPolicy) or not isinstance(
        policy.action_dist, DiagGaussianDistribution
    ):
        raise ConfigError(
            "agent",
            f"{agent.name}: expected an actor-critic policy with a Gaussian action "
            f"(PPO, A2C), got {type(policy).__name__}",
        )
    if policy.squash_output or not isinstance(policy.pi_features_extractor, FlattenExtractor):
        raise ConfigError("agent", f"{agent.name}: squashed actions or feature extractors")
    net = copy.deepcopy(policy.mlp_extractor.policy_net).double()
    head = copy.deepcopy(policy.action_net).double()
    for p in (*net.parameters(), *head.parameters()):
        p.requires_grad_(False)
    low = torch.as_tensor(agent.model.action_space.low, dtype=torch.float64)
    high = torch.as_tensor(agent.model.action_space.high, dtype=torch.float64)
    if agent.obs_mean is not None:
        mean = torch.as_tensor(agent.obs_mean, dtype=torch.float64)
        std = torch.sqrt(torch.as_tensor(agent.obs_var, dtype=torch.float64) + agent.epsilon)
    else:
        mean = std = None
    clip = agent.clip_obs

    def forward(obs):
        z = obs
        if mean is not None:
            z = torch.clamp((obs - mean) / std, -clip, clip)
        return torch.clamp(head(net(z)), low, high)

    modules = [*net, head]
    _ACTORS[agent] = (forward, modules)
    return forward, modules


def sb3_jacobian(agent, observations) -> tuple[np.ndarray, np.ndarray]:
    """``(jacobian, action)``: :math:`\\partial a/\\partial obs` ``(n, dim)`` and ``a`` ``(n,)`` by autograd.

    The observations are the env's (float32 values, as ``predict`` gets them).
    """
    import torch

    forward, _ = sb3_actor(agent)
    obs = np.asarray(observations, dtype=np.float32).astype(np.float64)
    if obs.ndim != 2 or obs.shape[1] != agent.obs_dim:
        raise ConfigError("observations", f"expected shape (n, {agent.obs_dim}), got {obs.shape}")
    x = torch.tensor(obs, dtype=torch.float64, requires_grad=True)
    with torch.enable_grad():
        a = forward(x)
        if a.shape[1] != 1:
            raise ConfigError("agent", f"expected one action, got {a.shape[1]}")
        (grad,) = torch.autograd.grad(a.sum(), x)  # rows are independent: one backward
    return grad.numpy(), a.detach().numpy()[:, 0]
