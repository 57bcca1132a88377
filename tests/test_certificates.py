"""Stored certificates: used only for the files they measured, reduced to the bench's cells."""

from __future__ import annotations

import copy
import json

import pytest

from agents.classical import TwoDofAgent
from agents.learned import SHIPPED_DIR
from agents.linear import LinearFeedbackAgent
from agents.registry import LEARNED, learned_seeds, load_agent_seeds
from dob_env.errors import ConfigError
from train.bench.certificates import (
    CERTIFICATE_FILE,
    CERTIFICATE_FOLDER,
    agent_certificate,
    certificate_cells,
    read_certificate,
)
from train.bench.report import certificate_markdown
from train.bench.summary import BenchResult
from train.certify.run import CertifyOptions, certify

QUICK = {"episodes": 2, "points": 4, "kn_points": 3, "max_delay": 15}


class _FilesAgent(LinearFeedbackAgent):
    """A linear policy that says which (made-up) files it was loaded from."""

    def __init__(self, gain: float, files: dict[str, str]) -> None:
        super().__init__({"tracking_error": gain}, action_scale=5.0, loop={"control_dt": 1e-3})
        self._files = files

    @property
    def model_files(self) -> dict[str, str]:
        return dict(self._files)


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A folder of two 'seeds' with their certificate stored as ``dob certify --out`` writes it."""
    root = tmp_path_factory.mktemp("agent")
    short = root / "short.yaml"
    short.write_text("base: case2\noverrides:\n  duration: 0.3\n")
    agents = [_FilesAgent(4.0, {"m.zip": "aa"}), _FilesAgent(-2.0, {"m.zip": "bb"})]
    options = CertifyOptions(scenarios=(str(short),), **QUICK)
    cert = certify(agents, options)
    (root / CERTIFICATE_FOLDER).mkdir()
    (root / CERTIFICATE_FOLDER / CERTIFICATE_FILE).write_text(json.dumps(cert))
    return root, agents, options, cert


def test_a_stored_certificate_serves_the_files_it_measured_and_only_those(stored):
    root, agents, _, cert = stored
    got = agent_certificate(root, agents)
    assert got["status"] == "stored" and got["source"].endswith(CERTIFICATE_FILE)
    assert {k: got[k] for k in certificate_cells(cert)} == certificate_cells(cert)
    # one of its seeds: that seed's figures
    one = agent_certificate(root, agents[1:])
    only = cert | {"seeds": cert["seeds"][1:], "models": cert["models"][1:]}
    assert {k: one[k] for k in certificate_cells(only)} == certificate_cells(only)
    # a retrained model (another hash) is not served the old certificate
    other = agent_certificate(root, [_FilesAgent(4.0, {"m.zip": "cc"})])
    assert other["status"] == "missing"
    assert "measured other model files" in other["reason"] and "dob certify" in other["reason"]


def test_a_computed_certificate_has_the_stored_ones_cells(stored, tmp_path):
    root, agents, options, _ = stored
    out = tmp_path / "cert"
    got = agent_certificate(tmp_path, agents, compute=True, options=options, out=out)
    assert got["status"] == "computed" and (out / CERTIFICATE_FILE).is_file()
    want = agent_certificate(root, agents)
    assert {k: v for k, v in got.items() if k not in ("status", "source")} == {
        k: v for k, v in want.items() if k not in ("status", "source")
    }


def test_cells_report_the_worst_seed_and_every_bar_missed(stored):
    _, _, _, cert = stored
    bad = copy.deepcopy(cert)
    a, b = bad["seeds"]
    a["at_median_jacobian"].update(disk_margin=0.7, delay_margin_samples=5, stable_kn=[0.1, 3.0])
    b["at_median_jacobian"].update(disk_margin=0.4, delay_margin_samples=9, stable_kn=[0.3, 2.0])
    b["at_median_jacobian"]["kn_set_inside"] = False
    b["targets"].update(disk_margin_ratio=0.55, disk_margin_ratio_ok=False, kn_set_inside=False)
    a["lyapunov"]["positive_fraction"], b["lyapunov"]["positive_fraction"] = 0.25, 0.0
    cells = certificate_cells(bad)
    assert cells["disk_margin"] == 0.4 and cells["delay_margin_samples"] == 5
    assert cells["stable_kn"] == [0.3, 2.0] and not cells["kn_set_inside"]
    assert cells["disk_margin_ratio"] == 0.55 and cells["positive_lyapunov_fraction"] == 0.25
    assert not cells["meets_bars"] and len(cells["failed"]) == 2
    b["at_median_jacobian"]["stable_kn"] = [None, 2.0]  # unstable at K̄N somewhere
    assert certificate_cells(bad)["stable_kn"] is None


def test_the_bench_prints_the_certificate_beside_each_agent(stored):
    root, agents, _, _ = stored
    cells = {
        "lin": agent_certificate(root, agents),
        "two-dof": agent_certificate("two-dof", [TwoDofAgent()]),
    }
    res = BenchResult([], {}, {}, {}, 0.0, None, False, {}, certificates=cells)
    text = certificate_markdown(res)
    assert "| lin | stored (2 seeds, 2 episodes/distribution) |" in text
    assert "| two-dof | not certifiable: classical" in text


def test_a_damaged_certificate_is_an_error_naming_it(tmp_path):
    path = tmp_path / CERTIFICATE_FILE
    path.write_text('{"models": [], "base": {}, "seeds": [')
    with pytest.raises(ConfigError, match="not JSON") as info:
        read_certificate(path)
    assert info.value.field == "certificate"
    path.write_text('{"models": [{}], "base": {}, "seeds": []}')
    with pytest.raises(ConfigError, match="1 models for 0 seeds"):
        read_certificate(path)


def test_gain_classical_and_recurrent_agents_are_not_certifiable():
    assert agent_certificate("two-dof", [TwoDofAgent()])["status"] == "not certifiable"
    gain = load_agent_seeds("cmaes")
    assert "gain agent" in agent_certificate("cmaes", gain)["reason"]


@pytest.mark.parametrize("name", [n for n in LEARNED if n not in ("residual_lstm", "gain")])
def test_every_shipped_mlp_residual_has_a_certificate_of_its_files(name):
    # a model retrained or replaced without `dob certify --out` fails here
    path = SHIPPED_DIR / name / CERTIFICATE_FOLDER / CERTIFICATE_FILE
    cert = read_certificate(path)
    assert len(cert["models"]) == len(learned_seeds(name))
    got = agent_certificate(name, load_agent_seeds(name))
    assert got["status"] == "stored", got["reason"]
    assert got["episodes"] == CertifyOptions().episodes  # dob certify's default settings


def _every_float(obj, value):
    """``obj`` with every float replaced by ``value``."""
    if isinstance(obj, float):
        return value
    if isinstance(obj, dict):
        return {k: _every_float(v, value) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_every_float(v, value) for v in obj]
    return obj


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_certificate_of_non_finite_numbers_is_refused_at_load_naming_the_field(
    stored, tmp_path, value
):
    _, _, _, cert = stored
    path = tmp_path / CERTIFICATE_FILE
    path.write_text(json.dumps(_every_float(cert, value)))  # NaN / Infinity, as JSON allows
    with pytest.raises(ConfigError, match="is damaged") as info:
        read_certificate(path)
    assert info.value.field.startswith("certificate.")
    where = info.value.field.removeprefix("certificate.")
    node = cert  # the field names a number of the certificate
    for part in where.replace("[", ".").replace("]", "").split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    assert isinstance(node, float)
    one = copy.deepcopy(cert)
    one["seeds"][1]["at_median_jacobian"]["disk_margin"] = value
    path.write_text(json.dumps(one))
    with pytest.raises(ConfigError) as info:
        read_certificate(path)
    assert info.value.field == "certificate.seeds[1].at_median_jacobian.disk_margin"


def test_a_stable_range_prints_the_digits_that_show_it_misses_the_kn_set(stored):
    from train.certify.report import format_table
    from train.cli.evaluate import certificate_line
    from train.evaluation.formatting import format_against, format_range

    assert format_range([0.25138, 2.55]) == "[0.25, 2.55]"
    assert format_range([0.25138, 2.55], [0.25, 1.75]) == "[0.251, 2.550]"
    assert format_range([0.2500004, 1.75], [0.25, 1.75]) == "[0.2500004, 1.7500000]"
    assert format_range([0.25, 1.75], [0.25, 1.75]) == "[0.25, 1.75]"  # equal: no more digits
    assert format_range([0.2, 1.8], [0.25, 1.75]) == "[0.20, 1.80]"
    # the disk-margin ratio against its bar of 0.8 likewise
    assert format_against(0.7996, 0.8) == "0.7996" and format_against(0.85, 0.8) == "0.85"
    assert format_against(0.8, 0.8) == "0.80"
    *_, cert = stored
    bad = copy.deepcopy(cert)
    lo, hi = bad["settings"]["kn_set"]
    for s in bad["seeds"]:
        s["at_median_jacobian"].update(stable_kn=[lo + 0.00138, hi + 0.8], kn_set_inside=False)
        s["targets"]["kn_set_inside"] = False
    cells = certificate_cells(bad) | {"status": "stored", "reason": None, "source": "x"}
    shown = format_range([lo + 0.00138, hi + 0.8], [lo, hi])
    assert shown.startswith(f"[{lo + 0.00138:.3f}, ")
    line = certificate_line(cells)
    assert f"stable K_N {shown}" in line and "K_N set not inside the stable range" in line
    cells["disk_margin_ratio"] = 0.7996
    res = BenchResult([], {}, {}, {}, 0.0, None, False, {}, certificates={"lin": cells})
    assert f"| {shown} / " in certificate_markdown(res)
    assert "(0.7996×)" in certificate_markdown(res)
    assert shown in format_table(bad)


def test_dob_evaluate_refuses_a_certificate_of_nans_in_one_line(tmp_path, capsys, monkeypatch):
    # it printed "disk margin nan (base nan)" and exit 0
    import shutil

    import train.cli.evaluate as cmd
    from train.cli import main

    root = tmp_path / "COPY"
    shutil.copytree(SHIPPED_DIR / "residual" / "seed_0", root / "seed_0")
    shipped = SHIPPED_DIR / "residual" / CERTIFICATE_FOLDER / CERTIFICATE_FILE
    (root / CERTIFICATE_FOLDER).mkdir()
    nans = _every_float(json.loads(shipped.read_text()), float("nan"))
    (root / CERTIFICATE_FOLDER / CERTIFICATE_FILE).write_text(json.dumps(nans))

    def never(*args, **kwargs):
        raise AssertionError("evaluated before the certificate was checked")

    monkeypatch.setattr(cmd, "evaluate", never)
    argv = ["evaluate", "--agent", str(root), "--trust", "--scenario", "case2", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dob evaluate: error: certificate.")
    assert "is damaged" in err and "is nan" in err
