"""pygame drawing of the backlash pendulum: rod, reference angle and torque bars.

pygame is imported lazily (it is the ``render`` extra: ``pip install "dob-env[render]"``);
without it :meth:`PendulumRenderer.render` raises
:class:`gymnasium.error.DependencyNotInstalled`. The ``rgb_array`` mode draws on an
off-screen surface without initializing a display, so a headless machine prints
nothing (SDL's "XDG_RUNTIME_DIR is invalid or not set" comes from the display), and
pygame's import greeting is silenced.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from gymnasium.error import DependencyNotInstalled

__all__ = ["PendulumRenderer", "RenderFrameData"]

_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)
_ROD = (204, 77, 77)
_REF = (120, 120, 120)
_DIST = (230, 140, 20)
_WHAT = (40, 90, 200)
_RESID = (40, 160, 60)
_RED = (220, 0, 0)


@dataclass(frozen=True)
class RenderFrameData:
    """What one frame shows.

    Parameters
    ----------
    theta : float
        True pendulum angle θ [rad], 0 upright, positive counter-clockwise.
    y_ref : float
        Reference angle [rad] (drawn as a grey line).
    t_dist : float
        Disturbance torque :math:`T_{dist}` [N m] (orange bar and arc arrow).
    w_hat : float
        DOB estimate ŵ (blue bar).
    residual : float
        Residual torque of the agent [N m] (green bar).
    residual_limit : float
        Scale of the residual bar (its full length).
    diverged : bool
        Draws a red frame.
    """

    theta: float
    y_ref: float
    t_dist: float
    w_hat: float
    residual: float
    residual_limit: float = 1.0
    diverged: bool = False

    @classmethod
    def from_state(cls, state, i: int, residual_limit: float) -> RenderFrameData:
        """The frame of loop ``i`` of a :class:`~dob_env.sim.loop_state.LoopState`."""
        return cls(
            theta=float(state.theta[i]),
            y_ref=float(state.signal("y_ref")[i]),
            t_dist=float(state.signal("t_dist")[i]),
            w_hat=float(state.signal("w_hat")[i]),
            residual=float(state.signal("residual")[i]),
            residual_limit=residual_limit,
            diverged=bool(state.diverged[i]),
        )


def _import_pygame():
    # pygame prints a greeting on stdout when imported: not in a library
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
        from pygame import gfxdraw
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise DependencyNotInstalled(
            'pygame is not installed: run `pip install "dob-env[render]"` (or `make setup`)'
        ) from exc
    return pygame, gfxdraw


class PendulumRenderer:
    """Draws :class:`RenderFrameData` frames into a window (``human``) or an array.

    Parameters
    ----------
    render_mode : {"human", "rgb_array"}
    size : int
        Side of the square frame in pixels.
    fps : float
        Frame rate of the ``human`` window (the env's control rate).
    """

    def __init__(self, render_mode: str, *, size: int = 500, fps: float = 100.0) -> None:
        if render_mode not in ("human", "rgb_array"):
            raise ValueError(f"render_mode must be 'human' or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.size = int(size)
        self.fps = float(fps)
        self._pygame = None
        self._gfx = None
        self._screen = None
        self._clock = None
        self._text = None

    def _init(self) -> None:
        pygame, gfx = _import_pygame()
        self._pygame, self._gfx = pygame, gfx
        if self.render_mode == "human":
            pygame.display.init()  # only a window needs the display (and XDG_RUNTIME_DIR)
            self._screen = pygame.display.set_mode((self.size, self.size))
            pygame.display.set_caption("dob_env BacklashPendulumResidual")
        else:
            self._screen = pygame.Surface((self.size, self.size))
        self._clock = pygame.time.Clock()

    def _font(self):
        """A small default font, or ``None`` if pygame has no font support."""
        if self._text is None:
            try:
                self._pygame.font.init()
                self._text = self._pygame.font.Font(None, 16)
            except Exception:  # pragma: no cover - pygame built without SDL_ttf
                self._text = False
        return self._text or None

    def _bar(self, surf, y: int, value: float, scale: float, color) -> None:
        """Horizontal bar from the centre, length ``value/scale`` of half the width."""
        half = 0.45 * self.size
        length = max(-1.0, min(1.0, value / scale)) * half
        x0 = self.size / 2
        x1 = x0 + length
        rect = (min(x0, x1), y, max(abs(length), 1.0), 8)
        self._pygame.draw.rect(surf, color, rect)

    def render(self, frame: RenderFrameData) -> np.ndarray | None:
        """Draw ``frame``; return an ``(size, size, 3)`` uint8 array in ``rgb_array`` mode."""
        if self._screen is None:
            self._init()
        pygame, gfx = self._pygame, self._gfx
        n = self.size
        surf = pygame.Surface((n, n))
        surf.fill(_WHITE)
        cx, cy = n // 2, int(0.55 * n)
        rod = 0.38 * n
        width = max(2, int(0.035 * n))

        def tip(angle: float, length: float) -> tuple[float, float]:
            # angle 0 points up, positive counter-clockwise (screen y grows downwards)
            return cx - length * math.sin(angle), cy - length * math.cos(angle)

        # reference angle: thin grey line
        rx, ry = tip(frame.y_ref, rod * 1.08)
        pygame.draw.line(surf, _REF, (cx, cy), (rx, ry), max(1, width // 3))
        # pendulum rod with a bob
        tx, ty = tip(frame.theta, rod)
        pygame.draw.line(surf, _ROD, (cx, cy), (tx, ty), width)
        gfx.aacircle(surf, int(tx), int(ty), width, _ROD)
        gfx.filled_circle(surf, int(tx), int(ty), width, _ROD)
        # disturbance torque: arc arrow around the pivot, length ∝ |T_dist| (1 N m = 90°)
        span = max(-1.0, min(1.0, frame.t_dist / 2.0)) * math.pi
        radius = int(0.12 * n)
        if abs(span) > 1e-3:
            steps = max(2, int(abs(span) * 20))
            pts = [
                (cx - radius * math.sin(k * span / steps), cy - radius * math.cos(k * span / steps))
                for k in range(steps + 1)
            ]
            pygame.draw.lines(surf, _DIST, False, pts, 3)
            ex, ey = pts[-1]
            d = math.copysign(1.0, span)
            ux, uy = -math.cos(span) * d, math.sin(span) * d  # tangent, direction of travel
            nx, ny = -uy, ux
            head = [
                (ex + 9 * ux, ey + 9 * uy),
                (ex + 6 * nx, ey + 6 * ny),
                (ex - 6 * nx, ey - 6 * ny),
            ]
            pygame.draw.polygon(surf, _DIST, head)
        # pivot
        gfx.aacircle(surf, cx, cy, max(3, width // 2), _BLACK)
        gfx.filled_circle(surf, cx, cy, max(3, width // 2), _BLACK)
        # torque bars at the bottom: T_dist (orange), ŵ (blue), residual (green)
        base = int(0.86 * n)
        pygame.draw.line(surf, _BLACK, (n / 2, base - 4), (n / 2, base + 40), 1)
        self._bar(surf, base, frame.t_dist, 2.0, _DIST)
        self._bar(surf, base + 12, frame.w_hat, 5.0, _WHAT)
        self._bar(surf, base + 24, frame.residual, max(frame.residual_limit, 1e-12), _RESID)
        font = self._font()
        if font is not None:
            for k, (text, color) in enumerate(
                (("T_dist", _DIST), ("w_hat", _WHAT), ("residual", _RESID))
            ):
                surf.blit(font.render(text, True, color), (4, base - 3 + 12 * k))
        if frame.diverged:
            pygame.draw.rect(surf, _RED, (0, 0, n, n), 6)
        self._screen.blit(surf, (0, 0))
        if self.render_mode == "human":
            pygame.event.pump()
            self._clock.tick(self.fps)
            pygame.display.flip()
            return None
        return np.transpose(np.array(pygame.surfarray.pixels3d(self._screen)), axes=(1, 0, 2))

    def close(self) -> None:
        """Close the window (if any); a second call does nothing."""
        if self._screen is not None and self._pygame is not None:
            if self.render_mode == "human":
                self._pygame.display.quit()
            self._screen = None
