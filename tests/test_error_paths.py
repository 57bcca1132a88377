"""Every error of a signal component names its full dotted place, in one short line.

A component (:mod:`dob_env.model.waveforms`) names its errors after itself (``chirp.f0_hz``);
the section that holds it (``reference``, ``disturbance``) and the config loader put them
at their place (``disturbance.chirp.f0_hz``), on every path a config takes: a YAML file or
``--set`` (:func:`dob_env.config.from_dict`), a mapping given in Python (the sections'
``__post_init__``) and a distribution's draw (:mod:`dob_env.sim.randomization`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from dob_env.errors import (
    MAX_VALUE_CHARS,
    ConfigError,
    DobEnvError,
    NonFiniteError,
    check_finite,
    relocate,
    short_repr,
)
from dob_env.model.signals import DisturbanceConfig, ReferenceConfig
from dob_env.sim.randomization import load_distribution
from dob_env.sim.scenarios import load_scenario

NAN = math.nan

#: component -> [(its field, a valid mapping with that field made invalid)]; every field of
#: every component (a NaN for a field that takes any real number).
BAD_FIELDS = {
    "multisine": [
        ("lines", {"lines": []}),
        ("lines[0].amplitude", {"lines": [{"amplitude": NAN, "freq_hz": 1.0}]}),
        ("lines[1].freq_hz", {"lines": [{"freq_hz": 1.0}, {"freq_hz": -1.0}]}),
        ("lines[0].phase", {"lines": [{"freq_hz": 1.0, "phase": NAN}]}),
    ],
    "steps": [
        ("times", {"times": [1.0, 0.5], "values": [1.0, 2.0]}),
        ("values", {"times": [1.0, 2.0], "values": [1.0]}),
        ("initial", {"times": [1.0], "values": [1.0], "initial": NAN}),
        ("transition", {"times": [1.0], "values": [1.0], "transition": -0.1}),
    ],
    "chirp": [
        ("amplitude", {"amplitude": NAN}),
        ("f0_hz", {"f0_hz": -1.0}),
        ("f1_hz", {"f1_hz": 0.0}),
        ("start", {"start": -1.0}),
        ("duration", {"duration": 0.0}),
        ("method", {"method": "cubic"}),
        ("phase", {"phase": NAN}),
    ],
    "ramp": [
        ("slope", {"slope": NAN}),
        ("start", {"start": -1.0}),
        ("stop", {"start": 1.0, "stop": 0.5}),
        ("corner", {"corner": 0.0}),
    ],
    "pulse": [
        ("amplitude", {"amplitude": NAN}),
        ("start", {"start": -1.0}),
        ("width", {"width": 0.0}),
        ("shape", {"shape": "square"}),
    ],
    "noise": [
        ("rms", {"rms": -1.0}),
        ("bandwidth_hz", {"bandwidth_hz": 0.0}),
        ("order", {"order": 0}),
        ("seed", {"seed": -1}),
    ],
}
#: The components each section takes.
SECTIONS = {
    "reference": ("multisine", "steps", "chirp", "ramp"),
    "disturbance": ("multisine", "steps", "chirp", "pulse", "noise"),
}
CASES = [
    (section, comp, field, bad)
    for section, comps in SECTIONS.items()
    for comp in comps
    for field, bad in BAD_FIELDS[comp]
]
IDS = [f"{s}.{c}.{f}" for s, c, f, _ in CASES]
SECTION_CLASS = {"reference": ReferenceConfig, "disturbance": DisturbanceConfig}


def _flow(value) -> str:
    """``value`` as one YAML flow line (NaN as ``.nan``)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10_000).strip()


@pytest.mark.parametrize(("section", "comp", "field", "bad"), CASES, ids=IDS)
def test_a_bad_component_field_names_its_full_path_from_yaml(section, comp, field, bad):
    with pytest.raises(DobEnvError) as info:
        load_scenario("case2", [f"{section}.{comp}={_flow(bad)}"])
    assert info.value.field == f"{section}.{comp}.{field}", str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("section", "comp", "field", "bad"), CASES, ids=IDS)
def test_a_bad_component_field_names_its_full_path_from_python(section, comp, field, bad):
    with pytest.raises(DobEnvError) as info:
        SECTION_CLASS[section](**{comp: bad})
    assert info.value.field == f"{section}.{comp}.{field}", str(info.value)


@pytest.mark.parametrize(
    ("section", "comp", "field", "bad"),
    [c for c in CASES if c[2] in ("f0_hz", "width", "rms", "stop", "lines[1].freq_hz")],
    ids=[
        i
        for i, c in zip(IDS, CASES, strict=True)
        if c[2] in ("f0_hz", "width", "rms", "stop", "lines[1].freq_hz")
    ],
)
def test_a_bad_component_in_a_distribution_names_its_full_path(section, comp, field, bad, tmp_path):
    path = tmp_path / "d.yaml"
    path.write_text(f"base: case2\noverrides:\n  {section}.{comp}: {_flow(bad)}\n")
    with pytest.raises(DobEnvError) as info:
        load_distribution(path)
    assert info.value.field == f"{section}.{comp}.{field}", str(info.value)


def test_a_drawn_component_field_is_named_at_its_place(tmp_path):
    """A range that breaks the component at one end: the draw's error names the field."""
    path = tmp_path / "d.yaml"
    path.write_text(
        "base: case2\noverrides:\n  disturbance.chirp: {amplitude: 1.0, f0_hz: 1.0}\n"
        "uniform:\n  disturbance.chirp.f0_hz: [-1.0, 2.0]\n"
    )
    with pytest.raises(ConfigError) as info:
        load_distribution(path)
    assert info.value.field == "uniform.disturbance.chirp.f0_hz"
    assert "(disturbance.chirp.f0_hz: must be > 0" in info.value.message


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("disturbance.chirp={amplitude: 1, f1_hz: 1e6}", "disturbance.chirp.f1_hz"),
        ("disturbance.chirp={amplitude: 1, f0_hz: 700, f1_hz: 2}", "disturbance.chirp.f0_hz"),
        ("reference.multisine={lines: [{freq_hz: 1}, {freq_hz: 600}]}", "reference.multisine.lines[1].freq_hz"),
        ("disturbance.freq_hz=600", "disturbance.freq_hz"),
    ],
)  # fmt: skip
def test_a_frequency_above_nyquist_names_the_field_that_holds_it(override, field):
    with pytest.raises(ConfigError, match="Nyquist") as info:
        load_scenario("case2", [override])
    assert info.value.field == field


def test_an_index_into_a_component_the_base_lacks_says_so(tmp_path):
    path = tmp_path / "d.yaml"
    path.write_text("base: case2\nuniform:\n  reference.multisine.lines.0.freq_hz: [0.3, 0.7]\n")
    with pytest.raises(ConfigError) as info:
        load_distribution(path)
    assert info.value.field == "uniform.reference.multisine.lines.0.freq_hz"
    assert "the base scenario has no reference.multisine" in info.value.message
    assert "expected a mapping" not in info.value.message
    with pytest.raises(ConfigError, match="no list here to index") as info:
        load_scenario("case2", ["reference.multisine.lines.0.freq_hz=2"])
    assert info.value.field == "reference.multisine.lines"


@pytest.mark.parametrize(
    ("value", "pattern", "error"),
    [
        (np.full((15, 7), 1.0).tolist(), None, None),
        ([[1.0] * 7] * 3 + [[1.0, NAN] + [1.0] * 5] + [[1.0] * 7] * 11, r"nan at \[3\]\[1\]", NonFiniteError),
        ([[1.0] * 7] * 3 + [[1.0] * 6] + [[1.0] * 7] * 11, r"entry \[3\] has 6 entries where entry \[0\] has 7", ConfigError),
        ([[1.0] * 7] * 3 + [[1.0, "abc"] + [1.0] * 5], r"entry \[3\]\[1\] is not a number \('abc'\)", ConfigError),
        ([*range(1000), "x"], r"entry \[1000\] is not a number", ConfigError),
        ("not a number at all " * 40, r"expected a real number or array, got '", ConfigError),
    ],
)  # fmt: skip
def test_array_errors_name_the_entry_and_never_dump_the_array(value, pattern, error):
    if error is None:
        assert check_finite("coords", value).shape == (15, 7)
        return
    with pytest.raises(error, match=pattern) as info:
        check_finite("coords", value)
    assert len(str(info.value)) < 120, str(info.value)


def test_short_repr_bounds_every_value():
    for value in (list(range(10_000)), "x" * 10_000, {str(i): i for i in range(1000)}, 10**5000):
        assert len(short_repr(value)) <= MAX_VALUE_CHARS
    assert short_repr([1.5, 2.0]) == "[1.5, 2.0]"


def test_relocate_puts_a_components_own_or_bare_field_at_its_place():
    def moved(field, section, **kw):
        out = relocate(ConfigError(field, "m"), section, **kw)
        return None if out is None else out.field

    assert moved("chirp.f0_hz", "disturbance.chirp") == "disturbance.chirp.f0_hz"
    assert (
        moved("freq_hz", "reference.multisine.lines[2]") == "reference.multisine.lines[2].freq_hz"
    )
    assert moved("disturbance.chirp.f0_hz", "disturbance.chirp") is None  # already there
    assert moved("plant.m", "disturbance.chirp") is None  # another section's: kept
    assert moved("settle", "scenarios[3]", fields={"settle"}) == "scenarios[3].settle"
    assert moved("order", "scenarios[3]", fields={"settle"}) is None
    out = relocate(NonFiniteError("chirp.phase", "m"), "reference.chirp")
    assert isinstance(out, NonFiniteError) and str(out) == "reference.chirp.phase: m"


@pytest.mark.parametrize(
    ("damage", "error", "pattern"),
    [
        (lambda c: c[3].__setitem__(2, NAN), NonFiniteError, r"^schedule\.coords: must be finite, got nan at \[3\]\[2\]"),
        (lambda c: c[3].__setitem__(2, "abc"), ConfigError, r"^schedule\.coords: .*entry \[3\]\[2\] is not a number"),
        (lambda c: c[3].pop(), ConfigError, r"^schedule\.coords: .*entry \[3\] has 6 entries"),
    ],
)  # fmt: skip
def test_a_damaged_schedule_is_one_short_line(tmp_path, damage, error, pattern):
    from pathlib import Path

    from dob_env.synthesis.schedule import load_schedule

    root = Path(__file__).resolve().parents[1]
    data = yaml.safe_load((root / "configs/designs/im_schedule.yaml").read_text())
    damage(data["coords"])
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(error, match=pattern) as info:
        load_schedule(path)
    assert len(str(info.value)) < 120, str(info.value)


def test_the_gain_bound_refuses_a_damaged_design_and_no_shipped_one(tmp_path):
    from dob_env.designs import MAX_GAIN, is_schedule, load_design
    from dob_env.resources import config_names

    for name in config_names("designs"):
        if not is_schedule(name):
            assert np.abs(load_design(name)).max() < MAX_GAIN / 1000, name
    path = tmp_path / "d.yaml"
    path.write_text("L: [1.0, 2.0, 1.0e+300]\nrealization: tf2ss\n")
    with pytest.raises(ConfigError) as info:
        load_design(path)
    assert info.value.field == "design.L[2]"
    assert "1e+300 exceeds the bound 1e+15" in info.value.message
