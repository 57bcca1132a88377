"""The verdict at a glance: the headline table of ``dob bench`` on a synthetic results set.

The results are built with the evaluator's own :func:`train.evaluation.evaluate.summarize` from
per-episode values chosen here, so every figure the headline prints has an independent
reference: the ratios of means computed in the test.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from train.bench.config import BenchConfig, ScenarioRun
from train.bench.headline import (
    COLUMNS,
    breaks_text,
    broken_conditions,
    format_change,
    format_estimate,
    scores_markdown,
    verdict_markdown,
    verdict_rows,
)
from train.bench.summary import BenchResult, strongest_classical
from train.evaluation.evaluate import summarize

E = 12  # episodes of each distribution
SEEDS = 5  # training seeds of each learned agent

KEPT = {"(24b)": 0.0, "sampled (24b)": 0.0, "(24c)": 0.0, "(24d)": 0.0}


def robust(wu_t, sampled, violations=None):
    """A ``robust`` object as :func:`train.evaluation.evaluate.robust_metrics` writes it."""
    if wu_t is None:
        return {"wu_t": None, "wu_t_sampled": None, "wp_s": None, "max_re_eig": None}
    violations = {**KEPT, **(violations or {})}
    values = {"wu_t": wu_t, "wu_t_sampled": sampled, "wp_s": 0.85, "max_re_eig": -8.0}
    return {
        **values,
        "worst": dict(values),
        "violation_fraction": max(violations.values()),
        "violations": violations,
    }


NO_GAIN = robust(None, None)
GOOD = robust(0.975, 0.999)
SAMPLED = robust(0.999, 1.056, {"sampled (24b)": 1.0})
PART = robust(1.2, 1.3, {"(24b)": 0.4, "sampled (24b)": 0.4})

CLASSICAL_CERT = {"status": "not certifiable", "reason": "classical: no policy (its loop...)"}
GAIN_CERT = {"status": "not certifiable", "reason": "a gain agent (its gain's (24b)-(24d)...)"}
MEMORY_CERT = {
    "status": "not certifiable",
    "reason": "a policy with memory (recurrent or frame-stacked) adds states",
}


def cert(failed=()):
    """Certificate cells (:func:`train.bench.certificates.certificate_cells`) of a stored one."""
    return {"status": "stored", "reason": None, "source": "certificate.json",
            "disk_margin": 0.75, "base_disk_margin": 0.76, "disk_margin_ratio": 0.99,
            "delay_margin_samples": 3, "base_delay_margin_samples": 3,
            "stable_kn": [0.12, 3.4], "base_stable_kn": [0.12, 3.4], "kn_set": [0.25, 1.75],
            "kn_set_inside": True, "positive_lyapunov_fraction": 0.0, "lyapunov_episodes": 10,
            "small_gain_certified": False, "seeds": SEEDS, "episodes": 10,
            "meets_bars": not failed, "failed": list(failed)}  # fmt: skip


KN = "K_N set not inside the stable range"
#: agent: kind, training seeds, robust, certificate, case2 level, test level (× ★'s draws),
#: per-family factors (× ★'s), diverged fraction on test.
AGENTS = {
    "dob:none": ("residual", 1, NO_GAIN, CLASSICAL_CERT, 0.0511, 14.0, {}, 0.0),
    "dob": ("residual", 1, SAMPLED, CLASSICAL_CERT, 0.0295, 5.0, {}, 0.0),
    "two-dof": ("residual", 1, SAMPLED, CLASSICAL_CERT, 0.0049, 2.0, {}, 0.0),
    "two-dof:im": ("residual", 1, GOOD, CLASSICAL_CERT, 0.0016, 1.0, {}, 0.0),
    "cmaes": ("gain", 1, PART, GAIN_CERT, 0.0272, 4.5, {}, 0.25),
    "residual": ("residual", SEEDS, GOOD, cert(), 0.0031, 0.9, {"ood": 2.0, "steps": 0.8}, 0.0),
    "runs/residual_plain": ("residual", SEEDS, SAMPLED, cert([KN]), 0.0050, 1.6, {}, 0.0),
    "residual_lstm": ("residual", SEEDS, GOOD, MEMORY_CERT, 0.0065, 1.5, {}, 0.0),
}
FAMILIES = ("steps", "ood")


def _entry(agent, kind, scenario, per_ep, rob, diverged_fraction, seeds):
    zeros = np.zeros(per_ep.shape[1])
    per_seed = [
        {"rms_e": row, "rms_e_settled": row, "max_abs_e": row, "rms_u": row,
         "hf_power_fraction": zeros, "hf_rms_u": zeros, "correction_hf_fraction": zeros,
         "correction_hf_rms": zeros, "correction_rms": zeros, "at_bound_fraction": zeros}
        for row in per_ep
    ]  # fmt: skip
    diverged = np.zeros(per_ep.shape, bool)
    diverged[:, : round(diverged_fraction * per_ep.shape[1])] = True
    entry = {
        "agent": agent,
        "kind": kind,
        "scenario": scenario,
        "source": scenario,
        "episodes": per_ep.shape[1],
        "seed": 0,
        "settle": 5.0 if scenario == "case2" else 1.0,
        "training_seeds": list(range(seeds)) if seeds > 1 else [],
        "metrics": summarize(per_seed, diverged, seed=0),
        "robust": rob,
    }
    if scenario in FAMILIES:
        entry["family"] = scenario
    return entry


def synthetic(agents=AGENTS, families=FAMILIES) -> BenchResult:
    """A bench result of ``agents`` on case2, test and ``families``."""
    rng = np.random.default_rng(7)
    ref_test = rng.lognormal(np.log(0.01), 0.3, E)  # ★'s episodes; the others scale them
    ref_fam = {f: rng.lognormal(np.log(0.01), 0.3, E) for f in families}
    results, per_episode = [], {}
    for name, (kind, seeds, rob, _, case2, level, fam, div) in agents.items():
        spread = 1.0 + (0.05 * rng.standard_normal((seeds, 1)) if seeds > 1 else 0.0)
        rows = {
            "case2": np.full((seeds, 1), case2) * spread,
            "test": level * ref_test * spread * rng.lognormal(0.0, 0.05, (seeds, E)),
        }
        for f in families:
            rows[f] = fam.get(f, level) * ref_fam[f] * spread * rng.lognormal(0.0, 0.05, (seeds, E))
        if name == "two-dof:im":
            rows = {"case2": rows["case2"], "test": ref_test[None, :]} | {
                f: ref_fam[f][None, :] for f in families
            }
        for sc, per_ep in rows.items():
            results.append(_entry(name, kind, sc, per_ep, rob, div if sc == "test" else 0.0, seeds))
            per_episode[(name, sc)] = per_ep
    cfg = BenchConfig(
        agents=tuple(agents),
        scenarios=(
            ScenarioRun("case2", "case2", episodes=1, settle=5.0),
            ScenarioRun("test", "test", episodes=E),
        ),
        families=tuple(ScenarioRun(f, f"family_{f}", episodes=E) for f in families),
        family_base="two-dof",
        headline=("case2", "test"),
    )
    return BenchResult(
        results=results,
        per_episode=per_episode,
        skipped={},
        settling={},
        seconds=1.0,
        config=cfg,
        quick=True,
        traces={},
        certificates={n: a[3] for n, a in agents.items()},
    )


def table(markdown: str) -> dict[str, dict[str, str]]:
    """The first Markdown table of ``markdown`` as ``{agent: {header: cell}}``."""
    lines = [ln for ln in markdown.splitlines() if ln.startswith("|")]
    headers = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        rows[cells[0].removesuffix(" ★")] = dict(zip(headers, cells, strict=True))
    return rows


@pytest.fixture(scope="module")
def res():
    return synthetic()


@pytest.fixture(scope="module")
def headline(res):
    return table(verdict_markdown(res))


def test_strongest_classical_row_is_the_reference_of_every_change(res, headline):
    assert strongest_classical(res) == "two-dof:im"
    star = headline["two-dof:im"]
    assert star["agent"] == "two-dof:im ★"
    assert star["case2: Δ vs ★"] == star["test: Δ vs ★"] == "reference"
    # dob on test: the paired change is the ratio of the means over the same episodes
    dob, ref = res.per_episode[("dob", "test")], res.per_episode[("two-dof:im", "test")]
    change = 100.0 * (dob.mean() / ref.mean() - 1.0)
    assert headline["dob"]["test: Δ vs ★"].startswith(f"+{change:.0f} % [")


def test_deterministic_scenario_shows_a_value_not_an_interval(res, headline):
    # case2 is one episode of one seed: its RMS and its paired change are values
    assert headline["dob"]["case2: settled RMS e [rad]"] == "0.0295"
    change = 100.0 * (0.0295 / 0.0016 - 1.0)
    assert headline["dob"]["case2: Δ vs ★"] == f"+{change:.0f} %"
    # five training seeds on the one episode: a real interval over the seeds
    cell = headline["residual"]["case2: settled RMS e [rad]"]
    lo, hi = (float(x) for x in cell.split("[")[1].rstrip("]").split(","))
    assert lo < hi and "[" in headline["residual"]["case2: Δ vs ★"]
    # the distributions keep their CIs
    assert "[" in headline["dob"]["test: settled RMS e [rad]"]
    assert format_estimate(0.1, 0.1, 0.1) == "0.1000"
    assert format_estimate(0.1, 0.09, 0.11) == "0.1000 [0.0900, 0.1100]"
    assert format_estimate(math.nan, None, None) == "n/a"
    assert format_change(-11.25, -16.5, -5.6) == "−11.2 % [−16.5, −5.6]"
    assert format_change(1588.04, 1588.04, 1588.04) == "+1588 %"
    assert format_change(-0.0, -0.0, -0.0) == "0.0 %"  # two agents with the same episodes


def test_safety_mark_says_what_breaks_in_words(headline):
    mark = {name: row["safe?"] for name, row in headline.items()}
    assert mark["two-dof:im"] == "✓ guarantee kept"
    assert mark["dob"] == "✗ breaks sampled (24b)"
    assert mark["dob:none"] == "– no observer gain"
    assert mark["cmaes"] == (
        "✗ breaks (24b) and sampled (24b) on 40% of episodes; diverges on 25% of test"
    )
    assert mark["residual"] == "✓ margins kept"
    assert mark["runs/residual_plain"] == f"✗ base breaks sampled (24b); {KN}"
    assert mark["residual_lstm"] == "? not certified (a policy with memory)"


def test_broken_conditions_of_results_written_before_they_were_named():
    old = {k: v for k, v in SAMPLED.items() if k != "violations"}
    assert broken_conditions(old) == {"sampled (24b)": 1.0}
    both = {k: v for k, v in PART.items() if k != "violations"}
    assert (
        breaks_text(broken_conditions(both)) == "breaks (24b) and sampled (24b) on 40% of episodes"
    )
    other = {**GOOD, "violation_fraction": 0.5}
    del other["violations"]
    assert broken_conditions(other) == {"(24c) or (24d)": 0.5}
    assert broken_conditions(NO_GAIN) == {} and broken_conditions(GOOD) == {}


def test_worst_family_is_the_largest_ratio_to_the_strongest_row(res, headline):
    cell = headline["residual"]["worst held-out family: RMS ÷ ★'s"]
    cand, ref = res.per_episode[("residual", "ood")], res.per_episode[("two-dof:im", "ood")]
    assert cell.startswith(f"ood {cand.mean() / ref[0].mean():.2f} [")
    steps = (
        res.per_episode[("residual", "steps")].mean()
        / res.per_episode[("two-dof:im", "steps")].mean()
    )
    assert steps < 1.0  # the better family is not the one named
    assert headline["two-dof:im"]["worst held-out family: RMS ÷ ★'s"] == "reference"


def test_headline_columns_come_from_the_one_column_table(res):
    rows = verdict_rows(res)
    scs = res.config.headline
    expected = []
    for col in COLUMNS:
        expected += [f"{col.key}:{sc}" for sc in scs] if col.per_scenario else [col.key]
    assert [list(r) for r in rows] == [expected] * len(AGENTS)
    json.dumps(rows, allow_nan=False)  # what dob bench --json prints
    by_agent = {r["agent"]["name"]: r for r in rows}
    assert by_agent["dob"]["safety"]["mark"] == "broken"
    assert by_agent["residual"]["change:test"]["change_percent"] < 0
    # without families the worst-family column is left out
    bare = verdict_markdown(synthetic(families=()))
    assert "worst held-out family" not in bare and "safe?" in bare


def test_full_table_says_which_condition_breaks(res):
    rows = table(scores_markdown(res))
    assert rows["dob"]["‖WuT‖∞"] == "0.9990 (breaks sampled (24b))"
    assert rows["two-dof:im"]["‖WuT‖∞"] == "0.9750"
    assert rows["dob"]["case2: settled RMS e [95 % CI]"] == "0.0295"
