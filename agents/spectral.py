"""A policy whose small-gain bound holds by construction: spectral projection of the actor.

With ``dob.lipschitz_bound: L`` (:class:`agents.config.AgentConfig`), every linear layer
:math:`W_k` of the actor's mean network (``mlp_extractor.policy_net`` and ``action_net``
of an SB3 actor-critic policy, the layers :meth:`agents.learned.LearnedAgent.network`
reads) is rescaled to

.. math:: W_k \\leftarrow W_k \\min\\bigl(1, c / \\|W_k\\|_2\\bigr), \\qquad
          c = \\bigl(L / (s\\, g_{\\max})\\bigr)^{1/n},

with :math:`s` the action scale [N m per unit action], :math:`g_{\\max}` the largest gain
:math:`1/\\sqrt{\\sigma_i^2 + \\epsilon}` of ``VecNormalize`` over the loop-driven entries
(those with a channel of the lifted loop; ``1`` without normalization) and :math:`n` the
number of layers. Then :math:`s\\, g_{\\max} \\prod_k \\|W_k\\|_2 \\le L`: a Lipschitz bound
of the map from the env's observation (before the normalization) to the correction
[N m per observation unit]. ``dob certify``'s small-gain product is
:math:`\\ell_z \\|\\mathrm{diag}(g) H_\\mathrm{raw}\\|_\\infty \\le \\ell_z g_{\\max}
\\|H_\\mathrm{raw}\\|_\\infty \\le L \\|H_\\mathrm{raw}\\|_\\infty` (:math:`\\ell_z` its
layer-norm bound, :math:`H_\\mathrm{raw}` the base loop seen in observation units, which
the certificate reports as ``raw_observation_gain``), so any
:math:`L < 1/\\|H_\\mathrm{raw}\\|_\\infty` proves, whatever statistics the run's
normalization ends with.

The projection runs after every optimizer step (a post-step hook: projected Adam) and,
because ``VecNormalize``'s statistics move during a rollout, at every env step too (only
when the cached norms with the new :math:`g_{\\max}` exceed :math:`L`), so that a model
saved at any time (a held-out evaluation's best, the final one) meets the bound. The
weights stay plain ``nn.Linear`` weights (a projection, not a parametrization): the
saved model and the certificate read exactly the constrained weights. Spectral norms are
``torch.linalg.matrix_norm(ord=2)`` in float64.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from agents.jacobian import OBSERVATION_CHANNELS

__all__ = ["LipschitzProjection", "actor_layers", "project_actor"]

#: Relative slack below the target, for the float32 storage of the rescaled weights.
SLACK = 1e-4


def actor_layers(policy) -> list:
    """The ``nn.Linear`` layers of the actor's mean network, input first."""
    net = [m for m in policy.mlp_extractor.policy_net.modules() if isinstance(m, torch.nn.Linear)]
    return [*net, policy.action_net]


@torch.no_grad()
def project_actor(policy, bound: float) -> float:
    """Rescale the actor's layers so that ``prod ||W_k||_2 <= bound``.

    Returns
    -------
    float
        ``prod ||W_k||_2`` after the projection (float64).
    """
    layers = actor_layers(policy)
    per_layer = (bound * (1.0 - SLACK)) ** (1.0 / len(layers))
    product = 1.0
    for layer in layers:
        W = layer.weight
        norm = float(torch.linalg.matrix_norm(W.double(), ord=2))
        if norm > per_layer:
            W.mul_(per_layer / norm)
            norm = float(torch.linalg.matrix_norm(W.double(), ord=2))
        product *= norm
    return product


class LipschitzProjection(BaseCallback):
    """Keep ``action_scale * g_max * prod ||W_k||_2 <= bound`` during training (module docstring).

    Parameters
    ----------
    bound : float
        :math:`L` [N m per unit of the env's observation].
    action_scale : float
        :math:`s` [N m per unit action].
    names : sequence of str
        The observation entries (``observation_names``), to pick the loop-driven ones.
    vecnormalize : VecNormalize or None
        The training env's normalization (its ``obs_rms`` is read at each projection).
    """

    def __init__(self, bound: float, action_scale: float, names, vecnormalize) -> None:
        super().__init__()
        self.bound = float(bound)
        self.action_scale = float(action_scale)
        self.entries = np.array([OBSERVATION_CHANNELS.get(n) is not None for n in names])
        self.vecnormalize = vecnormalize
        self._norms = np.inf  # prod ||W_k|| at the last projection
        self._hook = None

    def gain_max(self) -> float:
        """:math:`g_{\\max}` now (``1`` without a normalization of the observation)."""
        vn = self.vecnormalize
        if vn is None or not vn.norm_obs:
            return 1.0
        var = np.asarray(vn.obs_rms.var, float).ravel()[: self.entries.size]
        return float(np.max(1.0 / np.sqrt(var[self.entries] + vn.epsilon)))

    def project(self) -> float:
        """Project now; returns ``action_scale * g_max * prod ||W_k||_2``."""
        factor = self.action_scale * self.gain_max()
        self._norms = project_actor(self.model.policy, self.bound / factor)
        return factor * self._norms

    def _on_training_start(self) -> None:
        self.project()
        self._hook = self.model.policy.optimizer.register_step_post_hook(lambda *_: self.project())

    def _on_step(self) -> bool:
        if self.action_scale * self.gain_max() * self._norms > self.bound * (1.0 - SLACK):
            self.project()
        return True

    def _on_training_end(self) -> None:
        self.project()
        if self._hook is not None:
            self._hook.remove()
            self._hook = None
