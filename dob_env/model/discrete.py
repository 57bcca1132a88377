"""Exact discretizations of the continuous laws: the zero- and first-order holds, and the observer.

The loop runs at ``1/dt`` Hz: the command is held over each sample (a zero-order hold,
exact for the plant), while the measured angle moves within it. The observer (18) driven by
the held measurement (the paper's form, ``hold="zoh"``) therefore lags it by half a sample.
Its *first-order-hold* form (``hold="foh"``) integrates (18) exactly for a measurement that
moves linearly between samples, with the command still held: the discrete equivalent of the
continuous observer over the hold, and a sampled-data correction of the DOB. Both are built
here once; the simulator's kernel runs them, :mod:`dob_env.analysis.sampled` analyses them.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

try:  # optional: keeps tiny matrix exponentials single-threaded (see blas_one_thread)
    from threadpoolctl import ThreadpoolController
except ImportError:  # pragma: no cover - depends on the environment
    ThreadpoolController = None

from dob_env.errors import ConfigError, check_finite, check_positive
from dob_env.model.observer import AugmentedSystem

__all__ = [
    "OBSERVER_HOLDS",
    "READOUTS",
    "DiscreteObserver",
    "blas_one_thread",
    "discrete_observer",
    "discrete_observers",
    "discretize_foh",
    "discretize_zoh",
]

#: Discretizations of the observer's measurement input.
OBSERVER_HOLDS = ("zoh", "foh")
#: Readouts of the observer, rows of :attr:`DiscreteObserver.readouts`: the estimate ŵ, the
#: rate estimate ẏ̂, the predicted output ŷ and the resonant modes' part of ŵ.
READOUTS = ("w_hat", "ydot_hat", "y_hat", "w_hat_modes")

_BLAS_CONTROLLER = None
_BLAS_DEPTH = 0  # blas_one_thread() contexts open in this thread of control


@contextlib.contextmanager
def blas_one_thread():
    """Limit BLAS/LAPACK to one thread for the duration of small ``expm`` calls.

    On a busy machine ``scipy.linalg.expm`` of a 7x7 matrix can take orders of magnitude
    longer than its arithmetic: its LAPACK solve wakes an OpenBLAS worker thread that must
    wait for a CPU (``benchmarks/bench_envs.py`` times the resets that discretize). With
    ``threadpoolctl`` installed the limit is scoped to the context; without it this is a
    no-op (same results, only slower under CPU contention). Setting the limit costs more
    than a small ``expm``, so a caller discretizing many observers opens one context around
    them all (the vector env's autoreset does): contexts inside it cost nothing.
    """
    global _BLAS_CONTROLLER, _BLAS_DEPTH
    if ThreadpoolController is None or _BLAS_DEPTH:
        _BLAS_DEPTH += 1
        try:
            yield
        finally:
            _BLAS_DEPTH -= 1
        return
    if _BLAS_CONTROLLER is None:
        _BLAS_CONTROLLER = ThreadpoolController()
    with _BLAS_CONTROLLER.limit(limits=1, user_api="blas"):
        _BLAS_DEPTH += 1
        try:
            yield
        finally:
            _BLAS_DEPTH -= 1


def discretize_zoh(A, B, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization :math:`A_d = e^{A\\,dt}`, :math:`B_d = \\int_0^{dt} e^{As}ds\\,B`.

    Computed as one matrix exponential of ``[[A, B], [0, 0]] dt`` (``scipy.linalg.expm``),
    which stays exact and stable for stiff (kHz) observers at a 1 ms sample time.

    Parameters
    ----------
    A : array_like, shape (n, n) or (k, n, n)
        One system matrix or a stack of them (discretized in one ``expm`` call).
    B : array_like, shape (n, m) or (k, n, m)
    dt : float

    Raises
    ------
    NonFiniteError
        If the result is not finite (an unstable system growing past float range).
    """
    A = np.asarray(A, dtype=float)
    stacked = A.ndim == 3
    A = A if stacked else np.atleast_2d(A)[None]
    n = A.shape[-1]
    B = np.asarray(B, dtype=float).reshape(A.shape[0], n, -1)
    m = B.shape[-1]
    M = np.zeros((A.shape[0], n + m, n + m))
    M[:, :n, :n] = A * dt
    M[:, :n, n:] = B * dt
    with blas_one_thread():
        E = expm(M)
    Ad, Bd = E[:, :n, :n], E[:, :n, n:]
    check_finite("discretization", Ad)
    check_finite("discretization", Bd)
    return (Ad, Bd) if stacked else (Ad[0], Bd[0])


def discretize_foh(A, B_hold, B_ramp, dt: float) -> tuple[np.ndarray, ...]:
    """Exact discretization with held inputs ``B_hold`` and linearly moving inputs ``B_ramp``.

    For :math:`\\dot x = A x + B_h u_h + B_r u_r` with :math:`u_h` constant and :math:`u_r`
    linear between samples, :math:`u_r(t_k + s) = u_{r,k} + s (u_{r,k+1} - u_{r,k})/dt`:

    .. math:: x_{k+1} = A_d x_k + B_{h,d} u_{h,k} + \\Gamma_0 u_{r,k} + \\Gamma_1 u_{r,k+1},

    from one matrix exponential of ``[[A, B_h, B_r, 0], [0, 0, 0, 0], [0, 0, 0, I/dt],
    [0, 0, 0, 0]] dt`` (the triangle hold of Franklin, Powell & Workman, *Digital Control
    of Dynamic Systems*, §6.3.2).

    Parameters
    ----------
    A : array_like, shape (n, n) or (k, n, n)
    B_hold : array_like, shape (n, m_h) or (k, n, m_h)
    B_ramp : array_like, shape (n, m_r) or (k, n, m_r)
    dt : float

    Returns
    -------
    (A_d, B_hd, Gamma_0, Gamma_1) : ndarrays
    """
    A = np.asarray(A, dtype=float)
    stacked = A.ndim == 3
    A = A if stacked else np.atleast_2d(A)[None]
    k, n = A.shape[0], A.shape[-1]
    Bh = np.asarray(B_hold, dtype=float).reshape(k, n, -1)
    Br = np.asarray(B_ramp, dtype=float).reshape(k, n, -1)
    mh, mr = Bh.shape[-1], Br.shape[-1]
    size = n + mh + 2 * mr
    M = np.zeros((k, size, size))
    M[:, :n, :n] = A * dt
    M[:, :n, n : n + mh] = Bh * dt
    M[:, :n, n + mh : n + mh + mr] = Br * dt
    M[:, n + mh : n + mh + mr, n + mh + mr :] = np.eye(mr)  # (I/dt) * dt
    with blas_one_thread():
        E = expm(M)
    Ad = E[:, :n, :n]
    Bhd = E[:, :n, n : n + mh]
    g1 = E[:, :n, n + mh : n + mh + mr]  # int_0^dt e^{As} ds B_r
    g2 = E[:, :n, n + mh + mr :]  # int_0^dt e^{A(dt - s)} s ds B_r / dt
    gamma1 = g2
    gamma0 = g1 - g2
    out = (Ad, Bhd, gamma0, gamma1)
    for M_ in out:
        check_finite("discretization", M_)
    return out if stacked else tuple(M_[0] for M_ in out)


@dataclass(frozen=True, eq=False)
class DiscreteObserver:
    """The observer (18) as the sampled loop runs it, with its readouts.

    The state :math:`\\xi_k` advances as
    :math:`\\xi_{k+1} = A_d \\xi_k + B_d [v_k, y_k]^T` and every readout is
    :math:`r_k = R \\xi_k + f\\,y_k` (rows :data:`READOUTS`). With ``hold="zoh"`` (the
    paper's form) :math:`\\xi = \\hat x` and :math:`f = 0`. With ``hold="foh"``,
    :math:`\\hat x_k = \\xi_k + \\Gamma_1 y_k` (:func:`discretize_foh`), so the state's
    ``y`` column is :math:`\\Gamma_0 + A_d\\Gamma_1` and :math:`f = R\\,\\Gamma_1`.

    Attributes
    ----------
    Od : ndarray, shape (n, n + 2)
        ``[A_d, B_d]`` (inputs ``[v, y]``, ``v = u - ŵ + r`` the known input).
    readouts : ndarray, shape (4, n)
        :math:`R`.
    feedthrough : ndarray, shape (4,)
        :math:`f`.
    gamma1 : ndarray, shape (n,)
        :math:`\\Gamma_1` (zeros for ``zoh``): :math:`\\hat x_k = \\xi_k + \\Gamma_1 y_k`.
    hold : str
    lookahead : float
        Time [s] ahead at which ŵ (and its modes' part) is read (see :meth:`AugmentedSystem.readouts`).
    """

    Od: np.ndarray
    readouts: np.ndarray
    feedthrough: np.ndarray
    gamma1: np.ndarray
    hold: str
    lookahead: float

    @property
    def n(self) -> int:
        """Observer order."""
        return self.Od.shape[0]

    def initial_state(self, x_hat, y) -> np.ndarray:
        """:math:`\\xi = \\hat x - \\Gamma_1 y` of an estimate ``x_hat`` (``(n,)`` or ``(N, n)``) at output ``y``."""
        x_hat = np.asarray(x_hat, dtype=float)
        if self.hold == "zoh":
            return x_hat
        return x_hat - np.multiply.outer(np.asarray(y, dtype=float), self.gamma1)


def discrete_observers(
    aug: AugmentedSystem, gains, dt: float, *, hold: str = "zoh", lookahead: float = 0.0
) -> list[DiscreteObserver]:
    """:class:`DiscreteObserver` of each gain in ``gains`` (one ``expm`` call for all).

    Parameters
    ----------
    aug : AugmentedSystem
        Nominal plant and internal model.
    gains : sequence of array_like
        Observer gains (``tf2ss``).
    dt : float
        Sample time [s].
    hold : {"zoh", "foh"}
        Discretization of the measurement input (see the module docstring).
    lookahead : float
        Time [s] ahead at which ŵ is read (0: the paper's :math:`\\tilde C_w \\hat x`).
    """
    if hold not in OBSERVER_HOLDS:
        raise ConfigError("observer_hold", f"must be one of {list(OBSERVER_HOLDS)}, got {hold!r}")
    dt = check_positive("dt", dt)
    lookahead = check_positive("w_hat_lookahead", lookahead, allow_zero=True)
    gains = [aug.check_gain(L) for L in gains]
    A = np.stack([aug.error_matrix(L) for L in gains])
    R = aug.readouts(lookahead)
    n = aug.n
    out = []
    if hold == "zoh":
        B = np.stack([np.hstack([aug.B, L.reshape(-1, 1)]) for L in gains])
        Ad, Bd = discretize_zoh(A, B, dt)
        for j in range(len(gains)):
            od = np.concatenate([Ad[j], Bd[j]], axis=-1)
            out.append(
                DiscreteObserver(od, R, np.zeros(len(READOUTS)), np.zeros(n), hold, lookahead)
            )
        return out
    Bv = np.stack([aug.B for _ in gains])
    By = np.stack([L.reshape(-1, 1) for L in gains])
    Ad, Bvd, g0, g1 = discretize_foh(A, Bv, By, dt)
    for j in range(len(gains)):
        y_col = g0[j] + Ad[j] @ g1[j]
        od = np.concatenate([Ad[j], Bvd[j], y_col], axis=-1)
        out.append(DiscreteObserver(od, R, (R @ g1[j])[:, 0], g1[j][:, 0], hold, lookahead))
    return out


def discrete_observer(
    aug: AugmentedSystem, L, dt: float, *, hold: str = "zoh", lookahead: float = 0.0
) -> DiscreteObserver:
    """:class:`DiscreteObserver` of one gain (see :func:`discrete_observers`)."""
    return discrete_observers(aug, [L], dt, hold=hold, lookahead=lookahead)[0]
