"""The gain schedule of two-dof:im: its internal model knows the reference, its gains keep
(24b)-(24d), the sampled (24b) and a stable sampled loop over the K_N set and the delays."""

from __future__ import annotations

import numpy as np
import pytest

from dob_env.analysis.sampled import SampledLoop
from dob_env.designs import load_design
from dob_env.envs.residual_task import GainResolver
from dob_env.errors import ConfigError
from dob_env.model.observer import AugmentedSystem
from dob_env.sim.scenarios import load_scenario
from dob_env.synthesis.problem import corner_radii, evaluate_gain
from dob_env.synthesis.schedule import load_schedule, verify_schedule
from dob_env.synthesis.schedule_table import TABLE_TOLERANCE
from dob_env.units import TWO_PI

SCHEDULE = load_schedule("im_schedule")
#: grid points and points between them (interpolated gains)
CHECK_HZ = (0.25, 0.3, 0.7, 0.8125, 1.0, 1.23, 1.5, 1.93, 2.0)


def test_the_internal_model_holds_a_mode_at_the_reference_frequency():
    s = load_scenario("case2", ["reference.freq_hz=1.1"])
    scheduled, L = GainResolver("im_schedule").resolve(s)
    assert scheduled.exo.modes[-1].omega == pytest.approx(TWO_PI * 1.1)
    assert scheduled.exo.modes[-1].zeta == 0.0
    assert scheduled.exo.modes[:-1] == s.exo.modes  # the paper's modes are kept
    Q = scheduled.augmented_system().Q(L)
    # Theorem 1: Q(0) = 1; the reference mode: 1 - Q = 0 at its frequency
    assert abs(Q(0.0) - 1.0) < 1e-9
    assert abs(1.0 - Q(1j * TWO_PI * 1.1)) < 1e-7


@pytest.mark.parametrize("freq", CHECK_HZ)
def test_every_scheduled_gain_keeps_the_constraints(freq):
    problem = SCHEDULE.problem_for(freq)
    L = SCHEDULE.gain(freq)
    m = evaluate_gain(problem, L)
    assert m.wu_t < 1.0 and m.wu_t_sampled < 1.0  # (24b), continuous and sampled
    assert m.wp_s <= problem.gamma  # (24c)
    assert m.max_re_eig <= -problem.sigma_s  # (24d)
    assert m.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    assert max(corner_radii(problem, L)) < 1.0  # delays 0 and 3 at both ends of the set


def test_the_sampled_loop_is_stable_over_the_set_for_every_delay_at_a_midpoint():
    problem = SCHEDULE.problem_for(1.23)
    L = SCHEDULE.gain(1.23)
    spec = problem.sampled
    aug = AugmentedSystem(problem.plant, problem.exo)
    for delay in range(4):
        loop = SampledLoop(
            problem.plant,
            problem.controller,
            aug,
            L,
            spec.dt,
            delay_steps=delay,
            w_hat_lookahead=spec.w_hat_lookahead,
            observer_hold=spec.observer_hold,
        )
        lo, hi = loop.stable_slopes(high=3.0)
        assert lo < 0.25 and hi > 1.75, (delay, lo, hi)


def test_a_reference_without_a_line_gets_the_fallback_design():
    s = load_scenario(
        "case2", ["reference.amplitude=0", "reference.steps={times: [1.0], values: [0.3]}"]
    )
    scheduled, L = GainResolver("im_schedule").resolve(s)
    assert scheduled.exo.modes == s.exo.modes  # the paper's internal model
    np.testing.assert_array_equal(L, load_design(SCHEDULE.fallback))


def test_frequencies_outside_the_band_are_refused():
    with pytest.raises(ConfigError, match="outside the gain schedule"):
        SCHEDULE.gain(5.0)


@pytest.mark.slow
def test_dense_grid_verification_of_the_whole_schedule():
    rows = verify_schedule(
        SCHEDULE, np.round(np.arange(0.25, 2.0001, 0.01), 6), delays=(0, 1, 2, 3)
    )
    bad = [r["freq_hz"] for r in rows if not r["feasible"]]
    assert not bad
    # the gains verified are the table's (what the loops run), within its tolerance of exact
    assert max(r["table_error"] for r in rows) < TABLE_TOLERANCE
    for r in rows:
        for d in range(4):
            lo, hi = r[f"stable_K_N_delay{d}"]
            assert lo < 0.25 and hi > 1.75, (r["freq_hz"], d, lo, hi)
