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

import re
import tracemalloc
from pathlib import Path

import gymnasium as gym
import pytest

from dob_env.designs import load_design
from dob_env.envs import GAIN_ID, RESIDUAL_ID
from dob_env.envs.residual_vector import BacklashPendulumResidualVectorEnv
from dob_env.errors import ConfigError, DobEnvError
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import Scenario, load_scenario
from dob_env.sim.simulation import simulate
from dob_env.synthesis.problem import load_problem
from train.cli import main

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
}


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
    return out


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
    # ---- --plot paths
    ("CLI: --plot x.txt", ["simulate", "--scenario", "case2", *SHORT, "--plot", "{txt}"], 2, "--plot"),
    ("CLI: --plot <directory>", ["simulate", "--scenario", "case2", *SHORT, "--plot", "{plotdir}"], 2, "--plot"),
    ("CLI: synth --plot x.txt", ["synth", "--config", "paper", "--plot", "{txt}"], 2, "--plot"),
    # ---- reward scale and weights: the reward stays finite
    ("e_scale=1e-300 (division by zero)", lambda f: gym.make(RESIDUAL_ID, e_scale=1e-300), ConfigError, "e_scale"),
    ("e_scale=1e-160 (reward -inf)", lambda f: gym.make(RESIDUAL_ID, e_scale=1e-160), ConfigError, "e_scale"),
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
}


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
        assert re.match(rf"dob \w+: error: {field}: ", lines[0]), lines[0]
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


def test_the_table_covers_every_issue_item():
    assert len(ROWS) >= 40
    assert BIG_ROWS <= {r[0] for r in ROWS}
    assert len({r[0] for r in ROWS}) == len(ROWS)
