"""``dob certify``: closed forms through the whole workflow, the outputs, and bad input."""

from __future__ import annotations

import json
import warnings

import control as ct
import numpy as np
import pytest

import train.cli
from agents.classical import TwoDofAgent
from agents.linear import LinearFeedbackAgent
from dob_env.analysis.lifted import DiskMargin
from dob_env.analysis.sampled import INPUTS, OUTPUTS, SampledLoop
from dob_env.designs import load_design
from dob_env.errors import ConfigError
from dob_env.sim.scenarios import load_scenario
from train.certify.run import CertifyOptions, certify
from train.io.outdir import LOCK_NAME

CASE = load_scenario("case2")
QUICK = {"episodes": 2, "points": 4, "kn_points": 3, "max_delay": 15}


@pytest.fixture(scope="module")
def short_case(tmp_path_factory):
    """case2 for 0.3 s: a deterministic scenario with one base loop."""
    path = tmp_path_factory.mktemp("certify") / "short.yaml"
    path.write_text("base: case2\noverrides:\n  duration: 0.3\n")
    return str(path)


def test_certify_is_a_registered_sub_command():
    assert train.cli.COMMANDS["certify"].module == "train.cli.certify"


def test_a_zero_policy_gives_the_base_loops_figures_exactly(short_case):
    cert = certify(TwoDofAgent(), CertifyOptions(scenarios=(short_case, "test"), **QUICK))
    base, seed = cert["base"], cert["seeds"][0]
    for key, value in base.items():
        if key in seed["at_median_jacobian"]:
            assert seed["at_median_jacobian"][key] == value, key
    assert seed["lyapunov"]["max"] == base["lyapunov"]["max"]
    assert seed["frozen"]["unstable_fraction"] == 0.0
    assert seed["lipschitz"]["small_gain"]["loop_gain"] == 0.0
    # and the base is the 1 kHz loop's: python-control's disk margin on the nominal loop
    loop = SampledLoop(
        CASE.plant, CASE.controller, CASE.augmented_system(), load_design("nlp_robust"), 1e-3
    )
    assert base["wu_t"] == pytest.approx(loop.wu_t().value, rel=1e-6)  # ab13dd tolerance
    assert base["stable_kn"] == pytest.approx(list(loop.stable_slopes(high=4.0)), rel=2e-4)


def test_a_linear_policy_gives_python_controls_margins_of_the_loop_with_gain_K(short_case):
    # a = K e at the physics rate: one python-control interconnection of the SampledLoop
    # system and a one-sample-lag gain is the loop the certificate must describe
    K = 4.0
    agent = LinearFeedbackAgent({"tracking_error": K}, action_scale=5.0, loop={"control_dt": 1e-3})
    cert = certify(agent, CertifyOptions(scenarios=(short_case,), **QUICK))
    med = cert["seeds"][0]["at_median_jacobian"]
    loop = SampledLoop(
        CASE.plant, CASE.controller, CASE.augmented_system(), load_design("nlp_robust"), 1e-3
    )
    sys = loop.system()
    plant = ct.ss(sys.A, sys.B, sys.C, sys.D, 1e-3, inputs=list(INPUTS), outputs=list(OUTPUTS))
    plant.name = "loop"
    policy = ct.ss([[0.0]], [[K]], [[1.0]], [[0.0]], 1e-3, inputs=["e"], outputs=["r"], name="k")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        closed = ct.interconnect(
            [plant, policy],
            connections=[["loop.r", "k.r"], ["k.e", "loop.e"]],
            inplist=["loop.q"],
            outlist=["loop.v"],
        )
    omega = np.linspace(1e-4, np.pi / 1e-3, 20001)
    DM, DGM, DPM = ct.disk_margins(ct.feedback(-closed, 1, sign=+1), omega)
    assert med["disk_margin"] == pytest.approx(DM, rel=2e-5)
    assert med["disk_gain_margin_db"] == pytest.approx(DGM, rel=1e-4)
    assert med["disk_phase_margin_deg"] == pytest.approx(DPM, rel=1e-4)
    peak = np.max(np.abs(closed(np.exp(1j * omega * 1e-3))))
    assert med["wu_t"] == pytest.approx(0.75 * peak, rel=1e-5)
    lipschitz = cert["seeds"][0]["lipschitz"]
    assert lipschitz["per_entry"]["tracking_error"]["bound"] == pytest.approx(K)
    # ||diag(g) H_raw|| <= max(g) ||H_raw||: what dob.lipschitz_bound's construction uses
    sg = lipschitz["small_gain"]
    assert sg["raw_observation_gain"] > 0.0
    assert sg["observation_gain"] <= sg["input_gain_max"] * sg["raw_observation_gain"] * (1 + 1e-9)
    assert cert["seeds"][0]["jacobian"]["entries"]["tracking_error"]["median"] == pytest.approx(K)


def test_disk_margin_formulas_are_python_controls():
    # python-control's gain and phase margins of a disk, for one alpha
    m = DiskMargin.from_alpha(0.5)
    g = (1 - 0.25) / (1 + 0.25)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(1 / g))
    assert m.phase_margin_deg == pytest.approx(np.degrees(np.arccos((1 + 1) / (g + 1 / g))))


def test_cli_writes_the_report_json_and_png(tmp_path, short_case, capsys):
    out = tmp_path / "cert"
    argv = ["certify", "--agent", "two-dof", "--scenarios", short_case, "--points", "2",
            "--kn-points", "2", "--max-delay", "12", "--out", str(out), "--no-progress"]  # fmt: skip
    assert train.cli.main(argv) == 0
    table = capsys.readouterr().out
    assert "disk margin" in table and "proofs" in table
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["agent"] == "two-dof"
    assert (out / "disk_margin.png").read_bytes()[:4] == b"\x89PNG"
    assert "What is proven" in (out / "report.md").read_text()
    assert not (out / LOCK_NAME).exists()
    assert train.cli.main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["base"] == cert["base"]


@pytest.mark.parametrize(
    ("argv", "field"),
    [
        (["--agent", "no-such-agent"], "agent"),
        (["--agent", "two-dof", "--episodes", "0"], "--episodes"),
        (["--agent", "two-dof", "--episodes", "many"], "--episodes"),
        (["--agent", "cmaes"], "agent"),
        # work that grows as the cube of the loop's delay: bounded before any agent loads
        (["--agent", "two-dof", "--delay", "1000"], "argument --delay: expected an integer in"),
        (["--agent", "two-dof", "--max-delay", "1000"], "argument --max-delay: expected an"),
        (["--agent", "two-dof", "--delay", "21"], "argument --delay: expected an integer in"),
        (["--agent", "two-dof", "--points", "1e9"], "argument --points: expected an integer in"),
        (["--agent", "two-dof", "--kn-points", "65"], "argument --kn-points: expected an"),
        (["--agent", "two-dof", "--delay", "20", "--max-delay", "41"], "error: --max-delay: "),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, field, capsys):
    assert _exit_code(["certify", *argv, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert field in err


def test_an_output_folder_held_by_another_process_is_refused(tmp_path, capsys):
    (tmp_path / LOCK_NAME).write_text("12345")
    argv = ["certify", "--agent", "two-dof", "--out", str(tmp_path), "--no-progress"]
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err
    assert "12345" in err and len(err.strip().splitlines()) == 1


def test_bad_options_name_the_field():
    with pytest.raises(ConfigError, match="points"):
        CertifyOptions(points=0)
    with pytest.raises(ConfigError, match="burn_in"):
        CertifyOptions(burn_in=float("nan"))
    # every sample of delay is a state more in each loop: bounded, the bounds allowed
    with pytest.raises(ConfigError) as err:
        CertifyOptions(delay_steps=1000)
    assert err.value.field == "delay_steps" and "at most 20 samples" in str(err.value)
    with pytest.raises(ConfigError) as err:
        CertifyOptions(delay_steps=10, max_delay=51)
    assert err.value.field == "max_delay" and "10 + 51" in str(err.value)
    CertifyOptions(delay_steps=20, max_delay=40)
    CertifyOptions(max_delay=60)
    # every state and every slope is a margin analysis more: bounded, the bounds allowed
    for name, high in (("points", 1024), ("kn_points", 64)):
        with pytest.raises(ConfigError) as err:
            CertifyOptions(**{name: 10**9})
        assert err.value.field == name and f"at most {high}" in str(err.value)
        CertifyOptions(**{name: high})


def _exit_code(argv) -> int:
    try:
        return train.cli.main(argv)
    except SystemExit as exc:  # argparse's usage errors
        return int(exc.code)
