"""``dob synth --schedule``: one observer design per reference frequency, on a checked grid.

:func:`schedule_grid` reads ``START:STOP:STEP``, :func:`check_schedule_points` refuses a
point no design can serve before any synthesis, :func:`synthesize_reference_schedule`
solves the grid (:func:`dob_env.synthesis.schedule.synthesize_schedule`). Errors name the
argument: ``schedule`` or ``warm_start`` (the command line maps them to its flags).
"""

from __future__ import annotations

import math

import numpy as np

from dob_env.designs import load_design
from dob_env.errors import ConfigError, DobEnvError
from dob_env.model.observer import AugmentedSystem
from dob_env.synthesis.problem import SAMPLED_REPORT_DT
from dob_env.synthesis.schedule import (
    ReferenceSchedule,
    load_schedule,
    synthesize_schedule,
    with_reference_mode,
)

__all__ = ["check_schedule_points", "schedule_grid", "synthesize_reference_schedule"]


def schedule_grid(text: str) -> np.ndarray:
    """The grid ``START:STOP:STEP`` [Hz] (at most 1000 points)."""
    parts = text.split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise ConfigError("schedule", f"expected START:STOP:STEP in Hz, got {text!r}") from None
    if not (0 < start < stop and step > 0) or (stop - start) / step > 1000:
        raise ConfigError(
            "schedule",
            f"expected 0 < START < STOP and 0 < STEP (at most 1000 points), got {text!r}",
        )
    n = math.floor((stop - start) / step + 1e-9) + 1
    return np.round(start + step * np.arange(n), 9)


def check_schedule_points(problem, grid: np.ndarray, text: str) -> None:
    """Refuse, before any synthesis, a grid point no design can serve, naming it.

    A reference line must lie below the Nyquist frequency of the loop that runs the gain
    (the problem's ``sampled.dt``, else the simulator's 1 ms: a scenario refuses a line at
    or above it), and the internal model with its mode at the point must keep the
    detectability of (17) that every observer gain needs (a point on another mode, or so
    fast that the plant's output no longer shows it, loses it).
    """
    dt = problem.sampled.dt if problem.sampled is not None else SAMPLED_REPORT_DT
    nyquist = 0.5 / dt
    for f in grid:
        where = f"the point {f:g} Hz of {text}"
        if f >= nyquist:
            raise ConfigError(
                "schedule",
                f"{where} is at or above the Nyquist frequency {nyquist:g} Hz of the {dt:g} s loop",
            )
        try:
            AugmentedSystem(problem.plant, with_reference_mode(problem.exo, float(f)))
        except DobEnvError as exc:
            raise ConfigError("schedule", f"{where}: {exc}") from exc


def synthesize_reference_schedule(
    problem, text: str, *, progress: bool = False, warm_start=None, fallback=None
) -> ReferenceSchedule:
    """The schedule of ``problem`` on the grid ``text`` (checked first, every point).

    ``warm_start``: a schedule file to start each point from; ``fallback``: the design
    file the schedule names for a frequency outside its grid (checked now, not after).
    """
    grid = schedule_grid(text)
    check_schedule_points(problem, grid, text)
    if fallback is not None:
        load_design(fallback)  # fail now, not after the schedule
    warm = None if warm_start is None else load_schedule(warm_start)
    sch = synthesize_schedule(problem, grid, progress=progress, warm_start=warm)
    if fallback is not None:
        sch = ReferenceSchedule(sch.problem, sch.freqs_hz, sch.coords, sch.metrics, fallback)
    return sch
