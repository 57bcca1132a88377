"""The family aggregates: rliable's numbers on the same draws, seeded by the suite."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dob_env.errors import ConfigError
from train.bench.aggregates import (
    TAUS,
    aggregate_streams,
    bootstrap_draws,
    interval_aggregates,
    performance_profiles,
    probability_of_improvement,
    rliable_aggregates,
    write_profile_figure,
)
from train.bench.config import BenchConfig

EPS = np.finfo(float).eps


@pytest.fixture
def numpy_global_state():
    """Put numpy's global generator back as it was after a test that seeds it."""
    saved = np.random.get_state()  # noqa: NPY002
    yield
    np.random.set_state(saved)  # noqa: NPY002


def _scores() -> dict[str, np.ndarray]:
    """One- and five-run agents over 7 tasks, with ties within and across agents."""
    rng = np.random.default_rng(7)
    s = {f"c{i}": rng.lognormal(0.0, 0.3, (1, 7)) for i in range(3)}
    s |= {f"l{i}": rng.lognormal(0.1, 0.3, (5, 7)) for i in range(3)}
    s["c2"] = np.round(s["c2"], 1)
    s["l2"] = np.round(s["l2"], 1)  # ties with c2 and within its runs
    s["l0"][:, 0] = s["c0"][0, 0]  # a task where l0 equals c0 on every run
    s["l1"][:, 3] = s["l1"][0, 3]
    return s


def _close(fast, ref, terms: int) -> None:
    """Equal up to reordering a sum of ``terms`` values of like size (``terms * eps``)."""
    np.testing.assert_allclose(fast, ref, rtol=terms * EPS, atol=0)


@pytest.mark.parametrize("strongest", ["c2", "l2"])
def test_fast_intervals_are_rliables_on_the_same_draws(strongest):
    pytest.importorskip("rliable")
    from train.bench.aggregates_reference import reference_interval_aggregates

    scores, learned = _scores(), ["l0", "l1", "l2", "c1"]
    fast_rs, ref_rs = aggregate_streams(3)[0], aggregate_streams(3)[0]
    fast = interval_aggregates(scores, strongest, learned, fast_rs, reps=60)
    ref = reference_interval_aggregates(scores, strongest, learned, ref_rs, reps=60)
    # both drew the same numbers: the generators end in the same state
    assert fast_rs.get_state()[2] == ref_rs.get_state()[2]
    np.testing.assert_array_equal(fast_rs.get_state()[1], ref_rs.get_state()[1])
    assert fast["iqm"].keys() == ref["iqm"].keys() == scores.keys()
    for name, v in fast["iqm"].items():  # a mean of up to 35 values, in another order
        _close([v["value"], *v["ci95"]], [ref["iqm"][name]["value"], *ref["iqm"][name]["ci95"]], 35)
    # against itself too (rliable's 0.5 for identical columns is U's)
    assert fast["probability_of_improvement"].keys() == set(learned)
    for name, v in fast["probability_of_improvement"].items():
        r = ref["probability_of_improvement"][name]
        assert v["over"] == r["over"] == strongest
        # U counts halves exactly; only the mean over the 7 tasks may round otherwise
        _close([v["value"], *v["ci95"]], [r["value"], *r["ci95"]], 7)
    assert fast["probability_of_improvement"]["l0"]["value"] != 0.5  # not a vacuous tie


def test_fast_profiles_are_rliables_on_the_same_draws():
    pytest.importorskip("rliable")
    from train.bench.aggregates_reference import reference_performance_profiles

    scores = _scores()
    prof, ci = performance_profiles(scores, TAUS, aggregate_streams(4)[1], reps=60)
    ref_prof, ref_ci = reference_performance_profiles(scores, TAUS, aggregate_streams(4)[1], 60)
    for name in scores:  # counts over a count: exact
        np.testing.assert_array_equal(prof[name], ref_prof[name])
        np.testing.assert_array_equal(ci[name], ref_ci[name])
    assert np.ptp(ci["l1"][1] - ci["l1"][0]) > 0  # the intervals have width somewhere


@pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")
def test_rliable_draws_ignore_its_random_state_and_the_reference_restores_numpy(
    numpy_global_state,
):
    """Why the reference seeds numpy's global generator: rliable draws from it."""
    rly = pytest.importorskip("rliable.library")
    from train.bench.aggregates_reference import reference_interval_aggregates

    x = {"a": np.random.default_rng(1).lognormal(size=(5, 7))}
    np.random.seed(11)  # noqa: NPY002
    a = rly.get_interval_estimates(x, np.mean, reps=30, random_state=np.random.RandomState(0))
    b = rly.get_interval_estimates(x, np.mean, reps=30, random_state=np.random.RandomState(0))
    assert not np.array_equal(a[1]["a"], b[1]["a"])  # same random_state, other draws
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    reference_interval_aggregates(x, None, [], aggregate_streams(0)[0], reps=5)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_draws_of_several_arrays_interleave_as_rliables_replicates():
    rs, ref = aggregate_streams(9)[0], aggregate_streams(9)[0]
    ix, iy, iz = bootstrap_draws(rs, [(5, 7), (1, 7), (3, 7)], reps=4)
    for r in range(4):  # StratifiedIndependentBootstrap: each array in turn, per replicate
        np.testing.assert_array_equal(ix[r], ref.choice(5, (5, 7)))
        np.testing.assert_array_equal(iy[r], 0)
        np.testing.assert_array_equal(iz[r], ref.choice(3, (3, 7)))


def test_probability_of_improvement_counts_ties_half():
    x = np.array([[1.0, 5.0], [2.0, 5.0]])
    y = np.array([[2.0, 5.0]])
    # task 0: 1 < 2, 2 = 2 -> 0.5 / 2; task 1: ties -> 1 / 2
    assert probability_of_improvement(x, y) == pytest.approx((0.25 + 0.5) / 2, abs=0)


def _bench(seed: int = 0) -> SimpleNamespace:
    """A result set: a base, a classical row and a five-seed agent on seven families."""
    rng = np.random.default_rng(0)
    fams = ["a", "b", "c", "d", "e", "f", "g"]
    runs = {"base": 1, "pid": 1, "rl": 5}
    per_episode = {
        (agent, f): rng.lognormal(0.0, 0.2, (n, 8)) for agent, n in runs.items() for f in fams
    }
    config = SimpleNamespace(
        family_base="base", families=[SimpleNamespace(name=f) for f in fams], seed=seed
    )
    results = [{"agent": agent} for agent in runs]
    return SimpleNamespace(config=config, results=results, per_episode=per_episode)


def test_aggregates_are_seeded_by_the_suite(tmp_path):
    one, two = (
        rliable_aggregates(_bench(), "pid", ["rl"]),
        rliable_aggregates(_bench(), "pid", ["rl"]),
    )
    assert one == two and one["tasks"] == list("abcdefg")
    other = rliable_aggregates(_bench(seed=1), "pid", ["rl"])
    assert other["iqm"]["rl"]["value"] == one["iqm"]["rl"]["value"]  # the estimate is the data's
    assert other["iqm"]["rl"]["ci95"] != one["iqm"]["rl"]["ci95"]
    p = one["probability_of_improvement"]["rl"]  # k / 35: its bounds are often every seed's
    assert p["ci95"][0] <= p["value"] <= p["ci95"][1]
    # the profiles too: the same seed writes the same figure, byte for byte
    figs = [write_profile_figure(_bench(s), tmp_path / f"{i}.png") for i, s in enumerate((0, 0, 1))]
    data = [f.read_bytes() for f in figs]
    assert data[0] == data[1] != data[2]


def test_the_fast_path_leaves_numpys_global_generator_alone(numpy_global_state):
    np.random.seed(5)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    rliable_aggregates(_bench(), "pid", ["rl"])
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_a_negative_suite_seed_is_named():
    with pytest.raises(ConfigError, match="seed"):
        BenchConfig(agents=("dob",), seed=-1)
