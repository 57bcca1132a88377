"""A policy whose Lipschitz bound holds by construction: spectral projection of the actor.

With ``dob.lipschitz_bound: L`` (:class:`agents.config.AgentConfig`), every linear layer
:math:`W_k` of the actor's mean network (``mlp_extractor.policy_net`` and ``action_net``
of an SB3 actor-critic policy, the layers :meth:`agents.learned.LearnedAgent.network`
reads) is rescaled after each optimizer step to

.. math:: W_k \\leftarrow W_k \\min\\bigl(1, c / \\|W_k\\|_2\\bigr), \\qquad
          c = (L / s)^{1/n},

with :math:`s` the action scale [N m per unit action] and :math:`n` the number of layers,
so that :math:`s \\prod_k \\|W_k\\|_2 \\le L`: the layer-norm bound ``dob certify`` reports
(:meth:`agents.lipschitz.FeedforwardNetwork.layer_bound`, N m per *normalized*
observation unit; ``VecNormalize``'s :math:`1/\\sigma` enters ``dob certify``'s
:math:`\\|H\\|_\\infty`, which is measured with the run's own statistics). The weights stay
plain ``nn.Linear`` weights (a projection, not a parametrization), so the saved model and
the certificate read exactly the constrained weights. Projected Adam is the constrained
optimizer; the spectral norm is ``torch.linalg.matrix_norm(ord=2)`` in float64.
"""

from __future__ import annotations

import torch

__all__ = ["actor_layers", "attach_projection", "project_actor"]

#: Relative slack below the target, for float32 storage of the rescaled weights.
SLACK = 1e-4


def actor_layers(policy) -> list:
    """The ``nn.Linear`` layers of the actor's mean network, input first."""
    net = [m for m in policy.mlp_extractor.policy_net.modules() if isinstance(m, torch.nn.Linear)]
    return [*net, policy.action_net]


@torch.no_grad()
def project_actor(policy, bound: float, output_scale: float) -> float:
    """Rescale the actor's layers so that ``output_scale * prod ||W_k||_2 <= bound``.

    Returns
    -------
    float
        ``output_scale * prod ||W_k||_2`` after the projection (float64).
    """
    layers = actor_layers(policy)
    per_layer = (bound * (1.0 - SLACK) / output_scale) ** (1.0 / len(layers))
    product = float(output_scale)
    for layer in layers:
        W = layer.weight
        norm = float(torch.linalg.matrix_norm(W.double(), ord=2))
        if norm > per_layer:
            W.mul_(per_layer / norm)
            norm = float(torch.linalg.matrix_norm(W.double(), ord=2))
        product *= norm
    return product


def attach_projection(model, bound: float, output_scale: float):
    """Project ``model``'s actor now and after every step of its policy optimizer.

    Returns
    -------
    torch.utils.hooks.RemovableHandle
        The optimizer's post-step hook.
    """
    project_actor(model.policy, bound, output_scale)
    return model.policy.optimizer.register_step_post_hook(
        lambda *_: project_actor(model.policy, bound, output_scale)
    )
