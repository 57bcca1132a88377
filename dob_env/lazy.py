"""Lazy re-exports of a package (PEP 562): a public name imports its module on first use.

A package ``__init__`` lists what it re-exports as ordinary imports under
``if TYPE_CHECKING:`` (so type checkers and IDEs see every name with its type) and hands
its own file to :func:`attach`, which reads those imports and returns the module-level
``__getattr__`` and ``__dir__``. ``import dob_env`` then imports only what the package
needs eagerly (the environments' registration), and ``dob_env.simulate`` imports
:mod:`dob_env.sim.simulation` (and so numba) when it is first read. The import statements
are the one list of the re-exports; nothing is duplicated in a table.

Examples
--------
A package ``__init__.py``::

    from typing import TYPE_CHECKING

    from dob_env.lazy import attach

    if TYPE_CHECKING:
        from dob_env.sim.simulation import ClosedLoop, simulate

    __getattr__, __dir__ = attach(__name__, __file__)
    __all__ = ["ClosedLoop", "simulate"]
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["attach", "lazy_names"]


def lazy_names(path: str | Path) -> dict[str, str]:
    """``{name: module}`` of the ``from module import name`` lines under ``if TYPE_CHECKING:``.

    Parameters
    ----------
    path : str or Path
        The package's ``__init__.py``.

    Raises
    ------
    ValueError
        For an import under ``TYPE_CHECKING`` that is not ``from <absolute module> import
        <names>`` (a relative or star import, or ``import x``), which could not be resolved.
    """
    tree = ast.parse(Path(path).read_text(encoding="utf-8"), filename=str(path))
    out: dict[str, str] = {}
    for node in tree.body:
        if not (isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)):
            continue
        for stmt in node.body:
            if not isinstance(stmt, ast.ImportFrom) or stmt.level or not stmt.module:
                raise ValueError(
                    f"{path}:{stmt.lineno}: lazy re-exports must be 'from <module> import <names>'"
                )
            for alias in stmt.names:
                if alias.name == "*":
                    raise ValueError(f"{path}:{stmt.lineno}: no star import in lazy re-exports")
                out[alias.asname or alias.name] = f"{stmt.module}:{alias.name}"
    return out


def attach(package: str, path: str | Path) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The PEP 562 ``__getattr__`` and ``__dir__`` of ``package``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    path : str or Path
        Its ``__file__`` (read by :func:`lazy_names`).

    Returns
    -------
    (callable, callable)
        ``__getattr__(name)`` imports the module of a lazy name, caches the value in the
        package's namespace (later reads cost nothing) and returns it; any other name raises
        ``AttributeError``. ``__dir__()`` lists the package's namespace and every lazy name.
    """
    names = lazy_names(path)

    def __getattr__(name: str) -> Any:
        target = names.get(name)
        if target is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, attr = target.split(":")
        value = getattr(importlib.import_module(module), attr)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
