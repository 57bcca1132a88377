"""Errors of a workflow named by the command line's flags.

A workflow (:mod:`train.bench`, :mod:`train.training.tune`, ...) names the argument of its
own that is wrong (``out``, ``storage``, ``trials``); the sub-command that called it knows
which flag set that argument and renames the error's field to it (``--out``), so the
one-line error the user reads names what they typed.
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Iterator

from dob_env.errors import DobEnvError

__all__ = ["named_by_flags"]


@contextlib.contextmanager
def named_by_flags(**flags: str) -> Iterator[None]:
    """Re-raise a :class:`~dob_env.errors.DobEnvError` whose field is a key of ``flags``
    as the same error named by its flag: ``named_by_flags(out="--out")``.

    The error keeps its type and message; only ``field`` (and the text) change.
    """
    try:
        yield
    except DobEnvError as exc:
        flag = flags.get(exc.field)
        if flag is None:
            raise
        renamed = copy.copy(exc)
        renamed.field = flag
        renamed.args = (f"{flag}: {exc.message}",)
        raise renamed from exc
