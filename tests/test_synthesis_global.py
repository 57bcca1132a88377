"""The ``global`` method, the method comparison (Table 1) and ``dob synth --method all``."""

import json
from pathlib import Path

import numpy as np
import pytest

from dob_env import synthesis
from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.synthesis.compare import (
    ALL_METHODS,
    MethodSkippedWarning,
    compare_methods,
    format_table1,
    is_paper_problem,
    paper_columns,
    runnable_methods,
    table1_rows,
    tradeoff_curve,
)
from dob_env.synthesis.global_search import solve_global
from dob_env.synthesis.problem import SynthesisProblem, evaluate_gain, initial_gain, load_problem
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisResult, make_result
from dob_env.units import TWO_PI
from train.cli import main

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

R_IMPL = TWO_PI * 40.0
BOUNDED = SynthesisProblem(max_pole_magnitude=R_IMPL)
TINY = {"runs": 1, "max_evaluations": 120, "polish": 1, "nonsmooth": False}
OTHER = str(ROOT / "configs/synthesis/other_3hz.yaml")
IMPL = str(ROOT / "configs/synthesis/paper_implementable.yaml")


def _quick_problem(problem=BOUNDED, starts=1):
    solver = synthesis.SolverOptions(starts=starts)
    return SynthesisProblem(**{**problem.__dict__, "solver": solver})


@pytest.fixture(scope="module")
def tiny_result():
    return solve_global(_quick_problem(), **TINY)


# ---------------------------------------------------------------------------- global


def test_global_is_deterministic_for_a_seed(tiny_result):
    again = solve_global(_quick_problem(), **TINY)
    np.testing.assert_array_equal(again.L, tiny_result.L)
    assert again.candidates == tiny_result.candidates


def test_global_leaves_numpys_global_generator_alone():
    np.random.seed(123)  # noqa: NPY002 - the legacy generator is what cma touches
    expected = np.random.random()  # noqa: NPY002
    np.random.seed(123)  # noqa: NPY002
    solve_global(_quick_problem(), **{**TINY, "max_evaluations": 20})
    assert np.random.random() == expected  # noqa: NPY002


def test_global_result_is_feasible_by_exact_norms(tiny_result):
    res = tiny_result
    assert isinstance(res, SynthesisResult) and res.method == "global"
    assert res.success and res.feasible
    m = evaluate_gain(BOUNDED, res.L)
    assert m.wu_t < 1.0 and m.wp_s <= BOUNDED.gamma and m.max_re_eig <= -BOUNDED.sigma_s
    assert m.max_abs_eig <= R_IMPL * (1 + 1e-9)
    # every candidate was judged, the returned one is the best feasible of them
    assert res.objective == pytest.approx(min(res.candidates.values()), rel=1e-12)


def test_global_is_never_worse_than_its_own_start():
    # Start from a feasible, already good design: whatever CMA-ES does with its tiny
    # budget, the returned design cannot be worse than the start.
    L_start = load_design("nlp_implementable")
    f0 = evaluate_gain(BOUNDED, L_start).band_objective
    res = solve_global(_quick_problem(), x0=L_start, **{**TINY, "max_evaluations": 40})
    assert res.feasible and res.objective <= f0 * (1 + 1e-12)


def test_global_beats_the_local_solve_from_l0_on_the_bounded_problem(tiny_result):
    # The from-L0 local nlp ends in a worse basin than CMA-ES + polish finds.
    local = synthesize(_quick_problem(), "nlp")
    assert tiny_result.objective <= local.objective * (1 + 1e-9)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"no_such": 1}, "global.no_such"),
        ({"runs": 0}, "global.runs"),
        ({"sigma0": 2.0}, "global.sigma0"),
        ({"popsize": 1}, "global.popsize"),
        ({"nonsmooth": "yes"}, "global.nonsmooth"),
    ],
)
def test_bad_global_options_raise_an_error_naming_the_option(options, field):
    with pytest.raises(ConfigError) as info:
        solve_global(BOUNDED, **options)
    assert info.value.field == field


def test_global_rejects_a_provably_infeasible_gamma():
    with pytest.raises(ConfigError, match="infeasible") as info:
        synthesize(SynthesisProblem(gamma=0.4), "global")
    assert info.value.field == "gamma"


# -------------------------------------------------------------------------- comparison


def test_table1_rows_have_one_column_per_method_with_its_exact_metrics(tiny_result):
    local = synthesize(_quick_problem(), "nlp")
    rows = table1_rows([local, tiny_result], paper_columns(BOUNDED))
    by_key = {r["key"]: r for r in rows}
    assert {"wu_t", "wp_s", "max_re_eig", "band_objective", "seconds", "iterations"} <= set(by_key)
    for res in (local, tiny_result):
        assert by_key["wu_t"]["ours"][res.method] == res.metrics.wu_t
        assert by_key["band_objective"]["ours"][res.method] == res.objective
        assert by_key["iterations"]["ours"][res.method] == res.iterations
    # the paper's printed columns, as stored in configs/paper_values.yaml
    assert by_key["wu_t"]["paper"]["paper SDP"] == 1.41
    text = format_table1(rows, title="T")
    assert "nlp (ours)" in text and "global (ours)" in text and "paper hinfstruct" in text


def test_paper_columns_appear_only_for_the_papers_problem():
    assert is_paper_problem(load_problem(str(ROOT / "configs/synthesis/paper.yaml")))
    assert is_paper_problem(load_problem(IMPL))  # the same problem with a pole bound
    other = load_problem(OTHER)
    assert not is_paper_problem(other) and paper_columns(other) is None


def test_other_problem_differs_from_the_paper_in_disturbance_weight_and_band():
    other, paper = load_problem(OTHER), SynthesisProblem()
    assert other.exo.modes[0].omega == pytest.approx(TWO_PI * 3.0)
    assert other.weight.omega == pytest.approx(TWO_PI * 3.0)
    assert other.band_hz != paper.band_hz and other.max_pole_magnitude is not None


def test_runnable_methods_skips_a_missing_module_with_a_note(monkeypatch):
    monkeypatch.setitem(synthesis.LAZY_METHODS, "ghost", "dob_env.no_such_module:solve")
    names, skipped = runnable_methods(["nlp", "ghost"])
    assert names == ["nlp"] and "no_such_module" in skipped["ghost"]
    with pytest.raises(ConfigError, match="unknown method"):
        runnable_methods(["nlp", "bogus"])


def test_compare_methods_warns_about_skipped_methods(monkeypatch):
    monkeypatch.setitem(synthesis.LAZY_METHODS, "ghost", "dob_env.no_such_module:solve")
    with pytest.warns(MethodSkippedWarning, match="ghost"):
        res = compare_methods(_quick_problem(), ["nlp", "ghost"])
    assert [r.method for r in res] == ["nlp"]


def test_tradeoff_curve_gives_a_row_per_bound_with_the_sampled_check():
    rows = tradeoff_curve(_quick_problem(), [TWO_PI * 30.0, TWO_PI * 60.0])
    assert [r["bound"] for r in rows] == [TWO_PI * 30.0, TWO_PI * 60.0]
    for r in rows:
        assert r["feasible"] and r["max_abs_eig"] <= r["bound"] * (1 + 1e-9)
        assert 0.0 < r["spectral_radius"] < 10.0
    # a looser bound can only help (the tighter design is feasible for the looser problem)
    assert rows[1]["objective"] <= rows[0]["objective"] * (1 + 1e-6)


# ------------------------------------------------------------------- dob synth --method all


def _fake_sdp(problem, *, progress=False, **options):
    L0 = initial_gain(problem)
    return make_result(problem, L0, method="sdp", iterations=1, seconds=0.0, message="stub")


def _run(capsys, *argv):
    code = main(["synth", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


_FAST_ALL = [
    "--set",
    "solver.starts=1",
    "--option",
    "global.runs=1",
    "--option",
    "global.max_evaluations=60",
    "--option",
    "global.polish=1",
    "--option",
    "global.nonsmooth=false",
    "--option",
    "nonsmooth.starts=1",
    "--option",
    "nonsmooth.max_evaluations=60",
    "--option",
    "nonsmooth.sampling_iterations=0",
]


def test_method_all_json_has_every_method(capsys, monkeypatch):
    # The real sdp takes about a minute; a stub stands in so that the column logic is tested.
    monkeypatch.setitem(synthesis.METHODS, "sdp", _fake_sdp)
    code, out, _ = _run(capsys, "--config", IMPL, "--method", "all", "--json", *_FAST_ALL)
    assert code == 0
    data = json.loads(out)
    assert data["method"] == "all" and data["methods"] == list(ALL_METHODS)
    assert set(data["results"]) == set(ALL_METHODS) and data["skipped"] == {}
    for name, res in data["results"].items():
        assert res["method"] == name and len(res["L"]) == 5
        m = evaluate_gain(load_problem(IMPL), np.array(res["L"]))
        assert res["objective"] == pytest.approx(m.band_objective, rel=1e-12)
    assert data["results"]["sdp"]["feasible"] is False  # L0 violates (24b): reported, kept
    rows = {r["key"]: r for r in data["table1"]}
    assert set(rows["wu_t"]["ours"]) == set(ALL_METHODS)
    assert rows["wu_t"]["paper"] == {
        "paper NLP": 0.986,
        "paper SDP": 1.41,
        "paper hinfstruct": 1.32,
    }


def test_method_all_skips_an_unavailable_method_with_a_note(capsys, monkeypatch):
    monkeypatch.setitem(synthesis.LAZY_METHODS, "sdp", "dob_env.no_such_module:solve")
    monkeypatch.delitem(synthesis.METHODS, "sdp", raising=False)
    code, out, _ = _run(capsys, "--config", OTHER, "--method", "all", *_FAST_ALL)
    assert code == 0
    assert "sdp: skipped" in out and "nonsmooth (ours)" in out and "paper NLP" not in out


@pytest.mark.parametrize(
    "argv",
    [
        ["--method", "all", "--set", "gamma=0.3"],
        ["--method", "no-such-method"],
        ["--method", "all", "--option", "bogus.x=1"],
        ["--method", "all", "--option", "nonsmooth.no_such=1"],
        ["--method", "all", "--option", "nlp.starts=3"],
        ["--method", "nonsmooth", "--option", "nonsmooth"],
        ["--method", "nonsmooth", "--set", "gamma=0.3"],
    ],
)
def test_bad_input_is_a_one_line_error_with_exit_2(capsys, monkeypatch, argv):
    monkeypatch.setitem(synthesis.METHODS, "sdp", _fake_sdp)
    code, out, err = _run(capsys, "--config", IMPL, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1


def test_infeasible_gamma_error_names_the_bound(capsys):
    code, _, err = _run(capsys, "--config", IMPL, "--method", "all", "--set", "gamma=0.3")
    assert code == 2 and "gamma" in err and "0.5" in err


def test_single_nonsmooth_method_through_the_cli(capsys):
    code, out, _ = _run(
        capsys,
        "--config",
        IMPL,
        "--method",
        "nonsmooth",
        "--json",
        "--option",
        "nonsmooth.starts=1",
        "--option",
        "nonsmooth.max_evaluations=150",
    )
    data = json.loads(out)
    assert code == 0 and data["method"] == "nonsmooth" and data["feasible"] is True


@pytest.mark.slow
def test_method_all_runs_every_real_method(capsys):
    code, out, _ = _run(capsys, "--config", IMPL, "--method", "all", "--json", *_FAST_ALL)
    data = json.loads(out)
    names, skipped = runnable_methods()
    assert set(data["results"]) == set(names) and set(data["skipped"]) == set(skipped)
    assert code == 0
