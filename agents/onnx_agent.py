"""A policy exported as ONNX, run by onnxruntime: ``--agent policy.onnx`` or a folder of seeds.

``dob export --agent NAME --onnx DIR`` (:mod:`train.export.onnx_model`) writes ``DIR/seed_<k>.onnx``
and ``DIR/manifest.json``; a policy exported by any other tool is an agent too if its graph
has one float32 input ``(batch, obs_dim)`` (the residual env's observation, unnormalized)
and one output ``(batch, action_dim)`` (the action in ``[-1, 1]``), and its model metadata
(``metadata_props``) says what loop it runs on:

* ``dob.env_kwargs``: JSON object of residual-env arguments (``base``, ``controller``,
  ``action_scale``, ...; required: a policy on the wrong loop scores a plausible, wrong
  number, so it is never guessed);
* ``dob.kind`` (``residual``, default, or ``gain`` with ``dob.task_kwargs``);
* ``dob.seed`` (its training seed) and ``dob.agent`` (its name), optional.

``onnx.helper.set_model_props(model, {"dob.env_kwargs": json.dumps({...})})`` adds them.

Trust: an ONNX file is a graph of standard operators, read by a protobuf parser, with no
pickled code to run; onnxruntime loads no custom operator library unless asked, and this
module never asks. So an ``.onnx`` needs no ``--trust`` (a model zip does). It is checked
before use: a regular file of at most :data:`MAX_ONNX_BYTES`, ``onnx.checker``, the
metadata, and, when the folder holds ``dob export``'s ``manifest.json``, its SHA-256.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import KINDS, Agent
from dob_env.envs.residual_task import ResidualSettings
from dob_env.errors import ConfigError, DobEnvError
from dob_env.files import read_regular_file

__all__ = ["MANIFEST", "MAX_ONNX_BYTES", "OnnxAgent", "load_onnx_agents", "onnx_files"]

#: Largest ONNX file read [bytes] (an exported 128x128 actor is about 80 kB).
MAX_ONNX_BYTES = 256 << 20
#: The manifest ``dob export`` writes beside the seeds.
MANIFEST = "manifest.json"
#: Largest manifest read [bytes].
MAX_MANIFEST_BYTES = 1 << 20


def _runtime():
    try:
        import onnx
        import onnxruntime
    except ImportError as exc:
        raise ConfigError(
            "agent",
            f"an ONNX policy needs onnx and onnxruntime (pip install 'dob-env[onnx]'): {exc}",
        ) from exc
    return onnx, onnxruntime


def _meta_json(path: Path, meta: dict[str, str], key: str, default: Any) -> Any:
    if key not in meta:
        if default is None:
            raise ConfigError(
                "agent",
                f"{path} has no {key!r} metadata: the loop the policy runs on (a JSON object "
                "of residual-env arguments such as base, controller, action_scale) must be "
                "stated, not guessed (agents/onnx_agent.py)",
            )
        return default
    try:
        value = json.loads(meta[key])
    except ValueError as exc:
        raise ConfigError("agent", f"{path}: its {key!r} metadata is not JSON ({exc})") from exc
    if not isinstance(value, dict):
        raise ConfigError("agent", f"{path}: its {key!r} metadata is not a JSON object")
    return value


class OnnxAgent(Agent):
    """An ONNX actor: observations in, actions out, one onnxruntime session.

    Parameters
    ----------
    path : str or Path
        The ``.onnx`` file.
    name : str, optional
        Agent name (default: its ``dob.agent`` metadata, else the path).
    sha256 : str, optional
        The SHA-256 the file must have (from ``dob export``'s manifest).
    """

    def __init__(self, path: str | Path, name: str | None = None, sha256: str | None = None):
        onnx, ort = _runtime()
        self.path = Path(path)
        raw = read_regular_file(self.path, field="agent", max_bytes=MAX_ONNX_BYTES)
        digest = hashlib.sha256(raw).hexdigest()
        if sha256 is not None and digest != sha256:
            raise ConfigError(
                "agent",
                f"{self.path} is damaged or was replaced: its SHA-256 {digest[:12]}... is not "
                f"the {sha256[:12]}... of its manifest",
            )
        try:
            model = onnx.load_from_string(raw)
            onnx.checker.check_model(model)
        except Exception as exc:  # protobuf's DecodeError, onnx's ValidationError
            raise ConfigError(
                "agent", f"{self.path} is not a valid ONNX model ({type(exc).__name__}: {exc})"
                .splitlines()[0],
            ) from exc  # fmt: skip
        meta = {p.key: p.value for p in model.metadata_props}
        kind = meta.get("dob.kind", "residual")
        if kind not in KINDS:
            raise ConfigError("agent", f"{self.path}: dob.kind must be one of {list(KINDS)}")
        super().__init__(name or meta.get("dob.agent") or str(self.path), f"ONNX {self.path.name}")
        self.kind = kind
        self._env = _meta_json(self.path, meta, "dob.env_kwargs", None)
        self.task_kwargs = _meta_json(self.path, meta, "dob.task_kwargs", {})
        seed = meta.get("dob.seed")
        self._seeds = () if seed in (None, "") else (int(seed),)
        self._files = {self.path.name: digest}
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1  # batches of a few hundred rows: one thread
        options.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(
                raw, sess_options=options, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:
            raise ConfigError(
                "agent", f"{self.path}: onnxruntime cannot load it ({exc})".splitlines()[0]
            ) from exc
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(outputs) != 1:
            raise ConfigError(
                "agent",
                f"{self.path}: expected one input and one output, got {len(inputs)} and "
                f"{len(outputs)} (a recurrent policy's state is not supported)",
            )
        (inp,), (out,) = inputs, outputs
        if inp.type != "tensor(float)" or len(inp.shape) != 2 or not isinstance(inp.shape[1], int):
            raise ConfigError(
                "agent", f"{self.path}: its input must be float32 (batch, obs_dim), got "
                f"{inp.type} {inp.shape}",
            )  # fmt: skip
        if len(out.shape) != 2 or not isinstance(out.shape[1], int):
            raise ConfigError(
                "agent", f"{self.path}: its output must be (batch, action_dim), got {out.shape}"
            )
        self.input_name, self.output_name = inp.name, out.name
        self._obs_dim, self._action_dim = int(inp.shape[1]), int(out.shape[1])
        self._check_env()

    def _check_env(self) -> None:
        if "scenario" in self._env:
            raise ConfigError("agent", f"{self.path}: dob.env_kwargs must not hold 'scenario'")
        try:
            ResidualSettings.from_kwargs("case2", **self._env)
        except DobEnvError as exc:
            raise ConfigError("agent", f"{self.path}: dob.env_kwargs: {exc}") from exc

    #: Why ``dob certify`` does not measure it (it needs the policy's Jacobian).
    not_certifiable = (
        "an ONNX policy has no autograd Jacobian here: certify the torch agent it was "
        "exported from (the same actions)"
    )

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self._env)

    @property
    def obs_dim(self) -> int:
        return self._obs_dim

    @property
    def action_dim(self) -> int:
        return self._action_dim

    @property
    def trained_seeds(self) -> tuple[int, ...]:
        return self._seeds

    @property
    def model_files(self) -> dict[str, str]:
        """``{file name: SHA-256}`` of the ONNX file."""
        return dict(self._files)

    def task(self, scenario):
        """Gain agents: the gain task of its ``dob.task_kwargs``, for ``scenario``."""
        from dob_env.envs.gain import GainTask

        return GainTask(scenario, **self.task_kwargs)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        if batch.ndim != 2 or batch.shape[1] != self._obs_dim:
            raise ConfigError(
                "agent", f"{self.name}: expected observations (n, {self._obs_dim}), got {obs.shape}"
            )
        action = self.session.run([self.output_name], {self.input_name: batch})[0]
        action = np.asarray(action, np.float32).reshape(batch.shape[0], self._action_dim)
        return (action[0] if single else action), state


def onnx_files(path: str | Path) -> list[Path]:
    """The ``.onnx`` file itself, or the ``seed_<k>.onnx`` of a folder (in seed order)."""
    path = Path(path)
    if path.suffix == ".onnx":
        if not path.is_file():
            raise ConfigError("agent", f"{path} is missing")
        return [path]
    files = [p for p in path.glob("seed_*.onnx") if p.stem[5:].isdigit()]
    if not files:
        raise ConfigError("agent", f"{path} holds no seed_<k>.onnx")
    return sorted(files, key=lambda p: int(p.stem[5:]))


def _manifest(folder: Path) -> dict[str, str]:
    """``{file name: SHA-256}`` of the manifest in ``folder`` (empty: none there)."""
    path = folder / MANIFEST
    if not path.is_file():
        return {}
    raw = read_regular_file(path, field="agent", max_bytes=MAX_MANIFEST_BYTES)
    try:
        data = json.loads(raw)
        return {s["file"]: s["sha256"] for s in data["seeds"]}
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError("agent", f"{path} is not a dob export manifest ({exc})") from exc


def load_onnx_agents(path: str | Path) -> list[OnnxAgent]:
    """The agent of an ``.onnx`` file, or one per ``seed_<k>.onnx`` of a folder.

    A folder's seeds share its name; a file listed in a ``manifest.json`` beside it must
    have the SHA-256 the manifest gives.
    """
    path = Path(path)
    files = onnx_files(path)
    hashes = _manifest(files[0].parent)
    name = path.name if path.is_dir() else None
    agents = [OnnxAgent(f, name=name, sha256=hashes.get(f.name)) for f in files]
    kinds = {(a.kind, json.dumps(a.env_kwargs, sort_keys=True)) for a in agents}
    if len(kinds) > 1:
        raise ConfigError("agent", f"{path}: its seeds run on different loops or kinds")
    return agents
