"""A gain-schedule file is validated whole when it is loaded, naming the field: pole
coordinates inside the problem's box, frequencies inside its range, a fallback that resolves
(a coordinate of 1e300 loaded, then failed at a 0.6-0.7 Hz reset with "negative dimensions
are not allowed"; a missing fallback design was found only by a reset that needed it)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from dob_env.designs import DESIGN_DIR, save_design
from dob_env.envs.residual_task import GainResolver
from dob_env.errors import ConfigError
from dob_env.sim.randomization import load_scenario_or_distribution
from dob_env.synthesis.schedule import _param, load_schedule

SHIPPED = DESIGN_DIR / "im_schedule.yaml"


def _schedule(tmp_path: Path, change) -> Path:
    data = yaml.safe_load(SHIPPED.read_text())
    change(data)
    path = tmp_path / "schedule.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _set(key, value):
    def change(data):
        data[key] = value

    return change


def _set_coord(i, j, value):
    def change(data):
        data["coords"][i][j] = value

    return change


def test_the_shipped_schedule_lies_inside_its_box_and_resolves_its_fallback():
    sch = load_schedule("im_schedule")
    lo, hi = np.array(_param(sch.problem, len(sch.coords[0])).bounds()).T
    x = np.array(sch.coords)
    assert np.all(x >= lo) and np.all(x <= hi * (1 + 1e-12))
    assert sch.fallback == "nlp_robust_sampled"


@pytest.mark.parametrize(
    ("change", "field", "text"),
    [
        (_set_coord(4, 3, 1e300), r"schedule\.coords\[4\]\[3\]", "1e+300 lies outside [0, "),
        (_set_coord(0, 6, -0.5), r"schedule\.coords\[0\]\[6\]", "-0.5 lies outside [0, "),
        (_set_coord(2, 0, 50.0), r"schedule\.coords\[2\]\[0\]", "50 lies outside [0, "),
        (_set("fallback", "no_such_design"), r"schedule\.fallback", "'no_such_design': expected"),
        (_set("fallback", "im_schedule"), r"schedule\.fallback", "is a gain schedule"),
        (_set("fallback", 3), r"schedule\.fallback", "expected a design name"),
    ],
    ids=[
        "coord 1e300",
        "coord negative",
        "coord beyond the pole bound",
        "fallback missing",
        "fallback a schedule",
        "fallback a number",
    ],
)
def test_a_damaged_schedule_fails_at_load_naming_the_field(tmp_path, change, field, text):
    path = _schedule(tmp_path, change)
    for load in (load_schedule, GainResolver):  # the file, and the env's controller
        with pytest.raises(ConfigError) as info:
            load(path)
        assert re.fullmatch(field, info.value.field), str(info.value)
        assert text in info.value.message, str(info.value)
        assert "\n" not in str(info.value) and len(str(info.value)) < 400


def test_a_frequency_beyond_the_sampled_loops_nyquist_is_refused(tmp_path):
    def change(data):
        data["freqs_hz"][-1] = 1e300

    with pytest.raises(ConfigError, match=r"^schedule\.freqs_hz\[14\]: 1e\+300 Hz is not below "):
        load_schedule(_schedule(tmp_path, change))


def test_a_fallback_of_the_wrong_length_is_refused_at_load(tmp_path):
    design = save_design(tmp_path / "short.yaml", [100.0, 200.0, 300.0])
    with pytest.raises(ConfigError, match=r"^schedule\.fallback: .*short\.yaml") as info:
        load_schedule(_schedule(tmp_path, _set("fallback", str(design))))
    assert "expected 5 entries (tf2ss realization), got 3" in info.value.message


def test_a_valid_fallback_is_the_gain_of_a_reference_without_a_line(tmp_path):
    design = DESIGN_DIR / "nlp_robust_sampled.yaml"
    resolver = GainResolver(_schedule(tmp_path, _set("fallback", str(design))))
    steps = load_scenario_or_distribution("family_steps").sample(np.random.default_rng(0))
    assert resolver.schedule.reference_line(steps.reference, steps.plant) is None
    _, L = resolver.resolve(steps)
    _, shipped = GainResolver("im_schedule").resolve(steps)
    np.testing.assert_array_equal(L, shipped)  # the same design, by path or by name
