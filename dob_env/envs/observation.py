"""Observation layout and fixed scalings of the residual environment (single and vector).

Both :class:`~dob_env.envs.residual.BacklashPendulumResidualEnv` and its vector version
build the same float32 vector: the first :data:`OBSERVATION_NAMES` entries are what a real
controller can measure or compute, the optional :data:`PRIVILEGED_NAMES` entries are
simulator truth (opt-in, ``privileged=True``). Every entry is a physical quantity divided
by a fixed scale (:data:`SCALES`) so that typical values are O(1), then clipped to
:math:`\\pm` :data:`OBS_BOUND`.
"""

from __future__ import annotations

import unicodedata
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

__all__ = [
    "ACCEL_SCALE",
    "ANGLE_SCALE",
    "BACKLASH_WIDTH_SCALE",
    "ERROR_SCALE",
    "FREQ_SCALE",
    "INNOVATION_SCALE",
    "OBSERVATION_ENTRIES",
    "OBSERVATION_NAMES",
    "OBSERVATION_TABLE",
    "OBS_BOUND",
    "PRIVILEGED_NAMES",
    "RATE_SCALE",
    "SCALES",
    "TORQUE_SCALE",
    "ObservationEntry",
    "observation_names",
    "observation_space",
    "observation_table_rst",
]

#: Tracking errors [rad]: the training scenarios give RMS errors of about 0.09 rad.
ERROR_SCALE = 0.1
#: Angles [rad] (reference amplitudes reach pi/3).
ANGLE_SCALE = 1.0
#: Angular rates [rad/s] (reference rates reach A·2πf ≈ 6.6 rad/s in training).
RATE_SCALE = 5.0
#: Angular accelerations [rad/s²] (reference accelerations A·ω² reach 41 in training, 93
#: in the test distribution).
ACCEL_SCALE = 50.0
#: ŵ [N m per unit K̄N] and T_dist [N m]: median RMS of ŵ is about 2.5 in training.
TORQUE_SCALE = 5.0
#: Observer innovation y_meas - y_hat [rad] (RMS about 1.5e-3 in training, mostly noise).
INNOVATION_SCALE = 0.002
#: Backlash dead-band width Δ1 − Δ2 [same unit as v].
BACKLASH_WIDTH_SCALE = 0.5
#: Disturbance frequency [Hz].
FREQ_SCALE = 10.0
#: Every scaled entry is clipped to [-OBS_BOUND, OBS_BOUND] (finite Box bounds).
OBS_BOUND = 10.0


@dataclass(frozen=True)
class ObservationEntry:
    """One entry of the observation: the one place it is defined.

    Attributes
    ----------
    name : str
        Its name (:data:`OBSERVATION_NAMES`, :data:`PRIVILEGED_NAMES`).
    scale : float
        The observation is the quantity divided by ``scale`` (then clipped).
    scale_text : str
        ``scale`` with its unit, as the env's docstring prints it.
    description : str
        The quantity and its formula, as the env's docstring prints it.
    unit : str
        Physical unit of the quantity (the policy Jacobian's N m per unit of it; the last
        action counts in N m of correction).
    channel : str or None
        The loop channel of :mod:`dob_env.analysis.lifted` it reads (``None``: exogenous,
        the reference, or simulator truth).
    signal : str or None
        The kernel signal (:data:`dob_env.sim.kernel.SIGNALS`) that is the quantity itself,
        where it is one (``None``: computed by the task, see its description).
    privileged : bool
        Simulator truth, appended with ``privileged=True`` only.
    bounds : tuple of float
        Min and max of the entry.
    """

    name: str
    scale: float
    scale_text: str
    description: str
    unit: str
    channel: str | None = None
    signal: str | None = None
    privileged: bool = False
    bounds: tuple[float, float] = (-OBS_BOUND, OBS_BOUND)


_E = ObservationEntry
#: Every observation entry, in order: the measurable ones, then the privileged ones.
OBSERVATION_TABLE: tuple[ObservationEntry, ...] = (
    _E("tracking_error", ERROR_SCALE, "0.1 rad", "measured tracking error y_ref − y_meas",
       "rad", "e", "e"),
    _E("reference", ANGLE_SCALE, "1 rad", "reference y_ref", "rad", None, "y_ref"),
    _E("reference_rate", RATE_SCALE, "5 rad/s", "reference rate ẏ_ref = A ω cos(ω t + φ)",
       "rad/s"),
    _E("reference_accel", ACCEL_SCALE, "50 rad/s²", "reference acceleration ÿ_ref = −ω² y_ref",
       "rad/s²"),
    _E("w_hat", TORQUE_SCALE, "5 (N m/K̄N)", "DOB estimate ŵ", "N m/K̄N", "w_hat", "w_hat"),
    _E("w_hat_modes", TORQUE_SCALE, "5 (N m/K̄N)", "ŵ of the internal model's resonant modes",
       "N m/K̄N", "w_hat_modes", "w_hat_modes"),
    _E("angle", ANGLE_SCALE, "1 rad", "measured angle y_meas", "rad", "y", "y_meas"),
    _E("angle_rate_estimate", RATE_SCALE, "5 rad/s", "angular-rate estimate ẏ̂ (see below)",
       "rad/s", "ydot_hat"),
    _E("innovation", INNOVATION_SCALE, "0.002 rad", "observer innovation y_meas − ŷ (0 w/o DOB)",
       "rad", "innovation"),
    _E("last_action", 1.0, "1", "last action a", "N m", "correction", bounds=(-1.0, 1.0)),
    _E("residual", TORQUE_SCALE, "5 N m", "total residual r at the last sample", "N m",
       "residual", "residual"),
    _E("true_angle", ANGLE_SCALE, "1 rad", "true angle θ", "rad", None, "theta", True),
    _E("true_rate", RATE_SCALE, "5 rad/s", "true rate θ̇", "rad/s", None, "omega", True),
    _E("true_tracking_error", ERROR_SCALE, "0.1 rad", "true tracking error y_ref − θ", "rad",
       None, "e_true", True),
    _E("t_dist", TORQUE_SCALE, "5 N m", "disturbance torque T_dist", "N m", None, "t_dist",
       True),
    _E("delta_K", 1.0, "1", "slope error δ_K = (K_N − K̄N)/r_K", "1", privileged=True),
    _E("backlash_width", BACKLASH_WIDTH_SCALE, "0.5", "backlash dead band Δ1 − Δ2 (0 if disabled)",
       "same as v", privileged=True),
    _E("disturbance_freq", FREQ_SCALE, "10 Hz", "disturbance frequency f_d", "Hz",
       privileged=True),
)  # fmt: skip
del _E
#: The entries by name.
OBSERVATION_ENTRIES: dict[str, ObservationEntry] = {e.name: e for e in OBSERVATION_TABLE}
#: Measurable entries, in order.
OBSERVATION_NAMES = tuple(e.name for e in OBSERVATION_TABLE if not e.privileged)
#: Simulator truth appended with ``privileged=True``, in order.
PRIVILEGED_NAMES = tuple(e.name for e in OBSERVATION_TABLE if e.privileged)
#: Scale of each entry (physical value = scale × observation, inside the clip bound).
SCALES = {e.name: e.scale for e in OBSERVATION_TABLE}


def observation_table_rst(privileged: bool = False) -> str:
    """The env docstring's table of the measurable (or the privileged) entries.

    An reStructuredText simple table: it reads as a table in ``help()`` and renders as one
    in the manual.
    """
    rows = [(i, e) for i, e in enumerate(OBSERVATION_TABLE) if e.privileged == privileged]
    head = ["Num", "Observation", "Scale"] + ([] if privileged else ["Min", "Max"])
    cells = [
        [str(i), e.description, e.scale_text]
        + ([] if privileged else [f"{e.bounds[0]:g}", f"{e.bounds[1]:g}"])
        for i, e in rows
    ]

    def width(text: str) -> int:  # as docutils counts: combining marks take no column
        return len(text) - sum(unicodedata.combining(c) > 0 for c in text)

    widths = [max(width(r[k]) for r in [head, *cells]) for k in range(len(head))]

    def line(r: list[str]) -> str:
        padded = (c + " " * (w - width(c)) for c, w in zip(r, widths, strict=True))
        return "  ".join(padded).rstrip()

    border = "  ".join("=" * w for w in widths)
    return "\n".join([border, line(head), border, *map(line, cells), border])


def observation_names(privileged: bool = False) -> tuple[str, ...]:
    """Names of the observation entries, in order."""
    return OBSERVATION_NAMES + (PRIVILEGED_NAMES if privileged else ())


def observation_space(privileged: bool = False) -> spaces.Box:
    """The float32 Box of one observation (bounds :math:`\\pm` :data:`OBS_BOUND`)."""
    n = len(observation_names(privileged))
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n,), dtype=np.float32)
