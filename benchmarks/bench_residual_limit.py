"""How often the 2-DOF feedforward reaches a residual bound: the choice of ``residual_limit``.

For 300 draws of the test and train distributions, the fraction of physics samples whose
nominal reference feedforward :math:`|r_{ff}|` (``ReferenceFeedforward.nominal``, the
``two-dof`` design's) is at or above each candidate bound. The env's default of 5 N m is
chosen so that the 2-DOF design is at the bound on well under 5 % of test samples.

Usage: ``python -m benchmarks.bench_residual_limit``.
"""

from __future__ import annotations

import numpy as np

from dob_env.model.feedforward import ReferenceFeedforward
from dob_env.sim.randomization import load_distribution

__all__ = ["main"]

LIMITS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)


def main(draws: int = 300) -> None:
    """Print the fraction of samples at each bound, per distribution."""
    for name in ("test", "train"):
        dist = load_distribution(name)
        rng = np.random.default_rng(0)
        values = []
        for _ in range(draws):
            s = dist.sample(rng)
            ff = ReferenceFeedforward.nominal(s.plant)
            values.append(np.abs(ff(s.reference, s.times(), dt=s.dt)))
        v = np.concatenate(values)
        row = "  ".join(f"{lim:g} N m: {np.mean(v >= lim):6.2%}" for lim in LIMITS)
        print(f"{name:5s} max |r_ff| {v.max():.2f} N m | at or above  {row}")


if __name__ == "__main__":
    main()
