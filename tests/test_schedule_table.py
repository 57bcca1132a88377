"""The gain schedule's tables against its exact per-frequency path.

The tables (:mod:`dob_env.synthesis.schedule_table`) interpolate the exact gain and the
exact discrete observer on Chebyshev points between the schedule's grid points. Their
tolerance, :data:`TABLE_TOLERANCE` (1e-9 of each entry's largest magnitude), is what the
table's own error estimate (the tail of its Chebyshev coefficients) must stay below when
it is built; the exact path itself rounds at ~1e-13 of that scale (the map from the
observer polynomial to the gain divides by the internal model's polynomial).
"""

from __future__ import annotations

import dataclasses
import pickle

import gymnasium as gym
import numpy as np
import pytest

from dob_env.envs import RESIDUAL_ID
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.discrete import discrete_observer
from dob_env.model.observer import nominal_augmented, nominal_key
from dob_env.synthesis.schedule import load_schedule
from dob_env.synthesis.schedule_table import TABLE_TOLERANCE, ChebyshevTable

SCHEDULES = {name: load_schedule(name) for name in ("im_schedule", "im_schedule_asrun")}


def _off_grid(schedule, n=40, seed=0):
    """Frequencies strictly between the grid points and the Chebyshev nodes."""
    lo, hi = schedule.range_hz
    return np.random.default_rng(seed).uniform(lo, hi, n)


def _fn(x):
    return np.array([np.exp(x), np.sin(3 * x)])


def test_a_table_reproduces_an_analytic_function_within_its_estimate():
    table = ChebyshevTable(np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
    x = np.linspace(0.0, 2.0, 101)
    got = np.array([table(xi, _fn) for xi in x])
    ref = np.column_stack([np.exp(x), np.sin(3 * x)])
    scale = np.max(np.abs(ref), axis=0)
    assert np.max(np.abs(got - ref) / scale) <= max(table.error_estimate, 1e-15)
    assert 0 < table.error_estimate < TABLE_TOLERANCE


def test_a_segment_is_built_on_first_use_and_never_changes():
    calls = []

    def fn(x):
        calls.append(x)
        return _fn(x)

    table = ChebyshevTable(np.array([0.0, 0.5, 1.0, 2.0]))
    first = table(0.7, fn)
    assert table.built == [1] and len(calls) == table.degree + 1
    assert np.array_equal(table(0.7, fn), first) and len(calls) == table.degree + 1
    # the same values whichever segment was built first
    other = ChebyshevTable(np.array([0.0, 0.5, 1.0, 2.0])).build_all(_fn)
    np.testing.assert_array_equal(other(0.7, _fn), first)


def test_a_table_is_exact_at_its_nodes_and_refuses_points_outside():
    table = ChebyshevTable(np.array([1.0, 2.0]), degree=6, tolerance=1.0)
    table.build_all(lambda x: np.array([1.0 / x]))
    for node in table.nodes[0]:
        assert table(node, None)[0] == 1.0 / node
    with pytest.raises(ConfigError, match="outside"):
        table(2.5, None)
    with pytest.raises(NonFiniteError, match=r"table\.x"):
        table(float("nan"), None)


def test_a_kink_inside_a_segment_is_refused_when_the_segment_is_built():
    kink = ChebyshevTable(np.array([0.0, 1.0]))
    with pytest.raises(ConfigError, match="error estimate"):
        kink(0.5, lambda x: np.array([abs(x - 0.3)]))
    # at a break the kink is allowed: each side is a polynomial
    table = ChebyshevTable(np.array([0.0, 0.3, 1.0]))
    assert table(0.65, lambda x: np.array([abs(x - 0.3)]))[0] == pytest.approx(0.35, abs=1e-15)


def _scale(values):
    """Each entry's largest magnitude (1 where it is always 0: the readouts' zeros)."""
    scale = np.max(np.abs(np.asarray(values)), axis=0)
    return np.where(scale > 0, scale, 1.0)


@pytest.mark.parametrize("name", sorted(SCHEDULES))
def test_the_gain_table_matches_the_exact_gain_off_the_grid(name):
    schedule = SCHEDULES[name]
    fs = _off_grid(schedule)
    tabled = np.array([schedule.gain(f) for f in fs])
    exact = np.array([schedule.exact_gain(f) for f in fs])
    assert np.max(np.abs(tabled - exact) / _scale(exact)) < TABLE_TOLERANCE
    assert 0 < schedule.gain_table().error_estimate < TABLE_TOLERANCE
    for f in schedule.freqs_hz:  # on the grid the table holds the exact gain itself
        np.testing.assert_array_equal(schedule.gain(f), schedule.exact_gain(f))


@pytest.mark.parametrize("name", sorted(SCHEDULES))
def test_the_observer_table_matches_the_exact_discretization_off_the_grid(name):
    schedule = SCHEDULES[name]
    plant = schedule.problem.plant
    for hold, lookahead in (("foh", 0.0), ("zoh", 0.002)):
        got, want = [], []
        for f in _off_grid(schedule, n=15, seed=1):
            ob = schedule.observer(f, dt=1e-3, hold=hold, lookahead=lookahead)
            aug = nominal_augmented(*nominal_key(plant, schedule.exo_for(f)))
            ref = discrete_observer(
                aug, schedule.exact_gain(f), 1e-3, hold=hold, lookahead=lookahead
            )
            got.append(
                np.concatenate([ob.Od.ravel(), ob.readouts.ravel(), ob.feedthrough, ob.gamma1])
            )
            want.append(
                np.concatenate([ref.Od.ravel(), ref.readouts.ravel(), ref.feedthrough, ref.gamma1])
            )
            assert (ob.hold, ob.lookahead) == (hold, lookahead)
        err = np.abs(np.array(got) - np.array(want)) / _scale(want)
        assert np.max(err) < TABLE_TOLERANCE, hold
        table = schedule.observer_table(dt=1e-3, hold=hold, lookahead=lookahead)
        assert 0 < table.error_estimate < TABLE_TOLERANCE


def test_the_exact_path_is_the_one_without_tables():
    schedule = dataclasses.replace(SCHEDULES["im_schedule"], tabulated=False)
    f = 1.2345
    assert schedule.gain(f) is schedule.exact_gain(f)  # memoized, no table built
    assert not schedule._tables


def _episode_rms(schedule, quantization: float, steps: int = 100) -> np.ndarray:
    """Settled RMS of e of 8 sub-envs (one seed) on ``schedule``'s path, no residual."""
    env = gym.make_vec(
        RESIDUAL_ID,
        num_envs=8,
        vectorization_mode="vector_entry_point",
        scenario="train",
        base="two-dof",
        controller="im_schedule",
        observer_hold="foh",
    ).unwrapped
    env._gains._schedule = schedule  # the path under test (the bench swaps it the same way)
    env.reset(seed=3, options={"sensor.quantization": quantization, "sensor.noise_std": 0.0})
    err = []
    for k in range(steps):
        *_, info = env.step(np.zeros((8, 1), dtype=np.float32))
        if k >= steps // 2:
            err.append(info["e"])
    env.close()
    return np.sqrt(np.mean(np.square(err), axis=0))


def test_the_env_gives_the_exact_paths_results_within_the_tables_tolerance():
    # without the encoder the loop is a smooth map of its gains: a change of 1e-9 of each
    # gain entry's scale (the table's tolerance) moves a stable loop's error by about as
    # much relative; measured 8e-12 here
    table = load_schedule("im_schedule")
    exact = dataclasses.replace(table, tabulated=False)
    a, b = _episode_rms(table, 0.0), _episode_rms(exact, 0.0)
    np.testing.assert_allclose(a, b, rtol=1e-8)


def test_a_schedule_with_its_tables_pickles_and_gives_the_same_gains():
    schedule = load_schedule("im_schedule")
    schedule.observer(1.1, dt=1e-3, hold="foh")  # builds both tables
    copy = pickle.loads(pickle.dumps(schedule))
    assert copy._tables.keys() == schedule._tables.keys()
    assert copy.gain_table().built == schedule.gain_table().built
    for f in (0.3, 1.1, 1.77):
        np.testing.assert_array_equal(copy.gain(f), schedule.gain(f))
