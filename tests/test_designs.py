"""Design files: L with its realization, saved and loaded; malformed files named."""

import math

import numpy as np
import pytest
import yaml

from dob_env.analysis.loop import LoopModel, PerformanceWeight
from dob_env.designs import DESIGN_DIR, load_design, save_design
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.controller import paper_lead_compensator
from dob_env.model.disturbance import paper_exo_system
from dob_env.model.observer import REALIZATION, AugmentedSystem
from dob_env.model.plant import PendulumParams


def _write(tmp_path, data) -> str:
    path = tmp_path / "d.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return str(path)


def test_paper_design_is_the_gain_printed_in_5_1():
    L = load_design("paper")
    np.testing.assert_array_equal(L, [1561.3, 15.174, 121.18, 144.91, -163.2])
    assert (DESIGN_DIR / "paper.yaml").exists()
    np.testing.assert_array_equal(load_design(DESIGN_DIR / "paper.yaml"), L)


def test_save_then_load_round_trips_the_gain_exactly(tmp_path):
    rng = np.random.default_rng(0)
    L = rng.normal(scale=1e3, size=5)
    path = save_design(tmp_path / "sub" / "mine.yaml", L, source="test", notes="x")
    assert path.exists()
    np.testing.assert_array_equal(load_design(path), L)  # repr round trip is exact
    data = yaml.safe_load(path.read_text())
    assert data["realization"] == REALIZATION == "tf2ss"
    assert data["source"] == "test"


def test_saved_metrics_may_hold_numpy_values_and_dataclasses(tmp_path):
    aug = AugmentedSystem(PendulumParams(), paper_exo_system())
    metrics = LoopModel(aug, paper_lead_compensator(), PerformanceWeight()).metrics(
        load_design("paper")
    )
    extra = {"peak": np.float64(0.5), "ok": np.bool_(True), "poles": np.array([-1.0, -2.0])}
    path = save_design(tmp_path / "m.yaml", load_design("paper"), metrics=metrics, problem=extra)
    data = yaml.safe_load(path.read_text())
    assert data["metrics"]["wu_t"] == pytest.approx(metrics.wu_t, rel=1e-15)
    assert data["metrics"]["stable"] is True
    assert data["problem"] == {"peak": 0.5, "ok": True, "poles": [-1.0, -2.0]}
    np.testing.assert_array_equal(load_design(path), load_design("paper"))


@pytest.mark.parametrize("key", ["objective", "realization"])
def test_save_rejects_keys_that_load_would_reject_or_that_it_owns(tmp_path, key):
    with pytest.raises(ConfigError, match=rf"^design\.{key}: cannot be saved"):
        save_design(tmp_path / "x.yaml", [1.0, 2.0], **{key: 1})
    assert not (tmp_path / "x.yaml").exists()


def test_save_rejects_values_yaml_cannot_hold(tmp_path):
    with pytest.raises(ConfigError, match=r"^design: cannot write as YAML"):
        save_design(tmp_path / "x.yaml", [1.0], notes=object())
    with pytest.raises(NonFiniteError, match=r"^L: must be finite"):
        save_design(tmp_path / "y.yaml", [1.0, math.inf])


def test_wrong_or_missing_realization_is_rejected(tmp_path):
    with pytest.raises(ConfigError, match=r"^design\.realization: must be 'tf2ss', got 'modal'"):
        load_design(_write(tmp_path, {"L": [1.0, 2.0], "realization": "modal"}))
    with pytest.raises(ConfigError, match=r"^design\.realization: must be 'tf2ss', got None"):
        load_design(_write(tmp_path, {"L": [1.0, 2.0]}))


@pytest.mark.parametrize(
    ("data", "error", "pattern"),
    [
        ({"realization": "tf2ss"}, ConfigError, r"^design\.L: missing"),
        ({"L": [1.0], "realization": "tf2ss", "gain": 2}, ConfigError, r"^design\.gain: unknown"),
        ("- 1\n- 2\n", ConfigError, r"^design: .* must hold a mapping"),
        ("L: [1, 2\n", ConfigError, r"^design: .* is not valid YAML"),
        ({"L": [1.0, ".nan"], "realization": "tf2ss"}, ConfigError, r"^design\.L: expected"),
        ({"L": ["a"], "realization": "tf2ss"}, ConfigError, r"^design\.L: expected a real"),
        ("L: [1.0, .inf]\nrealization: tf2ss\n", NonFiniteError, r"^design\.L: must be finite"),
    ],
)
def test_malformed_design_files_are_rejected_naming_the_field(tmp_path, data, error, pattern):
    with pytest.raises(error, match=pattern):
        load_design(_write(tmp_path, data))


def test_unknown_design_name_is_a_config_error():
    with pytest.raises(ConfigError, match=r"^design: cannot read .*no-such-design\.yaml"):
        load_design("no-such-design")
