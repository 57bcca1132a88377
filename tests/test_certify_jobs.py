"""``dob certify --jobs N``: the training seeds in worker processes give the certificate of one
process, and an error inside a worker is one line and exit 2."""

from __future__ import annotations

import json
import shutil

import pytest

from agents.registry import learned_seeds, load_agent_seeds
from train.certify.report import write_certificate
from train.certify.run import CertifyOptions, certify
from train.cli import main

#: The smallest certificate that still has every stage (episodes, margins, exponents).
TINY = ["--episodes", "1", "--points", "2", "--kn-points", "2", "--max-delay", "2"]


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """A folder of two training seeds (``dob train``'s layout), and case2 cut to 0.3 s."""
    root = tmp_path_factory.mktemp("certify_jobs")
    for run in learned_seeds("residual")[:2]:
        shutil.copytree(run, root / "residual2" / run.name)
    short = root / "short.yaml"
    short.write_text("base: case2\noverrides:\n  duration: 0.3\n")
    return str(root / "residual2"), str(short)


def _argv(agent: str, scenario: str, jobs: int, *more: str) -> list[str]:
    return ["certify", "--agent", agent, "--trust", "--scenarios", scenario, *TINY,
            "--jobs", str(jobs), "--no-progress", *more]  # fmt: skip


def _without_time(path) -> dict:
    cert = json.loads(path.read_text())
    assert cert.pop("seconds") > 0.0
    return cert


def test_two_workers_write_the_certificate_of_one_process(two_seeds, tmp_path):
    agent, short = two_seeds
    one_dir, two_dir = tmp_path / "jobs1", tmp_path / "jobs2"
    assert main(_argv(agent, short, 1, "--out", str(one_dir))) == 0
    # the same through the function, for the progress calls: every stage once, in order
    calls = []
    opts = CertifyOptions(scenarios=(short,), episodes=1, points=2, kn_points=2, max_delay=2)
    seeds = load_agent_seeds(agent, trust=True)
    cert = certify(seeds, opts, jobs=2, spec=agent, trust=True, progress=lambda *c: calls.append(c))
    assert [c[:2] for c in calls] == [(k, 5) for k in range(1, 6)]
    assert calls[-1][2] == "base loop"
    two_dir.mkdir()
    write_certificate(cert, two_dir)
    one, two = (_without_time(d / "certificate.json") for d in (one_dir, two_dir))
    # each seed in its place (a pool that swapped them would fail here too)
    assert [s["training_seeds"] for s in one["seeds"]] == [[0], [1]]
    assert one["seeds"][0]["jacobian"] != one["seeds"][1]["jacobian"]
    assert two == one
    report = {d: (d / "report.md").read_text().splitlines() for d in (one_dir, two_dir)}
    assert [x for x in report[two_dir] if not x.startswith("- time:")] == [
        x for x in report[one_dir] if not x.startswith("- time:")
    ]


def test_an_error_in_a_worker_is_one_line_and_exit_2(two_seeds, tmp_path, capsys):
    agent, _ = two_seeds
    blip = tmp_path / "blip.yaml"  # loads, but no agent can run it: raised in the workers
    blip.write_text("base: case2\noverrides:\n  duration: 0.005\n")
    assert main(_argv(agent, str(blip), 2)) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err]
    assert err.startswith("dob certify: error: scenario: duration 0.005 s")
