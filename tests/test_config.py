"""YAML configs load into validated dataclasses; every bad key or value is named."""

from dataclasses import dataclass, field
from typing import Literal

import pytest

from dob_env.config import (
    apply_overrides,
    from_dict,
    load_yaml,
    parse_override,
    set_dotted,
    to_dict,
)
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.plant import PendulumParams


@dataclass(frozen=True)
class Inner:
    x: float = 1.0
    n: int = 2
    flag: bool = False
    name: str = "a"
    pair: tuple[float, float] = (0.0, 1.0)
    values: tuple[float, ...] = ()


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    plant: PendulumParams = field(default_factory=PendulumParams)
    mode: Literal["fast", "slow"] = "fast"
    limit: float | None = None
    dt: float = 1e-3


def _write(tmp_path, text):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_load_yaml_builds_nested_dataclasses_with_converted_types(tmp_path):
    path = _write(
        tmp_path,
        "inner:\n  x: 2\n  n: 3\n  flag: true\n  pair: [1, 2]\n  values: [0.5, 1.5, 2]\n"
        "plant:\n  m: 0.5\nmode: slow\nlimit: 4\n",
    )
    cfg = load_yaml(path, Outer)
    assert cfg.inner == Inner(x=2.0, n=3, flag=True, pair=(1.0, 2.0), values=(0.5, 1.5, 2.0))
    assert isinstance(cfg.inner.x, float) and isinstance(cfg.inner.values, tuple)
    assert cfg.plant.m == 0.5 and cfg.plant.l == PendulumParams().l
    assert cfg.mode == "slow" and cfg.limit == 4.0


@pytest.mark.parametrize("text", ["", "\n", "# only a comment\n"])
def test_empty_yaml_is_rejected(tmp_path, text):
    with pytest.raises(ConfigError, match=r"^config: .* is empty"):
        load_yaml(_write(tmp_path, text), Outer)


def test_an_explicit_empty_mapping_gives_the_defaults(tmp_path):
    assert load_yaml(_write(tmp_path, "{}\n"), Outer) == Outer()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("zzz: 1\n", "zzz"),
        ("inner:\n  zzz: 1\n", r"inner\.zzz"),
        ("plant:\n  mass: 1\n", r"plant\.mass"),
    ],
)
def test_unknown_keys_are_rejected_with_the_dotted_key(tmp_path, text, key):
    with pytest.raises(ConfigError, match=rf"^{key}: unknown key"):
        load_yaml(_write(tmp_path, text), Outer)


def test_overrides_set_nested_values_before_validation(tmp_path):
    path = _write(tmp_path, "inner:\n  x: 2\n")
    cfg = load_yaml(path, Outer, overrides=["inner.x=1.4", "plant.K_N=0.75", "mode=slow"])
    assert cfg.inner.x == 1.4
    assert cfg.plant.K_N == 0.75
    assert cfg.mode == "slow"


def test_override_creates_missing_sections_and_leaves_input_untouched():
    data = {"inner": {"x": 2.0}}
    out = apply_overrides(data, ["plant.m=0.3", "inner.values=[1, 2]"])
    assert out == {"inner": {"x": 2.0, "values": [1, 2]}, "plant": {"m": 0.3}}
    assert data == {"inner": {"x": 2.0}}


def test_one_setter_merges_mappings_into_sections_and_copies_them():
    """set_dotted is the one setter: --set, with_overrides, the envs' set and distributions."""
    data = {"inner": {"x": 2.0, "values": [1]}, "plant": None}
    section = {"x": 3.0}
    set_dotted(data, "inner", section)  # merged: values kept
    set_dotted(data, "plant.m", 0.3)  # a null section is created
    assert data == {"inner": {"x": 3.0, "values": [1]}, "plant": {"m": 0.3}}
    data["inner"]["x"] = 4.0
    assert section == {"x": 3.0}  # stored as a copy
    out = apply_overrides(data, ["inner={x: 5.0}"])  # --set merges the same way
    assert out["inner"] == {"x": 5.0, "values": [1]}
    with pytest.raises(ConfigError, match=r"^where: keys must be dotted names"):
        set_dotted(data, "a..b", 1, field="where")


def test_exponent_literals_without_a_dot_are_numbers():
    # PyYAML reads 1e-3 as the string "1e-3" (YAML 1.1); a float field must still take it.
    cfg = from_dict(Outer, apply_overrides({}, ["dt=1e-3", "inner.x=-2.5E+2"]))
    assert cfg.dt == 0.001
    assert cfg.inner.x == -250.0


@pytest.mark.parametrize("raw", ["abc", "1e", "0x10", "nan", "1_0"])
def test_strings_that_are_not_decimal_literals_are_not_numbers(raw):
    with pytest.raises(ConfigError, match=r"^inner\.x: expected a number"):
        from_dict(Outer, {"inner": {"x": raw}})


def test_override_of_an_unknown_key_is_rejected_with_the_dotted_key():
    with pytest.raises(ConfigError, match=r"^plant\.mass: unknown key"):
        from_dict(Outer, apply_overrides({}, ["plant.mass=1"]))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [("inner.x", r"^--set: expected key=value"), ("=1", "^--set: empty key"), ("a..b=1", "^--set")],
)
def test_malformed_overrides_are_rejected(text, pattern):
    with pytest.raises(ConfigError, match=pattern):
        parse_override(text)


def test_override_through_a_scalar_is_rejected():
    with pytest.raises(ConfigError, match=r"^inner\.x\.y: 'x' is not a section"):
        apply_overrides({"inner": {"x": 1.0}}, ["inner.x.y=2"])


@pytest.mark.parametrize(
    ("data", "error", "pattern"),
    [
        ({"inner": {"x": float("nan")}}, NonFiniteError, r"^inner\.x: must be finite"),
        ({"inner": {"x": float("inf")}}, NonFiniteError, r"^inner\.x: must be finite"),
        ({"inner": {"x": "1e999"}}, NonFiniteError, r"^inner\.x: must be finite"),
        ({"inner": {"x": 10**400}}, NonFiniteError, r"^inner\.x: must be finite"),
        ({"inner": {"values": [1.0, float("nan")]}}, NonFiniteError, r"^inner\.values\[1\]:"),
        ({"inner": {"pair": [1.0, float("-inf")]}}, NonFiniteError, r"^inner\.pair\[1\]:"),
        ({"limit": float("nan")}, NonFiniteError, "^limit: must be finite"),
        ({"plant": {"m": float("nan")}}, NonFiniteError, r"^plant\.m: must be finite"),
    ],
)
def test_non_finite_values_are_rejected_naming_the_field(data, error, pattern):
    with pytest.raises(error, match=pattern):
        from_dict(Outer, data)


def test_non_finite_yaml_literals_are_rejected(tmp_path):
    with pytest.raises(NonFiniteError, match=r"^inner\.x: must be finite"):
        load_yaml(_write(tmp_path, "inner:\n  x: .nan\n"), Outer)
    with pytest.raises(NonFiniteError, match=r"^plant\.l: must be finite"):
        load_yaml(_write(tmp_path, "plant:\n  l: -.inf\n"), Outer)


@pytest.mark.parametrize(
    ("data", "pattern"),
    [
        ({"inner": {"x": True}}, r"^inner\.x: expected a number"),
        ({"inner": {"n": True}}, r"^inner\.n: expected an integer"),
        ({"inner": {"n": 2.0}}, r"^inner\.n: expected an integer"),
        ({"inner": {"flag": 1}}, r"^inner\.flag: expected true or false"),
        ({"inner": {"flag": "yes"}}, r"^inner\.flag: expected true or false"),
        ({"inner": {"name": 3}}, r"^inner\.name: expected a string"),
        ({"inner": {"pair": [1.0]}}, r"^inner\.pair: expected 2 entries"),
        ({"inner": {"values": "12"}}, r"^inner\.values: expected a list"),
        ({"mode": "medium"}, r"^mode: must be one of \['fast', 'slow'\]"),
        ({"plant": {"m": True}}, r"^plant\.m: expected a number"),
    ],
)
def test_bools_numbers_and_strings_are_not_interchangeable(data, pattern):
    with pytest.raises(ConfigError, match=pattern):
        from_dict(Outer, data)


def test_dataclass_validators_run_and_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match=r"^plant\.m: must be > 0"):
        load_yaml(_write(tmp_path, "plant:\n  m: -0.25\n"), Outer)
    with pytest.raises(ConfigError, match=r"^plant\.l: must be > 0"):
        load_yaml(_write(tmp_path, "{}\n"), Outer, overrides=["plant.l=0"])


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "3\n", "just a string\n"])
def test_yaml_that_is_not_a_mapping_is_rejected(tmp_path, text):
    with pytest.raises(ConfigError, match=r"^config: .* must hold a mapping"):
        load_yaml(_write(tmp_path, text), Outer)


def test_a_section_that_is_not_a_mapping_is_rejected_naming_it(tmp_path):
    with pytest.raises(ConfigError, match=r"^inner: expected a mapping, got list"):
        load_yaml(_write(tmp_path, "inner: [1, 2]\n"), Outer)


def test_missing_and_malformed_files_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"^config: cannot read"):
        load_yaml(tmp_path / "absent.yaml", Outer)
    with pytest.raises(ConfigError, match=r"^config: .* is not valid YAML"):
        load_yaml(_write(tmp_path, "a: [1, 2\n"), Outer)


def test_to_dict_round_trips_through_from_dict():
    cfg = Outer(
        inner=Inner(x=3.0, n=5, flag=True, name="b", pair=(2.0, 3.0), values=(1.0, 2.0)),
        plant=PendulumParams(m=0.3, K_N=0.75),
        mode="slow",
        limit=2.0,
    )
    data = to_dict(cfg)
    assert data["inner"]["pair"] == [2.0, 3.0]
    assert from_dict(Outer, data) == cfg


def test_set_dotted_indexes_lists_and_appends_one_past_the_end():
    from dob_env.config import set_dotted

    data = {"exo": {"modes": [{"omega": 1.0, "zeta": 0.1}]}}
    set_dotted(data, "exo.modes.0.omega", 2.0)
    set_dotted(data, "exo.modes.1.omega", 4.7)
    assert data == {"exo": {"modes": [{"omega": 2.0, "zeta": 0.1}, {"omega": 4.7}]}}
    with pytest.raises(ConfigError, match="out of range"):
        set_dotted(data, "exo.modes.5.omega", 1.0)
    with pytest.raises(ConfigError, match="not an index"):
        set_dotted(data, "exo.modes.first.omega", 1.0)


def test_indexed_override_reaches_the_synthesis_problem():
    from dob_env.synthesis.problem import load_problem

    sets = [
        "exo.modes.0.zeta=0.01",
        "exo.modes.1={omega: 4.7}",
        "initial_poles=[-8, -9, -10, -11, -12, -13, -14]",
    ]
    p = load_problem("paper_robust", sets)
    assert p.exo.modes[0].zeta == 0.01
    assert p.exo.modes[1].omega == 4.7
