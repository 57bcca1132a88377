"""Files: every write atomic (temporary name, then ``os.replace``), every read bounded.

A writer of dob-env never leaves a partial file: :func:`atomic_path` hands out a
temporary name beside the target, and only a complete, flushed file is renamed onto it
(``os.replace`` is atomic on POSIX file systems). A write that fails because the disk is
full, the quota is exhausted or the folder is read-only is one :class:`ConfigError`
naming the file, and the temporary file is removed.

A reader of a user's file first checks, without blocking, that it is a regular file
(not a FIFO, a device or a socket, which would block or never end) of at most a given
size: :func:`read_regular_file`.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from dob_env.errors import ConfigError, format_bytes

__all__ = [
    "MAX_CONFIG_BYTES",
    "atomic_path",
    "check_new_file",
    "check_writable",
    "exists_error",
    "fsync_dir",
    "fsync_file",
    "read_regular_file",
    "sha256_file",
    "write_bytes_atomic",
    "write_error",
    "write_text_atomic",
]

#: Largest config file read [bytes] (the shipped ones are below 10 KiB).
MAX_CONFIG_BYTES = 1 << 20
#: errno values of a write that cannot succeed here (one line, not a traceback).
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes, as hex (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_error(field: str, path: str | os.PathLike, exc: OSError) -> ConfigError:
    """The one-line :class:`ConfigError` of a failed write of ``path``."""
    reason = exc.strerror or str(exc)
    return ConfigError(field, f"cannot write {os.fspath(path)}: {reason}")


def fsync_dir(path: Path) -> None:
    """Flush the entries of folder ``path`` to disk (a rename in it survives a crash)."""
    with contextlib.suppress(OSError):  # not every file system lets a folder be opened
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def fsync_file(path: Path) -> None:
    """Flush the bytes of file ``path`` to disk."""
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def exists_error(field: str, path: str | os.PathLike) -> ConfigError:
    """The one-line :class:`ConfigError` of an output that would overwrite a file."""
    return ConfigError(
        field, f"{os.fspath(path)} exists; give a new path, or --force to overwrite it"
    )


def check_new_file(path: str | os.PathLike, *, field: str = "out", force: bool = False) -> Path:
    """Refuse, before any work, an output file that exists (unless ``force``).

    Raises
    ------
    ConfigError
        Naming ``field``, if ``path`` exists (or is a folder, even with ``force``).
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(field, f"{path} is a folder; give a file name")
    if path.exists() and not force:
        raise exists_error(field, path)
    return path


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike, *, field: str = "out", exclusive: bool = False
) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it (``os.replace``) when all went well.

    The temporary name keeps the suffix (SB3, numpy and matplotlib choose the format by
    it, or append one), starts with a dot and holds the process id, so it is never taken
    for a result. On any error the temporary file is removed and ``path`` is untouched.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    field : str
        Field named by the error of a write that cannot succeed.
    exclusive : bool
        Never replace an existing ``path``: the finished file is hard-linked to its name,
        which fails if the name exists (an exclusive create, as atomic as the rename).

    Raises
    ------
    ConfigError
        Naming ``field``, when the write fails with ENOSPC (full disk), EDQUOT, EROFS,
        EACCES, EPERM or EFBIG (other errors propagate unchanged), or with ``exclusive``
        when ``path`` exists.

    Examples
    --------
    >>> with atomic_path(out / "model.zip") as tmp:  # doctest: +SKIP
    ...     model.save(tmp)
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        fsync_file(tmp)
        if exclusive:
            _link_new(tmp, path, field)
        else:
            os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.errno in _WRITE_ERRNOS:
            raise write_error(field, path, exc) from exc
        raise
    fsync_dir(path.parent)


def _link_new(tmp: Path, path: Path, field: str) -> None:
    """Give the finished ``tmp`` the name ``path`` only if no file has it; remove ``tmp``."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise exists_error(field, path) from None
    except OSError as exc:  # a file system without hard links: check, then rename
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EMLINK):
            raise
        if path.exists():
            raise exists_error(field, path) from None
        os.replace(tmp, path)
        return
    tmp.unlink()


def write_text_atomic(
    path: str | os.PathLike, text: str, *, field: str = "out", exclusive: bool = False
) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_path`; returns the path."""
    return write_bytes_atomic(path, text.encode("utf-8"), field=field, exclusive=exclusive)


def write_bytes_atomic(
    path: str | os.PathLike, data: bytes, *, field: str = "out", exclusive: bool = False
) -> Path:
    """Write ``data`` to ``path`` through :func:`atomic_path`; returns the path.

    With ``exclusive``, an existing ``path`` is never replaced (:func:`atomic_path`).
    """
    path = Path(path)
    with atomic_path(path, field=field, exclusive=exclusive) as tmp:
        tmp.write_bytes(data)
    return path


def check_writable(folder: str | os.PathLike, *, field: str = "out") -> Path:
    """Create ``folder`` (and its parents) and prove that a file can be written in it.

    Called before long work, so that a read-only or missing place fails at once rather
    than after hours.

    Raises
    ------
    ConfigError
        Naming ``field``, if ``folder`` exists and is not a folder, cannot be created, or
        refuses a file.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(field, f"{folder} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=".writable-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise ConfigError(field, f"cannot write in {folder}: {exc.strerror or exc}") from exc
    return folder


def read_regular_file(
    path: str | os.PathLike, *, field: str = "config", max_bytes: int = MAX_CONFIG_BYTES
) -> bytes:
    """The bytes of ``path``, refused unless it is a regular file of at most ``max_bytes``.

    The file is opened without blocking (``O_NONBLOCK``: a FIFO with no writer would
    block an ordinary ``open`` forever) and checked with ``fstat`` before a byte is read.

    Raises
    ------
    ConfigError
        Naming ``field``, if the file cannot be opened, is not a regular file (a FIFO, a
        device, a socket, a folder), or is larger than ``max_bytes``.
    """
    path = Path(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror or exc}") from exc
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = _file_kind(info.st_mode)
            raise ConfigError(field, f"{path} is {kind}, not a regular file; expected a YAML file")
        if info.st_size > max_bytes:
            raise ConfigError(
                field,
                f"{path} holds {info.st_size} bytes, more than the {max_bytes} "
                f"({format_bytes(max_bytes)}) a config file may hold",
            )
        chunks = []
        size = 0
        while True:  # read at most max_bytes + 1: a file that grows is still bounded
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
            if size > max_bytes:
                raise ConfigError(
                    field, f"{path} grew past {format_bytes(max_bytes)} while being read"
                )
    except OSError as exc:
        raise ConfigError(field, f"cannot read {path}: {exc.strerror or exc}") from exc
    finally:
        os.close(fd)
    return b"".join(chunks)


def _file_kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"
