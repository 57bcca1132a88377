"""The bench's columns: one table from a per-episode metric to ``results.csv`` and the report.

Each :class:`BenchColumn` of :data:`BENCH_COLUMNS` is one quantity of an evaluation, in one
entry: its key, how it is computed on each episode (a function of the recorded arrays,
:class:`Episode`), how the episodes and training seeds are reduced to the value of ``dob
evaluate --json``'s ``metrics`` (the reducers :func:`mean`, :func:`mean_ci`,
:func:`mean_ci_per_episode`, ...), its header(s) in ``results.csv`` and its header(s) and
format in the report's table of the headline scenarios. The evaluator
(:func:`train.evaluation.evaluate.episode_metrics`, :func:`~train.evaluation.evaluate.summarize`),
the CSV (:func:`csv_header`, :func:`csv_row`) and the Markdown table (:func:`scores_table`)
all read this table, in its order, so adding a column is one entry here (and its per-episode
function).

Columns without a reducer show what the evaluation already holds: the row's own fields
(agent, scenario, seeds: ``source="row"``), :func:`~train.evaluation.evaluate.robust_metrics`'
values (``source="robust"``), the certificate, or a metric computed by another entry and
shown again elsewhere in the Markdown (``diverged``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dob_env.plain import finite_or_none
from train.evaluation.formatting import (
    breaks_text,
    broken_conditions,
    certificate_cells,
    format_estimate,
)
from train.evaluation.stats import bootstrap_mean_ci, cvar, hf_power_fraction

__all__ = [
    "BENCH_COLUMNS",
    "SOURCES",
    "BenchColumn",
    "Episode",
    "Reduction",
    "ScoresRow",
    "csv_header",
    "csv_row",
    "diverged_fraction",
    "mean",
    "mean_ci",
    "mean_ci_per_episode",
    "metric_columns",
    "per_episode_columns",
    "scores_table",
    "settled_cvar10",
]

#: Where a column's value is read: the evaluation's own fields, its ``metrics`` (computed
#: by the column's reducer, or by another column of the same key) or its ``robust``.
SOURCES = ("row", "metrics", "robust")


# --------------------------------------------------------------------------- per episode
class Episode:
    """The recorded samples of one episode, as the per-episode functions read them.

    Parameters
    ----------
    e, action, correction : ndarray
        The episode's own (valid) samples of :class:`train.evaluation.evaluate.EpisodeBatch`'s
        ``e``, ``action`` and ``correction``.
    settled_start : int
        Index of the first sample of the settled window.
    fs : float
        Sample rate [Hz].
    residual_limit : float
        The env's bound on the total residual [N m].

    Quantities several columns share (the action's HF fraction, mean squares) are computed
    once, on first use.
    """

    def __init__(self, e, action, correction, settled_start: int, fs: float, residual_limit):
        self.e = e
        self.action = action
        self.correction = correction
        self.n = int(e.shape[0])
        self.settled_start = settled_start
        self.fs = fs
        self.residual_limit = residual_limit

    @functools.cached_property
    def action_hf(self) -> float:
        """Fraction of the action's power above 10 Hz."""
        return hf_power_fraction(self.action, self.fs)

    @functools.cached_property
    def action_ms(self) -> float:
        """Mean square of the action [N² m²]."""
        return float(np.mean(self.action * self.action))

    @functools.cached_property
    def correction_ms(self) -> float:
        """Mean square of the agent's own correction (0 for an empty episode)."""
        c = self.correction
        return float(np.mean(c * c)) if self.n else 0.0

    @functools.cached_property
    def correction_hf(self) -> float:
        """Fraction of the correction's power above 10 Hz (0 for a zero correction)."""
        return hf_power_fraction(self.correction, self.fs) if self.correction_ms > 0 else 0.0


def _rms_e(ep: Episode) -> float:
    return math.sqrt(float(np.mean(ep.e * ep.e)))


def _rms_e_settled(ep: Episode) -> float:
    return math.sqrt(float(np.mean(ep.e[ep.settled_start :] ** 2)))


def _max_abs_e(ep: Episode) -> float:
    return float(np.max(np.abs(ep.e)))


def _rms_u(ep: Episode) -> float:
    return math.sqrt(ep.action_ms)


def _hf_rms_u(ep: Episode) -> float:
    return math.sqrt(ep.action_hf * ep.action_ms) if ep.n else 0.0


def _at_bound(ep: Episode) -> float:
    return float(np.mean(np.abs(ep.action) >= ep.residual_limit)) if ep.n else 0.0


# --------------------------------------------------------------------------- reducers
@dataclass
class Reduction:
    """The per-episode values of every training seed, as the reducers read them.

    Parameters
    ----------
    stack : dict
        ``{key: ndarray (n_seeds, E)}`` of the per-episode columns.
    diverged : ndarray of bool, shape (n_seeds, E)
    seed : int
        Seed of the bootstrap.
    """

    stack: dict[str, np.ndarray]
    diverged: np.ndarray
    seed: int

    def seed_mean(self, key: str) -> np.ndarray:
        """Each episode's mean over the training seeds of the finite values (NaN: none)."""
        v = self.stack[key]
        ok = np.isfinite(v)
        count = ok.sum(axis=0)
        total = np.where(ok, v, 0.0).sum(axis=0)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def mean(red: Reduction, key: str) -> float:
    """The mean over every episode of every seed."""
    return float(np.mean(red.stack[key]))


def mean_ci(red: Reduction, key: str) -> dict:
    """``{"mean", "ci95"}``: the mean and its bootstrap CI (over seeds, then episodes)."""
    m, (lo, hi) = bootstrap_mean_ci(red.stack[key], seed=red.seed)
    return {"mean": finite_or_none(m), "ci95": [finite_or_none(lo), finite_or_none(hi)]}


def mean_ci_per_episode(red: Reduction, key: str) -> dict:
    """:func:`mean_ci` and ``per_episode``, each episode's mean over the seeds."""
    return {**mean_ci(red, key), "per_episode": [finite_or_none(x) for x in red.seed_mean(key)]}


def settled_cvar10(red: Reduction, key: str) -> float | None:
    """CVaR at 10 % of the episodes' settled RMS (each the mean over the seeds)."""
    return finite_or_none(cvar(red.seed_mean("rms_e_settled"), 0.1))


def diverged_fraction(red: Reduction, key: str) -> float:
    """The fraction of diverged episodes (of every seed)."""
    return float(np.mean(red.diverged))


# --------------------------------------------------------------------------- Markdown rows
@dataclass
class ScoresRow:
    """One agent's row of the table of the headline scenarios, as the cells read it.

    Parameters
    ----------
    name : str
    entries : dict
        ``{headline scenario: evaluation or None}`` (``None``: not run there).
    certificate : dict or None
        The agent's certificate cells (:mod:`train.bench.certificates`).
    strongest : bool
        Whether it is the strongest classical row (★).
    """

    name: str
    entries: dict[str, dict | None]
    certificate: dict | None = None
    strongest: bool = False

    @property
    def present(self) -> list[dict]:
        """The evaluations that ran, in the headline's order."""
        return [e for e in self.entries.values() if e is not None]

    @property
    def first(self) -> dict:
        """The first evaluation that ran."""
        return self.present[0]

    @property
    def robust(self) -> dict:
        """The loop's robust metrics (those of its first evaluation)."""
        return self.first["robust"]

    def worst(self, key: str) -> float:
        """The largest value of ``metrics[key]`` over the headline scenarios."""
        return max(e["metrics"].get(key, 0.0) for e in self.present)


def _num_cell(x, fmt: str = "{:.4f}") -> str:
    return "-" if x is None else fmt.format(x)


def _agent_cell(row: ScoresRow, scenario=None) -> str:
    return row.name + (" ★" if row.strongest else "")


def _seeds_cell(row: ScoresRow, scenario=None) -> str:
    return str(len(row.first["training_seeds"]) or "-")


def _settled_cell(row: ScoresRow, scenario: str) -> str:
    e = row.entries.get(scenario)
    if e is None:
        return "n/a"
    m = e["metrics"]["rms_e_settled"]
    return format_estimate(m["mean"], *m["ci95"])


def _wu_t_cell(row: ScoresRow, scenario=None) -> str:
    rob = row.robust
    text = _num_cell(rob.get("worst", {}).get("wu_t", rob.get("wu_t")))
    broken = broken_conditions(rob)
    return text + (f" ({breaks_text(broken)})" if broken else "")


def _wu_t_sampled_cell(row: ScoresRow, scenario=None) -> str:
    rob = row.robust
    return _num_cell(rob.get("worst", {}).get("wu_t_sampled", rob.get("wu_t_sampled")))


def _certificate_cell(row: ScoresRow, scenario=None) -> str:
    return certificate_cells(row.certificate)


# --------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class BenchColumn:
    """One column of the bench: a metric, or a field the evaluation holds.

    Parameters
    ----------
    key : str
        Its key: in ``metrics`` (``source="metrics"``), in the evaluation
        (``source="row"``) or in ``robust``.
    episode : callable, optional
        ``episode(ep: Episode) -> float``, the per-episode value (the arrays of
        :func:`train.evaluation.evaluate.episode_metrics`).
    finished_only : bool
        The per-episode value is NaN for a diverged (or empty) episode.
    reduce : callable, optional
        ``reduce(red: Reduction, key) -> value`` (JSON-serializable): the value in
        ``metrics``. A column with a reducer is computed by the evaluator; without one it
        shows a value computed elsewhere.
    csv : tuple of str
        Its header(s) in ``results.csv`` (none: not in the CSV). A metric with a CI gives
        its mean, then its CI's ends, as many as it has headers.
    csv_cells : callable, optional
        ``csv_cells(evaluation) -> list``, the CSV cells where the default (the value, or
        a CI's mean and ends) does not fit.
    markdown : tuple of str
        Its header(s) in the report's table of the headline scenarios (none: not there);
        with ``per_scenario``, one header of each headline scenario (``{scenario}``).
    fmt : str or callable
        The Markdown cell: a format of the worst (largest) value over the headline
        scenarios, or ``fmt(row: ScoresRow, scenario) -> str``.
    per_scenario : bool
        One Markdown column for each headline scenario.
    source : {"row", "metrics", "robust"}
        Where the value is read (:data:`SOURCES`).
    """

    key: str
    episode: Callable[[Episode], float] | None = None
    finished_only: bool = False
    reduce: Callable[[Reduction, str], Any] | None = None
    csv: tuple[str, ...] = ()
    csv_cells: Callable[[dict], list] | None = None
    markdown: tuple[str, ...] = ()
    fmt: str | Callable[[ScoresRow, str | None], str] = "{:.4f}"
    per_scenario: bool = False
    source: str = "metrics"

    def value(self, evaluation: dict) -> Any:
        """The column's value in one evaluation (``None``: not there)."""
        if self.source == "row":
            return evaluation.get(self.key)
        return evaluation.get(self.source, {}).get(self.key)

    def cells(self, evaluation: dict) -> list:
        """Its cells in the CSV row of one evaluation."""
        if self.csv_cells is not None:
            return list(self.csv_cells(evaluation))
        v = self.value(evaluation)
        if isinstance(v, dict):
            return [v["mean"], *v["ci95"]][: len(self.csv)]
        return [v]

    def text(self, row: ScoresRow, scenario: str | None = None) -> str:
        """Its Markdown cell of one agent (of ``scenario`` for a per-scenario column)."""
        if callable(self.fmt):
            return self.fmt(row, scenario)
        return self.fmt.format(row.worst(self.key))


_C = BenchColumn
#: Every column of the bench, in order: the one place a column is defined. The CSV, the
#: keys of ``metrics`` and the report's table of the headline scenarios follow this order.
BENCH_COLUMNS: tuple[BenchColumn, ...] = (
    _C("agent", source="row", csv=("agent",), markdown=("agent",), fmt=_agent_cell),
    _C("kind", source="row", csv=("kind",), markdown=("kind",),
       fmt=lambda row, sc: str(row.first["kind"])),
    _C("scenario", source="row", csv=("scenario",)),
    _C("sweep", source="row", csv=("sweep_key", "sweep_value"),
       csv_cells=lambda r: [r.get("sweep", {}).get("key", ""), r.get("sweep", {}).get("value", "")]),
    _C("episodes", source="row", csv=("episodes",)),
    _C("seeds", source="row", csv=("seeds",), markdown=("seeds",), fmt=_seeds_cell,
       csv_cells=lambda r: [len(r["training_seeds"]) or 1]),
    _C("settle", source="row", csv=("settle",)),
    _C("rms_e", _rms_e, True, mean_ci_per_episode, csv=("rms_e", "rms_e_lo", "rms_e_hi")),
    _C("rms_e_settled", _rms_e_settled, True, mean_ci_per_episode,
       csv=("rms_e_settled", "settled_lo", "settled_hi"),
       markdown=("{scenario}: settled RMS e [95 % CI]",), fmt=_settled_cell, per_scenario=True),
    _C("cvar10_rms_e_settled", reduce=settled_cvar10, csv=("cvar10_settled",)),
    _C("max_abs_e", _max_abs_e, True, mean_ci, csv=("max_abs_e",)),
    _C("rms_u", _rms_u, True, mean_ci, csv=("rms_u",)),
    _C("diverged_fraction", reduce=diverged_fraction, csv=("diverged_fraction",)),
    _C("hf_power_fraction", lambda ep: ep.action_hf, reduce=mean, csv=("hf_power_fraction",),
       markdown=("HF power",), fmt="{:.2%}"),
    _C("hf_rms_u", _hf_rms_u, reduce=mean, markdown=("HF RMS [N m]",)),
    _C("correction_hf_fraction", lambda ep: ep.correction_hf, reduce=mean,
       markdown=("correction HF",), fmt="{:.1%}"),
    _C("correction_hf_rms", lambda ep: math.sqrt(ep.correction_hf * ep.correction_ms),
       reduce=mean, markdown=("correction HF RMS [N m]",)),
    _C("correction_rms", lambda ep: math.sqrt(ep.correction_ms), reduce=mean),
    _C("at_bound_fraction", _at_bound, reduce=mean, csv=("at_bound_fraction",),
       markdown=("at bound",), fmt="{:.2%}"),
    # the report's table shows the diverged fraction after the action's columns
    _C("diverged_fraction", markdown=("diverged",), fmt="{:.0%}"),
    _C("wu_t", source="robust", csv=("wu_t",), markdown=("‖WuT‖∞",), fmt=_wu_t_cell),
    _C("wu_t_sampled", source="robust", markdown=("‖WuT‖∞ sampled",), fmt=_wu_t_sampled_cell),
    _C("wp_s", source="robust", csv=("wp_s",), markdown=("‖Wp(1−Q)‖∞",),
       fmt=lambda row, sc: _num_cell(row.robust.get("wp_s"))),
    _C("max_re_eig", source="robust", csv=("max_re_eig",), markdown=("max Re λ",),
       fmt=lambda row, sc: _num_cell(row.robust.get("max_re_eig"), "{:.2f}")),
    _C("violation_fraction", source="robust", csv=("violation_fraction",)),
    _C("certificate", source="row",
       markdown=("disk margin: with policy / base", "certificate"), fmt=_certificate_cell),
)  # fmt: skip
del _C


def metric_columns(columns: Sequence[BenchColumn] | None = None) -> list[BenchColumn]:
    """The columns the evaluator computes (those with a reducer), in order."""
    return [c for c in (BENCH_COLUMNS if columns is None else columns) if c.reduce is not None]


def per_episode_columns(columns: Sequence[BenchColumn] | None = None) -> list[BenchColumn]:
    """The columns with a per-episode function, in order."""
    return [c for c in (BENCH_COLUMNS if columns is None else columns) if c.episode is not None]


def csv_header() -> list[str]:
    """The header of ``results.csv``."""
    return [h for c in BENCH_COLUMNS for h in c.csv]


def csv_row(evaluation: dict) -> list:
    """The CSV row of one evaluation (``dob evaluate``'s object, as the bench keeps it)."""
    return [cell for c in BENCH_COLUMNS if c.csv for cell in c.cells(evaluation)]


def scores_table(rows: Sequence[ScoresRow], scenarios: Sequence[str]) -> list[str]:
    """The lines of the report's table of the headline scenarios: header, separator, rows."""
    cells: list[tuple[BenchColumn, str | None]] = []
    headers: list[str] = []
    for c in BENCH_COLUMNS:
        if not c.markdown:
            continue
        for sc in scenarios if c.per_scenario else (None,):
            cells.append((c, sc))
            headers += [h.format(scenario=sc) for h in c.markdown]
    lines = ["| " + " | ".join(headers) + " |", "|---" * len(headers) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(c.text(row, sc) for c, sc in cells) + " |")
    return lines
