"""``dob simulate``: JSON and table output, controller choices, plots and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from dob_env import designs, resources
from dob_env.designs import load_design, save_design
from dob_env.sim.scenarios import SCENARIO_DIR, load_scenario
from dob_env.sim.simulation import simulate
from train.cli import main

CASE1 = str(SCENARIO_DIR / "case1.yaml")
SHORT = ["--set", "duration=0.5"]


def _json(capsys, argv):
    assert main(["simulate", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("controller", ["none", "l0", "paper"])
def test_json_reports_the_metrics_of_simulate(capsys, controller):
    out = _json(capsys, ["--scenario", CASE1, "--controller", controller, *SHORT])
    s = load_scenario(CASE1, ["duration=0.5"])
    L = designs.resolve_controller(controller, s.augmented_system())
    ref = simulate(s, L)
    for key in ("rms_e", "max_abs_e", "rms_u", "rms_v"):
        assert out[key] == pytest.approx(getattr(ref, key), rel=1e-12)
    assert out["diverged"] is False
    assert out["controller"] == controller
    assert (out["L"] is None) == (controller == "none")


def test_l0_is_the_pole_placement_of_the_paper(capsys):
    out = _json(capsys, ["--scenario", "case1", "--controller", "l0", *SHORT])
    aug = load_scenario("case1").augmented_system()
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(aug.error_matrix(out["L"])).real), designs.L0_POLES[::-1]
    )


def test_design_file_path_is_accepted(capsys, tmp_path):
    path = save_design(tmp_path / "mine.yaml", load_design("paper") * 1.01)
    out = _json(capsys, ["--scenario", "case2", "--controller", str(path), *SHORT])
    np.testing.assert_allclose(out["L"], load_design("paper") * 1.01)


def test_set_overrides_reach_the_simulation(capsys):
    out = _json(capsys, ["--scenario", "case2", "--set", "plant.K_N=1.4", *SHORT])
    assert out["K_N"] == 1.4 and out["duration"] == 0.5 and out["backlash"] is True


def test_diverged_run_reports_null_metrics_and_the_time(capsys):
    out = _json(capsys, ["--scenario", "case1", "--set", "controller.num=[-12.5, -5.0]", *SHORT])
    assert out["diverged"] is True
    assert out["rms_e"] is None and 0 < out["diverged_at"] < 0.5


def test_table_output_lists_the_metrics(capsys):
    assert main(["simulate", "--scenario", "case1", *SHORT]) == 0
    text = capsys.readouterr().out
    for key in ("rms_e", "max_abs_e", "rms_u", "rms_v", "diverged"):
        assert key in text


def test_plot_writes_a_png(capsys, tmp_path):
    png = tmp_path / "sub" / "e.png"
    out = _json(capsys, ["--scenario", "case2", *SHORT, "--plot", str(png)])
    assert out["plot"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_nlp_design_says_how_to_create_it(capsys, tmp_path, monkeypatch):
    (tmp_path / "designs").mkdir()
    monkeypatch.setattr(resources, "configs_root", lambda: tmp_path)
    assert main(["simulate", "--scenario", CASE1, "--controller", "nlp", *SHORT]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert designs.NLP_HINT in err[0]


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--scenario", "case1", "--set", "plant.mass=2"], "plant.mass"),
        (["--scenario", "case1", "--set", "backlash.delta1=-1.0"], "backlash.delta1"),
        (["--scenario", "case1", "--controller", "bogus"], "controller"),
        (["--scenario", "no-such-file.yaml"], "config"),
        (["--scenario", "case1", "--set", "sensor.delay_steps"], "sensor.delay_steps"),
    ],
)
def test_bad_input_prints_one_line_naming_the_field_and_exits_2(capsys, argv, field):
    assert main(["simulate", *argv]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert field in lines[0]
    assert captured.out == ""


def test_console_script_runs_end_to_end(tmp_path):
    # from another working directory: the scenario name resolves to the shipped file
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "simulate", "--scenario", "case2", *SHORT, "--json"],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert set(json.loads(proc.stdout)) >= {"rms_e", "max_abs_e", "rms_u", "rms_v", "diverged"}
