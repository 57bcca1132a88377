"""Gain agents: the CMA-ES tuner and ``dob tune-gain``, the fixed-gain file, the gain map, the
shipped learned ``gain`` agent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents import load_agent, load_agent_seeds
from agents.gain import (
    FixedGainAgent,
    GainObjective,
    action_for_gain,
    gain_for,
    tune_cmaes,
)
from dob_env.designs import resolve_controller
from dob_env.envs.gain import GainTask, ObserverGainTuningEnv
from dob_env.envs.gain_vector import ObserverGainTuningVectorEnv
from dob_env.errors import ConfigError
from train.cli import main

#: A tiny budget: a few seconds.
TINY = {"episodes": 4, "generations": 3, "popsize": 4, "seed": 5}


@pytest.fixture(scope="module")
def tuned():
    return tune_cmaes(**TINY)


def test_tune_cmaes_is_deterministic_for_a_seed_and_improves_on_its_start(tuned):
    again = tune_cmaes(**TINY)
    np.testing.assert_array_equal(again.action, tuned.action)
    assert again.score == tuned.score
    assert again.history == tuned.history
    assert tuned.score > tuned.start_score
    assert np.all(np.abs(tuned.action) <= 1.0)
    assert tuned.generations == len(tuned.history) <= TINY["generations"]
    # the reported score is what the objective gives the returned action
    objective = GainObjective(episodes=TINY["episodes"], seed=TINY["seed"])
    assert objective(tuned.action) == tuned.score
    other = tune_cmaes(**{**TINY, "seed": 6})
    assert not np.array_equal(other.action, tuned.action)


def test_tune_cmaes_does_not_depend_on_the_global_numpy_state():
    np.random.seed(1)  # noqa: NPY002 - the legacy global state is what is tested
    a = tune_cmaes(**TINY)
    np.random.seed(2)  # noqa: NPY002
    b = tune_cmaes(**TINY)
    np.testing.assert_array_equal(a.action, b.action)


def test_objective_equals_the_vector_env_reset_with_the_same_seed():
    objective = GainObjective(episodes=5, seed=11)
    actions = np.array([[0.25, -0.5, 0.75, 0.5, -0.125], [0.0] * 5], np.float32)
    rewards, infos = objective.rewards(actions)
    env = ObserverGainTuningVectorEnv(num_envs=5, scenario="train", metrics=False)
    for k, a in enumerate(actions):
        env.reset(seed=11)
        _, r, *_ = env.step(np.tile(a, (5, 1)))
        np.testing.assert_array_equal(r, rewards[k])
    np.testing.assert_array_equal(objective(actions), rewards.mean(axis=1))
    assert [i["rms_e"] for i in infos[0]] == pytest.approx(-rewards[0])


def test_objective_of_a_fixed_agent_equals_its_action():
    objective = GainObjective(episodes=3, seed=2)
    agent = FixedGainAgent("x", [0.5, 0.25, -0.25, 0.75, 0.0])
    r, _ = objective.agent_rewards(agent)
    np.testing.assert_array_equal(r, objective.rewards(agent.action)[0][0])


def test_fixed_gain_file_round_trips(tmp_path, tuned):
    agent = FixedGainAgent(
        "cmaes",
        tuned.action,
        "tuned",
        {"problem": "paper_implementable"},
        result=tuned.as_dict(),
        command="dob tune-gain --episodes 4",
    )
    path = agent.save(tmp_path / "sub" / "agent.yaml")
    back = FixedGainAgent.from_file(path)
    assert back.to_dict() == agent.to_dict()
    np.testing.assert_array_equal(back.action, agent.action)
    assert back.result["score"] == tuned.score
    assert back.command == agent.command
    assert back.task_kwargs == {"problem": "paper_implementable"}
    assert load_agent(str(path)).to_dict() == agent.to_dict()
    # the float32 action survives YAML exactly: the file scores what was tuned
    objective = GainObjective(episodes=TINY["episodes"], seed=TINY["seed"])
    assert objective(back.action) == tuned.score


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("action: [0.0, 0.0, 0.0, 0.0, 0.0]\nbogus: 1\n", "agent.bogus"),
        ("name: x\n", "agent.action"),
        ("action: [0.0, 2.0]\n", "action"),
        ("action: [0.0]\nresult: 3\n", "agent.result"),
    ],
)
def test_bad_fixed_gain_files_name_the_field(tmp_path, text, field):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        FixedGainAgent.from_file(path)
    assert info.value.field == field


def test_gain_for_gives_the_l_of_the_env_stepped_with_that_action():
    env = ObserverGainTuningEnv("train", metrics=False)
    task = GainTask("train")
    rng = np.random.default_rng(0)
    for k in range(3):
        env.reset(seed=k)
        a = rng.uniform(-1.0, 1.0, 5).astype(np.float32)
        _, _, _, _, info = env.step(a)
        L = gain_for(task, env.episode.scenario, a)
        np.testing.assert_array_equal(L, info["L"])
        # and back: the action of that L gives the same L
        back = action_for_gain(task, env.episode.scenario, L)
        np.testing.assert_allclose(gain_for(task, env.episode.scenario, back), L, rtol=1e-9)


def test_nlp_designs_are_actions_of_the_pole_map():
    objective = GainObjective(episodes=1, seed=0)
    s = objective.draws[0].scenario
    aug = objective.task.context(s)[0].aug
    for design in ("nlp_robust", "nlp_implementable", "paper", "l0"):
        L = resolve_controller(design, aug)
        a = objective.action_of(L)
        assert np.all(np.abs(a) <= 1.0)
        np.testing.assert_allclose(gain_for(objective.task, s, a), L, rtol=1e-9)


def test_shipped_cmaes_agent_loads_and_beats_the_centre_of_the_box():
    agent = load_agent("cmaes")
    assert agent.kind == "gain" and agent.action.shape == (5,)
    assert np.all(np.abs(agent.action) <= 1.0)
    assert agent.result["score"] > agent.result["start_score"]
    assert agent.command.startswith("dob tune-gain")


def test_shipped_gain_agent_loads_and_predicts_actions_in_the_box():
    agent = load_agent("gain")
    assert agent.kind == "gain"
    assert agent.trained_seeds == (0,)
    contexts = GainObjective(episodes=7, seed=3).contexts()
    one, _ = agent.predict(contexts[0])
    assert one.shape == (5,)
    batch, _ = agent.predict(contexts)
    assert batch.shape == (7, 5)
    assert np.all(np.abs(batch) <= 1.0)
    np.testing.assert_allclose(batch[0], one, rtol=1e-6, atol=1e-7)
    seeds = load_agent_seeds("gain")
    assert [s.trained_seeds for s in seeds] == [(k,) for k in range(10)]
    for s in seeds:
        a, _ = s.predict(contexts)
        assert a.shape == (7, 5) and np.all(np.abs(a) <= 1.0)


def _cli(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_tune_gain_writes_a_loadable_agent_file(tmp_path, capsys):
    out = tmp_path / "cmaes.yaml"
    argv = ["tune-gain", "--episodes", "3", "--generations", "2", "--popsize", "3"]
    code, stdout, err = _cli([*argv, "--out", str(out), "--json", "--no-progress"], capsys)
    assert code == 0, err
    report = json.loads(stdout)
    agent = FixedGainAgent.from_file(out)
    assert agent.name == "cmaes"
    assert report["action"] == agent.to_dict()["action"]
    for key in ("score", "evaluations", "seconds", "best_per_generation"):
        assert key in agent.result
    assert agent.result["episodes"] == 3
    assert agent.command.startswith("dob tune-gain --scenario train --episodes 3")


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--episodes", "0"], "--episodes"),
        (["--generations", "many"], "--generations"),
        (["--popsize", "1"], "--popsize"),
        (["--seed", "-1"], "--seed"),
        (["--sigma0", "3"], "--sigma0"),
        (["--scenario", "no-such-distribution"], "scenario"),
        (["--out", "{tmp}"], "--out"),
        (["--out", "{tmp}/agent.txt"], "--out"),
    ],
)
def test_tune_gain_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, field):
    argv = [a.format(tmp=tmp_path) for a in argv]
    code, out, err = _cli(["tune-gain", *argv, "--no-progress"], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dob tune-gain: error: ")
    assert field in lines[0]
    assert out == ""


def test_evaluator_keeps_the_gain_and_draw_of_a_diverged_episode():
    """A diverged sub-env is redrawn with the env's default gain on its next step: the batch
    must still hold the episode's own gain and scenario (robust metrics are computed on them)."""
    from train.evaluation.evaluate import robust_metrics, run_episodes

    # an L that breaks (24b) and diverges on draw 4 of `test` (K_N 1.7, 3 ms delay)
    agent = FixedGainAgent("fast", [0.9412452, 0.4002425, -0.7566515, 0.0376281, 0.8914605])
    batch = run_episodes(agent, "test", 1, 4)
    assert batch.diverged[0]
    task = agent.task("test")
    np.testing.assert_array_equal(batch.gains[0], gain_for(task, batch.scenarios[0], agent.action))
    assert batch.scenarios[0].plant.K_N > 1.5
    robust = robust_metrics(agent, [batch])
    assert robust["wu_t"] > 1.0 and robust["violation_fraction"] == 1.0


def test_tune_gain_writes_by_default_into_runs_never_over_the_shipped_agent():
    from train.cli.tune_gain import DEFAULT_OUT

    assert DEFAULT_OUT.parts[0] == "runs"
    assert "models" not in DEFAULT_OUT.parts


def test_tune_gain_refuses_an_existing_default_out_before_tuning(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DOB_RUNS", raising=False)
    existing = tmp_path / "runs" / "cmaes" / "cmaes.yaml"
    existing.parent.mkdir(parents=True)
    existing.write_text("# an earlier result\n")
    code, out, err = _cli(["tune-gain", "--episodes", "1", "--generations", "1"], capsys)
    assert code == 2 and out == ""
    assert err.strip() == (
        "dob tune-gain: error: --out: runs/cmaes/cmaes.yaml exists; give a new path, or "
        "--force to overwrite it"
    )
    assert existing.read_text() == "# an earlier result\n"


def test_tune_gain_force_overwrites(tmp_path, capsys):
    out = tmp_path / "cmaes.yaml"
    out.write_text("# an earlier result\n")
    argv = ["tune-gain", "--episodes", "2", "--generations", "1", "--popsize", "2"]
    code, _, err = _cli([*argv, "--out", str(out), "--force", "--no-progress"], capsys)
    assert code == 0, err
    assert FixedGainAgent.from_file(out).result["episodes"] == 2
