"""Outer controller K(s) of (33) and the control law (32) with its feedback linearization."""

import math

import numpy as np
import pytest

from dob_env.errors import ConfigError, NonFiniteError
from dob_env.model.controller import (
    OuterController,
    control_law,
    feedback_linearization,
    paper_lead_compensator,
)
from dob_env.model.plant import PendulumParams

W = np.geomspace(1e-3, 1e4, 300)


def test_default_is_the_lead_compensator_33():
    s = 1j * W
    expected = 5.0 * (2.5 * s + 1.0) / (0.25 * s + 1.0)
    for K in (OuterController(), paper_lead_compensator()):
        np.testing.assert_allclose(np.ravel(K.tf()(s)), expected, rtol=1e-12)
    assert paper_lead_compensator().tf()(0.0).real == pytest.approx(5.0)


def test_state_space_realization_has_the_transfer_functions_response():
    rng = np.random.default_rng(0)
    cases = [paper_lead_compensator(), OuterController(num=(3.0,), den=(1.0,))]
    for _ in range(10):
        n = int(rng.integers(1, 5))
        den = np.poly(-rng.uniform(0.1, 50.0, n))  # stable, monic
        num = rng.normal(size=int(rng.integers(1, n + 2)))
        cases.append(OuterController(num=tuple(num), den=tuple(den * rng.uniform(0.5, 2))))
    s = 1j * W
    for K in cases:
        expected = np.polyval(K.num, s) / np.polyval(K.den, s)
        np.testing.assert_allclose(np.ravel(K.ss()(s)), expected, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(np.ravel(K.tf()(s)), expected, rtol=1e-10, atol=1e-14)
        assert K.ss().nstates == len(K.den) - 1


def test_leading_zeros_are_trimmed_before_the_properness_check():
    K = OuterController(num=(0.0, 0.0, 2.0, 1.0), den=(0.0, 1.0, 3.0))
    assert K.num == (2.0, 1.0) and K.den == (1.0, 3.0)


@pytest.mark.parametrize(
    ("num", "den"),
    [((1.0, 0.0), (1.0,)), ((1.0, 2.0, 3.0), (1.0, 1.0)), ((1.0, 0.0, 0.0), (0.0, 2.0, 1.0))],
)
def test_non_proper_controller_is_rejected(num, den):
    with pytest.raises(ConfigError, match=r"^controller\.num: K\(s\) must be proper"):
        OuterController(num=num, den=den)


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"den": (0.0, 0.0)}, ConfigError, r"^controller\.den: denominator is identically zero"),
        ({"num": (1.0, math.nan)}, NonFiniteError, r"^controller\.num: must be finite"),
        ({"den": (math.inf, 1.0)}, NonFiniteError, r"^controller\.den: must be finite"),
        ({"num": ("a", 1.0)}, ConfigError, r"^controller\.num: expected a real number"),
    ],
)
def test_bad_coefficients_are_rejected_naming_the_field(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        OuterController(**kwargs)


def test_feedback_linearization_is_minus_mgl_sin_over_kbar():
    rng = np.random.default_rng(1)
    y = rng.uniform(-4, 4, 100)
    for p in [PendulumParams(), PendulumParams(m=0.7, l=0.3, g=9.7, K_N_nominal=1.3)]:
        expected = -p.m * p.g * p.l * np.sin(y) / p.K_N_nominal
        np.testing.assert_allclose(feedback_linearization(y, p), expected, rtol=1e-14)


def test_feedback_linearization_cancels_gravity_in_25_when_the_slope_is_nominal():
    rng = np.random.default_rng(2)
    p = PendulumParams(K_N=1.0, K_N_nominal=1.0)
    th, om, u = rng.normal(size=(3, 50))
    torque = p.K_N * (feedback_linearization(th, p) + u)  # N(v) = K_N v without backlash
    linear = (u - p.b * om - p.k * th) / p.J  # the nominal linear plant (30)
    np.testing.assert_allclose(p.dynamics(th, om, torque), linear, rtol=1e-12, atol=1e-12)


def test_control_law_32_is_the_linearization_plus_u_minus_w_hat_plus_r():
    rng = np.random.default_rng(3)
    p = PendulumParams(m=0.7, l=0.3, K_N_nominal=1.3)
    y, u, w, r = rng.normal(size=(4, 50))
    expected = -p.mgl * np.sin(y) / p.K_N_nominal + u - w + r
    np.testing.assert_allclose(control_law(y, u, w, r, p), expected, rtol=1e-13, atol=1e-15)
    assert control_law(0.4, 0.0, 0.0, 0.0, p) == feedback_linearization(0.4, p)
