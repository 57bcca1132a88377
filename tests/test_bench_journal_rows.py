"""``dob bench --resume`` checks every row of ``results.jsonl`` against the suite, not only the
header: its agent, scenario, source, episodes, seed, settled window and sweep value, one row
per evaluation, the same training seeds in every row of an agent (rows of ``--quick`` under
the full suite's header were accepted, then ``family_summary`` raised "operands could not
be broadcast (10,) (30,)" and no report was written)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml

from dob_env.errors import ConfigError
from train.bench.config import load_bench_config
from train.bench.journal import JOURNAL, BenchJournal, expected_rows, suite_header
from train.cli import main

SUITE = {
    "agents": ["dob", "two-dof"],
    "headline": ["case2"],
    "scenarios": [{"name": "case2", "scenario": "case2", "episodes": 1, "settle": 5.0}],
    "sweeps": [
        {"name": "K_N", "scenario": "test", "key": "plant.K_N", "values": [0.5], "episodes": 3}
    ],
    "families": [{"name": "steps", "scenario": "family_steps", "episodes": 4, "settle": 1.0}],
    "family_base": "two-dof",
    "quick": {"episodes": 2, "sweep_episodes": 1},
}


@pytest.fixture
def suite(tmp_path) -> Path:
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(SUITE, sort_keys=False))
    return path


def _rows(cfg, quick: bool) -> list[dict]:
    """A row of every evaluation, as ``dob bench`` writes them (figures made up)."""
    rows = []
    for (agent, label), want in expected_rows(cfg, quick).items():
        entry = {"agent": agent, "kind": "residual", "training_seeds": []}
        entry |= {k: want[k] for k in ("scenario", "source", "episodes", "seed", "settle")}
        if want["sweep"] is not None:
            entry["sweep"] = {"name": "K_N", "key": "plant.K_N", "value": want["sweep"]}
        per = [[0.01 + 0.001 * i for i in range(want["episodes"])]]
        rows.append(BenchJournal.row(entry, label, per))
    return rows


def _journal(out: Path, cfg, quick: bool, rows: list[dict], *, header_quick=None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    quick_header = quick if header_quick is None else header_quick
    header = {"dob_bench": 1, **suite_header(cfg, quick_header)}
    lines = [json.dumps(header)] + [json.dumps(r) for r in rows]
    (out / JOURNAL).write_text("\n".join(lines) + "\n")


def _read(out: Path, cfg, quick: bool) -> BenchJournal:
    return BenchJournal(
        out, suite_header(cfg, quick), resume=True, expected=expected_rows(cfg, quick)
    )


def test_the_rows_of_the_suite_are_read_back(tmp_path, suite):
    cfg = load_bench_config(suite)
    for quick in (False, True):
        rows = _rows(cfg, quick)
        _journal(tmp_path / str(quick), cfg, quick, rows)
        journal = _read(tmp_path / str(quick), cfg, quick)
        assert set(journal.done) == set(expected_rows(cfg, quick)) and len(rows) == 6
    # a last line cut by a kill is still dropped, the rows before it kept
    text = (tmp_path / "False" / JOURNAL).read_text()
    (tmp_path / "False" / JOURNAL).write_text(text[:-40])
    assert len(_read(tmp_path / "False", cfg, False).done) == 5


def _changed(rows, i, change):
    rows = copy.deepcopy(rows)
    change(rows[i])
    return rows


def _set_entry(key, value):
    def change(row):
        row["entry"][key] = value

    return change


CASES = [
    ("another seed", lambda r: _changed(r, 0, _set_entry("seed", 7)), "'dob' on 'case2' has seed 7 where the suite has 0"),
    ("another source", lambda r: _changed(r, 1, _set_entry("source", "case1")), "'two-dof' on 'case2' has source 'case1' where the suite has 'case2'"),
    ("another settle", lambda r: _changed(r, 0, _set_entry("settle", 1.0)), "has settle 1.0 where the suite has 5.0"),
    ("another agent's entry", lambda r: _changed(r, 0, _set_entry("agent", "two-dof")), "'dob' on 'case2' has agent 'two-dof' where the suite has 'dob'"),
    ("another sweep value", lambda r: _changed(r, 4, lambda row: row["entry"]["sweep"].update(value=1.5)), "has sweep 1.5 where the suite has 0.5"),
    ("an agent of no suite", lambda r: _changed(r, 0, lambda row: row.update(agent="gain")), "'gain' on 'case2' is no evaluation of this suite"),
    ("a row twice", lambda r: [*r, r[0]], "'dob' on 'case2' is there twice"),
    ("per-episode errors of 5 episodes", lambda r: _changed(r, 2, lambda row: row["per_episode"][0].append(0.1)), "per-episode errors of [5] episodes, not 4"),
    ("per-episode errors as strings", lambda r: _changed(r, 2, lambda row: row["per_episode"][0].__setitem__(0, "x")), "per-episode errors that are not numbers"),
    ("another number of seeds", lambda r: _changed(r, 2, lambda row: row["per_episode"].append(row["per_episode"][0])), "is of 2 agent(s) with training seeds (), the rows before of 1 with ()"),
    ("no row", lambda r: [*r[:2], [1, 2], *r[2:]], "a line that is no row of dob bench"),
]  # fmt: skip


@pytest.mark.parametrize(("make", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_row_that_does_not_match_the_suite_is_refused_in_one_line(tmp_path, suite, make, text):
    cfg = load_bench_config(suite)
    _journal(tmp_path, cfg, False, make(_rows(cfg, False)))
    with pytest.raises(ConfigError, match=r"^--resume: .*results\.jsonl line \d+: ") as info:
        _read(tmp_path, cfg, False)
    assert text in info.value.message, info.value.message
    assert "run without --resume to start again" in info.value.message


def test_dob_bench_resume_refuses_quick_rows_under_the_full_header(
    tmp_path, suite, capsys, monkeypatch
):
    import train.bench.row as bench

    def never(*args, **kwargs):
        raise AssertionError("an evaluation ran before the journal was checked")

    monkeypatch.setattr(bench, "evaluate_row", never)
    cfg = load_bench_config(suite)
    out = tmp_path / "bench"
    _journal(out, cfg, False, _rows(cfg, True), header_quick=False)
    before = (out / JOURNAL).read_bytes()
    argv = ["bench", "--suite", str(suite), "--out", str(out), "--resume", "--no-progress"]
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and len(lines) == 1, captured.err
    assert lines[0].startswith("dob bench: error: --resume: ") and " line 4: " in lines[0]
    assert "'dob' on 'steps' has episodes 2 where the suite has 4" in lines[0]
    assert (out / JOURNAL).read_bytes() == before  # nothing cut, nothing run
