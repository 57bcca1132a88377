"""Upper bounds of a policy's Lipschitz constant: layer norms, absolute paths, LipSDP-Neuron.

A residual policy is, from the normalized observation :math:`z` to its correction torque,
:math:`\\rho = s\\,\\mathrm{clip}(W_L \\phi(\\cdots \\phi(W_0 z + b_0) \\cdots) + b_L)` with
activations of slope in :math:`[\\alpha, \\beta]` (``tanh``: [0, 1]) and the action scale
:math:`s`; the observation clips and the action clip are 1-Lipschitz. Every bound here is
a proof (an upper bound valid for all inputs), the SDP one after an exact eigenvalue
re-check of the solver's multipliers:

* :meth:`FeedforwardNetwork.layer_bound`: :math:`s \\prod_k \\|W_k\\|_2 \\prod_k \\max(|\\alpha_k|, |\\beta_k|)`;
* :meth:`FeedforwardNetwork.path_bounds`: :math:`|\\partial\\rho/\\partial z| \\le s\\,|W_L| B
  \\cdots B |W_0|` entrywise (:math:`B` the largest slope), which bounds each partial
  derivative (per channel) and, by its norm, the whole gradient;
* :func:`lipsdp_neuron`: the LipSDP-Neuron semidefinite program of Fazlyab, Robey,
  Hassani, Morari and Pappas, "Efficient and accurate estimation of Lipschitz constants for
  deep neural networks", NeurIPS 2019 (Theorem 2, one multiplier per neuron), in cvxpy.

Written here because no installed library bounds an SB3 policy's Lipschitz constant
(``auto_LiRPA`` bounds outputs over boxes, not Lipschitz constants, and is not a
dependency); the SDP itself is cvxpy's, solved by an open solver (SCS).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from dob_env.errors import ConfigError

__all__ = ["FeedforwardNetwork", "LipSDPResult", "lipsdp_neuron", "network_of_modules"]

#: Slope bounds of the activations the bounds accept (torch module name -> (alpha, beta)).
ACTIVATION_SLOPES = {
    "Tanh": (0.0, 1.0),
    "ReLU": (0.0, 1.0),
    "Sigmoid": (0.0, 0.25),
    "Identity": (1.0, 1.0),
}


@dataclass(frozen=True, eq=False)
class FeedforwardNetwork:
    """A policy as weights: :math:`z \\mapsto s\\,(W_L \\phi_{L-1}(\\cdots \\phi_0(W_0 z + b_0)\\cdots) + b_L)`.

    Parameters
    ----------
    weights : tuple of ndarray
        :math:`W_0, \\dots, W_L` (``W_k`` of shape ``(n_{k+1}, n_k)``; one output row).
    slopes : tuple of (float, float)
        :math:`(\\alpha_k, \\beta_k)` of the activation after each hidden layer
        (``len(weights) - 1`` entries).
    input_gain : ndarray
        :math:`\\partial z/\\partial x` of each observation entry (the normalization,
        :math:`1/\\sqrt{\\sigma^2 + \\epsilon}`; ones without one).
    output_scale : float
        :math:`s` [N m per unit of output].
    names : tuple of str
        The observation entries (columns of :math:`W_0`).
    """

    weights: tuple[np.ndarray, ...]
    slopes: tuple[tuple[float, float], ...]
    input_gain: np.ndarray
    output_scale: float
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if len(self.slopes) != len(self.weights) - 1:
            raise ConfigError(
                "slopes", f"expected {len(self.weights) - 1} activations, got {len(self.slopes)}"
            )
        for k in range(1, len(self.weights)):
            if self.weights[k].shape[1] != self.weights[k - 1].shape[0]:
                raise ConfigError("weights", f"layer {k} does not take layer {k - 1}'s output")
        if self.weights[-1].shape[0] != 1:
            raise ConfigError("weights", "expected one output (a scalar action)")

    @classmethod
    def zero(cls, names: tuple[str, ...], output_scale: float = 1.0) -> FeedforwardNetwork:
        """The zero policy (classical agents): every bound is 0."""
        n = len(names)
        return cls((np.zeros((1, n)),), (), np.ones(n), float(output_scale), tuple(names))

    @property
    def hidden(self) -> int:
        """Number of hidden neurons."""
        return sum(W.shape[0] for W in self.weights[:-1])

    def restricted(self, names) -> FeedforwardNetwork:
        """The network as a function of the entries ``names`` only (the others are a bias).

        Its bounds hold uniformly over the values of the other entries.
        """
        idx = [self.names.index(n) for n in names]
        W0 = self.weights[0][:, idx]
        return FeedforwardNetwork(
            (W0, *self.weights[1:]),
            self.slopes,
            self.input_gain[idx],
            self.output_scale,
            tuple(names),
        )

    def _beta(self) -> list[float]:
        return [max(abs(a), abs(b)) for a, b in self.slopes]

    def layer_bound(self) -> float:
        """:math:`s \\prod \\|W_k\\|_2 \\prod \\max|\\phi'|`, N m per normalized unit."""
        value = self.output_scale
        for W in self.weights:
            value *= float(np.linalg.norm(W, 2))
        for b in self._beta():
            value *= b
        return value

    def path_bounds(self) -> np.ndarray:
        """Entrywise bound of :math:`|\\partial\\rho/\\partial z|` (one per input), N m per normalized unit."""
        row = np.abs(self.weights[-1])
        for W, b in zip(self.weights[-2::-1], self._beta()[::-1], strict=True):
            row = (b * row) @ np.abs(W)
        return self.output_scale * row.ravel()

    def path_bound(self) -> float:
        """The Euclidean norm of :meth:`path_bounds`: a bound of the gradient's norm."""
        return float(np.linalg.norm(self.path_bounds()))


@dataclass(frozen=True)
class LipSDPResult:
    """Result of :func:`lipsdp_neuron`.

    Attributes
    ----------
    bound : float
        The verified upper bound :math:`s\\sqrt{\\rho}` [N m per normalized unit], or
        ``inf`` if no multiplier passed the exact re-check.
    solver_bound : float
        :math:`s\\sqrt{\\rho}` as the solver reported it (not a proof by itself).
    status : str
        The solver's status.
    seconds : float
        Wall time of the solve.
    solver : str
    """

    bound: float
    solver_bound: float
    status: str
    seconds: float
    solver: str
    multipliers: np.ndarray | None = None


def _lmi_parts(net: FeedforwardNetwork):
    """Constant pieces of the LipSDP-Neuron matrix (input first, then the hidden neurons)."""
    Ws = net.weights
    n0, nh = Ws[0].shape[1], net.hidden
    N = n0 + nh
    A = np.zeros((nh, N))  # pre-activations of every hidden layer from [x0, x1, ..., x_{L-1}]
    row, col = 0, 0
    for W in Ws[:-1]:
        A[row : row + W.shape[0], col : col + W.shape[1]] = W
        row += W.shape[0]
        col += W.shape[1]
    Bm = np.zeros((nh, N))
    Bm[:, n0:] = np.eye(nh)
    alphas = np.concatenate(
        [np.full(W.shape[0], s[0]) for W, s in zip(Ws[:-1], net.slopes, strict=True)]
    )
    betas = np.concatenate(
        [np.full(W.shape[0], s[1]) for W, s in zip(Ws[:-1], net.slopes, strict=True)]
    )
    last = Ws[-1]
    E_out = np.zeros((N, N))
    E_out[N - last.shape[1] :, N - last.shape[1] :] = last.T @ last
    return A, Bm, alphas, betas, E_out, n0


def _lmi_matrix(parts, t: np.ndarray) -> np.ndarray:
    """The LipSDP-Neuron matrix without its :math:`-\\rho I` block, for multipliers ``t``."""
    A, Bm, al, be, E_out, _ = parts
    # [A; B]^T [[-2 al be T, (al + be) T], [(al + be) T, -2 T]] [A; B]
    TA = (-2.0 * al * be * t)[:, None] * A + ((al + be) * t)[:, None] * Bm
    TB = ((al + be) * t)[:, None] * A - (2.0 * t)[:, None] * Bm
    M = A.T @ TA + Bm.T @ TB + E_out
    return 0.5 * (M + M.T)


def _certified_rho(parts, t: np.ndarray) -> float:
    """The smallest :math:`\\rho` for which multipliers ``t`` prove the LMI (``inf`` if none)."""
    n0 = parts[-1]
    M = _lmi_matrix(parts, np.maximum(t, 0.0))
    M22 = M[n0:, n0:]
    ev = np.linalg.eigvalsh(M22)
    if ev.max() >= -1e-12 * max(1.0, abs(ev).max()):
        return math.inf
    S = M[:n0, :n0] - M[:n0, n0:] @ np.linalg.solve(M22, M[n0:, :n0])
    rho = float(np.linalg.eigvalsh(0.5 * (S + S.T)).max())
    # margin for the rounding of the eigenvalue routine
    return max(rho, 0.0) * (1.0 + 1e-9) + 1e-15


def lipsdp_neuron(
    net: FeedforwardNetwork,
    *,
    solver: str = "SCS",
    margin: float = 1e-3,
    max_iters: int = 20000,
    eps: float = 3e-4,
) -> LipSDPResult:
    """LipSDP-Neuron upper bound of the network's Lipschitz constant (Euclidean norms).

    Solves :math:`\\min \\rho` subject to

    .. math:: \\begin{bmatrix} A \\\\ B \\end{bmatrix}^T
              \\begin{bmatrix} -2\\alpha\\beta T & (\\alpha+\\beta) T \\\\
              (\\alpha+\\beta) T & -2T \\end{bmatrix}
              \\begin{bmatrix} A \\\\ B \\end{bmatrix} +
              \\begin{bmatrix} -\\rho I & 0 \\\\ 0 & W_L^T W_L \\end{bmatrix} \\preceq -\\epsilon I,

    with :math:`T \\succeq 0` diagonal (one multiplier per hidden neuron), then re-checks
    the returned multipliers exactly: the bound is :math:`s\\sqrt{\\rho^*}` with
    :math:`\\rho^*` the smallest :math:`\\rho` their LMI proves (a Schur complement and
    ``numpy.linalg.eigvalsh``), so that a solver's inaccuracy cannot make it too small. The
    margin :math:`\\epsilon` (relative to :math:`\\|W_L\\|^2`) keeps the solver's point
    strictly feasible; ``inf`` if the re-check fails.

    Parameters
    ----------
    net : FeedforwardNetwork
    solver : str
        A cvxpy solver name (``"SCS"``; ``"CLARABEL"`` is exact but needs memory that grows
        with the fourth power of the number of neurons).
    margin : float
        :math:`\\epsilon` above.
    max_iters : int
        Iteration limit passed to SCS.
    eps : float
        SCS's absolute and relative tolerance: the exact re-check makes the bound a proof
        whatever the solver's accuracy, so a loose tolerance only costs tightness (on the
        shipped ``residual``'s 2 x 128 tanh actor: 1e-3 gives 3.50 in 25 s, 3e-4 gives
        2.79 in 2 min, 1e-4 gives 2.58 in 7 min, against 3.18 for the layer norms).
    """
    if not net.slopes:  # a linear map: its Lipschitz constant is its norm
        value = net.output_scale * float(np.linalg.norm(net.weights[0], 2))
        return LipSDPResult(value, value, "linear", 0.0, "none")
    try:
        import cvxpy as cp
    except ModuleNotFoundError as exc:  # pragma: no cover - the sdp extra
        raise ConfigError("sdp", "LipSDP needs cvxpy: pip install 'dob-env[sdp]'") from exc
    parts = _lmi_parts(net)
    A, Bm, al, be, E_out, n0 = parts
    nh = A.shape[0]
    N = A.shape[1]
    t = cp.Variable(nh, nonneg=True)
    rho = cp.Variable(nonneg=True)
    scale = max(float(np.linalg.norm(E_out, 2)), 1e-12)
    Mt = (
        A.T @ cp.diag(cp.multiply(-2.0 * al * be, t)) @ A
        + A.T @ cp.diag(cp.multiply(al + be, t)) @ Bm
        + Bm.T @ cp.diag(cp.multiply(al + be, t)) @ A
        - 2.0 * Bm.T @ cp.diag(t) @ Bm
    )
    Ein = np.zeros((N, N))
    Ein[:n0, :n0] = np.eye(n0)
    M = Mt + E_out - rho * Ein
    M = 0.5 * (M + M.T)
    cons = [M << -margin * scale * np.eye(N)]
    prob = cp.Problem(cp.Minimize(rho), cons)
    kwargs = {}
    if solver.upper() == "SCS":
        kwargs = {"max_iters": max_iters, "eps_abs": eps, "eps_rel": eps}
    start = time.perf_counter()
    try:
        prob.solve(solver=solver, **kwargs)
    except cp.error.SolverError as exc:
        return LipSDPResult(
            math.inf, math.inf, f"solver error: {exc}", time.perf_counter() - start, solver
        )
    seconds = time.perf_counter() - start
    status = str(prob.status)
    if t.value is None or rho.value is None:
        return LipSDPResult(math.inf, math.inf, status, seconds, solver)
    solver_bound = net.output_scale * math.sqrt(max(float(rho.value), 0.0))
    tv = np.asarray(t.value, dtype=float)
    best = _recheck(parts, tv)
    bound = net.output_scale * math.sqrt(best) if math.isfinite(best) else math.inf
    return LipSDPResult(bound, solver_bound, status, seconds, solver, tv)


def _recheck(parts, t: np.ndarray) -> float:
    """The smallest :math:`\\rho` that the solver's multipliers, or slightly lifted ones, prove.

    A first-order solver returns some multipliers at (or a little below) zero, where the
    hidden-neuron block of the LMI is only semidefinite; lifting every multiplier by a small
    fraction of the largest one makes it definite again at a small cost in :math:`\\rho`.
    """
    t = np.maximum(t, 0.0)
    top = float(t.max()) if t.size else 0.0
    best = _certified_rho(parts, t)
    for lift in (1e-6, 1e-4, 1e-3, 3e-3, 1e-2):
        for c in (1.0, 1.05, 1.2):
            best = min(best, _certified_rho(parts, c * t + lift * top))
    return best


def network_of_modules(modules, *, input_gain, output_scale: float, names) -> FeedforwardNetwork:
    """A :class:`FeedforwardNetwork` from torch modules applied in order (Linear and activations).

    Raises
    ------
    ConfigError
        Naming ``agent`` for a module that is neither ``Linear`` nor an activation of
        :data:`ACTIVATION_SLOPES`, or two activations in a row.
    """
    weights: list[np.ndarray] = []
    slopes: list[tuple[float, float]] = []
    pending: tuple[float, float] | None = None
    for mod in modules:
        kind = type(mod).__name__
        if kind == "Linear":
            if weights and pending is None:
                # two linear layers in a row: merge them (an identity activation)
                weights[-1] = mod.weight.detach().double().numpy() @ weights[-1]
                continue
            if pending is not None:
                slopes.append(pending)
                pending = None
            weights.append(mod.weight.detach().double().numpy().copy())
        elif kind in ACTIVATION_SLOPES:
            if not weights or pending is not None:
                raise ConfigError("agent", f"activation {kind} without a linear layer before it")
            pending = ACTIVATION_SLOPES[kind]
        elif kind in ("Flatten", "Sequential"):
            continue
        else:
            raise ConfigError(
                "agent",
                f"the Lipschitz bounds take Linear layers and {list(ACTIVATION_SLOPES)}, got {kind}",
            )
    if pending is not None:
        raise ConfigError("agent", "the network ends with an activation (expected a linear output)")
    return FeedforwardNetwork(
        tuple(weights),
        tuple(slopes),
        np.asarray(input_gain, float),
        float(output_scale),
        tuple(names),
    )
