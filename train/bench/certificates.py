"""Certificates beside the RMS: a stored ``dob certify`` result, matched to the files it measured.

``dob certify`` takes about 3 minutes for a five-seed agent, longer than the whole
evaluation of that agent in ``dob bench``. So the certificate of an agent is computed once,
by ``dob certify --agent NAME --out <agent folder>/certificate``, and stored beside its
models: ``agents/models/<name>/certificate/certificate.json`` for a shipped agent,
``<folder>/certificate/certificate.json`` for a folder of training seeds or a run folder.
The certificate lists the SHA-256 of every model zip and observation-statistics file it
measured (``models``); :func:`agent_certificate` uses it only for agents whose loaded files
have exactly those hashes (a retrained or edited model has none), and only for the seeds it
measured. ``dob bench --certify`` and ``dob evaluate --certify`` compute the certificate of
an agent that has no valid stored one instead.

:func:`certificate_cells` reduces a certificate to the figures the bench prints beside
every RMS: the disk margin, delay margin and stable :math:`K_N` range of the loop with the
policy at its median Jacobian (worst training seed) beside the base loop's, the fraction of
episodes with a positive top Lyapunov exponent, whether the Lipschitz small-gain test
certifies, and which of the issue's bars (disk margin >= 0.8x the base's, the K_N set inside
the stable range, no positive exponent) the agent misses.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.base import Agent
from agents.classical import ZeroResidualAgent
from agents.learned import SHIPPED_DIR
from agents.registry import LEARNED
from dob_env.errors import ConfigError, is_integer, is_number
from dob_env.files import read_regular_file
from train.certify.report import write_certificate
from train.certify.run import DISK_MARGIN_RATIO_BAR, certify
from train.io.outdir import claim_folder

__all__ = [
    "CERTIFICATE_FILE",
    "CERTIFICATE_FOLDER",
    "DISK_MARGIN_RATIO_BAR",
    "agent_certificate",
    "certificate_candidates",
    "certificate_cells",
    "check_certificate_fields",
    "read_certificate",
]

#: The folder beside an agent's seeds that holds its stored certificate.
CERTIFICATE_FOLDER = "certificate"
#: The certificate itself, as ``dob certify --out`` writes it.
CERTIFICATE_FILE = "certificate.json"
#: Largest certificate read [bytes] (a five-seed certificate is about 0.3 MB).
MAX_CERTIFICATE_BYTES = 32 << 20
#: The bars of issue 14 a shipped residual keeps, by the key of each seed's ``targets``.
BARS = {
    "disk_margin_ratio_ok": f"disk margin < {DISK_MARGIN_RATIO_BAR:g}x the base's",
    "kn_set_inside": "K_N set not inside the stable range",
    "no_positive_exponent": "an episode with a positive Lyapunov exponent",
}


def certificate_candidates(spec: str | Path) -> list[Path]:
    """Where the stored certificate of the agent named or stored at ``spec`` may be."""

    text = str(spec)
    name = text.split("@", 1)[0]
    if name in LEARNED:
        return [SHIPPED_DIR / name / CERTIFICATE_FOLDER / CERTIFICATE_FILE]
    path = Path(text)
    if not path.is_dir():
        return []
    return [
        path / CERTIFICATE_FOLDER / CERTIFICATE_FILE,
        path.parent / CERTIFICATE_FOLDER / CERTIFICATE_FILE,
    ]


def read_certificate(path: str | Path) -> dict[str, Any]:
    """A certificate file (bounded read; a damaged one is a :class:`ConfigError`)."""
    raw = read_regular_file(path, field="certificate", max_bytes=MAX_CERTIFICATE_BYTES)
    try:
        cert = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError("certificate", f"{path} is not JSON ({exc})") from exc
    if not isinstance(cert, dict):
        raise ConfigError("certificate", f"{path} holds no certificate object")
    bad = _first_non_finite(cert)
    if bad is not None:
        where, value = bad
        raise ConfigError(
            f"certificate.{where}",
            f"{path} is damaged: {where} is {value} (dob certify writes only finite numbers, "
            "null where a figure does not exist)",
        )
    for key in ("models", "base", "seeds"):
        if not isinstance(cert.get(key), list if key != "base" else dict):
            raise ConfigError("certificate", f"{path} has no valid {key!r} (not a dob certificate)")
    if len(cert["models"]) != len(cert["seeds"]):
        raise ConfigError("certificate", f"{path}: {len(cert['models'])} models for "
                          f"{len(cert['seeds'])} seeds")  # fmt: skip
    check_certificate_fields(cert, path)
    return cert


def _first_non_finite(obj, where: str = "") -> tuple[str, str] | None:
    """``(dotted key, value)`` of the first NaN or infinite number in ``obj``, if any.

    JSON's ``NaN`` and ``Infinity`` (which :func:`json.loads` accepts) are never written
    by ``dob certify`` (``allow_nan=False``): in a stored certificate they are damage.
    """
    if isinstance(obj, float):
        return None if math.isfinite(obj) else (where or "(top)", repr(obj))
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, list):
        items = enumerate(obj)
    else:
        return None
    for key, value in items:
        name = f"{where}[{key}]" if isinstance(key, int) else f"{where}.{key}" if where else key
        bad = _first_non_finite(value, name)
        if bad is not None:
            return bad
    return None


def _select(cert: dict, agents: Sequence[Agent]) -> dict | None:
    """``cert`` restricted to the seeds of ``agents`` (``None``: a file does not match)."""
    index = {}
    for i, files in enumerate(cert["models"]):
        if isinstance(files, dict) and files:
            index[tuple(sorted(files.items()))] = i
    picked = []
    for a in agents:
        files = a.model_files
        i = index.get(tuple(sorted(files.items()))) if files else None
        if i is None:
            return None
        picked.append(i)
    return cert | {"seeds": [cert["seeds"][i] for i in picked],
                   "models": [cert["models"][i] for i in picked]}  # fmt: skip


def _not_certifiable(agents: Sequence[Agent]) -> str | None:
    first = agents[0]
    if first.kind != "residual":
        return f"a {first.kind} agent (its gain's (24b)-(24d) are the robust columns)"
    if isinstance(first, ZeroResidualAgent):
        return "classical: no policy (its loop is the base loop)"
    if getattr(first, "inner", None) is not None:
        return (
            "a guarded policy: the guard's running error adds a state the lifted loop does not "
            f"model (at g = 1 its loop is {first.inner.name}'s, whose certificate is its own)"
        )
    reason = getattr(first, "not_certifiable", None)  # plugin and ONNX agents say why
    if reason:
        return reason
    if getattr(first, "recurrent", False) or getattr(first, "frame_stack", 1) != 1:
        return "a policy with memory (recurrent or frame-stacked) adds states the lifted loop does not model"
    return None


def _worst(values, pick):
    vals = list(values)
    return None if any(v is None for v in vals) else pick(vals)


def certificate_cells(cert: dict) -> dict[str, Any]:
    """The figures printed beside the RMS (worst training seed of each; ``None``: unstable)."""
    base, seeds = cert["base"], cert["seeds"]
    med = [s["at_median_jacobian"] for s in seeds]
    lo = _worst([m["stable_kn"][0] if m["stable_kn"] else None for m in med], max)
    hi = _worst([m["stable_kn"][1] if m["stable_kn"] else None for m in med], min)
    failed = sorted(
        {text for s in seeds for key, text in BARS.items() if not s["targets"].get(key, False)}
    )
    settings = cert.get("settings") or {}
    return {
        "disk_margin": _worst([m["disk_margin"] for m in med], min),
        "base_disk_margin": base.get("disk_margin"),
        "disk_margin_ratio": _worst([s["targets"]["disk_margin_ratio"] for s in seeds], min),
        "delay_margin_samples": min(m["delay_margin_samples"] for m in med),
        "base_delay_margin_samples": base.get("delay_margin_samples"),
        "stable_kn": None if lo is None or hi is None else [lo, hi],
        "base_stable_kn": base.get("stable_kn"),
        "kn_set": settings.get("kn_set"),
        "kn_set_inside": all(m["kn_set_inside"] for m in med),
        "positive_lyapunov_fraction": max(s["lyapunov"]["positive_fraction"] for s in seeds),
        "lyapunov_episodes": min(s["lyapunov"]["episodes"] for s in seeds),
        "small_gain_certified": all(
            (s["lipschitz"].get("small_gain") or {}).get("certified", False) for s in seeds
        ),
        "seeds": len(seeds),
        "episodes": settings.get("episodes"),
        "meets_bars": not failed,
        "failed": failed,
    }


#: What :func:`certificate_cells` reads, by dotted key: ``"number"`` (an int or float,
#: never a boolean), ``"int"``, ``"bool"``, ``"range"`` (``null``, ``[]`` or two numbers or
#: nulls), ``"dict"``; a trailing ``?`` allows ``null``. Keys of ``seeds[]`` are per seed.
CELL_FIELDS = {
    "base": "dict",
    "base.disk_margin": "number?",
    "base.delay_margin_samples": "int?",
    "base.stable_kn": "range",
    "settings": "dict?",
    "settings.kn_set": "range",
    "settings.episodes": "int?",
    "seeds[].at_median_jacobian": "dict",
    "seeds[].at_median_jacobian.disk_margin": "number?",
    "seeds[].at_median_jacobian.delay_margin_samples": "int",
    "seeds[].at_median_jacobian.stable_kn": "range",
    "seeds[].at_median_jacobian.kn_set_inside": "bool",
    "seeds[].targets": "dict",
    "seeds[].targets.disk_margin_ratio": "number?",
    **{f"seeds[].targets.{key}": "bool?" for key in BARS},
    "seeds[].lyapunov": "dict",
    "seeds[].lyapunov.positive_fraction": "number",
    "seeds[].lyapunov.episodes": "int",
    "seeds[].lipschitz": "dict",
    "seeds[].lipschitz.small_gain": "dict?",
    "seeds[].lipschitz.small_gain.certified": "bool?",
}


def _has_kind(value, kind: str) -> bool:
    if kind.endswith("?"):
        if value is None:
            return True
        kind = kind[:-1]
    if kind == "number":
        return is_number(value)
    if kind == "int":
        return is_integer(value)
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "dict":
        return isinstance(value, dict)
    # a range: null, [] (unstable everywhere) or [lo, hi], each a number or null
    return value is None or (
        isinstance(value, list)
        and len(value) in (0, 2)
        and all(v is None or is_number(v) for v in value)
    )


_WANT = {
    "number": "a number",
    "int": "an integer",
    "bool": "true or false",
    "dict": "an object",
    "range": "null or [low, high]",
}


def check_certificate_fields(cert: dict[str, Any], path: str | Path) -> None:
    """Raise :class:`ConfigError` naming the first field :func:`certificate_cells` reads
    that has the wrong type (:data:`CELL_FIELDS`), e.g. a margin stored as a string.

    Checked when the certificate is read, before anything runs, so that a damaged file
    is one line, not a traceback after the evaluations. The ``models`` entries must be
    objects of file name to SHA-256.
    """
    for i, files in enumerate(cert["models"]):
        if not isinstance(files, dict) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in files.items()
        ):
            raise ConfigError(
                f"certificate.models[{i}]",
                f"{path} is damaged: expected an object of file name to SHA-256, got "
                f"{_shown(files)}",
            )
    for key, kind in CELL_FIELDS.items():
        head, _, rest = key.partition("[].")
        if rest:  # a key of every seed
            objects = [(f"{head}[{i}]", s) for i, s in enumerate(cert["seeds"])]
        else:
            objects, rest = [("", cert)], key
        for where, obj in objects:
            if not isinstance(obj, dict):
                raise ConfigError(
                    f"certificate.{where}",
                    f"{path} is damaged: expected an object, got {_shown(obj)}",
                )
            *parents, last = rest.split(".")
            for part in parents:
                obj = obj.get(part) if isinstance(obj, dict) else None
                where = f"{where}.{part}" if where else part
            if obj is None:  # an optional parent left out (a required one was checked)
                continue
            value = obj.get(last)
            if not _has_kind(value, kind):
                want = _WANT[kind.rstrip("?")] + (" or null" if kind.endswith("?") else "")
                raise ConfigError(
                    f"certificate.{where}.{last}" if where else f"certificate.{last}",
                    f"{path} is damaged: expected {want}, got {_shown(value)}",
                )


def _shown(value) -> str:
    """``value`` as its JSON, cut to 60 characters (``null`` also for a missing key)."""
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def agent_certificate(
    spec: str | Path,
    agents: Sequence[Agent],
    *,
    compute: bool = False,
    options=None,
    out: str | Path | None = None,
    also: str | Path | None = None,
    progress=None,
) -> dict[str, Any]:
    """The certificate cells of an agent (every training seed in ``agents``), and where they came from.

    Parameters
    ----------
    spec : str or Path
        How the agent was named (``dob agents`` name, ``name@k``, run folder, folder of seeds).
    agents : sequence of Agent
        Its loaded seeds.
    compute : bool
        Run ``dob certify`` (:func:`train.certify.run.certify`) when no stored certificate
        matches the loaded files.
    options : train.certify.run.CertifyOptions, optional
        Settings of a computed certificate (default: ``dob certify``'s).
    out : str or Path, optional
        Folder to write a computed certificate to (``certificate.json``, report, PNG).
    also : str or Path, optional
        Another folder to look for a stored certificate in first (a bench's own).
    progress : callable, optional
        Passed to :func:`train.certify.run.certify`.

    Returns
    -------
    dict
        ``{"status", "reason", "source"}`` plus, for ``status`` ``"stored"`` or
        ``"computed"``, the :func:`certificate_cells`. ``status`` is ``"not certifiable"``
        (gain, classical and recurrent agents, with the reason) or ``"missing"`` (with the
        command that makes it).
    """
    if not agents:
        raise ConfigError("agent", "no agent to certify")
    why = _not_certifiable(agents)
    if why is not None:
        return {"status": "not certifiable", "reason": why, "source": None}
    mismatch = None
    extra = [] if also is None else [Path(also) / CERTIFICATE_FILE]
    for path in extra + certificate_candidates(spec):
        if not path.is_file():
            continue
        cert = _select(read_certificate(path), agents)
        if cert is not None:
            return {"status": "stored", "reason": None, "source": str(path)} | certificate_cells(
                cert
            )
        mismatch = path
    if compute:
        cert = certify(list(agents), options, progress=progress)
        source = None
        if out is not None:
            with claim_folder(out):
                source = str(write_certificate(cert, Path(out))["json"])
        return {"status": "computed", "reason": None, "source": source} | certificate_cells(cert)
    folder = certificate_candidates(spec)
    where = folder[0].parent if folder else "DIR"
    reason = (
        f"{mismatch} measured other model files (retrained?)"
        if mismatch is not None
        else "no stored certificate"
    )
    return {
        "status": "missing",
        "reason": f"{reason}: dob certify --agent {spec} --out {where} (or --certify)",
        "source": None,
    }
