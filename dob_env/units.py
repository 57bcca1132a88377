"""Unit conversions shared across dob-env (defined once, imported everywhere)."""

from __future__ import annotations

import math

__all__ = ["TWO_PI"]

#: :math:`2\pi`: rad/s per Hz (the configs give frequencies in Hz, the models in rad/s).
TWO_PI = 2.0 * math.pi
