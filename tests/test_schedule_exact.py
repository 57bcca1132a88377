"""What the exact path caches (the plant's polynomials and zeros, A_w and its eigenvalues)
changes no number: its scheduled gains equal, bit for bit, those of the construction that
rebuilds everything per draw (the code before the caches, kept here as the reference).
The tables the envs read (``tabulated``) are within their tolerance of it
(``tests/test_schedule_table.py``); here they are checked against the same reference."""

from __future__ import annotations

import dataclasses

import control as ct
import numpy as np
from scipy.linalg import block_diag

from dob_env.analysis.freqresp import ObserverPolynomialMap
from dob_env.envs.residual_task import GainResolver
from dob_env.model.observer import nominal_augmented, nominal_key
from dob_env.model.plant import nominal_realization, nominal_zeros
from dob_env.sim.scenarios import load_scenario
from dob_env.synthesis.schedule import load_schedule
from dob_env.synthesis.schedule_table import TABLE_TOLERANCE
from dob_env.synthesis.toolkit import PoleParametrization

SCHEDULE = load_schedule("im_schedule")


def _charpoly(A):
    return np.real(np.poly(A)) if A.size else np.ones(1)


def _exo_matrices(exo):
    """``A_w``, ``C_w`` built afresh from the modes (the uncached property bodies)."""
    blocks = [np.eye(exo.integrator_order, k=1)] + [
        np.array([[0.0, 1.0], [-(m.omega**2), -2.0 * m.zeta * m.omega]]) for m in exo.modes
    ]
    c = np.zeros((1, exo.n))
    c[0, 0] = exo.integrator_amplitude
    for i, m in enumerate(exo.modes):
        c[0, exo.integrator_order + 2 * i] = m.amplitude
    return block_diag(*blocks), c


def _reference_gain(aug, coeffs):
    """``ObserverPolynomialMap(aug).gain(coeffs)`` with every polynomial recomputed."""
    Ap = np.asarray(aug.plant_ss.A, dtype=float)
    Bp = np.asarray(aug.plant_ss.B, dtype=float)
    Cp = np.asarray(aug.plant_ss.C, dtype=float)
    Aw, Cw = _exo_matrices(aug.exo)
    a = _charpoly(Ap)
    num = _charpoly(Ap - Bp @ Cp) - a
    num = np.trim_zeros(np.where(np.abs(num) > 1e-12 * np.max(np.abs(num)), num, 0.0), "f")
    dw = _charpoly(Aw)
    n_p, n_w = Ap.shape[0], Aw.shape[0]
    P = np.column_stack([_charpoly(Ap - np.outer(e, Cp)) - a for e in np.eye(n_p)])[1:]
    V = np.column_stack([_charpoly(Aw - np.outer(e, Cw)) - dw for e in np.eye(n_w)])[1:]
    r, rem = np.polydiv(np.asarray(coeffs, dtype=float), dw)
    L1 = np.linalg.solve(P, r[1:] - a[1:])
    nu = np.concatenate([np.zeros(n_p + n_w - n_p - rem.size), rem]) / float(num[0])
    return np.concatenate([L1, np.linalg.solve(V, nu)])


def _schedule_coefficients(f: float, n: int) -> np.ndarray:
    """The observer polynomial the schedule interpolates at ``f`` (its pole coordinates)."""
    problem = SCHEDULE.problem
    m = problem.solver.pole_margin
    param = PoleParametrization(n, problem.sigma_s * (1.0 + m), problem.radius * (1.0 - m))
    return param.coefficients(SCHEDULE.coordinates(f))


def test_scheduled_gains_are_bit_identical_to_the_construction_without_caches():
    rng = np.random.default_rng(7)
    lo, hi = SCHEDULE.range_hz
    resolver = GainResolver("im_schedule")  # the env's autoreset path, on its tables
    exact = GainResolver("im_schedule")
    exact._schedule = dataclasses.replace(exact.schedule, tabulated=False)
    scale = np.max(np.abs([SCHEDULE.exact_gain(f) for f in np.linspace(lo, hi, 50)]), axis=0)
    for f in [lo, hi, *rng.uniform(lo, hi, 12)]:
        scenario = load_scenario("case2", [f"reference.freq_hz={float(f)!r}"])
        scheduled, L = exact.resolve(scenario)
        aug = nominal_augmented(*nominal_key(scheduled.plant, scheduled.exo))
        reference = _reference_gain(aug, _schedule_coefficients(float(f), aug.n))
        np.testing.assert_array_equal(L, reference)
        np.testing.assert_array_equal(
            SCHEDULE.exact_gain(float(f), plant=scheduled.plant), reference
        )
        tabled, L_table = resolver.resolve(scenario)
        assert tabled.exo == scheduled.exo
        assert np.max(np.abs(L_table - reference) / scale) < TABLE_TOLERANCE
        # the cached matrices, eigenvalues and polynomials equal fresh ones
        Aw, Cw = _exo_matrices(scheduled.exo)
        np.testing.assert_array_equal(scheduled.exo.A, Aw)
        np.testing.assert_array_equal(scheduled.exo.C, Cw)
        np.testing.assert_array_equal(scheduled.exo.eigenvalues, np.linalg.eigvals(Aw))
        np.testing.assert_array_equal(ObserverPolynomialMap(aug).delta_w, _charpoly(Aw))
        assert not scheduled.exo.A.flags.writeable  # shared: nobody may edit it in place


def test_the_cached_plant_zeros_are_python_controls():
    plant = load_scenario("case2").plant
    np.testing.assert_array_equal(
        nominal_zeros(plant), np.atleast_1d(ct.zeros(nominal_realization(plant)))
    )
