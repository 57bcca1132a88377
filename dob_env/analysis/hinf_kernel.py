"""Compiled (numba) level-set certification of an H-infinity peak, for :mod:`.hinf`.

:func:`dob_env.analysis.hinf.hinf_norm` certifies SLICOT AB13DD's peak with the
Boyd-Balakrishnan / Bruinsma-Steinbuch level-set test over every frequency. On the
8-state loops of the synthesis one test costs one eigenvalue decomposition of the
16 x 16 Hamiltonian (25 µs in LAPACK) and, in NumPy, about twice that again in the Python
around it (building the Hamiltonian, the imaginary-axis test, the gains at the midpoints):
enough to make the certified norm slower than ``control.norm``. This module is the same
iteration as :func:`dob_env.analysis.hinf._level_sets` on ``[0, inf]``, for SISO systems
(every loop of the synthesis; MIMO systems keep the NumPy iteration), compiled by numba,
with LAPACK's ``dgeev`` (SciPy's ``cython_lapack``) called from the compiled code and the
gains by a written-out complex Gaussian elimination (it compiles in a fraction of the time
of ``numpy.linalg.solve``); the NumPy version stays the readable one (it serves the
band-limited peaks) and ``tests/test_hinf.py`` compares the two.

The functions are compiled on first use (numba's on-disk cache), so importing this module
costs nothing.

References
----------
S. Boyd, V. Balakrishnan, "A regularity result for the singular values of a transfer
matrix and a quadratically convergent algorithm for computing its L-infinity norm",
Systems & Control Letters 15 (1990).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["compiled"]

#: Symbol under which LAPACK's dgeev is known to the compiled code.
_DGEEV_SYMBOL = "dob_env_hinf_dgeev"
#: Relative tolerance of the imaginary-axis test (:func:`.hinf._imag_axis_frequencies`).
_AXIS_TOL = 1e-7
_EPS = float(np.finfo(float).eps)

_dgeev = None  # the ExternalFunction, set by compiled() before compiling
_kernels = None


def _eig_py(M):
    """``(wr, wi, info)`` of LAPACK dgeev on ``M`` (C order, so dgeev sees ``M^T``).

    ``M`` and ``M^T`` have the same eigenvalues; ``M`` is overwritten.
    """
    n = M.shape[0]
    job = np.array([78], dtype=np.uint8)  # "N": no eigenvectors
    dims = np.array([n, 1, 4 * n, 0], dtype=np.int32)  # n, ldv, lwork, info
    wr = np.empty(n)
    wi = np.empty(n)
    v = np.empty(1)
    work = np.empty(4 * n)
    d = dims.ctypes
    _dgeev(
        job.ctypes,
        job.ctypes,
        d,
        M.ctypes,
        d,
        wr.ctypes,
        wi.ctypes,
        v.ctypes,
        dims[1:].ctypes,
        v.ctypes,
        dims[1:].ctypes,
        work.ctypes,
        dims[2:].ctypes,
        dims[3:].ctypes,
    )
    return wr, wi, dims[3]


def _gain_py(A, b, c, d, w):
    """``|c (jwI - A)^-1 b + d|`` of a SISO system (``|d|`` for infinite ``w``).

    Gaussian elimination with partial pivoting (LAPACK's ``zgesv`` does the same; written
    out, it compiles in a fraction of the time of ``numpy.linalg.solve``); ``inf`` on an
    exactly singular ``jwI - A`` (``w`` a pole).
    """
    n = A.shape[0]
    if not math.isfinite(w):
        return abs(d)
    M = np.empty((n, n), dtype=np.complex128)
    x = np.empty(n, dtype=np.complex128)
    for i in range(n):
        for j in range(n):
            M[i, j] = -A[i, j]
        M[i, i] += 1j * w
        x[i] = b[i]
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if M[p, k] == 0:
            return math.inf
        if p != k:
            for j in range(k, n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k + 1, n):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    g = d + 0j
    for k in range(n - 1, -1, -1):
        for j in range(k + 1, n):
            x[k] -= M[k, j] * x[j]
        x[k] /= M[k, k]
        g += c[k] * x[k]
    return abs(g)


def _hamiltonian_py(A, b, c, d, gamma):
    """The Hamiltonian of :class:`.hinf._Hamiltonians` of a SISO system at ``gamma``.

    ``R = S = d^2 - gamma^2``: ``[[A - (d/R) b c, -(gamma/R) b b^T], [(gamma/R) c^T c,
    -(A - (d/R) b c)^T]]``, C order.
    """
    n = A.shape[0]
    r = d * d - gamma * gamma
    H = np.empty((2 * n, 2 * n))
    for i in range(n):
        for j in range(n):
            h = A[i, j] - (d / r) * (b[i] * c[j]) if d != 0.0 else A[i, j]
            H[i, j] = h
            H[n + j, n + i] = -h
            H[i, n + j] = (-gamma / r) * (b[i] * b[j])
            H[n + i, j] = (gamma / r) * (c[i] * c[j])
    return H


def _level_sets_py(A, b, c, d, gamma, w_peak, rtol, max_iter, d_norm):
    """:func:`.hinf._level_sets` over ``[0, inf]`` of a SISO system.

    Returns ``(gamma, w_peak, iterations, info)``; ``info`` is dgeev's (non-zero: the
    eigenvalues did not converge).
    """
    it = 0
    while it < max_iter:
        it += 1
        level = (1.0 + 2.0 * rtol) * gamma
        if level <= d_norm:
            level = d_norm * (1.0 + 2.0 * rtol)
        H = _hamiltonian(A, b, c, d, level)
        h_norm = 0.0  # ||H||_1, before dgeev overwrites H
        for j in range(H.shape[1]):
            col = 0.0
            for i in range(H.shape[0]):
                col += abs(H[i, j])
            h_norm = max(h_norm, col)
        wr, wi, info = _eig(H)
        if info != 0:
            return gamma, w_peak, it, info
        pts = np.empty(wr.size + 1)  # 0, then the crossings in increasing order
        pts[0] = 0.0
        k = 1
        for i in range(wr.size):
            scale = max(1.0, math.hypot(wr[i], wi[i]))
            near_double = 100.0 * math.sqrt(_EPS * h_norm * scale)
            if abs(wr[i]) <= max(_AXIS_TOL * scale, near_double) and wi[i] >= 0:
                j = k  # insertion sort: a handful of crossings
                while j > 1 and pts[j - 1] > wi[i]:
                    pts[j] = pts[j - 1]
                    j -= 1
                pts[j] = wi[i]
                k += 1
        if k == 1:
            break
        best, w_best = -1.0, 0.0
        for i in range(k - 1):  # midpoints between distinct points (np.unique's)
            if pts[i + 1] == pts[i]:
                continue
            mid = 0.5 * (pts[i] + pts[i + 1])
            g = _gain(A, b, c, d, mid)
            if g > best:
                best, w_best = g, mid
        if best < 0.0:
            break
        if best <= gamma * (1.0 + rtol):
            break
        gamma, w_peak = best, w_best
    return gamma, w_peak, it, 0


def _poles_py(A, discrete, axis_tol):
    """The poles of ``A`` and where they lie: ``(wr, wi, info, boundary, stable)``.

    ``boundary``: the index of the first pole on the stability boundary up to rounding
    (:func:`.hinf._on_boundary`: ``|Re p| <= axis_tol max(1, |p|)``, or
    ``||p| - 1| <= axis_tol`` when ``discrete``), -1 if none; ``stable``: every pole has
    ``Re p < 0`` (``|p| < 1``) and none is on the boundary.
    """
    wr, wi, info = _eig(A.copy())
    boundary = -1
    stable = True
    for i in range(wr.size):
        r = math.hypot(wr[i], wi[i])
        if discrete:
            on = abs(r - 1.0) <= axis_tol
            inside = r < 1.0
        else:
            on = abs(wr[i]) <= axis_tol * max(1.0, r)
            inside = wr[i] < 0.0
        if on and boundary < 0:
            boundary = i
        stable = stable and inside and not on
    return wr, wi, info, boundary, stable


def compiled():
    """The compiled kernels ``(poles, gain, level_sets)``, built on first call.

    Registers LAPACK's dgeev (SciPy's ``cython_lapack``) under :data:`_DGEEV_SYMBOL` for
    the compiled code, then compiles (or loads from numba's cache) the functions.
    """
    global _dgeev, _eig, _gain, _hamiltonian, _kernels
    if _kernels is None:
        import llvmlite.binding as llvm
        import numba
        from numba import types
        from numba.extending import get_cython_function_address

        llvm.add_symbol(
            _DGEEV_SYMBOL, get_cython_function_address("scipy.linalg.cython_lapack", "dgeev")
        )
        vp = types.voidptr
        _dgeev = types.ExternalFunction(_DGEEV_SYMBOL, types.void(*([vp] * 14)))
        jit = numba.njit(cache=True, error_model="numpy")
        _eig = jit(_eig_py)
        _gain = jit(_gain_py)
        _hamiltonian = jit(_hamiltonian_py)
        _kernels = (jit(_poles_py), _gain, jit(_level_sets_py))
    return _kernels


_eig = _eig_py
_gain = _gain_py
_hamiltonian = _hamiltonian_py
