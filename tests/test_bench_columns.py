"""The bench's columns are one table: a column added to it reaches the metrics, the CSV and
the report; the table's order is the files' order."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np

from agents.registry import load_agent
from train.bench.config import BenchConfig, ScenarioRun
from train.bench.report import write_outputs
from train.bench.summary import BenchResult
from train.evaluation import columns
from train.evaluation.columns import BENCH_COLUMNS, BenchColumn, csv_header, metric_columns
from train.evaluation.evaluate import episode_metrics, run_episodes, summarize
from train.evaluation.formatting import VIOLATION_CONDITIONS

#: The loop's robust metrics of every row (what :func:`robust_metrics` gives a good gain).
ROBUST = {
    "wu_t": 0.97, "wu_t_sampled": 0.99, "wu_t_sampled_as_run": 0.99, "wp_s": 1.2,
    "max_re_eig": -2.5, "worst": {"wu_t": 0.97, "wu_t_sampled": 0.99}, "violation_fraction": 0.0,
    "violations": dict.fromkeys(VIOLATION_CONDITIONS, 0.0),
}  # fmt: skip
#: The runs of the report: two classical agents on the two headline scenarios.
RUNS = (("case2", 1, 0, 5.0), ("test", 2, 0, 1.0))


def _bench_result() -> BenchResult:
    """A bench result of ``dob`` and ``two-dof``, its metrics from the evaluator."""
    results, per_episode = [], {}
    for name in ("dob", "two-dof"):
        agent = load_agent(name)
        for sc, episodes, seed, settle in RUNS:
            b = run_episodes(agent, sc, episodes, seed, env_overrides={"residual_limit": 5.0})
            per = episode_metrics(b, settle)
            results.append(
                {
                    "agent": name, "kind": "residual", "scenario": sc, "source": sc,
                    "episodes": episodes, "seed": seed, "settle": settle, "training_seeds": [],
                    "residual_limit": 5.0, "metrics": summarize([per], b.diverged[None], seed),
                    "robust": ROBUST,
                }
            )  # fmt: skip
            per_episode[(name, sc)] = per["rms_e_settled"][None]
    cfg = BenchConfig(
        agents=("dob", "two-dof"),
        scenarios=tuple(ScenarioRun(sc, sc, episodes=n, seed=k, settle=t) for sc, n, k, t in RUNS),
        family_base="two-dof",
        headline=("case2", "test"),
    )
    return BenchResult(results, per_episode, {}, {}, 1.0, cfg, False, {})


def _max_abs_u(ep: columns.Episode) -> float:
    return float(np.max(np.abs(ep.action))) if ep.n else 0.0


#: The column a newcomer adds: the largest |residual| of each episode, averaged.
MAX_ABS_U = BenchColumn(
    "max_abs_u",
    _max_abs_u,
    reduce=columns.mean,
    csv=("max_abs_u",),
    markdown=("max abs u [N m]",),
    fmt="{:.5f}",
)


def _scores_rows(report: str) -> dict[str, dict[str, str]]:
    """The table of the headline scenarios (``## Every agent ...``) as ``{agent: {header: cell}}``."""
    part = report.split("## Every agent on the headline scenarios", 1)[1]
    lines = [ln for ln in part.splitlines() if ln.startswith("|")]
    headers = [c.strip() for c in lines[0].strip("|").split("|")]
    assert lines[1] == "|---" * len(headers) + "|"
    rows = {}
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if len(cells) != len(headers):
            break
        rows[cells[0].removesuffix(" ★")] = dict(zip(headers, cells, strict=True))
    return rows


def test_a_column_added_to_the_table_reaches_the_metrics_the_csv_and_the_report(
    tmp_path, monkeypatch
):
    at = next(i for i, c in enumerate(BENCH_COLUMNS) if c.key == "at_bound_fraction")
    table = (*BENCH_COLUMNS[: at + 1], MAX_ABS_U, *BENCH_COLUMNS[at + 1 :])
    monkeypatch.setattr(columns, "BENCH_COLUMNS", table)
    res = _bench_result()
    out = tmp_path / "bench"
    write_outputs(res, out)
    # the value, against the recorded action of the same episodes run here
    want = {}
    for name in ("dob", "two-dof"):
        for sc, episodes, seed in (("case2", 1, 0), ("test", 2, 0)):
            b = run_episodes(
                load_agent(name), sc, episodes, seed, env_overrides={"residual_limit": 5.0}
            )
            per = [np.max(np.abs(b.action[i, : b.n_valid[i]])) for i in range(b.episodes)]
            want[name, sc] = float(np.mean(per))
    results = json.loads((out / "results.json").read_text())
    for r in results:
        assert r["metrics"]["max_abs_u"] == want[r["agent"], r["scenario"]]
        assert list(r["metrics"]) == [c.key for c in metric_columns(table)]
    # the CSV: its header in the table's place, its value in every row
    rows = list(csv.reader(open(out / "results.csv")))
    header = rows[0]
    assert header[header.index("at_bound_fraction") + 1] == "max_abs_u"
    for r, row in zip(results, rows[1:], strict=True):
        assert float(row[header.index("max_abs_u")]) == want[r["agent"], r["scenario"]]
    # the report: its header and format, the worst of the headline scenarios
    scores = _scores_rows((out / "report.md").read_text())
    assert set(scores) == {"dob", "two-dof"}
    for name, cells in scores.items():
        headers = list(cells)
        assert headers[headers.index("at bound") + 1] == "max abs u [N m]"
        worst = max(want[name, "case2"], want[name, "test"])
        assert cells["max abs u [N m]"] == f"{worst:.5f}"


def test_the_csv_header_is_the_tables_in_order():
    assert csv_header() == [h for c in BENCH_COLUMNS for h in c.csv]
    # the file's format as readers know it
    assert csv_header() == [
        "agent", "kind", "scenario", "sweep_key", "sweep_value", "episodes", "seeds", "settle",
        "rms_e", "rms_e_lo", "rms_e_hi", "rms_e_settled", "settled_lo", "settled_hi",
        "cvar10_settled", "max_abs_e", "rms_u", "diverged_fraction", "hf_power_fraction",
        "at_bound_fraction", "wu_t", "wp_s", "max_re_eig", "violation_fraction",
    ]  # fmt: skip


def test_each_metric_is_computed_by_one_column_and_shown_only_where_it_is_computed():
    computed = [c.key for c in metric_columns()]
    assert len(computed) == len(set(computed))
    for c in BENCH_COLUMNS:
        assert c.source in columns.SOURCES, c.key
        if c.episode is not None:
            assert c.reduce is not None, c.key  # a per-episode value is always reduced
        if c.source == "metrics" and c.reduce is None:
            assert c.key in computed, c.key  # a view of a metric another column computes


def test_the_per_episode_metrics_are_the_tables_per_episode_columns(monkeypatch):
    batch = run_episodes(load_agent("two-dof"), "test", 2, 0)
    per = episode_metrics(batch, 1.0)
    assert list(per) == [c.key for c in BENCH_COLUMNS if c.episode is not None]
    extra = dataclasses.replace(MAX_ABS_U, finished_only=True)
    monkeypatch.setattr(columns, "BENCH_COLUMNS", (*BENCH_COLUMNS, extra))
    batch.diverged[1] = True  # a diverged episode has no value of a finished-only column
    per = episode_metrics(batch, 1.0)
    assert per["max_abs_u"][0] == np.max(np.abs(batch.action[0, : batch.n_valid[0]]))
    assert np.isnan(per["max_abs_u"][1]) and np.isnan(per["rms_e"][1])
