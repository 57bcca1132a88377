"""The evaluator: shared draws, metrics recomputable from the trajectory files, statistics."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import FixedGainAgent, load_agent
from dob_env.config import from_dict
from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import Scenario, load_scenario
from dob_env.sim.simulation import simulate
from train.evaluation.evaluate import episode_metrics, evaluate, run_episodes, run_seeds
from train.evaluation.stats import (
    bootstrap_mean_ci,
    cvar,
    hf_power_fraction,
    paired_improvement_ci,
    settling_time,
)


def test_every_agent_sees_the_same_scenario_draws():
    a = run_episodes(load_agent("dob"), "test", 6, seed=40)
    b = run_episodes(load_agent("two-dof"), "test", 6, seed=40)
    c = run_episodes(load_agent("dob"), "test", 6, seed=41)
    assert a.scenarios == b.scenarios
    assert a.scenarios[1:] == c.scenarios[:5]  # episode k is seed + k
    np.testing.assert_array_equal(a.e[1:], c.e[:5])


@pytest.mark.parametrize("name", ["residual", "gain"])
def test_training_seeds_run_together_give_exactly_what_each_gives_alone(name):
    seeds = [load_agent(f"{name}@{k}") for k in (0, 3)]
    together = run_seeds(seeds, "test", 5, seed=21)
    for agent, batch in zip(seeds, together, strict=True):
        alone = run_episodes(agent, "test", 5, seed=21)
        assert batch.agent == alone.agent and batch.scenarios == alone.scenarios
        for key in ("e", "action", "n_valid", "diverged", "t"):
            np.testing.assert_array_equal(getattr(batch, key), getattr(alone, key))
        for g, h in zip(batch.gains, alone.gains, strict=True):
            np.testing.assert_array_equal(g, h)
    assert not np.array_equal(together[0].e, together[1].e)  # two different policies


def test_episode_equals_simulate_of_its_scenario_with_the_feedforward():
    batch = run_episodes(load_agent("two-dof"), "case2", 1, seed=0)
    s = load_scenario("case2")
    sim = simulate(
        s,
        load_design("nlp_robust"),
        feedforward=ReferenceFeedforward.nominal(s.plant),
        residual_limit=batch.residual_limit,
    )
    np.testing.assert_allclose(batch.e[0], sim.e_true, atol=1e-12)
    np.testing.assert_allclose(batch.action[0], sim.residual, atol=1e-12)


def test_metrics_are_recomputable_from_the_trajectory_files(tmp_path):
    res = evaluate(
        load_agent("two-dof"), "test", episodes=4, seed=3, settle=1.0, trajectories=tmp_path
    )
    files = sorted(tmp_path.glob("episode_*.npz"))
    assert [f.name for f in files] == [f"episode_{k}.npz" for k in range(4)]
    rms, settled, hf = [], [], []
    for f in files:
        z = np.load(f)
        assert {"t", "e", "action", "diverged"} <= set(z.files)
        e, t, a = z["e"], z["t"], z["action"]
        rms.append(math.sqrt(np.mean(e**2)))
        settled.append(math.sqrt(np.mean(e[t >= 1.0 - 1e-12] ** 2)))
        hf.append(hf_power_fraction(a, 1.0 / (t[1] - t[0])))
    m = res["metrics"]
    np.testing.assert_allclose(m["rms_e"]["per_episode"], rms, rtol=1e-12)
    np.testing.assert_allclose(m["rms_e_settled"]["per_episode"], settled, rtol=1e-12)
    assert m["hf_power_fraction"] == pytest.approx(np.mean(hf), rel=1e-12)
    json.dumps(res, allow_nan=False)


def test_two_dof_beats_the_dob_alone_on_case2():
    dob = evaluate(load_agent("dob"), "case2", episodes=1, settle=5.0)
    two = evaluate(load_agent("two-dof"), "case2", episodes=1, settle=5.0)
    assert two["metrics"]["rms_e_settled"]["mean"] < 0.5 * dob["metrics"]["rms_e_settled"]["mean"]
    assert two["metrics"]["at_bound_fraction"] == 0.0


def test_robust_metrics_of_the_default_gain_satisfy_the_constraints():
    r = evaluate(load_agent("dob"), "case2", episodes=1, settle=5.0)["robust"]
    assert r["wu_t"] < 1.0 and r["wp_s"] < 2.0 and r["max_re_eig"] <= -8.0
    assert (
        evaluate(load_agent("dob:none"), "case2", episodes=1, settle=5.0)["robust"]["wu_t"] is None
    )


def test_gain_agents_get_their_gain_per_episode_and_a_violation_fraction():
    agent = FixedGainAgent("g", [0.0, 0.2, 0.0, -0.3, 0.5])
    batch = run_episodes(agent, "train", 3, seed=7)
    assert all(L is not None for L in batch.gains)
    assert not batch.action.any()  # gain agents add no residual
    res = evaluate(agent, "train", episodes=3, seed=7)
    assert 0.0 <= res["robust"]["violation_fraction"] <= 1.0


def test_diverged_episodes_are_counted_and_left_out_of_the_means():
    # the 40 Hz design diverges in some sensor-realistic test draws
    res = evaluate(load_agent("dob:nlp_implementable"), "test", episodes=20, seed=0)
    m = res["metrics"]
    assert m["diverged_fraction"] > 0
    n_null = sum(x is None for x in m["rms_e"]["per_episode"])
    assert n_null == round(m["diverged_fraction"] * 20)


@pytest.mark.parametrize(
    ("bad", "field"), [({"settle": 99.0}, "settle"), ({"episodes": 0}, "episodes")]
)
def test_bad_evaluation_arguments_name_the_field(bad, field):
    kwargs = {"episodes": 1, "settle": 1.0, **bad}
    with pytest.raises(ConfigError) as err:
        evaluate(load_agent("dob"), "case2", **kwargs)
    assert err.value.field == field


def test_hf_power_fraction_separates_slow_and_fast_signals():
    t = np.arange(4000) * 1e-3
    assert hf_power_fraction(np.sin(2 * np.pi * 1.0 * t), 1000.0) < 1e-3
    assert hf_power_fraction(np.sin(2 * np.pi * 30.0 * t), 1000.0) > 0.999
    mix = np.sin(2 * np.pi * 1.0 * t) + np.sin(2 * np.pi * 30.0 * t)
    assert hf_power_fraction(mix, 1000.0) == pytest.approx(0.5, abs=0.01)
    assert hf_power_fraction(np.zeros(100), 1000.0) == 0.0


def test_bootstrap_ci_covers_the_mean_and_narrows_with_more_data():
    rng = np.random.default_rng(0)
    small = rng.normal(1.0, 1.0, 20)
    large = rng.normal(1.0, 1.0, 2000)
    m, (lo, hi) = bootstrap_mean_ci(small)
    M, (LO, HI) = bootstrap_mean_ci(large)
    assert lo < m < hi and LO < M < HI
    assert (HI - LO) < 0.3 * (hi - lo)
    # a normal mean's 95 % interval is about mean ± 1.96 sigma/sqrt(n)
    assert HI - LO == pytest.approx(2 * 1.96 / math.sqrt(2000), rel=0.15)


def test_two_level_bootstrap_widens_with_seed_spread():
    base = np.random.default_rng(1).normal(1.0, 0.1, (1, 50))
    spread = base + np.array([[-0.5], [0.0], [0.5], [0.2], [-0.2]])
    _, (lo1, hi1) = bootstrap_mean_ci(np.repeat(base, 5, axis=0))
    _, (lo2, hi2) = bootstrap_mean_ci(spread)
    assert (hi2 - lo2) > 3 * (hi1 - lo1)


def _shared_episode_ci(values, seed=0, n_boot=2000, level=0.95):
    """Reference two-level bootstrap, one resample at a time: episodes, then seeds."""
    rng = np.random.default_rng(seed)
    S, E = values.shape
    stats = []
    for _ in range(n_boot):
        idx = rng.integers(E, size=E)
        rows = rng.integers(S, size=S)
        stats.append(np.mean([np.nanmean(values[r, idx]) for r in rows]))
    return tuple(np.quantile(stats, [(1 - level) / 2, (1 + level) / 2]))


def _independent_episode_ci(values, seed=0, n_boot=2000, level=0.95):
    """What the bootstrap used to do: episodes drawn independently within each seed."""
    rng = np.random.default_rng(seed)
    S, E = values.shape
    stats = []
    for _ in range(n_boot):
        rows = rng.integers(S, size=S)
        stats.append(np.mean([np.nanmean(values[r, rng.integers(E, size=E)]) for r in rows]))
    return tuple(np.quantile(stats, [(1 - level) / 2, (1 + level) / 2]))


def test_two_level_bootstrap_shares_the_resampled_episodes_among_the_seeds():
    # five seeds scored on the same 60 draws: the draw's difficulty dominates, the seeds
    # barely differ, so the seeds do not average out the draws
    rng = np.random.default_rng(4)
    S, E, sigma = 5, 60, 0.3
    difficulty = rng.normal(1.0, sigma, E)
    values = difficulty + rng.normal(0.0, 0.01, (S, E))
    values[2, 7] = np.nan  # a diverged episode of one seed
    mean, (lo, hi) = bootstrap_mean_ci(values, seed=1)
    assert mean == pytest.approx(np.mean([np.nanmean(r) for r in values]), rel=1e-12)
    # the same interval as a resample-at-a-time reference of the shared-episode scheme
    ref_lo, ref_hi = _shared_episode_ci(values, seed=1)
    assert (lo, hi) == pytest.approx((ref_lo, ref_hi), rel=1e-12)
    # whose width is that of the draws' mean, 2 * 1.96 * sigma / sqrt(E) ...
    sd = np.std(difficulty, ddof=1)
    assert hi - lo == pytest.approx(2 * 1.96 * sd / math.sqrt(E), rel=0.15)
    # ... about sqrt(S) wider than resampling the episodes of each seed independently
    ind_lo, ind_hi = _independent_episode_ci(values, seed=1)
    assert (hi - lo) > 1.8 * (ind_hi - ind_lo)
    assert (ind_hi - ind_lo) == pytest.approx(2 * 1.96 * sd / math.sqrt(S * E), rel=0.2)


def test_one_seed_bootstrap_and_paired_ci_keep_their_values():
    # pinned: the numbers of the resample-at-a-time implementation these replace. No BLAS
    # on these paths (means, percentiles, Generator draws): a library's rounding can move
    # them by a few ULP, hence rel=1e-12; another resampling moves the ends far more.
    def same(got, want):
        point, (lo, hi) = got
        return [point, lo, hi] == pytest.approx([want[0], *want[1]], rel=1e-12, abs=0.0)

    x = np.random.default_rng(0).normal(1.0, 1.0, 21)
    x[4] = np.nan
    assert same(
        bootstrap_mean_ci(x), (0.8371784180821269, (0.43301472265210306, 1.1984680942624535))
    )
    rng = np.random.default_rng(3)
    c, b = rng.uniform(0.5, 2.0, (5, 40)), rng.uniform(1.0, 2.0, 40)
    assert same(
        paired_improvement_ci(c, b, seed=7),
        (16.793471972628314, (9.320638344405156, 23.746741783026202)),
    )
    assert same(
        paired_improvement_ci(c[0], b, seed=7),
        (19.533332990556072, (8.017417939223995, 29.562387236592507)),
    )


def test_paired_improvement_is_positive_when_the_candidate_is_lower():
    b = np.random.default_rng(2).uniform(1, 2, 40)
    point, (lo, hi) = paired_improvement_ci(0.8 * b, b)
    assert point == pytest.approx(20.0) and lo == pytest.approx(20.0) and hi == pytest.approx(20.0)
    point, (lo, hi) = paired_improvement_ci(1.1 * b, b)
    assert point == pytest.approx(-10.0)


def test_cvar_is_the_mean_of_the_worst_tail():
    assert cvar(np.arange(1.0, 11.0), 0.2) == pytest.approx(9.5)
    assert cvar([1.0, np.nan, 3.0], 0.1) == 3.0


def test_settling_time_finds_the_end_of_a_decaying_transient():
    dt = 1e-3
    t = np.arange(10000) * dt
    e = 0.01 * np.sin(2 * np.pi * 3 * t) + np.exp(-t / 0.5)
    ts = settling_time(e, dt)
    assert 1.5 <= ts <= 3.5
    assert settling_time(0.01 * np.sin(2 * np.pi * 3 * t), dt) == 0.0


def test_dob_evaluate_cli_prints_json_and_rejects_bad_input_in_one_line(tmp_path):
    cmd = [sys.executable, "-m", "train.cli", "evaluate", "--agent", "two-dof"]
    out = subprocess.run(
        [*cmd, "--scenario", "case2", "--episodes", "1", "--settle", "5", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    res = json.loads(out.stdout)
    assert res["agent"] == "two-dof" and res["episodes"] == 1
    assert set(res["metrics"]) >= {
        "rms_e",
        "rms_e_settled",
        "max_abs_e",
        "rms_u",
        "cvar10_rms_e_settled",
        "diverged_fraction",
        "hf_power_fraction",
        "at_bound_fraction",
    }
    assert set(res["robust"]) >= {"wu_t", "wp_s", "max_re_eig"}
    bad = subprocess.run([*cmd, "--scenario", "nowhere"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and "scenario" in bad.stderr


def test_a_deterministic_scenario_runs_one_episode_and_says_so(capsys):
    from train.cli import main

    assert main(["evaluate", "--agent", "two-dof", "--scenario", "case2", "--settle", "5"]) == 0
    text = capsys.readouterr()
    assert text.out.startswith("two-dof on case2: 1 episode from seed 0\n")
    assert "case2 is deterministic" in text.out and "--episodes N" in text.out
    assert text.err == ""  # no progress bar on a non-terminal stderr
    # the table: the values right-aligned under "mean", the CIs starting in one column
    lines = text.out.splitlines()
    head = next(i for i, line in enumerate(lines) if line.rstrip().endswith("mean  95 % CI"))
    end = lines[head].index("mean") + len("mean")
    rows = lines[head + 1 : head + 12]
    assert all(r[end - 1] != " " and (r + "  ")[end : end + 2] == "  " for r in rows), rows
    cis = [r for r in rows if r[end + 2 :].startswith("[")]
    assert len(cis) == 4  # RMS e twice, max |e|, RMS residual
    cvar = next(line for line in lines if "CVaR10" in line)
    assert len(cvar.split()[-1].split(".")[1]) == 5  # rounded, not 16 digits
    argv = ["evaluate", "--agent", "two-dof", "--scenario", "case2", "--episodes", "3"]
    assert main([*argv, "--settle", "5", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["deterministic"] is True and res["episodes"] == 3
    spread = res["metrics"]["rms_e"]["per_episode"]
    assert spread[0] == spread[1] == spread[2]  # every seed the same episode, as said


def test_is_deterministic_only_for_a_fixed_scenario_without_noise():
    from train.evaluation.evaluate import is_deterministic

    assert is_deterministic("case1") and is_deterministic("case2")
    assert not is_deterministic("test") and not is_deterministic("train")
    noisy = load_scenario("case2", ["sensor.noise_std=1e-4"])
    assert not is_deterministic(noisy)


def test_trajectories_of_a_multi_seed_agent_go_to_one_folder_per_training_seed(tmp_path):
    from agents import load_agent_seeds

    agents = load_agent_seeds("gain")[:2]
    seeds = [a.trained_seeds[0] for a in agents]
    res = evaluate(agents, "test", episodes=2, trajectories=tmp_path, settle=1.0)
    assert res["training_seeds"] == seeds
    for k in seeds:
        files = sorted(p.name for p in (tmp_path / f"seed_{k}").iterdir())
        assert files == ["episode_0.npz", "episode_1.npz"]
    single = evaluate(load_agent("dob"), "test", episodes=2, trajectories=tmp_path / "one")
    assert sorted(p.name for p in (tmp_path / "one").iterdir()) == [
        "episode_0.npz",
        "episode_1.npz",
    ]
    assert single["deterministic"] is False


def test_evaluate_reports_progress_per_control_step():
    seen = []
    evaluate(load_agent("dob"), "test", episodes=3, progress=seen.append)
    assert sum(seen) == pytest.approx(3.0) and len(seen) == 400  # 3 episodes of 400 steps


def _mixture(tmp_path, order: list[str]) -> str:
    """A mixture of a 4 s family (case1 cut to 4 s) and a 10 s one (case2), in ``order``."""
    (tmp_path / "short.yaml").write_text("base: case1\noverrides: {duration: 4.0}\n")
    (tmp_path / "long.yaml").write_text("base: case2\n")
    lines = "".join(f"  - {{distribution: {tmp_path / n}.yaml, weight: 1}}\n" for n in order)
    path = tmp_path / f"mix_{'_'.join(order)}.yaml"
    path.write_text("families:\n" + lines)
    return str(path)


def test_each_draw_of_a_mixture_keeps_its_own_familys_duration_in_either_order(tmp_path):
    # the families are fixed noise-free scenarios: each family's episodes are all one episode,
    # that of the family's scenario run alone, whichever family the file lists first
    agent = load_agent("dob")
    alone = {
        4.0: run_episodes(agent, load_scenario("case1", ["duration=4.0"]), 1),
        10.0: run_episodes(agent, "case2", 1),
    }
    for order in (["short", "long"], ["long", "short"]):
        mix = _mixture(tmp_path, order)
        assert load_distribution(mix).durations == (4.0, 10.0)
        batch = run_episodes(agent, mix, 8, seed=5, batch=3)  # batches of other lengths
        per_ep = episode_metrics(batch, settle=1.0)
        durations = [s.duration for s in batch.scenarios]
        assert set(durations) == {4.0, 10.0}
        for i, d in enumerate(durations):
            ref = alone[d]
            assert batch.n_valid[i] == ref.n_valid[0] == round(d / 1e-3)
            n = int(ref.n_valid[0])
            np.testing.assert_allclose(batch.e[i, :n], ref.e[0, :n], rtol=0, atol=1e-12)
            want = episode_metrics(ref, settle=1.0)["rms_e_settled"][0]
            assert per_ep["rms_e_settled"][i] == pytest.approx(want, rel=1e-12)
        with pytest.raises(ConfigError, match="4 s episodes") as err:
            episode_metrics(batch, settle=5.0)  # the 4 s episodes have no sample after 5 s
        assert err.value.field == "settle"


def test_a_trajectories_folder_of_another_run_is_refused_and_left_as_it_was(tmp_path, capsys):
    from train.cli import main

    out = tmp_path / "traj"
    first = ["evaluate", "--agent", "two-dof", "--scenario", "test", "--episodes", "3"]
    assert main([*first, "--no-progress", "--trajectories", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(before) == ["episode_0.npz", "episode_1.npz", "episode_2.npz"]
    capsys.readouterr()
    assert (
        main(["evaluate", "--agent", "dob", "--scenario", "case2", "--trajectories", str(out)]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trajectories" in err and "not empty" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_each_trajectory_file_records_its_agent_scenario_seed_and_draw(tmp_path):
    batch_seed = 4
    evaluate(load_agent("two-dof"), "test", episodes=2, seed=batch_seed, trajectories=tmp_path)
    reference = run_episodes(load_agent("two-dof"), "test", 2, seed=batch_seed)
    for k in range(2):
        with np.load(tmp_path / f"episode_{k}.npz") as z:  # no pickle needed
            assert str(z["agent"]) == "two-dof" and str(z["scenario"]) == "test"
            assert int(z["seed"]) == batch_seed + k
            draw = from_dict(Scenario, json.loads(str(z["draw"])))
        assert draw == reference.scenarios[k]


@pytest.mark.parametrize("name", ["dob", "cmaes"])
def test_the_text_summary_prints_the_sampled_24b_and_names_each_broken_condition(name):
    from train.cli.evaluate import format_table

    res = evaluate(load_agent(name), "case2", episodes=1, settle=5.0)
    rob = res["robust"]
    text = format_table(res)
    row = next(line for line in text.splitlines() if "sampled loop (24b)" in line)
    assert f"{rob['wu_t_sampled']:.4f}" in row
    breaking = next(line for line in text.splitlines() if "episodes breaking" in line)
    broken = {  # from the values themselves, against the bounds of (24b)-(24d)
        "(24b)": rob["wu_t"] >= 1.0,
        "sampled (24b)": rob["wu_t_sampled"] >= 1.0,
        "(24c)": rob["wp_s"] > 2.0,
        "(24d)": rob["max_re_eig"] > -8.0,
    }
    assert any(broken.values())  # both gains break one at case2 (the sampled one at least)
    named = breaking.split("broken: ")[1].split(", ")
    assert named == [f"{c} 100%" for c, yes in broken.items() if yes], breaking
    assert rob["violations"] == {c: float(yes) for c, yes in broken.items()}


def test_dob_evaluate_reads_the_scenario_file_once(tmp_path, monkeypatch, capsys):
    # a file changed while the command runs (here: replaced by case1 right after its
    # first read) gives the run of the file as first read, never a mix of two versions
    import dob_env.config
    from dob_env.resources import resolve_config
    from train.cli import main

    path = tmp_path / "scenario.yaml"
    path.write_bytes(resolve_config("scenarios", "case2").read_bytes())
    argv = ["evaluate", "--agent", "two-dof", "--scenario", str(path), "--json"]
    assert main(argv) == 0
    before = json.loads(capsys.readouterr().out)

    reads = []
    read = dob_env.config.read_regular_file

    def read_then_change(p, *args, **kwargs):
        out = read(p, *args, **kwargs)
        if Path(p).resolve() == path.resolve():
            reads.append(p)
            path.write_bytes(resolve_config("scenarios", "case1").read_bytes())
        return out

    monkeypatch.setattr(dob_env.config, "read_regular_file", read_then_change)
    assert main(argv) == 0
    after = json.loads(capsys.readouterr().out)
    assert len(reads) == 1
    assert after["metrics"] == before["metrics"] and after["robust"] == before["robust"]
