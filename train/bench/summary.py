"""What the bench measured, and the comparisons its report draws from it.

:class:`BenchResult` holds every evaluation of a suite; :func:`family_summary`,
:func:`strongest_classical` and :func:`compare_agents` are the numbers the report's tables
(:mod:`train.bench.headline`, :mod:`train.bench.report`) and figures show.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agents.registry import BASES, classical_rows
from train.bench.config import BenchConfig
from train.evaluation.stats import paired_improvement_ci

__all__ = [
    "BenchResult",
    "compare_agents",
    "entry",
    "family_summary",
    "keeps_guarantees",
    "strongest_classical",
]


@dataclasses.dataclass
class BenchResult:
    """Everything ``dob bench`` measured (see :func:`run_bench`)."""

    results: list[dict]
    per_episode: dict[tuple[str, str], np.ndarray]
    skipped: dict[str, str]
    settling: dict[str, dict[str, float]]
    seconds: float
    config: BenchConfig
    quick: bool
    traces: dict[str, tuple[np.ndarray, np.ndarray]]
    family_traces: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = dataclasses.field(
        default_factory=dict
    )
    #: Evaluations read back from ``results.jsonl`` (``--resume``) rather than run.
    resumed: int = 0
    #: Per agent: its certificate cells (:func:`train.bench.certificates.agent_certificate`).
    certificates: dict[str, dict] = dataclasses.field(default_factory=dict)
    #: The agents that are classical (:attr:`agents.base.Agent.classical` of the loaded
    #: agents); ``None``: the registered classical names (:func:`agents.registry.classical_rows`).
    classical: frozenset[str] | None = None

    def is_classical(self, agent: str) -> bool:
        """Whether ``agent`` is a classical row of the bench."""
        return agent in (classical_rows() if self.classical is None else self.classical)


def entry(res: BenchResult, agent: str, scenario: str) -> dict | None:
    return next((r for r in res.results if r["agent"] == agent and r["scenario"] == scenario), None)


def keeps_guarantees(res: BenchResult, agent: str) -> bool:
    """Whether a classical agent's gains keep (24b)-(24d) and the sampled (24b) everywhere.

    Every headline scenario's episodes: no gain breaks a constraint
    (``robust.violation_fraction == 0``) and no episode diverged.
    """
    for sc in res.config.headline:
        e = entry(res, agent, sc)
        if e is None:
            return False
        rob = e["robust"]
        if rob.get("wu_t") is None or rob.get("violation_fraction", 1.0) > 0.0:
            return False
        if e["metrics"]["diverged_fraction"] > 0.0:
            return False
    return True


def strongest_classical(res: BenchResult) -> str | None:
    """The classical agent with the lowest settled RMS on the last headline scenario among
    those that keep their guarantees (:func:`keeps_guarantees`); ``None`` if none does."""
    sc = res.config.headline[-1]
    best, best_rms = None, math.inf
    for name in dict.fromkeys(r["agent"] for r in res.results):
        e = entry(res, name, sc)
        if e is None or not res.is_classical(name) or not keeps_guarantees(res, name):
            continue
        rms = e["metrics"]["rms_e_settled"]["mean"]
        if rms is not None and rms < best_rms:
            best, best_rms = name, rms
    return best


def compare_agents(res: BenchResult, candidate: str, base: str) -> dict:
    """Paired comparison of ``candidate`` against ``base`` on each headline scenario.

    ``improvement_percent`` is the reduction of the settled RMS (positive: the candidate is
    better) with a bootstrap CI over the shared episodes (and the candidate's seeds).
    """
    compare = {}
    for sc in res.config.headline:
        cand = res.per_episode.get((candidate, sc))
        ref = res.per_episode.get((base, sc))
        if cand is None or ref is None:
            continue
        point, (lo, hi) = paired_improvement_ci(cand, ref[0], seed=0)
        ec, eb = entry(res, candidate, sc), entry(res, base, sc)
        ci_c, ci_b = ec["metrics"]["rms_e_settled"]["ci95"], eb["metrics"]["rms_e_settled"]["ci95"]
        separate = None
        if None not in ci_c and None not in ci_b:
            separate = bool(ci_c[1] < ci_b[0] or ci_b[1] < ci_c[0])
        compare[sc] = {
            "improvement_percent": point,
            "paired_ci95": [lo, hi],
            "cis_separate": separate,
            "paired_ci_excludes_zero": bool(lo > 0 or hi < 0),
        }
    return compare


def family_summary(res: BenchResult) -> dict:
    """Per agent and family: settled RMS, its ratio to ``family_base`` with a paired CI.

    The ratio is ``1 - improvement`` of :func:`train.evaluation.stats.paired_improvement_ci` over the
    episodes both agents share (and the candidate's training seeds); ``worst`` is the
    family with the largest ratio, ``diverged`` the fraction of episodes that diverged.
    A learned agent with a classical base (:data:`agents.registry.BASES`) also gets
    ``vs_base``: the same ratio to its own base, and ``worst_vs_base``.
    """
    base = res.config.family_base
    out: dict[str, dict] = {}

    def ratio(cand, ref):
        if ref is None or cand is None:
            return None, [None, None]
        ok = np.isfinite(ref[0]) & np.all(np.isfinite(cand), axis=0)
        if ok.sum() < 2:
            return None, [None, None]
        point, (lo, hi) = paired_improvement_ci(cand[:, ok], ref[0][ok], seed=0)
        return 1.0 - point / 100.0, [1.0 - hi / 100.0, 1.0 - lo / 100.0]

    for fam in res.config.families:
        ref = res.per_episode.get((base, fam.name))
        for name in dict.fromkeys(r["agent"] for r in res.results):
            e = entry(res, name, fam.name)
            if e is None:
                continue
            row = out.setdefault(name, {"families": {}})
            cell = {
                "rms": e["metrics"]["rms_e_settled"]["mean"],
                "ci95": e["metrics"]["rms_e_settled"]["ci95"],
                "diverged": e["metrics"]["diverged_fraction"],
                "ratio": None,
                "ratio_ci95": [None, None],
            }
            cand = res.per_episode.get((name, fam.name))
            cell["ratio"], cell["ratio_ci95"] = ratio(cand, ref)
            own = BASES.get(name)
            if own is not None:
                row["base"] = own
                r, ci = ratio(cand, res.per_episode.get((own, fam.name)))
                row.setdefault("vs_base", {})[fam.name] = {"ratio": r, "ratio_ci95": ci}
            row["families"][fam.name] = cell
    for row in out.values():
        ratios = {k: c["ratio"] for k, c in row["families"].items() if c["ratio"] is not None}
        row["worst"] = max(ratios, key=ratios.get) if ratios else None
        own = {k: c["ratio"] for k, c in row.get("vs_base", {}).items() if c["ratio"] is not None}
        if own:
            row["worst_vs_base"] = max(own, key=own.get)
    return out
