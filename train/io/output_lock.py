"""Output ownership: one process per run folder (or output file), by an exclusive lock file.

``dob train``, ``dob tune-gain`` and ``dob bench`` (and each trial of ``dob tune``) hold
an :class:`OutputLock` on what they write: a lock file (``<folder>/.dob.lock``, or
``.<name>.lock`` beside an output file) that holds the owner's pid, host, command and
start time, under an exclusive ``flock``. A second process on the same output fails at
once with one line naming the owner. The lock is released (and its file removed) when
the owner ends; the kernel drops the ``flock`` of a process that is killed, so the file
it leaves behind is detected as stale by the next owner, which reports it in one line
and takes over.

``flock`` is reliable between processes of one machine. A lock file written by another
host cannot be checked from here: it is refused, naming the host and the file to remove
if that process is gone.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dob_env.errors import ConfigError

__all__ = ["LOCK_NAME", "OutputLock", "lock_for_file"]

#: Name of the lock file inside a locked folder.
LOCK_NAME = ".dob.lock"


def _stderr(line: str) -> None:
    sys.stderr.write(line + "\n")


def _describe(record: dict[str, Any]) -> str:
    pid, host = record.get("pid", "?"), record.get("host", "?")
    since = record.get("started")
    when = f", since {since}" if since else ""
    command = record.get("command")
    what = f" ({command})" if command else ""
    return f"pid {pid} on {host}{when}{what}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


class OutputLock:
    """An exclusive lock on an output folder: a lock file with the owner's pid and host.

    Parameters
    ----------
    folder : str or Path
        The folder to own (created if missing).
    field : str
        Field named by the errors (``"out"``, ``"--out"``).
    name : str
        Name of the lock file in ``folder``.
    command : str, optional
        Recorded in the lock file (shown to a second process).
    report : callable, optional
        Receives the one line about a stale lock taken over (default: stderr).

    Attributes
    ----------
    stale : dict or None
        The record of a dead owner whose lock was taken over.

    Examples
    --------
    >>> with OutputLock("runs/residual/seed_0"):  # doctest: +SKIP
    ...     train(...)
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        field: str = "out",
        name: str = LOCK_NAME,
        command: str | None = None,
        report: Callable[[str], None] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / name
        self.field = field
        self.command = command
        self.report = _stderr if report is None else report
        self.stale: dict[str, Any] | None = None
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> OutputLock:
        """Take the lock, or raise :class:`ConfigError` naming the process that holds it."""
        if self._fd is not None:
            return self
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(self.field, f"cannot create {self.folder}: {exc.strerror}") from exc
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ConfigError(
                    self.field, f"cannot write in {self.folder}: {exc.strerror}"
                ) from exc
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read(fd)
                os.close(fd)
                raise ConfigError(
                    self.field,
                    f"{self.folder} is in use by {_describe(holder)}; wait for it to end or "
                    "pass another --out",
                ) from None
            # a releasing owner removes the file: make sure ours is still the one named
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read(fd)
        if previous:
            host = socket.gethostname()
            if previous.get("host") not in (None, host):
                os.close(fd)
                raise ConfigError(
                    self.field,
                    f"{self.folder} is locked by {_describe(previous)}, which cannot be checked "
                    f"from {host}; if that process has ended, remove {self.path}",
                )
            pid = previous.get("pid")
            alive = isinstance(pid, int) and _pid_alive(pid)
            state = "no longer holding it" if alive else "not running"
            self.stale = previous
            self.report(
                f"note: {self.folder}: took over the stale lock of {_describe(previous)}: "
                f"{state} (it ended without releasing the lock)"
            )
        record = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "command": self.command or " ".join(sys.argv),
        }
        data = (json.dumps(record) + "\n").encode()
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, data, 0)
            os.fsync(fd)
        except OSError as exc:
            os.close(fd)
            raise ConfigError(self.field, f"cannot write {self.path}: {exc.strerror}") from exc
        self._fd = fd
        return self

    def check_free(self) -> None:
        """Raise as :meth:`acquire` would if another process holds the lock; write nothing.

        For the checks made before anything is written (a folder in use is refused as
        such, not for what its owner has written so far).
        """
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return  # no lock file (or none readable): acquire() will tell
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read(fd)
            raise ConfigError(
                self.field,
                f"{self.folder} is in use by {_describe(holder)}; wait for it to end or "
                "pass another --out",
            ) from None
        finally:
            os.close(fd)

    def release(self) -> None:
        """Remove the lock file and drop the lock (a second call does nothing)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def lock_for_file(path: str | Path, *, field: str = "out", **kwargs) -> OutputLock:
    """The :class:`OutputLock` of one output file: ``.<name>.lock`` beside it."""
    path = Path(path)
    return OutputLock(path.parent, field=field, name=f".{path.name}.lock", **kwargs)


def _read(fd: int) -> dict[str, Any]:
    try:
        size = os.fstat(fd).st_size
        raw = os.pread(fd, min(size, 1 << 16), 0)
        record = json.loads(raw.decode() or "{}")
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}
