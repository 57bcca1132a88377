"""YAML configuration: ``yaml.safe_load`` into validated dataclasses, unknown keys rejected."""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml

from dob_env.errors import ConfigError, DobEnvError, NonFiniteError, check_int, relocate, short_repr
from dob_env.files import MAX_CONFIG_BYTES, read_regular_file

__all__ = [
    "ALIAS_BUDGET",
    "MAX_CONFIG_BYTES",
    "apply_overrides",
    "from_dict",
    "load_yaml",
    "parse_override",
    "read_yaml",
    "safe_load_bounded",
    "set_dotted",
    "to_dict",
    "yaml_error_line",
]

T = TypeVar("T")

#: A decimal float literal (``1e-3``, ``-2.5E+4``, ``.5``); no ``nan``, ``inf`` or ``_``.
_FLOAT_LITERAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


def yaml_error_line(exc: yaml.YAMLError) -> str:
    """One line for a PyYAML error: ``line L, column C: problem (context at line, column)``.

    PyYAML's own message spans four to eight lines (with the offending line and a caret).
    """
    mark = getattr(exc, "problem_mark", None)
    if isinstance(exc, yaml.MarkedYAMLError) and mark is not None:
        text = f"line {mark.line + 1}, column {mark.column + 1}: {exc.problem}"
        context_mark = exc.context_mark
        if exc.context and context_mark is not None:
            text += f" ({exc.context} at line {context_mark.line + 1}, column {context_mark.column + 1})"
        elif exc.context:
            text += f" ({exc.context})"
    elif isinstance(exc, yaml.reader.ReaderError):
        text = f"position {exc.position}: {exc.reason} (character {exc.character!r})"
    else:
        text = str(exc)
    return " ".join(text.split())


#: Nodes that YAML aliases may add to a document when expanded (a few anchors reused in
#: a config are fine; a "billion laughs" document expands to 10**9 nodes and is refused).
ALIAS_BUDGET = 10_000
_MERGE_TAG = "tag:yaml.org,2002:merge"


class _BoundedLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping.

    PyYAML keeps the last value of a duplicate key silently; YAML 1.2 requires the keys of
    a mapping to be unique. Merge keys (``<<: *base``) may still be overridden.
    """

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node)
                except TypeError:
                    continue  # unhashable: PyYAML reports it
                if first is not key_node:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"found duplicate key {key!r} (first at line {first.start_mark.line + 1})",
                        key_node.start_mark,
                    )
        return super().construct_mapping(node, deep=deep)


def _children(node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_aliases(root, budget: int) -> None:
    """Refuse a node graph whose aliases expand to more than ``budget`` extra nodes.

    PyYAML composes an alias as a second reference to the anchored node, so the document
    is small in memory; but every consumer that walks or copies it (validation, overrides,
    ``to_dict``) expands it. The expanded size is counted on the graph (each node once,
    iteratively: no recursion), and a cycle (a recursive alias) is refused too.
    """
    distinct: set[int] = set()
    todo = [root]
    while todo:
        node = todo.pop()
        if id(node) not in distinct:
            distinct.add(id(node))
            todo.extend(_children(node))
    limit = len(distinct) + budget
    sizes: dict[int, int] = {}
    active: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in _children(node))
            if sizes[key] > limit:
                mark = node.start_mark
                raise ConfigError(
                    "yaml",
                    f"the aliases of the node at line {mark.line + 1} expand it to "
                    f"{sizes[key]:.3g} nodes, more than the {budget} an alias may add "
                    "(a YAML alias bomb?); write the values out",
                )
            continue
        if key in sizes:
            continue
        if key in active:
            mark = node.start_mark
            raise ConfigError(
                "yaml", f"recursive alias at line {mark.line + 1} (a node that contains itself)"
            )
        active.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in sizes)


def safe_load_bounded(text: str, *, alias_budget: int = ALIAS_BUDGET):
    """``yaml.safe_load`` of ``text``, bounded: no duplicate key, no alias bomb, no deep nest.

    Parameters
    ----------
    text : str
        One YAML document.
    alias_budget : int
        Nodes the aliases may add when the document is expanded.

    Returns
    -------
    object
        What ``yaml.safe_load`` returns (``None`` for an empty document).

    Raises
    ------
    yaml.YAMLError
        For malformed YAML and for a duplicate key (with its line and column).
    ConfigError
        Naming ``yaml``, for aliases that expand beyond ``alias_budget`` nodes, a
        recursive alias, nesting too deep to compose, or a scalar Python cannot hold.
    """
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_aliases(node, alias_budget)
        return loader.construct_document(node)
    except RecursionError as exc:
        raise ConfigError("yaml", "nested too deeply to read") from exc
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError("yaml", f"a value cannot be read: {exc}") from exc
    finally:
        loader.dispose()


#: The documents :func:`read_yaml` parsed in this process, by their text (at most
#: :data:`PARSED_CACHE` of them): a file is read on every call, and parsed again only when
#: its text differs. The bench's evaluations build their envs from the same design,
#: schedule and synthesis files hundreds of times; parsing ``im_schedule.yaml`` alone
#: costs 49 ms, a copy of its parse well under 1 ms.
_PARSED: dict[str, Any] = {}
PARSED_CACHE = 64


def _parse(text: str):
    """:func:`safe_load_bounded` of ``text``, through :data:`_PARSED`: a fresh deep copy."""
    data = _PARSED.get(text)
    if data is None:
        data = safe_load_bounded(text)
        if len(_PARSED) >= PARSED_CACHE:
            _PARSED.clear()
        _PARSED[text] = data
    return copy.deepcopy(data)  # the caller's to change


def read_yaml(path: str | Path, field: str = "config") -> dict:
    """Read a YAML file that must hold a non-empty mapping; each failure is one line.

    Parameters
    ----------
    path : str or Path
        The file; decoded as UTF-8 and read with :func:`safe_load_bounded`
        (``yaml.safe_load``: no code is ever evaluated).
    field : str
        Field named by the errors.

    Returns
    -------
    dict
        The top-level mapping (``{}`` only when the file says so explicitly).

    Raises
    ------
    ConfigError
        Naming ``field``, if the file cannot be read, is not a regular file (a FIFO, a
        device) or holds more than :data:`MAX_CONFIG_BYTES` (both checked before a byte
        is read), is not UTF-8 text (a binary file), is not valid YAML (with line, column
        and problem), gives a key twice, has aliases that expand beyond
        :data:`ALIAS_BUDGET` nodes, is empty (or only comments), or does not hold a
        mapping.
    """
    path = Path(path)
    raw = read_regular_file(path, field=field, max_bytes=MAX_CONFIG_BYTES)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            field,
            f"{path} is not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start}); expected a YAML file",
        ) from exc
    try:
        data = _parse(text)
    except yaml.YAMLError as exc:
        raise ConfigError(field, f"{path} is not valid YAML: {yaml_error_line(exc)}") from exc
    except ConfigError as exc:
        raise ConfigError(field, f"{path}: {exc.message}") from exc
    if data is None:
        raise ConfigError(field, f"{path} is empty; write the keys to set (or {{}} for defaults)")
    if not isinstance(data, Mapping):
        raise ConfigError(field, f"{path} must hold a mapping at top level")
    return dict(data)


def load_yaml(path: str | Path, cls: type[T], overrides: Sequence[str] = ()) -> T:
    """Load a YAML file into the dataclass ``cls``.

    Parameters
    ----------
    path : str or Path
        YAML file, read by :func:`read_yaml`.
    cls : type
        Target dataclass.
    overrides : sequence of str
        ``"dotted.key=value"`` strings applied before validation (see :func:`apply_overrides`).

    Raises
    ------
    ConfigError
        If the file is missing, not UTF-8, malformed or empty, a key is unknown, or a value
        is invalid.
    """
    data = apply_overrides(read_yaml(path), overrides)
    return from_dict(cls, data)


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``"a.b=value"`` into ``(["a", "b"], value)``; the value is parsed as YAML."""
    if "=" not in text:
        raise ConfigError("--set", f"expected key=value, got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", f"empty key in {text!r}")
    shown = raw if len(raw) <= 60 else raw[:57] + "..."
    try:
        value = safe_load_bounded(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(key, f"cannot parse value {shown!r}: {yaml_error_line(exc)}") from exc
    except ConfigError as exc:
        raise ConfigError(key, f"cannot parse value {shown!r}: {exc.message}") from exc
    return key.split("."), value


def apply_overrides(data: dict, overrides: Sequence[str]) -> dict:
    """Return a copy of ``data`` with each ``"dotted.key=value"`` override set.

    Each override is parsed by :func:`parse_override` and set by :func:`set_dotted`, in
    order, so ``--set plant.K_N=1.2`` and ``--set 'plant={K_N: 1.2}'`` both change only
    ``K_N`` of the ``plant`` section.
    """
    out = _deep_copy(data)
    for text in overrides:
        parts, value = parse_override(text)
        set_dotted(out, ".".join(parts), value)
    return out


def set_dotted(data: dict, key: str, value, *, field: str = "key") -> None:
    """Set the dotted ``key`` of a nested dict in place: the one dotted-key setter of dob-env.

    ``set_dotted(d, "plant.K_N", 1.2)`` and ``set_dotted(d, "plant", {"K_N": 1.2})`` both
    change only ``K_N`` of the ``plant`` section: a mapping is merged into an existing
    section (and copied, never stored by reference). A missing or null section on the way
    is created; unknown keys are left for :func:`from_dict` to reject, naming them. A
    numeric part indexes a list: ``"exo.modes.1.omega"`` sets the second mode's
    ``omega``, and the index one past the end appends an entry.

    Parameters
    ----------
    data : dict
        Nested mapping, changed in place.
    key : str
        Dotted name, e.g. ``"sensor.delay_steps"``.
    value
        The value; a mapping is merged key by key.
    field : str
        Field named by the error for a key that is not a dotted name.

    Raises
    ------
    ConfigError
        Naming ``field`` if ``key`` is not a dotted name, or naming ``key`` if it crosses a
        value that is not a section.

    Notes
    -----
    Used by :func:`apply_overrides` (``--set``), :meth:`dob_env.sim.scenarios.Scenario.with_overrides`
    (the envs' reset options and ``set``), and the scenario distributions of
    :mod:`dob_env.sim.randomization`.
    """
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise ConfigError(field, f"keys must be dotted names, got {key!r}")
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = _list_item(node, part, ".".join(parts[: depth + 1]), key)
            continue
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict | list):
            raise ConfigError(key, f"{part!r} is not a section")
        node = child
    if isinstance(node, list):
        index = _list_index(node, parts[-1], key)
        if index == len(node):
            node.append({} if isinstance(value, Mapping) else None)
        if isinstance(value, Mapping) and isinstance(node[index], dict):
            for sub_key, sub in value.items():
                _merge(node[index], str(sub_key), sub)
        else:
            node[index] = _deep_copy(value)
        return
    _merge(node, parts[-1], value)


def _list_index(items: list, part: str, key: str) -> int:
    """The index ``part`` names in ``items``: 0 .. len (len appends), or a ConfigError."""
    if not part.isdigit():
        raise ConfigError(key, f"{part!r} is not an index of a list of {len(items)} entries")
    index = int(part)
    if index > len(items):
        raise ConfigError(
            key,
            f"index {index} is out of range: the list has {len(items)} entries "
            f"(indices 0..{len(items) - 1}, or {len(items)} to append one)",
        )
    return index


def _list_item(items: list, part: str, path: str, key: str) -> dict:
    """The mapping at index ``part`` of ``items`` (a new one when appending)."""
    index = _list_index(items, part, key)
    if index == len(items):
        items.append({})
    if items[index] is None:
        items[index] = {}
    if not isinstance(items[index], dict):
        raise ConfigError(key, f"{path!r} is not a section")
    return items[index]


def _merge(node: dict, key: str, value) -> None:
    """``node[key] = value``, merging a mapping into the section ``node[key]`` (a copy)."""
    if isinstance(value, Mapping):
        if not isinstance(node.get(key), dict):
            node[key] = {}
        for sub_key, sub in value.items():
            _merge(node[key], str(sub_key), sub)
    else:
        node[key] = _deep_copy(value)


def _deep_copy(data):
    if isinstance(data, Mapping):
        return {k: _deep_copy(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_deep_copy(v) for v in data]
    return data


def from_dict(cls: type[T], data: Any, section: str = "") -> T:
    """Build dataclass ``cls`` from a mapping, recursively, rejecting unknown keys.

    Field types supported: ``float``, ``int``, ``bool``, ``str``, nested dataclasses,
    ``X | None``, ``tuple[X, ...]``/``list[X]``, ``Literal[...]`` and ``dict``.
    A ``float`` field also takes a string holding a decimal literal, because PyYAML
    (YAML 1.1) reads exponents without a dot, such as ``1e-3``, as strings. Booleans are
    never numbers, and NaN, infinities and overflowing integers raise
    :class:`~dob_env.errors.NonFiniteError`.
    Dataclass ``__post_init__`` validators then run as usual; an error they raise under
    the class's own name (``chirp.f0_hz``) or a bare field name is renamed to its place
    ``section`` (``disturbance.chirp.f0_hz``, :func:`~dob_env.errors.relocate`).
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(section or cls.__name__, f"expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            name = f"{section}.{key}" if section else str(key)
            raise ConfigError(name, f"unknown key; allowed keys are {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints[name], value, f"{section}.{name}" if section else name)
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(section or cls.__name__, str(exc)) from exc
    except DobEnvError as exc:
        # a nested section names its errors after itself (``chirp.f0_hz``) or bare: give
        # them their full place (``disturbance.chirp.f0_hz``)
        moved = relocate(exc, section, fields=fields)
        if moved is None:
            raise
        raise moved from exc


def _convert(tp, value, name: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        errors = []
        for a in non_none:
            try:
                return _convert(a, value, name)
            except ConfigError as exc:
                errors.append(exc)
        raise errors[0]
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(name, f"must be one of {list(args)}, got {short_repr(value)}")
        return value
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, name)
    if origin in (tuple, list, Sequence, typing.Sequence) or tp in (tuple, list):
        if isinstance(value, Mapping) and value and all(str(k).isdigit() for k in value):
            raise ConfigError(
                name,
                f"expected a list; entries {short_repr(sorted(value))} were set by index, "
                "but there is no list here to index (give the whole list)",
            )
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise ConfigError(name, f"expected a list, got {short_repr(value)}")
        item = args[0] if args else Any
        if origin is tuple and len(args) >= 2 and args[1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(name, f"expected {len(args)} entries, got {len(value)}")
            return tuple(
                _convert(a, v, f"{name}[{i}]")
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            )
        conv = [_convert(item, v, f"{name}[{i}]") for i, v in enumerate(value)]
        return tuple(conv) if origin is not list else conv
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 (PyYAML) reads exponent literals without a dot, such as ``1e-3``,
            # as strings; accept a string only when it is a plain decimal literal.
            if not _FLOAT_LITERAL.fullmatch(value.strip()):
                raise ConfigError(name, f"expected a number, got {short_repr(value)}")
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(name, f"expected a number, got {short_repr(value)}")
        try:
            out = float(value)
        except OverflowError as exc:
            raise NonFiniteError(name, f"must be finite, got {short_repr(value)}") from exc
        if not math.isfinite(out):
            raise NonFiniteError(name, f"must be finite, got {short_repr(value)}")
        return out
    if tp is int:
        return check_int(name, value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(name, f"expected true or false, got {short_repr(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(name, f"expected a string, got {short_repr(value)}")
        return value
    if tp is dict or origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(name, f"expected a mapping, got {short_repr(value)}")
        return dict(value)
    return value


def to_dict(obj) -> dict:
    """Inverse of :func:`from_dict`: a plain, YAML/JSON-ready dict."""

    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v) if f.init}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        return v

    return conv(obj)
