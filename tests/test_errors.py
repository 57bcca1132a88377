"""Error types carry the offending field, and the validators reject what they promise to."""

import math

import numpy as np
import pytest

from dob_env.errors import (
    AssumptionError,
    ConfigError,
    DobEnvError,
    NonFiniteError,
    check_finite,
    check_in_range,
    check_int,
    check_positive,
    is_integer,
    reject_unknown_keys,
)
from dob_env.plain import finite_or_none, to_plain


@pytest.mark.parametrize("cls", [ConfigError, AssumptionError, NonFiniteError])
def test_every_error_is_a_value_error_with_field_and_message(cls):
    err = cls("plant.m", "must be > 0")
    assert isinstance(err, DobEnvError)
    assert isinstance(err, ValueError)
    assert err.field == "plant.m"
    assert err.message == "must be > 0"
    assert str(err) == "plant.m: must be > 0"


@pytest.mark.parametrize("cls", [ConfigError, AssumptionError, NonFiniteError])
def test_an_error_survives_pickling_as_from_a_worker_process(cls):
    import pickle

    err = pickle.loads(pickle.dumps(cls("episodes", "expected an integer >= 1")))
    assert type(err) is cls and err.field == "episodes"
    assert str(err) == "episodes: expected an integer >= 1"


def test_check_finite_returns_a_float_array():
    out = check_finite("x", [1, 2.5, -3])
    assert out.dtype == float
    np.testing.assert_array_equal(out, [1.0, 2.5, -3.0])


@pytest.mark.parametrize(
    "bad",
    [math.nan, math.inf, -math.inf, [1.0, math.nan], None, pytest.param(10**400, id="10**400")],
)
def test_check_finite_rejects_non_finite_values_naming_the_field(bad):
    with pytest.raises(NonFiniteError, match=r"^ctrl\.num: must be finite"):
        check_finite("ctrl.num", bad)


@pytest.mark.parametrize("bad", ["abc", 1 + 1j, {"a": 1}])
def test_check_finite_rejects_non_numbers_as_config_errors(bad):
    with pytest.raises(ConfigError, match=r"^ctrl\.num: expected a real number"):
        check_finite("ctrl.num", bad)


def test_check_positive_accepts_positive_and_optionally_zero():
    assert check_positive("a", 2) == 2.0
    assert isinstance(check_positive("a", np.float32(0.5)), float)
    assert check_positive("a", 0.0, allow_zero=True) == 0.0


@pytest.mark.parametrize(
    ("value", "allow_zero", "error", "pattern"),
    [
        (0.0, False, ConfigError, r"^a\.b: must be > 0"),
        (-1e-300, True, ConfigError, r"^a\.b: must be >= 0"),
        (-2.0, False, ConfigError, r"^a\.b: must be > 0"),
        (math.nan, True, NonFiniteError, r"^a\.b: must be finite"),
        (math.inf, False, NonFiniteError, r"^a\.b: must be finite"),
        pytest.param(10**400, False, NonFiniteError, r"^a\.b: must be finite", id="10**400"),
        (True, False, ConfigError, r"^a\.b: .*boolean"),
        (np.True_, False, ConfigError, r"^a\.b: .*boolean"),
        ("x", False, ConfigError, r"^a\.b: expected a real number"),
        ([1.0, 2.0], False, ConfigError, r"^a\.b: expected a real number"),
        (None, False, ConfigError, r"^a\.b: expected a real number"),
    ],
)
def test_check_positive_rejects_bad_values_naming_the_field(value, allow_zero, error, pattern):
    with pytest.raises(error, match=pattern):
        check_positive("a.b", value, allow_zero=allow_zero)


def test_check_in_range_is_inclusive_and_names_the_field():
    assert check_in_range("r", 1.0, 1.0, 2.0) == 1.0
    assert check_in_range("r", 2.0, 1.0, 2.0) == 2.0
    with pytest.raises(ConfigError, match=r"^r: must lie in \[1.0, 2.0\]"):
        check_in_range("r", 2.0 + 1e-12, 1.0, 2.0)
    with pytest.raises(NonFiniteError, match=r"^r:"):
        check_in_range("r", math.nan, -math.inf, math.inf)


def test_reject_unknown_keys_names_the_dotted_key():
    reject_unknown_keys("plant", ["m", "l"], ["m", "l", "b"])
    with pytest.raises(ConfigError, match=r"^plant\.mass: unknown key") as info:
        reject_unknown_keys("plant", ["m", "mass"], ["m", "l"])
    assert info.value.field == "plant.mass"
    with pytest.raises(ConfigError, match=r"^mass: unknown key"):
        reject_unknown_keys("", ["mass"], ["m"])


@pytest.mark.parametrize(
    ("value", "lo", "hi", "pattern"),
    [
        (True, 0, None, r"^n: expected an integer >= 0, got True$"),
        (np.bool_(False), None, None, r"^n: expected an integer, got "),
        (2.0, 1, None, r"^n: expected an integer >= 1, got 2\.0$"),
        ("3", 1, 9, r"^n: expected an integer in \[1, 9\], got '3'$"),
        (0, 1, None, r"^n: expected an integer >= 1, got 0$"),
        (np.int64(10), 1, 9, r"^n: expected an integer <= 9, got 10$"),
        (10**200, None, 5, r"^n: expected an integer <= 5, got an integer of about 201 digits$"),
    ],
)
def test_check_int_names_the_field_and_the_bound_that_fails(value, lo, hi, pattern):
    with pytest.raises(ConfigError, match=pattern):
        check_int("n", value, lo, hi)


def test_check_int_takes_numpy_integers_and_whole_floats_only_when_asked():
    out = check_int("n", np.int32(7), 0, 7)
    assert out == 7 and type(out) is int
    assert check_int("n", 1e6, 1, whole_floats=True) == 1_000_000
    for bad in (1.5, math.inf, math.nan):
        with pytest.raises(ConfigError, match=r"^n: expected an integer"):
            check_int("n", bad, whole_floats=True)
    assert [is_integer(v) for v in (3, np.uint8(3), True, np.bool_(True), 3.0)] == [
        True,
        True,
        False,
        False,
        False,
    ]


def test_plain_data_is_what_json_takes():
    import dataclasses
    import json

    @dataclasses.dataclass
    class Point:
        x: float
        tags: tuple

    value = {
        1: Point(np.float32(0.5), ("a", np.str_("b"))),
        "arr": np.array([[1, 2]], dtype=np.int16),
        "flag": np.bool_(True),
        "bad": [math.nan, np.float64(-math.inf)],
    }
    plain = to_plain(value)
    assert plain == {
        "1": {"x": 0.5, "tags": ["a", "b"]},
        "arr": [[1, 2]],
        "flag": True,
        "bad": plain["bad"],
    }
    assert all(math.isnan(x) or math.isinf(x) for x in plain["bad"])
    assert type(plain["arr"][0][0]) is int and type(plain["flag"]) is bool
    json.dumps(plain)  # every leaf a Python value
    assert to_plain(value, non_finite_as_none=True)["bad"] == [None, None]


def test_finite_or_none_maps_only_non_finite_numbers_to_none():
    got = [
        finite_or_none(v) for v in (None, True, np.int64(3), np.float32(0.25), math.nan, -math.inf)
    ]
    assert got == [None, True, 3, 0.25, None, None]
    assert type(got[2]) is int and type(got[3]) is float
