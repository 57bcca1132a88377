"""Observer-gain synthesis by LMIs (method ``sdp``): the SDP of [9], then a certified iteration.

1. :func:`loop_realizations`: an exact state-space realization of
   :math:`[W_u T;\\ W_p(1 - Q)]` whose A matrix is affine in ``L`` (only through the
   observer block :math:`\\tilde A - L\\tilde C`).
2. The one-shot SDP of El-Shaer et al. [9] (§4 of the paper): bounded-real lemma on the
   stacked map and pole-region LMIs (24d), all with one Lyapunov matrix, linearized by
   :math:`Y = P_{11} L`, which needs that matrix block-diagonal between the observer and
   the filter states. That common, structured ``P`` is the conservatism the paper names.
3. The iteration: one full Lyapunov matrix per channel and per pole region, and
   convex-concave steps in ``(P, L)`` jointly (inner convex approximation of the BMIs),
   extended by a line search and re-certified by the analysis LMIs at every iterate.

Every LMI is posed in balanced (BRL) or modal (pole regions) coordinates, and every
certificate is verified a posteriori in floating point at the returned gain.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import control as ct
import numpy as np
import scipy.linalg as sla
from tqdm import tqdm

from dob_env.analysis.hinf import hinf_norm
from dob_env.analysis.loop import LoopModel
from dob_env.errors import (
    AssumptionError,
    ConfigError,
    DobEnvError,
    NonFiniteError,
    check_finite,
    check_int,
)
from dob_env.synthesis.problem import (
    SynthesisProblem,
    check_necessary_conditions,
    evaluate_gain,
    initial_gain,
    loop_model,
)
from dob_env.synthesis.result import SynthesisResult, make_result
from dob_env.synthesis.toolkit import single_threaded_blas

__all__ = [
    "AffineRealization",
    "Certificate",
    "SDPOptions",
    "analysis_certificate",
    "check_stable_proper",
    "loop_realizations",
    "pole_certificate",
    "solve_sdp",
    "verify_brl",
]

_OBJECTIVES = ("channels", "stacked")
_SOLVERS = ("clarabel", "scs")
_STEPS = ("ccp", "alternate")
#: Bound on the relative change of each entry of ``L`` in one convex-concave step
#: (a safeguard for the re-balancing; the step is certified whatever its size).
_TRUST = 10.0
#: Iteration limit of the SCS fallback (first-order: slow at the accuracy the BRL needs).
_SCS_ITERS = 20000
#: Rounds over which the improvement is measured for the stopping test.
_PATIENCE = 3
#: Longest multiple of the certified step tried by the line search.
_MAX_STEP = 1024.0


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class SDPOptions:
    """Options of the ``sdp`` method (keyword arguments of :func:`solve_sdp`).

    Parameters
    ----------
    solver : {"clarabel", "scs"}
        First conic solver tried by cvxpy; the other one is the fallback.
    iterations : int
        Rounds of the iteration after the one-shot SDP of [9]; ``0`` returns the one-shot
        design itself.
    objective : {"channels", "stacked"}
        What the iteration minimizes. ``"stacked"``: the one-shot objective
        :math:`\\|[W_u T;\\ W_p(1 - Q)]\\|_\\infty`. ``"channels"``: the normalized worst
        channel :math:`s = \\max(\\|W_u T\\|_\\infty / 1,\\ \\|W_p(1 - Q)\\|_\\infty/\\gamma)`,
        for which :math:`s < 1` is exactly (24b)-(24c).
    tol : float
        Stop when the last 3 rounds improve the certified bound by less than ``3 tol``
        (relative).
    center : float
        Relaxation of the P-step: the Lyapunov matrices are taken at the bound
        ``(1 + center)`` times the analysis optimum, as far inside the LMI as possible, so
        that the next step has room to move.
    eps : float
        Strictness of every LMI (``<= -eps I`` in balanced coordinates).
    refine : int
        Re-balancing passes of the one-shot SDP (its LMI is re-posed in the coordinates
        balanced at its own solution; changes the numerics, not the problem).
    step : {"ccp", "alternate"}
        The iteration. ``"ccp"``: convex-concave steps in ``(P, L)`` jointly
        (:class:`_CCPStep`). ``"alternate"``: P-step (analysis at fixed ``L``) then L-step
        (``L`` free, each Lyapunov matrix's action on the injection subspace fixed).
    line_search : bool
        ``"ccp"`` only: extend each certified step by doubling while the exact objective
        improves, then re-certify the point reached by the analysis LMIs. ``False`` is the
        pure inner-approximation method (its certified bound never increases).
    """

    solver: str = "clarabel"
    iterations: int = 100
    objective: str = "channels"
    tol: float = 1e-4
    center: float = 1e-2
    eps: float = 1e-8
    refine: int = 2
    step: str = "ccp"
    line_search: bool = True

    def __post_init__(self) -> None:
        if self.solver not in _SOLVERS:
            raise ConfigError("options.solver", f"expected one of {_SOLVERS}, got {self.solver!r}")
        if self.step not in _STEPS:
            raise ConfigError("options.step", f"expected one of {_STEPS}, got {self.step!r}")
        if self.objective not in _OBJECTIVES:
            raise ConfigError(
                "options.objective", f"expected one of {_OBJECTIVES}, got {self.objective!r}"
            )
        for name in ("iterations", "refine"):
            check_int(f"options.{name}", getattr(self, name), 0)
        for name, hi in (("tol", 1.0), ("center", 1.0), ("eps", 1e-2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < hi:
                raise ConfigError(f"options.{name}", f"expected a number in (0, {hi}), got {v!r}")
        if not isinstance(self.line_search, bool):
            raise ConfigError(
                "options.line_search", f"expected true or false, got {self.line_search!r}"
            )

    @classmethod
    def from_options(cls, options: dict[str, Any]) -> SDPOptions:
        """Build from keyword options, rejecting unknown names."""
        allowed = {f.name for f in fields(cls)}
        for key in options:
            if key not in allowed:
                raise ConfigError(
                    f"options.{key}", f"unknown option; allowed are {sorted(allowed)}"
                )
        return cls(**options)


# --------------------------------------------------------------------------- realizations


@dataclass(frozen=True, eq=False)
class AffineRealization:
    """A state-space model whose A matrix is affine in the observer gain ``L``.

    .. math:: \\dot x = (A_0 - F L c)\\, x + B u, \\qquad y = C x + D u

    Parameters
    ----------
    A0, F, c, B, C, D : ndarray
        ``F`` is ``(N, n)`` (where the injection :math:`L\\tilde C` acts), ``c`` is ``(1, N)``
        (what it reads); ``L`` has ``n`` entries.
    outputs : tuple of str
        Name of each output.
    n_obs : int
        The first ``n_obs`` states are the observer error (``F = [I; 0]`` before any change
        of coordinates).
    """

    A0: np.ndarray
    F: np.ndarray
    c: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    outputs: tuple[str, ...]
    n_obs: int

    @property
    def N(self) -> int:
        """State dimension."""
        return self.A0.shape[0]

    def A(self, L) -> np.ndarray:
        """:math:`A_0 - F L c` for the gain ``L`` (``tf2ss`` realization)."""
        L = np.asarray(L, dtype=float).reshape(-1, 1)
        return self.A0 - self.F @ L @ self.c

    def system(self, L) -> ct.StateSpace:
        """The model at ``L`` as a python-control system."""
        return ct.ss(self.A(L), self.B, self.C, self.D)

    def transformed(self, T: np.ndarray, Ti: np.ndarray) -> AffineRealization:
        """The same transfer function in the coordinates ``x = T z`` (``Ti = T^{-1}``)."""
        return replace(
            self, A0=Ti @ self.A0 @ T, F=Ti @ self.F, c=self.c @ T, B=Ti @ self.B, C=self.C @ T
        )


def check_stable_proper(field: str, sys) -> ct.StateSpace:
    """Return a realization of the SISO ``sys``, or raise if it is not proper and stable.

    Parameters
    ----------
    field : str
        Name used in the error (``"weight"``, ``"controller"``).
    sys : control.TransferFunction or control.StateSpace

    Raises
    ------
    ConfigError
        If ``sys`` is not proper, or has a pole with :math:`\\mathrm{Re} \\ge 0` (an
        unstable weight breaks the bounded-real lemma, which needs a stable realization).
    """
    if isinstance(sys, ct.TransferFunction):
        num = np.trim_zeros(np.atleast_1d(np.squeeze(sys.num[0][0])).astype(float), "f")
        den = np.trim_zeros(np.atleast_1d(np.squeeze(sys.den[0][0])).astype(float), "f")
        check_finite(f"{field}.num", num)
        check_finite(f"{field}.den", den)
        if den.size == 0:
            raise ConfigError(field, "denominator is identically zero")
        if num.size > den.size:
            raise ConfigError(
                field,
                f"must be proper: numerator degree {num.size - 1} > denominator degree "
                f"{den.size - 1}",
            )
        sys = ct.tf2ss(sys)
    if not isinstance(sys, ct.StateSpace):
        raise ConfigError(field, f"expected an LTI system, got {type(sys).__name__}")
    A = np.asarray(sys.A, dtype=float)
    check_finite(f"{field}.A", A)
    if A.size and np.max(np.linalg.eigvals(A).real) >= 0:
        poles = np.linalg.eigvals(A)
        raise ConfigError(
            field, f"must be stable, has poles {np.round(poles[poles.real >= 0], 6).tolist()}"
        )
    return sys


def _mats(sys: ct.StateSpace):
    return tuple(np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))


def loop_realizations(loop: LoopModel) -> dict[str, AffineRealization]:
    """Exact realizations of :math:`W_u T`, :math:`W_p(1 - Q)` and their stack, affine in ``L``.

    Parameters
    ----------
    loop : LoopModel
        Plant, exo-system, outer controller and weight.

    Returns
    -------
    dict
        ``"stacked"`` (outputs ``[W_u T; W_p (1 - Q)]``), ``"wu_t"`` and ``"wp_s"``.

    Raises
    ------
    ConfigError
        If :math:`W_p` is unstable or not proper.
    AssumptionError
        If ``K`` does not stabilize :math:`P_n` (:math:`S_0` unstable).

    Notes
    -----
    The observer error block realizes :math:`E = 1 - Q = 1 + \\tilde C_w (sI - \\tilde A +
    L\\tilde C)^{-1}\\tilde B` (20) with state :math:`x_o`; the only ``L`` is in its A matrix.
    :math:`T = 1 - S_0 E` (11) and :math:`W_p E` are the fixed filters
    :math:`S_0 = 1/(1 + P_n K)` :math:`(A_s, B_s, C_s, D_s)` and :math:`W_p`
    :math:`(A_w, B_w, C_w, D_w)` driven by :math:`e = \\tilde C_w x_o + u`:

    .. math::
        A(L) = \\begin{bmatrix} \\tilde A - L\\tilde C & 0 & 0 \\\\
               B_s \\tilde C_w & A_s & 0 \\\\ B_w\\tilde C_w & 0 & A_w \\end{bmatrix},\\;
        B = \\begin{bmatrix} \\tilde B \\\\ B_s \\\\ B_w \\end{bmatrix},\\;
        C = \\begin{bmatrix} -W_u D_s\\tilde C_w & -W_u C_s & 0 \\\\
               D_w \\tilde C_w & 0 & C_w \\end{bmatrix},\\;
        D = \\begin{bmatrix} W_u (1 - D_s) \\\\ D_w \\end{bmatrix}.

    So :math:`A(L) = A_0 - F L c` with :math:`F = [I; 0; 0]`, :math:`c = [\\tilde C\\ 0\\ 0]`.
    The single channels keep the observer block and their own filter.
    """
    aug = loop.aug
    n = aug.n
    At, Bt, Ct, Cwt = aug.A, aug.B, aug.C, aug.Cw
    Wp = check_stable_proper("weight", loop.weight.tf())
    S0 = loop.S0
    if S0.nstates and np.max(np.linalg.eigvals(np.asarray(S0.A)).real) >= 0:
        raise AssumptionError(
            "controller", "K must stabilize the nominal plant: 1/(1 + Pn K) is unstable"
        )
    Wu = float(loop.Wu)
    As, Bs, Cs, Ds = _mats(S0)
    Aw, Bw, Cw, Dw = _mats(Wp)
    # output filters: (A, B, C, D, gain on the filter, feed-through of u)
    filters = {
        "wu_t": (As, Bs, Cs, Ds, -Wu, Wu),  # Wu T = Wu - Wu S0 E
        "wp_s": (Aw, Bw, Cw, Dw, 1.0, 0.0),  # Wp E
    }

    def build(names: Sequence[str]) -> AffineRealization:
        blocks = [filters[k] for k in names]
        sizes = [b[0].shape[0] for b in blocks]
        N = n + sum(sizes)
        A0 = np.zeros((N, N))
        A0[:n, :n] = At
        B = np.zeros((N, 1))
        B[:n] = Bt
        C = np.zeros((len(names), N))
        D = np.zeros((len(names), 1))
        i = n
        for row, ((Af, Bf, Cf, Df, g, h), k) in enumerate(zip(blocks, sizes, strict=True)):
            A0[i : i + k, i : i + k] = Af
            A0[i : i + k, :n] = Bf @ Cwt
            B[i : i + k] = Bf
            C[row, :n] = (g * Df @ Cwt).ravel()
            C[row, i : i + k] = (g * Cf).ravel()
            D[row, 0] = g * Df[0, 0] + h
            i += k
        F = np.zeros((N, n))
        F[:n, :n] = np.eye(n)
        c = np.zeros((1, N))
        c[0, :n] = Ct.ravel()
        labels = {"wu_t": "Wu T", "wp_s": "Wp (1 - Q)"}
        return AffineRealization(A0, F, c, B, C, D, tuple(labels[k] for k in names), n)

    return {"stacked": build(("wu_t", "wp_s")), "wu_t": build(("wu_t",)), "wp_s": build(("wp_s",))}


def _observer_realization(loop: LoopModel) -> AffineRealization:
    """The observer error block alone, :math:`1 - Q`, as an :class:`AffineRealization`."""
    aug = loop.aug
    n = aug.n
    return AffineRealization(
        aug.A.copy(), np.eye(n), aug.C.copy(), aug.B.copy(), aug.Cw.copy(), np.ones((1, 1)),
        ("1 - Q",), n,
    )  # fmt: skip


# --------------------------------------------------------------------------- numerics


def _balancing(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Square-root balancing transformation ``(T, T^{-1})`` of a stable ``(A, B, C)``.

    Near-uncontrollable or near-unobservable modes (the fixed zeros of :math:`1 - Q` at the
    exo-system poles nearly cancel the lightly damped poles of :math:`W_p`) make the
    Gramians nearly singular; their eigenvalues are floored at ``1e-12`` of the largest
    so that the transformation stays finite (the coordinates are then only nearly
    balanced, which is all the conditioning of the LMIs needs).
    """
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    factors = []
    for W in (Wc, Wo):
        W = 0.5 * (W + W.T)
        lam, V = np.linalg.eigh(W)
        lam = np.maximum(lam, 1e-12 * max(float(lam.max()), 1e-300))
        factors.append(V * np.sqrt(lam))  # W ~ R R^T
    R, Lo = factors
    U, s, Vt = np.linalg.svd(Lo.T @ R)
    s = np.maximum(s, 1e-300)
    T = R @ Vt.T / np.sqrt(s)
    Ti = (U / np.sqrt(s)).T @ Lo.T
    return T, Ti


def _block_balancing(real: AffineRealization, L) -> tuple[np.ndarray, np.ndarray]:
    """Block-diagonal balancing ``diag(T_o, T_r)``: observer block and filter block separately.

    A block-diagonal change of coordinates keeps a block-diagonal Lyapunov matrix
    block-diagonal, so the structured LMI of the one-shot SDP is the same problem in the
    new coordinates.
    """
    n = real.n_obs
    A = real.A(L)
    e = real.C[:, :n]
    To, Toi = _balancing(A[:n, :n], real.B[:n], np.vstack([e, real.c[:, :n]]))
    if real.N == n:
        return To, Toi
    Ar = A[n:, n:]
    Br = np.hstack([real.B[n:], A[n:, :n]])
    Tr, Tri = _balancing(Ar, Br, real.C[:, n:])
    return sla.block_diag(To, Tr), sla.block_diag(Toi, Tri)


def _modal(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real modal coordinates ``(T, T^{-1})``: ``T^{-1} A T`` block-diagonal.

    Real eigenvalues give 1x1 blocks, a pair :math:`a \\pm jb` with eigenvector
    :math:`x + jy` the block :math:`[[a, b], [-b, a]]` on columns ``[x, y]`` (unit
    eigenvectors). There ``A`` is normal, so ``P = I`` certifies every LMI region that
    contains the spectrum: the pole-region LMIs of these far-from-normal observer
    matrices (poles from -10 to -5000) are well posed only in such coordinates. Falls back
    to the identity for a defective or nearly defective matrix.
    """
    n = A.shape[0]
    lam, V = np.linalg.eig(A)
    cols, done = [], np.zeros(n, dtype=bool)
    for i in np.argsort(-lam.real, kind="stable"):
        if done[i]:
            continue
        v = V[:, i] / np.linalg.norm(V[:, i])
        if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
            cols.append(np.real(v))
            done[i] = True
        else:
            j = int(np.argmin(np.where(done, np.inf, np.abs(lam - np.conj(lam[i])))))
            cols += [np.real(v) * math.sqrt(2.0), np.imag(v) * math.sqrt(2.0)]
            done[i] = done[j] = True
    T = np.column_stack(cols) if len(cols) == n else np.eye(n)
    if T.shape != (n, n) or not np.all(np.isfinite(T)) or np.linalg.cond(T) > 1e12:
        return np.eye(n), np.eye(n)
    return T, np.linalg.inv(T)


def _sym(M):
    return 0.5 * (M + M.T)


def _solve(problem, opts: SDPOptions) -> str:
    """Solve a cvxpy problem with the chosen solver, falling back to the other one."""
    import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

    order = [opts.solver] + [s for s in _SOLVERS if s != opts.solver]
    status, last_err = None, None
    for name in order:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if name == "clarabel":
                    problem.solve(solver=cp.CLARABEL)
                else:
                    problem.solve(solver=cp.SCS, eps_abs=1e-8, eps_rel=1e-8, max_iters=_SCS_ITERS)
        except cp.error.SolverError as exc:
            last_err = exc
            continue
        status = problem.status
        if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or status in (
            cp.INFEASIBLE,
            cp.INFEASIBLE_INACCURATE,
        ):
            return status
    if status is None:
        return f"solver error: {last_err}"
    return status


# --------------------------------------------------------------------------- certificates


@dataclass(frozen=True)
class Certificate:
    """A Lyapunov certificate, verified a posteriori in floating point.

    Attributes
    ----------
    kind : str
        ``"brl"`` (bounded-real lemma), ``"shift"`` (:math:`\\mathrm{Re}\\,\\lambda \\le -\\sigma`)
        or ``"disk"`` (:math:`|\\lambda| \\le r`).
    value : float
        The certified bound: :math:`\\gamma` (brl), :math:`\\sigma` (shift, the certified
        decay rate) or :math:`r` (disk); ``inf``/``-inf`` when ``P`` certifies nothing.
    P : ndarray
        The Lyapunov matrix, in the coordinates ``T`` of the realization used.
    T, Ti : ndarray
        The change of coordinates (``x = T z``) the certificate lives in.
    optimum : float
        For a centered analysis certificate: the verified bound of the LMI optimum
        (``value`` is that of the centered ``P``, up to ``1 + center`` times larger).
    """

    kind: str
    value: float
    P: np.ndarray
    T: np.ndarray
    Ti: np.ndarray
    optimum: float = math.nan


def _brl_matrix(A, B, C, D, P, gamma):
    m, p = B.shape[1], C.shape[0]
    return np.block(
        [
            [A.T @ P + P @ A, P @ B, C.T],
            [B.T @ P, -gamma * np.eye(m), D.T],
            [C, D, -gamma * np.eye(p)],
        ]
    )


def verify_brl(A, B, C, D, P) -> float:
    """Smallest :math:`\\gamma` for which ``P`` satisfies the bounded-real LMI at ``(A, B, C, D)``.

    .. math:: \\begin{bmatrix} A^T P + P A & P B & C^T \\\\ B^T P & -\\gamma I & D^T \\\\
              C & D & -\\gamma I \\end{bmatrix} \\preceq 0,\\quad P \\succ 0,\\quad
              A^T P + P A \\prec 0

    imply :math:`A` Hurwitz and :math:`\\|C(sI - A)^{-1}B + D\\|_\\infty \\le \\gamma`
    (bounded-real lemma). The largest eigenvalue is non-increasing in :math:`\\gamma`, so
    the bound is found by bisection to ``1e-10`` relative. Returns ``inf`` when ``P``
    certifies no bound.
    """
    P = _sym(np.asarray(P, dtype=float))
    if np.min(np.linalg.eigvalsh(P)) <= 0:
        return math.inf
    if np.max(np.linalg.eigvalsh(_sym(A.T @ P + P @ A))) >= 0:
        return math.inf

    def ok(g):
        return np.max(np.linalg.eigvalsh(_sym(_brl_matrix(A, B, C, D, P, g)))) <= 0.0

    hi = max(1.0, float(np.linalg.norm(D, 2)))
    for _ in range(200):
        if ok(hi):
            break
        hi *= 2.0
    else:
        return math.inf
    lo = 0.0
    while hi - lo > 1e-10 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def _verify_shift(A, P) -> float:
    """Largest :math:`\\sigma` with :math:`A^T P + P A + 2\\sigma P \\preceq 0` (``-inf`` if none)."""
    P = _sym(P)
    lam, V = np.linalg.eigh(P)
    if lam.min() <= 0:
        return -math.inf
    Pm = V / np.sqrt(lam) @ V.T  # P^{-1/2}
    S = Pm @ _sym(A.T @ P + P @ A) @ Pm
    return float(-0.5 * np.max(np.linalg.eigvalsh(_sym(S))))


def _verify_disk(A, P) -> float:
    """Smallest :math:`r` with :math:`A^T P A \\preceq r^2 P` (``inf`` if ``P`` is not > 0)."""
    P = _sym(P)
    lam, V = np.linalg.eigh(P)
    if lam.min() <= 0:
        return math.inf
    Pm = V / np.sqrt(lam) @ V.T
    S = Pm @ _sym(A.T @ P @ A) @ Pm
    return float(math.sqrt(max(np.max(np.linalg.eigvalsh(_sym(S))), 0.0)))


def analysis_certificate(
    real: AffineRealization, L, *, center: float = 0.0, options: SDPOptions | None = None
) -> Certificate:
    """Bounded-real analysis LMI at a fixed ``L`` with a full Lyapunov matrix.

    Parameters
    ----------
    real : AffineRealization
    L : array_like
        Observer gain (``tf2ss`` realization).
    center : float
        0: the LMI optimum (equal to the exact H∞ norm up to solver tolerance: the BRL
        is lossless for a fixed system). ``> 0``: a Lyapunov matrix as deep inside the
        LMI as possible at the bound ``(1 + center)`` times the optimum (P-step).
    options : SDPOptions, optional

    Returns
    -------
    Certificate
        ``value`` is the bound verified for the returned ``P`` (:func:`verify_brl`).
    """
    import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

    opts = options or SDPOptions()
    sys = real.system(L)
    A, B, C, D = _mats(sys)
    if np.max(np.linalg.eigvals(A).real) >= 0:
        N = real.N
        return Certificate("brl", math.inf, np.eye(N), np.eye(N), np.eye(N), optimum=math.inf)
    T, Ti = _balancing(A, B, C)
    A, B, C = Ti @ A @ T, Ti @ B, C @ T
    N, m, p = A.shape[0], B.shape[1], C.shape[0]
    P = cp.Variable((N, N), symmetric=True)
    g = cp.Variable()
    I = np.eye(N + m + p)

    def lmi(gamma):
        return cp.bmat(
            [
                [A.T @ P + P @ A, P @ B, C.T],
                [B.T @ P, -gamma * np.eye(m), D.T],
                [C, D, -gamma * np.eye(p)],
            ]
        )

    prob = cp.Problem(cp.Minimize(g), [P >> opts.eps * np.eye(N), _sym(lmi(g)) << -opts.eps * I])
    status = _solve(prob, opts)
    if P.value is None:
        raise NonFiniteError("sdp", f"analysis LMI failed ({status})")
    Pv = P.value
    optimum = verify_brl(A, B, C, D, Pv)
    if center > 0:
        gc = float(g.value) * (1.0 + center)
        t = cp.Variable()
        prob = cp.Problem(
            cp.Maximize(t),
            [P >> t * np.eye(N), _sym(lmi(gc)) << -t * I, t <= gc, cp.trace(P) <= 1e6 * N],
        )
        _solve(prob, opts)
        if P.value is not None and verify_brl(A, B, C, D, P.value) <= gc * (1 + 1e-6):
            Pv = P.value
    return Certificate("brl", verify_brl(A, B, C, D, Pv), Pv, T, Ti, optimum=optimum)


def pole_certificate(
    A_o: np.ndarray, kind: str, bound: float, *, T=None, Ti=None, options: SDPOptions | None = None
) -> Certificate:
    """Lyapunov certificate of a pole region for the fixed matrix ``A_o``.

    ``kind="shift"``: :math:`A^T P + P A + 2\\sigma P \\prec 0` (every
    :math:`\\mathrm{Re}\\,\\lambda < -\\sigma`, ``bound`` :math:`= \\sigma`);
    ``kind="disk"``: :math:`\\begin{bmatrix} -rP & A^T P \\\\ P A & -rP\\end{bmatrix} \\prec 0`
    (every :math:`|\\lambda| < r`, ``bound`` :math:`= r`) (Chilali-Gahinet LMI regions).
    ``P`` is normalized (``trace P = n``) and as deep inside the LMI as possible, in the
    coordinates ``T`` (default: the real modal ones of :func:`_modal`; the observer
    matrices are far from normal and the LMI is ill-posed in the ``tf2ss`` ones).
    """
    import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

    opts = options or SDPOptions()
    n = A_o.shape[0]
    if T is None:
        T, Ti = _modal(A_o)
    A = Ti @ A_o @ T
    P = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    if kind == "shift":
        M = A.T @ P + P @ A + 2.0 * bound * P
        cons = [_sym(M) << -t * np.eye(n)]
    elif kind == "disk":
        M = cp.bmat([[-bound * P, A.T @ P], [P @ A, -bound * P]])
        cons = [_sym(M) << -t * np.eye(2 * n)]
    else:
        raise ConfigError("kind", f"expected 'shift' or 'disk', got {kind!r}")
    cons += [P >> t * np.eye(n), cp.trace(P) == n, t <= 1.0]
    _solve(cp.Problem(cp.Maximize(t), cons), opts)
    if P.value is None:
        value = -math.inf if kind == "shift" else math.inf
        return Certificate(kind, value, np.eye(n), T, Ti)
    Pv = P.value
    value = _verify_shift(A, Pv) if kind == "shift" else _verify_disk(A, Pv)
    return Certificate(kind, value, Pv, T, Ti)


# --------------------------------------------------------------------------- one-shot SDP [9]


def _one_shot(stack: AffineRealization, sigma: float, radius: float | None, Lref, opts):
    """The SDP of [9]: stacked BRL, one block-diagonal P for every LMI, Y = P11 L.

    Returns a dict with the gain, the LMI optimum and the verified certificate values, or
    ``None`` in ``"L"`` when the LMIs are infeasible.
    """
    import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

    n, N = stack.n_obs, stack.N
    T, Ti = _block_balancing(stack, Lref)
    To, Toi = T[:n, :n], Ti[:n, :n]
    r = stack.transformed(T, Ti)
    m, p = r.B.shape[1], r.C.shape[0]
    P11 = cp.Variable((n, n), symmetric=True)
    P22 = cp.Variable((N - n, N - n), symmetric=True)
    Y = cp.Variable((n, 1))  # Y = P11 Toi L: P F L = [Y; 0] in these coordinates
    g = cp.Variable()
    Z = np.zeros((n, N - n))
    P = cp.bmat([[P11, Z], [Z.T, P22]])
    YC = cp.vstack([Y @ r.c, np.zeros((N - n, N))])
    PA = P @ r.A0 - YC
    brl = cp.bmat([[PA + PA.T, P @ r.B, r.C.T], [r.B.T @ P, -g * np.eye(m), r.D.T], [r.C, r.D, -g * np.eye(p)]])  # fmt: skip
    Ao0 = Toi @ stack.A0[:n, :n] @ To
    co = r.c[:, :n]
    PAo = P11 @ Ao0 - Y @ co
    eps = opts.eps
    cons = [
        P11 >> eps * np.eye(n),
        P22 >> eps * np.eye(N - n),
        _sym(brl) << -eps * np.eye(N + m + p),
        _sym(PAo + PAo.T + 2.0 * sigma * P11) << -eps * np.eye(n),
    ]
    if radius is not None:
        disk = cp.bmat([[-radius * P11, PAo.T], [PAo, -radius * P11]])
        cons.append(_sym(disk) << -eps * np.eye(2 * n))
    prob = cp.Problem(cp.Minimize(g), cons)
    status = _solve(prob, opts)
    out = {"status": status, "L": None, "lmi_gamma": math.inf}
    if status not in ("optimal", "optimal_inaccurate") or Y.value is None:
        return out
    P11v, P22v = _sym(P11.value), _sym(P22.value)
    try:
        L = To @ np.linalg.solve(P11v, Y.value).ravel()
    except np.linalg.LinAlgError:
        return out
    if not np.all(np.isfinite(L)):
        return out
    Pv = sla.block_diag(P11v, P22v)
    A_L = r.A(L)
    Ao_L = Toi @ (stack.A(L)[:n, :n]) @ To
    gamma = verify_brl(A_L, r.B, r.C, r.D, Pv)
    sig = _verify_shift(Ao_L, P11v)
    rad = _verify_disk(Ao_L, P11v) if radius is not None else math.inf
    tol = 1e-6
    if not (
        math.isfinite(gamma)
        and sig >= sigma * (1 - tol)
        and (radius is None or rad <= radius * (1 + tol))
    ):
        out["status"] = f"{status}, and its solution is no certificate (it does not verify)"
        return out
    out.update(L=L, lmi_gamma=float(g.value), gamma=gamma, sigma=sig, radius=rad)
    return out


# --------------------------------------------------------------------------- P/L iteration


def _l_step(channels, shift, disk, aug, L_k, sigma, radius, bounds, opts):
    """One L-step: the Lyapunov matrices' action on the injection subspace is fixed.

    For each channel certificate :math:`P_j` (balanced coordinates :math:`T_j`), the
    L-step searches :math:`P = P_j + U_j X_j U_j^T` with :math:`U_j^T \\hat F_j = 0`, so
    :math:`P \\hat F_j L = P_j \\hat F_j L` is linear in ``L`` and the BRL is an LMI in
    :math:`(L, X_j, \\gamma_j)`; the pole certificates are fixed. ``L_k`` is feasible
    (up to the P-step relaxation), so the step can only improve the certified bound.
    Returns a dict (``L``, verified bounds ``brl`` per channel, ``sigma``, ``radius``) or
    ``None`` if the SDP failed.
    """
    import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

    n = aug.n
    w = np.maximum(np.abs(L_k), 1e-3 * max(float(np.max(np.abs(L_k))), 1.0))
    delta = cp.Variable(n)
    Lx = cp.reshape(L_k + cp.multiply(w, delta), (n, 1), order="F")
    s = cp.Variable()
    eps = opts.eps
    cons = []
    gam = []
    parts = []
    for (real, cert), b in zip(channels, bounds, strict=True):
        r = real.transformed(cert.T, cert.Ti)
        N, m, p = r.N, r.B.shape[1], r.C.shape[0]
        U = sla.null_space(r.F.T)
        X = cp.Variable((U.shape[1], U.shape[1]), symmetric=True)
        P = cert.P + U @ X @ U.T
        PF = cert.P @ r.F
        PA = P @ r.A0 - PF @ Lx @ r.c
        g = cp.Variable()
        brl = cp.bmat([[PA + PA.T, P @ r.B, r.C.T], [r.B.T @ P, -g * np.eye(m), r.D.T], [r.C, r.D, -g * np.eye(p)]])  # fmt: skip
        cons += [_sym(P) >> eps * np.eye(N), _sym(brl) << -eps * np.eye(N + m + p), g <= s * b]
        gam.append(g)
        parts.append((r, U, X))
    for cert, kind, bound in ((shift, "shift", sigma), (disk, "disk", radius)):
        if cert is None:
            continue
        Ao = cert.Ti @ aug.A @ cert.T - cert.Ti @ Lx @ (aug.C @ cert.T)
        PAo = cert.P @ Ao
        if kind == "shift":
            M = PAo + PAo.T + 2.0 * bound * cert.P
        else:
            M = cp.bmat([[-bound * cert.P, PAo.T], [PAo, -bound * cert.P]])
        cons.append(_sym(M) << -eps * np.eye(M.shape[0]))
    prob = cp.Problem(cp.Minimize(s), cons)
    status = _solve(prob, opts)
    if status not in ("optimal", "optimal_inaccurate") or delta.value is None:
        return None
    L = L_k + w * delta.value
    if not np.all(np.isfinite(L)):
        return None
    certified = []
    for (r, U, X), (_real, cert) in zip(parts, channels, strict=True):
        P = cert.P + U @ _sym(X.value) @ U.T
        certified.append(verify_brl(r.A(L), r.B, r.C, r.D, P))
    out = {"L": L, "brl": certified, "sigma": math.nan, "radius": math.inf}
    A_o = aug.error_matrix(L)
    if shift is not None:
        out["sigma"] = _verify_shift(shift.Ti @ A_o @ shift.T, shift.P)
    if disk is not None:
        out["radius"] = _verify_disk(disk.Ti @ A_o @ disk.T, disk.P)
    return out


@dataclass
class _CertState:
    """A certificate carried through the convex-concave iteration (mutable ``P``, ``T``)."""

    kind: str  # "brl", "shift" or "disk"
    real: AffineRealization  # original coordinates
    P: np.ndarray  # in the coordinates x = T z
    T: np.ndarray
    Ti: np.ndarray
    bound: float = 1.0  # channel bound b (brl), sigma (shift) or r (disk)
    alpha: float | None = None  # S = alpha I in the convex upper bound of the bilinear term

    def rebalance(self, L) -> None:
        """Move to coordinates balanced (BRL) or modal (pole regions) at ``L``.

        A congruence: the LMI and the bound ``P`` certifies are unchanged.
        """
        A = self.real.A(L)
        try:
            if self.kind == "brl":
                T, Ti = _balancing(A, self.real.B, self.real.C)
            else:
                T, Ti = _modal(A)
        except (np.linalg.LinAlgError, ValueError):
            return
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(Ti))):
            return
        M = self.Ti @ T
        self.P = _sym(M.T @ self.P @ M)
        self.T, self.Ti = T, Ti
        self.alpha = None

    def verify(self, L) -> float:
        """The bound the current ``P`` proves at ``L`` (gamma, sigma or r)."""
        r = self.real.transformed(self.T, self.Ti)
        A = r.A(L)
        if self.kind == "brl":
            return verify_brl(A, r.B, r.C, r.D, self.P)
        if self.kind == "shift":
            return _verify_shift(A, self.P)
        return _verify_disk(A, self.P)


class _CCPStep:
    """One convex-concave step on the BMIs in ``(P_j, L)`` jointly (a cvxpy DPP problem).

    With :math:`P = P_k + \\Delta P` and :math:`L = L_k + W\\delta` (``W = diag|L_k|``), the
    only non-convex term of every LMI is :math:`-(XY^T + YX^T)`,
    :math:`X = \\Delta P \\hat F W`, :math:`Y = \\hat c^T \\delta^T`. It is bounded above by
    :math:`\\alpha^{-1} X X^T + \\alpha Y Y^T` (from :math:`(X + \\alpha Y)(X + \\alpha Y)^T
    \\succeq 0`), and a Schur complement makes the bounded LMI linear in
    :math:`(\\Delta P, \\delta, \\gamma)`. Its feasible set lies inside the true one (every
    step is certified) and contains the current point (``dP = 0``, ``delta = 0``): the
    inner convex approximation of Tran Dinh, Gumussoy, Michiels and Diehl (2012) for BMIs,
    so the certified bound never increases. ``alpha`` balances
    :math:`\\|\\Delta P\\|/\\|P\\|` against :math:`\\|\\delta\\|`.

    The problem is built once with parameters (DPP) and re-solved with new data each
    round, which halves the time per round.
    """

    def __init__(self, states: list[_CertState], n: int, eps: float) -> None:
        import cvxpy as cp  # optional (the sdp extra): loaded when the method runs

        self.n = n
        self.delta = cp.Variable(n)
        drow = cp.reshape(self.delta, (1, n), order="F")
        self.s = cp.Variable()
        cons = [cp.abs(self.delta) <= _TRUST]
        self.params = []
        self.dPs = []
        for st in states:
            N = st.real.N
            par = {
                "P": cp.Parameter((N, N), symmetric=True),
                "PA": cp.Parameter((N, N)),
                "A": cp.Parameter((N, N)),
                "G": [cp.Parameter((N, N)) for _ in range(n)],
                "Xs": cp.Parameter((N, n)),
                "Ys": cp.Parameter((N, 1)),
            }
            dP = cp.Variable((N, N), symmetric=True)
            P = par["P"] + dP
            PA = par["PA"] + dP @ par["A"] - sum(self.delta[i] * par["G"][i] for i in range(n))
            X = dP @ par["Xs"]
            Y = par["Ys"] @ drow
            if st.kind == "brl":
                m, p = st.real.B.shape[1], st.real.C.shape[0]
                par["B"] = cp.Parameter((N, m))
                par["PB"] = cp.Parameter((N, m))
                par["C"] = cp.Parameter((p, N))
                D = st.real.D
                g = cp.Variable()
                PB = par["PB"] + dP @ par["B"]
                M = cp.bmat(
                    [
                        [PA + PA.T, PB, par["C"].T],
                        [PB.T, -g * np.eye(m), D.T],
                        [par["C"], D, -g * np.eye(p)],
                    ]
                )
                pad = np.zeros((m + p, n))
                Xb, Yb = cp.vstack([X, pad]), cp.vstack([Y, pad])
                cons.append(g <= self.s * st.bound)
            elif st.kind == "shift":
                M = PA + PA.T + 2.0 * st.bound * P
                Xb, Yb = X, Y
            else:
                M = cp.bmat([[-st.bound * P, PA.T], [PA, -st.bound * P]])
                pad = np.zeros((N, n))
                Xb, Yb = cp.vstack([pad, X]), cp.vstack([Y, pad])
            k = M.shape[0]
            Z = np.zeros((n, n))
            big = cp.bmat([[M, Xb, Yb], [Xb.T, -np.eye(n), Z], [Yb.T, Z, -np.eye(n)]])
            cons += [_sym(P) >> eps * np.eye(N), _sym(big) << -eps * np.eye(k + 2 * n)]
            self.params.append(par)
            self.dPs.append(dP)
        self.problem = cp.Problem(cp.Minimize(self.s), cons)

    def __call__(self, states: list[_CertState], L_k, opts: SDPOptions):
        """Solve from ``(P_k, L_k)``; returns ``(L, new P per state)`` or ``None``."""
        w = np.maximum(np.abs(L_k), 1e-3 * max(float(np.max(np.abs(L_k))), 1.0))
        for st, par in zip(states, self.params, strict=True):
            r = st.real.transformed(st.T, st.Ti)
            Ak = r.A(L_k)
            Ft = r.F * w  # F^ W
            if st.alpha is None:  # balance ||dP||/||P|| against ||delta||
                st.alpha = float(
                    np.linalg.norm(st.P, 2) * np.linalg.norm(Ft, 2) / np.linalg.norm(r.c)
                )
            ra = math.sqrt(st.alpha)
            PF = st.P @ Ft
            par["P"].value = _sym(st.P)
            par["PA"].value = st.P @ Ak
            par["A"].value = Ak
            for i in range(self.n):
                par["G"][i].value = np.outer(PF[:, i], r.c)
            par["Xs"].value = Ft / ra  # S = alpha I, scaled so that the Schur blocks are -I
            par["Ys"].value = ra * r.c.T
            if st.kind == "brl":
                par["B"].value = r.B
                par["PB"].value = st.P @ r.B
                par["C"].value = r.C
        status = _solve(self.problem, opts)
        if status not in ("optimal", "optimal_inaccurate") or self.delta.value is None:
            return None
        L = L_k + w * self.delta.value
        if not np.all(np.isfinite(L)):
            return None
        return L, [st.P + _sym(dP.value) for st, dP in zip(states, self.dPs, strict=True)]


class _CCPIteration:
    """The convex-concave iteration: certificate states, the DPP step, re-centering."""

    def __init__(self, chans, bounds, obs: AffineRealization, L, sigma, radius, opts) -> None:
        self.opts = opts
        self.obs = obs
        self.states: list[_CertState] = []
        for real, b in zip(chans, bounds, strict=True):  # strictly feasible start at L
            c = analysis_certificate(real, L, center=opts.center, options=opts)
            self.states.append(_CertState("brl", real, c.P, c.T, c.Ti, bound=b))
        for kind, bound in (("shift", sigma), ("disk", radius)):
            if bound is not None:
                c = self._pole(L, kind, bound)
                self.states.append(_CertState(kind, obs, c.P, c.T, c.Ti, bound=bound))
        self.n_brl = len(chans)
        self.sigma, self.radius = sigma, radius
        self.step = _CCPStep(self.states, obs.n_obs, opts.eps)

    def _pole(self, L, kind, bound, T=None, Ti=None) -> Certificate:
        """A pole certificate at ``L`` posed halfway between ``bound`` and the true spectrum.

        Maximizing the margin at ``bound`` itself gives, for the non-normal observer
        matrices here (poles from -10 to -5000), a ``P`` that certifies barely more than
        ``bound``; the step is then pinned by this constraint although the eigenvalues
        have room. Posing the LMI at the midpoint leaves that room to the step.
        """
        A_o = self.obs.A(L)
        lam = np.linalg.eigvals(A_o)
        true = -np.max(lam.real) if kind == "shift" else np.max(np.abs(lam))
        if (true > bound) if kind == "shift" else (true < bound):
            bound = 0.5 * (bound + true)
        return pole_certificate(A_o, kind, bound, T=T, Ti=Ti, options=self.opts)

    def recenter(self, L) -> int:
        """Replace loose certificates that limit the step by centered ones at ``L``.

        A channel certificate is replaced when its bound exceeds the exact norm by more
        than ``2 center`` and the centered P-step bound is lower (so the certified
        objective never increases; a channel with slack drifts to a loose certificate
        whose bilinear penalty then limits the joint step); a pole certificate when its
        margin is under half the margin of the true eigenvalues. The pole regions
        are constraints, not objectives: re-centering them never worsens the bound.
        """
        opts = self.opts
        vals = [st.verify(L) for st in self.states]
        count = 0
        for st, v in zip(self.states, vals, strict=True):
            if st.kind == "brl":
                if v <= (1.0 + 2.0 * opts.center) * hinf_norm(st.real.system(L)).value:
                    continue
                c = analysis_certificate(st.real, L, center=opts.center, options=opts)
                if c.value < v:
                    st.P, st.T, st.Ti, st.alpha = c.P, c.T, c.Ti, None
                    count += 1
                continue
            c = self._pole(L, st.kind, st.bound, st.T, st.Ti)
            if (c.value > v) if st.kind == "shift" else (c.value < v):
                st.P, st.alpha = c.P, None
                count += 1
        return count

    def _score(self, L) -> float:
        """Exact objective ``max_j ||G_j(L)||/b_j``, ``inf`` outside the pole region."""
        lam = np.linalg.eigvals(self.obs.A(L))
        if np.max(lam.real) > -self.sigma:
            return math.inf
        if self.radius is not None and np.max(np.abs(lam)) > self.radius:
            return math.inf
        st = self.states[: self.n_brl]
        return max(hinf_norm(s.real.system(L)).value / s.bound for s in st)

    def line_search(self, L, d) -> tuple[float, int]:
        """Longest step ``t`` in 1, 2, 4, ... along ``d`` while the exact objective improves.

        The convex upper bound of the bilinear terms makes the certified step short
        (measured: the exact objective keeps improving 30x further along it). Returns
        ``(t, evaluations)``; the point reached is re-certified by the analysis LMIs.
        """
        best_t, best = 1.0, self._score(L + d)
        evals = 1
        t = 1.0
        while t < _MAX_STEP:
            t *= 2.0
            val = self._score(L + t * d)
            evals += 1
            if not val < best:
                break
            best_t, best = t, val
        return best_t, evals

    def _poles_verify(self, L) -> bool:
        for st in self.states[self.n_brl :]:
            v = st.verify(L)
            if not ((v >= st.bound) if st.kind == "shift" else (v <= st.bound)):
                return False
        return True

    def restart(self, L) -> list[float]:
        """Fresh centered certificates at ``L`` (P-step); returns the tight BRL bounds."""
        tight = []
        for st in self.states:
            if st.kind == "brl":
                c = analysis_certificate(st.real, L, center=self.opts.center, options=self.opts)
                tight.append(c.optimum)
            else:
                c = self._pole(L, st.kind, st.bound)
            st.P, st.T, st.Ti, st.alpha = c.P, c.T, c.Ti, None
        return tight

    def __call__(self, L):
        """One round.

        With the line search: convex-concave step from the centered certificates at ``L``,
        line search, then a P-step at the point reached (fresh centered certificates in
        coordinates balanced there; their LMI optima are the reported bounds). Without it:
        the pure inner-approximation iteration (loose certificates re-centered, the others
        carried over), whose certified bound never increases.

        Returns a dict (``L``, verified bounds ``brl`` per channel, ``sigma``, ``radius``,
        ``t`` the accepted step multiple) or ``None`` if the SDP failed.
        """
        search = self.opts.line_search
        if not search:
            self.recenter(L)
        out = self.step(self.states, L, self.opts)
        if out is None:
            return None
        L_new, new_P = out
        for st, P in zip(self.states, new_P, strict=True):
            st.P = P
        t = 1.0
        brl = [st.verify(L_new) for st in self.states[: self.n_brl]]
        if search:
            t, _ = self.line_search(L, L_new - L)
            carried = [(st.P, st.T, st.Ti) for st in self.states]
            for tt in (t, 1.0) if t > 1.0 else (1.0,):
                Lt = L + tt * (L_new - L)
                tight = self.restart(Lt)  # the next round's P-step, and the tight bounds
                if self._poles_verify(Lt) and all(math.isfinite(v) for v in tight):
                    L_new, t, brl = Lt, tt, tight
                    break
            else:  # keep the convex-concave step with its own certificates
                for st, (P, T, Ti) in zip(self.states, carried, strict=True):
                    st.P, st.T, st.Ti, st.alpha = P, T, Ti, None
                t = 1.0
        step = {"L": L_new, "brl": brl, "sigma": math.nan, "radius": math.inf, "t": t}
        for st in self.states[self.n_brl :]:
            step["sigma" if st.kind == "shift" else "radius"] = st.verify(L_new)
        if not search:
            for st in self.states:
                st.rebalance(L_new)
        return step


def _pole_certs(aug, L, sigma, radius, opts):
    A_o = aug.error_matrix(L)
    T, Ti = _modal(A_o)
    shift = pole_certificate(A_o, "shift", sigma, T=T, Ti=Ti, options=opts)
    disk = None
    if radius is not None:
        disk = pole_certificate(A_o, "disk", radius, T=T, Ti=Ti, options=opts)
    return shift, disk


# --------------------------------------------------------------------------- method


def solve_sdp(
    problem: SynthesisProblem, *, progress: bool = False, **options: Any
) -> SynthesisResult:
    """Synthesize ``L`` by LMIs: the one-shot SDP of [9], then a certified iteration.

    Parameters
    ----------
    problem : SynthesisProblem
        The problem (24). Its band objective (38) is not an LMI objective here: it is
        reported, not optimized.
    progress : bool
        Progress bar over the rounds (stderr).
    **options
        Fields of :class:`SDPOptions` (``solver``, ``iterations``, ``objective``, ...).

    Returns
    -------
    SynthesisResult
        Built by :func:`dob_env.synthesis.result.make_result` (feasibility by the exact norms).
        Extra fields: ``one_shot`` (the SDP of [9]: gain ``L``, solver optimum
        ``lmi_gamma``, verified certificate ``gamma``, exact stacked norm
        ``stacked_exact``, certified ``sigma`` and ``radius``, ``metrics``; ``None`` when
        it found no gain), ``certified`` (the bounds the LMI certificates of the returned
        gain prove: ``wu_t`` and ``wp_s`` or ``stacked``, ``sigma``, ``radius``),
        ``lmi_objective`` (the certified value of the iteration's objective,
        ``objective_name``) and ``history`` (per iterate: ``phase``, ``certified``, the
        exact ``objective``, ``wu_t``, ``wp_s``, the line-search ``step`` and ``seconds``).

    Raises
    ------
    ConfigError
        Unknown or invalid option; unstable or non-proper weight; a problem no gain can
        satisfy (:func:`dob_env.synthesis.problem.check_necessary_conditions`: ``K`` does
        not stabilize :math:`P_n`, :math:`\\gamma < |W_p(j\\infty)|`, :math:`W_u \\ge 1`).

    Notes
    -----
    1. Realization (:func:`loop_realizations`): :math:`[W_u T;\\ W_p(1 - Q)]` with state
       :math:`[x_o; x_s; x_w]`; ``L`` enters only through :math:`\\tilde A - L\\tilde C`.
    2. One-shot SDP of [9]: bounded-real lemma on the stacked map, minimize
       :math:`\\gamma`, with *one* Lyapunov matrix :math:`P` shared by the BRL and the
       pole-region LMIs :math:`P_{11}(\\tilde A - L\\tilde C) + (\\cdot)^T + 2\\sigma_S
       P_{11} \\prec 0` (24d) and :math:`\\begin{bmatrix} -R P_{11} & (\\cdot)^T \\\\
       P_{11}(\\tilde A - L\\tilde C) & -R P_{11}\\end{bmatrix} \\prec 0`
       (:math:`|\\lambda| < R`, Chilali-Gahinet; :math:`R` = ``problem.radius``, the
       implementability bound or the ``solver.pole_cap`` safeguard: without a disk the
       LMI optimum is approached only as the observer poles go to infinity). The change
       of variables
       :math:`Y = P_{11} L` linearizes :math:`P A(L)` only if the coupling block
       :math:`P_{21} = 0` (otherwise :math:`P_{21} L = P_{21} P_{11}^{-1} Y`): ``P`` is
       block-diagonal between the observer state and the filter states. The common and
       block-diagonal ``P`` are the conservatism §4 of the paper describes: on the paper's
       problem the certified bound is about 8 times the exact norm of the gain found.
    3. Iteration (``step="ccp"``): one full Lyapunov matrix per channel and per pole
       region. Each round takes a convex-concave step in ``(P, L)`` jointly
       (:class:`_CCPStep`), extends it by doubling while the exact objective improves and
       the poles stay in the region, and re-certifies the point reached by the analysis
       LMIs (lossless for a fixed ``L``: the certificate matches the exact norm). With
       ``line_search=False`` it is the pure inner-approximation method, whose certified
       bound never increases. ``step="alternate"`` is the classical P-step / L-step
       alternation, which stalls here (see ``benchmarks/bench_synthesis_sdp.py``).
    4. Scaling: the BRL LMIs are posed in balanced coordinates, the pole-region LMIs in
       modal ones (the paper's numbers span 1e-2 to 1e8; in the ``tf2ss`` coordinates
       Clarabel returns inaccurate or no bounds). Every certificate is verified a
       posteriori in floating point (:func:`verify_brl`).
    5. Choice of the returned gain: the iterate feasible by the exact norms with the
       smallest exact objective of the iteration (else the smallest infeasible one).
    """
    if not isinstance(problem, SynthesisProblem):
        raise ConfigError("problem", f"expected a SynthesisProblem, got {type(problem).__name__}")
    opts = SDPOptions.from_options(options)
    check_necessary_conditions(problem)
    try:
        import cvxpy  # noqa: F401  (optional, the sdp extra: checked before the method runs)
    except ImportError as exc:  # pragma: no cover - optional dependency
        raise ConfigError("method", "method 'sdp' needs cvxpy (pip install '.[sdp]')") from exc
    with single_threaded_blas():
        return _solve_sdp(problem, opts, progress)


def _region_start(problem: SynthesisProblem, aug, sigma: float, radius: float | None):
    """A gain strictly inside the pole region: the initial poles, pushed in if needed."""
    poles = np.asarray(problem.initial_poles, dtype=float)
    poles = poles * max(1.0, 1.05 * sigma / float(np.min(np.abs(poles))))
    if radius is not None and np.max(np.abs(poles)) >= 0.95 * radius:
        lo, hi = sigma + 0.1 * (radius - sigma), sigma + 0.9 * (radius - sigma)
        poles = -np.geomspace(lo, hi, poles.size)
    return aug.place(poles)


def _solve_sdp(problem: SynthesisProblem, opts: SDPOptions, progress: bool) -> SynthesisResult:
    t0 = time.perf_counter()
    loop = loop_model(problem)
    aug = loop.aug
    reals = loop_realizations(loop)
    pm = problem.solver.pole_margin
    sigma = problem.sigma_s * (1.0 + pm)
    # the disk |lambda| <= R always: without it the one-shot gain is unbounded (its LMI
    # optimum is approached as the observer poles go to infinity, as for (38) itself)
    radius = problem.radius * (1.0 - pm)
    L0 = initial_gain(problem, loop)
    history: dict[str, list] = {
        key: [] for key in ("objective", "wu_t", "wp_s", "phase", "certified", "step", "seconds")
    }

    def record(L, phase, certified, step=math.nan):
        m = evaluate_gain(problem, L, loop)
        history["objective"].append(m.band_objective)
        history["wu_t"].append(m.wu_t)
        history["wp_s"].append(m.wp_s)
        history["phase"].append(phase)
        history["certified"].append(float(certified))
        history["step"].append(float(step))
        history["seconds"].append(time.perf_counter() - t0)
        return m

    if opts.objective == "channels":
        chans = [reals["wu_t"], reals["wp_s"]]
        bounds = [1.0, float(problem.gamma)]
        names = ["wu_t", "wp_s"]
        label = "max(||Wu T||, ||Wp(1-Q)||/gamma)"
    else:
        chans, bounds, names = [reals["stacked"]], [1.0], ["stacked"]
        label = "||[Wu T; Wp(1-Q)]||"

    def exact_objective(m, L):
        if opts.objective == "channels":
            return max(m.wu_t / bounds[0], m.wp_s / bounds[1])
        return _exact_norm(reals["stacked"], L)

    # 1. the one-shot SDP of [9], re-posed in the coordinates balanced at its solution
    one, Lref, status = None, L0, ""
    for _ in range(1 + opts.refine):
        out = _one_shot(reals["stacked"], sigma, radius, Lref, opts)
        status = out["status"]
        if out["L"] is None:
            break
        if one is None or out["gamma"] < one["gamma"]:
            one = out
        Lref = out["L"]
    region = f"max Re lambda <= -{problem.sigma_s:g}" + (
        f", |lambda| <= {problem.radius:.6g}" if radius is not None else ""
    )
    candidates = []
    one_shot = None
    if one is not None:
        stacked_exact = _exact_norm(reals["stacked"], one["L"])
        m1 = record(one["L"], "one-shot", one["gamma"])
        one_shot = {
            "L": one["L"],
            "lmi_gamma": one["lmi_gamma"],
            "gamma": one["gamma"],
            "stacked_exact": stacked_exact,
            "sigma": one["sigma"],
            "radius": one["radius"],
            "metrics": m1,
        }
        # ||Wu T||, ||Wp(1-Q)|| <= the stacked norm: the one-shot certificate bounds both
        cd1 = {k: one["gamma"] for k in names}
        cd1.update(sigma=one["sigma"], radius=one["radius"])
        cert1 = one["gamma"] * max(1.0 / b for b in bounds)
        candidates.append((one["L"], m1, cert1, cd1, "one-shot"))
        head = (
            f"one-shot SDP of [9] (one block-diagonal P for the stacked BRL and {region}): "
            f"LMI gamma = {one['gamma']:.4g} certifies ||[Wu T; Wp(1-Q)]|| (exact "
            f"{stacked_exact:.4g})"
        )
        L, cur = one["L"], cert1
    else:
        head = (
            f"the SDP of [9] found no gain: its LMIs (one block-diagonal Lyapunov matrix for "
            f"the stacked BRL and {region}) are {status or 'not solved'}"
        )
        if opts.iterations == 0:
            return make_result(
                problem, L0, method="sdp", iterations=0, seconds=time.perf_counter() - t0,
                history=history, message=head + "; returning L0", converged=False, loop=loop,
                one_shot=None, certified={}, lmi_objective=math.inf, objective_name=label,
            )  # fmt: skip
        L = _region_start(problem, aug, sigma, radius)
        head += "; the iteration starts from a pole placement inside the region"
        cur = math.inf

    # 2. the iteration on `label`, every iterate certified
    rounds, stop = 0, "iteration limit"
    trail = [cur]
    bar = None
    if progress and opts.iterations:
        bar = tqdm(total=opts.iterations, desc="dob synth (sdp)", unit="round", leave=False)
    ccp = None

    def ccp_round(L):
        nonlocal ccp
        if ccp is None:
            ccp = _CCPIteration(chans, bounds, _observer_realization(loop), L, sigma, radius, opts)
        return ccp(L)

    def alternate_round(L):
        certs = [analysis_certificate(real, L, center=opts.center, options=opts) for real in chans]
        shift, disk = _pole_certs(aug, L, sigma, radius, opts)
        return _l_step(
            list(zip(chans, certs, strict=True)), shift, disk, aug, L, sigma, radius, bounds, opts
        )

    round_fn = ccp_round if opts.step == "ccp" else alternate_round
    for k in range(opts.iterations):
        try:
            step = round_fn(L)
        except (NonFiniteError, np.linalg.LinAlgError, ValueError) as exc:
            stop = f"round {k + 1} failed ({exc})"
            break
        if bar is not None:
            bar.update(1)
        if step is None:
            stop = f"the SDP of round {k + 1} failed"
            break
        ok = step["sigma"] >= sigma and (radius is None or step["radius"] <= radius)
        new = max(v / b for v, b in zip(step["brl"], bounds, strict=True))
        if not (ok and math.isfinite(new)):
            stop = f"round {k + 1}: the certificate did not verify"
            break
        rounds = k + 1
        phase = f"{opts.step} {rounds}"
        try:
            m = record(step["L"], phase, new, step.get("t", 1.0))
        except DobEnvError as exc:
            stop = f"round {rounds}: the exact analysis of its gain failed ({exc})"
            break
        cd = dict(zip(names, step["brl"], strict=True))
        cd.update(sigma=step["sigma"], radius=step["radius"])
        candidates.append((step["L"], m, new, cd, phase))
        trail.append(min(cur, new))
        L, cur = step["L"], min(cur, new)
        if len(trail) > _PATIENCE and trail[-1 - _PATIENCE] - cur < _PATIENCE * opts.tol * cur:
            stop = (
                f"converged (the last {_PATIENCE} rounds improved the certified bound by "
                f"< {_PATIENCE * opts.tol:g})"
            )
            break
    if bar is not None:
        bar.close()
    if not candidates:
        return make_result(
            problem, L0, method="sdp", iterations=rounds, seconds=time.perf_counter() - t0,
            history=history, message=f"{head}; {stop}; returning L0", converged=False,
            loop=loop, one_shot=None, certified={}, lmi_objective=math.inf, objective_name=label,
        )  # fmt: skip

    def key(c):
        Lc, m, _cert, _cd, _ph = c
        feas = m.feasible and (
            problem.max_pole_magnitude is None
            or m.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
        )
        return (not feas, exact_objective(m, Lc))

    L_best, m_best, cert_best, cd_best, phase = min(candidates, key=key)
    msg = (
        f"{head}; {rounds} {opts.step} rounds on {label}, {stop}; returned the {phase} gain, "
        f"certified {cert_best:.4g} (exact {exact_objective(m_best, L_best):.4g})"
    )
    return make_result(
        problem,
        L_best,
        method="sdp",
        iterations=rounds,
        seconds=time.perf_counter() - t0,
        history=history,
        message=msg,
        converged=True,
        loop=loop,
        one_shot=one_shot,
        certified=cd_best,
        lmi_objective=float(cert_best),
        objective_name=label,
    )


def _exact_norm(real: AffineRealization, L) -> float:
    return float(hinf_norm(real.system(L)).value)
