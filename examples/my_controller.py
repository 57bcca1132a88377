"""A controller of your own on the bench: a PD correction on top of ``two-dof:im``.

Run it with ``dob evaluate --agent examples.my_controller:PDCorrection --trust --scenario
test`` (or ``dob bench --agents two-dof:im examples.my_controller:PDCorrection --trust``).
It needs no import of dob-env: any object with ``predict``, ``kind`` and ``env_kwargs`` is
an agent (``agents/plugin.py``). The correction torque [N m] is

    u = kp * e + kd * (dy_ref - dy_hat)

with e the measured tracking error and dy_hat the observer's rate estimate, divided by the
action scale into the residual action in [-1, 1]. The gains score best on validation draws
of ``train`` (20 episodes from seed 200000, never ``test``) among those whose loop keeps
``dob certify``'s bars (kp = 20 breaks them: the loop is unstable at K_N = 0.25).
"""

import numpy as np

# Observation entries (dob_env/envs/observation.py) and their scales: physical = obs * scale.
E, DY_REF, DY_HAT = 0, 2, 7
E_SCALE, RATE_SCALE = 0.1, 5.0


class PDCorrection:
    """PD correction (kp [N m/rad], kd [N m s/rad]) on the loop of two-dof:im."""

    kind = "residual"
    obs_dim = 11
    action_scale = 0.5  # N m per unit of action

    def __init__(self, kp: float = 10.0, kd: float = 0.2) -> None:
        # the loop it runs on: two-dof:im's (agents/registry.py, IM_LOOP)
        self.env_kwargs = {"base": "two-dof", "controller": "im_schedule", "observer_hold": "foh",
                           "w_hat_lookahead": 5e-4, "inverse_in_observer": False,
                           "action_scale": self.action_scale}  # fmt: skip
        row = np.zeros(self.obs_dim)
        row[E], row[DY_REF], row[DY_HAT] = kp * E_SCALE, kd * RATE_SCALE, -kd * RATE_SCALE
        self.row = row / self.action_scale  # d action / d observation

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        raw = np.atleast_2d(observation) @ self.row
        return np.clip(raw, -1.0, 1.0)[:, None].astype(np.float32), state

    def observation_jacobian(self, observation):
        """d action / d observation: the row, zero where the action is clipped."""
        inside = np.abs(np.atleast_2d(observation) @ self.row) <= 1.0
        return np.where(inside[:, None], self.row, 0.0)
