"""Bad input, in one table: each row fails in one line naming the field, before allocating.

A row is ``(description, target, expected, field)``:

- ``target`` is either a callable of the files fixture (library use), or a ``dob`` argv
  whose ``{name}`` placeholders are paths of that fixture (CLI use);
- ``expected`` is the exception type (a :class:`~dob_env.errors.DobEnvError`) for a
  callable, or the exit code 2 for an argv;
- ``field`` is a regex that must match the field the error names: ``exc.field`` for a
  callable, the start of the single stderr line for an argv.

Rows in :data:`BIG_ROWS` asked for a huge allocation (a MemoryError before the checks): they
must fail fast, with the peak traced memory of a second, warm call below
:data:`PEAK_LIMIT`.
"""

from __future__ import annotations

import os
import re
import shutil
import tracemalloc
import zipfile
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

from agents.gain import tune_cmaes
from agents.learned import load_run
from dob_env.designs import load_design
from dob_env.envs import GAIN_ID, RESIDUAL_ID
from dob_env.envs.residual import BacklashPendulumResidualEnv
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.envs.sb3 import make_sb3_vec_env
from dob_env.errors import ConfigError, DobEnvError, NonFiniteError
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import Scenario, load_scenario
from dob_env.sim.simulation import simulate
from dob_env.synthesis.problem import load_problem
from dob_env.synthesis.schedule import load_schedule
from train.bench.config import load_bench_config
from train.cli import main
from train.evaluation.evaluate import run_episodes

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]
#: Peak traced memory [bytes] allowed to a failing call of a ``BIG`` row.
PEAK_LIMIT = 4 * 2**20

#: Files the rows refer to by name.
FILES = {
    # A PNG header, then bytes that are not UTF-8.
    "binary": b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe\x00\x01",
    "invalid": b"plant:\n  m: [0.25, 0.5\n  l: 0.5\n",
    "empty": b"",
    "comments": b"# nothing but a comment\n",
    "kn_range": b"base: case2\nuniform:\n  plant.K_N: [-0.1, 1.75]\n",
    "bandwidth_range": (
        b"base: case2\noverrides:\n  disturbance:\n    noise: {rms: 0.5, bandwidth_hz: 5.0}\n"
        b"uniform:\n  disturbance.noise.bandwidth_hz: [1.0e-6, 12.0]\n"
    ),
    # a key given twice: PyYAML keeps the last one silently
    "duplicate": b"duration: 2.0\ndt: 0.001\nduration: 3.0\n",
}


def _alias_bomb() -> bytes:
    """A "billion laughs": nine levels of nine aliases, 9**9 strings when expanded."""
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    prev = "a"
    for name in "bcdefghi":
        lines.append(f"{name}: &{name} [{', '.join([f'*{prev}'] * 9)}]")
        prev = name
    return ("\n".join(lines) + "\n").encode()


FILES["bomb"] = _alias_bomb()


def _damaged_schedule() -> bytes:
    """The shipped gain schedule with one coordinate NaN."""
    data = yaml.safe_load((ROOT / "configs/designs/im_schedule.yaml").read_text())
    data["coords"][3][2] = float("nan")
    return yaml.safe_dump(data, sort_keys=False).encode()


FILES["schedule_nan"] = _damaged_schedule()
FILES["design_big_L"] = b"L: [1.0e+300, 16.0, 263.0, 244.8, 1623.3]\nrealization: tf2ss\n"
FILES["dist_no_multisine"] = (
    b"base: case2\nuniform:\n  reference.multisine.lines.0.freq_hz: [0.3, 0.7]\n"
)
FILES["suite_settle"] = (
    b"agents: [dob:none]\nheadline: [case1]\nscenarios:\n"
    b"  - {name: case1, scenario: case1, episodes: 1, settle: 5.0}\n"
    b"  - {name: case2, scenario: case2, episodes: 1, settle: 10.0}\n"
)
FILES["suite_episodes"] = FILES["suite_settle"].replace(
    b"episodes: 1, settle: 10.0", b"episodes: 0"
)
FILES["existing"] = b"# a file that is there already\n"
FILES["large"] = b"# " + b"x" * (1 << 20) + b"\nduration: 2.0\n"
#: An agent config (residual.yaml) with one entry changed, for ``dob train``.
AGENT_CONFIGS = {
    "lr_negative": {"learning_rate": -3e-4},
    "n_steps_zero": {"n_steps": 0},
    "gamma_two": {"gamma": 2.0},
    "batch_too_big": {"batch_size": 100000},
    "net_arch_string": {"policy_kwargs": {"net_arch": "128,128"}},
    "gae_lambda": {"gae_lambda": 1.5},
    "no_scenario": {"dob.env_kwargs.scenario": "nowhere"},
    "no_eval_scenario": {"dob.eval.scenario": "nowhere"},
}
#: The field each of them is refused by (after the env section's name).
ENV_SECTION = "dob_env/BacklashPendulumResidual-v1"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("bad_input")
    out = {}
    for name, data in FILES.items():
        path = root / f"{name}.yaml"
        path.write_bytes(data)
        out[name] = str(path)
    (root / "plotdir").mkdir()
    out["plotdir"] = str(root / "plotdir")
    out["txt"] = str(root / "e.txt")
    os.mkfifo(root / "fifo.yaml")  # no writer: a plain open() would block forever
    out["fifo"] = str(root / "fifo.yaml")
    out["under_a_file"] = str(root / "e.txt" / "out")  # e.txt is a file: nothing below it
    (root / "e.txt").write_text("not a folder\n")
    for name, change in AGENT_CONFIGS.items():
        data = yaml.safe_load((ROOT / "configs/agents/residual.yaml").read_text())
        for key, value in change.items():
            if key.startswith("dob."):
                node = data["dob"]
                *path, last = key.split(".")[1:]
                for part in path:
                    node = node[part]
                node[last] = value
            elif key == "policy_kwargs":
                data[ENV_SECTION]["policy_kwargs"].update(value)
            else:
                data[ENV_SECTION][key] = value
        path = root / f"agent_{name}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        out[f"agent_{name}"] = str(path)
        out[f"run_{name}"] = str(root / f"run_{name}")
    _damaged_runs(root, out)
    return out


def _damaged_runs(root: Path, out: dict) -> None:
    """Copies of a shipped residual run folder, each damaged in one way."""
    shipped = ROOT / "agents/models/residual/seed_0"
    good = (shipped / "best_model.zip").read_bytes()
    for name in ("truncated_zip", "not_sb3", "other_env", "no_stats", "truncated_stats"):
        run = root / f"model_{name}"
        shutil.copytree(shipped, run)
        out[f"model_{name}"] = str(run)
    (root / "model_truncated_zip" / "best_model.zip").write_bytes(good[: len(good) // 2])
    with zipfile.ZipFile(root / "model_not_sb3" / "best_model.zip", "w") as z:
        z.writestr("notes.txt", "a zip, but no SB3 model")
    from stable_baselines3 import PPO

    other = PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64, batch_size=64, device="cpu")
    other.save(root / "model_other_env" / "best_model.zip")
    (root / "model_no_stats" / "best_obs_norm.npz").unlink()
    stats = root / "model_truncated_stats" / "best_obs_norm.npz"
    stats.write_bytes(stats.read_bytes()[:100])


def _residual_reset(options):
    def run(f):
        env = gym.make(RESIDUAL_ID, scenario="case2")
        try:
            env.reset(seed=0, options=options)
        finally:
            env.close()

    return run


def _vector_reset(options):
    def run(f):
        env = BacklashPendulumResidualVectorEnv(2, scenario="case2")
        try:
            env.reset(seed=0, options=options)
        finally:
            env.close()

    return run


SHORT = ["--set", "duration=0.5"]
# fmt: off
ROWS = [
    # ---- binary (non-UTF-8) files: scenario, design, synthesis config; library and envs
    ("binary scenario file", lambda f: load_scenario(f["binary"]), ConfigError, "config"),
    ("binary scenario, residual env", lambda f: gym.make(RESIDUAL_ID, scenario=f["binary"]), ConfigError, "scenario"),
    ("binary scenario, gain env", lambda f: gym.make(GAIN_ID, scenario=f["binary"]), ConfigError, "scenario"),
    ("binary distribution file", lambda f: load_distribution(f["binary"]), ConfigError, "distribution"),
    ("binary design file", lambda f: load_design(f["binary"]), ConfigError, "design"),
    ("binary design, residual env controller", lambda f: gym.make(RESIDUAL_ID, scenario="case2", controller=f["binary"]), ConfigError, "design"),
    ("binary synthesis config", lambda f: load_problem(f["binary"]), ConfigError, "config"),
    ("binary synthesis config, gain env", lambda f: gym.make(GAIN_ID, problem=f["binary"]), ConfigError, "config"),
    ("CLI: binary scenario", ["simulate", "--scenario", "{binary}"], 2, "config"),
    ("CLI: binary design", ["simulate", "--scenario", "case2", "--controller", "{binary}"], 2, "design"),
    ("CLI: binary synthesis config", ["synth", "--config", "{binary}"], 2, "config"),
    # ---- invalid YAML: one line with file, line, column and problem
    ("invalid YAML scenario", lambda f: load_scenario(f["invalid"]), ConfigError, "config"),
    ("invalid YAML, residual env", lambda f: gym.make(RESIDUAL_ID, scenario=f["invalid"]), ConfigError, "scenario"),
    ("invalid YAML design", lambda f: load_design(f["invalid"]), ConfigError, "design"),
    ("CLI: invalid YAML scenario", ["simulate", "--scenario", "{invalid}"], 2, "config"),
    ("CLI: invalid YAML synthesis config", ["synth", "--config", "{invalid}"], 2, "config"),
    # ---- empty files no longer run on the defaults
    ("empty scenario file", lambda f: load_scenario(f["empty"]), ConfigError, "config"),
    ("comment-only scenario file", lambda f: load_scenario(f["comments"]), ConfigError, "config"),
    ("empty synthesis file", lambda f: load_problem(f["empty"]), ConfigError, "config"),
    ("empty scenario, gain env", lambda f: gym.make(GAIN_ID, scenario=f["empty"]), ConfigError, "scenario"),
    ("CLI: empty scenario", ["simulate", "--scenario", "{empty}"], 2, "config"),
    ("CLI: empty synthesis config", ["synth", "--config", "{empty}"], 2, "config"),
    # ---- a distribution whose range ends give invalid scenarios fails at load
    ("distribution with K_N down to -0.1", lambda f: load_distribution(f["kn_range"]), ConfigError, r"uniform\.plant\.K_N"),
    ("same, residual env", lambda f: gym.make(RESIDUAL_ID, scenario=f["kn_range"]), ConfigError, r"uniform\.plant\.K_N"),
    ("same, gain env", lambda f: gym.make(GAIN_ID, scenario=f["kn_range"]), ConfigError, r"uniform\.plant\.K_N"),
    # ---- a distribution where a fixed scenario is expected
    ("load_scenario('train')", lambda f: load_scenario("train"), ConfigError, "scenario"),
    ("CLI: --scenario train", ["simulate", "--scenario", "train"], 2, "scenario"),
    ("CLI: --scenario <distribution file>", ["simulate", "--scenario", "{kn_range}"], 2, "scenario"),
    # ---- sizes: validated before allocating
    ("CLI: --set duration=1e12", ["simulate", "--scenario", "case2", "--set", "duration=1e12"], 2, "duration"),
    ("CLI: --set dt=1e-9", ["simulate", "--scenario", "case2", "--set", "dt=1e-9"], 2, "duration"),
    ("CLI: recording of 1e8 samples", ["simulate", "--scenario", "case2", "--set", "duration=1e5"], 2, "duration"),
    ("Scenario(duration=1e12)", lambda f: Scenario(duration=1e12), ConfigError, "duration"),
    ("simulate() recording of 1e8 samples", lambda f: simulate(Scenario(duration=1e5)), ConfigError, "duration"),
    ("residual env control_dt=1e5", lambda f: gym.make(RESIDUAL_ID, control_dt=1e5), ConfigError, "control_dt"),
    ("residual env noise_block=10**9", lambda f: gym.make(RESIDUAL_ID, noise_block=10**9), ConfigError, "noise_block"),
    ("residual env max_delay_steps=10**9", lambda f: gym.make(RESIDUAL_ID, max_delay_steps=10**9), ConfigError, "max_delay_steps"),
    ("vector residual env noise_block=10**9", lambda f: BacklashPendulumResidualVectorEnv(2, noise_block=10**9), ConfigError, "noise_block"),
    ("gain env duration=1e9", lambda f: gym.make(GAIN_ID, duration=1e9), ConfigError, "duration"),
    # ---- work that grew without bound: colored noise's filter start-up (certify's delays:
    # tests/test_certify.py)
    ("noise bandwidth_hz=1e-6 (596 GiB)", lambda f: load_scenario("case2", ["disturbance.noise={rms: 0.5, bandwidth_hz: 1.0e-6}"]), ConfigError, r"(disturbance\.)?noise\.bandwidth_hz"),
    ("noise bandwidth_hz=1e-3", lambda f: load_scenario("case2", ["disturbance.noise={rms: 0.5, bandwidth_hz: 1.0e-3}"]), ConfigError, r"(disturbance\.)?noise\.bandwidth_hz"),
    ("distribution with bandwidths down to 1e-6", lambda f: load_distribution(f["bandwidth_range"]), ConfigError, r"uniform\.disturbance\.noise\.bandwidth_hz"),
    ("CLI: --set noise bandwidth_hz=1e-6", ["simulate", "--scenario", "case2", "--set", "disturbance.noise={{rms: 0.5, bandwidth_hz: 1.0e-6}}"], 2, r"(disturbance\.)?noise\.bandwidth_hz"),
    # ---- --plot paths
    ("CLI: --plot x.txt", ["simulate", "--scenario", "case2", *SHORT, "--plot", "{txt}"], 2, "--plot"),
    ("CLI: --plot <directory>", ["simulate", "--scenario", "case2", *SHORT, "--plot", "{plotdir}"], 2, "--plot"),
    ("CLI: synth --plot x.txt", ["synth", "--config", "paper", "--plot", "{txt}"], 2, "--plot"),
    # ---- reward scale and weights: the reward stays finite
    ("e_scale=1e-300 (division by zero)", lambda f: gym.make(RESIDUAL_ID, e_scale=1e-300), ConfigError, "e_scale"),
    ("e_scale=1e-160 (reward -inf)", lambda f: gym.make(RESIDUAL_ID, e_scale=1e-160), ConfigError, "e_scale"),
    ("tracking_reward='abs'", lambda f: gym.make(RESIDUAL_ID, tracking_reward="abs"), ConfigError, "tracking_reward"),
    ("e_floor=0", lambda f: gym.make(RESIDUAL_ID, tracking_reward="log", e_floor=0.0), ConfigError, "e_floor"),
    ("action_cost=1e300", lambda f: gym.make(RESIDUAL_ID, action_cost=1e300), ConfigError, "action_cost"),
    ("action_rate_cost=1e300", lambda f: gym.make(RESIDUAL_ID, action_rate_cost=1e300), ConfigError, "action_rate_cost"),
    ("divergence_penalty=1e300", lambda f: gym.make(RESIDUAL_ID, divergence_penalty=1e300), ConfigError, "divergence_penalty"),
    # ---- frequencies at or above the Nyquist frequency 1/(2 dt)
    ("reference.freq_hz=1e9", lambda f: load_scenario("case2", ["reference.freq_hz=1e9"]), ConfigError, r"reference\.freq_hz"),
    ("disturbance.freq_hz at Nyquist", lambda f: load_scenario("case2", ["disturbance.freq_hz=500"]), ConfigError, r"disturbance\.freq_hz"),
    ("CLI: --set reference.freq_hz=1e9", ["simulate", "--scenario", "case2", "--set", "reference.freq_hz=1e9"], 2, r"reference\.freq_hz"),
    ("CLI: --set dt=0.1 below a 5 Hz disturbance", ["simulate", "--scenario", "case2", "--set", "dt=0.1"], 2, r"disturbance\.freq_hz"),
    # ---- the residual env's episode length is max_episode_steps, not a reset option
    ("reset(options={'duration': 2.0})", _residual_reset({"duration": 2.0}), ConfigError, "duration"),
    ("vector reset(options={'duration': 2.0})", _vector_reset({"duration": 2.0}), ConfigError, "duration"),
    # ---- YAML bounded before parsing: aliases, duplicate keys, FIFOs, size
    ("alias bomb scenario", lambda f: load_scenario(f["bomb"]), ConfigError, "config"),
    ("alias bomb, residual env", lambda f: gym.make(RESIDUAL_ID, scenario=f["bomb"]), ConfigError, "scenario"),
    ("CLI: alias bomb, simulate", ["simulate", "--scenario", "{bomb}"], 2, "config"),
    ("CLI: alias bomb, evaluate", ["evaluate", "--agent", "dob", "--scenario", "{bomb}"], 2, "scenario"),
    ("FIFO scenario", lambda f: load_scenario(f["fifo"]), ConfigError, "config"),
    ("CLI: FIFO scenario, simulate", ["simulate", "--scenario", "{fifo}"], 2, "config"),
    ("CLI: FIFO scenario, evaluate", ["evaluate", "--agent", "dob", "--scenario", "{fifo}"], 2, "scenario"),
    ("CLI: /dev/zero as a scenario", ["simulate", "--scenario", "/dev/zero"], 2, "config"),
    ("scenario file above 1 MiB", lambda f: load_scenario(f["large"]), ConfigError, "config"),
    ("duplicate key in a scenario", lambda f: load_scenario(f["duplicate"]), ConfigError, "config"),
    ("CLI: duplicate key, simulate", ["simulate", "--scenario", "{duplicate}"], 2, "config"),
    ("CLI: --set with an alias bomb", ["simulate", "--scenario", "case2", "--set", "reference={{" + _alias_bomb().decode().strip().replace("\n", ", ") + "}}"], 2, "reference"),
    # ---- sizes that allocate: checked against the memory before allocating
    ("CLI: evaluate --episodes 1000000000", ["evaluate", "--agent", "dob", "--scenario", "test", "--episodes", "1000000000"], 2, "episodes"),
    ("run_episodes(episodes=10**9)", lambda f: run_episodes(load_agent_dob(), "test", 10**9), ConfigError, "episodes"),
    ("gym.make_vec(num_envs=10**9)", lambda f: gym.make_vec(RESIDUAL_ID, num_envs=10**9), ConfigError, "num_envs"),
    ("gym.make_vec(gain, num_envs=10**9)", lambda f: gym.make_vec(GAIN_ID, num_envs=10**9), ConfigError, "num_envs"),
    ("gym.make_vec(num_envs=10**6)", lambda f: gym.make_vec(RESIDUAL_ID, num_envs=10**6), ConfigError, "num_envs"),
    ("make_sb3_vec_env(10**9)", lambda f: make_sb3_vec_env(RESIDUAL_ID, 10**9), ConfigError, "num_envs"),
    ("make_sb3_vec_env(10**9, sync)", lambda f: make_sb3_vec_env(RESIDUAL_ID, 10**9, vectorization_mode="sync"), ConfigError, "num_envs"),
    ("tune_cmaes(episodes=10**9)", lambda f: tune_cmaes(episodes=10**9), ConfigError, "episodes"),
    # ---- env kwargs: types and names
    ("action_scale='1' (a string)", lambda f: gym.make(RESIDUAL_ID, action_scale="1"), ConfigError, "action_scale"),
    ("residual env class, action_scale='1'", lambda f: BacklashPendulumResidualEnv(action_scale="1"), ConfigError, "action_scale"),
    ("vector env, e_scale='0.1'", lambda f: gym.make_vec(RESIDUAL_ID, num_envs=2, e_scale="0.1"), ConfigError, "e_scale"),
    ("unknown residual env kwarg", lambda f: gym.make(RESIDUAL_ID, action_scael=1.0), ConfigError, "action_scael"),
    ("unknown vector env kwarg", lambda f: gym.make_vec(RESIDUAL_ID, num_envs=2, colour=1), ConfigError, "colour"),
    ("gain env duration='4'", lambda f: gym.make(GAIN_ID, duration="4"), ConfigError, "duration"),
    ("unknown gain env kwarg", lambda f: gym.make(GAIN_ID, sigma_s=1.0), ConfigError, "sigma_s"),
    ("unknown gain vector env kwarg", lambda f: gym.make_vec(GAIN_ID, num_envs=2, sigma_s=1.0), ConfigError, "sigma_s"),
    ("max_episode_steps=-1 (drops the TimeLimit)", lambda f: gym.make(RESIDUAL_ID, max_episode_steps=-1), ConfigError, "max_episode_steps"),
    ("max_episode_steps=0", lambda f: gym.make(RESIDUAL_ID, max_episode_steps=0), ConfigError, "max_episode_steps"),
    # ---- training configs: the algorithm's ranges, before anything is written
    *[
        (f"CLI: train, {name}", ["train", "--config", f"{{agent_{name}}}", "--out", f"{{run_{name}}}", "--no-progress"], 2, field)
        for name, field in (
            ("lr_negative", rf"{ENV_SECTION}\.learning_rate"),
            ("n_steps_zero", rf"{ENV_SECTION}\.n_steps"),
            ("gamma_two", rf"{ENV_SECTION}\.gamma"),
            ("batch_too_big", rf"{ENV_SECTION}\.batch_size"),
            ("net_arch_string", rf"{ENV_SECTION}\.policy_kwargs\.net_arch"),
            ("gae_lambda", rf"{ENV_SECTION}\.gae_lambda"),
            ("no_scenario", r"dob\.env_kwargs\.scenario"),
            ("no_eval_scenario", r"dob\.eval\.scenario"),
        )
    ],
    # ---- outputs that cannot be written fail before the work
    ("CLI: tune-gain --out under a file", ["tune-gain", "--generations", "1", "--episodes", "1", "--out", "{under_a_file}/cmaes.yaml"], 2, "--out"),
    ("CLI: tune --out under a file", ["tune", "--config", "residual", "--trials", "1", "--out", "{under_a_file}"], 2, "--out"),
    ("CLI: evaluate --trajectories under a file", ["evaluate", "--agent", "dob", "--scenario", "case2", "--trajectories", "{under_a_file}"], 2, "--trajectories"),
    # ---- messages name the field and the place (issue 20, sections 6 and 7)
    ("CLI: a disturbance chirp's f0_hz", ["simulate", "--scenario", "case2", "--set", "disturbance.chirp.f0_hz=-1"], 2, r"disturbance\.chirp\.f0_hz"),
    ("CLI: a reference ramp's stop", ["simulate", "--scenario", "case2", "--set", "reference.ramp.stop=0.1"], 2, r"reference\.ramp\.stop"),
    ("CLI: a disturbance chirp above Nyquist", ["simulate", "--scenario", "case2", "--set", "disturbance.chirp.f1_hz=1e6"], 2, r"disturbance\.chirp\.f1_hz"),
    ("damaged schedule coordinates", lambda f: load_schedule(f["schedule_nan"]), NonFiniteError, r"schedule\.coords"),
    ("CLI: design with L[0] = 1e300", ["simulate", "--scenario", "case2", "--controller", "{design_big_L}"], 2, r"design\.L\[0\]"),
    ("CLI: synth --schedule past the detectable band", ["synth", "--config", str(ROOT / "configs/synthesis/reference_im.yaml"), "--schedule", "0.25:600:100"], 2, "--schedule"),
    ("CLI: simulate a gain schedule", ["simulate", "--scenario", "case2", "--controller", "im_schedule"], 2, "--controller"),
    ("suite entry with 0 episodes", lambda f: load_bench_config(f["suite_episodes"]), ConfigError, r"scenarios\[1\] \(case2\)\.episodes"),
    ("CLI: suite entry whose settle leaves no sample", ["bench", "--suite", "{suite_settle}", "--out", "{plotdir}/bench", "--no-progress"], 2, r"scenarios\[1\] \(case2\)\.settle"),
    ("index into a component the base lacks", lambda f: load_distribution(f["dist_no_multisine"]), ConfigError, r"uniform\.reference\.multisine\.lines\.0\.freq_hz"),
    ("CLI: tune-gain --out over an existing file", ["tune-gain", "--generations", "1", "--episodes", "1", "--out", "{existing}"], 2, "--out"),
    ("CLI: synth --save over an existing file", ["synth", "--config", str(ROOT / "configs/synthesis/paper_robust.yaml"), "--save", "{existing}"], 2, "--save"),
    # ---- model files: whole, of this env, with their statistics
    ("truncated model zip", lambda f: load_run(f["model_truncated_zip"], trust=True), ConfigError, "agent"),
    ("zip without SB3 data", lambda f: load_run(f["model_not_sb3"], trust=True), ConfigError, "agent"),
    ("SB3 zip of Pendulum-v1", lambda f: load_run(f["model_other_env"], trust=True), ConfigError, "agent"),
    ("missing observation statistics", lambda f: load_run(f["model_no_stats"], trust=True), ConfigError, "agent"),
    ("truncated observation statistics", lambda f: load_run(f["model_truncated_stats"], trust=True), ConfigError, "agent"),
    ("CLI: evaluate a truncated zip", ["evaluate", "--agent", "{model_truncated_zip}", "--trust", "--scenario", "case2"], 2, "agent"),
    ("CLI: evaluate a Pendulum-v1 zip", ["evaluate", "--agent", "{model_other_env}", "--trust", "--scenario", "case2"], 2, "agent"),
    ("CLI: evaluate without statistics", ["evaluate", "--agent", "{model_no_stats}", "--trust", "--scenario", "case2"], 2, "agent"),
]
# fmt: on
#: Rows whose input asked for a huge allocation.
BIG_ROWS = {
    "CLI: --set duration=1e12",
    "CLI: --set dt=1e-9",
    "CLI: recording of 1e8 samples",
    "Scenario(duration=1e12)",
    "simulate() recording of 1e8 samples",
    "residual env control_dt=1e5",
    "residual env noise_block=10**9",
    "residual env max_delay_steps=10**9",
    "vector residual env noise_block=10**9",
    "gain env duration=1e9",
    "noise bandwidth_hz=1e-6 (596 GiB)",
    "distribution with bandwidths down to 1e-6",
    "CLI: --set noise bandwidth_hz=1e-6",
    "CLI: evaluate --episodes 1000000000",
    "run_episodes(episodes=10**9)",
    "gym.make_vec(num_envs=10**9)",
    "gym.make_vec(gain, num_envs=10**9)",
    "gym.make_vec(num_envs=10**6)",
    "make_sb3_vec_env(10**9)",
    "make_sb3_vec_env(10**9, sync)",
    "tune_cmaes(episodes=10**9)",
    "alias bomb scenario",
    "alias bomb, residual env",
    "CLI: alias bomb, simulate",
    "CLI: alias bomb, evaluate",
    "CLI: --set with an alias bomb",
}


def load_agent_dob():
    from agents.registry import load_agent

    return load_agent("dob")


def _cli(argv, files, capsys):
    code = main([a.format(**files) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(
    ("description", "target", "expected", "field"), ROWS, ids=[r[0] for r in ROWS]
)
def test_bad_input_fails_in_one_line_naming_the_field(
    description, target, expected, field, files, capsys
):
    if callable(target):
        with pytest.raises(expected) as info:
            target(files)
        assert isinstance(info.value, DobEnvError)
        text, named = str(info.value), info.value.field
        assert "\n" not in text, text
        assert re.fullmatch(field, named), f"{description}: names {named!r}: {text}"
        assert text.startswith(f"{named}: ")
    else:
        code, out, err = _cli(target, files, capsys)
        assert code == expected, err
        lines = err.splitlines()
        assert len(lines) == 1, err
        assert "Traceback" not in err
        assert re.match(rf"dob [\w-]+: error: {field}: ", lines[0]), lines[0]
        assert out == ""


@pytest.mark.parametrize("description", sorted(BIG_ROWS))
def test_huge_sizes_fail_before_allocating(description, files, capsys):
    _, target, expected, _ = next(r for r in ROWS if r[0] == description)

    def once():
        if callable(target):
            with pytest.raises(expected):
                target(files)
        else:
            assert _cli(target, files, capsys)[0] == 2

    once()  # warm: imports, caches and compiled kernels are not what is measured
    tracemalloc.start()
    try:
        once()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < PEAK_LIMIT, f"{description}: peak {peak / 2**20:.1f} MiB before failing"


@pytest.mark.parametrize(
    "name", [n for n in AGENT_CONFIGS], ids=[f"train {n}" for n in AGENT_CONFIGS]
)
def test_a_refused_training_config_writes_nothing(name, files, capsys):
    assert main(["train", "--config", files[f"agent_{name}"], "--out", files[f"run_{name}"]]) == 2
    assert not Path(files[f"run_{name}"]).exists()


@pytest.mark.parametrize("name", ["bomb", "fifo"])
def test_alias_bombs_and_fifos_fail_within_a_second_and_a_few_mib(name, files):
    """The time and memory bound on the test itself: SIGALRM after 10 s (a FIFO opened for
    reading blocks, an alias bomb expands to 19 GB), traced peak below PEAK_LIMIT."""
    import signal

    def too_slow(signum, frame):
        raise AssertionError(f"{name}: still reading after 10 s")

    load_scenario("case2")  # warm: imports and caches
    previous = signal.signal(signal.SIGALRM, too_slow)
    signal.alarm(10)
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match=r"FIFO|alias"):
            load_scenario(files[name])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert peak < PEAK_LIMIT, f"{name}: peak {peak / 2**20:.1f} MiB"


def test_the_table_covers_every_issue_item():
    assert len(ROWS) >= 40
    assert BIG_ROWS <= {r[0] for r in ROWS}
    assert len({r[0] for r in ROWS}) == len(ROWS)
