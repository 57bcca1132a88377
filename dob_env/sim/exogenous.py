"""Per-sample tables of a scenario's signals, for the kernel's general (non-sine) path.

The kernel advances the paper's sines by phasor recurrences (:mod:`dob_env.sim.kernel`).
Any other signal of a scenario (:mod:`dob_env.model.waveforms`: multisines, steps, chirps,
ramps, pulses, colored noise, slope drift) reaches it as tables computed here once per
episode from the signal model itself: the reference, its rate and acceleration and the
2-DOF feedforward at every sample, the disturbance torque at every half sample (the RK4
stage times), and the slope drift. The kernel reads them by sample index; nothing of the
signals is re-implemented there.
"""

from __future__ import annotations

import numpy as np

from dob_env.errors import ConfigError
from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.kernel import EXO_ROWS
from dob_env.sim.scenarios import Scenario

__all__ = ["MAX_TABLE_SAMPLES", "exogenous_tables", "table_samples"]

#: Largest table a scenario may need (samples); its memory is about 9 floats a sample.
MAX_TABLE_SAMPLES = 10**7


def table_samples(s: Scenario) -> int:
    """Samples of the table of ``s``: its episode plus one (the kernel holds the last)."""
    n = s.n_steps + 1
    if n > MAX_TABLE_SAMPLES:
        raise ConfigError(
            "duration",
            f"{s.duration:g} s at dt {s.dt:g} s needs signal tables of {n} samples; the limit "
            f"for a scenario that is not sine-only is {MAX_TABLE_SAMPLES}",
        )
    return n


def exogenous_tables(
    s: Scenario, feedforward: ReferenceFeedforward | None, n: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(EX, TD)`` of scenario ``s``: rows :data:`~dob_env.sim.kernel.EXO_ROWS` and the torque.

    Parameters
    ----------
    s : Scenario
    feedforward : ReferenceFeedforward or None
        The 2-DOF feedforward of the loop (its linear part and its backlash-inverse shift,
        at each sample plus its lookahead), or none.
    n : int, optional
        Samples (default :func:`table_samples`).

    Returns
    -------
    EX : ndarray, shape (len(EXO_ROWS), n)
        :math:`y_{ref}(t_k)`, the feedforward's linear part and shift, :math:`K_N(t_k) -
        K_N`, :math:`\\dot y_{ref}(t_k)`, :math:`\\ddot y_{ref}(t_k)` at :math:`t_k = k\\,dt`.
    TD : ndarray, shape (2 n + 1,)
        :math:`T_{dist}` at :math:`j\\,dt/2`.
    """
    n = table_samples(s) if n is None else int(n)
    dt = s.dt
    t = np.arange(n) * dt
    ref = s.reference
    ex = np.zeros((len(EXO_ROWS), n))
    ex[EXO_ROWS.index("y_ref")] = ref(t)
    ex[EXO_ROWS.index("ydot_ref")] = ref.derivative(t, 1)
    ex[EXO_ROWS.index("yddot_ref")] = ref.derivative(t, 2)
    if feedforward is not None:
        lin, shift = feedforward.parts(ref, t, dt=dt)
        ex[EXO_ROWS.index("ff_lin")] = lin
        ex[EXO_ROWS.index("ff_shift")] = shift
    if s.drift.active:
        ex[EXO_ROWS.index("dK_N")] = s.drift.slope(s.plant.K_N, t) - s.plant.K_N
    td = np.asarray(s.disturbance(np.arange(2 * n + 1) * (0.5 * dt)), dtype=float)
    if not (np.all(np.isfinite(ex)) and np.all(np.isfinite(td))):
        raise ConfigError("scenario", "its signals are not finite over the episode")
    return ex, td
