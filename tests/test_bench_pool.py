"""``dob bench --jobs N``: the same results as one process, in the same order, and a run
stopped by SIGTERM or SIGKILL keeps whole rows, leaves no worker behind and resumes to
the same results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bench_suites import TINY

from train.bench.journal import BenchJournal
from train.cli import main
from train.evaluation.workers import (
    EVALUATE_POOL_MIN_EPISODES,
    POOL_MIN_EPISODES,
    auto_jobs,
    check_jobs,
    default_jobs,
)

ROOT = Path(__file__).resolve().parents[1]


def _argv(suite: Path, out: Path, jobs: int) -> list[str]:
    return ["bench", "--suite", str(suite), "--out", str(out), "--jobs", str(jobs), "--no-progress"]


def _report_numbers(out: Path) -> str:
    """report.md without its line of wall time (the one thing --jobs may change)."""
    lines = (out / "report.md").read_text().splitlines()
    return "\n".join(x for x in lines if " evaluations in " not in x)


@pytest.fixture(scope="module")
def one_process(tmp_path_factory):
    """The tiny suite run with --jobs 1: the reference."""
    root = tmp_path_factory.mktemp("jobs1")
    suite = root / "tiny.yaml"
    suite.write_text(TINY)
    assert main(_argv(suite, root / "out", 1)) == 0
    return suite, root / "out"


def test_two_workers_give_the_results_and_order_of_one_process(one_process, tmp_path):
    suite, ref = one_process
    out = tmp_path / "out"
    assert main(_argv(suite, out, 2)) == 0
    # every row of the journal, byte for byte, in the same order; the same report numbers
    assert (out / "results.jsonl").read_bytes() == (ref / "results.jsonl").read_bytes()
    assert (out / "results.json").read_bytes() == (ref / "results.json").read_bytes()
    assert (out / "results.csv").read_bytes() == (ref / "results.csv").read_bytes()
    assert _report_numbers(out) == _report_numbers(ref)
    assert len(json.loads((out / "results.json").read_text())) == 2 * 5


def test_journal_rewrite_puts_rows_finished_out_of_order_back_in_suite_order(tmp_path):
    header = {"suite": {"name": "x"}, "quick": False}
    keys = [("a", "case2"), ("b", "case2"), ("a", "test"), ("b", "test")]

    def row(agent, label):
        entry = {"agent": agent, "scenario": label, "metrics": {"x": 0.1 + len(label)}}
        return BenchJournal.row(entry, label, np.array([0.25, np.nan]))

    for d in ("one", "two"):
        (tmp_path / d).mkdir()
    in_order = BenchJournal(tmp_path / "one", header)
    for k in keys:
        in_order.append(row(*k))
    shuffled = BenchJournal(tmp_path / "two", header)
    for k in (keys[2], keys[0], keys[3], keys[1]):
        shuffled.append(row(*k))
    assert shuffled.path.read_bytes() != in_order.path.read_bytes()
    shuffled.rewrite(keys)
    assert shuffled.path.read_bytes() == in_order.path.read_bytes()
    again = BenchJournal(tmp_path / "two", header, resume=True)
    assert list(again.done) == keys


def test_workers_by_default_only_where_they_pay_for_their_start_up():
    assert auto_jobs(POOL_MIN_EPISODES - 1) == 1
    assert auto_jobs(POOL_MIN_EPISODES) == default_jobs()
    assert auto_jobs(EVALUATE_POOL_MIN_EPISODES - 1, EVALUATE_POOL_MIN_EPISODES) == 1


def test_jobs_must_be_a_positive_integer():
    assert check_jobs(None) == default_jobs() >= 1
    assert check_jobs(3) == 3
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="--jobs"):
            check_jobs(bad)


def _children(pid: int) -> set[int]:
    """Pids of the live processes whose parent is ``pid`` (Linux /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _stop_after(argv: list[str], journal: Path, rows: int, sig: int) -> set[int]:
    """Run ``dob argv``; once ``journal`` holds ``rows`` rows, send ``sig``. The workers."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "train.cli", *argv],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 240
    workers: set[int] = set()
    try:
        while not journal.is_file() or len(journal.read_bytes().splitlines()) < 1 + rows:
            if proc.poll() is not None:
                raise AssertionError(f"dob bench ended first: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"fewer than {rows} rows within 240 s")
            workers |= _children(proc.pid)
            time.sleep(0.02)
        workers |= _children(proc.pid)
        os.kill(proc.pid, sig)
    finally:
        proc.wait(timeout=60)
        proc.stderr.close()
    # SIGTERM: the main process stops its workers and exits as on Ctrl-C; SIGKILL: at once
    assert proc.returncode == (130 if sig == signal.SIGTERM else -sig), proc.returncode
    assert workers, "no worker process seen"
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)], "a worker outlived the bench"
    return workers


@pytest.mark.slow  # three runs of two workers: about 50 s on a loaded 2-core machine
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_stopped_runs_keep_whole_rows_leave_no_worker_and_resume_to_the_same_results(
    one_process, tmp_path
):
    suite, ref = one_process
    out = tmp_path / "out"
    argv = [*_argv(suite, out, 2)]
    journal = out / "results.jsonl"
    _stop_after(argv, journal, 2, signal.SIGTERM)  # Ctrl-C alike: the main process stops
    lines = journal.read_bytes().splitlines()
    assert len(lines) >= 3 and all(json.loads(x) for x in lines)  # only whole rows
    kept = len(lines) - 1
    if kept < 9:
        _stop_after([*argv, "--resume"], journal, kept + 1, signal.SIGKILL)  # no clean-up
    assert main([*argv, "--resume"]) == 0
    assert (out / "results.json").read_bytes() == (ref / "results.json").read_bytes()
    assert (out / "results.jsonl").read_bytes() == (ref / "results.jsonl").read_bytes()
    assert _report_numbers(out) == _report_numbers(ref)


def test_training_seeds_and_batches_in_workers_give_the_episodes_of_one_process(tmp_path):
    from agents.registry import learned_seeds, load_agent_seeds
    from train.evaluation.evaluate import run_seeds, run_seeds_in_workers

    # a folder of two of the shipped residual's training seeds (each worker loads both)
    folder = tmp_path / "two_seeds"
    folder.mkdir()
    for k in (0, 1):
        (folder / f"seed_{k}").symlink_to(learned_seeds("residual")[k], target_is_directory=True)
    seeds = load_agent_seeds(folder, trust=True)
    assert len(seeds) == 2
    # two batches of episodes (2 and 1) of both training seeds: two worker tasks
    here = run_seeds(seeds, "test", 3, 7, batch=2)
    done = []
    there = run_seeds_in_workers(
        str(folder), seeds, "test", 3, 7, jobs=2, trust=True, batch=2, progress=done.append
    )
    assert sorted(done) == [2.0, 4.0]  # one call per finished task: its episodes x seeds
    for a, b in zip(here, there, strict=True):
        assert a.agent == b.agent and a.seed == b.seed and a.scenarios == b.scenarios
        for key in ("t", "e", "action", "correction", "n_valid", "diverged"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for g, h in zip(a.gains, b.gains, strict=True):
            np.testing.assert_array_equal(g, h)


@pytest.mark.slow  # two processes that each load five policies, and their workers
def test_dob_evaluate_jobs_2_prints_the_json_of_jobs_1():
    outs = []
    for jobs in ("1", "2"):
        # two batches of episodes (64 and 1): two worker tasks with --jobs 2
        argv = ["evaluate", "--agent", "residual", "--scenario", "test", "--episodes", "65"]
        proc = subprocess.run(
            [sys.executable, "-m", "train.cli", *argv, "--json", "--jobs", jobs],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append(proc.stdout)
    assert outs[0] == outs[1] and json.loads(outs[0])["training_seeds"]
