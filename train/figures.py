"""Figure paths of the ``dob`` commands: checked before any work is done."""

from __future__ import annotations

from pathlib import Path

from dob_env.errors import ConfigError

__all__ = ["PLOT_SUFFIXES", "check_plot_path"]

#: Figure formats of ``--plot`` (matplotlib's own writers, no external tools needed).
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_plot_path(path: Path) -> Path:
    """``path`` if ``--plot`` can write a figure there, else a one-line :class:`ConfigError`.

    The suffix must be one of :data:`PLOT_SUFFIXES` (matplotlib would otherwise raise, or
    silently append ``.png`` to a path without a suffix), and the path not a directory.
    """
    if path.is_dir():
        raise ConfigError("--plot", f"{path} is a directory; pass a file such as {path / 'e.png'}")
    if path.suffix.lower() not in PLOT_SUFFIXES:
        got = repr(path.suffix) if path.suffix else "none"
        raise ConfigError(
            "--plot", f"the suffix of {path} must be one of {list(PLOT_SUFFIXES)}, got {got}"
        )
    return path
