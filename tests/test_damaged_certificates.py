"""A damaged stored certificate (a figure of the wrong type, e.g. its margins as strings) is
refused when it is read, naming the field, before any evaluation: ``dob evaluate`` and
``dob bench`` print one line and exit 2 (they printed a traceback after every evaluation,
and the bench wrote no report)."""

from __future__ import annotations

import copy
import json
import re
import shutil
from pathlib import Path

import pytest

from agents.learned import SHIPPED_DIR
from dob_env.errors import ConfigError
from train.bench.certificates import CERTIFICATE_FILE, CERTIFICATE_FOLDER, read_certificate
from train.cli import main

SHIPPED = sorted(SHIPPED_DIR.glob(f"*/{CERTIFICATE_FOLDER}/{CERTIFICATE_FILE}"))
RESIDUAL = SHIPPED_DIR / "residual" / CERTIFICATE_FOLDER / CERTIFICATE_FILE


def _damage(cert: dict, key: str, value) -> dict:
    """``cert`` with the dotted ``key`` (``seeds.1.x`` indexes a list) set to ``value``."""
    out = copy.deepcopy(cert)
    *parents, last = key.split(".")
    node = out
    for part in parents:
        node = node[int(part)] if isinstance(node, list) else node[part]
    index = int(last) if isinstance(node, list) else last
    if value is KeyError:
        del node[index]
    else:
        node[index] = value
    return out


def test_every_shipped_certificate_passes_the_check():
    assert RESIDUAL in SHIPPED  # the one shipped MLP residual agent (residual_lstm has none)
    for path in SHIPPED:
        read_certificate(path)


# (dotted key, damaged value, the field named, the start of what it says it expected)
CASES = [
    ("base.disk_margin", "0.63", r"base\.disk_margin", "a number or null"),
    ("seeds.0.at_median_jacobian.disk_margin", "0.57", r"seeds\[0\]\.at_median_jacobian\.disk_margin", "a number or null"),
    ("seeds.3.at_median_jacobian.delay_margin_samples", 8.5, r"seeds\[3\]\.at_median_jacobian\.delay_margin_samples", "an integer"),
    ("seeds.1.at_median_jacobian.stable_kn", ["0.4", 2.4], r"seeds\[1\]\.at_median_jacobian\.stable_kn", "null or \\[low, high\\]"),
    ("seeds.0.at_median_jacobian.kn_set_inside", "yes", r"seeds\[0\]\.at_median_jacobian\.kn_set_inside", "true or false"),
    ("seeds.0.targets.disk_margin_ratio", True, r"seeds\[0\]\.targets\.disk_margin_ratio", "a number or null"),
    ("seeds.2.targets.no_positive_exponent", 1, r"seeds\[2\]\.targets\.no_positive_exponent", "true or false or null"),
    ("seeds.4.lyapunov.positive_fraction", None, r"seeds\[4\]\.lyapunov\.positive_fraction", "a number"),
    ("seeds.0.lyapunov", KeyError, r"seeds\[0\]\.lyapunov", "an object"),
    ("seeds.0.lipschitz.small_gain", [], r"seeds\[0\]\.lipschitz\.small_gain", "an object or null"),
    ("settings.kn_set", [0.25], r"settings\.kn_set", "null or \\[low, high\\]"),
    ("models.2", ["best_model.zip"], r"models\[2\]", "an object of file name to SHA-256"),
]  # fmt: skip


@pytest.mark.parametrize(("key", "value", "field", "want"), CASES, ids=[c[0] for c in CASES])
def test_a_field_of_the_wrong_type_is_refused_naming_it(tmp_path, key, value, field, want):
    path = tmp_path / CERTIFICATE_FILE
    path.write_text(json.dumps(_damage(json.loads(RESIDUAL.read_text()), key, value)))
    with pytest.raises(ConfigError) as info:
        read_certificate(path)
    assert re.fullmatch(rf"certificate\.{field}", info.value.field), str(info.value)
    assert re.match(
        rf"{re.escape(str(path))} is damaged: expected {want}, got ", info.value.message
    )
    assert "\n" not in str(info.value) and len(str(info.value)) < 300


@pytest.fixture(scope="module")
def damaged_agent(tmp_path_factory) -> Path:
    """One seed of ``residual`` with the shipped certificate, its margins as strings."""
    root = tmp_path_factory.mktemp("damaged") / "COPY"
    shutil.copytree(SHIPPED_DIR / "residual" / "seed_0", root / "seed_0")
    cert = json.loads(RESIDUAL.read_text())
    for seed in cert["seeds"]:
        m = seed["at_median_jacobian"]
        m["disk_margin"] = str(m["disk_margin"])
    (root / CERTIFICATE_FOLDER).mkdir()
    (root / CERTIFICATE_FOLDER / CERTIFICATE_FILE).write_text(json.dumps(cert))
    return root


def _one_line_exit_2(argv, capsys, command):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith(
        f"dob {command}: error: certificate.seeds[0].at_median_jacobian.disk_margin: "
    )
    shipped = json.loads(RESIDUAL.read_text())["seeds"][0]["at_median_jacobian"]["disk_margin"]
    assert f'is damaged: expected a number or null, got "{str(shipped)[:5]}' in lines[0]
    return captured.out


def test_dob_evaluate_refuses_it_before_the_episodes(damaged_agent, capsys, monkeypatch):
    import train.cli.evaluate as cmd

    def never(*args, **kwargs):
        raise AssertionError("evaluated before the certificate was checked")

    monkeypatch.setattr(cmd, "evaluate", never)
    argv = ["evaluate", "--agent", str(damaged_agent), "--trust", "--scenario", "case2"]
    assert _one_line_exit_2([*argv, "--no-progress"], capsys, "evaluate") == ""


def test_dob_bench_refuses_it_before_any_evaluation(damaged_agent, capsys, monkeypatch, tmp_path):
    import train.bench.row as bench

    def never(*args, **kwargs):
        raise AssertionError("evaluated before the certificate was checked")

    monkeypatch.setattr(bench, "evaluate_row", never)
    out = tmp_path / "bench"
    argv = ["bench", "--quick", "--agents", "two-dof", str(damaged_agent), "--trust"]
    _one_line_exit_2([*argv, "--out", str(out), "--no-progress"], capsys, "bench")
    assert not (out / "report.md").exists() and not (out / "results.jsonl").exists()
