"""``dob synth``: JSON and table output, design files, plots, bad input, committed designs."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.synthesis.problem import evaluate_gain, load_problem, loop_model
from train.cli import main

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

IMPL = str(ROOT / "configs/synthesis/paper_implementable.yaml")
PAPER = str(ROOT / "configs/synthesis/paper.yaml")
TABLE1 = {
    "wu_t",
    "wp_s",
    "max_re_eig",
    "max_abs_eig",
    "band_objective",
    "band_peak_hz",
    "cutoff_hz",
    "q_dc",
    "stable",
    "feasible",
}


def _run(capsys, *argv):
    code = main(["synth", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_json_output_has_the_documented_fields(capsys):
    code, out, _ = _run(capsys, "--config", IMPL, "--json", "--set", "solver.starts=2")
    assert code == 0
    data = json.loads(out)
    assert {"L", "metrics", "iterations", "seconds", "objective", "feasible", "method"} <= set(data)
    assert set(data["metrics"]) >= TABLE1
    assert data["method"] == "nlp" and data["feasible"] is True
    assert len(data["L"]) == 5 and data["iterations"] > 0 and data["seconds"] > 0
    # The JSON numbers are the exact-norm metrics of the printed L.
    problem = load_problem(IMPL)
    m = evaluate_gain(problem, np.array(data["L"]))
    assert data["metrics"]["wu_t"] == pytest.approx(m.wu_t, rel=1e-12)
    assert data["objective"] == pytest.approx(m.band_objective, rel=1e-12)


def test_table_output_names_every_constraint(capsys):
    code, out, _ = _run(capsys, "--config", IMPL, "--set", "solver.starts=1")
    assert code == 0
    for token in ("(24b)", "(24c)", "(24d)", "(38)", "L (tf2ss)", "feasible"):
        assert token in out
    # a problem without stability corners computes no spectral radius: "-", never "nan"
    assert "nan" not in out
    row = next(line for line in out.splitlines() if "spectral radius" in line)
    assert row.split()[-2:] == ["-", "-"]
    assert "no sampled.stability corners" in out


def test_save_never_overwrites_an_existing_file_without_force(tmp_path, capsys):
    path = tmp_path / "shipped.yaml"
    path.write_text("# a design someone shipped\n")
    code, out, err = _run(capsys, "--config", IMPL, "--set", "solver.starts=1", "--save", str(path))
    assert code == 2 and out == ""
    assert (
        err.strip()
        == f"dob synth: error: --save: {path} exists; give a new path, or --force to overwrite it"
    )
    assert path.read_text() == "# a design someone shipped\n"
    code, out, _ = _run(
        capsys,
        "--config",
        IMPL,
        "--set",
        "solver.starts=1",
        "--save",
        str(path),
        "--force",
        "--json",
    )
    assert code == 0
    np.testing.assert_array_equal(load_design(path), json.loads(out)["L"])


def test_a_design_file_is_created_exclusively(tmp_path):
    """A file that appears between the check and the write is not replaced either."""
    from dob_env.designs import save_design
    from dob_env.errors import ConfigError

    path = tmp_path / "d.yaml"
    save_design(path, [1.0, 2.0], overwrite=False)
    with pytest.raises(ConfigError, match="exists; give a new path"):
        save_design(path, [3.0, 4.0], overwrite=False)
    np.testing.assert_array_equal(load_design(path), [1.0, 2.0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.yaml"]  # no temporary left


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--schedule", "0.25:600:100"], "the point 100.25 Hz of 0.25:600:100: (17): mode at"),
        (
            ["--schedule", "10:60:40", "--set", "sampled.dt=0.01"],
            "the point 50 Hz of 10:60:40 is at or above the Nyquist frequency 50 Hz",
        ),
    ],
)
def test_a_schedule_point_no_design_can_serve_is_refused_before_any_synthesis(
    argv, message, capsys, monkeypatch
):
    import train.synth.schedule

    def never(*args, **kwargs):
        raise AssertionError("synthesized before checking the grid")

    monkeypatch.setattr(train.synth.schedule, "synthesize_schedule", never)
    cfg = str(ROOT / "configs/synthesis/reference_im.yaml")
    code, out, err = _run(capsys, "--config", cfg, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("dob synth: error: --schedule: " + message), err


def test_save_writes_a_loadable_design_with_its_problem(tmp_path, capsys):
    path = tmp_path / "d.yaml"
    code, out, _ = _run(
        capsys, "--config", IMPL, "--json", "--set", "solver.starts=1", "--save", str(path)
    )
    assert code == 0
    L = load_design(path)
    np.testing.assert_array_equal(L, json.loads(out)["L"])
    text = path.read_text()
    assert "problem:" in text and "metrics:" in text and "solver.starts=1" in text


def test_plot_writes_history_and_bode_figures(tmp_path, capsys):
    path = tmp_path / "fig5.png"
    code, _, _ = _run(capsys, "--config", IMPL, "--set", "solver.starts=1", "--plot", str(path))
    assert code == 0
    for p in (path, tmp_path / "fig5_bode.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["--config", PAPER, "--set", "gamma=-1"],
        ["--config", PAPER, "--set", "band_hz=[8, 1]"],
        ["--config", PAPER, "--set", "no_such=1"],
        ["--config", PAPER, "--set", "gamma"],
        ["--config", str(ROOT / "configs/synthesis/no_such_file.yaml")],
        ["--config", PAPER, "--method", "no-such-method"],
        ["--config", PAPER, "--warm-start", "im_schedule"],
        ["--config", PAPER, "--warm-start", "no_such_design"],
        ["--config", PAPER, "--warm-start", "nlp", "--method", "global"],
    ],
)
def test_bad_input_prints_one_line_and_exits_2(capsys, argv):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1


def test_infeasible_problem_exits_1(capsys):
    code, out, _ = _run(
        capsys, "--config", IMPL, "--json", "--set", "gamma=0.3", "--set", "solver.starts=1"
    )
    assert code == 1
    data = json.loads(out)
    assert data["feasible"] is False and "(24c)" in data["message"]


def test_a_warm_start_repairs_a_design_for_the_sampled_24b_as_run(capsys):
    cfg = str(ROOT / "configs/synthesis/paper_robust_sampled_asrun.yaml")
    problem = load_problem(cfg)
    assert problem.sampled.wu_t_model == "both"
    start = evaluate_gain(problem, load_design("nlp_robust_sampled"))
    assert start.wu_t_sampled < 1.0 <= start.wu_t_sampled_as_run  # breaks it as run
    code, out, _ = _run(capsys, "--config", cfg, "--warm-start", "nlp_robust_sampled", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["feasible"] and data["starts"] == 1
    m = evaluate_gain(problem, np.array(data["L"]))
    assert m.feasible and m.wu_t_sampled_as_run < 1.0 and m.wu_t_sampled < 1.0


# --------------------------------------------------------------- the committed designs


@pytest.mark.parametrize(("cfg", "name"), [(PAPER, "nlp"), (IMPL, "nlp_implementable")])
def test_committed_designs_are_feasible_and_beat_the_paper_gain(cfg, name):
    problem = load_problem(cfg)
    L = load_design(name)
    m = evaluate_gain(problem, L)
    assert m.feasible and m.wu_t < 1.0 and m.wp_s <= problem.gamma
    assert m.max_re_eig <= -problem.sigma_s
    if problem.max_pole_magnitude is not None:
        assert m.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    paper = evaluate_gain(problem, load_design("paper"))
    assert m.band_objective < paper.band_objective / 5
    # An independent dense-grid check of (24b), which the design holds at its margin.
    from dob_env.analysis.freqresp import system_response

    loop = loop_model(problem)
    w = np.geomspace(1e-2, 1e5, 200_000)
    assert loop.Wu * np.max(np.abs(system_response(loop.T(L), w))) < 1.0


@pytest.mark.parametrize(("cfg", "name"), [(PAPER, "nlp"), (IMPL, "nlp_implementable")])
def test_committed_design_files_record_their_own_metrics(cfg, name):
    import yaml

    from dob_env.designs import DESIGN_DIR

    data = yaml.safe_load((DESIGN_DIR / f"{name}.yaml").read_text())
    assert data["source"].startswith(f"dob synth --config {Path(cfg).relative_to(ROOT)}")
    m = evaluate_gain(load_problem(cfg), load_design(name)).as_dict()
    for key, stored in data["metrics"].items():
        if isinstance(stored, float) and math.isfinite(stored):
            assert stored == pytest.approx(m[key], rel=1e-9, abs=1e-12), key


def test_unwritable_plot_path_is_a_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    code, _, err = _run(
        capsys,
        "--config",
        IMPL,
        "--set",
        "solver.starts=1",
        "--plot",
        str(blocker / "fig5.png"),
    )
    assert code == 2
    assert "--plot" in err and len(err.strip().splitlines()) == 1
