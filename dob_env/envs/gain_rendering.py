"""matplotlib drawing of an ``ObserverGainTuning`` episode: e(t), y_ref(t) and the pole map.

Shared by the single env (:class:`dob_env.envs.gain.ObserverGainTuningEnv`) and the vector env
(:class:`dob_env.envs.gain_vector.ObserverGainTuningVectorEnv`). matplotlib is imported when
the first frame is drawn.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from dob_env.envs.gain_param import PoleMap
from dob_env.sim.scenarios import Scenario

__all__ = ["GainRenderer", "episode_title", "render_episode"]


def _pyplot():
    try:
        import matplotlib

        return matplotlib
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise gym.error.DependencyNotInstalled(
            'rendering needs matplotlib: pip install "matplotlib>=3.8"'
        ) from exc


def render_episode(
    fig, record: np.ndarray | None, poles: np.ndarray | None, pole_map: PoleMap, title: str
) -> None:
    """Draw an episode on a matplotlib figure: e(t) and y_ref(t), and the observer pole map.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Cleared and redrawn.
    record : ndarray, shape (3, T), or None
        ``(t, y_ref, e)`` of the episode (None before the first step).
    poles : ndarray of complex or None
        The chosen observer poles.
    pole_map : PoleMap
        Gives the region drawn (Re λ = -σ, ``|λ| = R``).
    title : str
    """
    fig.clf()
    ax_e, ax_p = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    if record is not None:
        t, yref, e = record
        ax_e.plot(t, yref, color="0.7", lw=1.0, label="y_ref")
        ax_e.plot(t, e, color="C3", lw=1.0, label="e = y_ref - θ")
        ax_e.legend(loc="upper right", fontsize=8)
    else:
        ax_e.text(0.5, 0.5, "no episode yet", ha="center", va="center", transform=ax_e.transAxes)
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("[rad]")
    ax_e.set_title(title, fontsize=9)
    sig, R = pole_map.sigma, pole_map.radius
    phi = np.linspace(0.5 * math.pi, 1.5 * math.pi, 200)
    ax_p.plot(R * np.cos(phi), R * np.sin(phi), color="0.6", lw=0.8)
    ax_p.axvline(-sig, color="0.6", lw=0.8, ls="--")
    if poles is not None:
        ax_p.plot(poles.real, poles.imag, "x", color="C0", ms=8, mew=2)
    ax_p.set_xlim(-1.1 * R, 0.1 * R)
    ax_p.set_ylim(-1.1 * R, 1.1 * R)
    ax_p.set_xlabel("Re λ [1/s]")
    ax_p.set_ylabel("Im λ [rad/s]")
    ax_p.set_title("observer poles", fontsize=9)
    fig.tight_layout()


def _agg_figure():
    _pyplot()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.2), dpi=80)
    FigureCanvasAgg(fig)
    return fig


def _rgb(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


class GainRenderer:
    """Lazily created matplotlib figure (Agg for ``rgb_array``, pyplot for ``human``).

    Parameters
    ----------
    mode : {"human", "rgb_array"}
        The env's ``render_mode``.
    fps : float
        Frames per second of ``human`` rendering (the pause after each frame).
    """

    def __init__(self, mode: str, fps: float) -> None:
        self.mode, self.fps, self.fig = mode, fps, None

    def draw(self, record, poles, pole_map: PoleMap, title: str) -> np.ndarray | None:
        """Draw one episode (:func:`render_episode`); the RGB array in ``rgb_array`` mode."""
        if self.mode == "rgb_array":
            if self.fig is None:
                self.fig = _agg_figure()
            render_episode(self.fig, record, poles, pole_map, title)
            return _rgb(self.fig)
        mpl = _pyplot()
        import matplotlib.pyplot as plt

        if self.fig is None:
            self.fig = plt.figure(figsize=(8, 3.2))
        render_episode(self.fig, record, poles, pole_map, title)
        if mpl.get_backend().lower() not in ("agg", "pdf", "ps", "svg", "cairo", "template"):
            plt.pause(1.0 / self.fps)
        else:
            self.fig.canvas.draw()
        return None

    def close(self) -> None:
        """Close the pyplot window, if any."""
        if self.fig is not None and self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig = None


def episode_title(scenario: Scenario | None, info: dict | None) -> str:
    """Title of a rendered episode: the drawn slope and disturbance frequency, and its result.

    ``scenario`` is the episode's (``None`` before the first reset, an empty title);
    ``info`` the step's info (``None`` before the decision).
    """
    if scenario is None:
        return ""
    s = scenario
    head = f"K_N={s.plant.K_N:.2f}, f_d={s.disturbance.freq_hz:.2f} Hz"
    if info is None:
        return head
    if info["diverged"]:
        return f"{head}: diverged at {info['diverged_at']:.3f} s"
    return f"{head}: RMS e = {info['rms_e']:.4f} rad"
