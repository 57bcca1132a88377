"""Memory: what the machine can hold, checked before a large allocation is made.

A count that sizes memory (episodes recorded, environments batched, samples kept) is
turned into an estimate of the bytes it will allocate and compared with
:func:`available_bytes` *before* the allocation, so that a typo such as
``--episodes 1000000000`` is one line, not a machine out of memory.
"""

from __future__ import annotations

import os

from dob_env.errors import ConfigError, format_bytes

__all__ = ["MEMORY_FRACTION", "available_bytes", "check_allocation"]

#: Fraction of the available memory one allocation may take.
MEMORY_FRACTION = 0.5


def available_bytes() -> int:
    """Memory available to a new allocation [bytes].

    Linux's ``MemAvailable`` (free memory plus the caches it can drop) from
    ``/proc/meminfo``; elsewhere the free physical pages (``os.sysconf``), and 4 GiB
    when neither is known.
    """
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return 4 << 30


def check_allocation(field: str, nbytes: float, what: str) -> None:
    """Raise unless ``nbytes`` fit in :data:`MEMORY_FRACTION` of the available memory.

    Parameters
    ----------
    field : str
        The count the estimate comes from (named by the error).
    nbytes : float
        Estimated bytes the allocation needs.
    what : str
        What is allocated, for the message (e.g. ``"1000000000 episodes of 4 s (e and
        action at every physics sample)"``).

    Raises
    ------
    ConfigError
        Naming ``field``.
    """
    limit = MEMORY_FRACTION * available_bytes()
    if nbytes > limit:
        raise ConfigError(
            field,
            f"{what} need about {format_bytes(nbytes)}, more than {MEMORY_FRACTION:.0%} of the "
            f"{format_bytes(limit / MEMORY_FRACTION)} of memory available; use fewer",
        )
