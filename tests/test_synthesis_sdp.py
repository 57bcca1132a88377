"""LMI synthesis (method ``sdp``): exact realization, BRL certificates, pole regions, errors."""

import dataclasses
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from dob_env.analysis.freqresp import system_response
from dob_env.analysis.hinf import hinf_norm
from dob_env.designs import load_design
from dob_env.errors import AssumptionError, ConfigError
from dob_env.model.controller import OuterController
from dob_env.synthesis.problem import evaluate_gain, load_problem, loop_model
from dob_env.synthesis.registry import synthesize
from dob_env.synthesis.result import SynthesisResult, SynthesisWarning
from dob_env.synthesis.sdp import (
    SDPOptions,
    analysis_certificate,
    check_stable_proper,
    loop_realizations,
    pole_certificate,
    solve_sdp,
    verify_brl,
)

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("cvxpy")

IMPL = load_problem(str(ROOT / "configs/synthesis/paper_implementable.yaml"))
LOOP = loop_model(IMPL)
AUG = LOOP.aug
REALS = loop_realizations(LOOP)
ROUNDS = 4


def _random_gain(rng):
    poles = [-rng.uniform(9, 300)]
    for _ in range(2):
        re, im = -rng.uniform(9, 200), rng.uniform(0, 300)
        poles += [complex(re, im), complex(re, -im)]
    return AUG.place(poles)


@pytest.fixture(scope="module")
def result():
    return solve_sdp(IMPL, iterations=ROUNDS)


@pytest.fixture(scope="module")
def pure():
    """The pure inner-approximation iteration (no line search)."""
    return solve_sdp(IMPL, iterations=ROUNDS, line_search=False, refine=0)


# ----------------------------------------------------------------- realization


def test_stacked_realization_matches_the_loop_model_for_random_gains():
    rng = np.random.default_rng(0)
    w = np.geomspace(1e-2, 1e5, 300)
    for _ in range(4):
        L = _random_gain(rng)
        ref_t = LOOP.Wu * system_response(LOOP.T(L), w)
        ref_s = system_response(LOOP.Wp_S(L), w)
        G = REALS["stacked"].system(L)
        fr = np.asarray(G(1j * w))  # (2, 1, len(w))
        np.testing.assert_allclose(fr[0, 0], ref_t, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(fr[1, 0], ref_s, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(system_response(REALS["wu_t"].system(L), w), ref_t, rtol=1e-8)
        np.testing.assert_allclose(system_response(REALS["wp_s"].system(L), w), ref_s, rtol=1e-8)


def test_gain_enters_only_the_observer_block_affinely():
    rng = np.random.default_rng(1)
    real = REALS["stacked"]
    L1, L2 = _random_gain(rng), _random_gain(rng)
    n = real.n_obs
    # affine: A(L1 + L2) = A(L1) + A(L2) - A(0)
    lhs = real.A(L1 + L2)
    np.testing.assert_allclose(lhs, real.A(L1) + real.A(L2) - real.A0, atol=1e-9)
    diff = real.A(L1) - real.A0
    assert np.all(diff[n:] == 0) and np.all(diff[:, n:] == 0)
    np.testing.assert_allclose(real.A(L1)[:n, :n], AUG.error_matrix(L1))


# ----------------------------------------------------------------- certificates


def test_verify_brl_matches_the_closed_form_of_a_first_order_system():
    # G = 1/(s + a): with P = p the BRL holds iff gamma >= (p^2 + 1)/(2 a p).
    a = 3.0
    A, B, C, D = (np.array([[v]]) for v in (-a, 1.0, 1.0, 0.0))
    for p in (1.0, 2.0, 0.3):
        assert verify_brl(A, B, C, D, np.array([[p]])) == pytest.approx(
            (p * p + 1) / (2 * a * p), rel=1e-8
        )
    assert verify_brl(A, B, C, D, np.array([[-1.0]])) == math.inf  # P not > 0
    assert verify_brl(-A, B, C, D, np.array([[1.0]])) == math.inf  # unstable A


def test_analysis_lmi_is_lossless_at_a_fixed_gain():
    rng = np.random.default_rng(5)
    gains = [load_design("paper"), load_design("nlp_implementable"), _random_gain(rng)]
    for L in gains:
        for key in ("wu_t", "wp_s", "stacked"):
            exact = hinf_norm(REALS[key].system(L)).value
            cert = analysis_certificate(REALS[key], L)
            assert cert.value >= exact * (1 - 1e-9)  # a certificate is an upper bound
            assert cert.value == pytest.approx(exact, rel=1e-4)


def test_pole_certificates_bound_the_true_eigenvalues():
    rng = np.random.default_rng(2)
    for _ in range(3):
        L = _random_gain(rng)
        lam = AUG.eigenvalues(L)
        decay, mag = -np.max(lam.real), np.max(np.abs(lam))
        shift = pole_certificate(AUG.error_matrix(L), "shift", 0.9 * decay)
        assert 0.9 * decay <= shift.value <= decay * (1 + 1e-9)
        disk = pole_certificate(AUG.error_matrix(L), "disk", 1.2 * mag)
        assert mag * (1 - 1e-9) <= disk.value <= 1.2 * mag


def test_pole_certificate_of_an_excluded_region_certifies_nothing():
    L = _random_gain(np.random.default_rng(3))
    decay = -np.max(AUG.eigenvalues(L).real)
    cert = pole_certificate(AUG.error_matrix(L), "shift", 1.5 * decay)
    assert cert.value < 1.5 * decay  # the LMI cannot hold: eigenvalues lie right of -sigma


# ----------------------------------------------------------------- the method


def test_result_is_a_synthesis_result_judged_by_the_exact_norms(result):
    assert isinstance(result, SynthesisResult) and result.method == "sdp"
    assert result.metrics == evaluate_gain(IMPL, result.L)
    assert result.iterations == len([p for p in result.history["phase"] if p != "one-shot"])


def test_one_shot_certificate_bounds_the_exact_stacked_norm(result):
    one = result.one_shot
    exact = hinf_norm(REALS["stacked"].system(one["L"])).value
    assert one["stacked_exact"] == pytest.approx(exact)
    assert one["gamma"] >= exact * (1 - 1e-9)
    assert one["lmi_gamma"] == pytest.approx(one["gamma"], rel=1e-5)


def test_one_shot_common_block_diagonal_lyapunov_matrix_is_conservative(result):
    # The structural restriction of [9] certifies far more than the exact norm, while a
    # full Lyapunov matrix for the same gain certifies the exact norm: the structure, not
    # the LMI, is the conservatism (measured ratio about 8 on this problem).
    one = result.one_shot
    full = analysis_certificate(REALS["stacked"], one["L"]).value
    assert full == pytest.approx(one["stacked_exact"], rel=1e-4)
    assert one["gamma"] > 2.0 * full


def test_certified_bounds_of_the_returned_gain_bound_its_exact_norms(result):
    c, m = result.certified, result.metrics
    assert c["wu_t"] >= m.wu_t * (1 - 1e-9)
    assert c["wp_s"] >= m.wp_s * (1 - 1e-9)
    assert result.lmi_objective >= max(m.wu_t, m.wp_s / IMPL.gamma) * (1 - 1e-9)


def test_pole_region_lmis_hold_on_every_iterate(result):
    assert result.certified["sigma"] >= IMPL.sigma_s
    assert result.metrics.max_re_eig <= -result.certified["sigma"] * (1 - 1e-9)
    assert result.metrics.max_abs_eig <= result.certified["radius"] * (1 + 1e-9)
    assert result.certified["radius"] <= IMPL.max_pole_magnitude
    one = result.one_shot
    assert one["sigma"] >= IMPL.sigma_s and one["metrics"].max_re_eig <= -IMPL.sigma_s


def test_pure_iteration_never_increases_the_certified_bound(pure):
    cert = np.array(pure.history["certified"][1:])  # the rounds after the one-shot SDP
    assert cert.size == ROUNDS
    assert np.all(np.diff(cert) <= 1e-6 * cert[:-1])
    assert cert[-1] < cert[0]  # and it does improve
    m = pure.metrics
    assert pure.lmi_objective >= max(m.wu_t, m.wp_s / IMPL.gamma) * (1 - 1e-9)


def test_line_search_improves_on_the_pure_iteration(result, pure):
    assert result.history["certified"][-1] < pure.history["certified"][-1]
    assert result.history["certified"][-1] < result.one_shot["stacked_exact"]


def test_sdp_is_deterministic(result):
    again = solve_sdp(IMPL, iterations=ROUNDS)
    np.testing.assert_array_equal(again.L, result.L)
    assert again.history["certified"] == result.history["certified"]


def test_stacked_objective_iterates_the_one_shot_objective():
    res = solve_sdp(IMPL, iterations=2, objective="stacked")
    cert = res.history["certified"]
    exact = hinf_norm(REALS["stacked"].system(res.L)).value
    assert cert[-1] <= cert[0] and res.certified["stacked"] >= exact * (1 - 1e-9)


def test_alternating_step_is_certified_too():
    res = solve_sdp(IMPL, iterations=2, step="alternate")
    assert res.certified["wu_t"] >= res.metrics.wu_t * (1 - 1e-9)
    assert res.metrics.max_re_eig <= -IMPL.sigma_s


def test_progress_bar_does_not_change_the_result(capsys):
    a = solve_sdp(IMPL, iterations=1, refine=0, progress=True)
    b = solve_sdp(IMPL, iterations=1, refine=0)
    np.testing.assert_array_equal(a.L, b.L)


def test_one_shot_only_returns_the_sdp_of_reference_9():
    res = solve_sdp(IMPL, iterations=0, refine=0)
    np.testing.assert_array_equal(res.L, res.one_shot["L"])
    assert res.iterations == 0


def test_dispatch_through_synthesize_warns_when_not_feasible():
    with pytest.warns(SynthesisWarning, match=r"sdp.*\(24b\)"):
        res = synthesize(IMPL, "sdp", iterations=0, refine=0)
    assert not res.success and "SDP of [9]" in res.message


def test_provably_infeasible_gamma_is_a_config_error():
    # |Wp(1 - Q)| -> 0.5 at high frequency, so gamma = 0.3 cannot be met by any gain.
    with pytest.raises(ConfigError, match="gamma: infeasible"):
        solve_sdp(dataclasses.replace(IMPL, gamma=0.3))


def test_design_not_found_is_reported_with_the_violated_constraints():
    problem = dataclasses.replace(IMPL, gamma=0.51)  # above the bound 0.5, out of reach
    res = solve_sdp(problem, iterations=1, refine=0)
    assert not res.success and not res.feasible
    assert "NOT feasible by the exact norms" in res.message and "(24c)" in res.message


# ----------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"no_such_option": 1}, "options.no_such_option"),
        ({"solver": "mosek"}, "options.solver"),
        ({"objective": "band"}, "options.objective"),
        ({"step": "newton"}, "options.step"),
        ({"iterations": -1}, "options.iterations"),
        ({"iterations": 2.5}, "options.iterations"),
        ({"tol": 0.0}, "options.tol"),
        ({"disk": False}, "options.disk"),
        ({"line_search": 1}, "options.line_search"),
    ],
)
def test_bad_options_name_the_option(options, field):
    with pytest.raises(ConfigError, match=field):
        SDPOptions.from_options(options)


def test_unstable_weight_is_rejected():
    with pytest.raises(ConfigError, match="weight: must be stable"):
        check_stable_proper("weight", ct.tf([1.0], [1.0, -0.5]))


def test_non_proper_weight_is_rejected():
    with pytest.raises(ConfigError, match="weight: must be proper"):
        check_stable_proper("weight", ct.tf([1.0, 2.0, 1.0], [1.0, 3.0]))


def test_empty_band_is_rejected():
    with pytest.raises(ConfigError, match=r"band_hz.*empty"):
        load_problem(str(ROOT / "configs/synthesis/paper.yaml"), ["band_hz=[8.0, 0.1]"])


def test_destabilizing_outer_controller_is_rejected():
    problem = dataclasses.replace(IMPL, controller=OuterController(num=(-5.0,), den=(1.0,)))
    with pytest.raises(ConfigError, match="controller"):
        solve_sdp(problem, iterations=0)
    with pytest.raises(AssumptionError, match="controller"):
        loop_realizations(loop_model(problem))


def test_non_problem_is_rejected():
    with pytest.raises(ConfigError, match="problem"):
        solve_sdp({"gamma": 2.0})


def test_pole_region_no_lmi_solver_can_certify_says_why():
    # sigma_s = 100 with |lambda| <= 100.05: five poles in a sliver; the one-shot SDP's
    # solution does not verify (or the LMIs are infeasible), and the result says so.
    problem = dataclasses.replace(IMPL, sigma_s=100.0, max_pole_magnitude=100.05)
    res = solve_sdp(problem, iterations=0, refine=0)
    assert not res.success and res.one_shot is None
    assert "SDP of [9] found no gain" in res.message and "|lambda| <= 100.05" in res.message
