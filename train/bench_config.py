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
    quick: {episodes: 10, sweep_episodes: 3, sweep_points: 4}
    headline: [case2, test]        # the scenarios of the headline table
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from dob_env.config import from_dict, read_yaml
from dob_env.errors import ConfigError
from dob_env.resources import resolve_config

__all__ = ["BenchConfig", "QuickConfig", "ScenarioRun", "SweepRun", "load_bench_config"]

#: Keys a sweep may hold at a value (``backlash_width`` sets a symmetric dead band).
SWEEP_KEYS = ("plant.K_N", "disturbance.freq_hz", "backlash_width")


def _check_count(name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(name, f"expected an integer >= {low}, got {value!r}")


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
        _check_count(f"scenarios.{self.name}.episodes", self.episodes, 1)
        _check_count(f"scenarios.{self.name}.seed", self.seed, 0)
        _check_settle(f"scenarios.{self.name}.settle", self.settle)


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
            raise ConfigError(
                f"sweeps.{self.name}.key", f"expected one of {list(SWEEP_KEYS)}, got {self.key!r}"
            )
        if not self.values:
            raise ConfigError(f"sweeps.{self.name}.values", "expected at least one value")
        _check_count(f"sweeps.{self.name}.episodes", self.episodes, 1)
        _check_count(f"sweeps.{self.name}.seed", self.seed, 0)
        _check_settle(f"sweeps.{self.name}.settle", self.settle)


@dataclass(frozen=True)
class QuickConfig:
    """What ``--quick`` cuts: episodes per scenario and sweep point, points per sweep."""

    episodes: int = 10
    sweep_episodes: int = 3
    sweep_points: int = 4

    def __post_init__(self) -> None:
        _check_count("quick.episodes", self.episodes, 1)
        _check_count("quick.sweep_episodes", self.sweep_episodes, 1)
        _check_count("quick.sweep_points", self.sweep_points, 1)


@dataclass(frozen=True)
class BenchConfig:
    """A benchmark suite (see the module docstring)."""

    agents: tuple[str, ...]
    scenarios: tuple[ScenarioRun, ...] = ()
    sweeps: tuple[SweepRun, ...] = ()
    quick: QuickConfig = field(default_factory=QuickConfig)
    headline: tuple[str, ...] = ("case2", "test")
    residual_limit: float = 5.0
    description: str = ""
    families: tuple[ScenarioRun, ...] = ()
    family_base: str = "two-dof"

    def __post_init__(self) -> None:
        if not self.agents:
            raise ConfigError("agents", "expected at least one agent")
        names = [s.name for s in self.scenarios]
        fams = [f.name for f in self.families]
        clash = set(names) & set(fams)
        if clash or len(set(fams)) != len(fams):
            raise ConfigError("families", f"names must be distinct from the scenarios', got {fams}")
        for h in self.headline:
            if h not in names:
                raise ConfigError("headline", f"{h!r} is not one of the scenarios {names}")
        if not (math.isfinite(self.residual_limit) and self.residual_limit > 0):
            raise ConfigError("residual_limit", f"expected N m > 0, got {self.residual_limit!r}")


def load_bench_config(name_or_path: str | Path = "default") -> BenchConfig:
    """Load ``configs/benchmark/<name>.yaml`` or a path."""
    path = resolve_config("benchmark", name_or_path)
    return from_dict(BenchConfig, read_yaml(path, "config"))
