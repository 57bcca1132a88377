"""What the synthesis methods share: pole coordinates, the grid NLP and the exact checks.

- :class:`PoleParametrization`: the observer polynomial in coordinates where (24d) is a
  box and the implementability bound a pair of smooth inequalities per factor;
- :class:`GridNLP`: the epigraph form of (38) on a frequency grid with analytic gradients,
  solved by SLSQP on an active set (``nlp``, and the polish of ``global``);
- :func:`base_grid`, :func:`exact_peaks`: the grid every method starts from and the exact
  peaks that judge a point;
- :func:`single_threaded_blas`: the BLAS limit every method runs under.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

try:  # optional: keeps the many tiny solves single-threaded (see single_threaded_blas)
    from threadpoolctl import threadpool_limits
except ImportError:  # pragma: no cover - depends on the environment
    threadpool_limits = None

from dob_env.analysis.freqresp import FrequencyGrid
from dob_env.analysis.hinf import peak_gain
from dob_env.analysis.loop import LoopModel
from dob_env.errors import ConfigError, NonFiniteError
from dob_env.synthesis.problem import SynthesisProblem, corner_radii, sampled_loops_24b
from dob_env.units import TWO_PI

__all__ = [
    "FEAS_TOL",
    "GridNLP",
    "PoleParametrization",
    "base_grid",
    "exact_peaks",
    "single_threaded_blas",
]


def _forward_differences(f, x: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Jacobian ``(x.size, f0.size)`` of ``f`` at ``x`` by forward steps ``1e-6 max(1, |x_i|)``."""
    grad = np.empty((x.size, f0.size))
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp = x.copy()
        xp[i] += h
        grad[i] = (f(xp) - f0) / h
    return grad


@dataclass(frozen=True)
class PoleParametrization:
    """Observer polynomial as factors in the shifted variable :math:`p = s + \\sigma`.

    .. math:: \\Delta(s) = \\prod_{i} \\big(p^2 + \\alpha_i p + \\beta_i\\big)
              \\;[\\,(p + \\gamma)\\,]_{n\\ \\mathrm{odd}},\\qquad
              \\alpha_i = \\sigma\\,(e^{u_i} - 1),\\ \\beta_i = \\sigma^2 (e^{v_i} - 1),\\
              \\gamma = \\sigma\\,(e^{w} - 1),

    with :math:`u_i, v_i, w \\ge 0`. Every such :math:`\\Delta` has all roots at or left
    of :math:`-\\sigma`, and every real polynomial with that property is reached (pair the
    roots into real quadratics), so (24d) becomes simple bounds. Quadratics with
    :math:`\\alpha^2 > 4\\beta` have real roots, so the parametrization moves continuously
    between real and complex poles. The variables grow like logarithms for fast poles (even
    scaling from the decay rate to kHz) and stay linear at the boundary, so a pole that
    touches :math:`-\\sigma` keeps a gradient and can leave it again (a pure log-scale
    would trap it).

    Parameters
    ----------
    n : int
        Observer order.
    sigma : float
        Shift: decay rate including its margin.
    radius : float
        Bound on :math:`|\\lambda|`, enforced by :meth:`disk` (and variable bounds).
    """

    n: int
    sigma: float
    radius: float

    @property
    def n_quad(self) -> int:
        """Number of quadratic factors."""
        return self.n // 2

    @property
    def odd(self) -> bool:
        """Whether a first-order factor is present."""
        return self.n % 2 == 1

    @property
    def size(self) -> int:
        """Number of variables (equals ``n``)."""
        return self.n

    def bounds(self) -> list[tuple[float, float]]:
        """Box bounds: (24d) (lower, 0) and a coarse form of the disk bound (upper)."""
        sig, span = self.sigma, self.radius - self.sigma
        out = []
        for _ in range(self.n_quad):
            out += [
                (0.0, math.log1p(2.0 * span / sig)),
                (0.0, math.log1p((self.radius / sig) ** 2)),
            ]
        if self.odd:
            out.append((0.0, math.log1p(span / sig)))
        return out

    def clip(self, x) -> np.ndarray:
        """Project ``x`` onto the box bounds."""
        lo, hi = np.array(self.bounds()).T
        return np.clip(np.asarray(x, dtype=float), lo, hi)

    def _shifted(self, x):
        """(alpha, beta, gamma) and their derivatives w.r.t. their own variables."""
        x = np.asarray(x, dtype=float)
        sig = self.sigma
        eu = np.exp(x[0 : 2 * self.n_quad : 2])
        ev = np.exp(x[1 : 2 * self.n_quad : 2])
        al, dal = sig * (eu - 1.0), sig * eu
        be, dbe = sig**2 * (ev - 1.0), sig**2 * ev
        if self.odd:
            ew = math.exp(x[-1])
            ga, dga = sig * (ew - 1.0), sig * ew
        else:
            ga = dga = None
        return al, dal, be, dbe, ga, dga

    def factors(self, x) -> tuple[np.ndarray, np.ndarray, float | None]:
        """s-plane coefficients: quadratics :math:`s^2 + a_i s + b_i`, linear :math:`s + c`."""
        al, _, be, _, ga, _ = self._shifted(x)
        sig = self.sigma
        a = al + 2.0 * sig
        b = be + sig * al + sig**2
        c = ga + sig if ga is not None else None
        return a, b, c

    def _factor_polys(self, x) -> list[np.ndarray]:
        a, b, c = self.factors(x)
        polys = [np.array([1.0, ai, bi]) for ai, bi in zip(a, b, strict=True)]
        if c is not None:
            polys.append(np.array([1.0, c]))
        return polys

    def coefficients(self, x) -> np.ndarray:
        """Observer polynomial :math:`\\Delta`, monic, descending coefficients."""
        out = np.ones(1)
        for p in self._factor_polys(x):
            out = np.convolve(out, p)
        return out

    def coefficient_jacobian(self, x) -> np.ndarray:
        """:math:`\\partial \\Delta / \\partial x`, shape ``(n + 1, n)``."""
        polys = self._factor_polys(x)
        _, dal, _, dbe, _, dga = self._shifted(x)
        sig = self.sigma
        J = np.zeros((self.n + 1, self.size))
        for i in range(len(polys)):
            rest = np.ones(1)
            for j, q in enumerate(polys):
                if j != i:
                    rest = np.convolve(rest, q)
            if i < self.n_quad:
                du = np.convolve([dal[i], sig * dal[i]], rest)  # d(a s + b)/du_i
                dv = dbe[i] * rest
                J[-du.size :, 2 * i] = du
                J[-dv.size :, 2 * i + 1] = dv
            else:
                dw = dga * rest
                J[-dw.size :, -1] = dw
        return J

    def log_delta(self, x, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:math:`\\log\\Delta(s)` and its gradient (shape ``(n, len(s))``), from the factors."""
        a, b, c = self.factors(x)
        _, dal, _, dbe, _, dga = self._shifted(x)
        sig = self.sigma
        out = np.zeros(s.shape, dtype=complex)
        grad = np.zeros((self.size, s.size), dtype=complex)
        for i in range(self.n_quad):
            q = s * s + a[i] * s + b[i]
            out += np.log(q)
            grad[2 * i] = dal[i] * (s + sig) / q
            grad[2 * i + 1] = dbe[i] / q
        if c is not None:
            lin = s + c
            out += np.log(lin)
            grad[-1] = dga / lin
        return out, grad

    def poles(self, x) -> np.ndarray:
        """Roots of :math:`\\Delta` from the factors (no eigenvalue problem)."""
        a, b, c = self.factors(x)
        roots = []
        for ai, bi in zip(a, b, strict=True):
            sq = np.sqrt(complex(ai * ai / 4.0 - bi))
            roots += [-ai / 2.0 + sq, -ai / 2.0 - sq]
        if c is not None:
            roots.append(-c)
        return np.array(roots, dtype=complex)

    def disk(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Constraints ``g(x) >= 0`` equivalent to :math:`|\\lambda| \\le R`, and their Jacobian.

        For :math:`s^2 + a s + b` (Schur-Cohn on :math:`s = Rz`): :math:`1 - b/R^2 \\ge 0`
        and :math:`1 - a/R + b/R^2 \\ge 0`; the first-order factor is a box bound.
        """
        a, b, _ = self.factors(x)
        _, dal, _, dbe, _, _ = self._shifted(x)
        R, sig = self.radius, self.sigma
        g = np.zeros(2 * self.n_quad)
        J = np.zeros((2 * self.n_quad, self.size))
        for i in range(self.n_quad):
            da_du, db_du, db_dv = dal[i], sig * dal[i], dbe[i]
            g[2 * i] = 1.0 - b[i] / R**2
            J[2 * i, 2 * i] = -db_du / R**2
            J[2 * i, 2 * i + 1] = -db_dv / R**2
            g[2 * i + 1] = 1.0 - a[i] / R + b[i] / R**2
            J[2 * i + 1, 2 * i] = -da_du / R + db_du / R**2
            J[2 * i + 1, 2 * i + 1] = db_dv / R**2
        return g, J

    def _from_shifted(self, quads, lin) -> np.ndarray:
        sig = self.sigma
        x = []
        for al, be in quads:
            x += [math.log1p(max(al, 0.0) / sig), math.log1p(max(be, 0.0) / sig**2)]
        if self.odd:
            x.append(math.log1p(max(lin, 0.0) / sig))
        return self.clip(x)

    def from_poles(self, poles) -> np.ndarray:
        """Variables of a pole set (conjugate pairs, then adjacent real roots, paired).

        Poles right of :math:`-\\sigma` or outside the disk are moved onto the boundary
        (the result is projected onto the box bounds).
        """
        p = np.asarray(poles, dtype=complex).ravel()
        if p.size != self.n:
            raise ConfigError("poles", f"expected {self.n} poles, got {p.size}")
        tol = 1e-9
        cplx = sorted((z for z in p if z.imag > tol * max(1.0, abs(z))), key=lambda z: z.real)
        real = sorted(z.real for z in p if abs(z.imag) <= tol * max(1.0, abs(z)))
        if 2 * len(cplx) + len(real) != self.n or (len(real) % 2 == 1) != self.odd:
            raise ConfigError("poles", "complex poles must come in conjugate pairs")
        sig = self.sigma
        # Shift to p = s + sigma and clamp to the half-plane Re p <= 0.
        quads = []
        for z in cplx:
            re = min(z.real + sig, 0.0)
            quads.append((-2.0 * re, re * re + z.imag**2))
        shifted = [min(r + sig, 0.0) for r in real]
        lin = None
        if self.odd:
            lin = -shifted.pop(0)  # the fastest real pole is the first-order factor
        for k in range(0, len(shifted), 2):
            r1, r2 = shifted[k], shifted[k + 1]
            quads.append((-(r1 + r2), r1 * r2))
        return self._from_shifted(quads, lin)

    def random(self, rng: np.random.Generator, n_try: int = 200) -> np.ndarray:
        """A random point inside the disk: log-uniform natural frequencies, random damping."""
        span = self.radius - self.sigma
        x = self.clip(np.zeros(self.size))
        for _ in range(n_try):
            quads = []
            for _ in range(self.n_quad):
                om = math.exp(rng.uniform(0.0, math.log(span)))
                zeta = math.exp(rng.uniform(math.log(0.05), math.log(5.0)))
                quads.append((2.0 * zeta * om, om * om))
            lin = math.exp(rng.uniform(0.0, math.log(span))) if self.odd else None
            x = self._from_shifted(quads, lin)
            if self.n_quad == 0 or np.all(self.disk(x)[0] >= 0):
                return x
        return x  # pragma: no cover - practically unreachable


# --------------------------------------------------------------------------- nlp on a grid


#: Grid-constraint violation (log units) below which a point counts as feasible.
FEAS_TOL = 1e-6
#: Margin (log units) at which phase I stops: every constraint holds by ~5 %.
_RESTORE_MARGIN = 0.05
#: Trust-box radii (log-scaled variables) of the active-set loop: beyond the largest the
#: box is dropped, below the smallest the loop stops.
_TRUST_MAX, _TRUST_MIN = 8.0, 1e-3
#: Stride of the grid skeleton always passed to SLSQP (see ``GridNLP.active_points``).
_SKELETON = 16
#: ``log|W_u T_d|`` assigned to every grid point when the sampled loop is unstable.
_UNSTABLE_LOG = 5.0


class GridNLP:
    """Epigraph form of (38) on a frequency grid, with analytic gradients.

    Variables ``z = [x, tau]``; minimize ``tau`` subject to, at grid frequencies,
    ``log|W_p(1-Q)| <= tau`` (band), ``log|W_p(1-Q)| <= log gamma`` and
    ``log|W_u T| <= log(1 - margin)`` (whole grid), and the disk bound. A problem with a
    ``sampled`` section adds ``log|W_u T_d(e^{j w dt})| <= log(1 - margin)`` at the grid
    frequencies below the Nyquist frequency (the sampled (24b), family ``wutd``); its
    responses come from :class:`dob_env.analysis.sampled.SampledLoop` and its gradients by
    forward differences in the pole coordinates (the sampled loop has no closed form in
    the observer polynomial: the observer enters through a matrix exponential).

    SLSQP sees only an *active set* of grid points (local maxima of each constrained
    response near its bound, with their neighbours); after each solve the whole grid is
    checked and new local maxima join the set until none is missing. This keeps the
    quadratic subproblems small while the grid stays dense.
    """

    def __init__(self, problem, loop, pmap, param, grid: FrequencyGrid):
        self.problem, self.loop, self.pmap, self.param = problem, loop, pmap, param
        self.grid = grid
        lo, hi = problem.band_hz
        w = grid.omega
        self.band = (w >= TWO_PI * lo * (1 - 1e-12)) & (w <= TWO_PI * hi * (1 + 1e-12))
        self.band_idx = np.flatnonzero(self.band)
        self.s = 1j * w
        self.D = pmap.quotient_matrix()
        self.log_wp = np.log(np.abs(grid.wp))
        self.log_dw = np.log(grid.delta_w)
        self.log_wu = math.log(loop.Wu)
        self.log_gamma = math.log(problem.gamma)
        self.log_wut_max = math.log(1.0 - problem.solver.wu_t_margin)
        self._cache_key = None
        self._cache = None
        self.sampled = problem.sampled
        if self.sampled is not None:
            self.theta = w * self.sampled.dt
            self.sidx = np.flatnonzero(self.theta < math.pi * (1.0 - 1e-9))
        else:
            self.theta = np.zeros(0)
            self.sidx = np.zeros(0, dtype=int)
        self._scache: dict = {}
        self.corners = () if self.sampled is None else self.sampled.stability
        self.log_rho_max = math.log(1.0 - self.sampled.stability_margin) if self.corners else 0.0
        self._rcache: dict = {}

    def with_grid(self, grid: FrequencyGrid) -> GridNLP:
        """The same problem on another grid."""
        return GridNLP(self.problem, self.loop, self.pmap, self.param, grid)

    # responses ---------------------------------------------------------------
    def responses(self, x, idx: np.ndarray | None = None):
        """``log|Wp(1-Q)|``, ``log|Wu T|`` at grid points ``idx`` (all if None), and gradients.

        Returns arrays ``wps, dwps, wut, dwut`` of shapes ``(k,)``, ``(n, k)``.
        """
        x = np.asarray(x, dtype=float)
        key = (x.tobytes(), None if idx is None else idx.tobytes())
        if key == self._cache_key:
            return self._cache
        sl = slice(None) if idx is None else idx
        p = self.param
        s = self.s[sl]
        coeffs = p.coefficients(x)
        jac_c = p.coefficient_jacobian(x)
        r = self.D @ coeffs
        dr = self.D @ jac_c  # (n_p + 1, n)
        vander = s[None, :] ** np.arange(r.size - 1, -1, -1)[:, None]  # (n_p + 1, k)
        r_s = r @ vander
        dr_s = dr.T @ vander
        logd, dlogd = p.log_delta(x, s)
        logF = self.log_dw[sl] + np.log(r_s) - logd
        dlogF = dr_s / r_s - dlogd
        F = np.exp(logF)
        s0 = self.grid.s0[sl]
        T = 1.0 - s0 * F
        wps = self.log_wp[sl] + logF.real
        absT = np.abs(T)
        if not (np.all(np.isfinite(wps)) and np.all(np.isfinite(absT))):
            raise NonFiniteError("synthesis", "non-finite frequency response on the grid")
        wut = self.log_wu + np.log(np.maximum(absT, 1e-300))
        dwut = np.real((-s0 * F) * dlogF / T)
        self._cache_key = key
        self._cache = (wps, dlogF.real, wut, dwut)
        return self._cache

    @property
    def n_sampled_models(self) -> int:
        """How many sampled loops carry the sampled (24b) (``sampled.wu_t_model``)."""
        return 0 if self.sampled is None else len(self.sampled.gravity_models)

    def _log_wutd(self, x, idx: np.ndarray) -> np.ndarray:
        """``log|W_u T_d|`` of the sampled loop(s) at grid indices ``idx`` (cached per ``x``).

        With several loops (``sampled.wu_t_model: both``) the rows of each follow one
        another: ``(n_sampled_models * idx.size,)``.
        """
        key = (np.asarray(x, dtype=float).tobytes(), idx.tobytes())
        out = self._scache.get(key)
        if out is None:
            if len(self._scache) > 64:
                self._scache.clear()
            L = self.pmap.gain(self.param.coefficients(x))
            parts = []
            for loop in sampled_loops_24b(self.problem, L):
                if loop.spectral_radius() >= 1.0:
                    parts.append(np.full(idx.size, _UNSTABLE_LOG))
                else:
                    r = loop.wu_t_response(self.theta[idx])
                    parts.append(np.log(np.maximum(r, 1e-300)))
            out = np.concatenate(parts)
            self._scache[key] = out
        return out

    def sampled_responses(self, x, idx: np.ndarray | None = None, *, gradient: bool = True):
        """``log|W_u T_d|`` at grid indices ``idx`` (default: all below Nyquist) and its gradient.

        Returns ``(values (k,), gradient (n, k) or None)``; the gradient is by forward
        differences of step ``1e-6 max(1, |x_i|)``.
        """
        x = np.asarray(x, dtype=float)
        idx = self.sidx if idx is None else np.asarray(idx, dtype=int)
        f0 = self._log_wutd(x, idx)
        if not gradient:
            return f0, None
        return f0, _forward_differences(lambda xp: self._log_wutd(xp, idx), x, f0)

    def _log_rho(self, x) -> np.ndarray:
        """``log`` of the spectral radius at each ``sampled.stability`` corner (cached)."""
        key = np.asarray(x, dtype=float).tobytes()
        out = self._rcache.get(key)
        if out is None:
            if len(self._rcache) > 64:
                self._rcache.clear()
            L = self.pmap.gain(self.param.coefficients(x))
            out = np.log(np.array(corner_radii(self.problem, L)))
            self._rcache[key] = out
        return out

    def stability_responses(self, x, *, gradient: bool = True):
        """``log rho`` at the corners and its gradient ``(n, corners)`` (forward differences)."""
        x = np.asarray(x, dtype=float)
        f0 = self._log_rho(x)
        if not gradient:
            return f0, None
        return f0, _forward_differences(self._log_rho, x, f0)

    def sampled_peak(self, x) -> float:
        """Grid peak of :math:`W_u |T_d|` (``nan`` without a ``sampled`` section)."""
        if self.sampled is None or self.sidx.size == 0:
            return math.nan
        return float(np.exp(np.max(self.sampled_responses(x, gradient=False)[0])))

    def peaks(self, x) -> tuple[float, float, float]:
        """Grid peaks: band objective, ``||Wu T||``, ``||Wp (1-Q)||``."""
        wps, _, wut, _ = self.responses(x)
        return (
            float(np.exp(np.max(wps[self.band]))),
            float(np.exp(np.max(wut))),
            float(np.exp(np.max(wps))),
        )

    def violation(self, x) -> float:
        """Largest violation of the grid constraints (log units) and of the disk bound."""
        wps, _, wut, _ = self.responses(x)
        v = max(np.max(wps) - self.log_gamma, np.max(wut) - self.log_wut_max, 0.0)
        if self.param.n_quad:
            v = max(v, float(-np.min(self.param.disk(x)[0])))
        if self.sampled is not None and self.sidx.size:
            wutd = self.sampled_responses(x, gradient=False)[0]
            v = max(v, float(np.max(wutd)) - self.log_wut_max)
        if self.corners:
            v = max(
                v, float(np.max(self.stability_responses(x, gradient=False)[0])) - self.log_rho_max
            )
        return float(v)

    # active set ----------------------------------------------------------------
    @staticmethod
    def _local_max(f: np.ndarray, floor: float) -> np.ndarray:
        """Indices of local maxima of ``f`` (plateau-safe) at or above ``floor``, +- 1."""
        if f.size == 1:
            return np.zeros(1, dtype=int)
        left = np.concatenate([[True], f[1:] >= f[:-1]])
        right = np.concatenate([f[:-1] >= f[1:], [True]])
        peak = np.flatnonzero(left & right & (f >= floor))
        near = np.concatenate([peak - 1, peak, peak + 1])
        return np.unique(np.clip(near, 0, f.size - 1))

    def active_points(self, x, tau_floor: float = 1.0) -> dict[str, np.ndarray]:
        """Grid indices SLSQP should see at ``x``, per constraint family.

        The local maxima near each bound (with neighbours) plus a fixed skeleton of every
        ``_SKELETON``-th grid point, which keeps SLSQP from stepping far into regions the
        local maxima do not describe.
        """
        wps, _, wut, _ = self.responses(x)
        fb = wps[self.band]
        skel = np.arange(0, wps.size, _SKELETON)
        act = {
            "band": np.union1d(
                self.band_idx[self._local_max(fb, np.max(fb) - tau_floor)],
                self.band_idx[:: _SKELETON // 2],
            ),
            "wps": np.union1d(self._local_max(wps, self.log_gamma - tau_floor), skel),
            "wut": np.union1d(self._local_max(wut, self.log_wut_max - tau_floor), skel),
        }
        if self.sampled is not None:
            wutd = self.sampled_responses(x, gradient=False)[0]
            wutd = wutd.reshape(self.n_sampled_models, -1).max(axis=0)  # the worst loop
            local = self.sidx[self._local_max(wutd, self.log_wut_max - tau_floor)]
            act["wutd"] = np.union1d(local, self.sidx[::_SKELETON])
        else:
            act["wutd"] = np.zeros(0, dtype=int)
        return act

    # SLSQP --------------------------------------------------------------------
    def _box(self, x0, radius):
        """Variable bounds intersected with the trust box ``|x - x0| <= radius``."""
        box = self.param.bounds()
        if radius is None:
            return box
        return [
            (max(lo, xi - radius), min(hi, xi + radius))
            for (lo, hi), xi in zip(box, x0, strict=True)
        ]

    def _slsqp(
        self, x0, act: dict[str, np.ndarray], *, max_iter, ftol, path, restore=False, radius=None
    ):
        """One SLSQP run on the active set ``act``.

        ``restore=False``: the epigraph problem, ``z = [x, tau]``. ``restore=True``: phase I,
        minimize the largest violation ``t`` of the constraints (24b), (24c) and the disk,
        ``z = [x, t]``, stopping once every one holds with margin ``_RESTORE_MARGIN``.
        """
        continuous = {k: v for k, v in act.items() if k != "wutd"}
        allidx = np.unique(np.concatenate(list(continuous.values())))
        pos = {k: np.searchsorted(allidx, v) for k, v in continuous.items()}
        sidx = act.get("wutd", np.zeros(0, dtype=int))
        disk = self.param.n_quad > 0
        slack = 1.0 if restore else 0.0  # weight of z[-1] in the constraint rows

        def cons(z):
            x, t = z[:-1], z[-1]
            wps, _, wut, _ = self.responses(x, allidx)
            parts = [
                self.log_gamma - wps[pos["wps"]] + slack * t,
                self.log_wut_max - wut[pos["wut"]] + slack * t,
            ]
            if not restore:
                parts.insert(0, t - wps[pos["band"]])
            if disk:
                parts.append(self.param.disk(x)[0] + slack * t)
            if sidx.size:
                wutd = self.sampled_responses(x, sidx, gradient=False)[0]
                parts.append(self.log_wut_max - wutd + slack * t)
            if self.corners:
                rho = self.stability_responses(x, gradient=False)[0]
                parts.append(self.log_rho_max - rho + slack * t)
            return np.concatenate(parts)

        def cons_jac(z):
            x = z[:-1]
            _, dwps, _, dwut = self.responses(x, allidx)
            nw, nt = pos["wps"].size, pos["wut"].size
            blocks = [
                np.hstack([-dwps[:, pos["wps"]].T, np.full((nw, 1), slack)]),
                np.hstack([-dwut[:, pos["wut"]].T, np.full((nt, 1), slack)]),
            ]
            if not restore:
                nb = pos["band"].size
                blocks.insert(0, np.hstack([-dwps[:, pos["band"]].T, np.ones((nb, 1))]))
            if disk:
                Jd = self.param.disk(x)[1]
                blocks.append(np.hstack([Jd, np.full((Jd.shape[0], 1), slack)]))
            if sidx.size:
                dwutd = self.sampled_responses(x, sidx)[1]
                blocks.append(np.hstack([-dwutd.T, np.full((dwutd.shape[1], 1), slack)]))
            if self.corners:
                drho = self.stability_responses(x)[1]
                blocks.append(np.hstack([-drho.T, np.full((drho.shape[1], 1), slack)]))
            return np.vstack(blocks)

        wps0, _, wut0, _ = self.responses(x0, allidx)
        if restore:
            wutd0 = (
                self.sampled_responses(x0, sidx, gradient=False)[0] if sidx.size else np.zeros(0)
            )
            rho0 = self.stability_responses(x0, gradient=False)[0] if self.corners else np.zeros(0)
            t0 = max(
                float(np.max(wps0[pos["wps"]], initial=-np.inf)) - self.log_gamma,
                float(np.max(wut0[pos["wut"]], initial=-np.inf)) - self.log_wut_max,
                float(np.max(wutd0, initial=-np.inf)) - self.log_wut_max,
                float(np.max(rho0, initial=-np.inf)) - self.log_rho_max,
                float(-np.min(self.param.disk(x0)[0])) if disk else -np.inf,
                0.0,
            )
            t_bounds = (-_RESTORE_MARGIN, max(50.0, 2 * t0))
        else:
            t0 = float(np.max(wps0[pos["band"]]))
            t_bounds = (-80.0, 20.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            res = minimize(
                lambda z: z[-1],
                np.concatenate([x0, [t0]]),
                jac=lambda z: np.concatenate([np.zeros(z.size - 1), [1.0]]),
                method="SLSQP",
                bounds=[*self._box(x0, radius), t_bounds],
                constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                callback=lambda z: path.append(np.array(z[:-1])),
                options={"maxiter": max_iter, "ftol": ftol},
            )
        return self.param.clip(res.x[:-1]), int(res.nit)

    def _merit(self, x, restore: bool) -> float:
        """What a round minimizes: grid violation (phase I) or grid band peak (phase II)."""
        if restore:
            return self.violation(x)
        wps = self.responses(x)[0]
        return float(np.max(wps[self.band]))

    def _rounds(self, x, act, *, max_iter, ftol, max_rounds, path, restore):
        """Active-set and trust-region loop around :meth:`_slsqp`; returns ``(x, nit)``.

        Each round solves on the current active set. A trial more violated than ``x`` on
        the whole grid (it met points it never saw, e.g. a sharp resonance between grid
        points, or SLSQP failed) is rejected, and the next rounds stay in a box
        ``|z - x| <= radius`` (log-scaled variables) a quarter of the rejected step; an
        accepted trial on the box edge doubles the radius. The loop ends when a trial
        inside the box finds no new active points.
        """
        nit = 0
        radius = None  # no trust box until a trial is rejected
        for _ in range(max_rounds):
            trial_path: list[np.ndarray] = []
            trial, k = self._slsqp(
                x,
                act,
                max_iter=max_iter,
                ftol=ftol,
                path=trial_path,
                restore=restore,
                radius=radius,
            )
            nit += k
            new = self.active_points(trial)
            grew = False
            for key in act:
                merged = np.union1d(act[key], new[key])
                grew = grew or merged.size > act[key].size
                act[key] = merged
            step = float(np.max(np.abs(trial - x)))
            limit = max(self.violation(x), FEAS_TOL)
            if self.violation(trial) <= limit:
                x = trial
                path.extend(trial_path)
                if radius is not None and step >= 0.99 * radius:
                    radius = 2.0 * radius if 2.0 * radius < _TRUST_MAX else None
                    continue
                if not grew:
                    break
                continue
            # Rejected: keep the best iterate of the run that is acceptable on the whole
            # grid (progress made before SLSQP met unseen points), and shrink the box.
            best, best_key = None, self._merit(x, restore)
            for i, z in enumerate(trial_path):
                if self.violation(z) <= limit and self._merit(z, restore) < best_key:
                    best, best_key = i, self._merit(z, restore)
            if best is not None:
                path.extend(trial_path[: best + 1])
                step = float(np.max(np.abs(trial_path[best] - x)))
                x = trial_path[best]
            radius = 0.25 * (step if radius is None else min(radius, step))
            if radius < _TRUST_MIN:
                break
        return x, nit

    def solve(self, x0, *, max_iter: int, ftol: float, max_rounds: int = 60):
        """SLSQP from ``x0`` with the active-set loop; returns ``(x, nit, path)``.

        An infeasible start first goes through phase I (:meth:`_slsqp` with
        ``restore=True``), which SLSQP handles far more reliably than an infeasible
        epigraph problem. ``path`` lists the iterates (for the history of Fig. 5).
        """
        x = self.param.clip(x0)
        path = [x.copy()]
        act = self.active_points(x)
        nit = 0
        kw = {"max_iter": max_iter, "ftol": ftol, "max_rounds": max_rounds, "path": path}
        if self.violation(x) > FEAS_TOL:
            x, k = self._rounds(x, act, restore=True, **kw)
            nit += k
        x, k = self._rounds(x, act, restore=False, **kw)
        return x, nit + k, path


def base_grid(problem: SynthesisProblem, loop: LoopModel) -> FrequencyGrid:
    """The frequency grid every grid method starts from (sizes from ``problem.solver``).

    ``band_points`` log-spaced points over the objective band, ``wide_points`` over
    ``wide_range_rad_s`` for the whole-axis constraints (24b), (24c), and 41 points within
    10 % of every lightly damped exo mode and of the plant resonance.
    """
    opt = problem.solver
    lo, hi = problem.band_hz
    band = np.geomspace(TWO_PI * lo, TWO_PI * hi, opt.band_points)
    wide = np.geomspace(*opt.wide_range_rad_s, opt.wide_points)
    # Resolve the lightly damped exo modes and the plant resonance. An undamped mode's own
    # frequency is left out: there 1 - Q is exactly 0 (the internal model), log|.| = -inf.
    special = [(m.omega, m.zeta == 0.0) for m in problem.exo.modes]
    special.append(
        (math.sqrt(problem.plant.k / problem.plant.J) if problem.plant.k > 0 else 1.0, False)
    )
    ratios = np.linspace(0.9, 1.1, 41)
    off_center = ratios[np.abs(ratios - 1.0) > 1e-6]
    local = np.concatenate([w * (off_center if undamped else ratios) for w, undamped in special])
    return FrequencyGrid(loop, np.concatenate([band, wide, local]))


def exact_peaks(
    problem: SynthesisProblem, loop: LoopModel, L
) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """Exact peaks and their frequencies [rad/s] of a gain, by :func:`peak_gain`.

    Returns ``((band objective (38), w), (||Wu T||, w), (||Wp(1-Q)||, w))``: the values a
    method's grid peaks are checked against.
    """
    lo, hi = problem.band_hz
    wps_sys = loop.Wp_S(L)
    band = peak_gain(wps_sys, (TWO_PI * lo, TWO_PI * hi))
    wut = peak_gain(loop.T(L))
    wps = peak_gain(wps_sys)
    return (
        (band.value, band.frequency),
        (loop.Wu * wut.value, wut.frequency),
        (wps.value, wps.frequency),
    )


@contextlib.contextmanager
def single_threaded_blas():
    """Limit BLAS to one thread while a method runs (a context manager).

    The matrices here are tiny: threads only add wake-up latency to the many small solves,
    worst on a shared machine. Without ``threadpoolctl`` this is a no-op.
    """
    if threadpool_limits is None:  # pragma: no cover - optional
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield
