"""Export a learned agent's actors as ONNX, observation normalization folded in.

For each training seed, :func:`actor_module` builds the torch module of the deterministic
action that :class:`agents.learned.SB3Agent` computes (:func:`agents.learned.direct_actor`):

1. the ``VecNormalize`` statistics: ``z = clip((obs - mean) / sqrt(var + eps), ±clip_obs)``,
   in float64 as the agent computes it, then cast to float32 (so the normalized input is
   the same float32 vector, bit for bit);
2. SB3's features extractor, ``mlp_extractor.policy_net`` and ``action_net``: the mean of
   the Gaussian (PPO's and A2C's deterministic action);
3. the clip to the action space, as SB3's ``predict`` does.

:func:`export_agent` writes it with ``torch.onnx.export`` (the ``torch.export``-based
exporter, torch's default since 2.9, which needs onnxscript: the ``onnx`` extra), a dynamic
batch axis, and the metadata :mod:`agents.onnx_agent` reads (``dob.env_kwargs``,
``dob.kind``, ``dob.seed``, ``dob.agent``), plus ``manifest.json``: each seed's file, its
SHA-256, the input and output names and shapes, and the SHA-256 of the source files.

Exported: SB3 ``ActorCriticPolicy`` MLPs with a diagonal Gaussian (the shipped ``residual``
and ``gain``). Not exported: recurrent policies (``residual_lstm``: the LSTM's state would be
extra graph inputs and outputs), frame-stacked ones, and any policy
:func:`~agents.learned.direct_actor` does not cover (SAC's squashed actor, gSDE), each
refused with the reason.
"""

from __future__ import annotations

import io
import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.learned import SB3Agent
from dob_env import __version__
from dob_env.errors import ConfigError
from dob_env.files import sha256_file, write_bytes_atomic, write_text_atomic

__all__ = ["INPUT_NAME", "OPSET", "OUTPUT_NAME", "actor_module", "export_agent"]

#: Names of the graph's input and output.
INPUT_NAME, OUTPUT_NAME = "observation", "action"
#: ONNX opset of the exported graphs (onnxruntime 1.31 runs up to 23).
OPSET = 18


def _check_exportable(agent) -> None:
    if not isinstance(agent, SB3Agent):
        raise ConfigError("agent", f"{agent.name} is not a learned SB3 policy: nothing to export")
    if agent.recurrent:
        raise ConfigError(
            "agent",
            f"{agent.name} is recurrent (LSTM): not exported (its state would be extra graph "
            "inputs and outputs)",
        )
    if agent.frame_stack != 1:
        raise ConfigError("agent", f"{agent.name} stacks {agent.frame_stack} frames: not exported")
    if agent.actor is None:
        raise ConfigError(
            "agent",
            f"{agent.name}: its policy is not an MLP actor-critic with a Gaussian mean action "
            "(SAC, gSDE, a custom policy): not exported",
        )


def actor_module(agent: SB3Agent):
    """The torch module ``observation (n, d) float32 -> action (n, action_dim)`` of ``agent``.

    Parameters
    ----------
    agent : SB3Agent
        A feed-forward Gaussian actor-critic (see the module docstring).

    Returns
    -------
    torch.nn.Module
        In eval mode; its forward is the agent's deterministic ``predict``.
    """
    import torch

    _check_exportable(agent)
    policy = agent.model.policy
    space = policy.action_space

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.features = policy.pi_features_extractor
            self.policy_net = policy.mlp_extractor.policy_net
            self.action_net = policy.action_net
            self.normalize = agent.obs_mean is not None
            if self.normalize:
                std = np.sqrt(agent.obs_var + agent.epsilon)  # as SB3Agent.normalize
                self.register_buffer("mean", torch.as_tensor(agent.obs_mean, dtype=torch.float64))
                self.register_buffer("std", torch.as_tensor(std, dtype=torch.float64))
                self.clip = float(agent.clip_obs)
            self.register_buffer("low", torch.as_tensor(space.low, dtype=torch.float32))
            self.register_buffer("high", torch.as_tensor(space.high, dtype=torch.float32))

        def forward(self, obs):
            if self.normalize:
                z = ((obs.double() - self.mean) / self.std).clamp(-self.clip, self.clip).float()
            else:
                z = obs
            mean = self.action_net(self.policy_net(self.features(z)))
            return torch.minimum(torch.maximum(mean, self.low), self.high)

    return Actor().eval()


def _onnx_bytes(agent: SB3Agent, name: str) -> bytes:

    import torch

    try:
        import onnx
        import onnxscript  # noqa: F401  (torch.onnx's exporter needs it)
    except ImportError as exc:
        raise ConfigError(
            "onnx", f"dob export needs onnx and onnxscript (pip install 'dob-env[onnx]'): {exc}"
        ) from exc
    module = actor_module(agent)
    example = torch.zeros((2, agent.obs_dim), dtype=torch.float32)
    # torch.onnx logs every torchvision op it cannot register; torch.export warns of its own
    # deprecations: neither concerns the graph
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        try:
            program = torch.onnx.export(
                module,
                (example,),
                dynamo=True,
                input_names=[INPUT_NAME],
                output_names=[OUTPUT_NAME],
                dynamic_shapes=({0: torch.export.Dim("batch")},),
                opset_version=OPSET,
                verbose=False,
            )
        finally:
            registry_log.setLevel(level)
    model = program.model_proto
    props: dict[str, str] = {
        "dob.agent": name,
        "dob.kind": agent.kind,
        "dob.env_kwargs": json.dumps(agent.env_kwargs, sort_keys=True),
        "dob.version": __version__,
    }
    if agent.trained_seeds:
        props["dob.seed"] = str(agent.trained_seeds[0])
    if agent.kind == "gain":
        props["dob.task_kwargs"] = json.dumps(agent.task_kwargs, sort_keys=True)
    onnx.helper.set_model_props(model, props)
    onnx.checker.check_model(model)
    buf = io.BytesIO()
    onnx.save_model(model, buf)
    return buf.getvalue()


def export_agent(
    agents: list,
    out: str | Path,
    *,
    name: str | None = None,
    sources: list[dict[str, str]] | None = None,
) -> dict[str, Any]:
    """Write ``out/seed_<k>.onnx`` for each training seed and ``out/manifest.json``.

    Parameters
    ----------
    agents : list of SB3Agent
        The training seeds of one agent (:func:`agents.registry.load_agent_seeds`).
    out : str or Path
        The folder (claimed by the caller).
    name : str, optional
        The agent's name in the manifest and each file's metadata (default: the first
        seed's).
    sources : list of dict, optional
        Each seed's source files ``{path: SHA-256}`` (default: its model files).

    Returns
    -------
    dict
        The manifest.
    """
    for a in agents:
        _check_exportable(a)
    out = Path(out)
    name = name or agents[0].name
    seeds = []
    for j, a in enumerate(agents):
        seed = a.trained_seeds[0] if a.trained_seeds else j
        file = f"seed_{seed}.onnx"
        path = write_bytes_atomic(out / file, _onnx_bytes(a, name), field="onnx")
        seeds.append(
            {
                "seed": seed,
                "file": file,
                "sha256": sha256_file(path),
                "input": {"name": INPUT_NAME, "shape": ["batch", a.obs_dim], "dtype": "float32"},
                "output": {
                    "name": OUTPUT_NAME,
                    "shape": ["batch", a.action_dim],
                    "dtype": "float32",
                },
                "sources": (sources[j] if sources else a.model_files),
            }
        )
    first = agents[0]
    manifest = {
        "agent": name,
        "kind": first.kind,
        "env_kwargs": first.env_kwargs,
        "opset": OPSET,
        "dob_version": __version__,
        "what": "deterministic action (the Gaussian mean, clipped to the action space) of "
        "the observation as the env gives it; VecNormalize's statistics and clip folded in",
        "seeds": seeds,
    }
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=1) + "\n", field="onnx")
    return manifest
