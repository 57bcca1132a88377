"""A controller of one's own as an agent: ``--agent package.module:attribute`` (agents/plugin.py)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from agents.linear import LinearFeedbackAgent
from agents.plugin import PluginAgent, is_plugin_spec, load_plugin
from agents.registry import IM_LOOP, load_agent, load_agent_seeds
from dob_env.errors import ConfigError
from dob_env.files import sha256_file
from train.cli import main
from train.evaluation.evaluate import episode_metrics, run_episodes

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = "examples.my_controller:PDCorrection"

#: A suite of two cheap scenarios, no sweeps, no families: the bench's plumbing, fast.
TINY = """
agents: [two-dof:im]
headline: [case2, test]
scenarios:
  - {name: case2, scenario: case2, episodes: 1, settle: 5.0}
  - {name: test, scenario: test, episodes: 3, seed: 0, settle: 1.0}
family_base: two-dof
quick: {episodes: 2, sweep_episodes: 1, sweep_points: 1}
"""


def _module(tmp_path: Path, monkeypatch, name: str, body: str) -> str:
    """Write ``name.py`` in ``tmp_path`` (the current directory, so importable)."""
    (tmp_path / f"{name}.py").write_text("import numpy as np\n\n" + textwrap.dedent(body))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, name, raising=False)
    return name


GOOD_PREDICT = """
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros((len(observation), 1), np.float32), state
"""
GOOD_CLASS = "class A:\n" + GOOD_PREDICT


def test_plugin_specs_are_module_colon_attribute():
    assert is_plugin_spec(EXAMPLE) and is_plugin_spec("pkg.mod:Factory.make")
    assert is_plugin_spec("my dir/ctrl.py:PID") and is_plugin_spec("/abs/ctrl.py:make")
    for text in ("residual", "runs/x", "a.onnx", "mod:", ":Attr", "a b:c", "a/b:c", "x.py:"):
        assert not is_plugin_spec(text), text
    assert is_plugin_spec("dob:none") and load_agent("dob:none").name == "dob:none"  # names first


def test_a_plugin_is_imported_only_with_trust(tmp_path, monkeypatch):
    body = "import pathlib\npathlib.Path('imported').write_text('ran')\n" + GOOD_CLASS
    name = _module(tmp_path, monkeypatch, "dob_plugin_untrusted", body)
    with pytest.raises(ConfigError) as err:
        load_agent(f"{name}:A")
    assert err.value.field == "trust" and "--trust" in str(err.value)
    assert not (tmp_path / "imported").exists()  # its code did not run
    assert load_agent(f"{name}:A", trust=True).name == f"{name}:A"
    assert (tmp_path / "imported").read_text() == "ran"


def test_the_example_is_the_linear_feedback_it_documents_on_case2():
    """Its RMS equals the same PD law as agents.linear builds it (an independent path)."""
    agent = load_agent(EXAMPLE, trust=True)
    assert isinstance(agent, PluginAgent) and agent.name == EXAMPLE
    assert agent.env_kwargs == {"base": "two-dof", "controller": "im_schedule", **IM_LOOP,
                                "action_scale": 0.5}  # fmt: skip
    kp, kd = 10.0, 0.2  # the example's defaults
    gains = {"tracking_error": kp, "reference_rate": kd, "angle_rate_estimate": -kd}
    ref = LinearFeedbackAgent(
        gains, base="two-dof", controller="im_schedule", action_scale=0.5, loop=IM_LOOP
    )
    a = run_episodes(agent, "case2", 1, record_observations=True)
    b = run_episodes(ref, "case2", 1)
    ma, mb = episode_metrics(a, 5.0), episode_metrics(b, 5.0)
    # the two round differently in the last bit; case2 has an ideal sensor (no quantization
    # flip amplifies it), so the scores agree to far better than 1e-6
    np.testing.assert_allclose(ma["rms_e_settled"], mb["rms_e_settled"], rtol=1e-6)
    assert np.abs(a.correction).max() > 1e-3  # it acts
    obs = a.observations[0, : int(a.n_valid[0]) // a.n_substeps]
    np.testing.assert_allclose(
        agent.observation_jacobian(obs), ref.observation_jacobian(obs), rtol=1e-6, atol=1e-12
    )


def test_the_example_runs_through_dob_evaluate(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    argv = ["evaluate", "--agent", EXAMPLE, "--trust", "--scenario", "case2", "--json"]
    assert main([*argv, "--settle", "5", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["agent"] == EXAMPLE and res["kind"] == "residual" and res["episodes"] == 1
    assert res["metrics"]["rms_e_settled"]["mean"] > 0
    assert res["certificate"]["status"] == "missing"  # computable (it has a Jacobian)


def test_the_example_runs_through_dob_bench_beside_two_dof_im(tmp_path, monkeypatch, capsys):
    suite = tmp_path / "tiny.yaml"
    suite.write_text(TINY)
    out = tmp_path / "bench"
    monkeypatch.chdir(ROOT)
    argv = ["bench", "--suite", str(suite), "--quick", "--out", str(out), "--no-progress"]
    assert main([*argv, "--agents", "two-dof:im", EXAMPLE, "--trust"]) == 0
    assert EXAMPLE in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert {(r["agent"], r["scenario"]) for r in results} == {
        (a, s) for a in ("two-dof:im", EXAMPLE) for s in ("case2", "test")
    }
    journal = (out / "results.jsonl").read_text().splitlines()
    assert json.loads(journal[0])["suite"]["agents"] == ["two-dof:im", EXAMPLE]
    # the bench's case2 number is dob evaluate's: one evaluator
    row = next(r for r in results if r["agent"] == EXAMPLE and r["scenario"] == "case2")
    alone = episode_metrics(run_episodes(load_plugin(EXAMPLE, trust=True), "case2", 1), 5.0)
    assert row["metrics"]["rms_e_settled"]["mean"] == pytest.approx(alone["rms_e_settled"][0])
    assert EXAMPLE in (out / "report.md").read_text()


@pytest.mark.slow
def test_the_example_runs_through_the_quick_default_bench(tmp_path):
    out = tmp_path / "bench"
    run = subprocess.run(
        [
            *(sys.executable, "-m", "train.cli", "bench", "--quick", "--out", str(out)),
            *("--agents", "two-dof:im", EXAMPLE, "--trust", "--no-progress"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert run.returncode == 0, run.stderr
    results = json.loads((out / "results.json").read_text())
    assert {r["agent"] for r in results} == {"two-dof:im", EXAMPLE}


# --------------------------------------------------------------------------- bad forms
def _one_line_error(capsys, spec: str, scenario: str = "case2") -> str:
    argv = ["evaluate", "--agent", spec, "--trust", "--scenario", scenario, "--no-progress"]
    assert main([*argv, "--settle", "5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("dob evaluate: error: agent: "), err
    return err


@pytest.mark.parametrize(
    "attr_body, spec_attr, expect",
    [
        ("", "Missing", "has no attribute 'Missing'"),
        (
            "X = 3\n",
            "X",
            "expected a class or a factory returning an agent, got an object of type int",
        ),
        ("class A:\n    pass\n", "A", "A has no predict(observation, state, episode_start"),
        (
            "class A:\n    def predict(self, observation):\n        return observation, None\n",
            "A",
            "does not take (observation, state, episode_start, deterministic)",
        ),
        ("class A:\n    kind = 'pid'\n" + GOOD_PREDICT, "A", "kind must be one of"),
        (
            "class A:\n    classical = 'yes'\n" + GOOD_PREDICT,
            "A",
            "classical must be True or False",
        ),
        (
            "class A:\n    env_kwargs = {'base': 'pid'}\n" + GOOD_PREDICT,
            "A",
            "env_kwargs: base: must be one of",
        ),
        (
            "class A:\n    env_kwargs = {'gains': 1}\n" + GOOD_PREDICT,
            "A",
            "env_kwargs: gains: unknown argument of the residual env",
        ),
        (
            "def make():\n    raise RuntimeError('no licence\\nsee the log')\n",
            "make",
            "calling it raised RuntimeError: no licence",
        ),
    ],
)
def test_a_plugin_of_the_wrong_form_is_one_line(
    tmp_path, monkeypatch, capsys, attr_body, spec_attr, expect
):
    name = _module(tmp_path, monkeypatch, f"dob_plugin_form_{abs(hash(expect)) % 10**8}", attr_body)
    err = _one_line_error(capsys, f"{name}:{spec_attr}")
    assert expect in err


def test_a_missing_module_and_a_failing_import_are_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert "no module named 'no_such_pkg'" in _one_line_error(capsys, "no_such_pkg.ctrl:A")
    name = _module(tmp_path, monkeypatch, "dob_plugin_imports", "import no_such_dep\n")
    err = _one_line_error(capsys, f"{name}:A")
    assert f"importing {name} failed: no module named 'no_such_dep'" in err
    name = _module(tmp_path, monkeypatch, "dob_plugin_syntax", "def f(:\n")
    assert "raised SyntaxError" in _one_line_error(capsys, f"{name}:f")


def test_an_observation_of_another_size_is_named_with_episode_and_step(
    tmp_path, monkeypatch, capsys
):
    body = "class A:\n    obs_dim = 7\n" + GOOD_PREDICT
    name = _module(tmp_path, monkeypatch, "dob_plugin_obs", body)
    err = _one_line_error(capsys, f"{name}:A")
    assert "expects observations of size 7 (its obs_dim), the env gives (11,)" in err
    assert "at control step 0 (t = 0.000 s) of the episode of seed 0" in err


@pytest.mark.parametrize(
    "returned, expect",
    [
        ("np.zeros((len(observation), 2))", "actions of shape (1, 2), expected (1, 1)"),
        ("np.zeros(3)", "actions of shape (3,), expected (1, 1)"),
        ("np.full((len(observation), 1), np.nan)", "actions that are not finite"),
        ("[['a']] * len(observation)", "its actions are not numbers"),
        ("np.zeros(1), None", "predict must return (actions, state), got tuple"),
    ],
)
def test_actions_of_the_wrong_shape_are_one_line(tmp_path, monkeypatch, capsys, returned, expect):
    body = f"""
    class A:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return {returned}, state
    """
    name = _module(tmp_path, monkeypatch, f"dob_plugin_act_{abs(hash(expect)) % 10**8}", body)
    err = _one_line_error(capsys, f"{name}:A")
    assert expect in err and "at control step 0" in err


def test_an_exception_inside_predict_names_the_episode_and_the_step(tmp_path, monkeypatch, capsys):
    """On a batch of 4 episodes, the one whose error grows first fails at its own step."""
    body = """
    class A:
        def __init__(self):
            self.calls = 0

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            if episode_start is not None and np.all(episode_start):
                self.calls = 0
            self.calls += 1
            if self.calls > 3 and len(observation) > 1:
                raise ZeroDivisionError("gain schedule at 1/0")
            return np.zeros((len(observation), 1), np.float32), state
    """
    name = _module(tmp_path, monkeypatch, "dob_plugin_raises", body)
    argv = ["evaluate", "--agent", f"{name}:A", "--trust", "--scenario", "test"]
    assert main([*argv, "--episodes", "4", "--seed", "10", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "predict raised ZeroDivisionError: gain schedule at 1/0" in err
    assert "at control step 3 (t = 0.030 s)" in err
    # a batch-only failure: no single episode reproduces it, so the seeds are all named
    assert "of one of the episodes of seeds 10-13" in err


def test_an_exception_of_one_episode_is_located_in_its_batch(tmp_path, monkeypatch):
    body = """
    class A:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            if np.any(np.abs(observation[:, 1]) > 0.5):  # the reference beyond 0.5 rad
                raise ValueError("reference out of my range")
            return np.zeros((len(observation), 1), np.float32), state
    """
    name = _module(tmp_path, monkeypatch, "dob_plugin_one_row", body)
    agent = load_agent(f"{name}:A", trust=True)
    with pytest.raises(ConfigError) as err:
        run_episodes(agent, "test", 6, seed=0)
    text = str(err.value)
    assert "predict raised ValueError: reference out of my range" in text
    assert "of the episode of seed " in text
    seed = int(text.rsplit("seed ", 1)[1])
    # that episode alone fails at the same step, with the same message
    with pytest.raises(ConfigError) as alone:
        run_episodes(load_agent(f"{name}:A", trust=True), "test", 1, seed=seed)
    assert str(alone.value).split(" of the episode")[0] == text.split(" of the episode")[0]


def test_a_plugin_agent_is_one_seed_and_keeps_its_spec_as_name(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    agents = load_agent_seeds(EXAMPLE, trust=True)
    assert [a.name for a in agents] == [EXAMPLE] and agents[0].trained_seeds == ()
    # a certificate names the code it measured, as it names a model zip
    example = ROOT / "examples" / "my_controller.py"
    assert agents[0].model_files == {"my_controller.py": sha256_file(example)}
    # one observation or a batch, as SB3's predict
    obs = np.zeros((3, 11), np.float32)
    obs[:, 0] = [0.01, 0.02, -1.0]
    batch, _ = agents[0].predict(obs)
    assert batch.shape == (3, 1) and agents[0].predict(obs[1])[0].shape == (1,)
    assert agents[0].predict(obs[1])[0][0] == batch[1, 0]
    assert batch[2, 0] == -1.0  # -0.1 rad of error: -1 N m, beyond the 0.5 N m scale: clipped


def test_the_example_runs_through_dob_certify_and_its_gains_are_its_pd_law(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    argv = ["certify", "--agent", EXAMPLE, "--trust", "--scenarios", "case2", "--episodes", "1"]
    assert main([*argv, "--points", "4", "--kn-points", "3", "--no-progress", "--json"]) == 0
    cert = json.loads(capsys.readouterr().out)
    (seed,) = cert["seeds"]
    # the certificate reads the loop gains off the plugin's Jacobian, in N m per physical unit
    assert seed["median_gains"]["e"] == pytest.approx(10.0)  # kp [N m/rad]
    assert seed["median_gains"]["ydot_hat"] == pytest.approx(-0.2)  # -kd [N m s/rad]
    assert seed["targets"]["kn_set_inside"] and seed["targets"]["disk_margin_ratio_ok"]


def test_a_plugin_without_a_jacobian_is_not_certified_in_one_line(tmp_path, monkeypatch, capsys):
    name = _module(tmp_path, monkeypatch, "dob_plugin_nojac", GOOD_CLASS)
    argv = ["certify", "--agent", f"{name}:A", "--trust", "--scenarios", "case2"]
    assert main([*argv, "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "its policy has no Jacobian (not differentiable)" in err
    # and the bench's and dob evaluate's certificate cell says why, instead of "missing"
    argv = ["evaluate", "--agent", f"{name}:A", "--trust", "--scenario", "case2", "--json"]
    assert main([*argv, "--no-progress"]) == 0
    cert = json.loads(capsys.readouterr().out)["certificate"]
    assert cert["status"] == "not certifiable" and "without observation_jacobian" in cert["reason"]


def test_a_file_of_ones_own_is_a_plugin_by_its_path(tmp_path):
    ctrl = tmp_path / "my dir" / "pd.py"
    ctrl.parent.mkdir()
    ctrl.write_text((ROOT / "examples" / "my_controller.py").read_text())
    agent = load_agent(f"{ctrl}:PDCorrection", trust=True)
    same = load_agent(EXAMPLE, trust=True)
    obs = np.random.default_rng(0).normal(size=(50, 11)).astype(np.float32)
    np.testing.assert_array_equal(agent.predict(obs)[0], same.predict(obs)[0])
    assert agent.model_files == {"pd.py": sha256_file(ctrl)}
    with pytest.raises(ConfigError, match="no file"):
        load_agent(f"{tmp_path / 'nowhere.py'}:A", trust=True)
    (tmp_path / "bad.py").write_text("raise OSError('no device')\n")
    with pytest.raises(ConfigError, match="raised OSError: no device"):
        load_agent(f"{tmp_path / 'bad.py'}:A", trust=True)
