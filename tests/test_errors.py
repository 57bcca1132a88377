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
    check_positive,
    reject_unknown_keys,
)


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
