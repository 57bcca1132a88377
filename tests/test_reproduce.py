"""`dob reproduce`: verdict logic and a full report built from the stored designs."""

import math

import pytest
import yaml

from dob_env.designs import CONFIG_DIR
from train.cli import main
from train.reproduce.paper import Row, _sig_digits, verdict


@pytest.mark.parametrize(
    ("x", "digits"), [(154.62, 5), (0.893, 3), (-245.985, 6), (1.353e6, 4), (2.6e4, 2), (13.0, 2)]
)
def test_significant_digits_of_printed_numbers(x, digits):
    assert _sig_digits(x) == digits


def test_verdict_match_means_equal_to_the_printed_digits():
    assert verdict(154.62, 154.6161) == "match"
    assert verdict(154.62, 154.64) == "close"  # two units off in the last digit
    assert verdict(0.0482, 0.0483) == "match"
    assert verdict(0.0482, 0.0490) == "close"
    assert verdict(13.0, 17.5) == "differs"
    assert verdict(1.0, math.inf) == "differs"


def test_row_without_paper_value_has_no_verdict():
    assert Row("x", None, 1.0).verdict == "—"


def test_reproduce_writes_a_row_for_every_printed_number(tmp_path):
    assert (
        main(["reproduce", "--out", str(tmp_path), "--stored", "--methods", "none", "--quiet"]) == 0
    )
    text = (tmp_path / "report.md").read_text()
    paper = yaml.safe_load((CONFIG_DIR / "paper_values.yaml").read_text())
    for needle in ("L0[4]", "Q (39) numerator s^0", "cut-off", "‖Wu T‖∞", "objective (38)"):
        assert needle in text
    for case in ("Case 1", "Case 2"):
        assert f"RMS e, {case} with DOB" in text
    # L0 and Q of (39) are reproduced to the printed digits; every row line has 7 cells.
    rows = [ln for ln in text.splitlines() if ln.startswith("| L0[") or ln.startswith("| Q (39)")]
    assert len(rows) == len(paper["L0"]) + len(paper["Q_num"]) + len(paper["Q_den"])
    assert all("| match |" in ln for ln in rows)
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| quantity |"))
    end = lines.index("", start)
    assert {ln.replace("\\|", "").count("|") for ln in lines[start:end]} == {9}
    for fig in ("fig6_bode.png", "fig7_case1_error.png", "fig10_case2_w2.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


def test_reproduce_rejects_an_unwritable_output_dir(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert (
        main(
            ["reproduce", "--out", str(blocker / "sub"), "--stored", "--methods", "none", "--quiet"]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0]
