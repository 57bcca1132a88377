"""The sampled (24b) on the loop as it runs (``SampledLoop(gravity=True)``): the option
``sampled.wu_t_model`` that requires it, and the designs that keep it (``im_schedule_asrun``
and its fallback ``nlp_robust_sampled_asrun``), with every constraint of ``im_schedule``.

``im_schedule`` keeps the sampled (24b) on the design model (0.999) but peaks at 1.008 on
the loop as it runs, near 4 Hz, at every grid point: no small-gain proof there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dob_env.analysis.sampled import SampledLoop
from dob_env.designs import load_design
from dob_env.envs.residual_task import GainResolver
from dob_env.errors import ConfigError
from dob_env.model.observer import AugmentedSystem
from dob_env.sim.scenarios import load_scenario
from dob_env.synthesis.problem import (
    SampledConstraint,
    corner_radii,
    evaluate_gain,
    load_problem,
    sampled_loop,
)
from dob_env.synthesis.schedule import load_schedule, synthesize_schedule, verify_schedule
from dob_env.synthesis.schedule_table import TABLE_TOLERANCE

ASRUN = load_schedule("im_schedule_asrun")
SHIPPED = load_schedule("im_schedule")
#: grid points and points between them (interpolated gains)
CHECK_HZ = (0.5, 0.56, 0.75, 0.8125, 1.0, 1.23, 1.5, 1.93, 2.0)
#: a dense unit-circle grid [rad/sample], finest near the 4 Hz peak
THETA = np.unique(
    np.concatenate(
        [np.geomspace(1e-5, np.pi - 1e-6, 6000), np.linspace(0.02, 0.03, 2001)]  # 3.2-4.8 Hz
    )
)


def _as_run(problem, L) -> SampledLoop:
    """The loop as it runs, built here from the problem's pieces (not via the synthesis)."""
    spec = problem.sampled
    return SampledLoop(
        problem.plant,
        problem.controller,
        AugmentedSystem(problem.plant, problem.exo),
        L,
        spec.dt,
        w_hat_lookahead=spec.w_hat_lookahead,
        observer_hold=spec.observer_hold,
        gravity=True,
    )


@pytest.mark.parametrize("freq", CHECK_HZ)
def test_the_scheduled_gains_keep_24b_on_the_loop_as_it_runs(freq):
    problem = ASRUN.problem_for(freq)
    L = ASRUN.gain(freq)
    loop = _as_run(problem, L)
    grid = loop.wu_t_response(THETA)
    exact = loop.wu_t()
    assert exact.stable
    # the exact norm (AB13DD) is the peak of the dense grid, and below 1
    assert grid.max() <= exact.value * (1 + 1e-9)
    assert exact.value == pytest.approx(grid.max(), rel=1e-4)
    assert exact.value < 1.0
    # and it is what the synthesis reports
    assert evaluate_gain(problem, L).wu_t_sampled_as_run == pytest.approx(exact.value, rel=1e-9)


@pytest.mark.parametrize("freq", CHECK_HZ)
def test_the_scheduled_gains_keep_every_constraint_of_im_schedule(freq):
    problem = ASRUN.problem_for(freq)
    L = ASRUN.gain(freq)
    m = evaluate_gain(problem, L)
    assert m.wu_t < 1.0 and m.wu_t_sampled < 1.0  # (24b), continuous and sampled design model
    assert m.wp_s <= problem.gamma  # (24c)
    assert m.max_re_eig <= -problem.sigma_s  # (24d)
    assert m.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    assert max(corner_radii(problem, L)) < 1.0  # delays 0 and 3 at both ends of the set
    assert m.feasible


def test_the_shipped_schedule_breaks_24b_as_run_where_the_new_one_keeps_it():
    # the reason for the new design: the same frequency, the same measurement
    for sch, below in ((SHIPPED, False), (ASRUN, True)):
        problem = sch.problem_for(1.0)
        value = _as_run(problem, sch.gain(1.0)).wu_t().value
        assert (value < 1.0) is below, value


def test_the_loop_as_it_runs_is_stable_over_the_slope_set_for_every_delay():
    problem = ASRUN.problem_for(1.23)
    loop = _as_run(problem, ASRUN.gain(1.23))
    for delay in range(4):
        lo, hi = dataclasses.replace(loop, delay_steps=delay).stable_slopes(high=3.0)
        assert lo < 0.25 and hi > 1.75, (delay, lo, hi)


def test_the_fallback_keeps_24b_on_the_loop_as_it_runs():
    assert ASRUN.fallback == "nlp_robust_sampled_asrun"
    problem = load_problem("paper_robust_sampled_asrun")
    L = load_design("nlp_robust_sampled_asrun")
    m = evaluate_gain(problem, L)
    assert m.feasible and m.wu_t_sampled_as_run < 1.0 and m.wu_t_sampled < 1.0
    loop = _as_run(problem, L)
    assert loop.wu_t_response(THETA).max() < 1.0
    # a reference without a line gets it, with the paper's internal model
    s = load_scenario(
        "case2", ["reference.amplitude=0", "reference.steps={times: [1.0], values: [0.3]}"]
    )
    scheduled, L_run = GainResolver("im_schedule_asrun").resolve(s)
    assert scheduled.exo.modes == s.exo.modes
    np.testing.assert_array_equal(L_run, L)


def test_the_option_decides_which_sampled_loop_carries_24b():
    problem = SHIPPED.problem_for(0.75)  # wu_t_model: design
    L = SHIPPED.gain(0.75)
    assert problem.sampled.wu_t_model == "design"
    assert evaluate_gain(problem, L).feasible
    for model in ("as_run", "both"):
        p = dataclasses.replace(
            problem, sampled=dataclasses.replace(problem.sampled, wu_t_model=model)
        )
        m = evaluate_gain(p, L)
        assert not m.feasible and m.wu_t_sampled_as_run > 1.0


def test_an_unknown_wu_t_model_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"sampled\.wu_t_model.*'design', 'as_run', 'both'"):
        SampledConstraint(wu_t_model="gravity")
    with pytest.raises(ConfigError, match=r"sampled\.wu_t_model"):
        load_problem("reference_im_asrun", ["sampled.wu_t_model=true"])


def test_a_warm_started_schedule_repairs_a_point_and_keeps_one_that_holds():
    # one grid point of the shipped schedule, re-synthesized from its own gain alone
    problem = load_problem("reference_im_asrun")
    repaired = synthesize_schedule(problem, [0.75], warm_start=SHIPPED)
    assert repaired.metrics[0]["design"] == "repaired"
    p = repaired.problem_for(0.75)
    L = repaired.gain(0.75)
    assert _as_run(p, L).wu_t().value < 1.0 and evaluate_gain(p, L).feasible
    # under the shipped problem the shipped gain holds: kept, its coordinates verbatim
    kept = synthesize_schedule(SHIPPED.problem, [0.75], warm_start=SHIPPED)
    assert kept.metrics[0]["design"] == "kept"
    np.testing.assert_array_equal(kept.coords[0], SHIPPED.coordinates(0.75))


def test_a_warm_start_must_cover_the_grid():
    with pytest.raises(ConfigError, match=r"warm_start.*outside its band"):
        synthesize_schedule(load_problem("reference_im_asrun"), [0.3], warm_start=ASRUN)


def test_the_design_loop_is_the_synthesis_loop():
    # sampled_loop is the design model; the as-run loop differs from it only by gravity
    problem = ASRUN.problem_for(1.0)
    L = ASRUN.gain(1.0)
    design = sampled_loop(problem, L)
    assert design.gravity is False
    assert design.wu_t().value == pytest.approx(evaluate_gain(problem, L).wu_t_sampled, rel=1e-9)
    assert _as_run(problem, L).wu_t().value > design.wu_t().value  # the slope hits (32) too


@pytest.mark.slow
def test_dense_grid_verification_of_the_whole_schedule_as_run():
    rows = verify_schedule(ASRUN, np.round(np.arange(0.5, 2.0001, 0.01), 6), delays=(0, 1, 2, 3))
    assert not [r["freq_hz"] for r in rows if not r["feasible"]]
    # the gains verified are the table's (what the loops run), within its tolerance of exact
    assert max(r["table_error"] for r in rows) < TABLE_TOLERANCE
    assert max(r["wu_t_sampled_as_run"] for r in rows) < 1.0
    for r in rows:
        for d in range(4):
            lo, hi = r[f"stable_K_N_delay{d}"]
            assert lo < 0.25 and hi > 1.75, (r["freq_hz"], d, lo, hi)
