"""A benchmark suite is checked whole when it is loaded, before anything runs: entry names
that are safe as file names (``../../pwned`` ran every evaluation, then failed writing
``family_../../.pwned.tmp...png``), no name listed twice (a fresh run read its own duplicate
rows back), and a ``family_base`` among the agents (else the family table was all "n/a")."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from dob_env.errors import ConfigError
from train.bench.config import check_name, load_bench_config
from train.cli import main

SUITE = {
    "agents": ["dob", "two-dof"],
    "headline": ["case2"],
    "scenarios": [{"name": "case2", "scenario": "case2", "episodes": 1, "settle": 5.0}],
    "sweeps": [
        {"name": "K_N", "scenario": "test", "key": "plant.K_N", "values": [0.5, 1.5], "episodes": 1}
    ],
    "families": [{"name": "steps", "scenario": "family_steps", "episodes": 2, "settle": 1.0}],
    "family_base": "two-dof",
}


def _suite(tmp_path: Path, **change) -> Path:
    data = {**SUITE, **change}
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _family(name):
    return [{"name": name, "scenario": "family_steps", "episodes": 2}]


CASE2 = SUITE["scenarios"][0]
CASES = [
    ("family ../../pwned", {"families": _family("../../pwned")}, r"families\[0\]\.name", "expected a name of letters"),
    ("scenario a/b", {"scenarios": [CASE2, {**CASE2, "name": "a/b"}]}, r"scenarios\[1\]\.name", "expected a name of letters"),
    ("sweep ..", {"sweeps": [{**SUITE["sweeps"][0], "name": ".."}]}, r"sweeps\[0\]\.name", "expected a name"),
    ("sweep with =", {"sweeps": [{**SUITE["sweeps"][0], "name": "K=1"}]}, r"sweeps\[0\]\.name", "expected a name"),
    ("empty name", {"families": _family("")}, r"families\[0\]\.name", "expected a name"),
    ("name of 65 characters", {"families": _family("x" * 65)}, r"families\[0\]\.name", "at most 64"),
    ("scenario twice", {"scenarios": [CASE2, CASE2]}, "scenarios", "'case2' is listed twice"),
    ("family twice", {"families": _family("steps") * 2}, "families", "'steps' is listed twice"),
    ("family named as a scenario", {"families": _family("case2")}, "families", "distinct from the scenarios'"),
    ("sweep twice", {"sweeps": [SUITE["sweeps"][0]] * 2}, "sweeps", "'K_N' is listed twice"),
    ("sweep value twice", {"sweeps": [{**SUITE["sweeps"][0], "values": [0.5, 0.5000001]}]}, r"sweeps\.K_N\.values", "'0.5' is listed twice"),
    ("agent twice", {"agents": ["dob", "two-dof", "dob"]}, "agents", "'dob' is listed twice"),
    ("family_base not an agent", {"family_base": "residual"}, "family_base", "'residual', which every family's ratios are taken against, is not among the agents"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("change", "field", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_a_bad_suite_fails_at_load_naming_the_field(tmp_path, change, field, text):
    with pytest.raises(ConfigError) as info:
        load_bench_config(_suite(tmp_path, **change))
    assert re.fullmatch(field, info.value.field), str(info.value)
    assert text in info.value.message, str(info.value)


def test_the_default_suite_and_a_family_base_among_the_agents_load(tmp_path):
    load_bench_config("default")
    cfg = load_bench_config(_suite(tmp_path))
    assert cfg.family_base in cfg.agents
    # without families, family_base is not used and need not be an agent
    assert load_bench_config(_suite(tmp_path, families=[], agents=["dob"])).agents == ("dob",)


def test_names_are_checked_again_before_they_become_file_names(tmp_path):
    from train.bench.figures import _named

    assert _named(tmp_path, "family", "steps") == tmp_path / "family_steps.png"
    with pytest.raises(ConfigError, match=r"^family figure: expected a name"):
        _named(tmp_path, "family", "../../pwned")
    assert check_name("x", "K_N-1.5+a") == "K_N-1.5+a"


def _refused(argv, capsys, monkeypatch, field):
    import train.bench.row as bench

    def never(*args, **kwargs):
        raise AssertionError("an evaluation ran before the suite was checked")

    monkeypatch.setattr(bench, "evaluate_row", never)
    assert main([*argv, "--no-progress"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert captured.out == "" and len(lines) == 1, captured.err
    assert lines[0].startswith(f"dob bench: error: {field}: "), lines[0]


def test_dob_bench_refuses_a_bad_suite_before_running_or_writing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "bench"
    suite = _suite(tmp_path, families=_family("../../pwned"))
    _refused(
        ["bench", "--suite", str(suite), "--out", str(out)],
        capsys,
        monkeypatch,
        r"families[0].name",
    )
    assert not out.exists()
    suite = _suite(tmp_path, scenarios=[CASE2, CASE2])
    _refused(["bench", "--suite", str(suite), "--out", str(out)], capsys, monkeypatch, "scenarios")
    assert not out.exists()
    # --agents without the family base: refused too, naming it
    suite = _suite(tmp_path)
    argv = ["bench", "--suite", str(suite), "--out", str(out), "--agents", "dob"]
    _refused(argv, capsys, monkeypatch, "family_base")
    assert not out.exists()
