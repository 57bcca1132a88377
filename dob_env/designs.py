"""Stored observer-gain designs: YAML files holding ``L`` and the realization it is in."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from dob_env.config import read_yaml
from dob_env.errors import ConfigError, check_finite
from dob_env.files import write_error, write_text_atomic
from dob_env.model.observer import REALIZATION
from dob_env.plain import to_plain
from dob_env.resources import config_names, configs_root, resolve_config

if TYPE_CHECKING:
    from dob_env.model.observer import AugmentedSystem

__all__ = [
    "CONFIG_DIR",
    "CONTROLLER_NAMES",
    "DEFAULT_CONTROLLER",
    "DESIGN_DIR",
    "L0_POLES",
    "MAX_GAIN",
    "NLP_HINT",
    "SCHEDULE_KIND",
    "is_schedule",
    "load_design",
    "resolve_controller",
    "save_design",
]

#: The shipped ``configs/`` directory (see :func:`dob_env.resources.configs_root`).
CONFIG_DIR = configs_root()
#: Where named designs (``paper``, ``nlp``, ...) live.
DESIGN_DIR = CONFIG_DIR / "designs"
#: Observer poles of the paper's pole-placement gain L0 (§5); an input of the paper.
L0_POLES = (-8.0, -12.0, -18.0, -24.0, -34.0)
#: Named controllers of ``dob simulate --controller`` (besides a design file path).
CONTROLLER_NAMES = ("none", "l0", "paper", "nlp", "nlp_implementable", "nlp_robust")
#: Default observer gain of the residual env and the classical agents: our NLP design with
#: the implementability bound on the observer poles' magnitude ``|λ|``.
DEFAULT_CONTROLLER = "nlp_robust"
#: How to produce ``configs/designs/nlp.yaml`` when it is missing.
NLP_HINT = "dob synth --config configs/synthesis/paper.yaml --save configs/designs/nlp.yaml"
#: Largest magnitude of an entry of a stored gain ``L``. The synthesis caps every observer
#: pole at 2π·1 kHz (``solver.pole_cap``); with all poles there, the gains of the shipped
#: problems (5 and 7 states) have entries up to 2e11 (``configs/designs/nlp.yaml``, which
#: stops at that cap, 9.2e10). 1e15 refuses none of them with a margin of 5000 and catches
#: a damaged file (an entry of 1e60 already overflows the simulator's discretization).
MAX_GAIN = 1e15
#: Keys a design file may hold.
_ALLOWED_KEYS = frozenset({"L", "realization", "source", "problem", "metrics", "notes"})


#: The ``kind`` of a gain-schedule file in ``configs/designs/`` (:mod:`dob_env.synthesis.schedule`).
SCHEDULE_KIND = "reference_schedule"


def is_schedule(name_or_path) -> bool:
    """Whether ``name_or_path`` names a gain-schedule file (``kind: reference_schedule``).

    Reads the file's first 4 kB only, so that listing agents stays cheap.
    """
    try:
        path = resolve_config("designs", name_or_path, field="controller")
    except ConfigError:
        return False
    try:
        with open(path, encoding="utf-8") as fh:
            head = fh.read(4096)
    except (OSError, UnicodeDecodeError):
        return False
    return f"kind: {SCHEDULE_KIND}" in head


def load_design(name_or_path: str | Path) -> np.ndarray:
    """Load an observer gain ``L`` from a design file.

    Parameters
    ----------
    name_or_path : str or Path
        A name (``"paper"``, ``"nlp"``, ...) of a file in ``configs/designs/``, or a path.

    Returns
    -------
    ndarray
        ``L`` in the ``tf2ss`` realization.

    Notes
    -----
    The file is a YAML mapping with ``L`` (list of floats), ``realization`` (must be
    ``tf2ss``) and optional free-form ``source``, ``problem`` and ``metrics`` entries.
    """
    path = resolve_config("designs", name_or_path, field="design")
    data = read_yaml(path, "design")
    if data.get("kind") == SCHEDULE_KIND:
        raise ConfigError(
            "design",
            f"{path.name} is a gain schedule over the reference frequency (kind: "
            f"{SCHEDULE_KIND}), not one observer gain",
        )
    for key in data:
        if key not in _ALLOWED_KEYS:
            raise ConfigError(
                f"design.{key}", f"unknown key; allowed keys are {sorted(_ALLOWED_KEYS)}"
            )
    if data.get("realization") != REALIZATION:
        raise ConfigError(
            "design.realization", f"must be {REALIZATION!r}, got {data.get('realization')!r}"
        )
    if "L" not in data:
        raise ConfigError("design.L", f"missing in {path}")
    L = check_finite("design.L", data["L"]).ravel()
    too_big = np.flatnonzero(np.abs(L) > MAX_GAIN)
    if too_big.size:
        i = int(too_big[0])
        raise ConfigError(
            f"design.L[{i}]",
            f"{L[i]:.6g} exceeds the bound {MAX_GAIN:.0e} on a gain entry (the synthesis gives "
            "at most ~2e11, every pole at its 2 pi * 1 kHz safeguard): a damaged design file?",
        )
    return L


def save_design(path: str | Path, L, *, overwrite: bool = True, **extra: Any) -> Path:
    """Write ``L`` (``tf2ss`` realization) and free-form ``extra`` entries to a design file.

    Parameters
    ----------
    path : str or Path
        Target YAML file (parent directories are created).
    L : array_like
        Observer gain in the ``tf2ss`` realization.
    overwrite : bool
        Whether an existing file may be replaced (``False``: an exclusive create).
    **extra
        ``source``, ``problem``, ``metrics`` or ``notes``: the optional entries that
        :func:`load_design` accepts. NumPy scalars and arrays are stored as plain numbers
        and lists.

    Raises
    ------
    ConfigError
        If an ``extra`` key is one :func:`load_design` would reject (including ``L`` and
        ``realization``), a value cannot be written as YAML, or ``path`` exists and
        ``overwrite`` is False.
    """
    L = check_finite("L", L).ravel()
    for key in extra:
        if key not in _ALLOWED_KEYS - {"L", "realization"}:
            raise ConfigError(
                f"design.{key}",
                f"cannot be saved; allowed extra keys are "
                f"{sorted(_ALLOWED_KEYS - {'L', 'realization'})}",
            )
    data = {"L": [float(x) for x in L], "realization": REALIZATION}
    data.update({key: to_plain(value) for key, value in extra.items()})
    try:
        text = yaml.safe_dump(data, sort_keys=False)
    except yaml.YAMLError as exc:
        raise ConfigError("design", f"cannot write as YAML: {exc}") from exc
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise write_error("design", path, exc) from exc
    return write_text_atomic(path, text, field="design", exclusive=not overwrite)


def resolve_controller(name_or_path: str | Path, aug: AugmentedSystem) -> np.ndarray | None:
    """Observer gain selected by name or design file (``dob simulate --controller``, the envs).

    Parameters
    ----------
    name_or_path : str or Path
        ``"none"`` (no DOB), ``"l0"`` (pole placement at :data:`L0_POLES`), ``"paper"``
        (the L printed in §5.1), ``"nlp"`` (our synthesis, ``configs/designs/nlp.yaml``),
        any other of :data:`CONTROLLER_NAMES` (case-insensitive), the name of another
        shipped design in ``configs/designs/``, or the path of a design file.
    aug : AugmentedSystem
        The augmented system the gain is for (sets the expected length).

    Returns
    -------
    ndarray or None
        ``L`` in the ``tf2ss`` realization, or ``None`` for ``"none"``.

    Raises
    ------
    ConfigError
        If the design is missing (for ``nlp``: with the command that creates it), unknown,
        or has the wrong length.
    """
    name = str(name_or_path)
    key = name.lower()
    if key == "none":
        return None
    if key == "l0":
        return aug.place(L0_POLES)
    if key in CONTROLLER_NAMES:
        name = key
    try:
        path = resolve_config("designs", name, field="controller")
    except ConfigError as exc:
        if key in ("nlp", "nlp_implementable", "nlp_robust"):
            raise ConfigError(
                "controller",
                f"design {key!r} not found ({exc.message}); create it with "
                f"`make designs` (e.g. `{NLP_HINT}`)",
            ) from exc
        raise ConfigError(
            "controller",
            f"expected one of {list(CONTROLLER_NAMES)}, a shipped design "
            f"{config_names('designs')} or a design file, got {name!r}",
        ) from exc
    return aug.check_gain(load_design(path), field="controller")
