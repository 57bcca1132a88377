"""Output folders of the ``dob`` commands: one process writes a folder at a time."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from dob_env.errors import ConfigError

__all__ = ["LOCK_NAME", "claim_folder"]

#: The file that marks a folder as being written (it holds the writer's process id).
LOCK_NAME = ".dob.lock"


@contextlib.contextmanager
def claim_folder(path: str | Path, field: str = "out") -> Iterator[Path]:
    """Create ``path`` if needed and hold it for this process until the block ends.

    Raises
    ------
    ConfigError
        Naming ``field`` if the folder cannot be created or another process holds it (the
        lock names that process; remove the lock file if it is gone).
    """
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(field, f"cannot create {out}: {exc.strerror}") from exc
    lock = out / LOCK_NAME
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            owner = lock.read_text().strip() or "?"
        except OSError:
            owner = "?"
        raise ConfigError(
            field,
            f"{out} is being written by process {owner} (remove {lock} if it is gone)",
        ) from None
    except OSError as exc:
        raise ConfigError(field, f"cannot write in {out}: {exc.strerror}") from exc
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        yield out
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
