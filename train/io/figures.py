"""Figures of the ``dob`` commands: paths checked before any work, files written atomically."""

from __future__ import annotations

from pathlib import Path

from dob_env.errors import ConfigError
from dob_env.files import atomic_path

__all__ = ["PLOT_SUFFIXES", "check_plot_path", "save_figure"]

#: Figure formats of ``--plot`` (matplotlib's own writers, no external tools needed).
PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_plot_path(path: Path, *, field: str = "plot") -> Path:
    """``path`` if a figure can be written there, else a one-line :class:`ConfigError`
    naming ``field``.

    The suffix must be one of :data:`PLOT_SUFFIXES` (matplotlib would otherwise raise, or
    silently append ``.png`` to a path without a suffix), and the path not a directory.
    """
    if path.is_dir():
        raise ConfigError(field, f"{path} is a directory; pass a file such as {path / 'e.png'}")
    if path.suffix.lower() not in PLOT_SUFFIXES:
        got = repr(path.suffix) if path.suffix else "none"
        raise ConfigError(
            field, f"the suffix of {path} must be one of {list(PLOT_SUFFIXES)}, got {got}"
        )
    return path


def save_figure(fig, path: str | Path, *, dpi: int = 120, field: str = "out") -> Path:
    """``fig.savefig`` through a temporary file renamed into place, then close the figure.

    A full disk is one :class:`ConfigError` naming ``field``, and leaves no partial file.
    """
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        with atomic_path(path, field=field) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return path
