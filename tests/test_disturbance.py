"""Exo-system (15) built from (23), (35)-(36), and the assumptions (A3), (A4), Theorem 1."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from dob_env.errors import AssumptionError, ConfigError, NonFiniteError
from dob_env.model.disturbance import ExoSystem, ResonantMode, paper_exo_system
from dob_env.model.plant import check_detectable

OMEGA_W = 5.0 * 2.0 * math.pi
ZETA = 0.002


def _sorted(eig):
    return np.array(sorted(eig, key=lambda z: (round(z.real, 9), z.imag)))


def test_paper_exo_system_is_36_with_the_middle_row_fixed():
    exo = paper_exo_system()
    expected = np.array(
        [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(OMEGA_W**2), -2.0 * ZETA * OMEGA_W]]
    )
    np.testing.assert_allclose(exo.A, expected, rtol=1e-15)
    np.testing.assert_array_equal(exo.C, [[100.0, 500.0, 0.0]])
    assert exo.n == 3


def test_paper_exo_system_has_an_integrator_and_the_5_hz_lightly_damped_mode():
    eig = np.linalg.eigvals(paper_exo_system().A)
    wd = OMEGA_W * math.sqrt(1.0 - ZETA**2)
    expected = [0.0, complex(-ZETA * OMEGA_W, -wd), complex(-ZETA * OMEGA_W, wd)]
    np.testing.assert_allclose(_sorted(eig), _sorted(expected), rtol=0, atol=1e-10)


def test_printed_middle_row_of_36_is_a_typo_with_an_unstable_eigenvalue():
    printed = np.array(
        [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -(OMEGA_W**2), -2.0 * ZETA * OMEGA_W]]
    )
    eig = np.linalg.eigvals(printed)
    np.testing.assert_allclose(np.sort(eig.real), [-2 * ZETA * OMEGA_W, 0.0, 1.0], atol=1e-12)
    assert np.all(eig.imag == 0)  # no resonance at omega_w at all
    assert np.max(np.linalg.eigvals(paper_exo_system().A).real) <= 0.0


def test_disturbance_of_the_resonant_block_is_a_damped_sinusoid_at_omega_w():
    exo = paper_exo_system()
    t = np.linspace(0.0, 2.0, 201)
    x0 = np.array([0.0, 1.0, 0.0])  # mode state only
    w = np.array([(exo.C @ expm(exo.A * ti) @ x0).item() for ti in t])
    wd = OMEGA_W * math.sqrt(1.0 - ZETA**2)
    # x1 of the companion block: e^{-zeta w t}(cos wd t + zeta w / wd sin wd t)
    ref = (
        500.0
        * np.exp(-ZETA * OMEGA_W * t)
        * (np.cos(wd * t) + ZETA * OMEGA_W / wd * np.sin(wd * t))
    )
    np.testing.assert_allclose(w, ref, rtol=0, atol=1e-8 * 500)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_integrator_chain_gives_an_order_fold_eigenvalue_at_the_origin(order):
    exo = ExoSystem(integrator_order=order, integrator_amplitude=2.0)
    np.testing.assert_array_equal(exo.A, np.eye(order, k=1))
    assert exo.n == order
    # w = A1 * t^(order-1)/(order-1)! from x(0) = e_order, i.e. W1 = 1/s^order
    x0 = np.zeros(order)
    x0[-1] = 1.0
    t = 1.7
    assert (exo.C @ expm(exo.A * t) @ x0).item() == pytest.approx(
        2.0 * t ** (order - 1) / math.factorial(order - 1), rel=1e-12
    )


def test_several_modes_make_a_block_diagonal_model_with_each_amplitude_on_its_first_state():
    modes = (ResonantMode(3.0, 0.1, 2.0), {"omega": 7.0, "zeta": 0.0, "amplitude": -4.0})
    exo = ExoSystem(integrator_order=2, integrator_amplitude=5.0, modes=modes)
    assert exo.n == 6
    assert all(isinstance(m, ResonantMode) for m in exo.modes)
    np.testing.assert_array_equal(exo.C, [[5.0, 0.0, 2.0, 0.0, -4.0, 0.0]])
    np.testing.assert_allclose(exo.A[2:4, 2:4], [[0.0, 1.0], [-9.0, -0.6]])
    np.testing.assert_allclose(exo.A[4:, 4:], [[0.0, 1.0], [-49.0, 0.0]])
    assert np.count_nonzero(exo.A[:2, 2:]) == 0 and np.count_nonzero(exo.A[2:4, 4:]) == 0


def test_zero_integrator_amplitude_violates_a3():
    with pytest.raises(AssumptionError, match=r"^\(A3\): exo\.integrator_amplitude = 0") as info:
        ExoSystem(integrator_order=1, integrator_amplitude=0.0)
    assert info.value.field == "(A3)"


def test_two_identical_undamped_modes_violate_a3():
    mode = ResonantMode(omega=4.0, zeta=0.0, amplitude=1.0)
    ExoSystem(integrator_order=1, modes=(mode,))  # one undamped mode is fine
    with pytest.raises(AssumptionError, match=r"^\(A3\): mode at .* is not detectable"):
        ExoSystem(integrator_order=1, modes=(mode, mode))


def test_zero_mode_amplitude_is_rejected_naming_the_field_and_a3():
    with pytest.raises(ConfigError, match=r"^exo\.modes\.amplitude: must be non-zero.*\(A3\)"):
        ResonantMode(omega=1.0, zeta=0.0, amplitude=0.0)


def test_integrator_order_zero_violates_theorem_1():
    with pytest.raises(AssumptionError, match=r"^Theorem 1: A_w needs an eigenvalue at the origin"):
        ExoSystem(integrator_order=0, modes=(ResonantMode(1.0, 0.1),))


@pytest.mark.parametrize("order", [1.5, True, "1", None, math.nan])
def test_non_integer_integrator_order_is_rejected(order):
    with pytest.raises(ConfigError, match=r"^exo\.integrator_order: must be an integer"):
        ExoSystem(integrator_order=order)


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"omega": 0.0}, ConfigError, r"^exo\.modes\.omega: must be > 0"),
        ({"omega": -1.0}, ConfigError, r"^exo\.modes\.omega: must be > 0"),
        ({"zeta": -0.1}, ConfigError, r"^exo\.modes\.zeta: must be >= 0"),
        ({"omega": math.nan}, NonFiniteError, r"^exo\.modes\.omega: must be finite"),
        ({"amplitude": math.inf}, NonFiniteError, r"^exo\.modes\.amplitude: must be finite"),
    ],
)
def test_bad_mode_parameters_are_rejected_naming_the_field(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        ResonantMode(**({"omega": 1.0} | kwargs))


@pytest.mark.parametrize(
    ("mode", "pattern"),
    [
        ({"omega": 1.0, "damping": 0.1}, r"^exo\.modes\[0\]\.damping: unknown key"),
        ({"zeta": 0.1}, r"^exo\.modes\[0\]\.omega: missing"),
        (3.0, r"^exo\.modes\[0\]: expected a ResonantMode or a mapping"),
    ],
)
def test_modes_given_as_mappings_are_validated(mode, pattern):
    with pytest.raises(ConfigError, match=pattern):
        ExoSystem(modes=(mode,))


def test_a4_rejects_a_plant_zero_at_an_exo_eigenvalue():
    exo = paper_exo_system()
    exo.check_plant_zeros([])  # the pendulum has no finite zeros
    exo.check_plant_zeros([-5.0, -1.0 + 2.0j])
    with pytest.raises(AssumptionError, match=r"^\(A4\): eigenvalue of A_w coincides"):
        exo.check_plant_zeros([0.0])
    lam = complex(-ZETA * OMEGA_W, OMEGA_W * math.sqrt(1 - ZETA**2))
    with pytest.raises(AssumptionError, match=r"^\(A4\)"):
        exo.check_plant_zeros([-3.0, lam])


def test_moving_the_last_mode_equals_the_validated_construction():
    exo = ExoSystem(1, 100.0, (ResonantMode(31.4, 0.002, 500.0), ResonantMode(5.0, 0.0, 500.0)))
    for omega in (0.5, 7.3, 31.0, 31.5, 60.0):
        mode = ResonantMode(omega, 0.0, 500.0)
        moved = exo.with_last_mode(mode)
        full = ExoSystem(1, 100.0, (exo.modes[0], mode))
        assert moved == full and hash(moved) == hash(full)
        np.testing.assert_array_equal(moved.A, full.A)
        np.testing.assert_array_equal(moved.eigenvalues, full.eigenvalues)
        check_detectable("(A3)", moved.A, moved.C)  # what the skipped check would say


def test_moving_the_last_mode_onto_another_takes_the_full_check():
    exo = ExoSystem(1, 1.0, (ResonantMode(10.0, 0.0, 1.0), ResonantMode(5.0, 0.0, 1.0)))
    with pytest.raises(AssumptionError, match="not detectable"):
        exo.with_last_mode(ResonantMode(10.0, 0.0, 1.0))  # two undamped blocks at one line
    with pytest.raises(ConfigError, match="last mode"):
        ExoSystem(1, 1.0, ()).with_last_mode(ResonantMode(10.0, 0.0, 1.0))
