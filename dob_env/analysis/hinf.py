"""Exact H-infinity and band-limited peak gains by the Boyd-Balakrishnan Hamiltonian method."""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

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
        infinite frequency).
    stable : bool
        Whether every pole has a negative real part.
    iterations : int
        Hamiltonian eigenvalue problems solved.
    """

    value: float
    frequency: float
    stable: bool
    iterations: int


def _matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(sys, ct.TransferFunction):
        sys = ct.tf2ss(sys)
    if not isinstance(sys, ct.StateSpace):
        raise ConfigError("sys", f"expected a python-control LTI system, got {type(sys).__name__}")
    if not sys.isctime():
        raise ConfigError("sys", "only continuous-time systems are supported")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    for name, M in zip("ABCD", (A, B, C, D), strict=True):
        check_finite(f"sys.{name}", M)
    return A, B, C, D


#: Poles with ``|Re p| <= _AXIS_TOL * max(1, |p|)`` are taken to lie on the imaginary axis.
_AXIS_TOL = 1e-12


def _on_axis(poles: np.ndarray) -> np.ndarray:
    """Mask of the poles that lie on the imaginary axis up to rounding."""
    return np.abs(poles.real) <= _AXIS_TOL * np.maximum(1.0, np.abs(poles))


def is_stable(sys, margin: float = 0.0) -> bool:
    """True when every pole of ``sys`` has real part ``< -margin``.

    A pole on the imaginary axis up to rounding (``|Re p| <= 1e-12 max(1, |p|)``) counts as
    unstable even if its computed real part is a tiny negative number.
    """
    A = _matrices(sys)[0]
    if A.shape[0] == 0:
        return True
    poles = np.linalg.eigvals(A)
    return bool(np.max(poles.real) < -margin and not np.any(_on_axis(poles)))


def _sigma_max(A, B, C, D, w: np.ndarray) -> np.ndarray:
    """Largest singular value of ``C (jwI - A)^{-1} B + D`` at each frequency (inf -> D)."""
    w = np.asarray(w, dtype=float)
    out = np.empty(w.shape)
    n = A.shape[0]
    finite = np.isfinite(w) if n else np.zeros(w.shape, dtype=bool)
    out[~finite] = np.linalg.norm(D, 2)
    if not np.any(finite):
        return out
    eye = np.eye(n)
    wf = w[finite]
    try:  # one batched solve for all frequencies
        G = C @ np.linalg.solve(1j * wf[:, None, None] * eye - A, B) + D
    except np.linalg.LinAlgError:  # a frequency sits on a pole: do them one by one
        G = np.empty((wf.size, *D.shape), dtype=complex)
        bad = np.zeros(wf.size, dtype=bool)
        for i, wi in enumerate(wf):
            try:
                G[i] = C @ np.linalg.solve(1j * wi * eye - A, B) + D
            except np.linalg.LinAlgError:
                G[i], bad[i] = 0.0, True
        sig = _norm2(G)
        sig[bad] = math.inf
        out[finite] = sig
        return out
    out[finite] = _norm2(G)
    return out


def _norm2(G: np.ndarray) -> np.ndarray:
    """Spectral norm of each matrix in a stack ``(k, p, m)``."""
    if G.shape[1:] == (1, 1):
        return np.abs(G[:, 0, 0])
    return np.linalg.norm(G, 2, axis=(1, 2))


def _hamiltonian(A, B, C, D, gamma: float) -> np.ndarray:
    """Hamiltonian whose imaginary eigenvalues are the j*w with gamma a singular value of G(jw)."""
    p, m = D.shape
    R = D.T @ D - gamma**2 * np.eye(m)
    S = D @ D.T - gamma**2 * np.eye(p)
    Ri = np.linalg.inv(R)
    Si = np.linalg.inv(S)
    H11 = A - B @ Ri @ D.T @ C
    H12 = -gamma * B @ Ri @ B.T
    H21 = gamma * C.T @ Si @ C
    H22 = -A.T + C.T @ D @ Ri @ B.T
    return np.block([[H11, H12], [H21, H22]])


def _imag_axis_frequencies(H: np.ndarray, tol: float) -> np.ndarray:
    """Non-negative imaginary parts of the eigenvalues of ``H`` that lie on the imaginary axis.

    An eigenvalue counts as imaginary when ``|Re lam| <= tol * max(1, |lam|)`` or when
    ``|Re lam|`` is within the rounding perturbation of a nearly double eigenvalue,
    ``sqrt(eps * ||H|| * max(1, |lam|))`` (times a safety factor). Near the peak the two
    crossings of a level almost coincide, and rounding pushes that eigenvalue pair off the
    axis by about this amount; missing them would stop the level-set iteration early.
    Spurious extra frequencies are harmless to callers, which verify them.
    """
    lam = np.linalg.eigvals(H)
    scale = np.maximum(1.0, np.abs(lam))
    h_norm = float(np.linalg.norm(H, 1))
    near_double = 100.0 * np.sqrt(np.finfo(float).eps * h_norm * scale)
    w = lam.imag[(np.abs(lam.real) <= np.maximum(tol * scale, near_double)) & (lam.imag >= 0)]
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
        Continuous-time LTI system.
    band : (float, float), optional
        Frequency interval [rad/s]; ``None`` means ``[0, inf]``. The upper end may be inf.
    rtol : float
        Relative accuracy of the returned value.
    max_iter : int
        Bound on the number of Hamiltonian iterations.

    Returns
    -------
    PeakGain

    Notes
    -----
    The Boyd-Balakrishnan (1990) / Bruinsma-Steinbuch (1990) level-set iteration, restricted
    to a band: a lower bound gamma is raised to the largest gain at the midpoints between the
    crossings of level ``(1 + 2 rtol) gamma`` inside the band until no crossing remains. It
    converges quadratically and needs no frequency grid. python-control's ``norm(sys, 'inf')``
    (SLICOT AB13DD) computes the unrestricted norm only and does not return the peak
    frequency, which the synthesis needs for gradients; hence this implementation.
    """
    A, B, C, D = _matrices(sys)
    lo, hi = (0.0, math.inf) if band is None else (float(band[0]), float(band[1]))
    if not (0.0 <= lo < hi) or math.isnan(hi):
        raise ConfigError("band", f"expected 0 <= low < high, got {band!r}")
    n = A.shape[0]
    stable = is_stable(sys)
    if n == 0:
        return PeakGain(float(np.linalg.norm(D, 2)), lo, True, 0)
    poles = np.linalg.eigvals(A)
    on_axis = poles[_on_axis(poles)]
    hit = [float(abs(p.imag)) for p in on_axis if lo <= abs(p.imag) <= hi]
    if hit:
        return PeakGain(math.inf, hit[0], stable, 0)

    # Initial candidates: band edges, resonant pole frequencies, a coarse log grid.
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
    gamma, w_peak = float(sig[i]), float(cand[i])
    if gamma == 0.0:
        return PeakGain(0.0, w_peak, stable, 0)
    d_norm = float(np.linalg.norm(D, 2))
    it = 0
    while it < max_iter:
        it += 1
        level = (1.0 + 2.0 * rtol) * gamma
        if level <= d_norm:
            level = d_norm * (1.0 + 2.0 * rtol)
        w = _imag_axis_frequencies(_hamiltonian(A, B, C, D, level), 1e-7)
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
    return PeakGain(gamma, w_peak, stable, it)


def hinf_norm(sys, *, rtol: float = 1e-9) -> PeakGain:
    """H-infinity norm of a stable system; ``value = inf`` when ``sys`` is unstable.

    The L-infinity norm of the frequency response equals the H-infinity norm only for a stable
    system, so stability is checked first.
    """
    res = peak_gain(sys, None, rtol=rtol)
    if not res.stable:
        return PeakGain(math.inf, res.frequency, False, res.iterations)
    return res
