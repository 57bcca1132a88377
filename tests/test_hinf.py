"""Exact H-infinity norms (SLICOT AB13DD) and band-limited peak gains (our Hamiltonian
level sets) against each other, python-control, dense grids and closed forms."""

import math

import control as ct
import numpy as np
import pytest
from scipy.linalg import block_diag

from dob_env.analysis.hinf import gain_crossings, hinf_norm, is_stable, peak_gain
from dob_env.errors import ConfigError, NonFiniteError


def _rss(seed: int, states: int, outputs: int = 1, inputs: int = 1, **kw) -> ct.StateSpace:
    """``control.rss`` seeded without disturbing NumPy's global random state.

    ``control.rss`` draws from the legacy global generator, so it is seeded here.
    """
    saved = np.random.get_state()  # noqa: NPY002
    try:
        np.random.seed(seed)  # noqa: NPY002
        return ct.rss(states, outputs, inputs, **kw)
    finally:
        np.random.set_state(saved)  # noqa: NPY002


class _Modes:
    """A sum of second-order modes ``(a s + b w)/(s^2 + 2 z w s + w^2)``, known in closed form."""

    def __init__(self, modes):
        self.modes = [tuple(float(x) for x in m) for m in modes]

    def sys(self) -> ct.StateSpace:
        """Block-diagonal modal realization (a tf2ss of the summed polynomials would round
        the tiny damping terms and no longer be the same system)."""
        blocks = [np.array([[0.0, 1.0], [-w * w, -2 * z * w]]) for w, z, _, _ in self.modes]
        A = block_diag(*blocks)
        B = np.tile([[0.0], [1.0]], (len(self.modes), 1))
        C = np.array([[x for w, _, a, b in self.modes for x in (b * w, a)]])
        return ct.ss(A, B, C, 0.0)

    def gain(self, w) -> np.ndarray:
        s = 1j * np.asarray(w, dtype=float)
        return np.abs(
            sum((a * s + b * wn) / (s * s + 2 * z * wn * s + wn * wn) for wn, z, a, b in self.modes)
        )

    def local_max(self, centres, half_width: float = 1e-3, n: int = 20_001) -> float:
        """Maximum of dense linear grids of relative half-width ``half_width`` around centres."""
        return max(
            float(np.max(self.gain(np.linspace(c * (1 - half_width), c * (1 + half_width), n))))
            for c in centres
        )


def _lightly_damped(rng, n_modes: int, zeta_range=(1e-5, 1e-2)) -> _Modes:
    """Modes with damping ratios drawn log-uniformly in ``zeta_range``, 0.1 to 1000 rad/s."""
    return _Modes(
        (10 ** rng.uniform(-1, 3), 10 ** rng.uniform(*np.log10(zeta_range)), *rng.normal(size=2))
        for _ in range(n_modes)
    )


def _slicot(sys) -> float:
    return float(ct.norm(sys, "inf", tol=1e-12, method="slycot"))


def _sigma(sys, w, chunk: int = 4096) -> np.ndarray:
    """Largest singular value of ``C (jwI - A)^-1 B + D`` on a grid.

    SISO systems with a well-conditioned eigenbasis use the residue form
    ``sum_i r_i / (jw - p_i) + D``; others use batched linear solves.
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    w = np.asarray(w, dtype=float)
    if D.shape == (1, 1) and A.shape[0] > 0:
        poles, V = np.linalg.eig(A)
        if np.linalg.cond(V) < 1e6:
            res = (C @ V).ravel() * np.linalg.solve(V, B).ravel()
            out = np.empty(w.size)
            for start in range(0, w.size, chunk):
                s = 1j * w[start : start + chunk, None]
                out[start : start + chunk] = np.abs(np.sum(res / (s - poles), axis=1) + D[0, 0])
            return out
    out = np.empty(w.size)
    eye = np.eye(A.shape[0])
    for start in range(0, w.size, chunk):
        wk = w[start : start + chunk]
        G = C @ np.linalg.solve(1j * wk[:, None, None] * eye - A, B) + D
        out[start : start + chunk] = np.linalg.norm(G, 2, axis=(1, 2))
    return out


def _grid(sys, n: int = 100_000) -> np.ndarray:
    p = np.abs(np.linalg.eigvals(np.asarray(sys.A)))
    return np.concatenate([[0.0], np.geomspace(1e-3 * p.min(), 1e3 * p.max(), n)])


def test_hinf_norm_equals_our_level_set_iteration_over_all_frequencies():
    # AB13DD (hinf_norm) against the independent Hamiltonian routine run on [0, inf]
    for seed in range(120):
        n = 1 + seed % 12
        p, m = 1 + (seed // 12) % 3, 1 + (seed // 36) % 2
        sys = _rss(seed, n, p, m, strictly_proper=bool(seed % 2))
        res = hinf_norm(sys)
        ours = peak_gain(sys, (0.0, math.inf))
        assert res.stable and res.iterations >= 1 and ours.iterations >= 1
        assert res.value == pytest.approx(ours.value, rel=1e-8), seed
        assert res.value == pytest.approx(_slicot(sys), rel=1e-8), seed
        # the value is the gain at the returned frequency
        assert _sigma(sys, [res.frequency])[0] == pytest.approx(res.value, rel=1e-10)
        assert _sigma(sys, [ours.frequency])[0] == pytest.approx(ours.value, rel=1e-10)


def test_the_compiled_level_sets_climb_to_the_numpy_iterations_peak_from_a_low_start():
    # the certification kernel (numba, LAPACK dgeev) against the NumPy level sets of
    # peak_gain on [0, inf], started at the gain at w = 0 so that it must climb
    from dob_env.analysis.hinf_kernel import compiled

    poles, gain, level_sets = compiled()
    for seed in range(600, 640):
        sys = _rss(seed, 2 + seed % 11, strictly_proper=bool(seed % 3))
        A = np.ascontiguousarray(sys.A, dtype=float)
        b, c = np.ascontiguousarray(sys.B[:, 0]), np.ascontiguousarray(sys.C[0])
        d = float(sys.D[0, 0])
        g0 = gain(A, b, c, d, 0.0)
        # LU with partial pivoting, as LAPACK: the two differ by rounding times cond(A)
        assert g0 == pytest.approx(abs(c @ np.linalg.solve(-A, b) + d), rel=1e-10)
        assert gain(A, b, c, d, math.inf) == abs(d)
        value, w, iterations, info = level_sets(A, b, c, d, g0, 0.0, 1e-9, 60, abs(d))
        assert info == 0 and iterations >= 1
        assert value == pytest.approx(peak_gain(sys, (0.0, math.inf)).value, rel=1e-8), seed
        assert _sigma(sys, [w])[0] == pytest.approx(value, rel=1e-10)
        wr, wi, info, boundary, stable = poles(A, False, 1e-12)
        ours, ref = wr + 1j * wi, np.linalg.eigvals(A)  # rss repeats poles: match by distance
        gap = np.abs(ours[:, None] - ref[None, :])
        assert np.all(gap.min(axis=1) <= 1e-6 * np.maximum(1.0, np.abs(ours)))
        assert np.all(gap.min(axis=0) <= 1e-6 * np.maximum(1.0, np.abs(ref)))
        assert info == 0 and boundary == -1 and stable


def test_the_compiled_gain_is_infinite_on_a_pole():
    from dob_env.analysis.hinf_kernel import compiled

    A = np.array([[0.0, 2.0], [-2.0, 0.0]])  # poles +-2j
    b, c = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    assert compiled()[1](A, b, c, 0.0, 2.0) == math.inf
    assert compiled()[1](A, b, c, 0.0, 1.0) == pytest.approx(2.0 / 3.0, rel=1e-15)


def test_hinf_norm_bounds_a_dense_grid_from_above_and_agrees_with_it():
    for seed in range(200, 215):
        sys = _rss(seed, 2 + seed % 8)
        w = _grid(sys)
        grid_max = float(np.max(_sigma(sys, w)))
        value = hinf_norm(sys).value
        assert value >= grid_max * (1 - 1e-9)
        assert value <= grid_max * (1 + 1e-6)  # 1e5 log-spaced points resolve these peaks


def test_lightly_damped_peaks_are_found_where_grids_miss_them():
    rng = np.random.default_rng(11)
    missed = 0
    for _ in range(60):
        modes = _lightly_damped(rng, int(rng.integers(1, 5)))
        sys = modes.sys()
        res = hinf_norm(sys)
        # closed-form gain on dense local grids around each resonance and the reported peak
        local = modes.local_max([res.frequency, *(m[0] for m in modes.modes)])
        assert res.value >= local * (1 - 1e-9)
        assert res.value <= local * (1 + 1e-7)
        assert res.value == pytest.approx(_slicot(sys), rel=1e-5)
        w = np.concatenate([[0.0], np.geomspace(1e-2, 1e4, 100_000)])
        global_grid = float(np.max(modes.gain(w)))
        assert res.value >= global_grid * (1 - 1e-12)
        missed += global_grid < res.value * (1 - 1e-3)
    assert missed >= 5  # a 1e5-point grid is off by more than 0.1 % on many of them


def test_near_tangent_crossings_at_low_frequency_do_not_stop_the_iteration_early():
    # Regression: with a large Hamiltonian norm, rounding pushes the nearly double
    # eigenvalue pair at the peak (0.424 rad/s) off the imaginary axis by ~4e-7, beyond a
    # fixed 1e-7 tolerance; the iteration then stopped 1.2e-7 below the true peak.
    modes = _Modes(
        [
            (234.697, 0.00162213, -0.712617, -0.058965),
            (527.64, 0.00360973, 0.616524, -0.615285),
            (0.423973, 0.00105747, -0.457496, -2.45282),
        ]
    )
    # the failure needs the companion (tf2ss) realization and its large Hamiltonian norm
    sys = ct.tf2ss(sum(ct.tf([a, b * w], [1.0, 2 * z * w, w * w]) for w, z, a, b in modes.modes))
    res = hinf_norm(sys)
    local = float(np.max(_sigma(sys, np.linspace(0.4239, 0.42405, 20_001))))
    assert res.value >= local * (1 - 1e-9)
    assert res.value <= local * (1 + 1e-9)
    assert res.value == pytest.approx(modes.local_max([0.423973]), rel=1e-6)  # same system


@pytest.mark.parametrize(("k", "a"), [(1.0, 1.0), (3.0, 0.01), (-2.0, 50.0), (1e3, 1e4)])
def test_first_order_norm_is_k_over_a_at_dc(k, a):
    res = hinf_norm(ct.tf([k], [1.0, a]))
    assert res.value == pytest.approx(abs(k) / a, rel=1e-12)
    assert res.frequency == pytest.approx(0.0, abs=1e-9 * a)


@pytest.mark.parametrize("zeta", [0.5, 0.1, 1e-2, 1e-3, 1e-4, 1e-5])
@pytest.mark.parametrize("omega", [0.1, 1.0, 31.4, 1e4])
def test_second_order_resonance_peak_is_one_over_2_zeta_sqrt_1_minus_zeta2(zeta, omega):
    res = hinf_norm(ct.tf([omega**2], [1.0, 2 * zeta * omega, omega**2]))
    assert res.value == pytest.approx(1.0 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=1e-9)
    # the peak is flat, so its frequency is only as accurate as sqrt(rtol) allows
    assert res.frequency == pytest.approx(omega * math.sqrt(1 - 2 * zeta**2), abs=1e-4 * omega)


def test_overdamped_second_order_peaks_at_dc():
    res = hinf_norm(ct.tf([4.0], [1.0, 2 * 0.9 * 2.0, 4.0]))
    assert res.value == pytest.approx(1.0, rel=1e-12)


def test_feed_through_supremum_at_infinite_frequency():
    res = hinf_norm(ct.tf([1.0, 1.0], [1.0, 2.0]))  # |G| rises to 1 as w -> inf
    assert res.value == pytest.approx(1.0, rel=1e-12)
    assert res.frequency == math.inf


def test_static_gain_and_transfer_function_inputs():
    assert hinf_norm(ct.ss([], [], [], [[3.0, 4.0]])).value == pytest.approx(5.0)
    sys = _rss(3, 4)
    assert hinf_norm(ct.tf(sys)).value == pytest.approx(hinf_norm(sys).value, rel=1e-8)


def test_band_limited_peak_matches_a_dense_grid_restricted_to_the_band():
    rng = np.random.default_rng(5)
    for seed in range(300, 330):
        sys = _rss(seed, int(rng.integers(2, 10)))
        poles = np.abs(np.linalg.eigvals(np.asarray(sys.A)))
        lo = 10 ** rng.uniform(np.log10(poles.min()) - 1, np.log10(poles.max()))
        hi = lo * 10 ** rng.uniform(0.1, 2.0)
        res = peak_gain(sys, (lo, hi))
        assert lo <= res.frequency <= hi
        band_grid = np.concatenate([np.linspace(lo, hi, 50_001), np.geomspace(lo, hi, 50_001)])
        grid_max = float(np.max(_sigma(sys, band_grid)))
        assert res.value >= grid_max * (1 - 1e-8)
        assert res.value <= grid_max * (1 + 1e-5)
        assert _sigma(sys, [res.frequency])[0] == pytest.approx(res.value, rel=1e-10)


def test_band_limited_peak_closed_forms():
    first = ct.tf([1.0], [1.0, 1.0])
    res = peak_gain(first, (2.0, 5.0))  # decreasing magnitude: the low edge
    assert res.value == pytest.approx(1 / math.sqrt(5.0), rel=1e-12)
    assert res.frequency == pytest.approx(2.0)
    zeta, omega = 1e-3, 10.0
    reso = ct.tf([omega**2], [1.0, 2 * zeta * omega, omega**2])
    res = peak_gain(reso, (20.0, 30.0))  # above the resonance: the low edge
    assert res.value == pytest.approx(1 / abs(1 - 4 + 2j * zeta * 2), rel=1e-12)
    res = peak_gain(reso, (1.0, 11.0))  # band contains the resonance
    assert res.value == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=1e-9)


def test_unstable_system_has_infinite_hinf_norm_but_a_finite_l_infinity_peak():
    sys = ct.tf([1.0], [1.0, -1.0])
    res = hinf_norm(sys)
    assert math.isinf(res.value) and not res.stable
    assert not is_stable(sys)
    linf = peak_gain(sys)
    assert linf.value == pytest.approx(1.0, rel=1e-12) and not linf.stable


def test_undamped_pole_inside_the_band_gives_infinity_and_outside_it_does_not():
    sys = ct.tf([1.0], [1.0, 0.0, 4.0])  # poles at +-2j
    inside = peak_gain(sys, (1.0, 3.0))
    assert math.isinf(inside.value) and inside.frequency == pytest.approx(2.0)
    outside = peak_gain(sys, (0.1, 1.0))
    assert outside.value == pytest.approx(1.0 / 3.0, rel=1e-12)
    assert math.isinf(hinf_norm(sys).value)


@pytest.mark.parametrize("omega", [0.01, 1.0, 1e4, 1e5])
def test_a_marginally_stable_system_is_never_reported_stable(omega):
    # a similarity transform leaves rounding noise of either sign in Re(poles)
    T = np.array([[1.0, 2.0], [3.0, -1.0]])
    A = np.array([[0.0, omega], [-omega, 0.0]])
    sys = ct.ss(np.linalg.solve(T, A @ T), np.linalg.solve(T, [[0.0], [1.0]]), [[1.0, 0.0]] @ T, 0)
    res = hinf_norm(sys)
    assert math.isinf(res.value)
    assert not res.stable
    assert not is_stable(sys)
    assert not is_stable(ct.tf([1.0], [1.0, 0.0]))  # an integrator


def test_is_stable_respects_a_margin():
    sys = ct.tf([1.0], [1.0, 3.0])
    assert is_stable(sys) and is_stable(sys, margin=2.9) and not is_stable(sys, margin=3.0)


def test_gain_crossings_are_exact_and_complete():
    rng = np.random.default_rng(6)
    for seed in range(400, 420):
        sys = _rss(seed, int(rng.integers(2, 10)), strictly_proper=True)
        gamma = hinf_norm(sys).value * rng.uniform(0.05, 0.95)
        w = gain_crossings(sys, gamma)
        assert w.size > 0 and np.all(np.diff(w) > 0)
        np.testing.assert_allclose(_sigma(sys, w), gamma, rtol=1e-8)
        g = _sigma(sys, _grid(sys))
        assert np.count_nonzero(np.diff(np.sign(g - gamma))) == w.size - (w[0] == 0.0)


def test_gain_crossings_closed_forms():
    k, a, gamma = 2.0, 1.0, 0.5  # |k/(jw + a)| = gamma at w = sqrt(k^2/gamma^2 - a^2)
    np.testing.assert_allclose(
        gain_crossings(ct.tf([k], [1.0, a]), gamma), [math.sqrt(k**2 / gamma**2 - a**2)]
    )
    zeta, omega, gamma = 0.05, 3.0, 2.0  # |1/(1 - r^2 + 2j zeta r)| = gamma: quadratic in r^2
    reso = ct.tf([omega**2], [1.0, 2 * zeta * omega, omega**2])
    r2 = np.roots([1.0, 4 * zeta**2 - 2, 1 - 1 / gamma**2])
    np.testing.assert_allclose(gain_crossings(reso, gamma), np.sort(omega * np.sqrt(r2)))
    assert gain_crossings(reso, 50.0).size == 0  # above the peak 1/(2 zeta) ~ 10


def test_gain_crossings_reject_a_level_at_or_below_the_feed_through():
    with pytest.raises(ConfigError, match=r"^gamma: must exceed the feed-through gain"):
        gain_crossings(ct.tf([1.0, 1.0], [1.0, 2.0]), 1.0)
    with pytest.raises(ConfigError, match=r"^gamma:"):
        gain_crossings(ct.tf([1.0], [1.0, 2.0]), math.nan)


@pytest.mark.parametrize("band", [(-1.0, 2.0), (3.0, 3.0), (5.0, 1.0), (0.0, math.nan)])
def test_invalid_bands_are_rejected(band):
    with pytest.raises(ConfigError, match=r"^band: expected 0 <= low < high"):
        peak_gain(ct.tf([1.0], [1.0, 1.0]), band)


def test_a_peak_that_slicot_ab13dd_misses_is_found():
    # Wp(1 - Q) of a gain the shipped gain agent chose on a test draw: a kHz observer beside
    # the lightly damped 5 Hz exo mode (||A|| ~ 2e5). AB13DD returns the feed-through 0.5;
    # the gain peaks at 0.97 near 109 rad/s (dense grid, level sets, python-control's SciPy)
    from dob_env.analysis.loop import LoopModel, PerformanceWeight
    from dob_env.model.controller import paper_lead_compensator
    from dob_env.model.disturbance import paper_exo_system
    from dob_env.model.observer import AugmentedSystem
    from dob_env.model.plant import PendulumParams

    loop = LoopModel(
        AugmentedSystem(PendulumParams(), paper_exo_system()),
        paper_lead_compensator(),
        PerformanceWeight(),
    )
    L = [2953.37070541, 20.53885276, 1384.94449398, 161.32152755, 12837.7942895]
    sys = loop.Wp_S(L)
    assert _slicot(sys) == pytest.approx(0.5, rel=1e-6)  # AB13DD alone is wrong here
    assert hinf_norm(sys, certify=False).value == pytest.approx(0.5, rel=1e-6)
    w = np.geomspace(1e-2, 1e5, 200_001)
    grid_max = float(np.max(_sigma(sys, w)))
    res = hinf_norm(sys)
    assert res.value >= grid_max * (1 - 1e-9) and res.value <= grid_max * (1 + 1e-6)
    assert res.value == pytest.approx(peak_gain(sys, (0.0, math.inf)).value, rel=1e-8)
    assert res.value == pytest.approx(0.97165, rel=1e-4) and res.iterations > 1
    assert peak_gain(sys).value == res.value  # the L-infinity peak too
    # sampled at 1 kHz, the same loop trips AB13DD's discrete-time code the same way
    disc = ct.c2d(sys, 1e-3, "zoh")
    wd = np.linspace(0.0, math.pi / 1e-3, 200_001)
    assert hinf_norm(disc).value >= float(np.max(_sigma_z(disc, wd))) * (1 - 1e-9)


def test_non_lti_and_non_finite_systems_and_discrete_bands_are_rejected():
    with pytest.raises(ConfigError, match=r"^sys: expected a python-control LTI system"):
        hinf_norm(np.eye(2))
    discrete = ct.tf([1.0], [1.0, 0.5], 0.1)
    with pytest.raises(ConfigError, match=r"^sys: only continuous-time"):
        peak_gain(discrete, (1.0, 2.0))
    with pytest.raises(ConfigError, match=r"^sys: only continuous-time"):
        gain_crossings(discrete, 0.5)
    with pytest.raises(NonFiniteError, match=r"^sys\.A: must be finite"):
        hinf_norm(ct.ss([[math.nan]], [[1.0]], [[1.0]], [[0.0]]))


def _sigma_z(sys, w) -> np.ndarray:
    """Largest singular value of ``C (zI - A)^-1 B + D`` at ``z = exp(j w dt)``."""
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    z = np.exp(1j * np.asarray(w, dtype=float) * sys.dt)
    G = C @ np.linalg.solve(z[:, None, None] * np.eye(A.shape[0]) - A, B) + D
    return np.linalg.norm(G, 2, axis=(1, 2))


@pytest.mark.parametrize(("a", "peak_at_nyquist"), [(0.9, False), (-0.6, True), (0.2, False)])
def test_discrete_first_order_norm_is_b_over_1_minus_abs_a(a, peak_at_nyquist):
    # G(z) = b/(z - a): |G| peaks at z = 1 (w = 0) for a > 0 and z = -1 (w = pi/dt) for a < 0
    b, dt = 0.3, 0.01
    res = hinf_norm(ct.tf([b], [1.0, -a], dt))
    assert res.stable
    assert res.value == pytest.approx(b / (1.0 - abs(a)), rel=1e-12)
    want = math.pi / dt if peak_at_nyquist else 0.0
    assert res.frequency == pytest.approx(want, abs=1e-6 / dt)


def test_discrete_norm_of_sampled_systems_matches_a_dense_grid_and_python_control():
    for seed in range(500, 520):
        dt = [1e-3, 1e-2, 0.1][seed % 3]
        sys = ct.c2d(_rss(seed, 2 + seed % 7, 1 + seed % 2, 1), dt, "zoh")
        res = hinf_norm(sys)
        assert res.stable and 0.0 <= res.frequency <= math.pi / dt * (1 + 1e-12)
        nyquist = math.pi / dt
        # a global grid, refined within 0.1 % of each pole's frequency (the resonances)
        centres = np.abs(np.angle(np.linalg.eigvals(np.asarray(sys.A)))) / dt
        w = np.concatenate(
            [
                np.linspace(0.0, nyquist, 20_001),
                np.geomspace(1e-6 * nyquist, nyquist, 100_000),
                *(np.linspace(c * (1 - 1e-3), c * (1 + 1e-3), 4001) for c in centres if c > 0),
            ]
        )
        grid_max = float(np.max(_sigma_z(sys, w)))
        assert res.value >= grid_max * (1 - 1e-9)
        assert res.value <= grid_max * (1 + 1e-6)
        assert _sigma_z(sys, [res.frequency])[0] == pytest.approx(res.value, rel=1e-8)
        gpeak, fpeak = ct.linfnorm(sys, 1e-9)  # python-control's AB13DD wrapper
        assert res.value == pytest.approx(gpeak, rel=1e-8)
        assert _sigma_z(sys, [fpeak])[0] == pytest.approx(res.value, rel=1e-8)


def test_a_sampled_resonance_keeps_its_continuous_peak():
    # ZOH of a lightly damped mode sampled 100x faster: the same peak, at the same frequency
    zeta, omega, dt = 0.01, 3.0, 1e-4
    cont = ct.tf([omega**2], [1.0, 2 * zeta * omega, omega**2])
    res = hinf_norm(ct.c2d(cont, dt, "zoh"))
    assert res.value == pytest.approx(1.0 / (2 * zeta * math.sqrt(1 - zeta**2)), rel=1e-3)
    assert res.frequency == pytest.approx(omega * math.sqrt(1 - 2 * zeta**2), rel=1e-3)


def test_unstable_and_marginal_discrete_systems_have_infinite_norms():
    unstable = hinf_norm(ct.tf([1.0], [1.0, -1.5], 0.1))
    assert math.isinf(unstable.value) and not unstable.stable
    assert peak_gain(ct.tf([1.0], [1.0, -1.5], 0.1)).value == pytest.approx(2.0, rel=1e-12)
    on_circle = hinf_norm(ct.ss([[0.0, -1.0], [1.0, 0.0]], [[1.0], [0.0]], [[1.0, 0.0]], 0, 0.5))
    assert math.isinf(on_circle.value) and not on_circle.stable
    assert on_circle.frequency == pytest.approx((math.pi / 2) / 0.5)  # z = +-j
    assert is_stable(ct.tf([1.0], [1.0, -0.5], 0.1))
    assert not is_stable(ct.tf([1.0], [1.0, -0.5], 0.1), margin=-math.log(0.5) / 0.1)
