"""The ``nonsmooth`` method: exact peak gradients, the non-smooth BFGS, feasibility, bad input."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from dob_env.analysis.freqresp import system_response
from dob_env.analysis.hinf import peak_gain
from dob_env.errors import ConfigError
from dob_env.model.disturbance import ExoSystem, ResonantMode
from dob_env.model.plant import PendulumParams
from dob_env.synthesis.nonsmooth import (
    NonsmoothModel,
    gradient_sampling,
    min_norm_element,
    nonsmooth_bfgs,
    refine_nonsmooth,
    solve_nonsmooth,
)
from dob_env.synthesis.problem import SynthesisProblem, evaluate_gain, initial_gain, loop_model
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning
from dob_env.units import TWO_PI

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

R_IMPL = TWO_PI * 40.0
BOUNDED = SynthesisProblem(max_pole_magnitude=R_IMPL)
MODEL = NonsmoothModel(BOUNDED)
FAST = {"starts": 1, "max_evaluations": 300, "sampling_iterations": 2, "restarts": 1}


def _points(seed, k):
    rng = np.random.default_rng(seed)
    return [MODEL.param.random(rng) for _ in range(k)]


# ------------------------------------------------------------- exact values and gradients


@pytest.mark.parametrize("x", _points(4, 3), ids=["p0", "p1", "p2"])
def test_values_are_the_exact_norms_of_the_gain(x):
    pt = MODEL.evaluate(x)
    loop = MODEL.loop
    lo, hi = BOUNDED.band_hz
    assert pt.band == pytest.approx(peak_gain(loop.Wp_S(pt.L), (TWO_PI * lo, TWO_PI * hi)).value)
    assert pt.wu_t == pytest.approx(loop.Wu * peak_gain(loop.T(pt.L)).value)
    # and agree with an independent dense grid (a grid can only under-estimate a peak)
    w = np.geomspace(1e-2, 1e5, 100_000)
    grid = loop.Wu * np.max(np.abs(system_response(loop.T(pt.L), w)))
    assert grid <= pt.wu_t * (1 + 1e-9) and grid == pytest.approx(pt.wu_t, rel=1e-4)


@pytest.mark.parametrize("x", _points(4, 3), ids=["p0", "p1", "p2"])
def test_gradient_at_the_peak_matches_finite_differences_of_the_exact_norm(x):
    # Where the peak is unique the max over frequency is differentiable (Danskin): the
    # derivative of |G(j w*)| at the peak frequency must match central differences of the
    # exact norm (Hamiltonian peaks recomputed at each perturbed point).
    pt = MODEL.evaluate(x)
    rng = np.random.default_rng(1)
    d = rng.standard_normal(x.size)
    d /= np.linalg.norm(d)
    h = 1e-5
    plus, minus = MODEL.evaluate(x + h * d), MODEL.evaluate(x - h * d)
    pairs = [
        (pt.grad_band, math.log(plus.band), math.log(minus.band)),
        (pt.constraint_grads[0], math.log(plus.wu_t), math.log(minus.wu_t)),
        (pt.constraint_grads[1], math.log(plus.wp_s), math.log(minus.wp_s)),
    ]
    for grad, fp, fm in pairs:
        fd = (fp - fm) / (2 * h)
        assert float(grad @ d) == pytest.approx(fd, rel=1e-4, abs=1e-7)


def test_disk_constraint_gradients_match_finite_differences():
    x = _points(9, 1)[0]
    pt = MODEL.evaluate(x)
    h = 1e-6
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        fd = (MODEL.evaluate(x + e).constraints - MODEL.evaluate(x - e).constraints) / (2 * h)
        np.testing.assert_allclose(pt.constraint_grads[2:, i], fd[2:], rtol=1e-5, atol=1e-8)


def test_gradient_is_zero_where_the_response_cannot_depend_on_the_gain():
    # Q(0) = 1 (Theorem 1) and Q(inf) = 0 (strictly proper): no gain moves |1-Q| there.
    dps, dut = MODEL.peak_gradients(_points(2, 1)[0], [0.0, math.inf])
    assert not np.any(dps) and not np.any(dut)


def test_points_outside_the_coordinates_are_not_evaluated():
    x = _points(3, 1)[0]
    assert MODEL.evaluate(-np.abs(x) - 1.0) is None
    assert MODEL.penalized(10.0)(np.full(x.size, 100.0))[0] == math.inf


# ---------------------------------------------------------------------- the algorithms


def test_min_norm_element_of_a_segment_matches_the_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(5):
        g1, g2 = rng.standard_normal(3), rng.standard_normal(3)
        t = np.clip((g2 - g1) @ g2 / ((g2 - g1) @ (g2 - g1)), 0.0, 1.0)
        g, lam = min_norm_element(np.array([g1, g2]))
        np.testing.assert_allclose(g, t * g1 + (1 - t) * g2, atol=1e-7)
        assert lam.sum() == pytest.approx(1.0) and np.all(lam >= 0)


def test_min_norm_element_is_zero_when_the_hull_contains_the_origin():
    G = np.array([[1.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]])
    g, _ = min_norm_element(G)
    assert np.linalg.norm(g) < 1e-6


def _nonsmooth_test_function(y):
    # f = 8|y0| + y1^2 + |y2 - 1|: minimizer (0, 0, 1), kinks at the solution in y0, y2.
    f = 8 * abs(y[0]) + y[1] ** 2 + abs(y[2] - 1.0)
    g = np.array([8 * np.sign(y[0]), 2 * y[1], np.sign(y[2] - 1.0)])
    return f, g


def test_bfgs_with_weak_wolfe_finds_the_minimizer_of_a_nonsmooth_function():
    run = nonsmooth_bfgs(_nonsmooth_test_function, [0.9, -1.3, 3.0], max_iter=500, tol=1e-8)
    np.testing.assert_allclose(run.y, [0.0, 0.0, 1.0], atol=1e-5)
    assert run.f < 1e-4


def test_gradient_sampling_certifies_the_minimizer_and_never_increases_the_value():
    run = nonsmooth_bfgs(_nonsmooth_test_function, [0.9, -1.3, 3.0], max_iter=500)
    f0 = run.f
    run = gradient_sampling(
        _nonsmooth_test_function,
        run,
        np.random.default_rng(0),
        iterations=30,
        radius=1e-2,
        min_radius=1e-8,
        tol=1e-6,
    )
    assert run.f <= f0
    assert run.stationarity <= 1e-6  # 0 is in the hull of the sampled gradients


# ------------------------------------------------------------------------- the method


@pytest.fixture(scope="module")
def bounded_result():
    return solve_nonsmooth(BOUNDED, **FAST)


def test_nonsmooth_decreases_the_objective_from_l0_and_is_feasible_by_exact_norms(
    bounded_result,
):
    res = bounded_result
    assert isinstance(res, SynthesisResult) and res.method == "nonsmooth"
    l0 = evaluate_gain(BOUNDED, initial_gain(BOUNDED))
    assert not l0.feasible  # the start violates (24b) and (24c): phase I is exercised
    assert res.success and res.feasible
    assert res.objective < l0.band_objective / 5
    # Independently of make_result: the exact norms of the returned L.
    m = evaluate_gain(BOUNDED, res.L)
    assert m.wu_t < 1.0 and m.wp_s <= BOUNDED.gamma and m.max_re_eig <= -BOUNDED.sigma_s
    assert m.max_abs_eig <= R_IMPL * (1 + 1e-9)
    assert m.band_objective == res.objective


def test_history_records_the_exact_values_along_the_path(bounded_result):
    h = bounded_result.history
    assert len(h["objective"]) == len(h["wu_t"]) == len(h["phase"]) > 10
    assert {"restore", "bfgs"} <= set(h["phase"])
    feasible = [o for o, t in zip(h["objective"], h["wu_t"], strict=True) if t < 0.999]
    assert min(feasible) <= bounded_result.objective * (1 + 1e-12)


def test_dispatch_by_name_gives_the_same_design():
    opts = {"starts": 2, "screen_evaluations": 30, "max_evaluations": 60, "sampling_iterations": 0}
    a = synthesize(BOUNDED, "nonsmooth", **opts)
    b = solve_nonsmooth(BOUNDED, **opts)
    np.testing.assert_array_equal(a.L, b.L)


def test_refine_from_a_feasible_gain_is_never_worse_than_it(bounded_result):
    res = refine_nonsmooth(BOUNDED, bounded_result.L, max_evaluations=80, sampling_iterations=0)
    assert res.feasible
    assert res.objective <= bounded_result.objective * (1 + 1e-9)


def test_no_feasible_point_is_reported_with_the_reason():
    # 3 Hz vibration, 5 Hz weight and |lambda| <= 2 pi 40: no start reaches ||Wu T|| < 1.
    problem = dataclasses.replace(
        BOUNDED,
        exo=ExoSystem(
            integrator_order=1,
            integrator_amplitude=100.0,
            modes=(ResonantMode(omega=TWO_PI * 3.0, zeta=0.002, amplitude=500.0),),
        ),
    )
    with pytest.warns(SynthesisWarning, match="NOT feasible"):
        res = synthesize(
            problem,
            "nonsmooth",
            starts=2,
            screen_evaluations=60,
            max_evaluations=100,
            sampling_iterations=0,
        )
    assert not res.feasible and not res.success
    assert "no feasible point found" in res.message and "(24b)" in res.message


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"gamma": 0.3}, "gamma"),
        ({"plant": PendulumParams(r_K=1.2)}, "plant.r_K"),
    ],
)
def test_provably_infeasible_problems_are_errors_naming_the_cause(change, field):
    # gamma < |Wp(j inf)| = 0.5, or Wu = r_K/K_N >= 1: no gain can satisfy (24b)/(24c).
    with pytest.raises(ConfigError) as info:
        synthesize(dataclasses.replace(BOUNDED, **change), "nonsmooth")
    assert info.value.field == field and "infeasible" in str(info.value)


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"no_such": 1}, "nonsmooth.no_such"),
        ({"starts": 0}, "nonsmooth.starts"),
        ({"penalty_growth": 1.0}, "penalty_growth"),
        ({"tol": -1.0}, "tol"),
    ],
)
def test_bad_options_raise_an_error_naming_the_option(options, field):
    with pytest.raises(ConfigError) as info:
        solve_nonsmooth(BOUNDED, **options)
    assert info.value.field == field


def test_bad_start_gain_is_an_error_naming_x0():
    with pytest.raises(ConfigError) as info:
        solve_nonsmooth(BOUNDED, x0=[1.0, 2.0])
    assert info.value.field == "x0"


def test_model_uses_the_loop_of_the_problem():
    assert MODEL.loop.Wu == loop_model(BOUNDED).Wu
    assert MODEL.param.radius == pytest.approx(R_IMPL * (1 - BOUNDED.solver.pole_margin))


# ----------------------------------------------------------------- slow: quality evidence


@pytest.mark.slow
def test_default_multistart_finds_a_design_where_the_l0_start_stalls():
    from dob_env.synthesis.problem import load_problem

    problem = load_problem(str(ROOT / "configs/synthesis/other_3hz.yaml"))
    with pytest.warns(SynthesisWarning):
        from_l0 = synthesize(problem, "nonsmooth", starts=1)
    assert not from_l0.feasible and "phase I stalled" in from_l0.message
    res = synthesize(problem, "nonsmooth")
    assert res.success
    nlp = synthesize(problem, "nlp")  # 40 starts
    assert res.objective <= 1.05 * nlp.objective


@pytest.mark.slow
def test_default_multistart_reaches_the_committed_implementable_design_within_5_percent():
    from dob_env.designs import load_design

    res = synthesize(BOUNDED, "nonsmooth")
    committed = evaluate_gain(BOUNDED, load_design("nlp_implementable")).band_objective
    assert res.success and res.objective <= 1.05 * committed
