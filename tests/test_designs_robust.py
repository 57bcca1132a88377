"""The env default design `nlp_robust` survives the sensor-realistic scenario distributions."""

from pathlib import Path

import numpy as np
import pytest

from dob_env.designs import load_design
from dob_env.sim.randomization import load_distribution
from dob_env.sim.simulation import simulate_batch
from dob_env.synthesis.problem import evaluate_gain, load_problem

#: The repository root: config paths are relative to it, not to the working directory.
ROOT = Path(__file__).resolve().parents[1]

N_DRAWS = 128


def _runs(dist: str, L):
    rng = np.random.default_rng(0)
    d = load_distribution(dist)
    scenarios = [d.sample(rng) for _ in range(N_DRAWS)]
    m = simulate_batch(scenarios, [L] * N_DRAWS, seed=0, record=False).metrics
    return np.asarray(m.diverged), np.asarray(m.rms_e)


def test_robust_design_is_feasible_for_the_printed_constraints():
    problem = load_problem(str(ROOT / "configs/synthesis/paper_robust.yaml"))
    m = evaluate_gain(problem, load_design("nlp_robust"))
    assert m.feasible
    assert m.max_abs_eig <= problem.max_pole_magnitude * (1 + 1e-9)
    assert m.band_objective < evaluate_gain(problem, load_design("paper")).band_objective


@pytest.mark.parametrize("dist", ["train", "test"])
def test_robust_design_never_diverges_and_tracks_at_least_as_well_as_the_paper(dist):
    # In the mean RMS, the benchmark's statistic. (Since the distributions start on the
    # reference, the median on `test` is 4 % worse than the paper's gain: 0.0439 vs
    # 0.0422 over these 128 draws; the mean is 17 % better, 0.056 vs 0.068.)
    div, rms = _runs(dist, load_design("nlp_robust"))
    div_p, rms_p = _runs(dist, load_design("paper"))
    assert not div.any()
    assert not div_p.any()
    assert np.mean(rms) <= np.mean(rms_p)


def test_the_40hz_bound_design_diverges_with_realistic_sensors():
    # Why the envs do not default to nlp_implementable: delay + quantization + noise.
    div, _ = _runs("test", load_design("nlp_implementable"))
    assert div.any()
