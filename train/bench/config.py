"""Benchmark suites: ``configs/benchmark/<name>.yaml`` read into validated dataclasses.

A suite file::

    agents: [dob:none, dob:l0, dob:paper, dob:nlp_implementable, dob, two-dof, cmaes, gain, residual]
    scenarios:                     # fixed scenarios and distributions
      - {name: case2, scenario: case2, episodes: 1, seed: 0, settle: 4.0}
      - {name: test, scenario: test, episodes: 50, seed: 0, settle: 1.0}
    sweeps:                        # one key of a distribution held at each value
      - {name: K_N, scenario: test, key: plant.K_N, values: [0.25, 0.5, 1.0], episodes: 10}
    families:                      # held-out signal families, each a distribution
      - {name: steps, scenario: family_steps, episodes: 30, seed: 0, settle: 1.0}
    family_base: two-dof           # the agent every family's ratios are taken against
    seed: 0                        # the report's bootstrap over the families (aggregates)
    quick: {episodes: 10, sweep_episodes: 3, sweep_points: 4}
    headline: [case2, test]        # the scenarios of the headline table
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dob_env.config import from_dict, read_yaml
from dob_env.envs.residual_task import RESIDUAL_DEFAULTS
from dob_env.errors import ConfigError, DobEnvError, check_int
from dob_env.resources import resolve_config
from dob_env.sim.randomization import ScenarioDistribution, load_scenario_or_distribution

__all__ = [
    "ENTRY_LISTS",
    "NAME_PATTERN",
    "BenchConfig",
    "QuickConfig",
    "ScenarioRun",
    "SweepRun",
    "check_name",
    "check_suite_sources",
    "entry_label",
    "load_bench_config",
    "suite_runs",
]

#: Keys a sweep may hold at a value (``backlash_width`` sets a symmetric dead band).
SWEEP_KEYS = ("plant.K_N", "disturbance.freq_hz", "backlash_width")


#: A suite entry's name: it becomes part of file names (``family_<name>.png``) and of
#: result labels (``<sweep>=<value>``), so letters, digits and ``_``, ``.``, ``+``, ``-``
#: only, starting with a letter or digit (no path separator, no ``..``, no ``=``), at most
#: 64 characters.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")


def check_name(field: str, name) -> str:
    """``name`` if it is a safe entry name (:data:`NAME_PATTERN`), else a :class:`ConfigError`."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ConfigError(
            field,
            f"expected a name of letters, digits and _ . + - (starting with a letter or digit, "
            f"at most 64 characters), got {name!r}",
        )
    return name


def _check_distinct(field: str, names: list[str]) -> None:
    seen = set()
    for name in names:
        if name in seen:
            raise ConfigError(field, f"{name!r} is listed twice")
        seen.add(name)


def _check_settle(name: str, value) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value)) or value < 0:
        raise ConfigError(name, f"expected seconds >= 0, got {value!r}")


@dataclass(frozen=True)
class ScenarioRun:
    """One scenario or distribution of the suite."""

    name: str
    scenario: str
    episodes: int = 50
    seed: int = 0
    settle: float = 1.0

    def __post_init__(self) -> None:
        # bare names: the suite's loader names the entry (``scenarios[3] (case2).settle``)
        check_int("episodes", self.episodes, 1)
        check_int("seed", self.seed, 0)
        _check_settle("settle", self.settle)


@dataclass(frozen=True)
class SweepRun:
    """One key of a distribution held at each of ``values`` (everything else still drawn)."""

    name: str
    scenario: str
    key: str
    values: tuple[float, ...]
    episodes: int = 10
    seed: int = 0
    settle: float = 1.0

    def __post_init__(self) -> None:
        if self.key not in SWEEP_KEYS:
            raise ConfigError("key", f"expected one of {list(SWEEP_KEYS)}, got {self.key!r}")
        if not self.values:
            raise ConfigError("values", "expected at least one value")
        check_int("episodes", self.episodes, 1)
        check_int("seed", self.seed, 0)
        _check_settle("settle", self.settle)


@dataclass(frozen=True)
class QuickConfig:
    """What ``--quick`` cuts: episodes per scenario and sweep point, points per sweep."""

    episodes: int = 10
    sweep_episodes: int = 3
    sweep_points: int = 4

    def __post_init__(self) -> None:
        check_int("quick.episodes", self.episodes, 1)
        check_int("quick.sweep_episodes", self.sweep_episodes, 1)
        check_int("quick.sweep_points", self.sweep_points, 1)


@dataclass(frozen=True)
class BenchConfig:
    """A benchmark suite (see the module docstring)."""

    agents: tuple[str, ...]
    scenarios: tuple[ScenarioRun, ...] = ()
    sweeps: tuple[SweepRun, ...] = ()
    quick: QuickConfig = field(default_factory=QuickConfig)
    headline: tuple[str, ...] = ("case2", "test")
    residual_limit: float = RESIDUAL_DEFAULTS["residual_limit"]
    description: str = ""
    families: tuple[ScenarioRun, ...] = ()
    family_base: str = "two-dof"
    #: The seed of the report's bootstrap over the families (:mod:`train.bench.aggregates`).
    seed: int = 0

    def __post_init__(self) -> None:
        check_int("seed", self.seed, 0)
        if not self.agents:
            raise ConfigError("agents", "expected at least one agent")
        _check_distinct("agents", list(self.agents))
        for section in ("scenarios", "sweeps", "families"):
            for i, entry in enumerate(getattr(self, section)):
                check_name(f"{section}[{i}].name", entry.name)
        names = [s.name for s in self.scenarios]
        fams = [f.name for f in self.families]
        _check_distinct("scenarios", names)
        _check_distinct("sweeps", [s.name for s in self.sweeps])
        _check_distinct("families", fams)
        clash = set(names) & set(fams)
        if clash:
            raise ConfigError(
                "families", f"names must be distinct from the scenarios', got {sorted(clash)}"
            )
        for sw in self.sweeps:  # each value is a label <name>=<value:g> of the results
            _check_distinct(f"sweeps.{sw.name}.values", [f"{v:g}" for v in sw.values])
        for h in self.headline:
            if h not in names:
                raise ConfigError("headline", f"{h!r} is not one of the scenarios {names}")
        if self.families and self.family_base not in self.agents:
            raise ConfigError(
                "family_base",
                f"{self.family_base!r}, which every family's ratios are taken against, is not "
                f"among the agents {list(self.agents)}: add it (to --agents too) or name one",
            )
        if not (math.isfinite(self.residual_limit) and self.residual_limit > 0):
            raise ConfigError("residual_limit", f"expected N m > 0, got {self.residual_limit!r}")


def suite_runs(
    cfg: BenchConfig, quick: bool
) -> list[tuple[str, str, ScenarioRun | SweepRun, float | None]]:
    """Every evaluation of the suite for each agent: ``(label, scenario, run, sweep value)``.

    ``run`` holds the episodes the evaluation runs (``--quick`` cuts them, and the points
    of a sweep); a sweep point's label is ``<name>=<value:g>``.
    """
    out = []
    for sc in cfg.scenarios:
        eps = min(sc.episodes, cfg.quick.episodes) if quick else sc.episodes
        out.append((sc.name, sc.scenario, dataclasses.replace(sc, episodes=eps), None))
    for fam in cfg.families:
        eps = min(fam.episodes, cfg.quick.episodes) if quick else fam.episodes
        out.append((fam.name, fam.scenario, dataclasses.replace(fam, episodes=eps), None))
    for sw in cfg.sweeps:
        values = list(sw.values)
        if quick and len(values) > cfg.quick.sweep_points:
            idx = np.linspace(0, len(values) - 1, cfg.quick.sweep_points).round().astype(int)
            values = [values[i] for i in sorted(set(idx.tolist()))]
        eps = min(sw.episodes, cfg.quick.sweep_episodes) if quick else sw.episodes
        for v in values:
            out.append((f"{sw.name}={v:g}", sw.scenario, dataclasses.replace(sw, episodes=eps), v))
    return out


#: The lists of entries of a suite; an error inside one names it ``scenarios[3] (case2)``.
ENTRY_LISTS = ("scenarios", "sweeps", "families")
_ENTRY = re.compile(r"^(scenarios|sweeps|families)\[(\d+)\]")


def entry_label(section: str, index: int, name) -> str:
    """``scenarios[3] (case2)``: an entry of a suite, by its place and (a safe) name."""
    if isinstance(name, str) and NAME_PATTERN.fullmatch(name):
        return f"{section}[{index}] ({name})"
    return f"{section}[{index}]"


def _name_entry(exc: DobEnvError, data) -> DobEnvError:
    """``exc`` with its ``scenarios[i]`` prefix completed by the entry's name."""
    m = _ENTRY.match(exc.field)
    if m is None or not isinstance(data, dict):
        return exc
    items = data.get(m.group(1))
    i = int(m.group(2))
    if not isinstance(items, list) or i >= len(items) or not isinstance(items[i], dict):
        return exc
    label = entry_label(m.group(1), i, items[i].get("name"))
    return type(exc)(label + exc.field[m.end() :], exc.message)


def load_bench_config(name_or_path: str | Path = "default") -> BenchConfig:
    """Load ``configs/benchmark/<name>.yaml`` or a path.

    An error inside an entry names it by place and name: ``scenarios[3] (case2).settle``.
    """
    path = resolve_config("benchmark", name_or_path)
    data = read_yaml(path, "config")
    try:
        return from_dict(BenchConfig, data)
    except DobEnvError as exc:
        named = _name_entry(exc, data)
        if named is exc:
            raise
        raise named from exc


def check_suite_sources(cfg: BenchConfig) -> dict:
    """Load every entry's scenario and check its settle window, before anything runs.

    Returns
    -------
    dict
        ``scenario -> Scenario | ScenarioDistribution`` (what the bench then runs).

    Raises
    ------
    ConfigError
        Naming the entry (``scenarios[3] (case2).scenario``), if its scenario does not
        load, or (``.settle``) if its settle time leaves no sample of its episodes.
    """
    sources: dict = {}
    for section in ENTRY_LISTS:
        for i, entry in enumerate(getattr(cfg, section)):
            label = entry_label(section, i, entry.name)
            if entry.scenario not in sources:
                try:
                    sources[entry.scenario] = load_scenario_or_distribution(entry.scenario)
                except DobEnvError as exc:
                    what = exc.message if exc.field == "scenario" else str(exc)
                    raise type(exc)(f"{label}.scenario", what) from exc
            src = sources[entry.scenario]
            bases = (
                [m.base for m in src.members] if isinstance(src, ScenarioDistribution) else [src]
            )
            shortest = min(bases, key=lambda b: b.duration)
            if entry.settle >= shortest.duration - shortest.dt:  # the last sample's time
                raise ConfigError(
                    f"{label}.settle",
                    f"{entry.settle:g} s leaves no sample of the {shortest.duration:g} s "
                    f"episodes of {entry.scenario}",
                )
    return sources
