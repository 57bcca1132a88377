"""Agent names: ``dob``, ``two-dof``, ``cmaes``, ``residual``, ``gain`` and their variants.

``load_agent(spec)`` accepts

* a registered name (:data:`NAMES`), or ``dob:<controller>`` for the DOB loop with another
  observer gain (``dob:none``, ``dob:l0``, ``dob:paper``, ``dob:nlp_implementable``);
* ``residual@<k>`` / ``gain@<k>``: one training seed of a shipped learned agent;
* the path of a ``dob train`` run folder (needs ``trust=True``: SB3 zips unpickle code),
  or of a fixed-gain YAML file (``cmaes.yaml`` as written by ``dob tune-gain``);
* ``package.module:attribute``: a controller of your own (:mod:`agents.plugin`; needs
  ``trust=True``: importing runs its code);
* an ONNX policy, ``policy.onnx`` or a folder of ``seed_<k>.onnx`` as ``dob export``
  writes them (:mod:`agents.onnx_agent`, run by onnxruntime: the ``onnx`` extra).

Listing the agents (:func:`describe_agents`, ``dob agents``) imports neither torch nor
python-control: a learned agent imports SB3 when it is loaded, and the gain agents'
module (:mod:`agents.gain`, built on the gain env and so on python-control) is imported by
name, as Gymnasium's entry points are, when a gain file is loaded.
"""

from __future__ import annotations

import functools
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from agents.base import AGENT_KINDS, Agent, listed_kind
from agents.classical import TwoDofAgent, ZeroResidualAgent
from agents.learned import SHIPPED_DIR, load_run
from agents.onnx_agent import load_onnx_agents
from agents.plugin import is_plugin_spec, load_plugin
from dob_env.designs import CONTROLLER_NAMES
from dob_env.errors import ConfigError

__all__ = [
    "AGENT_KINDS",
    "BASES",
    "CLASSICAL_ROWS",
    "DOB_VARIANTS",
    "FIXED_GAIN_ENTRY",
    "GAIN_AGENTS",
    "IM_LAT_LOOP",
    "IM_LOOP",
    "LEARNED",
    "NAMES",
    "agent_kind",
    "classical_rows",
    "describe_agents",
    "learned_seeds",
    "load_agent",
    "load_agent_seeds",
]

#: The variants ``dob:<controller>`` of ``dob`` that ``dob agents`` lists (the benchmark's).
DOB_VARIANTS = ("dob:none", "dob:l0", "dob:paper", "dob:nlp_implementable")
#: The loop of ``two-dof:im``: the observer's exact first-order-hold form, its estimate read
#: half a sample ahead, and the backlash inverse counted as part of the actuator (the closing
#: notes of issue 12 measure each; ``configs/synthesis/reference_im.yaml`` designs for it).
IM_LOOP = {"observer_hold": "foh", "w_hat_lookahead": 5e-4, "inverse_in_observer": False}
#: ``two-dof:im``'s loop comparing the measurement with the reference delayed by the
#: sensor's datasheet latency (``sensor.nominal_delay``, never a draw's true delay): the
#: same feedback loop and gains, so the same guarantees (``ClosedLoop``'s ``reference_lag``).
IM_LAT_LOOP = {**IM_LOOP, "reference_lag": "nominal"}


def _shipped(name: str) -> Path:
    return SHIPPED_DIR / name


def learned_seeds(name: str) -> list[Path]:
    """Run folders of the shipped learned agent ``name`` (one per training seed)."""
    root = _shipped(name)
    if (root / "config.yml").is_file():
        return [root]
    return sorted(p for p in root.glob("seed_*") if (p / "config.yml").is_file())


def _learned(name: str) -> Callable[[], Agent]:
    def make() -> Agent:
        runs = learned_seeds(name)
        if not runs:
            raise ConfigError(
                "agent",
                f"no shipped {name!r} agent in {_shipped(name)}; train it with "
                f"`dob train --config configs/agents/{name}.yaml`",
            )
        return load_run(runs[0], name=name)

    return make


#: Entry point of the agent of a gain file (``module:class``), imported on first use.
FIXED_GAIN_ENTRY = "agents.gain:FixedGainAgent"


def _gain_file_agent(path: Path, name: str | None = None) -> Agent:
    module, cls = FIXED_GAIN_ENTRY.split(":")
    return getattr(importlib.import_module(module), cls).from_file(path, name)


def _cmaes() -> Agent:
    path = _shipped("cmaes") / "cmaes.yaml"
    if not path.is_file():
        raise ConfigError(
            "agent", f"no shipped cmaes result ({path}); run `dob tune-gain --out {path}`"
        )
    return _gain_file_agent(path, "cmaes")


def _cmaes_constrained() -> Agent:
    path = _shipped("cmaes_constrained") / "cmaes.yaml"
    if not path.is_file():
        raise ConfigError(
            "agent",
            f"no shipped cmaes:constrained result ({path}); run "
            f"`dob tune-gain --constrained --name cmaes:constrained --out {path}`",
        )
    return _gain_file_agent(path, "cmaes:constrained")


def _two_dof_im() -> Agent:
    return TwoDofAgent("im_schedule", "two-dof:im", loop=IM_LOOP)


def _two_dof_im_lat() -> Agent:
    agent = TwoDofAgent("im_schedule", "two-dof:im+lat", loop=IM_LAT_LOOP)
    agent.description += "; compares with the reference delayed by the sensor's nominal latency"
    return agent


def _two_dof_im_lat_asrun() -> Agent:
    agent = TwoDofAgent("im_schedule_asrun", "two-dof:im+lat:asrun", loop=IM_LAT_LOOP)
    agent.description += (
        "; compares with the reference delayed by the sensor's nominal latency; gains keep "
        "the sampled (24b) on the loop as it runs"
    )
    return agent


class _Entry(NamedTuple):
    """A registered name: its factory and line, and what its agent is without loading it."""

    make: Callable[[], Agent]
    description: str
    #: :attr:`agents.base.Agent.kind` of the agent it makes.
    kind: str = "residual"
    #: Shipped training seeds (``agents/models/<name>/seed_<k>``), loaded by SB3.
    learned: bool = False


#: Registered names -> their entry (one table: :data:`LEARNED`, :data:`GAIN_AGENTS` and
#: :func:`agent_kind` are read from it).
_REGISTRY: dict[str, _Entry] = {
    "dob": _Entry(
        ZeroResidualAgent, "the paper's DOB loop with the nlp_robust gain, zero residual"
    ),
    "two-dof": _Entry(
        TwoDofAgent,
        "2-DOF: nlp_robust DOB + nominal inverse-model feedforward + backlash inverse",
    ),
    "two-dof:im": _Entry(
        _two_dof_im,
        "2-DOF with an internal model that knows the reference: a mode at its frequency, "
        "gains scheduled over it inside (24b)-(24d) and the sampled (24b)",
    ),
    "two-dof:im+lat": _Entry(
        _two_dof_im_lat,
        "two-dof:im comparing the measurement with the reference delayed by the sensor's "
        "datasheet latency (sensor.nominal_delay_steps): the same loop and guarantees",
    ),
    "two-dof:im+lat:asrun": _Entry(
        _two_dof_im_lat_asrun,
        "two-dof:im+lat on im_schedule_asrun: gains that also keep the sampled (24b) on the loop "
        "as it runs (gravity, sampled feedback linearization), 0.5-2 Hz; the fallback below",
    ),
    "cmaes": _Entry(
        _cmaes,
        "one observer-pole set tuned by CMA-ES on the gain env's training reward",
        kind="gain",
    ),
    "cmaes:constrained": _Entry(
        _cmaes_constrained,
        "one observer-pole set tuned by CMA-ES with gains that break (24b)-(24d) penalized out",
        kind="gain",
    ),
    "residual": _Entry(
        _learned("residual"),
        "learned correction on top of two-dof:im+lat:asrun (the strongest classical row), log "
        "tracking reward, trained on signal families and sensors (shipped SB3 policy)",
        learned=True,
    ),
    "residual_lstm": _Entry(
        _learned("residual_lstm"),
        "RecurrentPPO (LSTM) correction on top of two-dof:im+lat:asrun, with memory and "
        "residual's recipe (sb3-contrib)",
        learned=True,
    ),
    "residual_lipschitz": _Entry(
        _learned("residual_lipschitz"),
        "residual's recipe with the actor's Lipschitz bound <= 0.15 by construction, so that "
        "dob certify's small-gain test proves the loop (shipped SB3 policy)",
        learned=True,
    ),
    "gain": _Entry(
        _learned("gain"),
        "learned map from the designer's context to observer poles (SB3)",
        kind="gain",
        learned=True,
    ),
}
NAMES = tuple(_REGISTRY)
#: The registered learned agents (shipped as ``agents/models/<name>/seed_<k>``).
LEARNED = tuple(n for n, e in _REGISTRY.items() if e.learned)
#: Gain agents (one decision per episode: the observer gain).
GAIN_AGENTS = tuple(n for n, e in _REGISTRY.items() if e.kind == "gain")
#: The classical base of each learned residual agent: ``dob bench`` reports its ratio to it.
BASES = {
    "residual": "two-dof:im+lat:asrun",
    "residual_lstm": "two-dof:im+lat:asrun",
    "residual_lipschitz": "two-dof:im+lat:asrun",
}


def load_agent(spec: str | Path, *, trust: bool = False) -> Agent:
    """The agent named or stored at ``spec`` (see the module docstring)."""
    text = str(spec)
    if text in _REGISTRY:
        return _REGISTRY[text].make()
    if text.startswith("dob:"):
        controller = text.split(":", 1)[1]
        if controller not in CONTROLLER_NAMES:
            raise ConfigError(
                "agent", f"{text!r}: controller must be one of {list(CONTROLLER_NAMES)}"
            )
        return ZeroResidualAgent(controller)
    if "@" in text and text.split("@", 1)[0] in LEARNED:
        name, k = text.split("@", 1)
        runs = learned_seeds(name)
        match = [r for r in runs if r.name == f"seed_{k}"]
        if not match:
            raise ConfigError("agent", f"{text!r}: shipped seeds are {[r.name for r in runs]}")
        return load_run(match[0], name=text)
    path = Path(text)
    if is_plugin_spec(text) and not path.exists():
        return load_plugin(text, trust=trust)
    if path.suffix == ".onnx":
        return _onnx_agents(path)[0]
    if path.is_dir() and not (path / "config.yml").is_file() and any(path.glob("seed_*.onnx")):
        return _onnx_agents(path)[0]
    if path.is_dir():
        return load_run(path, trust=trust)
    if path.is_file() and path.suffix in (".yaml", ".yml"):
        return _gain_file_agent(path)
    raise ConfigError(
        "agent",
        f"{text!r} is neither a registered agent {list(NAMES)}, 'dob:<controller>', "
        "a run folder, a gain file, an .onnx policy nor package.module:attribute",
    )


def _onnx_agents(path: Path) -> list[Agent]:
    return load_onnx_agents(path)


def load_agent_seeds(spec: str | Path, *, trust: bool = False) -> list[Agent]:
    """Every training seed of a learned agent (one agent for anything else).

    ``spec`` may also be a folder of ``seed_<k>`` run folders (``runs/<name>/``).
    """
    text = str(spec)
    if text in LEARNED:
        runs = learned_seeds(text)
        if runs:
            return [load_run(r, name=text) for r in runs]
    path = Path(text)
    if path.suffix == ".onnx" or (path.is_dir() and any(path.glob("seed_*.onnx"))):
        return _onnx_agents(path)  # every seed_<k>.onnx of a folder dob export wrote
    if path.is_dir() and not (path / "config.yml").is_file():
        runs = sorted(p for p in path.glob("seed_*") if (p / "config.yml").is_file())
        if runs:  # a folder of training seeds, as dob train writes them
            return [load_run(r, name=path.name, trust=trust) for r in runs]
    return [load_agent(spec, trust=trust)]


def agent_kind(name: str) -> str:
    """``"classical"``, ``"learned"`` or ``"gain"`` (:data:`AGENT_KINDS`) of a registered name
    or a :data:`DOB_VARIANTS` spec: the :attr:`agents.base.Agent.listed_kind` of its agent,
    read without loading a shipped agent's files (from the registry's ``kind`` and
    :func:`classical_rows`).
    """
    if name not in _REGISTRY and name not in DOB_VARIANTS:
        raise ConfigError(
            "agent", f"{name!r} is neither a registered agent {list(NAMES)} nor {DOB_VARIANTS}"
        )
    entry = _REGISTRY.get(name)
    return listed_kind(entry.kind if entry else "residual", name in classical_rows())


def describe_agents() -> list[tuple[str, str, str]]:
    """``(name, kind, description)`` of every registered name and classical variant.

    ``kind`` is one of :data:`AGENT_KINDS`, the README's words.
    """
    rows = []
    for name, entry in _REGISTRY.items():
        text = entry.description
        kind = agent_kind(name)
        folder = {"cmaes:constrained": "cmaes_constrained"}.get(name, name)
        shipped_kinds = (*GAIN_AGENTS, *LEARNED)
        available = name not in shipped_kinds or _shipped(folder).exists()
        rows.append((name, kind, text + ("" if available else " [not shipped yet]")))
    for spec in DOB_VARIANTS:
        rows.append((spec, agent_kind(spec), ZeroResidualAgent(spec.split(":", 1)[1]).description))
    return rows


@functools.cache
def classical_rows() -> tuple[str, ...]:
    """The registered names and :data:`DOB_VARIANTS` whose agent is classical
    (:attr:`agents.base.Agent.classical`), variants first: :data:`CLASSICAL_ROWS`.

    Only the names without shipped files are loaded (a learned or a gain agent's files are
    not read to learn that it is not classical: it is not).
    """
    names = [n for n in (*DOB_VARIANTS, *NAMES) if n not in (*LEARNED, *GAIN_AGENTS)]
    return tuple(n for n in names if load_agent(n).classical)


#: The registered names and variants whose agent is classical, in order
#: (:func:`classical_rows`: read from :attr:`agents.base.Agent.classical`, not written here).
CLASSICAL_ROWS = classical_rows()
