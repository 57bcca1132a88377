"""Observation layout and fixed scalings of the residual environment (single and vector).

Both :class:`~dob_env.envs.residual.BacklashPendulumResidualEnv` and its vector version
build the same float32 vector: the first :data:`OBSERVATION_NAMES` entries are what a real
controller can measure or compute, the optional :data:`PRIVILEGED_NAMES` entries are
simulator truth (opt-in, ``privileged=True``). Every entry is a physical quantity divided
by a fixed scale (:data:`SCALES`) so that typical values are O(1), then clipped to
:math:`\\pm` :data:`OBS_BOUND`.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

__all__ = [
    "ACCEL_SCALE",
    "ANGLE_SCALE",
    "BACKLASH_WIDTH_SCALE",
    "ERROR_SCALE",
    "FREQ_SCALE",
    "INNOVATION_SCALE",
    "OBSERVATION_NAMES",
    "OBS_BOUND",
    "PRIVILEGED_NAMES",
    "RATE_SCALE",
    "SCALES",
    "TORQUE_SCALE",
    "observation_names",
    "observation_space",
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

#: Measurable entries, in order.
OBSERVATION_NAMES = (
    "tracking_error",  # (y_ref - y_meas) / ERROR_SCALE
    "reference",  # y_ref / ANGLE_SCALE
    "reference_rate",  # dy_ref/dt / RATE_SCALE
    "reference_accel",  # d2y_ref/dt2 / ACCEL_SCALE
    "w_hat",  # DOB estimate / TORQUE_SCALE
    "w_hat_modes",  # the part of the DOB estimate its resonant modes explain / TORQUE_SCALE
    "angle",  # y_meas / ANGLE_SCALE
    "angle_rate_estimate",  # observer or filtered-difference rate / RATE_SCALE
    "innovation",  # observer output error y_meas - y_hat / INNOVATION_SCALE
    "last_action",  # a in [-1, 1]
    "residual",  # total residual torque at the last sample (feedforward + correction) / TORQUE_SCALE
)
#: Simulator truth appended with ``privileged=True``, in order.
PRIVILEGED_NAMES = (
    "true_angle",  # theta / ANGLE_SCALE
    "true_rate",  # dtheta/dt / RATE_SCALE
    "true_tracking_error",  # (y_ref - theta) / ERROR_SCALE
    "t_dist",  # T_dist / TORQUE_SCALE
    "delta_K",  # (K_N - K̄N) / r_K, in [-1, 1] on the uncertainty set
    "backlash_width",  # (Δ1 - Δ2) / BACKLASH_WIDTH_SCALE, 0 without backlash
    "disturbance_freq",  # f_d / FREQ_SCALE
)
#: Scale of each entry (physical value = scale × observation, inside the clip bound).
SCALES = {
    "tracking_error": ERROR_SCALE,
    "reference": ANGLE_SCALE,
    "reference_rate": RATE_SCALE,
    "reference_accel": ACCEL_SCALE,
    "w_hat": TORQUE_SCALE,
    "w_hat_modes": TORQUE_SCALE,
    "innovation": INNOVATION_SCALE,
    "angle": ANGLE_SCALE,
    "angle_rate_estimate": RATE_SCALE,
    "last_action": 1.0,
    "residual": TORQUE_SCALE,
    "true_angle": ANGLE_SCALE,
    "true_rate": RATE_SCALE,
    "true_tracking_error": ERROR_SCALE,
    "t_dist": TORQUE_SCALE,
    "delta_K": 1.0,
    "backlash_width": BACKLASH_WIDTH_SCALE,
    "disturbance_freq": FREQ_SCALE,
}


def observation_names(privileged: bool = False) -> tuple[str, ...]:
    """Names of the observation entries, in order."""
    return OBSERVATION_NAMES + (PRIVILEGED_NAMES if privileged else ())


def observation_space(privileged: bool = False) -> spaces.Box:
    """The float32 Box of one observation (bounds :math:`\\pm` :data:`OBS_BOUND`)."""
    n = len(observation_names(privileged))
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n,), dtype=np.float32)
