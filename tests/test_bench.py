"""``dob bench``: a tiny suite writes every output; sweeps hold their key."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from bench_suites import TINY

from dob_env.errors import ConfigError
from dob_env.sim.randomization import load_scenario_or_distribution
from train.bench.config import load_bench_config
from train.bench.row import fixed_source
from train.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_default_suite_loads_and_names_the_required_agents():
    cfg = load_bench_config("default")
    assert {"dob", "two-dof", "cmaes", "gain", "residual"} <= set(cfg.agents)
    assert {s.name for s in cfg.scenarios} >= {"case1", "case2", "train", "test"}
    assert {s.key for s in cfg.sweeps} == {"plant.K_N", "backlash_width", "disturbance.freq_hz"}


def test_issue_22s_families_are_held_out_of_every_training_mixture_and_eval_section():
    cfg = load_bench_config("default")
    new = {"family_twoline", "family_holdramp", "family_rest"}
    assert new <= {f.scenario for f in cfg.families}
    # every file an agent config or a mixture names, searched as text: none names them
    texts = [p.read_text() for p in (ROOT / "configs" / "agents").glob("*.yaml")]
    texts += [p.read_text() for p in (ROOT / "configs" / "scenarios").glob("train*.yaml")]
    assert texts and not [name for name in new for text in texts if name in text]


def test_tiny_bench_writes_report_json_csv_and_figures(tmp_path, capsys):
    suite = tmp_path / "tiny.yaml"
    suite.write_text(TINY)
    out = tmp_path / "bench"
    run = subprocess.run(
        [
            *(sys.executable, "-m", "train.cli", "bench", "--suite", str(suite)),
            *("--out", str(out), "--agents", "dob", "two-dof"),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "| two-dof |" in run.stdout
    results = json.loads((out / "results.json").read_text())
    assert len(results) == 2 * (2 + 1 + 2)
    assert {r["scenario"] for r in results} == {"case2", "test", "steps", "K_N=0.5", "K_N=1.5"}
    assert all(r["sweep"]["key"] == "plant.K_N" for r in results if "sweep" in r)
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == len(results)
    report = (out / "report.md").read_text()
    assert "Settled windows" in report and "Headline" in report
    assert "Signal families" in report and "| two-dof | 1.00 [1.00, 1.00]" in report
    pngs = ("case2_tracking_error.png", "sweep_K_N.png", "bars_test.png", "rms_vs_wut.png")
    for png in (*pngs, "family_steps.png", "families_heatmap.png"):
        assert (out / png).stat().st_size > 1000, png
    # results.jsonl: its header and one row per evaluation, written as each finished
    lines = (out / "results.jsonl").read_text().splitlines()
    assert "suite" in json.loads(lines[0]) and len(lines) == 1 + len(results)
    # stopped after three rows, the fourth cut by the kill: --resume runs the other five
    (out / "results.jsonl").write_text("\n".join(lines[:4]) + "\n" + lines[4][:50])
    argv = [*run.args[3:], "--no-progress"]  # the same command, in this process
    assert main([*argv, "--resume"]) == 0
    again = capsys.readouterr()
    assert f"{len(results)} evaluations (3 read back from results.jsonl)" in again.out
    assert json.loads((out / "results.json").read_text()) == results
    assert len((out / "results.jsonl").read_text().splitlines()) == 1 + len(results)
    # another suite's journal is not resumed
    assert main([*argv[:-4], "--agents", "two-dof", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resume: " in err and "another suite" in err


def test_fixed_source_holds_the_key_and_keeps_drawing_the_rest():
    src = load_scenario_or_distribution("test")
    fixed = fixed_source(src, "plant.K_N", 0.5)
    rng = np.random.default_rng(0)
    draws = [fixed.sample(rng) for _ in range(5)]
    assert all(d.plant.K_N == 0.5 for d in draws)
    assert len({d.reference.freq_hz for d in draws}) == 5
    wide = fixed_source(src, "backlash_width", 0.45)
    d = wide.sample(rng)
    assert d.backlash.enabled and d.backlash.delta1 - d.backlash.delta2 == pytest.approx(0.45)


def test_bad_suites_name_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TINY.replace("headline: [case2, test]", "headline: [case9]"))
    with pytest.raises(ConfigError, match="headline"):
        load_bench_config(bad)
    bad.write_text(TINY.replace("key: plant.K_N", "key: plant.mass"))
    with pytest.raises(ConfigError, match="key"):
        load_bench_config(bad)


def test_quick_family_headings_say_how_many_episodes_ran(tmp_path):
    from train.bench.config import suite_runs
    from train.bench.report import family_markdown
    from train.bench.summary import BenchResult

    suite = tmp_path / "fam.yaml"
    suite.write_text(
        "agents: [dob]\nheadline: [case2]\n"
        "scenarios:\n  - {name: case2, scenario: case2, episodes: 1, settle: 5.0}\n"
        "families:\n  - {name: steps, scenario: family_steps, episodes: 30, settle: 1.0}\n"
        "family_base: dob\nquick: {episodes: 7, sweep_episodes: 2, sweep_points: 2}\n"
    )
    cfg = load_bench_config(str(suite))
    for quick, want in ((True, 7), (False, 30)):
        (ran,) = [run.episodes for name, _, run, _ in suite_runs(cfg, quick) if name == "steps"]
        assert ran == want
        row = {
            "agent": "dob", "family": "steps", "scenario": "steps", "episodes": ran,
            "metrics": {"rms_e_settled": {"mean": 0.01, "ci95": [0.009, 0.011]},
                        "diverged_fraction": 0.0, "hf_power_fraction": 0.0, "hf_rms_u": 0.0},
        }  # fmt: skip
        per_episode = {("dob", "steps"): np.full((1, ran), 0.01)}
        for results in ([row], []):  # the rows' count, or the suite's when none ran
            res = BenchResult(results, per_episode, {}, {}, 0.0, cfg, quick, {})
            assert f"### steps (`family_steps`, {want} episodes)" in family_markdown(res)


@pytest.mark.parametrize(
    ("entry", "field", "message"),
    [
        (
            "{name: case2, scenario: case2, episodes: 1, settle: 10.0}",
            "scenarios[1] (case2).settle",
            "10 s leaves no sample of the 10 s episodes of case2",
        ),
        (
            "{name: mine, scenario: no_such_scenario, episodes: 1}",
            "scenarios[1] (mine).scenario",
            "cannot read",
        ),
        (
            "{name: short, scenario: test, episodes: 1, settle: -1}",
            "scenarios[1] (short).settle",
            "expected seconds >= 0",
        ),
    ],
)
def test_a_bad_suite_entry_is_named_before_the_output_folder_exists(
    tmp_path, capsys, entry, field, message
):
    suite = tmp_path / "suite.yaml"
    suite.write_text(
        "agents: [dob:none]\nheadline: [case1]\nscenarios:\n"
        f"  - {{name: case1, scenario: case1, episodes: 1, settle: 5.0}}\n  - {entry}\n"
    )
    out = tmp_path / "bench"
    assert main(["bench", "--suite", str(suite), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"dob bench: error: {field}: {message}"), err
    assert len(err.splitlines()) == 1
    assert not out.exists()
