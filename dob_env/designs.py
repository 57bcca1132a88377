"""Stored observer-gain designs: YAML files holding ``L`` and the realization it is in."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from dob_env.errors import ConfigError, check_finite
from dob_env.observer import REALIZATION

__all__ = ["CONFIG_DIR", "DESIGN_DIR", "load_design", "save_design"]

#: The repository's ``configs/`` directory.
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
#: Where named designs (``paper``, ``nlp``, ...) live.
DESIGN_DIR = CONFIG_DIR / "designs"
#: Keys a design file may hold.
_ALLOWED_KEYS = frozenset({"L", "realization", "source", "problem", "metrics", "notes"})


def load_design(name_or_path: str | Path) -> np.ndarray:
    """Load an observer gain ``L`` from a design file.

    Parameters
    ----------
    name_or_path : str or Path
        A name (``"paper"``, ``"nlp"``, ...) of a file in ``configs/designs/``, or a path.

    Returns
    -------
    ndarray
        ``L`` in the ``tf2ss`` realization.

    Notes
    -----
    The file is a YAML mapping with ``L`` (list of floats), ``realization`` (must be
    ``tf2ss``) and optional free-form ``source``, ``problem`` and ``metrics`` entries.
    """
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml") and not path.exists():
        path = DESIGN_DIR / f"{name_or_path}.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError("design", f"cannot read {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError("design", f"{path} is not valid YAML") from exc
    if not isinstance(data, Mapping):
        raise ConfigError("design", f"{path} must hold a mapping")
    for key in data:
        if key not in _ALLOWED_KEYS:
            raise ConfigError(
                f"design.{key}", f"unknown key; allowed keys are {sorted(_ALLOWED_KEYS)}"
            )
    if data.get("realization") != REALIZATION:
        raise ConfigError(
            "design.realization", f"must be {REALIZATION!r}, got {data.get('realization')!r}"
        )
    if "L" not in data:
        raise ConfigError("design.L", f"missing in {path}")
    return check_finite("design.L", data["L"]).ravel()


def save_design(path: str | Path, L, **extra: Any) -> Path:
    """Write ``L`` (``tf2ss`` realization) and free-form ``extra`` entries to a design file.

    Parameters
    ----------
    path : str or Path
        Target YAML file (parent directories are created).
    L : array_like
        Observer gain in the ``tf2ss`` realization.
    **extra
        ``source``, ``problem``, ``metrics`` or ``notes``: the optional entries that
        :func:`load_design` accepts. NumPy scalars and arrays are stored as plain numbers
        and lists.

    Raises
    ------
    ConfigError
        If an ``extra`` key is one :func:`load_design` would reject (including ``L`` and
        ``realization``), or a value cannot be written as YAML.
    """
    L = check_finite("L", L).ravel()
    for key in extra:
        if key not in _ALLOWED_KEYS - {"L", "realization"}:
            raise ConfigError(
                f"design.{key}",
                f"cannot be saved; allowed extra keys are "
                f"{sorted(_ALLOWED_KEYS - {'L', 'realization'})}",
            )
    data = {"L": [float(x) for x in L], "realization": REALIZATION}
    data.update({key: _plain(value) for key, value in extra.items()})
    try:
        text = yaml.safe_dump(data, sort_keys=False)
    except yaml.YAMLError as exc:
        raise ConfigError("design", f"cannot write as YAML: {exc}") from exc
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _plain(value: Any) -> Any:
    """``value`` with dataclasses, NumPy scalars and arrays turned into plain Python data."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _plain(dataclasses.asdict(value))
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value
