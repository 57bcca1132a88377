"""``dob export --onnx``: each seed's actor as ONNX equals the torch policy; ONNX files as agents."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

import onnx

from agents.onnx_agent import OnnxAgent, load_onnx_agents
from agents.registry import load_agent, load_agent_seeds
from dob_env.errors import ConfigError
from dob_env.files import sha256_file
from train.cli import main
from train.evaluation.evaluate import episode_metrics, run_episodes

#: float32 unit roundoff.
U = 2.0**-24
#: Allowance for one tanh of either implementation [absolute]: onnxruntime's (MLAS, a
#: rational approximation) is within 3.3e-7 of the float64 tanh on a grid of 2e6 points in
#: [-12, 12], torch's within 3.1e-8; 2^-20 = 9.5e-7 covers both with a margin.
TANH_ERR = 2.0**-20


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Two seeds of ``residual`` exported into one folder, and ``dob export`` of ``gain@0``.

    Returns ``{name: (folder, torch agents)}``.
    """
    from train.export.onnx_model import export_agent

    seeds = [load_agent("residual@0"), load_agent("residual@1")]
    folder = tmp_path_factory.mktemp("onnx") / "residual"
    folder.mkdir()
    export_agent(seeds, folder, name="residual")
    out = {"residual": (folder, seeds)}
    folder = tmp_path_factory.mktemp("onnx") / "gain_0"
    assert main(["export", "--agent", "gain@0", "--onnx", str(folder)]) == 0
    out["gain@0"] = (folder, [load_agent("gain@0")])
    return out


def _float32_bound(agent, obs: np.ndarray) -> np.ndarray:
    """A bound on |action_a - action_b| of two float32 evaluations of the actor at ``obs``.

    Both start from the same normalized float32 input (the normalization runs in float64 in
    both and is cast once). Each ``Linear`` of width n in float32, in any summation order,
    is within gamma_n (|W| |h| + |b|) of the exact result (Higham, Accuracy and Stability,
    3.5), gamma_n = n u / (1 - n u); the error already in h propagates through |W|; tanh is
    1-Lipschitz plus its own error (:data:`TANH_ERR`). Two implementations: twice each.
    """
    import torch

    policy = agent.model.policy
    layers = [*policy.mlp_extractor.policy_net, policy.action_net]
    h = agent.normalize(obs).astype(np.float64)
    err = np.zeros_like(h)
    for layer in layers:
        if isinstance(layer, torch.nn.Linear):
            W = layer.weight.detach().double().numpy()
            b = layer.bias.detach().double().numpy()
            n = W.shape[1]
            gamma = n * U / (1 - n * U)
            err = err @ np.abs(W).T + 2 * gamma * (np.abs(h) @ np.abs(W).T + np.abs(b))
            h = h @ W.T + b
        elif isinstance(layer, torch.nn.Tanh):
            h = np.tanh(h)
            err = err + 2 * TANH_ERR
        else:  # pragma: no cover - the shipped policies are Linear/Tanh stacks
            raise AssertionError(f"no bound for {layer}")
    return err


def _recorded(agent, scenarios=("case2", "test")) -> np.ndarray:
    """Observations the torch policy acted on (case2, and 8 draws of test)."""
    rows = []
    for scenario in scenarios:
        b = run_episodes(agent, scenario, 1 if scenario == "case2" else 8, record_observations=True)
        for e in range(b.episodes):
            rows.append(b.observations[e, : int(b.n_valid[e]) // b.n_substeps])
    return np.concatenate(rows)


def test_onnx_actions_equal_the_torch_actions_on_recorded_observations(exported):
    folder, (torch_agent, *_) = exported["residual"]
    onnx_agent = load_onnx_agents(folder)[0]
    obs = _recorded(torch_agent)
    assert obs.shape[0] > 1000 and obs.dtype == np.float32
    a_torch, _ = torch_agent.predict(obs)
    a_onnx, _ = onnx_agent.predict(obs)
    diff = np.abs(a_onnx - a_torch)
    bound = _float32_bound(torch_agent, obs)
    assert np.all(diff <= bound), (diff.max(), bound.min())
    assert diff.max() < 1e-5  # far below the action's resolution of interest (it is in [-1, 1])
    # clipped as SB3's predict does: never outside the action space
    assert np.all(np.abs(a_onnx) <= 1.0)
    # the statistics are folded in: the network fed raw observations is another function
    assert np.abs(torch_agent.actor(obs) - a_onnx).max() > 1e-2


def test_a_gain_agents_onnx_actions_equal_its_torch_actions(exported):
    folder, (torch_agent,) = exported["gain@0"]
    (onnx_agent,) = load_onnx_agents(folder)
    assert onnx_agent.kind == "gain" and onnx_agent.task_kwargs == torch_agent.task_kwargs
    from dob_env.sim.randomization import load_scenario_or_distribution

    dist = load_scenario_or_distribution("test")
    task = torch_agent.task(dist)
    rng = np.random.default_rng(0)
    contexts = np.stack([task.observe(dist.sample(rng)) for _ in range(64)]).astype(np.float32)
    a_torch, _ = torch_agent.predict(contexts)
    a_onnx, _ = onnx_agent.predict(contexts)
    bound = _float32_bound(torch_agent, contexts)
    assert np.all(np.abs(a_onnx - a_torch) <= bound)


def test_an_exported_policy_scores_as_the_torch_one(exported):
    folder, (torch_agent, *_) = exported["residual"]
    onnx_agent = load_agent(folder / "seed_0.onnx")
    assert isinstance(onnx_agent, OnnxAgent) and onnx_agent.env_kwargs == torch_agent.env_kwargs
    # case2 has an ideal sensor: the loop is smooth in the actions, and actions within
    # 1e-6 of each other move the settled RMS by far less than 1e-6 of itself (measured:
    # 8e-9 relative)
    a = episode_metrics(run_episodes(torch_agent, "case2", 1), 5.0)
    b = episode_metrics(run_episodes(onnx_agent, "case2", 1), 5.0)
    np.testing.assert_allclose(b["rms_e_settled"], a["rms_e_settled"], rtol=1e-6)
    np.testing.assert_allclose(b["rms_e"], a["rms_e"], rtol=1e-6)
    # test's draws have a 4096-count encoder: a last-bit difference may flip one count
    # (1.5e-3 rad) and move one episode's RMS by about 1 %; the mean over episodes stays
    # within 1 % (measured on 10 draws of five seeds: 0.06 %)
    a = episode_metrics(run_episodes(torch_agent, "test", 4), 1.0)
    b = episode_metrics(run_episodes(onnx_agent, "test", 4), 1.0)
    assert np.mean(b["rms_e_settled"]) == pytest.approx(np.mean(a["rms_e_settled"]), rel=1e-2)


def test_the_manifest_names_each_seed_its_hashes_and_its_io(exported):
    folder, (torch_agent, *_) = exported["residual"]
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["agent"] == "residual" and manifest["env_kwargs"] == torch_agent.env_kwargs
    assert [s["seed"] for s in manifest["seeds"]] == [0, 1]
    seed = manifest["seeds"][0]
    assert seed["seed"] == 0 and seed["file"] == "seed_0.onnx"
    assert seed["sha256"] == sha256_file(folder / "seed_0.onnx")
    assert seed["sources"] == torch_agent.model_files  # the zip and its obs statistics
    assert set(seed["sources"]) == {"best_model.zip", "best_obs_norm.npz"}
    agent = OnnxAgent(folder / "seed_0.onnx")
    io = agent.session.get_inputs()[0], agent.session.get_outputs()[0]
    assert [io[0].name, io[1].name] == [seed["input"]["name"], seed["output"]["name"]]
    assert io[0].shape[1:] == seed["input"]["shape"][1:] == [11]
    assert io[1].shape[1:] == seed["output"]["shape"][1:] == [1]
    assert agent.trained_seeds == (0,) and agent.name == "residual"  # its metadata
    from train.bench.certificates import agent_certificate

    cert = agent_certificate(folder, [agent])
    assert cert["status"] == "not certifiable" and "torch agent" in cert["reason"]


def test_each_seed_is_exported_and_the_folder_loads_as_the_seeds(exported):
    folder, torch_seeds = exported["residual"]
    onnx_seeds = load_agent_seeds(str(folder))
    assert [a.trained_seeds for a in onnx_seeds] == [a.trained_seeds for a in torch_seeds]
    assert {a.name for a in onnx_seeds} == {folder.name}
    obs = np.zeros((3, 11), np.float32)
    for t, o in zip(torch_seeds, onnx_seeds, strict=True):
        np.testing.assert_allclose(o.predict(obs)[0], t.predict(obs)[0], atol=1e-5)


def _copy(src: Path, dst: Path, mutate=None) -> Path:
    model = onnx.load(src)
    if mutate is not None:
        mutate(model)
    onnx.save_model(model, dst)
    return dst


def test_bad_onnx_files_are_refused_with_the_reason(exported, tmp_path):
    folder, _ = exported["residual"]
    src = folder / "seed_0.onnx"
    # a file its manifest does not know: damaged or replaced
    bad = tmp_path / "tampered"
    bad.mkdir()
    (bad / "manifest.json").write_text((folder / "manifest.json").read_text())
    _copy(src, bad / "seed_0.onnx", lambda m: m.metadata_props.pop())
    with pytest.raises(ConfigError, match="damaged or was replaced"):
        load_agent(bad)
    # without the loop it runs on
    plain = _copy(src, tmp_path / "plain.onnx", lambda m: m.ClearField("metadata_props"))
    with pytest.raises(ConfigError, match=re.escape("no 'dob.env_kwargs' metadata")):
        load_agent(plain)

    # on a loop the env does not have
    def wrong_loop(m):
        for p in m.metadata_props:
            if p.key == "dob.env_kwargs":
                p.value = json.dumps({"base": "pid"})

    with pytest.raises(ConfigError, match=re.escape("dob.env_kwargs: base: must be one of")):
        load_agent(_copy(src, tmp_path / "wrong.onnx", wrong_loop))
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"\x00not a protobuf" * 10)
    with pytest.raises(ConfigError, match="not a valid ONNX model"):
        load_agent(garbage)
    with pytest.raises(ConfigError, match="is missing"):
        load_agent(tmp_path / "nowhere.onnx")


@pytest.mark.parametrize(
    "agent, reason",
    [("two-dof:im", "not a learned SB3 policy"), ("residual_lstm@0", "is recurrent (LSTM)")],
)
def test_agents_without_an_exportable_actor_are_one_line(agent, reason, tmp_path, capsys):
    assert main(["export", "--agent", agent, "--onnx", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and reason in err


def test_an_onnx_policy_made_elsewhere_is_an_agent(tmp_path):
    """A graph built by hand with onnx.helper (a linear law and a clip) scores as the same law
    in agents.linear on case2."""
    from onnx import TensorProto, helper, numpy_helper

    from agents.linear import LinearFeedbackAgent
    from agents.registry import IM_LOOP

    gains = {"tracking_error": 10.0, "reference_rate": 0.2, "angle_rate_estimate": -0.2}
    ref = LinearFeedbackAgent(
        gains, base="two-dof", controller="im_schedule", action_scale=0.5, loop=IM_LOOP
    )
    row = ref.observation_jacobian(np.zeros((1, 11)))[0]  # d action / d obs inside the clip
    graph = helper.make_graph(
        [
            helper.make_node("MatMul", ["obs", "W"], ["raw"]),
            helper.make_node("Clip", ["raw", "lo", "hi"], ["act"]),
        ],
        "linear",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["n", 11])],
        [helper.make_tensor_value_info("act", TensorProto.FLOAT, ["n", 1])],
        initializer=[
            numpy_helper.from_array(row[:, None].astype(np.float32), "W"),
            numpy_helper.from_array(np.array(-1.0, np.float32), "lo"),
            numpy_helper.from_array(np.array(1.0, np.float32), "hi"),
        ],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)], ir_version=10)
    helper.set_model_props(model, {"dob.env_kwargs": json.dumps(ref.env_kwargs)})
    path = tmp_path / "linear.onnx"
    onnx.save_model(model, path)
    agent = load_agent(path)
    assert agent.name == str(path) and agent.env_kwargs == ref.env_kwargs
    a = episode_metrics(run_episodes(agent, "case2", 1), 5.0)
    b = episode_metrics(run_episodes(ref, "case2", 1), 5.0)
    # float32 weights against float64 ones: a relative change of ~1e-7 in the correction,
    # which the smooth case2 loop (ideal sensor) turns into far less than 1e-6 of the RMS
    np.testing.assert_allclose(a["rms_e_settled"], b["rms_e_settled"], rtol=1e-6)
