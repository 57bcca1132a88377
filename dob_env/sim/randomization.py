"""Scenario distributions: a base scenario plus ranges over its keys, sampled with a Generator.

A distribution file (``configs/scenarios/train.yaml``, ``test.yaml``) reads::

    base: case2                 # scenario name or path
    uniform:                    # dotted scenario key: [low, high]
      plant.K_N: [0.25, 1.75]
    log_uniform:                # dotted key: [low, high], sampled uniformly in log
      sensor.noise_std: [1.0e-4, 1.0e-3]
    choice:                     # dotted key: list of values
      backlash.enabled: [true, false]
    integer:                    # dotted key: [low, high] inclusive
      sensor.delay_steps: [0, 2]
    backlash_width: [0.0, 0.4]          # optional: dead band Δ1 - Δ2
    backlash_asymmetry: [-0.3, 0.3]     # optional: (Δ1 + Δ2)/(Δ1 - Δ2)

Dotted keys may index lists: ``reference.steps.values.1`` or
``reference.multisine.lines.0.freq_hz``. A *mixture* of signal families replaces ``base``
and the ranges by a list of distributions, each drawn with its weight::

    families:
      - {distribution: train, weight: 2}
      - {distribution: family_steps, weight: 1}

Every sample is built through :func:`dob_env.config.from_dict`, so it is validated exactly
like a scenario file, and every random number comes from the generator passed in (an env's
``self.np_random``). A distribution is checked when it is built, so that a bad range fails
at load rather than at some later reset: each range at its ends, and the ranges together
at their corners (every pair, and one section's ranges all at once), which finds ranges
valid at their ends that cross inside, such as two step times.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dob_env.config import from_dict, read_yaml, set_dotted, to_dict
from dob_env.errors import ConfigError, DobEnvError, check_finite, relocate
from dob_env.resources import resolve_config
from dob_env.sim.scenarios import Scenario, load_scenario

__all__ = ["ScenarioDistribution", "load_distribution", "load_scenario_or_distribution"]


_INIT_FIELDS: dict[type, tuple[str, ...]] = {}


#: Dotted keys of the draws split once: ``key -> parts``, or ``None`` where a part is a
#: list index (those go through :func:`~dob_env.config.set_dotted`).
_PARTS: dict[str, tuple[str, ...] | None] = {}


def _put(changes: dict, key: str, value) -> None:
    """``set_dotted(changes, key, value)`` for a draw: the same nested dict, built faster.

    A scalar at a key of section names is set through :meth:`dict.setdefault` (what
    :func:`set_dotted` does for such a key into a dict of dicts); list indices and
    mapping values take :func:`set_dotted` itself.
    """
    parts = _PARTS.get(key, ())
    if parts == ():
        split = tuple(key.split("."))
        parts = _PARTS[key] = None if any(p.isdigit() for p in split) else split
    if parts is None or isinstance(value, dict | list):
        set_dotted(changes, key, value)
        return
    node = changes
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:  # a missing section is created, as set_dotted does
            child = node[part] = {}
        elif not isinstance(child, dict):
            set_dotted(changes, key, value)  # its error, naming the key
            return
        node = child
    node[parts[-1]] = value


def _replace(obj, changes: dict, prefix: str):
    """``dataclasses.replace`` applied recursively; validators of changed sections re-run.

    Builds each changed section with its constructor (what ``dataclasses.replace`` does),
    with the field names looked up once per class.
    """
    cls = type(obj)
    names = _INIT_FIELDS.get(cls)
    if names is None:
        names = _INIT_FIELDS[cls] = tuple(f.name for f in dataclasses.fields(cls) if f.init)
    kwargs = {}
    for key, value in changes.items():
        if key not in names:
            raise ConfigError(f"{prefix}{key}", f"unknown key; allowed keys are {sorted(names)}")
        current = getattr(obj, key)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            kwargs[key] = _replace(current, value, f"{prefix}{key}.")
        elif isinstance(value, dict) and isinstance(current, tuple | list):
            kwargs[key] = _replace_items(current, value, f"{prefix}{key}.")
        else:
            if current is None and isinstance(value, dict):
                _refuse_index_into_missing(value, f"{prefix}{key}")
            kwargs[key] = value
    for name in names:
        if name not in kwargs:
            kwargs[name] = getattr(obj, name)
    try:
        return cls(**kwargs)
    except DobEnvError as exc:
        moved = relocate(exc, prefix[:-1], fields=names)  # "disturbance.chirp." -> its place
        if moved is None:
            raise
        raise moved from exc


def _refuse_index_into_missing(value: dict, section: str, path: str = "") -> None:
    """Raise if ``value`` (changes to a section the base lacks) indexes into a list."""
    for key, sub in value.items():
        here = f"{path}.{key}" if path else str(key)
        if str(key).isdigit():
            parent = f"{section}.{path}" if path else section
            raise ConfigError(
                f"{section}.{here}",
                f"indexes {parent}, but the base scenario has no {section}; give it one in "
                "the distribution's overrides",
            )
        if isinstance(sub, dict):
            _refuse_index_into_missing(sub, section, here)


def _replace_items(items, changes: dict, prefix: str) -> tuple:
    """``items`` with the entries named by index in ``changes`` replaced (recursively)."""
    out = list(items)
    for key, value in changes.items():
        if not str(key).isdigit() or int(key) >= len(out):
            raise ConfigError(f"{prefix}{key}", f"is not an index of a list of {len(out)} entries")
        i = int(key)
        if isinstance(value, dict) and dataclasses.is_dataclass(out[i]):
            out[i] = _replace(out[i], value, f"{prefix}{key}.")
        else:
            out[i] = value
    return tuple(out)


#: Largest number of corners of one section's ranges checked together at load.
MAX_SECTION_CORNERS = 512
#: Sections whose ranges are checked together: the backlash slopes and the drift follow
#: the plant's slope.
_SECTION_GROUPS = {"drift": "plant", "backlash": "plant"}
#: Distributions whose corners passed (checked once per process; bounded).
_CHECKED: set = set()
_MAX_CHECKED = 256


@dataclass(frozen=True)
class _Axis:
    """One randomized quantity of a distribution, for the corner checks."""

    name: str  # as the errors name it: ``uniform.plant.K_N``, ``backlash_width``
    group: str  # the section checked together
    values: list  # (what, ((dotted key, value), ...)) at each corner
    middle: tuple  # ((dotted key, value), ...) inside the range


def _section(key: str) -> str:
    """The section of a dotted key whose ranges are checked together.

    The key's path up to its first list index or its last part
    (``reference.steps.times.0`` -> ``reference.steps``), with ``drift`` and ``backlash``
    joined to ``plant``.
    """
    parts = key.split(".")
    head = []
    for part in parts[:-1]:
        if part.isdigit():
            break
        head.append(part)
    top = head[0] if head else ""
    if top in _SECTION_GROUPS:
        return _SECTION_GROUPS[top]
    return ".".join(head)


def _pairs(section: str, data) -> tuple[tuple[str, float, float], ...]:
    if data is None:
        return ()
    if not isinstance(data, Mapping):
        raise ConfigError(section, "expected a mapping of dotted keys to [low, high]")
    out = []
    for key, rng in data.items():
        name = f"{section}.{key}"
        if not isinstance(rng, Sequence) or isinstance(rng, str) or len(rng) != 2:
            raise ConfigError(name, f"expected [low, high], got {rng!r}")
        lo, hi = (float(v) for v in check_finite(name, rng))
        if lo > hi:
            raise ConfigError(name, f"low {lo} > high {hi}")
        out.append((str(key), lo, hi))
    return tuple(out)


@dataclass(frozen=True)
class ScenarioDistribution:
    """A randomized family of scenarios (see the module docstring for the file format).

    Parameters
    ----------
    base : Scenario
        Values of every key that is not randomized.
    uniform, log_uniform, integer : tuple of (key, low, high)
        Ranges over dotted scenario keys.
    choice : tuple of (key, values)
        Discrete choices over dotted scenario keys.
    backlash_width, backlash_asymmetry : (float, float) or None
        Ranges of the dead-band width :math:`\\Delta_1 - \\Delta_2 \\ge 0` and asymmetry
        :math:`(\\Delta_1 + \\Delta_2)/(\\Delta_1 - \\Delta_2) \\in [-1, 1]`.
    name : str
        Label (the file stem).
    families : tuple of (float, ScenarioDistribution)
        A mixture: each draw first picks a family with probability proportional to its
        weight (one ``rng.random()``), then draws from it; ``base`` is then the first
        family's base and the ranges are empty. Each draw keeps its family's duration
        (:attr:`durations`).

    Notes
    -----
    The sensor's datasheet latency, ``sensor.nominal_delay_steps``, is the base scenario's
    ``delay_steps`` unless the file gives it: every draw keeps it whatever ``delay_steps``
    it draws, so a controller that reads it never learns the draw's true delay.
    """

    base: Scenario
    uniform: tuple[tuple[str, float, float], ...] = ()
    log_uniform: tuple[tuple[str, float, float], ...] = ()
    integer: tuple[tuple[str, float, float], ...] = ()
    choice: tuple[tuple[str, tuple], ...] = ()
    backlash_width: tuple[float, float] | None = None
    backlash_asymmetry: tuple[float, float] | None = None
    name: str = field(default="")
    families: tuple[tuple[float, ScenarioDistribution], ...] = ()

    def __post_init__(self) -> None:
        if self.families:
            weights = [w for w, _ in self.families]
            if any(not (w > 0 and math.isfinite(w)) for w in weights):
                raise ConfigError("families", f"weights must be > 0, got {weights}")
            for _, fam in self.families:
                if not isinstance(fam, ScenarioDistribution):
                    raise ConfigError("families", "each family must be a distribution")
            if self.uniform or self.log_uniform or self.integer or self.choice:
                raise ConfigError("families", "a mixture has no ranges of its own")
            return
        sensor = self.base.sensor
        if sensor.nominal_delay_steps is None:
            # the datasheet latency is the base's: a draw of delay_steps leaves it alone
            nominal = dataclasses.replace(sensor, nominal_delay_steps=sensor.delay_steps)
            object.__setattr__(self, "base", dataclasses.replace(self.base, sensor=nominal))
        for key, lo, _ in self.log_uniform:
            if lo <= 0:
                raise ConfigError(f"log_uniform.{key}", f"low must be > 0, got {lo}")
        if self.backlash_width is not None and self.backlash_width[0] < 0:
            raise ConfigError("backlash_width", "must be >= 0")
        if self.backlash_asymmetry is not None and (
            self.backlash_asymmetry[0] < -1 or self.backlash_asymmetry[1] > 1
        ):
            raise ConfigError("backlash_asymmetry", "must lie within [-1, 1]")
        # Validate every key at both ends of its range (a bad range fails at load, not at
        # some later reset): each key alone at each end, then all keys at their low ends
        # and all at their high ends together; then the ranges together at their corners
        # (_check_corners), once per process for a distribution.
        try:
            key = hash(self)
        except TypeError:  # a choice of mappings or lists: checked every time
            key = None
        if key is not None and self in _CHECKED:
            return
        self._check_ends()
        self._check_corners()
        if key is not None:
            if len(_CHECKED) >= _MAX_CHECKED:
                _CHECKED.clear()
            _CHECKED.add(self)

    def _check_ends(self) -> None:
        """Build the scenario at both ends of every range; raise naming the range."""
        lows: dict = {}
        highs: dict = {}
        ends: list[tuple[str, str, dict]] = []
        for section, ranges in (
            ("uniform", self.uniform),
            ("log_uniform", self.log_uniform),
            ("integer", self.integer),
        ):
            conv = int if section == "integer" else float
            for key, lo, hi in ranges:
                for end, value, joint in (("low", lo, lows), ("high", hi, highs)):
                    changes: dict = {}
                    set_dotted(changes, key, conv(value), field=f"{section}.{key}")
                    set_dotted(joint, key, conv(value))
                    ends.append((f"{section}.{key}", f"the {end} end {value!r}", changes))
        for key, values in self.choice:
            for value in values:
                changes = {}
                set_dotted(changes, key, value, field=f"choice.{key}")
                ends.append((f"choice.{key}", f"the value {value!r}", changes))
        if self.backlash_width is not None:
            asyms = self.backlash_asymmetry or (0.0, 0.0)
            for width in self.backlash_width:
                for asym in asyms:
                    center = 0.5 * width * asym
                    changes = {}
                    set_dotted(changes, "backlash.delta1", float(center + 0.5 * width))
                    set_dotted(changes, "backlash.delta2", float(center - 0.5 * width))
                    ends.append(
                        ("backlash_width", f"width {width!r} at asymmetry {asym!r}", changes)
                    )
        if lows:
            ends.append(("distribution", "every range at its low end", lows))
            ends.append(("distribution", "every range at its high end", highs))
        for name, what, changes in ends:
            try:
                _replace(self.base, changes, "")
            except DobEnvError as exc:
                raise type(exc)(name, f"{what} gives an invalid scenario ({exc})") from exc

    def _axes(self) -> list[_Axis]:
        """Every randomized quantity with the values its corners take, and its middle."""
        axes = []
        for section, ranges in (
            ("uniform", self.uniform),
            ("log_uniform", self.log_uniform),
            ("integer", self.integer),
        ):
            for key, lo, hi in ranges:
                if section == "integer":
                    ends, mid = (int(lo), int(hi)), round(0.5 * (lo + hi))
                elif section == "log_uniform":
                    ends, mid = (lo, hi), math.sqrt(lo * hi)
                else:
                    ends, mid = (lo, hi), 0.5 * (lo + hi)
                values = [
                    (f"its low end {ends[0]!r}", ((key, ends[0]),)),
                    (f"its high end {ends[1]!r}", ((key, ends[1]),)),
                ]
                axes.append(_Axis(f"{section}.{key}", _section(key), values, ((key, mid),)))
        for key, options in self.choice:
            values = [(f"the value {v!r}", ((key, v),)) for v in options]
            axes.append(_Axis(f"choice.{key}", _section(key), values, values[0][1]))
        if self.backlash_width is not None:
            asyms = self.backlash_asymmetry or (0.0, 0.0)

            def deltas(width: float, asym: float) -> tuple:
                center = 0.5 * width * asym
                return (
                    ("backlash.delta1", float(center + 0.5 * width)),
                    ("backlash.delta2", float(center - 0.5 * width)),
                )

            values = [
                (f"width {w!r} at asymmetry {a!r}", deltas(w, a))
                for w in self.backlash_width
                for a in dict.fromkeys(asyms)
            ]
            mid = deltas(0.5 * sum(self.backlash_width), 0.5 * sum(asyms))
            axes.append(_Axis("backlash_width", "plant", values, mid))
        return axes

    def _check_corners(self) -> None:
        """Build the scenario at the corners of the ranges taken together; raise naming one.

        A draw holds every range somewhere inside it at once, and two ranges valid at
        their ends may still meet inside (the times of two steps whose ranges cross, a
        slope range and a drift amplitude whose difference crosses zero). Checked: every
        pair of randomized quantities at every combination of their end values (the
        others at their middles), and every corner of the quantities of one section
        together (``reference.steps``, ``plant`` with ``drift`` and ``backlash``, whose
        slopes follow ``plant.K_N``) up to :data:`MAX_SECTION_CORNERS` corners. Exact for
        conditions that involve two ranges or one section's ranges and are monotone or
        convex in each of them, such as an order or a difference of two values.
        """
        axes = self._axes()
        if len(axes) < 2:
            return
        middle = [a.middle for a in axes]

        def build(picks: dict[int, tuple[str, tuple]]) -> None:
            changes: dict = {}
            for i, axis in enumerate(axes):
                for key, value in picks[i][1] if i in picks else middle[i]:
                    set_dotted(changes, key, value, field=axis.name)
            try:
                _replace(self.base, changes, "")
            except DobEnvError as exc:
                first = min(picks)
                what = picks[first][0]
                others = ", ".join(f"{axes[i].name} at {picks[i][0]}" for i in sorted(picks)[1:])
                raise type(exc)(
                    axes[first].name,
                    f"{what} with {others} gives an invalid scenario ({exc}): the ranges are "
                    "valid at their ends but not together, so some draws would fail",
                ) from exc

        for i, j in itertools.combinations(range(len(axes)), 2):
            for vi in axes[i].values:
                for vj in axes[j].values:
                    build({i: vi, j: vj})
        groups: dict[str, list[int]] = {}
        for i, axis in enumerate(axes):
            groups.setdefault(axis.group, []).append(i)
        for members in groups.values():
            count = math.prod(len(axes[i].values) for i in members)
            if len(members) < 3 or count > MAX_SECTION_CORNERS:
                continue
            for combo in itertools.product(*(axes[i].values for i in members)):
                build(dict(zip(members, combo, strict=True)))

    def sample(self, rng: np.random.Generator) -> Scenario:
        """Draw one scenario, using only ``rng``.

        The draws happen in a fixed order (uniform, log-uniform, integer, choice, backlash
        width, asymmetry), so the same generator state gives the same scenario. A mixture
        draws its family first.
        """
        if self.families:
            return self.family(rng).sample(rng)
        changes: dict = {}
        for key, lo, hi in self.uniform:
            _put(changes, key, float(rng.uniform(lo, hi)))
        for key, lo, hi in self.log_uniform:
            _put(changes, key, math.exp(rng.uniform(math.log(lo), math.log(hi))))
        for key, lo, hi in self.integer:
            _put(changes, key, int(rng.integers(int(lo), int(hi) + 1)))
        for key, values in self.choice:
            _put(changes, key, values[int(rng.integers(len(values)))])
        if self.backlash_width is not None:
            width = rng.uniform(*self.backlash_width)
            asym = rng.uniform(*self.backlash_asymmetry) if self.backlash_asymmetry else 0.0
            center = 0.5 * width * asym
            _put(changes, "backlash.delta1", float(center + 0.5 * width))
            _put(changes, "backlash.delta2", float(center - 0.5 * width))
        return _replace(self.base, changes, "")

    def family(self, rng: np.random.Generator) -> ScenarioDistribution:
        """The family of the next draw of a mixture (one ``rng.random()``)."""
        w = np.array([w for w, _ in self.families])
        u = float(rng.random()) * float(w.sum())
        k = int(np.searchsorted(np.cumsum(w), u, side="right"))
        return self.families[min(k, len(self.families) - 1)][1]

    @property
    def durations(self) -> tuple[float, float]:
        """``(shortest, longest)`` duration [s] a draw can have.

        Each draw keeps its own duration: its family's base, or the value a range or
        choice over ``duration`` gives it. The evaluator runs every episode for its own
        duration; the shortest bounds the settled window, the longest the recording.
        """
        if self.families:
            spans = [f.durations for f in self.members]
            return min(lo for lo, _ in spans), max(hi for _, hi in spans)
        values = [self.base.duration]
        for ranges in (self.uniform, self.log_uniform, self.integer):
            values += [v for key, lo, hi in ranges if key == "duration" for v in (lo, hi)]
        for key, options in self.choice:
            if key == "duration":
                values += [float(v) for v in options]
        return float(min(values)), float(max(values))

    @property
    def members(self) -> tuple[ScenarioDistribution, ...]:
        """The families of a mixture (itself otherwise)."""
        return tuple(f for _, f in self.families) if self.families else (self,)


def _load_mixture(data: dict, path: Path) -> ScenarioDistribution:
    fams = data["families"]
    if not isinstance(fams, Sequence) or isinstance(fams, str) or not fams:
        raise ConfigError("distribution.families", "expected a non-empty list")
    out = []
    for i, item in enumerate(fams):
        name = f"distribution.families[{i}]"
        if not isinstance(item, Mapping) or set(item) - {"distribution", "weight"}:
            raise ConfigError(name, "expected {distribution: NAME, weight: W}")
        if "distribution" not in item:
            raise ConfigError(f"{name}.distribution", "missing")
        weight = item.get("weight", 1.0)
        if isinstance(weight, bool) or not isinstance(weight, int | float) or not weight > 0:
            raise ConfigError(f"{name}.weight", f"expected a number > 0, got {weight!r}")
        target = resolve_config("scenarios", item["distribution"], field=f"{name}.distribution")
        if target.resolve() == path.resolve():
            raise ConfigError(f"{name}.distribution", "a mixture cannot contain itself")
        fam = load_distribution(target)
        if fam.families:
            raise ConfigError(f"{name}.distribution", "nested mixtures are not supported")
        out.append((float(weight), fam))
    return ScenarioDistribution(base=out[0][1].base, name=path.stem, families=tuple(out))


def load_distribution(name_or_path: str | Path) -> ScenarioDistribution:
    """Load a distribution file (a path, or a name in ``configs/scenarios/``).

    Raises
    ------
    ConfigError
        On a missing file, an unknown key, a bad range, or a range that produces an invalid
        scenario.
    """
    path = resolve_config("scenarios", name_or_path, field="distribution")
    return _distribution_of(read_yaml(path, "distribution"), path)


def _distribution_of(data: dict, path: Path) -> ScenarioDistribution:
    """The distribution of the file ``path`` whose mapping ``data`` has been read."""
    if "families" in data:
        unknown = set(data) - {"families", "description"}
        if unknown:
            raise ConfigError(
                f"distribution.{sorted(unknown)[0]}",
                "a mixture holds only 'families' and 'description'",
            )
        return _load_mixture(data, path)
    if "base" not in data:
        raise ConfigError(
            "distribution", f"{path} must be a mapping with a 'base' scenario or 'families'"
        )
    allowed = {
        "base",
        "overrides",
        "uniform",
        "log_uniform",
        "integer",
        "choice",
        "backlash_width",
        "backlash_asymmetry",
        "description",
    }
    for key in data:
        if key not in allowed:
            raise ConfigError(f"distribution.{key}", f"unknown key; allowed are {sorted(allowed)}")
    overrides = data.get("overrides") or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError("distribution.overrides", "expected a mapping of dotted keys")
    base_data = to_dict(load_scenario(data["base"]))
    for key, value in overrides.items():
        set_dotted(base_data, str(key), value, field=f"distribution.overrides.{key}")
    base = from_dict(Scenario, base_data)
    choice = data.get("choice") or {}
    if not isinstance(choice, Mapping):
        raise ConfigError("distribution.choice", "expected a mapping of dotted keys to lists")
    choices = []
    for key, values in choice.items():
        if not isinstance(values, Sequence) or isinstance(values, str) or not values:
            raise ConfigError(f"choice.{key}", f"expected a non-empty list, got {values!r}")
        choices.append((str(key), tuple(values)))

    def pair(key):
        if data.get(key) is None:
            return None
        return _pairs("distribution", {key: data[key]})[0][1:]

    return ScenarioDistribution(
        base=base,
        uniform=_pairs("uniform", data.get("uniform")),
        log_uniform=_pairs("log_uniform", data.get("log_uniform")),
        integer=_pairs("integer", data.get("integer")),
        choice=tuple(choices),
        backlash_width=pair("backlash_width"),
        backlash_asymmetry=pair("backlash_asymmetry"),
        name=path.stem,
    )


def load_scenario_or_distribution(
    source: Scenario | ScenarioDistribution | str | os.PathLike,
) -> Scenario | ScenarioDistribution:
    """A fixed scenario or a distribution: an object, or a name (``configs/scenarios/``) or path.

    The one resolver of the envs' ``scenario=`` argument (and of ``dob bench`` and ``dob
    evaluate``): a :class:`Scenario` or :class:`ScenarioDistribution` is returned as it is;
    of a file, one with a ``base`` key is a distribution (:func:`load_distribution`), any
    other a scenario (:func:`dob_env.sim.scenarios.load_scenario`).

    Raises
    ------
    ConfigError
        Naming ``scenario`` if ``source`` is of another type, the name is unknown or the
        file unreadable, not UTF-8, not valid YAML or empty, or the offending key of the
        file.
    """
    if isinstance(source, Scenario | ScenarioDistribution):
        return source
    if not isinstance(source, str | os.PathLike):
        raise ConfigError(
            "scenario",
            "expected a Scenario, a ScenarioDistribution, a name or a path, got "
            f"{type(source).__name__}",
        )
    path = resolve_config("scenarios", source, field="scenario")
    data = read_yaml(path, "scenario")  # read once: what is run is what was read
    if "base" in data or "families" in data:
        return _distribution_of(data, path)
    return from_dict(Scenario, data)
