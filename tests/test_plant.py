"""The pendulum of (25), its nominal model (30) and its uncertainty weight (31)."""

import dataclasses
import math

import numpy as np
import pytest

from dob_env.errors import AssumptionError, ConfigError, NonFiniteError
from dob_env.model.plant import PendulumParams, check_detectable, nominal_realization

PAPER = PendulumParams()


def _random_params(rng) -> PendulumParams:
    return PendulumParams(
        m=rng.uniform(0.05, 2.0),
        l=rng.uniform(0.1, 2.0),
        b=rng.uniform(0.0, 0.1),
        k=rng.uniform(0.0, 1.0),
        g=rng.uniform(1.0, 20.0),
        K_N=rng.uniform(0.2, 2.0),
        K_N_nominal=rng.uniform(0.2, 2.0),
        r_K=rng.uniform(0.0, 1.0),
    )


def test_paper_parameters_are_the_defaults():
    assert (PAPER.m, PAPER.l, PAPER.b, PAPER.k, PAPER.g) == (0.25, 0.5, 0.001, 0.1, 9.81)
    assert (PAPER.K_N_nominal, PAPER.r_K) == (1.0, 0.75)
    assert PAPER.J == pytest.approx(0.25 * 0.5**2, rel=1e-15)
    assert PAPER.mgl == pytest.approx(0.25 * 9.81 * 0.5, rel=1e-15)


def test_dynamics_match_eq_25_at_random_points():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = _random_params(rng)
        th, om, tau, td = rng.normal(scale=3.0, size=(4, 50))
        # m l^2 thdd + b thd + k th = m g l sin(th) + T_in + T_dist
        expected = (p.m * p.g * p.l * np.sin(th) + tau + td - p.b * om - p.k * th) / (p.m * p.l**2)
        np.testing.assert_allclose(p.dynamics(th, om, tau, td), expected, rtol=1e-13, atol=1e-13)
        # scalars work and t_dist defaults to zero
        assert p.dynamics(th[0], om[0], tau[0]) == pytest.approx(
            (p.m * p.g * p.l * math.sin(th[0]) + tau[0] - p.b * om[0] - p.k * th[0])
            / (p.m * p.l**2),
            rel=1e-13,
        )


def test_dynamics_broadcast_over_a_batch():
    th = np.linspace(-1, 1, 7)[:, None]
    om = np.linspace(-2, 2, 3)[None, :]
    out = PAPER.dynamics(th, om, 0.1)
    assert out.shape == (7, 3)
    assert out[3, 1] == pytest.approx(0.1 / PAPER.J)  # theta = omega = 0


def test_nominal_dc_gain_is_kbar_over_k():
    rng = np.random.default_rng(1)
    for _ in range(10):
        p = dataclasses.replace(_random_params(rng), k=rng.uniform(0.05, 1.0))
        assert p.nominal_tf()(0.0).real == pytest.approx(p.K_N_nominal / p.k, rel=1e-12)
        assert nominal_realization(p)(0.0).real == pytest.approx(p.K_N_nominal / p.k, rel=1e-12)
    assert PAPER.nominal_tf()(0.0).real == pytest.approx(10.0, rel=1e-12)


def test_tf2ss_realization_has_c_equal_to_kbar_over_j():
    sys = nominal_realization(PAPER)
    J = 0.25 * 0.5**2
    np.testing.assert_allclose(sys.A, [[-0.001 / J, -0.1 / J], [1.0, 0.0]], rtol=1e-14)
    np.testing.assert_array_equal(sys.B, [[1.0], [0.0]])
    np.testing.assert_allclose(sys.C, [[0.0, 1.0 / J]], rtol=1e-14)  # K_N_nominal = 1
    np.testing.assert_array_equal(sys.D, [[0.0]])
    p = PendulumParams(K_N_nominal=0.8)
    np.testing.assert_allclose(nominal_realization(p).C, [[0.0, 0.8 / J]], rtol=1e-14)


def test_tf2ss_realization_reproduces_pn_on_a_frequency_grid():
    rng = np.random.default_rng(2)
    w = np.geomspace(1e-3, 1e4, 400)
    s = 1j * w
    for p in [PAPER, *(_random_params(rng) for _ in range(5))]:
        expected = p.K_N_nominal / (p.J * s**2 + p.b * s + p.k)
        got = nominal_realization(p)(s)
        np.testing.assert_allclose(np.ravel(got), expected, rtol=1e-10)
        np.testing.assert_allclose(np.ravel(p.nominal_tf()(s)), expected, rtol=1e-10)
        true = p.K_N / (p.J * s**2 + p.b * s + p.k)
        np.testing.assert_allclose(np.ravel(p.true_tf()(s)), true, rtol=1e-10)


def test_uncertainty_weight_is_the_worst_relative_error_over_the_slope_range():
    w = np.geomspace(1e-2, 1e3, 60)
    s = 1j * w
    for p in [PAPER, PendulumParams(K_N_nominal=1.6, r_K=0.4)]:
        Pn = p.K_N_nominal / (p.J * s**2 + p.b * s + p.k)
        worst = 0.0
        for delta in np.linspace(-1.0, 1.0, 41):
            K_N = p.K_N_nominal + p.r_K * delta
            P = K_N / (p.J * s**2 + p.b * s + p.k)
            worst = max(worst, float(np.max(np.abs(P - Pn) / np.abs(Pn))))
        assert p.uncertainty_weight() == pytest.approx(worst, rel=1e-12)
    assert PAPER.uncertainty_weight() == pytest.approx(0.75, rel=1e-15)


@pytest.mark.parametrize("name", ["m", "l", "g", "K_N", "K_N_nominal"])
@pytest.mark.parametrize("value", [0.0, -0.1])
def test_non_positive_physical_parameters_are_rejected_naming_the_field(name, value):
    with pytest.raises(ConfigError, match=rf"^plant\.{name}: must be > 0"):
        PendulumParams(**{name: value})


@pytest.mark.parametrize("name", ["b", "k", "r_K"])
def test_negative_friction_stiffness_or_radius_is_rejected_naming_the_field(name):
    assert getattr(PendulumParams(**{name: 0.0}), name) == 0.0
    with pytest.raises(ConfigError, match=rf"^plant\.{name}: must be >= 0"):
        PendulumParams(**{name: -1e-9})


@pytest.mark.parametrize("name", ["m", "l", "b", "k", "g", "K_N", "K_N_nominal", "r_K"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_parameters_are_rejected_naming_the_field(name, value):
    with pytest.raises(NonFiniteError, match=rf"^plant\.{name}: must be finite"):
        PendulumParams(**{name: value})


@pytest.mark.parametrize("value", ["heavy", True, None, [0.25]])
def test_non_numeric_parameters_are_rejected_naming_the_field(value):
    with pytest.raises(ConfigError, match=r"^plant\.m: expected a real number"):
        PendulumParams(m=value)


def test_parameters_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PAPER.m = 1.0  # type: ignore[misc]


def test_check_detectable_finds_an_unobservable_unstable_mode():
    A = np.diag([1.0, -1.0])
    check_detectable("(A2)", A, np.array([[1.0, 0.0]]))  # the hidden mode is stable
    with pytest.raises(AssumptionError, match=r"^\(A2\): mode at 1 is not detectable"):
        check_detectable("(A2)", A, np.array([[0.0, 1.0]]))
    # an unobservable mode on the imaginary axis is not detectable either
    with pytest.raises(AssumptionError, match=r"^\(A2\)"):
        check_detectable("(A2)", np.zeros((2, 2)), np.array([[1.0, 0.0]]))
