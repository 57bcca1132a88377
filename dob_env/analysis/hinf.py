"""Exact H-infinity norms (SLICOT AB13DD) and band-limited peak gains (Hamiltonian level sets).

- :func:`hinf_norm` and :func:`peak_gain` without a band: SLICOT's ``AB13DD`` (through
  ``slycot``, called directly: it returns the peak frequency, which python-control's
  ``norm(sys, "inf")`` drops), for continuous- and discrete-time systems;
- :func:`peak_gain` over a band: the Boyd-Balakrishnan / Bruinsma-Steinbuch level-set
  iteration restricted to the band, which no library offers (the objective (38) of the
  synthesis is such a peak);
- :func:`gain_crossings`: the frequencies where the gain crosses a level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.linalg import lapack

from dob_env.analysis.hinf_kernel import compiled
from dob_env.errors import ConfigError, NonFiniteError, check_finite

__all__ = ["PeakGain", "gain_crossings", "hinf_norm", "is_stable", "peak_gain"]


@dataclass(frozen=True)
class PeakGain:
    """Result of :func:`peak_gain` / :func:`hinf_norm`.

    Attributes
    ----------
    value : float
        Peak of the largest singular value over the band (``inf`` if an undamped pole lies in
        the band, or for :func:`hinf_norm` if the system is unstable).
    frequency : float
        A frequency [rad/s] where the peak is attained (``inf`` for the feed-through at
        infinite frequency); for a discrete-time system with sample time ``dt``, the
        frequency of :math:`z = e^{j \\omega\\, dt}`, in ``[0, pi/dt]``.
    stable : bool
        Whether every pole has a negative real part (lies inside the unit circle for a
        discrete-time system).
    iterations : int
        Hamiltonian eigenvalue problems solved (over a band: the level-set iteration; over
        all frequencies: those that certified SLICOT AB13DD's peak, usually one).
    """

    value: float
    frequency: float
    stable: bool
    iterations: int


def _system(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """``(A, B, C, D, dt)`` of a python-control system (``dt = 0``: continuous time).

    The matrices are C-contiguous float arrays (as the compiled kernels take them).

    ``dt=True`` (a discrete-time system of unspecified sample time) counts as ``dt = 1``:
    frequencies are then in rad per sample.
    """
    if isinstance(sys, ct.TransferFunction):
        sys = ct.tf2ss(sys)
    if not isinstance(sys, ct.StateSpace):
        raise ConfigError("sys", f"expected a python-control LTI system, got {type(sys).__name__}")
    dt = 0.0 if sys.isctime() else (1.0 if sys.dt is True else float(sys.dt))
    A, B, C, D = (np.ascontiguousarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    # one sum per matrix is finite when every entry is (NaN and inf propagate); only when it
    # is not (or overflows) is each matrix checked, naming the first with a bad entry
    if not math.isfinite(float(A.sum()) + float(B.sum()) + float(C.sum()) + float(D.sum())):
        for name, M in zip("ABCD", (A, B, C, D), strict=True):
            check_finite(f"sys.{name}", M)
    return A, B, C, D, dt


def _eigvals(M: np.ndarray) -> np.ndarray:
    """Eigenvalues of a real square matrix: LAPACK ``dgeev`` without eigenvectors.

    Called directly (``scipy.linalg.lapack``): on the 8- to 16-state matrices of the loops,
    ``numpy.linalg.eigvals``' conversions cost as much as the factorization.
    """
    if M.shape[0] == 0:
        return np.zeros(0, complex)
    wr, wi, _, _, info = lapack.dgeev(M, compute_vl=0, compute_vr=0)
    if info:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info {info})")
    return wr + 1j * wi


def _matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of a continuous-time system (the Hamiltonian routines need one)."""
    A, B, C, D, dt = _system(sys)
    if dt:
        raise ConfigError("sys", "only continuous-time systems are supported")
    return A, B, C, D


#: Poles with ``|Re p| <= _AXIS_TOL * max(1, |p|)`` are taken to lie on the imaginary axis.
_AXIS_TOL = 1e-12


def _on_axis(poles: np.ndarray) -> np.ndarray:
    """Mask of the poles that lie on the imaginary axis up to rounding."""
    return np.abs(poles.real) <= _AXIS_TOL * np.maximum(1.0, np.abs(poles))


def _on_boundary(poles: np.ndarray, dt: float) -> np.ndarray:
    """Mask of the poles on the stability boundary (the unit circle when ``dt > 0``)."""
    if not dt:
        return _on_axis(poles)
    return np.abs(np.abs(poles) - 1.0) <= _AXIS_TOL


def _stable(poles: np.ndarray, dt: float, margin: float = 0.0) -> bool:
    if poles.size == 0:
        return True
    if np.any(_on_boundary(poles, dt)):
        return False
    if not dt:
        return bool(np.max(poles.real) < -margin)
    return bool(np.max(np.abs(poles)) < math.exp(-margin * dt))


def is_stable(sys, margin: float = 0.0) -> bool:
    """True when every pole of ``sys`` has real part ``< -margin``.

    For a discrete-time system with sample time ``dt``: every pole has
    :math:`|z| < e^{-\\mathrm{margin}\\, dt}` (the image of that half-plane). A pole on the
    boundary up to rounding (``|Re p| <= 1e-12 max(1, |p|)``, or ``||z| - 1| <= 1e-12``)
    counts as unstable even if its computed real part is a tiny negative number.
    """
    A, _, _, _, dt = _system(sys)
    return _stable(_eigvals(A), dt, margin)


def _ab13dd(A, B, C, D, dt: float, tol: float) -> tuple[float, float]:
    """``(L-infinity norm, peak frequency [rad/s])`` by SLICOT AB13DD (``slycot.ab13dd``).

    The system must have no pole on the stability boundary (its norm is then infinite).
    """
    from slycot import ab13dd

    n = A.shape[0]
    p, m = D.shape
    if n == 0:  # AB13DD takes no empty matrices; a static gain peaks everywhere
        return float(np.linalg.norm(D, 2)) if D.size else 0.0, 0.0
    gpeak, fpeak = ab13dd(
        "D" if dt else "C",
        "I",  # E = identity
        "S",  # balance (A, B, C) first, as python-control's linfnorm does
        "D" if np.any(D) else "Z",
        n,
        m,
        p,
        A,
        np.eye(n),
        B,
        C,
        D,
        tol,
    )
    gpeak, fpeak = float(gpeak), float(fpeak)
    if dt and math.isfinite(fpeak):
        fpeak /= dt
    return gpeak, fpeak


def _linf(sys, tol: float, certify: bool = True) -> PeakGain:
    """The L-infinity peak of ``sys`` (continuous or discrete time) by AB13DD."""
    A, B, C, D, dt = _system(sys)
    if A.shape[0]:
        wr, wi, info, boundary, stable = compiled()[0](A, dt > 0, _AXIS_TOL)
        if info:
            raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info {info})")
        if boundary >= 0:
            p = complex(wr[boundary], wi[boundary])
            w = abs(p.imag) if not dt else abs(np.angle(p)) / dt
            return PeakGain(math.inf, float(w), False, 0)
    else:
        stable = True
    gpeak, fpeak = _ab13dd(A, B, C, D, dt, tol)
    if A.shape[0] == 0 or not certify:
        return PeakGain(gpeak, fpeak, stable, 0)
    value, frequency, iterations = _certified(A, B, C, D, dt, gpeak, fpeak, tol)
    return PeakGain(value, frequency, stable, iterations)


def _sigma_max(A, B, C, D, w: np.ndarray) -> np.ndarray:
    """Largest singular value of ``C (jwI - A)^{-1} B + D`` at each frequency (inf -> D).

    A frequency on a pole (``jwI - A`` exactly singular) gives ``inf``. Up to
    :data:`_FEW` frequencies are solved one by one with LAPACK ``zgesv`` (the level sets
    evaluate one to a few midpoints, where NumPy's batched solve costs mostly its set-up),
    more in one batched solve.
    """
    w = np.asarray(w, dtype=float)
    n = A.shape[0]
    if n == 0:
        return np.full(w.shape, _d_norm(D))
    if w.shape == (1,) and math.isfinite(w[0]):  # one frequency: one zgesv, no masks
        M = A.astype(complex)
        M *= -1.0
        M.flat[:: n + 1] += 1j * w[0]
        _, _, X, info = lapack.zgesv(M, B)
        return np.array([math.inf]) if info > 0 else _norm2((C @ X + D)[None])
    out = np.empty(w.shape)
    finite = np.isfinite(w)
    if not finite.all():
        out[~finite] = _d_norm(D)
        if not finite.any():
            return out
    wf = w[finite]
    k = wf.size
    M = np.empty((k, n, n), dtype=complex)
    M[:] = -A
    M.reshape(k, n * n)[:, :: n + 1] += 1j * wf[:, None]  # jw I - A, every frequency at once
    if k <= _FEW:
        X = np.empty((k, *B.shape), dtype=complex)
        bad = np.zeros(k, dtype=bool)
        for i in range(k):
            _, _, X[i], info = lapack.zgesv(M[i], B)
            bad[i] = info > 0  # an exactly singular jw I - A: w is a pole
        if bad.any():
            X[bad] = 0.0
    else:
        try:  # one batched solve for all frequencies
            X, bad = np.linalg.solve(M, B), None
        except np.linalg.LinAlgError:  # a frequency sits on a pole: do them one by one
            X = np.empty((k, *B.shape), dtype=complex)
            bad = np.zeros(k, dtype=bool)
            for i in range(k):
                try:
                    X[i] = np.linalg.solve(M[i], B)
                except np.linalg.LinAlgError:
                    X[i], bad[i] = 0.0, True
    sig = _norm2(C @ X + D)
    if bad is not None:
        sig[bad] = math.inf
    out[finite] = sig
    return out


#: Frequencies up to which :func:`_sigma_max` solves one by one (LAPACK ``zgesv``).
_FEW = 8


def _norm2(G: np.ndarray) -> np.ndarray:
    """Spectral norm of each matrix in a stack ``(k, p, m)``."""
    if G.shape[1:] == (1, 1):
        return np.abs(G[:, 0, 0])
    return np.linalg.norm(G, 2, axis=(1, 2))


def _d_norm(D: np.ndarray) -> float:
    """Spectral norm of the feed-through ``D`` (its modulus for a SISO system)."""
    if D.shape == (1, 1):
        return abs(float(D[0, 0]))
    return float(np.linalg.norm(D, 2)) if D.size else 0.0


class _Hamiltonians:
    """The Hamiltonians ``H(gamma)`` of one system, built from parts computed once.

    ``H(gamma)`` has an eigenvalue ``j w`` exactly when ``gamma`` is a singular value of
    ``G(j w)``; with ``R = D^T D - gamma^2 I`` and ``S = D D^T - gamma^2 I``,

    .. math::
        H = \\begin{bmatrix} A - B R^{-1} D^T C & -\\gamma B R^{-1} B^T \\\\
            \\gamma C^T S^{-1} C & -(A - B R^{-1} D^T C)^T \\end{bmatrix}.

    ``B B^T`` and ``C^T C`` (and ``B C`` of a SISO system) do not depend on gamma; for
    ``D = 0`` and for a SISO system ``R`` and ``S`` are scalars, so each level costs a few
    scaled copies (``tests/test_hinf.py`` checks the blocks against the formula above).
    """

    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = A, B, C, D
        self.n = A.shape[0]
        p, m = D.shape
        self.scalar = not np.any(D) or (p, m) == (1, 1)  # R = S = (d^2 - gamma^2) I
        self.d = float(D[0, 0]) if (p, m) == (1, 1) else 0.0
        self.BBt, self.CtC = B @ B.T, C.T @ C
        self.BC = B @ C if (p, m) == (1, 1) else None

    def __call__(self, gamma: float) -> np.ndarray:
        """``H(gamma)`` as a new ``(2n, 2n)`` Fortran-ordered array."""
        A, n = self.A, self.n
        H = np.empty((2 * n, 2 * n), order="F")
        if self.scalar:
            r = self.d * self.d - gamma * gamma  # R = S = r (scalar or times the identity)
            H11 = A - (self.d / r) * self.BC if self.d else A
            H[:n, n:] = (-gamma / r) * self.BBt
            H[n:, :n] = (gamma / r) * self.CtC
        else:
            B, C, D = self.B, self.C, self.D
            p, m = D.shape
            Ri = np.linalg.inv(D.T @ D - gamma * gamma * np.eye(m))
            Si = np.linalg.inv(D @ D.T - gamma * gamma * np.eye(p))
            BRi = B @ Ri
            H11 = A - BRi @ (D.T @ C)
            H[:n, n:] = -gamma * (BRi @ B.T)
            H[n:, :n] = gamma * (C.T @ Si @ C)
        H[:n, :n] = H11
        H[n:, n:] = -H11.T
        return H


def _hamiltonian(A, B, C, D, gamma: float) -> np.ndarray:
    """Hamiltonian whose imaginary eigenvalues are the j*w with gamma a singular value of G(jw)."""
    return _Hamiltonians(A, B, C, D)(gamma)


def _imag_axis_frequencies(H: np.ndarray, tol: float) -> np.ndarray:
    """Non-negative imaginary parts of the eigenvalues of ``H`` that lie on the imaginary axis.

    An eigenvalue counts as imaginary when ``|Re lam| <= tol * max(1, |lam|)`` or when
    ``|Re lam|`` is within the rounding perturbation of a nearly double eigenvalue,
    ``sqrt(eps * ||H|| * max(1, |lam|))`` (times a safety factor). Near the peak the two
    crossings of a level almost coincide, and rounding pushes that eigenvalue pair off the
    axis by about this amount; missing them would stop the level-set iteration early.
    Spurious extra frequencies are harmless to callers, which verify them.
    """
    h_norm = float(np.abs(H).sum(axis=0).max())  # ||H||_1
    wr, wi, _, _, info = lapack.dgeev(H, compute_vl=0, compute_vr=0)
    if info:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info {info})")
    scale = np.maximum(1.0, np.hypot(wr, wi))
    near_double = 100.0 * np.sqrt(np.finfo(float).eps * h_norm * scale)
    w = wi[(np.abs(wr) <= np.maximum(tol * scale, near_double)) & (wi >= 0)]
    return np.sort(w)


def gain_crossings(sys, gamma: float, *, tol: float = 1e-7) -> np.ndarray:
    """Frequencies [rad/s] where the largest singular value of ``sys`` equals ``gamma``.

    Exact up to the eigenvalue accuracy: the imaginary-axis eigenvalues of the Hamiltonian.
    """
    A, B, C, D = _matrices(sys)
    gamma = float(gamma)
    if not gamma > 0 or np.linalg.norm(D, 2) >= gamma:
        raise ConfigError("gamma", f"must exceed the feed-through gain {np.linalg.norm(D, 2):.6g}")
    w = _imag_axis_frequencies(_hamiltonian(A, B, C, D, gamma), tol)
    # Keep only true crossings (the eigenvalue test can admit near-imaginary spurious ones).
    if w.size:
        sig = _sigma_max(A, B, C, D, w)
        w = w[np.abs(sig - gamma) <= 1e-5 * gamma]
    return w


def peak_gain(
    sys,
    band: tuple[float, float] | None = None,
    *,
    rtol: float = 1e-9,
    max_iter: int = 60,
) -> PeakGain:
    """Peak of the largest singular value of ``sys(jw)`` over ``w`` in ``band``.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        LTI system: continuous-time, or discrete-time without a band.
    band : (float, float), optional
        Frequency interval [rad/s]; ``None`` means every frequency (the L-infinity norm,
        by SLICOT AB13DD). The upper end may be inf.
    rtol : float
        Relative accuracy of the returned value (AB13DD's tolerance without a band).
    max_iter : int
        Bound on the number of Hamiltonian iterations (over a band).

    Returns
    -------
    PeakGain

    Notes
    -----
    Over a band, the Boyd-Balakrishnan (1990) / Bruinsma-Steinbuch (1990) level-set
    iteration restricted to it: a lower bound gamma is raised to the largest gain at the
    midpoints between the crossings of level ``(1 + 2 rtol) gamma`` inside the band until
    no crossing remains. It converges quadratically and needs no frequency grid. SLICOT's
    AB13DD, which computes the norm over all frequencies (with its peak frequency, which the
    synthesis needs for gradients), takes no band; hence this implementation, used for
    bands only. ``band=(0, inf)`` runs it over every frequency (the tests compare the two).
    """
    if band is None:
        return _linf(sys, rtol)
    A, B, C, D = _matrices(sys)
    lo, hi = float(band[0]), float(band[1])
    if not (0.0 <= lo < hi) or math.isnan(hi):
        raise ConfigError("band", f"expected 0 <= low < high, got {band!r}")
    n = A.shape[0]
    stable = is_stable(sys)
    if n == 0:
        return PeakGain(float(np.linalg.norm(D, 2)), lo, True, 0)
    poles = _eigvals(A)
    on_axis = poles[_on_axis(poles)]
    hit = [float(abs(p.imag)) for p in on_axis if lo <= abs(p.imag) <= hi]
    if hit:
        return PeakGain(math.inf, hit[0], stable, 0)

    gamma, w_peak = _best_candidate(A, B, C, D, poles, lo, hi)
    if gamma == 0.0:
        return PeakGain(0.0, w_peak, stable, 0)
    gamma, w_peak, it = _level_sets(A, B, C, D, lo, hi, gamma, w_peak, rtol, max_iter)
    return PeakGain(gamma, w_peak, stable, it)


def _best_candidate(A, B, C, D, poles, lo: float, hi: float) -> tuple[float, float]:
    """The largest gain among the band edges, the resonant pole frequencies, a log grid."""
    cand = [lo, hi]
    for p in poles:
        wr = abs(p)
        if p.imag != 0 and lo <= wr <= hi:
            cand.append(wr)
        if lo <= abs(p.imag) <= hi:
            cand.append(abs(p.imag))
    glo = max(lo, 1e-3 * (min(np.abs(poles)) + 1e-9))
    ghi = hi if math.isfinite(hi) else 1e3 * (max(np.abs(poles)) + 1.0)
    if ghi > glo:
        cand.extend(np.geomspace(glo, ghi, 40))
    cand = np.unique(np.asarray(cand, dtype=float))
    sig = _sigma_max(A, B, C, D, cand)
    i = int(np.argmax(sig))
    return float(sig[i]), float(cand[i])


def _level_sets(
    A, B, C, D, lo: float, hi: float, gamma: float, w_peak: float, rtol: float, max_iter: int
) -> tuple[float, float, int]:
    """Raise ``gamma``, the gain at ``w_peak``, to the peak over ``[lo, hi]``.

    Each iteration solves the Hamiltonian at level ``(1 + 2 rtol) gamma``: no crossing
    inside the band proves that gamma is the peak to ``2 rtol`` (the loop ends after one
    iteration when it is); otherwise gamma rises to the largest gain at the midpoints
    between the crossings. Returns ``(gamma, w_peak, iterations)``.
    """
    d_norm = _d_norm(D)
    hamiltonian = _Hamiltonians(A, B, C, D)
    it = 0
    while it < max_iter:
        it += 1
        level = (1.0 + 2.0 * rtol) * gamma
        if level <= d_norm:
            level = d_norm * (1.0 + 2.0 * rtol)
        w = _imag_axis_frequencies(hamiltonian(level), 1e-7)
        w = w[(w >= lo) & (w <= hi)]
        if w.size == 0:
            break
        pts = np.unique(np.concatenate([[lo], w, [hi if math.isfinite(hi) else w[-1]]]))
        mids = 0.5 * (pts[:-1] + pts[1:])
        if mids.size == 0:
            break
        sm = _sigma_max(A, B, C, D, mids)
        j = int(np.argmax(sm))
        if sm[j] <= gamma * (1.0 + rtol):
            break
        gamma, w_peak = float(sm[j]), float(mids[j])
    if not math.isfinite(gamma):
        raise NonFiniteError("peak_gain", "frequency response is not finite inside the band")
    return gamma, w_peak, it


def _to_continuous(A, B, C, D):
    """The bilinear image ``s = 2 (z - 1)/(z + 1)`` of a discrete-time system.

    Its gain at :math:`\\omega_c = 2 \\tan(\\theta/2)` is the discrete system's at
    :math:`z = e^{j\\theta}` (python-control's transform for its own discrete norm).
    """
    inv = np.linalg.inv(A + np.eye(A.shape[0]))
    return 2.0 * (A - np.eye(A.shape[0])) @ inv, 2.0 * inv @ B, 2.0 * C @ inv, D - C @ inv @ B


def _certified(A, B, C, D, dt: float, gpeak: float, fpeak: float, rtol: float):
    """AB13DD's peak, checked by the level-set test: ``(value, frequency, iterations)``.

    AB13DD can miss the peak: on badly scaled loops (a kHz observer beside a lightly damped
    exo mode, ``||A|| ~ 2e5``) it returned the feed-through 0.5 for a peak of 0.97 that a
    dense grid, the level sets and python-control's SciPy method all find
    (``tests/test_hinf.py`` keeps that loop). So the gain at AB13DD's frequency starts
    :func:`_level_sets` over every frequency (of the bilinear image for a discrete system):
    one Hamiltonian without crossings above it certifies the value; if AB13DD reports the
    feed-through or a value its frequency does not attain, the poles and a log grid are
    checked first. A wrong peak is thus raised to the true one.

    For a SISO system the iteration runs compiled (:mod:`dob_env.analysis.hinf_kernel`,
    the same steps as :func:`_level_sets`, which runs for MIMO systems).
    """
    if dt:
        A, B, C, D = _to_continuous(A, B, C, D)
        theta = fpeak * dt
        w0 = math.inf if not math.isfinite(fpeak) or theta >= math.pi else 2.0 * math.tan(theta / 2)
    else:
        w0 = fpeak
    siso = D.shape == (1, 1)
    if siso:  # the compiled iteration (every loop of the synthesis is SISO)
        _, gain, level_sets = compiled()
        b, c, d = np.ascontiguousarray(B[:, 0]), np.ascontiguousarray(C[0]), float(D[0, 0])
        A = np.ascontiguousarray(A)
        gamma = gain(A, b, c, d, w0)
    else:
        gamma = float(_sigma_max(A, B, C, D, np.array([w0]))[0])
    d_norm = _d_norm(D)
    if gpeak <= d_norm * (1.0 + 1e-6) or gamma < gpeak * (1.0 - 1e-6):
        g, w = _best_candidate(A, B, C, D, _eigvals(A), 0.0, math.inf)
        if g > gamma:
            gamma, w0 = g, w
    info = 0
    if siso:
        gamma, w0, it, info = level_sets(A, b, c, d, gamma, w0, rtol, 60, d_norm)
    else:
        gamma, w0, it = _level_sets(A, B, C, D, 0.0, math.inf, gamma, w0, rtol, 60)
    if info:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info {info})")
    if not math.isfinite(gamma):
        raise NonFiniteError("peak_gain", "frequency response is not finite inside the band")
    if dt:
        w0 = math.pi / dt if not math.isfinite(w0) else 2.0 * math.atan(w0 / 2.0) / dt
    return gamma, w0, it


def hinf_norm(sys, *, rtol: float = 1e-9, certify: bool = True) -> PeakGain:
    """H-infinity norm and peak frequency of a stable system; ``value = inf`` when unstable.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous-time (``dt = 0``) or discrete-time (``dt > 0``) LTI system.
    rtol : float
        Relative accuracy (SLICOT AB13DD's tolerance).
    certify : bool
        Check AB13DD's peak with one Hamiltonian level-set test and correct it if AB13DD
        missed it (default; the test is compiled, :mod:`dob_env.analysis.hinf_kernel`, and
        the whole certified norm takes about the time of ``control.norm``, which is AB13DD
        alone: ``benchmarks/bench_hinf.py`` times both). ``False`` returns AB13DD's value
        alone, which can be wrong (see Notes).

    Returns
    -------
    PeakGain
        ``value`` :math:`\\|G\\|_\\infty`, ``frequency`` [rad/s] where it is attained
        (:math:`z = e^{j\\omega\\, dt}` in discrete time; ``inf`` for a feed-through
        supremum), ``stable``.

    Notes
    -----
    The L-infinity norm of the frequency response equals the H-infinity norm only for a
    stable system, so stability is checked first; an unstable system reports the frequency
    of its L-infinity peak (or of a pole on the stability boundary). The norm is SLICOT's
    AB13DD (Bruinsma-Steinbuch two-step algorithm) through ``slycot.ab13dd``, as
    python-control's ``linfnorm`` calls it, without its conversions on every call, and its
    peak is then certified by one Hamiltonian level-set test (and corrected when AB13DD
    missed it, which it does on some badly scaled loops: see :func:`_certified`). The value
    is the exact gain at the returned frequency.

    Examples
    --------
    >>> import control as ct
    >>> res = hinf_norm(ct.tf([4.0], [1.0, 0.2, 4.0]))  # 1/(2 zeta sqrt(1 - zeta^2))
    >>> round(res.value, 6), round(res.frequency, 4)
    (10.012523, 1.995)
    """
    res = _linf(sys, rtol, certify)
    if not res.stable:
        return PeakGain(math.inf, res.frequency, False, res.iterations)
    return res
