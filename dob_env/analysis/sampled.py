"""The loop as it runs: the 1/dt Hz sampled-data DOB loop, linearized and exactly discretized.

The robust-stability condition (24b) is stated for the continuous-time design model. The
loop that runs samples the angle every ``dt``, holds the control over the sample
(zero-order hold), computes the feedback linearization (32) from the sampled angle and may
see the angle a few samples late. :class:`SampledLoop` is that loop, linearized about
:math:`\\theta = 0` and discretized exactly, so that the guarantees can be checked where
the loop runs:

* :meth:`SampledLoop.wu_t`: :math:`\\|W_u T_d\\|_\\infty` on the unit circle, the sampled
  counterpart of (24b). Because the actuator uncertainty of (30)-(31) is a static gain on
  the held command, :math:`T_{in} = K_N v = \\bar K_N (1 + \\delta) v` with
  :math:`|\\delta| \\le r_K/\\bar K_N = W_u`, it enters the sampled loop exactly as
  :math:`q_k = \\delta v_k` at the hold; by the small-gain theorem (discrete time)
  :math:`\\|W_u T_d\\|_\\infty < 1` proves the sampled loop stable for every slope of the
  uncertainty set (and every causal LTI perturbation of norm :math:`\\le W_u`).
* :meth:`SampledLoop.spectral_radius`, :meth:`SampledLoop.stable_slopes`: eigenvalues of the
  loop at a given slope (and delay), and the range of slopes that keeps it stable.

Everything is built from the model's own pieces (plant (25), controller (33), observer (18))
with python-control's ``c2d``; nothing here is specific to one gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import control as ct
import numpy as np

from dob_env.analysis.hinf import hinf_norm
from dob_env.errors import ConfigError, check_finite, check_int, check_positive
from dob_env.model.controller import OuterController
from dob_env.model.discrete import READOUTS, DiscreteObserver, discrete_observer
from dob_env.model.observer import AugmentedSystem
from dob_env.model.plant import PendulumParams

__all__ = ["INPUTS", "OUTPUTS", "SampledLoop", "SampledNorm", "discrete_peak"]

#: Inputs of :meth:`SampledLoop.system`: ``q`` the perturbation added to the held command
#: (v units, before the actuator slope), ``r`` a residual torque added to v and to the
#: observer's known input (as the envs' residual), ``n`` additive sensor noise [rad],
#: ``d`` a disturbance torque at the plant [N m], held over the sample.
INPUTS = ("q", "r", "n", "d")
#: Outputs: ``v`` the total command (32), ``theta`` the true angle, ``y`` the measured
#: angle, ``e`` the measured error (reference 0), ``u`` the lead compensator's output,
#: ``w_hat`` the DOB estimate (with its readout), ``y_hat`` the observer's predicted
#: output, ``ydot_hat`` its rate estimate and ``w_hat_modes`` the part of ŵ its resonant
#: modes explain (the readouts of :data:`dob_env.model.discrete.READOUTS`).
OUTPUTS = ("v", "theta", "y", "e", "u", "w_hat", "y_hat", "ydot_hat", "w_hat_modes")


@dataclass(frozen=True)
class SampledNorm:
    """A peak gain of a discrete-time system on the unit circle.

    Attributes
    ----------
    value : float
        The peak (``inf`` if the loop is unstable).
    frequency_hz : float
        Where it is reached [Hz] (``nan`` if unstable).
    stable : bool
        Whether every closed-loop eigenvalue lies inside the unit circle.
    """

    value: float
    frequency_hz: float
    stable: bool


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """The DOB loop sampled at ``dt``: physical plant, sampled (32)+(33), ZOH observer.

    Parameters
    ----------
    plant : PendulumParams
        The pendulum (25); ``plant.K_N_nominal`` is the controller's model slope. The slope
        of the analysed loop is an argument of each method (default ``plant.K_N_nominal``).
    controller : OuterController
        Lead compensator (33), discretized by ZOH as the simulator runs it.
    aug : AugmentedSystem or None
        The observer's model (nominal plant and internal model); ``None`` (or ``L`` None):
        no DOB.
    L : array_like or None
        Observer gain (``tf2ss`` realization).
    dt : float
        Sample time [s].
    delay_steps : int
        Samples by which the measured angle lags the true one.
    w_hat_lookahead : float
        Time [s] ahead at which the DOB estimate is read: :math:`\\hat w_k =
        [0\\ C_w e^{A_w h}] \\hat x_k` (0: the paper's readout :math:`\\tilde C_w \\hat x_k`).
    observer_hold : {"zoh", "foh"}
        The observer's discretization (:mod:`dob_env.model.discrete`), as the simulator runs it.
    observer : DiscreteObserver or None
        The discretized observer, if already computed (it depends on ``L``, ``dt``, the hold
        and the lookahead only; loops that differ in slope or delay can share it).
    gravity : bool
        Linearize gravity :math:`mgl\\,\\theta` and the sampled feedback linearization
        :math:`-mgl\\,y_k/\\bar K_N` (True, the loop as it runs) or assume the feedback
        linearization exact, :math:`P = P_n (K_N/\\bar K_N)` (False, the design model of
        (11) sampled).
    residual_known : bool
        Whether the observer's known input includes the residual ``r`` (True, the envs'
        default) or the residual reaches the plant outside it (False, the envs'
        ``residual_in_observer=False``).

    Notes
    -----
    State :math:`X_k = [\\theta_k, \\dot\\theta_k, x_{K,k}, \\hat x_k, \\theta_{k-1}, \\dots,
    \\theta_{k-d}]`. At sample :math:`k`: :math:`y_k = \\theta_{k-d} + n_k`,
    :math:`e_k = -y_k`, :math:`u_k = C_K x_{K,k} + D_K e_k`, :math:`\\hat w_k = c_w \\hat x_k`,
    :math:`v_k = -mgl\\,y_k/\\bar K_N + u_k - \\hat w_k + r_k`; the plant integrates
    :math:`J\\ddot\\theta + b\\dot\\theta + k\\theta = mgl\\,\\theta + K_N (v_k + q_k) + d_k`
    over the sample with the input held (exact ZOH), the controller and observer advance by
    their ZOH discretizations with inputs :math:`e_k` and :math:`[u_k - \\hat w_k + r_k,
    y_k]` (as :func:`dob_env.sim.kernel.step_kernel`). The map from :math:`q` to :math:`v`
    is :math:`-T_d`: with :math:`q = \\delta v` the loop is the loop at slope
    :math:`(1 + \\delta) K_N`.
    """

    plant: PendulumParams
    controller: OuterController
    aug: AugmentedSystem | None
    L: np.ndarray | None
    dt: float
    delay_steps: int = 0
    w_hat_lookahead: float = 0.0
    observer_hold: str = "zoh"
    gravity: bool = True
    observer: DiscreteObserver | None = None
    residual_known: bool = True
    _blocks: dict = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", check_positive("dt", self.dt))
        object.__setattr__(self, "delay_steps", check_int("delay_steps", self.delay_steps, 0))
        object.__setattr__(
            self,
            "w_hat_lookahead",
            check_positive("w_hat_lookahead", self.w_hat_lookahead, allow_zero=True),
        )
        if self.L is not None:
            if self.aug is None:
                raise ConfigError("aug", "an observer gain needs its augmented system")
            L = self.aug.check_gain(self.L)
            L.setflags(write=False)
            object.__setattr__(self, "L", L)

    # ------------------------------------------------------------------ pieces
    @property
    def has_dob(self) -> bool:
        """Whether the loop has a DOB."""
        return self.L is not None

    @property
    def _controller_d(self) -> tuple[np.ndarray, ...]:
        return _controller_blocks(self.controller, self.dt)

    @cached_property
    def observer_model(self) -> DiscreteObserver:
        """The observer as the kernel runs it (:func:`dob_env.model.discrete.discrete_observer`)."""
        if self.observer is not None:
            return self.observer
        return discrete_observer(
            self.aug, self.L, self.dt, hold=self.observer_hold, lookahead=self.w_hat_lookahead
        )

    def _plant_d(self, K_N: float) -> tuple[np.ndarray, np.ndarray]:
        """ZOH of :math:`[\\theta, \\dot\\theta]` with the torque input."""
        p = self.plant
        return _plant_blocks(p.m, p.l, p.b, p.k, p.g, self.dt, self.gravity)

    # ------------------------------------------------------------------ the loop
    def matrices(self, K_N: float | None = None, *, cache: bool = True) -> tuple[np.ndarray, ...]:
        """``(A, B, C, D)`` of the loop at slope ``K_N`` (inputs :data:`INPUTS`, outputs :data:`OUTPUTS`).

        Kept per slope unless ``cache`` is False (sweeps that visit many slopes).
        """
        p = self.plant
        kn = p.K_N_nominal if K_N is None else float(check_finite("K_N", K_N))
        key = kn
        if key in self._blocks:
            return self._blocks[key]
        Ak, Bk, Ck, Dk = self._controller_d
        nk = Ak.shape[0] if Ak.size else 0
        if self.has_dob:
            ob = self.observer_model
            no = ob.n
            Ao, Bo = ob.Od[:, :no], ob.Od[:, no:]
            names = ("w_hat", "y_hat", "ydot_hat", "w_hat_modes")
            R = ob.readouts[[READOUTS.index(r) for r in names]]
            F = ob.feedthrough[[READOUTS.index(r) for r in names]]
        else:
            Ao, Bo, R = np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((4, 0))
            F = np.zeros(4)
            no = 0
        d = self.delay_steps
        ns = 2 + nk + no + d
        i_k, i_o, i_d = 2, 2 + nk, 2 + nk + no
        ni, nout = len(INPUTS), len(OUTPUTS)
        iq, ir, inn, idist = (INPUTS.index(n) for n in ("q", "r", "n", "d"))
        # measured angle y = Y x + n: the delayed angle
        Y = np.zeros(ns)
        Y[i_d + d - 1 if d else 0] = 1.0
        Yn = np.zeros(ni)
        Yn[inn] = 1.0
        # e = -y; u = Ck xk + Dk e; w = R0 xo; v_obs = u - w + r; v = -mgl/K̄N y + v_obs
        E, En = -Y, -Yn
        U = np.zeros(ns)
        if nk:
            U[i_k : i_k + nk] = Ck[0]
        U = U + Dk[0, 0] * E
        Un = Dk[0, 0] * En
        W = F[0] * Y
        Wn = F[0] * Yn
        if no:
            W[i_o : i_o + no] += R[0]
        Vobs, Vobs_n = U - W, Un - Wn
        fl = p.mgl / p.K_N_nominal if self.gravity else 0.0
        V, Vn = Vobs - fl * Y, Vobs_n - fl * Yn
        Vn[ir] += 1.0  # r reaches v, and the observer's known input unless it is unknown
        if self.residual_known:
            Vobs_n[ir] += 1.0
        Pa, Pb = self._plant_d(kn)
        scale = kn  # torque = K_N (v + q)
        A = np.zeros((ns, ns))
        B = np.zeros((ns, ni))
        # plant: x+ = Pa x + Pb (K_N (v + q) + d)
        A[0:2, 0:2] = Pa
        A[0:2] += scale * Pb @ V[None, :]
        B[0:2] += scale * Pb @ Vn[None, :]
        B[0:2, iq] += scale * Pb[:, 0]
        B[0:2, idist] += Pb[:, 0]
        if nk:  # controller: xk+ = Ak xk + Bk e
            A[i_k : i_k + nk, i_k : i_k + nk] += Ak
            A[i_k : i_k + nk] += Bk @ E[None, :]
            B[i_k : i_k + nk] += Bk @ En[None, :]
        if no:  # observer: xo+ = Ao xo + Bo [v_obs; y]
            A[i_o : i_o + no, i_o : i_o + no] += Ao
            A[i_o : i_o + no] += Bo[:, :1] @ Vobs[None, :] + Bo[:, 1:2] @ Y[None, :]
            B[i_o : i_o + no] += Bo[:, :1] @ Vobs_n[None, :] + Bo[:, 1:2] @ Yn[None, :]
        if d:  # delay line: theta_{k}, theta_{k-1}, ... shift
            A[i_d, 0] = 1.0
            for j in range(1, d):
                A[i_d + j, i_d + j - 1] = 1.0
        C = np.zeros((nout, ns))
        D = np.zeros((nout, ni))
        rows = {
            "v": (V, Vn),
            "y": (Y, Yn),
            "e": (E, En),
            "u": (U, Un),
            "w_hat": (W, Wn),
        }
        theta = np.zeros(ns)
        theta[0] = 1.0
        rows["theta"] = (theta, np.zeros(ni))
        yh, ydh, wm = F[1] * Y, F[2] * Y, F[3] * Y
        if no:
            yh[i_o : i_o + no] += R[1]
            ydh[i_o : i_o + no] += R[2]
            wm[i_o : i_o + no] += R[3]
        rows["y_hat"] = (yh, F[1] * Yn)
        rows["ydot_hat"] = (ydh, F[2] * Yn)
        rows["w_hat_modes"] = (wm, F[3] * Yn)
        for j, name in enumerate(OUTPUTS):
            C[j], D[j] = rows[name]
        out = (A, B, C, D)
        for M in out:
            M.setflags(write=False)
        if cache:
            self._blocks[key] = out
        return out

    def system(self, K_N: float | None = None) -> ct.StateSpace:
        """The loop at slope ``K_N`` as a discrete python-control system with named signals."""
        A, B, C, D = self.matrices(K_N)
        return ct.ss(A, B, C, D, self.dt, inputs=list(INPUTS), outputs=list(OUTPUTS))

    def eigenvalues(self, K_N: float | None = None) -> np.ndarray:
        """Closed-loop eigenvalues at slope ``K_N``."""
        return np.linalg.eigvals(self.matrices(K_N)[0])

    def spectral_radius(self, K_N: float | None = None) -> float:
        """Largest eigenvalue modulus at slope ``K_N`` (``< 1``: stable)."""
        return float(np.max(np.abs(self.eigenvalues(K_N))))

    def response(self, theta, output: str = "v", input: str = "q", K_N: float | None = None):
        """Frequency response ``output``/``input`` at :math:`z = e^{j\\theta}` (``theta`` in rad/sample).

        One eigendecomposition of the loop matrix, then a vectorized evaluation; falls back
        to a solve per frequency if it is defective.
        """
        A, B, C, D = self.matrices(K_N)
        b = B[:, INPUTS.index(input)]
        c = C[OUTPUTS.index(output)]
        d = D[OUTPUTS.index(output), INPUTS.index(input)]
        z = np.exp(1j * np.asarray(theta, dtype=float))
        lam, X = np.linalg.eig(A)
        if np.linalg.cond(X) < 1e10:
            residues = (c @ X) * np.linalg.solve(X, b)
            # a sum, not a matrix product: BLAS threads would cost more than the arithmetic
            return (residues[:, None] / (z[None, :] - lam[:, None])).sum(axis=0) + d
        eye = np.eye(A.shape[0])  # pragma: no cover - defective loop matrix
        return np.array([c @ np.linalg.solve(zi * eye - A, b) + d for zi in z])

    def wu_t_response(self, theta, K_N: float | None = None) -> np.ndarray:
        """:math:`W_u |T_d(e^{j\\theta})|` at normalized frequencies ``theta`` [rad/sample]."""
        return self.plant.uncertainty_weight() * np.abs(self.response(theta, "v", "q", K_N))

    def wu_t(self, K_N: float | None = None) -> SampledNorm:
        """:math:`\\|W_u T_d\\|_\\infty`, the sampled (24b), at slope ``K_N`` (default nominal).

        :math:`T_d = -G_{q \\to v}` on the unit circle, by
        :func:`dob_env.analysis.hinf.hinf_norm` (SLICOT's AB13DD, its peak certified by a
        level-set test); ``W_u = r_K/\\bar K_N`` of (31). ``inf`` if the loop is unstable.
        """
        A, B, C, D = self.matrices(K_N)
        if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
            return SampledNorm(math.inf, math.nan, False)
        iq, iv = INPUTS.index("q"), OUTPUTS.index("v")
        sys = ct.ss(A, B[:, iq : iq + 1], C[iv : iv + 1], D[iv : iv + 1, iq : iq + 1], self.dt)
        peak = hinf_norm(sys)  # AB13DD, its peak certified by a level-set test
        wu = self.plant.uncertainty_weight()
        return SampledNorm(wu * peak.value, peak.frequency / (2.0 * math.pi), True)

    def stable_slopes(self, low: float = 0.0, high: float | None = None, points: int = 401):
        """The interval of slopes :math:`K_N` around the nominal one that keeps the loop stable.

        Sweeps ``points`` slopes in ``[low, high]`` (default ``[0, 4 K̄N]``) and returns
        ``(k_min, k_max)``, the connected stable interval containing the nominal slope,
        refined by bisection to 1e-6 relative; ``(nan, nan)`` if the nominal loop is
        unstable.
        """
        knn = self.plant.K_N_nominal
        high = 4.0 * knn if high is None else high
        if self.spectral_radius(knn) >= 1.0:
            return math.nan, math.nan
        grid = np.linspace(low, high, points)

        def stable(k):
            return k > 0 and self.spectral_radius(k) < 1.0

        def edge(inside, outside):
            for _ in range(60):
                mid = 0.5 * (inside + outside)
                if stable(mid):
                    inside = mid
                else:
                    outside = mid
                if abs(outside - inside) <= 1e-6 * knn:
                    break
            self._blocks.clear()
            return inside

        below = [k for k in grid if k < knn]
        above = [k for k in grid if k > knn]
        lo = knn
        for k in reversed(below):
            if not stable(k):
                lo = edge(lo, k)
                break
            lo = k
        hi = knn
        for k in above:
            if not stable(k):
                hi = edge(hi, k)
                break
            hi = k
        self._blocks.clear()
        return float(lo), float(hi)


@lru_cache(maxsize=64)
def _controller_blocks(controller: OuterController, dt: float) -> tuple[np.ndarray, ...]:
    """ZOH of the outer controller ``(A, B, C, D)`` (cached, read-only)."""
    kd = ct.c2d(controller.ss(), dt, "zoh")
    out = tuple(np.atleast_2d(np.asarray(M, dtype=float)) for M in (kd.A, kd.B, kd.C, kd.D))
    for M in out:
        M.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def _plant_blocks(m, l, b, k, g, dt: float, gravity: bool) -> tuple[np.ndarray, np.ndarray]:
    """ZOH of the linearized pendulum (25), :math:`[\\theta, \\dot\\theta]`, torque input (cached)."""
    p = PendulumParams(m=m, l=l, b=b, k=k, g=g)
    stiff = (p.mgl - p.k) if gravity else -p.k
    A = np.array([[0.0, 1.0], [stiff / p.J, -p.b / p.J]])
    B = np.array([[0.0], [1.0 / p.J]])
    sys = ct.c2d(ct.ss(A, B, np.eye(2), np.zeros((2, 1))), dt, "zoh")
    out = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    for M in out:
        M.setflags(write=False)
    return out


def discrete_peak(A, B, C, D) -> tuple[float, float]:
    """Peak gain and its frequency [rad/sample] of a stable discrete system.

    The largest singular value of :math:`C (zI - A)^{-1} B + D` on the unit circle, by
    :func:`dob_env.analysis.hinf.hinf_norm` (SLICOT's AB13DD, its peak certified by a
    level-set test: AB13DD alone misses some peaks); the caller checks stability first.
    """
    peak = hinf_norm(ct.ss(A, B, C, D, 1.0))
    return float(peak.value), float(peak.frequency)
