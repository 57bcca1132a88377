"""S and T of (11), W_p of (37), and the Table 1 metrics against independent evaluations."""

import dataclasses
import math

import control as ct
import numpy as np
import pytest

from dob_env.analysis.loop import LoopModel, PerformanceWeight, cutoff_frequency
from dob_env.designs import load_design
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.controller import OuterController, paper_lead_compensator
from dob_env.model.disturbance import paper_exo_system
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams
from dob_env.units import TWO_PI

PLANT = PendulumParams()
AUG = AugmentedSystem(PLANT, paper_exo_system())
LOOP = LoopModel(AUG, paper_lead_compensator(), PerformanceWeight())
L0 = AUG.place([-8.0, -12.0, -18.0, -24.0, -34.0])
L_PAPER = load_design("paper")
OMEGA_W, ZETA = 5.0 * TWO_PI, 0.002


# ---- independent frequency responses, from the paper's formulas ---------------------------


def _pn(s, p=PLANT):
    return p.K_N_nominal / (p.m * p.l**2 * s**2 + p.b * s + p.k)


def _k(s):
    return 5.0 * (2.5 * s + 1.0) / (0.25 * s + 1.0)  # (33)


def _wp(s):  # (37)
    return (
        0.5
        * (s + 2 * TWO_PI)
        / (s + 0.5)
        * (s**2 + 2 * 0.8 * ZETA * OMEGA_W * s + OMEGA_W**2)
        / (s**2 + 2 * 1.5 * ZETA * OMEGA_W * s + OMEGA_W**2)
    )


def _q(s, L, p=PLANT):
    """Q = G1 of (20) from (16b) built by hand in the tf2ss coordinates."""
    J = p.m * p.l**2
    exo = paper_exo_system()
    A = np.zeros((5, 5))
    A[:2, :2] = [[-p.b / J, -p.k / J], [1.0, 0.0]]
    A[0, 2:] = exo.C  # B_p C_w with B_p = e1
    A[2:, 2:] = exo.A
    C = np.array([0.0, p.K_N_nominal / J, 0.0, 0.0, 0.0])
    Acl = A - np.outer(L, C)
    B = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    Cw = np.concatenate([[0.0, 0.0], exo.C.ravel()])
    s = np.atleast_1d(s)
    x = np.linalg.solve(
        s[:, None, None] * np.eye(5) - Acl, np.broadcast_to(-B[:, None], (s.size, 5, 1))
    )
    return x[:, :, 0] @ Cw


def _resp(sys, w):
    return np.ravel(sys(1j * np.asarray(w)))


def _dense_max(f, w_peak_hint=(), lo=1e-3, hi=1e5, n=100_000):
    """Max of |f| on a log grid plus fine local grids around hinted frequencies."""
    w = [np.geomspace(lo, hi, n)]
    for c in w_peak_hint:
        if math.isfinite(c) and c > 0:
            w.append(np.linspace(c * (1 - 1e-3), c * (1 + 1e-3), 2001))
    w = np.concatenate(w)
    return float(np.max(np.abs(f(1j * w))))


W = np.geomspace(1e-2, 1e4, 250)


@pytest.mark.parametrize("L", [L0, L_PAPER], ids=["L0", "paper"])
def test_t_is_pnk_plus_q_over_1_plus_pnk_as_in_11(L):
    s = 1j * W
    q = _q(s, L)
    T_ref = (_pn(s) * _k(s) + q) / (1.0 + _pn(s) * _k(s))
    np.testing.assert_allclose(_resp(LOOP.T(L), W), T_ref, rtol=1e-8)


@pytest.mark.parametrize("L", [L0, L_PAPER], ids=["L0", "paper"])
def test_s_is_pn_times_1_minus_q_over_1_plus_pnk_as_in_11(L):
    s = 1j * W
    S_ref = _pn(s) * (1.0 - _q(s, L)) / (1.0 + _pn(s) * _k(s))
    np.testing.assert_allclose(_resp(LOOP.S(L), W), S_ref, rtol=1e-8)
    np.testing.assert_allclose(_resp(LOOP.one_minus_Q(L), W), 1.0 - _q(s, L), rtol=1e-9)
    np.testing.assert_allclose(_resp(LOOP.Q(L), W), _q(s, L), rtol=1e-9)


def test_s_plus_pn_over_1_plus_pnk_times_q_is_the_nominal_sensitivity_times_pn():
    # S + Pn Q/(1 + Pn K) = Pn/(1 + Pn K): the DOB only reshapes the disturbance path
    s = 1j * W
    lhs = _resp(LOOP.S(L_PAPER), W) + _pn(s) * _q(s, L_PAPER) / (1 + _pn(s) * _k(s))
    np.testing.assert_allclose(lhs, _pn(s) / (1 + _pn(s) * _k(s)), rtol=1e-8)
    # and T + (1 - Q)/(1 + Pn K) = 1
    rhs = _resp(LOOP.T(L_PAPER), W) + (1 - _q(s, L_PAPER)) / (1 + _pn(s) * _k(s))
    np.testing.assert_allclose(rhs, 1.0, rtol=1e-9)


def test_performance_weight_is_37_as_printed():
    s = 1j * W
    np.testing.assert_allclose(_resp(PerformanceWeight().tf(), W), _wp(s), rtol=1e-10)
    np.testing.assert_allclose(
        _resp(LOOP.Wp_S(L_PAPER), W), _wp(s) * (1 - _q(s, L_PAPER)), rtol=1e-8
    )
    assert LOOP.Wu == pytest.approx(0.75)


def test_performance_weight_has_a_notch_of_depth_0_8_over_1_5_at_omega_w():
    wp = PerformanceWeight()
    first = 0.5 * (1j * OMEGA_W + 2 * TWO_PI) / (1j * OMEGA_W + 0.5)
    ratio = abs(_resp(wp.tf(), [OMEGA_W])[0]) / abs(first)
    assert ratio == pytest.approx(0.8 / 1.5, rel=1e-9)
    no_mode = PerformanceWeight(omega=0.0)
    np.testing.assert_allclose(
        _resp(no_mode.tf(), W), 0.5 * (1j * W + 2 * TWO_PI) / (1j * W + 0.5), rtol=1e-12
    )


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"gain": 0.0}, ConfigError, r"^weight\.gain: must be > 0"),
        ({"pole": -1.0}, ConfigError, r"^weight\.pole: must be > 0"),
        ({"zeta": -0.1}, ConfigError, r"^weight\.zeta: must be >= 0"),
        ({"den_damping": 0.0}, ConfigError, r"^weight\.den_damping: W_p must be stable"),
        ({"omega": math.nan}, NonFiniteError, r"^weight\.omega: must be finite"),
    ],
)
def test_invalid_weights_are_rejected_naming_the_field(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        PerformanceWeight(**kwargs)


@pytest.mark.parametrize("L", [L0, L_PAPER], ids=["L0", "paper"])
def test_metrics_match_independent_dense_grid_evaluations(L):
    m = LOOP.metrics(L, gamma=2.0, sigma_s=8.0)
    q = lambda s: _q(s, L)  # noqa: E731
    # band objective (38): max over 2 pi [0.1, 8] rad/s of |Wp (1 - Q)|
    wb = np.linspace(TWO_PI * 0.1, TWO_PI * 8, 40_001)
    band_grid = float(np.max(np.abs(_wp(1j * wb) * (1 - q(1j * wb)))))
    assert m.band_objective >= band_grid * (1 - 1e-9)
    assert m.band_objective <= band_grid * (1 + 1e-6)
    assert 0.1 <= m.band_peak_hz <= 8.0
    assert abs(_wp(1j * TWO_PI * m.band_peak_hz) * (1 - q(1j * TWO_PI * m.band_peak_hz))[0]) == (
        pytest.approx(m.band_objective, rel=1e-9)
    )
    # full norms (24b), (24c) on a dense grid refined at the notch and at the band peak
    hints = (OMEGA_W, TWO_PI * m.band_peak_hz)
    wps_grid = _dense_max(lambda s: _wp(s) * (1 - q(s)), hints, n=20_000)
    assert m.wp_s >= wps_grid * (1 - 1e-9)
    assert m.wp_s <= wps_grid * (1 + 1e-5)
    T = lambda s: (_pn(s) * _k(s) + q(s)) / (1 + _pn(s) * _k(s))  # noqa: E731
    wut_grid = 0.75 * _dense_max(T, (OMEGA_W,), n=20_000)
    assert m.wu_t >= wut_grid * (1 - 1e-9)
    assert m.wu_t <= wut_grid * (1 + 1e-5)
    # and against SLICOT's AB13DD on the same systems
    assert m.wu_t == pytest.approx(0.75 * ct.norm(LOOP.T(L), "inf", tol=1e-10), rel=1e-7)
    assert m.wp_s == pytest.approx(ct.norm(LOOP.Wp_S(L), "inf", tol=1e-10), rel=1e-7)
    # (24d) and the observer bandwidth
    J = PLANT.J
    A = np.zeros((5, 5))
    A[:2, :2] = [[-PLANT.b / J, -PLANT.k / J], [1.0, 0.0]]
    A[0, 2:] = paper_exo_system().C
    A[2:, 2:] = paper_exo_system().A
    eig = np.linalg.eigvals(A - np.outer(L, [0.0, 1.0 / J, 0.0, 0.0, 0.0]))
    assert m.max_re_eig == pytest.approx(np.max(eig.real), rel=1e-9)
    assert m.max_abs_eig == pytest.approx(np.max(np.abs(eig)), rel=1e-9)
    assert m.stable
    assert m.q_dc == pytest.approx(1.0, abs=1e-9)  # Theorem 1


@pytest.mark.parametrize("L", [L0, L_PAPER], ids=["L0", "paper"])
def test_cutoff_is_where_q_crosses_minus_3_db_for_the_last_time(L):
    fc = LOOP.metrics(L).cutoff_hz
    assert abs(_q(1j * TWO_PI * fc, L)[0]) == pytest.approx(1 / math.sqrt(2), rel=1e-9)
    above = np.geomspace(fc * (1 + 1e-6), 1e4, 20_000)
    assert np.all(np.abs(_q(1j * TWO_PI * above, L)) < 1 / math.sqrt(2))
    below = np.geomspace(0.01, fc, 2000)
    assert np.max(np.abs(_q(1j * TWO_PI * below, L))) >= 1 / math.sqrt(2) * (1 - 1e-9)


def test_papers_gain_has_the_printed_decay_rate():
    # Table 1 prints max Re(lambda) = -8.4 for the fmincon L (an input here)
    assert round(LOOP.metrics(L_PAPER).max_re_eig, 1) == -8.4


def test_feasible_flag_requires_all_three_constraints():
    # a smaller uncertainty radius scales W_u T below 1, so each limit can be toggled
    plant = dataclasses.replace(PLANT, r_K=0.5)
    loop = LoopModel(
        AugmentedSystem(plant, paper_exo_system()), paper_lead_compensator(), LOOP.weight
    )
    m = loop.metrics(L_PAPER)
    assert m.wu_t == pytest.approx(LOOP.metrics(L_PAPER).wu_t * 0.5 / 0.75, rel=1e-9)
    assert m.wu_t < 1.0 and m.feasible  # only (24b) without limits
    for gamma, sigma_s in [(None, None), (2.0, 8.0), (None, 8.0), (2.0, None)]:
        expected = (
            m.wu_t < 1
            and (gamma is None or m.wp_s <= gamma)
            and (sigma_s is None or m.max_re_eig <= -sigma_s)
        )
        assert loop.metrics(L_PAPER, gamma=gamma, sigma_s=sigma_s).feasible == expected
    assert not loop.metrics(L_PAPER, gamma=0.5 * m.wp_s).feasible  # (24c) violated
    assert not loop.metrics(L_PAPER, sigma_s=-m.max_re_eig + 0.1).feasible  # (24d) violated
    assert loop.metrics(L_PAPER, gamma=m.wp_s, sigma_s=-m.max_re_eig).feasible  # boundaries
    assert not LOOP.metrics(L_PAPER, gamma=2.0, sigma_s=8.0).feasible  # r_K = 0.75: (24b) fails


def test_unstable_gain_has_infinite_norms_and_is_infeasible():
    L_bad = AUG.place([1.0, -12.0, -18.0, -24.0, -34.0])
    m = LOOP.metrics(L_bad, gamma=1e9, sigma_s=-1e9)
    assert math.isinf(m.wu_t) and math.isinf(m.wp_s)
    assert not m.stable and not m.feasible
    assert m.max_re_eig == pytest.approx(1.0, rel=1e-9)
    assert math.isnan(m.q_dc) and math.isnan(m.cutoff_hz)  # documented: undefined


def test_controller_that_does_not_stabilize_pn_gives_an_infinite_wu_t():
    # K = -1 leaves 1 + Pn K with a right-half-plane zero: T is unstable even though the
    # observer is, so its L-infinity peak is no H-infinity norm
    loop = LoopModel(AUG, OuterController(num=(-1.0,), den=(1.0,)), PerformanceWeight())
    assert np.max(np.linalg.eigvals(np.asarray(loop.S0.A)).real) > 0
    m = loop.metrics(L_PAPER, gamma=2.0, sigma_s=8.0)
    assert m.stable  # the observer error dynamics
    assert math.isinf(m.wu_t)
    assert not m.feasible


def test_metrics_reject_bad_bands_and_gains():
    with pytest.raises(ConfigError, match=r"^band_hz: expected low < high"):
        LOOP.metrics(L0, band_hz=(8.0, 0.1))
    with pytest.raises(ConfigError, match=r"^band_hz: must be >= 0"):
        LOOP.metrics(L0, band_hz=(-1.0, 8.0))
    with pytest.raises(ConfigError, match=r"^L: expected 5 entries"):
        LOOP.metrics(L0[:4])


def test_cutoff_frequency_closed_forms():
    a = 7.0
    assert cutoff_frequency(ct.tf([a], [1.0, a])) == pytest.approx(a, rel=1e-10)
    w = 30.0  # Butterworth: |Q| = 1/sqrt(2) at w
    assert cutoff_frequency(ct.tf([w * w], [1.0, math.sqrt(2) * w, w * w])) == pytest.approx(
        w, rel=1e-10
    )
    # a resonant low-pass crosses the level twice on the way up and down; the last counts
    z = 0.1
    reso = ct.tf([w * w], [1.0, 2 * z * w, w * w])
    r2 = np.roots([1.0, 4 * z**2 - 2, 1 - 2.0])  # |1/(1 - r^2 + 2j z r)|^2 = 1/2
    assert cutoff_frequency(reso) == pytest.approx(w * math.sqrt(np.max(r2.real)), rel=1e-10)


def test_cutoff_frequency_rejects_unstable_filters_and_unreachable_levels():
    with pytest.raises(ConfigError, match=r"^Q: cut-off frequency is defined for a stable Q"):
        cutoff_frequency(ct.tf([1.0], [1.0, -1.0]))
    with pytest.raises(ConfigError, match=r"^Q: \|Q\(jw\)\| never crosses"):
        cutoff_frequency(ct.tf([0.5], [1.0, 1.0]))


def test_cutoff_fallback_bracket_agrees_with_the_hamiltonian_crossing():
    from dob_env.analysis.loop import _bracketed_crossing

    aug = AugmentedSystem(PendulumParams(), paper_exo_system())
    Q = aug.Q([1561.3, 15.174, 121.18, 144.91, -163.2])
    exact = cutoff_frequency(Q)
    assert _bracketed_crossing(Q, 1 / np.sqrt(2)) == pytest.approx(exact, rel=1e-9)
