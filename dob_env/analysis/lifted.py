"""The sampled loop with a policy in it: the 1/dt Hz DOB loop lifted over the policy's period.

A residual policy acts every ``n_sub`` physics samples (10 ms = 10 samples in the envs). It
reads the observation of the *last* sample of a period and its correction is held over the
whole *next* period: a zero-order hold at the control rate and a one-sample computation lag
on every loop-driven channel, as :class:`~dob_env.envs.residual.BacklashPendulumResidualEnv`
runs it. Linearized about an operating point, the policy is a row of gains on the
loop-driven channels (:data:`CHANNELS`, physical units); the loop it closes is periodic at
1/dt Hz and time-invariant at the control rate. :class:`LiftedLoop` lifts
:class:`~dob_env.analysis.sampled.SampledLoop` over one period (state at the first sample of
each period plus the held correction) and computes, for any gain row:

* :meth:`LiftedLoop.transition`, :meth:`LiftedLoop.spectral_radius`: the frozen-time
  closed-loop transition over one period (batched over operating points);
* :meth:`LiftedLoop.disk_margin`: the disk margin at the plant input from the lifted input
  sensitivity, :math:`\\alpha = 1/\\|S_L - I/2\\|_\\infty` (balanced, skew 0);
* :meth:`LiftedLoop.wu_t`: the peak of the complementary sensitivity at the plant input
  weighted as in (24b), :math:`W_u \\|T_L\\|_\\infty`;
* :meth:`LiftedLoop.stable_slopes`, :meth:`LiftedLoop.delay_margin`: eigenvalue sweeps over
  the actuator slope and over extra sensor delay;
* :meth:`LiftedLoop.observation_gain`: the base loop's gain from the correction to the
  (weighted) observation channels, for small-gain tests;
* :func:`top_lyapunov_exponent`: the time-varying linearization along a trajectory.

Lifting is an isometry of :math:`\\ell_2`, so for the loop without a policy (zero gains) every
norm here equals the norm of the 1/dt Hz loop: the disk margin is python-control's
``disk_margins`` of the loop broken at the plant input, and :meth:`LiftedLoop.wu_t` is
:meth:`SampledLoop.wu_t`. With a policy the lifted sensitivity is ``n_sub`` x ``n_sub``;
:math:`1/\\|S_L - I/2\\|_\\infty` is then the disk margin against every (even periodically
time-varying) perturbation at the plant input, a lower bound of the margin against a
time-invariant one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from dob_env.analysis.sampled import INPUTS, OUTPUTS, SampledLoop, discrete_peak
from dob_env.errors import ConfigError, check_finite, check_int

__all__ = [
    "CHANNELS",
    "CHANNEL_UNITS",
    "LOOP_CHANNELS",
    "DiskMargin",
    "LiftedBlocks",
    "LiftedLoop",
    "top_lyapunov_exponent",
]

#: Loop-driven channels a residual policy reads, in the order of a gain row: the measured
#: tracking error ``e`` (:math:`-y` about the operating point), the DOB estimate ``w_hat``
#: and the part of it the resonant modes explain ``w_hat_modes``, the measured angle ``y``,
#: the observer's rate estimate ``ydot_hat``, the innovation :math:`y - \\hat y`, the
#: policy's own last correction ``correction`` and the total residual of the last sample
#: ``residual``. The first six are outputs of :class:`SampledLoop` at the period's last
#: sample; the last two are the held correction.
CHANNELS = ("e", "w_hat", "w_hat_modes", "y", "ydot_hat", "innovation", "correction", "residual")
#: The channels that are outputs of the sampled loop.
LOOP_CHANNELS = CHANNELS[:6]
#: Unit of each channel (a gain is N m of correction per unit).
CHANNEL_UNITS = {
    "e": "rad",
    "w_hat": "N m/K̄N",
    "w_hat_modes": "N m/K̄N",
    "y": "rad",
    "ydot_hat": "rad/s",
    "innovation": "rad",
    "correction": "N m",
    "residual": "N m",
}
_N_CH = len(CHANNELS)
_I_CORR, _I_RES = CHANNELS.index("correction"), CHANNELS.index("residual")
#: Lifted blocks kept per loop (one per slope; sweeps build more and drop them).
_CACHE = 64


@dataclass(frozen=True)
class DiskMargin:
    """A balanced disk margin (skew 0) and the gain and phase margins it implies.

    Attributes
    ----------
    alpha : float
        :math:`\\alpha = 1/\\|S - I/2\\|_\\infty`; 0 if the loop is unstable.
    gain_margin_db : float
        Disk-based gain margin: the loop tolerates gains in
        :math:`[(1-\\alpha/2)/(1+\\alpha/2), (1+\\alpha/2)/(1-\\alpha/2)]` (``inf`` for
        :math:`\\alpha \\ge 2`).
    phase_margin_deg : float
        Disk-based phase margin :math:`2\\arctan(\\alpha/2)`.
    stable : bool
        Whether the unperturbed loop is stable.
    """

    alpha: float
    gain_margin_db: float
    phase_margin_deg: float
    stable: bool

    @classmethod
    def from_alpha(cls, alpha: float, stable: bool = True) -> DiskMargin:
        """The margins of ``alpha`` (python-control's ``disk_margins`` formulas, skew 0)."""
        if not stable:
            return cls(0.0, 0.0, 0.0, False)
        if alpha >= 2.0:
            gm = math.inf
        else:
            gm = 20.0 * math.log10((1.0 + alpha / 2.0) / (1.0 - alpha / 2.0))
        return cls(float(alpha), gm, math.degrees(2.0 * math.atan(alpha / 2.0)), True)


@dataclass(frozen=True, eq=False)
class LiftedBlocks:
    """The base loop over one period of ``N`` samples, at one slope (no policy).

    With :math:`X` the loop state at the period's first sample, :math:`r_i` and :math:`q_i`
    the residual and actuator-perturbation inputs at its sample ``i``:
    :math:`X^+ = A_x X + B_{xr} r + B_{xq} q`; the loop channels (:data:`LOOP_CHANNELS`) at
    the last sample :math:`o = C_x X + D_{xr} r + D_{xq} q`; the command at every sample
    :math:`v = C_v X + D_{vr} r + D_{vq} q`.
    """

    Ax: np.ndarray
    Bxr: np.ndarray
    Bxq: np.ndarray
    Cx: np.ndarray
    Dxr: np.ndarray
    Dxq: np.ndarray
    Cv: np.ndarray
    Dvr: np.ndarray
    Dvq: np.ndarray

    @property
    def n(self) -> int:
        """Order of the base loop."""
        return self.Ax.shape[0]


def _lift(A, B, C, D, N: int) -> LiftedBlocks:
    """Lift the 1/dt Hz loop ``(A, B, C, D)`` (inputs :data:`INPUTS`) over ``N`` samples."""
    iq, ir = INPUTS.index("q"), INPUTS.index("r")
    out = {name: OUTPUTS.index(name) for name in OUTPUTS}
    # loop channels: innovation = y - y_hat
    Co = np.vstack(
        [C[out[c]] for c in ("e", "w_hat", "w_hat_modes", "y", "ydot_hat")]
        + [C[out["y"]] - C[out["y_hat"]]]
    )
    Do = np.vstack(
        [D[out[c]] for c in ("e", "w_hat", "w_hat_modes", "y", "ydot_hat")]
        + [D[out["y"]] - D[out["y_hat"]]]
    )
    n = A.shape[0]
    powers = [np.eye(n)]
    for _ in range(N):
        powers.append(A @ powers[-1])
    br, bq = B[:, ir], B[:, iq]
    # A^j b for j = 0..N-1
    Pr = np.stack([P @ br for P in powers[:N]], axis=1)  # (n, N): column j = A^j b_r
    Pq = np.stack([P @ bq for P in powers[:N]], axis=1)
    rev = np.arange(N - 1, -1, -1)
    Bxr, Bxq = Pr[:, rev], Pq[:, rev]  # column l: A^{N-1-l} b
    Cx = Co @ powers[N - 1]
    Dxr = np.zeros((Co.shape[0], N))
    Dxq = np.zeros((Co.shape[0], N))
    if N > 1:
        Dxr[:, : N - 1] = Co @ Pr[:, N - 2 :: -1]  # column l: C_o A^{N-2-l} b
        Dxq[:, : N - 1] = Co @ Pq[:, N - 2 :: -1]
    Dxr[:, N - 1] = Do[:, ir]
    Dxq[:, N - 1] = Do[:, iq]
    cv = C[out["v"]]
    Cv = np.stack([cv @ P for P in powers[:N]])  # (N, n)
    hr = np.concatenate([[D[out["v"], ir]], cv @ Pr[:, : N - 1]])  # Markov parameters
    hq = np.concatenate([[D[out["v"], iq]], cv @ Pq[:, : N - 1]])
    idx = np.arange(N)[:, None] - np.arange(N)[None, :]
    Dvr = np.where(idx >= 0, hr[np.clip(idx, 0, N - 1)], 0.0)
    Dvq = np.where(idx >= 0, hq[np.clip(idx, 0, N - 1)], 0.0)
    blocks = LiftedBlocks(
        Ax=powers[N], Bxr=Bxr, Bxq=Bxq, Cx=Cx, Dxr=Dxr, Dxq=Dxq, Cv=Cv, Dvr=Dvr, Dvq=Dvq
    )
    for f in dataclasses.fields(blocks):
        getattr(blocks, f.name).setflags(write=False)
    return blocks


def _gains(gains, field_name: str = "gains") -> np.ndarray:
    g = np.asarray(check_finite(field_name, gains), dtype=float)
    if g.shape[-1:] != (_N_CH,):
        raise ConfigError(
            field_name, f"expected a last axis of {_N_CH} gains (CHANNELS), got shape {g.shape}"
        )
    return g


def _masks(masks, shape: tuple[int, ...], N: int) -> np.ndarray:
    if masks is None:
        return np.ones((*shape, N))
    m = np.asarray(check_finite("masks", masks), dtype=float)
    if m.shape[-1:] != (N,):
        raise ConfigError("masks", f"expected a last axis of {N} samples, got shape {m.shape}")
    if np.any(m < 0.0) or np.any(m > 1.0):
        raise ConfigError("masks", "each entry is the slope of the residual bound, in [0, 1]")
    return np.broadcast_to(m, (*shape, N))


@dataclass(frozen=True, eq=False)
class LiftedLoop:
    """A :class:`SampledLoop` with a residual policy acting every ``n_sub`` samples.

    Parameters
    ----------
    loop : SampledLoop
        The base loop (its ``delay_steps`` is the sensor delay the analysis starts from).
    n_sub : int
        Physics samples per control period (the policy's hold).

    Notes
    -----
    Lifted state :math:`\\xi_j = [X_{jN}, \\rho_j]`: the loop state at the first sample of
    period ``j`` and the correction torque :math:`\\rho_j` [N m] held over it. The residual
    input of sample ``i`` is :math:`r_i = m_i \\rho_j`, where the mask :math:`m_i \\in [0, 1]`
    is the slope of the bound on the total residual (1 inside it, 0 where the sum with the
    exogenous feedforward sits at the bound). With the gain row :math:`g` (per
    :data:`CHANNELS`) the next correction is

    .. math:: \\rho_{j+1} = g_o^T o_j + (g_c + g_r m_{N-1}) \\rho_j + p_j,

    where :math:`o_j` are the loop channels at sample :math:`jN + N - 1` and :math:`p_j` an
    exogenous probe (the input ``p`` of :meth:`system`). A zero row is the base loop.
    """

    loop: SampledLoop
    n_sub: int = 10
    _cache: dict = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_sub", check_int("n_sub", self.n_sub, 1))
        if not isinstance(self.loop, SampledLoop):
            raise ConfigError("loop", f"expected a SampledLoop, got {type(self.loop).__name__}")

    # ------------------------------------------------------------------ pieces
    @property
    def dt(self) -> float:
        """The control period [s]."""
        return self.n_sub * self.loop.dt

    @property
    def n(self) -> int:
        """Order of the lifted loop (base loop plus the held correction)."""
        return self.blocks().n + 1

    def with_delay(self, extra: int) -> LiftedLoop:
        """This loop with ``extra`` more samples of sensor delay (observer shared)."""
        loop = self.loop
        kw = {"delay_steps": loop.delay_steps + int(extra)}
        if loop.has_dob:
            kw["observer"] = loop.observer_model
        return LiftedLoop(dataclasses.replace(loop, **kw), self.n_sub)

    def blocks(self, K_N: float | None = None) -> LiftedBlocks:
        """The lifted base loop at slope ``K_N`` (default nominal), cached."""
        kn = self.loop.plant.K_N_nominal if K_N is None else float(check_finite("K_N", K_N))
        blocks = self._cache.get(kn)
        if blocks is None:
            if len(self._cache) >= _CACHE:
                self._cache.clear()
            blocks = _lift(*self.loop.matrices(kn, cache=False), self.n_sub)
            self._cache[kn] = blocks
        return blocks

    # ------------------------------------------------------------------ frozen-time loop
    def transition(self, gains, masks=None, K_N: float | None = None) -> np.ndarray:
        """Closed-loop transition over one period, shape ``(..., n, n)`` for gains ``(..., 8)``."""
        g = _gains(gains)
        m = _masks(masks, g.shape[:-1], self.n_sub)
        b = self.blocks(K_N)
        n = b.n
        shape = g.shape[:-1]
        T = np.zeros((*shape, n + 1, n + 1))
        T[..., :n, :n] = b.Ax
        # a zero row decouples the held correction (it is zero from the second period on):
        # drop its coupling, so that the base loop's numbers come out exactly, whatever m
        coupled = np.any(g != 0.0, axis=-1)
        T[..., :n, n] = (m @ b.Bxr.T) * coupled[..., None]
        go = g[..., : len(LOOP_CHANNELS)]
        T[..., n, :n] = go @ b.Cx
        T[..., n, n] = (
            np.einsum("...c,cs,...s->...", go, b.Dxr, m)
            + g[..., _I_CORR]
            + g[..., _I_RES] * m[..., -1]
        )
        return T

    def spectral_radius(self, gains, masks=None, K_N: float | None = None) -> np.ndarray:
        """Largest eigenvalue modulus of :meth:`transition` (``< 1``: stable), shape ``(...)``."""
        T = self.transition(gains, masks, K_N)
        return np.max(np.abs(np.linalg.eigvals(T)), axis=-1)

    def sensitivity_matrices(self, gain, mask=None, K_N: float | None = None):
        """``(A, B, C, D)`` of the lifted map from the plant-input perturbation to the command.

        Inputs :math:`q_0 \\dots q_{N-1}` (the perturbation of :data:`INPUTS` at each sample of
        the period), outputs :math:`v_0 \\dots v_{N-1}`; :math:`T_L = -G_{q \\to v}` and the input
        sensitivity :math:`S_L = I + G_{q \\to v}`.
        """
        g = _gains(gain)
        if g.ndim != 1:
            raise ConfigError("gain", f"expected one row of {_N_CH} gains, got shape {g.shape}")
        m = _masks(mask, (), self.n_sub)
        b = self.blocks(K_N)
        A = self.transition(g, m, K_N)
        go = g[: len(LOOP_CHANNELS)]
        B = np.vstack([b.Bxq, (go @ b.Dxq)[None, :]])
        C = np.hstack([b.Cv, (b.Dvr @ m)[:, None] * float(np.any(g != 0.0))])
        D = np.array(b.Dvq)
        return A, B, C, D

    def system(self, gain, mask=None, K_N: float | None = None) -> ct.StateSpace:
        """The lifted closed loop as a python-control system at the control period.

        Inputs ``q[0..N-1]`` and the probe ``p`` added to the next correction; outputs
        ``v[0..N-1]``, the loop channels at the last sample (:data:`LOOP_CHANNELS`) and the
        held correction ``rho``.
        """
        A, Bq, Cv, Dvq = self.sensitivity_matrices(gain, mask, K_N)
        b = self.blocks(K_N)
        m = _masks(mask, (), self.n_sub)
        N, n = self.n_sub, b.n
        Bp = np.zeros((n + 1, 1))
        Bp[n, 0] = 1.0
        Co = np.hstack([b.Cx, (b.Dxr @ m)[:, None]])
        Crho = np.zeros((1, n + 1))
        Crho[0, n] = 1.0
        B = np.hstack([Bq, Bp])
        C = np.vstack([Cv, Co, Crho])
        D = np.zeros((C.shape[0], N + 1))
        D[:N, :N] = Dvq
        D[N : N + len(LOOP_CHANNELS), :N] = b.Dxq
        return ct.ss(
            A,
            B,
            C,
            D,
            self.dt,
            inputs=[f"q[{i}]" for i in range(N)] + ["p"],
            outputs=[f"v[{i}]" for i in range(N)] + list(LOOP_CHANNELS) + ["rho"],
        )

    def disk_margin(self, gain, mask=None, K_N: float | None = None) -> DiskMargin:
        """The disk margin at the plant input, :math:`1/\\|S_L - I/2\\|_\\infty` (0 if unstable)."""
        A, B, C, D = self.sensitivity_matrices(gain, mask, K_N)
        if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
            return DiskMargin.from_alpha(0.0, stable=False)
        peak, _ = discrete_peak(A, B, C, D + 0.5 * np.eye(D.shape[0]))
        return DiskMargin.from_alpha(1.0 / peak)

    def disk_margin_response(self, gain, theta, mask=None, K_N: float | None = None) -> np.ndarray:
        """:math:`1/\\bar\\sigma(S_L(e^{j\\theta}) - I/2)` at ``theta`` [rad per control period].

        ``nan`` everywhere if the loop is unstable (the frequency response means nothing).
        """
        A, B, C, D = self.sensitivity_matrices(gain, mask, K_N)
        z = np.exp(1j * np.asarray(theta, dtype=float))
        if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
            return np.full(z.shape, np.nan)
        eye = np.eye(A.shape[0])
        half = D + 0.5 * np.eye(D.shape[0])
        out = np.empty(z.shape)
        for k, zk in enumerate(z.ravel()):
            M = C @ np.linalg.solve(zk * eye - A, B) + half
            out.ravel()[k] = 1.0 / np.linalg.norm(M, 2)
        return out

    def wu_t(self, gain, mask=None, K_N: float | None = None) -> float:
        """:math:`W_u \\|T_L\\|_\\infty`, (24b) at the plant input of the lifted loop (``inf`` if unstable)."""
        A, B, C, D = self.sensitivity_matrices(gain, mask, K_N)
        if float(np.max(np.abs(np.linalg.eigvals(A)))) >= 1.0:
            return math.inf
        peak, _ = discrete_peak(A, B, C, D)
        return self.loop.plant.uncertainty_weight() * peak

    # ------------------------------------------------------------------ sweeps
    def stable_slopes(
        self, gains, masks=None, *, low: float = 0.0, high: float | None = None, points: int = 161
    ) -> np.ndarray:
        """The stable interval of slopes around the nominal one, for each gain row.

        Sweeps ``points`` slopes in ``[low, high]`` (default ``[0, 4 K̄N]``) by eigenvalues,
        then bisects each edge to 1e-6 relative. Returns shape ``(..., 2)``: ``(k_min,
        k_max)``, ``nan`` where the loop is unstable at the nominal slope; an edge at
        ``low``/``high`` means the interval reaches the end of the sweep.
        """
        g = _gains(gains)
        shape = g.shape[:-1]
        m = _masks(masks, shape, self.n_sub)
        g2, m2 = g.reshape(-1, _N_CH), m.reshape(-1, self.n_sub)
        knn = self.loop.plant.K_N_nominal
        high = 4.0 * knn if high is None else float(high)
        grid = np.linspace(low, high, points)
        P = g2.shape[0]
        radius = np.array(
            [self.spectral_radius(g2, m2, k) if k > 0 else np.full(P, np.inf) for k in grid]
        ).T
        nominal = self.spectral_radius(g2, m2, knn) < 1.0
        stable = radius < 1.0
        out = np.full((P, 2), np.nan)
        below, above = np.flatnonzero(grid < knn), np.flatnonzero(grid > knn)
        for i in np.flatnonzero(nominal):
            lo_in, lo_out = knn, None
            for k in below[::-1]:
                if not stable[i, k]:
                    lo_out = grid[k]
                    break
                lo_in = grid[k]
            hi_in, hi_out = knn, None
            for k in above:
                if not stable[i, k]:
                    hi_out = grid[k]
                    break
                hi_in = grid[k]
            out[i, 0] = lo_in if lo_out is None else self._edge(g2[i], m2[i], lo_in, lo_out)
            out[i, 1] = hi_in if hi_out is None else self._edge(g2[i], m2[i], hi_in, hi_out)
        self._cache.clear()
        return out.reshape(*shape, 2)

    def _edge(self, g, m, inside: float, outside: float) -> float:
        tol = 1e-6 * self.loop.plant.K_N_nominal
        for _ in range(60):
            if abs(outside - inside) <= tol:
                break
            mid = 0.5 * (inside + outside)
            blocks = _lift(*self.loop.matrices(mid, cache=False), self.n_sub)
            ok = mid > 0 and _radius(blocks, g, m) < 1.0
            inside, outside = (mid, outside) if ok else (inside, mid)
        return float(inside)

    def delay_margin(
        self, gains, masks=None, K_N: float | None = None, *, max_delay: int = 40
    ) -> np.ndarray:
        """Extra samples of sensor delay the loop tolerates, for each gain row.

        The largest ``k`` such that the loop is stable with every extra delay ``0..k``
        (eigenvalues); ``-1`` where it is unstable without extra delay, ``max_delay`` where
        the sweep found no instability. The loop is single-input single-output from the
        measured angle to the command, and the plant commutes with a shift, so ``k``
        samples more at the sensor and at the plant input are the same perturbation.
        """
        g = _gains(gains)
        shape = g.shape[:-1]
        m = _masks(masks, shape, self.n_sub)
        g2, m2 = g.reshape(-1, _N_CH), m.reshape(-1, self.n_sub)
        out = np.full(g2.shape[0], max_delay, dtype=np.int64)
        pending = np.ones(g2.shape[0], bool)
        for k in range(max_delay + 1):
            if not pending.any():
                break
            lifted = self if k == 0 else self.with_delay(k)
            r = lifted.spectral_radius(g2[pending], m2[pending], K_N)
            idx = np.flatnonzero(pending)[r >= 1.0]
            out[idx] = k - 1
            pending[idx] = False
        return out.reshape(shape)

    # ------------------------------------------------------------------ small gain
    def observation_gain(self, weights, K_N: float | None = None) -> float:
        """:math:`\\|H\\|_\\infty` of the base loop from the held correction to the weighted channels.

        :math:`H`: the correction :math:`\\rho_j` [N m] held over period ``j`` (total residual
        inside its bound) to :math:`w \\odot [o_j, \\rho_j, \\rho_j]` (the channels of
        :data:`CHANNELS` seen at the end of the period, weighted by ``weights``); with the
        policy's one-period lag, a policy with incremental gain :math:`\\ell` (N m per
        weighted unit) closes a loop of incremental gain at most :math:`\\ell \\|H\\|_\\infty`.
        ``inf`` if the base loop is unstable.
        """
        w = _gains(weights, "weights")
        b = self.blocks(K_N)
        if float(np.max(np.abs(np.linalg.eigvals(b.Ax)))) >= 1.0:
            return math.inf
        ones = np.ones(self.n_sub)
        nl = len(LOOP_CHANNELS)
        C = np.vstack([w[:nl, None] * b.Cx, np.zeros((2, b.n))])
        D = np.concatenate([w[:nl] * (b.Dxr @ ones), [w[_I_CORR], w[_I_RES]]])[:, None]
        B = (b.Bxr @ ones)[:, None]
        peak, _ = discrete_peak(b.Ax, B, C, D)
        return float(peak)


def _radius(blocks: LiftedBlocks, g, m) -> float:
    n = blocks.n
    T = np.zeros((n + 1, n + 1))
    T[:n, :n] = blocks.Ax
    T[:n, n] = blocks.Bxr @ m
    go = g[: len(LOOP_CHANNELS)]
    T[n, :n] = go @ blocks.Cx
    T[n, n] = go @ blocks.Dxr @ m + g[_I_CORR] + g[_I_RES] * m[-1]
    return float(np.max(np.abs(np.linalg.eigvals(T))))


def top_lyapunov_exponent(
    lifted: LiftedLoop,
    gains,
    masks=None,
    K_N: float | None = None,
    *,
    burn_in: int = 0,
    seed: int = 0,
) -> float:
    """Top Lyapunov exponent [1/s] of the time-varying linearization along a trajectory.

    Parameters
    ----------
    lifted : LiftedLoop
        The loop the trajectory ran on.
    gains : array_like, shape (S, 8)
        The policy's gain row at each control step (step ``j`` gives the correction of
        period ``j`` from the observation at the end of period ``j - 1``).
    masks : array_like, shape (S, n_sub), optional
        The residual bound's slope over the period *before* step ``j`` (default 1).
    K_N : float, optional
        The slope of the loop (default nominal).
    burn_in : int
        Steps propagated before the growth is counted (the transient of the estimate).
    seed : int
        Seed of the random initial direction.

    Returns
    -------
    float
        :math:`\\frac{1}{(S - b)\\,T_c} \\sum_{j \\ge b} \\log \\|\\Phi_j u_{j-1}\\|`, the growth rate
        of :math:`\\Phi_{S-1} \\cdots \\Phi_0 u` by QR (vector) iteration, with
        :math:`\\Phi_j` the frozen transition of step ``j``. Positive: perturbations along the
        trajectory grow.
    """
    g = _gains(gains)
    if g.ndim != 2 or g.shape[0] < 1:
        raise ConfigError("gains", f"expected shape (steps, {_N_CH}), got {g.shape}")
    S = g.shape[0]
    burn_in = check_int("burn_in", burn_in, 0, S - 1)
    m = _masks(masks, (S,), lifted.n_sub)
    b = lifted.blocks(K_N)
    n = b.n
    go = g[:, : len(LOOP_CHANNELS)]
    br = (m @ b.Bxr.T) * np.any(g != 0.0, axis=-1)[:, None]  # (S, n), see transition
    cx = go @ b.Cx  # (S, n)
    dd = np.einsum("sc,cl,sl->s", go, b.Dxr, m) + g[:, _I_CORR] + g[:, _I_RES] * m[:, -1]
    u = np.random.default_rng(seed).standard_normal(n + 1)
    u /= np.linalg.norm(u)
    x, rho = u[:n].copy(), float(u[n])
    total = 0.0
    Ax = b.Ax
    for j in range(S):
        x_new = Ax @ x + br[j] * rho
        rho = float(cx[j] @ x + dd[j] * rho)
        x = x_new
        norm = math.sqrt(float(x @ x) + rho * rho)
        if norm == 0.0:
            return -math.inf
        x /= norm
        rho /= norm
        if j >= burn_in:
            total += math.log(norm)
    return total / ((S - burn_in) * lifted.dt)
