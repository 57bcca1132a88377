"""Observer-gain synthesis (24)/(38): closed-form responses, gradients, the solver, its config."""

import dataclasses
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest
from scipy.optimize import OptimizeResult

from dob_env.analysis.freqresp import FrequencyGrid, ObserverPolynomialMap, system_response
from dob_env.analysis.loop import LoopModel
from dob_env.designs import load_design
from dob_env.errors import ConfigError, DobEnvError, NonFiniteError
from dob_env.model.disturbance import ExoSystem, ResonantMode
from dob_env.model.plant import PendulumParams
from dob_env.synthesis.problem import (
    SolverOptions,
    SynthesisProblem,
    evaluate_gain,
    initial_gain,
    load_problem,
    loop_model,
    sampled_spectral_radius,
)
from dob_env.synthesis.registry import METHODS, register_method, synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning, make_result
from dob_env.synthesis.toolkit import GridNLP, PoleParametrization, base_grid
from dob_env.units import TWO_PI

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

PROBLEM = SynthesisProblem()
LOOP = loop_model(PROBLEM)
AUG = LOOP.aug
PMAP = ObserverPolynomialMap(AUG)
R_IMPL = TWO_PI * 40.0
PAPER_L = load_design("paper")
PAPER_OBJECTIVE = LOOP.metrics(PAPER_L).band_objective  # ours, not the printed 0.36


def _quick(R=R_IMPL, starts=3, **solver):
    return SynthesisProblem(max_pole_magnitude=R, solver=SolverOptions(starts=starts, **solver))


def _nlp(problem):
    loop = loop_model(problem)
    pmap = ObserverPolynomialMap(loop.aug)
    opt = problem.solver
    param = PoleParametrization(
        loop.aug.n, problem.sigma_s * (1 + opt.pole_margin), problem.radius * (1 - opt.pole_margin)
    )
    return GridNLP(problem, loop, pmap, param, base_grid(problem, loop))


def _random_stable_gain(rng):
    poles = [-rng.uniform(9, 300)]
    for _ in range(2):
        re, im = -rng.uniform(9, 200), rng.uniform(0, 300)
        poles += [complex(re, im), complex(re, -im)]
    return PMAP.gain(np.real(np.poly(poles))), np.array(poles)


# ----------------------------------------------------------------- closed-form responses


def test_charpoly_formula_matches_eigenvalues_of_the_error_matrix():
    rng = np.random.default_rng(1)
    for L in (PAPER_L, initial_gain(PROBLEM), rng.normal(0, 100, 5)):
        ref = np.real(np.poly(AUG.eigenvalues(L)))
        np.testing.assert_allclose(PMAP.charpoly(L), ref, rtol=1e-8, atol=1e-8)


def test_gain_from_polynomial_inverts_charpoly_and_places_the_poles():
    rng = np.random.default_rng(2)
    for _ in range(5):
        L, poles = _random_stable_gain(rng)
        np.testing.assert_allclose(PMAP.gain(PMAP.charpoly(L)), L, rtol=1e-9)
        np.testing.assert_allclose(
            np.sort_complex(AUG.eigenvalues(L)), np.sort_complex(poles), rtol=1e-7
        )
    # The paper's L0 by pole placement (control.place) and by the polynomial map agree.
    L0 = initial_gain(PROBLEM)
    np.testing.assert_allclose(PMAP.gain(np.poly(PROBLEM.initial_poles)), L0, rtol=1e-9)


def test_one_minus_q_is_delta_w_r_over_delta_and_matches_state_space():
    rng = np.random.default_rng(3)
    w = np.geomspace(1e-2, 1e4, 200)
    s = 1j * w
    for _ in range(4):
        L, poles = _random_stable_gain(rng)
        r, _ = PMAP.split(PMAP.charpoly(L))
        F = np.polyval(PMAP.delta_w, s) * np.polyval(r, s) / np.prod(s[:, None] - poles, axis=1)
        ref = np.array([ct.evalfr(LOOP.one_minus_Q(L), si) for si in s]).ravel()
        np.testing.assert_allclose(F, ref, rtol=1e-8)
        # r(s) is det(sI - Ap + L1 Cp): its roots are the eigenvalues of Ap - L1 Cp.
        Ap, Cp = np.asarray(AUG.plant_ss.A), np.asarray(AUG.plant_ss.C)
        np.testing.assert_allclose(
            np.sort_complex(np.roots(r)),
            np.sort_complex(np.linalg.eigvals(Ap - np.outer(L[:2], Cp))),
            rtol=1e-8,
        )


def test_system_response_matches_evalfr():
    w = np.geomspace(0.1, 1e3, 30)
    for sys in (LOOP.S0, LOOP.Wp, LOOP.T(PAPER_L)):
        ref = np.array([ct.evalfr(sys, 1j * x) for x in w]).ravel()
        np.testing.assert_allclose(system_response(sys, w), ref, rtol=1e-9)


def test_plant_with_a_zero_is_rejected_by_the_polynomial_map():
    class _Fake:
        plant_ss = ct.ss(ct.tf([1.0, 5.0], [1.0, 3.0, 2.0]))
        exo = AUG.exo
        n_p = 2
        n = AUG.n

    with pytest.raises(ConfigError, match="plant"):
        ObserverPolynomialMap(_Fake())


def test_frequency_grid_rejects_nonpositive_frequencies():
    with pytest.raises(ConfigError, match="omega"):
        FrequencyGrid(LOOP, np.array([0.0, 1.0]))


# ----------------------------------------------------------------- parametrization, gradients


def test_parametrization_keeps_poles_in_the_decay_and_disk_region():
    param = PoleParametrization(5, 8.0, 300.0)
    rng = np.random.default_rng(4)
    lo, hi = np.array(param.bounds()).T
    for _ in range(200):
        x = rng.uniform(lo, hi)
        p = param.poles(x)
        assert np.all(p.real <= -8.0 + 1e-9)
        # The box alone does not bound |lambda| for quadratics; the disk constraints do.
        inside = np.all(param.disk(x)[0] >= 0)
        if inside:
            assert np.max(np.abs(p)) <= 300.0 * (1 + 1e-9)
        # poles from the factors are the roots of the coefficient vector
        np.testing.assert_allclose(
            np.sort_complex(np.roots(param.coefficients(x))), np.sort_complex(p), rtol=1e-6
        )


def test_disk_constraints_are_equivalent_to_the_pole_magnitude_bound():
    param = PoleParametrization(5, 8.0, 300.0)
    rng = np.random.default_rng(5)
    lo, hi = np.array(param.bounds()).T
    for _ in range(300):
        x = rng.uniform(lo, hi)
        a, b, _ = param.factors(x)
        for i in range(2):
            roots = np.roots([1.0, a[i], b[i]])
            g = param.disk(x)[0][2 * i : 2 * i + 2]
            assert (np.max(np.abs(roots)) <= 300.0) == bool(np.all(g >= 0))


def test_from_poles_round_trips_feasible_pole_sets():
    param = PoleParametrization(5, 8.0, 600.0)
    for poles in (
        [-20.0, -30 + 40j, -30 - 40j, -100 + 5j, -100 - 5j],
        [-9.0, -10.0, -50.0, -70.0, -500.0],
        [-300.0, -12 + 1j, -12 - 1j, -40.0, -45.0],
    ):
        x = param.from_poles(poles)
        np.testing.assert_allclose(
            np.sort_complex(param.poles(x)), np.sort_complex(np.array(poles)), rtol=1e-9
        )


def test_from_poles_projects_onto_the_decay_rate_boundary():
    param = PoleParametrization(5, 8.0, 600.0)
    x = param.from_poles(AUG.eigenvalues(initial_gain(PROBLEM)))  # has a pole at -8 exactly
    assert np.max(param.poles(x).real) <= -8.0 + 1e-12


def _fd_check(f, x, h=1e-6):
    """Central differences of a vector function, shape (len(f(x)), len(x))."""
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.array(cols).T


def test_coefficient_and_disk_jacobians_match_finite_differences():
    param = PoleParametrization(5, 8.0, 600.0)
    rng = np.random.default_rng(6)
    lo, hi = np.array(param.bounds()).T
    for _ in range(5):
        x = rng.uniform(lo + 0.1, np.minimum(hi, lo + 6.0))
        J = param.coefficient_jacobian(x)
        Jfd = _fd_check(param.coefficients, x)
        np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-7 * np.max(np.abs(Jfd)))
        np.testing.assert_allclose(
            param.disk(x)[1], _fd_check(lambda z: param.disk(z)[0], x), rtol=1e-5, atol=1e-9
        )


def test_response_gradients_match_finite_differences():
    nlp = _nlp(_quick(R=600.0))
    rng = np.random.default_rng(7)
    for _ in range(4):
        x = nlp.param.random(rng)
        _, dwps, wut, dwut = nlp.responses(x)
        fd_wps = _fd_check(lambda z: nlp.responses(z)[0], x, h=1e-5)
        fd_wut = _fd_check(lambda z: nlp.responses(z)[2], x, h=1e-5)
        np.testing.assert_allclose(dwps.T, fd_wps, rtol=1e-4, atol=1e-6)
        # Far above the loop bandwidth T = 1 - S0 (1 - Q) is tiny and its logarithm is
        # limited by cancellation, not by the gradient: compare where |Wu T| > 1e-3.
        keep = wut > math.log(1e-3)
        assert keep.sum() > 100
        np.testing.assert_allclose(dwut.T[keep], fd_wut[keep], rtol=1e-4, atol=1e-6)


def test_grid_objective_equals_the_exact_band_objective_at_the_same_gain():
    problem = _quick(R=600.0)
    nlp = _nlp(problem)
    rng = np.random.default_rng(8)
    xs = [nlp.param.from_poles(AUG.eigenvalues(initial_gain(problem)))]
    xs += [nlp.param.random(rng) for _ in range(3)]
    for x in xs:
        L = nlp.pmap.gain(nlp.param.coefficients(x))
        m = LOOP.metrics(L, problem.band_hz)
        grid = nlp.with_grid(nlp.grid.extended([TWO_PI * m.band_peak_hz]))
        obj, _, _ = grid.peaks(x)
        assert obj == pytest.approx(m.band_objective, rel=1e-8)
        # and no grid point exceeds the exact peak
        assert nlp.peaks(x)[0] <= m.band_objective * (1 + 1e-8)


# ----------------------------------------------------------------- solver


def test_quick_synthesis_is_feasible_by_exact_norms_and_beats_the_paper_gain():
    problem = _quick(R=R_IMPL, starts=3)
    res = synthesize(problem)
    assert isinstance(res, OptimizeResult) and isinstance(res, SynthesisResult)
    assert res.success and res.feasible and res.problem is problem
    m = res.metrics
    assert m.wu_t < 1.0 and m.wp_s <= problem.gamma and m.max_re_eig <= -problem.sigma_s
    assert m.max_abs_eig <= R_IMPL * (1 + 1e-9)
    assert m.band_objective < PAPER_OBJECTIVE
    np.testing.assert_array_equal(res.x, res.L)
    assert res.fun == res.objective == m.band_objective
    # An independent dense-grid check of the constraint the solver drives to its margin.
    w = np.geomspace(1e-2, 1e5, 100_000)
    assert LOOP.Wu * np.max(np.abs(system_response(LOOP.T(res.L), w))) < 1.0
    assert len(res.history["objective"]) == len(res.history["wu_t"]) >= res.iterations // 10
    assert res.history["phase"][-1] == "exact"
    assert res.seconds > 0 and res.iterations > 0


def test_fast_local_mode_from_l0_on_the_printed_problem_beats_the_paper_gain():
    problem = SynthesisProblem(solver=SolverOptions(starts=1))
    res = synthesize(problem)
    assert res.success
    assert res.metrics.band_objective < PAPER_OBJECTIVE / 20
    assert res.bound_active  # the printed problem runs into the numerical safeguard
    assert "safeguard" in res.message


def test_synthesis_is_deterministic_for_a_seed():
    a = synthesize(_quick(starts=3, seed=11))
    b = synthesize(_quick(starts=3, seed=11))
    np.testing.assert_array_equal(a.L, b.L)
    assert a.start_objectives == b.start_objectives


def test_infeasible_problem_warns_and_says_which_constraint_fails():
    # |Wp(1 - Q)| -> 0.5 at high frequency, so gamma = 0.3 cannot be met.
    problem = dataclasses.replace(_quick(starts=1), gamma=0.3)
    with pytest.warns(SynthesisWarning, match=r"\(24c\)"):
        res = synthesize(problem)
    assert not res.success and not res.feasible


def test_unknown_method_is_a_config_error():
    with pytest.raises(ConfigError, match="method"):
        synthesize(PROBLEM, method="no-such-method")


def test_registered_methods_share_the_dispatch_and_result_type():
    def dummy(problem, *, progress=False):
        return make_result(problem, initial_gain(problem), method="dummy", iterations=0, seconds=0)

    register_method("dummy", dummy)
    try:
        with pytest.warns(SynthesisWarning, match="dummy"):
            res = synthesize(PROBLEM, method="dummy")
    finally:
        METHODS.pop("dummy")
    assert isinstance(res, SynthesisResult) and res.method == "dummy"
    assert res.metrics == evaluate_gain(PROBLEM, initial_gain(PROBLEM))
    assert not res.feasible  # L0 violates (24b): ||Wu T|| = 1.75


def test_synthesize_rejects_a_non_problem():
    with pytest.raises(ConfigError, match="problem"):
        synthesize({"gamma": 2})


def test_loop_model_of_the_problem_is_the_paper_loop():
    loop = loop_model(PROBLEM)
    assert isinstance(loop, LoopModel)
    m = loop.metrics(PAPER_L)
    ref = LoopModel(AUG, PROBLEM.controller, PROBLEM.weight).metrics(PAPER_L)
    assert m == ref


# ----------------------------------------------------------------- sampled implementation


def _continuous_worst_re(problem, L):
    """max Re of the continuous closed loop (plant, K, observer) over the slope range."""
    loop = loop_model(problem)
    Pn, K, obs = loop.Pn, loop.K, loop.aug.observer_ss(L)
    worst = -math.inf
    pl = problem.plant
    for kn in np.linspace(pl.K_N_nominal - pl.r_K, pl.K_N_nominal + pl.r_K, 21):
        # v = -K y - w_hat ; w_hat = obs([v, y]) ; y = (kn/K̄N) Pn v, via python-control
        P = (kn / pl.K_N_nominal) * Pn
        sys = ct.interconnect(
            [
                ct.ss(P.A, P.B, P.C, P.D, inputs="v", outputs="y", name="P"),
                ct.ss(K.A, K.B, K.C, K.D, inputs="e", outputs="uk", name="K"),
                ct.ss(obs.A, obs.B, obs.C, obs.D, inputs=["v", "y"], outputs="wh", name="O"),
                ct.summing_junction(inputs=["-y"], output="e", name="neg"),
                ct.summing_junction(inputs=["uk", "-wh", "r"], output="v", name="sum"),
            ],
            inputs="r",
            outputs="y",
        )
        worst = max(worst, float(np.max(np.linalg.eigvals(sys.A).real)))
    return worst


def test_sampled_spectral_radius_tends_to_the_continuous_loop():
    dt = 1e-6
    for L in (PAPER_L, initial_gain(PROBLEM)):
        rho = sampled_spectral_radius(PROBLEM, L, dt)
        assert math.log(rho) / dt == pytest.approx(_continuous_worst_re(PROBLEM, L), abs=2e-3)


def test_separation_principle_holds_in_the_nominal_sampled_loop():
    # (19): at the nominal slope the closed-loop modes are those of A_cl and of A~ - L C~.
    problem = dataclasses.replace(PROBLEM, plant=dataclasses.replace(PROBLEM.plant, r_K=0.0))
    L = PAPER_L
    dt = 1e-6
    acl = ct.feedback(LOOP.Pn * LOOP.K, 1)
    expected = max(np.max(np.linalg.eigvals(acl.A).real), np.max(AUG.eigenvalues(L).real))
    rho = sampled_spectral_radius(problem, L, dt, points=2)
    assert math.log(rho) / dt == pytest.approx(expected, abs=1e-3)


def test_committed_implementable_design_is_stable_when_sampled_at_1khz():
    # The bound of paper_implementable.yaml is chosen so that this holds; the printed
    # problem's kHz design does not survive a 1 kHz ZOH implementation.
    assert sampled_spectral_radius(PROBLEM, load_design("nlp_implementable"), 1e-3) < 1.0
    assert sampled_spectral_radius(PROBLEM, load_design("nlp"), 1e-3) > 1.0


# ----------------------------------------------------------------- config


def _yaml(tmp_path, text):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    return p


def test_shipped_configs_load_and_differ_only_in_the_bound():
    a = load_problem(str(ROOT / "configs/synthesis/paper.yaml"))
    b = load_problem(str(ROOT / "configs/synthesis/paper_implementable.yaml"))
    assert a.max_pole_magnitude is None
    assert b.max_pole_magnitude == pytest.approx(R_IMPL)
    assert dataclasses.replace(b, max_pole_magnitude=None) == a
    assert (
        a.plant == PendulumParams()
        and a.exo == PROBLEM.exo
        and a == PROBLEM.__class__(solver=a.solver)
    )


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("band_hz=[8, 0.1]", "band_hz"),
        ("band_hz=[1, 1]", "band_hz"),
        ("band_hz=[-1, 1]", "band_hz"),
        ("gamma=0", "gamma"),
        ("gamma=-2", "gamma"),
        ("gamma=.nan", "gamma"),
        ("sigma_s=0", "sigma_s"),
        ("sigma_s=.inf", "sigma_s"),
        ("initial_poles=[-1, -2, -3]", "initial_poles"),
        ("initial_poles=[-1, -2, -3, -4, 5]", "initial_poles"),
        ("initial_poles=[-1, -1, -3, -4, -5]", "initial_poles"),
        ("max_pole_magnitude=4", "max_pole_magnitude"),
        ("max_pole_magnitude=-100", "max_pole_magnitude"),
        ("solver.starts=0", "solver.starts"),
        ("solver.seed=1.5", "solver.seed"),
        ("solver.wu_t_margin=0.7", "solver.wu_t_margin"),
        ("solver.wide_range_rad_s=[10, 1]", "solver.wide_range_rad_s"),
        ("solver.no_such=1", "solver.no_such"),
        ("no_such_key=1", "no_such_key"),
        ("plant.m=-1", "plant.m"),
        ("weight.pole=0", "weight.pole"),
    ],
)
def test_bad_config_values_raise_an_error_naming_the_field(override, field):
    with pytest.raises(DobEnvError) as info:
        load_problem(str(ROOT / "configs/synthesis/paper.yaml"), [override])
    assert info.value.field == field


def test_non_finite_yaml_value_is_rejected(tmp_path):
    with pytest.raises(NonFiniteError) as info:
        load_problem(_yaml(tmp_path, "gamma: .inf\n"))
    assert info.value.field == "gamma"


def test_minimal_yaml_gives_the_paper_problem(tmp_path):
    assert load_problem(_yaml(tmp_path, "gamma: 2.0\n")) == PROBLEM


def test_another_disturbance_frequency_gives_a_feasible_design():
    # Not tuned to the paper: a 3 Hz vibration, with the weight's notch moved with it.
    w3 = TWO_PI * 3.0
    problem = dataclasses.replace(
        _quick(R=TWO_PI * 100.0, starts=2),
        exo=ExoSystem(
            integrator_order=1,
            integrator_amplitude=100.0,
            modes=(ResonantMode(omega=w3, zeta=0.002, amplitude=500.0),),
        ),
        weight=dataclasses.replace(PROBLEM.weight, omega=w3),
    )
    res = synthesize(problem)
    assert res.success
    assert res.metrics.max_abs_eig <= TWO_PI * 100.0 * (1 + 1e-9)
    assert res.metrics.max_re_eig <= -problem.sigma_s and res.metrics.wu_t < 1.0


def test_infeasible_bound_reports_the_violation_instead_of_a_design():
    # With the 3 Hz vibration and the 5 Hz weight, |lambda| <= 2 pi 40 leaves no feasible
    # point that the solver can find: it must say so, not return a fake design.
    problem = dataclasses.replace(
        _quick(R=R_IMPL, starts=2),
        exo=ExoSystem(
            integrator_order=1,
            integrator_amplitude=100.0,
            modes=(ResonantMode(omega=TWO_PI * 3.0, zeta=0.002, amplitude=500.0),),
        ),
    )
    with pytest.warns(SynthesisWarning, match="NOT feasible"):
        res = synthesize(problem)
    assert not res.success and not res.feasible


# ----------------------------------------------------------------- slow: quality evidence


@pytest.mark.slow
def test_many_random_starts_reach_the_same_best_implementable_objective():
    res = synthesize(_quick(R=R_IMPL, starts=40, seed=3))
    best = np.array(res.start_objectives)
    assert res.success
    # a large share of the starts end within 0.1 % of the best value
    assert np.sum(best <= best[0] * 1.001) >= 10
    committed = evaluate_gain(res.problem, load_design("nlp_implementable")).band_objective
    assert res.objective == pytest.approx(committed, rel=1e-3)


@pytest.mark.slow
def test_default_configs_reproduce_the_committed_designs():
    for cfg, name in (
        (str(ROOT / "configs/synthesis/paper.yaml"), "nlp"),
        (str(ROOT / "configs/synthesis/paper_implementable.yaml"), "nlp_implementable"),
    ):
        res = synthesize(load_problem(cfg))
        np.testing.assert_allclose(res.L, load_design(name), rtol=1e-6)
