"""A guard that hands a learned correction back to its base where the base already tracks.

A residual policy trained on a mixture of signals adds torque even where its classical
base is already exact: ``residual_im`` on ``case2`` (a sine reference inside the schedule's
band, the 5 Hz disturbance of the internal model) puts 0.09 N m at the reference line and
doubles the base's settled error. :class:`GuardedAgent` scales the policy's action by

.. math:: g_k = \\min\\bigl(1,\\ \\bar e_k / e_0\\bigr), \\qquad
          \\bar e_k^2 = \\alpha\\,\\bar e_{k-1}^2 + (1-\\alpha)\\,e_k^2, \\quad
          \\alpha = e^{-T_c/\\tau},

where :math:`e_k` is the measured tracking error the policy observes (its first observation
entry times its scale), :math:`T_c` the control period and :math:`\\bar e` starts at 0 in
every episode. Where the loop tracks to within :math:`e_0` the correction fades out, and
the loop is the base's; where the error is larger, the policy acts unchanged. The guard
uses only what the policy observes (no simulator truth), and it is not trained with: the
policy's weights are those of its run folder.

The guard has a state (:math:`\\bar e`), so ``dob certify``, whose lifted loop takes a
memoryless policy, does not certify a guarded agent; at :math:`g = 1` its loop is its inner
policy's (whose certificate is stored with it), at :math:`g = 0` its base's.

Its settings are a YAML file (``guard.yaml``), loaded with ``yaml.safe_load`` into
:class:`GuardConfig` (unknown keys rejected); ``python -m train.cli.guard_select`` chooses
``e0`` on validation draws of the training distributions (never on a test scenario) and
writes it. No guarded agent is shipped: for ``residual_im`` the unguarded policy scores
best on those draws (the README has the figures), though the guard removes its loss on
``case2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent
from dob_env.config import from_dict, read_yaml
from dob_env.envs.observation import OBSERVATION_ENTRIES, OBSERVATION_NAMES
from dob_env.envs.residual_task import RESIDUAL_DEFAULTS
from dob_env.errors import ConfigError, check_positive

__all__ = ["GuardConfig", "GuardedAgent", "load_guard_config"]

#: Position and scale of the measured tracking error in the observation.
_E_INDEX = OBSERVATION_NAMES.index("tracking_error")
_E_SCALE = OBSERVATION_ENTRIES["tracking_error"].scale


@dataclass(frozen=True)
class GuardConfig:
    """Settings of :class:`GuardedAgent` (``guard.yaml``; each error names its field).

    Attributes
    ----------
    inner : str
        The learned agent guarded (a name of :data:`agents.registry.LEARNED`).
    e0 : float
        Error [rad] at and above which the correction acts in full.
    tau : float
        Time constant [s] of the error's running RMS.
    description : str
        One line for ``dob agents``.
    selection : dict
        How ``e0`` was chosen (informative: the command and the validation figures).
    """

    inner: str
    e0: float
    tau: float = 0.5
    description: str = ""
    selection: dict | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.inner, str) or not self.inner:
            raise ConfigError("inner", f"expected a learned agent's name, got {self.inner!r}")
        check_positive("e0", self.e0)
        check_positive("tau", self.tau)


def load_guard_config(path: str | Path) -> GuardConfig:
    """A ``guard.yaml`` (``yaml.safe_load``, unknown keys rejected)."""
    return from_dict(GuardConfig, read_yaml(path, "guard"), "guard")


class GuardedAgent(Agent):
    """``inner``'s action times the guard :math:`g` (see the module docstring).

    Parameters
    ----------
    inner : Agent
        A memoryless residual agent (its ``predict`` is called without state).
    e0, tau : float
        The guard's error level [rad] and time constant [s].
    name : str, optional
    control_dt : float, optional
        The control period [s] the agent acts at: by default the ``control_dt`` of the
        inner agent's loop (its ``env_kwargs``), else the env's default
        (:data:`~dob_env.envs.residual_task.RESIDUAL_DEFAULTS`).
    """

    kind = "residual"

    def __init__(
        self,
        inner: Agent,
        e0: float,
        tau: float = 0.5,
        *,
        name: str | None = None,
        control_dt: float | None = None,
        description: str = "",
    ) -> None:
        super().__init__(name or f"{inner.name}:guarded", description)
        if inner.kind != "residual" or getattr(inner, "recurrent", False):
            raise ConfigError("inner", f"{inner.name}: the guard takes a memoryless residual agent")
        self.inner = inner
        self.e0 = check_positive("e0", e0)
        self.tau = check_positive("tau", tau)
        if control_dt is None:
            control_dt = inner.env_kwargs.get("control_dt", RESIDUAL_DEFAULTS["control_dt"])
        self.alpha = math.exp(-check_positive("control_dt", control_dt) / self.tau)
        #: The guard keeps a state, as a recurrent policy does (``dob certify`` refuses it).
        self.recurrent = True

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return self.inner.env_kwargs

    @property
    def trained_seeds(self) -> tuple[int, ...]:
        return self.inner.trained_seeds

    @property
    def model_files(self) -> dict[str, str]:
        return self.inner.model_files

    @property
    def obs_dim(self) -> int | None:
        return self.inner.obs_dim

    def gate(self, observation: np.ndarray, state) -> tuple[np.ndarray, np.ndarray]:
        """``(g, state)``: the guard of a batch ``(n, obs_dim)`` after this observation."""
        e = observation[:, _E_INDEX].astype(np.float64) * _E_SCALE
        ef2 = self.alpha * state + (1.0 - self.alpha) * (e * e)
        return np.minimum(1.0, np.sqrt(ef2) / self.e0), ef2

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = np.atleast_2d(obs)
        n = batch.shape[0]
        ef2 = np.zeros(n) if state is None else np.array(state, dtype=np.float64)
        if ef2.shape != (n,):
            raise ConfigError("state", f"expected the guard state of {n} envs, got {ef2.shape}")
        if episode_start is not None:
            ef2[np.asarray(episode_start, bool).reshape(n)] = 0.0
        g, ef2 = self.gate(batch, ef2)
        a, _ = self.inner.predict(batch, None, None, deterministic)
        out = np.asarray(a, dtype=np.float64).reshape(n, -1) * g[:, None]
        return (out[0] if single else out).astype(np.float32), ef2
