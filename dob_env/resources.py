"""Where the shipped configuration files live, and the one resolver of config names.

The repository keeps its YAML files in the top-level ``configs/`` directory. The package
sees the same directory as ``dob_env/_configs`` (a link to ``../configs`` in the source
tree, whose files the wheel carries as package data), so :func:`configs_root` finds it
with :mod:`importlib.resources` in an editable install, in an installed wheel and from any
working directory. A source tree whose link is missing (a checkout without symlinks)
falls back to ``configs/`` beside the package.

Every name given for a scenario, design, synthesis problem or paper value (``"case2"``,
``"train"``, ``"paper"``, ``"nlp_robust"``, ...) is resolved by :func:`resolve_config`.
"""

from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path

from dob_env.errors import ConfigError

__all__ = ["YAML_SUFFIXES", "config_names", "configs_root", "resolve_config"]

#: Suffixes that mark a name as a file path rather than a config name.
YAML_SUFFIXES = (".yaml", ".yml")
#: The package directory that holds the configs in a wheel (a link in the source tree).
_PACKAGE_DIR = "_configs"


@functools.cache
def configs_root() -> Path:
    """The directory of the shipped configs (``configs/`` of the repository).

    Returns
    -------
    Path
        ``dob_env/_configs`` as found by :func:`importlib.resources.files` when it is a
        directory (editable install through the link, or an installed wheel), else
        ``configs/`` beside the package directory (a source tree without the link).
    """
    packaged = resources.files("dob_env") / _PACKAGE_DIR
    if isinstance(packaged, Path) and packaged.is_dir():
        return packaged.resolve()
    return Path(__file__).resolve().parents[1] / "configs"


def config_names(kind: str) -> list[str]:
    """Names of the shipped configs of one kind (file stems of ``configs/<kind>/*.yaml``).

    Parameters
    ----------
    kind : str
        Subdirectory of the configs root (``"scenarios"``, ``"designs"``, ``"synthesis"``),
        or ``""`` for the root itself.
    """
    directory = configs_root() / kind if kind else configs_root()
    if not directory.is_dir():
        return []
    return sorted(p.stem for p in directory.iterdir() if p.suffix in YAML_SUFFIXES)


def resolve_config(kind: str, name_or_path: str | os.PathLike, *, field: str = "config") -> Path:
    """The file a config name or path refers to.

    Parameters
    ----------
    kind : str
        Subdirectory of the configs root that holds the named files (``"scenarios"``,
        ``"designs"``, ``"synthesis"``, ...); ``""`` for files at the root
        (``"paper_values"``).
    name_or_path : str or path-like
        An existing file, a path (it ends in ``.yaml``/``.yml`` or holds a directory
        separator; it need not exist, reading it then fails naming it), or the name of a
        shipped file: ``"case2"`` is ``configs/scenarios/case2.yaml``.
    field : str
        Field named by the error.

    Returns
    -------
    Path
        The file to read (existence is checked only for names).

    Raises
    ------
    ConfigError
        Naming ``field``, when ``name_or_path`` is neither a path nor a shipped name
        (the message lists the shipped names).
    """
    if not isinstance(name_or_path, str | os.PathLike):
        raise ConfigError(field, f"expected a name or a path, got {type(name_or_path).__name__}")
    text = os.fspath(name_or_path)
    if not isinstance(text, str) or not text:
        raise ConfigError(field, f"expected a name or a path, got {name_or_path!r}")
    path = Path(text)
    if path.is_file() or path.suffix in YAML_SUFFIXES or os.sep in text or "/" in text:
        return path
    directory = configs_root() / kind if kind else configs_root()
    for suffix in YAML_SUFFIXES:
        named = directory / f"{text}{suffix}"
        if named.is_file():
            return named
    raise ConfigError(
        field,
        f"cannot read {directory / (text + '.yaml')}: {text!r} is neither a file nor one of "
        f"the shipped names {config_names(kind)}",
    )
