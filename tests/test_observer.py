"""Extended Luenberger observer (16)-(20), its DOB filters Q = G1 and G2, and Theorem 1."""

import itertools
import math

import control as ct
import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
from dob_env.model.observer import REALIZATION, AugmentedSystem
from dob_env.model.plant import PendulumParams

PLANT = PendulumParams()
AUG = AugmentedSystem(PLANT, paper_exo_system())
PAPER_POLES = (-8.0, -12.0, -18.0, -24.0, -34.0)
W = np.geomspace(1e-2, 1e4, 300)


def _random_poles(rng, n: int) -> np.ndarray:
    """A random stable, conjugate-closed pole set of size n."""
    poles = []
    while len(poles) < n:
        if n - len(poles) >= 2 and rng.random() < 0.5:
            re, im = -rng.uniform(2.0, 60.0), rng.uniform(1.0, 60.0)
            poles += [complex(re, im), complex(re, -im)]
        else:
            poles.append(complex(-rng.uniform(2.0, 80.0), 0.0))
    return np.array(poles)


def _hand_built(plant: PendulumParams, exo: ExoSystem):
    """(16b) and (20) from the formulas, without AugmentedSystem."""
    J = plant.m * plant.l**2
    Ap = np.array([[-plant.b / J, -plant.k / J], [1.0, 0.0]])
    Bp = np.array([[1.0], [0.0]])
    Cp = np.array([[0.0, plant.K_N_nominal / J]])
    nw = exo.n
    A = np.block([[Ap, Bp @ exo.C], [np.zeros((nw, 2)), exo.A]])
    B = np.vstack([Bp, np.zeros((nw, 1))])
    C = np.hstack([Cp, np.zeros((1, nw))])
    Cw = np.hstack([np.zeros((1, 2)), exo.C])
    return A, B, C, Cw


def _freq(A, B, C, s):
    n = A.shape[0]
    return np.array([(C @ np.linalg.solve(si * np.eye(n) - A, B)).item() for si in s])


def test_augmented_matrices_are_16b_in_the_tf2ss_realization():
    A, B, C, Cw = _hand_built(PLANT, paper_exo_system())
    np.testing.assert_allclose(AUG.A, A, rtol=1e-14)
    np.testing.assert_array_equal(AUG.B, B)
    np.testing.assert_allclose(AUG.C, C, rtol=1e-14)
    np.testing.assert_array_equal(AUG.Cw, Cw)
    assert (AUG.n_p, AUG.n) == (2, 5)
    assert REALIZATION == "tf2ss"


def test_pole_placement_gives_the_papers_l0_to_the_printed_digits():
    # the realization check: L0 of §5 is only reproduced in the tf2ss coordinates
    L0 = AUG.place(PAPER_POLES)
    printed = [154.62, 5.99, 0.893, -4.648, -245.985]
    decimals = [2, 2, 3, 3, 3]
    for got, want, d in zip(L0, printed, decimals, strict=True):
        assert round(float(got), d) == want


def test_pole_placement_in_the_physical_realization_29_does_not_give_l0():
    # L depends on the coordinates: with the states (theta, theta') of (29), the same poles
    # need another gain, so matching the printed L0 pins the realization down to tf2ss.
    J, exo = PLANT.J, paper_exo_system()
    Ap = np.array([[0.0, 1.0], [-PLANT.k / J, -PLANT.b / J]])
    Bp = np.array([[0.0], [PLANT.K_N_nominal / J]])
    A = np.block([[Ap, Bp @ exo.C], [np.zeros((3, 2)), exo.A]])
    C = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
    L29 = np.ravel(ct.place(A.T, C.T, PAPER_POLES))
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(A - np.outer(L29, C)).real), sorted(PAPER_POLES)
    )
    assert not np.allclose(L29, AUG.place(PAPER_POLES), rtol=1e-2)


def test_placed_gain_puts_the_error_dynamics_eigenvalues_at_the_poles():
    rng = np.random.default_rng(0)
    for poles in [
        np.array(PAPER_POLES, dtype=complex),
        *(_random_poles(rng, 5) for _ in range(10)),
    ]:
        L = AUG.place(poles)
        assert L.shape == (5,) and L.dtype == float
        eig = np.linalg.eigvals(AUG.A - np.outer(L, AUG.C))
        np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(poles), rtol=1e-7)
        np.testing.assert_allclose(
            np.sort_complex(AUG.eigenvalues(L)), np.sort_complex(poles), rtol=1e-7
        )


def test_theorem_1_q_has_unit_dc_gain_and_q_over_pn_is_g2_for_random_stabilizing_gains():
    rng = np.random.default_rng(1)
    s = 1j * W
    Pn = PLANT.K_N_nominal / (PLANT.J * s**2 + PLANT.b * s + PLANT.k)
    for _ in range(20):
        L = AUG.place(_random_poles(rng, 5))
        Q, G2 = AUG.Q(L), AUG.G2(L)
        assert ct.evalfr(Q, 0.0).real == pytest.approx(1.0, abs=1e-9)
        assert abs(ct.evalfr(Q, 0.0).imag) < 1e-12
        q = np.ravel(Q(s))
        np.testing.assert_allclose(q / Pn, np.ravel(G2(s)), rtol=1e-7)


def test_theorem_1_holds_for_other_exo_systems():
    rng = np.random.default_rng(2)
    exo = ExoSystem(
        integrator_order=2,
        integrator_amplitude=3.0,
        modes=(ResonantMode(2.0, 0.05, 1.5), ResonantMode(9.0, 0.0, -2.0)),
    )
    plant = PendulumParams(m=0.4, l=0.7, b=0.02, k=0.3, K_N_nominal=1.4)
    aug = AugmentedSystem(plant, exo)
    assert aug.n == 8
    s = 1j * W
    Pn = plant.K_N_nominal / (plant.J * s**2 + plant.b * s + plant.k)
    for _ in range(5):
        poles = _random_poles(rng, 8) / 2.0
        L = aug.place(poles)
        assert ct.evalfr(aug.Q(L), 0.0).real == pytest.approx(1.0, abs=1e-7)
        np.testing.assert_allclose(np.ravel(aug.Q(L)(s)) / Pn, np.ravel(aug.G2(L)(s)), rtol=1e-6)


def test_q_and_g2_match_an_independent_evaluation_of_20():
    A, B, C, Cw = _hand_built(PLANT, paper_exo_system())
    s = 1j * W
    rng = np.random.default_rng(3)
    for L in [AUG.place(PAPER_POLES), load_design("paper"), AUG.place(_random_poles(rng, 5))]:
        Acl = A - np.outer(L, C)
        np.testing.assert_allclose(np.ravel(AUG.Q(L)(s)), _freq(Acl, -B, Cw, s), rtol=1e-9)
        np.testing.assert_allclose(
            np.ravel(AUG.G2(L)(s)), _freq(Acl, L.reshape(-1, 1), Cw, s), rtol=1e-9
        )


def test_observer_system_estimates_minus_q_v_plus_g2_y():
    L = load_design("paper")
    obs = AUG.observer_ss(L)
    assert (obs.ninputs, obs.noutputs) == (2, 1)
    s = 1j * W
    resp = obs(s)  # shape (1, 2, len(s))
    np.testing.assert_allclose(resp[0, 0], -np.ravel(AUG.Q(L)(s)), rtol=1e-12)
    np.testing.assert_allclose(resp[0, 1], np.ravel(AUG.G2(L)(s)), rtol=1e-12)


def test_q_has_at_least_the_plants_relative_degree():
    # (Q1): Q Pn^-1 must be proper, so C_w A^k B = 0 for k < 2 (Pn has relative degree 2)
    rng = np.random.default_rng(4)
    for _ in range(5):
        L = AUG.place(_random_poles(rng, 5))
        Q = AUG.Q(L)
        A, B, C = np.asarray(Q.A), np.asarray(Q.B), np.asarray(Q.C)
        markov = [(C @ np.linalg.matrix_power(A, k) @ B).item() for k in range(3)]
        scale = np.linalg.norm(C) * np.linalg.norm(B)
        assert abs(markov[0]) <= 1e-12 * scale
        assert abs(markov[1]) <= 1e-12 * scale * np.linalg.norm(A)
        assert np.all(np.isfinite(np.ravel(AUG.G2(L)(1j * 1e6))))  # G2 proper


def _q_coefficients(L) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients of Q(s, L) with a monic denominator; structurally zero terms dropped."""
    Q = ct.tf(AUG.Q(L))
    num, den = np.asarray(Q.num[0][0]), np.asarray(Q.den[0][0])
    num = num[np.abs(num) > 1e-12 * np.max(np.abs(num))]
    return num / den[0], den / den[0]


def _half_unit(printed: str) -> float:
    """Half a unit in the last printed digit of e.g. ``"1.353e6"``."""
    mantissa, _, exponent = printed.lstrip("-").partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 0.5 * 10.0 ** (int(exponent or 0) - decimals)


def test_papers_l_reproduces_q_of_39_to_the_printed_digits():
    printed_num = ["1.353e6", "-1.136e6", "1.914e8"]
    printed_den = ["1", "242.9", "2.6e4", "1.596e6", "2.353e7", "1.914e8"]
    L = load_design("paper")
    num, den = _q_coefficients(L)
    assert num.size == 3 and den.size == 6  # relative degree 3, fifth order
    # every coefficient agrees with (39) to better than 5e-4 (3-4 significant digits) ...
    np.testing.assert_allclose(num, [float(p) for p in printed_num], rtol=5e-4)
    np.testing.assert_allclose(den, [float(p) for p in printed_den], rtol=5e-4)
    # ... and, allowing for the rounding of the printed L (5 significant digits), every
    # printed digit is reached: each printed coefficient's rounding interval meets the range
    # the coefficient spans over the corners of L's rounding box.
    half_ulp_L = np.array(
        [_half_unit(x) for x in ("1561.3", "15.174", "121.18", "144.91", "163.2")]
    )
    corners = [
        _q_coefficients(L + np.array(sg) * half_ulp_L)
        for sg in itertools.product((-1, 1), repeat=5)
    ]
    for k, printed in ((0, printed_num), (1, printed_den)):
        values = np.array([c[k] for c in corners])
        for j, text in enumerate(printed):
            p, h = float(text), _half_unit(text)
            assert values[:, j].min() <= p + h and values[:, j].max() >= p - h, text


def test_wrong_gain_length_is_rejected_naming_l():
    with pytest.raises(ConfigError, match=r"^L: expected 5 entries \(tf2ss realization\), got 4"):
        AUG.Q([1.0, 2.0, 3.0, 4.0])
    with pytest.raises(ConfigError, match=r"^L: expected 5 entries"):
        AUG.error_matrix(np.ones((2, 3)))
    with pytest.raises(ConfigError, match=r"^design\.L: expected 5"):
        AUG.check_gain([1.0] * 6, field="design.L")
    with pytest.raises(NonFiniteError, match=r"^L: must be finite"):
        AUG.G2([1.0, 2.0, math.nan, 4.0, 5.0])


def test_place_rejects_a_wrong_number_of_poles_or_non_finite_poles():
    with pytest.raises(ConfigError, match=r"^poles: expected 5 poles, got 4"):
        AUG.place([-1.0, -2.0, -3.0, -4.0])
    with pytest.raises(NonFiniteError, match=r"^poles: must be finite"):
        AUG.place([-1.0, -2.0, -3.0, -4.0, -math.inf])
