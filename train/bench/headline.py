"""The verdict at a glance: the short headline table that opens ``dob bench``'s report.

One row per agent answers "which controller wins, by how much, and is it safe?": its
settled RMS error on each headline scenario with its 95 % CI, the change of that RMS
against the strongest classical row (:func:`train.bench.summary.strongest_classical`) with its
paired CI, its worst held-out signal family and a safety mark. The table is built from one
list of column specs (:data:`COLUMNS`: key, how to compute, header, format), so a column is
added or moved in one place; :func:`verdict_rows` gives the computed values (the JSON of
``dob bench --json``) and :func:`verdict_markdown` the formatted table.

The full tables the headline condenses follow it in the report (:func:`scores_markdown`,
every figure beside every RMS; :func:`comparisons_markdown`, every paired comparison).
A deterministic scenario (case1, case2: one episode of one seed) has a value, not an
interval: an estimate whose CI has zero width is printed as its value alone
(:func:`format_estimate`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import listed_kind
from agents.registry import BASES
from train.bench.summary import BenchResult, compare_agents, entry, strongest_classical
from train.evaluation.columns import ScoresRow, scores_table
from train.evaluation.formatting import (
    VIOLATION_CONDITIONS,
    breaks_text,
    broken_conditions,
    format_estimate,
)
from train.evaluation.formatting import is_finite as _finite
from train.evaluation.stats import paired_improvement_ci

__all__ = [
    "COLUMNS",
    "CONDITIONS",
    "Column",
    "VerdictContext",
    "breaks_text",
    "broken_conditions",
    "comparisons_markdown",
    "format_change",
    "format_estimate",
    "headline",
    "headline_markdown",
    "safety_mark",
    "scores_markdown",
    "verdict_markdown",
    "verdict_rows",
]

#: The four conditions of Table 1 a loop's observer gain must keep, by their report names
#: (the keys of ``robust["violations"]``).
CONDITIONS = VIOLATION_CONDITIONS


# --------------------------------------------------------------------------- formatting
def format_change(change: float | None, lo: float | None = None, hi: float | None = None) -> str:
    """A signed change in percent, ``−11.2 % [−16.5, −5.6]`` (one decimal below 100 %).

    Negative: the agent's error is lower. A zero-width interval (one episode of one seed on
    both sides) prints the value alone.
    """
    if not _finite(change):
        return "n/a"

    def pct(x: float) -> str:
        if x == 0.0:  # equal (and no "−0.0" from a negated zero)
            return "0.0"
        text = f"{x:+.0f}" if abs(x) >= 100 else f"{x:+.1f}"
        return text.replace("-", "−")

    if not (_finite(lo) and _finite(hi)) or lo == hi:
        return f"{pct(change)} %"
    return f"{pct(change)} % [{pct(lo)}, {pct(hi)}]"


def _num(x) -> float | None:
    return float(x) if _finite(x) else None


# --------------------------------------------------------------------------- robustness in words
def _short_reason(reason: str) -> str:
    """The first words of a "not certifiable" reason (before a colon or parenthesis)."""
    for sep in (":", " ("):
        reason = reason.split(sep, 1)[0]
    return reason.strip()


# --------------------------------------------------------------------------- context and rows
@dataclass
class VerdictContext:
    """What the columns read: the results and the strongest classical row.

    Parameters
    ----------
    res : train.bench.summary.BenchResult
        The bench's results.
    headline : dict
        :func:`headline` of ``res``.
    """

    res: Any
    headline: dict

    @property
    def scenarios(self) -> tuple[str, ...]:
        """The headline scenarios of the suite (``case2``, ``test``)."""
        return tuple(self.res.config.headline)

    @property
    def strongest(self) -> str | None:
        """The strongest classical agent (``None`` if none keeps its guarantees)."""
        return self.headline["strongest"]

    @property
    def reference(self) -> str:
        """What the worst family is measured against: ★, else the suite's family base."""
        return self.strongest or self.res.config.family_base

    def entry(self, agent: str, scenario: str) -> dict | None:
        """The result of ``agent`` on ``scenario`` (``None``: not run)."""
        return next(
            (r for r in self.res.results if r["agent"] == agent and r["scenario"] == scenario),
            None,
        )

    def samples(self, agent: str, scenario: str) -> int:
        """How many settled RMS values (training seeds × episodes) the estimate rests on."""
        per = self.res.per_episode.get((agent, scenario))
        return 0 if per is None else int(per.size)


def _agent(ctx: VerdictContext, name: str) -> dict:
    first = next((ctx.entry(name, sc) for sc in ctx.scenarios if ctx.entry(name, sc)), None)
    seeds = len(first["training_seeds"]) if first else 0
    return {
        "name": name,
        "kind": first["kind"] if first else None,
        "seeds": seeds,
        "strongest": name == ctx.strongest,
    }


def _fmt_agent(v: dict) -> str:
    return v["name"] + (" ★" if v["strongest"] else "")


def _kind(ctx: VerdictContext, name: str) -> str:
    first = _agent(ctx, name)
    word = listed_kind(first["kind"], ctx.res.is_classical(name))
    if word == "classical":
        return word
    return f"{word}, {first['seeds']} seeds" if first["seeds"] > 1 else word


def _rms(ctx: VerdictContext, name: str, scenario: str) -> dict | None:
    e = ctx.entry(name, scenario)
    if e is None:
        return None
    s = e["metrics"]["rms_e_settled"]
    lo, hi = s["ci95"]
    return {
        "mean": _num(s["mean"]),
        "ci95": [_num(lo), _num(hi)],
        "samples": ctx.samples(name, scenario),
        "diverged": e["metrics"]["diverged_fraction"],
    }


def _fmt_rms(v: dict | None) -> str:
    if v is None:
        return "n/a"
    text = format_estimate(v["mean"], *v["ci95"])
    return text + (f" ({v['diverged']:.0%} div)" if v["diverged"] else "")


def _change(ctx: VerdictContext, name: str, scenario: str) -> dict | None:
    if ctx.strongest is None:
        return None
    if name == ctx.strongest:
        return {"reference": True}
    comp = ctx.headline["vs_strongest"].get(name)
    if comp is None:
        comp = compare_agents(ctx.res, name, ctx.strongest)
    c = comp.get(scenario)
    if c is None or not _finite(c["improvement_percent"]):
        return None
    lo, hi = c["paired_ci95"]
    return {
        "change_percent": 0.0 - c["improvement_percent"],
        "paired_ci95": [_num(-hi), _num(-lo)],
        "excludes_zero": c["paired_ci_excludes_zero"],
    }


def _fmt_change(v: dict | None) -> str:
    if v is None:
        return "n/a"
    if v.get("reference"):
        return "reference"
    return format_change(v["change_percent"], *v["paired_ci95"])


def _family_ratio(ctx: VerdictContext, name: str, family: str) -> dict | None:
    """Settled RMS of ``name`` on ``family`` over the reference's, with a paired CI."""
    cand = ctx.res.per_episode.get((name, family))
    ref = ctx.res.per_episode.get((ctx.reference, family))
    e = ctx.entry(name, family)
    if cand is None or ref is None or e is None:
        return None
    ok = np.isfinite(ref[0]) & np.all(np.isfinite(cand), axis=0)
    if ok.sum() < 2:  # fewer than two episodes both ran to the end: no paired ratio
        return None
    point, (lo, hi) = paired_improvement_ci(cand[:, ok], ref[0][ok], seed=0)
    if not _finite(point):
        return None
    return {
        "family": family,
        "ratio": 1.0 - point / 100.0,
        "ratio_ci95": [_num(1.0 - hi / 100.0), _num(1.0 - lo / 100.0)],
        "diverged": e["metrics"]["diverged_fraction"],
    }


def _worst_family(ctx: VerdictContext, name: str) -> dict | None:
    if name == ctx.reference:
        return {"reference": True}
    cells = [_family_ratio(ctx, name, f.name) for f in ctx.res.config.families]
    cells = [c for c in cells if c is not None]
    return max(cells, key=lambda c: c["ratio"]) if cells else None


def _fmt_worst(v: dict | None) -> str:
    if v is None:
        return "n/a"
    if v.get("reference"):
        return "reference"
    text = f"{v['family']} {format_estimate(v['ratio'], *v['ratio_ci95'], fmt='{:.2f}')}"
    return text + (f" ({v['diverged']:.0%} div)" if v["diverged"] else "")


def safety_mark(ctx: VerdictContext, name: str) -> dict:
    """Whether the loop the agent runs keeps its guarantee or measured margins, in words.

    Returns
    -------
    dict
        ``{"mark", "text"}``: ``mark`` is ``"kept"`` (a classical loop whose gain keeps
        (24b)-(24d) and the sampled (24b) on every episode of the headline scenarios, with
        no divergence), ``"margins"`` (a residual policy whose certificate keeps the bars,
        on a base that keeps its guarantee), ``"broken"`` (with the reasons: the conditions
        broken, "base breaks ..." for a policy whose base loop breaks them, a failed bar of
        the certificate, diverged episodes), ``"unknown"`` (a policy with no certificate)
        or ``"none"`` (no observer gain: nothing to check). ``text`` is the cell.
    """
    entries = {sc: ctx.entry(name, sc) for sc in ctx.scenarios}
    entries = {sc: e for sc, e in entries.items() if e is not None}
    cert = ctx.res.certificates.get(name)
    policy = bool(
        entries
        and not ctx.res.is_classical(name)
        and next(iter(entries.values()))["kind"] == "residual"
        and not (
            cert and cert["status"] == "not certifiable" and cert["reason"].startswith("classical")
        )
    )
    broken: dict[str, float] = {}
    for e in entries.values():
        for cond, frac in broken_conditions(e["robust"]).items():
            broken[cond] = max(frac, broken.get(cond, 0.0))
    reasons = []
    if broken:
        reasons.append(("base " if policy else "") + breaks_text(broken))
    if cert and cert["status"] in ("stored", "computed") and not cert["meets_bars"]:
        reasons += cert["failed"]
    for sc, e in entries.items():
        div = e["metrics"]["diverged_fraction"]
        if div:
            reasons.append(f"diverges on {div:.0%} of {sc}")
    if reasons:
        return {"mark": "broken", "text": "✗ " + "; ".join(reasons)}
    no_gain = all(e["robust"].get("wu_t") is None for e in entries.values())
    if policy:
        if cert and cert["status"] in ("stored", "computed"):
            return {"mark": "margins", "text": "✓ margins kept"}
        if cert and cert["status"] == "not certifiable":
            return {"mark": "unknown", "text": f"? not certified ({_short_reason(cert['reason'])})"}
        return {"mark": "unknown", "text": "? no certificate (dob certify)"}
    if no_gain:
        return {"mark": "none", "text": "– no observer gain"}
    return {"mark": "kept", "text": "✓ guarantee kept"}


@dataclass(frozen=True)
class Column:
    """One column of the headline table.

    Parameters
    ----------
    key : str
        Its key in :func:`verdict_rows` (and ``dob bench --json``); ``key:scenario`` for a
        column of each headline scenario.
    header : str
        Its header, formatted with ``scenario`` (the headline scenario) and ``reference``
        (``★``, or the name of the agent the worst family is measured against).
    compute : callable
        ``compute(ctx, agent)``, or ``compute(ctx, agent, scenario)`` with
        ``per_scenario``: the value (JSON-serializable, ``None``: not available).
    fmt : callable
        ``fmt(value) -> str``, the Markdown cell.
    per_scenario : bool
        One column for each of the suite's headline scenarios (``case2``, ``test``).
    """

    key: str
    header: str
    compute: Callable[..., Any]
    fmt: Callable[[Any], str]
    per_scenario: bool = False


#: The headline's columns, in order: the one place a column is defined.
COLUMNS: tuple[Column, ...] = (
    Column("agent", "agent", _agent, _fmt_agent),
    Column("kind", "kind", _kind, str),
    Column("rms", "{scenario}: settled RMS e [rad]", _rms, _fmt_rms, per_scenario=True),
    Column("change", "{scenario}: Δ vs ★", _change, _fmt_change, per_scenario=True),
    Column("worst_family", "worst held-out family: RMS ÷ {reference}'s", _worst_family, _fmt_worst),
    Column("safety", "safe?", safety_mark, lambda v: v["text"]),
)


@dataclass(frozen=True)
class _Cell:
    """A column of :data:`COLUMNS` bound to one headline scenario (or none)."""

    column: Column
    scenario: str | None

    @property
    def key(self) -> str:
        return self.column.key + (f":{self.scenario}" if self.scenario else "")

    def header(self, ctx: VerdictContext) -> str:
        ref = "★" if ctx.strongest else ctx.reference
        return self.column.header.format(scenario=self.scenario, reference=ref)

    def value(self, ctx: VerdictContext, name: str) -> Any:
        if self.scenario is None:
            return self.column.compute(ctx, name)
        return self.column.compute(ctx, name, self.scenario)

    def text(self, ctx: VerdictContext, name: str) -> str:
        return self.column.fmt(self.value(ctx, name))


def _columns(ctx: VerdictContext) -> list[_Cell]:
    cells = []
    for col in COLUMNS:
        if col.key == "worst_family" and not ctx.res.config.families:
            continue
        scenarios = ctx.scenarios if col.per_scenario else (None,)
        cells += [_Cell(col, sc) for sc in scenarios]
    return cells


def _context(res, h: dict | None = None) -> VerdictContext:
    return VerdictContext(res=res, headline=headline(res) if h is None else h)


def _agents(ctx: VerdictContext) -> list[str]:
    names = dict.fromkeys(r["agent"] for r in ctx.res.results)
    return [n for n in names if any(ctx.entry(n, sc) for sc in ctx.scenarios)]


def verdict_rows(res, h: dict | None = None) -> list[dict]:
    """The headline's values: one dict per agent, keyed by the :data:`COLUMNS` keys.

    Parameters
    ----------
    res : train.bench.summary.BenchResult
        The bench's results.
    h : dict, optional
        :func:`headline` of ``res``, if already computed.
    """
    ctx = _context(res, h)
    cols = _columns(ctx)
    return [{c.key: c.value(ctx, name) for c in cols} for name in _agents(ctx)]


def verdict_markdown(res, h: dict | None = None) -> str:
    """The headline table as Markdown, with a legend below it."""
    ctx = _context(res, h)
    cols = _columns(ctx)
    lines = [
        "| " + " | ".join(c.header(ctx) for c in cols) + " |",
        "|" + "---|" * len(cols),
    ]
    for name in _agents(ctx):
        lines.append("| " + " | ".join(c.text(ctx, name) for c in cols) + " |")
    lines.append("")
    if ctx.strongest is not None:
        lines.append(
            f"★ `{ctx.strongest}`: the strongest classical design, the lowest settled RMS on "
            f"{ctx.scenarios[-1]} among the classical agents whose gains keep (24b)-(24d) and "
            "the sampled (24b) on every episode, with no diverged episode. Δ: the change of the "
            "settled RMS against it, paired over the same episodes (negative: lower error), "
            "with its paired 95 % CI; the intervals after the RMS are 95 % CIs. Worst held-out "
            "family: the signal family where the agent's settled RMS is largest against ★'s."
        )
    else:
        lines.append(
            "No classical agent keeps its guarantees on every episode: no ★ row; worst held-out "
            f"family against `{ctx.reference}`."
        )
    lines.append("")
    lines.append(
        "A value without an interval is one deterministic episode (of one seed). Safe?: "
        "✓ guarantee kept (a classical gain inside (24b)-(24d) and the sampled (24b) on every "
        "episode), ✓ margins kept (a residual policy whose `dob certify` certificate keeps "
        "its bars), ✗ with what breaks, ? when a policy has no certificate."
    )
    return "\n".join(lines)


# --------------------------------------------------------------------------- the full tables
def _one_sample(ctx: VerdictContext, agent: str, scenario: str) -> bool:
    return ctx.samples(agent, scenario) == 1


def scores_markdown(res, h: dict | None = None) -> str:
    """Every agent on the headline scenarios with every figure beside its RMS: the columns of
    :data:`train.evaluation.columns.BENCH_COLUMNS` that have a Markdown header."""
    ctx = _context(res, h)
    rows = [
        ScoresRow(
            name=name,
            entries={sc: ctx.entry(name, sc) for sc in ctx.scenarios},
            certificate=res.certificates.get(name),
            strongest=name == ctx.strongest,
        )
        for name in _agents(ctx)
    ]
    return "\n".join(scores_table(rows, ctx.scenarios))


def comparisons_markdown(res, h: dict | None = None) -> str:
    """Every paired comparison: each learned agent against the strongest row and its base."""
    ctx = _context(res, h)
    h = ctx.headline
    rows = []
    for name, comp in h["vs_strongest"].items():
        rows += [(name, f"★ {h['strongest']}", sc, c) for sc, c in comp.items()]
    for name, comp in h["vs_base"].items():
        rows += [
            (name, f"its base {comp['base']}", sc, c) for sc, c in comp.items() if sc != "base"
        ]
    if not rows:
        return ""
    lines = [
        "| agent | against | scenario | Δ settled RMS (paired 95 % CI) | paired CI excludes 0 | "
        "own 95 % CIs |",
        "|---|---|---|---|---|---|",
    ]
    for name, against, sc, c in rows:
        lo, hi = c["paired_ci95"]
        own = {True: "separate", False: "overlap", None: "-"}[c["cis_separate"]]
        base = against.rsplit(" ", 1)[-1]
        if _one_sample(ctx, name, sc) or _one_sample(ctx, base, sc):
            own = "-"  # a CI of one episode of one seed is a point: nothing to overlap
        lines.append(
            f"| {name} | {against} | {sc} | {format_change(-c['improvement_percent'], -hi, -lo)} | "
            f"{'yes' if c['paired_ci_excludes_zero'] else 'no'} | {own} |"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- the headline
def headline(res: BenchResult, *, verdict: bool = False) -> dict:
    """Rows of the headline table, the strongest classical row and the comparisons.

    ``strongest`` is :func:`strongest_classical`; every learned agent is compared with it
    (``vs_strongest``) and with ``two-dof`` (``residual_vs_two_dof``, kept for the shipped
    ``residual``). ``verdict``: also the values of the short headline table, one dict per
    agent (:func:`train.bench.headline.verdict_rows`).
    """
    names = [r["agent"] for r in res.results]
    agents = list(dict.fromkeys(names))
    rows = []
    for name in agents:
        row = {"agent": name, "certificate": res.certificates.get(name)}
        for sc in res.config.headline:
            row[sc] = entry(res, name, sc)
        rows.append(row)
    strongest = strongest_classical(res)
    learned = [
        n for n in agents if not res.is_classical(n) and entry(res, n, res.config.headline[-1])
    ]
    vs_strongest = {}
    if strongest is not None:
        vs_strongest = {n: compare_agents(res, n, strongest) for n in learned}
    vs_base = {
        n: {"base": BASES[n], **compare_agents(res, n, BASES[n])}
        for n in learned
        if n in BASES and entry(res, BASES[n], res.config.headline[-1])
    }
    out = {
        "rows": rows,
        "strongest": strongest,
        "vs_strongest": vs_strongest,
        "vs_base": vs_base,
        "residual_vs_two_dof": compare_agents(res, "residual", "two-dof"),
    }
    if verdict:
        out["verdict"] = verdict_rows(res, out)
    return out


def headline_markdown(res: BenchResult) -> str:
    """The verdict at a glance: the short headline table (:mod:`train.bench.headline`)."""
    return verdict_markdown(res)
